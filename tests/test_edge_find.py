"""Whole-image edge search and measurement: edges found against the truth, and their MTF errors."""

import math

import numpy as np
import pytest

from pushbroom import edge, targets

#: Noise-free 16-bit charts: the e-SFR of every edge against exp(-2 pi^2 s^2 f^2)
#: on [0, 0.5] cy/px (a band of ~130 x 40 px: the floor of generic angles).
CHART_TOL = 1e-3
#: With additive noise of 1 % of the contrast (the floor of edge.measure).
NOISE_TOL = 0.02
#: The fitted normal of a found edge against the truth (degrees).
ANGLE_TOL = 0.02
#: The centre of a found edge's measured stretch lies on the true side, within
#: this of its line (px), and within the side's length of its middle.
LINE_TOL = 0.3


def _match(found_edge, truth):
    """The true side a found edge lies on (None if none within tolerance)."""
    best = None
    for t in truth:
        p0, p1 = np.asarray(t["p0"]), np.asarray(t["p1"])
        L = float(np.hypot(*(p1 - p0)))
        u = (p1 - p0) / L
        n = np.array([-u[1], u[0]])
        rel = found_edge.edge.center - p0 if hasattr(found_edge, "edge") else found_edge.center - p0
        along, across = rel @ u, rel @ n
        if abs(across) < LINE_TOL + 1.0 and -1.0 <= along <= L + 1.0:
            if best is None or abs(across) < best[1]:
                best = (t, abs(across))
    return None if best is None else best[0]


def _angle_diff(a, b):
    return abs((a - b + 180.0) % 360.0 - 180.0)


def _err(m, sigma):
    f = m.frequency
    sel = f <= 0.5
    return float(np.max(np.abs(m.mtf - targets.edge_mtf(f, sigma=sigma))[sel]))


def _random_chart(rng, size, n, *, sigma, noise=0.0):
    """n x n squares at random generic angles, sizes, contrasts; 16-bit unless noisy."""
    cell = size / n
    rects = []
    for k in range(n * n):
        while True:
            ang = rng.uniform(3.0, 42.0)
            if abs(ang - 26.565) > 1.5:  # degenerate phases are tested in test_edge.py
                break
        side = cell * rng.uniform(0.5, 0.62)
        cx = (k % n + 0.5) * cell + rng.uniform(-2, 2)
        cy = (k // n + 0.5) * cell + rng.uniform(-2, 2)
        level = rng.uniform(0.05, 0.45) if rng.random() < 0.7 else rng.uniform(0.85, 0.95)
        rects.append((cx, cy, side, side * rng.uniform(0.8, 1.0), ang, level))
    img = targets.rectangles(size, rects, sigma=sigma, background=0.6)
    if noise:
        img = img + rng.normal(0.0, noise, img.shape)
    else:
        img = np.round(img * 65535).astype(np.uint16)
    return img, targets.rectangle_edges(rects, background=0.6)


@pytest.mark.parametrize("seed,size,n,sigma", [(0, 512, 3, 0.7), (1, 640, 4, 1.1), (2, 384, 2, 0.55)])
def test_random_charts_every_side_found_and_measured(seed, size, n, sigma):
    rng = np.random.default_rng(seed)
    img, truth = _random_chart(rng, size, n, sigma=sigma)
    survey = edge.measure_edges(img)
    assert len(survey.edges) == len(truth), [e.reason for e in survey.rejected]
    seen = set()
    for e in survey.edges:
        t = _match(e, truth)
        assert t is not None, e.edge.center
        seen.add((t["rect"], round(t["normal_angle"], 6)))
        assert _angle_diff(e.result.normal_angle, t["normal_angle"]) < ANGLE_TOL
        assert e.result.contrast / 65535 == pytest.approx(t["contrast"], rel=1e-3)
        assert _err(e.result, sigma) <= CHART_TOL, (e.id, e.result.warnings)
    assert len(seen) == len(truth)  # each side once


def test_noisy_chart_within_the_noise_floor():
    # noise of 1 % of the contrast (0.4), as edge.measure's noise floor
    rects = [((k % 3 + 0.5) * 170, (k // 3 + 0.5) * 170, 100.0, 100.0, 4.0 + 4.5 * k, 0.2) for k in range(9)]
    img = targets.rectangles(510, rects, sigma=0.9, background=0.6)
    img = img + np.random.default_rng(11).normal(0.0, 0.004, img.shape)
    truth = targets.rectangle_edges(rects, background=0.6)
    survey = edge.measure_edges(img)
    assert len(survey.edges) == len(truth), [e.reason for e in survey.rejected]
    for e in survey.edges:
        assert _match(e, truth) is not None
        assert _err(e.result, 0.9) <= NOISE_TOL


def test_single_edge_is_found_and_the_border_is_not():
    img = targets.edge(256, normal=7.0, sigma=0.8, dtype=np.uint16)
    survey = edge.measure_edges(img)
    assert len(survey.edges) == 1
    m = survey.edges[0].result
    assert m.normal_angle == pytest.approx(7.0, abs=ANGLE_TOL)
    assert _err(m, 0.8) <= CHART_TOL
    # the measured stretch keeps clear of the image border
    e = survey.edges[0].edge
    for p in (e.p0, e.p1):
        assert 0 < p[0] < 255 and 0 < p[1] < 255


def test_partly_occluded_edge_is_measured_on_its_clear_part():
    rects = [(200.0, 200.0, 220.0, 220.0, 9.0, 0.15)]
    img = targets.rectangles(400, rects, sigma=0.8, background=0.7)
    # a bright blob over part of the top side: the band must avoid it
    yy, xx = np.mgrid[0:400, 0:400]
    truth = targets.rectangle_edges(rects, background=0.7)
    top = min(truth, key=lambda t: t["center"][1])
    cx, cy = top["center"][0] + 50.0, top["center"][1]
    blob = targets.rectangles(400, [(cx, cy, 30.0, 30.0, 0.0, 1.0)], sigma=0.8, background=0.0)
    img = np.clip(img + blob, 0, 1)
    survey = edge.measure_edges(img)
    tops = [e for e in survey.edges if _match(e, [top]) is not None]
    assert tops, [(e.center, e.reason) for e in survey.rejected]
    for e in tops:
        # the clear stretch does not reach into the blob's columns
        xs = sorted([e.edge.p0[0], e.edge.p1[0]])
        assert xs[1] < cx - 15 or xs[0] > cx + 15
        assert _err(e.result, 0.8) <= CHART_TOL


def _texture(rng, size, *, amplitude, corr):
    """A smooth random field (Gaussian spectrum of correlation length `corr` px)."""
    f = np.fft.fftfreq(size)
    k2 = f[:, None] ** 2 + f[None, :] ** 2
    spec = np.exp(-2 * (np.pi * corr) ** 2 * k2) * (rng.normal(size=(size, size)) + 1j * rng.normal(size=(size, size)))
    t = np.real(np.fft.ifft2(spec))
    return amplitude * t / t.std()


def test_tarps_on_textured_ground():
    rng = np.random.default_rng(4)
    rects = [(160.0, 170.0, 150.0, 150.0, 6.0, 0.05), (420.0, 380.0, 150.0, 150.0, 33.0, 0.85)]
    size = 560
    # the pads under the tarps are uniform; the ground around them is textured
    pads = [(160.0, 170.0, 230.0, 230.0, 6.0, 0.5), (420.0, 380.0, 250.0, 250.0, 33.0, 0.5)]
    sigma = 0.9
    ground = 0.3 + _texture(rng, size, amplitude=0.05, corr=6.0)
    pad_mask = targets.rectangles(size, [(*p[:5], 1.0) for p in pads], sigma=sigma, background=0.0)
    img = ground * (1 - pad_mask) + 0.5 * pad_mask
    tarps = targets.rectangles(size, rects, sigma=sigma, background=0.0)
    tarp_mask = targets.rectangles(size, [(*r[:5], 1.0) for r in rects], sigma=sigma, background=0.0)
    img = img * (1 - tarp_mask) + tarps
    truth = targets.rectangle_edges(rects, background=0.5)
    survey = edge.measure_edges(img)
    found = {}
    for e in survey.edges:
        t = _match(e, truth)
        if t is not None:
            found[(t["rect"], round(t["normal_angle"], 6))] = e
            assert _angle_diff(e.result.normal_angle, t["normal_angle"]) < ANGLE_TOL
            assert _err(e.result, sigma) <= 2 * CHART_TOL, (e.id, e.result.warnings)
    assert len(found) == 8


def test_rejections_name_their_reason():
    rects = [
        (100.0, 100.0, 20.0, 20.0, 10.0, 0.1),      # too short
        (300.0, 100.0, 150.0, 150.0, 0.3, 0.1),     # too near 0/90 deg: 0.8 px of shift over its length
        (100.0, 300.0, 150.0, 150.0, 12.0, 0.55),   # contrast 0.05 at noise 0.008: CNR ~6
        (300.0, 300.0, 150.0, 150.0, 20.0, 0.1),    # fit
    ]
    rng = np.random.default_rng(0)
    img = targets.rectangles(420, rects, sigma=0.8, background=0.6) + rng.normal(0, 0.008, (420, 420))
    s = edge.find_edges(img)
    truth = targets.rectangle_edges(rects, background=0.6)
    by_rect = {}
    for e in s.edges + s.rejected:
        t = _match(e, truth)
        assert t is not None, e.center
        by_rect.setdefault(t["rect"], []).append(e)
    assert all("too short" in e.reason for e in by_rect[0])
    assert all("too near 0 or 90 deg" in e.reason for e in by_rect[1])
    assert all("low contrast" in e.reason for e in by_rect[2])
    assert len(by_rect[3]) == 4 and all(e.reason is None for e in by_rect[3])
    assert {e.id for e in s.edges + s.rejected} == set(range(1, len(s.edges) + len(s.rejected) + 1))


def test_curved_edge_is_rejected():
    yy, xx = np.mgrid[0:400, 0:400].astype(float)
    from scipy.special import ndtr

    r = np.hypot(xx - 200.3, yy - 420.0)
    img = 0.1 + 0.7 * ndtr((r - 300.0) / 0.8)  # an arc of radius 300 px across the image
    s = edge.find_edges(img)
    assert not s.edges or all(e.bend < 0.2 for e in s.edges)
    assert any("curved" in e.reason for e in s.rejected) or all(e.length < 120 for e in s.edges)


def test_parallel_and_serial_agree():
    img, _ = targets.square_chart(512, count=4, sigma=0.8)
    found = edge.find_edges(img)
    a = edge.measure_edges(img, found, workers=1)
    b = edge.measure_edges(img, found, workers=2)
    assert [e.id for e in a.edges] == [e.id for e in b.edges]
    for x, y in zip(a.edges, b.edges):
        np.testing.assert_array_equal(x.result.mtf, y.result.mtf)


def test_pixel_size_scales_positions_and_frequencies():
    img, rects = targets.square_chart(256, count=1, angles=[11.0], sigma=0.8)
    a = edge.measure_edges(img)
    b = edge.measure_edges(img, pixel_size=2.5)
    assert b.unit == "length unit" and a.unit == "px"
    for x, y in zip(a.edges, b.edges):
        np.testing.assert_allclose(y.edge.center, 2.5 * x.edge.center, rtol=1e-9)
        assert y.result.mtf50 == pytest.approx(x.result.mtf50 / 2.5, rel=1e-6)


@pytest.mark.parametrize("kw,match", [
    (dict(pixel_size=0.0), "pixel_size"),
    (dict(min_cnr=-1.0), "min_cnr"),
    (dict(min_length=0.0), "min_length"),
    (dict(positions=np.zeros((10, 10, 2))), "positions must have shape"),
])
def test_find_edges_bad_input(kw, match):
    with pytest.raises(ValueError, match=match):
        edge.find_edges(np.zeros((64, 64)), **kw)


def test_find_edges_bad_image():
    with pytest.raises(ValueError, match="2-D"):
        edge.find_edges(np.zeros((64, 64, 3)))
    with pytest.raises(ValueError, match="at least 16 x 16"):
        edge.find_edges(np.zeros((8, 64)))
    bad = np.zeros((64, 64))
    bad[3, 3] = np.inf       # NaN is nodata; an infinite value is an error
    with pytest.raises(ValueError, match="finite"):
        edge.find_edges(bad)
    with pytest.raises(ValueError, match="nodata everywhere"):
        edge.find_edges(np.full((64, 64), np.nan))
    with pytest.raises(ValueError, match="workers"):
        edge.measure_edges(np.zeros((64, 64)), workers=0)


def test_flat_image_has_no_edges():
    s = edge.measure_edges(np.full((64, 64), 0.3))
    assert s.edges == () and s.rejected == ()
