"""GeoTIFF writers (pushbroom.geo): nodata, band names, units, compression, tiling and COG, read back with rasterio."""

from __future__ import annotations

import math
import os
from types import SimpleNamespace

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

rasterio = pytest.importorskip("rasterio")
from affine import Affine  # noqa: E402  (rasterio's dependency)
from rasterio.crs import CRS  # noqa: E402

from pushbroom import geo  # noqa: E402

CRS_UTM33 = "EPSG:32633"
#: 0.5 m pixels, slightly rotated and sheared: a general GDAL geotransform
TRANSFORM = Affine(0.5, 0.1, 500000.0, 0.1, -0.5, 4000000.0)

DTYPES = [np.uint8, np.uint16, np.int16, np.float32, np.float64]
#: a nodata value each type stores exactly (an extreme of the range for the integers)
NODATA = {np.uint8: 255, np.uint16: 0, np.int16: -32768, np.float32: -9999.0, np.float64: -1e30}
BANDS = [
    (1, None, None),
    (1, ["pan"], "reflectance"),
    (3, ["red", "green", "blue"], "W m-2 sr-1 um-1"),
]


def _image(dtype, shape, nodata=None, seed=0):
    """Values over the whole range of `dtype` (floats: many magnitudes, signed zero, infinities, subnormals),
    with some pixels at `nodata`."""
    rng = np.random.default_rng(seed)
    dtype = np.dtype(dtype)
    if dtype.kind in "ui":
        info = np.iinfo(dtype)
        img = rng.integers(info.min, info.max, size=shape, endpoint=True, dtype=dtype)
        img.flat[:4] = (info.min, info.max, 0, 1)
    else:
        info = np.finfo(dtype)
        img = (rng.standard_normal(shape) * 10.0 ** rng.integers(-30, 30, size=shape)).astype(dtype)
        img.flat[:6] = (np.inf, -np.inf, -0.0, info.smallest_subnormal, info.max, info.tiny)
    if nodata is not None:
        img.flat[10:20] = nodata
    return img


def _read(path):
    with rasterio.open(path) as ds:
        data = ds.read()
        meta = SimpleNamespace(
            dtypes=ds.dtypes, nodata=ds.nodata, descriptions=ds.descriptions, units=ds.units, crs=ds.crs,
            transform=ds.transform, profile=ds.profile, overviews=ds.overviews(1), count=ds.count,
            structure=ds.tags(ns="IMAGE_STRUCTURE"),
        )
    image = data[0] if data.shape[0] == 1 else np.moveaxis(data, 0, -1)
    return image, meta


def _assert_nodata(got, want):
    if want is None:
        assert got is None
    elif math.isnan(want):
        assert isinstance(got, float) and math.isnan(got)
    else:
        assert got == want


def _cases():
    for dtype in DTYPES:
        values = [None, NODATA[dtype]] + ([math.nan] if np.dtype(dtype).kind == "f" else [])
        for nodata in values:
            for bands in BANDS:
                for cog in (False, True):
                    yield pytest.param(dtype, nodata, bands, cog,
                                       id=f"{np.dtype(dtype).name}-nodata{nodata}-{bands[0]}band"
                                          f"{'-named' if bands[1] else ''}-{'cog' if cog else 'gtiff'}")


@pytest.mark.parametrize("dtype, nodata, bands, cog", list(_cases()))
def test_round_trip_is_exact_with_all_metadata(tmp_path, dtype, nodata, bands, cog):
    count, names, units = bands
    shape = (37, 41) if count == 1 else (37, 41, count)
    img = _image(dtype, shape, nodata)
    out = tmp_path / "img.tif"
    geo.write_geotiff(out, img, transform=TRANSFORM, crs=CRS_UTM33, nodata=nodata, band_names=names, units=units,
                      cog=cog)
    back, m = _read(out)
    assert back.dtype == np.dtype(dtype) and m.dtypes == (np.dtype(dtype).name,) * count
    assert_array_equal(back, img, strict=True)  # NaN == NaN, -0.0, infinities, subnormals: bit for bit
    assert np.array_equal(np.signbit(back), np.signbit(img))
    _assert_nodata(m.nodata, nodata)
    assert m.descriptions == (tuple(names) if names else (None,) * count)
    assert m.units == ((units,) * count if units else (None,) * count)
    assert m.crs == CRS.from_epsg(32633)
    assert tuple(m.transform) == tuple(TRANSFORM)
    assert m.structure["COMPRESSION"] == "DEFLATE"
    assert m.structure["PREDICTOR"] == "2"  # every type: tifffile decodes it alone
    assert (m.structure.get("LAYOUT") == "COG") is cog
    assert m.profile["tiled"] is cog  # a small GTiff is in strips; a COG is always tiled
    assert m.overviews == []
    assert sorted(os.listdir(tmp_path)) == ["img.tif"]  # no temporary, no .aux.xml


@pytest.mark.parametrize("dtype, nodata", [(np.float32, math.nan), (np.float64, None), (np.uint16, 0),
                                           (np.int16, -32768)])
def test_cog_of_600_by_700_has_tiles_and_internal_overviews(tmp_path, dtype, nodata):
    img = _image(dtype, (600, 700, 3), nodata, seed=3)
    out = tmp_path / "scene_cog.tif"
    geo.write_geotiff(out, img, transform=TRANSFORM, crs=CRS_UTM33, nodata=nodata, band_names=["b1", "b2", "b3"],
                      units="DN", cog=True)
    back, m = _read(out)
    assert_array_equal(back, img, strict=True)
    assert m.structure["LAYOUT"] == "COG" and m.structure["COMPRESSION"] == "DEFLATE"
    assert m.structure["PREDICTOR"] == "2"
    assert m.profile["tiled"] is True and (m.profile["blockxsize"], m.profile["blockysize"]) == (512, 512)
    assert m.overviews == [2]  # one level, down to a single 512 x 512 tile
    assert m.descriptions == ("b1", "b2", "b3") and m.units == ("DN",) * 3
    _assert_nodata(m.nodata, nodata)
    assert m.crs == CRS.from_epsg(32633) and tuple(m.transform) == tuple(TRANSFORM)
    with rasterio.open(out, overview_level=0) as ov:
        assert (ov.height, ov.width, ov.count) == (300, 350, 3)
        t = TRANSFORM  # twice the pixel steps, the same corner
        assert tuple(ov.transform)[:6] == (2 * t.a, 2 * t.b, t.c, 2 * t.d, 2 * t.e, t.f)
        assert ov.read().dtype == np.dtype(dtype)
    assert sorted(os.listdir(tmp_path)) == ["scene_cog.tif"]


def test_cog_overviews_average_2_by_2_blocks_and_skip_nodata(tmp_path):
    img = np.random.default_rng(8).random((600, 700))
    img[100:102, 200:202] = np.nan  # a whole block of nodata
    img[300, 400] = np.nan  # one pixel of a block
    out = tmp_path / "avg.tif"
    geo.write_geotiff(out, img, transform=TRANSFORM, crs=CRS_UTM33, nodata=math.nan, cog=True)
    with rasterio.open(out, overview_level=0) as ov:
        level = ov.read(1)
    blocks = img.reshape(300, 2, 350, 2).transpose(0, 2, 1, 3).reshape(300, 350, 4)
    valid = ~np.isnan(blocks)
    want = np.where(valid, blocks, 0.0).sum(axis=-1) / np.maximum(valid.sum(axis=-1), 1)
    assert np.isnan(level[50, 100])
    assert_allclose(level[150, 200], want[150, 200], rtol=1e-12)  # the mean of the three valid pixels
    keep = valid.any(axis=-1)
    assert_allclose(level[keep], want[keep], rtol=1e-12)


def test_gtiff_is_tiled_256_when_both_sides_reach_256(tmp_path):
    for shape, tiled in [((256, 300), True), ((600, 700), True), ((255, 700), False), ((700, 100), False)]:
        out = tmp_path / f"t{shape[0]}x{shape[1]}.tif"
        img = _image(np.float32, shape)
        geo.write_geotiff(out, img, transform=TRANSFORM, crs=CRS_UTM33)
        back, m = _read(out)
        assert_array_equal(back, img, strict=True)
        assert m.profile["tiled"] is tiled, shape
        if tiled:
            assert (m.profile["blockxsize"], m.profile["blockysize"]) == (256, 256)
        assert m.overviews == [] and "LAYOUT" not in m.structure


@pytest.mark.parametrize("compress, tag", [("lzw", "LZW"), ("LZW", "LZW"), ("none", None), (None, None)])
def test_other_lossless_compressions(tmp_path, compress, tag):
    img = _image(np.int16, (300, 280), -32768)
    for cog in (False, True):
        out = tmp_path / f"c{cog}.tif"
        geo.write_geotiff(out, img, transform=TRANSFORM, crs=CRS_UTM33, nodata=-32768, compress=compress, cog=cog)
        back, m = _read(out)
        assert_array_equal(back, img, strict=True)
        assert m.structure.get("COMPRESSION") == tag
        assert m.structure.get("PREDICTOR") == ("2" if tag else None)


def test_charge_and_restored_writers_take_the_same_options(tmp_path):
    rng = np.random.default_rng(5)
    n, m = np.mgrid[0:20, 0:30]
    pos = np.stack([0.25 + 1.0 * m + 0.5 * n, 0.75 + 2.0 * n], axis=-1)
    charge = rng.random((20, 30)).astype(np.float32)
    charge[0, :5] = np.nan
    res = SimpleNamespace(charge=charge, positions=pos, pixel_size=1.0, restored=rng.random((24, 32, 3)))
    geo.write_charge_geotiff(tmp_path / "charge.tif", res, input_transform=TRANSFORM, crs=CRS_UTM33,
                             nodata=math.nan, band_names=["pan"], units="electrons", cog=True)
    back, meta = _read(tmp_path / "charge.tif")
    assert_array_equal(back, charge, strict=True)
    assert math.isnan(meta.nodata) and meta.descriptions == ("pan",) and meta.units == ("electrons",)
    assert meta.structure["LAYOUT"] == "COG"
    want = geo.charge_transform(pos, input_transform=TRANSFORM, pixel_size=1.0)
    assert tuple(meta.transform) == tuple(want)
    geo.write_restored_geotiff(tmp_path / "restored.tif", res, input_transform=TRANSFORM, crs=CRS_UTM33,
                               nodata=-1.0, band_names=["red", "green", "blue"], units="reflectance")
    back, meta = _read(tmp_path / "restored.tif")
    assert_array_equal(back, res.restored, strict=True)
    assert meta.nodata == -1.0 and meta.descriptions == ("red", "green", "blue")
    assert meta.units == ("reflectance",) * 3 and "LAYOUT" not in meta.structure
    assert tuple(meta.transform) == tuple(TRANSFORM) and meta.crs == CRS.from_epsg(32633)
    assert sorted(os.listdir(tmp_path)) == ["charge.tif", "restored.tif"]


@pytest.mark.parametrize("cog", [False, True])
@pytest.mark.parametrize(
    "dtype, bands, kwargs, match",
    [
        (np.uint16, 1, {"nodata": -1}, r"nodata=-1 cannot be represented exactly in the image's data type uint16"),
        (np.uint16, 1, {"nodata": math.nan}, r"nodata=nan: NaN is a nodata value for float data only.*uint16"),
        (np.uint8, 1, {"nodata": 256}, r"nodata=256 cannot be represented exactly .* uint8 \(integers 0 to 255\)"),
        (np.int16, 1, {"nodata": 0.5}, r"nodata=0.5 cannot be represented exactly .* int16"),
        (np.float32, 1, {"nodata": 1e40}, r"nodata=1e\+40 cannot be represented exactly .* float32"),
        (np.float32, 1, {"nodata": 0.1}, r"nodata=0.1 cannot be represented exactly .* float32"),
        (np.float64, 1, {"nodata": 10**400}, r"nodata=10+ cannot be represented exactly .* float64"),
        (np.float32, 1, {"nodata": 2**24 + 1}, r"nodata=16777217 cannot be represented exactly .* float32"),
        (np.float32, 1, {"nodata": "nan"}, r"nodata must be a number or NaN, got 'nan'"),
        (np.uint16, 3, {"band_names": ["a", "b"]}, r"band_names must name each of the 3 bands, got 2 names"),
        (np.uint16, 1, {"band_names": "pan"}, r"band_names must be a sequence of str, one per band, got 'pan'"),
        (np.uint16, 3, {"band_names": ["a", "b", 3]}, r"band_names must be a sequence of str"),
        (np.uint16, 1, {"units": 1.0}, r"units must be a str"),
        (np.uint16, 1, {"compress": "jpeg"}, r"compress must be one of deflate, .* \(lossless\), got 'jpeg'"),
    ],
)
def test_bad_options_are_refused_before_anything_is_written(tmp_path, dtype, bands, kwargs, match, cog):
    img = _image(dtype, (40, 30) if bands == 1 else (40, 30, bands))
    with pytest.raises(ValueError, match=match):
        geo.write_geotiff(tmp_path / "bad.tif", img, transform=TRANSFORM, crs=CRS_UTM33, cog=cog, **kwargs)
    assert os.listdir(tmp_path) == []  # no file, no hidden temporary
    with pytest.raises(ValueError, match=match):
        geo.write_restored_geotiff(tmp_path / "bad.tif", img, input_transform=TRANSFORM, crs=CRS_UTM33, cog=cog,
                                   **kwargs)
    assert os.listdir(tmp_path) == []


def test_bad_options_leave_an_existing_file_as_it_was(tmp_path):
    out = tmp_path / "x.tif"
    geo.write_geotiff(out, np.ones((8, 9), np.uint16), transform=TRANSFORM, crs=CRS_UTM33)
    before = out.read_bytes()
    with pytest.raises(ValueError, match="nodata=-1"):
        geo.write_geotiff(out, np.zeros((8, 9), np.uint16), transform=TRANSFORM, crs=CRS_UTM33, nodata=-1,
                          overwrite=True)
    assert out.read_bytes() == before and os.listdir(tmp_path) == ["x.tif"]


def test_a_failed_cog_copy_leaves_no_file_and_no_temporary(tmp_path, monkeypatch):
    import rasterio.shutil
    from rasterio.errors import RasterioIOError

    seen = []

    def failing_copy(src, dst, **kwargs):
        seen.append((os.path.basename(src.name), os.path.basename(str(dst)), kwargs))
        with open(dst, "wb") as f:  # a partial output, then GDAL's error
            f.write(b"II*\0partial")
        raise RasterioIOError("Write failed")

    monkeypatch.setattr(rasterio.shutil, "copy", failing_copy)
    out = tmp_path / "cog.tif"
    with pytest.raises(OSError, match=f"cannot write {str(out)!r}: Write failed"):
        geo.write_geotiff(out, _image(np.float32, (64, 64)), transform=TRANSFORM, crs=CRS_UTM33, cog=True)
    assert os.listdir(tmp_path) == []
    (src, dst, kwargs), = seen
    assert src != dst and src.startswith(".cog.tif.") and dst.startswith(".cog.tif.")  # two hidden temporaries
    assert kwargs["driver"] == "COG" and kwargs["compress"] == "deflate" and kwargs["predictor"] == "STANDARD"


@pytest.mark.parametrize("cog", [False, True])
@pytest.mark.parametrize("dtype", DTYPES)
def test_files_decode_with_tifffile_alone(tmp_path, dtype, cog):
    # pushbroom.io reads TIFFs with tifffile, which decodes deflate and predictor 2 without imagecodecs
    tifffile = pytest.importorskip("tifffile")
    from pushbroom.io import read_image

    img = _image(dtype, (300, 260, 3))
    out = tmp_path / "t.tif"
    geo.write_geotiff(out, img, transform=TRANSFORM, crs=CRS_UTM33, band_names=["a", "b", "c"], cog=cog)
    assert_array_equal(tifffile.imread(out), img, strict=True)
    assert read_image(out, linear=True).data.shape == img.shape


def test_cog_honours_the_umask(tmp_path):
    old = os.umask(0o027)
    try:
        geo.write_geotiff(tmp_path / "g.tif", _image(np.uint8, (40, 30)), transform=TRANSFORM, crs=CRS_UTM33, cog=True)
    finally:
        os.umask(old)
    assert (tmp_path / "g.tif").stat().st_mode & 0o777 == 0o640
    assert os.listdir(tmp_path) == ["g.tif"]


def test_default_output_keeps_the_old_types_and_no_metadata(tmp_path):
    # bool and int8 are stored as float64 as before; no nodata, names or units unless asked
    for dtype in (np.bool_, np.int8):
        out = tmp_path / f"{np.dtype(dtype).name}.tif"
        img = (np.arange(20).reshape(4, 5) % 2).astype(dtype)
        geo.write_geotiff(out, img, transform=TRANSFORM, crs=CRS_UTM33)
        back, m = _read(out)
        assert m.dtypes == ("float64",) and m.nodata is None and m.descriptions == (None,) and m.units == (None,)
        assert_array_equal(back, img.astype(np.float64), strict=True)
