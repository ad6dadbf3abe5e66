"""The out-of-core simulator (pushbroom.scale) against the in-memory one.

Both with and without the guard filter the chunked path is exact: it must
agree with `pushbroom.simulate` to rounding.
"""

from __future__ import annotations

from pathlib import Path

import dask
import dask.array as da
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pushbroom.scale import (
    band_spectrum,
    compute,
    open_chunked,
    simulate_chunked,
)
from pushbroom.simulator import simulate

from pushbroom import Sensor, scale
from pushbroom.simulation._engine import fourier as fr

#: Guard on, float64: the required bound for out-of-core vs in-memory
#: (measured: ~1e-14, both paths are exact up to rounding).
EXACT_RTOL = 1e-6
#: float32 input: both paths carry complex64 rounding of ~1e-7 relative
#: (chirp-z in single precision); their difference stays below this.
EXACT_RTOL_F32 = 1e-5
#: Guard off, chunked vs in-memory (`pushbroom.simulate(..., guard=False)`):
#: the same stages in another order of FFTs (row and column transforms
#: split by a transpose), so only rounding differs: measured ~3e-7 for
#: float32 (complex64) and ~1e-15 (aligned) to ~1e-12 (rotated: the NUFFT at
#: eps 1e-12) for float64. 1e-4 leaves room and still catches any
#: misplaced zone or coefficient (those give 1e-2 and more).
GUARD_OFF_RTOL = 1e-4
#: Band spectrum vs numpy/half_spectrum in float64: FFT rounding, ~1e-14.
SPECTRUM_RTOL = 1e-12

SAMPLE_SENSOR = Path(__file__).resolve().parent.parent / "samples" / "sensor.toml"

SENSORS = {
    "oblique": Sensor(4.0, 3.6, 3.6, 1.0, 3.2, 4.0, scan_angle=60.0),
    "rotated": Sensor(4.0, 3.6, 3.0, 1.0, 3.0, 4.0, scan_angle=120.0, array_angle=20.0),
    "classic": Sensor(3.0, 3.0, 3.0, 1.0, 3.0, 3.0),
}


def rel_rms(a, b):
    """RMS of a - b over the RMS of b about its mean."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    return float(np.sqrt(np.mean((a - b) ** 2) / np.mean((b - b.mean()) ** 2)))


@pytest.fixture(scope="module")
def noise():
    return np.random.default_rng(6).normal(size=(256, 256))


# --------------------------------------------------------------------------- band spectrum

@pytest.mark.parametrize("boundary", ["periodic", "reflect"])
@pytest.mark.parametrize("shape", [(96, 80), (75, 61)])
def test_band_spectrum_is_the_dft_of_the_frame_on_the_box(boundary, shape):
    img = np.random.default_rng(1).normal(size=shape)
    box = fr.IndexBox(-13, 27, 0, 17)
    got = band_spectrum(da.from_array(img, chunks=(32, 20)), box=box, boundary=boundary).compute()
    ref = fr.half_spectrum(img, boundary=boundary, box=box).coeffs
    np.testing.assert_allclose(got, ref, rtol=0, atol=SPECTRUM_RTOL * np.abs(ref).max())


@settings(max_examples=25, deadline=None)
@given(
    H=st.integers(4, 40), W=st.integers(4, 40), rows=st.integers(1, 40),
    K=st.integers(0, 12), nx=st.integers(1, 12), boundary=st.sampled_from(["periodic", "reflect"]),
    f32=st.booleans(),
)
def test_band_spectrum_does_not_depend_on_the_row_blocks(H, W, rows, K, nx, boundary, f32):
    img = np.random.default_rng(H * 41 + W).normal(size=(H, W)).astype(np.float32 if f32 else np.float64)
    box = fr.IndexBox(-K, 2 * K + 1, 0, nx)
    got = band_spectrum(da.from_array(img, chunks=(rows, W)), box=box, boundary=boundary).compute()
    ref = fr.half_spectrum(img, boundary=boundary, box=box).coeffs
    assert got.shape == ref.shape and got.dtype == ref.dtype
    tol = (EXACT_RTOL_F32 if f32 else SPECTRUM_RTOL) * max(1.0, float(np.abs(ref).max()))
    np.testing.assert_allclose(got, ref, rtol=0, atol=tol)


def test_band_spectrum_matches_numpy_fft_directly():
    img = np.random.default_rng(2).normal(size=(48, 40))
    box = fr.IndexBox(-5, 11, 2, 6)
    got = band_spectrum(img, box=box).compute()
    F = np.fft.fft2(img)
    ky = np.arange(-5, 6) % 48
    kx = np.arange(2, 8)
    # half-plane weights: 2 off the kx = 0 column, 1/(H W) of the inverse DFT
    ref = 2.0 * F[np.ix_(ky, kx)] / img.size
    np.testing.assert_allclose(got, ref, rtol=0, atol=SPECTRUM_RTOL * np.abs(ref).max())


def test_band_spectrum_reflect_needs_a_symmetric_box():
    with pytest.raises(ValueError, match="symmetric in ky"):
        band_spectrum(np.zeros((16, 16)), box=fr.IndexBox(-2, 3, 0, 3), boundary="reflect")


def test_band_spectrum_rejects_a_3d_image():
    with pytest.raises(ValueError, match=r"\(H, W\) for band_spectrum"):
        band_spectrum(np.zeros((8, 8, 2)), box=fr.IndexBox(-1, 3, 0, 2))


# --------------------------------------------------------------------------- guard on: exact

@pytest.mark.parametrize("boundary", ["periodic", "reflect"])
@pytest.mark.parametrize("name", list(SENSORS))
def test_guarded_chunked_equals_in_memory(noise, name, boundary):
    s = SENSORS[name]
    ref = simulate(noise, s, boundary=boundary)
    r = simulate_chunked(da.from_array(noise, chunks=64), s, boundary=boundary, chunks=64)
    assert r.charge.shape == ref.charge.shape and r.restored.shape == noise.shape
    assert len(r.restored.chunks[0]) == 4  # really processed by row blocks
    got = r.compute()
    assert rel_rms(got.charge, ref.charge) <= EXACT_RTOL
    assert rel_rms(got.restored, ref.restored) <= EXACT_RTOL
    np.testing.assert_array_equal(got.positions, ref.positions)
    np.testing.assert_array_equal(got.origin, ref.origin)


def test_guarded_float32_stays_float32_and_agrees(noise):
    s = SENSORS["oblique"]
    img = noise.astype(np.float32)
    ref = simulate(img, s)
    r = simulate_chunked(img, s, chunks=64)
    assert r.charge.dtype == np.float32 and r.restored.dtype == np.float32
    got = r.compute()
    assert got.charge.dtype == np.float32
    assert rel_rms(got.charge, ref.charge) <= EXACT_RTOL_F32
    assert rel_rms(got.restored, ref.restored) <= EXACT_RTOL_F32


def test_guarded_bands_and_explicit_block(noise):
    s = SENSORS["rotated"]
    img = np.stack([noise, noise[::-1] * 2.0], axis=-1)
    kw = dict(boundary="periodic", lines=9, detectors=7, origin=(3.0, 5.5))
    ref = simulate(img, s, **kw)
    got = simulate_chunked(img, s, chunks=100, **kw).compute()
    assert got.charge.shape == (9, 7, 2) and got.restored.shape == (256, 256, 2)
    assert rel_rms(got.charge, ref.charge) <= EXACT_RTOL
    assert rel_rms(got.restored, ref.restored) <= EXACT_RTOL


def test_flat_field_gives_its_level():
    s = SENSORS["oblique"]
    r = simulate_chunked(np.full((64, 96), 3.5), s, chunks=16).compute()
    np.testing.assert_allclose(r.charge, 3.5, rtol=1e-12)
    np.testing.assert_allclose(r.restored, 3.5, rtol=1e-12)


def test_integer_input_becomes_float64():
    img = (np.arange(64 * 64) % 7).reshape(64, 64).astype(np.uint8)
    r = simulate_chunked(img, SENSORS["classic"], chunks=16)
    assert r.charge.dtype == np.float64
    ref = simulate(img, SENSORS["classic"])
    assert rel_rms(r.charge.compute(), ref.charge) <= EXACT_RTOL


# --------------------------------------------------------------------------- guard off: exact

_S60 = np.sin(np.radians(60.0))
OFF_SENSORS = {
    # a lattice vector along x, nothing commensurate with the frame
    "aligned": Sensor(2.7, 2.2, 1.9, 1.0, 2.5, 3.3 / _S60, scan_angle=60.0, array_angle=0.0),
    # no lattice vector along an axis: NUFFT charge, low-rank fold
    "rotated": Sensor(2.7, 2.2, 1.9, 1.0, 2.5, 3.3 / _S60, scan_angle=60.0, array_angle=20.0),
    # photosites of one input pixel (the tiles' worst case)
    "one-pixel": Sensor(2.7, 1.0, 1.0, 1.0, 2.5, 3.3 / _S60, scan_angle=60.0, array_angle=0.0),
    # r1 along y: the fold's axis is y, the stages swap
    "along-y": Sensor(2.7, 2.2, 1.9, 1.0, 2.5, 3.3, scan_angle=90.0, array_angle=90.0),
}


@pytest.fixture(scope="module")
def noise_70x83():
    return np.random.default_rng(11).normal(size=(70, 83))


@pytest.mark.parametrize("name", list(OFF_SENSORS))
@pytest.mark.parametrize("boundary", ["periodic", "reflect"])
@pytest.mark.parametrize("f32", [False, True], ids=["float64", "float32"])
@pytest.mark.parametrize("want_restored", [True, False], ids=["restored", "charge-only"])
def test_unguarded_chunked_equals_in_memory(noise_70x83, name, boundary, f32, want_restored):
    s = OFF_SENSORS[name]
    img = noise_70x83.astype(np.float32) if f32 else noise_70x83
    ref = simulate(img, s, boundary=boundary, guard=False, restored=want_restored)
    r = simulate_chunked(img, s, boundary=boundary, guard=False, chunks=(16, 24), restored=want_restored)
    assert r.band is None and "exact" in r.metadata()["method"]
    got = r.compute(scheduler="threads")
    dt = np.float32 if f32 else np.float64
    assert got.charge.dtype == dt and got.charge.shape == ref.charge.shape
    assert rel_rms(got.charge, ref.charge) <= GUARD_OFF_RTOL
    np.testing.assert_array_equal(got.positions, ref.positions)
    if want_restored:
        assert got.restored.dtype == dt and got.restored.shape == img.shape
        assert rel_rms(got.restored, ref.restored) <= GUARD_OFF_RTOL
    else:
        assert got.restored is None


def _count_calls(monkeypatch, names):
    """Spies on functions of the chunked guard-off graph: ``{name: calls}`` (threads share the counts)."""
    import functools
    import threading

    from pushbroom.simulation import _chunked_off

    counts, lock = dict.fromkeys(names, 0), threading.Lock()

    def spy(name, fn):
        @functools.wraps(fn)           # dask names the tasks after it
        def call(*args, **kwargs):
            with lock:
                counts[name] += 1
            return fn(*args, **kwargs)
        return call

    for name in names:
        monkeypatch.setattr(_chunked_off, name, spy(name, getattr(_chunked_off, name)))
    return counts


def _graph_tasks(r, prefix):
    """Distinct tasks of the charge's and restored image's graphs whose key starts with `prefix`."""
    keys = set(r.charge.__dask_graph__()) | set(r.restored.__dask_graph__())
    return {k for k in keys if (k[0] if isinstance(k, tuple) else k).startswith(prefix)}


@pytest.mark.parametrize("boundary", ["periodic", "reflect"])
@pytest.mark.parametrize("f32", [False, True], ids=["chirp-z", "fold-buffers"])
def test_unguarded_slabs_run_once_for_charge_and_restored_image(monkeypatch, noise_70x83, f32, boundary):
    # the charge and the restored image share the slabs' work: one compute runs each slab once
    img = noise_70x83.astype(np.float32) if f32 else noise_70x83
    counts = _count_calls(monkeypatch, ["_off_slab", "_off_charge_rows", "_off_sample_rows"])
    r = simulate_chunked(img, OFF_SENSORS["aligned"], guard=False, boundary=boundary, chunks=(16, 24))
    slabs = len(_graph_tasks(r, "_off_slab"))
    lines = 83 // 2 + 1 if boundary == "periodic" else 83     # kx 0 .. 41 (rfft) or 0 .. 82 (DCT)
    assert slabs == -(-lines // 24)                            # in slabs of 24 lines
    dask.compute(r.charge, r.restored, scheduler="threads")
    assert counts["_off_slab"] == slabs
    # the plan's charge, and only it: read from the fold's buffers (float32) or a chirp-z
    assert r.plan.charge == ("fold-buffers" if f32 else "chirp-z")
    assert (counts["_off_sample_rows"] > 0, counts["_off_charge_rows"] > 0) == (f32, not f32)


def _store(tmp_path, values, rows=32):
    import zarr

    z = zarr.create_array(str(tmp_path / "in.zarr"), shape=values.shape, chunks=(rows, values.shape[1]),
                          dtype=values.dtype)
    z[...] = values
    return tmp_path / "in.zarr"


def test_unguarded_store_with_nan_is_masked_as_in_memory(tmp_path, noise_70x83):
    img = noise_70x83.astype(np.float32)
    img[30:33, 40:42] = np.nan                              # nodata
    r = simulate_chunked(_store(tmp_path, img), OFF_SENSORS["aligned"], guard=False, chunks=(16, 24))
    ref = simulate(img, OFF_SENSORS["aligned"], guard=False)
    got = r.compute(scheduler="threads")
    assert r.nodata_pixels == 6
    np.testing.assert_array_equal(np.isnan(got.charge), np.isnan(ref.charge))
    np.testing.assert_array_equal(np.isnan(got.restored), np.isnan(ref.restored))
    ok = ~np.isnan(ref.restored)
    assert 0 < ok.mean() < 1
    assert rel_rms(got.restored[ok], ref.restored[ok]) <= GUARD_OFF_RTOL
    assert rel_rms(got.charge[~np.isnan(ref.charge)], ref.charge[~np.isnan(ref.charge)]) <= GUARD_OFF_RTOL


@pytest.mark.parametrize("bad", [np.inf, 1e38])
def test_unguarded_store_with_inf_or_huge_values_raises_when_computed(tmp_path, noise_70x83, bad):
    img = noise_70x83.astype(np.float32)
    img[50, 7] = bad
    r = simulate_chunked(_store(tmp_path, img), OFF_SENSORS["aligned"], guard=False, chunks=(16, 24))
    match = r"image must be finite, got inf at row 50, column 7" if np.isinf(bad) else r"image values reach 1e\+38"
    with pytest.raises(ValueError, match=match):
        r.charge.compute()


@pytest.mark.parametrize("chunks", [8, (32, 16), (70, 83)])
def test_unguarded_result_does_not_depend_on_the_chunks(noise_70x83, chunks):
    s = OFF_SENSORS["aligned"]
    ref = simulate(noise_70x83, s, guard=False)
    got = simulate_chunked(noise_70x83, s, guard=False, chunks=chunks).compute()
    assert rel_rms(got.charge, ref.charge) <= GUARD_OFF_RTOL
    assert rel_rms(got.restored, ref.restored) <= GUARD_OFF_RTOL


def test_unguarded_bands_and_the_sample_sensor(noise):
    s = SENSORS["oblique"]
    img = np.stack([noise[:96, :112], noise[100:196, 40:152]], axis=-1)
    ref = simulate(img, s, guard=False)
    got = simulate_chunked(img, s, guard=False, chunks=32).compute()
    assert got.charge.shape == ref.charge.shape and got.restored.shape == img.shape
    assert rel_rms(got.charge, ref.charge) <= GUARD_OFF_RTOL
    assert rel_rms(got.restored, ref.restored) <= GUARD_OFF_RTOL


def test_unguarded_inf_raises_at_compute_naming_the_pixel():
    img = da.zeros((40, 48), chunks=8)      # lazy: the value is seen when the chunk is read
    img[21, 5] = np.inf
    r = simulate_chunked(img, OFF_SENSORS["aligned"], guard=False, chunks=8)
    with pytest.raises(ValueError, match=r"image must be finite, got inf at row 21, column 5"):
        r.charge.compute()


# --------------------------------------------------------------------------- charge only

@pytest.mark.parametrize("guard", [True, False])
@pytest.mark.parametrize("boundary", ["periodic", "reflect"])
def test_charge_only_is_the_same_charge_without_a_restored_image(noise, guard, boundary):
    s = SENSORS["oblique"]
    img = np.stack([noise[:128, :160], noise[128:, 96:]], axis=-1)     # two bands, not square
    full = simulate_chunked(img, s, guard=guard, boundary=boundary, chunks=64)
    only = simulate_chunked(img, s, guard=guard, boundary=boundary, chunks=64, restored=False)
    assert only.restored is None and only.input_shape == (128, 160, 2)
    assert only.metadata()["input_shape"] == [128, 160, 2] == full.metadata()["input_shape"]
    assert only.metadata()["restored"] is False and full.metadata()["restored"] is True
    got, ref = only.compute(), full.compute()
    assert got.restored is None and ref.restored is not None
    np.testing.assert_allclose(got.charge, ref.charge, rtol=0, atol=1e-12 * np.abs(ref.charge).max())
    np.testing.assert_array_equal(got.positions, ref.positions)
    lazy = only.lazy()
    assert lazy.restored is None and isinstance(lazy.charge, da.Array)


def test_charge_only_zarr_has_no_restored_array(tmp_path, noise):
    import zarr

    s = SENSORS["rotated"]
    r = simulate_chunked(noise, s, guard=False, chunks=128, restored=False)
    out = r.to_zarr(tmp_path / "out.zarr")
    g = zarr.open_group(str(out), mode="r")
    assert sorted(g.array_keys()) == ["charge", "positions"]
    assert g.attrs["restored"] is False and g.attrs["input_shape"] == [256, 256]
    ref = simulate_chunked(noise, s, guard=False, chunks=128).compute()
    np.testing.assert_allclose(g["charge"][...], ref.charge, rtol=0, atol=1e-12 * np.abs(ref.charge).max())


def test_simulate_dispatches_charge_only(noise):
    lazy = simulate(da.from_array(noise, chunks=64), SENSORS["oblique"], restored=False)
    assert lazy.restored is None
    ref = simulate(noise, SENSORS["oblique"], restored=False)
    assert rel_rms(lazy.charge.compute(), ref.charge) <= EXACT_RTOL


# --------------------------------------------------------------------------- stores

def test_zarr_store_in_and_out(tmp_path, noise):
    import zarr

    src = tmp_path / "scene.zarr"
    z = zarr.create_array(str(src), shape=noise.shape, chunks=(64, 256), dtype="f8")
    z[...] = noise
    arr = open_chunked(src)
    assert arr.chunks[0] == (64,) * 4
    s = SENSORS["oblique"]
    r = simulate_chunked(src, s, chunks=64)
    out = r.to_zarr(tmp_path / "out.zarr")
    g = zarr.open_group(str(out), mode="r")
    ref = simulate(noise, s)
    assert rel_rms(g["charge"][...], ref.charge) <= EXACT_RTOL
    assert rel_rms(g["restored"][...], ref.restored) <= EXACT_RTOL
    np.testing.assert_array_equal(g["positions"][...], ref.positions)
    assert g.attrs["guard"] is True and g.attrs["lines"] == ref.lines
    with pytest.raises(ValueError, match="exists; pass overwrite=True"):
        r.to_zarr(out)
    r.to_zarr(out, overwrite=True)


def test_zarr_group_with_one_array_opens_it(tmp_path):
    import zarr

    g = zarr.open_group(str(tmp_path / "g.zarr"), mode="w")
    g.create_array("band", shape=(8, 8), chunks=(4, 8), dtype="f4")[...] = 1.0
    assert open_chunked(tmp_path / "g.zarr").shape == (8, 8)
    g.create_array("other", shape=(8, 8), dtype="f4")
    with pytest.raises(ValueError, match="zarr group with 2 arrays"):
        open_chunked(tmp_path / "g.zarr")


def test_failed_run_leaves_no_store(tmp_path):
    img = da.ones((64, 64), chunks=16)       # lazy: an undeclared NaN is met during the run
    img[40, 3] = np.nan
    r = simulate_chunked(img, SENSORS["classic"], chunks=16)
    with pytest.raises(ValueError, match=r"image must be finite, got nan at row 40, column 3"):
        r.to_zarr(tmp_path / "out.zarr")
    assert list(tmp_path.iterdir()) == []


def test_tiled_geotiff_is_read_by_windows(tmp_path, noise):
    rasterio = pytest.importorskip("rasterio")
    path = tmp_path / "scene.tif"
    data = noise.astype(np.float32)
    from rasterio.transform import Affine

    with rasterio.open(path, "w", driver="GTiff", width=256, height=256, count=1, dtype="float32",
                       tiled=True, blockxsize=64, blockysize=64, crs="EPSG:32631",
                       transform=Affine(0.5, 0.0, 500000.0, 0.0, -0.5, 4000000.0)) as ds:
        ds.write(data, 1)
    arr = open_chunked(path, chunks=(64, 256))
    assert arr.dtype == np.float32 and arr.chunks[0] == (64,) * 4
    np.testing.assert_array_equal(arr.compute(), data)
    r = simulate_chunked(path, SENSORS["oblique"], chunks=64).compute()
    ref = simulate(data, SENSORS["oblique"])
    assert rel_rms(r.charge, ref.charge) <= EXACT_RTOL_F32


def test_cli_chunks_geotiff_input_stores_its_georeference(tmp_path, noise):
    rasterio = pytest.importorskip("rasterio")
    import json

    import zarr
    from pushbroom_cli.main import main
    from rasterio.transform import Affine

    path = tmp_path / "scene.tif"
    with rasterio.open(path, "w", driver="GTiff", width=128, height=128, count=1, dtype="float32",
                       tiled=True, blockxsize=64, blockysize=64, crs="EPSG:32631",
                       transform=Affine(0.5, 0.0, 500000.0, 0.0, -0.5, 4000000.0)) as ds:
        ds.write(noise[:128, :128].astype(np.float32), 1)
    args = ["--quiet", "--sensor", str(SAMPLE_SENSOR), "--no-guard"]
    assert main(["simulate", str(path), "-o", str(tmp_path / "c"), "--chunks", "64", *args]) == 0
    assert main(["simulate", str(path), "-o", str(tmp_path / "m"), *args]) == 0
    got = zarr.open_group(str(tmp_path / "c" / "simulation.zarr"), mode="r").attrs["georeference"]
    ref = json.loads((tmp_path / "m" / "metadata.json").read_text())["georeference"]
    assert got["crs"] == ref["crs"] and "32631" in got["crs"]
    np.testing.assert_allclose(got["input_transform"], ref["input_transform"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(got["charge_transform"], ref["charge_transform"], rtol=0, atol=1e-9)


def test_multiband_tiff_is_h_w_bands(tmp_path):
    pytest.importorskip("rasterio")
    import tifffile

    path = tmp_path / "rgb.tif"
    data = np.random.default_rng(4).random((3, 32, 48)).astype(np.float32)
    # a plain tiled TIFF (no georeferencing), bands stored as planes
    tifffile.imwrite(path, data, tile=(16, 16), planarconfig="separate", photometric="rgb")
    arr = open_chunked(path)
    np.testing.assert_array_equal(arr.compute(), np.moveaxis(data, 0, -1))


def test_npy_is_memory_mapped(tmp_path):
    img = np.random.default_rng(5).normal(size=(32, 32))
    np.save(tmp_path / "a.npy", img)
    np.testing.assert_array_equal(open_chunked(tmp_path / "a.npy").compute(), img)


# --------------------------------------------------------------------------- progress, cluster

def test_progress_bar_on_the_local_scheduler(capsys):
    r = simulate_chunked(np.ones((32, 32)), SENSORS["classic"], chunks=8)
    (q,) = compute(r.charge, progress=True)
    assert np.allclose(q, 1.0)
    out, err = capsys.readouterr()
    assert "100%" in err and out == ""  # progress on stderr: stdout is for results


def test_local_cluster_with_processes(noise, tmp_path):
    import zarr
    from pushbroom_cli.main import main

    distributed = pytest.importorskip("distributed")
    img = noise[:128, :128].copy()
    s = SENSORS["oblique"]
    ref = simulate(img, s)
    # no warning filter: the cluster starts and closes cleanly (the suite
    # runs with filterwarnings = error); a free port for its HTTP server, as
    # another cluster on the machine may hold the default 8787
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, memory_limit="1GiB",
                                  dashboard_address=":0", silence_logs=50) as cluster, \
            distributed.Client(cluster) as client:
        r = simulate_chunked(img, s, chunks=32)
        got = r.compute(scheduler=client)
        off = simulate_chunked(img, s, guard=False, chunks=32).compute(scheduler=client)
        rot = simulate_chunked(img[:70, :83].astype(np.float32), OFF_SENSORS["rotated"], guard=False,
                               chunks=24).compute(scheduler=client)
        (q,) = compute(r.charge, progress=True, scheduler=client)  # distributed.progress
        np.save(tmp_path / "in.npy", img)
        code = main(["simulate", str(tmp_path / "in.npy"), "-o", str(tmp_path / "out"), "--chunks", "32",
                     "--quiet", "--sensor", str(SAMPLE_SENSOR), "--scheduler", cluster.scheduler_address])
    np.testing.assert_allclose(q, got.charge, rtol=0, atol=1e-12)
    assert code == 0
    stored = zarr.open_group(str(tmp_path / "out" / "simulation.zarr"), mode="r")
    assert rel_rms(stored["charge"][...], ref.charge) <= EXACT_RTOL
    assert rel_rms(got.charge, ref.charge) <= EXACT_RTOL
    assert rel_rms(got.restored, ref.restored) <= EXACT_RTOL
    ref_off = simulate(img, s, guard=False)
    assert rel_rms(off.charge, ref_off.charge) <= GUARD_OFF_RTOL
    assert rel_rms(off.restored, ref_off.restored) <= GUARD_OFF_RTOL
    ref_rot = simulate(img[:70, :83].astype(np.float32), OFF_SENSORS["rotated"], guard=False)
    assert rel_rms(rot.charge, ref_rot.charge) <= GUARD_OFF_RTOL
    assert rel_rms(rot.restored, ref_rot.restored) <= GUARD_OFF_RTOL


# --------------------------------------------------------------------------- errors

@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(boundary="wrap"), r"boundary must be one of 'reflect', 'periodic', got 'wrap'"),
        (dict(guard="yes"), r"guard must be True or False, got 'yes'"),
        (dict(restored="no"), r"restored must be True or False, got 'no'"),
        (dict(restored=1), r"restored must be True or False, got 1"),
        (dict(chunks=0), r"chunks must be positive, got 0"),
        (dict(chunks=(8, 8, 8)), r"chunks must be a positive integer or a pair"),
        (dict(chunks="big"), r"chunks must be a positive integer or a pair"),
        (dict(margin=8), r"margin no longer applies: the guard-off path is exact.*got margin=8"),
        (dict(guard=False, margin=64), r"margin no longer applies: the guard-off path is exact.*got margin=64"),
        (dict(pixel_size=5.0), r"pixel_size 5.0 is too coarse .* use pixel_size <= 4"),
        (dict(pixel_size=-1), r"pixel_size must be a positive finite number, got -1"),
        (dict(lines=1), r"lines must be an integer >= 2"),
        (dict(origin=(1.0,)), r"origin must be a pair of finite numbers"),
        (dict(origin=(-50.0, 0.0), lines=3, detectors=3), r"outside the frame"),
    ],
)
def test_errors_name_the_parameter_and_value(kwargs, match):
    s = Sensor(4.0, 4.0, 4.0, 1.0, 4.0, 4.0)
    with pytest.raises(ValueError, match=match):
        simulate_chunked(np.zeros((64, 64)), s, **kwargs)


def test_error_for_a_non_sensor():
    with pytest.raises(ValueError, match="sensor must be a pushbroom.Sensor, got dict"):
        simulate_chunked(np.zeros((8, 8)), {"pitch": 1})


def test_error_for_too_few_samples():
    with pytest.raises(ValueError, match="fewer than 2 x 2 samples fit in the 4 x 4 frame"):
        simulate_chunked(np.zeros((4, 4)), Sensor(4.0, 4.0, 4.0, 1.0, 4.0, 4.0))


@pytest.mark.parametrize(
    "source, match",
    [
        (np.zeros(5), r"must be \(H, W\) or \(H, W, bands\), got shape \(5,\)"),
        (np.zeros((1, 8)), None),
        (42, r"source must be a dask array, an ndarray or a path, got int"),
    ],
)
def test_source_errors(source, match):
    if match is None:
        with pytest.raises(ValueError, match=r"at least 2 x 2 pixels, got shape \(1, 8\)"):
            simulate_chunked(source, SENSORS["classic"])
        return
    with pytest.raises(ValueError, match=match):
        open_chunked(source)


def test_path_errors(tmp_path):
    with pytest.raises(ValueError, match=r"source '.*nothing.zarr' does not exist"):
        open_chunked(tmp_path / "nothing.zarr")
    (tmp_path / "a.png").write_bytes(b"x")
    with pytest.raises(ValueError, match=r"unknown kind \(expected a zarr store"):
        open_chunked(tmp_path / "a.png")


def test_complex_input_is_refused():
    with pytest.raises(ValueError, match="image must be real and numeric, got dtype complex128"):
        simulate_chunked(np.zeros((16, 16), complex), SENSORS["classic"])


def test_nothing_is_read_before_compute():
    calls = []

    def load(block):
        calls.append(block.shape)
        return block

    arr = da.from_array(np.ones((64, 64)), chunks=16).map_blocks(load, dtype=float)
    r = simulate_chunked(arr, SENSORS["classic"], chunks=16)
    assert calls == [] or all(0 in c for c in calls)  # only dask's metadata probes
    with dask.config.set(scheduler="synchronous"):
        r.charge.compute()
    assert (16, 16) in calls


# --------------------------------------------------------------------------- command line

def test_cli_chunks_writes_a_zarr_store(tmp_path, noise, capsys):
    import zarr
    from pushbroom_cli.main import main

    src = tmp_path / "scene.zarr"
    zarr.create_array(str(src), shape=noise.shape, chunks=(64, 256), dtype="f8")[...] = noise
    out = tmp_path / "out"
    sensor = ["--pitch", "4", "--aperture-length", "3.6", "--aperture-width", "3.6", "--scan-speed", "1",
              "--integration-time", "3.2", "--line-period", "4", "--scan-angle", "60", "--array-angle", "0"]
    assert main(["simulate", str(src), "-o", str(out), "--chunks", "64", "--quiet", *sensor]) == 0
    g = zarr.open_group(str(out / "simulation.zarr"), mode="r")
    ref = simulate(noise, SENSORS["oblique"])
    assert rel_rms(g["charge"][...], ref.charge) <= EXACT_RTOL
    assert rel_rms(g["restored"][...], ref.restored) <= EXACT_RTOL
    assert main(["simulate", str(src), "-o", str(out), "--chunks", "64", "--quiet", *sensor]) == 2
    assert "already holds charge_quicklook.png, restored_quicklook.png, simulation.zarr; pass --overwrite" in capsys.readouterr().err
    assert main(["simulate", str(src), "-o", str(out), "--chunks", "64", "--overwrite", *sensor]) == 0
    assert "wrote" in capsys.readouterr().out


def test_cli_chunks_charge_only(tmp_path, noise, capsys):
    import zarr
    from pushbroom_cli.main import main

    src = tmp_path / "a.npy"
    np.save(src, noise)
    out = tmp_path / "out"
    assert main(["simulate", str(src), "-o", str(out), "--chunks", "64", "--charge-only",
                 "--sensor", str(SAMPLE_SENSOR)]) == 0
    summary = capsys.readouterr().out
    assert "charge (" in summary and "restored" not in summary.split("(no restored image")[0]
    assert "no restored image: --charge-only" in summary
    g = zarr.open_group(str(out / "simulation.zarr"), mode="r")
    assert sorted(g.array_keys()) == ["charge", "positions"] and g.attrs["restored"] is False


@pytest.mark.parametrize("guard", [[], ["--no-guard"]], ids=["guard", "no-guard"])
def test_cli_chunks_noise_is_the_in_memory_radiometry(tmp_path, noise, guard):
    import zarr
    from pushbroom_cli.main import main

    src = tmp_path / "a.npy"
    np.save(src, 0.5 + 0.1 * noise[:128, :128])
    rad = ["--noise", "--electrons-per-unit", "8000", "--read-noise", "20", "--adc-gain", "2", "--adc-bits", "14",
           "--seed", "9", "--quiet", "--sensor", str(SAMPLE_SENSOR), *guard]
    assert main(["simulate", str(src), "-o", str(tmp_path / "c"), "--chunks", "32", *rad]) == 0
    assert main(["simulate", str(src), "-o", str(tmp_path / "m"), "--format", "npy", *rad]) == 0
    g = zarr.open_group(str(tmp_path / "c" / "simulation.zarr"), mode="r")
    dn = g["charge_dn"][...]
    ref = np.load(tmp_path / "m" / "charge_dn.npy")
    assert dn.dtype == ref.dtype == np.uint16 and dn.shape == ref.shape == g["charge"].shape
    # the same seed on charges equal to ~1e-15: the same draws, the same DN
    # (a DN on a rounding boundary may differ by one)
    assert np.abs(dn.astype(int) - ref.astype(int)).max() <= 1 and np.mean(dn != ref) < 1e-3
    assert g.attrs["radiometry"]["applied"] and g.attrs["radiometry"]["seed"] == 9


@pytest.mark.parametrize(
    "extra, match",
    [
        (["--chunks", "x"], "--chunks must be a positive integer, got 'x'"),
        (["--chunks", "16", "--boundary", "wrap"], "--boundary must be reflect or periodic"),
        (["--chunks", "16", "--scheduler", "tcp://127.0.0.1:1"], "--scheduler 'tcp://127.0.0.1:1': cannot connect"),
    ],
)
def test_cli_chunks_errors(tmp_path, capsys, extra, match):
    from pushbroom_cli.main import main

    src = tmp_path / "a.npy"
    np.save(src, np.ones((32, 32)))
    out = tmp_path / "out"
    code = main(["simulate", str(src), "-o", str(out), "--quiet", "--sensor", str(SAMPLE_SENSOR), *extra])
    err = capsys.readouterr().err
    assert code == 2 and match in err and "Traceback" not in err
    assert not out.exists()


def test_cli_chunks_nan_input_leaves_nothing(tmp_path, capsys):
    from pushbroom_cli.main import main

    img = np.ones((64, 64))
    img[5, 7] = np.inf
    np.save(tmp_path / "a.npy", img)
    out = tmp_path / "out"
    code = main(["simulate", str(tmp_path / "a.npy"), "-o", str(out), "--chunks", "16", "--quiet",
                 "--sensor", str(SAMPLE_SENSOR)])
    assert code == 2 and "image must be finite, got inf at row 5, column 7" in capsys.readouterr().err
    assert not out.exists()


def test_simulate_dispatches_dask_arrays_and_paths(tmp_path, noise):
    s = SENSORS["oblique"]
    ref = simulate(noise, s)
    lazy = simulate(da.from_array(noise, chunks=64), s)
    assert isinstance(lazy.charge, da.Array) and type(lazy) is type(ref)
    charge, restored = dask.compute(lazy.charge, lazy.restored)
    assert rel_rms(charge, ref.charge) <= EXACT_RTOL
    assert rel_rms(restored, ref.restored) <= EXACT_RTOL
    np.save(tmp_path / "a.npy", noise)
    from_path = simulate(str(tmp_path / "a.npy"), s, boundary="periodic")
    assert rel_rms(from_path.charge.compute(), simulate(noise, s, boundary="periodic").charge) <= EXACT_RTOL


@pytest.mark.parametrize(
    "dtype, linear, encoding, expected",
    [
        (np.uint8, False, "srgb", [0.0, 0.21586050011389926, 1.0]),   # sRGB code 128 -> 0.2159
        (np.uint8, True, "linear", [0.0, 128 / 255, 1.0]),
        (np.uint16, False, "linear", [0.0, 128 / 65535, 255 / 65535]),
    ],
)
def test_linear_values_follow_the_read_image_policy(dtype, linear, encoding, expected):
    arr = da.from_array(np.array([[0, 128, 255]], dtype=dtype))
    values, enc = scale.linear_values(arr, linear=linear)
    assert enc == encoding and values.dtype == np.float32
    np.testing.assert_allclose(values.compute()[0], expected, rtol=1e-6)
