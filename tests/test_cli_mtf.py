"""``pushbroom mtf`` in-process: the printed numbers are the theory's, bad
input is one line on stderr with exit code 2, and --plot never leaves a
partial file."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from matplotlib.figure import Figure

from pushbroom import Sensor, load_sensor, theory
from pushbroom_cli.main import main

#: The table prints 4 significant digits: a relative rounding of at most half
#: a unit in the 4th digit, 5e-4 of a value whose mantissa is 1.000.
TABLE_RTOL = 5e-4
#: JSON carries full float precision: same computation, same numbers.
JSON_RTOL = 1e-15

SAMPLE = Path(__file__).resolve().parent.parent / "samples" / "sensor.toml"
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
SIX = ["--pitch", "2", "--aperture-length", "1.5", "--aperture-width", "2.5", "--scan-speed", "1",
       "--integration-time", "0.8", "--line-period", "1.0"]


def run(argv, capsys):
    """main(argv) -> (exit code, stdout, stderr); main returns, never raises SystemExit."""
    rc = main(argv)
    out, err = capsys.readouterr()
    return rc, out, err


def _rows(out):
    """The numeric rows of the table: phi, cutoff, MTF@cut, MTF50 (nan for '-'), N_e."""
    rows = []
    for line in out.splitlines():
        parts = line.split()
        try:
            rows.append([math.nan if p == "-" else float(p) for p in parts])
        except ValueError:
            continue
        if len(parts) != 5:
            rows.pop()
    return np.array(rows)


def _expected(s, phi, guard=True):
    return [phi, float(theory.cutoff(s, phi)), float(theory.nyquist_mtf(s, phi)),
            float(theory.mtf50(s, phi, guard=guard)), float(theory.equivalent_bandwidth(s, phi, guard=guard))]


# --------------------------------------------------------------------------- output
def test_table_matches_theory(capsys):
    rc, out, err = run(["mtf", "--sensor", str(SAMPLE), "--directions", "0,30,90,135"], capsys)
    assert rc == 0 and err == ""
    s = load_sensor(SAMPLE)
    rows = _rows(out)
    assert rows.shape == (4, 5)
    for row, phi in zip(rows, [0, 30, 90, 135]):
        np.testing.assert_allclose(row, _expected(s, phi), rtol=TABLE_RTOL)
    assert "guard filter: on" in out


def test_table_prints_significant_digits_for_a_1000_m_pitch(capsys):
    # a satellite in metres: cutoff 1/(2 c) = 5e-4 cycles per metre across the track
    s = Sensor(pitch=1000.0, aperture_length=900.0, aperture_width=1100.0, scan_speed=7000.0,
               integration_time=0.12, line_period=0.13, scan_angle=70.0)
    argv = ["mtf", *[f"--{k.replace('_', '-')}={v!r}" for k, v in s.to_dict().items()], "--directions", "0,37,90"]
    rc, out, _ = run(argv, capsys)
    assert rc == 0
    rows = _rows(out)
    assert rows.shape == (3, 5)
    for row, phi in zip(rows, [0, 37, 90]):
        np.testing.assert_allclose(row, _expected(s, phi), rtol=TABLE_RTOL)
    # four significant digits of the across-track cutoff, not "0.0005"
    cutoff_field = out.splitlines()[[ln.split()[:1] for ln in out.splitlines()].index(["0.00"])].split()[1]
    assert cutoff_field == "0.0005000"
    # and an MTF50 far below 1e-3 keeps its digits
    digits = [f.lstrip("0.").split("e")[0] for ln in out.splitlines() if ln.split()[:1] == ["37.00"]
              for f in ln.split()[1:]]
    assert all(len(d.replace(".", "")) == 4 for d in digits if d != "-")


def test_default_sensor_is_the_sample(capsys):
    rc, out, _ = run(["mtf", "--directions", "45"], capsys)
    assert rc == 0
    np.testing.assert_allclose(_rows(out)[0], _expected(load_sensor(SAMPLE), 45.0), rtol=TABLE_RTOL)


def _json_value(x):
    return math.nan if x is None else x


def test_json_matches_theory(capsys):
    rc, out, err = run(["mtf", "--sensor", str(SAMPLE), "--json", "--directions", "0, 30,90,150"], capsys)
    assert rc == 0 and err == ""
    data = json.loads(out, parse_constant=lambda c: pytest.fail(f"non-standard JSON constant {c}"))
    s = load_sensor(SAMPLE)
    assert Sensor.from_dict(data["sensor"]) == s
    assert data["guard"] is True
    keys = ["direction_deg", "cutoff", "mtf_at_cutoff", "mtf50", "equivalent_bandwidth"]
    assert [r["direction_deg"] for r in data["directions"]] == [0.0, 30.0, 90.0, 150.0]
    for r in data["directions"]:
        got = [_json_value(r[k]) for k in keys]
        np.testing.assert_allclose(got, _expected(s, r["direction_deg"]), rtol=JSON_RTOL)
    # the sample never falls to 0.5 before the cutoff at phi = 0: JSON null, not NaN
    assert data["directions"][0]["mtf50"] is None


def test_options_override_the_file_and_no_guard(capsys):
    rc, out, _ = run(["mtf", "--sensor", str(SAMPLE), "--scan-angle", "90", "--no-guard", "--json",
                      "--directions", "0,90"], capsys)
    assert rc == 0
    data = json.loads(out)
    s = load_sensor(SAMPLE).replace(scan_angle=90.0)
    assert data["sensor"]["scan_angle"] == 90.0 and data["guard"] is False
    for r in data["directions"]:
        np.testing.assert_allclose([_json_value(r["mtf50"]), r["equivalent_bandwidth"]],
                                   _expected(s, r["direction_deg"], guard=False)[3:], rtol=JSON_RTOL)
    # eq. (27): without the guard filter N_e along i is exactly 1/(2a)
    assert data["directions"][0]["equivalent_bandwidth"] == pytest.approx(1 / (2 * 3.6), rel=1e-12)


def test_all_fields_on_the_command_line(capsys):
    rc, out, _ = run(["mtf", *SIX, "--scan-angle", "45", "--array-angle", "10", "--json", "--directions", "20"],
                     capsys)
    assert rc == 0
    s = Sensor(2, 1.5, 2.5, 1, 0.8, 1.0, scan_angle=45, array_angle=10)
    assert Sensor.from_dict(json.loads(out)["sensor"]) == s


def test_plot_writes_png(tmp_path, capsys):
    out_png = tmp_path / "mtf.png"
    rc, out, err = run(["mtf", "--sensor", str(SAMPLE), "--directions", "0", "--plot", str(out_png)], capsys)
    assert rc == 0 and err == ""
    assert out_png.read_bytes()[:8] == PNG_MAGIC
    assert f"wrote {out_png}" in out
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mtf.png"]


def test_version_and_help(capsys):
    rc, out, _ = run(["--version"], capsys)
    assert rc == 0 and out.startswith("pushbroom-mtf ")
    rc, out, _ = run(["mtf", "--help"], capsys)
    assert rc == 0 and "--directions" in out and "--plot" in out and "--json" in out
    rc, out, _ = run(["--help"], capsys)
    assert rc == 0 and "mtf" in out


# --------------------------------------------------------------------------- bad input
def _assert_one_line_error(rc, out, err, match):
    assert rc == 2
    assert "Traceback" not in err
    assert err.count("\n") == 1 and err.startswith("pushbroom mtf: error: "), err
    assert match in err


@pytest.mark.parametrize(
    "argv, match",
    [
        (["--pitch", "-1"], "pitch must be a positive finite number, got -1.0"),
        (["--integration-time", "5"], "integration_time must not exceed line_period"),
        (["--aperture-length", "9"], "aperture_length must not exceed pitch"),
        (["--scan-angle", "180"], "scan_angle must not be a multiple of 180 deg"),
        (["--directions", "1,x"], "--directions must be comma-separated degrees, got '1,x'"),
        (["--directions", ","], "--directions must be comma-separated finite degrees"),
        (["--directions", "0,nan"], "--directions must be comma-separated finite degrees"),
        (["--plot", "out.jpg"], "--plot must end in .png, .pdf or .svg, got 'out.jpg'"),
    ],
)
def test_bad_values(argv, match, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    rc, out, err = run(["mtf", "--sensor", str(SAMPLE), *argv], capsys)
    _assert_one_line_error(rc, out, err, match)
    assert list(tmp_path.iterdir()) == []


def test_missing_sensor_file(capsys, tmp_path):
    rc, out, err = run(["mtf", "--sensor", str(tmp_path / "none.toml")], capsys)
    _assert_one_line_error(rc, out, err, "none.toml' cannot be read")


def test_bad_sensor_files(capsys, tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[sensor\n", encoding="utf-8")
    rc, out, err = run(["mtf", "--sensor", str(bad)], capsys)
    _assert_one_line_error(rc, out, err, "is not valid TOML")
    bad.write_text(Sensor(1, 1, 1, 1, 1, 1).to_toml() + "colour = 3\n", encoding="utf-8")
    rc, out, err = run(["mtf", "--sensor", str(bad)], capsys)
    _assert_one_line_error(rc, out, err, "unknown sensor field(s) colour")


def test_unparsable_number_exits_2_without_traceback(capsys):
    rc, out, err = run(["mtf", "--pitch", "abc"], capsys)
    assert rc == 2 and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1, err
    assert "argument --pitch: invalid float value: 'abc'" in err


def test_plot_into_missing_folder(capsys, tmp_path):
    target = tmp_path / "no" / "mtf.png"
    rc, out, err = run(["mtf", "--sensor", str(SAMPLE), "--plot", str(target)], capsys)
    _assert_one_line_error(rc, out, err, "does not exist")
    assert not target.parent.exists()


def test_plot_failure_leaves_no_partial_file(capsys, tmp_path, monkeypatch):
    target = tmp_path / "mtf.png"
    target.write_bytes(b"previous")

    def fail(self, fh, *args, **kwargs):
        fh.write(b"\x89PNG half")  # a partial write, then the disk fills up
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(Figure, "savefig", fail)
    rc, out, err = run(["mtf", "--sensor", str(SAMPLE), "--directions", "0", "--plot", str(target), "--overwrite"], capsys)
    _assert_one_line_error(rc, out, err, "No space left on device")
    assert target.read_bytes() == b"previous"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mtf.png"]


def test_no_default_sensor_anywhere(capsys, tmp_path, monkeypatch):
    """An installation without the bundled sensor: the sensor must be given."""
    import pushbroom_cli._common as common

    monkeypatch.setattr(common, "DEFAULT_SENSOR", tmp_path / "missing.toml")
    rc, out, err = run(["mtf", "--directions", "0"], capsys)
    _assert_one_line_error(rc, out, err, "no sensor given: pass --sensor FILE.toml or all of --pitch")


def test_bundled_default_sensor_is_the_sample_sensor(capsys):
    import pushbroom_cli._common as common

    assert common.default_sensor_path().read_bytes() == SAMPLE.read_bytes()
    rc, out, err = run(["mtf", "--directions", "0", "--json"], capsys)
    assert rc == 0 and json.loads(out)["sensor"] == load_sensor(SAMPLE).to_dict()