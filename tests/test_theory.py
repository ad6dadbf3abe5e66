"""Closed-form MTF theory (Gu 1982, eqs. (18)-(27)) against closed forms,
brute-force integrals of the paper's own definitions, and invariants."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose
from scipy.integrate import quad
from scipy.optimize import brentq

from pushbroom import Sensor, theory

# --------------------------------------------------------------------------- tolerances
#: Same closed form evaluated in a different order (image frame vs polar form,
#: rotated frames): a few ulps of the sinc arguments.
CLOSED_FORM_RTOL = 1e-12
#: scipy.integrate.quad on smooth integrands, asked for epsrel=1e-12; the
#: sinc^2 tails are integrated in panels between zeros.
QUAD_RTOL = 1e-9
#: Points closer than this (in units of w.r) to a guard-cell edge are left out
#: of comparisons of rect factors: the open edge is a measure-zero set on which
#: two floating-point routes may round to different sides.
EDGE_MARGIN = 1e-9
#: Direct numerical evaluation of eq. (4) with 24-point Gauss-Legendre in t,
#: x', y' of a single sinusoid: the integrand is a trigonometric polynomial of
#: low degree on each axis, so the rule is exact to rounding.
EQ4_ATOL = 1e-12
#: Truncated inverse Fourier integral of the smear transfer (|w| < W with
#: W v tau = 400): Gibbs ripple ~ 1/(pi^2 W d) at distance d from a jump;
#: at d >= 0.1 v tau that is below 0.003 of the box height.
GIBBS_ATOL = 0.01
#: Discretised line-spread function (grid step h, smallest box 800 h): the
#: box edges are resolved to h, a relative error of order h / width.
GRID_RTOL = 5e-3
#: isotropy() samples phi every 0.05 deg; docs/theory.md sec. 8 quotes 3 digits.
ISOTROPY_ATOL = 5e-4

SINC_HALF_ROOT = brentq(lambda x: np.sinc(x) - 0.5, 0.1, 0.9, xtol=1e-15)  # 0.60335...


def rect_open(x):
    return (np.abs(x) < 0.5).astype(float)


def make(c=1.0, a=1.0, b=1.0, v=1.0, tau=1.0, T=1.0, theta=90.0, alpha=0.0):
    return Sensor(pitch=c, aperture_length=a, aperture_width=b, scan_speed=v,
                  integration_time=tau, line_period=T, scan_angle=theta, array_angle=alpha)


#: Sensors at theta = 90 with every kind of asymmetry (a < c, tau < T, b != a,
#: v != 1, rotated arrays); the frame of eqs. (22)/(23) turns with i.
SENSORS_90 = [
    make(),
    make(c=2.0, a=1.5, b=2.5, v=1.0, tau=1.2, T=2.0),
    make(c=1.0, a=0.6, b=0.8, v=3.0, tau=0.2, T=0.5, alpha=30.0),
    make(c=5.0, a=5.0, b=1.0, v=0.5, tau=4.0, T=9.0, alpha=-117.0),
    make(c=0.3, a=0.1, b=0.7, v=2.0, tau=0.05, T=0.25, theta=-90.0, alpha=200.0),
]


def _w_grid(cut):
    """Frequencies from 0 to 1.6 x cutoff, avoiding the open edge itself."""
    w = np.linspace(0.0, 1.6 * cut, 397)
    return w[np.abs(np.abs(w / cut) - 1.0) > 1e-6]


# --------------------------------------------------------------------------- eqs. (22)/(23)
@pytest.mark.parametrize("s", SENSORS_90, ids=range(len(SENSORS_90)))
def test_eq23_along_array_theta90(s):
    c, a = s.pitch, s.aperture_length
    w = _w_grid(1 / (2 * c))
    expected = np.sinc(w * a) * rect_open(w * c)
    i = s.array_direction
    assert_allclose(theory.mtf(s, w * i[0], w * i[1]), expected, rtol=CLOSED_FORM_RTOL, atol=1e-15)
    assert_allclose(theory.mtf_polar(s, w, 0.0), expected, rtol=CLOSED_FORM_RTOL, atol=1e-15)
    assert_allclose(theory.mtf_polar(s, w, 180.0), expected, rtol=CLOSED_FORM_RTOL, atol=1e-15)


@pytest.mark.parametrize("s", SENSORS_90, ids=range(len(SENSORS_90)))
def test_eq23_across_array_theta90(s):
    b, v, tau, T = s.aperture_width, s.scan_speed, s.integration_time, s.line_period
    w = _w_grid(1 / (2 * v * T))
    expected = np.abs(np.sinc(w * v * tau) * np.sinc(w * b)) * rect_open(w * v * T)
    j = s.cross_direction
    assert_allclose(theory.mtf(s, w * j[0], w * j[1]), expected, rtol=CLOSED_FORM_RTOL, atol=1e-15)
    assert_allclose(theory.mtf_polar(s, w, 90.0), expected, rtol=CLOSED_FORM_RTOL, atol=1e-15)


@pytest.mark.parametrize("s", SENSORS_90, ids=range(len(SENSORS_90)))
def test_eq22_without_guard_theta90(s):
    """Without the sampling factors eq. (23) reduces to the classic eq. (22)."""
    w = np.linspace(0, 3 / s.pitch, 101)
    assert_allclose(theory.mtf_polar(s, w, 0.0, guard=False), np.abs(np.sinc(w * s.aperture_length)),
                    rtol=CLOSED_FORM_RTOL, atol=1e-15)
    expected = np.abs(np.sinc(w * s.scan_speed * s.integration_time) * np.sinc(w * s.aperture_width))
    assert_allclose(theory.mtf_polar(s, w, 90.0, guard=False), expected, rtol=CLOSED_FORM_RTOL, atol=1e-15)


def test_eq21_oblique_closed_form():
    """eq. (21) with the c restored in rect(w c cos phi) (docs/theory.md sec. 4)."""
    s = make(c=2.0, a=1.7, b=1.1, v=1.5, tau=0.9, T=1.2, theta=55.0, alpha=12.0)
    w = np.linspace(0, 0.6, 201)[:, None]
    phi = np.array([0.0, 20.0, 55.0, 100.0, 145.0])[None, :]
    ph, th = np.radians(phi), math.radians(55.0)
    expected = (np.abs(np.sinc(w * 1.5 * 0.9 * np.cos(ph - th)) * np.sinc(w * 1.7 * np.cos(ph))
                       * np.sinc(w * 1.1 * np.sin(ph)))
                * rect_open(w * 2.0 * np.cos(ph)) * rect_open(w * 1.5 * 1.2 * np.cos(ph - th)))
    assert_allclose(theory.mtf_polar(s, w, phi), expected, rtol=CLOSED_FORM_RTOL, atol=1e-15)


# --------------------------------------------------------------------------- eq. (24)
@pytest.mark.parametrize("s", SENSORS_90, ids=range(len(SENSORS_90)))
def test_eq24_nyquist_values_theta90(s):
    c, a, b = s.pitch, s.aperture_length, s.aperture_width
    v, tau, T = s.scan_speed, s.integration_time, s.line_period
    assert_allclose(theory.nyquist_mtf(s, 0.0), np.sinc(a / (2 * c)), rtol=CLOSED_FORM_RTOL)
    assert_allclose(theory.nyquist_mtf(s, 90.0), np.sinc(tau / (2 * T)) * np.sinc(b / (2 * v * T)),
                    rtol=CLOSED_FORM_RTOL)
    assert_allclose(theory.cutoff(s, [0.0, 90.0]), [1 / (2 * c), 1 / (2 * v * T)], rtol=CLOSED_FORM_RTOL)


def test_nyquist_mtf_is_the_limit_from_inside_and_guard_drops_to_zero():
    s = make(c=1.0, a=0.9, b=1.2, v=1.0, tau=0.8, T=1.1, theta=60.0, alpha=10.0)
    phi = np.linspace(0, 179, 37)
    cut = theory.cutoff(s, phi)
    inside = theory.mtf_polar(s, cut * (1 - 1e-9), phi)
    assert_allclose(inside, theory.nyquist_mtf(s, phi), rtol=1e-7)
    assert np.all(theory.mtf_polar(s, cut * (1 + 1e-9), phi) == 0.0)


# --------------------------------------------------------------------------- eqs. (25)-(27)
def _quad_panels(f, lo, hi, step):
    """int_lo^hi f, split into panels of width `step` (between sinc zeros)."""
    edges = np.append(np.arange(lo, hi, step), hi)
    return sum(quad(f, x0, x1, epsabs=0, epsrel=1e-12, limit=200)[0] for x0, x1 in zip(edges[:-1], edges[1:]))


@pytest.mark.parametrize("s", SENSORS_90, ids=range(len(SENSORS_90)))
def test_eq26_equivalent_bandwidth_along_array(s):
    c, a = s.pitch, s.aperture_length
    ref = quad(lambda w: np.sinc(w * a) ** 2, 0, 1 / (2 * c), epsabs=0, epsrel=1e-13)[0]
    assert_allclose(theory.equivalent_bandwidth(s, 0.0), ref, rtol=QUAD_RTOL)


@pytest.mark.parametrize("s", SENSORS_90, ids=range(len(SENSORS_90)))
def test_eq27_without_guard_is_exactly_half_over_a(s):
    assert_allclose(theory.equivalent_bandwidth(s, 0.0, guard=False), 1 / (2 * s.aperture_length),
                    rtol=CLOSED_FORM_RTOL)


def test_eq26_tends_to_eq27_as_sampling_refines():
    """N_e grows as c shrinks, and N_e + the tail beyond 1/(2c) is 1/(2a).

    The paper's limit c -> 0 at fixed a needs a > c, which photosites cannot
    do (a <= c); what the model can check is that the guard-cell integral is
    eq. (27) minus exactly the part of the sinc^2 beyond the cutoff, and that
    it increases toward 1/(2a) as c decreases to a.
    """
    a = 1.0
    pitches = [4.0, 2.0, 1.5, 1.0]
    ne = [float(theory.equivalent_bandwidth(make(c=c, a=a), 0.0)) for c in pitches]
    assert all(x < y for x, y in zip(ne, ne[1:]))
    for c, n in zip(pitches, ne):
        tail = _quad_panels(lambda w: np.sinc(w * a) ** 2, 1 / (2 * c), 2000.0, 1.0)
        tail += 1 / (2 * math.pi**2 * a**2 * 2000.0)  # mean of sin^2 over the rest: 1/2 * 1/(pi a w)^2
        assert_allclose(n + tail, 1 / (2 * a), rtol=1e-6)


OBLIQUE = [
    (make(c=1.0, a=0.8, b=1.3, v=1.0, tau=0.7, T=1.0, theta=60.0), 10.0),
    (make(c=1.0, a=0.8, b=1.3, v=1.0, tau=0.7, T=1.0, theta=60.0), 135.0),
    (make(c=2.0, a=1.0, b=3.0, v=2.0, tau=0.5, T=1.0, theta=-40.0, alpha=25.0), 70.0),
    (make(c=1.0, a=1.0, b=1.0, v=1.0, tau=1.0, T=1.0, theta=45.0), 100.0),
]


@pytest.mark.parametrize("s, phi", OBLIQUE)
def test_equivalent_bandwidth_without_guard_against_quad(s, phi):
    longest = max(abs(float(x)) for x in theory.direction_factors(s, phi)[:3])
    f = lambda w: float(theory.mtf_polar(s, w, phi, guard=False)) ** 2  # noqa: E731
    # three non-degenerate sincs: the integrand decays like w^-6, the rest is < 1e-14
    ref = _quad_panels(f, 0.0, 300.0 / longest, 1.0 / longest)
    assert_allclose(theory.equivalent_bandwidth(s, phi, guard=False), ref, rtol=QUAD_RTOL)


@pytest.mark.parametrize("s, phi", OBLIQUE)
def test_equivalent_bandwidth_with_guard_against_quad(s, phi):
    cut = float(theory.cutoff(s, phi))
    f = lambda w: float(theory.mtf_polar(s, w, phi, guard=False)) ** 2  # noqa: E731
    ref = _quad_panels(f, 0.0, cut, cut / 8)
    assert_allclose(theory.equivalent_bandwidth(s, phi), ref, rtol=QUAD_RTOL)


def test_equivalent_bandwidth_without_guard_disparate_widths():
    """Projected widths 0.707, 7e-5, 7e-5: brute force on a discretised LSF."""
    s = make(c=1.0, a=1e-4, b=1.0, v=1.0, tau=1e-4, T=1.0)
    phi = 45.0
    la, lb, lvt = (abs(float(x)) for x in theory.direction_factors(s, phi)[:3])
    h = min(la, lb, lvt) / 800
    boxes = [np.full(max(1, round(L / h)), 1.0 / round(L / h)) for L in (la, lb, lvt)]
    lsf = np.convolve(np.convolve(boxes[1], boxes[0]), boxes[2]) / h  # density, unit area
    ref = 0.5 * np.sum(lsf**2) * h
    got = float(theory.equivalent_bandwidth(s, phi, guard=False))
    assert_allclose(got, ref, rtol=GRID_RTOL)
    assert got < 1 / (2 * lb)  # the small boxes can only lower N_e


def test_equivalent_bandwidth_broadcasts():
    s = make(c=1.0, a=0.8, b=1.3, v=1.0, tau=0.7, T=1.0, theta=60.0)
    phi = np.array([[0.0, 30.0], [60.0, 90.0]])
    out = theory.equivalent_bandwidth(s, phi)
    assert out.shape == (2, 2)
    assert_allclose(out[1, 0], theory.equivalent_bandwidth(s, 60.0), rtol=0)


# --------------------------------------------------------------------------- phase
def test_phase_slope_along_scan_is_minus_pi_v_tau():
    s = make(c=1.0, a=0.9, b=0.9, v=2.0, tau=0.4, T=0.5, theta=70.0, alpha=15.0)
    u = s.velocity / np.linalg.norm(s.velocity)
    w = np.linspace(1e-3, 0.3, 50)
    h = theory.transfer(s, w * u[0], w * u[1], guard=False)
    slope = np.gradient(np.unwrap(np.angle(h)), w)
    assert_allclose(slope, -math.pi * s.scan_speed * s.integration_time, rtol=1e-9)
    # across the scan there is no phase at all
    n = np.array([-u[1], u[0]])
    hn = theory.transfer(s, w * n[0], w * n[1], guard=False)
    assert np.all(np.abs(np.angle(hn)) < 1e-12)


def test_inverse_transform_of_smear_is_box_behind_readout():
    """With a negligible aperture, H along v is the smear alone; its inverse
    Fourier transform is the box [0, v tau] along v: a point at the origin is
    recorded by readouts up to v tau ahead, i.e. a readout at r sees the scene
    over [r - v tau, r], centred at r - v tau / 2 (docs/theory.md sec. 2)."""
    s = make(c=1.0, a=1e-9, b=1e-9, v=1.0, tau=0.5, T=1.0, theta=90.0, alpha=0.0)
    vt = s.scan_speed * s.integration_time
    W = 400.0 / vt
    w = np.linspace(-W, W, 400_001)
    dw = w[1] - w[0]
    u = s.velocity / s.scan_speed
    H = theory.transfer(s, w * u[0], w * u[1], guard=False)
    x = np.linspace(-vt, 2 * vt, 61)
    psf = (H[None, :] * np.exp(2j * np.pi * w[None, :] * x[:, None])).sum(axis=1).real * dw
    inside = (x > 0.1 * vt) & (x < 0.9 * vt)
    outside = (x < -0.1 * vt) | (x > 1.1 * vt)
    assert_allclose(psf[inside] * vt, 1.0, atol=GIBBS_ATOL)
    assert_allclose(psf[outside] * vt, 0.0, atol=GIBBS_ATOL)


@pytest.mark.parametrize("theta, alpha", [(90.0, 0.0), (60.0, 20.0), (-35.0, 110.0)])
def test_transfer_matches_direct_integration_of_eq4(theta, alpha):
    """q(r_mn) of eq. (4) for f = cos(2 pi w.r + p0), integrated numerically
    over t, x', y', equals Re[H(w) exp(i (2 pi w.r_mn + p0))]."""
    s = make(c=1.0, a=0.8, b=1.4, v=1.3, tau=0.6, T=0.9, theta=theta, alpha=alpha)
    x, wt = np.polynomial.legendre.leggauss(24)
    t = 0.5 * s.integration_time * (x + 1)
    xs = 0.5 * s.aperture_length * x
    ys = 0.5 * s.aperture_width * x
    weights = np.einsum("i,j,k->ijk", wt, wt, wt) / 8.0  # mean over [0,tau] x [-a/2,a/2] x [-b/2,b/2]
    i, j, v = s.array_direction, s.cross_direction, s.velocity
    r1, r2 = s.lattice_vectors
    rng = np.random.default_rng(4)
    for wx, wy in rng.uniform(-0.45, 0.45, size=(6, 2)):
        p0 = rng.uniform(0, 2 * np.pi)
        H = complex(theory.transfer(s, wx, wy, guard=False))
        for m, n in [(0, 0), (3, -2), (-5, 7)]:
            r = m * r1 + n * r2
            # scene points r_mn - v t - r', r' = x' i + y' j  (eq. (4))
            pts = (r[None, None, None, :] - t[:, None, None, None] * v
                   - xs[None, :, None, None] * i - ys[None, None, :, None] * j)
            q = np.sum(weights * np.cos(2 * np.pi * (pts[..., 0] * wx + pts[..., 1] * wy) + p0))
            expected = (H * np.exp(1j * (2 * np.pi * (wx * r[0] + wy * r[1]) + p0))).real
            assert q == pytest.approx(expected, abs=EQ4_ATOL)


# --------------------------------------------------------------------------- invariants
angles = st.floats(5.0, 175.0) | st.floats(-175.0, -5.0)


@st.composite
def sensors(draw):
    c = draw(st.floats(0.1, 10.0))
    T = draw(st.floats(0.1, 10.0))
    return Sensor(
        pitch=c,
        aperture_length=c * draw(st.floats(0.05, 1.0)),
        aperture_width=c * draw(st.floats(0.05, 3.0)),
        scan_speed=draw(st.floats(0.1, 10.0)),
        integration_time=T * draw(st.floats(0.05, 1.0)),
        line_period=T,
        scan_angle=draw(angles),
        array_angle=draw(st.floats(-180.0, 180.0)),
    )


def _freq(s, draw_u1, draw_u2):
    """Image-frame frequency with w.r1 = u1, w.r2 = u2."""
    w1, w2 = s.reciprocal_vectors
    return draw_u1 * w1 + draw_u2 * w2


unit = st.floats(-3.0, 3.0)


@settings(max_examples=60, deadline=None)
@given(sensors(), unit, unit)
def test_mtf_zero_one_symmetric_and_hermitian(s, u1, u2):
    assert float(theory.mtf(s, 0.0, 0.0)) == 1.0
    assert complex(theory.transfer(s, 0.0, 0.0)) == 1.0
    wx, wy = _freq(s, u1, u2)
    for guard in (True, False):
        assert theory.mtf(s, wx, wy, guard=guard) == pytest.approx(float(theory.mtf(s, -wx, -wy, guard=guard)),
                                                                   rel=CLOSED_FORM_RTOL, abs=1e-15)
        h, hm = complex(theory.transfer(s, wx, wy, guard=guard)), complex(theory.transfer(s, -wx, -wy, guard=guard))
        assert hm == pytest.approx(h.conjugate(), rel=CLOSED_FORM_RTOL, abs=1e-15)
    assert 0.0 <= float(theory.mtf(s, wx, wy, guard=False)) <= 1.0


@settings(max_examples=100, deadline=None)
@given(sensors())
def test_reciprocal_lattice_and_cell_area(s):
    r = s.lattice_vectors
    w = s.reciprocal_vectors
    dots = np.array([[w[l] @ r[k] for k in range(2)] for l in range(2)])
    assert_allclose(dots, np.eye(2), atol=1e-12)
    cross_w = abs(w[0][0] * w[1][1] - w[0][1] * w[1][0])
    assert s.cell_area == pytest.approx(1.0 / cross_w, rel=1e-12)
    assert s.cell_area == pytest.approx(s.pitch * s.scan_speed * s.line_period
                                        * abs(math.sin(math.radians(s.scan_angle))), rel=1e-12)


@settings(max_examples=100, deadline=None)
@given(sensors(), st.floats(-20.0, 20.0), st.floats(-20.0, 20.0))
def test_guard_cell_translates_tile_the_plane_once(s, u1, u2):
    """Exactly one translate w - p w1 - q w2 lies in the open cell (A-5)."""
    # the edges |w.r| = 1/2 (mod 1) are a measure-zero set: step off them
    assume(abs(abs(u1 % 1.0 - 0.5)) > EDGE_MARGIN and abs(abs(u2 % 1.0 - 0.5)) > EDGE_MARGIN)
    wx, wy = _freq(s, u1, u2)
    w1, w2 = s.reciprocal_vectors
    p, q = np.meshgrid(np.arange(-23, 24), np.arange(-23, 24), indexing="ij")
    inside = theory.in_guard_cell(s, wx - p * w1[0] - q * w2[0], wy - p * w1[1] - q * w2[1])
    hits = list(zip(p[inside].tolist(), q[inside].tolist()))
    assert len(hits) == 1
    fx, fy = theory.fold(s, wx, wy)
    assert bool(theory.in_guard_cell(s, fx, fy))
    p, q = hits[0]
    assert_allclose([fx, fy], [wx - p * w1[0] - q * w2[0], wy - p * w1[1] - q * w2[1]], atol=1e-9)


def test_fold_sends_edges_to_minus_half():
    s = make(theta=60.0, alpha=10.0)
    w1, w2 = s.reciprocal_vectors
    fx, fy = theory.fold(s, *(0.5 * w1 + 2.0 * w2))
    _, _, _, u1, u2 = theory._dots(s, fx, fy)
    assert u1 == pytest.approx(-0.5, abs=1e-12) and u2 == pytest.approx(0.0, abs=1e-12)


@settings(max_examples=100, deadline=None)
@given(sensors(), st.floats(0.0, 2.0), st.floats(-360.0, 360.0))
def test_mtf_polar_agrees_with_mtf(s, wc, phi):
    w = wc / s.pitch
    ang = math.radians(phi + s.array_angle)
    wx, wy = w * math.cos(ang), w * math.sin(ang)
    _, _, _, u1, u2 = theory._dots(s, wx, wy)
    assume(abs(abs(u1) - 0.5) > EDGE_MARGIN and abs(abs(u2) - 0.5) > EDGE_MARGIN)
    for guard in (True, False):
        assert float(theory.mtf_polar(s, w, phi, guard=guard)) == pytest.approx(
            float(theory.mtf(s, wx, wy, guard=guard)), rel=1e-10, abs=1e-14)


@settings(max_examples=100, deadline=None)
@given(sensors(), st.floats(0.0, 180.0))
def test_cutoff_is_distance_to_cell_edge(s, phi):
    cut = float(theory.cutoff(s, phi))
    ang = math.radians(phi + s.array_angle)
    d = np.array([math.cos(ang), math.sin(ang)])
    r1, r2 = s.lattice_vectors
    edge = max(abs(cut * d @ r1), abs(cut * d @ r2))
    assert edge == pytest.approx(0.5, rel=1e-12)
    assert bool(theory.in_guard_cell(s, *(cut * (1 - 1e-9) * d)))
    assert not bool(theory.in_guard_cell(s, *(cut * (1 + 1e-9) * d)))


def test_cutoff_broadcasts_and_matches_formula():
    s = make(c=2.0, v=1.5, T=1.0, theta=50.0)
    phi = np.linspace(0, 180, 19)
    ph = np.radians(phi)
    with np.errstate(divide="ignore"):
        expected = np.minimum(1 / (2 * 2.0 * np.abs(np.cos(ph))), 1 / (2 * 1.5 * np.abs(np.cos(ph - math.radians(50)))))
    assert_allclose(theory.cutoff(s, phi), expected, rtol=CLOSED_FORM_RTOL)


# --------------------------------------------------------------------------- mtf50
def test_mtf50_closed_form_along_array():
    s = make(c=1.0, a=0.7)
    # along i at theta 90 the MTF is sinc(w a): the root is x0 / a
    assert_allclose(theory.mtf50(s, 0.0, guard=False), SINC_HALF_ROOT / 0.7, rtol=1e-12)
    # the cutoff 1/(2c) = 0.5 lies below x0/a = 0.862: with the guard there is no crossing
    assert np.isnan(theory.mtf50(s, 0.0))


@pytest.mark.parametrize("s, phi", OBLIQUE + [(make(c=1.0, a=1.0, b=2.9, v=1, tau=1, T=1), 70.0)])
def test_mtf50_is_the_first_crossing(s, phi):
    w50 = float(theory.mtf50(s, phi, guard=False))
    assert float(theory.mtf_polar(s, w50, phi, guard=False)) == pytest.approx(0.5, abs=1e-12)
    below = np.linspace(0, w50, 2001)[:-1]
    assert np.all(theory.mtf_polar(s, below, phi, guard=False) > 0.5)
    guarded = float(theory.mtf50(s, phi))
    if w50 < float(theory.cutoff(s, phi)):
        assert guarded == pytest.approx(w50, rel=1e-12)
    else:
        assert math.isnan(guarded)


def test_mtf50_other_level_and_broadcast():
    s = make(c=1.0, a=1.0)
    out = theory.mtf50(s, [0.0, 90.0], guard=False, level=0.2)
    assert out.shape == (2,)
    assert_allclose(theory.mtf_polar(s, out[0], 0.0, guard=False), 0.2, atol=1e-12)


@pytest.mark.parametrize("level", [0.0, 1.0, -0.5, 2.0])
def test_mtf50_rejects_bad_level(level):
    with pytest.raises(ValueError, match=r"level must be in \(0, 1\), got"):
        theory.mtf50(make(), 0.0, level=level)


# --------------------------------------------------------------------------- isotropy
@pytest.mark.parametrize("theta, worst", [(90.0, 90.0), (45.0, 45.0)])
def test_isotropy_theory_md_sec8(theta, worst):
    """a = b = v tau = c = vT: spread 0.154 at 0.35/c both at 90 and 45 deg."""
    s = make(theta=theta)
    iso = theory.isotropy(s, 0.35)
    assert iso.spread == pytest.approx(0.154, abs=ISOTROPY_ATOL)
    assert iso.worst_direction == pytest.approx(worst, abs=0.05)
    assert iso.spread == pytest.approx(iso.maximum - iso.minimum, abs=1e-15)
    assert iso.minimum == pytest.approx(float(theory.mtf_polar(s, 0.35, iso.worst_direction, guard=False)))
    assert iso.maximum == pytest.approx(float(theory.mtf_polar(s, 0.35, iso.best_direction, guard=False)))
    assert iso.frequency == 0.35


def test_isotropy_worst_direction_closed_form_theta90():
    """At theta 90 with a = b = v tau, MTF_90 = sinc^2(w a) is the lowest and
    MTF_0 = sinc(w a) the highest (the 45 deg direction lies between)."""
    s = make(theta=90.0)
    iso = theory.isotropy(s, 0.25)
    assert iso.minimum == pytest.approx(np.sinc(0.25) ** 2, rel=1e-12)
    assert iso.maximum == pytest.approx(np.sinc(0.25), rel=1e-12)


@pytest.mark.parametrize("w", [-0.1, math.nan, math.inf])
def test_isotropy_rejects_bad_frequency(w):
    with pytest.raises(ValueError, match="w must be a non-negative finite frequency, got"):
        theory.isotropy(make(), w)


@pytest.mark.parametrize("samples", [3, 0, 10.5, True])
def test_isotropy_rejects_bad_samples(samples):
    with pytest.raises(ValueError, match=f"samples must be at least 4, got {samples!r}"):
        theory.isotropy(make(), 0.2, samples=samples)


#: N_e with factors and no guard is a numerical integral (theory._bandwidth.NE_SPAN):
#: its documented accuracy is about 1e-6 relative.
NE_FACTORS_RTOL = 1e-6


def test_equivalent_bandwidth_without_guard_with_a_flat_factor_is_the_closed_form():
    class Flat:
        def transfer(self, wx, wy):
            return np.ones(np.broadcast(wx, wy).shape)

    s = make().replace(factors=(Flat(),))
    assert float(theory.mtf(s, 0.1, 0.2)) == pytest.approx(float(theory.mtf(make(), 0.1, 0.2)))
    for phi in (0.0, 37.0, 90.0):
        assert_allclose(theory.equivalent_bandwidth(s, phi, guard=False),
                        theory.equivalent_bandwidth(make(), phi, guard=False), rtol=NE_FACTORS_RTOL)


@pytest.mark.parametrize("phi", [0.0, 30.0, 90.0, 133.0])
def test_equivalent_bandwidth_without_guard_with_gaussian_factor_matches_quad(phi):
    from pushbroom.chain import GaussianBlur

    sigma = 0.3
    s = make().replace(factors=(GaussianBlur(sigma),))
    ref = quad(lambda w: float(theory.mtf_polar(s, w, phi, guard=False)) ** 2,
               0.0, 12.0 / sigma, limit=4000)[0]
    assert_allclose(theory.equivalent_bandwidth(s, phi, guard=False), ref, rtol=NE_FACTORS_RTOL)


# --------------------------------------------------------------------------- array input
def test_broadcasting_over_nd_arrays():
    s = make(c=1.0, a=0.8, b=1.3, v=1.0, tau=0.7, T=1.0, theta=60.0, alpha=20.0)
    wx = np.linspace(-0.6, 0.6, 24).reshape(2, 3, 4)
    wy = np.linspace(0.0, 0.3, 4)
    out = theory.mtf(s, wx, wy)
    assert out.shape == (2, 3, 4)
    assert out[1, 2, 3] == float(theory.mtf(s, wx[1, 2, 3], wy[3]))
    assert theory.transfer(s, wx, wy).shape == (2, 3, 4)
    phi = np.linspace(0, 180, 5)[:, None]
    w = np.linspace(0, 0.5, 7)[None, :]
    assert theory.mtf_polar(s, w, phi).shape == (5, 7)
    assert theory.cutoff(s, phi).shape == (5, 1)
    assert theory.nyquist_mtf(s, phi).shape == (5, 1)


def test_nan_propagates_and_infinite_frequency_gives_zero():
    """|H| -> 0 as |w| -> infinity; nan in, nan out; no warnings either way."""
    s = make(c=1.0, a=0.8, b=1.3, v=1.0, tau=0.7, T=1.0, theta=60.0)
    for guard in (True, False):
        assert float(theory.mtf(s, np.inf, 0.0, guard=guard)) == 0.0
        assert float(theory.mtf(s, -np.inf, np.inf, guard=guard)) == 0.0
        assert complex(theory.transfer(s, 0.0, np.inf, guard=guard)) == 0.0
        assert_allclose(theory.mtf_polar(s, np.inf, [0.0, 37.0, 90.0], guard=guard), 0.0, atol=0)
        assert np.isnan(theory.mtf(s, np.nan, 0.1, guard=guard))
        assert np.isnan(theory.mtf(s, np.inf, np.nan, guard=guard))
        assert np.isnan(theory.mtf_polar(s, 0.2, np.nan, guard=guard))
        assert np.isnan(theory.mtf_polar(s, np.inf, np.nan, guard=guard))
    assert not bool(theory.in_guard_cell(s, np.inf, 0.0))
    assert np.isnan(theory.cutoff(s, np.nan))
