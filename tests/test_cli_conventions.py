"""The conventions every ``pushbroom`` command shares (docs/cli.md): ``--json`` holds what the
human output says, ``-q`` leaves a clean run's stderr empty, ``-V``, ``python -m pushbroom``,
one-line refusals of a mistyped option or command with the nearest one named, and the exit
statuses documented where users read them."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from pushbroom_cli._options import EXIT_CODES
from pushbroom_cli.main import COMMANDS, build_parser, main, version_text

import pushbroom
from pushbroom import targets
from pushbroom._shared.extras import DISTRIBUTION

ROOT = Path(__file__).resolve().parent.parent
SAMPLE = ROOT / "samples" / "sensor.toml"
#: A sensor whose guard-off charge of a 160 px scene restores onto a product grid (as tests/test_cli_restore.py).
RESTORE_SENSOR = ["--pitch", "4.3", "--aperture-length", "3.87", "--aperture-width", "3.9", "--scan-speed", "1",
                  "--integration-time", "3.0", "--line-period", "3.83", "--scan-angle", "75", "--array-angle", "20"]
#: The human output rounds to 4 decimals: half a unit of the 4th.
ROUND4 = 5e-5
WORDS = [name.replace("_", "-") for name in COMMANDS]


def run(argv, capsys):
    """main(argv) -> (exit code, stdout, stderr)."""
    rc = main(argv)
    out, err = capsys.readouterr()
    return rc, out, err


def strict(text: str):
    """`text` parsed as strict JSON (no NaN or Infinity tokens)."""
    return json.loads(text, parse_constant=lambda c: pytest.fail(f"non-standard JSON constant {c}"))


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    base = tmp_path_factory.mktemp("scene")
    np.save(base / "s.npy", np.random.default_rng(1).random((64, 64)))
    from scipy.ndimage import gaussian_filter

    smooth = 0.5 + 2.0 * gaussian_filter(np.random.default_rng(5).normal(size=(160, 160)), 2.0)
    np.save(base / "smooth.npy", smooth)
    np.save(base / "edge.npy", targets.edge(96, normal=10.0, sigma=1.0))
    return base


@pytest.fixture(scope="module")
def simulation(scene):
    """A guard-off, noise-free, charge-only simulation that `restore` can read."""
    out = scene / "sim"
    assert main(["simulate", str(scene / "smooth.npy"), "-o", str(out), "--no-guard", "--charge-only", "-q",
                 *RESTORE_SENSOR]) == 0
    return out


# ------------------------------------------------------------------------------ every command has them
@pytest.mark.parametrize("word", WORDS)
def test_every_command_has_json_and_all_but_presets_have_quiet(word):
    sub = build_parser().commands[word]
    options = {o for a in sub._actions for o in a.option_strings}
    assert "--json" in options
    assert ({"-q", "--quiet"} <= options) == (word != "presets")


# ------------------------------------------------------------------------------ version, python -m
@pytest.mark.parametrize("flag", ["-V", "--version"])
def test_version_flags(flag, capsys):
    rc, out, err = run([flag], capsys)
    assert rc == 0 and err == ""
    assert out == version_text() + "\n"
    assert out.startswith(f"{DISTRIBUTION} {pushbroom.__version__} (import package pushbroom from ")


def _python_m(*argv):
    return subprocess.run([sys.executable, "-m", "pushbroom", *argv], capture_output=True, text=True, cwd=ROOT,
                          timeout=120, check=False)


def test_python_m_pushbroom_is_the_command_line(capsys):
    done = _python_m("--version")
    assert done.returncode == 0 and done.stderr == ""
    assert done.stdout == version_text() + "\n"
    done = _python_m("simulat")
    assert done.returncode == 2 and done.stdout == ""
    assert done.stderr == "pushbroom: unrecognized command simulat; did you mean simulate?\n"
    done = _python_m("mtf", "--directions", "0", "--json")
    rc, out, _ = run(["mtf", "--directions", "0", "--json"], capsys)
    assert done.returncode == rc == 0 and json.loads(done.stdout) == json.loads(out)


# ------------------------------------------------------------------------------ mistyped options and commands
@pytest.mark.parametrize("argv, line", [
    (["simulate", "in.png", "-o", "out", "--pitchh", "2"],
     "pushbroom simulate: unrecognized option --pitchh; did you mean --pitch?"),
    (["simulate", "in.png", "--pitchh", "2"],   # named before the missing -o
     "pushbroom simulate: unrecognized option --pitchh; did you mean --pitch?"),
    (["mtf", "--pitchh=2"], "pushbroom mtf: unrecognized option --pitchh; did you mean --pitch?"),
    (["mtf", "--directons", "0"], "pushbroom mtf: unrecognized option --directons; did you mean --directions?"),
    (["presets", "--jsn"], "pushbroom presets: unrecognized option --jsn; did you mean --json?"),
    (["edge-mtf", "e.npy", "--pixl-size", "2"],
     "pushbroom edge-mtf: unrecognized option --pixl-size; did you mean --pixel-size?"),
    (["target", "--sigmaa", "1"], "pushbroom target: unrecognized option --sigmaa; did you mean --sigma?"),
    (["verify", "--sizee", "64"], "pushbroom verify: unrecognized option --sizee; did you mean --size?"),
    (["restore", "sim", "-o", "p", "--kernl", "keys"],
     "pushbroom restore: unrecognized option --kernl; did you mean --kernel?"),
    (["mtf", "--zzzzzz"], "pushbroom mtf: unrecognized option --zzzzzz (see 'pushbroom mtf --help')"),
    (["--verison"], "pushbroom: unrecognized option --verison; did you mean --version?"),
    (["simulat", "in.png"], "pushbroom: unrecognized command simulat; did you mean simulate?"),
    (["edge_mtf", "e.npy"], "pushbroom: unrecognized command edge_mtf; did you mean edge-mtf?"),
    (["resotre"], "pushbroom: unrecognized command resotre; did you mean restore?"),
    (["xyz"], "pushbroom: unrecognized command xyz; the commands are " + ", ".join(WORDS)),
])
def test_mistyped_option_or_command_is_one_line_exit_2(argv, line, capsys):
    rc, out, err = run(argv, capsys)
    assert (rc, out, err) == (2, "", line + "\n")


def test_values_that_look_like_options_are_not_called_mistyped(capsys):
    rc, _, err = run(["mtf", "--pitch", "-1"], capsys)   # a negative value: the library's own message
    assert rc == 2 and err == "pushbroom mtf: error: pitch must be a positive finite number, got -1.0\n"
    rc, _, err = run(["mtf", "--pit", "3", "--directions", "0", "--json"], capsys)   # an abbreviation argparse takes
    assert rc == 2 and "aperture_length must not exceed pitch" in err and "unrecognized" not in err
    rc, _, err = run(["mtf", "extra"], capsys)
    assert (rc, err) == (2, "pushbroom mtf: error: unrecognized arguments: extra (see 'pushbroom mtf --help')\n")


# ------------------------------------------------------------------------------ exit statuses
def test_exit_statuses_are_in_the_help_epilog_and_in_docs(capsys):
    rc, out, _ = run(["--help"], capsys)
    assert rc == 0 and "exit status:" in out
    for code, _ in EXIT_CODES:
        assert re.search(rf"^\s+{code}\s+\S", out, re.MULTILINE), code
    table = (ROOT / "docs" / "cli.md").read_text(encoding="utf-8")
    documented = {int(m) for m in re.findall(r"^\| (\d+) \|", table, re.MULTILINE)}
    assert documented == {code for code, _ in EXIT_CODES}


# ------------------------------------------------------------------------------ --json holds the human output
def test_mtf_json_holds_the_table(capsys):
    argv = ["mtf", "--sensor", str(SAMPLE), "--directions", "0,45,90"]
    _, table, _ = run(argv, capsys)
    rc, out, err = run([*argv, "--json"], capsys)
    doc = strict(out)
    assert rc == 0 and err == "" and doc["written"] == []
    rows = [line.split() for line in table.splitlines() if re.match(r"\s+\d", line)]
    assert [float(r[0]) for r in rows] == [d["direction_deg"] for d in doc["directions"]]
    np.testing.assert_allclose([float(r[1]) for r in rows], [d["cutoff"] for d in doc["directions"]], rtol=5e-4)


def test_presets_json_holds_the_table(capsys):
    _, table, _ = run(["presets"], capsys)
    rc, out, _ = run(["presets", "--json"], capsys)
    names = [r["name"] for r in strict(out)]
    assert rc == 0 and names == [line.split()[0] for line in table.splitlines()[1:1 + len(names)]]


def test_edge_mtf_json_holds_the_summary(scene, tmp_path, capsys):
    argv = ["edge-mtf", str(scene / "edge.npy"), "--csv", str(tmp_path / "c.csv")]
    _, text, _ = run(argv, capsys)
    rc, out, _ = run([*argv, "--json", "--overwrite"], capsys)
    doc = strict(out)
    mtf50 = float(re.search(r"^MTF50\s+([\d.]+) cycles/px$", text, re.MULTILINE).group(1))
    assert rc == 0 and abs(doc["mtf50"] - mtf50) <= ROUND4
    assert f"wrote {tmp_path / 'c.csv'}" in text and doc["written"] == [str(tmp_path / "c.csv")]


def test_edge_mtf_auto_json_holds_the_table(scene, capsys):
    argv = ["edge-mtf", str(scene / "edge.npy"), "--auto"]
    _, text, _ = run(argv, capsys)
    rc, out, _ = run([*argv, "--json"], capsys)
    doc = strict(out)
    found, rejected = map(int, re.match(r"(\d+) edges measured, (\d+) rejected", text).groups())
    assert rc == 0 and (len(doc["edges"]), len(doc["rejected"])) == (found, rejected) and found >= 1
    assert doc["written"] == []


def test_target_json_holds_what_was_written(tmp_path, capsys):
    rc, text, _ = run(["target", "--normal", "10", "--size", "64", "-o", str(tmp_path / "a.npy"),
                       "--truth", str(tmp_path / "a.csv")], capsys)
    assert rc == 0 and text == f"wrote {tmp_path / 'a.npy'}, {tmp_path / 'a.csv'}\n"
    rc, out, _ = run(["target", "--normal", "10", "--size", "64", "-o", str(tmp_path / "b.npy"),
                      "--truth", str(tmp_path / "b.csv"), "--json"], capsys)
    doc = strict(out)
    assert rc == 0 and doc["written"] == [str(tmp_path / "b.npy"), str(tmp_path / "b.csv")]
    assert (doc["normal_deg"], doc["size"], doc["positions"]) == (10.0, 64, None)


def test_verify_json_holds_the_result(tmp_path, capsys):
    argv = ["verify", "--sensor", str(SAMPLE), "--directions", "45", "--size", "128"]
    rc_text, text, _ = run([*argv, "--report", str(tmp_path / "r1")], capsys)
    rc, out, _ = run([*argv, "--json", "--report", str(tmp_path / "r2"), "--no-plots"], capsys)
    doc = strict(out)
    assert rc == rc_text and ("result: PASS" in text) == doc["passed"] == (rc == 0)
    assert f"files into {tmp_path / 'r1'}" in text
    assert sorted(Path(p).name for p in doc["written"]) == ["verify.csv", "verify.md"]


def test_simulate_json_holds_the_summary(scene, tmp_path, capsys):
    rc, text, _ = run(["simulate", str(scene / "s.npy"), "-o", str(tmp_path / "a"), "--format", "npy"], capsys)
    wrote, *notes = text.splitlines()
    lines, detectors = map(int, re.search(r"charge\.npy \((\d+) lines x (\d+) detectors\)", wrote).groups())
    rc, out, err = run(["simulate", str(scene / "s.npy"), "-o", str(tmp_path / "b"), "--format", "npy", "--json"],
                       capsys)
    doc = strict(out)
    assert rc == 0 and err == ""
    assert (doc["lines"], doc["detectors"], doc["restored_shape"]) == (lines, detectors, [64, 64])
    assert doc["notes"] == notes and notes[0].startswith("block: ")
    assert sorted(Path(p).name for p in doc["written"]) == sorted(p.name for p in (tmp_path / "b").iterdir())
    assert np.load(tmp_path / "b" / "positions.npy").shape[:2] == (lines, detectors)


def test_restore_json_holds_the_summary(simulation, tmp_path, capsys):
    rc, text, _ = run(["restore", str(simulation), "-o", str(tmp_path / "a")], capsys)
    h, w, spacing, gain = re.search(r"product\.exr (\d+)x(\d+) at ([\d.e+-]+), .* noise gain ([\d.e+-]+)$",
                                    text.strip()).groups()
    rc, out, _ = run(["restore", str(simulation), "-o", str(tmp_path / "b"), "--json"], capsys)
    doc = strict(out)
    assert rc == 0 and doc["shape"] == [int(h), int(w)]
    assert f"{doc['pixel_size']:.6g}" == spacing and f"{doc['noise_gain']:.4g}" == gain
    assert sorted(Path(p).name for p in doc["written"]) == sorted(p.name for p in (tmp_path / "b").iterdir())


# ------------------------------------------------------------------------------ -q: a clean run is silent
def test_quiet_simulate_and_target_print_nothing(scene, tmp_path, capsys):
    assert run(["simulate", str(scene / "s.npy"), "-o", str(tmp_path / "s"), "-q"], capsys) == (0, "", "")
    assert run(["target", "--normal", "10", "--size", "64", "-o", str(tmp_path / "e.npy"),
                "--truth", str(tmp_path / "e.csv"), "-q"], capsys) == (0, "", "")


def test_quiet_restore_drops_its_note(simulation, tmp_path, capsys):
    rc, _, err = run(["restore", str(simulation), "-o", str(tmp_path / "a"), "--target-nyquist", "0.2"], capsys)
    assert rc == 0 and err.startswith("pushbroom restore: the simulation is noise-free")   # a note, without -q
    assert run(["restore", str(simulation), "-o", str(tmp_path / "b"), "--target-nyquist", "0.2", "-q"],
               capsys) == (0, "", "")


def test_quiet_keeps_the_results_and_drops_the_wrote_lines(scene, tmp_path, capsys):
    _, table, _ = run(["mtf", "--directions", "0"], capsys)
    rc, out, err = run(["mtf", "--directions", "0", "--plot", str(tmp_path / "m.png"), "-q"], capsys)
    assert (rc, out, err) == (0, table, "") and (tmp_path / "m.png").is_file()
    _, text, _ = run(["edge-mtf", str(scene / "edge.npy")], capsys)
    rc, out, err = run(["edge-mtf", str(scene / "edge.npy"), "--csv", str(tmp_path / "c.csv"), "-q"], capsys)
    assert (rc, out, err) == (0, text, "") and (tmp_path / "c.csv").is_file()
    rc, out, err = run(["verify", "--sensor", str(SAMPLE), "--directions", "45", "--size", "128",
                        "--report", str(tmp_path / "r"), "--no-plots", "-q"], capsys)
    assert err == "" and "result: " in out and "wrote" not in out and (tmp_path / "r" / "verify.md").is_file()


def test_quiet_with_json_prints_only_the_document(scene, tmp_path, capsys):
    rc, out, err = run(["simulate", str(scene / "s.npy"), "-o", str(tmp_path / "s"), "-q", "--json"], capsys)
    assert rc == 0 and err == "" and strict(out)["outdir"] == str(tmp_path / "s")


def test_options_that_would_have_no_effect_are_named_in_a_warning(scene, tmp_path, capsys):
    """The run is what it would be without them (exit 0, the same files); stderr says so, stdout is unchanged."""
    rc, out, err = run(["simulate", str(scene / "s.npy"), "-o", str(tmp_path / "a"), "--format", "npy", "--seed", "3",
                        "--integration-seconds", "0.01", "--json"], capsys)
    assert rc == 0 and strict(out)["files"].get("charge_dn") is None
    assert err == ("pushbroom simulate: warning: --seed and --integration-seconds have no effect without --noise "
                   "(or another radiometry option): the run is noise-free, with no charge_dn\n")
    rc, _, err = run(["simulate", str(scene / "s.npy"), "-o", str(tmp_path / "b"), "--format", "npy", "--noise",
                      "--seed", "3", "--quiet"], capsys)
    assert rc == 0 and err == ""
    argv = ["verify", "--sensor", str(SAMPLE), "--directions", "45", "--size", "128", "--json"]
    rc, out, err = run([*argv, "--kernel", "keys", "--method", "cls"], capsys)
    rc_plain, out_plain, err_plain = run(argv, capsys)
    assert err == "pushbroom verify: warning: --kernel, --method have no effect without --restore: the run checks the charge\n"
    assert (rc, strict(out)["rows"]) == (rc_plain, strict(out_plain)["rows"]) and err_plain == ""


def test_an_option_value_that_starts_with_a_minus_sign_is_a_value(tmp_path, capsys):
    """'-5,0,50,50' and '-1e-1' are values (checked and named by their option), not unknown options."""
    img = tmp_path / "e.png"
    assert main(["target", "--normal", "-1e-1", "--size", "64", "-o", str(img), "--truth", str(tmp_path / "t.csv"),
                 "--quiet"]) == 0
    capsys.readouterr()
    rc, out, err = run(["edge-mtf", str(img), "--roi", "-5,0,50,50"], capsys)
    assert rc == 2 and out == "" and "got (-5, 0, 50, 50)" in err and err.count("\n") == 1
    rc, _, err = run(["edge-mtf", str(img), "--roi", "--csv"], capsys)
    assert rc == 2 and "argument --roi: expected one argument" in err
