"""Cost of several arrays and of moved lines in `pushbroom.simulate`, against one array.

What it measures: the best time of ``simulate`` on an N x N float32 image for
(a) a quincunx of two arrays (``arrays=((0, 0), (0.5, 0.5))``), (b) one
array with per-line offsets (``line_offsets``), (c) the same with a per-line
smear (``line_smear``, a distinct smear per line: one H per line), each over
the best time of the same sensor with one array and no offsets (the floor,
timed interleaved in the same process so both see the same machine load).

Expected: guard on, a second array adds one lattice sampling of the guard
box (ratio a little above 1); guard off, each array is one streamed run
(ratio about K, the restored image once); moved lines evaluate the series
by the NUFFT at every sample from the whole (guard off) or boxed (guard on)
spectrum; a smear per line adds one pass over the spectrum per line.

Usage::

    python benchmarks/bench_focal.py                  # 1024^2, best of 3
    python benchmarks/bench_focal.py --size 2048 --repeat 5
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from pushbroom import Sensor, jitter, simulate


def _best(fn, repeat):
    out = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return min(out)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--size", type=int, default=1024)
    p.add_argument("--repeat", type=int, default=3)
    args = p.parse_args(argv)
    n = args.size
    img = np.random.default_rng(0).random((n, n)).astype(np.float32)
    one = Sensor(4.0, 3.6, 3.6, 1.0, 3.2, 4.0, scan_angle=60.0)
    two = one.replace(arrays=((0.0, 0.0), (0.5, 0.5)))
    lines = int((n - 16) / 3.5)            # fits the frame with the offsets below
    j = jitter.sinusoidal(one, lines, amplitude=(0.7, 0.4), frequency=0.01)
    print(f"load average {os.getloadavg()[0]:.1f}; {n} x {n} float32, sensor pitch 4, theta 60, {lines} jittered lines")
    print("| guard | case | time (s) | x one array |")
    print("|---|---|---|---|")
    for guard in (True, False):
        # moved lines have no restored image: their floor is the charge alone
        cases = {
            "one array (floor)": (lambda: simulate(img, one, guard=guard), None),
            "two arrays (quincunx)": (lambda: simulate(img, two, guard=guard), "one array (floor)"),
            "one array, restored=False (floor)": (lambda: simulate(img, one, guard=guard, restored=False), None),
            "line_offsets": (lambda: simulate(img, one, guard=guard, line_offsets=j.offsets),
                             "one array, restored=False (floor)"),
            "line_offsets + line_smear": (lambda: simulate(img, one, guard=guard, line_offsets=j.offsets,
                                                           line_smear=j.smear), "one array, restored=False (floor)"),
        }
        times = {k: _best(f, args.repeat) for k, (f, _) in cases.items()}
        for k, (_, ref) in cases.items():
            ratio = 1.0 if ref is None else times[k] / times[ref]
            print(f"| {'on' if guard else 'off'} | {k} | {times[k]:.3f} | {ratio:.2f} |")
    print(f"load average {os.getloadavg()[0]:.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
