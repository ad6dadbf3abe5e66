"""Quick-look of a chunked store: time against one read of the store, and peak memory.

    python benchmarks/bench_quicklook.py [--rows 32768] [--cols 8192]

Writes a float32 zarr array of ROWS x COLS (blocks of 512 rows) into a
temporary folder, then, each in a fresh process so that the peak resident
memory is the step's own:

- the floor: one pass over the store (`dask.array.from_zarr(...).sum()`);
- `pushbroom.quicklook.write_quicklook` of the same store (block means chunk
  by chunk, the stretch, the sRGB PNG).

Prints both times, their ratio and both peaks. The quick-look holds only the
reduced picture (at most 2048 pixels a side), so its peak follows the
picture, not the store.
"""

from __future__ import annotations

import argparse
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def _write(path, rows, cols):
    import zarr

    z = zarr.create_array(str(path), shape=(rows, cols), chunks=(512, cols), dtype="f4")
    rng = np.random.default_rng(0)
    for i in range(0, rows, 512):
        z[i:i + 512] = rng.random((min(512, rows - i), cols), dtype=np.float32)


def _step(kind, path):
    import dask.array as da

    arr = da.from_zarr(str(path))
    t = time.perf_counter()
    if kind == "floor":
        float(arr.sum().compute())
    else:
        from pushbroom.quicklook import write_quicklook

        write_quicklook(Path(path).with_suffix(".png"), arr, overwrite=True)
    t = time.perf_counter() - t
    print(f"{t} {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--rows", type=int, default=32768)
    ap.add_argument("--cols", type=int, default=8192)
    ap.add_argument("--step", choices=("floor", "quicklook"))
    ap.add_argument("--path")
    args = ap.parse_args()
    if args.step:
        _step(args.step, args.path)
        return
    tmp = Path(tempfile.mkdtemp())
    try:
        store = tmp / "image.zarr"
        _write(store, args.rows, args.cols)
        out = {}
        for kind in ("floor", "quicklook"):
            run = subprocess.run([sys.executable, __file__, "--step", kind, "--path", str(store)],
                                 check=True, capture_output=True, text=True)
            out[kind] = [float(v) for v in run.stdout.split()]
        mb = args.rows * args.cols * 4 / 2**20
        print(f"store {args.rows} x {args.cols} float32 ({mb:.0f} MB)")
        print(f"floor (one read):  {out['floor'][0]:.2f} s, peak {out['floor'][1]:.0f} MB")
        print(f"quick-look:        {out['quicklook'][0]:.2f} s, peak {out['quicklook'][1]:.0f} MB")
        print(f"ratio:             {out['quicklook'][0] / out['floor'][0]:.2f}x the read")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
