"""simulate / reconstruct: exactness against direct sums, physics, validation."""

import itertools
import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

import pushbroom
from pushbroom import Sensor, reconstruct, simulate, theory
from pushbroom.simulator import SimulationResult, default_block, max_pixel_size

#: The issue's exactness targets (relative RMS against the direct DFT sum).
TOL64 = 1e-9
TOL32 = 1e-5
#: Flat fields, means, linearity: pure rounding of FFTs of size < 1e4.
ROUND64 = 1e-11
ROUND32 = 2e-5
#: The commensurate periodic reconstruction must match `restored` to 1e-8.
TOL_RECON = 1e-8

SCAN_ANGLES = (30, 45, 60, 75, 90, 120, 150)
ARRAY_ANGLES = (0, 20, 90, 137)


def _fftfreq_index(n):
    return np.r_[0 : (n + 1) // 2, -(n // 2) : 0].astype(float)


def _modes(img, s, guard, p=1.0):
    """(c_k, wx, wy): (1/HW) H(w_k) F_k over numpy fftfreq indices."""
    H, W = img.shape
    Fk = np.fft.fft2(img)
    wy = np.broadcast_to(_fftfreq_index(H)[:, None] / (H * p), Fk.shape).ravel()
    wx = np.broadcast_to(_fftfreq_index(W)[None, :] / (W * p), Fk.shape).ravel()
    return theory.transfer(s, wx, wy, guard=guard) * Fk.ravel() / (H * W), wx, wy


def _series(c, wx, wy, pts):
    pts = np.asarray(pts).reshape(-1, 2)
    return (np.exp(2j * np.pi * (np.outer(pts[:, 0], wx) + np.outer(pts[:, 1], wy))) @ c).real


def _grid(H, W, p=1.0):
    X, Y = np.meshgrid(np.arange(W) * p, np.arange(H) * p)
    return np.stack([X.ravel(), Y.ravel()], -1)


def _rel_rms(a, b):
    a = np.asarray(a, dtype=float)
    return float(np.sqrt(np.mean((a - b) ** 2) / np.mean(np.asarray(b) ** 2)))


def _sensor(theta, alpha, pitch=3.0, spacing=3.0):
    """a < c, b, v tau and vT chosen so that no factor is trivial."""
    vT = spacing / abs(math.sin(math.radians(theta)))
    return Sensor(pitch, 0.8 * pitch, 0.7 * pitch, 1.0, 0.75 * vT, vT, scan_angle=theta, array_angle=alpha)


def _symmetric_extension(img):
    return np.block([[img, img[:, ::-1]], [img[::-1], img[::-1, ::-1]]])


# ---------------------------------------------------------------------------- exactness

_CASES = list(itertools.product(SCAN_ANGLES, ARRAY_ANGLES))
_SHAPES = [(24, 26), (25, 23), (24, 24), (21, 28)]
_ORIGINS = [None, (1.25, 2.5), (0.0, 0.0), (2.9, 0.4)]


@pytest.mark.parametrize("guard", [True, False])
@pytest.mark.parametrize("theta,alpha", _CASES)
def test_periodic_charge_is_the_direct_dft_sum(theta, alpha, guard):
    k = _CASES.index((theta, alpha))
    H, W = _SHAPES[k % 4]
    origin = _ORIGINS[(k // 4) % 4]
    img = np.random.default_rng(k).normal(size=(H, W))
    s = _sensor(theta, alpha)
    kw = {} if origin is None else dict(origin=origin, lines=3, detectors=4)
    r = simulate(img, s, guard=guard, boundary="periodic", **kw)
    ref = _series(*_modes(img, s, guard), r.positions).reshape(r.charge.shape)
    assert _rel_rms(r.charge, ref) < TOL64
    assert r.charge.dtype == np.float64


#: float32 against float64 on the same input: complex64 spectra and float32
#: chirp phases keep ~3e-7 relative RMS on these sizes; 2e-6 is the target.
TOL32_VS_64 = 2e-6

#: Generic lattices: pitch and line spacing divide neither the frame nor its
#: period, scan angles across 25-155 deg, arrays along x, along y and rotated.
#: (A steep scan needs a longer pitch: its cell reaches far along the array.)
_GENERIC = [(25, 0, 5.3, 3.3), (60, 0, 2.7, 3.3), (75, 90, 2.7, 3.3), (155, 0, 5.3, 3.3),
            (60, 20, 2.7, 3.3), (120, 137, 3.3, 2.7), (25, 290, 3.3, 2.7)]


@pytest.mark.parametrize("restored", [True, False])
@pytest.mark.parametrize("boundary", ["periodic", "reflect"])
@pytest.mark.parametrize("theta,alpha,pitch,spacing", _GENERIC)
def test_guard_off_on_generic_lattices_is_the_direct_sum(theta, alpha, pitch, spacing, boundary, restored):
    """Charge and aliased restored image against the folded fftfreq sums, float64 and float32."""
    img = np.random.default_rng(int(theta + alpha)).normal(size=(23, 26))
    s = _sensor(theta, alpha, pitch=pitch, spacing=spacing)
    r = simulate(img, s, guard=False, boundary=boundary, restored=restored)
    r32 = simulate(img.astype(np.float32), s, guard=False, boundary=boundary, restored=restored)
    ext = img if boundary == "periodic" else _symmetric_extension(img)
    ref_q = _series(*_modes(ext, s, False), r.positions).reshape(r.charge.shape)
    assert _rel_rms(r.charge, ref_q) < TOL64
    assert r32.charge.dtype == np.float32 and _rel_rms(r32.charge, r.charge) < TOL32_VS_64
    if not restored:
        assert r.restored is None and r32.restored is None
        return
    ref_r = TestRestored.reference(ext, s, False, r.origin)[: img.shape[0], : img.shape[1]]
    assert _rel_rms(r.restored, ref_r) < TOL64
    assert r32.restored.dtype == np.float32 and _rel_rms(r32.restored, r.restored) < TOL32_VS_64


@pytest.mark.parametrize("theta,alpha,guard", [(30, 0, False), (60, 20, True), (150, 137, False), (75, 90, True)])
def test_float32_charge_and_restored_are_float32_and_exact(theta, alpha, guard):
    img = np.random.default_rng(1).normal(size=(24, 27)).astype(np.float32)
    s = _sensor(theta, alpha)
    r = simulate(img, s, guard=guard, boundary="periodic")
    assert r.charge.dtype == np.float32 and r.restored.dtype == np.float32
    c, wx, wy = _modes(img.astype(float), s, guard)
    assert _rel_rms(r.charge, _series(c, wx, wy, r.positions).reshape(r.charge.shape)) < TOL32
    ref = TestRestored.reference(img.astype(float), s, guard, r.origin)
    assert _rel_rms(r.restored, ref) < TOL32


@pytest.mark.parametrize("theta,alpha,guard", [(60, 0, True), (45, 137, False), (120, 90, False), (90, 20, True)])
def test_reflect_is_the_periodic_simulation_of_the_symmetric_extension(theta, alpha, guard):
    img = np.random.default_rng(2).normal(size=(13, 16))
    s = _sensor(theta, alpha, pitch=2.5, spacing=2.5)
    r = simulate(img, s, guard=guard)
    assert r.boundary == "reflect" and r.period_shape == (26, 32)
    ext = _symmetric_extension(img)
    c, wx, wy = _modes(ext, s, guard)
    assert _rel_rms(r.charge, _series(c, wx, wy, r.positions).reshape(r.charge.shape)) < TOL64
    ref = TestRestored.reference(ext, s, guard, r.origin)[:13, :16]
    assert _rel_rms(r.restored, ref) < TOL64


class TestRestored:
    @staticmethod
    def reference(img, s, guard, r0):
        """Guard on: the series of G H F on the grid.  Off: folded components, phase at r0."""
        H, W = img.shape
        c, wx, wy = _modes(img, s, guard)
        if guard:
            return _series(c, wx, wy, _grid(H, W)).reshape(H, W)
        fx, fy = theory.fold(s, wx, wy)
        c = c * np.exp(2j * np.pi * ((wx - fx) * r0[0] + (wy - fy) * r0[1]))
        return _series(c, fx, fy, _grid(H, W)).reshape(H, W)

    @pytest.mark.parametrize("shape", [(24, 30), (25, 27)])
    @pytest.mark.parametrize("theta,alpha", [(60, 0), (30, 20), (120, 90), (150, 137)])
    def test_guard_on_is_eq14_irfft2(self, shape, theta, alpha):
        img = np.random.default_rng(3).normal(size=shape)
        s = _sensor(theta, alpha)
        r = simulate(img, s, boundary="periodic")
        H, W = shape
        wy = np.fft.fftfreq(H)[:, None]
        wx = np.fft.rfftfreq(W)[None, :]
        ref = np.fft.irfft2(theory.transfer(s, wx, wy, guard=True) * np.fft.rfft2(img), s=shape)
        assert _rel_rms(r.restored, ref) < TOL64

    @pytest.mark.parametrize("shape", [(24, 30), (25, 27), (24, 24)])
    @pytest.mark.parametrize("theta,alpha", [(60, 0), (45, 20), (120, 90), (90, 137), (30, 0)])
    def test_guard_off_is_the_folded_series(self, shape, theta, alpha):
        """Shapes and sensors where some components sit exactly on a cell edge."""
        img = np.random.default_rng(4).normal(size=shape)
        s = _sensor(theta, alpha)
        r = simulate(img, s, guard=False, boundary="periodic", origin=(1.3, 2.1), lines=3, detectors=3)
        assert _rel_rms(r.restored, self.reference(img, s, False, r.origin)) < TOL64

    @pytest.mark.parametrize("theta,alpha", [(60, 0), (45, 20), (150, 137)])
    def test_guard_off_restored_read_at_the_lattice_is_the_charge(self, theta, alpha):
        img = np.random.default_rng(5).normal(size=(22, 25))
        s = _sensor(theta, alpha)
        r = simulate(img, s, guard=False, boundary="periodic")
        c, wx, wy = _modes(img, s, False)
        fx, fy = theory.fold(s, wx, wy)
        r0 = r.origin
        c = c * np.exp(2j * np.pi * ((wx - fx) * r0[0] + (wy - fy) * r0[1]))
        at_lattice = _series(c, fx, fy, r.positions).reshape(r.charge.shape)
        assert _rel_rms(at_lattice, r.charge) < TOL64

    def test_guard_off_depends_on_where_the_lattice_sits(self):
        img = np.random.default_rng(6).normal(size=(24, 24))
        s = _sensor(60, 0)
        a = simulate(img, s, guard=False, boundary="periodic", origin=(0.0, 0.0), lines=3, detectors=3)
        b = simulate(img, s, guard=False, boundary="periodic", origin=(1.0, 0.0), lines=3, detectors=3)
        assert _rel_rms(a.restored, b.restored) > 0.01
        g = simulate(img, s, guard=True, boundary="periodic", origin=(0.0, 0.0), lines=3, detectors=3)
        h = simulate(img, s, guard=True, boundary="periodic", origin=(1.0, 0.0), lines=3, detectors=3)
        assert_allclose(g.restored, h.restored, atol=1e-12)


# ---------------------------------------------------------------------------- physics

@pytest.mark.parametrize("guard", [True, False])
@pytest.mark.parametrize("boundary", ["periodic", "reflect"])
@pytest.mark.parametrize("dtype,tol", [(np.float64, ROUND64), (np.float32, ROUND32)])
def test_flat_field_gives_L_everywhere(guard, boundary, dtype, tol):
    L = 37.5
    s = _sensor(60, 20)
    r = simulate(np.full((20, 23), L, dtype), s, guard=guard, boundary=boundary)
    assert_allclose(r.charge, L, rtol=tol)
    assert_allclose(r.restored, L, rtol=tol)


def test_point_source_response_is_centred_half_a_smear_ahead():
    """docs/theory.md sec. 2: the sample at r_mn sees the scene centred at r_mn - v tau/2.

    A Gaussian spot (band-limited to ~1e-19) on a fine grid, a dense lattice,
    no guard: the charge-weighted centroid of the positions is r_s + v tau/2.
    """
    p = 0.25
    H = W = 128
    rs = np.array([15.3, 16.7])
    X, Y = np.meshgrid(np.arange(W) * p, np.arange(H) * p)
    sigma = 1.5
    img = np.exp(-((X - rs[0]) ** 2 + (Y - rs[1]) ** 2) / (2 * sigma**2))
    T = 1.0 / math.sin(math.radians(60))     # line spacing 1: a dense lattice, full duty cycle
    s = Sensor(1.0, 1.0, 1.0, 1.0, T, T, scan_angle=60, array_angle=20)
    r = simulate(img, s, pixel_size=p, guard=False, boundary="periodic")
    w = r.charge.ravel()
    centroid = (r.positions.reshape(-1, 2) * w[:, None]).sum(0) / w.sum()
    expected = rs + s.smear_vector / 2
    assert np.linalg.norm(s.smear_vector) > 0.9     # the shift is a good part of a sample
    assert_allclose(centroid, expected, atol=1e-6)


def test_mean_is_preserved():
    """Guard on, a lattice that tiles the period: both outputs keep the mean."""
    img = np.random.default_rng(7).uniform(0, 10, size=(64, 64))
    s = Sensor(4.0, 4.0, 3.0, 1.0, 3.0, 4.0)
    r = simulate(img, s, boundary="periodic", origin=(0.0, 0.0))
    assert (r.lines, r.detectors) == (16, 16)
    assert_allclose(r.charge.mean(), img.mean(), rtol=ROUND64)
    assert_allclose(r.restored.mean(), img.mean(), rtol=ROUND64)
    for guard in (True, False):
        q = simulate(img, _sensor(60, 137), boundary="periodic", guard=guard)
        if guard:
            assert_allclose(q.restored.mean(), img.mean(), rtol=ROUND64)


@pytest.mark.parametrize("guard", [True, False])
def test_linearity(guard):
    rng = np.random.default_rng(8)
    a, b = rng.normal(size=(2, 20, 22))
    s = _sensor(45, 20)
    ra, rb = simulate(a, s, guard=guard), simulate(b, s, guard=guard)
    rc = simulate(2.0 * a - 3.0 * b, s, guard=guard)
    assert_allclose(rc.charge, 2.0 * ra.charge - 3.0 * rb.charge, atol=1e-11)
    assert_allclose(rc.restored, 2.0 * ra.restored - 3.0 * rb.restored, atol=1e-11)


@pytest.mark.parametrize("guard", [True, False])
def test_bands_equal_separate_runs(guard):
    img = np.random.default_rng(9).normal(size=(18, 21, 3))
    s = _sensor(75, 0)
    r = simulate(img, s, guard=guard)
    assert r.charge.shape == (r.lines, r.detectors, 3) and r.restored.shape == img.shape
    for k in range(3):
        one = simulate(img[:, :, k], s, guard=guard)
        assert_allclose(r.charge[:, :, k], one.charge, rtol=0, atol=0)
        assert_allclose(r.restored[:, :, k], one.restored, rtol=0, atol=0)


def test_reflect_has_no_wraparound_ringing_on_a_ramp():
    """A ramp is not periodic: as one period it jumps at the border and rings."""
    H = W = 64
    img = np.tile(np.arange(W, dtype=float), (H, 1))     # slope 1 per pixel along x
    s = Sensor(4.0, 4.0, 4.0, 1.0, 4.0, 4.0)             # theta = 90: no shift along x
    dev = {}
    for boundary in ("periodic", "reflect"):
        r = simulate(img, s, boundary=boundary)
        dev[boundary] = np.abs(r.restored - img)[:, 8:56].max()   # two pitches from the borders
    assert dev["reflect"] < 0.1          # a tenth of a pixel's worth of the ramp
    assert dev["periodic"] > 1.0
    assert dev["periodic"] > 10 * dev["reflect"]


def test_integer_and_bool_input_become_float64():
    s = _sensor(90, 0)
    img = np.arange(20 * 20, dtype=np.uint16).reshape(20, 20)
    r = simulate(img, s)
    assert r.charge.dtype == np.float64 and r.restored.dtype == np.float64
    assert_allclose(r.charge, simulate(img.astype(float), s).charge, rtol=0, atol=0)
    assert simulate(img > 100, s).charge.dtype == np.float64


def test_result_records_what_was_done():
    s = _sensor(60, 20)
    r = simulate(np.ones((20, 24)), s, pixel_size=0.5, guard=False)
    assert isinstance(r, SimulationResult)
    assert r.sensor is s and r.pixel_size == 0.5 and r.guard is False and r.boundary == "reflect"
    assert r.positions.shape == (r.lines, r.detectors, 2)
    r1, r2 = s.lattice_vectors
    assert_allclose(r.lattice_vectors, [r1, r2])
    assert_allclose(r.positions[1, 2], r.origin + 2 * r1 + r2)
    with pytest.raises(AttributeError):
        r.guard = True


def test_package_name_is_the_function_in_any_import_order():
    import pushbroom.simulator as mod

    assert pushbroom.simulate is mod.simulate
    assert pushbroom.reconstruct is mod.reconstruct
    a = pushbroom.simulate(np.ones((16, 16)), _sensor(90, 0))
    assert isinstance(a, SimulationResult)
    assert_allclose(a.charge, 1.0, rtol=TOL64)


# ---------------------------------------------------------------------------- the block

@pytest.mark.parametrize("theta,alpha", [(60, 0), (30, 20), (120, 137), (90, 90), (150, 0)])
def test_default_block_fits_is_maximal_and_centred(theta, alpha):
    s = _sensor(theta, alpha, pitch=2.0, spacing=2.0)
    H, W, p = 30, 37, 1.0
    b = default_block(s, (H, W), pixel_size=p)
    r1, r2 = s.lattice_vectors

    def fits(M, N, r0=None):
        pts = np.array([(r0 if r0 is not None else 0) + m * r1 + n * r2 for m in (0, M - 1) for n in (0, N - 1)])
        if r0 is None:
            ext = pts.max(0) - pts.min(0)
            return np.all(ext <= np.array([W - 1, H - 1]) * p + 1e-9)
        return np.all(pts >= -1e-9) and np.all(pts <= np.array([W - 1, H - 1]) * p + 1e-9)

    assert fits(b.detectors, b.lines, b.origin)
    best = max(M * N for M in range(1, 60) for N in range(1, 60) if fits(M, N))
    assert b.detectors * b.lines == best
    pts = b.origin + np.array([m * r1 + n * r2 for m in (0, b.detectors - 1) for n in (0, b.lines - 1)])
    assert_allclose(pts.min(0) + pts.max(0), [(W - 1) * p, (H - 1) * p], atol=1e-9)


def test_fixed_origin_gives_the_largest_block_from_there():
    s = _sensor(90, 0, pitch=2.0, spacing=2.0)
    b = default_block(s, (20, 20), origin=np.array([1.0, 3.0]))
    assert (b.detectors, b.lines) == (10, 9)     # x: 1, 3, .., 19; y: 3, 5, .., 19


def test_periodic_block_may_leave_the_frame():
    img = np.random.default_rng(10).normal(size=(16, 18))
    s = _sensor(60, 20)
    r = simulate(img, s, boundary="periodic", origin=(-5.0, 30.0), lines=8, detectors=9)
    ref = _series(*_modes(img, s, True), r.positions).reshape(r.charge.shape)
    assert _rel_rms(r.charge, ref) < TOL64


# ---------------------------------------------------------------------------- restored=False

#: restored=False may take another (equally exact) route to the charge than
#: restored=True: without the guard, on a lattice commensurate with the period,
#: restored=True streams the spectrum in blocks while restored=False uses the
#: whole half plane, which rounds differently.  Relative to max |charge|:
#: float64 to 1e-12; float32 to a few float32 ulps.
CHARGE_ONLY_RTOL = {np.float64: 1e-12, np.float32: 8 * float(np.finfo(np.float32).eps)}

CHARGE_ONLY_GEOMETRIES = {
    # array along x, pitch 3 px on a 48 px wide frame; the line spacing
    # 3.5 px does not divide the 40 (or 80, reflect) px period
    "axis-aligned": (dict(theta=60, alpha=0, pitch=3.0, spacing=3.5), (40, 48)),
    "rotated": (dict(theta=60, alpha=20, pitch=3.0, spacing=3.5), (40, 48)),
    # pitch and line spacing divide the period: the guard-off run streams
    "commensurate": (dict(theta=60, alpha=0, pitch=4.0, spacing=4.0), (48, 48)),
}


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
@pytest.mark.parametrize("boundary", ["periodic", "reflect"])
@pytest.mark.parametrize("guard", [True, False])
@pytest.mark.parametrize("geometry", list(CHARGE_ONLY_GEOMETRIES))
def test_charge_only_gives_the_same_charge_and_positions(geometry, guard, boundary, dtype):
    kw, shape = CHARGE_ONLY_GEOMETRIES[geometry]
    s = _sensor(kw["theta"], kw["alpha"], pitch=kw["pitch"], spacing=kw["spacing"])
    img = np.random.default_rng(21).normal(size=shape).astype(dtype)
    full = simulate(img, s, guard=guard, boundary=boundary)
    only = simulate(img, s, guard=guard, boundary=boundary, restored=False)
    assert only.restored is None and full.restored is not None
    assert only.charge.dtype == full.charge.dtype == dtype
    np.testing.assert_array_equal(only.positions, full.positions)
    assert_allclose(only.charge, full.charge, rtol=0, atol=CHARGE_ONLY_RTOL[dtype] * np.abs(full.charge).max())
    for name in ("guard", "boundary", "lines", "detectors", "period_shape", "pixel_size"):
        assert getattr(only, name) == getattr(full, name)
    np.testing.assert_array_equal(only.origin, full.origin)


def test_charge_only_with_bands_and_numpy_bool():
    s = _sensor(60, 20)
    img = np.random.default_rng(22).normal(size=(24, 30, 2))
    full = simulate(img, s, guard=False)
    only = simulate(img, s, guard=False, restored=np.False_)
    assert only.restored is None and only.charge.shape == full.charge.shape
    assert_allclose(only.charge, full.charge, rtol=0, atol=1e-12 * np.abs(full.charge).max())
    assert simulate(img, s, restored=np.True_).restored.shape == img.shape


def test_readers_of_restored_handle_a_charge_only_result(tmp_path, monkeypatch):
    import pushbroom.simulator as mod
    from pushbroom import geo, verify

    s = Sensor.from_fill_factors(4.0, fill_factor=0.9, duty_cycle=0.8)
    r = simulate(np.ones((32, 32)), s, restored=False)
    with pytest.raises(ValueError, match="restored is None.*restored=False"):
        geo.write_restored_geotiff(tmp_path / "r.tif", r, input_transform=(1, 0, 0, 0, -1, 0), crs=None)
    assert not (tmp_path / "r.tif").exists()
    # verify asks for the restored image only when it measures on it
    asked = []
    real = mod.simulate

    def spy(*a, **k):
        asked.append(k["restored"])
        return real(*a, **k)

    monkeypatch.setattr(mod, "simulate", spy)
    verify.run(s, directions=[30.0], size=128, guards=(False,), sources=("charge",))
    verify.run(s, directions=[30.0], size=128, guards=(False,), sources=("restored",))
    assert asked == [False, True]


# ---------------------------------------------------------------------------- validation

class TestValidation:
    s = Sensor(4.0, 4.0, 4.0, 1.0, 4.0, 4.0)

    def test_nan_is_nodata_and_inf_an_error(self):
        img = np.ones((16, 16))
        img[3, 4] = np.nan       # nodata: the samples it reaches are NaN, the others the flat field
        r = simulate(img, self.s, guard=False)
        assert r.nodata_pixels == 1 and 0 < r.charge_mask.sum() < r.charge_mask.size
        assert np.all(np.isnan(r.charge[r.charge_mask]))
        assert_allclose(r.charge[~r.charge_mask], 1.0, rtol=1e-12)
        img[3, 4] = np.inf
        with pytest.raises(ValueError, match=r"1 infinite pixel value\(s\) \(first at \(3, 4\)\)"):
            simulate(img.astype(np.float32), self.s)

    def test_too_coarse_names_the_largest_pixel_size(self):
        assert max_pixel_size(self.s) == pytest.approx(4.0)
        with pytest.raises(ValueError, match=r"pixel_size 5\.0 is too coarse.*pixel_size <= 4\b"):
            simulate(np.ones((16, 16)), self.s, pixel_size=5.0)
        simulate(np.ones((16, 16)), self.s, pixel_size=4.0)     # the open cell still fits

    def test_block_outside_the_frame(self):
        with pytest.raises(ValueError, match=r"does not fit.*outside the frame.*boundary='periodic'"):
            simulate(np.ones((16, 16)), self.s, origin=(10.0, 0.0), lines=2, detectors=3)
        with pytest.raises(ValueError, match="outside the frame"):
            simulate(np.ones((16, 16)), self.s, lines=5)

    def test_fewer_than_2x2_samples(self):
        with pytest.raises(ValueError, match=r"fewer than 2x2 samples.*1 line\(s\)"):
            simulate(np.ones((4, 9)), self.s)

    @pytest.mark.parametrize(
        "kwargs,match",
        [
            (dict(boundary="wrap"), "boundary must be one of 'reflect', 'periodic', got 'wrap'"),
            (dict(pixel_size=0.0), "pixel_size must be a positive finite number, got 0.0"),
            (dict(pixel_size="a"), "pixel_size must be a positive finite number, got 'a'"),
            (dict(guard="yes"), "guard must be True or False, got 'yes'"),
            (dict(restored="no"), "restored must be True or False, got 'no'"),
            (dict(restored=1), "restored must be True or False, got 1"),
            (dict(detectors=1), r"detectors must be an integer >= 2 \(at least 2x2 samples\), got 1"),
            (dict(lines=2.5), "lines must be an integer >= 2, got 2.5"),
            (dict(lines=True), "lines must be an integer >= 2, got True"),
            (dict(origin=(1.0,)), r"origin must be a pair of finite numbers \(x, y\), got \(1.0,\)"),
            (dict(origin=(1.0, np.nan)), "origin must be a pair of finite numbers"),
        ],
    )
    def test_bad_options(self, kwargs, match):
        with pytest.raises(ValueError, match=match):
            simulate(np.ones((16, 16)), self.s, **kwargs)

    @pytest.mark.parametrize(
        "image,match",
        [
            (np.ones(16), r"image must be \(H, W\) or \(H, W, bands\), got shape \(16,\)"),
            (np.ones((1, 16)), r"at least 2 x 2 pixels with one band, got shape \(1, 16\)"),
            (np.ones((8, 8), complex), "image must be real, got dtype complex128"),
            (np.array([["a", "b"], ["c", "d"]]), "image must be numeric, got dtype <U1"),
        ],
    )
    def test_bad_images(self, image, match):
        with pytest.raises(ValueError, match=match):
            simulate(image, self.s)

    def test_sensor_must_be_a_sensor(self):
        with pytest.raises(ValueError, match="sensor must be a pushbroom.Sensor, got dict"):
            simulate(np.ones((16, 16)), {"pitch": 1})


# ---------------------------------------------------------------------------- reconstruct

class TestReconstruct:
    s = Sensor(4.0, 4.0, 3.0, 1.0, 3.0, 4.0)    # pitch 4 px, theta 90, vT 4 px

    @pytest.mark.parametrize("origin", [(0.0, 0.0), (1.5, 2.25)])
    def test_commensurate_periodic_matches_restored(self, origin):
        img = np.random.default_rng(11).normal(size=(64, 64))
        r = simulate(img, self.s, boundary="periodic", origin=origin, lines=16, detectors=16)
        f = reconstruct(r.charge, r.positions, (64, 64), periodic=True)
        assert float(np.abs(f - r.restored).max()) <= TOL_RECON * float(np.abs(r.restored).max())

    def test_oblique_commensurate_lattice(self):
        """theta = 45 deg, vT = 4 sqrt(2): r2 = (4, 4) px; the 15 x 15 block tiles 60 x 60.

        (An odd count keeps every frame frequency off the cell edges, where the
        open-cell test would hinge on the rounding of cos 45 deg.)
        """
        s = Sensor(4.0, 4.0, 3.0, 1.0, 3.0 * math.sqrt(2), 4.0 * math.sqrt(2), scan_angle=45)
        img = np.random.default_rng(12).normal(size=(60, 60))
        r = simulate(img, s, boundary="periodic", origin=(0.0, 0.0), lines=15, detectors=15)
        f = reconstruct(r.charge, r.positions, (60, 60), periodic=True)
        assert float(np.abs(f - r.restored).max()) <= TOL_RECON * float(np.abs(r.restored).max())

    def test_a_tiling_block_is_summed_periodically_by_default(self):
        img = np.random.default_rng(15).normal(size=(64, 64))
        r = simulate(img, self.s, boundary="periodic", origin=(1.0, 3.0), lines=16, detectors=16)
        f = reconstruct(r.charge, r.positions, (64, 64))
        assert float(np.abs(f - r.restored).max()) <= TOL_RECON * float(np.abs(r.restored).max())
        g = reconstruct(r.charge[:15], r.positions[:15], (64, 64))      # 15 lines do not tile
        assert_allclose(g, reconstruct(r.charge[:15], r.positions[:15], (64, 64), periodic=False), rtol=0, atol=0)
        with pytest.raises(ValueError, match="periodic must be True, False or None, got 'yes'"):
            reconstruct(r.charge, r.positions, (64, 64), periodic="yes")

    def test_finite_block_passes_through_the_samples_and_improves_inside(self):
        img = np.random.default_rng(13).normal(size=(64, 64))
        r = simulate(img, self.s, boundary="periodic", origin=(0.0, 0.0), lines=16, detectors=16)
        f = reconstruct(r.charge, r.positions, (64, 64), periodic=False)
        assert_allclose(f[::4, ::4], r.charge, atol=1e-12)
        err = np.abs(f - r.restored)
        edge = err[:, :4].mean()
        inner = err[24:40, 24:40].mean()
        assert inner < 0.5 * edge

    @pytest.mark.parametrize("theta", [90, 60])
    def test_finite_block_is_the_direct_sinc_sum(self, theta):
        s = _sensor(theta, 0, pitch=3.0, spacing=3.0)
        r = simulate(np.random.default_rng(14).normal(size=(20, 22)), s, boundary="periodic")
        f = reconstruct(r.charge, r.positions, (20, 22), pixel_size=1.0, periodic=False)
        Rinv = np.linalg.inv(r.lattice_vectors.T)
        g = _grid(20, 22) - r.origin
        u, v = (Rinv @ g.T)
        m = np.arange(r.detectors)
        n = np.arange(r.lines)
        K = np.sinc(v[:, None, None] - n[None, :, None]) * np.sinc(u[:, None, None] - m[None, None, :])
        ref = np.einsum("knm,nm->k", K, r.charge).reshape(20, 22)
        assert_allclose(f, ref, atol=1e-12)

    def test_bands_and_dtype(self):
        r = simulate(np.ones((32, 32, 2), np.float32), self.s, boundary="periodic", origin=(0.0, 0.0))
        f = reconstruct(r.charge, r.positions, (32, 32), periodic=True)
        assert f.shape == (32, 32, 2) and f.dtype == np.float32
        assert_allclose(f, 1.0, rtol=1e-5)

    def test_not_a_lattice(self):
        r = simulate(np.ones((32, 32)), self.s, boundary="periodic", origin=(0.0, 0.0))
        pos = r.positions.copy()
        pos[3, 2] += 0.1
        with pytest.raises(ValueError, match="positions must form a lattice r0 \\+ m r1 \\+ n r2, got a deviation of 0.1"):
            reconstruct(r.charge, pos, (32, 32))
        pos = np.zeros_like(r.positions)
        with pytest.raises(ValueError, match="collapsed lattice"):
            reconstruct(r.charge, pos, (32, 32))

    def test_periodic_needs_a_tiling_block(self):
        r = simulate(np.ones((32, 32)), self.s, boundary="periodic", origin=(0.0, 0.0), lines=6, detectors=8)
        with pytest.raises(ValueError, match="periodic=True needs a lattice commensurate with the 32 x 32 frame"):
            reconstruct(r.charge, r.positions, (32, 32), periodic=True)

    @pytest.mark.parametrize(
        "args,kwargs,match",
        [
            ((np.ones((3, 4)), np.zeros((3, 5, 2)), (8, 8)), {}, r"got charge shape \(3, 4\) and positions shape \(3, 5, 2\)"),
            ((np.ones((3, 4)), np.zeros((3, 4, 2)), (8,)), {}, r"shape must be \(H, W\) with positive integers, got \(8,\)"),
            ((np.ones((3, 4)), np.zeros((3, 4, 2)), (8, 8)), dict(pixel_size=-1), "pixel_size must be a positive finite number, got -1"),
            ((np.full((3, 4), np.nan), np.zeros((3, 4, 2)), (8, 8)), {}, "charge must be finite"),
            ((np.ones((1, 4)), np.zeros((1, 4, 2)), (8, 8)), {}, r"at least 2 x 2 points, got shape \(1, 4, 2\)"),
        ],
    )
    def test_bad_input(self, args, kwargs, match):
        with pytest.raises(ValueError, match=match):
            reconstruct(*args, **kwargs)


# ---------------------------------------------------------------------------- invariants

from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402


@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    theta=st.floats(20, 160),
    alpha=st.floats(-180, 180),
    dx=st.integers(-5, 5),
    dy=st.integers(-5, 5),
    guard=st.booleans(),
)
def test_moving_the_scene_and_the_lattice_together_changes_nothing(theta, alpha, dx, dy, guard):
    """Periodic scene rolled by (dy, dx) pixels, lattice origin moved by (dx, dy) p: same charge."""
    p = 0.5
    img = np.random.default_rng(16).normal(size=(18, 20))
    s = _sensor(theta, alpha, pitch=2.0, spacing=2.0)
    kw = dict(pixel_size=p, guard=guard, boundary="periodic", lines=3, detectors=3)
    a = simulate(img, s, origin=(1.1, 0.7), **kw)
    b = simulate(np.roll(img, (dy, dx), axis=(0, 1)), s, origin=(1.1 + dx * p, 0.7 + dy * p), **kw)
    assert_allclose(b.charge, a.charge, rtol=0, atol=1e-9 * np.abs(a.charge).max())
    # the restored image moves with the scene (without the guard it is not
    # periodic: its folded frequencies are off the frame's grid, so compare
    # where both images are defined)
    H, W = img.shape
    ya, yb = slice(max(0, -dy), H - max(0, dy)), slice(max(0, dy), H - max(0, -dy))
    xa, xb = slice(max(0, -dx), W - max(0, dx)), slice(max(0, dx), W - max(0, -dx))
    assert_allclose(b.restored[yb, xb], a.restored[ya, xa], rtol=0, atol=1e-9 * np.abs(a.restored).max())


# ---------------------------------------------------------------------- values near the subnormal range

@pytest.mark.parametrize("guard", [True, False])
def test_a_tiny_image_runs_exactly_as_its_scaled_copy(guard):
    """Values far below 1 (down to the smallest subnormal) are simulated by a power-of-two scaling,
    which is exact: the outputs are the scaled outputs of the scaled input, bit for bit, and a constant
    5e-324 field gives a constant 5e-324 charge (flat field in, flat field out)."""
    s = Sensor(4.0, 4.0, 4.0, 1.0, 3.46, 3.46, scan_angle=60.0)
    base = np.random.default_rng(3).normal(size=(64, 60))
    ref = pushbroom.simulate(base, s, pixel_size=1.0, guard=guard)
    tiny = pushbroom.simulate(np.ldexp(base, -1000), s, pixel_size=1.0, guard=guard)
    np.testing.assert_array_equal(np.ldexp(tiny.charge, 1000), ref.charge)
    np.testing.assert_array_equal(np.ldexp(tiny.restored, 1000), ref.restored)
    flat = pushbroom.simulate(np.full((64, 60), 5e-324), s, pixel_size=1.0, guard=guard)
    assert np.all(flat.charge == 5e-324) and np.all(flat.restored == 5e-324)
