"""xarray: `SimulationResult.to_xarray` holds the result's own arrays on the
right coordinates, `simulate` reads a DataArray's pixel size and
georeferencing (numpy- and dask-backed), refuses grids it cannot simulate,
and the Dataset survives netCDF and zarr."""

from __future__ import annotations

import json

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from pushbroom import Sensor, simulate

xr = pytest.importorskip("xarray")

#: World coordinates are affine maps of the image coordinates: a few ulps of
#: the largest coordinate (5e5 m here) relative.
WORLD_RTOL = 1e-13
#: Out-of-core (dask) against in-memory, guard on, float64: both exact up to
#: rounding (measured ~1e-14; the bound of tests/test_scale.py).
EXACT_RTOL = 1e-6

#: Pitch and line spacing that divide nothing in the frame, oblique scan, rotated array.
OBLIQUE = Sensor(pitch=3.3, aperture_length=3.0, aperture_width=3.1, scan_speed=1.0,
                 integration_time=2.6, line_period=3.7, scan_angle=63.0, array_angle=12.0)
#: The same sensor in metres on a 0.5 m input pixel: lengths scale together.
P = 0.5
METRES = OBLIQUE.replace(pitch=3.3 * P, aperture_length=3.0 * P, aperture_width=3.1 * P, scan_speed=P)


def _scene(h=90, w=101, bands=None, seed=0):
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:h, 0:w]
    base = 0.5 + 0.25 * np.sin(2 * np.pi * (0.031 * x + 0.017 * y)) + 0.05 * rng.standard_normal((h, w))
    if bands is None:
        return base
    return np.stack([base * (1 + 0.2 * k) for k in range(bands)], axis=-1)


def _utm():
    from rasterio.crs import CRS

    return CRS.from_epsg(32633).to_wkt()


def _georeferenced(img, *, x0=500000.0, y0=4200000.0, crs=True):
    """A north-up DataArray: x increasing, y decreasing, pixel P, centres at x0 + P (col + 1/2)."""
    h, w = img.shape[:2]
    coords = {"x": x0 + P * (np.arange(w) + 0.5), "y": y0 - P * (np.arange(h) + 0.5)}
    a = xr.DataArray(img, dims=("y", "x") + (("band",) if img.ndim == 3 else ()), coords=coords)
    if crs:
        a = a.assign_coords(spatial_ref=xr.Variable((), 0, {"crs_wkt": _utm()}))
        a.attrs["grid_mapping"] = "spatial_ref"
    return a


# ----------------------------------------------------------------------- to_xarray
def test_to_xarray_holds_the_result_in_image_coordinates():
    img = _scene()
    r = simulate(img, OBLIQUE, pixel_size=1.0)
    ds = r.to_xarray()
    assert ds["charge"].dims == ("lines", "detectors")
    assert_array_equal(ds["charge"].values, r.charge)
    assert_array_equal(ds["sample_x"].values, r.positions[..., 0])
    assert_array_equal(ds["sample_y"].values, r.positions[..., 1])
    assert ds["restored"].dims == ("y", "x")
    assert_array_equal(ds["restored"].values, r.restored)
    assert_array_equal(ds["x"].values, np.arange(img.shape[1]) * 1.0)
    assert_array_equal(ds["y"].values, np.arange(img.shape[0]) * 1.0)
    a = ds.attrs
    assert Sensor.from_dict(json.loads(a["sensor"])) == OBLIQUE
    assert a["sensor_scan_angle"] == 63.0 and a["sensor_pitch"] == 3.3
    assert_array_equal(a["lattice_vector_r1"], r.lattice_vectors[0])
    assert_array_equal(a["lattice_vector_r2"], r.lattice_vectors[1])
    assert_array_equal(a["origin"], r.origin)
    assert (a["guard"], a["boundary"], a["pixel_size"]) == (1, "reflect", 1.0)
    assert (a["lines"], a["detectors"]) == r.charge.shape
    assert "spatial_ref" not in ds.coords and "transform" not in a and a["frame"].startswith("image")
    # every attribute is a netCDF type: a string, a number or a list of numbers
    for k, v in a.items():
        assert isinstance(v, (str, int, float)) or all(isinstance(e, (int, float)) for e in v), k


def test_to_xarray_bands_and_no_restored_image():
    img = _scene(bands=3)
    r = simulate(img, OBLIQUE, restored=False)
    ds = r.to_xarray()
    assert ds["charge"].dims == ("lines", "detectors", "band")
    assert_array_equal(ds["charge"].values, r.charge)
    assert "restored" not in ds and "x" not in ds.coords


def test_to_xarray_with_a_transform_is_in_world_coordinates():
    img = _scene()
    r = simulate(img, METRES, pixel_size=P)
    t = (P, 0.0, 500000.0, 0.0, -P, 4200000.0)
    ds = r.to_xarray(transform=t, crs=_utm())
    from pushbroom import geo

    wx, wy = geo.image_to_world(r.positions[..., 0], r.positions[..., 1], input_transform=t, pixel_size=P)
    assert_allclose(ds["sample_x"].values, wx, rtol=WORLD_RTOL)
    assert_allclose(ds["sample_y"].values, wy, rtol=WORLD_RTOL)
    assert_allclose(ds["x"].values, 500000.0 + P * (np.arange(img.shape[1]) + 0.5), rtol=WORLD_RTOL)
    assert_allclose(ds["y"].values, 4200000.0 - P * (np.arange(img.shape[0]) + 0.5), rtol=WORLD_RTOL)
    ref = ds["spatial_ref"].attrs
    assert ref["crs_wkt"] == _utm() and ref["GeoTransform"].split() == [repr(v) for v in (500000.0, P, 0.0,
                                                                                         4200000.0, 0.0, -P)]
    assert ds["charge"].attrs["grid_mapping"] == "spatial_ref" == ds["restored"].attrs["grid_mapping"]
    assert_allclose(ds.attrs["charge_transform"], list(geo.charge_transform(
        r.positions, input_transform=t, pixel_size=P))[:6], rtol=WORLD_RTOL)
    with pytest.raises(ValueError, match="transform must not rotate or shear"):
        r.to_xarray(transform=(P, 0.1, 0.0, 0.0, -P, 0.0))
    with pytest.raises(ValueError, match="transform must be 6 finite numbers"):
        r.to_xarray(transform=(P, 0.0, np.nan, 0.0, -P, 0.0))


# rioxarray 0.19 (the last for Python 3.11) composes transforms with affine's deprecated `*`
@pytest.mark.filterwarnings("ignore:Use `@` matmul:PendingDeprecationWarning")
def test_rioxarray_reads_the_crs_and_transform():
    pytest.importorskip("rioxarray")
    from affine import Affine

    r = simulate(_georeferenced(_scene()), METRES)
    ds = r.to_xarray()
    assert ds.rio.crs.to_epsg() == 32633
    assert ds["restored"].rio.transform().almost_equals(Affine(P, 0.0, 500000.0, 0.0, -P, 4200000.0))


# ----------------------------------------------------------------------- DataArray input
def test_dataarray_gives_the_numpy_charge_with_its_pixel_size():
    img = _scene()
    r_np = simulate(img, METRES, pixel_size=P)
    r_xr = simulate(_georeferenced(img), METRES)
    assert r_xr.pixel_size == P
    assert_array_equal(r_xr.charge, r_np.charge)
    assert_array_equal(r_xr.restored, r_np.restored)
    assert r_xr.transform == (P, 0.0, 500000.0, 0.0, -P, 4200000.0) and r_xr.crs == _utm()
    # the round trip: the restored image is back on the input's own coordinates
    ds = r_xr.to_xarray()
    src = _georeferenced(img)
    assert_allclose(ds["x"].values, src["x"].values, rtol=WORLD_RTOL)
    assert_allclose(ds["y"].values, src["y"].values, rtol=WORLD_RTOL)
    assert_array_equal(ds["restored"].values, r_np.restored)


def test_dataarray_without_coordinates_and_band_first():
    img = _scene(bands=2)
    plain = xr.DataArray(np.moveaxis(img, -1, 0), dims=("band", "y", "x"))
    r = simulate(plain, OBLIQUE, pixel_size=1.0)
    assert r.transform is None and r.crs is None
    assert_array_equal(r.charge, simulate(img, OBLIQUE).charge)
    r2 = simulate(xr.DataArray(img[..., 0], dims=("row", "col")), METRES, pixel_size=P)
    assert_array_equal(r2.charge, simulate(img[..., 0], METRES, pixel_size=P).charge)


def test_dask_backed_dataarray_is_simulated_lazily_and_matches():
    pytest.importorskip("dask")
    import dask.array as da

    img = _scene(120, 111)
    lazy = _georeferenced(img).chunk({"y": 40})
    r = simulate(lazy, METRES)
    assert isinstance(r.charge, da.Array) and isinstance(r.restored, da.Array)
    ref = simulate(img, METRES, pixel_size=P)
    charge, restored = da.compute(r.charge, r.restored)
    assert np.sqrt(np.mean((charge - ref.charge) ** 2)) <= EXACT_RTOL * np.std(ref.charge)
    assert np.sqrt(np.mean((restored - ref.restored) ** 2)) <= EXACT_RTOL * np.std(ref.restored)
    ds = r.to_xarray()
    assert isinstance(ds["charge"].data, da.Array)            # still lazy
    assert_array_equal(ds["charge"].values, charge)
    assert r.transform == (P, 0.0, 500000.0, 0.0, -P, 4200000.0) and r.crs == _utm()


def test_chunked_simulation_to_xarray_is_lazy():
    pytest.importorskip("dask")
    import dask.array as da

    from pushbroom.scale import simulate_chunked

    img = _scene(64, 70)
    c = simulate_chunked(img, OBLIQUE, chunks=16)
    ds = c.to_xarray()
    assert isinstance(ds["charge"].data, da.Array) and isinstance(ds["restored"].data, da.Array)
    ref = simulate(img, OBLIQUE).to_xarray()
    assert np.sqrt(np.mean((ds["charge"].values - ref["charge"].values) ** 2)) <= EXACT_RTOL * float(ref["charge"].std())
    assert_array_equal(ds["sample_x"].values, ref["sample_x"].values)
    assert_array_equal(ds["x"].values, ref["x"].values)


@pytest.mark.parametrize("make, match", [
    (lambda img: xr.DataArray(img, dims=("y", "x"), coords={"x": np.r_[0.0, np.cumsum(np.full(100, 0.5))] ** 1.01,
                                                            "y": np.arange(90) * 0.5}),
     "coordinate 'x' must be regular"),
    (lambda img: xr.DataArray(img, dims=("y", "x"), coords={"x": np.arange(101) * 0.5, "y": np.arange(90) * 0.6}),
     "pixels must be square"),
    (lambda img: xr.DataArray(img, dims=("y", "x"), coords={"x": np.arange(101) * 0.5}),
     "coordinates on one spatial dim only"),
    (lambda img: xr.DataArray(img, dims=("row", "col"), coords={
        "xc": (("row", "col"), np.add.outer(np.arange(90) * 0.1, np.arange(101) * 0.5))}),
     "rotated or curvilinear"),
    (lambda img: _georeferenced(img).assign_coords(spatial_ref=xr.Variable((), 0, {
        "GeoTransform": "500000.0 0.5 0.1 4200000.0 0.1 -0.5"})),
     "GeoTransform rotates the grid"),
    (lambda img: xr.DataArray(img[None, None], dims=("t", "band", "row", "col")),
     "must have dims 'y' and 'x'"),
])
def test_dataarray_refusals(make, match):
    with pytest.raises(ValueError, match=match):
        simulate(make(_scene()), METRES)


def test_pixel_size_must_agree_with_the_coordinates():
    a = _georeferenced(_scene())
    assert simulate(a, METRES, pixel_size=P).pixel_size == P
    # a given pixel size wins, with a warning that names both values
    from pushbroom.units import PixelSizeWarning

    with pytest.warns(PixelSizeWarning, match=r"pixel_size 1\.0 disagrees with the scene's coordinates' spacing 0\.5"):
        assert simulate(a, METRES, pixel_size=1.0).pixel_size == 1.0


# ----------------------------------------------------------------------- files
def _same(ds, back):
    for name in ("charge", "restored", "sample_x", "sample_y", "x", "y"):
        assert_array_equal(back[name].values, ds[name].values)
    for k, v in ds.attrs.items():
        got = back.attrs[k]
        assert (np.asarray(got).tolist() if not isinstance(got, str) else got) == v, k


@pytest.mark.parametrize("engine, module", [("scipy", "scipy"), ("netcdf4", "netCDF4")])
def test_netcdf_round_trip(tmp_path, engine, module):
    pytest.importorskip(module)   # scipy (netCDF3) is always there
    ds = simulate(_georeferenced(_scene()), METRES).to_xarray()
    path = tmp_path / "sim.nc"
    ds.to_netcdf(path, engine=engine)
    with xr.open_dataset(path, engine=engine) as back:
        _same(ds, back.load())
        assert back["spatial_ref"].attrs["crs_wkt"] == _utm()


def test_zarr_round_trip(tmp_path):
    pytest.importorskip("zarr")
    ds = simulate(_georeferenced(_scene(bands=3)), METRES).to_xarray()
    path = tmp_path / "sim.zarr"
    ds.to_zarr(path, consolidated=False)
    back = xr.open_zarr(path, consolidated=False).load()
    _same(ds, back)
    assert back["charge"].dims == ("lines", "detectors", "band")


@pytest.mark.filterwarnings("ignore:Use `@` matmul:PendingDeprecationWarning")
def test_a_geotiff_opened_with_rioxarray_matches_the_geotiff_path(tmp_path):
    rioxarray = pytest.importorskip("rioxarray")
    from affine import Affine
    from rasterio.crs import CRS

    from pushbroom import geo

    img = _scene()
    t = Affine(P, 0.0, 300000.0, 0.0, -P, 5000000.0)
    path = tmp_path / "scene.tif"
    geo.write_restored_geotiff(path, img, input_transform=t, crs=CRS.from_epsg(32633))
    opened = rioxarray.open_rasterio(path)                   # dims (band, y, x), one band
    g = geo.read_geotiff(path)
    r_geo = simulate(g.image, METRES, pixel_size=g.pixel_size)
    r_xr = simulate(opened, METRES)
    assert r_xr.charge.shape == r_geo.charge.shape + (1,)     # the DataArray's band dim is kept
    assert_array_equal(r_xr.charge[..., 0], r_geo.charge)
    assert r_xr.transform == tuple(t)[:6] and CRS.from_wkt(r_xr.crs).to_epsg() == 32633
    ds = r_xr.to_xarray()
    assert_allclose(ds.attrs["charge_transform"], list(geo.charge_transform(
        r_geo.positions, input_transform=t, pixel_size=P))[:6], rtol=WORLD_RTOL)
    assert_allclose(ds["x"].values, opened["x"].values, rtol=WORLD_RTOL)
    assert_allclose(ds["y"].values, opened["y"].values, rtol=WORLD_RTOL)
    assert ds.rio.crs.to_epsg() == 32633
