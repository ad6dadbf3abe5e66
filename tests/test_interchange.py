"""Interchange: the labelled outputs follow CF-1.8 (units, standard names,
axes, index coordinates, radiometric units, nodata flags), and the chunked
simulator's zarr store opens with `xarray.open_zarr`."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from pushbroom import Sensor, simulate

xr = pytest.importorskip("xarray")

#: World coordinates are affine maps of the image coordinates: a few ulps of
#: the largest coordinate (4e6 m here) relative.
WORLD_RTOL = 1e-13
#: The zarr store against the same lazy arrays computed in memory: the same
#: graph, so equal up to rounding.
STORE_RTOL = 1e-12

#: A generic sensor: pitch and line spacing that divide nothing in the frame,
#: oblique scan, rotated array.
GENERIC = Sensor(pitch=4.3, aperture_length=3.9, aperture_width=3.7, scan_speed=1.1, integration_time=3.1,
                 line_period=3.9, scan_angle=63.0, array_angle=11.0)
#: North-up, 0.5 m pixels, the corner of pixel (0, 0) at (500000, 4000000).
TRANSFORM = (0.5, 0.0, 500000.0, 0.0, -0.5, 4000000.0)


def _image(h=96, w=80, seed=0):
    """A random smooth image: white noise low-passed well inside the input's Nyquist square."""
    rng = np.random.default_rng(seed)
    spec = np.fft.rfft2(rng.standard_normal((h, w)))
    fy = np.fft.fftfreq(h)[:, None]
    fx = np.fft.rfftfreq(w)[None, :]
    img = np.fft.irfft2(spec * np.exp(-(fx ** 2 + fy ** 2) / (2 * 0.08 ** 2)), s=(h, w))
    return 1.0 + img / np.std(img) * 0.2


@pytest.fixture(scope="module")
def result():
    return simulate(_image(), GENERIC, pixel_size=1.0)


def _wkt(code):
    from pyproj import CRS

    return CRS.from_epsg(code).to_wkt()


# ----------------------------------------------------------------------- coordinates
def test_projected_crs_gives_metres_projection_coordinates_and_axes(result):
    pytest.importorskip("pyproj")
    g = dataclasses.replace(result, crs=_wkt(32633), transform=TRANSFORM)
    ds = g.to_xarray()
    for name, std in (("x", "projection_x_coordinate"), ("y", "projection_y_coordinate")):
        a = ds[name].attrs
        assert (a["units"], a["standard_name"], a["axis"]) == ("m", std, name.upper())
    for name, std in (("sample_x", "projection_x_coordinate"), ("sample_y", "projection_y_coordinate")):
        a = ds[name].attrs
        assert (a["units"], a["standard_name"]) == ("m", std) and "axis" not in a
    # world = A (x / p + 1/2, y / p + 1/2), p = 1
    px, py = result.positions[..., 0], result.positions[..., 1]
    assert_allclose(ds["sample_x"].values, 500000.0 + 0.5 * (px / 1.0 + 0.5), rtol=WORLD_RTOL)
    assert_allclose(ds["sample_y"].values, 4000000.0 - 0.5 * (py / 1.0 + 0.5), rtol=WORLD_RTOL)
    assert_allclose(ds["x"].values, 500000.0 + 0.5 * (np.arange(80) + 0.5), rtol=WORLD_RTOL)
    assert_allclose(ds["y"].values, 4000000.0 - 0.5 * (np.arange(96) + 0.5), rtol=WORLD_RTOL)
    # the charge's dims are indexed by n and m
    assert ds["lines"].dims == ("lines",) and ds["detectors"].dims == ("detectors",)
    assert_array_equal(ds["lines"].values, np.arange(result.lines))
    assert_array_equal(ds["detectors"].values, np.arange(result.detectors))
    assert ds["lines"].dtype.kind == "i" and ds["detectors"].dtype.kind == "i"
    assert ds["lines"].attrs["long_name"] == "line index n of r_mn = r0 + m r1 + n r2"
    c = ds["charge"].attrs
    assert c["coordinates"] == "sample_y sample_x" and c["grid_mapping"] == "spatial_ref"
    assert ds["restored"].attrs["grid_mapping"] == "spatial_ref"
    assert "units" not in c and "units" not in ds["restored"].attrs   # the result has no radiometric unit


def test_geographic_crs_gives_degrees_east_and_north(result):
    pytest.importorskip("pyproj")
    g = dataclasses.replace(result, crs=_wkt(4326), transform=(1e-5, 0.0, 12.0, 0.0, -1e-5, 45.0))
    ds = g.to_xarray()
    assert (ds["x"].attrs["units"], ds["x"].attrs["standard_name"], ds["x"].attrs["axis"]) == \
        ("degrees_east", "longitude", "X")
    assert (ds["y"].attrs["units"], ds["y"].attrs["standard_name"], ds["y"].attrs["axis"]) == \
        ("degrees_north", "latitude", "Y")
    assert (ds["sample_x"].attrs["units"], ds["sample_y"].attrs["units"]) == ("degrees_east", "degrees_north")
    assert_allclose(ds["x"].values[:2], [12.0 + 0.5e-5, 12.0 + 1.5e-5], rtol=WORLD_RTOL)


def test_us_survey_feet_are_spelled_the_cf_way(result):
    pytest.importorskip("pyproj")
    ds = dataclasses.replace(result, crs=_wkt(2230), transform=TRANSFORM).to_xarray()
    assert ds["x"].attrs["units"] == ds["sample_y"].attrs["units"] == "US_survey_foot"


def test_transform_without_crs_states_no_unit(result):
    ds = dataclasses.replace(result, transform=TRANSFORM).to_xarray()
    for name in ("x", "y", "sample_x", "sample_y"):
        a = ds[name].attrs
        assert "units" not in a and "standard_name" not in a, name
        assert "the input's georeferencing" in a["long_name"], name
    assert ds["x"].attrs["axis"] == "X" and "spatial_ref" not in ds.coords
    assert "grid_mapping" not in ds["charge"].attrs


def test_image_coordinates_carry_the_sensor_length_unit(result):
    ds = dataclasses.replace(result, length_unit="m").to_xarray()
    assert ds["x"].attrs["units"] == ds["sample_x"].attrs["units"] == "m"
    assert ds["x"].attrs["axis"] == "X" and "standard_name" not in ds["x"].attrs
    assert ds.attrs["length_unit"] == "m"
    assert_array_equal(ds["x"].values, np.arange(80) * 1.0)
    plain = result.to_xarray()
    assert "units" not in plain["x"].attrs and "units" not in plain["sample_y"].attrs
    assert "the sensor's length unit" in plain["x"].attrs["long_name"]
    assert "length_unit" not in plain.attrs


@pytest.mark.parametrize("units", ["DN", "reflectance", "W m-2 sr-1 um-1", "1"])
def test_charge_and_restored_carry_the_radiometric_units(result, units):
    ds = dataclasses.replace(result, units=units).to_xarray()
    assert ds["charge"].attrs["units"] == units == ds["restored"].attrs["units"]


# ----------------------------------------------------------------------- nodata
def _masked(result):
    cm = np.zeros((result.lines, result.detectors), dtype=bool)
    cm[0, :3] = True
    cm[-1, -1] = True
    rm = np.zeros(result.restored.shape, dtype=bool)
    rm[:2, :5] = True
    charge, restored = result.charge.copy(), result.restored.copy()
    charge[cm] = np.nan
    restored[rm] = np.nan
    return dataclasses.replace(result, charge=charge, restored=restored, charge_mask=cm, restored_mask=rm)


def test_nodata_masks_become_cf_flag_variables(result, tmp_path):
    m = _masked(result)
    ds = m.to_xarray()
    for var, flag, mask, count in (("charge", "charge_nodata", m.charge_mask, 4),
                                   ("restored", "restored_nodata", m.restored_mask, 10)):
        a = ds[var].attrs
        assert a["ancillary_variables"] == flag and a["nodata_samples"] == count
        f = ds[flag]
        assert f.dtype == np.uint8 and f.dims == ds[var].dims[:2]
        assert_array_equal(f.values, mask.astype(np.uint8))
        assert_array_equal(f.attrs["flag_values"], [0, 1]) and f.attrs["flag_meanings"] == "valid nodata"
        assert_array_equal(np.isnan(ds[var].values), mask)     # the NaN are kept
    # netCDF keeps the flags and the NaN
    path = tmp_path / "masked.nc"
    ds.to_netcdf(path, engine="scipy")
    with xr.open_dataset(path, engine="scipy") as back:
        assert_array_equal(back["charge_nodata"].values, m.charge_mask.astype(np.uint8))
        assert_array_equal(np.isnan(back["restored"].values), m.restored_mask)
        assert back["charge"].attrs["ancillary_variables"] == "charge_nodata"


def test_lazy_nodata_mask_is_not_counted(result):
    da = pytest.importorskip("dask.array")
    m = _masked(result)
    lazy = dataclasses.replace(m, charge_mask=da.from_array(m.charge_mask, chunks=8))
    ds = lazy.to_xarray()
    assert isinstance(ds["charge_nodata"].data, da.Array)
    assert "nodata_samples" not in ds["charge"].attrs and ds["restored"].attrs["nodata_samples"] == 10
    assert_array_equal(ds["charge_nodata"].values, m.charge_mask.astype(np.uint8))


def test_a_mask_of_the_wrong_shape_is_refused(result):
    bad = dataclasses.replace(result, charge_mask=np.zeros((result.lines + 1, result.detectors), dtype=bool))
    with pytest.raises(ValueError, match=r"charge_mask must have the shape \(21, 14\) of charge"):
        bad.to_xarray()


# ----------------------------------------------------------------------- zarr store
def test_chunked_store_opens_with_xarray(tmp_path):
    pytest.importorskip("dask")
    pytest.importorskip("zarr")
    from pushbroom.scale import open_chunked, simulate_chunked

    c = simulate_chunked(_image(), GENERIC, chunks=32)
    ref = c.compute()
    plain = c.to_zarr(tmp_path / "plain.zarr")
    out = c.to_zarr(tmp_path / "s.zarr", consolidated=True)
    # the consolidated store opens as it is; the plain one (open to more arrays) says it has no consolidation
    for opened in (xr.open_zarr(out), xr.open_zarr(plain, consolidated=False)):
        with opened as ds:
            assert ds["charge"].dims == ("lines", "detectors")
            assert ds["restored"].dims == ("y", "x")
            assert ds["positions"].dims == ("lines", "detectors", "xy")
            assert_allclose(ds["charge"].values, ref.charge, rtol=STORE_RTOL)
            assert_allclose(ds["restored"].values, ref.restored, rtol=STORE_RTOL)
            assert_array_equal(ds["positions"].values, ref.positions)
            assert ds.attrs["lines"] == ref.lines and ds.attrs["guard"] is True
    # each array still opens by its path
    for store in (out, plain):
        assert_allclose(open_chunked(store / "charge").compute(), ref.charge, rtol=STORE_RTOL)
        assert open_chunked(store / "restored").shape == (96, 80)


def test_chunked_store_with_bands_and_charge_only(tmp_path):
    pytest.importorskip("dask")
    pytest.importorskip("zarr")
    from pushbroom.scale import simulate_chunked

    img = np.stack([_image(seed=1), _image(seed=2)], axis=-1)
    c = simulate_chunked(img, GENERIC, chunks=32, restored=False)
    c.to_zarr(tmp_path / "b.zarr", consolidated=True)
    with xr.open_zarr(tmp_path / "b.zarr") as ds:
        assert ds["charge"].dims == ("lines", "detectors", "band") and "restored" not in ds
        assert_allclose(ds["charge"].values, c.compute().charge, rtol=STORE_RTOL)
