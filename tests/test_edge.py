"""Slanted-edge MTF: accuracy against closed forms, lattices, quality figures, errors."""

import dataclasses
import math

import numpy as np
import pytest
from scipy.ndimage import convolve
from scipy.special import ndtr

from pushbroom import Sensor, edge, targets, theory
from pushbroom.chain import DiffractionOptics

#: Accuracy floors (docs/edge.md) on noise-free 16-bit edges, on [0, 0.5] cy/px.
FLOOR_GENERIC = 0.005
FLOOR_CRITICAL = 0.01
#: With additive noise of 1 % of the contrast (seeded).
FLOOR_NOISE = 0.02
#: An analytic edge point-sampled on a lattice: exact samples of the ESF, so
#: the only error is the spline's representation (knots at 1/8 spacing).
LATTICE_TOL = 1e-3
#: The fitted normal angle of a noise-free edge: quantisation of 16 bits.
ANGLE_TOL_DEG = 1e-3

#: A diffraction-limited edge: the circular pupil's OTF has a cusp at zero,
#: 1 - (4/pi) f/f_c, so its LSF has 1/x^2 tails holding 4 lambda N / (pi^3 W)
#: of the area beyond +-W. The default window grows to what a 256 px ROI
#: holds (~ +-100 px), which leaves ~0.0026 of the area at lambda N = 2 px.
AIRY_TOL = 0.004

ANGLES = [2, 3, 5, 7, 10, 15, 20, 25, 30, 35, 40, 43]
SIGMAS = [0.5, 0.9, 1.5]


def _err(m, sigma, fmax=0.5, **kw):
    sel = m.frequency <= fmax
    return float(np.max(np.abs(m.mtf - targets.edge_mtf(m.frequency, sigma=sigma, **kw))[sel]))


@pytest.mark.parametrize("angle", ANGLES)
def test_accuracy_floor_generic_angles(angle):
    for sigma in SIGMAS:
        img = targets.edge(128, normal=angle, sigma=sigma, offset=0.27, dtype=np.uint16)
        m = edge.measure(img)
        assert _err(m, sigma) <= FLOOR_GENERIC, (angle, sigma)
        assert abs(m.normal_angle - angle) < ANGLE_TOL_DEG
        assert m.method == "spline"
        assert m.warnings == ()


@pytest.mark.parametrize("angle", [45.0, math.degrees(math.atan(0.5))])
@pytest.mark.parametrize("offset", [0.0, 0.31])
def test_accuracy_floor_critical_angles(angle, offset):
    for sigma in (0.5, 1.0, 1.5):
        m = edge.measure(targets.edge(128, normal=angle, sigma=sigma, offset=offset, dtype=np.uint16))
        assert m.method == "degenerate"
        assert _err(m, sigma) <= FLOOR_CRITICAL, (angle, sigma)
        assert any("phase coverage" in w for w in m.warnings)


def test_critical_45_spacing_and_fold():
    m = edge.measure(targets.edge(96, normal=45.0, sigma=1.0))
    assert m.knot_spacing == pytest.approx(1 / math.sqrt(2), rel=1e-9)
    assert m.oversampling == pytest.approx(math.sqrt(2), rel=1e-9)
    assert m.frequency.max() == pytest.approx(1 / math.sqrt(2), rel=1e-9)  # 1/(2h)
    # beyond the fold the MTF cannot be measured: nan and a warning
    m2 = edge.measure(targets.edge(96, normal=45.0, sigma=1.0), frequencies=[0.1, 0.9])
    assert np.isfinite(m2.mtf[0]) and np.isnan(m2.mtf[1])
    assert any("cannot be measured" in w for w in m2.warnings)


@pytest.mark.parametrize("angle,sigma,seed", [(2, 1.5, 0), (5, 0.5, 1), (15, 1.0, 2), (30, 1.5, 3), (43, 0.8, 4),
                                              (45, 1.0, 5)])
def test_accuracy_with_one_percent_noise(angle, sigma, seed):
    rng = np.random.default_rng(seed)
    img = targets.edge(128, normal=angle, sigma=sigma, low=0.1, high=0.9)
    img = img + rng.normal(0.0, 0.01 * 0.8, img.shape)
    m = edge.measure(img)
    assert _err(m, sigma) <= FLOOR_NOISE
    assert m.noise == pytest.approx(0.008, rel=0.15)
    assert m.contrast == pytest.approx(0.8, rel=0.01)


def test_mtf50_matches_gaussian_closed_form():
    sigma = 1.2
    m = edge.measure(targets.edge(128, normal=12.0, sigma=sigma))
    assert m.mtf50 == pytest.approx(math.sqrt(math.log(2) / (2 * math.pi ** 2 * sigma ** 2)), rel=1e-3)
    assert m.nyquist == 0.5
    assert m.mtf_at_nyquist == pytest.approx(float(targets.edge_mtf(0.5, sigma=sigma)), abs=1e-3)


def test_pixel_size_scales_frequency():
    p = 2.5
    img = targets.edge(128, normal=9.0, sigma=1.0 * p, pixel_size=p)
    m = edge.measure(img, pixel_size=p)
    assert m.frequency.max() == pytest.approx(1 / p)
    assert _err(m, 1.0 * p, fmax=0.5 / p) <= FLOOR_GENERIC
    assert m.nyquist == pytest.approx(0.5 / p)
    assert m.sample_spacing == p


def test_area_sampled_edge_truth_includes_pixel_box():
    for angle in (4.0, 22.0):
        img = targets.edge(128, normal=angle, sigma=0.6, sampling="area")
        m = edge.measure(img)
        assert _err(m, 0.6, normal=angle, sampling="area") <= FLOOR_GENERIC
        # and differs from the point-sampled truth by the pixel box
        assert _err(m, 0.6) > 0.05


@pytest.mark.parametrize("normal", [-30.0, 100.0, 200.0, 267.0])
def test_normal_points_dark_to_bright_in_all_quadrants(normal):
    m = edge.measure(targets.edge(96, normal=normal, sigma=1.0))
    expect = (normal + 180.0) % 360.0 - 180.0
    assert m.normal_angle == pytest.approx(expect, abs=ANGLE_TOL_DEG)
    assert m.levels[0] < m.levels[1]
    assert _err(m, 1.0) <= FLOOR_GENERIC


def test_edge_point_lies_on_the_edge():
    off = 3.3
    m = edge.measure(targets.edge(101, normal=17.0, sigma=1.0, offset=off))
    c = np.array([50.0, 50.0])
    n = np.array([math.cos(math.radians(17.0)), math.sin(math.radians(17.0))])
    assert float(n @ (m.edge_point - c)) == pytest.approx(off, abs=1e-3)


def test_lattice_samples_of_analytic_edge_match_truth():
    s = Sensor(pitch=4, aperture_length=3.6, aperture_width=3.6, scan_speed=1, integration_time=3.2,
               line_period=4, scan_angle=60, array_angle=10)
    r1, r2 = s.lattice_vectors
    m_idx, n_idx = np.arange(48), np.arange(56)
    P = 3.0 + m_idx[None, :, None] * r1 + n_idx[:, None, None] * r2
    sigma = 3.0
    for normal in (5.0, 37.0, 110.0):
        nv = np.array([math.cos(math.radians(normal)), math.sin(math.radians(normal))])
        d = (P - P.reshape(-1, 2).mean(0)) @ nv - 0.7
        img = 0.1 + 0.8 * ndtr(d / sigma)
        m = edge.measure(img, positions=P)
        assert m.normal_angle == pytest.approx(normal, abs=1e-4)
        assert np.max(np.abs(m.mtf - targets.edge_mtf(m.frequency, sigma=sigma))) <= LATTICE_TOL
        # the lattice's sampling cutoff along the normal (phi from i)
        assert m.cutoff == pytest.approx(float(theory.cutoff(s, normal - s.array_angle)), rel=1e-9)
        assert m.nyquist == m.cutoff
        assert m.frequency[-1] >= 2 * m.cutoff * (1 - 1e-9)  # the default range shows eq. (21) beyond it
        assert m.sample_spacing == pytest.approx(math.sqrt(s.cell_area))


def test_roi_selects_one_of_two_edges():
    img = targets.bars(128, frequency=1 / 64, normal=6.0, sigma=1.0)
    with pytest.raises(ValueError, match="more than one edge"):
        edge.measure(img)
    # the bright bar starts at the centre column 63.5; take a ROI around it
    m = edge.measure(img, roi=(40, 0, 48, 128))
    assert abs(m.normal_angle - 6.0) < 0.05


def test_quality_figures():
    m = edge.measure(targets.edge(128, normal=5.0, sigma=1.0, low=0.2, high=0.7))
    assert m.edge_angle == pytest.approx(5.0, abs=1e-3)
    assert m.oversampling > 4
    assert m.empty_bins == 0
    assert m.contrast == pytest.approx(0.5, rel=1e-4)
    assert m.levels == pytest.approx([0.2, 0.7], abs=1e-4)
    assert m.noise < 1e-4
    assert m.samples > 500
    assert m.mtf[0] == pytest.approx(1.0)
    # LSF has unit area, ESF runs between the levels
    assert np.trapezoid(m.lsf, m.lsf_position) == pytest.approx(1.0, abs=1e-3)
    assert m.esf[0] == pytest.approx(0.2, abs=2e-3) and m.esf[-1] == pytest.approx(0.7, abs=2e-3)
    with pytest.raises(dataclasses.FrozenInstanceError):
        m.mtf50 = 0.0


def test_explicit_window_and_frequencies():
    f = np.linspace(0, 0.4, 11)
    m = edge.measure(targets.edge(128, normal=8.0, sigma=1.0), window=20.0, frequencies=f)
    assert m.window == 20.0
    np.testing.assert_array_equal(m.frequency, f)
    assert np.max(np.abs(m.mtf - targets.edge_mtf(f, sigma=1.0))) <= FLOOR_GENERIC
    assert any("window" in w for w in m.warnings) is False


def test_warnings_low_cnr_and_clipping():
    rng = np.random.default_rng(7)
    img = targets.edge(96, normal=6.0, sigma=1.0, low=0.4, high=0.6) + rng.normal(0, 0.01, (96, 96))
    m = edge.measure(img)
    assert any("contrast-to-noise" in w for w in m.warnings)
    clipped = np.clip(targets.edge(96, normal=6.0, sigma=1.0, low=-0.3, high=1.3), 0, 1)
    m = edge.measure((clipped * 255).round().astype(np.uint8))
    assert any("clipping" in w for w in m.warnings)


def test_window_truncation_warning():
    m = edge.measure(targets.edge(128, normal=5.0, sigma=1.0, offset=58.0), window=10.0)
    assert any("beyond the ROI" in w for w in m.warnings)


# ----------------------------------------------------------------------------- errors
def test_error_not_2d():
    with pytest.raises(ValueError, match=r"image must be a 2-D array .*shape \(8, 8, 3\)"):
        edge.measure(np.zeros((8, 8, 3)))


def test_error_nan():
    img = targets.edge(32, normal=5.0)
    img[3, 3] = np.nan
    with pytest.raises(ValueError, match="image must be finite"):
        edge.measure(img)


def test_error_complex():
    with pytest.raises(ValueError, match="image must hold real numbers"):
        edge.measure(np.zeros((16, 16), complex))


def test_error_pixel_size():
    with pytest.raises(ValueError, match="pixel_size must be a positive finite number, got -1"):
        edge.measure(targets.edge(32, normal=5.0), pixel_size=-1)


def test_error_positions_shape_and_finite():
    img = targets.edge(32, normal=5.0)
    with pytest.raises(ValueError, match=r"positions must have shape \(32, 32, 2\)"):
        edge.measure(img, positions=np.zeros((32, 32)))
    P = np.stack(np.meshgrid(np.arange(32.0), np.arange(32.0)), axis=-1)
    P[0, 0, 0] = np.inf
    with pytest.raises(ValueError, match="positions must be finite"):
        edge.measure(img, positions=P)


def test_error_collinear_positions():
    img = targets.edge(32, normal=5.0)
    P = np.zeros((32, 32, 2))
    P[..., 0] = np.arange(32.0)[None, :]
    with pytest.raises(ValueError, match="collinear"):
        edge.measure(img, positions=P)


@pytest.mark.parametrize("roi", [(0, 0, 64, 8), (-1, 0, 8, 8), (0, 0, 0, 8), "abc"])
def test_error_roi(roi):
    with pytest.raises(ValueError, match="roi must"):
        edge.measure(targets.edge(32, normal=5.0), roi=roi)


def test_error_roi_too_small():
    with pytest.raises(ValueError, match="at least 8 x 8 samples, got 4 x 8"):
        edge.measure(targets.edge(32, normal=5.0), roi=(0, 0, 4, 8))


def test_error_flat():
    with pytest.raises(ValueError, match="flat"):
        edge.measure(np.full((32, 32), 0.3))


def test_error_low_contrast():
    rng = np.random.default_rng(0)
    img = targets.edge(64, normal=5.0, low=0.5, high=0.51) + rng.normal(0, 0.01, (64, 64))
    with pytest.raises(ValueError, match="below 5x the noise"):
        edge.measure(img)


def test_error_gradient_is_not_an_edge():
    yy, xx = np.mgrid[0:128, 0:128]
    with pytest.raises(ValueError, match="no edge in the ROI: the fitted transition"):
        edge.measure(0.5 + 0.4 * np.tanh((xx - 64.0 - 0.1 * yy) / 40.0))


def test_error_edge_too_short():
    # an edge that only clips a corner of the image
    img = targets.edge(64, normal=45.0, sigma=0.7, offset=42.0)
    with pytest.raises(ValueError, match="edge too short"):
        edge.measure(img)


def test_error_window_and_frequencies():
    img = targets.edge(32, normal=5.0)
    with pytest.raises(ValueError, match="window must be a positive finite number, got 0"):
        edge.measure(img, window=0)
    with pytest.raises(ValueError, match="frequencies must be finite and >= 0"):
        edge.measure(img, frequencies=[-0.1, 0.2])


def test_irregular_positions_measure_the_truth_without_a_lattice():
    rng = np.random.default_rng(0)
    yy, xx = np.mgrid[0:96, 0:96].astype(float)
    P = np.stack([xx + rng.uniform(-0.3, 0.3, xx.shape), yy + rng.uniform(-0.3, 0.3, xx.shape)], axis=-1)
    n = np.array([math.cos(0.3), math.sin(0.3)])
    img = 0.1 + 0.8 * ndtr(((P - 48.0) @ n) / 1.0)
    m = edge.measure(img, positions=P)
    assert m.normal_angle == pytest.approx(math.degrees(0.3), abs=ANGLE_TOL_DEG)
    assert _err(m, 1.0) <= LATTICE_TOL
    assert math.isnan(m.nyquist) and math.isnan(m.cutoff)  # no lattice, no sampling cutoff


# ----------------------------------------------------------------------------- long tails
def _airy_edge(n, normal, lam_n, sigma, offset=0.3, low=0.1, high=0.9):
    """Point samples of an edge blurred by a diffraction-limited circular pupil and a Gaussian.

    ESF(d) = 1/2 + int_0^f_c H(f) sin(2 pi f d) / (pi f) df, H = OTF x Gaussian
    (Gauss-Legendre on [0, f_c], interpolated from a 0.02 px grid of d).
    """
    optics = DiffractionOptics(wavelength=lam_n, f_number=1.0)
    fc = optics.cutoff
    x, w = np.polynomial.legendre.leggauss(1500)
    f, w = 0.5 * fc * (x + 1.0), 0.5 * fc * w
    h = optics.mtf_radial(f / fc) * targets.edge_mtf(f, sigma=sigma)
    yy, xx = np.mgrid[0:n, 0:n].astype(float)
    c = 0.5 * (n - 1)
    a = math.radians(normal)
    d = (xx - c) * math.cos(a) + (yy - c) * math.sin(a) - offset
    grid = np.arange(d.min() - 0.1, d.max() + 0.1, 0.02)
    esf = 0.5 + (np.sin(2 * np.pi * np.outer(grid, f)) / (np.pi * f)) @ (h * w)
    img = low + (high - low) * np.interp(d, grid, esf)

    def truth(freq):
        freq = np.asarray(freq, dtype=float)
        return optics.mtf_radial(freq / fc) * targets.edge_mtf(freq, sigma=sigma)

    return img, truth


@pytest.mark.parametrize("normal", [6.0, 21.0])
def test_diffraction_limited_edge_default_window(normal):
    img, truth = _airy_edge(256, normal, 2.0, 0.5)
    m = edge.measure(img)
    sel = m.frequency <= 0.5
    assert float(np.max(np.abs(m.mtf - truth(m.frequency))[sel])) <= AIRY_TOL
    # the window grew from the data to (nearly) the ROI
    assert m.window + m.taper > 100.0
    # the former fixed window from the edge width alone: the cut tails bias the MTF
    short = edge.measure(img, window=4.0, taper=2.0)
    assert float(np.max(np.abs(short.mtf - truth(short.frequency))[sel])) > 0.05


def test_compact_lsf_keeps_a_short_window():
    # a Gaussian ESF is on its plateaus a few sigma out: the window stays there
    for sigma in (0.5, 1.5):
        m = edge.measure(targets.edge(128, normal=7.0, sigma=sigma, dtype=np.uint16))
        assert m.window + m.taper < 6.0 * sigma + 1.0
    rng = np.random.default_rng(3)
    noisy = targets.edge(128, normal=7.0, sigma=1.0) + rng.normal(0.0, 0.008, (128, 128))
    m = edge.measure(noisy)
    assert m.window + m.taper < 6.0


def test_guard_cut_lsf_grows_the_window():
    # an ideal low-pass edge (sine-integral ESF): 1/x ringing, the window grows to the ROI
    from scipy.special import sici

    yy, xx = np.mgrid[0:160, 0:160].astype(float)
    a = math.radians(11.0)
    d = (xx - 79.5) * math.cos(a) + (yy - 79.5) * math.sin(a) - 0.2
    fc = 0.3
    img = 0.1 + 0.8 * (0.5 + sici(2 * np.pi * fc * d)[0] / np.pi)
    m = edge.measure(img)
    assert m.window + m.taper > 60.0
    f = m.frequency
    err = np.abs(m.mtf - (f < fc))[f <= 0.85 * fc]
    assert float(err.max()) <= 0.01


# ----------------------------------------------------------------------------- windows on products and kernels
#: A restored product (exact resampling: the cell's rect in its transfer, an
#: LSF ringing as 1/x), noise-free: the default measurement against the
#: product's predicted MTF (`Product.mtf_polar`) on [0, 1/(2X)], the band
#: about the cell's edge left out (`restore.STEP_BAND`). Found 0.0003-0.0013
#: over 8 directions with and without a target; a window as long as the ROI
#: allows gives 0.0003-0.003.
PRODUCT_TOL = 0.002
#: The same edge with the window cut at 12 X (X the product's pixel), where
#: its ringing is still measurable: the cut tails bias it by 0.005.
PRODUCT_CUT_BIAS = 0.004
#: Noise-free edges whose LSF is compact or rings over a bounded extent (a
#: wide Gaussian, a discrete low-pass or sharpening kernel of known transfer):
#: the spline's representation only (found below 1e-4).
KERNEL_TOL = 1e-3

#: A generic lattice (as tests/test_restore.py): pitch and line spacing that
#: divide nothing, rotated array, oblique scan.
GENERIC = Sensor.from_fill_factors(4.3, fill_factor=0.9, duty_cycle=0.8, line_spacing=3.7,
                                   scan_angle=75.0, array_angle=20.0)


@pytest.fixture(scope="module", params=[(33.0, False), (78.0, True)], ids=["exact", "to-0.2-at-Nyquist"])
def product(request):
    """A restored edge (normal `phi` from the array), its ROI, frequencies and predicted MTF."""
    from pushbroom import restore as R
    from pushbroom.restoration._verification import _edge_samples, _square_block

    phi, deconvolved = request.param
    lines, detectors = _square_block(GENERIC, 1000, 1.0)
    q, pos = _edge_samples(GENERIC, phi, size=1000, sigma=1.0, pixel_size=1.0, lines=lines, detectors=detectors)
    prod = R.restore(q, pos, GENERIC, target=R.target_nyquist(0.2) if deconvolved else None, noise=1e-6)
    X, (H, W) = prod.pixel_size, prod.image.shape
    f = np.linspace(0.0, 0.5 / X, 65)
    wc = float(prod.cutoff(phi))
    checked = ~((f > R.STEP_BAND[0] * wc) & (f < R.STEP_BAND[1] * wc))
    pred = targets.edge_mtf(f, sigma=1.0) * prod.mtf_polar(f, phi)
    roi = (int(0.1 * W), int(0.1 * H), int(0.8 * W), int(0.8 * H))
    return prod.image, X, roi, f, pred, checked


def test_restored_product_default_window_follows_the_ringing(product):
    img, X, roi, f, pred, checked = product
    m = edge.measure(img, pixel_size=X, roi=roi, frequencies=f)
    assert float(np.max(np.abs(m.mtf - pred)[checked])) <= PRODUCT_TOL
    assert m.window > 20.0 * X    # far beyond the erf width (~0.6 X): the ringing's measured extent
    cut = edge.measure(img, pixel_size=X, roi=roi, frequencies=f, window=12.0 * X, taper=12.0 * X)
    assert float(np.max(np.abs(cut.mtf - pred)[checked])) > PRODUCT_CUT_BIAS


def test_restored_product_in_a_small_roi_warns(product):
    img, X, _, f, _, _ = product
    # 60 x 60 samples about the edge: the ringing is still measurable at the ROI's border;
    # the window takes what the ROI holds along the normal, and says so
    H, W = img.shape
    m = edge.measure(img, pixel_size=X, roi=(W // 2 - 30, H // 2 - 30, 60, 60), frequencies=f)
    assert any("still approaches its plateaus" in w and "a larger ROI" in w for w in m.warnings)
    assert m.window + m.taper <= 30.0 * X * math.sqrt(2.0)


def _kernel_transfer(k, f, normal):
    """|sum_m k_m exp(-2 pi i f n.m)|: a discrete 2-D kernel's transfer at ``w = f n`` (exact, finite sum)."""
    r = k.shape[0] // 2
    my, mx = np.mgrid[-r:r + 1, -r:r + 1]
    a = math.radians(normal)
    phase = np.exp(-2j * np.pi * np.multiply.outer(f, mx * math.cos(a) + my * math.sin(a)))
    return np.abs((phase * k).sum(axis=(1, 2)))


def _lanczos_lowpass(fc, lobes=12):
    """A separable low-pass: a Lanczos-windowed sinc of cutoff `fc` (cycles per pixel), unit sum."""
    m = np.arange(-2 * lobes, 2 * lobes + 1)
    k1 = 2 * fc * np.sinc(2 * fc * m) * np.sinc(m / (2 * lobes))
    k1 /= k1.sum()
    return np.outer(k1, k1)


def _unsharp(amount, radius):
    """A sharpening kernel: (1 + amount) delta - amount Gaussian(radius), unit sum (negative lobes)."""
    R = int(4 * radius)
    my, mx = np.mgrid[-R:R + 1, -R:R + 1]
    g = np.exp(-(mx ** 2 + my ** 2) / (2.0 * radius ** 2))
    k = -amount * g / g.sum()
    k[R, R] += 1.0 + amount
    return k


@pytest.mark.parametrize("normal", [5.0, 33.0])
def test_ringing_and_wide_kernels_default_window(normal):
    # samples of an edge convolved with a discrete kernel k are samples of the edge blurred by k's
    # transfer K(w) = sum k_m e^{-2 pi i w.m}: the truth is the Gaussian's MTF times |K(f n)|
    n, f = 256, np.linspace(0.0, 0.5, 65)
    roi = (40, 40, n - 80, n - 80)     # clear of the convolution's borders
    base = targets.edge(n, normal=normal, sigma=0.6)
    for k, sigma in ((_lanczos_lowpass(0.3), 0.6), (_unsharp(1.5, 2.0), 1.2)):
        img = convolve(targets.edge(n, normal=normal, sigma=sigma) if sigma != 0.6 else base, k, mode="nearest")
        m = edge.measure(img, roi=roi, frequencies=f)
        truth = targets.edge_mtf(f, sigma=sigma) * _kernel_transfer(k, f, normal)
        assert float(np.max(np.abs(m.mtf - truth))) <= KERNEL_TOL
        assert not any("plateaus" in w for w in m.warnings)
    for sigma in (3.0, 5.0):       # a wide Gaussian blur: compact, the window from its width
        m = edge.measure(targets.edge(n, normal=normal, sigma=sigma, dtype=np.uint16), roi=roi, frequencies=f)
        assert float(np.max(np.abs(m.mtf - targets.edge_mtf(f, sigma=sigma)))) <= KERNEL_TOL
        assert 3.0 * sigma < m.window + m.taper < 6.0 * sigma + 1.0 and not m.warnings


# ----------------------------------------------------------------------------- clipping
#: 16-bit levels of the sharp edge of the clipping tests: far inside the range.
SHARP_LEVELS = (6000.0, 58000.0)


def _square_pixel_edge(n, normal, sigma, low, high, *, offset=0.23):
    """A step blurred by a Gaussian and integrated over square pixels (p = 1), in closed form.

    The square pixel projects onto the normal as the convolution of two boxes
    of widths ``c = |cos|`` and ``s = |sin|``; with ``H(x) = ((x^2 + sigma^2)
    Phi(x / sigma) + x sigma phi(x / sigma)) / 2``, the second antiderivative of
    the Gaussian's ESF, the pixel's value is the second difference
    ``[H(d + (c+s)/2) - H(d + (c-s)/2) - H(d - (c-s)/2) + H(d - (c+s)/2)] / (c s)``.
    Its MTF is ``exp(-2 pi^2 sigma^2 f^2) |sinc(f c) sinc(f s)|`` (`targets.edge_mtf`, area sampling).
    """
    a = math.radians(normal)
    c, s = abs(math.cos(a)), abs(math.sin(a))
    yy, xx = np.mgrid[0:n, 0:n].astype(float)
    d = (xx - (n - 1) / 2) * math.cos(a) + (yy - (n - 1) / 2) * math.sin(a) - offset

    def H(x):
        z = x / sigma
        return 0.5 * ((x * x + sigma * sigma) * ndtr(z) + x * sigma * np.exp(-0.5 * z * z) / math.sqrt(2 * math.pi))

    esf = (H(d + (c + s) / 2) - H(d + (c - s) / 2) - H(d - (c - s) / 2) + H(d - (c + s) / 2)) / (c * s)
    return low + (high - low) * esf


@pytest.mark.parametrize("normal", [2.0, 5.0, 10.0, 22.5, 30.0, 45.0])
def test_sharp_edge_inside_the_range_is_not_clipping(normal, tmp_path):
    cv2 = pytest.importorskip("cv2")
    exact = _square_pixel_edge(128, normal, 0.3, *SHARP_LEVELS)
    rng = np.random.default_rng(int(10 * normal))
    for noise in (0.0, 20.0):
        img = np.round(exact + rng.normal(0.0, noise, exact.shape)).astype(np.uint16)
        path = tmp_path / f"sharp_{noise:g}.png"
        cv2.imwrite(str(path), img)
        for given in (img, img.astype(float), path):
            m = edge.measure(given)
            assert not any("clipping" in w for w in m.warnings), (noise, type(given), m.warnings)
        if noise == 0.0 and normal != 45.0:     # the closed form is the truth
            assert _err(m, 0.3, normal=normal, sampling="area") <= FLOOR_GENERIC


@pytest.mark.parametrize("normal", [5.0, 22.5, 45.0])
def test_saturated_edge_is_clipping(normal, tmp_path):
    cv2 = pytest.importorskip("cv2")
    # levels beyond the 16-bit range, saturated at its limits
    img = np.clip(np.round(_square_pixel_edge(128, normal, 0.6, -3000.0, 70000.0)), 0, 65535).astype(np.uint16)
    path = tmp_path / "saturated.png"
    cv2.imwrite(str(path), img)
    for given in (img, path):
        assert any("clipping" in w for w in edge.measure(given).warnings)
    if normal == 45.0:
        return    # the projected samples fall 0.71 px apart: no sample near the plateau tells its cut
    # saturated inside the range (a 12-bit sensor in 16-bit words), or a float image cut flat
    twelve = np.clip(np.round(_square_pixel_edge(128, normal, 1.0, 400.0, 4500.0)), 0, 4095).astype(np.uint16)
    cut = np.clip(_square_pixel_edge(128, normal, 1.0, 0.0, 1.0), 0.05, 0.95)
    for given in (twelve, twelve.astype(float), cut):
        m = edge.measure(given)
        assert any("clipping: the ESF is cut flat" in w for w in m.warnings), m.warnings


def test_a_multiband_file_with_nodata_is_refused_as_several_bands(tmp_path):
    # the file's nodata mask is one band's: a three-band file gets the one-band error, not numpy's broadcast one
    rasterio = pytest.importorskip("rasterio")
    from rasterio.transform import Affine

    band = np.round(targets.edge(64, normal=5.0, sigma=1.0) * 1000).astype(np.uint16)
    band[:3, :3] = 0   # nodata pixels: the file has a mask
    path = tmp_path / "rgb.tif"
    with rasterio.open(path, "w", driver="GTiff", width=64, height=64, count=3, dtype="uint16", nodata=0,
                       crs="EPSG:32633", transform=Affine(2.0, 0.0, 500000.0, 0.0, -2.0, 4000000.0)) as ds:
        ds.write(np.stack([band, band, band]))
    for call in (edge.measure, edge.find_edges, edge.measure_edges):
        with pytest.raises(ValueError, match=r"^image must be a 2-D array \(one band\), got shape \(64, 64, 3\)$"):
            call(path)
