"""The edge finder and its command line on charts of exact truth beyond the usual ones.

Wide blurs, tight arcs under a wide blur, a rotated lattice, a table without edges, fractional ROIs
and many-band files. The charts are generated (`pushbroom.targets`), so the truth is exact.
"""

from pathlib import Path

import numpy as np
import pytest
from pushbroom_cli import _edge_auto

from pushbroom import edge, targets
from pushbroom.sensor import load_sensor

SENSOR = Path(__file__).resolve().parents[1] / "samples" / "sensor.toml"


def _header(text):
    return next(line for line in text.splitlines() if not line.startswith("#")).split(",")


def test_the_table_of_no_edges_has_the_columns_of_a_table_of_edges():
    # a flat image has no edge: its --csv table must still carry the columns a measured edge fills
    # (a point as two columns, every column once), with and without a sensor's theory beside it
    img, _ = targets.square_chart(256, count=1, angles=[11.0], sigma=0.9)
    measured = edge.measure_edges(img, workers=1)
    none = edge.measure_edges(np.full((64, 64), 0.5), workers=1)
    assert measured.edges and not none.edges
    for sensor in (None, load_sensor(SENSOR)):
        full = _header(_edge_auto.table_csv(measured, "px", sensor=sensor))
        empty = _header(_edge_auto.table_csv(none, "px", sensor=sensor))
        assert len(set(empty)) == len(empty)
        assert empty == full


#: Clean charts: the e-SFR floor of generic angles (as tests/test_edge_find.py).
CHART_TOL = 1e-3


def test_a_wide_blur_gets_a_band_wide_enough_for_its_window():
    # sigma 4 px: the default band (16 px to either side, 4 sigma) cuts the LSF window; each side's band
    # is sized from its own width instead (7 sigma where the chart allows), and no window is cut
    sigma = 4.0
    img, rects = targets.square_chart(768, count=2, angles=[7.0, 17.0, 31.0, 38.0], sigma=sigma, dark=0.2,
                                      background=0.75)
    survey = edge.measure_edges(img, workers=1)
    assert len(survey.edges) == len(targets.rectangle_edges(rects))
    for e in survey.edges:
        f = e.result.frequency
        assert np.max(np.abs(e.result.mtf - targets.edge_mtf(f, sigma=sigma))[f <= 0.5]) <= CHART_TOL
        assert not any("ROI" in w for w in e.result.warnings), e.result.warnings
        assert e.edge.half_width >= 6.0 * sigma


def _generic_lattice_chart():
    """A chart of four quadrilaterals (sigma 1.2 px, 768 px) through a generic sensor, its array rotated by 13 deg."""
    import pushbroom
    from pushbroom.sensor import Sensor

    quads = [([(140.0, 40.0), (230.0, 150.0), (120.0, 240.0), (30.0, 130.0)], 0.15),
             ([(400.0, 30.0), (480.0, 140.0), (375.0, 225.0), (290.0, 115.0)], 0.15),
             ([(120.0, 290.0), (235.0, 370.0), (150.0, 480.0), (40.0, 395.0)], 0.15),
             ([(380.0, 285.0), (485.0, 390.0), (385.0, 485.0), (280.0, 385.0)], 0.15)]
    quads = [([(1.5 * x, 1.5 * y) for x, y in verts], level) for verts, level in quads]
    img = targets.polygons((768, 768), quads, sigma=1.2, background=0.6)
    sensor = Sensor(pitch=2.6, aperture_length=2.3, aperture_width=2.0, scan_speed=1.0, integration_time=1.7,
                    line_period=2.2, scan_angle=71.0, array_angle=13.0)
    return pushbroom.simulate(img, sensor, restored=False)


def test_no_segment_is_found_beyond_a_rotated_lattice():
    # the detection grid covers the lattice's bounding box; its corners beyond the samples replicate the
    # border samples, whose streaks are no edges of the scene: every segment lies over the samples
    res = _generic_lattice_chart()
    P = res.positions
    rows, cols = res.charge.shape
    Minv = np.linalg.inv(np.column_stack([P[0, 1] - P[0, 0], P[1, 0] - P[0, 0]]))
    search = edge.find_edges(res.charge, positions=P)
    assert len(search.edges) >= 8
    for e in search.edges + search.rejected:
        for p in (e.p0, e.p1):
            col, row = Minv @ (p - P[0, 0])
            assert -0.5 <= col <= cols - 0.5 and -0.5 <= row <= rows - 0.5, (e.reason, p)
        assert "no samples" not in (e.reason or "")


def test_a_fractional_roi_is_refused_not_cut():
    # int() would cut 80.5 to 80 and measure another ROI than the one asked for
    img = targets.edge(200, normal=11.0, sigma=0.8)
    with pytest.raises(ValueError, match=r"roi must be four integers \(x, y, width, height\), got \(80\.5, 80"):
        edge.measure(img, roi=(80.5, 80, 40, 40))
    whole = edge.measure(img, roi=(80, 80, 40, 40))
    assert edge.measure(img, roi=(np.int64(80), 80.0, 40, 40)).samples == whole.samples


def test_pieces_of_a_tight_arc_under_a_wide_blur_are_not_taken_for_straight():
    # arcs of radius 500 px under a blur of 2 px (16-bit, noise-free): a 50 px piece has a sagitta of
    # 0.6 px, whose smear biases its MTF by up to 0.005; the straightness test must see the whole rise
    # (3 widths to either side), not the 3.5 px the test takes about a sharp edge
    R, sigma = 500.0, 2.0
    shapes = [{"kind": "disk", "params": (450.0, 300.0 + R - 80.0, R), "level": 0.2},
              {"kind": "disk", "params": (150.0 - R, 300.0, R), "level": 0.9}]
    img = np.round(targets.curved_shapes((600, 900), shapes, sigma=sigma, background=0.55) * 65535).astype(np.uint16)
    survey = edge.measure_edges(img, workers=1)
    assert any(e.reason.startswith("curved") for e in survey.rejected)
    for e in survey.edges:   # a piece taken for straight must measure as one
        f = e.result.frequency
        assert np.max(np.abs(e.result.mtf - targets.edge_mtf(f, sigma=sigma))[f <= 0.5]) <= CHART_TOL


def test_a_many_band_file_without_band_is_refused_in_one_short_line(tmp_path, capsys):
    # an array stored bands first, (3, 128, 128), reads as 128 bands of 3 x 128: the refusal names a few
    # of them and the shape, not all 128 names
    from pushbroom_cli.main import main

    path = tmp_path / "stack.npy"
    np.save(path, np.stack([targets.edge(128, normal=11.0, sigma=0.8)] * 3))
    assert main(["edge-mtf", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and len(err) < 300, err
    assert "has 128 bands (band0, band1, band2, ..., band127; rows x columns x bands 3 x 128 x 128)" in err
    assert "choose one with --band K" in err


#: A window cut to a band of 16 px about a sigma-5 edge (flat 2 sigma, taper 1 sigma): the truncation's
#: bias, measured 0.025; what matters is that the curve is an MTF (1 at f = 0) and the warning says why.
CUT_WINDOW_TOL = 0.04


def test_a_band_narrower_than_the_short_window_cuts_the_window_not_the_curve():
    # sigma 5 px on a band of 16 px to either side: the short window (flat 15.5, taper 8) runs past the
    # samples on both sides, where the spline rises without bound (MTF 0 at f = 0 before the cut)
    import dataclasses

    quad = [(171.59, 445.98), (33.85, 459.45), (25.8, 315.98), (160.96, 310.95)]
    img = targets.polygons((512, 768), [(quad, 0.25)], sigma=5.0, background=0.7)
    found = edge.find_edges(img)
    p0, p1 = np.array([150.0, 313.38]), np.array([42.0, 315.45])
    e = dataclasses.replace((found.edges + found.rejected)[0], p0=p0, p1=p1, center=0.5 * (p0 + p1),
                            length=float(np.hypot(*(p1 - p0))), half_width=16.0, normal_angle=-88.9, reason=None)
    m = edge.measure_edges(img, edge.EdgeSearch(edges=(e,), rejected=()), workers=1).edges[0].result
    assert m.window + m.taper < 16.0
    assert m.mtf[0] == pytest.approx(1.0, abs=1e-6)
    f = m.frequency
    assert np.max(np.abs(m.mtf - targets.edge_mtf(f, sigma=5.0))[f <= 0.5]) < CUT_WINDOW_TOL
    assert any("the LSF's tails are cut" in w for w in m.warnings)


@pytest.mark.parametrize("scale,dtype", [(2.0 ** 62, np.int64), (2.0 ** 63, np.uint64), (2.0 ** 63.5, float)])
def test_an_edge_of_huge_levels_raises_no_numpy_warning(scale, dtype):
    import warnings

    base = targets.edge(64, normal=10.0, sigma=1.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        m = edge.measure((base * scale).astype(dtype))
    f = m.frequency
    assert np.max(np.abs(m.mtf - targets.edge_mtf(f, sigma=1.0))[f <= 0.5]) < CHART_TOL


@pytest.mark.parametrize("noise,top,warned", [(0.0, 255, True), (0.3, 255, True), (1.0, 255, False),
                                             (0.0, 4095, False), (0.0, 65535, False)])
def test_noise_free_few_codes_are_flagged_as_quantised(noise, top, warned):
    # 8-bit codes without noise leave a staircase in the ESF (0.005-0.014 off the truth); a code of noise
    # dithers it, and 12 or 16 bits hold the error within the floor
    x = targets.edge(128, normal=8.0, sigma=0.8) * 0.6 + 0.2
    x = np.round(x * top + np.random.default_rng(5).normal(0.0, noise, x.shape))
    m = edge.measure(x.astype(np.uint8 if top == 255 else np.uint16))
    assert any(w.startswith("quantised") for w in m.warnings) == warned
    if not warned and top > 255:
        f = m.frequency
        assert np.max(np.abs(m.mtf - targets.edge_mtf(f, sigma=0.8))[f <= 0.5]) < CHART_TOL


#: A restored product's edges against its predicted MTF (`Product.mtf_polar`) times the scene's, away from
#: the cutoff's kink (0.85-1.15 w_cut): a window that holds the ringing tails reads them within this
#: (measured 1e-4 to 9e-4); on the default band of 16 px they read 0.003-0.011 off.
PRODUCT_TOL = 1e-3


def test_a_restored_products_ringing_tails_get_a_band_that_holds_them():
    import pushbroom
    from pushbroom import restore
    from pushbroom.sensor import Sensor

    sigma = 1.5
    img, _ = targets.square_chart(512, count=2, angles=[7.0, 19.0, 33.0, 41.0], sigma=sigma, dark=0.2,
                                  background=0.45)
    sensor = Sensor(pitch=2.6, aperture_length=2.3, aperture_width=2.0, scan_speed=1.0, integration_time=1.7,
                    line_period=2.2, scan_angle=71.0, array_angle=13.0)
    sim = pushbroom.simulate(img, sensor, restored=False)
    product = restore.restore(sim.charge, sim.positions, sensor, spacing=1.0)
    survey = edge.measure_edges(np.asarray(product.image), workers=1)
    within = 0
    for e in survey.edges:
        m = e.result
        phi = m.normal_angle - sensor.array_angle
        f, cut = m.frequency, float(product.cutoff(phi))
        sel = (f <= 0.5) & ((f < 0.85 * cut) | (f > 1.15 * cut))
        truth = product.mtf_polar(f, phi) * targets.edge_mtf(f, sigma=sigma)
        if np.max(np.abs(m.mtf - truth)[sel]) < PRODUCT_TOL:
            within += 1
        else:   # a band its neighbours keep narrow: the measurement says its tails are cut
            assert any("the LSF's tails are cut" in w for w in m.warnings)
    assert len(survey.edges) == 9 and within >= 7
    assert max(e.edge.half_width for e in survey.edges) > 16.0
    again = edge.measure_edges(np.asarray(product.image), workers=2)
    assert [e.edge.half_width for e in again.edges] == [e.edge.half_width for e in survey.edges]
    assert all(np.array_equal(a.result.mtf, b.result.mtf) for a, b in zip(again.edges, survey.edges))


def test_a_files_integer_codes_are_counted_in_its_values_units(tmp_path):
    """A PNG path is read as codes / 65535 (or / 255): its codes' limits and size are in those units, so a
    16-bit file is not 'quantised', an 8-bit one read as linear is (as its array is), and a 16-bit edge
    clipped at the top code alone is clipping."""
    import cv2
    from pushbroom.scene import open_scene

    x = targets.edge(128, normal=8.0, sigma=0.8) * 0.6 + 0.2
    cv2.imwrite(str(tmp_path / "e16.png"), np.round(x * 65535).astype(np.uint16))
    codes8 = np.round(x * 255).astype(np.uint8)
    cv2.imwrite(str(tmp_path / "e8.png"), codes8)
    assert not edge.measure(tmp_path / "e16.png").warnings
    linear8 = edge.measure(open_scene(tmp_path / "e8.png", linear=True))
    assert [w[:40] for w in linear8.warnings] == [w[:40] for w in edge.measure(codes8).warnings]
    assert linear8.warnings and linear8.warnings[0].startswith("quantised: a contrast of 12")
    top = np.clip(np.round((targets.edge(128, normal=8.0, sigma=0.8) * 0.7 + 0.45) * 65535), 0, 65535)
    cv2.imwrite(str(tmp_path / "top.png"), top.astype(np.uint16))
    assert float(top.min()) > 0 and float(top.max()) == 65535
    assert any(w.startswith("clipping: samples at the limits") for w in edge.measure(tmp_path / "top.png").warnings)


def test_the_command_line_measures_a_file_with_its_codes_known(tmp_path, capsys):
    """edge-mtf IMAGE sees what edge.measure(path) sees: a 16-bit edge clipped at its top code is clipping,
    an 8-bit one read as linear is quantised, a clean 16-bit one gets no warning."""
    import cv2
    from pushbroom_cli.main import main

    x = targets.edge(128, normal=8.0, sigma=0.8)
    cv2.imwrite(str(tmp_path / "top.png"), np.clip(np.round((x * 0.7 + 0.45) * 65535), 0, 65535).astype(np.uint16))
    cv2.imwrite(str(tmp_path / "e8.png"), np.round((x * 0.6 + 0.2) * 255).astype(np.uint8))
    cv2.imwrite(str(tmp_path / "e16.png"), np.round((x * 0.6 + 0.2) * 65535).astype(np.uint16))
    for name, extra, expected in (("top.png", [], "clipping: samples at the limits"),
                                  ("e8.png", ["--linear"], "quantised: a contrast of 12"), ("e16.png", [], None)):
        assert main(["edge-mtf", str(tmp_path / name), *extra]) == 0
        err = capsys.readouterr().err
        assert (expected in err) if expected else err == "", (name, err)


def test_the_survey_of_a_file_knows_its_codes(tmp_path):
    """measure_edges(path): a 16-bit chart is not quantised, an 8-bit one read as linear is, as their arrays."""
    import cv2
    from pushbroom.scene import open_scene

    img, _ = targets.square_chart(256, count=1, angles=[11.0], sigma=0.9)
    cv2.imwrite(str(tmp_path / "c16.png"), np.round(img * 65535).astype(np.uint16))
    codes8 = np.round(img * 255).astype(np.uint8)
    cv2.imwrite(str(tmp_path / "c8.png"), codes8)
    quantised = [any(w.startswith("quantised") for w in e.result.warnings)
                 for e in edge.measure_edges(tmp_path / "c16.png", workers=1).edges]
    assert len(quantised) == 4 and not any(quantised)
    from_file = edge.measure_edges(open_scene(tmp_path / "c8.png", linear=True), workers=1).edges
    from_array = edge.measure_edges(codes8, workers=1).edges
    assert len(from_file) == len(from_array) == 4
    for a, b in zip(from_file, from_array):
        assert [w[:40] for w in a.result.warnings] == [w[:40] for w in b.result.warnings]
        assert any(w.startswith("quantised") for w in a.result.warnings)
        assert a.edge.cnr == pytest.approx(b.edge.cnr, rel=1e-6)
