"""Quick-look pictures: the stretch puts the chosen percentiles on codes 0 and
255, the codes are the sRGB encoding of the stretched values, large and
dask-backed images are block-averaged, and `pushbroom simulate` writes one per
image (in memory and with --chunks) with the stretch in its metadata."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_array_equal

from pushbroom import Sensor, simulate
from pushbroom.colour import linear_to_srgb, srgb_to_linear
from pushbroom.quicklook import quicklook, write_quicklook
from pushbroom_cli.main import main

#: Half an 8-bit step of the sRGB code, as a linear value: the curve's
#: smallest slope on [0, 1] is d srgb / dL = 1.055 / 2.4 = 0.44 at L = 1.
CODE_LINEAR_STEP = 0.5 / 255 / 0.44
#: float64 rounding of the stretch (value - low) / (high - low).
STRETCH_RTOL = 1e-12

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
#: An oblique sensor whose pitch and line spacing divide nothing in the frame.
OBLIQUE = Sensor(pitch=3.3, aperture_length=3.0, aperture_width=3.1, scan_speed=1.0,
                 integration_time=2.6, line_period=3.7, scan_angle=63.0, array_angle=12.0)


def _png_codes(path: Path) -> np.ndarray:
    import cv2

    raw = np.fromfile(path, dtype=np.uint8)
    codes = cv2.imdecode(raw, cv2.IMREAD_UNCHANGED)
    return codes[..., ::-1] if codes.ndim == 3 else codes


def _png_header(path: Path) -> dict:
    data = path.read_bytes()
    assert data[:8] == PNG_MAGIC
    chunks, k = [], 8
    while k < len(data):
        n = int.from_bytes(data[k:k + 4], "big")
        chunks.append(data[k + 4:k + 8])
        k += 12 + n
    return {"bit_depth": data[24], "colour_type": data[25], "chunks": chunks}


@pytest.fixture
def noise():
    rng = np.random.default_rng(11)
    return rng.gamma(2.0, 0.3, size=(150, 173))


# ----------------------------------------------------------------------- the stretch
def test_percentiles_land_on_0_and_255(noise):
    q = quicklook(noise)
    lo, hi = np.percentile(noise, [0.5, 99.5])
    assert (q.low, q.high) == (lo, hi)
    assert q.codes.dtype == np.uint8 and q.codes.shape == noise.shape
    assert np.all(q.codes[noise <= lo] == 0) and np.all(q.codes[noise >= hi] == 255)
    # nothing between the 1st and the 99th percentile is clipped
    inner = (noise > np.percentile(noise, 1.0)) & (noise < np.percentile(noise, 99.0))
    assert q.codes[inner].min() >= 1 and q.codes[inner].max() <= 254
    # about 0.5 % of the pixels at each end (the curve's last half-code adds ~0.45 % at 255)
    assert 0.005 <= np.mean(q.codes == 0) <= 0.006
    assert 0.005 <= np.mean(q.codes == 255) <= 0.0105


def test_codes_are_the_srgb_encoding_of_the_stretch(noise):
    q = quicklook(noise, percentiles=(2.0, 97.0))
    t = np.clip((noise - q.low) / (q.high - q.low), 0.0, 1.0)
    assert_array_equal(q.codes, np.rint(255 * linear_to_srgb(t)).astype(np.uint8))
    # decoding the codes gives the values back within half a code step
    inside = (noise > q.low) & (noise < q.high)
    back = q.low + srgb_to_linear(q.codes / 255.0) * (q.high - q.low)
    assert np.max(np.abs(back - noise)[inside]) <= CODE_LINEAR_STEP * (q.high - q.low)
    meta = q.metadata()
    assert meta["percentiles"] == [2.0, 97.0] and meta["low"] == q.low and meta["high"] == q.high
    assert meta["stretch"] == "linear" and "sRGB" in meta["encoding"] and meta["decimation"] == [1, 1]


def test_flat_field_is_mid_grey():
    q = quicklook(np.full((9, 7), 3.25))
    assert q.low == q.high == 3.25
    assert np.all(q.codes == round(255 * float(linear_to_srgb(0.5))))


def test_large_images_are_block_averaged():
    rng = np.random.default_rng(2)
    x = rng.random((301, 47))
    q = quicklook(x, max_size=100)                # ceil(301 / 100) = 4
    assert q.decimation == (4, 4) and q.codes.shape == (75, 11)
    means = x[:300, :44].reshape(75, 4, 11, 4).mean(axis=(1, 3))
    assert_array_equal(q.codes, quicklook(means).codes)
    assert q.metadata()["shape"] == [75, 11]


def test_block_average_strip_by_strip_is_the_whole_mean(monkeypatch):
    import pushbroom.quicklook as ql

    x = np.random.default_rng(5).random((203, 61, 3))
    whole = quicklook(x, max_size=20)                        # k = 11, one strip
    monkeypatch.setattr(ql, "_STRIP_ELEMENTS", 7500)         # 4 block rows per strip, the last one 2
    strips = quicklook(x, max_size=20)
    assert whole.decimation == (11, 11) and whole.codes.shape == (18, 5, 3)
    assert_array_equal(strips.codes, whole.codes)
    assert (strips.low, strips.high) == pytest.approx((whole.low, whole.high), rel=STRETCH_RTOL)


def test_dask_array_is_reduced_chunk_by_chunk_to_the_same_picture():
    da = pytest.importorskip("dask.array")
    rng = np.random.default_rng(3)
    x = rng.random((257, 190, 3))
    lazy = da.from_array(x, chunks=(50, 190, 3))   # chunks not multiples of the factor
    a, b = quicklook(x, max_size=64), quicklook(lazy, max_size=64)
    assert a.decimation == b.decimation == (5, 5)
    assert_array_equal(a.codes, b.codes)
    assert (a.low, a.high) == pytest.approx((b.low, b.high), rel=STRETCH_RTOL)


def test_a_few_lines_of_a_long_array_keep_a_row():
    # 3 lines x 5000 detectors: k = 3 along the array, the 3 lines averaged into one row
    x = np.random.default_rng(6).random((3, 5000))
    q = quicklook(x, max_size=2048)
    assert q.decimation == (3, 3) and q.codes.shape == (1, 1666)
    assert_array_equal(q.codes, quicklook(x[:, :4998].reshape(1, 3, 1666, 3).mean(axis=(1, 3))).codes)
    q2 = quicklook(x[:2], max_size=2048)                      # 2 lines: blocks of 2 x 3
    assert q2.decimation == (2, 3) and q2.codes.shape == (1, 1666)


@pytest.mark.parametrize("bands, shown, shape", [(1, (0,), (6, 8)), (2, (0,), (6, 8)), (3, (0, 1, 2), (6, 8, 3)),
                                                 (5, (0, 1, 2), (6, 8, 3))])
def test_bands(bands, shown, shape):
    x = np.random.default_rng(4).random((6, 8, bands))
    q = quicklook(x)
    assert q.bands == shown and q.codes.shape == shape
    # one stretch over the bands shown keeps their balance
    assert q.low == np.percentile(x[:, :, list(shown)], 0.5)


@pytest.mark.parametrize("kwargs, match", [
    (dict(image=np.zeros(4)), r"image must be \(H, W\) or \(H, W, bands\)"),
    (dict(image=np.array([[1.0, np.inf], [0.0, 1.0]])), "image must be finite"),   # NaN is nodata, Inf an error
    (dict(image=np.zeros((2, 2), complex)), "image must hold real numbers"),
    (dict(image=np.zeros((2, 2)), percentiles=(50, 10)), r"percentiles must satisfy 0 <= low < high <= 100, got \(50, 10\)"),
    (dict(image=np.zeros((2, 2)), percentiles=3), "percentiles must be a pair"),
    (dict(image=np.zeros((2, 2)), max_size=0), "max_size must be an integer >= 1, got 0"),
])
def test_bad_input(kwargs, match):
    with pytest.raises(ValueError, match=match):
        quicklook(**kwargs)


def test_write_quicklook_png_is_srgb_8_bit(tmp_path, noise):
    path = tmp_path / "q.png"
    meta = write_quicklook(path, noise)
    head = _png_header(path)
    assert head["bit_depth"] == 8 and head["colour_type"] == 0   # 8-bit grey
    assert b"sRGB" in head["chunks"]
    assert_array_equal(_png_codes(path), quicklook(noise).codes)
    assert meta == quicklook(noise).metadata()
    with pytest.raises(FileExistsError):
        write_quicklook(path, noise)
    with pytest.raises(ValueError, match=r"path must end in \.png"):
        write_quicklook(tmp_path / "q.jpg", noise)


# ----------------------------------------------------------------------- the command
@pytest.fixture
def scene(tmp_path):
    y, x = np.mgrid[0:120, 0:137]
    img = 0.5 + 0.3 * np.sin(2 * np.pi * (x * 0.021 + y * 0.013)) + 0.1 * np.cos(2 * np.pi * y * 0.034)
    src = tmp_path / "scene.npy"
    np.save(src, img)
    return src, img


SENSOR_ARGS = [f"--{k.replace('_', '-')}={v!r}" for k, v in OBLIQUE.to_dict().items()]


def test_simulate_writes_quicklooks_with_their_stretch(tmp_path, scene):
    src, img = scene
    out = tmp_path / "out"
    assert main(["simulate", str(src), "-o", str(out), "--format", "npy", "--quiet", *SENSOR_ARGS]) == 0
    meta = json.loads((out / "metadata.json").read_text())
    charge, restored = np.load(out / "charge.npy"), np.load(out / "restored.npy")
    assert_array_equal(charge, simulate(img, OBLIQUE).charge)
    for name, data in (("charge", charge), ("restored", restored)):
        path = out / f"{name}_quicklook.png"
        assert meta["files"][f"{name}_quicklook"] == path.name
        look = meta["quicklook"][name]
        assert look["file"] == path.name and look["percentiles"] == [0.5, 99.5]
        assert (look["low"], look["high"]) == tuple(np.percentile(data, [0.5, 99.5]))
        assert _png_header(path)["bit_depth"] == 8
        codes = _png_codes(path)
        assert codes.shape == data.shape and codes.min() == 0 and codes.max() == 255
        assert_array_equal(codes, quicklook(data).codes)
    assert meta["quicklook"]["charge"]["geometry"].startswith("lines x detectors")
    assert "input grid" in meta["quicklook"]["restored"]["geometry"]


def test_charge_only_has_one_quicklook_and_overwrite_removes_the_stale_one(tmp_path, scene):
    src, _ = scene
    out = tmp_path / "out"
    assert main(["simulate", str(src), "-o", str(out), "--quiet", *SENSOR_ARGS]) == 0
    assert (out / "restored_quicklook.png").exists()
    assert main(["simulate", str(src), "-o", str(out), "--quiet", "--charge-only", *SENSOR_ARGS]) == 2
    assert main(["simulate", str(src), "-o", str(out), "--quiet", "--charge-only", "--overwrite", *SENSOR_ARGS]) == 0
    assert not (out / "restored_quicklook.png").exists() and (out / "charge_quicklook.png").exists()
    assert list(json.loads((out / "metadata.json").read_text())["quicklook"]) == ["charge"]


def test_chunked_simulate_writes_quicklooks_from_the_store(tmp_path, scene):
    pytest.importorskip("dask")
    zarr = pytest.importorskip("zarr")
    src, img = scene
    out = tmp_path / "out"
    assert main(["simulate", str(src), "-o", str(out), "--chunks", "32", "--quiet", *SENSOR_ARGS]) == 0
    group = zarr.open_group(str(out / "simulation.zarr"), mode="r")
    looks = group.attrs["quicklook"]
    for name in ("charge", "restored"):
        data = group[name][...]
        codes = _png_codes(out / f"{name}_quicklook.png")
        assert_array_equal(codes, quicklook(data).codes)
        assert (looks[name]["low"], looks[name]["high"]) == pytest.approx(
            tuple(np.percentile(data, [0.5, 99.5])), rel=STRETCH_RTOL)
        assert looks[name]["file"] == f"{name}_quicklook.png"
