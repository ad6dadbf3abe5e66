"""Faults while writing: concurrent runs, kills, full disks, umask, unwritable destinations.

Every command that writes commits through `pushbroom._atomic`; these tests
attack that mechanism from outside, with real subprocesses where the fault
needs one (races, signals, a file-size limit): of two runs into one new
destination exactly one wins, ``--overwrite`` never mixes two runs and never
removes a user's file, a killed run leaves the destination untouched and its
temporaries are removed by the next run, an I/O error is one line naming the
user's file with nothing left behind, and files get the user's umask.
Inputs are tiny: the commands' own work is not what is tested.
"""

from __future__ import annotations

import json
import os
import random
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest

from pushbroom import _atomic
from pushbroom.io import read_image, write_image
from pushbroom_cli import simulate as cli_simulate
from pushbroom_cli.main import main

#: float32 storage of the charge in EXR: relative rounding of float32.
F32_ROUND = 6e-8
#: How long a subprocess may take to reach a point of the run on a loaded machine, seconds.
PATIENCE = 60.0

# The command line in a subprocess, with optional fault seams set by environment variables:
#   PB_FSIZE=n      file-size limit of n bytes (SIGXFSZ ignored, so write() fails with EFBIG)
#   PB_UMASK=octal  the process umask
#   PB_BARRIER=dir, PB_PARTIES=k, PB_TARGETS=name,...
#                   each commit to a destination called `name` waits until k processes reach it
#   PB_PAUSE=file   after the first image is written (mid-write), touch `file` and sleep
#   PB_RUNS=json    several command lines in this one process: prints "rc N" for each on stdout
#                   and ends each one's stderr with a line "@@"; an item {"umask": "27", "argv": [...]}
#                   sets the umask first
_PRELUDE = r"""
import json, os, resource, signal, sys, time
from pathlib import Path
env = os.environ
if env.get("PB_UMASK"):
    os.umask(int(env["PB_UMASK"], 8))
if env.get("PB_FSIZE"):
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    n = int(env["PB_FSIZE"])
    resource.setrlimit(resource.RLIMIT_FSIZE, (n, n))
if env.get("PB_BARRIER"):
    from pushbroom import _atomic
    bar, parties, names = Path(env["PB_BARRIER"]), int(env["PB_PARTIES"]), env["PB_TARGETS"].split(",")
    def wrap(orig):
        def commit(self, *a, **k):
            paths = getattr(self, "paths", None) or [self.target]
            for name in {Path(p).name for p in paths} & set(names):
                here = bar / name
                here.mkdir(exist_ok=True)
                (here / str(os.getpid())).touch()
                t0 = time.monotonic()
                while len(os.listdir(here)) < parties and time.monotonic() - t0 < 30:
                    time.sleep(0.001)
            return orig(self, *a, **k)
        return commit
    for cls in (_atomic.OutputFolder, _atomic.OutputFiles, _atomic.OutputTree):
        cls.commit = wrap(cls.commit)
if env.get("PB_PAUSE"):
    import pushbroom.io as pio
    first = pio.write_image
    def paused(*a, **k):
        out = first(*a, **k)
        Path(env["PB_PAUSE"]).touch()
        time.sleep(120)
        return out
    pio.write_image = paused
from pushbroom_cli.main import main
if env.get("PB_RUNS"):
    for argv in json.loads(env["PB_RUNS"]):
        if isinstance(argv, dict):  # {"umask": octal, "argv": [...]}
            os.umask(int(argv["umask"], 8))
            argv = argv["argv"]
        print("rc", main(argv), flush=True)
        print("@@", file=sys.stderr, flush=True)
    sys.exit(0)
sys.exit(main(sys.argv[1:]))
"""


def _env(**extra) -> dict:
    env = dict(os.environ)
    env.pop("PYTHONWARNINGS", None)
    env.update({k: str(v) for k, v in extra.items()})
    return env


def _start(argv, **extra) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-c", _PRELUDE, *argv], env=_env(**extra),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _finish(proc) -> tuple[int, str, str]:
    out, err = proc.communicate(timeout=PATIENCE)
    return proc.returncode, out, err


def _run(argv, **extra) -> tuple[int, str, str]:
    return _finish(_start(argv, **extra))


def _runs(runs, **extra) -> list[tuple[int, str]]:
    """Several command lines in one subprocess: (exit code, stderr) of each."""
    proc = _start([], PB_RUNS=json.dumps(runs), **extra)
    out, err = proc.communicate(timeout=PATIENCE * 2)
    assert proc.returncode == 0, err
    codes = [int(line.split()[1]) for line in out.splitlines() if line.startswith("rc ")]
    errs = err.split("@@\n")[:-1]
    assert len(codes) == len(errs) == len(runs), (out, err)
    return list(zip(codes, errs))


def _race(parties: int, runs_of, names, tmp_path: Path, tag: str) -> list[list[tuple[int, str]]]:
    """`parties` processes, process k running the command lines ``runs_of(k)`` in turn; their commits
    to each destination in `names` wait for one another, so they collide. Returns [process][run]."""
    bar = tmp_path / f"barrier-{tag}"
    bar.mkdir()
    procs = [_start([], PB_RUNS=json.dumps(runs_of(k)), PB_BARRIER=bar, PB_PARTIES=parties,
                    PB_TARGETS=",".join(names)) for k in range(parties)]
    results = []
    for proc, k in zip(procs, range(parties)):
        out, err = proc.communicate(timeout=PATIENCE * 2)
        assert proc.returncode == 0, err
        codes = [int(line.split()[1]) for line in out.splitlines() if line.startswith("rc ")]
        results.append(list(zip(codes, err.split("@@\n")[:-1])))
    shutil.rmtree(bar)
    return results


def _hidden(folder: Path) -> list[str]:
    """Temporaries and locks of pushbroom in `folder` (nothing may be left behind)."""
    return sorted(n for n in os.listdir(folder) if "pushbroom-" in n)


def _one_line_error(err: str, command: str) -> str:
    lines = [ln for ln in err.splitlines() if not ln.startswith("pushbroom: removed")]
    assert len(lines) == 1 and lines[0].startswith(f"pushbroom {command}: error: "), err
    assert "Traceback" not in err and "pushbroom-tmp" not in err, err
    return lines[0]


def _scene(path: Path, seed: int, shape=(40, 48)) -> np.ndarray:
    x = np.random.default_rng(seed).random(shape).astype(np.float32)
    np.save(path, x)
    return x


def _check_one_run(out: Path, scenes: dict) -> str:
    """OUTDIR holds exactly one run's files: those its metadata lists, all from the same input."""
    meta = json.loads((out / "metadata.json").read_text())
    listed = set(meta["files"].values())
    assert listed <= set(os.listdir(out))
    src = meta["input"]["path"]
    x = scenes[src]
    charge = read_image(out / meta["files"]["charge"]).data
    restored = read_image(out / meta["files"]["restored"]).data
    lo, hi = meta["value_range"]["charge"]
    np.testing.assert_allclose([charge.min(), charge.max()], [lo, hi], rtol=F32_ROUND * 4)
    assert restored.shape == x.shape
    # the positions and the charge are the same run's: same lattice size
    assert np.load(out / "positions.npy").shape[:2] == charge.shape[:2]
    assert meta["shapes"]["charge"] == list(charge.shape)
    return src


# ---------------------------------------------------------------------- concurrent runs
#: Races per test; every race makes its processes commit at the same moment (a barrier).
RACES = 5


def test_concurrent_runs_into_one_new_outdir_exactly_one_wins(tmp_path):
    srcs = []
    for k in range(3):
        srcs.append(str(tmp_path / f"s{k}.npy"))
        _scene(Path(srcs[-1]), k)
    names = [f"out{t}" for t in range(RACES)]
    chunked = "zout"  # and one race of --chunks runs (a zarr store)

    def runs_of(k):
        return ([["simulate", srcs[k], "-o", str(tmp_path / n), "--quiet"] for n in names]
                + [["simulate", srcs[k], "-o", str(tmp_path / chunked), "--chunks", "16", "--quiet"]])

    results = _race(3, runs_of, names + [chunked], tmp_path, "new")
    for t, name in enumerate(names):
        race = [results[k][t] for k in range(3)]
        assert sorted(rc for rc, _ in race) == [0, 2, 2], race
        for rc, err in race:
            if rc == 2:
                assert "already holds" in _one_line_error(err, "simulate")
        winner = next(k for k in range(3) if race[k][0] == 0)
        meta = json.loads((tmp_path / name / "metadata.json").read_text())
        assert meta["input"]["path"] == srcs[winner]
        assert sorted(os.listdir(tmp_path / name)) == sorted(meta["files"].values())
    race = [results[k][RACES] for k in range(3)]
    assert sorted(rc for rc, _ in race) == [0, 2, 2], race
    assert sorted(os.listdir(tmp_path / chunked)) == ["charge_quicklook.png", "restored_quicklook.png",
                                                      "simulation.zarr"]
    assert _hidden(tmp_path / chunked) == [] and _hidden(tmp_path) == []


def test_concurrent_target_runs_exactly_one_wins_and_losers_leave_nothing(tmp_path):
    # target writes an image and its truth CSV together: all or nothing
    names = [f"edge{t}.exr" for t in range(RACES)]
    results = _race(3, lambda k: [["target", "--normal", str(5 + k), "--size", "32", "-o", str(tmp_path / n),
                                   "--truth", str(tmp_path / f"truth{t}-{k}.csv")]
                                  for t, n in enumerate(names)], names, tmp_path, "target")
    for t in range(RACES):
        race = [results[k][t] for k in range(3)]
        assert sorted(rc for rc, _ in race) == [0, 2, 2], race
        for k, (rc, err) in enumerate(race):
            assert (tmp_path / f"truth{t}-{k}.csv").exists() == (rc == 0)
            if rc == 2:
                assert "exists; pass --overwrite" in _one_line_error(err, "target")
            else:
                truth = (tmp_path / f"truth{t}-{k}.csv").read_text()
                assert f"normal_angle_deg = {5 + k:.6f}" in truth
    assert _hidden(tmp_path) == []


def test_two_overwrite_runs_never_mix_and_keep_the_users_files(tmp_path):
    scenes, srcs = {}, []
    for k in range(2):
        p = tmp_path / f"s{k}.npy"
        scenes[str(p)] = _scene(p, 10 + k, shape=(40 + 8 * k, 48))  # shapes tell the runs apart
        srcs.append(str(p))
    names = [f"out{t}" for t in range(RACES)]
    for name in names:
        out = tmp_path / name
        out.mkdir()
        (out / "notes.txt").write_text("mine")
        (out / "charge.png").write_bytes(b"my own picture")  # in no manifest: stays
        assert main(["simulate", srcs[0], "-o", str(out), "--quiet", "--format", "npy"]) == 0
    results = _race(2, lambda k: [["simulate", srcs[k], "-o", str(tmp_path / n), "--quiet", "--overwrite"]
                                  for n in names], names, tmp_path, "overwrite")
    for t, name in enumerate(names):
        out = tmp_path / name
        assert [results[k][t][0] for k in range(2)] == [0, 0], results
        src = _check_one_run(out, scenes)
        assert read_image(out / "restored.exr").data.shape == scenes[src].shape
        meta = json.loads((out / "metadata.json").read_text())
        # the previous run's npy files are gone, the user's files stay
        assert sorted(os.listdir(out)) == sorted(list(meta["files"].values()) + ["charge.png", "notes.txt"])
        assert (out / "notes.txt").read_text() == "mine"
        assert (out / "charge.png").read_bytes() == b"my own picture"
    assert _hidden(tmp_path) == []


def test_overwrite_removes_only_what_the_manifest_lists(tmp_path):
    src = tmp_path / "s.npy"
    _scene(src, 3)
    out = tmp_path / "out"
    out.mkdir()
    (out / "charge.png").write_bytes(b"my own picture")
    (out / "restored.npy").write_bytes(b"mine too")
    assert main(["simulate", str(src), "-o", str(out), "--quiet"]) == 0  # exr: the user's files are no outputs
    assert main(["simulate", str(src), "-o", str(out), "--quiet", "--overwrite", "--charge-only"]) == 0
    # the second run (charge only) removed the first's restored.exr and its quick-look, nothing of the user's
    assert sorted(os.listdir(out)) == ["charge.exr", "charge.png", "charge_quicklook.png", "metadata.json",
                                       "positions.npy", "restored.npy"]
    assert (out / "charge.png").read_bytes() == b"my own picture"
    assert (out / "restored.npy").read_bytes() == b"mine too"
    # a report folder: only the files verify.md lists are replaced
    rep = tmp_path / "rep"
    rep.mkdir()
    (rep / "verify_phi099.00.png").write_bytes(b"mine")
    args = ["verify", "--scan-angle", "90", "--directions", "30", "--size", "128", "--report", str(rep)]
    assert main(args + ["--json"]) in (0, 1)
    assert main(args + ["--json", "--no-plots", "--overwrite"]) in (0, 1)
    assert sorted(os.listdir(rep)) == ["verify.csv", "verify.md", "verify_phi099.00.png"]


# ---------------------------------------------------------------------- kills
@pytest.mark.parametrize("signum", [signal.SIGKILL, signal.SIGTERM])
@pytest.mark.parametrize("existing", [False, True])
def test_kill_mid_write_leaves_outdir_untouched_and_the_temp_is_cleaned(tmp_path, capsys, signum, existing):
    src = tmp_path / "s.npy"
    _scene(src, 4)
    out = tmp_path / "out"
    before = None
    if existing:
        assert main(["simulate", str(src), "-o", str(out), "--quiet", "--format", "npy"]) == 0
        before = {n: (out / n).read_bytes() for n in os.listdir(out)}
    marker = tmp_path / "mid-write"
    proc = _start(["simulate", str(src), "-o", str(out), "--quiet", "--overwrite"], PB_PAUSE=marker)
    t0 = time.monotonic()
    while not marker.exists():
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() - t0 < PATIENCE
        time.sleep(0.01)
    temps = _hidden(tmp_path)
    assert len(temps) == 1 and f".out.pushbroom-tmp.{proc.pid}@" in temps[0]  # the run's outputs so far
    proc.send_signal(signum)
    rc, _, err = _finish(proc)
    assert rc == (-signal.SIGKILL if signum == signal.SIGKILL else 128 + signal.SIGTERM), err
    now = None if not out.exists() else {n: (out / n).read_bytes() for n in os.listdir(out)}
    assert now == before  # untouched (absent if it was)
    if signum == signal.SIGTERM:
        assert "terminated by SIGTERM" in err and "Traceback" not in err
        assert _hidden(tmp_path) == []  # cleaned its own temporary
        return
    assert _hidden(tmp_path) == temps  # a SIGKILL cannot clean: the next run does, and says so
    assert main(["simulate", str(src), "-o", str(out), "--quiet", "--overwrite"]) == 0
    err = capsys.readouterr().err
    assert "removed the stale temporary" in err and temps[0] in err and str(proc.pid) in err
    assert _hidden(tmp_path) == []
    _check_one_run(out, {str(src): np.load(src)})


#: Kills at random moments of a run (each a different subprocess).
RANDOM_KILLS = 3


def test_kills_at_random_points_never_leave_a_partial_outdir(tmp_path):
    src = tmp_path / "s.npy"
    _scene(src, 5)
    scenes = {str(src): np.load(src)}
    t0 = time.monotonic()
    rc, _, err = _run(["simulate", str(src), "-o", str(tmp_path / "timing"), "--quiet"])
    assert rc == 0, err
    duration = time.monotonic() - t0
    rng = random.Random(20261216)
    for k in range(RANDOM_KILLS):
        out = tmp_path / f"out{k}"
        signum = (signal.SIGKILL, signal.SIGTERM)[k % 2]
        proc = _start(["simulate", str(src), "-o", str(out), "--quiet"])
        time.sleep(rng.uniform(0.3, 1.0) * duration)
        proc.send_signal(signum)
        rc, _, err = _finish(proc)
        # -SIGTERM: it came before the command installed its handler (still importing): nothing to clean
        assert rc in (0, -signal.SIGKILL, -signal.SIGTERM, 128 + signal.SIGTERM), err
        assert "Traceback" not in err
        if out.exists():  # the kill came after the commit: the whole run is there
            _check_one_run(out, scenes)
        if signum == signal.SIGTERM:   # its own temporary is gone (an earlier SIGKILL's may stay)
            assert [t for t in _hidden(tmp_path) if t.startswith(f".{out.name}.")] == []
    # whatever a SIGKILL left, the next run into each OUTDIR removes
    for k in range(RANDOM_KILLS):
        assert main(["simulate", str(src), "-o", str(tmp_path / f"out{k}"), "--quiet", "--overwrite"]) == 0
    assert _hidden(tmp_path) == []


def test_stale_temporaries_are_recognised_by_pid_and_host(tmp_path, capsys):
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    out = tmp_path / "out.txt"
    host = _atomic._host()
    stale = tmp_path / f".out.txt.pushbroom-tmp.{dead.pid}@{host}.0123abcd.txt"
    live = tmp_path / f".out.txt.pushbroom-tmp.{os.getpid()}@{host}.0123abcd.txt"
    elsewhere = tmp_path / f".out.txt.pushbroom-tmp.{dead.pid}@another-host.0123abcd.txt"
    other = tmp_path / f".other.txt.pushbroom-tmp.{dead.pid}@{host}.0123abcd.txt"
    for p in (stale, live, elsewhere, other):
        p.write_text("x")
    with _atomic.OutputFiles([out]) as files:
        files.temp(out).write_text("new")
        files.commit()
    assert out.read_text() == "new"
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([out.name, live.name, elsewhere.name, other.name])
    err = capsys.readouterr().err
    assert f"removed the stale temporary {str(stale)!r} of process {dead.pid}" in err


class _Killed(BaseException):
    """Stands for a SIGKILL: nothing of the process runs after it."""


def _manifest(folder):
    try:
        return set(json.loads((folder / "manifest.json").read_text())["files"]) | {"manifest.json"}
    except FileNotFoundError:  # in the middle of a commit: no manifest in place
        return set()


def test_a_commit_killed_between_its_renames_is_completed_by_the_next_run(tmp_path, monkeypatch, capsys):
    """A kill between the renames of an overwrite: the next run finishes the commit (from its journal),
    so the folder holds one whole run, whichever rename the kill came at."""
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    target = tmp_path / "out"
    renames = 1 + 3 + 3  # the journal's; a, b and the manifest out; a, c and the manifest in
    real_rename = os.rename
    for k in range(renames + 1):
        if target.exists():
            shutil.rmtree(target)
        target.mkdir()
        for name in ("a.txt", "b.txt"):
            (target / name).write_text("A")
        (target / "manifest.json").write_text(json.dumps({"files": ["a.txt", "b.txt"]}))
        (target / "mine.txt").write_text("user")
        count = [0]

        def rename(src, dst):
            if count[0] == k:
                raise _Killed
            count[0] += 1
            return real_rename(src, dst)

        out = _atomic.OutputFolder(target, overwrite=True, previous=_manifest)
        for name in ("a.txt", "c.txt"):
            out.file(name).write_text("B")
        out.file("manifest.json").write_text(json.dumps({"files": ["a.txt", "c.txt"]}))
        monkeypatch.setattr(_atomic.os, "rename", rename)
        try:
            out.commit(["a.txt", "c.txt", "manifest.json"])
        except _Killed:
            pass
        monkeypatch.setattr(_atomic.os, "rename", real_rename)
        # what the killed process left now belongs to a process that is gone
        for entry in _hidden(tmp_path):
            real_rename(tmp_path / entry, tmp_path / entry.replace(f".{os.getpid()}@", f".{dead.pid}@"))
        capsys.readouterr()
        _atomic.OutputFolder(target, overwrite=True, previous=_manifest).discard()  # the next run
        err = capsys.readouterr().err
        content = {n: (target / n).read_text() for n in os.listdir(target)}
        assert content.pop("mine.txt") == "user"
        if k == 0:  # killed before its journal was complete: the folder is untouched
            assert content == {"a.txt": "A", "b.txt": "A", "manifest.json": json.dumps({"files": ["a.txt", "b.txt"]})}
        else:
            assert content == {"a.txt": "B", "c.txt": "B", "manifest.json": json.dumps({"files": ["a.txt", "c.txt"]})}
            if k < renames:
                assert f"completed in {str(target)!r} the commit that process {dead.pid} began" in err
        assert _hidden(tmp_path) == []


# ---------------------------------------------------------------------- full disk
#: What libtiff inside GDAL prints on stderr by itself when a write fails.
LIBTIFF_MESSAGE = re.compile(r"_tiff\w+Proc: .*\.$")
#: A file-size limit below every output of the tiny runs (the smallest, a charge EXR, is ~700 bytes).
FSIZE_LIMIT = 256


def test_full_disk_is_one_line_naming_the_file_and_leaves_nothing(tmp_path):
    import matplotlib.font_manager  # noqa: F401 - builds matplotlib's font cache, which the limit would stop
    src = tmp_path / "s.npy"
    _scene(src, 6)
    runs = [
        ["simulate", str(src), "-o", str(tmp_path / "out"), "--quiet"],
        ["target", "--normal", "5", "--size", "64", "-o", str(tmp_path / "edge.exr"),
         "--truth", str(tmp_path / "truth.csv")],
        ["verify", "--scan-angle", "90", "--directions", "30", "--size", "128", "--report",
         str(tmp_path / "rep"), "--json"],
        ["simulate", str(src), "-o", str(tmp_path / "chunked"), "--quiet", "--chunks", "16"],
        ["simulate", str(src), "-o", str(tmp_path / "npy"), "--quiet", "--format", "npy"],
    ]
    try:  # a GeoTIFF input: GeoTIFF outputs, which GDAL would leave truncated without a word
        from pushbroom import geo

        geo.write_geotiff(tmp_path / "g.tif", np.load(src), transform=(500000, 2, 0, 4000000, 0, -2),
                          crs="EPSG:32633")
        runs.append(["simulate", str(tmp_path / "g.tif"), "-o", str(tmp_path / "geo"), "--quiet"])
    except ValueError:  # no rasterio
        pass
    before = sorted(os.listdir(tmp_path))
    results = _runs(runs, PB_FSIZE=FSIZE_LIMIT)
    for argv, (rc, err) in zip(runs, results):
        assert rc == 2, (argv, err)
        # GDAL's libtiff prints its own "_tiffWriteProc: File too large." first (not ours to silence)
        err = "".join(ln for ln in err.splitlines(keepends=True) if not LIBTIFF_MESSAGE.match(ln))
        line = _one_line_error(err, argv[0])
        assert "File too large" in line or "a file size limit" in line, line
    assert sorted(os.listdir(tmp_path)) == before  # nothing partial, no temporaries
    # the error names the user's file, not a hidden one
    assert re.search(rf"cannot write '{re.escape(str(tmp_path / 'out'))}/(charge|restored)\.exr': File too large",
                     results[0][1]), results[0][1]
    assert f"cannot write {str(tmp_path / 'edge.exr')!r}: File too large" in results[1][1]
    assert f"cannot write '{tmp_path / 'rep'}/verify" in results[2][1], results[2][1]
    assert re.search(rf"cannot write '{re.escape(str(tmp_path / 'npy'))}/(charge|restored)\.npy': File too large",
                     results[4][1]), results[4][1]
    if len(runs) > 5:
        assert re.search(rf"cannot write '{re.escape(str(tmp_path / 'geo'))}/(charge|restored)\.tif': the file was "
                         "cut short", results[5][1]), results[5][1]


def test_exr_io_error_is_an_oserror_naming_the_file(tmp_path, monkeypatch):
    import OpenEXR

    class Failing:
        def __init__(self, *a):
            pass

        def write(self, path):
            Path(path).write_bytes(b"partial")
            raise RuntimeError(f'Failed to write pixel data to image file "{path}". No space left on device.')

    monkeypatch.setattr(OpenEXR, "File", Failing)
    with pytest.raises(OSError, match=r"cannot write '.*x\.exr': No space left on device$"):
        write_image(tmp_path / "x.exr", np.ones((4, 4)))
    assert os.listdir(tmp_path) == []


# ---------------------------------------------------------------------- umask
#: The command lines of the umask test also run at umask 022 (the usual default); 027 runs all of them.
UMASK_022_RUNS = (0, 3, 6)


def _umask_runs(d: Path, src: Path) -> list:
    img = d / "e.npy"
    sensor = str(Path(__file__).parent.parent / "samples" / "sensor.toml")
    return [
        ["simulate", str(src), "-o", str(d / "sim"), "--quiet"],
        ["simulate", str(src), "-o", str(d / "sim_tif"), "--quiet", "--format", "tiff"],
        ["simulate", str(src), "-o", str(d / "sim_zarr"), "--quiet", "--chunks", "16"],
        ["target", "--normal", "5", "--size", "32", "-o", str(d / "edge.png"), "--truth", str(d / "truth.csv"),
         "--through", sensor],
        ["target", "--normal", "5", "--size", "64", "-o", str(img), "--truth", str(d / "t2.csv")],
        ["edge-mtf", str(img), "--csv", str(d / "m.csv"), "--plot", str(d / "m.png")],
        ["mtf", "--directions", "0", "--plot", str(d / "overview.png")],
        ["verify", "--scan-angle", "90", "--directions", "30", "--size", "128", "--report", str(d / "rep"), "--json"],
    ]


def test_outputs_are_created_with_the_users_umask(tmp_path):
    src = tmp_path / "s.npy"
    _scene(src, 7)
    plan = {}
    for umask in (0o022, 0o027):
        d = tmp_path / f"u{umask:03o}"
        d.mkdir()
        runs = _umask_runs(d, src)
        plan[umask] = (d, runs if umask == 0o027 else [runs[k] for k in UMASK_022_RUNS])
    # one process, its umask set before each command line
    items = [{"umask": f"{u:o}", "argv": argv} for u, (_, runs) in plan.items() for argv in runs]
    results = _runs(items)
    assert [rc for rc, _ in results] == [0] * len(items), results
    for umask, (d, runs) in plan.items():
        created = []
        for root, dirs, files in os.walk(d):
            created += [Path(root) / n for n in dirs + files]
        assert len(created) > (6 if umask == 0o022 else 20)
        for p in created:
            mode = p.stat().st_mode & 0o777
            want = (0o777 if p.is_dir() else 0o666) & ~umask
            assert mode == want, f"{p}: {mode:o}, want {want:o} (umask {umask:03o})"
        assert _hidden(d) == []


def test_library_geotiff_honours_the_umask(tmp_path):
    pytest.importorskip("rasterio")
    from pushbroom import geo

    old = os.umask(0o027)
    try:
        geo.write_geotiff(tmp_path / "g.tif", np.ones((4, 5)), transform=(0, 1, 0, 0, 0, -1), crs=None)
    finally:
        os.umask(old)
    assert (tmp_path / "g.tif").stat().st_mode & 0o777 == 0o640
    assert _hidden(tmp_path) == []


# ---------------------------------------------------------------------- one overwrite policy
def test_mtf_plot_refuses_an_existing_file_unless_overwrite(tmp_path, capsys):
    plot = tmp_path / "mtf.png"
    plot.write_bytes(b"my figure")
    assert main(["mtf", "--directions", "0", "--plot", str(plot)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"--plot {str(plot)!r} exists; pass --overwrite" in err
    assert plot.read_bytes() == b"my figure"
    assert main(["mtf", "--directions", "0", "--plot", str(plot), "--overwrite"]) == 0
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert _hidden(tmp_path) == []


# ---------------------------------------------------------------------- checked before the work
@pytest.fixture
def no_work(monkeypatch):
    """Fail the test if the simulation starts."""
    def work(*a, **k):
        raise AssertionError("the simulation ran before the output was checked")

    monkeypatch.setattr(cli_simulate, "_simulate", work)


def test_dangling_symlink_and_file_as_outdir_are_refused_before_work(tmp_path, capsys, no_work):
    src = tmp_path / "s.npy"
    _scene(src, 8)
    link = tmp_path / "out"
    os.symlink(tmp_path / "nowhere", link)
    assert main(["simulate", str(src), "-o", str(link), "--quiet"]) == 2
    line = _one_line_error(capsys.readouterr().err, "simulate")
    assert f"OUTDIR {str(link)!r} is a symbolic link" in line and "does not exist" in line
    assert main(["simulate", str(src), "-o", str(link), "--quiet", "--chunks", "16"]) == 2
    assert "is a symbolic link" in _one_line_error(capsys.readouterr().err, "simulate")
    afile = tmp_path / "afile"
    afile.write_text("x")
    assert main(["simulate", str(src), "-o", str(afile), "--quiet"]) == 2
    assert "exists and is not a folder" in _one_line_error(capsys.readouterr().err, "simulate")
    assert main(["simulate", str(src), "-o", str(tmp_path / "no" / "out"), "--quiet"]) == 2
    assert "does not exist" in _one_line_error(capsys.readouterr().err, "simulate")
    assert main(["verify", "--directions", "30", "--size", "128", "--report", str(link)]) == 2
    assert "--report" in _one_line_error(capsys.readouterr().err, "verify")
    assert main(["target", "--normal", "5", "--size", "32", "-o", str(tmp_path / "e.exr"),
                 "--truth", str(link) + ".csv"]) == 0  # a plain new file is fine
    os.symlink(tmp_path / "nowhere.csv", tmp_path / "dl.csv")
    assert main(["target", "--normal", "5", "--size", "32", "-o", str(tmp_path / "e2.exr"),
                 "--truth", str(tmp_path / "dl.csv")]) == 2
    assert "is a symbolic link" in _one_line_error(capsys.readouterr().err, "target")
    assert not (tmp_path / "e2.exr").exists()
    assert _hidden(tmp_path) == []


def _make_read_only(folder: Path) -> bool:
    """Make `folder` refuse new entries: mode 0555, or for root (whom modes do not bind) the immutable
    attribute; False if neither binds here."""
    os.chmod(folder, 0o555)
    probe = folder / "probe"
    if os.geteuid() == 0 and shutil.which("chattr"):
        subprocess.run(["chattr", "+i", str(folder)], capture_output=True)
    try:
        probe.touch()
    except OSError:
        return True
    probe.unlink()
    return False


def _make_writable(folder: Path) -> None:
    if os.geteuid() == 0 and shutil.which("chattr"):
        subprocess.run(["chattr", "-i", str(folder)], capture_output=True)
    os.chmod(folder, 0o755)


def test_read_only_parent_is_refused_before_work_naming_the_users_path(tmp_path):
    src = tmp_path / "s.npy"
    _scene(src, 9)
    ro = tmp_path / "ro"
    ro.mkdir()
    if not _make_read_only(ro):
        _make_writable(ro)
        pytest.skip("no way to make a read-only folder here (root without chattr)")
    try:
        runs = [
            ["simulate", str(src), "-o", str(ro / "out"), "--quiet"],
            ["simulate", str(src), "-o", str(ro / "out"), "--quiet", "--chunks", "16"],
            ["target", "--normal", "5", "--size", "32", "-o", str(ro / "e.exr"), "--truth", str(ro / "t.csv")],
            ["verify", "--directions", "30", "--size", "128", "--report", str(ro / "rep")],
            ["mtf", "--directions", "0", "--plot", str(ro / "m.png")],
        ]
        results = _runs(runs)
        for argv, (rc, err) in zip(runs, results):
            assert rc == 2, (argv, err)
            line = _one_line_error(err, argv[0])
            assert ("Permission denied" in line or "Operation not permitted" in line) and str(ro) in line, line
        assert os.listdir(ro) == []
    finally:
        _make_writable(ro)


def test_an_existing_folder_in_a_read_only_parent_is_written(tmp_path, capsys):
    """The temporaries then go inside the folder (hidden), and nothing of them is left."""
    src = tmp_path / "s.npy"
    _scene(src, 11)
    ro = tmp_path / "ro"
    ro.mkdir()
    out = ro / "out"
    out.mkdir()
    (out / "mine.txt").write_text("user")
    if not _make_read_only(ro):
        _make_writable(ro)
        pytest.skip("no way to make a read-only folder here (root without chattr)")
    try:
        assert main(["simulate", str(src), "-o", str(out), "--quiet"]) == 0
        assert main(["simulate", str(src), "-o", str(out), "--quiet"]) == 2
        assert "already holds" in _one_line_error(capsys.readouterr().err, "simulate")
        assert main(["simulate", str(src), "-o", str(out), "--quiet", "--overwrite", "--format", "npy"]) == 0
        assert sorted(os.listdir(out)) == ["charge.npy", "charge_quicklook.png", "metadata.json", "mine.txt",
                                           "positions.npy", "restored.npy", "restored_quicklook.png"]
        assert main(["verify", "--scan-angle", "90", "--directions", "30", "--size", "128", "--no-plots",
                     "--report", str(out), "--json"]) in (0, 1)
        assert {"verify.md", "verify.csv", "metadata.json"} <= set(os.listdir(out))
        assert _hidden(out) == [] and os.listdir(ro) == ["out"]
    finally:
        _make_writable(ro)


def test_outputs_are_checked_before_the_work(tmp_path, capsys, no_work):
    """The simulation never starts when its output cannot be written (seam `_simulate` fails the test)."""
    src = tmp_path / "s.npy"
    _scene(src, 9)
    ro = tmp_path / "ro"
    ro.mkdir()
    if not _make_read_only(ro):
        _make_writable(ro)
        pytest.skip("no way to make a read-only folder here (root without chattr)")
    try:
        assert main(["simulate", str(src), "-o", str(ro / "out"), "--quiet"]) == 2
        line = _one_line_error(capsys.readouterr().err, "simulate")
        assert f"cannot write OUTDIR {str(ro / 'out')!r}" in line
    finally:
        _make_writable(ro)
