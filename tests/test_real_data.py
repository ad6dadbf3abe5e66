"""Real remote-sensing files, made as agencies ship them (rasterio writes every one), end to end.

Ground scale from the georeference, every GDAL codec, digital numbers kept as
digital numbers, scale/offset, nodata (value, internal mask, alpha, NaN),
georeference in and out, the CLI against the Python API for every input kind,
and one-line refusals of bad files.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose

rasterio = pytest.importorskip("rasterio")
from affine import Affine  # noqa: E402

import pushbroom  # noqa: E402
from pushbroom import Sensor, presets  # noqa: E402
from pushbroom.scene import Scene, open_scene  # noqa: E402
from pushbroom_cli.main import main  # noqa: E402

UTM = "EPSG:32633"
#: A generic sensor in input pixels: pitch and line step that divide nothing, rotated array, oblique scan.
GENERIC = Sensor(pitch=4.3, aperture_length=3.9, aperture_width=3.7, scan_speed=1.1, integration_time=3.1,
                 line_period=3.9, scan_angle=63.0, array_angle=11.0)
#: The engine's float32 rounding of a flat field: a few ulps of float32 at the DN (relative).
F32_FLAT_RTOL = 4e-6
#: Lattice positions through float64 affine maps: rounding of a few ulps of the coordinates.
GROUND_RTOL = 1e-6


def from_origin(x0, y0, dx, dy):
    """The north-up transform of a raster whose top-left corner is (x0, y0) (rasterio's, without its warning)."""
    return Affine(dx, 0.0, x0, 0.0, -dy, y0)


def _smooth(shape, seed=0, sigma=3.0):
    from scipy.ndimage import gaussian_filter

    x = gaussian_filter(np.random.default_rng(seed).random(shape), sigma)
    return (x - x.min()) / (x.max() - x.min())


def _write(path, data, *, dtype=None, transform=None, crs=UTM, nodata=None, **profile):
    """A GeoTIFF (or any GDAL raster by `driver`) written with rasterio, bands last in `data`."""
    arr = np.asarray(data)
    arr = arr[None] if arr.ndim == 2 else np.moveaxis(arr, -1, 0)
    dtype = dtype or arr.dtype.name
    t = from_origin(500000.0, 4000000.0, 0.5, 0.5) if transform is None else transform
    with rasterio.open(path, "w", driver=profile.pop("driver", "GTiff"), width=arr.shape[2], height=arr.shape[1],
                       count=arr.shape[0], dtype=dtype, crs=crs, transform=t, nodata=nodata, **profile) as ds:
        ds.write(arr.astype(dtype))
        for k, name in enumerate(profile.get("_names", ()) or (), start=1):
            ds.set_band_description(k, name)
    return Path(path)


def _one_line_error(capsys, command):
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"pushbroom {command}: error: "), err
    return err[0]


# ---------------------------------------------------------------------------- codecs
CODECS = [
    dict(compress="lzw", tiled=True, blockxsize=64, blockysize=64),
    dict(compress="deflate", predictor=2),
    dict(compress="deflate", predictor=3),
    dict(compress="zstd", tiled=True, blockxsize=128, blockysize=128),
    dict(compress="lzma"),
    dict(compress="packbits"),
    dict(compress="lerc", max_z_error=0.0),
    dict(BIGTIFF="YES", compress="deflate"),
    dict(),                                           # striped, uncompressed
]


@pytest.mark.parametrize("options", CODECS, ids=lambda o: "-".join(f"{k}={v}" for k, v in o.items()) or "plain")
def test_every_lossless_codec_reads_back_exactly(tmp_path, options):
    dn = np.round(_smooth((96, 80)) * 4000 + 100).astype(np.uint16)
    if options.get("predictor") == 3:
        dn = dn.astype(np.float32)
    path = _write(tmp_path / "c.tif", dn, **options)
    scene = open_scene(path, lazy=False)
    assert scene.format == "gdal:GTiff" and scene.encoding == "linear"
    assert_allclose(scene.data, dn, rtol=0, atol=0)            # digital numbers as stored
    assert scene.ground_pixel_size == 0.5 and scene.crs is not None
    lazy = open_scene(path)                                    # out of core: the same values
    assert_allclose(np.asarray(lazy.data.compute()), dn, rtol=0, atol=0)


def test_jpeg_compressed_and_cog_and_jpeg2000(tmp_path):
    dn = np.round(_smooth((256, 256)) * 200 + 20).astype(np.uint8)
    jpeg = _write(tmp_path / "j.tif", dn, compress="jpeg", tiled=True, blockxsize=256, blockysize=256,
                  jpeg_quality=95)
    got = open_scene(jpeg, lazy=False).data
    assert np.max(np.abs(got - dn)) <= 4          # lossy at quality 95: a few DN
    assert open_scene(jpeg, lazy=False).encoding == "linear"   # a georeferenced 8-bit raster is not sRGB
    cog = _write(tmp_path / "g.tif", dn, driver="COG", compress="deflate")
    assert_allclose(open_scene(cog, lazy=False).data, dn, rtol=0, atol=0)
    jp2 = _write(tmp_path / "s.jp2", dn, driver="JP2OpenJPEG", QUALITY="100", REVERSIBLE="YES")
    scene = open_scene(jp2, lazy=False)
    assert scene.format == "gdal:JP2OpenJPEG"
    assert_allclose(scene.data, dn, rtol=0, atol=0)
    assert scene.ground_pixel_size == pytest.approx(0.5, rel=1e-12)


# ---------------------------------------------------------------------------- ground scale
@pytest.mark.parametrize("preset", ["sentinel2_b4", "pleiades_pan", "spot5_hrs", "landsat8_pan"])
def test_ground_scale_comes_from_the_file(tmp_path, capsys, preset):
    """A 0.5 m (a 0.4 m for the 0.7 m sensor's sake, any file scale works) scene: the charge's detector step
    on the ground is the sensor's GSD, whatever unit the preset's lengths are in."""
    info = presets.info(preset)
    unit = info.sensor.length_unit
    gsd = unit.ground_metres(info.sensor.pitch) * info.sensor.pitch
    file_px = gsd / 5.3                      # a file whose pixel size divides nothing
    n = 160
    t = Affine(file_px, 0.0, 500000.0, 0.0, -file_px, 4000000.0)
    path = _write(tmp_path / "s.tif", np.round(_smooth((n, n)) * 3000 + 100).astype(np.uint16), transform=t)
    out = tmp_path / "out"
    assert main(["simulate", str(path), "-o", str(out), "--preset", preset, "--no-guard", "--charge-only"]) == 0
    printed = capsys.readouterr().out
    assert f"detector pitch on the ground {gsd:.6g} m" in printed
    with rasterio.open(out / "charge.tif") as ds:
        g = ds.transform
    step = math.hypot(g.a, g.d)                # one detector along the line, on the ground
    assert step == pytest.approx(gsd, rel=GROUND_RTOL)
    meta = json.loads((out / "metadata.json").read_text())
    assert meta["pixel_size_source"] == "file"
    assert meta["pixel_size"] == pytest.approx(file_px / unit.ground_metres(info.sensor.pitch), rel=1e-12)
    # Python: the same scale from the same file
    r = pushbroom.simulate(str(path), info.sensor, guard=False, restored=False)
    assert r.pixel_size == pytest.approx(meta["pixel_size"], rel=1e-12)
    assert r.crs is not None and r.transform == pytest.approx(tuple(t)[:6])


def test_pixel_size_given_overrides_the_file_with_a_warning(tmp_path, capsys):
    path = _write(tmp_path / "s.tif", np.full((128, 128), 500, np.uint16))
    out = tmp_path / "out"
    assert main(["simulate", str(path), "-o", str(out), "--preset", "sentinel2_b4", "--pixel-size", "2.5",
                 "--no-guard", "--charge-only", "--quiet"]) == 0
    err = capsys.readouterr().err
    assert "warning: --pixel-size 2.5 m disagrees with the file's 0.5 m pixels" in err
    assert json.loads((out / "metadata.json").read_text())["pixel_size"] == 2.5
    from pushbroom.units import PixelSizeWarning

    with pytest.warns(PixelSizeWarning, match="disagrees with the file's 0.5 m"):
        pushbroom.simulate(open_scene(path, lazy=False), presets.load("sentinel2_b4"), pixel_size=2.5,
                           guard=False, restored=False)


def test_rotated_square_pixels_are_handled_exactly(tmp_path):
    """A rotated geotransform: the simulation runs in the image frame; the charge's transform composes it."""
    data = np.round(_smooth((120, 110)) * 3000 + 100).astype(np.uint16)
    c, s_ = math.cos(math.radians(20.0)), math.sin(math.radians(20.0))
    t = Affine(0.5 * c, -0.5 * s_, 500000.0, -0.5 * s_, -0.5 * c, 4000000.0)
    path = _write(tmp_path / "r.tif", data, transform=t)
    s2 = presets.load("sentinel2_b4").replace(pitch=2.3, aperture_length=2.3, aperture_width=2.1, scan_speed=2.7,
                                              factors=())
    r = pushbroom.simulate(str(path), s2, guard=False, restored=False).charge
    ref = pushbroom.simulate(data.astype(np.float32), s2, pixel_size=0.5, guard=False, restored=False)
    assert_allclose(np.asarray(r), ref.charge, rtol=1e-6)
    from pushbroom import geo

    g = geo.charge_transform(ref.positions, input_transform=t, pixel_size=0.5)
    # cell (n, m) centre -> the world position of r_mn through the input's rotated transform
    world = geo.image_to_world(ref.positions[3, 5, 0], ref.positions[3, 5, 1], input_transform=t, pixel_size=0.5)
    assert (g.a * 5.5 + g.b * 3.5 + g.c, g.d * 5.5 + g.e * 3.5 + g.f) == pytest.approx(world, rel=1e-12)


# ---------------------------------------------------------------------------- radiometry
@pytest.mark.parametrize("dtype", ["uint8", "int8", "uint16", "int16", "uint32", "int32", "float32", "float64"])
def test_a_flat_dn_of_every_dtype_stays_that_dn(tmp_path, capsys, dtype):
    dn = {"uint8": 128, "int8": -37, "uint16": 3000, "int16": -1200, "uint32": 3_000_000, "int32": -70_000,
          "float32": 0.2371, "float64": 1234.5678}[dtype]
    path = _write(tmp_path / "f.tif", np.full((96, 96), dn), dtype=dtype)
    out = tmp_path / "out"
    assert main(["simulate", str(path), "-o", str(out), "--preset", "pleiades_pan", "--quiet"]) == 0
    with rasterio.open(out / "charge.tif") as ds:
        charge = ds.read(1)
        assert ds.units == ("DN",) if dtype[0] in "ui" else True
    with rasterio.open(out / "restored.tif") as ds:
        restored = ds.read(1)
    assert_allclose(charge, dn, rtol=F32_FLAT_RTOL)
    assert_allclose(restored, dn, rtol=F32_FLAT_RTOL)
    meta = json.loads((out / "metadata.json").read_text())
    assert meta["input"]["encoding"] == "linear" and meta["input"]["linearised"] is False


def test_scale_and_offset_are_applied_and_recorded(tmp_path, capsys):
    path = tmp_path / "refl.tif"
    _write(path, np.full((96, 96), 2500, np.uint16))
    with rasterio.open(path, "r+") as ds:
        ds.scales, ds.offsets = (1e-4,), (-0.1,)
        ds.units = ("reflectance",)
    scene = open_scene(path, lazy=False)
    assert scene.scale == (1e-4,) and scene.offset == (-0.1,) and scene.units == "reflectance"
    assert_allclose(scene.data, 0.15, rtol=1e-6)
    out = tmp_path / "out"
    assert main(["simulate", str(path), "-o", str(out), "--preset", "pleiades_pan", "--no-guard", "--quiet"]) == 0
    meta = json.loads((out / "metadata.json").read_text())
    assert meta["input"]["scale"] == [1e-4] and meta["input"]["offset"] == [-0.1]
    assert meta["value_units"] == "reflectance"
    with rasterio.open(out / "charge.tif") as ds:
        assert ds.units == ("reflectance",)
        assert_allclose(ds.read(1), 0.15, rtol=F32_FLAT_RTOL)


def test_band_names_come_from_the_file_and_bands_select_them(tmp_path, capsys):
    rgbn = np.stack([np.full((96, 96), v, np.uint16) for v in (100, 200, 300, 400)], axis=-1)
    path = _write(tmp_path / "m.tif", rgbn, _names=("B2", "B3", "B4", "B8"))
    assert open_scene(path, lazy=False).band_names == ("B2", "B3", "B4", "B8")
    out = tmp_path / "out"
    assert main(["simulate", str(path), "-o", str(out), "--preset", "pleiades_pan", "--bands", "B8,B4",
                 "--no-guard", "--quiet"]) == 0
    with rasterio.open(out / "charge.tif") as ds:
        assert ds.descriptions == ("B8", "B4")
        assert_allclose(ds.read(1), 400, rtol=F32_FLAT_RTOL)
        assert_allclose(ds.read(2), 300, rtol=F32_FLAT_RTOL)
    assert main(["simulate", str(path), "-o", str(tmp_path / "o2"), "--bands", "B9", "--quiet"]) == 2
    assert "band 'B9' is not a band of" in _one_line_error(capsys, "simulate")
    # without descriptions, an RGB raster's bands are named by their colour interpretation; alpha is not imaged
    rgba = np.concatenate([rgbn[..., :3], np.full((96, 96, 1), 255, np.uint16)], axis=-1)
    plain = _write(tmp_path / "rgb.tif", rgba, photometric="rgb", alpha="YES")
    scene = open_scene(plain, lazy=False)
    assert scene.band_names == ("red", "green", "blue") and scene.dropped == ("alpha (band 4)",)


# ---------------------------------------------------------------------------- nodata
def _collar_scene(n=256, seed=3):
    truth = (_smooth((n, n), seed=seed, sigma=2.0) * 3000 + 200).astype(np.float64)
    mask = np.zeros((n, n), bool)
    mask[:, :14] = True              # a collar
    mask[100:111, 150:172] = True    # a hole
    return truth, mask


#: Valid samples against the unmasked scene (fraction of the scene's range). The band-limited scene gives every
#: pixel some weight in every sample (docs/real-data.md); measured on this scene: guard off 2.3e-5, guard on
#: 1.9e-3 of the range (4.5e-5 and 2.6e-3 on the page's scene); the bounds allow other fills of rounding.
VALID_RESIDUAL = {False: 1.5e-4, True: 1.2e-2}


@pytest.mark.parametrize("guard", [False, True])
@pytest.mark.parametrize("how", ["value", "internal mask", "alpha", "nan"])
def test_nodata_collar_and_hole(tmp_path, guard, how):
    truth, mask = _collar_scene()
    if how == "nan":
        data = np.where(mask, np.nan, truth).astype(np.float32)
        path = _write(tmp_path / "s.tif", data)
    elif how == "value":
        data = np.where(mask, -9999, np.round(truth)).astype(np.int16)
        path = _write(tmp_path / "s.tif", data, nodata=-9999)
    elif how == "alpha":
        data = np.stack([np.round(truth), np.where(mask, 0, 255)], axis=-1).astype(np.uint16)
        path = _write(tmp_path / "s.tif", data, photometric="minisblack", alpha="YES")
    else:
        data = np.round(truth).astype(np.uint16)
        path = _write(tmp_path / "s.tif", data)
        with rasterio.Env(GDAL_TIFF_INTERNAL_MASK=True), rasterio.open(path, "r+") as ds:
            ds.write_mask(np.where(mask, 0, 255).astype(np.uint8))
    scene = open_scene(path, lazy=False)
    assert scene.band_names == ("band1",) and np.array_equal(scene.mask, mask), how
    reference = np.round(truth) if how != "nan" else truth.astype(np.float32)
    full = pushbroom.simulate(reference.astype(np.float64), GENERIC, guard=guard)
    r = pushbroom.simulate(str(path), GENERIC, guard=guard)
    charge, restored = np.asarray(r.charge), np.asarray(r.restored)
    assert r.nodata_pixels == mask.sum()
    cm, rm = np.asarray(r.charge_mask), np.asarray(r.restored_mask)
    assert 0 < cm.sum() < cm.size and np.isnan(charge[cm]).all() and np.isfinite(charge[~cm]).all()
    assert np.isnan(restored[rm]).all() and np.isfinite(restored[~rm]).all()
    span = float(truth.max() - truth.min())
    assert np.max(np.abs(charge[~cm] - full.charge[~cm])) <= VALID_RESIDUAL[guard] * span
    # every sample whose position lies in the masked region itself is nodata
    pos = full.positions
    inside = mask[np.clip(np.rint(pos[..., 1]).astype(int), 0, 255), np.clip(np.rint(pos[..., 0]).astype(int), 0, 255)]
    assert cm[inside].all()
    # out of core: the same masks and values
    c = pushbroom.scale.simulate_chunked(str(path), GENERIC, guard=guard, chunks=64).compute()
    assert np.array_equal(c.charge_mask, cm) and np.array_equal(c.restored_mask, rm)
    assert_allclose(c.charge[~cm], charge[~cm], rtol=1e-5)


def test_nodata_through_the_command_line_in_memory_and_chunked(tmp_path, capsys):
    truth, mask = _collar_scene(192)
    path = _write(tmp_path / "s.tif", np.where(mask, 0, np.round(truth)).astype(np.uint16), nodata=0)
    mem, chunked = tmp_path / "mem", tmp_path / "chunked"
    assert main(["simulate", str(path), "-o", str(mem), "--sensor", str(_toml(tmp_path)), "--no-guard"]) == 0
    out = capsys.readouterr().out
    assert f"nodata: {mask.sum()} input pixel(s) masked" in out
    assert main(["simulate", str(path), "-o", str(chunked), "--sensor", str(_toml(tmp_path)), "--no-guard",
                 "--chunks", "64", "--quiet"]) == 0
    meta = json.loads((mem / "metadata.json").read_text())
    with rasterio.open(mem / "charge.tif") as ds:
        assert math.isnan(ds.nodata)
        q = ds.read(1)
    assert meta["nodata"]["input_pixels"] == mask.sum() and meta["nodata"]["charge_samples"] == int(np.isnan(q).sum())
    import zarr

    stored = zarr.open_group(str(chunked / "simulation.zarr"), mode="r")["charge"][...]
    assert np.array_equal(np.isnan(stored), np.isnan(q))
    assert_allclose(stored[~np.isnan(q)], q[~np.isnan(q)], rtol=1e-5)


def test_a_declared_nodata_value_that_no_pixel_holds_is_still_declared(tmp_path, capsys):
    """A scene cut from a product with nodata=0 whose pixels all hold data: the outputs declare nodata as the
    product's other scenes do (NaN in the charge, the top code in the DN), and mark no sample."""
    truth, _ = _collar_scene(192)
    path = _write(tmp_path / "s.tif", np.round(truth).astype(np.uint16) + 1, nodata=0)
    r = pushbroom.simulate(str(path), Sensor(2.7, 2.4, 2.2, 1.0, 2.1, 2.3, scan_angle=80.0, array_angle=15.0))
    assert r.nodata_pixels == 0 and r.charge_mask.shape == r.charge.shape and not r.charge_mask.any()
    assert r.restored_mask.shape == r.restored.shape and not r.restored_mask.any()
    assert np.isfinite(r.charge).all()
    out = tmp_path / "out"
    assert main(["simulate", str(path), "-o", str(out), "--sensor", str(_toml(tmp_path)), "--noise", "--seed", "3",
                 "--quiet"]) == 0
    capsys.readouterr()
    with rasterio.open(out / "charge.tif") as ds:
        assert math.isnan(ds.nodata) and np.isfinite(ds.read(1)).all()
    with rasterio.open(out / "restored.tif") as ds:
        assert math.isnan(ds.nodata)
    with rasterio.open(out / "charge_dn.tif") as ds:
        assert ds.nodata == np.iinfo(ds.dtypes[0]).max
    meta = json.loads((out / "metadata.json").read_text())
    assert meta["nodata"]["input_pixels"] == 0 and meta["nodata"]["charge_samples"] == 0
    assert meta["georeference"]["nodata"] == "NaN"
    assert main(["simulate", str(path), "-o", str(tmp_path / "chunked"), "--sensor", str(_toml(tmp_path)),
                 "--chunks", "64", "--quiet"]) == 0
    import zarr

    attrs = zarr.open_group(str(tmp_path / "chunked" / "simulation.zarr"), mode="r").attrs
    assert attrs["nodata"] == "NaN" and attrs["nodata_pixels"] == 0


def _toml(tmp_path) -> Path:
    p = tmp_path / "generic.toml"
    if not p.exists():
        p.write_text(GENERIC.replace(length_unit="px").to_toml())
    return p


def test_auto_never_takes_a_nodata_border_for_an_edge(tmp_path, capsys):
    from pushbroom import targets

    img, rects = targets.square_chart(384, count=2, angles=[4.0, 13.0, 22.0, 37.0], sigma=0.8)
    dn = np.round(img * 3000 + 500).astype(np.uint16)
    dn[:, :40] = 0
    dn[:30, :] = 0
    path = _write(tmp_path / "chart.tif", dn, nodata=0)
    assert main(["edge-mtf", str(path), "--auto", "--json"]) == 0
    got = json.loads(capsys.readouterr().out)
    truth = targets.rectangle_edges(rects)
    assert len(got["edges"]) >= 8
    for e in got["edges"]:      # every measured edge is a side of a square, in metres (0.5 m pixels)
        centre = np.array(e["center"]) / 0.5
        assert min(np.hypot(*(np.array(t["center"]) - centre)) for t in truth) < 40
        assert e["mtf50"] == pytest.approx(float(np.sqrt(np.log(2) / (2 * np.pi ** 2 * 0.8 ** 2))) / 0.5, rel=5e-3)
    reasons = [r["reason"] for r in got["rejected"]]
    assert any(r.startswith("touches nodata") for r in reasons)
    # the border of the data (x = 40 px, y = 30 px) is no measured edge
    for e in got["edges"]:
        c = np.array(e["center"]) / 0.5
        assert not (abs(c[0] - 40) < 3 or abs(c[1] - 30) < 3)


# ---------------------------------------------------------------------------- every input kind
def test_the_cli_and_python_agree_for_every_input_kind(tmp_path, capsys):
    xr = pytest.importorskip("xarray")
    da = pytest.importorskip("dask.array")
    pytest.importorskip("rioxarray")        # the DataArray's CRS
    truth, mask = _collar_scene(160)
    data = np.where(mask, np.nan, truth).astype(np.float32)
    tif = _write(tmp_path / "s.tif", data)
    np.save(tmp_path / "s.npy", data)
    s = presets.load("sentinel2_b4").replace(pitch=2.3, aperture_length=2.3, aperture_width=2.1, scan_speed=2.7,
                                             scan_angle=71.0, array_angle=9.0, factors=())
    sensor_file = tmp_path / "m.toml"
    sensor_file.write_text(s.to_toml())
    assert main(["simulate", str(tif), "-o", str(tmp_path / "cli"), "--sensor", str(sensor_file), "--no-guard",
                 "--quiet"]) == 0
    with rasterio.open(tmp_path / "cli" / "charge.tif") as ds:
        cli = ds.read(1)
    t = from_origin(500000.0, 4000000.0, 0.5, 0.5)
    arr = xr.DataArray(data, dims=("y", "x"), coords={"y": 4000000.0 - 0.5 * (np.arange(160) + 0.5),
                                                        "x": 500000.0 + 0.5 * (np.arange(160) + 0.5)})
    arr = arr.rio.write_crs(UTM)
    kinds = {
        "path": str(tif),
        "scene": open_scene(tif, lazy=False),
        "ndarray + pixel size": (data, 0.5),
        # a caller's dask array is not read ahead: its nodata is declared (a Scene with a mask)
        "dask + mask + pixel size": (Scene(data=da.from_array(data, chunks=64), mask=np.isnan(data)), 0.5),
        "npy path + pixel size": (str(tmp_path / "s.npy"), 0.5),
        "zarr store + pixel size": (str(_zarr(tmp_path / "s.zarr", data)), 0.5),
        "DataArray": arr,
    }
    for name, given in kinds.items():
        image, p = given if isinstance(given, tuple) else (given, None)
        r = pushbroom.simulate(image, s, guard=False, pixel_size=p)
        q = np.asarray(r.charge)
        assert np.array_equal(np.isnan(q), np.isnan(cli)), name
        assert_allclose(q[~np.isnan(cli)], cli[~np.isnan(cli)], rtol=1e-5, err_msg=name)
    assert pushbroom.simulate(str(tif), s, guard=False).transform == pytest.approx(tuple(t)[:6])


def _zarr(path, data):
    import zarr

    zarr.create_array(str(path), shape=data.shape, chunks=(64, 64), dtype=data.dtype)[...] = data
    return path


def test_chunked_cli_store_opens_with_xarray(tmp_path, capsys):
    xr = pytest.importorskip("xarray")
    truth, mask = _collar_scene(160)
    path = _write(tmp_path / "s.tif", np.where(mask, 0, np.round(truth)).astype(np.uint16), nodata=0)
    out = tmp_path / "out"
    assert main(["simulate", str(path), "-o", str(out), "--sensor", str(_toml(tmp_path)), "--no-guard",
                 "--chunks", "64", "--noise", "--seed", "2", "--quiet"]) == 0
    ds = xr.open_zarr(out / "simulation.zarr")
    assert ds["charge"].dims == ("lines", "detectors") and ds["restored"].dims == ("y", "x")
    assert ds["charge_dn"].dims == ("lines", "detectors")
    assert int(np.isnan(ds["charge"].values).sum()) > 0


def test_restore_of_samples_with_nodata(tmp_path):
    """A product pixel that a nodata sample reaches is NaN; the others are the product of the whole scene."""
    from pushbroom.restore import restore

    truth, mask = _collar_scene(320)
    s = Sensor.from_fill_factors(4.0, scan_angle=80.0, array_angle=10.0)
    r = pushbroom.simulate(np.where(mask, np.nan, truth), s, guard=False, restored=False)
    full = pushbroom.simulate(truth, s, guard=False, restored=False)
    for kernel, tol in (("keys", 1e-5), ("exact", 4e-3)):   # 3x the residuals measured: 2e-6, 1.2e-3
        p = restore(r.charge, r.positions, s, kernel=kernel)
        ref = restore(full.charge, full.positions, s, kernel=kernel)
        assert 0 < p.mask.mean() < 1 and np.isnan(p.image[p.mask]).all()
        span = float(truth.max() - truth.min())
        assert np.max(np.abs(p.image[~p.mask] - ref.image[~p.mask])) <= tol * span, kernel


def test_a_dataarray_keeps_line_offsets_and_smear():
    xr = pytest.importorskip("xarray")
    img = _smooth((96, 96), seed=8)
    arr = xr.DataArray(img, dims=("y", "x"))
    lines = 12
    offsets = np.column_stack([np.linspace(0, 0.7, lines), np.linspace(0, -0.4, lines)])
    smear = np.full((lines, 2), 0.3)
    a = pushbroom.simulate(arr, GENERIC, lines=lines, line_offsets=offsets, line_smear=smear)
    b = pushbroom.simulate(img, GENERIC, lines=lines, line_offsets=offsets, line_smear=smear)
    assert_allclose(a.charge, b.charge, rtol=0, atol=0)
    assert not np.allclose(a.charge, pushbroom.simulate(img, GENERIC, lines=lines).charge)


# ---------------------------------------------------------------------------- bad files
def _tiff_with_tags(path, data, *, pixel_scale=(0.5, 0.5, 0.0), tie=(0, 0, 0, 500000.0, 4000000.0, 0.0),
                    nodata=None, epsg=32633):
    """A GeoTIFF written tag by tag (tifffile), for what GDAL itself refuses to write."""
    import tifffile

    keys = [1, 1, 0, 3, 1024, 0, 1, 1, 1025, 0, 1, 1, 3072, 0, 1, epsg]
    tags = [(33550, "d", 3, tuple(pixel_scale), False), (33922, "d", 6, tuple(tie), False),
            (34735, "H", len(keys), tuple(keys), False)]
    if nodata is not None:
        tags.append((42113, "s", 0, str(nodata), False))
    tifffile.imwrite(path, data, extratags=tags, photometric="minisblack")
    return Path(path)


@pytest.mark.parametrize("case, fragment", [
    ("geographic", "geographic CRS (degrees)"),
    ("zero transform", "degenerate (pixels of zero area)"),
    ("nan transform", "geotransform is not finite"),
    ("all nodata", "nodata everywhere"),
    ("nodata not representable", "nodata value -9999.0 cannot be represented in uint8"),
    ("non-square", "pixels are not square"),
])
def test_bad_files_get_one_line_and_nothing_written(tmp_path, capsys, case, fragment):
    data = np.full((64, 64), 100, np.uint8)
    path = tmp_path / "bad.tif"
    if case == "geographic":
        _write(path, data, crs="EPSG:4326", transform=from_origin(14.0, 45.0, 1e-5, 1e-5))
    elif case == "zero transform":
        _tiff_with_tags(path, data, pixel_scale=(0.0, 0.0, 0.0))
    elif case == "nan transform":
        _tiff_with_tags(path, data, pixel_scale=(float("nan"), float("nan"), 0.0))
    elif case == "all nodata":
        _write(path, data, nodata=100)
    elif case == "nodata not representable":
        _tiff_with_tags(path, data, nodata=-9999)
    else:
        _write(path, data, transform=Affine(0.5, 0.0, 500000.0, 0.0, -0.7, 4000000.0))
    before = sorted(os.listdir(tmp_path))
    assert main(["simulate", str(path), "-o", str(tmp_path / "out"), "--preset", "sentinel2_b4"]) == 2
    assert fragment in _one_line_error(capsys, "simulate")
    assert sorted(os.listdir(tmp_path)) == before


def test_reproject_a_geographic_scene(tmp_path, capsys):
    """--reproject warps a scene in degrees to a projected CRS on square pixels, then its scale is metres."""
    data = np.round(_smooth((200, 200)) * 3000 + 100).astype(np.uint16)
    deg = 0.5 / 111320.0                     # ~0.5 m at the equator
    path = _write(tmp_path / "ll.tif", data, crs="EPSG:4326", transform=from_origin(15.0, 0.001, deg, deg))
    out = tmp_path / "out"
    assert main(["simulate", str(path), "-o", str(out), "--preset", "sentinel2_b4", "--no-guard"]) == 2
    assert "--reproject EPSG:<code>" in _one_line_error(capsys, "simulate")
    assert main(["simulate", str(path), "-o", str(out), "--preset", "sentinel2_b4", "--no-guard",
                 "--reproject", "EPSG:32633", "--quiet"]) == 0
    meta = json.loads((out / "metadata.json").read_text())
    assert meta["pixel_size_source"] == "file" and meta["pixel_size"] == pytest.approx(0.5, rel=0.02)
    with rasterio.open(out / "restored.tif") as ds:
        assert ds.crs.to_epsg() == 32633 and ds.transform.a == pytest.approx(-ds.transform.e, rel=1e-12)
    scene = open_scene(path, reproject="EPSG:32633")
    assert not scene.geographic and scene.ground_pixel_size == pytest.approx(0.5, rel=0.02)
    with pytest.raises(ValueError, match="projected CRS"):
        open_scene(path, reproject="EPSG:4326")


def test_a_fifo_as_input_is_refused_without_opening_it(tmp_path, capsys):
    fifo = tmp_path / "scene.tif"
    os.mkfifo(fifo)
    assert main(["simulate", str(fifo), "-o", str(tmp_path / "out")]) == 2    # an open would block: never opened
    assert "is a FIFO, not a file" in _one_line_error(capsys, "simulate")
    with pytest.raises(ValueError, match="is a FIFO"):
        open_scene(fifo)


@pytest.mark.parametrize("noise", [False, True])
def test_restore_command_keeps_nodata_from_the_charge_and_the_dn(tmp_path, capsys, noise):
    """simulate a scene with a nodata collar (charge GeoTIFF, or DN with their nodata code), then restore it:
    the product's nodata pixels are NaN and declared, the others hold the scene's values."""
    truth, mask = _collar_scene(256)
    path = _write(tmp_path / "s.tif", np.where(mask, 0, np.round(truth)).astype(np.uint16), nodata=0)
    sim, prod = tmp_path / "sim", tmp_path / "prod"
    extra = ["--noise", "--seed", "3", "--electrons-per-unit", "10", "--adc-gain", "1"] if noise else []
    assert main(["simulate", str(path), "-o", str(sim), "--sensor", str(_toml(tmp_path)), "--no-guard",
                 "--charge-only", "--quiet", *extra]) == 0
    if noise:
        with rasterio.open(sim / "charge_dn.tif") as ds:
            dn = ds.read(1)
            assert ds.nodata == 65535 and (dn == 65535).any() and dn[dn != 65535].max() < 65535
    assert main(["restore", str(sim), "-o", str(prod), "--kernel", "keys", "--quiet"]) == 0
    with rasterio.open(prod / "product.tif") as ds:
        p = ds.read(1)
        assert math.isnan(ds.nodata)
    assert 0 < np.isnan(p).mean() < 0.5
    valid = p[~np.isnan(p)]
    assert truth.min() * 0.9 < np.median(valid) < truth.max() * 1.1     # the scene's DN, not a code or 0
