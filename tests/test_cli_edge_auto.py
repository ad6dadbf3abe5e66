"""``pushbroom edge-mtf IMAGE --auto``, run in-process."""

import json

import numpy as np
import pytest

from pushbroom import targets
from pushbroom_cli.main import main

#: The chart's edges against exp(-2 pi^2 s^2 f^2) on [0, 0.5] cy/px (16-bit PNG).
FLOOR = 1e-3


@pytest.fixture(scope="module")
def chart(tmp_path_factory):
    from pushbroom.io import write_image

    img, rects = targets.square_chart(384, count=2, angles=[4.0, 13.0, 22.0, 37.0], sigma=0.8)
    path = tmp_path_factory.mktemp("chart") / "chart.png"
    write_image(path, img, encoding="linear")
    return path, targets.rectangle_edges(rects)


def test_auto_json_has_every_edge_with_its_curve(chart, capsys):
    path, truth = chart
    assert main(["edge-mtf", str(path), "--auto", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) >= {"edges", "rejected"}
    assert len(out["edges"]) == len(truth)
    for e in out["edges"]:
        assert set(e) >= {"id", "center", "normal_angle", "length", "frequency", "mtf", "mtf50", "warnings"}
        f, m = np.array(e["frequency"]), np.array(e["mtf"], dtype=float)
        assert np.max(np.abs(m - targets.edge_mtf(f, sigma=0.8))[f <= 0.5]) <= FLOOR
        assert e["mtf50"] == pytest.approx(float(np.sqrt(np.log(2) / (2 * np.pi ** 2 * 0.8 ** 2))), rel=2e-3)
        # the centre lies on a true side
        assert min(np.hypot(*(np.array(t["center"]) - e["center"])) for t in truth) < 60
    assert [e["id"] for e in out["edges"]] == sorted(e["id"] for e in out["edges"])


def test_auto_pixel_size_reports_length_units(chart, capsys):
    path, truth = chart
    assert main(["edge-mtf", str(path), "--auto", "--json", "--pixel-size", "0.5"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["unit"] == "length unit"
    e = out["edges"][0]
    assert max(e["frequency"]) == pytest.approx(2.0)  # one cycle per sample spacing of 0.5
    assert e["mtf50"] == pytest.approx(float(np.sqrt(np.log(2) / (2 * np.pi ** 2 * 0.8 ** 2))) / 0.5, rel=2e-3)


def test_auto_report_and_outputs(chart, tmp_path, capsys):
    path, truth = chart
    rep = tmp_path / "rep"
    table, curves, over, dirs = (tmp_path / n for n in ("t.csv", "c.csv", "o.png", "d.png"))
    assert main(["edge-mtf", str(path), "--auto", "--report", str(rep), "--csv", str(table), "--curves", str(curves),
                 "--plot", str(over), "--direction-plot", str(dirs)]) == 0
    out = capsys.readouterr().out
    assert f"{len(truth)} edges measured" in out
    assert sorted(p.name for p in rep.iterdir()) == sorted(
        ["edges.csv", "edges.json", "curves.csv", "overview.png", "mtf50_direction.png"])
    rows = [ln for ln in table.read_text().splitlines() if not ln.startswith("#")]
    assert rows[0].startswith("id,center_x,center_y,normal_angle,length,contrast,mtf50,mtf_at_nyquist")
    assert len(rows) == len(truth) + 1
    crow = [ln for ln in curves.read_text().splitlines() if not ln.startswith("#")]
    assert crow[0] == "id,frequency,mtf" and len(crow) == 1 + 129 * len(truth)
    for p in (over, dirs, rep / "overview.png"):
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # exclusive: a second run refuses to replace anything without --overwrite
    assert main(["edge-mtf", str(path), "--auto", "--report", str(rep)]) == 2
    assert "already holds curves.csv, edges.csv, edges.json" in capsys.readouterr().err
    assert main(["edge-mtf", str(path), "--auto", "--report", str(rep), "--overwrite"]) == 0


@pytest.mark.parametrize("extra,message", [
    (["--auto", "--roi", "0,0,64,64"], "--roi and --auto"),
    (["--curves", "x.csv"], "--curves needs --auto"),
    (["--report", "r"], "--report needs --auto"),
    (["--auto", "--curves", "x.txt"], "--curves must end in"),
])
def test_auto_bad_options(chart, tmp_path, capsys, extra, message):
    path, _ = chart
    extra = [str(tmp_path / a) if a in ("x.csv", "x.txt", "r") else a for a in extra]
    assert main(["edge-mtf", str(path), *extra]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0] and "Traceback" not in err[0]
    assert list(tmp_path.iterdir()) == []


SAMPLES = __import__("pathlib").Path(__file__).resolve().parent.parent / "samples"


def test_auto_finds_and_measures_the_calibration_site_tarps(capsys):
    """Every side of the bundled site's four tarps, against the scene's stated MTF."""
    meta = json.loads((SAMPLES / "calibration_site.json").read_text())
    sigma = meta["blur_sigma_px"]
    tarps = [t for t in meta["targets"] if t["type"] == "slanted_edge_tarp"]
    sides = []
    for t in tarps:
        for nrm in t["edge_normals_deg"]:
            a = np.radians(nrm)
            # the tarp is darker than its pad: the measured normal points outwards
            sides.append((np.array(t["centre"]) + t["half_side"] * np.array([np.cos(a), np.sin(a)]),
                          (nrm + 180.0) % 360.0 - 180.0))
    assert main(["edge-mtf", str(SAMPLES / "calibration_site.png"), "--auto", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    hits = 0
    for c, nrm in sides:
        near = [e for e in out["edges"] if np.hypot(*(np.array(e["center"]) - c)) < 30]
        assert len(near) == 1, (c, [e["center"] for e in out["edges"]])
        e = near[0]
        assert abs((e["normal_angle"] - nrm + 180) % 360 - 180) < 0.05
        f, m = np.array(e["frequency"]), np.array(e["mtf"], dtype=float)
        assert np.max(np.abs(m - targets.edge_mtf(f, sigma=sigma))[f <= 0.5]) <= 2 * FLOOR
        hits += 1
    assert hits == 16
    # nothing else on the site (bars, star, grey steps, texture) passes as an edge
    assert len(out["edges"]) == 16
    assert all(r["reason"] for r in out["rejected"])


def test_auto_geotiff_in_ground_units(tmp_path, capsys):
    pytest.importorskip("rasterio")
    from affine import Affine

    from pushbroom import geo

    img, rects = targets.square_chart(256, count=1, angles=[9.0], sigma=0.8)
    path = tmp_path / "site.tif"
    gsd = 0.5  # metres per pixel
    geo.write_geotiff(path, img, transform=Affine(gsd, 0.0, 500000.0, 0.0, -gsd, 4100000.0), crs="EPSG:32633")
    assert main(["edge-mtf", str(path), "--auto", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["unit"] == "m" and len(out["edges"]) == 4
    for e in out["edges"]:
        f, m = np.array(e["frequency"]), np.array(e["mtf"], dtype=float)
        assert max(f) == pytest.approx(1 / gsd)  # cycles per metre
        truth = targets.edge_mtf(f * gsd, sigma=0.8)
        assert np.max(np.abs(m - truth)[f <= 0.5 / gsd]) <= FLOOR
    # one ROI around one side is in cycles per metre too
    e = out["edges"][0]
    cx, cy = (int(v / gsd) for v in e["center"])
    assert main(["edge-mtf", str(path), "--roi", f"{cx - 40},{cy - 40},80,80", "--json"]) == 0
    one = json.loads(capsys.readouterr().out)
    assert one["mtf50"] == pytest.approx(e["mtf50"], rel=1e-2)


def test_auto_on_lattice_samples_beside_the_theory(tmp_path, capsys):
    """Guard-off charge of a chart: each edge's MTF is the target's times eq. (21) along its normal."""
    from pushbroom import load_sensor, theory
    from pushbroom.simulator import simulate

    s = load_sensor(SAMPLES / "sensor.toml")
    # two squares inside the region the lattice covers (a parallelogram of the input)
    P0 = np.asarray(simulate(np.zeros((1024, 1024)), s, guard=False).positions)
    centres = [P0[P0.shape[0] * k // 16, P0.shape[1] // 2] for k in (5, 11)]
    rects = [(c[0], c[1], 210.0, 210.0, a, 0.1) for c, a in zip(centres, (7.0, 33.0))]
    img = targets.rectangles(1024, rects, sigma=1.0, background=0.8)
    r = simulate(img, s, guard=False)
    q, P = np.asarray(r.charge), np.asarray(r.positions)
    np.save(tmp_path / "c.npy", q)
    np.save(tmp_path / "p.npy", P)
    assert main(["edge-mtf", str(tmp_path / "c.npy"), "--positions", str(tmp_path / "p.npy"), "--auto", "--json",
                 "--sensor", str(SAMPLES / "sensor.toml"), "--no-guard"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert len(out["edges"]) >= 7, out["rejected"]
    for e in out["edges"]:
        f, m = np.array(e["frequency"]), np.array(e["mtf"], dtype=float)
        phi = e["normal_angle"] - s.array_angle
        theo = theory.mtf_polar(s, f, phi, guard=False)
        np.testing.assert_allclose(e["theory_mtf"], theo, atol=1e-12)
        truth = targets.edge_mtf(f, sigma=1.0) * theo
        cut = float(theory.cutoff(s, phi))
        sel = f <= 2 * cut
        assert np.max(np.abs(m - truth)[sel]) <= FLOOR, (e["id"], e["warnings"])


def test_plain_tiff_needs_no_rasterio(tmp_path):
    # a TIFF without GeoTIFF tags or sidecars is measured in pixels without importing rasterio
    import subprocess
    import sys

    import tifffile

    path = tmp_path / "plain.tif"
    tifffile.imwrite(path, targets.edge(64, normal=5.0, sigma=1.0).astype(np.float32))
    code = ("import sys; from pushbroom.scene import open_scene; "
            f"s = open_scene({str(path)!r}, lazy=False); print(s.transform, 'rasterio' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out == ["None", "False"]
    (tmp_path / "plain.tfw").write_text("1\n0\n0\n-1\n0\n0\n")  # a world file: GDAL's to read
    from pushbroom.scene import may_be_georeferenced

    assert may_be_georeferenced(str(path))


# ----------------------------------------------------------------------------- simulate folders
#: A generic oblique sensor (pitch 2 px, scan 70 deg from the array), lengths in input pixels.
OBLIQUE_SENSOR = """[sensor]
pitch = 2.0
aperture_length = 1.8
aperture_width = 1.8
scan_speed = 1.0
integration_time = 1.6
line_period = 2.0
scan_angle = 70.0
length_unit = "px"
"""
#: Blur of the simulated edge, input px; its description beside it (``scene.json``) says so.
SCENE_SIGMA = 1.0
#: Guard-on charge against eq. (21) x the scene's Gaussian on [0, 0.8 w_cut]: the guard filter's ringing
#: runs past the LSF window (edge.measure warns that the ROI cuts the tails), worth a few 1e-4 here.
LATTICE_TOL = 2e-3


def _simulate(folder, *extra, gsd=None):
    """A 320^2 scene of one edge (normal 95 deg, 5 deg from the array's rows) and its simulate folder.

    `gsd`: the scene as a north-up GeoTIFF of that many metres per pixel.
    """
    from pushbroom.io import write_image

    folder.mkdir()
    img = targets.edge(320, normal=95.0, sigma=SCENE_SIGMA, low=0.15, high=0.75)
    scene = folder / ("scene.png" if gsd is None else "scene.tif")
    if gsd is None:
        write_image(scene, img, encoding="linear")
    else:
        from affine import Affine

        from pushbroom import geo

        geo.write_geotiff(scene, img.astype(np.float32), transform=Affine(gsd, 0, 500000, 0, -gsd, 4100000),
                          crs="EPSG:32633")
    (folder / "scene.json").write_text(json.dumps({"file": scene.name, "blur_sigma_px": SCENE_SIGMA}))
    (folder / "s.toml").write_text(OBLIQUE_SENSOR)
    out = folder / "sim"
    assert main(["simulate", str(scene), "-o", str(out), "--sensor", str(folder / "s.toml"), "--quiet",
                 *extra]) == 0
    return out


@pytest.fixture(scope="module")
def simdir(tmp_path_factory):
    return _simulate(tmp_path_factory.mktemp("lattice") / "run")


def _beside_theory(e, sensor, guard, gsd=1.0):
    """Max |measured - eq. (21) x scene| on [0, 0.8 w_cut], and the same against eq. (21) alone.

    `sensor` in the measurement's unit; `gsd` that unit per input pixel (the scene's blur is in input pixels).
    """
    from pushbroom import theory

    f, m = np.array(e["frequency"]), np.array(e["mtf"], dtype=float)
    phi = e["normal_angle"] - sensor.array_angle
    theo = theory.mtf_polar(sensor, f, phi, guard=guard)
    np.testing.assert_allclose(e["theory_mtf"], theo, atol=1e-12)   # the folder's sensor and guard
    expected = theo * targets.edge_mtf(f, sigma=SCENE_SIGMA * gsd)
    np.testing.assert_allclose(e["expected_mtf"], expected, atol=1e-12)
    sel = f <= 0.8 * float(theory.cutoff(sensor, phi))
    return np.max(np.abs(m - expected)[sel]), np.max(np.abs(m - theo)[sel])


def test_auto_on_a_simulate_folder_beside_theory_x_scene(simdir, tmp_path, capsys):
    from pushbroom import load_sensor

    sensor = load_sensor(simdir.parent / "s.toml")
    table = tmp_path / "t.csv"
    assert main(["edge-mtf", str(simdir), "--auto", "--json", "--csv", str(table)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["unit"] == "px" and out["guard"] is True
    assert "guard on" in out["theory"] and "blur_sigma_px of scene.json" in out["scene_mtf"]
    assert len(out["edges"]) == 1, out["rejected"]
    e = out["edges"][0]
    assert abs(e["normal_angle"] - 95.0) < 0.05
    err, alone = _beside_theory(e, sensor, guard=True)
    assert err <= LATTICE_TOL and abs(e["error_at_nyquist"]) <= LATTICE_TOL
    assert alone > 10 * LATTICE_TOL   # the scene's blur is in the samples: eq. (21) alone is far off
    # every field of the edge as found is in the record, the table's first columns as they were
    import dataclasses

    from pushbroom.edge import FoundEdge

    names = {f.name for f in dataclasses.fields(FoundEdge)}
    assert names <= set(e) and all(names <= set(r) for r in out["rejected"])
    from pushbroom_cli._edge_auto import TABLE_COLUMNS

    import csv

    head, row = csv.reader(ln for ln in table.read_text().splitlines() if not ln.startswith("#"))
    assert head[:len(TABLE_COLUMNS)] == list(TABLE_COLUMNS) and len(row) == len(head)
    assert {"p0_x", "p1_y", "bend", "theory_mtf50", "expected_mtf50", "error_at_nyquist"} <= set(head)
    assert float(row[head.index("error_at_nyquist")]) == pytest.approx(e["error_at_nyquist"], abs=1e-7)


def test_roi_on_a_simulate_folder_beside_theory_x_scene(simdir, tmp_path, capsys):
    from pushbroom import load_sensor

    sensor = load_sensor(simdir.parent / "s.toml")
    pos = np.load(simdir / "positions.npy")
    row, col = np.unravel_index(np.argmin(np.hypot(pos[..., 0] - 160, pos[..., 1] - 160)), pos.shape[:2])
    x0, y0 = max(col - 40, 0), max(row - 40, 0)
    curve = tmp_path / "c.csv"
    assert main(["edge-mtf", str(simdir), "--roi", f"{x0},{y0},80,80", "--json", "--csv", str(curve)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["unit"] == "px" and out["guard"] is True and "blur_sigma_px" in out["scene_mtf"]
    err, alone = _beside_theory(out, sensor, guard=True)
    assert err <= LATTICE_TOL and alone > 10 * LATTICE_TOL
    rows = [ln for ln in curve.read_text().splitlines() if not ln.startswith("#")]
    assert rows[0] == "frequency,mtf,theory_mtf,expected_mtf" and len(rows) == 1 + len(out["frequency"])


def test_text_output_on_a_simulate_folder(simdir, capsys):
    assert main(["edge-mtf", str(simdir), "--auto"]) == 0
    assert "1 edges measured" in capsys.readouterr().out


def test_guard_off_folder_and_its_restored_image(tmp_path, capsys):
    from pushbroom import load_sensor

    sim = _simulate(tmp_path / "run", "--no-guard")
    assert main(["edge-mtf", str(sim), "--auto", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["guard"] is False and "guard off" in out["theory"] and len(out["edges"]) == 1
    err, _ = _beside_theory(out["edges"][0], load_sensor(tmp_path / "run" / "s.toml"), guard=False)
    assert err <= LATTICE_TOL
    # the folder's restored image is an ordinary image: measured in input pixels, no theory beside it
    assert main(["edge-mtf", str(sim / "restored.exr"), "--auto", "--json"]) == 0
    img = json.loads(capsys.readouterr().out)
    assert img["unit"] == "px" and "theory" not in img and len(img["edges"]) >= 1
    assert any(abs(e["normal_angle"] - 95.0) < 0.05 for e in img["edges"])


def test_simulate_folder_of_a_geotiff_in_ground_units(tmp_path, capsys):
    pytest.importorskip("rasterio")
    from pushbroom import load_sensor

    gsd = 0.5   # metres per input pixel; the sensor's lengths are input pixels
    sim = _simulate(tmp_path / "run", "--charge-only", gsd=gsd)
    assert main(["edge-mtf", str(sim), "--auto", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["unit"] == "m" and "= 0.5 m" in out["scene_mtf"] and len(out["edges"]) == 1
    e = out["edges"][0]
    assert np.hypot(*(np.array(e["center"]) - 160 * gsd)) < 10 * gsd   # the edge through the centre, in metres
    err, _ = _beside_theory(e, load_sensor(tmp_path / "run" / "s.toml").scaled(gsd), guard=True, gsd=gsd)
    assert err <= LATTICE_TOL


def test_a_sheared_charge_geotiff_of_a_simulate_folder_points_to_the_folder(tmp_path, capsys):
    # the oblique lattice's charge.tif has a sheared grid, no square pixels: the folder is what measures it
    pytest.importorskip("rasterio")
    sim = _simulate(tmp_path / "run", "--charge-only", gsd=0.5)
    charge = sim / "charge.tif"
    assert charge.is_file()
    assert main(["edge-mtf", str(charge), "--auto"]) == 2
    (err,) = capsys.readouterr().err.strip().splitlines()
    assert err.startswith("pushbroom edge-mtf: error: ") and "holds the samples of an oblique lattice" in err and err.endswith(f"pushbroom edge-mtf {str(sim)!r}")


@pytest.mark.parametrize("content,message", [
    ({"notes.txt": "x"}, "has no metadata.json: not a 'pushbroom simulate' output"),
    ({"metadata.json": "{}"}, "not a 'pushbroom simulate' metadata.json"),
    ({"metadata.json": "[1]"}, "not an object"),
])
def test_a_folder_that_is_no_simulate_output_is_refused(tmp_path, capsys, content, message):
    folder = tmp_path / "not-a-run"
    folder.mkdir()
    for name, text in content.items():
        (folder / name).write_text(text)
    outputs = tmp_path / "out"
    outputs.mkdir()
    for extra in ([], ["--auto", "--csv", str(outputs / "t.csv"), "--report", str(outputs / "rep")],
                  ["--roi", "0,0,16,16", "--csv", str(outputs / "c.csv")]):
        assert main(["edge-mtf", str(folder), *extra]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and message in err[0] and str(folder) in err[0] and "Traceback" not in err[0]
    assert list(outputs.iterdir()) == [] and sorted(p.name for p in folder.iterdir()) == sorted(content)


@pytest.mark.parametrize("extra,message", [
    (["--sensor", "s.toml"], "--sensor is for an image file"),
    (["--positions", "p.npy"], "--positions is for an image file"),
    (["--pixel-size", "2"], "--pixel-size is for an image file"),
    (["--no-guard"], "was simulated with the guard filter on"),
    (["--band", "1"], "has one band"),
])
def test_a_simulate_folder_refuses_what_it_records(simdir, capsys, extra, message):
    assert main(["edge-mtf", str(simdir), "--auto", *extra]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0] and "Traceback" not in err[0]
