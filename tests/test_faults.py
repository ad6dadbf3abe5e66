"""Faults: while writing (concurrent runs, kills, full disks, umask, unwritable destinations), and of input.

Every command that writes commits through `pushbroom._shared.atomic`; these tests
attack that mechanism from outside, with real subprocesses where the fault
needs one (races, signals, a file-size limit): of two runs into one new
destination exactly one wins, ``--overwrite`` never mixes two runs and never
removes a user's file, a killed run leaves the destination untouched and its
temporaries are removed by the next run, an I/O error is one line naming the
user's file with nothing left behind, and files get the user's umask.
Inputs are tiny: the commands' own work is not what is tested.

The second part takes input, resources, numeric range and output streams:
memory refusals, header bombs, extreme values, strict JSON, stdout for
results only, missing optional extras, and the silent wrong results that
became clear errors or flagged results (docs/reliability.md has one row per
case and names its test).
"""

from __future__ import annotations

import contextlib
import itertools
import json
import math
import os
import random
import re
import shutil
import signal
import struct
import subprocess
import sys
import time
import tracemalloc
import zlib
from pathlib import Path

import numpy as np
import pytest
from _processes import child_env, finish
from numpy.testing import assert_allclose
from pushbroom_cli import simulate as cli_simulate
from pushbroom_cli.main import main

import pushbroom
from pushbroom import edge, radiometry, targets
from pushbroom._shared import atomic as _atomic
from pushbroom._shared import extras as _extras
from pushbroom._shared import memory as _memory
from pushbroom.io import read_image, write_image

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
    from pushbroom._shared import atomic as _atomic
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


def _start(argv, **extra) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-c", _PRELUDE, *argv], env=child_env(**extra),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _finish(proc, timeout=PATIENCE) -> tuple[int, str, str]:
    return finish(proc, timeout)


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


@pytest.mark.parametrize("into", ["new folder", "existing folder", "file"])
def test_a_probe_left_by_a_killed_run_is_removed_by_the_next_check(tmp_path, capsys, into):
    """A SIGKILL between a write probe's creation and its removal leaves an empty hidden file; the next
    check of that folder removes it (a live process's probe stays), and says nothing."""
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    host = _atomic._host()
    folder = tmp_path / "out" if into == "existing folder" else tmp_path
    folder.mkdir(exist_ok=True)
    stale = folder / f"..probe.pushbroom-tmp.{dead.pid}@{host}.0123abcd"
    live = folder / f"..probe.pushbroom-tmp.{os.getpid()}@{host}.0123abcd"
    for p in (stale, live):
        p.write_text("")
    if into == "file":
        _atomic.check_file(tmp_path / "q.npy", what="output")
    else:
        _atomic.check_folder(tmp_path / ("out" if into == "existing folder" else "new"), what="OUTDIR")
    assert not stale.exists() and live.exists()
    assert capsys.readouterr().err == ""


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

        geo.write_geotiff(tmp_path / "g.tif", np.load(src), transform=(2, 0, 500000, 0, -2, 4000000),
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


@contextlib.contextmanager
def _read_only(folder: Path):
    """`folder` refuses new entries inside the block (the test is skipped where nothing binds), and is
    writable again after it."""
    try:
        if not _make_read_only(folder):
            pytest.skip("no way to make a read-only folder here (root without chattr)")
        yield folder
    finally:
        _make_writable(folder)


def test_read_only_parent_is_refused_before_work_naming_the_users_path(tmp_path):
    src = tmp_path / "s.npy"
    _scene(src, 9)
    ro = tmp_path / "ro"
    ro.mkdir()
    with _read_only(ro):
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


def test_an_existing_folder_in_a_read_only_parent_is_written(tmp_path, capsys):
    """The temporaries then go inside the folder (hidden), and nothing of them is left."""
    src = tmp_path / "s.npy"
    _scene(src, 11)
    ro = tmp_path / "ro"
    ro.mkdir()
    out = ro / "out"
    out.mkdir()
    (out / "mine.txt").write_text("user")
    with _read_only(ro):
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


def test_outputs_are_checked_before_the_work(tmp_path, capsys, no_work):
    """The simulation never starts when its output cannot be written (seam `_simulate` fails the test)."""
    src = tmp_path / "s.npy"
    _scene(src, 9)
    ro = tmp_path / "ro"
    ro.mkdir()
    with _read_only(ro):
        assert main(["simulate", str(src), "-o", str(ro / "out"), "--quiet"]) == 2
        line = _one_line_error(capsys.readouterr().err, "simulate")
        assert f"cannot write OUTDIR {str(ro / 'out')!r}" in line


# ---------------------------------------------------------------------------- input, resources, numeric range, streams
# Memory refusals are checked through the estimate, never by allocating (huge
# images are zero-stride views, huge files are headers); optional extras are
# made missing by making their import fail.

ROOT = Path(__file__).resolve().parent.parent

#: The generic sensor of docs/simulator.md: a 60 deg scan, line spacing 3.464 px (divides nothing).
SENSOR = pushbroom.Sensor(4.0, 3.6, 3.6, 1.0, 3.2, 4.0, scan_angle=60.0)
#: The same sensor with its array rotated by 20 deg (the NUFFT paths).
ROTATED = SENSOR.replace(array_angle=20.0)

#: A machine with 1 GB free, for refusals that must not depend on the test machine.
SMALL_MACHINE = 10**9

#: The generic accuracy floor of docs/edge.md (noise-free edges, [0, 0.5] cycles/px).
ALIGNED_FLOOR = 0.005

#: Power-of-two rescaling is exact; what remains is the fit's own rounding
#: on a different path of float operations.
RESCALE_RTOL = 1e-9


def _one_line_stderr(capsys, command):
    """The one error line of a CLI run (captured stderr)."""
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"pushbroom {command}: error:"), err
    assert "Traceback" not in err[0]
    return err[0]


def _strict_json(text):
    """json.loads that refuses NaN/Infinity tokens (not RFC 8259 JSON)."""
    def refuse(token):
        raise AssertionError(f"non-strict JSON token {token}")

    return json.loads(text, parse_constant=refuse)


@pytest.fixture
def small_machine(monkeypatch):
    monkeypatch.setattr(_memory, "available_bytes", lambda: SMALL_MACHINE)


def _edge_file(tmp_path, normal=5.0, size=64, sigma=1.0, name="e.npy"):
    path = tmp_path / name
    np.save(path, targets.edge(size, normal=normal, sigma=sigma))
    return path


# ------------------------------------------------------------------------- memory: simulate
@pytest.mark.parametrize("guard,boundary,restored", list(itertools.product((True, False), ("periodic", "reflect"),
                                                                         (True, False))))
@pytest.mark.parametrize("sensor", [SENSOR, ROTATED], ids=["aligned", "rotated"])
def test_simulate_estimate_bounds_numpys_peak(guard, boundary, restored, sensor):
    # tracemalloc sees every numpy allocation (not the NUFFT library's own): the estimate must cover their peak
    img = np.random.default_rng(1).random((150, 187)).astype(np.float32)
    pushbroom.simulate(img, sensor, guard=guard, boundary=boundary, restored=restored)  # warm caches
    tracemalloc.start()
    try:
        pushbroom.simulate(img, sensor, guard=guard, boundary=boundary, restored=restored)
        peak = tracemalloc.get_traced_memory()[1] + img.nbytes
    finally:
        tracemalloc.stop()
    rotated = sensor is ROTATED
    est = _memory.simulate_bytes(img.shape, img.dtype, guard=guard, boundary=boundary, restored=restored,
                                 rotated=rotated)
    assert peak <= est
    # and the proportional part is the measured multiple of the band
    band = img.nbytes
    multiple = _memory.peak_multiple(img.dtype, guard=guard, boundary=boundary, restored=restored, rotated=rotated)
    assert est == pytest.approx(band * multiple + _memory._SIMULATE_FIXED, rel=1e-12)


def test_simulate_estimate_orders_and_bands():
    def est(**kw):
        base = dict(guard=False, boundary="reflect", restored=True, rotated=False)
        base.update(kw)
        return _memory.simulate_bytes((4000, 3000), np.float32, **base) - _memory._SIMULATE_FIXED

    band = 4000 * 3000 * 4
    assert est() > est(boundary="periodic", restored=False)
    # a rotated array: the NUFFT in float64 costs more than the zone fold; the float32 spread fold less
    f64 = dict(guard=False, boundary="reflect", restored=True)
    assert (_memory.simulate_bytes((4000, 3000), np.float64, rotated=True, **f64)
            > _memory.simulate_bytes((4000, 3000), np.float64, rotated=False, **f64))
    assert est(rotated=True) == pytest.approx(band * 7.3)
    assert est(restored=False) < est()
    # float64 doubles the band; an integer input is converted to float64 and kept beside it
    assert _memory.simulate_bytes((4000, 3000), np.float64, guard=True, boundary="periodic", restored=True,
                                  rotated=False) - _memory._SIMULATE_FIXED == pytest.approx(2 * band * 3.9)
    assert _memory.simulate_bytes((4000, 3000), np.uint8, guard=True, boundary="periodic", restored=True,
                                  rotated=False) - _memory._SIMULATE_FIXED == pytest.approx(2 * band * 3.9 + band / 4)
    # three bands: one band's peak, two more input bands, two finished restored bands and the stack of three
    three = _memory.simulate_bytes((4000, 3000, 3), np.float32, guard=True, boundary="periodic", restored=True,
                                   rotated=False) - _memory._SIMULATE_FIXED
    assert three == pytest.approx(band * (3.9 + 2 * 2 + 3))


@pytest.mark.parametrize("guard,boundary,restored", [(True, "reflect", True), (False, "periodic", False),
                                                     (False, "reflect", True)])
def test_simulate_refuses_a_run_beyond_memory_before_allocating(guard, boundary, restored):
    huge = np.broadcast_to(np.float32(0.5), (100_000, 100_000))  # a zero-stride view: 4 bytes of data
    with pytest.raises(_memory.NotEnoughMemory) as info:
        pushbroom.simulate(huge, SENSOR, guard=guard, boundary=boundary, restored=restored)
    msg = str(info.value)
    assert "100000 x 100000 float32" in msg and "GB of memory" in msg and "is available" in msg
    assert "--chunks" in msg
    assert ("restored=False" in msg) == restored
    assert isinstance(info.value, MemoryError) and isinstance(info.value, ValueError)


def test_simulate_refusal_uses_the_available_memory(monkeypatch):
    img = np.ones((64, 64))
    need = _memory.simulate_bytes(img.shape, img.dtype, guard=True, boundary="reflect", restored=True, rotated=False)
    monkeypatch.setattr(_memory, "available_bytes", lambda: int(need) - 1)
    with pytest.raises(_memory.NotEnoughMemory, match=re.escape(f"{_memory.format_bytes(need - 1)} is available")):
        pushbroom.simulate(img, SENSOR)
    monkeypatch.setattr(_memory, "available_bytes", lambda: int(need) + 1)
    assert pushbroom.simulate(img, SENSOR).charge.shape == (16, 9)


def test_cli_simulate_memory_refusal_is_one_line_and_writes_nothing(tmp_path, capsys, monkeypatch):
    np.save(tmp_path / "in.npy", np.full((64, 64), 0.5))
    monkeypatch.setattr(_memory, "available_bytes", lambda: 10**6)
    out = tmp_path / "out"
    assert main(["simulate", str(tmp_path / "in.npy"), "-o", str(out), "--quiet"]) == 2
    line = _one_line_stderr(capsys, "simulate")
    assert "needs about" in line and "1 MB is available" in line and "--chunks" in line
    assert not out.exists() and sorted(p.name for p in tmp_path.iterdir()) == ["in.npy"]


def test_available_bytes_reads_meminfo_and_the_cgroup(monkeypatch, tmp_path):
    if Path("/proc/meminfo").exists():
        avail = _memory.available_bytes()
        assert avail is not None and avail > 0
    # the smaller of MemAvailable and the cgroup's room
    monkeypatch.setattr(_memory, "_cgroup_room", lambda: 12345)
    assert _memory.available_bytes() == 12345


def test_cgroup_room_v2_v1_and_no_limit(tmp_path):
    assert _memory._cgroup_room(tmp_path) is None                    # no files: no limit
    (tmp_path / "memory.max").write_text("max\n")
    assert _memory._cgroup_room(tmp_path) is None                    # v2 without a limit
    (tmp_path / "memory.max").write_text("1000000\n")
    (tmp_path / "memory.current").write_text("250000\n")
    assert _memory._cgroup_room(tmp_path) == 750000                  # v2: limit - usage
    (tmp_path / "memory.max").unlink()
    (tmp_path / "memory").mkdir()
    (tmp_path / "memory" / "memory.limit_in_bytes").write_text(f"{2**63 - 4096}\n")
    assert _memory._cgroup_room(tmp_path) is None                    # v1's "unlimited"
    (tmp_path / "memory" / "memory.limit_in_bytes").write_text("4000\n")
    (tmp_path / "memory" / "memory.usage_in_bytes").write_text("5000\n")
    assert _memory._cgroup_room(tmp_path) == 0                       # over the limit: no room


def test_check_refuses_an_unbounded_estimate_even_without_meminfo(monkeypatch):
    monkeypatch.setattr(_memory, "available_bytes", lambda: None)
    _memory.check(1e15, what="a run", advice="none")  # unknown memory: not refused
    with pytest.raises(_memory.NotEnoughMemory, match="unbounded"):
        _memory.check(math.inf, what="a run", advice="none")


# ------------------------------------------------------------------------- memory: target
@pytest.mark.parametrize("size", ["50000", "200000"])
def test_target_size_refused_by_the_estimate(tmp_path, capsys, small_machine, size):
    out, truth = tmp_path / "e.npy", tmp_path / "t.csv"
    assert main(["target", "--normal", "5", "--size", size, "-o", str(out), "--truth", str(truth)]) == 2
    line = _one_line_stderr(capsys, "target")
    n = int(size)
    need = _memory.format_bytes(n * n * 8.0 * targets._RENDER_ARRAYS)
    assert f"rendering a {size} x {size} target needs about {need}" in line and "1 GB is available" in line
    assert not out.exists() and not truth.exists()


def test_target_through_a_sensor_refused_before_rendering(tmp_path, capsys, monkeypatch):
    sensor = tmp_path / "s.toml"
    sensor.write_text(ROTATED.to_toml())
    render = 1000.0 * 1000 * 8 * targets._RENDER_ARRAYS
    run = _memory.simulate_bytes((1000, 1000), np.float64, guard=False, boundary="reflect", restored=True,
                                 rotated=True)
    # room for the rendering but not for the guard-off simulation of it
    monkeypatch.setattr(_memory, "available_bytes", lambda: 2 * 10**8)
    assert render < 2e8 < run
    assert main(["target", "--normal", "5", "--size", "1000", "--through", str(sensor), "--no-guard", "-o",
                 str(tmp_path / "e.npy"), "--truth", str(tmp_path / "t.csv")]) == 2
    line = _one_line_stderr(capsys, "target")
    assert f"simulating a 1000 x 1000 float64 image (guard off, reflect) needs about {_memory.format_bytes(run)}" in line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.toml"]


# ------------------------------------------------------------------------- memory: edge-mtf --window
@pytest.mark.parametrize("window", ["1e4", "1e5", "1e9"])
def test_edge_mtf_window_beyond_the_roi_refused(tmp_path, capsys, window):
    img = _edge_file(tmp_path)
    assert main(["edge-mtf", str(img), "--window", window]) == 2
    diag = math.hypot(63, 63)
    assert f"error: --window must be at most the ROI's diagonal {diag:.6g}" in _one_line_stderr(capsys, "edge-mtf")


def test_edge_window_at_the_diagonal_still_measures():
    img = targets.edge(64, normal=5.0, sigma=1.0)
    diag = math.hypot(63, 63)
    m = edge.measure(img, window=diag)
    assert m.window == diag and np.all(np.isfinite(m.mtf))
    with pytest.raises(ValueError, match="taper must be at most the ROI's diagonal"):
        edge.measure(img, window=10.0, taper=diag * 1.01)


def test_edge_fit_memory_estimate_refuses_a_knot_explosion(small_machine):
    # a frequency of 1e6 cycles/px asks for knots 2.5e-7 px apart over the whole window
    img = targets.edge(64, normal=5.0, sigma=1.0)
    with pytest.raises(_memory.NotEnoughMemory, match="spline coefficients at 1 frequencies"):
        edge.measure(img, frequencies=[1e6])


# ------------------------------------------------------------------------- memory: header bombs
def _npy_bomb(path, shape=(100_000, 100_000)):
    header = "{'descr': '<f8', 'fortran_order': False, 'shape': %r, }" % (shape,)
    header = header.ljust(117) + "\n"  # 10 + 118 bytes: the 64-byte alignment np.save uses
    path.write_bytes(b"\x93NUMPY\x01\x00" + struct.pack("<H", len(header)) + header.encode() + bytes(72))
    return path


def test_npy_header_bomb_refused(tmp_path, capsys):
    bomb = _npy_bomb(tmp_path / "bomb.npy")
    assert bomb.stat().st_size == 200
    with pytest.raises(ValueError, match=r"declares 100000 x 100000 float64 samples \(80 GB\) but the file holds 72 B"):
        read_image(bomb)
    assert main(["edge-mtf", str(bomb)]) == 2
    assert "80 GB" in _one_line_stderr(capsys, "edge-mtf")
    assert main(["simulate", str(bomb), "-o", str(tmp_path / "out")]) == 2
    assert "80 GB" in _one_line_stderr(capsys, "simulate")
    img = _edge_file(tmp_path)
    assert main(["edge-mtf", str(img), "--positions", str(bomb)]) == 2
    assert "--positions" in _one_line_stderr(capsys, "edge-mtf")
    if _extras.installed("dask"):  # out of core the file is memory-mapped: its size is checked all the same
        assert main(["simulate", str(bomb), "-o", str(tmp_path / "out"), "--chunks", "32"]) == 2
        assert "80 GB) but the file holds 72 B" in _one_line_stderr(capsys, "simulate")
        assert not (tmp_path / "out").exists()


def test_npy_whole_but_beyond_memory_refused(tmp_path, small_machine):
    # a real file that declares what it holds, but more than the (patched) machine has
    path = tmp_path / "big.npy"
    np.save(path, np.zeros((8, 8)))
    with open(path, "r+b") as f:  # same header, larger shape: then extend the file to match (sparse)
        data = f.read()
        head = data[:data.index(b"\n") + 1].replace(b"(8, 8), }      ", b"(9000, 9000), }")
        assert len(head) == data.index(b"\n") + 1
        f.seek(0)
        f.write(head)
        f.truncate(len(head) + 9000 * 9000 * 8)
    with pytest.raises(_memory.NotEnoughMemory, match="9000 x 9000 float64 samples"):
        read_image(path)


def _chunk(kind, body):
    return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body) & 0xFFFFFFFF)


def test_png_header_bomb_refused(tmp_path):
    png = tmp_path / "bomb.png"
    png.write_bytes(b"\x89PNG\r\n\x1a\n" + _chunk(b"IHDR", struct.pack(">IIBBBBB", 100_000, 100_000, 16, 0, 0, 0, 0))
                    + _chunk(b"IDAT", zlib.compress(bytes(10))) + _chunk(b"IEND", b""))
    # 1e10 uint16 samples: 2 bytes stored + two float32 copies = 100 GB
    with pytest.raises(_memory.NotEnoughMemory, match=r"100000 x 100000 x 1 uint16 samples, needs about 100 GB"):
        read_image(png)


def test_tiff_header_bomb_refused(tmp_path):
    entries = [(256, 4, 100_000), (257, 4, 100_000), (258, 3, 8), (259, 3, 8), (262, 3, 1), (273, 4, 8),
               (277, 3, 1), (278, 4, 100_000), (279, 4, 16)]
    ifd = struct.pack("<H", len(entries)) + b"".join(
        struct.pack("<HHI", tag, typ, 1) + (struct.pack("<HH", v, 0) if typ == 3 else struct.pack("<I", v))
        for tag, typ, v in entries) + struct.pack("<I", 0)
    tif = tmp_path / "bomb.tif"
    tif.write_bytes(b"II*\x00" + struct.pack("<I", 24) + b"\x78\x9c" + bytes(14) + ifd)
    assert tif.stat().st_size < 200
    with pytest.raises(_memory.NotEnoughMemory, match=r"100000 x 100000 uint8 samples, needs about 90 GB"):
        read_image(tif)


def test_jpeg_header_bomb_refused(tmp_path, small_machine):
    import cv2

    small = tmp_path / "s.jpg"
    cv2.imwrite(str(small), np.full((8, 8, 3), 128, np.uint8))
    data = bytearray(small.read_bytes())
    sof = data.index(b"\xff\xc0")
    assert struct.unpack(">HH", data[sof + 5:sof + 9]) == (8, 8)
    data[sof + 5:sof + 9] = struct.pack(">HH", 65535, 65535)   # the largest frame JPEG can declare
    bomb = tmp_path / "bomb.jpg"
    bomb.write_bytes(bytes(data))
    with pytest.raises(_memory.NotEnoughMemory, match=r"65535 x 65535 x 3 uint8 samples, needs about 116 GB"):
        read_image(bomb)
    assert read_image(small).shape == (8, 8, 3)


def test_exr_header_bomb_refused(tmp_path):
    small = write_image(tmp_path / "s.exr", np.ones((4, 4), np.float32))
    data = bytearray(small.read_bytes())
    key = b"dataWindow\x00box2i\x00"
    at = data.index(key) + len(key)
    assert struct.unpack("<i4i", data[at:at + 20]) == (16, 0, 0, 3, 3)
    data[at + 4:at + 20] = struct.pack("<4i", 0, 0, 99_999, 99_999)
    bomb = tmp_path / "bomb.exr"
    bomb.write_bytes(bytes(data))
    with pytest.raises(_memory.NotEnoughMemory, match=r"100000 x 100000 x 1 float32 samples, needs about 120 GB"):
        read_image(bomb)


# ------------------------------------------------------------------------- numeric range
@pytest.mark.parametrize("value", [1e308, 1e302])
def test_simulate_refuses_values_whose_spectrum_overflows(tmp_path, capsys, value):
    img = np.full((64, 64), value)
    with pytest.raises(ValueError, match="beyond what a float64 spectrum of this 128 x 128 period holds"):
        pushbroom.simulate(img, SENSOR)
    np.save(tmp_path / "in.npy", img)
    assert main(["simulate", str(tmp_path / "in.npy"), "-o", str(tmp_path / "out"), "--format", "npy"]) == 2
    assert "scale the input down" in _one_line_stderr(capsys, "simulate")
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_image_check_bounds_the_largest_magnitude_in_one_pass(dtype):
    """The sum-of-squares bound is never below max |x|, and every NaN/Inf is still found, by position."""
    from pushbroom.simulator import _check_image

    img = np.random.default_rng(3).normal(size=(40, 30)).astype(dtype) * 1e3
    img[7, 11] = -5e4
    out, bound = _check_image(img)
    assert out is img and 5e4 <= bound <= 2 * 5e4 * np.sqrt(img.size)
    _, exact = _check_image(img[:, ::2])           # not contiguous: the exact min and max
    assert exact == pytest.approx(float(np.abs(img[:, ::2]).max()), rel=0)
    for bad in (np.nan, np.inf, -np.inf):
        dirty = img.copy()
        dirty[3, 4] = bad
        with pytest.raises(ValueError, match=r"got 1 NaN/Inf pixel\(s\) \(first at \(3, 4\)\)"):
            _check_image(dirty)


def test_simulate_large_values_in_range_stay_exact():
    # the flat field in, flat field out at 1e290: no overflow, the same relative accuracy as at 1
    r = pushbroom.simulate(np.full((64, 64), 1e290), SENSOR)
    assert np.all(np.isfinite(r.charge)) and np.all(np.isfinite(r.restored))
    assert_allclose(r.charge / 1e290, 1.0, rtol=1e-12)


def test_float32_storage_overflow_refused(tmp_path, capsys):
    data = np.random.default_rng(2).random((16, 16)) * 1e39
    with pytest.raises(ValueError, match=r"beyond float32's range .* would be stored as inf"):
        write_image(tmp_path / "x.exr", data)
    with pytest.raises(ValueError, match="stored as float32"):
        write_image(tmp_path / "x.tif", data)
    write_image(tmp_path / "x.npy", data)  # float64 holds it
    assert not (tmp_path / "x.exr").exists() and not (tmp_path / "x.tif").exists()
    np.save(tmp_path / "in.npy", np.full((64, 64), 1e39))
    assert main(["simulate", str(tmp_path / "in.npy"), "-o", str(tmp_path / "out")]) == 2
    assert "beyond the float32 range" in _one_line_stderr(capsys, "simulate")
    assert not (tmp_path / "out").exists()
    assert main(["simulate", str(tmp_path / "in.npy"), "-o", str(tmp_path / "out"), "--format", "npy",
                 "--quiet"]) == 0
    charge = np.load(tmp_path / "out" / "charge.npy")
    assert_allclose(charge, 1e39, rtol=1e-12)


def test_metadata_json_is_strict_with_infinite_full_well(tmp_path):
    np.save(tmp_path / "in.npy", np.full((64, 64), 0.5))
    # radiometry on, full_well left at its default inf: JSON has no Infinity, it is null
    assert main(["simulate", str(tmp_path / "in.npy"), "-o", str(tmp_path / "out"), "--quiet", "--noise",
                 "--seed", "1", "--electrons-per-unit", "1000"]) == 0
    meta = _strict_json((tmp_path / "out" / "metadata.json").read_text())
    assert meta["radiometry"]["parameters"]["full_well"] is None
    assert meta["radiometry"]["parameters"]["electrons_per_unit"] == 1000.0


def test_edge_mtf_json_is_strict_when_a_figure_does_not_exist(tmp_path, capsys):
    # a sharp edge (sigma 0.15 px): the MTF stays above 0.5 up to 1 cycle/px, MTF50 is NaN, null in JSON
    img = tmp_path / "e.npy"
    np.save(img, targets.edge(96, normal=5.0, sigma=0.15))
    m = edge.measure(np.load(img))
    assert math.isnan(m.mtf50)
    assert main(["edge-mtf", str(img), "--json"]) == 0
    res = _strict_json(capsys.readouterr().out)
    assert res["mtf50"] is None and res["mtf_at_nyquist"] == pytest.approx(m.mtf_at_nyquist, rel=1e-15)


def test_dump_json_maps_every_non_finite_value_to_null():
    from pushbroom_cli._common import dump_json

    text = dump_json({"a": math.nan, "b": [1.0, -math.inf, np.float64(math.inf)], "c": np.array([np.nan, 2.0]),
                      "d": np.float32(1.5), "e": "NaN"})
    assert _strict_json(text) == {"a": None, "b": [1.0, None, None], "c": [None, 2.0], "d": 1.5, "e": "NaN"}


# ------------------------------------------------------------------------- stdout for results only
def test_edge_mtf_json_parses_with_warnings_triggered(tmp_path, capsys):
    img = tmp_path / "e.npy"
    # 45 deg: poor phase coverage; a short ROI: short-edge and few-sample warnings
    np.save(img, targets.edge(96, normal=45.0, sigma=1.0))
    assert main(["edge-mtf", str(img), "--json", "--roi", "30,30,24,24"]) == 0
    cap = capsys.readouterr()
    res = _strict_json(cap.out)
    assert res["warnings"] and all(f"warning: {w}" in cap.err for w in res["warnings"])


def test_noise_floor_warning_goes_to_stderr(tmp_path, capsys):
    np.save(tmp_path / "in.npy", np.full((64, 64), 0.5))
    assert main(["simulate", str(tmp_path / "in.npy"), "-o", str(tmp_path / "out"), "--noise", "--seed", "1",
                 "--read-noise", "20"]) == 0
    cap = capsys.readouterr()
    # results only: what was written and why the block has its size
    lines = cap.out.splitlines()
    assert lines[0].startswith("wrote ") and len(lines) == 2 and "leaving room for" in lines[1]
    assert "warning:" not in cap.out
    # 0.5 e- of signal against sqrt(20^2 + 1/12) e- of floor
    floor = math.sqrt(400 + 1 / 12)
    assert f"the mean signal is 0.5 e- per sample, below its noise floor of {floor:.3g} e- RMS" in cap.err


def test_chunked_progress_bar_on_stderr(capfd):
    da = pytest.importorskip("dask.array")
    from pushbroom import scale

    (total,) = scale.compute(da.ones(8, chunks=1).sum(), progress=True, scheduler="sync")
    out, err = capfd.readouterr()
    assert total == 8.0 and out == "" and "100%" in err


def test_cli_chunked_progress_and_summary_streams(tmp_path, capfd):
    pytest.importorskip("zarr")
    np.save(tmp_path / "in.npy", np.random.default_rng(3).random((96, 96)))
    assert main(["simulate", str(tmp_path / "in.npy"), "-o", str(tmp_path / "out"), "--chunks", "48"]) == 0
    out, err = capfd.readouterr()
    lines = out.strip().splitlines()   # results only: what was written and why the block has its size
    assert lines[0].startswith("wrote ") and len(lines) == 2 and "leaving room for" in lines[1]
    assert "100%" in err


# ------------------------------------------------------------------------- missing optional extras
def _block(monkeypatch, *modules):
    for name in modules:  # a None entry makes `import name` raise ImportError
        monkeypatch.setitem(sys.modules, name, None)


def test_missing_extra_messages_come_from_one_constant(monkeypatch):
    assert _extras.install_command("geo") == f"pip install '{_extras.DISTRIBUTION}[geo]'"
    monkeypatch.setattr(_extras, "DISTRIBUTION", "renamed")
    _block(monkeypatch, "rasterio")
    with pytest.raises(_extras.MissingExtra, match=re.escape("pip install 'renamed[geo]'")) as info:
        _extras.require("geo", "GeoTIFF support")
    assert isinstance(info.value, ImportError) and info.value.name == "rasterio"


def test_format_geotiff_without_the_geo_extra(tmp_path, capsys, monkeypatch):
    np.save(tmp_path / "in.npy", np.full((64, 64), 0.5))
    _block(monkeypatch, "rasterio", "affine")
    assert main(["simulate", str(tmp_path / "in.npy"), "-o", str(tmp_path / "out"), "--format", "geotiff"]) == 2
    line = _one_line_stderr(capsys, "simulate")
    assert "--format geotiff needs the optional extra 'geo'" in line and "pip install 'pushbroom-mtf[geo]'" in line
    assert not (tmp_path / "out").exists()
    from pushbroom import geo

    with pytest.raises(ValueError, match=re.escape("pip install 'pushbroom-mtf[geo]'")):
        geo.read_geotiff(tmp_path / "in.npy")


@pytest.mark.parametrize("blocked", ["dask", "zarr", "distributed"])
def test_chunks_without_the_dask_extra(tmp_path, capsys, monkeypatch, blocked):
    import zarr

    np.save(tmp_path / "in.npy", np.full((64, 64), 0.5))
    zarr.save_array(str(tmp_path / "in.zarr"), np.full((64, 64), 0.5))
    _block(monkeypatch, blocked, *(["dask.array"] if blocked == "dask" else []))
    assert main(["simulate", str(tmp_path / "in.npy"), "-o", str(tmp_path / "out"), "--chunks", "32"]) == 2
    line = _one_line_stderr(capsys, "simulate")
    assert "--chunks / --scheduler (out-of-core simulation) needs the optional extra 'dask'" in line
    assert "pip install 'pushbroom-mtf[dask]'" in line and not (tmp_path / "out").exists()
    if blocked == "dask":
        with pytest.raises(_extras.MissingExtra, match="pushbroom-mtf\\[dask\\]"):
            pushbroom.simulate(str(tmp_path / "in.npy"), SENSOR)
        return
    # the library loads only what a run uses: a .npy file on threads needs neither zarr nor distributed
    got = pushbroom.simulate(str(tmp_path / "in.npy"), SENSOR).charge.compute()
    np.testing.assert_allclose(got, pushbroom.simulate(np.full((64, 64), 0.5), SENSOR).charge, rtol=1e-9)
    if blocked == "zarr":   # a zarr store does
        with pytest.raises(_extras.MissingExtra, match="zarr is not installed.*pushbroom-mtf\\[dask\\]"):
            pushbroom.simulate(str(tmp_path / "in.zarr"), SENSOR)


def test_geotiff_input_without_the_geo_extra_is_refused_not_flattened(tmp_path, capsys, monkeypatch):
    pytest.importorskip("rasterio")
    from pushbroom import geo

    tif = tmp_path / "scene.tif"
    geo.write_geotiff(tif, np.full((64, 64), 0.5, np.float32), transform=(10.0, 0.0, 500000.0, 0.0, -10.0, 4e6),
                      crs="EPSG:32633")
    assert geo.has_geokeys(tif) and not geo.has_geokeys(tmp_path / "none.npy")
    _block(monkeypatch, "rasterio", "affine")
    assert main(["simulate", str(tif), "-o", str(tmp_path / "out")]) == 2
    line = _one_line_stderr(capsys, "simulate")
    assert "is a GeoTIFF; keeping its georeferencing needs the optional extra 'geo'" in line
    assert "--format exr, tiff or npy" in line and not (tmp_path / "out").exists()
    # flattening it is the user's explicit choice
    assert main(["simulate", str(tif), "-o", str(tmp_path / "out"), "--format", "npy", "--quiet"]) == 0
    assert (tmp_path / "out" / "charge.npy").exists()


# ------------------------------------------------------------------------- silent wrong results
@pytest.mark.parametrize("sigma", [0.0, 0.5])
def test_edge_exactly_along_the_samples_refused(tmp_path, capsys, sigma):
    # a step (or a 0.5 px blur) along the columns: the pixel grid aliases its ESF
    img = targets.edge(64, normal=0.0, sigma=sigma)
    with pytest.raises(ValueError, match="lies exactly along a column of the samples .* not band-limited"):
        edge.measure(img)
    with pytest.raises(ValueError, match="lies exactly along a row of the samples"):
        edge.measure(img.T)
    path = _edge_file(tmp_path, normal=0.0, sigma=sigma)
    assert main(["edge-mtf", str(path)]) == 2
    assert "slant the edge" in _one_line_stderr(capsys, "edge-mtf")


@pytest.mark.parametrize("sigma", [1.5, 2.0])
def test_edge_along_the_samples_but_band_limited_measures_the_truth(sigma):
    # a blur of 1.5 px or more: the grid's samples hold the whole ESF, the measurement is sound
    img = targets.edge(96, normal=0.0, sigma=sigma)
    m = edge.measure(img)
    sel = m.frequency <= 0.5
    assert np.max(np.abs(m.mtf - targets.edge_mtf(m.frequency, sigma=sigma))[sel]) <= ALIGNED_FLOOR
    assert any("phase coverage" in w for w in m.warnings)


def test_verify_measures_a_restored_edge_along_the_grid():
    # a rotated array at phi = 70 deg puts the edge along the image rows; the restored image is band-limited
    from pushbroom import verify

    rep = verify.run(SENSOR.replace(array_angle=20.0), directions=[70.0], size=192, guards=(True,),
                     sources=("restored",))
    assert rep.rows()[0]["normal_deg"] == pytest.approx(90.0) and rep.passed


def test_slanted_int8_edge_is_not_mistaken_for_an_aligned_one():
    # the spread of signed integers is taken in float: int8 127 - (-128) would wrap to -1 and look flat
    img = np.rint(targets.edge(64, normal=85.0, sigma=0.5, low=0.0, high=1.0) * 255.0 - 128.0).astype(np.int8)
    assert img.min() == -128 and img.max() == 127
    m = edge.measure(img)
    assert m.normal_angle == pytest.approx(85.0, abs=0.1)


def test_edge_along_the_samples_on_a_lattice_refused():
    # lattice samples whose rows are identical: the edge is parallel to r1
    r1, r2 = SENSOR.lattice_vectors
    m, n = np.meshgrid(np.arange(40), np.arange(30))
    pos = m[..., None] * r1 + n[..., None] * r2
    values = np.broadcast_to((np.arange(30) >= 15).astype(float)[:, None], (30, 40))
    with pytest.raises(ValueError, match="lies exactly along a row"):
        edge.measure(values, positions=pos)


@pytest.mark.parametrize("offset", ["1000", "-40"])
def test_target_offset_without_an_edge_refused(tmp_path, capsys, offset):
    assert main(["target", "--normal", "5", "--size", "64", "--offset", offset, "-o", str(tmp_path / "e.npy"),
                 "--truth", str(tmp_path / "t.csv")]) == 2
    assert "offset must keep the edge inside the 64 x 64 image" in _one_line_stderr(capsys, "target")
    assert not (tmp_path / "e.npy").exists()


def test_target_offset_at_the_last_pixel_keeps_an_edge():
    reach = 0.5 * (math.cos(math.radians(5.0)) * 63 + math.sin(math.radians(5.0)) * 63)
    img = targets.edge(64, normal=5.0, sigma=0.0, low=0.0, high=1.0, offset=reach * (1 - 1e-9))
    assert img.max() == 1.0 and img.min() == 0.0   # the far corner is on the bright side


@pytest.mark.parametrize("factor", [1e-300, 1e300, 1e-200, 1e200])
def test_edge_measure_at_extreme_scales_matches_unit_scale(factor):
    img = targets.edge(64, normal=5.0, sigma=1.0)
    ref = edge.measure(img)
    m = edge.measure(img * factor)
    assert_allclose(m.mtf, ref.mtf, rtol=RESCALE_RTOL, atol=1e-12)
    assert m.mtf50 == pytest.approx(ref.mtf50, rel=RESCALE_RTOL)
    assert_allclose(m.levels / factor, ref.levels, rtol=RESCALE_RTOL)
    assert m.contrast / factor == pytest.approx(ref.contrast, rel=RESCALE_RTOL)
    assert_allclose(m.esf / factor, ref.esf, rtol=RESCALE_RTOL, atol=1e-12)


def test_sensor_file_with_top_level_fields_beside_a_table_refused(tmp_path, capsys):
    path = tmp_path / "s.toml"
    path.write_text("pitch = 99\n" + SENSOR.to_toml())
    with pytest.raises(ValueError, match=r"sensor field\(s\) pitch at the top level beside a \[sensor\] table are "
                                         "ambiguous"):
        pushbroom.load_sensor(path)
    assert main(["mtf", "--sensor", str(path)]) == 2
    assert "ambiguous" in _one_line_stderr(capsys, "mtf")
    # either form alone is fine
    path.write_text(SENSOR.to_toml().replace("[sensor]\n", ""))
    assert pushbroom.load_sensor(path) == SENSOR


def test_masked_array_is_nodata_or_taken_whole():
    img = np.ma.masked_array(np.random.default_rng(4).random((64, 64)), mask=np.zeros((64, 64), bool))
    # nothing masked: the data, exactly
    assert_allclose(pushbroom.simulate(img, SENSOR).charge, pushbroom.simulate(img.data, SENSOR).charge, rtol=0)
    img[3, 5] = np.ma.masked
    img[10, 1] = np.ma.masked
    # masked pixels are nodata: never silently imaged as their data
    r = pushbroom.simulate(img, SENSOR, guard=False)
    assert r.nodata_pixels == 2 and r.charge_mask.any() and np.isnan(r.charge[r.charge_mask]).all()


def test_huge_electrons_per_unit_saturates_and_says_so(tmp_path, capsys):
    np.save(tmp_path / "in.npy", np.full((64, 64), 0.5))
    assert main(["simulate", str(tmp_path / "in.npy"), "-o", str(tmp_path / "out"), "--noise", "--seed", "1",
                 "--electrons-per-unit", "1e30"]) == 0
    err = capsys.readouterr().err
    assert "100% of the samples are saturated" in err and "Traceback" not in err
    assert np.all(np.load(tmp_path / "out" / "charge_dn.npy") == 4095)


def test_poisson_beyond_numpys_range_uses_the_normal_limit():
    lam = np.full(20000, 1e16)
    draws = radiometry._poisson(np.random.default_rng(5), lam)
    # mean and variance of the Poisson law (both lam): standard errors sqrt(lam/n) and lam sqrt(2/n)
    assert abs(draws.mean() - 1e16) < 5 * math.sqrt(1e16 / lam.size)
    assert draws.var() == pytest.approx(1e16, rel=5 * math.sqrt(2 / lam.size))
    small = radiometry._poisson(np.random.default_rng(5), np.full(5, 3.0))
    assert np.array_equal(small, np.random.default_rng(5).poisson(np.full(5, 3.0)).astype(float))
    with pytest.raises(ValueError, match="overflows float64"):
        radiometry.apply(np.full((2, 2), 1e10), radiometry.Radiometry(electrons_per_unit=1e300))


def test_readme_noise_example_is_above_its_noise_floor(tmp_path, capsys):
    text = (ROOT / "README.md").read_text(encoding="utf-8").replace("\\\n", " ")
    line = next(ln for ln in text.splitlines() if "--noise" in ln and "--read-noise" in ln)
    opts = line.split("#")[0].split()
    given = {opts[i]: opts[i + 1] for i in range(len(opts) - 1)
             if opts[i].startswith("--") and re.fullmatch(r"[0-9.e+-]+", opts[i + 1])}
    values = {k: float(v) for k, v in given.items()}
    r = radiometry.Radiometry(electrons_per_unit=values["--electrons-per-unit"], read_noise=values["--read-noise"],
                              full_well=values.get("--full-well", math.inf), adc_gain=values.get("--adc-gain", 1.0))
    # a mid-grey scene: signal far above the floor, bright white below the full well and the ADC's top code
    floor = math.sqrt(r.read_noise ** 2 + r.adc_gain ** 2 / 12)
    assert 0.18 * r.electrons_per_unit > 10 * floor
    assert r.electrons_per_unit <= r.full_well and r.full_well / r.adc_gain <= r.dn_max
    # the same options on the command line: no warning
    np.save(tmp_path / "in.npy", np.full((64, 64), 0.18))
    argv = ["simulate", str(tmp_path / "in.npy"), "-o", str(tmp_path / "out"), "--quiet", "--noise", "--seed", "1"]
    argv += [t for k, v in given.items() if k != "--seed" for t in (k, v)]
    assert main(argv) == 0
    assert "warning" not in capsys.readouterr().err


def test_chunked_run_refuses_values_whose_spectrum_overflows(tmp_path, capsys):
    da = pytest.importorskip("dask.array")
    from pushbroom import scale

    img = da.from_array(np.full((64, 64), 1e308), chunks=32)
    for guard in (True, False):
        with pytest.raises(ValueError, match="image values reach 1e\\+308 in .*128 x 128 period"):
            scale.simulate_chunked(img, SENSOR, chunks=32, guard=guard).compute()
    np.save(tmp_path / "in.npy", np.full((64, 64), 1e308))
    assert main(["simulate", str(tmp_path / "in.npy"), "-o", str(tmp_path / "out"), "--chunks", "32",
                 "--quiet"]) == 2
    assert "scale the input down" in _one_line_stderr(capsys, "simulate")
    assert not (tmp_path / "out").exists()


def test_an_unforeseen_memory_error_is_one_line(tmp_path, capsys, monkeypatch):
    from pushbroom_cli import edge_mtf

    def exhausted(*args, **kwargs):
        raise MemoryError("Unable to allocate 80.0 GiB")

    monkeypatch.setattr(edge_mtf, "_read", exhausted)
    np.save(tmp_path / "e.npy", np.zeros((8, 8)))
    assert main(["edge-mtf", str(tmp_path / "e.npy")]) == 2
    line = _one_line_stderr(capsys, "edge-mtf")
    assert "out of memory (Unable to allocate 80.0 GiB)" in line


def test_an_unforeseen_memory_error_of_a_chunked_run_advises_smaller_chunks(tmp_path, capsys, monkeypatch):
    from pushbroom_cli import simulate

    def exhausted(*args, **kwargs):
        raise MemoryError("Unable to allocate 330 MiB")

    monkeypatch.setattr(simulate, "_run_chunked", exhausted)
    np.save(tmp_path / "in.npy", np.zeros((64, 64)))
    assert main(["simulate", str(tmp_path / "in.npy"), "-o", str(tmp_path / "out"), "--chunks", "32"]) == 2
    line = _one_line_stderr(capsys, "simulate")
    assert "out of memory (Unable to allocate 330 MiB)" in line and "a smaller --chunks than 32" in line


# ---------------------------------------------------------------------- edge-mtf --auto writes
def _edge_chart(path: Path) -> Path:
    img, _ = targets.square_chart(192, count=1, angles=[7.0], sigma=0.8)
    write_image(path, img, encoding="linear")
    return path


REPORT_NAMES = ["curves.csv", "edges.csv", "edges.json", "mtf50_direction.png", "overview.png"]


def test_auto_report_overwrite_keeps_the_users_files(tmp_path, capsys):
    # --overwrite into a folder of the user's replaces the report's files and nothing else
    chart = _edge_chart(tmp_path / "edge.png")
    rep = tmp_path / "rep"
    rep.mkdir()
    (rep / "notes.txt").write_text("mine")
    (rep / "sub").mkdir()
    (rep / "sub" / "deep.txt").write_text("mine too")
    assert main(["edge-mtf", "--auto", str(chart), "--report", str(rep), "--overwrite"]) == 0
    assert sorted(os.listdir(rep)) == sorted(REPORT_NAMES + ["notes.txt", "sub"])
    assert (rep / "notes.txt").read_text() == "mine" and (rep / "sub" / "deep.txt").read_text() == "mine too"
    manifest = json.loads((rep / "edges.json").read_text())
    assert sorted(manifest["files"]) == REPORT_NAMES and len(manifest["edges"]) == 4
    # a second run without --overwrite refuses, naming what the folder holds; with it, the same set again
    before = (rep / "edges.csv").read_bytes()
    assert main(["edge-mtf", "--auto", str(chart), "--report", str(rep)]) == 2
    assert "already holds" in _one_line_stderr(capsys, "edge-mtf")
    assert (rep / "edges.csv").read_bytes() == before
    assert main(["edge-mtf", "--auto", str(chart), "--report", str(rep), "--overwrite"]) == 0
    assert sorted(os.listdir(rep)) == sorted(REPORT_NAMES + ["notes.txt", "sub"])
    assert _hidden(tmp_path) == [] and _hidden(rep) == []


def test_auto_report_into_the_current_folder_keeps_it(tmp_path, capsys, monkeypatch):
    # `--report .` (and so `--report ~`) writes into the folder the user is in and removes nothing of it
    chart = _edge_chart(tmp_path / "edge.png")
    here = tmp_path / "work"
    here.mkdir()
    (here / "thesis.tex").write_text("years of work")
    monkeypatch.chdir(here)
    for _ in range(2):
        assert main(["edge-mtf", "--auto", "../edge.png", "--report", ".", "--overwrite"]) == 0
        assert sorted(os.listdir(here)) == sorted(REPORT_NAMES + ["thesis.tex"])
        assert (here / "thesis.tex").read_text() == "years of work"
    assert _hidden(tmp_path) == [] and _hidden(here) == []
    capsys.readouterr()


def test_auto_loose_outputs_are_exclusive_and_committed_together(tmp_path, capsys):
    chart = _edge_chart(tmp_path / "edge.png")
    table, curves = tmp_path / "e.csv", tmp_path / "c.csv"
    curves.write_text("mine")
    # one of the two exists: refused before the work, neither is written
    assert main(["edge-mtf", "--auto", str(chart), "--csv", str(table), "--curves", str(curves)]) == 2
    assert "exists" in _one_line_stderr(capsys, "edge-mtf")
    assert not table.exists() and curves.read_text() == "mine"
    assert main(["edge-mtf", "--auto", str(chart), "--csv", str(table), "--curves", str(curves),
                 "--overwrite"]) == 0
    assert curves.read_text().startswith("# MTF of every measured edge")
    assert _hidden(tmp_path) == []


def test_concurrent_edge_reports_and_tables_exactly_one_wins(tmp_path):
    # three edge-mtf --auto runs into one new --report folder, and onto one pair of --csv/--curves files
    chart = _edge_chart(tmp_path / "edge.png")

    def runs_of(k):
        return [["edge-mtf", "--auto", str(chart), "--report", str(tmp_path / "rep")],
                ["edge-mtf", "--auto", str(chart), "--csv", str(tmp_path / "e.csv"), "--curves",
                 str(tmp_path / "c.csv")]]

    results = _race(3, runs_of, ["rep", "e.csv"], tmp_path, "edge")
    for t in range(2):
        race = [results[k][t] for k in range(3)]
        assert sorted(rc for rc, _ in race) == [0, 2, 2], race
        for rc, err in race:
            if rc == 2:
                line = _one_line_error(err, "edge-mtf")
                assert "already holds" in line or "exists" in line, line
    assert sorted(os.listdir(tmp_path / "rep")) == REPORT_NAMES
    assert (tmp_path / "e.csv").exists() and (tmp_path / "c.csv").exists()
    assert _hidden(tmp_path) == [] and _hidden(tmp_path / "rep") == []


@pytest.mark.parametrize("files, fragment", [
    ({"charge": "../secret/s.npy", "positions": "positions.npy"}, "files.charge = '../secret/s.npy' is not a file"),
    ({"charge": "/etc/passwd", "positions": "positions.npy"}, "files.charge = '/etc/passwd' is not a file"),
    (["charge.npy"], "key 'files' must be an object"),
])
def test_restore_confines_manifest_paths_to_its_folder(tmp_path, capsys, files, fragment):
    np.save(tmp_path / "s.npy", np.full((64, 64), 0.5))
    sim = tmp_path / "sim"
    assert main(["simulate", str(tmp_path / "s.npy"), "-o", str(sim), "--no-guard", "--charge-only", "--quiet",
                 "--format", "npy"]) == 0
    secret = tmp_path / "secret"
    secret.mkdir()
    np.save(secret / "s.npy", np.full((16, 9), 7.0))
    meta = json.loads((sim / "metadata.json").read_text())
    meta["files"] = files
    (sim / "metadata.json").write_text(json.dumps(meta))
    assert main(["restore", str(sim), "-o", str(tmp_path / "prod")]) == 2
    line = _one_line_stderr(capsys, "restore")
    assert fragment in line and "metadata.json" in line
    assert not (tmp_path / "prod").exists()


@pytest.mark.parametrize("text, fragment", [("[1, 2]", "holds a JSON list, not an object"),
                                            ('{"files": {}, "pixel_size": NaN}', "the token NaN is not JSON")])
def test_restore_metadata_errors_name_the_file(tmp_path, capsys, text, fragment):
    sim = tmp_path / "sim"
    sim.mkdir()
    (sim / "metadata.json").write_text(text)
    assert main(["restore", str(sim), "-o", str(tmp_path / "prod")]) == 2
    line = _one_line_stderr(capsys, "restore")
    assert fragment in line and str(sim / "metadata.json") in line


def test_a_damaged_tiff_is_one_line_without_tifffile_s_log(tmp_path, capsys):
    # a TIFF header whose one page lacks its strip byte counts: tifffile logs a warning per access
    bad = tmp_path / "bad.tif"
    bad.write_bytes(b"II*\x00\x08\x00\x00\x00\x03\x00\x00\x01\x03\x00\x01\x00\x00\x00\x40\x00\x00\x00"
                    b"\x01\x01\x03\x00\x01\x00\x00\x00\x40\x00\x00\x00\x11\x01\x04\x00\x01\x00\x00\x00"
                    b"\xff\xff\xff\x00\x00\x00\x00\x00")
    assert main(["simulate", str(bad), "-o", str(tmp_path / "out")]) == 2
    line = _one_line_stderr(capsys, "simulate")
    assert str(bad) in line and not (tmp_path / "out").exists()


def test_an_overflowing_option_is_one_line(tmp_path, capsys):
    assert main(["target", "--normal", "5", "--size", "64", "--sigma", "1e308", "-o", str(tmp_path / "t.png"),
                 "--truth", str(tmp_path / "t.csv")]) == 2
    line = _one_line_stderr(capsys, "target")
    assert "--sigma" in line and "'1e308'" in line   # the option and its value (tests/test_faults_process.py)
    assert sorted(os.listdir(tmp_path)) == []
