"""Speed of `pushbroom.simulate` with the Voronoi guard cell against the parallelogram.

What it measures: for an N x N float32 image and generic lattices, the best
time of ``simulate(..., guard_cell=cell)`` for both cells, guard on and off,
over the best time of one ``scipy.fft.rfft2`` + ``irfft2`` pair of the same
image (column "x pair", timed interleaved with the cases so that both see
the same machine load), and the Voronoi cell's time over the parallelogram's
(column "voronoi / parallelogram").  The guard-off Voronoi restored image
goes through the NUFFT from the whole spectrum (docs/theory.md sec. 9); the
parallelogram's through the zone fold.

Usage::

    python benchmarks/bench_guard_cell.py                  # 1024^2, best of 3
    python benchmarks/bench_guard_cell.py --sizes 2048 --repeat 2

Sensors (lengths in input pixels): pitch 4, apertures 3.6, integration 0.8
of the line period, line spacing 3.46 px; lattices theta/alpha 60/0 (array
along x) and 60/20 (rotated array).
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
import scipy.fft as sfft

from pushbroom import Sensor, simulate

LATTICES = ((60.0, 0.0), (60.0, 20.0))


def _sensor(theta: float, alpha: float) -> Sensor:
    return Sensor.from_fill_factors(4.0, fill_factor=0.9, duty_cycle=0.8, line_spacing=3.46, scan_angle=theta,
                                    array_angle=alpha)


def _best(fn, repeat: int) -> float:
    best = float("inf")
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", type=int, nargs="+", default=[1024])
    p.add_argument("--repeat", type=int, default=3)
    args = p.parse_args(argv)
    print(f"load average {os.getloadavg()[0]:.2f}")
    print("| N | theta/alpha | guard | parallelogram: s (x pair) | voronoi: s (x pair) | voronoi / parallelogram |")
    print("|---|---|---|---|---|---|")
    for n in args.sizes:
        img = np.random.default_rng(0).normal(size=(n, n)).astype(np.float32)

        def pair():
            sfft.irfft2(sfft.rfft2(img, workers=-1), s=img.shape, workers=-1)

        for theta, alpha in LATTICES:
            s = _sensor(theta, alpha)
            for guard in (True, False):
                simulate(img[:64, :64], s, guard=guard, guard_cell="voronoi")     # warm-up
                times, floors = {}, []
                for cell in ("parallelogram", "voronoi"):
                    floors.append(_best(pair, args.repeat))
                    times[cell] = _best(lambda: simulate(img, s, guard=guard, guard_cell=cell), args.repeat)
                floor = min(floors)
                tp, tv = times["parallelogram"], times["voronoi"]
                print(f"| {n} | {theta:g}/{alpha:g} | {'on' if guard else 'off'} | {tp:.3f} ({tp / floor:.1f}) | "
                      f"{tv:.3f} ({tv / floor:.1f}) | {tv / tp:.2f} |")
    print(f"load average {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
