"""Speed and memory of `pushbroom.simulate` on general lattices, against one FFT pair.

What it measures: the time and peak memory of ``pushbroom.simulate`` on an
N x N float32 image, for a sensor whose lattice does not line up with the
pixel grid (the general case), in each mode (guard filter on / off, boundary
periodic / reflect, and, guard off, the charge alone with ``restored=False``).

How:

- every case runs in a fresh child process, so its peak RSS is its own;
- before the RSS baseline the child warms the libraries on a tiny image with
  the same lattice and mode (and one FFT pair), so that one-off set-up
  (imports, plans, thread pools) is not counted;
- time: the case's best time over the best time of one ``scipy.fft.rfft2`` +
  ``irfft2`` pair of the same float32 image with ``workers=-1``, timed in the
  same child, interleaved with the case (three pairs per case run), so both
  see the same machine load (column "x pair"); the result is freed between
  runs;
- memory: (peak RSS after the case's first run - RSS after imports and
  warm-up) / input bytes (column "mem/input"; the input itself counts as 1);
- after that first run, and before the timed runs, the child asks glibc to
  keep freed memory in the process (``mallopt``: no trimming, no mmap), so
  that the timed runs measure the computation and not the operating
  system's page faults.  On some virtual machines memory handed back is
  returned to the host within a second or two, and touching it again then
  costs about 10 ms per MB (64 MB: 0.6 s, more than a whole 4096^2 run);
  ``--no-retain`` times without it.

Each ratio is printed beside its floor (the project's targets, `FLOORS`); a
ratio that misses its floor is marked with ``!``.  The machine may be busy
with other work, and figures taken under load move: the load average is
printed before and after each size.  On a machine whose speed moves within
seconds, a child's own pairs can all land in a slow spell and flatter its
ratio; the run therefore ends with a second table against the best pair of
the whole run at that size (column "x run pair"), the stricter figure, and
the median over the repetitions of each case run against the three pairs
timed just before it (column "x paired"), the figure least moved by the
machine's drifts.

Usage::

    python benchmarks/bench_simulate.py                       # quick run, 1024^2, best of 3
    python benchmarks/bench_simulate.py --sizes 4096 8192 --repeat 3
    python benchmarks/bench_simulate.py --lattices 60/0 60/20 --modes on-reflect off-periodic
    python benchmarks/bench_simulate.py --pitch 4 8 16        # growth with pitch
    python benchmarks/bench_simulate.py --markdown --json rows.json
    python benchmarks/bench_simulate.py --reconstruct-table   # docs/simulator.md table

Sensors (all lengths in input pixels):

- generic: pitch c = 4, aperture a = b = 3.6, speed v = 1, integration time
  tau = 3.2, line period T = 4; lattices theta/alpha (scan angle / array
  angle, degrees) 60/0, 75/0 (array along x) and 60/20, 75/20 (rotated);
- commensurate (reference row): theta 90, alpha 0, c = a = b = 4,
  tau = T = 4: line spacing 4 px, which divides the frame.

``--pitch P`` multiplies every length of both sensors (c, a, b and the scan
per line v tau, v T) by P / 4.

The figures go into the README and docs/simulator.md.
"""

from __future__ import annotations

import argparse
import gc
import inspect
import json
import math
import os
import resource
import statistics
import subprocess
import sys
import time

# The project's targets for these cases: (time / FFT pair, peak memory / input),
# by mode and by whether the array lies along an image axis (alpha 0 or 90 deg,
# any theta) or is rotated (any other alpha).
FLOORS = {
    # mode                   along an axis   rotated
    "on-periodic":          {"axis": (3, 6),  "rotated": (3, 6)},
    "on-reflect":           {"axis": (3, 6),  "rotated": (3, 6)},
    "off-periodic":         {"axis": (6, 4),  "rotated": (12, 6)},
    "off-reflect":          {"axis": (12, 6), "rotated": (24, 8)},
    "off-periodic-charge":  {"axis": (2, 4),  "rotated": (4, 6)},
    "off-reflect-charge":   {"axis": (2, 6),  "rotated": (4, 8)},
}

# keyword arguments of `simulate` for each mode
MODES = {
    "on-periodic": {"guard": True, "boundary": "periodic"},
    "on-reflect": {"guard": True, "boundary": "reflect"},
    "off-periodic": {"guard": False, "boundary": "periodic"},
    "off-reflect": {"guard": False, "boundary": "reflect"},
    "off-periodic-charge": {"guard": False, "boundary": "periodic", "restored": False},
    "off-reflect-charge": {"guard": False, "boundary": "reflect", "restored": False},
}

# Sensor(pitch, aperture_length, aperture_width, speed, integration_time, line_period) at pitch 4
GENERIC = (4.0, 3.6, 3.6, 1.0, 3.2, 4.0)
COMMENSURATE = (4.0, 4.0, 4.0, 1.0, 4.0, 4.0)

# name: (sensor, scan angle theta, array angle alpha)
LATTICES = {
    "60/0": (GENERIC, 60.0, 0.0),
    "75/0": (GENERIC, 75.0, 0.0),
    "60/20": (GENERIC, 60.0, 20.0),
    "75/20": (GENERIC, 75.0, 20.0),
    "commensurate": (COMMENSURATE, 90.0, 0.0),
}

BASE_PITCH = 4.0


# ---------------------------------------------------------------- the cases
def make_sensor(lattice: str, pitch: float):
    """The lattice's sensor with every length scaled by pitch / 4 (the speed carries v tau, v T)."""
    from pushbroom import Sensor

    (c, a, b, v, tau, T), theta, alpha = LATTICES[lattice]
    k = pitch / BASE_PITCH
    return Sensor(c * k, a * k, b * k, v * k, tau, T, scan_angle=theta, array_angle=alpha)


def floors(lattice: str, mode: str) -> tuple[float, float]:
    """(time floor, memory floor) of a case."""
    alpha = LATTICES[lattice][2]
    along_axis = math.isclose(math.remainder(alpha, 90.0), 0.0, abs_tol=1e-9)
    return FLOORS[mode]["axis" if along_axis else "rotated"]


def simulate_has_restored() -> bool:
    """Whether the installed `simulate` takes ``restored=`` (charge-only modes need it)."""
    from pushbroom import simulate

    return "restored" in inspect.signature(simulate).parameters


# ---------------------------------------------------------------- child: one case
def _rss_peak_bytes() -> int:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024  # Linux: KiB


def _rss_now_bytes() -> int:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


def _fft_pair(image):
    import scipy.fft as sfft

    return sfft.irfft2(sfft.rfft2(image, workers=-1), s=image.shape, workers=-1)


def _timed(fn, image) -> float:
    """Seconds of one call of `fn`; its result is freed before returning."""
    t0 = time.perf_counter()
    out = fn(image)
    seconds = time.perf_counter() - t0
    del out
    gc.collect()
    return seconds


def _retain_freed_memory() -> bool:
    """Keep freed memory in this process from now on (glibc only): no heap trimming, no mmap."""
    import ctypes
    import ctypes.util

    name = ctypes.util.find_library("c")
    try:
        libc = ctypes.CDLL(name)
        mallopt = libc.mallopt
    except (OSError, AttributeError, TypeError):
        return False
    M_TRIM_THRESHOLD, M_MMAP_MAX = -1, -4          # <malloc.h>
    return bool(mallopt(M_TRIM_THRESHOLD, 2**31 - 1)) and bool(mallopt(M_MMAP_MAX, 0))


def child(lattice: str, mode: str, size: int, pitch: float, repeat: int, retain: bool = True) -> dict:
    """Time and memory of one case; runs in its own process."""
    import numpy as np

    from pushbroom import simulate

    sensor = make_sensor(lattice, pitch)
    kwargs = MODES[mode]

    def case(img):
        return simulate(img, sensor, **kwargs)

    # warm the libraries on a tiny image (same lattice and mode) so that their
    # one-off set-up (plans, thread pools, imports) is not counted as memory
    tiny_n = 64 * max(1, round(pitch / BASE_PITCH))
    tiny = np.random.default_rng(0).random((tiny_n, tiny_n), dtype=np.float32)
    _timed(case, tiny)
    _timed(_fft_pair, tiny)
    del tiny
    baseline = _rss_now_bytes()
    image = np.random.default_rng(1).random((size, size), dtype=np.float32)

    _timed(case, image)
    peak = _rss_peak_bytes()  # the case alone: the pair runs after this
    retained = _retain_freed_memory() if retain else False
    t_case, t_pair, paired = [], [], []
    for _ in range(repeat):  # interleaved: both see the same load
        # the pair is cheap: three of them per case run, so that its best is not one unlucky run
        pairs = [_timed(_fft_pair, image) for _ in range(3)]
        t_pair.extend(pairs)
        t_case.append(_timed(case, image))
        paired.append(t_case[-1] / min(pairs))      # the case against the pairs just before it
    return {
        "min": min(t_case),
        "median": statistics.median(t_case),
        "pair_min": min(t_pair),
        "ratio": min(t_case) / min(t_pair),
        "ratio_paired": statistics.median(paired),
        "peak_over_input": (peak - baseline) / image.nbytes,
        "retained": retained,
    }


# ---------------------------------------------------------------- parent: run and report
def run_case(lattice: str, mode: str, size: int, pitch: float, repeat: int,
             timeout: float | None, has_restored: bool, retain: bool = True) -> dict:
    """One row: the child's figures, or status "n/a" / "failed" with the reason."""
    time_floor, mem_floor = floors(lattice, mode)
    row = {"lattice": lattice, "theta": LATTICES[lattice][1], "alpha": LATTICES[lattice][2],
           "mode": mode, "size": size, "pitch": pitch, "repeat": repeat,
           "time_floor": time_floor, "mem_floor": mem_floor}
    if "restored" in MODES[mode] and not has_restored:
        return {**row, "status": "n/a", "reason": "simulate() has no restored= keyword"}
    cmd = [sys.executable, __file__, "--child", lattice, mode, str(size), str(pitch),
           "--repeat", str(repeat)] + ([] if retain else ["--no-retain"])
    try:
        res = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return {**row, "status": "failed", "reason": f"timed out after {timeout:g} s"}
    if res.returncode != 0:
        lines = res.stderr.strip().splitlines()
        reason = lines[-1] if lines else f"exit code {res.returncode}"
        return {**row, "status": "failed", "reason": reason}
    figures = json.loads(res.stdout.strip().splitlines()[-1])
    return {**row, "status": "ok", **figures,
            "time_ok": figures["ratio"] <= time_floor,
            "mem_ok": figures["peak_over_input"] <= mem_floor}


def mark(value: float, ok: bool) -> str:
    """A ratio with ``!`` when it misses its floor."""
    return f"{value:.2f}" + ("" if ok else "!")


COLUMNS = (("lattice", 12), ("mode", 19), ("pitch", 5), ("best s", 8), ("median s", 8),
           ("pair s", 7), ("x pair", 7), ("floor", 6), ("mem/input", 9), ("mem floor", 9))


def format_row(row: dict) -> str:
    head = [row["lattice"], row["mode"], f"{row['pitch']:g}"]
    if row["status"] == "ok":
        cells = head + [f"{row['min']:.3f}", f"{row['median']:.3f}", f"{row['pair_min']:.3f}",
                        mark(row["ratio"], row["time_ok"]), f"<= {row['time_floor']:g}",
                        mark(row["peak_over_input"], row["mem_ok"]), f"<= {row['mem_floor']:g}"]
        return " ".join(f"{c:<{w}s}" if i < 2 else f"{c:>{w}s}"
                        for i, (c, (_, w)) in enumerate(zip(cells, COLUMNS)))
    cells = " ".join(f"{c:<{w}s}" if i < 2 else f"{c:>{w}s}"
                     for i, (c, (_, w)) in enumerate(zip(head, COLUMNS)))
    return f"{cells}  {row['status']}: {row['reason']}"


def format_header() -> str:
    return " ".join(f"{n:<{w}s}" if i < 2 else f"{n:>{w}s}" for i, (n, w) in enumerate(COLUMNS))


def load_average() -> str:
    return "{:.2f} {:.2f} {:.2f}".format(*os.getloadavg())


def markdown_table(rows: list[dict], with_pitch: bool) -> str:
    """Rows lattice x mode; columns size, best s, x pair, floor, mem/input, mem floor."""
    names = ["lattice (theta/alpha)", "mode"] + (["pitch"] if with_pitch else []) + \
        ["size", "best s", "x pair", "floor", "mem/input", "mem floor"]
    out = ["| " + " | ".join(names) + " |", "|" + "|".join("---" for _ in names) + "|"]
    for row in rows:
        cells = [row["lattice"], row["mode"]] + ([f"{row['pitch']:g}"] if with_pitch else [])
        cells.append(f"{row['size']}²")
        if row["status"] == "ok":
            cells += [f"{row['min']:.3f}", mark(row["ratio"], row["time_ok"]),
                      f"≤ {row['time_floor']:g}", mark(row["peak_over_input"], row["mem_ok"]),
                      f"≤ {row['mem_floor']:g}"]
        else:
            cells += [row["status"], "", f"≤ {row['time_floor']:g}", "", f"≤ {row['mem_floor']:g}"]
        out.append("| " + " | ".join(cells) + " |")
    return "\n".join(out)


def growth_table(rows: list[dict], pitches: list[float]) -> str:
    """x pair and mem/input of each case (size, lattice, mode) at each pitch."""
    by_case: dict[tuple, dict[float, dict]] = {}
    for row in rows:
        by_case.setdefault((row["size"], row["lattice"], row["mode"]), {})[row["pitch"]] = row
    cols = [f"pitch {p:g}" for p in pitches]
    out = [f"{'size':>5s} {'lattice':12s} {'mode':19s} " + " ".join(f"{c:>18s}" for c in cols),
           f"{'':>5s} {'':12s} {'':19s} " + " ".join(f"{'x pair / mem':>18s}" for _ in cols)]
    for (size, lattice, mode), at in by_case.items():
        cells = []
        for p in pitches:
            r = at.get(p)
            if r is None or r["status"] != "ok":
                cells.append(f"{'-' if r is None else r['status']:>18s}")
            else:
                cells.append(f"{mark(r['ratio'], r['time_ok']) + ' / ' + mark(r['peak_over_input'], r['mem_ok']):>18s}")
        out.append(f"{size:>5d} {lattice:12s} {mode:19s} " + " ".join(cells))
    return "\n".join(out)


def run_all(args) -> list[dict]:
    has_restored = simulate_has_restored()
    print(f"cores: {os.cpu_count()}; best of {args.repeat}{'' if args.retain else ', --no-retain'}; ratios over their floors "
          f"('!' misses the floor); simulate restored=: {'yes' if has_restored else 'no (charge modes n/a)'}")
    rows = []
    for size in args.sizes:
        print(f"\n{size} x {size} float32; load average before: {load_average()}")
        print(format_header())
        for pitch in args.pitch:
            for lattice in args.lattices:
                for mode in args.modes:
                    row = run_case(lattice, mode, size, pitch, args.repeat, args.timeout, has_restored,
                                   retain=args.retain)
                    row["load_after_case"] = os.getloadavg()[0]
                    print(format_row(row), flush=True)
                    rows.append(row)
        print(f"load average after: {load_average()}")
    return rows


def run_pair_table(rows: list[dict]) -> str:
    """Each row's best time over the best pair of every child of its size (sets ``ratio_run_pair``)."""
    out = []
    for size in sorted({r["size"] for r in rows}):
        ok = [r for r in rows if r["size"] == size and r["status"] == "ok"]
        if not ok:
            continue
        best = min(r["pair_min"] for r in ok)
        out.append(f"{size} x {size}: the run's best pair {best:.3f} s")
        out.append(f"{'lattice':12s} {'mode':19s} {'pitch':>5s} {'best s':>8s} {'x run pair':>10s} "
                   f"{'x paired':>9s} {'floor':>6s}")
        for r in ok:
            r["run_pair_min"] = best
            r["ratio_run_pair"] = r["min"] / best
            paired = r.get("ratio_paired", float("nan"))
            out.append(f"{r['lattice']:12s} {r['mode']:19s} {r['pitch']:>5g} {r['min']:>8.3f} "
                       f"{mark(r['ratio_run_pair'], r['ratio_run_pair'] <= r['time_floor']):>10s} "
                       f"{mark(paired, paired <= r['time_floor']):>9s} "
                       f"{'<= ' + format(r['time_floor'], 'g'):>6s}")
    return "\n".join(out)


# ---------------------------------------------------------------- reconstruct table
def reconstruct_table(size: int = 192) -> None:
    """RMS error of `reconstruct` (finite block) against `restored`, by distance from the block's edge."""
    import numpy as np

    from pushbroom import Sensor, reconstruct, simulate

    img = np.random.default_rng(0).normal(size=(size, size))
    bins = [(-1, 0), (0, 1), (1, 2), (2, 4), (4, 8), (8, 16), (16, 32)]
    print(f"reconstruct, finite block, {size} x {size} periodic white noise, guard on, pitch 4 px, "
          f"line spacing 4 px; error / RMS(restored)")
    for theta in (90.0, 60.0):
        T = 4.0 / math.sin(math.radians(theta))
        s = Sensor(4.0, 4.0, 4.0, 1.0, 0.8 * T, T, scan_angle=theta)
        r = simulate(img, s, boundary="periodic")
        f = reconstruct(r.charge, r.positions, img.shape, periodic=False)
        Rinv = np.linalg.inv(r.lattice_vectors.T)
        X, Y = np.meshgrid(np.arange(size) * 1.0, np.arange(size) * 1.0)
        u = Rinv[0, 0] * (X - r.origin[0]) + Rinv[0, 1] * (Y - r.origin[1])
        v = Rinv[1, 0] * (X - r.origin[0]) + Rinv[1, 1] * (Y - r.origin[1])
        d = np.minimum.reduce([u, r.detectors - 1 - u, v, r.lines - 1 - v])
        rms = np.sqrt(np.mean(r.restored**2))
        print(f"theta = {theta:g} deg, block {r.lines} x {r.detectors}")
        for lo, hi in bins:
            m = (d >= lo) & (d < hi)
            if m.any():
                err = np.sqrt(np.mean((f - r.restored)[m] ** 2)) / rms
                print(f"  d in [{lo:3d}, {hi:3d}) samples: {int(m.sum()):6d} px, {err:.3g}")


# ---------------------------------------------------------------- command line
def parse_args(argv):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[1024], help="image sizes N (N x N float32)")
    ap.add_argument("--repeat", type=int, default=3, help="timed runs per case (best and median reported)")
    ap.add_argument("--lattices", nargs="+", default=list(LATTICES), choices=list(LATTICES),
                    metavar="THETA/ALPHA", help=f"lattices to run (default all: {' '.join(LATTICES)})")
    ap.add_argument("--modes", nargs="+", default=list(MODES), choices=list(MODES),
                    metavar="MODE", help=f"modes to run (default all: {' '.join(MODES)})")
    ap.add_argument("--pitch", type=float, nargs="+", default=[BASE_PITCH],
                    help="pitch in px; scales every length of the sensors by pitch / 4 (default 4)")
    ap.add_argument("--timeout", type=float, default=None, help="seconds per case before it counts as failed")
    ap.add_argument("--no-retain", dest="retain", action="store_false",
                    help="time without keeping freed memory in the process (see the module docstring)")
    ap.add_argument("--json", metavar="FILE", help="also write all rows as JSON to FILE")
    ap.add_argument("--markdown", action="store_true", help="also print a markdown table of all rows")
    ap.add_argument("--reconstruct-table", action="store_true",
                    help="print reconstruct's error against distance from the block's edge, then exit")
    ap.add_argument("--child", nargs=4, metavar=("LATTICE", "MODE", "SIZE", "PITCH"), help=argparse.SUPPRESS)
    return ap.parse_args(argv)


def main(argv=None) -> int:
    args = parse_args(argv)
    if args.reconstruct_table:
        reconstruct_table()
        return 0
    if args.child:
        lattice, mode, size, pitch = args.child
        print(json.dumps(child(lattice, mode, int(size), float(pitch), args.repeat, retain=args.retain)))
        return 0
    rows = run_all(args)
    print("\nagainst the run's best pair\n" + run_pair_table(rows))
    if len(args.pitch) > 1:
        print("\ngrowth with pitch\n" + growth_table(rows, args.pitch))
    if args.markdown:
        print("\n" + markdown_table(rows, with_pitch=len(args.pitch) > 1))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)
        print(f"\nrows written to {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
