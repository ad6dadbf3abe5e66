"""The slanted-edge figure (`pushbroom.plot.edge_mtf`, `pushbroom edge-mtf
--plot`): what is drawn is the measurement, checked on the artists' data --
MTF50 and Nyquist marked at the measured values, the raw samples at their
true distances from the edge, the binned ESF on the truth, units named."""

from __future__ import annotations

import dataclasses
import math
import os

import numpy as np
import pytest
from matplotlib.figure import Figure
from numpy.testing import assert_array_equal
from scipy.special import ndtr

from pushbroom import Sensor, edge, plot

#: The fitted edge line is within ~1e-3 sample of the truth (tests/test_edge.py);
#: a Gaussian ESF of sigma >= 1 moves by at most 0.4 contrast / sigma per unit
#: distance, so a sample sits within 2e-3 of the contrast of the true ESF.
ESF_TOL = 2e-3
#: A bin of width h around the ESF's steepest point averages its curvature:
#: bin means stay within 1e-2 of the contrast of the true ESF at h <= 0.4.
BIN_TOL = 1e-2

LOW, HIGH = 0.1, 0.9


def _analytic_edge(P, normal, sigma, offset=0.37):
    """Point samples of a Gaussian-blurred edge at positions P; the true distance function."""
    nv = np.array([math.cos(math.radians(normal)), math.sin(math.radians(normal))])
    c = P.reshape(-1, 2).mean(0)

    def dist(Q):
        return (Q - c) @ nv - offset

    return LOW + (HIGH - LOW) * ndtr(dist(P) / sigma), dist


def _line(ax, start, *, exact=False):
    """The one line whose label is `start` (`exact`), or begins with it followed by a space."""
    lines = [ln for ln in ax.lines if str(ln.get_label()) == start
             or (not exact and str(ln.get_label()).startswith(start + " "))]
    assert len(lines) == 1, [ln.get_label() for ln in ax.lines]
    return lines[0]


@pytest.fixture(scope="module")
def grid_edge():
    yy, xx = np.mgrid[0:80, 0:96].astype(float)
    P = np.stack([xx, yy], axis=-1)
    img, dist = _analytic_edge(P, 7.5, 1.2)
    return img, P, dist, edge.measure(img)


def test_mtf_panel_marks_mtf50_and_nyquist_in_cycles_per_pixel(grid_edge):
    img, _, _, m = grid_edge
    fig = plot.edge_mtf(m, img)
    assert isinstance(fig, Figure) and len(fig.axes) == 3
    ax = fig.axes[2]
    curve = _line(ax, "MTF", exact=True)
    assert_array_equal(curve.get_xdata(), m.frequency)
    assert_array_equal(curve.get_ydata(), m.mtf)
    nyq = _line(ax, "Nyquist")
    assert_array_equal(nyq.get_xdata(), [0.5, 0.5]) and m.nyquist == 0.5
    assert nyq.get_label() == "Nyquist 0.5 cycles per pixel"
    half = _line(ax, "MTF50")
    assert_array_equal(half.get_xdata(), [m.mtf50, m.mtf50])
    assert half.get_label() == f"MTF50 {m.mtf50:.4g} cycles per pixel"
    point = _line(ax, "MTF = 0.5")
    assert (point.get_xdata()[0], point.get_ydata()[0]) == (m.mtf50, 0.5)
    # the marked frequency is where the drawn curve crosses 0.5
    assert np.interp(m.mtf50, m.frequency, m.mtf) == pytest.approx(0.5, abs=5e-3)
    at_nyq = _line(ax, "MTF at Nyquist")
    assert at_nyq.get_ydata()[0] == m.mtf_at_nyquist
    text = " ".join(t.get_text() for t in ax.texts)
    assert f"MTF50 {m.mtf50:.4g} cycles per pixel" in text and "Nyquist 0.5 cycles per pixel" in text
    assert ax.get_xlabel() == "frequency (cycles per pixel)"
    assert fig.axes[0].get_xlabel() == "distance to the edge (pixel)"


def test_esf_panel_shows_the_samples_at_their_distances(grid_edge):
    img, P, dist, m = grid_edge
    ax = plot.edge_mtf(m, img).axes[0]
    raw = _line(ax, "samples")
    d, v = np.asarray(raw.get_xdata()), np.asarray(raw.get_ydata())
    # every sample inside the window, none outside it
    inside = np.abs(dist(P)).ravel() < m.window + m.taper + 0.01
    assert abs(d.size - np.count_nonzero(inside)) <= 0.01 * d.size
    assert raw.get_label() == f"samples (all {d.size})"
    assert np.max(np.abs(d)) <= m.window + m.taper
    # the distances are the true ones: each value is the true ESF there
    truth = LOW + (HIGH - LOW) * ndtr(d / 1.2)
    assert np.max(np.abs(v - truth)) <= ESF_TOL * (HIGH - LOW)
    binned = _line(ax, "binned ESF")
    bd, bv = np.asarray(binned.get_xdata()), np.asarray(binned.get_ydata())
    assert np.all(np.diff(bd) > 0) and bd.size >= 2 * (m.window + m.taper) / m.knot_spacing * 0.9
    assert np.max(np.abs(bv - (LOW + (HIGH - LOW) * ndtr(bd / 1.2)))) <= BIN_TOL * (HIGH - LOW)
    fit = _line(ax, "fitted ESF")
    assert_array_equal(fit.get_xdata(), m.esf_position)
    assert [ln.get_xdata()[0] for ln in ax.lines if ln.get_label() == "LSF window"] == [m.window]


def test_samples_are_thinned_and_roi_respected(grid_edge):
    img, _, _, _ = grid_edge
    roi = (10, 8, 70, 60)
    m = edge.measure(img, roi=roi)
    ax = plot.edge_mtf(m, img, roi=roi, max_samples=300).axes[0]
    raw = _line(ax, "samples")
    n = len(raw.get_xdata())
    assert 150 <= n <= 300
    total = int(raw.get_label().split(" of ")[1].rstrip(")"))
    k = int(raw.get_label().split("1 in ")[1].split()[0])
    assert k == math.ceil(total / 300) and n == math.ceil(total / k)
    assert total <= 70 * 60


def test_lattice_samples_in_ground_units():
    s = Sensor(pitch=4.4, aperture_length=4.0, aperture_width=4.1, scan_speed=1.0, integration_time=3.5,
               line_period=4.7, scan_angle=63.0, array_angle=12.0)
    r1, r2 = s.lattice_vectors
    P = 2.0 + np.arange(50)[None, :, None] * r1 + np.arange(58)[:, None, None] * r2
    img, dist = _analytic_edge(P, 33.0, 3.0)
    m = edge.measure(img, positions=P)
    fig = plot.edge_mtf(m, img, positions=P, unit="m")
    ax_e, _, ax_m = fig.axes
    assert ax_m.get_xlabel() == "frequency (cycles per m)" and ax_e.get_xlabel() == "distance to the edge (m)"
    nyq = _line(ax_m, "Nyquist")
    assert nyq.get_xdata()[0] == m.nyquist == m.cutoff        # the lattice's cutoff along the normal
    assert nyq.get_label() == f"Nyquist {m.nyquist:.4g} cycles per m"
    raw = _line(ax_e, "samples")
    d, v = np.asarray(raw.get_xdata()), np.asarray(raw.get_ydata())
    assert np.max(np.abs(v - (LOW + (HIGH - LOW) * ndtr(d / 3.0)))) <= ESF_TOL * (HIGH - LOW)


def test_without_the_image_and_without_mtf50(grid_edge):
    _, _, _, m = grid_edge
    fig = plot.edge_mtf(dataclasses.replace(m, mtf50=math.nan))
    ax_e, _, ax_m = fig.axes
    assert not [ln for ln in ax_e.lines if str(ln.get_label()).startswith(("samples", "binned"))]
    assert not [ln for ln in ax_m.lines if str(ln.get_label()).startswith("MTF50")]
    assert "MTF50 not reached" in " ".join(t.get_text() for t in ax_m.texts)


@pytest.mark.parametrize("kwargs, match", [
    (dict(unit=""), "unit must be a non-empty name"),
    (dict(max_samples=0), "max_samples must be an integer >= 1, got 0"),
    (dict(positions=np.zeros((3, 3, 2))), r"positions must have shape \(80, 96, 2\)"),
    (dict(roi=(90, 0, 20, 20)), "roi must lie inside the 80 x 96 image"),
])
def test_bad_arguments(grid_edge, kwargs, match):
    img, _, _, m = grid_edge
    with pytest.raises(ValueError, match=match):
        plot.edge_mtf(m, img, **kwargs)


# ----------------------------------------------------------------------- the command
def test_cli_plot_names_its_units(tmp_path, grid_edge, monkeypatch):
    from pushbroom_cli.main import main

    img, _, _, _ = grid_edge
    src = tmp_path / "edge.npy"
    np.save(src, img)
    figures = []
    real = plot.edge_mtf
    monkeypatch.setattr(plot, "edge_mtf", lambda *a, **k: figures.append(real(*a, **k)) or figures[-1])
    out = tmp_path / "p.png"
    old = os.umask(0o027)
    try:
        assert main(["edge-mtf", str(src), "--plot", str(out), "--pixel-size", "2.5", "--unit", "mm"]) == 0
    finally:
        os.umask(old)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert out.stat().st_mode & 0o777 == 0o640
    ax_e, _, ax_m = figures[0].axes
    assert ax_m.get_xlabel() == "frequency (cycles per mm)"
    assert _line(ax_m, "Nyquist").get_xdata()[0] == pytest.approx(0.5 / 2.5)
    assert _line(ax_e, "samples") is not None
    # without --unit: pixels for a plain image, "length unit" with --pixel-size
    assert main(["edge-mtf", str(src), "--plot", str(tmp_path / "q.png")]) == 0
    assert figures[1].axes[2].get_xlabel() == "frequency (cycles per pixel)"
    assert main(["edge-mtf", str(src), "--plot", str(tmp_path / "r.png"), "--pixel-size", "2"]) == 0
    assert figures[2].axes[2].get_xlabel() == "frequency (cycles per length unit)"
    assert main(["edge-mtf", str(src), "--plot", str(tmp_path / "s.png"), "--unit", " "]) == 2
    assert not (tmp_path / "s.png").exists()
