"""pushbroom.scale on a dask.distributed cluster: the workers read the inputs.

An .npy file, a zarr store and a tiled GeoTIFF are simulated on a
`distributed.LocalCluster` of two worker processes. The graph sent to the
cluster holds readers (paths, headers, chunk layouts), not pixels: each worker
opens the file and reads its own chunks. Checked: the charge equals the
in-memory `pushbroom.simulate`, the pickled graph of the input array stays
under `GRAPH_LIMIT` while the data is several times larger, and no "Sending
large graph" warning is raised with distributed's threshold lowered to that
limit (the suite runs with filterwarnings = error, so the warning would fail
the test).
"""

from __future__ import annotations

import numpy as np
import pytest

import dask

from pushbroom import Sensor
from pushbroom.scale import open_chunked, simulate_chunked
from pushbroom.simulator import simulate

distributed = pytest.importorskip("distributed")

#: float64 input, chunked on the cluster vs in memory: both paths are exact
#: up to float64 rounding (measured here, largest error over the charge's
#: largest value: 5e-15 with the guard, 4e-13 without it, the rotated array's
#: NUFFT running at eps 1e-12; tests/test_scale.py finds the same), so 1e-9 is
#: plenty and still catches a wrong or misplaced chunk (errors of 1e-2 and more).
F64_RTOL = 1e-9
#: float32 input (the GeoTIFF): both paths compute in complex64, whose
#: rounding (~1e-7 relative) accumulates differently in the chunked order of
#: transforms (measured 4e-7); tests/test_scale.py bounds it by 1e-5 too.
F32_RTOL = 1e-5
#: Pickled graph of an input array: the readers hold a path, a header and the
#: chunk layout (measured ~0.5 KiB for .npy and GeoTIFF, ~2 KiB for zarr),
#: well under 64 KiB, while the data (`SHAPE`) is 196 KB as float32 and 393 KB
#: as float64: a graph carrying the pixels is over the limit.
GRAPH_LIMIT = 64 << 10

#: Input frame: ~200-400 KB of data in 64 x 64 chunks (a 4 x 3 grid).
SHAPE = (256, 192)

#: A generic sensor: oblique scan, rotated array, no round numbers.
SENSOR = Sensor(pitch=4.3, aperture_length=3.9, aperture_width=3.7, scan_speed=1.1, integration_time=3.1,
                line_period=3.9, scan_angle=63.0, array_angle=11.0)


@pytest.fixture(scope="module")
def client():
    # one cluster for the module (it starts in a few seconds); no HTTP server
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, memory_limit="1GiB",
                                  dashboard_address=None, silence_logs=50) as cluster, \
            distributed.Client(cluster) as c:
        yield c


@pytest.fixture(scope="module")
def scene():
    return np.random.default_rng(21).random(SHAPE)


def _write(kind, folder, scene):
    """Store `scene` as `kind` in `folder`: (path, the array as stored)."""
    if kind == "npy":
        np.save(folder / "scene.npy", scene)
        return folder / "scene.npy", scene
    if kind == "zarr":
        import zarr

        zarr.create_array(str(folder / "scene.zarr"), shape=scene.shape, chunks=(64, 64), dtype="f8")[...] = scene
        return folder / "scene.zarr", scene
    import rasterio
    from rasterio.transform import Affine

    data = scene.astype(np.float32)
    with rasterio.open(folder / "scene.tif", "w", driver="GTiff", width=SHAPE[1], height=SHAPE[0], count=1,
                       dtype="float32", tiled=True, blockxsize=64, blockysize=64, crs="EPSG:32631",
                       transform=Affine(0.5, 0.0, 500000.0, 0.0, -0.5, 4000000.0)) as ds:
        ds.write(data, 1)
    return folder / "scene.tif", data


def _graph_bytes(arr) -> int:
    import cloudpickle

    return len(cloudpickle.dumps(dict(arr.__dask_graph__())))


@pytest.mark.parametrize("kind", ["npy", "zarr", "tiff"])
def test_input_graph_holds_no_pixels(kind, tmp_path, scene):
    path, data = _write(kind, tmp_path, scene)
    assert data.nbytes >= 3 * GRAPH_LIMIT  # the data would not fit under the limit
    assert _graph_bytes(open_chunked(data)) > GRAPH_LIMIT  # the measure sees embedded pixels
    arr = open_chunked(path)
    assert _graph_bytes(arr) < GRAPH_LIMIT
    assert _graph_bytes(open_chunked(path, chunks=64)) < GRAPH_LIMIT
    # the same file, the same name (dask reuses results); the values are the file's
    assert open_chunked(path).name == arr.name
    np.testing.assert_array_equal(arr.compute(scheduler="sync"), data)


@pytest.mark.parametrize("kind, guard", [("npy", True), ("zarr", True), ("tiff", True), ("npy", False)])
def test_cluster_charge_equals_in_memory(kind, guard, client, tmp_path, scene):
    path, data = _write(kind, tmp_path, scene)
    r = simulate_chunked(path, SENSOR, chunks=64, guard=guard)
    # with the threshold at GRAPH_LIMIT a graph carrying the pixels would warn
    # "Sending large graph" (an error in this suite)
    with dask.config.set({"distributed.admin.large-graph-warning-threshold": GRAPH_LIMIT}):
        got = r.charge.compute(scheduler=client)
    ref = simulate(data, SENSOR, guard=guard).charge
    rtol = F32_RTOL if data.dtype == np.float32 else F64_RTOL
    assert got.dtype == ref.dtype and got.shape == ref.shape
    np.testing.assert_allclose(got, ref, rtol=0, atol=rtol * np.abs(ref).max())
