"""The stages of `edge.measure`, each on its own: closed forms and brute force."""

import math

import numpy as np
import pytest
from scipy.special import ndtr

from pushbroom import targets
from pushbroom.measure.edge import _esf, _measure, _numeric, _spline
from pushbroom.measure.edge import _stages as first_stages

#: The Hermite table of the normal CDF: h^4/384 max|Phi''''| with h = 1/128.
CDF_TOL = 2e-11
#: Banded solves against dense LAPACK: rounding only.
SOLVE_RTOL = 1e-10
#: An analytic erf edge fitted by the erf model: exact samples, so the fit
#: recovers the parameters to the solver's tolerance.
ERF_TOL = 1e-8
#: A cubic spline with knots at 1/8 px on an exact Gaussian ESF.
SPLINE_TOL = 1e-4


def _samples(img, p=1.0):
    h, w = img.shape
    rows, cols = np.mgrid[0:h, 0:w]
    P = np.stack([cols * p, rows * p], axis=-1).astype(float)
    return first_stages._samples(np.asarray(img, float), P, grid=True, origin=(0.0, 0.0), pixel_size=p)


def _erf_image(n, phi_deg, rho, sigma, lo=0.1, hi=0.9):
    yy, xx = np.mgrid[0:n, 0:n].astype(float)
    c = 0.5 * (n - 1)
    a = math.radians(phi_deg)
    d = (xx - c) * math.cos(a) + (yy - c) * math.sin(a) - rho
    return lo + (hi - lo) * ndtr(d / sigma)


# ----------------------------------------------------------------------------- numerics
def test_norm_cdf_matches_erfc():
    z = np.linspace(-12, 12, 20001)
    exact = np.array([0.5 * math.erfc(-v / math.sqrt(2)) for v in z])
    assert np.max(np.abs(_numeric._norm_cdf(z) - exact)) < CDF_TOL


def _random_band(n, rng):
    # the normal matrix of a cubic spline fit: B^T B + a small D3 penalty (banded SPD)
    u = rng.uniform(0, n - 3 - 1e-9, 40 * n)
    w = _spline._bspline_weights(u - np.floor(u))
    k0 = np.floor(u).astype(int)
    dense = np.zeros((n, n))
    for a in range(4):
        for b in range(4):
            np.add.at(dense, (k0 + a, k0 + b), w[a] * w[b])
    band = np.zeros((4, n))
    for k in range(4):
        band[3 - k, k:] = np.diag(dense, k)
    return dense, band


@pytest.mark.parametrize("n", [4, 5, 9, 60])
def test_banded_ldl_solves_against_dense(n):
    rng = np.random.default_rng(n)
    dense, band = _random_band(n, rng)
    factor = _spline._banded_ldl(band)
    rhs = rng.normal(size=n)
    np.testing.assert_allclose(_spline._ldl_solve(factor, rhs), np.linalg.solve(dense, rhs), rtol=SOLVE_RTOL, atol=1e-12)
    g = rng.normal(size=(n, 3)) + 1j * rng.normal(size=(n, 3))
    expect = np.real(np.sum(np.conj(g) * np.linalg.solve(dense, g), axis=0))
    np.testing.assert_allclose(_spline._ldl_quadratic(factor, g), expect, rtol=SOLVE_RTOL)
    np.testing.assert_allclose(_spline._ldl_quadratic(factor, g.real), expect - np.real(
        np.sum(g.imag * np.linalg.solve(dense, g.imag), axis=0)), rtol=SOLVE_RTOL)


@pytest.mark.parametrize("n", [1, 2, 7, 150])
def test_phases_and_dtft_match_direct_sums(n):
    f = np.linspace(0, 1.3, 129)
    step = 0.37
    direct = np.exp(-2j * np.pi * step * np.outer(np.arange(n), f))
    np.testing.assert_allclose(_numeric._phases(n, step, f), direct, atol=1e-12)
    a = np.random.default_rng(n).normal(size=n)
    np.testing.assert_allclose(_numeric._dtft(a, step, f), a @ direct, atol=1e-11)


def test_erf_fit_recovers_the_model_parameters():
    img = _erf_image(48, 12.0, 0.4, 1.3, lo=0.2, hi=0.7)
    S = _samples(img)
    phi, rho, lo, hi, s = first_stages._erf_fit((S.X, S.Y), S.v, math.radians(10.0), 0.0, 0.25, 0.6, 1.0)
    assert phi == pytest.approx(math.radians(12.0), abs=ERF_TOL)
    assert rho == pytest.approx(0.4, abs=ERF_TOL)
    assert (lo, hi, s) == pytest.approx((0.2, 0.7, 1.3), abs=ERF_TOL)


# ----------------------------------------------------------------------------- stages
def test_locate_finds_the_line_and_orients_it_dark_to_bright():
    for normal in (8.0, 100.0, 200.0, -70.0):
        S = _samples(targets.edge(96, normal=normal, sigma=1.0))
        loc = first_stages._locate(S)
        diff = (math.degrees(loc.phi) - normal + 180.0) % 360.0 - 180.0
        assert abs(diff) < 1.0  # centroids of a smoothed derivative: a first estimate
        assert loc.rows >= 90
        assert loc.low == pytest.approx(0.1, abs=1e-3) and loc.high == pytest.approx(0.9, abs=1e-3)


def test_locate_refuses_flat_and_noisy_rois():
    with pytest.raises(ValueError, match="flat"):
        first_stages._locate(_samples(np.full((32, 32), 0.3)))
    rng = np.random.default_rng(1)
    with pytest.raises(ValueError, match="below 5x the noise"):
        first_stages._locate(_samples(rng.normal(0.5, 0.1, (64, 64))))


def test_fit_edge_is_exact_on_an_erf_edge():
    img = _erf_image(64, 23.0, -1.7, 0.9)
    S = _samples(img)
    fit = first_stages._fit_edge(S, first_stages._locate(S))
    assert fit.phi == pytest.approx(math.radians(23.0), abs=ERF_TOL)
    # rho is measured from the centroid, which is the image centre here
    assert fit.rho == pytest.approx(-1.7, abs=ERF_TOL)
    assert (fit.low, fit.high, fit.width) == pytest.approx((0.1, 0.9, 0.9), abs=ERF_TOL)
    assert fit.contrast == pytest.approx(0.8, abs=ERF_TOL)


def test_fit_edge_refuses_a_gradient():
    yy, xx = np.mgrid[0:64, 0:64].astype(float)
    S = _samples(0.1 + 0.8 * ndtr((xx - 31.5 + 0.1 * yy) / 12.0))
    with pytest.raises(ValueError, match="not short against"):
        first_stages._fit_edge(S, first_stages._locate(S))


def test_choose_window_closed_forms():
    img = _erf_image(96, 7.0, 0.3, 1.2)
    S = _samples(img)
    fit = first_stages._fit_edge(S, first_stages._locate(S))
    d = first_stages._distance(S, fit.phi, fit.rho)
    # a clean edge (contrast-to-noise >= 1000): flat 3 s + p/2, taper 1.5 s + p/2
    win = first_stages._choose_window(S, fit, d, 1e-9)
    assert win.flat == pytest.approx(3.0 * 1.2 + 0.5, rel=1e-6)
    assert win.taper == pytest.approx(1.5 * 1.2 + 0.5, rel=1e-6)
    assert win.total == win.flat + win.taper and win.tails is None
    # contrast-to-noise 100 (noise of 1 % of the contrast): flat 2.5 s + p/4, taper s + p/4
    Sn = _samples(img + np.random.default_rng(2).normal(0.0, 0.008, img.shape))
    fn = first_stages._fit_edge(Sn, first_stages._locate(Sn))
    win = first_stages._choose_window(Sn, fn, first_stages._distance(Sn, fn.phi, fn.rho), 0.008)
    assert win.flat == pytest.approx(2.5 * fn.width + 0.25, rel=1e-9)
    assert win.taper == pytest.approx(fn.width + 0.25, rel=1e-9)
    # explicit: taper max(W/4, 1.5 s + p/2), or as given
    assert first_stages._choose_window(S, fit, d, 1e-9, window=20.0).taper == pytest.approx(5.0)
    assert first_stages._choose_window(S, fit, d, 1e-9, window=2.0).taper == pytest.approx(1.5 * 1.2 + 0.5, rel=1e-6)
    assert first_stages._choose_window(S, fit, d, 1e-9, window=2.0, taper=0.7).taper == 0.7


def test_check_single_edge():
    img = targets.bars(128, frequency=1 / 64, normal=6.0, sigma=1.0)
    S = _samples(img[:, 40:88])
    fit = first_stages._fit_edge(S, first_stages._locate(S))
    first_stages._check_single_edge(S, fit, first_stages._distance(S, fit.phi, fit.rho))  # one edge: passes
    S = _samples(img)
    fit = first_stages._fit_edge(S, first_stages._locate(S))
    with pytest.raises(ValueError, match="more than one edge"):
        first_stages._check_single_edge(S, fit, first_stages._distance(S, fit.phi, fit.rho))


def _stages(img, **kw):
    S = _samples(img)
    fit = first_stages._fit_edge(S, first_stages._locate(S))
    d = first_stages._distance(S, fit.phi, fit.rho)
    win = first_stages._choose_window(S, fit, d, 1e-9, **kw)
    return S, fit, d, win


def test_fit_esf_spline_matches_the_analytic_esf():
    S, fit, d, win = _stages(_erf_image(96, 9.0, 0.3, 1.0))
    esf = _esf._fit_esf(S, d, win, 0.125)
    assert esf.method == "spline" and esf.empty == 0
    x = np.linspace(-win.flat, win.flat, 301)
    assert np.max(np.abs(esf(x) - (0.1 + 0.8 * ndtr(x)))) < SPLINE_TOL
    slope = 0.8 * np.exp(-0.5 * x * x) / math.sqrt(2 * math.pi)
    assert np.max(np.abs(esf(x, derivative=True) - slope)) < 10 * SPLINE_TOL
    assert np.all(np.abs(d[esf.selected]) < win.total)


def test_fit_esf_degenerate_at_45_deg_holds_the_exact_node_values():
    S, fit, d, win = _stages(_erf_image(64, 45.0, 0.0, 1.0))
    esf = _esf._fit_esf(S, d, win, 0.125)
    assert esf.method == "degenerate"
    assert esf.knot == pytest.approx(1 / math.sqrt(2), rel=1e-9)
    np.testing.assert_allclose(esf.value, 0.1 + 0.8 * ndtr(esf.position), atol=1e-9)


def test_refine_line_removes_an_angle_error():
    img = _erf_image(96, 14.0, 0.2, 1.0)
    S, fit, d, win = _stages(img)
    esf = _esf._fit_esf(S, d, win, 0.125)
    off = 2e-3  # rad: rebuild the distances from a wrong angle, refine against the ESF
    d_off = first_stages._distance(S, fit.phi + off, fit.rho)
    esf_off = _esf._fit_esf(S, d_off, win, 0.125)
    phi, rho = _esf._refine_line(S, fit.phi + off, fit.rho, d_off, esf_off, win.flat)
    assert abs(phi - math.radians(14.0)) < 0.05 * off
    assert rho == pytest.approx(0.2, abs=1e-3)
    assert esf is not None


def test_transfer_of_a_gaussian_edge_and_its_debias():
    S, fit, d, win = _stages(_erf_image(128, 9.0, 0.3, 1.0))
    esf = _esf._fit_esf(S, d, win, 0.125)
    tr = _esf._transfer(esf, win, fit.contrast, 0.0)
    f = np.linspace(0, 0.5, 51)
    assert np.max(np.abs(tr(f) - targets.edge_mtf(f, sigma=1.0))) < 1e-3
    assert tr([0.0])[0] == pytest.approx(1.0)
    assert np.trapezoid(tr.lsf, tr.lsf_position) == pytest.approx(1.0, abs=1e-3)
    # noise power is subtracted: never above the plain estimate, equal without noise
    np.testing.assert_allclose(tr(f, debias=True), tr(f), atol=1e-12)
    noisy = _esf._transfer(esf, win, fit.contrast, 0.01)
    assert np.all(noisy(f, debias=True) <= noisy(f) + 1e-15)
    assert noisy(f, debias=True)[-1] < noisy(f)[-1]


def test_transfer_degenerate_is_nan_beyond_the_fold():
    S, fit, d, win = _stages(_erf_image(64, 45.0, 0.0, 1.0))
    tr = _esf._transfer(_esf._fit_esf(S, d, win, 0.125), win, fit.contrast, 0.0)
    assert tr.fold == pytest.approx(1 / math.sqrt(2), rel=1e-9)
    m = tr([0.2, 0.9])
    assert m[0] == pytest.approx(float(targets.edge_mtf(0.2, sigma=1.0)), abs=1e-3) and np.isnan(m[1])


def test_mtf50_closed_form():
    sigma = 1.1

    def gauss(f):
        return np.exp(-2 * np.pi ** 2 * sigma ** 2 * np.asarray(f) ** 2)

    expect = math.sqrt(math.log(2) / (2 * math.pi ** 2 * sigma ** 2))
    assert _esf._mtf50(gauss, 1.0) == pytest.approx(expect, rel=1e-5)
    assert math.isnan(_esf._mtf50(gauss, 0.5 * expect))


def test_cell_cutoff_and_edge_angle_on_a_square_grid():
    r1, r2 = np.array([1.0, 0.0]), np.array([0.0, 1.0])
    for a in (0.0, 10.0, 33.0, 45.0):
        n = np.array([math.cos(math.radians(a)), math.sin(math.radians(a))])
        expect = 0.5 / max(abs(n[0]), abs(n[1]))
        assert _esf._cell_cutoff(n, r1, r2) == pytest.approx(expect)
        assert _esf._edge_angle(np.array([-n[1], n[0]]), r1, r2) == pytest.approx(min(a, 90 - a), abs=1e-6)


def test_quality_flags():
    rng = np.random.default_rng(5)
    img = _erf_image(96, 6.0, 0.0, 1.0, lo=0.4, hi=0.6) + rng.normal(0, 0.01, (96, 96))
    S, fit, d, win = _stages(img)
    esf = _esf._fit_esf(S, d, win, 0.125)
    w = _measure._quality(S, fit, d, esf, win, oversampling=10.0, noise=0.01, rows=12)
    assert any("contrast-to-noise ratio 20" in x for x in w)
    assert any("short edge: 12 rows" in x for x in w)
    assert not any("phase coverage" in x for x in w)
    w = _measure._quality(S, fit, d, esf, win, oversampling=2.0, noise=0.0, rows=96)
    assert any("phase coverage: oversampling 2.00x" in x for x in w)
