"""`pushbroom target`, `pushbroom edge-mtf` and `pushbroom verify`, run in-process."""

import json
from pathlib import Path

import numpy as np
import pytest

from pushbroom import load_sensor, targets, theory, verify
from pushbroom_cli.main import main

SAMPLE_TOML = Path(__file__).resolve().parent.parent / "samples" / "sensor.toml"

#: 16-bit PNG quantisation of a 0.1..0.9 edge: 1/65535 per sample, far below
#: the measurement floor of 0.005.
FLOOR = 0.005


def _truth(path):
    rows = [ln for ln in Path(path).read_text().splitlines() if not ln.startswith("#")]
    assert rows[0] == "frequency,mtf"
    return np.array([[float(v) for v in r.split(",")] for r in rows[1:]])


def _one_line_error(capsys, what):
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"pushbroom {what}: error:"), err
    assert "Traceback" not in err[0]
    return err[0]


@pytest.mark.parametrize("suffix", [".png", ".npy", ".tif", ".exr"])
def test_target_then_edge_mtf_recovers_truth(tmp_path, capsys, suffix):
    img, truth, curve = tmp_path / f"e{suffix}", tmp_path / "t.csv", tmp_path / "m.csv"
    assert main(["target", "--normal", "7", "--size", "128", "--sigma", "0.9", "-o", str(img), "--truth", str(truth)]) == 0
    text = truth.read_text()
    assert "normal_angle_deg = 7.000000" in text and "cycles per pixel" in text
    t = _truth(truth)
    np.testing.assert_allclose(t[:, 1], targets.edge_mtf(t[:, 0], sigma=0.9), rtol=1e-9)
    capsys.readouterr()
    assert main(["edge-mtf", str(img), "--csv", str(curve)]) == 0
    out = capsys.readouterr().out
    assert "MTF50" in out and "MTF at Nyquist" in out and "oversampling" in out
    m = _truth(curve)
    assert np.max(np.abs(m[:, 1] - targets.edge_mtf(m[:, 0], sigma=0.9))[m[:, 0] <= 0.5]) <= FLOOR


def test_target_through_sensor_writes_charge_positions_and_truth(tmp_path, capsys):
    img, truth = tmp_path / "c.npy", tmp_path / "t.csv"
    args = ["target", "--normal", "20", "--size", "256", "--through", str(SAMPLE_TOML), "-o", str(img), "--truth", str(truth)]
    assert main(args) == 0
    pos = tmp_path / "c.positions.npy"
    assert pos.is_file()
    q, P = np.load(img), np.load(pos)
    assert P.shape == q.shape + (2,)
    s = load_sensor(SAMPLE_TOML)
    t = _truth(truth)
    expect = targets.edge_mtf(t[:, 0], sigma=1.0) * theory.mtf_polar(s, t[:, 0], 20.0, guard=True)
    np.testing.assert_allclose(t[:, 1], expect, rtol=1e-9, atol=1e-15)
    assert "guard on" in truth.read_text()
    # measured on the charge with its positions: physical distances, the lattice's cutoff
    capsys.readouterr()
    assert main(["edge-mtf", str(img), "--positions", str(pos), "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["normal_angle"] == pytest.approx(20.0, abs=0.05)
    assert res["cutoff"] == pytest.approx(float(theory.cutoff(s, 20.0)), rel=1e-4)  # at the fitted normal


def test_target_no_guard(tmp_path):
    img, truth = tmp_path / "c.npy", tmp_path / "t.csv"
    assert main(["target", "--normal", "20", "--size", "128", "--through", str(SAMPLE_TOML), "--no-guard",
                 "-o", str(img), "--truth", str(truth)]) == 0
    t = _truth(truth)
    s = load_sensor(SAMPLE_TOML)
    expect = targets.edge_mtf(t[:, 0], sigma=1.0) * theory.mtf_polar(s, t[:, 0], 20.0, guard=False)
    np.testing.assert_allclose(t[:, 1], expect, rtol=1e-9, atol=1e-15)


def test_target_refuses_to_overwrite(tmp_path, capsys):
    img, truth = tmp_path / "e.npy", tmp_path / "t.csv"
    truth.write_text("keep")
    assert main(["target", "--normal", "5", "--size", "64", "-o", str(img), "--truth", str(truth)]) == 2
    assert "exists; pass --overwrite" in _one_line_error(capsys, "target")
    assert truth.read_text() == "keep" and not img.exists()
    assert main(["target", "--normal", "5", "--size", "64", "-o", str(img), "--truth", str(truth), "--overwrite"]) == 0
    assert truth.read_text().startswith("#")


@pytest.mark.parametrize(
    "extra,message",
    [
        (["--size", "abc"], "--size must be an integer"),
        (["--size", "8"], "--size must be at least 16"),
        (["--contrast", "2"], r"--contrast must be in \(0, 1\]"),
        (["--sigma", "-1"], "--sigma must be a non-negative number"),
        (["--normal", "nan"], "--normal must be a finite number"),
        (["--no-guard"], "--no-guard needs --through"),
        (["--through", "missing.toml"], "cannot be read"),
        (["--through", str(SAMPLE_TOML), "--sigma", "0.5"], "at least 0.7 px with --through"),
    ],
)
def test_target_bad_input(tmp_path, capsys, extra, message):
    img, truth = tmp_path / "e.npy", tmp_path / "t.csv"
    base = ["target", "--normal", "5", "--size", "64", "-o", str(img), "--truth", str(truth)]
    # later options win in argparse: append the bad one
    assert main(base + extra) == 2
    import re

    assert re.search(message, _one_line_error(capsys, "target"))
    assert not img.exists() and not truth.exists()


def test_target_bad_suffixes(tmp_path, capsys):
    assert main(["target", "--normal", "5", "--size", "64", "-o", str(tmp_path / "e.jpg"), "--truth",
                 str(tmp_path / "t.csv")]) == 2
    assert "-o must end in" in _one_line_error(capsys, "target")
    assert main(["target", "--normal", "5", "--size", "64", "-o", str(tmp_path / "e.npy"), "--truth",
                 str(tmp_path / "t.txt")]) == 2
    assert "--truth must end in .csv" in _one_line_error(capsys, "target")


def test_edge_mtf_plot_json_and_warnings(tmp_path, capsys):
    img = tmp_path / "e.npy"
    np.save(img, targets.edge(96, normal=45.0, sigma=1.0))
    plot = tmp_path / "p.png"
    assert main(["edge-mtf", str(img), "--plot", str(plot), "--json"]) == 0
    captured = capsys.readouterr()
    res = json.loads(captured.out)
    assert res["method"] == "degenerate" and len(res["frequency"]) == len(res["mtf"])
    assert "warning: poor phase coverage" in captured.err
    assert plot.stat().st_size > 1000
    # refuses to overwrite the plot
    assert main(["edge-mtf", str(img), "--plot", str(plot)]) == 2
    assert "exists; pass --overwrite" in _one_line_error(capsys, "edge-mtf")


def test_edge_mtf_freezes_the_collector_only_as_its_own_process(tmp_path, capsys):
    # gc.freeze makes every object then alive permanent: right for the command's process, which ends
    # with the command, wrong for a caller's own process (its cycles would never be collected again)
    import gc
    import subprocess
    import sys

    img = tmp_path / "e.npy"
    np.save(img, targets.edge(96, normal=5.0, sigma=1.0))
    frozen = gc.get_freeze_count()
    assert main(["edge-mtf", str(img), "-q"]) == 0 and gc.get_freeze_count() == frozen
    capsys.readouterr()
    child = ("import gc, sys; from pushbroom_cli.main import main; "
             f"sys.argv = ['pushbroom', 'edge-mtf', {str(img)!r}, '-q']; code = main(); "
             "print(code, gc.get_freeze_count() > 0)")
    out = subprocess.run([sys.executable, "-c", child], capture_output=True, text=True, check=True).stdout
    assert out.split()[-2:] == ["0", "True"]


def test_edge_mtf_as_its_own_process_ends_without_the_interpreters_exit(tmp_path, capsys):
    # the console script (main.entry) ends edge-mtf's process at once, its results flushed first; a command
    # that may hold a library's exit handlers (mtf here) goes through the interpreter's exit
    import subprocess
    import sys

    img = tmp_path / "e.npy"
    np.save(img, targets.edge(96, normal=5.0, sigma=1.0))
    assert main(["edge-mtf", str(img), "--json"]) == 0
    expected = capsys.readouterr().out
    child = ("import atexit, sys; from pushbroom_cli.main import entry; "
             "atexit.register(lambda: print('interpreter exit', file=sys.stderr)); "
             "sys.argv = ['pushbroom', *sys.argv[1:]]; entry()")
    run = subprocess.run([sys.executable, "-c", child, "edge-mtf", str(img), "--json"], capture_output=True,
                         text=True)
    assert (run.returncode, run.stdout, run.stderr) == (0, expected, "")
    run = subprocess.run([sys.executable, "-c", child, "edge-mtf", str(tmp_path / "none.npy")], capture_output=True,
                         text=True)
    assert run.returncode == 2 and run.stderr.startswith("pushbroom edge-mtf: error: ") and "interpreter exit" not in run.stderr
    run = subprocess.run([sys.executable, "-c", child, "mtf", "-q"], capture_output=True, text=True)
    assert (run.returncode, run.stderr) == (0, "interpreter exit\n")


def test_edge_mtf_roi_and_pixel_size(tmp_path, capsys):
    img = tmp_path / "bars.npy"
    np.save(img, targets.bars(128, frequency=1 / 128, normal=6.0, sigma=2.0, pixel_size=2.0))
    assert main(["edge-mtf", str(img), "--pixel-size", "2"]) == 2
    assert "more than one edge" in _one_line_error(capsys, "edge-mtf")
    assert main(["edge-mtf", str(img), "--roi", "40,0,48,128", "--pixel-size", "2", "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["nyquist"] == pytest.approx(0.25)


@pytest.mark.parametrize(
    "extra,message",
    [
        (["--roi", "1,2,3"], "--roi must be four integers"),
        (["--pixel-size", "0"], "--pixel-size must be a positive number"),
        (["--window", "x"], "--window must be a positive number"),
        (["--csv", "out.txt"], "--csv must end in .csv"),
        (["--plot", "out.gif"], "--plot must end in"),
        (["--band", "2"], "has one band"),
    ],
)
def test_edge_mtf_bad_options(tmp_path, capsys, extra, message):
    img = tmp_path / "e.npy"
    np.save(img, targets.edge(64, normal=5.0))
    assert main(["edge-mtf", str(img)] + extra) == 2
    assert message in _one_line_error(capsys, "edge-mtf")


def test_edge_mtf_bad_files(tmp_path, capsys):
    assert main(["edge-mtf", str(tmp_path / "none.npy")]) == 2
    _one_line_error(capsys, "edge-mtf")
    rgb = tmp_path / "rgb.npy"
    np.save(rgb, np.dstack([targets.edge(64, normal=5.0)] * 3))
    assert main(["edge-mtf", str(rgb)]) == 2
    assert "choose one with --band" in _one_line_error(capsys, "edge-mtf")
    assert main(["edge-mtf", str(rgb), "--band", "1"]) == 0
    capsys.readouterr()
    pos = tmp_path / "pos.npy"
    np.save(pos, np.zeros((3, 3, 2)))
    img = tmp_path / "e.npy"
    np.save(img, targets.edge(64, normal=5.0))
    assert main(["edge-mtf", str(img), "--positions", str(pos)]) == 2
    assert "positions must have shape" in _one_line_error(capsys, "edge-mtf")
    bad = tmp_path / "bad.npy"
    bad.write_text("not npy")
    assert main(["edge-mtf", str(img), "--positions", str(bad)]) == 2
    assert "cannot be read as .npy" in _one_line_error(capsys, "edge-mtf")


def test_verify_cli_pass_and_report(tmp_path, capsys):
    rep = tmp_path / "rep"
    args = ["verify", "--scan-angle", "90", "--directions", "15", "--size", "320", "--report", str(rep)]
    assert main(args) == 0
    out = capsys.readouterr().out
    assert "result: PASS" in out and "| 15.0000 |" in out
    assert (rep / "verify.csv").is_file() and (rep / "verify.md").is_file() and (rep / "verify_phi015.00.png").is_file()
    before = (rep / "verify.csv").read_text()
    assert main(args) == 2
    assert "pass --overwrite" in _one_line_error(capsys, "verify")
    assert (rep / "verify.csv").read_text() == before


def test_verify_cli_exit_1_on_failure(monkeypatch, capsys):
    real = verify.run

    def failing(*a, **k):
        r = real(*a, **k)
        rows = tuple(type(x)(**{**x.__dict__, "passed": False}) for x in r.results)
        return type(r)(**{**r.__dict__, "results": rows})

    monkeypatch.setattr(verify, "run", failing)
    assert main(["verify", "--directions", "40", "--size", "128", "--json"]) == 1
    res = json.loads(capsys.readouterr().out)
    assert res["passed"] is False and {r["result"] for r in res["rows"]} >= {"FAIL"}


def test_verify_cli_bad_input(tmp_path, capsys):
    assert main(["verify", "--directions", "a,b"]) == 2
    assert "--directions must be comma-separated degrees" in _one_line_error(capsys, "verify")
    assert main(["verify", "--pixel-size", "abc"]) == 2
    assert "--pixel-size must be a positive number" in _one_line_error(capsys, "verify")
    assert main(["verify", "--pixel-size", "-1", "--directions", "30"]) == 2
    assert "pixel_size must be a positive finite number, got -1" in _one_line_error(capsys, "verify")
    assert main(["verify", "--size", "10"]) == 2
    assert "size must be at least 64" in _one_line_error(capsys, "verify")
    f = tmp_path / "file"
    f.write_text("x")
    assert main(["verify", "--report", str(f)]) == 2
    assert "is not a folder" in _one_line_error(capsys, "verify")
