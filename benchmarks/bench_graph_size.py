"""Size of the dask graphs that `pushbroom.scale` sends to a cluster, per kind of input.

For a float32 scene written to a temporary folder as an ``.npy`` file, a zarr
store (chunks of 1024 x 1024) and a tiled GeoTIFF (256 x 256 tiles, written
with rasterio), and for the same array passed in memory, prints the pickled
size of the graph of the input array (`open_chunked`) and of the charge
(`simulate_chunked(...).charge`, guard on and off). Two measures each:

* ``cloudpickle``: ``len(cloudpickle.dumps(dict(arr.__dask_graph__())))``;
* ``sent``: what `distributed.Client.compute` serializes and compares with
  ``distributed.admin.large-graph-warning-threshold`` (10 MB by default) to
  warn "Sending large graph" (the optimized expression, as the client builds
  it).

Nothing is computed, so no cluster is started; it runs in a few seconds.

Usage::

    python benchmarks/bench_graph_size.py               # 4096 x 4096
    python benchmarks/bench_graph_size.py --size 8192   # another side
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from pushbroom import Sensor

#: A generic sensor (no lattice vector along an image axis, no round numbers).
SENSOR = Sensor(pitch=4.3, aperture_length=3.9, aperture_width=3.7, scan_speed=1.1, integration_time=3.1,
                line_period=3.9, scan_angle=63.0, array_angle=11.0)


def pickled(arr) -> int:
    import cloudpickle

    return len(cloudpickle.dumps(dict(arr.__dask_graph__())))


def sent(arr) -> int:
    """The size `distributed.Client.compute` measures before its large-graph warning."""
    from dask._expr import FinalizeCompute
    from dask.base import collections_to_expr
    from distributed.protocol import serialize, to_serialize
    from distributed.utils import nbytes

    expr = FinalizeCompute(collections_to_expr([arr], True)).optimize()
    header, frames = serialize(to_serialize(expr), on_error="raise")
    return sum(map(nbytes, [header] + frames))


def kib(n: int) -> str:
    return f"{n / 1024:.1f} KiB" if n < 1 << 20 else f"{n / (1 << 20):.2f} MiB"


def write_inputs(folder: Path, data: np.ndarray) -> dict:
    import rasterio
    import zarr
    from rasterio.transform import Affine

    H, W = data.shape
    np.save(folder / "scene.npy", data)
    z = zarr.create_array(str(folder / "scene.zarr"), shape=data.shape, chunks=(1024, 1024), dtype=data.dtype)
    z[...] = data
    with rasterio.open(folder / "scene.tif", "w", driver="GTiff", width=W, height=H, count=1,
                       dtype=data.dtype.name, tiled=True, blockxsize=256, blockysize=256, crs="EPSG:32631",
                       transform=Affine(0.5, 0.0, 500000.0, 0.0, -0.5, 4000000.0)) as ds:
        ds.write(data, 1)
    return {"npy": folder / "scene.npy", "zarr": folder / "scene.zarr", "GeoTIFF (tiled)": folder / "scene.tif",
            "ndarray (in memory)": data}


def main(argv=None) -> None:
    from pushbroom.scale import open_chunked, simulate_chunked

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=4096, help="side of the square float32 scene (default 4096)")
    args = ap.parse_args(argv)
    n = args.size
    t0 = time.perf_counter()
    data = np.random.default_rng(0).random((n, n), dtype=np.float32)
    print(f"{n} x {n} float32 ({kib(data.nbytes)}); graph sizes, cloudpickle / sent (distributed)")
    print("| input | input array | charge, guard on | charge, guard off |")
    print("|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for kind, source in write_inputs(Path(tmp), data).items():
            cells = []
            for arr in (open_chunked(source),
                        simulate_chunked(source, SENSOR, guard=True).charge,
                        simulate_chunked(source, SENSOR, guard=False).charge):
                cells.append(f"{kib(pickled(arr))} / {kib(sent(arr))}")
            print(f"| {kind} | " + " | ".join(cells) + " |")
    print(f"({time.perf_counter() - t0:.1f} s)")


if __name__ == "__main__":
    main()
