"""Peak memory of `pushbroom.simulate` against the estimate its memory guard uses.

    python benchmarks/bench_memory_estimate.py                       # 1024^2, array along x and rotated
    python benchmarks/bench_memory_estimate.py --sizes 2048 --angles 0

For each guard / boundary / restored combination the run is made once to
warm the caches, then again under `tracemalloc`: the peak of numpy's
allocations plus the input, over the input's bytes, is printed beside
`pushbroom._shared.memory.simulate_bytes` over the same bytes (the table
`_SIMULATE_PEAK` and the capped buffers). tracemalloc does not see the NUFFT library's
own buffers (rotated arrays, guard off): docs/simulator.md's resident-memory
figures cover those. Generic sensor: pitch 4, a = b = 3.6, v = 1, tau = 3.2,
T = 4 input pixels, scan 60 deg (line spacing 3.464 px).
"""

from __future__ import annotations

import argparse
import itertools
import tracemalloc

import numpy as np

import pushbroom
from pushbroom._shared import memory as _memory


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[1024])
    ap.add_argument("--angles", type=float, nargs="+", default=[0.0, 20.0], help="array angles, degrees")
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    print("| size | array | guard | boundary | restored | peak / input | estimate / input |")
    print("|---|---|---|---|---|---|---|")
    for size, angle in itertools.product(args.sizes, args.angles):
        sensor = pushbroom.Sensor(4.0, 3.6, 3.6, 1.0, 3.2, 4.0, scan_angle=60.0, array_angle=angle)
        img = rng.random((size, size + 37)).astype(np.float32)  # a width that divides nothing
        for guard, boundary, restored in itertools.product((True, False), ("periodic", "reflect"), (True, False)):
            options = dict(guard=guard, boundary=boundary, restored=restored)
            pushbroom.simulate(img, sensor, **options)
            tracemalloc.start()
            try:
                pushbroom.simulate(img, sensor, **options)
                peak = tracemalloc.get_traced_memory()[1] + img.nbytes
            finally:
                tracemalloc.stop()
            est = _memory.simulate_bytes(img.shape, img.dtype, rotated=angle % 90 != 0, **options)
            print(f"| {size} | {angle:g} deg | {'on' if guard else 'off'} | {boundary} | {restored} | "
                  f"{peak / img.nbytes:.2f} | {est / img.nbytes:.2f} |")


if __name__ == "__main__":
    main()
