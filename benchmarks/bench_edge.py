"""Speed and accuracy of `pushbroom.edge.measure` and `pushbroom edge-mtf`.

    python benchmarks/bench_edge.py            # speed: in-process and whole-process figures
    python benchmarks/bench_edge.py --table    # accuracy table of docs/edge.md (markdown)
    python benchmarks/bench_edge.py --whole-process --against TREE   # paired with another source tree

In-process speed is the median of repeated runs of `edge.measure` (targets:
5 ms on a compact 128 x 128 edge, 10 ms on a guard-on lattice edge),
with a ratio to a floor measured in the same run: one scipy.fft rfft2 +
irfft2 pair on a 128 x 128 image. Whole-process speed is the median wall
time of `pushbroom edge-mtf` runs: one 128^2 ROI (``--roi`` in a 512^2
image, and a 128^2 single-edge image; target 0.15 s) and ``--auto`` on a
1024 x 1024 16-bit chart of 16 rotated dark squares (64 edges at 2-43 deg,
Gaussian sigma 0.7 px; target: at most MTF Mapper's time, aim 0.8 x). They
are printed in seconds (wall clock, and the CPU time of the run with its
worker processes) beside the floors of ``python -c pass`` and
``python -c "import numpy"`` (also with one OpenBLAS thread, as
``edge-mtf`` loads numpy), of ``--auto``'s imports alone (numpy,
OpenCV, the command line and the measurement's modules, no work) and of
one ROI's (the same without OpenCV, which a small PNG does not need), and as
ratios to the numpy floor: each command
runs once per round, and a ratio is the median over the rounds, of runs
that met the same load. Where ``MTF_MAPPER_BIN`` names an MTF Mapper
executable, its runs on the same chart (``-q``) and on the single-edge
image (``--single-roi``) join the rounds and the ratios to it are printed
(paired the same way); ``--against TREE`` runs the ``edge-mtf`` commands
of another source tree (its ``pushbroom/`` and ``cli/``: a ``git worktree``
of another commit) in the same rounds, and prints the ratios of this
tree's times to its. The runs use a
bytecode cache (in a temporary ``PYTHONPYCACHEPREFIX``, after one untimed
run), as an installed package has: where ``PYTHONDONTWRITEBYTECODE`` is set,
every run would otherwise compile the package's modules again (~40 ms).
Compare ratios, not absolute times, across machines.
Accuracy: max |measured - exp(-2 pi^2 sigma^2 f^2)| on [0, 0.5] cycles/px for
point-sampled Gaussian-blurred 16-bit edges (targets.edge), noise-free and
with additive Gaussian noise of 1 % of the contrast (seeded).
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import scipy.fft

from pushbroom import edge, targets

ANGLES = [1, 2, 3, 5, 7, 10, 15, 20, 25, 26.565051177077990, 30, 35, 40, 43, 44, 45]
SIGMAS = [0.5, 0.7, 1.0, 1.25, 1.5]
NOISE_SEEDS = range(5)


BEST = {}


def _median_time(fn, repeat):
    """Median wall time of `repeat` calls (the best one is kept in BEST[fn])."""
    ts = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    BEST[fn] = min(ts)
    return statistics.median(ts)


def _timed(fn, repeat):
    """(median, best) wall time: on a shared machine the best shows the uncontended cost."""
    med = _median_time(fn, repeat)
    return med, BEST.pop(fn)


def _lattice_edge(normal):
    """Guard-on charge of the default sensor imaging a 256 px edge (sigma 1 px), and its positions."""
    from pushbroom import load_sensor
    from pushbroom.simulator import simulate

    s = load_sensor(Path(__file__).resolve().parent.parent / "samples" / "sensor.toml")
    r = simulate(targets.edge(256, normal=normal, sigma=1.0), s, guard=True)
    return np.asarray(r.charge), np.asarray(r.positions)


def speed(repeat: int = 51) -> None:
    img = targets.edge(128, normal=5.0, sigma=1.0, dtype=np.uint16)
    noisy = targets.edge(128, normal=5.0, sigma=1.0) + np.random.default_rng(0).normal(0, 0.008, (128, 128))
    f32 = img.astype(np.float64)
    edge.measure(img)  # warm up imports
    floor, floor_best = _timed(lambda: scipy.fft.irfft2(scipy.fft.rfft2(f32, workers=1), s=f32.shape, workers=1),
                               repeat)
    t_clean = _timed(lambda: edge.measure(img), repeat)
    t_noisy = _timed(lambda: edge.measure(noisy), repeat)
    big = targets.edge(512, normal=5.0, sigma=1.0, dtype=np.uint16)
    t_roi = _timed(lambda: edge.measure(big, roi=(192, 192, 128, 128)), repeat)
    lat = [(n, *_lattice_edge(n)) for n in (20.0, 65.0)]
    t_lat = [(n, _timed(lambda: edge.measure(q, positions=P), repeat)) for n, q, P in lat]
    print("In process: edge.measure (median and best of", repeat, "runs)")
    print(f"  floor: scipy.fft rfft2+irfft2 pair on 128x128 float64, one thread: {1e3 * floor:.3f} ms "
          f"(best {1e3 * floor_best:.3f})")
    rows = [("noise-free uint16 edge, 128^2", t_clean, 0.005), ("1 % noise, 128^2", t_noisy, 0.005),
            ("128 ROI of a 512 image", t_roi, 0.005)]
    rows += [(f"guard-on lattice edge, normal {n:g}", t, 0.010) for n, t in t_lat]
    for name, (t, best), target in rows:
        print(f"  {name:34s} {1e3 * t:7.2f} ms (best {1e3 * best:6.2f})  {t / floor:6.1f} x floor "
              f"(best {best / floor_best:5.1f})  ({'meets' if t <= target else 'misses'} the "
              f"{1e3 * target:g} ms target as a median)")


def _cli():
    """The command to run `pushbroom` (the console script if it sits beside this python)."""
    script = Path(sys.executable).with_name("pushbroom")
    return [str(script)] if script.is_file() else [sys.executable, "-m", "pushbroom_cli.main"]


def _children_cpu():
    """CPU seconds (user + system) of this process's finished children, or None where not known."""
    try:
        import resource
    except ImportError:  # pragma: no cover - not Unix
        return None
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _paired_walls(cmds, repeat, env=None, cpu=None):
    """Wall times of every command of `cmds` (name -> argv, or (argv, its own environment)), `repeat`
    rounds, each round running each once.

    One untimed run of each first. Pairing the commands round by round lets
    a ratio of two be taken within each round, where both met the same load
    of a shared machine: ``{name: [seconds per round]}``. A dict `cpu`
    receives the CPU seconds of each run (its worker processes included)
    in the same form, where the platform tells them.
    """
    runs = {name: cmd if isinstance(cmd, tuple) else (cmd, env) for name, cmd in cmds.items()}
    for cmd, e in runs.values():
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=e)
    times = {name: [] for name in cmds}
    for _ in range(repeat):
        for name, (cmd, e) in runs.items():
            c = _children_cpu()
            t = time.perf_counter()
            subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=e)
            times[name].append(time.perf_counter() - t)
            if cpu is not None and c is not None:
                cpu.setdefault(name, []).append(_children_cpu() - c)
    return times


def _ratio(times, a, b):
    """Median over the rounds of ``times[a] / times[b]`` (paired, `_paired_walls`)."""
    return statistics.median(x / y for x, y in zip(times[a], times[b]))


def _cached_env(folder):
    """The environment with a bytecode cache under `folder` (as an installed package has its .pyc files)."""
    env = dict(os.environ)
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    env["PYTHONPYCACHEPREFIX"] = str(Path(folder) / "pycache")
    return env


def reference_chart():
    """The 1024^2 16-bit chart of 16 rotated dark squares (64 edges at 2-43 deg, sigma 0.7 px)."""
    return targets.square_chart(1024, count=4, sigma=0.7, dtype=np.uint16)


def _mtf_mapper(chart, one, folder):
    """MTF Mapper's commands on the same chart (its dark-square search, ``-q``) and on the ROI alone
    (``--single-roi``), when ``MTF_MAPPER_BIN`` names its executable; else an empty dict."""
    exe = os.environ.get("MTF_MAPPER_BIN")
    if not exe:
        return {}
    out = Path(folder) / "mtf_mapper"
    out.mkdir()
    return {"mtf_mapper_auto": [exe, str(chart), str(out), "-q"],
            "mtf_mapper_roi": [exe, str(one), str(out), "-q", "--single-roi"]}


def _against(tree, folder, env, runs):
    """The commands of `runs` (name -> the words after ``edge-mtf``) run by the source tree `tree` (its
    ``pushbroom/`` and ``cli/``, e.g. a ``git worktree`` of an earlier commit), as ``before_NAME``."""
    if tree is None:
        return {}
    tree = Path(tree).resolve()
    link = Path(folder) / "against"
    link.mkdir()
    (link / "pushbroom_cli").symlink_to(tree / "cli", target_is_directory=True)
    e = dict(env)
    e["PYTHONPATH"] = os.pathsep.join([str(link), str(tree)])
    cli = [sys.executable, "-m", "pushbroom_cli.main", "edge-mtf"]
    return {f"before_{name}": (cli + words, e) for name, words in runs.items()}


def whole_process(repeat: int = 11, against: str | None = None) -> None:
    """Whole-process wall times of ``pushbroom edge-mtf`` beside the same-run floors (and MTF Mapper).

    `against`: a source tree whose ``edge-mtf`` runs the same commands in the same rounds (``before``).
    """
    from pushbroom.io import write_image

    with tempfile.TemporaryDirectory() as d:
        big = Path(d) / "edge512.png"
        write_image(big, targets.edge(512, normal=5.0, sigma=1.0), encoding="linear")
        one = Path(d) / "edge.png"   # the 128^2 ROI alone: a single-edge image
        write_image(one, targets.edge(512, normal=5.0, sigma=1.0)[192:320, 192:320], encoding="linear")
        chart = Path(d) / "chart.png"
        img, rects = reference_chart()
        write_image(chart, img.astype(float) / 65535.0, encoding="linear")
        env = _cached_env(d)
        one_thread = "import os; os.environ['OPENBLAS_NUM_THREADS'] = '1'; import numpy"   # as edge-mtf loads it
        imports = (one_thread + "; from pushbroom_cli import main, edge_mtf, _edge_auto, _environment as e; "
                   f"e.load(*e.reading({str(chart)!r}), 'edge', 'edge_search'); "
                   "import pushbroom.measure.edge._survey, pushbroom.measure.edge._find")   # --auto's, no work
        one_roi = (one_thread + "; from pushbroom_cli import main, edge_mtf, _environment as e; "
                   f"e.load(*e.reading({str(one)!r}), 'edge'); import pushbroom.io, pushbroom.measure.edge._measure")
        runs = {"roi": [str(big), "--roi", "192,192,128,128"], "single": [str(one)], "auto": [str(chart), "--auto"]}
        cmds = {"pass": [sys.executable, "-c", "pass"], "numpy": [sys.executable, "-c", "import numpy"],
                "numpy1": [sys.executable, "-c", one_thread], "imports": [sys.executable, "-c", imports],
                "imports_one": [sys.executable, "-c", one_roi],
                **{name: _cli() + ["edge-mtf"] + words for name, words in runs.items()},
                **_mtf_mapper(chart, one, d), **_against(against, d, env, runs)}
        cpu = {}
        times = _paired_walls(cmds, repeat, env, cpu)
        out = subprocess.run(_cli() + ["edge-mtf", str(chart), "--auto", "--json"], check=True,
                             capture_output=True, text=True).stdout
    import json

    res = json.loads(out)
    worst = 0.0
    for e in res["edges"]:
        f, m = np.array(e["frequency"]), np.array(e["mtf"], dtype=float)
        sel = f <= 0.5
        worst = max(worst, float(np.max(np.abs(m - targets.edge_mtf(f, sigma=0.7))[sel])))
    print(f"\nWhole process ({repeat} paired rounds, wall clock, bytecode cached; {os.cpu_count()} cores, "
          f"load average {os.getloadavg()[0]:.1f}): median, best, median ratio to the numpy floor of the same round")
    rows = [("floor: python -c pass", "pass", None), ("floor: python -c 'import numpy'", "numpy", None),
            ("floor: the same with one OpenBLAS thread", "numpy1", None),
            ("floor: --auto's imports alone (no work)", "imports", None),
            ("floor: one ROI's imports alone (no work)", "imports_one", None),
            ("edge-mtf IMAGE --roi (one 128^2 ROI of 512^2)", "roi", 0.15),
            ("edge-mtf EDGE (a 128^2 single-edge image)", "single", 0.15),
            ("edge-mtf CHART --auto (1024^2, 64 edges)", "auto", None),
            ("MTF Mapper -q on CHART", "mtf_mapper_auto", None),
            ("MTF Mapper -q --single-roi on EDGE", "mtf_mapper_roi", None),
            ("--against tree: --roi", "before_roi", None), ("--against tree: EDGE", "before_single", None),
            ("--against tree: CHART --auto", "before_auto", None)]
    for label, name, target in rows:
        if name not in times:
            continue
        t = statistics.median(times[name])
        verdict = "" if target is None else f"  ({'meets' if t <= target else 'misses'} the {target:g} s target)"
        used = f", cpu {statistics.median(cpu[name]):6.3f} s" if name in cpu else ""
        print(f"  {label:48s} {t:6.3f} s (best {min(times[name]):6.3f}{used})  {_ratio(times, name, 'numpy'):5.2f} x "
              f"numpy{verdict}")
    if "mtf_mapper_auto" in times:
        print(f"  --auto / MTF Mapper on the chart: {_ratio(times, 'auto', 'mtf_mapper_auto'):.2f} (aim 0.8); "
              f"one ROI / MTF Mapper --single-roi: {_ratio(times, 'single', 'mtf_mapper_roi'):.2f}; "
              f"--auto's imports alone / MTF Mapper on the chart: {_ratio(times, 'imports', 'mtf_mapper_auto'):.2f}")
    if "before_auto" in times:
        print("  this tree / the --against tree: " + ", ".join(
            f"{name} {_ratio(times, name, 'before_' + name):.2f}" for name in ("roi", "single", "auto")))
    print(f"  --auto found {len(res['edges'])} of 64 edges ({len(res['rejected'])} rejected); "
          f"max |MTF - truth| on [0, 0.5] c/px: {worst:.5f} (target 0.0005)")


def in_process_chart(repeat: int = 5) -> None:
    img, _ = reference_chart()
    found = edge.find_edges(img)
    t_find = _timed(lambda: edge.find_edges(img), repeat)
    t1 = _timed(lambda: edge.measure_edges(img, found, workers=1), repeat)
    t2 = _timed(lambda: edge.measure_edges(img, found, workers=2), repeat)
    n = max(len(found.edges), 1)
    print(f"\nIn process, the chart (median and best of {repeat}): find_edges {t_find[0]:.3f} s "
          f"(best {t_find[1]:.3f}); measure_edges {t1[0]:.3f} s (best {t1[1]:.3f}) on one process, "
          f"{t2[0]:.3f} s (best {t2[1]:.3f}) on two; {1e3 * t1[1] / n:.1f} ms per edge at best")


def _err(m, sigma):
    sel = m.frequency <= 0.5
    return float(np.max(np.abs(m.mtf - targets.edge_mtf(m.frequency, sigma=sigma))[sel]))


def table(size: int = 128) -> None:
    print(f"Noise-free 16-bit edges, {size} x {size} px, offset 0.27 px: max |error| on [0, 0.5] cy/px "
          "(method: s = spline, d = degenerate phases)\n")
    print("| edge angle (deg) | " + " | ".join(f"sigma {s:g}" for s in SIGMAS) + " | oversampling |")
    print("|---|" + "---|" * (len(SIGMAS) + 1))
    worst = {}
    for a in ANGLES:
        cells = []
        for s in SIGMAS:
            m = edge.measure(targets.edge(size, normal=a, sigma=s, offset=0.27, dtype=np.uint16))
            e = _err(m, s)
            worst[a] = max(worst.get(a, 0.0), e)
            cells.append(f"{e:.5f} {m.method[0]}")
        print(f"| {a:.4g} | " + " | ".join(cells) + f" | {m.oversampling:.1f} |")
    gen = max(v for a, v in worst.items() if 2 <= a <= 43 and abs(a - 26.565) > 0.01)
    crit = max(worst[45], worst[26.565051177077990])
    print(f"\nworst over 2..43 deg (generic): {gen:.5f} (floor 0.005); at 45 and 26.57 deg: {crit:.5f} (floor 0.01)\n")
    print(f"With additive noise of 1 % of the contrast ({len(NOISE_SEEDS)} seeds each), {size} x {size} px: "
          "max |error| over the seeds\n")
    angles = [2, 5, 10, 20, 30, 43, 45]
    print("| edge angle (deg) | " + " | ".join(f"sigma {s:g}" for s in SIGMAS) + " |")
    print("|---|" + "---|" * len(SIGMAS))
    wn = 0.0
    for a in angles:
        cells = []
        for s in SIGMAS:
            e = 0.0
            for seed in NOISE_SEEDS:
                rng = np.random.default_rng(1000 * seed + int(10 * a) + int(100 * s))
                img = targets.edge(size, normal=a, sigma=s, offset=0.27) + rng.normal(0, 0.008, (size, size))
                e = max(e, _err(edge.measure(img), s))
            wn = max(wn, e)
            cells.append(f"{e:.4f}")
        print(f"| {a:g} | " + " | ".join(cells) + " |")
    print(f"\nworst with noise: {wn:.4f} (floor 0.02)")


def binned_reference(img, normal_deg, *, oversample=4):
    """A 4x-binning estimate in the manner of ISO 12233 e-SFR, for comparison only.

    Uses the known edge normal (so that only the ESF/LSF processing differs):
    projected distances binned at 1/4 pixel, empty bins filled by linear
    interpolation, central-difference derivative, Hamming window centred on
    the LSF peak, DFT, divided by the central difference's response.
    """
    H, W = img.shape
    yy, xx = np.mgrid[0:H, 0:W]
    n = np.array([math.cos(math.radians(normal_deg)), math.sin(math.radians(normal_deg))])
    d = (xx - 0.5 * (W - 1)) * n[0] + (yy - 0.5 * (H - 1)) * n[1]
    dx = 1.0 / oversample
    k = np.floor(d / dx).astype(int)
    k -= k.min()
    cnt = np.bincount(k.ravel())
    esf = np.bincount(k.ravel(), weights=img.ravel().astype(float)) / np.maximum(cnt, 1)
    idx = np.arange(esf.size)
    esf = np.interp(idx, idx[cnt > 0], esf[cnt > 0])
    lsf = np.zeros_like(esf)
    lsf[1:-1] = 0.5 * (esf[2:] - esf[:-2])
    c = int(np.argmax(np.abs(lsf)))
    L = esf.size
    win = 0.54 + 0.46 * np.cos(2 * np.pi * (idx - c) / L)
    f = np.fft.rfftfreq(L, d=dx)
    mtf = np.abs(np.fft.rfft(lsf * win))
    mtf = mtf / mtf[0] / np.maximum(np.abs(np.sinc(2 * f * dx)), 1e-12)
    return f, mtf, int(np.sum(cnt == 0))


def comparison(size: int = 128) -> None:
    print(f"\nThe same edges ({size} x {size} px) through a 4x-binning reference (ISO 12233 style, known "
          "normal; max |error| on [0, 0.5] cy/px over sigma 0.5..1.5, empty 1/4-px bins):\n")
    print("| edge angle (deg) | 4x binning | empty bins | edge.measure |")
    print("|---|---|---|---|")
    for a in (2, 5, 10, 26.565051177077990, 30, 43, 45):
        eb = em = 0.0
        empty = 0
        for s in SIGMAS:
            img = targets.edge(size, normal=a, sigma=s, offset=0.27, dtype=np.uint16).astype(float)
            f, m, empty = binned_reference(img, a)
            sel = f <= 0.5
            eb = max(eb, float(np.max(np.abs(m - targets.edge_mtf(f, sigma=s))[sel])))
            em = max(em, _err(edge.measure(img), s))
        print(f"| {a:.4g} | {eb:.4f} | {empty} | {em:.5f} |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--table", action="store_true", help="print the accuracy table (markdown)")
    ap.add_argument("--size", type=int, default=128, help="edge image side for --table (default 128)")
    ap.add_argument("--repeat", type=int, default=51, help="timing repetitions (default 51)")
    ap.add_argument("--whole-process", dest="whole", action="store_true",
                    help="only the whole-process figures (paired rounds, and MTF Mapper's with MTF_MAPPER_BIN)")
    ap.add_argument("--against", metavar="TREE",
                    help="with the whole-process figures: a source tree (e.g. a git worktree of another commit) "
                    "whose edge-mtf runs in the same rounds, and the ratios of this tree's times to its")
    a = ap.parse_args()
    if a.whole:
        whole_process(against=a.against)
    elif a.table:
        table(a.size)
        comparison(a.size)
    else:
        speed(a.repeat)
        in_process_chart()
        whole_process(against=a.against)


if __name__ == "__main__":
    main()
