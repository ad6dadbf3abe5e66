"""The spectral contract of pushbroom.simulation._engine.fourier, checked against direct sums."""

import dataclasses
import itertools

import numpy as np
import pytest
from numpy.testing import assert_allclose

from pushbroom import Sensor, theory
from pushbroom.simulation._engine import folding as _folding
from pushbroom.simulation._engine import fourier as F
from pushbroom.simulation._engine import guard_off as _guard_off
from pushbroom.simulation._engine import interpolation as _interpolation
from pushbroom.simulation._engine import plan as _plan
from pushbroom.simulation._engine import sampling as _sampling
from pushbroom.simulation._engine import spectrum as _spectrum
from pushbroom.simulation._engine.resources import Resources
from pushbroom.simulation._engine.spread_fold import SpreadFold

#: Direct sums and FFT-based evaluation agree to rounding in float64; the
#: sums here have < 1e3 terms of order one, so 1e-11 relative leaves margin.
TOL64 = 1e-11
#: complex64 Bluestein: chirp values are rounded to float32 (6e-8) and the
#: FFT convolution adds ~1e-7 log2(n); 2e-5 holds for the sizes used here.
TOL32 = 2e-5
#: the NUFFT at eps 1e-12 (float64 data): measured ~1e-12 relative RMS.
TOL_NUFFT = 1e-10


def _fftfreq_index(n):
    return np.r_[0 : (n + 1) // 2, -(n // 2) : 0].astype(float)


def _direct_series(img, x, y, p=1.0, transfer=None):
    """Re (1/HW) sum_k H(w_k) F_k exp(i 2 pi w_k . r) over numpy fftfreq indices."""
    H, W = img.shape
    Fk = np.fft.fft2(img)
    wy = np.broadcast_to(_fftfreq_index(H)[:, None] / (H * p), Fk.shape).ravel()
    wx = np.broadcast_to(_fftfreq_index(W)[None, :] / (W * p), Fk.shape).ravel()
    c = Fk.ravel() / (H * W)
    if transfer is not None:
        c = c * transfer(wx, wy)
    ph = np.exp(2j * np.pi * (np.outer(np.ravel(x), wx) + np.outer(np.ravel(y), wy)))
    return (ph @ c).real.reshape(np.shape(x))


def _rel_rms(a, b):
    return float(np.sqrt(np.mean((np.asarray(a) - b) ** 2) / np.mean(np.asarray(b) ** 2)))


def _series_at(spec, x, y):
    wy, wx = spec.frequencies()
    WX, WY = np.meshgrid(wx, wy)
    ph = np.exp(2j * np.pi * (np.outer(np.ravel(x), WX.ravel()) + np.outer(np.ravel(y), WY.ravel())))
    return (ph @ spec.coeffs.ravel()).real.reshape(np.shape(x))


# ---------------------------------------------------------------------------- czt

@pytest.mark.parametrize("dtype,tol", [(np.complex128, TOL64), (np.complex64, TOL32)])
@pytest.mark.parametrize("step", [0.37, -1.3, 2.0, 2.75, -5.5])  # 2.75, -5.5: period/step integer
def test_czt_matches_direct_sum(dtype, tol, step):
    rng = np.random.default_rng(3)
    K, B, N = 13, 4, 9
    f = (rng.normal(size=(K, B)) + 1j * rng.normal(size=(K, B))).astype(dtype)
    k0, t0, period = -5, 1.7, 11.0
    g = F.czt(f, axis=0, k0=k0, t0=t0, step=step, period=period, n_out=N)
    assert g.dtype == dtype
    k = k0 + np.arange(K)
    t = t0 + np.arange(N) * step
    ref = np.exp(2j * np.pi * np.outer(t, k) / period) @ f.astype(complex)
    assert np.sqrt(np.mean(abs(g - ref) ** 2) / np.mean(abs(ref) ** 2)) < tol


@pytest.mark.parametrize("step,n_out", [(0.8, 4), (1.25, 3), (1.25, 9), (-2.5, 5)])  # 1.25, -2.5: period/step 4, -2
def test_czt_axis_one_is_the_transpose(step, n_out):
    rng = np.random.default_rng(4)
    f = rng.normal(size=(3, 7)) + 1j * rng.normal(size=(3, 7))
    a = F.czt(f, axis=1, k0=2, t0=0.3, step=step, period=5.0, n_out=n_out)
    b = F.czt(f.T, axis=0, k0=2, t0=0.3, step=step, period=5.0, n_out=n_out).T
    ref = f @ np.exp(2j * np.pi * np.outer(2 + np.arange(7), 0.3 + step * np.arange(n_out)) / 5.0)
    assert a.shape == (3, n_out)
    assert_allclose(a, b, rtol=0, atol=1e-13)
    assert_allclose(a, ref, rtol=0, atol=1e-12)
    # out=: a transposed view receives the transpose (both axes)
    into = np.full((n_out, 3), np.nan, complex)
    assert F.czt(f, axis=1, k0=2, t0=0.3, step=step, period=5.0, n_out=n_out, out=into.T) is not None
    assert_allclose(into.T, a, rtol=0, atol=1e-13)
    into = np.full((3, n_out), np.nan, complex)
    F.czt(f.T, axis=0, k0=2, t0=0.3, step=step, period=5.0, n_out=n_out, out=into.T)
    assert_allclose(into, a, rtol=0, atol=1e-13)


# ---------------------------------------------------------------------------- half spectrum

@pytest.mark.parametrize("shape", [(8, 10), (9, 7), (8, 8), (7, 6)])
def test_half_spectrum_is_the_fftfreq_series_off_grid(shape):
    """Including the Nyquist row, column and corner of even sizes."""
    rng = np.random.default_rng(5)
    img = rng.normal(size=shape)
    spec = F.half_spectrum(img, pixel_size=0.5)
    x = rng.uniform(-3, 8, 25)
    y = rng.uniform(-3, 8, 25)
    ref = _direct_series(img, x, y, p=0.5)
    assert _rel_rms(_series_at(spec, x, y), ref) < TOL64


@pytest.mark.parametrize("shape", [(6, 5), (5, 8)])
def test_reflect_half_spectrum_is_the_series_of_the_symmetric_extension(shape):
    rng = np.random.default_rng(6)
    img = rng.normal(size=shape)
    ext = np.block([[img, img[:, ::-1]], [img[::-1], img[::-1, ::-1]]])
    spec = F.half_spectrum(img, boundary="reflect")
    assert spec.period_shape == (2 * shape[0], 2 * shape[1])
    x = rng.uniform(-1, 12, 20)
    y = rng.uniform(-1, 12, 20)
    assert _rel_rms(_series_at(spec, x, y), _direct_series(ext, x, y)) < TOL64


@pytest.mark.parametrize("boundary", ["periodic", "reflect"])
def test_a_box_is_a_slice_of_the_full_half_spectrum(boundary):
    img = np.random.default_rng(7).normal(size=(10, 12))
    full = F.half_spectrum(img, boundary=boundary)
    box = F.IndexBox(-2, 5, 1, 3)
    part = F.half_spectrum(img, boundary=boundary, box=box)
    a = -2 - full.ky0
    assert (part.ky0, part.kx0) == (-2, 1)
    assert_allclose(part.coeffs, full.coeffs[a : a + 5, 1:4], rtol=0, atol=1e-15)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("shape", [(9, 10), (8, 7)])
def test_grid_series_returns_the_image(dtype, shape):
    img = np.random.default_rng(8).normal(size=shape).astype(dtype)
    out = F.grid_series(F.half_spectrum(img), shape)
    assert out.dtype == dtype
    assert_allclose(out, img, atol=1e-5 if dtype == np.float32 else 1e-12)
    out = F.grid_series(F.half_spectrum(img, boundary="reflect"), shape)
    assert_allclose(out, img, atol=1e-5 if dtype == np.float32 else 1e-12)


def test_grid_series_rejects_columns_beyond_the_half_plane():
    spec = F.HalfSpectrum(np.ones((3, 2), complex), -1, 5, (6, 8), 1.0)
    with pytest.raises(ValueError, match="kx0=5"):
        F.grid_series(spec, (6, 8))


# ---------------------------------------------------------------------------- guard box

@pytest.mark.parametrize("theta,alpha", [(60, 0), (30, 20), (120, 137), (90, 90)])
def test_guard_box_holds_every_frequency_of_the_open_cell(theta, alpha):
    s = Sensor(3.0, 3.0, 2.0, 1.0, 2.0, 2.5, scan_angle=theta, array_angle=alpha)
    P = (40, 46)
    box = F.guard_box(s, P, 0.7)
    ky = _fftfreq_index(P[0])[:, None]
    kx = _fftfreq_index(P[1])[None, :]
    inside = theory.in_guard_cell(s, kx / (P[1] * 0.7), ky / (P[0] * 0.7)) & (kx >= 0)
    kyi, kxi = np.broadcast_arrays(ky, kx)
    assert np.all(kyi[inside] >= box.ky0) and np.all(kyi[inside] < box.ky0 + box.ny)
    assert np.all(kxi[inside] >= box.kx0) and np.all(kxi[inside] < box.kx0 + box.nx)


def test_guard_extent_is_the_cell_corner():
    s = Sensor(2.0, 2.0, 2.0, 1.0, 4.0, 4.0)
    assert_allclose(F.guard_extent(s), (0.25, 0.125), rtol=1e-14)


# ---------------------------------------------------------------------------- sampling

def test_chirp_z_and_nufft_paths_agree():
    s = Sensor(3.0, 2.5, 2.0, 1.0, 2.0, 3.5, scan_angle=60)
    img = np.random.default_rng(9).normal(size=(20, 22))
    spec = F.apply_transfer(F.half_spectrum(img), s, guard=False)
    r1, r2 = s.lattice_vectors
    kw = dict(origin=(2.2, 1.9), r1=r1, r2=r2, lines=4, detectors=5)
    a = F.sample_series(spec, method="czt", **kw)
    b = F.sample_series(spec, method="nufft", **kw)
    assert _rel_rms(b, a) < TOL_NUFFT


def test_scan_along_an_axis_uses_the_chirp_z_path_too():
    """alpha = 30, theta = 60: v is along +y, so r2 is axis-aligned."""
    s = Sensor(3.0, 2.5, 2.0, 1.0, 2.0, 3.0, scan_angle=60, array_angle=30)
    img = np.random.default_rng(10).normal(size=(18, 21))
    spec = F.apply_transfer(F.half_spectrum(img), s, guard=False)
    r1, r2 = s.lattice_vectors
    kw = dict(origin=(3.0, 2.0), r1=r1, r2=r2, lines=3, detectors=4)
    q = F.sample_series(spec, method="czt", **kw)
    m = np.arange(4)[None, :]
    n = np.arange(3)[:, None]
    x = 3.0 + m * r1[0] + n * r2[0]
    y = 2.0 + m * r1[1] + n * r2[1]
    ref = _direct_series(img, x, y, transfer=lambda wx, wy: theory.transfer(s, wx, wy, guard=False))
    assert _rel_rms(q, ref) < TOL64


def test_czt_method_needs_an_axis_aligned_vector():
    spec = F.half_spectrum(np.ones((6, 6)))
    with pytest.raises(ValueError, match="method='czt'"):
        F.sample_series(spec, origin=(0, 0), r1=(1.0, 1.0), r2=(-1.0, 1.0), lines=2, detectors=2, method="czt")


def test_wrap_rows_adds_rows_that_alias():
    S = np.arange(5.0)[:, None] * np.ones((1, 2))
    out = F._wrap_rows(S, -2, 4)   # indices -2..2 -> bins 2, 3, 0, 1, 2
    assert_allclose(out[:, 0], [2.0, 3.0, 0.0 + 4.0, 1.0])


# ---------------------------------------------------------------------------- folding

#: float32 against float64 on the same input: the issue-independent target
#: "within float32 rounding" (complex64 spectra, FFTs of a few hundred points
#: and chirp phases rounded to float32 keep ~3e-7; 2e-6 leaves margin).
TOL32_VS_64 = 2e-6

_FOLD_LATTICES = [
    # (shape, alpha, theta, pitch, spacing): commensurate ones put many
    # components exactly on cell edges; generic ones divide nothing
    ((24, 24), 0, 60, 4.0, 4.0),
    ((32, 40), 90, 30, 2.0, 4.0),
    ((36, 20), 180, 120, 4.0, 2.0),
    ((24, 30), 270, 150, 2.0, 2.0),
    ((30, 24), 60, 30, 4.0, 1.5),      # scan along +y: r2 = (0, 3) is the axis-aligned vector
    ((31, 26), 0, 60, 2.7, 3.3),       # generic: pitch and line spacing divide nothing
    ((27, 33), 90, 75, 3.1, 2.9),
    ((29, 30), 0, 155, 2.3, 2.6),
    ((26, 31), 20, 60, 2.7, 3.3),      # rotated arrays
    ((31, 26), 137, 25, 2.2, 1.9),
    ((90, 97), 0, 60, 13.7, 11.9),     # a long pitch: ten fold orders, all exact classes
]


def _count_calls(monkeypatch, owner, name):
    """Wrap ``owner.name`` so that each call appends to the returned list (which path a run took)."""
    calls = []
    real = getattr(owner, name)

    def counting(*a, **k):
        calls.append(1)
        return real(*a, **k)

    monkeypatch.setattr(owner, name, counting)
    return calls


def _lattice_block(lattice, shape, seed, lines, detectors):
    """``(sensor, image, r1, r2, extent)`` of a block test: `extent` holds the block's two edge vectors."""
    s = _fold_sensor(*lattice)
    r1, r2 = s.lattice_vectors
    e = np.array([(detectors - 1) * np.asarray(r1), (lines - 1) * np.asarray(r2)])
    return s, np.random.default_rng(seed).normal(size=shape), r1, r2, e


def _fold_sensor(alpha, theta, pitch, spacing):
    vT = spacing / abs(np.sin(np.radians(theta)))
    return Sensor(pitch, 0.8 * pitch, 0.7 * pitch, 1.0, 0.75 * vT, vT, scan_angle=theta, array_angle=alpha)


@pytest.mark.parametrize("boundary", ["periodic", "reflect"])
@pytest.mark.parametrize("shape,alpha,theta,pitch,spacing", _FOLD_LATTICES)
def test_zone_fold_equals_the_nufft_fold(boundary, shape, alpha, theta, pitch, spacing):
    """The zone method (`AliasFold`, every lattice) against a type-1 NUFFT, float64."""
    s = _fold_sensor(alpha, theta, pitch, spacing)
    img = np.random.default_rng(11).normal(size=shape)
    spec = F.apply_transfer(F.half_spectrum(img, boundary=boundary), s, guard=False)
    kw = dict(origin=(1.3, 2.7), out_shape=shape)
    a = F.folded_grid_series(spec, s, method="zones", **kw)
    b = F.folded_grid_series(spec, s, method="nufft", **kw)
    assert _rel_rms(a, b) < TOL_NUFFT


def test_zone_fold_is_the_folded_direct_sum_on_edges():
    """A commensurate periodic case full of edge components, against the sum over fftfreq indices."""
    s = _fold_sensor(0, 90, 3.0, 3.0)
    img = np.random.default_rng(14).normal(size=(12, 18))
    H, W = img.shape
    spec = F.apply_transfer(F.half_spectrum(img), s, guard=False)
    r0 = np.array([0.7, 1.9])
    ky, kx = np.meshgrid(_fftfreq_index(H), _fftfreq_index(W), indexing="ij")
    wy, wx = ky.ravel() / H, kx.ravel() / W
    c = theory.transfer(s, wx, wy, guard=False) * np.fft.fft2(img).ravel() / (H * W)
    fx, fy = theory.fold(s, wx, wy)
    c = c * np.exp(2j * np.pi * ((wx - fx) * r0[0] + (wy - fy) * r0[1]))
    X, Y = np.meshgrid(np.arange(W), np.arange(H))
    ref = (np.exp(2j * np.pi * (np.outer(X.ravel(), fx) + np.outer(Y.ravel(), fy))) @ c).real.reshape(H, W)
    edges = np.count_nonzero(np.abs(np.abs(_frac_of(wx * 3.0)) - 0.5) < 1e-12)
    assert edges > 0
    assert _rel_rms(F.folded_grid_series(spec, s, origin=r0, out_shape=(H, W), method="zones"), ref) < TOL64


def _frac_of(x):
    return x - np.round(x)


@pytest.mark.parametrize("shape,alpha,theta,pitch,spacing", [_FOLD_LATTICES[5], _FOLD_LATTICES[8]])
@pytest.mark.parametrize("boundary", ["periodic", "reflect"])
def test_zone_fold_in_float32_is_within_float32_rounding_of_float64(boundary, shape, alpha, theta, pitch, spacing):
    """Complex64 throughout (the low-rank expansion of a rotated array at its float32 tolerance too)."""
    s = _fold_sensor(alpha, theta, pitch, spacing)
    img = np.random.default_rng(15).normal(size=shape)
    out = {}
    for dtype in (np.float64, np.float32):
        spec = F.apply_transfer(F.half_spectrum(img.astype(dtype), boundary=boundary), s, guard=False)
        out[dtype] = F.folded_grid_series(spec, s, origin=(0.4, 1.1), out_shape=shape, method="zones")
    assert out[np.float32].dtype == np.float32
    assert _rel_rms(out[np.float32], out[np.float64]) < TOL32_VS_64


#: The spread fold in complex128 at a 1e-12 kernel tolerance against the
#: exact zone fold: the kernel, its transform and the pruned transforms are
#: exact to the tolerance (the float32 runs test the float32 budget).
TOL_SPREAD64 = 1e-10


def _spread(spec, s, dtype, **kw):
    fold = SpreadFold(spec, s, dtype=dtype, **kw)
    step = 7                                      # several blocks of lines
    S = spec.coeffs
    for a0 in range(0, fold.nA, step):
        a1 = min(fold.nA, a0 + step)
        fold.add(np.ascontiguousarray(S[:, a0:a1].T) if fold.A == 0 else S[a0:a1])
    return fold.result()


@pytest.mark.parametrize("boundary", ["periodic", "reflect"])
@pytest.mark.parametrize("shape,alpha,theta,pitch,spacing", [_FOLD_LATTICES[8], _FOLD_LATTICES[9],
                                                             ((24, 36), 20, 60, 2.7, 3.3),
                                                             ((27, 33), 200, 110, 3.1, 2.3),
                                                             ((96, 110), 20, 75, 2.7, 3.3),
                                                             # arrays along an axis (float32 reflect
                                                             # and long pitches take the spread fold)
                                                             _FOLD_LATTICES[5], _FOLD_LATTICES[6],
                                                             _FOLD_LATTICES[4], _FOLD_LATTICES[10],
                                                             # pitches that divide the frame along
                                                             # the array: placed along A, not spread
                                                             _FOLD_LATTICES[0], _FOLD_LATTICES[1],
                                                             _FOLD_LATTICES[2]])
def test_spread_fold_is_the_zone_fold(boundary, shape, alpha, theta, pitch, spacing, monkeypatch):
    """`SpreadFold` against `AliasFold` (exact): complex128 at a tight kernel, complex64 at its own."""
    s = _fold_sensor(alpha, theta, pitch, spacing)
    img = np.random.default_rng(16).normal(size=shape)
    kw = dict(origin=(1.3, 2.7), out_shape=shape)
    spec = F.apply_transfer(F.half_spectrum(img, boundary=boundary), s, guard=False)
    exact = F.folded_grid_series(spec, s, method="zones", **kw)
    assert _rel_rms(_spread(spec, s, np.complex128, eps=1e-12, **kw), exact) < TOL_SPREAD64
    spec32 = F.apply_transfer(F.half_spectrum(img.astype(np.float32), boundary=boundary), s, guard=False)
    got = _spread(spec32, s, np.complex64, **kw)
    assert got.dtype == np.float32 and _rel_rms(got, exact) < TOL32_VS_64


@pytest.mark.parametrize(
    "alpha,theta,pitch,spacing,expected",
    [(0, 60, 4.0, 4.0 * np.sin(np.radians(60)), 1 + 4.0 * np.sin(np.radians(60)) / 1.0),
     (0, 60, 2.7, 3.3, 1 + 3.3),            # lines of constant kx: r1 has no y part, r2's is the spacing
     (0, 90, 4.0, 4.0, 1.0)],               # commensurate with the 24-row period: one transform per line
)
def test_zone_fold_transforms_per_line(alpha, theta, pitch, spacing, expected):
    """The count that picks the spread fold for an array along an axis: 1 + (|r1_B| + |r2_B|) / p."""
    from pushbroom.simulation._engine.folding import AliasFold, _Layout

    s = _fold_sensor(alpha, theta, pitch, spacing)
    layout = _Layout(-12, 25, 0, 13, (24, 24), 1.0)
    fold = AliasFold(layout, s, origin=(0.0, 0.0), out_shape=(24, 24), dtype=np.complex64, axis=0)
    assert fold.transforms_per_line == pytest.approx(expected, rel=1e-12)


@pytest.mark.parametrize("period", [24, 25, 27, 36])
def test_spread_kernel_transform_is_its_fourier_integral(period):
    """The deconvolution factors against a fine trapezoid sum of the kernel (outputs over the whole or half the period)."""
    from pushbroom.simulation._engine.spread_fold import _FineAxis

    for eps, n_out in itertools.product((1e-7, 1e-12), (period, period // 2)):
        fa = _FineAxis(period, 5, n_out, eps)
        assert fa.M >= 2 * n_out and fa.M == fa.sigma * period
        z = np.linspace(-fa.w / 2, fa.w / 2, 20001)
        nu = (np.arange(n_out) - fa.shift) / fa.M
        ref = np.trapezoid(fa.phi(z)[None, :] * np.cos(2 * np.pi * np.outer(nu, z)), z, axis=1)
        assert_allclose(fa.deconv, ref, rtol=1e-7)
        # at any points (the charge read from the cell grid): its table, against the quadrature itself
        nu = np.random.default_rng(period).uniform(-0.3, 0.3, 500)
        assert_allclose(fa.transform_at(nu), fa._ft(nu), rtol=0, atol=1e-8 * fa._ft(np.zeros(1))[0])


@pytest.mark.parametrize("dtype,tol", [(np.complex128, 1e-11), (np.complex64, 2e-6)])
@pytest.mark.parametrize("block_cols", [1, 4, 5, 100])
def test_streamed_sampler_is_the_whole_spectrum_nufft(block_cols, dtype, tol):
    """Column blocks of any size (a last partial one too) give the one-call NUFFT charge."""
    s = _fold_sensor(20, 75, 2.7, 3.3)
    img = np.random.default_rng(17).normal(size=(23, 26))
    spec = F.apply_transfer(F.half_spectrum(img), s, guard=False)
    S = spec.coeffs.astype(dtype)
    r1, r2 = s.lattice_vectors
    kw = dict(origin=(0.6, 1.7), r1=r1, r2=r2, lines=4, detectors=5)
    ref = F.sample_series(spec, method="nufft", **kw)
    smp = _sampling.StreamedSampler(ky0=spec.ky0, ny=S.shape[0], kx0=spec.kx0, period_shape=spec.period_shape,
                                    pixel_size=spec.pixel_size, block_cols=block_cols, dtype=dtype, **kw)
    for c0 in range(0, S.shape[1], 3):
        smp.add(S[:, c0 : c0 + 3])
    got = smp.result()
    assert got.dtype == _spectrum._real_dtype(dtype) and _rel_rms(got, ref) < tol


def test_a_rotated_array_expands_its_modulations_and_an_aligned_one_does_not():
    """The class count decides: a fold order per class along an axis, a class per zone rotated."""
    img = np.zeros((40, 44))
    spec = F.half_spectrum(img)
    aligned = F.AliasFold(spec, _fold_sensor(0, 60, 2.7, 3.3), origin=(0, 0), out_shape=img.shape, dtype=np.complex128)
    rotated = F.AliasFold(spec, _fold_sensor(20, 60, 2.7, 3.3), origin=(0, 0), out_shape=img.shape, dtype=np.complex128)
    assert not aligned.lowrank and rotated.lowrank
    assert len(rotated.keys) > 3 * len(aligned.keys)


def test_fold_method_errors():
    s = Sensor(3.0, 2.5, 2.0, 1.0, 2.0, 3.5, scan_angle=60, array_angle=20)
    spec = F.half_spectrum(np.ones((8, 8)))
    with pytest.raises(ValueError, match="method must be 'auto', 'zones' or 'nufft', got 'fast'"):
        F.folded_grid_series(spec, s, origin=(0, 0), out_shape=(8, 8), method="fast")
    fold = F.AliasFold(spec, s, origin=(0, 0), out_shape=(8, 8), dtype=np.complex128)
    with pytest.raises(ValueError, match="fed 0 of"):
        fold.result()
    with pytest.raises(ValueError, match="does not fit lines"):
        fold.add(np.zeros((2, 3), complex))


def _set_block_elements(monkeypatch, n):
    """Run with blocks of `n` entries: the run's resources, and the blocks of `apply_transfer`."""
    from pushbroom.simulation._engine import resources

    monkeypatch.setattr(resources, "_CURRENT",
                        resources.contextvars.ContextVar("test", default=resources.Resources(block_elements=n)))
    monkeypatch.setattr(_spectrum, "_APPLY_BLOCK", n)


def test_small_blocks_give_the_same_results(monkeypatch):
    """Every row/column-block loop (bounded memory) against one-block runs."""
    s = Sensor(4.0, 3.0, 3.0, 1.0, 3.0, 4.0 / np.sin(np.radians(60)), scan_angle=60)
    img = np.random.default_rng(12).normal(size=(24, 28))
    outs = []
    for block in (Resources().block_elements, 53):
        _set_block_elements(monkeypatch, block)
        res = []
        for boundary in ("periodic", "reflect"):
            spec = F.apply_transfer(F.half_spectrum(img, boundary=boundary), s, guard=False)
            r1, r2 = s.lattice_vectors
            res.append(F.sample_series(spec, origin=(1.0, 2.0), r1=r1, r2=r2, lines=4, detectors=5))
            res.append(F.folded_grid_series(spec, s, origin=(1.0, 2.0), out_shape=(24, 28), method="zones"))
            res.append(F.grid_series(spec, (24, 28)))
        outs.append(res)
    for a, b in zip(*outs):
        assert_allclose(a, b, rtol=0, atol=1e-12)


@pytest.mark.parametrize("dtype,tol", [(np.float64, 1e-12), (np.float32, 2e-5)])
@pytest.mark.parametrize("boundary", ["periodic", "reflect"])
@pytest.mark.parametrize(
    "alpha,theta,pitch,spacing",
    [(0, 60, 4.0, 4.0), (90, 30, 2.0, 4.0), (180, 120, 4.0, 2.0), (60, 30, 4.0, 1.5),
     (0, 60, 2.7, 3.3), (20, 75, 2.7, 3.3)],
)
def test_guard_off_run_equals_the_spectrum_run(alpha, theta, pitch, spacing, boundary, dtype, tol, monkeypatch):
    """The streamed run (several blocks) against the whole-spectrum evaluation, with and without restored."""
    _set_block_elements(monkeypatch, 211)      # several column blocks
    s = _fold_sensor(alpha, theta, pitch, spacing)
    img = np.random.default_rng(13).normal(size=(24, 36)).astype(dtype)
    r1, r2 = s.lattice_vectors
    kw = dict(origin=np.array([1.3, 2.7]), lines=3, detectors=4)
    q_run, rest_run = F.guard_off_run(img, s, boundary=boundary, pixel_size=1.0, **kw)
    q_only, none = F.guard_off_run(img, s, boundary=boundary, pixel_size=1.0, restored=False, **kw)
    spec = F.apply_transfer(F.half_spectrum(img, boundary=boundary), s, guard=False)
    q = F.sample_series(spec, r1=r1, r2=r2, **kw)
    rest = F.folded_grid_series(spec, s, origin=kw["origin"], out_shape=img.shape)
    assert q_run.dtype == dtype and rest_run.dtype == dtype and none is None
    assert _rel_rms(q_run, q) < tol and _rel_rms(rest_run, rest) < tol
    # the charge alone may take another path (a rotated array: NUFFTs from the half spectrum)
    assert q_only.dtype == dtype and _rel_rms(q_only, q) < tol


#: the charge alone of an array along an axis against the direct sum over
#: every fftfreq coefficient: float64 rounding; float32 within its rounding
#: (measured 2-4e-7 relative RMS).
CHARGE_ALIGNED_TOL = {np.float64: 1e-12, np.float32: 2e-6}


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
@pytest.mark.parametrize("boundary", ["periodic", "reflect"])
@pytest.mark.parametrize(
    "alpha,theta,pitch,spacing",
    [(0, 60, 2.7, 3.3), (90, 75, 2.3, 3.1), (180, 115, 2.9, 2.6), (270, 40, 3.0, 1.7), (0, 90, 3.0, 4.0)],
)
def test_charge_alone_of_an_aligned_array_is_the_direct_sum(alpha, theta, pitch, spacing, boundary, dtype,
                                                           monkeypatch):
    """`simulate(..., restored=False)`'s chirp-z charge, in several blocks, against the brute-force series.

    Odd frame sizes; pitch and line spacing divide neither the frame nor its
    reflect period (the last case: lines 4 px apart on a 28 px frame, so the
    first pass folds its modes).  Reflect: the direct sum of the mirrored
    image of twice the size.
    """
    _set_block_elements(monkeypatch, 300)
    s = _fold_sensor(alpha, theta, pitch, spacing)
    img = np.random.default_rng(31).normal(size=(28, 23)).astype(dtype)
    r1, r2 = s.lattice_vectors
    r0 = np.array([2.1, 1.4])
    lines, detectors = 4, 5
    q, none = F.guard_off_run(img, s, boundary=boundary, pixel_size=1.0, origin=r0, lines=lines,
                              detectors=detectors, restored=False)
    m = np.arange(detectors)[None, :]
    n = np.arange(lines)[:, None]
    x = r0[0] + m * r1[0] + n * r2[0]
    y = r0[1] + m * r1[1] + n * r2[1]
    ext = img.astype(float) if boundary == "periodic" else np.block(
        [[img, img[:, ::-1]], [img[::-1], img[::-1, ::-1]]]).astype(float)
    ref = _direct_series(ext, x, y, transfer=lambda wx, wy: theory.transfer(s, wx, wy, guard=False))
    assert none is None and q.dtype == dtype and q.shape == (lines, detectors)
    assert _rel_rms(q, ref) < CHARGE_ALIGNED_TOL[dtype]


class _SkewedBlur:
    """An extra factor with a complex transfer and no centre: a Gaussian blur displaced by a vector."""

    def __init__(self, sigma=0.6, shift=(0.4, -0.3)):
        self.sigma, self.shift = sigma, shift

    def transfer(self, wx, wy):
        wx, wy = np.asarray(wx, float), np.asarray(wy, float)
        g = np.exp(-2 * np.pi**2 * self.sigma**2 * (wx * wx + wy * wy))
        return g * np.exp(-2j * np.pi * (wx * self.shift[0] + wy * self.shift[1]))


def _skewed_sensor(alpha, theta, pitch, spacing):
    """`_fold_sensor` with `_SkewedBlur`: H complex beyond any centre's phase (no `real_kernel`)."""
    return dataclasses.replace(_fold_sensor(alpha, theta, pitch, spacing), factors=(_SkewedBlur(),))


@pytest.mark.parametrize("alpha,theta", [(20, 75), (160, 40), (200, 110), (300, 130)])
def test_reflect_charge_alone_of_a_rotated_array_reads_the_cell_grid(alpha, theta, monkeypatch):
    """float32, reflect, rotated, a kernel with a complex factor and no centre: the charge alone comes from
    the spread fold's cell grid (no NUFFT over the (2H - 1) x W box) and is the direct sum to float32
    rounding; a block reaching past the frame falls back to that NUFFT, as exact."""
    s = _skewed_sensor(alpha, theta, 2.7, 3.3)
    assert not _spectrum.real_kernel(s)
    img = np.random.default_rng(33).normal(size=(40, 37))
    r1, r2 = s.lattice_vectors
    lines, detectors = 3, 4
    box_nufft = _count_calls(monkeypatch, _guard_off, "charge_nufft")
    m = np.arange(detectors)[None, :]
    n = np.arange(lines)[:, None]
    ext = np.block([[img, img[:, ::-1]], [img[::-1], img[::-1, ::-1]]])
    corners = [m0 * np.asarray(r1) + n0 * np.asarray(r2) for m0 in (0, detectors - 1) for n0 in (0, lines - 1)]
    inside = np.array([18.0, 20.0]) - 0.5 * (np.min(corners, axis=0) + np.max(corners, axis=0))
    for r0, via_cell in ((inside, True), (np.array([-3.0, 1.0]), False)):
        box_nufft.clear()
        q, none = F.guard_off_run(img.astype(np.float32), s, boundary="reflect", pixel_size=1.0, origin=r0,
                                  lines=lines, detectors=detectors, restored=False)
        ref = _direct_series(ext, r0[0] + m * r1[0] + n * r2[0], r0[1] + m * r1[1] + n * r2[1],
                             transfer=lambda wx, wy: theory.transfer(s, wx, wy, guard=False))
        assert none is None and q.dtype == np.float32
        assert bool(box_nufft) is not via_cell
        assert _rel_rms(q, ref) < CHARGE_ALIGNED_TOL[np.float32]


def _optics(kind):
    from pushbroom.chain import TDI, Defocus, GaussianBlur

    return {"none": (), "blur": (GaussianBlur(sigma=0.7, sigma_cross=0.4, angle=30.0),),
            "defocus": (Defocus(distance=0.05, f_number=8.0),),
            "tdi": (TDI(stages=5, speed_mismatch=0.15, drift_angle=4.0), GaussianBlur(sigma=0.5))}[kind]


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
@pytest.mark.parametrize("shape,alpha,theta,pitch,spacing,optics,p,r0", [
    ((40, 37), 20, 75, 2.7, 3.3, "none", 1.0, (9.0, 6.0)),
    ((33, 38), 160, 40, 3.1, 2.3, "blur", 0.5, (-3.0, 1.0)),         # a block reaching past the frame
    ((31, 30), 200, 110, 2.7, 3.3, "defocus", 2.0, (70.0, 5.5)),     # and past its mirror image
    ((26, 29), 300, 130, 3.3, 2.7, "tdi", 1.0, (4.2, 12.9)),          # TDI's stages: a centre of their own
    ((27, 24), 20, 75, 2.7, 3.3, "none", 1.0, (6.0, 3.0)),
    ((3, 1), 20, 75, 2.7, 3.3, "none", 1.0, (0.3, 0.2)),              # one column: fewer columns than blocks
    ((1, 5), 160, 40, 3.1, 2.3, "blur", 1.0, (0.3, 0.2)),             # one row: one v
])
def test_reflect_charge_alone_of_a_point_symmetric_kernel_is_two_quarter_plane_nufft(
        shape, alpha, theta, pitch, spacing, optics, p, r0, dtype, monkeypatch):
    """Reflect, rotated, H real but for the smear's phase (apertures, smear, optics): the charge alone comes
    from `charge_mirrored` (no box NUFFT, no cell grid) and is the direct sum of the mirrored image; odd
    and even sides (the grids' halves in v), any pixel size and origin."""
    s = dataclasses.replace(_fold_sensor(alpha, theta, pitch, spacing), factors=_optics(optics))
    assert _spectrum.real_kernel(s)
    mirrored = _count_calls(monkeypatch, _guard_off, "charge_mirrored")
    others = [_count_calls(monkeypatch, _guard_off, "charge_nufft"), _count_calls(monkeypatch, SpreadFold, "sample")]
    img = np.random.default_rng(sum(shape)).normal(size=shape)
    r1, r2 = s.lattice_vectors
    lines, detectors = 3, 4
    q, none = F.guard_off_run(img.astype(dtype), s, boundary="reflect", pixel_size=p, origin=np.array(r0),
                              lines=lines, detectors=detectors, restored=False)
    m = np.arange(detectors)[None, :]
    n = np.arange(lines)[:, None]
    ext = np.block([[img, img[:, ::-1]], [img[::-1], img[::-1, ::-1]]])
    ref = _direct_series(ext, r0[0] + m * r1[0] + n * r2[0], r0[1] + m * r1[1] + n * r2[1], p=p,
                         transfer=lambda wx, wy: theory.transfer(s, wx, wy, guard=False))
    assert none is None and q.dtype == dtype and q.shape == (lines, detectors)
    assert mirrored and not any(others)
    assert _rel_rms(q, ref) < CHARGE_ALIGNED_TOL[dtype]


@pytest.mark.parametrize("blocks,weight_block", [(1, 60), (2, 1 << 17), (3, 60)])
def test_mirrored_charge_is_the_same_in_any_number_of_column_blocks(blocks, weight_block, monkeypatch):
    """The grids' NUFFTs in column blocks (each block's mode offset a phase per point) and the weighting in
    blocks of rows shared among threads change nothing."""
    s = _fold_sensor(20, 75, 2.7, 3.3)
    img = np.random.default_rng(8).normal(size=(24, 41))
    kw = dict(pixel_size=1.0, origin=np.array([5.0, 4.0]), lines=3, detectors=5)
    monkeypatch.setattr(_guard_off, "_MIRRORED_BLOCKS", 1)
    one = _guard_off.charge_mirrored(img, s, **kw)
    monkeypatch.setattr(_guard_off, "_MIRRORED_BLOCKS", blocks)
    monkeypatch.setattr(_guard_off, "_WEIGHT_BLOCK", weight_block)      # 2 rows of 24 per block
    assert_allclose(_guard_off.charge_mirrored(img, s, **kw), one, rtol=0, atol=1e-12 * np.abs(one).max())


def test_real_kernel_holds_for_optics_and_tdi_not_for_a_complex_factor_without_centre():
    base = _fold_sensor(20, 75, 2.7, 3.3)
    assert _spectrum.real_kernel(base)
    assert_allclose(_spectrum.kernel_centre(base), 0.5 * np.asarray(base.smear_vector), rtol=0, atol=0)
    assert all(_spectrum.real_kernel(dataclasses.replace(base, factors=_optics(k))) for k in ("blur", "defocus", "tdi"))
    assert not _spectrum.real_kernel(_skewed_sensor(20, 75, 2.7, 3.3))
    # TDI's centre: the middle of its N stages, which sit at 0, -delta, ..., -(N - 1) delta
    tdi = dataclasses.replace(base, factors=_optics("tdi")).factors[0]
    assert_allclose(_spectrum.kernel_centre(dataclasses.replace(base, factors=(tdi,))),
                    0.5 * np.asarray(base.smear_vector) + 2.0 * np.asarray(tdi.slip), rtol=1e-15)


def test_tdi_transfer_is_its_centre_phase_times_its_even_part():
    from pushbroom.chain import TDI

    t = TDI(stages=7, speed_mismatch=0.08, drift_angle=-3.0, line_step=(0.4, 3.1))
    rng = np.random.default_rng(4)
    wx, wy = rng.uniform(-0.5, 0.5, 200), rng.uniform(-0.5, 0.5, 200)
    wx[:2], wy[:2] = 0.0, 0.0
    u = wx * t.slip[0] + wy * t.slip[1]
    direct = np.mean([np.exp(-2j * np.pi * k * u) for k in range(7)], axis=0)
    even = t.even_transfer(wx, wy)
    assert even.dtype == np.float64
    assert_allclose(np.exp(-2j * np.pi * (wx * t.centre[0] + wy * t.centre[1])) * even, direct, rtol=0, atol=1e-13)
    assert_allclose(t.transfer(wx, wy), direct, rtol=0, atol=1e-13)


@pytest.mark.parametrize("boundary", ["periodic", "reflect"])
@pytest.mark.parametrize("H", [2, 3, 6, 7, 24, 25])
def test_guard_off_rows_gathered_by_slices_are_the_indexed_rows(H, boundary):
    """The slice runs that gather the transform's rows (ky mod H, or |ky|) pick exactly those rows."""
    s = Sensor(2.0, 1.5, 1.5, 1.0, 1.5, 2.0, scan_angle=60)
    coef = _guard_off._Coefficients(np.random.default_rng(H).normal(size=(H, 9)), s, boundary, 1.0, 0)
    got = np.concatenate([coef.src[:, a:b:st] for a, b, st in coef.row_runs], axis=1)
    assert_allclose(got, coef.src[:, coef.rows], rtol=0, atol=0)


#: complex64 phase tables: two float32 roundings of a reduced angle (~4e-7 rad each).
TOL_PHASE32 = 2e-6


@pytest.mark.parametrize("dtype,tol", [(np.complex128, 1e-12), (np.complex64, TOL_PHASE32)])
@pytest.mark.parametrize("n0", [0, 37])
def test_line_phases_from_two_tables_are_the_exponentials(dtype, tol, n0):
    G = np.ones((101, 23), dtype)
    k = np.arange(-7, 16)
    _sampling.multiply_line_phases(G, 0.1234567891, k, n0=n0)
    ref = np.exp(2j * np.pi * np.outer((n0 + np.arange(101)) * 0.1234567891, k))
    assert G.dtype == dtype
    assert np.abs(G - ref).max() < tol


@pytest.mark.parametrize("n", [1, 2, 1000, 1025, 3230, 5278, 9372, 12001])
def test_chirp_z_lengths_are_short_products_of_2_3_5_7(n):
    L = _sampling._fast_len(n)
    m = L
    while m % 2 == 0:
        m //= 2
    assert L >= n and m in _sampling._ODD_PARTS
    # no admissible length lies between n and L
    assert not any(n <= odd * 2**e < L for odd in _sampling._ODD_PARTS for e in range(40))


@pytest.mark.parametrize("alpha,theta,pitch,spacing", [(180, 120, 4.0, 2.0), (160, 60, 2.7, 3.3),
                                                        (200, 110, 3.1, 2.3), (0, 60, 2.7, 3.3),
                                                        (90, 75, 3.1, 2.3), (270, 130, 2.7, 3.3)])
def test_reflect_charge_read_from_the_cell_grid_is_the_direct_sum(alpha, theta, pitch, spacing, monkeypatch):
    """float32, reflect, restored: the charge read from the spread fold's grid, for blocks inside the frame
    (every lattice vector's sign; the origin is put where the block fits, as `simulate` does); by chirp-z
    passes when the array lies along an axis (x or y), by a NUFFT otherwise."""
    chirp = _count_calls(monkeypatch, SpreadFold, "_sample_aligned")
    shape, lines, detectors = (48, 56), 4, 5
    s, img, r1, r2, e = _lattice_block((alpha, theta, pitch, spacing), shape, 19, lines, detectors)
    lo = np.minimum(e, 0).sum(0)
    origin = np.array([shape[1], shape[0]]) / 2.0 - (lo + np.maximum(e, 0).sum(0)) / 2.0   # centred block
    kw = dict(origin=origin, lines=lines, detectors=detectors)
    q32, rest = F.guard_off_run(img.astype(np.float32), s, boundary="reflect", pixel_size=1.0, **kw)
    spec = F.apply_transfer(F.half_spectrum(img, boundary="reflect"), s, guard=False)
    assert rest is not None and _rel_rms(q32, F.sample_series(spec, r1=r1, r2=r2, **kw)) < TOL32_VS_64
    assert bool(chirp) is (alpha % 90 == 0)


#: In-place FFTs against scipy.fft: both are pocketfft-family transforms, so they agree to a few
#: roundings of the dtype (relative to the largest output).
FFT_AGREE_TOL = {np.complex128: 1e-13, np.complex64: 1e-5}


@pytest.mark.parametrize("dtype", [np.complex128, np.complex64])
@pytest.mark.parametrize("axis", [0, 1, -1])
@pytest.mark.parametrize("transposed", [False, True])
def test_in_place_ffts_are_scipys_and_write_into_their_input(dtype, axis, transposed):
    import scipy.fft as sfft

    from pushbroom.simulation._engine import fft as _fft

    rng = np.random.default_rng(5)
    base = (rng.normal(size=(37, 300)) + 1j * rng.normal(size=(37, 300))).astype(dtype)
    for name, got_fn, ref_fn in (
        ("fft", lambda a: _fft.fft(a, axis=axis), lambda a: sfft.fft(a, axis=axis)),
        ("ifft", lambda a: _fft.ifft(a, axis=axis), lambda a: sfft.ifft(a, axis=axis)),
        ("ifft forward", lambda a: _fft.ifft(a, axis=axis, norm="forward"),
         lambda a: sfft.ifft(a, axis=axis, norm="forward")),
    ):
        a = base.T.copy().T if transposed else base.copy()     # a strided (Fortran-order) array too
        ref = ref_fn(a.copy())
        out = got_fn(a)
        assert out is a, name
        assert out.dtype == dtype
        assert np.abs(out - ref).max() < FFT_AGREE_TOL[dtype] * np.abs(ref).max(), name


def test_in_place_fft_refuses_what_it_cannot_overwrite():
    from pushbroom.simulation._engine import fft as _fft

    with pytest.raises(TypeError, match="float64"):
        _fft.fft(np.zeros((4, 4)))
    ro = np.zeros((4, 4), np.complex64)
    ro.setflags(write=False)
    with pytest.raises(TypeError, match="writable"):
        _fft.ifft(ro)
    with pytest.raises(ValueError, match="norm"):
        _fft.ifft(np.zeros(4, np.complex64), norm="ortho")


@pytest.mark.parametrize("boundary", ["periodic", "reflect"])
@pytest.mark.parametrize("alpha,theta,pitch,spacing,from_buffers", [
    (0, 60, 4.0, 3.3, True), (180, 125, 4.0, 2.9, True), (90, 75, 4.0, 3.1, True), (270, 130, 4.0, 3.4, True),
    (0, 70, 3.7, 3.2, True), (90, 110, 5.0, 2.9, True),     # pitches that do not divide the frame: 5 classes
    (270, 40, 4.0, 2.6, False)])
def test_zone_fold_charge_read_from_its_buffers_is_the_direct_sum(alpha, theta, pitch, spacing, from_buffers,
                                                                  boundary, monkeypatch):
    """float32, an array along x or y, the zone fold: the charge is read from the fold's pass-2 buffers
    (interpolated to the lines, summed at the detectors, each class with its sub-bin modulation) and is the
    float64 series to float32 rounding; the restored image, made from buffers with a margin, too.  A cell
    reaching 0.34 cycles per pixel along the lines (scan 40 deg, lines 2.6 px apart) takes the chirp-z."""
    # the zone fold, whatever simulate would pick for these small frames
    monkeypatch.setattr(_plan, "spread_takes_over", lambda fold, boundary: False)
    read = _count_calls(monkeypatch, _folding.AliasFold, "sample")
    lines, detectors = 6, 7
    s, img, r1, r2, e = _lattice_block((alpha, theta, pitch, spacing), (52, 48), 23, lines, detectors)
    # the block from one corner of the frame: its first and last lines need the buffers' margins
    origin = -np.minimum(e, 0).sum(0) + 0.3
    kw = dict(origin=origin, lines=lines, detectors=detectors)
    q32, rest32 = F.guard_off_run(img.astype(np.float32), s, boundary=boundary, pixel_size=1.0, **kw)
    assert bool(read) is from_buffers
    q64, rest64 = F.guard_off_run(img, s, boundary=boundary, pixel_size=1.0, **kw)
    spec = F.apply_transfer(F.half_spectrum(img, boundary=boundary), s, guard=False)
    assert q32.dtype == np.float32 and rest32.dtype == np.float32
    assert _rel_rms(q32, F.sample_series(spec, r1=r1, r2=r2, **kw)) < TOL32_VS_64
    assert _rel_rms(rest32, rest64) < TOL32_VS_64


@pytest.mark.parametrize("band", [0.05, 0.125, 0.2165, 0.3])
def test_interpolation_filters_move_a_band_limited_series_exactly(band):
    """The filters of the buffers' read: a random series of the band, moved by any fraction of a sample."""
    taps = _interpolation.interpolation_taps(band)
    assert taps is not None and taps <= _interpolation.INTERPOLATION_MAX_TAPS
    rng = np.random.default_rng(4)
    f = rng.uniform(-band, band, 200)
    a = rng.normal(size=200) + 1j * rng.normal(size=200)
    n = np.arange(taps) - (taps // 2 - 1)
    t = rng.uniform(0.0, 1.0, 50)
    h = _interpolation.interpolation_weights(t, band, taps)
    got = np.exp(2j * np.pi * np.outer(n, f)) @ a          # x(n), then weighted for each t
    got = h @ got
    ref = np.exp(2j * np.pi * np.outer(t, f)) @ a
    assert np.abs(got - ref).max() < _interpolation.INTERPOLATION_TOL * np.abs(a).sum()


def test_interpolation_refuses_a_band_near_nyquist():
    """A cell reaching 0.45 cycles per pixel along B needs more taps than allowed: the chirp-z is used."""
    assert _interpolation.interpolation_taps(0.45) is None
    assert _interpolation.interpolation_taps(0.5) is None


@pytest.mark.parametrize("periodic", [True, False])
@pytest.mark.parametrize("alpha", [0, 90, 20])
def test_weighting_with_the_factors_along_ky_kept_is_the_weighting_without(periodic, alpha):
    """`separable_factors`'s cache (H's factors along ky made once for the lines of one transform): the
    blocks weighted with it are the blocks weighted from scratch, also when the rows change between calls."""
    s = Sensor(4.0, 3.6, 3.2, 1.0, 3.2, 4.0, scan_angle=60, array_angle=alpha)
    H, W = 24, 30
    rng = np.random.default_rng(8)
    cache = {}
    for ky in (np.arange(-11, 12), np.arange(-11, 12), np.arange(0, 23)):
        for kx in (np.arange(0, 5), np.arange(5, 16)):
            raw = rng.normal(size=(kx.size, ky.size)).astype(np.float32)
            if periodic:
                raw = (raw + 1j * rng.normal(size=raw.shape)).astype(np.complex64)
            kw = dict(shape=(H, W), periodic=periodic, sensor=s, period=(H, W) if periodic else (2 * H, 2 * W),
                      pixel_size=1.0, dtype=np.complex64)
            ref = _guard_off.weighted_block(raw.copy(), True, ky, kx, **kw)
            got = _guard_off.weighted_block(raw.copy(), True, ky, kx, cache=cache, **kw)
            assert np.abs(got - ref).max() <= 1e-6 * np.abs(ref).max()


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_real_transforms_from_a_transposed_view_are_scipys(dtype):
    """`_fft.rfft` and `_fft.dct2` on a transposed (strided) image: scipy.fft's values, C-contiguous."""
    import scipy.fft as sfft

    from pushbroom.simulation._engine import fft as _fft

    img = np.random.default_rng(6).normal(size=(37, 50)).astype(dtype)
    tol = FFT_AGREE_TOL[np.complex128 if dtype == np.float64 else np.complex64]
    got, ref = _fft.rfft(img.T, axis=0), sfft.rfft(img.T, axis=0)
    assert got.flags.c_contiguous and got.shape == ref.shape and got.dtype == ref.dtype
    assert np.abs(got - ref).max() < tol * np.abs(ref).max()
    got, ref = _fft.dct2(img.T, axis=0), sfft.dct(img.T, type=2, axis=0)
    assert got.flags.c_contiguous and got.dtype == dtype
    assert np.abs(got - ref).max() < tol * np.abs(ref).max()
    again = _fft.dct2(got, axis=1, out=got)
    ref2 = sfft.dct(ref, type=2, axis=1)
    assert again is got
    assert np.abs(got - ref2).max() < tol * np.abs(ref2).max()
    with pytest.raises(TypeError, match="complex64"):
        _fft.rfft(np.zeros(4, np.complex64))


@pytest.mark.parametrize("boundary", ["periodic", "reflect"])
@pytest.mark.parametrize("index,exact", [(0, True), (1, True), (2, True), (4, True), (5, False), (6, False),
                                         (8, False), (10, False)])
def test_spread_fold_places_zones_along_A_when_they_move_by_whole_bins(index, exact, boundary):
    """No kernel along A exactly when every zone moves by whole bins along it (a lattice vector along A
    whose pitch divides the period); then nothing is divided out along A either."""
    shape, alpha, theta, pitch, spacing = _FOLD_LATTICES[index]
    s = _fold_sensor(alpha, theta, pitch, spacing)
    fold = SpreadFold(F.half_spectrum(np.zeros(shape), boundary=boundary), s, origin=(1.3, 2.7), out_shape=shape,
                      dtype=np.complex64)
    assert fold.fa.exact is exact
    if exact:
        assert fold.fa.w == 0 and np.all(fold.fa.deconv == 1.0) and np.all(fold.fa.transform_at([0.1, -0.3]) == 1.0)


def test_single_threaded_transforms_hold_in_their_thread_only():
    """`_fft.single_threaded` (a caller that shares blocks among the cores itself) sets one thread for
    large transforms in the calling thread, for the block only, and not in other threads."""
    import threading

    from pushbroom.simulation._engine import fft as _fft

    big = 1 << 20
    cores = _fft.usable_cores()
    seen = []
    with _fft.single_threaded():
        assert _fft.threads(big) == 1
        other = threading.Thread(target=lambda: seen.append(_fft.threads(big)))
        other.start()
        other.join()
        with _fft.single_threaded():
            assert _fft.threads(big) == 1
        assert _fft.threads(big) == 1
    assert seen == [cores] and _fft.threads(big) == cores


def test_transforms_take_the_runs_thread_count():
    """A run's ``Resources.workers`` sets the threads of every large transform (ducc0 and the NUFFT),
    as it does those of scipy.fft."""
    from pushbroom.simulation._engine import fft as _fft
    from pushbroom.simulation._engine import nufft
    from pushbroom.simulation._engine.resources import Resources, use

    big, cores = 1 << 20, _fft.usable_cores()
    with use(Resources(workers=1)):
        assert _fft.threads(big) == 1 and nufft._threads(big) == 1
    with use(Resources(workers=cores + 3)):         # never more than the usable cores
        assert _fft.threads(big) == cores
    assert _fft.threads(big) == cores and _fft.threads(1 << 10) == 1     # default: every core; small: one


def test_on_cores_keeps_order_runs_items_single_threaded_and_stops_at_an_error():
    import threading

    from pushbroom.simulation._engine import fft as _fft

    big = 1 << 20
    caller = threading.get_ident()
    assert _fft.on_cores(lambda x: (x * x, _fft.threads(big), threading.get_ident() == caller), [7]) \
        == [(49, _fft.usable_cores(), True)]                 # one item: here, every core for its transforms
    got = _fft.on_cores(lambda x: (x * x, _fft.threads(big)), range(40))
    assert got == [(x * x, 1) for x in range(40)]
    started = []

    def fails(x):
        started.append(x)
        if x == 3:
            raise KeyboardInterrupt("stop")
        threading.Event().wait(0.01)
        return x

    with pytest.raises(KeyboardInterrupt, match="stop"):
        _fft.on_cores(fails, range(500))
    assert 3 in started and len(started) < 500              # the items not yet started were cancelled
