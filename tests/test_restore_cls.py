"""Constrained least squares in `pushbroom.restore` against its closed form, and beside the Wiener filter.

A near-point sensor with a Gaussian blur has the transfer ``G(w) =
exp(-2 pi^2 s^2 |w|^2)`` (its photosite's and smear's sincs differ from 1 by
``(pi a w)^2 / 6 < 1e-8``); on its square lattice of pitch 1, restored on
the grid of spacing 1 with the exact resampling, the CLS filter is
``T G / (G^2 + gamma L^2)``, ``L = 4 sin^2(pi wx) + 4 sin^2(pi wy)``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from pushbroom import restore as R
from pushbroom import theory
from pushbroom.chain import GaussianBlur
from pushbroom.sensor import Sensor
from pushbroom_cli.main import main

#: The Gaussian blur of the near-point sensor (length units = its pitch).
BLUR = 0.35
#: The closed form against the library: the sensor's sincs differ from 1 by < 1e-8 (and enter squared).
CLOSED_FORM_TOL = 1e-7
#: The noise gain's quadrature (midpoint, 512^2 on the cell) against a finer closed-form sum: its error falls
#: as 1/n^2, measured 1e-6 relative.
GAIN_TOL = 1e-5
#: gamma -> 0 and noise -> 0: the filters' distance from the inverse filter is gamma L^2 / |S|^2 <= 3e-10
#: (and smaller for Wiener) where |S| >= BAND_FLOOR.
INVERSE_TOL = 1e-8
BAND_FLOOR = 0.05
#: Side of the block of samples.
N = 96


def _gaussian_sensor() -> Sensor:
    return Sensor(1.0, 1e-4, 1e-4, 1.0, 1e-4, 1.0, 90.0, 0.0, factors=(GaussianBlur(BLUR),))


def _square_positions(n: int = N) -> np.ndarray:
    i, j = np.mgrid[0:n, 0:n]
    return np.stack([j, i], -1).astype(float)


def _noisy_scene(sigma: float, seed: int = 3) -> np.ndarray:
    """A smooth random field plus white noise of standard deviation `sigma`, on the N x N lattice."""
    from scipy.ndimage import gaussian_filter

    rng = np.random.default_rng(seed)
    return 0.5 + 3.0 * gaussian_filter(rng.normal(size=(N, N)), 1.5) + rng.normal(scale=sigma, size=(N, N))


def _laplacian(wx, wy):
    return 4.0 * np.sin(math.pi * wx) ** 2 + 4.0 * np.sin(math.pi * wy) ** 2


def _gauss(wx, wy):
    return np.exp(-2.0 * math.pi ** 2 * BLUR ** 2 * (wx ** 2 + wy ** 2))


def _cell_frequencies(n: int = 41):
    """Frequencies inside the open cell |wx|, |wy| < 1/2 (midpoints of an n x n grid)."""
    u = ((np.arange(n) + 0.5) / n - 0.5) * 0.999
    return np.meshgrid(u, u)


@pytest.fixture(scope="module")
def cls_product():
    s = _gaussian_sensor()
    q = _noisy_scene(0.01)
    p = R.restore(q, _square_positions(), s, spacing=1.0, target=R.target_nyquist(0.3), noise=0.01, method="cls")
    return s, q, p


def test_filter_is_the_closed_form(cls_product):
    s, _, p = cls_product
    gamma = p._chain.gamma
    assert 1e-8 < gamma < 1.0
    assert R.cls_gamma(_noisy_scene(0.01), _square_positions(), s, noise=0.01, spacing=1.0) == gamma
    wx, wy = _cell_frequencies()
    t = R.target_nyquist(0.3, 1.0).transfer(wx, wy)
    g = _gauss(wx, wy)
    closed = t * g / (g ** 2 + gamma * _laplacian(wx, wy) ** 2)
    assert np.max(np.abs(np.abs(p._chain.filter(wx, wy)) - closed)) < CLOSED_FORM_TOL
    # the product's predicted MTF: the sensor's times the filter's
    assert np.max(np.abs(p.mtf(wx, wy) - g * closed)) < CLOSED_FORM_TOL
    # the same with a gamma given
    p2 = R.restore(_noisy_scene(0.01), _square_positions(), s, spacing=1.0, target=R.target_nyquist(0.3, 1.0),
                   noise=0.01, method="cls", cls_gamma=0.02)
    closed2 = t * g / (g ** 2 + 0.02 * _laplacian(wx, wy) ** 2)
    assert p2._chain.gamma == 0.02
    assert np.max(np.abs(p2.mtf(wx, wy) - g * closed2)) < CLOSED_FORM_TOL


def _residual(q, gamma):
    """Mean squared residual per sample that the CLS scene estimate leaves, from the Hann-windowed periodogram."""
    win = np.outer(np.hanning(N), np.hanning(N))
    per = np.abs(np.fft.fft2((q - q.mean()) * win)) ** 2 / np.sum(win ** 2)
    wy, wx = np.meshgrid(np.fft.fftfreq(N), np.fft.fftfreq(N), indexing="ij")
    g2 = _gauss(wx, wy) ** 2
    l2 = _laplacian(wx, wy) ** 2
    inside = (np.abs(wx) < 0.5) & (np.abs(wy) < 0.5)
    rho = np.where(inside, gamma * l2 / (g2 + gamma * l2), 1.0)
    return float(np.mean(per * rho ** 2))


def test_gamma_satisfies_the_residual_constraint(cls_product):
    _, q, p = cls_product
    gamma = p._chain.gamma
    sigma2 = 0.01 ** 2
    # the constraint ||q - H f||^2 = ||n||^2 per sample, to the closed form's precision
    assert _residual(q, gamma) == pytest.approx(sigma2, rel=CLOSED_FORM_TOL)
    # monotone: more smoothing leaves more residual
    assert _residual(q, 0.5 * gamma) < sigma2 < _residual(q, 2.0 * gamma)
    # more noise sets a larger gamma
    s = _gaussian_sensor()
    p4 = R.restore(q, _square_positions(), s, spacing=1.0, target=R.target_nyquist(0.3), noise=0.04, method="cls")
    assert p4._chain.gamma > gamma
    assert _residual(q, p4._chain.gamma) == pytest.approx(0.04 ** 2, rel=CLOSED_FORM_TOL)


def test_noise_gain_is_the_closed_form_sum(cls_product):
    _, _, p = cls_product
    gamma = p._chain.gamma
    n = 1024
    u = (np.arange(n) + 0.5) / n - 0.5
    wx, wy = np.meshgrid(u, u)
    t = R.target_nyquist(0.3, 1.0).transfer(wx, wy)
    g = _gauss(wx, wy)
    d2 = (t * g / (g ** 2 + gamma * _laplacian(wx, wy) ** 2)) ** 2
    # gain^2 = A int_cell |D|^2 dw, A = 1: the mean of |D|^2 over the cell
    assert p.noise_gain == pytest.approx(math.sqrt(float(d2.mean())), rel=GAIN_TOL)


def test_flat_field_stays_flat():
    s = _gaussian_sensor()
    flat = np.full((N, N), 0.5)
    for gamma in (None, 1e-3):
        p = R.restore(flat, _square_positions(), s, target=R.target_nyquist(0.3), noise=0.01, method="cls",
                      cls_gamma=gamma)
        assert np.allclose(p.image, 0.5, rtol=0, atol=1e-12)
        assert float(p.mtf(0.0, 0.0)) == pytest.approx(1.0, abs=1e-12)


def test_restored_edge_and_flat_field_measure_the_prediction():
    s = Sensor.from_fill_factors(4.3, fill_factor=0.9, duty_cycle=0.8, line_spacing=3.7, scan_angle=75.0,
                                 array_angle=20.0)
    rep = R.verify(s, directions=[12.5], size=384, method="cls")
    assert rep.method == "cls" and rep.cls_gamma == pytest.approx(1.0 / (16.0 * 30.0 ** 2))
    assert rep.edges[0].max_error <= R.MAX_ERROR
    assert abs(rep.noise.relative_error) <= R.MAX_NOISE_ERROR
    assert rep.passed


def test_small_gamma_and_small_noise_give_the_inverse_filter():
    s = Sensor.from_fill_factors(4.3, fill_factor=0.9, duty_cycle=0.8, line_spacing=3.7, scan_angle=75.0,
                                 array_angle=20.0)
    from pushbroom import simulate

    rng = np.random.default_rng(2)
    sim = simulate(0.5 + 0.1 * rng.random((160, 160)), s, guard=False, restored=False)
    target = R.target_nyquist(0.3)
    kw = dict(spacing=3.0, target=target)
    cls = R.restore(sim.charge, sim.positions, s, method="cls", cls_gamma=1e-14, noise=0.01, **kw)
    wie = R.restore(sim.charge, sim.positions, s, noise=1e-9, scene_power=1.0, **kw)
    W = np.asarray(s.sampling_reciprocal_vectors)
    u1, u2 = _cell_frequencies(61)
    wx, wy = u1 * W[0, 0] + u2 * W[1, 0], u1 * W[0, 1] + u2 * W[1, 1]
    h = theory.transfer(s, wx, wy, guard=False)
    band = (np.abs(h) >= BAND_FLOOR) & (np.abs(wx) < 0.5 / 3.0) & (np.abs(wy) < 0.5 / 3.0)
    assert band.sum() > 1000
    t = target.at(3.0).transfer(wx, wy)
    for p in (cls, wie):
        # the product's transfer H D reaches the target: D = T / H, the inverse filter times the target
        assert np.max(np.abs(p.transfer(wx, wy)[band] - t[band])) < INVERSE_TOL


def test_wiener_is_the_default():
    s = _gaussian_sensor()
    q = _noisy_scene(0.01)
    a = R.restore(q, _square_positions(), s, target=R.target_nyquist(0.3), noise=0.01)
    b = R.restore(q, _square_positions(), s, target=R.target_nyquist(0.3), noise=0.01, method="wiener")
    assert np.array_equal(a.image, b.image) and a.noise_gain == b.noise_gain
    assert a._chain.method == "wiener" and math.isnan(a._chain.gamma)


@pytest.mark.parametrize("kw, words", [
    (dict(method="lsq"), ["method", "'lsq'"]),
    (dict(method="cls", cls_gamma=-1.0), ["cls_gamma", "-1.0"]),
    (dict(method="cls", cls_gamma=0.0), ["cls_gamma", "0.0"]),
    (dict(cls_gamma=0.1), ["cls_gamma", "method='wiener'"]),
    (dict(method="cls", scene_power=1.0), ["scene_power", "method='cls'"]),
])
def test_named_errors(kw, words):
    s = _gaussian_sensor()
    with pytest.raises(ValueError) as exc:
        R.restore(_noisy_scene(0.01), _square_positions(), s, target=R.target_nyquist(0.3), noise=0.01, **kw)
    assert all(w in str(exc.value) for w in words) and "\n" not in str(exc.value)


def test_cli_method(tmp_path, capsys):
    sim = tmp_path / "sim"
    np.save(tmp_path / "scene.npy", 0.5 + 0.2 * np.random.default_rng(1).random((96, 96)))
    sensor = ["--pitch", "4.3", "--aperture-length", "3.87", "--aperture-width", "3.9", "--scan-speed", "1",
              "--integration-time", "3.0", "--line-period", "3.83", "--scan-angle", "75", "--array-angle", "20"]
    assert main(["simulate", str(tmp_path / "scene.npy"), "-o", str(sim), "--no-guard", "--charge-only",
                 "--quiet", *sensor]) == 0
    base = ["restore", str(sim), "--target-nyquist", "0.2", "--noise", "0.002", "--quiet"]
    assert main([*base, "-o", str(tmp_path / "w"), "--json"]) == 0
    wiener = capsys.readouterr().out
    assert main([*base, "-o", str(tmp_path / "c"), "--method", "cls", "--json"]) == 0
    cls = capsys.readouterr().out
    assert '"noise_gain"' in cls and cls != wiener
    assert main([*base, "-o", str(tmp_path / "g"), "--method", "cls", "--cls-gamma", "1e-3"]) == 0
    capsys.readouterr()
    for extra, words in ((["--method", "lsq"], ["--method", "'lsq'"]),
                         (["--method", "cls", "--cls-gamma", "abc"], ["--cls-gamma", "'abc'"]),
                         (["--method", "cls", "--cls-gamma", "-2"], ["--cls-gamma must be a positive", "'-2'"]),
                         (["--cls-gamma", "0.1"], ["--cls-gamma 0.1 needs --method cls", "--method wiener"])):
        with pytest.raises(SystemExit) as exc:
            code = main([*base, "-o", str(tmp_path / "x"), *extra])
            raise SystemExit(code)
        err = capsys.readouterr().err
        assert exc.value.code == 2 and err.count("\n") == 1 and all(w in err for w in words), err
