"""Inputs made as agencies ship them and as users mistype them: what every path keeps, and one-line refusals.

Each file is written at run time (rasterio, tifffile, numpy). The physical
quantities of a georeferenced input (its CRS, transforms, the values' unit,
its nodata) reach every output a run writes, whatever the output format; a
malformed input or an option that cannot apply is one line, exit 2, and no
output folder.
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose

rasterio = pytest.importorskip("rasterio")
from affine import Affine  # noqa: E402

import pushbroom  # noqa: E402
from pushbroom.scene import open_scene  # noqa: E402
from pushbroom_cli.main import main  # noqa: E402

UTM = "EPSG:32633"
#: A rotated 0.5 m grid: a charge transform that composes the file's rotation shows any term dropped.
ROTATED = Affine(0.5 * np.cos(np.radians(20)), -0.5 * np.sin(np.radians(20)), 500000.0,
                 -0.5 * np.sin(np.radians(20)), -0.5 * np.cos(np.radians(20)), 4200000.0)
#: The charge's world positions through float64 affine maps: rounding of a few ulps of 4.2e6 m.
WORLD_ATOL_M = 1e-6
#: One float32 rounding of a value (2**-24 relative), with room for one more.
F32_RTOL = 2 ** -23


def _raster(path, data, *, transform=ROTATED, crs=UTM, nodata=None, units=None, **profile):
    """A one-band GeoTIFF written with rasterio."""
    with rasterio.open(path, "w", driver="GTiff", width=data.shape[1], height=data.shape[0], count=1,
                       dtype=data.dtype.name, crs=crs, transform=transform, nodata=nodata, **profile) as ds:
        ds.write(data[None])
        if units:
            ds.units = (units,)
    return Path(path)


def _scene(shape=(96, 112), dtype=np.uint16, seed=0):
    """Digital numbers of a slanted edge on a little texture."""
    y, x = np.mgrid[:shape[0], :shape[1]]
    edge = (x - shape[1] / 2) * np.cos(0.09) + (y - shape[0] / 2) * np.sin(0.09) > 0
    return (800 + 2400 * edge + 50 * np.random.default_rng(seed).random(shape)).astype(dtype)


def _one_line_error(capsys, command):
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"pushbroom {command}: error: "), err
    return err[0]


# ---------------------------------------------------------------------------- georeference in every format
@pytest.mark.parametrize("fmt", ["tiff", "exr", "npy"])
def test_a_plain_output_format_keeps_the_georeference_in_the_metadata(tmp_path, capsys, fmt):
    """An explicit non-GeoTIFF format: the files hold no georeference, so metadata.json holds all of it."""
    path = _raster(tmp_path / "rot.tif", _scene())
    assert main(["simulate", str(path), "-o", str(tmp_path / "geo"), "-q"]) == 0
    assert main(["simulate", str(path), "-o", str(tmp_path / "flat"), "-q", "--format", fmt]) == 0
    capsys.readouterr()
    geo = json.loads((tmp_path / "geo" / "metadata.json").read_text())["georeference"]
    flat = json.loads((tmp_path / "flat" / "metadata.json").read_text())
    assert flat["georeference"] == geo
    # the recorded charge transform puts sample (line 0, detector 0) at its ground position
    meta_p = flat["pixel_size"]
    r00 = np.load(tmp_path / "flat" / "positions.npy")[0, 0]
    world = Affine(*flat["georeference"]["charge_transform"]) @ (0.5, 0.5)
    assert_allclose(world, ROTATED @ (r00[0] / meta_p + 0.5, r00[1] / meta_p + 0.5), rtol=0, atol=WORLD_ATOL_M)
    with rasterio.open(tmp_path / "geo" / "charge.tif") as ds:
        assert list(ds.transform)[:6] == flat["georeference"]["charge_transform"]


def test_a_plain_picture_has_no_georeference_in_the_metadata(tmp_path, capsys):
    import cv2

    cv2.imwrite(str(tmp_path / "a.png"), _scene((64, 72), np.uint8))
    assert main(["simulate", str(tmp_path / "a.png"), "-o", str(tmp_path / "out"), "-q"]) == 0
    assert "georeference" not in json.loads((tmp_path / "out" / "metadata.json").read_text())


def test_the_chunked_store_records_units_bands_and_nodata(tmp_path, capsys):
    """``--chunks``: the store's attributes carry the values' unit, the length unit, band names and nodata count."""
    zarr = pytest.importorskip("zarr")
    data = _scene((128, 128), np.int16)
    data[:, :12] = -9999
    path = _raster(tmp_path / "k.tif", data, transform=Affine(0.5, 0, 500000, 0, -0.5, 4200000), nodata=-9999,
                   units="K", scales=[0.01], offsets=[-50.0])
    assert main(["simulate", str(path), "-o", str(tmp_path / "out"), "-q", "--chunks", "64",
                 "--preset", "sentinel2_b4", "--no-guard"]) == 0
    attrs = dict(zarr.open_group(str(tmp_path / "out" / "simulation.zarr"), mode="r").attrs)
    assert attrs["value_units"] == "K"
    assert attrs["length_unit"] == "m" and attrs["pixel_size"] == 0.5
    assert attrs["band_names"] == ["band1"]
    assert attrs["nodata_pixels"] == 128 * 12


# ---------------------------------------------------------------------------- malformed arrays
@pytest.mark.parametrize("chunks", [[], ["--chunks", "64"]])
@pytest.mark.parametrize("array, says", [(np.arange(100.0), "got shape (100,)"),
                                         (np.zeros((0, 10)), "shape (0, 10)")])
def test_a_npy_that_is_no_image_is_one_line(tmp_path, capsys, array, says, chunks):
    np.save(tmp_path / "x.npy", array)
    out = tmp_path / "out"
    assert main(["simulate", str(tmp_path / "x.npy"), "-o", str(out), *chunks]) == 2
    line = _one_line_error(capsys, "simulate")
    assert says in line and "nodata everywhere" not in line
    assert not out.exists()


def test_an_empty_array_is_refused_by_its_size(tmp_path):
    np.save(tmp_path / "e.npy", np.zeros((0, 10), np.float32))
    with pytest.raises(ValueError, match=r"holds no pixels \(shape \(0, 10\)\)"):
        open_scene(tmp_path / "e.npy", lazy=False)
    with pytest.raises(ValueError, match=r"holds no pixels \(shape \(0, 10\)\)"):
        pushbroom.edge.measure(tmp_path / "e.npy")


# ---------------------------------------------------------------------------- options that cannot apply
@pytest.mark.parametrize("name", ["a.png", "a.npy", "plain.tif"])
def test_reproject_of_an_input_without_a_crs_is_refused(tmp_path, capsys, name):
    """``--reproject`` on a picture, an array or a plain TIFF: nothing to warp from, refused rather than ignored."""
    import cv2
    import tifffile

    path = tmp_path / name
    data = _scene((64, 72), np.uint16)
    if name.endswith(".png"):
        cv2.imwrite(str(path), data)
    elif name.endswith(".npy"):
        np.save(path, data.astype(np.float32))
    else:
        tifffile.imwrite(path, data, compression="zlib")
    out = tmp_path / "out"
    assert main(["simulate", str(path), "-o", str(out), "--reproject", UTM]) == 2
    line = _one_line_error(capsys, "simulate")
    assert "reproject" in line and str(path) in line
    assert not out.exists()
    with pytest.raises(ValueError, match="reproject"):
        open_scene(path, reproject=UTM)


def test_reproject_of_an_array_is_refused():
    with pytest.raises(ValueError, match="reproject='EPSG:32633': an in-memory source"):
        open_scene(np.ones((8, 8)), reproject=UTM)


# ---------------------------------------------------------------------------- TIFF codecs read_image lacks
def test_read_image_names_the_codec_it_cannot_decode(tmp_path):
    """A plain LZW TIFF: without imagecodecs `read_image` names the codec and the readers that decode it."""
    try:
        import imagecodecs  # noqa: F401
        pytest.skip("imagecodecs is installed: tifffile decodes LZW")
    except ImportError:
        pass
    data = _scene((40, 48))
    path = tmp_path / "lzw.tif"
    with warnings.catch_warnings():   # a plain TIFF: no geotransform, on purpose
        warnings.simplefilter("ignore", rasterio.errors.NotGeoreferencedWarning)
        with rasterio.open(path, "w", driver="GTiff", width=48, height=40, count=1, dtype="uint16",
                           compress="lzw") as ds:
            ds.write(data[None])
    with pytest.raises(ValueError, match=r"compressed with LZW, which read_image decodes only with imagecodecs"):
        pushbroom.io.read_image(path)
    # GDAL reads it, as a photograph: 16-bit codes to [0, 1] (float32 rounding of code / 65535)
    assert_allclose(open_scene(path, lazy=False).data, data / 65535.0, rtol=F32_RTOL, atol=0)


@pytest.mark.parametrize("option, value", [("--seed", "nan"), ("--seed", ""), ("--seed", "-1"),
                                           ("--integration-seconds", "nan"), ("--integration-seconds", "-1")])
def test_a_noise_option_with_a_bad_value_is_refused_without_noise(tmp_path, capsys, option, value):
    """Without --noise the seed and the integration time go unused; a bad value is still one line, exit 2."""
    np.save(tmp_path / "a.npy", _scene((48, 56)).astype(np.float32))
    out = tmp_path / "out"
    assert main(["simulate", str(tmp_path / "a.npy"), "-o", str(out), option, value]) == 2
    line = _one_line_error(capsys, "simulate")
    assert option in line and repr(value) in line
    assert not out.exists()


def test_a_sensor_of_several_arrays_records_one_charge_transform_each(tmp_path, capsys):
    """SPOT 5's two arrays into ``--format npy``: each array's transform puts its samples at their ground positions."""
    path = _raster(tmp_path / "rot.tif", _scene((128, 128)))
    out = tmp_path / "out"
    assert main(["simulate", str(path), "-o", str(out), "-q", "--preset", "spot5_hrg_thr", "--no-guard",
                 "--format", "npy"]) == 0
    meta = json.loads((out / "metadata.json").read_text())
    transforms = meta["georeference"]["charge_transforms"]
    positions = np.load(out / "positions.npy")
    assert len(transforms) == positions.shape[0] == 2
    p = meta["pixel_size"]
    for a, t in enumerate(transforms):
        for line, det in [(0, 0), (positions.shape[1] - 1, positions.shape[2] - 1)]:
            x, y = positions[a, line, det]
            assert_allclose(Affine(*t) @ (det + 0.5, line + 0.5), ROTATED @ (x / p + 0.5, y / p + 0.5),
                            rtol=0, atol=WORLD_ATOL_M)


def test_an_unknown_extension_lists_every_extension_the_commands_read(tmp_path, capsys):
    """The list names the GDAL rasters (``.jp2``, ``.vrt``, ...) that `simulate` and `edge-mtf` read too."""
    path = _raster(tmp_path / "scene.tif", _scene())
    path = path.rename(tmp_path / "scene.gtiff")
    assert main(["simulate", str(path), "-o", str(tmp_path / "out"), "-q"]) == 2
    line = _one_line_error(capsys, "simulate")
    assert "unknown image extension '.gtiff'" in line
    assert all(ext in line for ext in (".jp2", ".vrt", ".tif", ".png", ".npy", "zarr"))


def test_png16_of_digital_numbers_is_refused_rather_than_clipped(tmp_path, capsys):
    """png16 stores [0, 1]: a DN raster (3000 DN) would be saturated white; refused before the work."""
    path = _raster(tmp_path / "dn.tif", _scene(), transform=Affine(0.5, 0, 500000, 0, -0.5, 4200000))
    out = tmp_path / "out"
    assert main(["simulate", str(path), "-o", str(out), "--format", "png16"]) == 2
    line = _one_line_error(capsys, "simulate")
    lo, hi = float(_scene().min()), float(_scene().max())
    assert f"holds values in [{lo:.6g}, {hi:.6g}] and --format png16 stores [0, 1]" in line
    assert not out.exists()


# ---------------------------------------------------------------------------- nodata of the selected bands
@pytest.mark.parametrize("lazy", [False, True])
def test_nodata_comes_from_the_selected_bands_only(tmp_path, lazy):
    """NaN in band 'b' masks 'b', not a selection of 'a' and 'c' (docs/real-data.md sec. 4: any selected band)."""
    data = np.random.default_rng(0).random((3, 64, 72)).astype(np.float32)
    data[1, :, :10] = np.nan
    path = tmp_path / "three.tif"
    with rasterio.open(path, "w", driver="GTiff", width=72, height=64, count=3, dtype="float32", crs=UTM,
                       transform=Affine(0.5, 0, 500000, 0, -0.5, 4200000)) as ds:
        ds.write(data)
        ds.descriptions = ("a", "b", "c")
    def masked(bands):
        m = open_scene(path, lazy=lazy, bands=bands).mask
        return 0 if m is None else int(np.asarray(m).sum())
    assert masked(["a", "c"]) == 0 and masked("a") == 0
    assert masked("b") == masked(["c", "b"]) == masked(None) == 64 * 10


def test_an_infinite_value_in_a_band_not_selected_is_not_an_error(tmp_path):
    data = np.ones((2, 48, 48), np.float32)
    data[1, 5, 5] = np.inf
    path = tmp_path / "two.tif"
    with rasterio.open(path, "w", driver="GTiff", width=48, height=48, count=2, dtype="float32", crs=UTM,
                       transform=Affine(0.5, 0, 500000, 0, -0.5, 4200000)) as ds:
        ds.write(data)
    assert open_scene(path, lazy=False, bands=[0]).mask is None
    with pytest.raises(ValueError, match=r"1 infinite pixel value\(s\) \(first at \(5, 5\)\)"):
        open_scene(path, lazy=False)


# ---------------------------------------------------------------------------- georeferenced without a grid
def _gcp_raster(path, data):
    from rasterio.control import GroundControlPoint

    h, w = data.shape
    gcps = [GroundControlPoint(r, c, 500000 + 0.5 * c, 4200000 - 0.5 * r) for r in (0, h - 1) for c in (0, w - 1)]
    with rasterio.open(path, "w", driver="GTiff", width=w, height=h, count=1, dtype=data.dtype.name, gcps=gcps,
                       crs=UTM) as ds:
        ds.write(data[None])
    return Path(path)


def _rpc_raster(path, data):
    from rasterio.rpc import RPC

    h, w = data.shape
    rpc = RPC(height_off=0, height_scale=100, lat_off=45, lat_scale=0.01, long_off=10, long_scale=0.01,
              line_off=h / 2, line_scale=h / 2, samp_off=w / 2, samp_scale=w / 2,
              line_num_coeff=[0, 0, -1] + [0] * 17, line_den_coeff=[1] + [0] * 19,
              samp_num_coeff=[0, 1] + [0] * 18, samp_den_coeff=[1] + [0] * 19, err_bias=None, err_rand=None)
    with rasterio.open(path, "w", driver="GTiff", width=w, height=h, count=1, dtype=data.dtype.name,
                       rpcs=rpc) as ds:
        ds.write(data[None])
    return Path(path)


@pytest.mark.parametrize("make, says", [(_gcp_raster, "4 ground control points"),
                                        (_rpc_raster, "rational polynomial coefficients (RPCs)")])
def test_a_raster_georeferenced_without_a_grid_is_refused_not_read_as_a_photograph(tmp_path, capsys, make, says):
    """A raw product's DN were read as a 16-bit photograph (code / 65535), its georeference dropped."""
    path = make(tmp_path / "raw.tif", _scene())
    out = tmp_path / "out"
    assert main(["simulate", str(path), "-o", str(out), "--preset", "sentinel2_b4"]) == 2
    line = _one_line_error(capsys, "simulate")
    assert f"is georeferenced by {says}, not by a geotransform" in line and "gdalwarp -t_srs" in line
    assert not out.exists()
    for lazy in (False, True):
        with pytest.raises(ValueError, match=says.replace("(", r"\(").replace(")", r"\)")):
            open_scene(path, lazy=lazy)
