"""Faults of the process a command runs in: its signals, its memory limit, its output streams, extreme numbers.

SIGQUIT; an address-space limit (``ulimit -v``) too small for a dependency
of the command; stdout on a full disk and a closed stderr; options of
magnitudes float64 cannot hold (docs/reliability.md, "The cases"). Real
subprocesses wherever the fault belongs to the process.
"""

from __future__ import annotations

import os
import resource
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from _processes import child_env, finish
from pushbroom_cli import _environment as _env
from pushbroom_cli.main import main

ROOT = Path(__file__).resolve().parent.parent
SENSOR = ROOT / "samples" / "sensor.toml"
#: How long a subprocess may take to reach a point of its run on a loaded machine, seconds.
PATIENCE = 120.0
#: Address-space limits of the sweep, MiB: below, among and above the dependencies' needs (OpenCV alone maps
#: about 400 MiB beside numpy and scipy).
LIMITS_MIB = (450, 700, 950, 1200)
#: The line OpenBLAS prints before it ends the process when it cannot reserve a buffer (docs/reliability.md).
OPENBLAS_EXIT = "OpenBLAS error: Memory allocation still failed after 10 retries, giving up."
#: The address space Python needs to start and import numpy, MiB (a limit below it is skipped).
PYTHON_START_MIB = 200

# The command line in a subprocess; PB_PAUSE=file: after the first image is written, touch `file` and sleep.
_PRELUDE = r"""
import os, signal, sys, time
from pathlib import Path
for name in ("SIGQUIT", "SIGHUP", "SIGINT"):   # as a terminal gives them, whatever the runner inherited
    signal.signal(getattr(signal, name), signal.default_int_handler if name == "SIGINT" else signal.SIG_DFL)
if os.environ.get("PB_PAUSE"):
    import pushbroom.io as pio
    first = pio.write_image
    def paused(*a, **k):
        out = first(*a, **k)
        Path(os.environ["PB_PAUSE"]).touch()
        time.sleep(120)
        return out
    pio.write_image = paused
from pushbroom_cli.main import main
sys.exit(main(sys.argv[1:]))
"""


def _start(argv, *, cwd=None, preexec_fn=None, stdout=subprocess.PIPE, stderr=subprocess.PIPE, **extra):
    return subprocess.Popen([sys.executable, "-c", _PRELUDE, *map(str, argv)], env=child_env(**extra), cwd=cwd,
                            stdout=stdout, stderr=stderr, text=True, preexec_fn=preexec_fn)


def _finish(proc, timeout=PATIENCE) -> tuple[int, str, str]:
    return finish(proc, timeout)


def _hidden(folder: Path) -> list[str]:
    return sorted(n for n in os.listdir(folder) if "pushbroom-" in n)


def _one_line(err: str, command: str) -> str:
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"pushbroom {command}: "), err
    assert "Traceback" not in err and "pushbroom-tmp" not in err, err
    return lines[0]


def _scene(path: Path, shape=(40, 48)) -> Path:
    np.save(path, np.random.default_rng(0).random(shape).astype(np.float32))
    return path


# ---------------------------------------------------------------------- 1. SIGQUIT
def test_sigquit_terminates_a_run_like_sigterm(tmp_path):
    """Ctrl-\\ mid-write: exit 131, one line, the temporary folder removed, OUTDIR not made."""
    marker = tmp_path / "mid-write"
    proc = _start(["simulate", _scene(tmp_path / "s.npy"), "-o", tmp_path / "out", "--quiet"], PB_PAUSE=marker)
    t0 = time.monotonic()
    while not marker.exists():
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() - t0 < PATIENCE
        time.sleep(0.01)
    assert len(_hidden(tmp_path)) == 1
    proc.send_signal(signal.SIGQUIT)
    rc, _, err = _finish(proc)
    assert rc == 128 + signal.SIGQUIT == 131, err
    assert _one_line(err, "simulate") == "pushbroom simulate: terminated by SIGQUIT"
    assert not (tmp_path / "out").exists() and _hidden(tmp_path) == []


# ---------------------------------------------------------------------- 2-3. the address-space limit
def _limited(mib: int):
    def apply():
        resource.setrlimit(resource.RLIMIT_AS, (mib * 2**20, mib * 2**20))
    return apply


def _python_starts(mib: int) -> bool:
    probe = subprocess.run([sys.executable, "-c", "import numpy"], preexec_fn=_limited(mib), capture_output=True)
    return probe.returncode == 0


_COMMANDS = {
    "simulate": lambda d: ["simulate", _scene(d / "s.npy"), "-o", d / "out"],
    "simulate --chunks": lambda d: ["simulate", _scene(d / "s.npy"), "-o", d / "out", "--chunks", "16"],
    "target": lambda d: ["target", "--normal", "10", "--size", "64", "-o", d / "e.png", "--truth", d / "t.csv"],
    "mtf --plot": lambda d: ["mtf", "--sensor", SENSOR, "--plot", d / "m.png"],
}


@pytest.mark.slow
@pytest.mark.parametrize("mib", LIMITS_MIB)
@pytest.mark.parametrize("name", list(_COMMANDS))
def test_an_address_space_limit_is_one_line_and_leaves_nothing(tmp_path, name, mib):
    """Under ``ulimit -v``: success, or one line (no traceback, never "interrupted"), exit 2, nothing left."""
    if mib < PYTHON_START_MIB or not _python_starts(mib):
        pytest.skip(f"Python and numpy do not start within {mib} MiB")
    argv = _COMMANDS[name](tmp_path)
    before = set(os.listdir(tmp_path))
    rc, _, err = _finish(_start(argv, cwd=tmp_path, preexec_fn=_limited(mib)))
    assert "Traceback" not in err and "interrupted" not in err, err
    assert _hidden(tmp_path) == [], err
    if rc == 1:  # OpenBLAS ends the process itself when it cannot reserve a buffer (a known limit): before any output
        assert err.splitlines() == [OPENBLAS_EXIT] and set(os.listdir(tmp_path)) == before, err
        return
    assert rc in (0, 2), (rc, err)
    if rc == 2:
        line = [t for t in err.splitlines() if t.startswith("pushbroom ")]
        assert len(line) == 1 and ": error: " in line[0], err
        assert set(os.listdir(tmp_path)) == before, err


# zarr's I/O thread refused as an address-space limit refuses it (at 730 MiB on one machine, not on another).
_NO_ZARR_THREAD = r"""
import sys, threading
start = threading.Thread.start
def refused(self):
    if self.name == "zarr_io":
        raise RuntimeError("can't start new thread")
    start(self)
threading.Thread.start = refused
from pushbroom_cli.main import main
sys.exit(main(sys.argv[1:]))
"""


def test_zarr_thread_that_cannot_start_is_one_line_and_nothing_at_exit(tmp_path):
    """zarr's loop thread fails to start: one line, exit 2, and zarr's exit handler prints no traceback after it."""
    argv = _COMMANDS["simulate --chunks"](tmp_path)
    proc = subprocess.Popen([sys.executable, "-c", _NO_ZARR_THREAD, *map(str, argv)], env=child_env(), cwd=tmp_path,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    rc, out, err = _finish(proc)
    assert (rc, out) == (2, ""), err
    assert _one_line(err, "simulate") == ("pushbroom simulate: error: cannot start a thread while starting the "
                                          "worker threads: can't start new thread")
    assert sorted(os.listdir(tmp_path)) == ["s.npy"]


#: An address-space limit the small simulations of `_COMMANDS` fit with a margin (they run within 800 MiB):
#: only the 64 MB malloc arena each thread could reserve would exceed it (up to eight per core).
ROOMY_MIB = 1200


@pytest.mark.slow
@pytest.mark.parametrize("name", ["simulate", "simulate --chunks"])
def test_a_run_that_fits_the_address_space_limit_succeeds(tmp_path, name):
    """Under ``ulimit -v`` with room for the work, the run completes: no thread fails for want of address space."""
    rc, _, err = _finish(_start(_COMMANDS[name](tmp_path) + ["-q"], cwd=tmp_path, preexec_fn=_limited(ROOMY_MIB)))
    assert (rc, err) == (0, "")
    assert (tmp_path / "out" / ("simulation.zarr" if "--chunks" in name else "metadata.json")).exists()


def test_a_dependency_that_cannot_load_is_named_before_any_temporary(tmp_path, monkeypatch, capsys):
    """An import that the limit makes fail: one line naming it and the limit, exit 2, no temporary."""
    import importlib

    real = importlib.import_module

    def failing(name, *a, **k):
        if name == "cv2":
            raise ImportError("/x/cv2.abi3.so: failed to map segment from shared object")
        return real(name, *a, **k)

    monkeypatch.setattr(_env.importlib, "import_module", failing)
    monkeypatch.setattr(_env, "address_space_note", lambda: " (the address-space limit is 800 MB)")
    rc = main(["simulate", str(_scene(tmp_path / "s.npy")), "-o", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert rc == 2
    assert _one_line(err, "simulate") == (
        "pushbroom simulate: error: out of memory while loading OpenCV (cv2, PNG and JPEG) (the address-space limit "
        "is 800 MB): /x/cv2.abi3.so: failed to map segment from shared object")
    assert sorted(os.listdir(tmp_path)) == ["s.npy"]


def test_a_thread_that_cannot_start_mid_run_is_one_line(tmp_path, monkeypatch, capsys):
    from pushbroom_cli import simulate as cli_simulate

    def no_thread(*a, **k):
        raise RuntimeError("can't start new thread")

    monkeypatch.setattr(cli_simulate, "_simulate", no_thread)
    rc = main(["simulate", str(_scene(tmp_path / "s.npy")), "-o", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert rc == 2 and _one_line(err, "simulate").startswith("pushbroom simulate: error: cannot start a thread")
    assert sorted(os.listdir(tmp_path)) == ["s.npy"]


def test_a_sigint_the_process_raises_itself_while_loading_is_not_an_interrupt(monkeypatch):
    """OpenBLAS raises SIGINT in its own process when its threads cannot start: a limit, not Ctrl-C."""
    import importlib

    real = importlib.import_module

    def blas_thread_init(name, *a, **k):
        if name == "scipy.linalg":
            signal.raise_signal(signal.SIGINT)
        return real(name, *a, **k)

    monkeypatch.setattr(_env.importlib, "import_module", blas_thread_init)
    with pytest.raises(_env.EnvironmentLimit, match="cannot start a thread while loading scipy.linalg"):
        _env.load("scipy")


def test_a_sigint_from_outside_while_loading_is_an_interrupt(monkeypatch):
    import importlib

    real = importlib.import_module
    outside = subprocess.Popen  # another process sends it

    def ctrl_c(name, *a, **k):
        if name == "scipy.linalg":
            outside(["kill", "-INT", str(os.getpid())]).wait()
        return real(name, *a, **k)

    monkeypatch.setattr(_env.importlib, "import_module", ctrl_c)
    with pytest.raises(KeyboardInterrupt):
        _env.load("scipy")


# ---------------------------------------------------------------------- 4. the output streams
def test_stdout_on_a_full_disk_after_the_commit_keeps_the_files(tmp_path):
    """``> /dev/full``: the files are complete and kept; one line naming stdout; exit 3."""
    with open("/dev/full", "w") as full:
        rc, _, err = _finish(_start(["simulate", _scene(tmp_path / "s.npy"), "-o", tmp_path / "out"], stdout=full))
    assert rc == _env.STREAMS_EXIT == 3, err
    assert _one_line(err, "simulate") == ("pushbroom simulate: error: cannot write the results to stdout: "
                                          "[Errno 28] No space left on device")
    assert "metadata.json" in os.listdir(tmp_path / "out") and _hidden(tmp_path) == []


def test_a_command_that_only_prints_onto_a_full_disk(tmp_path):
    with open("/dev/full", "w") as full:
        rc, _, err = _finish(_start(["mtf", "--sensor", SENSOR], stdout=full))
    assert rc == 3 and _one_line(err, "mtf").endswith("cannot write the results to stdout: "
                                                      "[Errno 28] No space left on device")


def test_a_closed_stderr_does_nothing_and_exits_3(tmp_path):
    """``2>&-``: no error could be reported, so the run reads and writes nothing (exit 3), no traceback."""
    proc = subprocess.Popen([sys.executable, "-c", _PRELUDE, "simulate", str(_scene(tmp_path / "s.npy")), "-o",
                             str(tmp_path / "out")], env=child_env(), stdout=subprocess.PIPE,
                            preexec_fn=lambda: os.close(2), text=True)
    out, _ = proc.communicate(timeout=PATIENCE)
    assert proc.returncode == 3 and out == ""
    assert sorted(os.listdir(tmp_path)) == ["s.npy"]


# ---------------------------------------------------------------------- 5. numbers float64 cannot hold
@pytest.mark.parametrize("argv, expected", [
    (["mtf", "--sensor", str(SENSOR), "--pitch", "1e308"],
     "pushbroom mtf: error: the sampling cell's area pitch x line step x sin(scan_angle) = 1e+308 x 4.0 x "
     "sin(60.0 deg) is beyond the float64 range; express the lengths in another unit"),
    (["mtf", "--sensor", str(SENSOR), "--pitch", "1e20"],
     "pushbroom mtf: error: pitch=1e+20 and the line step scan_speed x line_period = 4.0 are 2.5e+19 times apart, "
     "more than float64 resolves (4.5e+15): the sample positions would lose the smaller step"),
    (["mtf", *(w for f in ("pitch", "aperture-length", "aperture-width", "scan-speed", "integration-time",
                           "line-period") for w in (f"--{f}", "1e300"))],
     "pushbroom mtf: error: the line step scan_speed x line_period = 1e+300 x 1e+300 overflows float64; express "
     "the lengths and times in other units"),
])
def test_sensor_lengths_beyond_float64_are_refused_in_one_line(argv, expected, capsys):
    rc = main(argv)
    assert rc == 2 and _one_line(capsys.readouterr().err, "mtf") == expected


def test_target_sigma_1e308_is_refused_naming_the_option(tmp_path, capsys):
    rc = main(["target", "--normal", "10", "--size", "64", "--sigma", "1e308", "-o", str(tmp_path / "e.png"),
               "--truth", str(tmp_path / "t.csv")])
    assert rc == 2 and _one_line(capsys.readouterr().err, "target") == (
        "pushbroom target: error: --sigma must be at most 64 px (1 x --size): a wider blur leaves no edge in the "
        "64 x 64 image, got '1e308'")
    assert os.listdir(tmp_path) == []


def test_the_gaussian_mtf_of_a_huge_sigma_is_zero_not_an_overflow():
    from pushbroom import targets

    np.testing.assert_array_equal(targets.edge_mtf([0.0, 0.5, 2.0], sigma=1e308), [1.0, 0.0, 0.0])
    np.testing.assert_array_equal(targets.square_wave_amplitudes(0.1, sigma=1e308, harmonics=2), [0.0, 0.0])


def test_a_block_too_large_for_memory_names_lines_and_detectors(tmp_path, capsys):
    rc = main(["simulate", str(_scene(tmp_path / "s.npy", (128, 128))), "-o", str(tmp_path / "out"),
               "--lines", "1000000", "--detectors", "1000000"])
    line = _one_line(capsys.readouterr().err, "simulate")
    assert rc == 2
    assert line.startswith("pushbroom simulate: error: the block of 1000000 x 1000000 samples (--lines x "
                           "--detectors) needs about 40 TB of memory")
    assert line.endswith("it is too large; use fewer --lines or --detectors") and "128" not in line
    assert sorted(os.listdir(tmp_path)) == ["s.npy"]
