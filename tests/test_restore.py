"""pushbroom.restore: each step against closed forms, the predictions against measurements, bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose
from pushbroom.chain import GaussianBlur
from pushbroom.radiometry import Radiometry, apply, noise_variance

from pushbroom import Sensor, theory
from pushbroom import restore as R
from pushbroom.restoration import _kernels, _verification
from pushbroom.simulation._engine.lattice import lattice_positions

#: A generic lattice: pitch and line spacing that divide nothing, rotated
#: array, oblique scan.
GENERIC = Sensor.from_fill_factors(4.3, fill_factor=0.9, duty_cycle=0.8, line_spacing=3.7,
                                   scan_angle=75.0, array_angle=20.0)

#: Lengths far below the pitch: their sinc factors are 1 to ~1e-16, so the
#: sensor's transfer is the Gaussian factor's alone.
TINY = 1e-9

#: The finite block's truncation of the band-limited sum (the samples as
#: deviations from their mean): a component's amplitude fitted over the
#: central half of the product is within this of the infinite sum's
#: (measured: 1e-3 at 24 samples from the edge).
TRUNCATION = 4e-3


def _cosine_samples(pos, w, amp=0.2, mean=0.5, phase=0.3):
    return mean + amp * np.cos(2 * np.pi * (pos[..., 0] * w[0] + pos[..., 1] * w[1]) + phase)


def _fit_amplitude(img, xs, ys, w):
    """Least-squares amplitude and phase of cos(2 pi w.r) (plus a constant) over the central half."""
    H, W = img.shape
    sl = (slice(H // 4, H - H // 4), slice(W // 4, W - W // 4))
    gx, gy = np.meshgrid(xs, ys)
    arg = 2 * np.pi * (gx * w[0] + gy * w[1])
    A = np.stack([np.ones(img.shape)[sl].ravel(), np.cos(arg)[sl].ravel(), np.sin(arg)[sl].ravel()], 1)
    c, *_ = np.linalg.lstsq(A, img[sl].ravel(), rcond=None)
    return complex(c[1], -c[2])       # a cos(x) - b sin(x) = Re[(a + ib) e^{ix}]


def _grid(p):
    H, W = p.image.shape[:2]
    return p.origin[0] + np.arange(W) * p.pixel_size, p.origin[1] + np.arange(H) * p.pixel_size


def _block(sensor, lines=60, detectors=60):
    r1, r2 = sensor.lattice_vectors
    return lattice_positions(np.array([3.0, -2.0]), r1, r2, lines, detectors)


# ---------------------------------------------------------------------------- kernels
def test_kernel_transfers_closed_forms():
    f = np.linspace(-3, 3, 601)
    assert_allclose(R.kernel_transfer("linear", f), np.sinc(f) ** 2, rtol=0, atol=1e-15)
    assert_allclose(R.kernel_transfer("spline", f), np.sinc(f) ** 4 * 3 / (2 + np.cos(2 * np.pi * f)), atol=1e-15)
    assert_allclose(R.kernel_transfer("exact", f), (np.abs(f) < 0.5).astype(float))
    assert R.kernel_transfer("exact", 0.5) == 0.0      # the open cell


@pytest.mark.parametrize("kernel", ["keys", "linear", "spline"])
def test_kernel_transfer_is_what_interpolating_a_sinusoid_gives(kernel):
    # brute force, 1-D: interpolate cos(2 pi f n) with the implementation's own
    # weights and project the result on cos(2 pi f x) over whole periods
    from scipy.ndimage import map_coordinates

    n = np.arange(-40, 200)
    for f in (0.05, 0.21, 0.37, 0.49):
        periods = int(100 * f) or 1
        x = np.linspace(0, periods / f, 4000, endpoint=False) + 20
        q = np.cos(2 * np.pi * f * n)
        if kernel == "keys":
            i0 = np.floor(x).astype(int)
            v = sum(_kernels._keys(x - (i0 + d)) * q[i0 + d - n[0]] for d in range(-1, 3))
        else:
            v = map_coordinates(q, [x - n[0]], order=1 if kernel == "linear" else 3, mode="mirror")
        amp = 2 * np.mean(v * np.cos(2 * np.pi * f * x))
        assert amp == pytest.approx(float(R.kernel_transfer(kernel, f)), abs=2e-3)


def test_keys_closed_form_against_quadrature():
    f = np.linspace(0.0, 6.0, 1201)
    assert_allclose(R.kernel_transfer("keys", f), _kernels._keys_quadrature(f), atol=1e-12)


# ---------------------------------------------------------------------------- noise model
def test_noise_sigma_is_the_radiometric_variance_in_charge_units():
    r = Radiometry(electrons_per_unit=250.0, read_noise=12.0, adc_gain=3.0, dark_current=40.0)
    var_dn = float(noise_variance(0.8, r, tdi_stages=4, integration_time=0.01, unit="dn"))
    got = R.noise_sigma(0.8, r, tdi_stages=4, integration_time=0.01)
    assert got == pytest.approx(math.sqrt(var_dn) * 3.0 / (250.0 * 4), rel=1e-14)
    # by hand: S = 0.8 * 250 * 4 = 800 e-, D = 40 * 0.01 * 4 = 1.6 e-, read 144
    assert got == pytest.approx(math.sqrt((800 + 1.6 + 144) / 9 + 1 / 12) * 3 / 1000, rel=1e-14)


def test_charge_from_dn_inverts_the_mean_path():
    r = Radiometry(electrons_per_unit=1000.0, adc_gain=2.0, offset=10.0, dark_current=50.0, shot_noise=False)
    q = np.linspace(0.1, 2.0, 12).reshape(3, 4)
    dn = apply(q, r, integration_time=0.02).dn
    back = R.charge_from_dn(dn, r, integration_time=0.02)
    assert_allclose(back, q, atol=0.5 * 2.0 / 1000)       # half a DN


# ---------------------------------------------------------------------------- resampling
@pytest.mark.parametrize("kernel", R.KERNELS)
def test_flat_field_in_flat_field_out(kernel):
    pos = _block(GENERIC)
    q = np.full(pos.shape[:2], 0.37)
    p = R.restore(q, pos, GENERIC, kernel=kernel, target=R.target_nyquist(0.25, 3.0), noise=0.01, spacing=3.0)
    assert_allclose(p.image, 0.37, atol=1e-12)


@pytest.mark.parametrize("kernel", R.KERNELS)
def test_a_cosine_is_resampled_with_the_kernel_transfer(kernel):
    # samples of a cosine of frequency w inside the cell; the product holds it
    # at w with amplitude K(w) = k(w.r1) k(w.r2) (the rect of the cell: 1, exact)
    s = GENERIC
    w1, w2 = s.reciprocal_vectors
    w = 0.23 * w1 + 0.17 * w2
    pos = _block(s, 80, 80)
    q = _cosine_samples(pos, w, phase=0.0)
    p = R.restore(q, pos, s, kernel=kernel)
    xs, ys = _grid(p)
    c = _fit_amplitude(p.image, xs, ys, w)
    k = float(R.kernel_transfer(kernel, 0.23) * R.kernel_transfer(kernel, 0.17))
    assert abs(c) / 0.2 == pytest.approx(k, abs=TRUNCATION)


# ---------------------------------------------------------------------------- deconvolution
def _gaussian_sensor(sigma, pitch=1.0):
    return Sensor(pitch=pitch, aperture_length=TINY, aperture_width=TINY, scan_speed=1.0,
                  integration_time=TINY, line_period=pitch, factors=(GaussianBlur(sigma),))


@pytest.mark.parametrize("beta", [0.0, 2.0])
def test_wiener_filter_of_a_gaussian_mtf_with_white_noise(beta):
    # H = G = exp(-2 pi^2 s^2 w^2); white noise sigma per sample, cell area A;
    # scene spectrum P (w / w_ref)^-beta: D = T G / (G^2 + sigma^2 A (w/w_ref)^beta / P)
    s = _gaussian_sensor(0.45)
    sigma, P, X = 0.02, 0.5, 1.0
    pos = _block(s, 96, 96)
    T = R.target_nyquist(0.3, X)
    for w in (np.array([0.11, 0.0]), np.array([0.21, 0.13]), np.array([-0.07, 0.33])):
        G = math.exp(-2 * math.pi ** 2 * 0.45 ** 2 * (w @ w))
        q = _cosine_samples(pos, w, amp=0.2 * G)            # what the sensor samples of a 0.2 cosine
        p = R.restore(q, pos, s, target=T, noise=sigma, scene_power=P, scene_exponent=beta, spacing=X)
        r = math.hypot(*w) / (0.5 / X)
        expect = float(T.transfer(*w)) * G * G / (G * G + sigma ** 2 * 1.0 * r ** beta / P)
        assert float(p.mtf(*w)) == pytest.approx(expect, rel=1e-12)
        xs, ys = _grid(p)
        c = _fit_amplitude(p.image, xs, ys, w)
        # the amplitude measured in the product, and its phase: the filter is real here
        assert abs(c) / 0.2 == pytest.approx(expect, abs=TRUNCATION)
        assert np.angle(c) == pytest.approx(0.3, abs=0.02)


def test_the_filter_undoes_the_half_smear_shift():
    # a sample at r_mn sees the scene at r_mn - v tau / 2 (docs/theory.md sec. 2); the
    # product pixel at x sees it at x: the cosine comes back with its own phase
    s = Sensor.from_fill_factors(3.0, duty_cycle=1.0, scan_angle=70.0, array_angle=15.0)
    w1, w2 = s.reciprocal_vectors
    w = 0.2 * w1 + 0.1 * w2
    pos = _block(s, 80, 80)
    h = complex(theory.transfer(s, *w, guard=False))
    q = 0.5 + 0.2 * np.real(h * np.exp(1j * (2 * np.pi * (pos @ w) + 0.3)))   # what the sensor samples
    p = R.restore(q, pos, s, target=R.target_nyquist(0.3, 3.0), noise=1e-3, scene_power=1.0, spacing=2.0)
    xs, ys = _grid(p)
    c = _fit_amplitude(p.image, xs, ys, w)
    assert np.angle(h) != pytest.approx(0.0, abs=0.05)     # the sensor does shift it
    assert np.angle(c) == pytest.approx(0.3, abs=0.01)
    assert abs(c) / 0.2 == pytest.approx(float(p.mtf(*w)), abs=TRUNCATION)


def test_target_nyquist_and_gaussian():
    t = R.target_nyquist(0.2, 0.5)
    assert float(t.transfer(1.0, 0.0)) == pytest.approx(0.2, rel=1e-13)
    assert float(t.transfer(0.0, 1.0)) == pytest.approx(0.2, rel=1e-13)
    g = R.target_gaussian(0.3)
    assert float(g.transfer(0.4, 0.3)) == pytest.approx(math.exp(-2 * math.pi ** 2 * 0.09 * 0.25), rel=1e-14)


def test_api_defaults_are_the_command_lines():
    """No noise given: DEFAULT_RELATIVE_NOISE of the mean charge, as `pushbroom restore` assumes for a
    noise-free simulation; a Nyquist target without a spacing takes the product's own (given once)."""
    pos = _block(GENERIC, 40, 40)
    q = _cosine_samples(pos, (0.03, 0.05))
    mean = float(np.mean(q))
    assert R.default_noise(q) == pytest.approx(R.DEFAULT_RELATIVE_NOISE * mean, rel=1e-15)
    late = R.restore(q, pos, GENERIC, target=R.target_nyquist(0.2))
    X = R.default_spacing(R.union_lattice(q, pos).vectors)
    given = R.restore(q, pos, GENERIC, spacing=X, target=R.target_nyquist(0.2, X),
                      noise=R.DEFAULT_RELATIVE_NOISE * mean)
    assert late.pixel_size == X and late.noise == given.noise
    assert late.target == given.target
    np.testing.assert_array_equal(late.image, given.image)
    with pytest.raises(ValueError, match="needs the product's spacing"):
        R.target_nyquist(0.2).transfer(0.1, 0.0)
    with pytest.raises(ValueError, match="noise must be positive with a target"):
        R.restore(q, pos, GENERIC, target=R.target_nyquist(0.2), noise=0.0)


# ---------------------------------------------------------------------------- noise gain
def test_noise_gain_closed_forms_without_a_target():
    # exact resampling keeps white noise white with its variance (gain 1);
    # a kernel's gain is the mean over phases, int k^2 per axis (Parseval)
    pos = _block(GENERIC, 20, 20)
    q = np.zeros(pos.shape[:2])
    assert R.restore(q, pos, GENERIC, kernel="exact").noise_gain == pytest.approx(1.0, abs=1e-12)
    assert R.restore(q, pos, GENERIC, kernel="linear").noise_gain == pytest.approx(2 / 3, rel=1e-4)
    x, wt = np.polynomial.legendre.leggauss(40)
    xx = np.concatenate([0.5 * (x + 1), 1.5 + 0.5 * x])
    ww = np.concatenate([0.5 * wt, 0.5 * wt])
    keys2 = 2 * float(np.sum(_kernels._keys(xx) ** 2 * ww))
    assert R.restore(q, pos, GENERIC, kernel="keys").noise_gain == pytest.approx(keys2, rel=1e-4)


def test_noise_gain_of_the_wiener_filter_against_a_direct_integral():
    # Gaussian H on a unit square lattice (A = 1, cell = the product's Nyquist
    # square at X = 1): gain^2 = int_cell |D|^2 dw with D in closed form, here
    # on a 2000^2 midpoint grid of image-frame frequencies (the restore's
    # integral runs in lattice coordinates on its own grid)
    s = _gaussian_sensor(0.5)
    pos = _block(s, 20, 20)
    T, sigma, P = R.target_gaussian(0.35), 0.05, 0.3
    p = R.restore(np.zeros(pos.shape[:2]), pos, s, target=T, noise=sigma, scene_power=P, scene_exponent=0.0,
                  spacing=1.0)

    def d2(wx, wy):
        r2 = wx * wx + wy * wy
        g = np.exp(-2 * np.pi ** 2 * 0.25 * r2)
        t = np.exp(-2 * np.pi ** 2 * 0.35 ** 2 * r2)
        return (t * g / (g * g + sigma ** 2 / P)) ** 2

    f = (np.arange(2000) + 0.5) / 2000 - 0.5
    wx, wy = np.meshgrid(f, f)
    direct = float(np.mean(d2(wx, wy)))
    assert p.noise_gain == pytest.approx(math.sqrt(direct), rel=1e-5)


@pytest.mark.parametrize("kernel", ["exact", "keys"])
def test_flat_field_noise_matches_the_predicted_gain(kernel):
    s = GENERIC
    r = Radiometry(electrons_per_unit=2e4, read_noise=25.0, adc_gain=5.0, adc_bits=14)
    pos = _block(s, 150, 150)
    level = 0.6
    dn = apply(np.full(pos.shape[:2], level), r, seed=11).dn
    q = R.charge_from_dn(dn, r)
    sigma = R.noise_sigma(level, r)
    p = R.restore(q, pos, s, kernel=kernel, target=R.target_nyquist(0.2, 3.0), noise=sigma,
                  scene_power=400 * sigma ** 2 * s.cell_area, spacing=3.0)
    H, W = p.image.shape
    got = float(np.std(p.image[H // 10:H - H // 10, W // 10:W - W // 10]))
    assert np.std(q) == pytest.approx(sigma, rel=0.02)
    assert got == pytest.approx(p.noise_gain * sigma, rel=R.MAX_NOISE_ERROR)
    assert 0.3 < p.noise_gain < 3                      # not a trivial gain


def test_wavelet_denoising_is_recorded_and_lowers_the_noise():
    pytest.importorskip("pywt")
    s = GENERIC
    r = Radiometry(electrons_per_unit=2e3, read_noise=25.0, adc_gain=2.0)
    pos = _block(s, 80, 80)
    q = R.charge_from_dn(apply(np.full(pos.shape[:2], 0.5), r, seed=2).dn, r)
    sigma = R.noise_sigma(0.5, r)
    kw = dict(target=R.target_nyquist(0.2, 3.0), noise=sigma, scene_power=400 * sigma ** 2 * s.cell_area, spacing=3.0)
    a = R.restore(q, pos, s, **kw)
    b = R.restore(q, pos, s, denoise="wavelet", **kw)
    assert b.denoise == "wavelet" and a.denoise is None
    assert b.metadata()["denoise"] == "wavelet"
    assert np.std(b.image) < 0.85 * np.std(a.image)      # measured: 0.72 (the coloured noise keeps its coarse scales)
    assert np.mean(b.image) == pytest.approx(0.5, abs=3 * sigma / 80)


# ---------------------------------------------------------------------------- staggered arrays
def test_union_of_two_staggered_arrays_is_a_quincunx():
    s = Sensor.from_fill_factors(2.0, scan_angle=90.0, array_angle=0.0)
    r1, r2 = s.lattice_vectors
    a = lattice_positions(np.array([1.0, 1.0]), r1, r2, 10, 12)
    b = a + 0.5 * (r1 + r2)
    u = R.union_lattice(np.ones((2, 10, 12)), np.stack([a, b]))
    assert u.arrays == 2
    assert u.cell_area == pytest.approx(2.0, rel=1e-12)              # half of 2 x 2
    assert sorted(np.hypot(*v) for v in u.vectors) == pytest.approx([math.sqrt(2)] * 2)
    assert int(u.filled.sum()) == 240
    # the finest product grid holding the quincunx cell (a diamond) has half the pitch
    assert R.default_spacing(u.vectors) == pytest.approx(1.0, rel=1e-12)


@pytest.mark.parametrize("kernel", ["exact", "keys"])
def test_staggered_arrays_restore_a_frequency_a_single_array_aliases(kernel):
    # two arrays offset by (r1 + r2)/2: a cosine beyond one array's cell but
    # inside the quincunx's is resampled with the union's kernel transfer
    s = Sensor.from_fill_factors(2.0, scan_angle=90.0, array_angle=0.0)
    r1, r2 = s.lattice_vectors
    a = lattice_positions(np.array([0.3, 0.2]), r1, r2, 70, 70)
    pos = np.stack([a, a + 0.5 * (r1 + r2)])
    w = np.array([0.4, 0.05])                         # beyond 1/(2c) = 0.25 along x
    q = _cosine_samples(pos, w, phase=0.0)
    # a product grid incommensurate with the lattice: no replica of the
    # kernel's interpolant folds onto w (at spacing 1 the one at w - (1, 0) would)
    p = R.restore(q, pos, s, kernel=kernel, spacing=0.93)
    assert p.arrays == 2
    xs, ys = _grid(p)
    c = _fit_amplitude(p.image, xs, ys, w)
    u = np.asarray(p.lattice_vectors) @ w
    k = float(np.prod(R.kernel_transfer(kernel, u)))
    assert abs(c) / 0.2 == pytest.approx(k, abs=TRUNCATION)
    assert float(p.cutoff(0.0)) == pytest.approx(0.5, rel=1e-12)


def test_staggered_bad_input():
    s = Sensor.from_fill_factors(2.0)
    r1, r2 = s.lattice_vectors
    a = lattice_positions(np.zeros(2), r1, r2, 6, 6)
    with pytest.raises(ValueError, match="not fractions"):
        R.union_lattice(np.ones((2, 6, 6)), np.stack([a, a + math.pi / 10 * r1]))
    with pytest.raises(ValueError, match="share r1 and r2"):
        R.union_lattice(np.ones((2, 6, 6)), np.stack([a, 1.1 * a]))
    with pytest.raises(ValueError, match="share lattice points"):
        R.union_lattice(np.ones((2, 6, 6)), np.stack([a, a + r1]))


# ---------------------------------------------------------------------------- predictions
def test_product_mtf_is_the_chain_at_any_frequency():
    s = GENERIC
    pos = _block(s, 20, 20)
    T = R.target_nyquist(0.2, 3.0)
    p = R.restore(np.zeros(pos.shape[:2]), pos, s, target=T, noise=0.01, scene_power=0.5, spacing=3.0)
    assert float(p.mtf(0.0, 0.0)) == pytest.approx(1.0, abs=1e-15)
    # beyond the cell: zero (the exact resampling's rect)
    w1, w2 = s.reciprocal_vectors
    assert float(p.mtf(*(0.51 * w1))) == 0.0
    # mtf_polar is mtf along the direction phi from i
    ang = math.radians(40.0 + s.array_angle)
    assert float(p.mtf_polar(0.07, 40.0)) == pytest.approx(float(p.mtf(0.07 * math.cos(ang), 0.07 * math.sin(ang))))
    # with a high SNR the product reaches the target where the sensor's MTF is not small
    q = R.restore(np.zeros(pos.shape[:2]), pos, s, target=T, noise=1e-6, scene_power=1.0, spacing=3.0)
    assert float(q.mtf_polar(0.05, 40.0)) == pytest.approx(float(T.transfer(0.05, 0.0)), rel=1e-6)


def test_default_directions_move_off_lattice_rows_of_order_three():
    # scan 120 deg, array 137 deg: the image-frame normal at 100 deg lies 0.8 deg from the
    # reciprocal vector 2 w1 - 3 w2 (the edge along a (3, 2) lattice row): moved by 2.5 deg
    s = Sensor(3.7, 3.5, 3.2, 1.0, 3.314, 4.734, 120.0, 137.0)
    w = 2 * s.reciprocal_vectors[0] - 3 * s.reciprocal_vectors[1]
    assert abs(abs(math.degrees(math.atan2(w[1], w[0])) % 180 - 100.0)) < 1.0
    used, skipped = _verification._default_directions(s)
    assert 100.0 - s.array_angle in skipped and 102.5 - s.array_angle in used
    assert len(used) == 8


#: The sensor whose edge normal at 35 deg lies 2.7 deg from its reciprocal vector w1 + w2.
ALIASED = Sensor(5.3, 4.8, 4.4, 1.0, 3.6, 4.7, scan_angle=50.0)
#: The ROI's extent along the edge in `R.verify` at size 1024, pixel size 1.
ALIASED_EDGE = 0.8 * 1024


def _aliased_chain(sigma_blur=None):
    s = ALIASED if sigma_blur is None else Sensor(5.3, 4.8, 4.4, 1.0, 3.6, 4.7, scan_angle=50.0,
                                                   factors=(GaussianBlur(sigma_blur),))
    pos = _block(s, 48, 48)
    X = R.default_spacing(s.sampling_vectors)
    p = R.restore(np.full(pos.shape[:2], 0.5), pos, s, target=R.target_nyquist(0.2, X), noise=1e-3,
                  scene_power=1e-3)
    return p._chain


def test_the_alias_estimate_falls_as_one_over_the_edge_length_and_with_the_sensors_blur():
    chain = _aliased_chain()
    e1 = _verification._alias_error(chain, 35.0, ALIASED_EDGE, sigma=1.0)
    e2 = _verification._alias_error(chain, 35.0, 2 * ALIASED_EDGE, sigma=1.0)
    assert e2 == pytest.approx(e1 / 2, rel=1e-12)        # every alias's t L > 1/pi: the mean's 1/(pi t L)
    # a sensor blurred far beyond its cell has no content to alias
    assert _verification._alias_error(_aliased_chain(6.0), 35.0, ALIASED_EDGE, sigma=1.0) < 1e-3 * e1
    # the estimate orders the measured errors (0.0114 at 35 deg, 0.0083 at 40 deg)
    assert e1 >= _verification._ALIAS_SHARE * R.MAX_ERROR
    assert _verification._alias_error(chain, 40.0, ALIASED_EDGE, sigma=1.0) < _verification._ALIAS_SHARE * R.MAX_ERROR


@pytest.mark.slow
def test_the_direction_the_alias_estimate_moves_off_fails_and_the_one_it_keeps_passes():
    rep = R.verify(ALIASED, directions=[35.0, 40.0], size=1024)
    bad, kept = rep.edges
    assert bad.max_error > R.MAX_ERROR                # measured 0.0114: the alias the edge's mean leaves
    assert kept.max_error <= R.MAX_ERROR              # measured 0.0083
    rep = R.verify(ALIASED, size=1024)                # the default directions move off 32.5 deg to 40
    assert 40.0 in [e.direction for e in rep.edges] and 35.0 not in [e.direction for e in rep.edges]
    assert rep.passed, [(e.direction, e.max_error) for e in rep.edges]


@pytest.mark.slow
def test_verify_eight_directions_and_flat_field_generic_lattice():
    rep = R.verify(GENERIC, size=1024)
    assert len(rep.edges) == 8
    for e in rep.edges:
        assert e.max_error <= R.MAX_ERROR, (e.direction, e.max_error)
        assert e.checked.mean() > 0.6          # most of [0, Nyquist] is checked
    assert abs(rep.noise.relative_error) <= R.MAX_NOISE_ERROR
    assert rep.passed


# ---------------------------------------------------------------------------- bad input
@pytest.mark.parametrize("kwargs, match", [
    (dict(kernel="cubic"), "kernel must be one of 'exact', 'keys', 'spline', 'linear', got 'cubic'"),
    (dict(denoise="tv"), "denoise must be None or 'wavelet', got 'tv'"),
    (dict(spacing=-1.0), "spacing must be a positive finite number, got -1.0"),
    (dict(spacing=float("nan")), "spacing must be a positive finite number"),
    (dict(target=R.target_gaussian(1.0), noise=0.0), "noise must be positive with a target"),
    (dict(target=0.2, noise=0.1), "target must have a transfer"),
    (dict(noise=-0.1), "noise must be a non-negative finite number, got -0.1"),
    (dict(margin=-1), "margin must be a non-negative finite number, got -1"),
    (dict(scene_power=0.0, target=R.target_gaussian(1.0), noise=0.1), "scene_power must be a positive"),
    (dict(spacing=1e4), "too coarse"),
    (dict(margin=1e3), "too small an area"),
])
def test_bad_arguments(kwargs, match):
    pos = _block(GENERIC, 20, 20)
    with pytest.raises(ValueError, match=match.replace("(", r"\(").replace(")", r"\)")):
        R.restore(np.zeros(pos.shape[:2]), pos, GENERIC, **kwargs)


def test_bad_arrays():
    pos = _block(GENERIC, 10, 12)
    q = np.zeros((10, 12))
    with pytest.raises(ValueError, match="matching positions"):
        R.restore(np.zeros((10, 11)), pos, GENERIC)
    with pytest.raises(ValueError, match="positions must be"):
        R.restore(q, pos[..., 0], GENERIC)
    with pytest.raises(ValueError, match="charge must be finite where it has data, got Inf"):
        R.restore(np.where(q == 0, np.inf, q), pos, GENERIC)
    with pytest.raises(ValueError, match="nodata"):   # NaN is a nodata sample; all of them leaves nothing
        R.restore(np.full(q.shape, np.nan), pos, GENERIC)
    with pytest.raises(ValueError, match="charge must be real"):
        R.restore(q.astype(complex), pos, GENERIC)
    bent = pos.copy()
    bent[3, 4] += 0.5
    with pytest.raises(ValueError, match="form a lattice"):
        R.restore(q, bent, GENERIC)
    with pytest.raises(ValueError, match="sensor must be a pushbroom.Sensor"):
        R.restore(q, pos, "pleiades")
    with pytest.raises(ValueError, match=r"value must be in \(0, 1\)"):
        R.target_nyquist(1.0, 1.0)
    with pytest.raises(ValueError, match="size must be an integer of at least 128"):
        R.verify(GENERIC, size=64)


def test_bands_are_restored_alike():
    pos = _block(GENERIC, 30, 30)
    rng = np.random.default_rng(0)
    q = rng.normal(size=pos.shape[:2])
    one = R.restore(q, pos, GENERIC, spacing=3.0).image
    two = R.restore(np.stack([q, 2 * q], -1), pos, GENERIC, spacing=3.0).image
    assert two.shape == one.shape + (2,)
    assert_allclose(two[..., 0], one, atol=1e-12)
    assert_allclose(two[..., 1] - 2 * q.mean(), 2 * (one - q.mean()), atol=1e-9)


# ---------------------------------------------------------------------------- SPOT 5 THR (quincunx preset)
#: The spot5_hrg_thr edges, as `verify` images them: 512^2 frames at 1.25 m
#: per pixel (a quarter of the 5 m pitch, the preset's default), a 2.5 m product.
THR_PIXEL = 1.25
THR_SIZE = 512
THR_SPACING = 2.5
#: Edge normals (deg from the array): near the across-track (array) and
#: along-track axes and on both sides of the diagonal, which is a row of the
#: quincunx (an edge along a lattice row cannot be measured: its alias stays
#: on the normal) and the diagonal of the product grid.
THR_DIRECTIONS = (10.0, 32.5, 55.0, 100.0)
#: Measured against predicted product MTF on [0, 1/(2X)], the step band
#: around the diamond cell's edge left out (`restore.MAX_ERROR`, as `verify`).
THR_MTF_TOL = R.MAX_ERROR
#: Measured against predicted product noise of the flat field (relative).
#: The estimate's own scatter over ~0.8 * 244^2 pixels is ~0.2 %; 2 % leaves
#: margin yet is five times tighter than the error of leaving out the
#: replicas that the commensurate grid folds onto themselves (Keys' kernel:
#: +11 %, measured).
THR_NOISE_TOL = 0.02


@pytest.fixture(scope="module")
def thr():
    from pushbroom import presets

    return presets.load("spot5_hrg_thr")


@pytest.mark.parametrize("kernel", ["exact", "keys"])
def test_spot5_thr_product_mtf_and_noise_are_predicted(thr, kernel):
    rep = R.verify(thr, directions=THR_DIRECTIONS, size=THR_SIZE, pixel_size=THR_PIXEL, spacing=THR_SPACING,
                   kernel=kernel)
    assert rep.spacing == THR_SPACING
    for e in rep.edges:
        assert e.frequency[-1] == pytest.approx(0.5 / THR_SPACING)      # up to the 2.5 m grid's Nyquist
        err = np.abs(e.measured - e.predicted)[e.checked]
        assert err.max() <= THR_MTF_TOL, (e.direction, float(err.max()))
        # the band left out is only the one around the cell edge
        assert not np.any(~e.checked & (e.frequency < R.STEP_BAND[0] * e.cutoff))
        # the product holds frequencies no single 5 m array resolves (its cutoff 0.1 cycles/m along the axes)
        inside = (e.frequency > 0.11) & (e.frequency < R.STEP_BAND[0] * e.cutoff)
        if e.direction in (10.0, 100.0):
            assert np.all(e.predicted[inside] > 0.15)
    assert abs(rep.noise.relative_error) <= THR_NOISE_TOL


@pytest.mark.parametrize("kernel", ["exact", "keys"])
def test_spot5_thr_flat_field_stays_flat(thr, kernel):
    from pushbroom import simulate

    r = simulate(np.full((384, 384), 0.42), thr, pixel_size=THR_PIXEL, guard=False, restored=False)
    assert r.charge.shape[0] == 2 and r.positions.shape[:2] == (2, r.charge.shape[1])
    p = R.restore(r.charge, r.positions, thr, spacing=THR_SPACING, kernel=kernel,
                  target=R.target_nyquist(0.2, THR_SPACING), noise=0.004)
    assert p.arrays == 2 and p.pixel_size == THR_SPACING
    assert_allclose(p.image, 0.42, rtol=0, atol=1e-10)
    assert float(p.mtf(0.0, 0.0)) == pytest.approx(1.0, abs=1e-12)


def test_coincident_replicas_of_linear_interpolation_on_the_quincunx(thr):
    # the 2.5 m grid is commensurate with the quincunx: its reciprocal
    # lattice (0.4 Z)^2 lies in the quincunx's, so the kernel's replicas at
    # w + g land on w. With a grid point on a sample, the four grid
    # neighbours at 2.5 m are cell centres where linear interpolation
    # weighs 1/4: K_c(w) = (1 + (cos(2 pi 2.5 wx) + cos(2 pi 2.5 wy)) / 2) / 2
    import dataclasses

    r1, r2 = thr.lattice_vectors
    a = lattice_positions(np.zeros(2), r1, r2, 20, 20)
    pos = np.stack([a, a + 0.5 * (np.asarray(r1) + np.asarray(r2))])
    p = R.restore(np.ones((2, 20, 20)), pos, thr, spacing=THR_SPACING, kernel="linear")
    ch = dataclasses.replace(p._chain, offset=(0.0, 0.0))
    wx, wy = np.meshgrid(np.linspace(-0.2, 0.2, 9), np.linspace(-0.2, 0.2, 7))
    want = 0.5 * (1 + 0.5 * (np.cos(2 * np.pi * 2.5 * wx) + np.cos(2 * np.pi * 2.5 * wy)))
    assert_allclose(ch.coincident_kernel(wx, wy), want, rtol=0, atol=1e-12)
    # an incommensurate grid has none: K_c = K
    q = R.restore(np.ones((2, 20, 20)), pos, thr, spacing=2.37, kernel="linear")
    assert q._chain.coincident() == ()
    assert_allclose(q._chain.coincident_kernel(wx, wy), q._chain.kernel_response(wx, wy), rtol=0, atol=0)


# ---------------------------------------------------------------------------- the default grid
#: Relative rounding put on lattice vectors to move a tie of the basis reduction (the positions a
#: block's size gives carry rounding of about this size).
ROUNDING = 1e-13


@pytest.mark.parametrize("scan,pitch,step", [(60.0, 2.0, 2.0), (120.0, 3.0, 3.0), (60.0, 2.0, 2.0 + 1e-11),
                                             (90.0, 2.0, 2.0), (50.0, 5.3, 4.7)])
def test_the_default_grid_does_not_depend_on_the_block_nor_on_the_basis(scan, pitch, step):
    """Hexagonal (three shortest vectors of one length), near-hexagonal, square and generic lattices:
    one default spacing for every block size, every basis of the lattice and rounding of the vectors,
    and `verify`'s (from the sensor's vectors) is `restore`'s (from the positions)."""
    s = Sensor(pitch, pitch, pitch, 1.0, step, step, scan_angle=scan)
    r1, r2 = s.lattice_vectors
    want = R.default_spacing(s.sampling_vectors)
    for n in (16, 64, 256, 1000):
        pos = lattice_positions(np.array([0.31, 0.77]), r1, r2, n, n)
        assert R.default_spacing(R.union_lattice(np.zeros((n, n)), pos).vectors) == pytest.approx(want, rel=1e-12)
    rng = np.random.default_rng(4)
    for a, b in [(r1, r2), (r2, r1), (r1, r2 - r1), (r1 + r2, r2), (-r1, r2 + 2 * r1)]:
        for _ in range(4):
            jitter = 1 + ROUNDING * rng.standard_normal((2, 2))
            assert R.default_spacing(np.array([a, b]) * jitter) == pytest.approx(want, rel=1e-9)


#: How far (relative) from the samples' cell edge a frequency is put by rounding of ``w.r'`` alone.
ROUNDING = 1e-15


def test_frequencies_on_the_cell_edge_are_outside_the_filter_however_they_round():
    """``w.r1' = 1/2 +- rounding`` is the edge: the filter passes none of them (D = 0), as the guard filter;
    a frequency clearly inside passes."""
    p = R.restore(_cosine_samples(_block(GENERIC, 24, 24), np.array([0.05, 0.02])), _block(GENERIC, 24, 24),
                  GENERIC, target=R.target_nyquist(0.3), noise=0.01)
    chain = p._chain
    w1, w2 = np.linalg.inv(np.asarray(chain.vectors, float).T)     # rows: reciprocal vectors, w_i.r_j' = delta_ij
    for u1 in (0.5 * (1 - ROUNDING), 0.5, 0.5 * (1 + ROUNDING), -0.5 * (1 - ROUNDING)):
        wx, wy = u1 * w1 + 0.1 * w2
        assert not bool(chain.in_cell(wx, wy)), u1
        assert chain.filter(np.array([wx]), np.array([wy]))[0] == 0
    wx, wy = 0.49 * w1 + 0.1 * w2
    assert bool(chain.in_cell(wx, wy)) and abs(chain.filter(np.array([wx]), np.array([wy]))[0]) > 0
