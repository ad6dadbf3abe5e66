"""Words that mean what users think: along-track is the scan direction,
``verify`` checks the track directions, the defaults and sizes ``simulate``
chooses are said, presets and image paths work where the docs promise,
errors name the option to give; the docs speak of the code as it is (no dates
of runs, no "this version", no test node ids)."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose

from pushbroom import Sensor, load_sensor, theory, verify
from pushbroom_cli.main import main

ROOT = Path(__file__).resolve().parent.parent
SAMPLE = load_sensor(ROOT / "samples" / "sensor.toml")   # theta = 60 deg
#: Printed figures carry 4 decimals.
PRINT_ATOL = 5e-5
#: Angles computed through trigonometry and back.
ANGLE_ATOL_DEG = 1e-9


# ------------------------------------------------------------------ along-track is the scan direction
@pytest.mark.parametrize("scan_angle, array_angle", [(60.0, 0.0), (120.0, 20.0), (75.0, -35.0), (90.0, 10.0)])
def test_track_directions_follow_the_velocity(scan_angle, array_angle):
    s = Sensor(4.0, 3.6, 3.6, 1.0, 3.2, 4.0, scan_angle=scan_angle, array_angle=array_angle)
    vx, vy = s.velocity
    along_image = math.degrees(math.atan2(vy, vx))              # direction of v in the image frame
    assert abs((along_image - array_angle - s.along_track_direction + 90) % 180 - 90) < ANGLE_ATOL_DEG
    across = math.radians(s.across_track_direction + array_angle)
    assert abs(vx * math.cos(across) + vy * math.sin(across)) < 1e-12 * s.scan_speed   # perpendicular to v
    assert 0 <= s.along_track_direction < 180 and 0 <= s.across_track_direction < 180


def test_mtf_prints_track_and_array_directions_where_they_differ(capsys):
    assert main(["mtf", "--sensor", str(ROOT / "samples" / "sensor.toml"), "--directions", "0"]) == 0
    line = next(x for x in capsys.readouterr().out.splitlines() if x.startswith("MTF at Nyquist:"))
    values = {k: float(theory.nyquist_mtf(SAMPLE, phi)) for k, phi in
              (("across", 150.0), ("along", 60.0), ("array", 0.0), ("across_array", 90.0))}
    assert f"across-track {values['across']:.4f}, along-track {values['along']:.4f}" in line
    assert "phi = 150 and 60 deg from the array, the scan at theta = 60" in line
    assert f"along the array (phi = 0) {values['array']:.4f}, across it (phi = 90) {values['across_array']:.4f}" in line
    # the distinction matters on this sensor: along-track is not phi = 90
    assert abs(values["along"] - values["across_array"]) > 0.05


def test_mtf_json_track_values(capsys):
    assert main(["mtf", "--sensor", str(ROOT / "samples" / "sensor.toml"), "--json"]) == 0
    nyq = json.loads(capsys.readouterr().out)["mtf_at_nyquist"]
    assert (nyq["along_track_direction_deg"], nyq["across_track_direction_deg"]) == (60.0, 150.0)
    assert_allclose(nyq["along_track"], theory.nyquist_mtf(SAMPLE, 60.0), rtol=1e-15)
    assert_allclose(nyq["across_track"], theory.nyquist_mtf(SAMPLE, 150.0), rtol=1e-15)
    assert_allclose(nyq["across_array"], theory.nyquist_mtf(SAMPLE, 90.0), rtol=1e-15)


def test_mtf_scan_perpendicular_to_the_array_says_so(capsys):
    assert main(["mtf", "--preset", "fig5", "--directions", "0"]) == 0
    line = next(x for x in capsys.readouterr().out.splitlines() if x.startswith("MTF at Nyquist:"))
    s = Sensor(1, 1, 1, 1, 1, 1)   # fig5: a = b = v tau = c, theta = 90
    assert f"across-track {float(theory.nyquist_mtf(s, 0.0)):.4f}" in line
    assert f"along-track {float(theory.nyquist_mtf(s, 90.0)):.4f}" in line
    assert "(phi = 0 and 90 deg from the array: the scan is perpendicular to it)" in line


def test_presets_table_is_across_and_along_the_track(capsys):
    assert main(["presets", "--json"]) == 0
    rows = {r["name"]: r for r in json.loads(capsys.readouterr().out)}
    fig7 = Sensor(1, 1, 1, 1, 1, 1, scan_angle=45.0)
    assert_allclose(rows["fig7"]["mtf_nyquist_along"], theory.nyquist_mtf(fig7, 45.0), rtol=1e-12)
    assert_allclose(rows["fig7"]["mtf_nyquist_across"], theory.nyquist_mtf(fig7, 135.0), rtol=1e-12)


# ------------------------------------------------------------------ verify checks the track directions
def test_track_checks_of_an_oblique_scan():
    across, along = verify.track_checks(SAMPLE)
    # across-track: the edge runs along v, i.e. along the lattice row r2 -- never measurable there
    assert (across.name, across.direction, across.measured_at) == ("across-track", 150.0, 155.0)
    assert "lattice row" in across.reason and "ISO 12233" in across.reason
    # along-track on this lattice: the edge runs along 2 r1 - r2 (150 deg)
    assert (along.name, along.direction, along.measured_at) == ("along-track", 60.0, 65.0)


def test_track_direction_measured_where_it_is_measurable():
    s = Sensor(4.0, 3.6, 3.6, 1.0, 3.2, 4.0, scan_angle=70.0, array_angle=12.0)
    along = verify.track_checks(s)[1]
    assert (along.direction, along.measured_at, along.reason) == (70.0, 70.0, "")


def test_default_sweep_includes_the_track_directions():
    s = Sensor(4.0, 3.6, 3.6, 1.0, 3.2, 4.0, scan_angle=70.0, array_angle=12.0)
    rep = verify.run(s, size=128, guards=(False,), sources=("charge",))
    across, along = rep.track
    assert 70.0 in rep.directions and across.measured_at in rep.directions
    assert 70.0 not in verify.default_directions(s)[0]    # not a multiple of the 15 deg step: added
    for t in rep.track:
        assert [r.direction for r in rep.results if r.checked and r.direction == t.measured_at]
    text = verify.track_summary(rep)
    assert text.startswith("across-track (phi = 160, perpendicular to the scan): ")
    assert "along-track (phi = 70, the scan direction theta): " in text


def test_verify_with_directions_says_which_track_directions_it_left_out(capsys):
    rc = main(["verify", "--sensor", str(ROOT / "samples" / "sensor.toml"), "--directions", "45", "--size", "128"])
    out = capsys.readouterr().out
    assert rc in (0, 1)
    assert "across-track (phi = 150, perpendicular to the scan): not checked: not among the directions given" in out
    assert "along-track (phi = 60, the scan direction theta): not checked: not among the directions given" in out


# ------------------------------------------------------------------ simulate names its default sensor and block
def test_simulate_help_names_the_default_sensor(capsys):
    with pytest.raises(SystemExit):
        from pushbroom_cli.main import build_parser

        build_parser().parse_args(["simulate", "--help"])
    out = " ".join(capsys.readouterr().out.split())
    s = SAMPLE
    assert "default: the bundled sensor (samples/sensor.toml of the source tree), lengths in input pixels" in out
    assert (f"pitch c = {s.pitch:g}, photosite a x b = {s.aperture_length:g} x {s.aperture_width:g}, "
            f"speed |v| = {s.scan_speed:g}, integration tau = {s.integration_time:g}, line period T = "
            f"{s.line_period:g}, scan theta = {s.scan_angle:g} deg from the array") in out


def _fits(s, shape, m, n):
    """Brute force: does the block of m detectors x n lines fit the frame (pixel centres 0 .. W-1, H-1)?"""
    r1, r2 = s.lattice_vectors
    extent = (m - 1) * np.abs(r1) + (n - 1) * np.abs(r2)
    return bool(np.all(extent <= np.array([shape[1] - 1, shape[0] - 1]) + 1e-9))


def test_simulate_summary_explains_the_block(tmp_path, capsys):
    s = Sensor(3.7, 3.3, 3.5, 1.0, 2.9, 3.1, scan_angle=68.0)    # pitch and line step divide nothing
    shape = (157, 230)
    src = tmp_path / "scene.npy"
    np.save(src, np.random.default_rng(3).random(shape))
    toml = tmp_path / "s.toml"
    toml.write_text("[sensor]\n" + "".join(f"{k} = {v!r}\n" for k, v in s.to_dict().items()))
    assert main(["simulate", str(src), "-o", str(tmp_path / "out"), "--sensor", str(toml), "--charge-only"]) == 0
    out = capsys.readouterr().out.splitlines()
    q = np.load(tmp_path / "out" / "positions.npy")
    n, m = q.shape[:2]
    note = next(x for x in out if x.startswith("block: "))
    assert note.startswith(f"block: {m} detectors x {n} lines, the most samples whose lattice parallelogram fits "
                           f"in the 157 x 230 frame")
    # the rule it states, by brute force: no block with more samples fits
    assert _fits(s, shape, m, n)
    best = max(mm * nn for mm in range(1, 80) for nn in range(1, 80) if _fits(s, shape, mm, nn))
    assert m * n == best
    one_line = max(mm for mm in range(1, 80) if _fits(s, shape, mm, 1))
    assert f"(one line alone would hold {one_line} detectors)" in note
    r2 = s.lattice_vectors[1]
    assert f"the {n - 1} offsets take {(n - 1) * abs(r2[0]):.4g} of the frame's 229 px along x" in note
    assert note.endswith("--detectors and --lines choose other sizes")


def test_simulate_summary_has_no_block_note_for_a_chosen_block(tmp_path, capsys):
    src = tmp_path / "scene.npy"
    np.save(src, np.random.default_rng(4).random((96, 96)))
    assert main(["simulate", str(src), "-o", str(tmp_path / "out"), "--detectors", "8", "--lines", "8",
                 "--charge-only"]) == 0
    assert "block:" not in capsys.readouterr().out


# ------------------------------------------------------------------ target --preset
#: The slanted-edge measurement against the truth written with it, below 0.85 of the cutoff, on a
#: noise-free 384 px target (the verify floor).
TARGET_MAX_ERROR = 0.01


def test_target_preset_images_the_edge_through_the_preset(tmp_path, capsys):
    from pushbroom import edge, presets, targets

    img, truth = tmp_path / "c.npy", tmp_path / "t.csv"
    assert main(["target", "--normal", "20", "--size", "384", "--preset", "pleiades_pan", "-o", str(img),
                 "--truth", str(truth)]) == 0
    info = presets.info("pleiades_pan")
    p = info.default_pixel_size
    rows = [x for x in truth.read_text().splitlines() if not x.startswith("#")]
    assert rows[0] == "frequency,mtf"
    t = np.array([[float(v) for v in x.split(",")] for x in rows[1:]])
    expect = targets.edge_mtf(t[:, 0], sigma=1.0) * theory.mtf_polar(info.sensor, t[:, 0] / p, 20.0, guard=True)
    assert_allclose(t[:, 1], expect, rtol=1e-9, atol=1e-15)
    assert "imaged by preset pleiades_pan (guard on)" in truth.read_text()
    q, pos = np.load(img), np.load(tmp_path / "c.positions.npy")
    r1 = info.sensor.lattice_vectors[0]
    assert_allclose(pos[0, 1] - pos[0, 0], r1 / p, rtol=1e-12)          # positions in target pixels
    m = edge.measure(q, positions=pos, frequencies=t[:, 0])
    cut = float(theory.cutoff(info.sensor, 20.0)) * p                   # cycles per target pixel
    below = t[:, 0] <= 0.85 * cut
    assert np.max(np.abs(m.mtf[below] - t[below, 1])) <= TARGET_MAX_ERROR


def test_target_preset_errors(tmp_path, capsys):
    base = ["target", "--normal", "5", "--size", "64", "-o", str(tmp_path / "e.npy"), "--truth", str(tmp_path / "t.csv")]
    assert main(base + ["--preset", "nope"]) == 2
    assert "unknown preset 'nope'; valid presets are" in capsys.readouterr().err
    assert main(base + ["--preset", "fig5", "--through", str(ROOT / "samples" / "sensor.toml")]) == 2
    assert "give either --through or --preset, not both" in capsys.readouterr().err
    assert main(base + ["--pixel-size", "2"]) == 2
    assert "--pixel-size needs --through SENSOR.toml or --preset NAME" in capsys.readouterr().err
    assert not (tmp_path / "e.npy").exists()


# ------------------------------------------------------------------ pushbroom.simulate reads an image path
def test_simulate_reads_an_image_path_as_read_image_does(tmp_path):
    import pushbroom
    from pushbroom.io import read_image, write_image

    rng = np.random.default_rng(5)
    scene = rng.random((53, 61, 4))                       # RGBA: alpha is coverage, not imaged
    scene[..., 3] = 0.5 + 0.5 * scene[..., 3]             # no transparent pixel (alpha 0 is nodata)
    path = write_image(tmp_path / "photo.png", scene, format="png8")
    s = Sensor(3.3, 3.0, 3.1, 1.0, 2.5, 2.9, scan_angle=72.0, array_angle=8.0)
    from_path = pushbroom.simulate(str(path), s)
    im = read_image(path)
    assert im.encoding == "srgb" and im.alpha == 3
    from_array = pushbroom.simulate(im.data[..., :3], s)
    assert isinstance(from_path.charge, np.ndarray) and from_path.charge.shape[2] == 3
    assert_allclose(from_path.charge, from_array.charge, rtol=0, atol=0)
    assert_allclose(from_path.restored, from_array.restored, rtol=0, atol=0)
    # the Path object too, and a bad path is a clear error
    assert_allclose(pushbroom.simulate(path, s, restored=False).charge, from_array.charge, rtol=0, atol=0)
    with pytest.raises(ValueError, match="does not exist"):
        pushbroom.simulate(tmp_path / "missing.jpg", s)


# ------------------------------------------------------------------ JPEG EXIF orientation
def _jpeg_with_orientation(stored: np.ndarray, orientation: int) -> bytes:
    """A JPEG of `stored` with an EXIF APP1 segment holding only the Orientation tag (0x0112)."""
    import struct

    import cv2

    ok, buf = cv2.imencode(".jpg", stored, [cv2.IMWRITE_JPEG_QUALITY, 95])
    assert ok
    tiff = (b"MM\x00*" + struct.pack(">I", 8) + struct.pack(">H", 1)
            + struct.pack(">HHIHH", 0x0112, 3, 1, orientation, 0) + struct.pack(">I", 0))
    app1 = b"Exif\x00\x00" + tiff
    data = buf.tobytes()
    return data[:2] + b"\xff\xe1" + struct.pack(">H", len(app1) + 2) + app1 + data[2:]


#: What a viewer shows of the stored rows and columns for each EXIF orientation (TIFF 6.0 / EXIF 2.3).
_DISPLAYED = {
    1: lambda a: a,
    2: lambda a: a[:, ::-1],                 # mirrored left-right
    3: lambda a: a[::-1, ::-1],              # turned 180 deg
    4: lambda a: a[::-1, :],                 # mirrored top-bottom
    5: lambda a: np.swapaxes(a, 0, 1),       # transposed
    6: lambda a: np.rot90(a, -1),            # turned 90 deg clockwise
    7: lambda a: np.swapaxes(a, 0, 1)[::-1, ::-1],   # transversed
    8: lambda a: np.rot90(a, 1),             # turned 90 deg anticlockwise
}


@pytest.mark.parametrize("orientation", range(1, 9))
@pytest.mark.parametrize("bands", [1, 3])
def test_jpeg_exif_orientation_is_applied_as_viewers_do(tmp_path, orientation, bands):
    from pushbroom.io import read_image

    rng = np.random.default_rng(orientation)
    stored = (rng.random((24, 40) + ((3,) if bands == 3 else ())) * 255).astype(np.uint8)
    plain = tmp_path / "plain.jpg"
    plain.write_bytes(_jpeg_with_orientation(stored, 1))
    tagged = tmp_path / "tagged.jpg"
    tagged.write_bytes(_jpeg_with_orientation(stored, orientation))
    as_stored = read_image(plain).data               # the same compressed pixels, no turn
    shown = read_image(tagged).data
    expect = _DISPLAYED[orientation](as_stored)
    assert shown.shape == expect.shape
    assert_allclose(shown, expect, rtol=0, atol=0)


# ------------------------------------------------------------------ the dark current names its option
@pytest.mark.parametrize("source", ["option", "file"])
def test_dark_current_without_integration_seconds_names_the_option(tmp_path, capsys, source):
    src = tmp_path / "scene.npy"
    np.save(src, np.full((64, 64), 0.5))
    out = tmp_path / "out"
    if source == "option":
        extra = ["--dark-current", "40"]
    else:
        rad = tmp_path / "rad.toml"
        rad.write_text("[radiometry]\nelectrons_per_unit = 1000.0\ndark_current = 40.0\n")
        extra = ["--radiometry", str(rad)]
    assert main(["simulate", str(src), "-o", str(out)] + extra) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "needs --integration-seconds S" in err and "40 electrons per second" in err
    assert not out.exists()
    # given, the run goes through and records it
    assert main(["simulate", str(src), "-o", str(out), "--integration-seconds", "0.002", "--seed", "1"] + extra) == 0
    meta = json.loads((out / "metadata.json").read_text())
    assert meta["radiometry"]["integration_seconds"] == 0.002


def test_verify_json_records_the_track_checks(capsys):
    rc = main(["verify", "--scan-angle", "90", "--directions", "5,40", "--size", "128", "--json"])
    assert rc in (0, 1)
    track = json.loads(capsys.readouterr().out)["track"]
    assert [(t["name"], t["direction_deg"], t["measured_at_deg"]) for t in track] == [
        ("across-track", 0.0, None), ("along-track", 90.0, None)]
    assert all(t["reason"] == "not among the directions given" for t in track)


# ------------------------------------------------------------------ the docs speak of the code as it is
#: What only the code's history says: the date or clock time of a run, "this version" and its kin, a
#: test's node id. A run's date belongs in benchmarks/RESULTS.md, the log of runs; a test is cited by
#: its file.
HISTORY = re.compile(
    r"\b(?:19|20)\d\d-[01]\d-[0-3]\d\b"                                        # 2026-12-16
    r"|\b(?:January|February|March|April|May|June|July|August|September|October|November|December)"
    r",?\s+(?:19|20)\d\d\b"                                                    # December 2026
    r"|\b(?:UTC|GMT)\b"
    r"|\b[0-2]?\d:[0-5]\d\s*(?:-\s*[0-2]?\d:[0-5]\d\s*)?(?:h|am|pm)\b"         # 07:07-07:12 h
    r"|(?i:\b(?:this|that|the previous|a later|the later|the former|an earlier|the earlier) version\b"
    r"|\bthe version before\b|\b(?:in )?the last run\b|\bthe previous code\b|\bthis file's history\b)"
    r"|::test_\w+|`test_\w+`")                                                 # tests/test_x.py::test_y


def _docs_users_read():
    yield ROOT / "README.md"
    for pattern in ("docs/**/*.md", "docs/**/*.rst"):
        yield from sorted(ROOT.glob(pattern))


def test_the_docs_carry_no_history():
    hits = []
    for path in _docs_users_read():
        for k, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
            if HISTORY.search(line):
                hits.append(f"{path.relative_to(ROOT)}:{k}: {line.strip()[:160]}")
    assert not hits, "\n".join(hits)


@pytest.mark.parametrize("line, historical", [
    ("Measured 2026-12-16 on the 2-core machine.", True),
    ("on the project's 2-core machine, December 2026;", True),
    ("| reflect, this version (18:33 UTC) | 87.2 s |", True),
    ("a run at 07:07-07:12 h", True),
    ("The tables above are from the version before this one.", True),
    ("6.6-7.2x (reflect) in the last run", True),
    ("`tests/test_faults.py::test_kill_mid_write_leaves_outdir_untouched`", True),
    ("`test_npy_header_bomb_refused` (sparse file)", True),
    ("`pushbroom --version` prints the distribution's version", False),
    ("checked by `tests/test_scale.py` (float64, 1e-14)", False),
    ("image[384:640, 384:640] and mask[100:112, 120:140]", False),
    ("MTF at Nyquist 0.09 before, 0.17-0.19 after restoration", False),
    ("one line \"OUTDIR ... already holds ...\"", False),
])
def test_the_history_check_tells_them_apart(line, historical):
    assert bool(HISTORY.search(line)) is historical
