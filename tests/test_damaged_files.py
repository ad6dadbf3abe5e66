"""Damaged and hostile input files: one error naming the file, nothing of the codec's on stderr.

A truncated zarr chunk, a zarr.json whose ``fill_value`` its data type
cannot hold, a PNG/JPEG/EXR whose data is corrupt, a small PNG that decodes
to 30000 x 30000 samples: each gives one `ValueError` (or `NotEnoughMemory`)
naming the file and what is wrong, and the codec's own lines ("libpng
error: ...", OpenEXR's) never reach file descriptor 2 (`capfd`, not
`capsys`: the codecs write there from C). docs/reliability.md lists the cases.
"""

from __future__ import annotations

import json
import os
import struct
import zlib

import numpy as np
import pytest

from pushbroom._shared import memory as _memory
from pushbroom.io import read_image, write_image

zarr = pytest.importorskip("zarr")
cv2 = pytest.importorskip("cv2")

#: The declared side of the PNG bomb: 9e8 samples, 8.1 GB as read_image holds them.
BOMB_SIDE = 30000

#: The memory the machine is made to have for a deterministic refusal.
ONE_GB = 10**9


# ------------------------------------------------------------------------------------------------ zarr
def _store(path, *, dtype="float32", fill=0, zarr_format=3):
    """A 64 x 64 zarr array of ones in 32 x 32 chunks (every chunk written)."""
    z = zarr.create_array(str(path), shape=(64, 64), chunks=(32, 32), dtype=dtype, fill_value=fill,
                          overwrite=True, zarr_format=zarr_format)
    z[...] = 1
    return path


def _truncate(chunk):
    data = chunk.read_bytes()
    chunk.write_bytes(data[:len(data) // 2])


@pytest.mark.parametrize("zarr_format, chunk, key", [(3, "c/1/0", "c/1/0"), (2, "1.0", "1.0")])
def test_truncated_zarr_chunk_names_the_store_and_the_key(tmp_path, zarr_format, chunk, key):
    from pushbroom.io.chunked import open_chunked

    store = _store(tmp_path / "s.zarr", zarr_format=zarr_format)
    _truncate(store / chunk)
    arr = open_chunked(store)   # opening reads metadata only
    with pytest.raises(ValueError, match=rf"zarr store '.*s\.zarr': its chunk '{key}' cannot be decoded \(.+\)"):
        arr.compute()
    # rechunked: a task's slice spans several chunks, the damaged one is still named
    with pytest.raises(ValueError, match=rf"its chunk '{key}' cannot be decoded"):
        open_chunked(store, chunks=64).compute()


def test_truncated_chunk_of_a_group_array_names_its_path(tmp_path):
    from pushbroom.io.chunked import open_chunked

    g = zarr.open_group(str(tmp_path / "g.zarr"), mode="w")
    g.create_array("band", shape=(8, 8), chunks=(4, 4), dtype="f4")[...] = 1.0
    _truncate(tmp_path / "g.zarr" / "band" / "c" / "1" / "1")
    with pytest.raises(ValueError, match=r"its chunk 'band/c/1/1' cannot be decoded"):
        open_chunked(tmp_path / "g.zarr").compute(scheduler="sync")


@pytest.mark.parametrize("dtype, fill, why", [
    ("float32", "banana", r"expected a number, \"NaN\""),
    ("float32", 1e300, r"beyond its largest value, 3.4e\+38"),
    ("float32", "0x7fc0000000000000", r"\"0x\" and 8 hexadecimal digits"),
    ("float32", None, "a format 3 array needs one"),
    ("int16", 1e40, "expected an integer"),
    ("int16", 3.5, "expected an integer"),
    ("uint8", -1, r"beyond its range 0\.\.255"),
])
def test_bad_fill_value_names_the_store_and_the_metadata_file(tmp_path, capfd, dtype, fill, why):
    from pushbroom.io.chunked import open_chunked

    store = _store(tmp_path / "s.zarr", dtype=dtype)
    meta = json.loads((store / "zarr.json").read_text())
    meta["fill_value"] = fill
    (store / "zarr.json").write_text(json.dumps(meta))
    with pytest.raises(ValueError, match=rf"zarr store '.*s\.zarr' cannot be opened: zarr\.json declares "
                                         rf"fill_value .*, invalid for data type {dtype} \(.*{why}"):
        open_chunked(store)
    assert capfd.readouterr().err == ""   # numpy's overflow warning is part of the error, not a line


def test_bad_fill_value_in_a_format_2_store(tmp_path):
    from pushbroom.io.chunked import open_chunked

    store = _store(tmp_path / "s.zarr", zarr_format=2)
    meta = json.loads((store / ".zarray").read_text())
    meta["fill_value"] = "banana"
    (store / ".zarray").write_text(json.dumps(meta))
    with pytest.raises(ValueError, match=r"cannot be opened: \.zarray declares fill_value \"banana\""):
        open_chunked(store)


def test_missing_chunk_reads_as_the_fill_value(tmp_path):
    # zarr's semantics: a writer may skip chunks equal to the fill value
    from pushbroom.io.chunked import open_chunked

    store = _store(tmp_path / "s.zarr", fill=7)
    (store / "c" / "1" / "0").unlink()
    got = open_chunked(store).compute()
    assert np.all(got[32:, :32] == 7) and np.all(got[:32] == 1) and np.all(got[32:, 32:] == 1)


def test_the_zarr_reader_names_the_same_store_the_same_way(tmp_path):
    from pushbroom.io.chunked import open_chunked

    store = _store(tmp_path / "s.zarr")
    assert open_chunked(store).name == open_chunked(store).name
    assert open_chunked(store).chunks == ((32, 32), (32, 32))


def test_huge_float_store_is_refused_by_its_held_mask(tmp_path, monkeypatch):
    # 30000^2 float32 declared, nothing written: the samples stay on disk, the nodata mask would not fit
    from pushbroom.io.scene import open_scene

    zarr.create_array(str(tmp_path / "big.zarr"), shape=(BOMB_SIDE, BOMB_SIDE), chunks=(4096, 4096),
                      dtype="float32", fill_value=0)
    monkeypatch.setattr(_memory, "available_bytes", lambda: ONE_GB)
    with pytest.raises(_memory.NotEnoughMemory) as info:
        open_scene(tmp_path / "big.zarr")
    msg = str(info.value)
    assert "30000 x 30000 nodata mask of" in msg and "big.zarr" in msg
    assert "30000 x 30000 float32 samples (3.6 GB) stay on disk, needs about 1.98 GB of memory" in msg
    assert "1 GB is available" in msg and "--chunks" not in msg


def test_integer_store_has_no_nan_mask(tmp_path, monkeypatch):
    # integers hold no NaN: no mask to look for, none to hold, whatever the size
    from pushbroom.io.scene import open_scene

    zarr.create_array(str(tmp_path / "big.zarr"), shape=(BOMB_SIDE, BOMB_SIDE), chunks=(4096, 4096),
                      dtype="uint16", fill_value=0)
    monkeypatch.setattr(_memory, "available_bytes", lambda: ONE_GB)
    scene = open_scene(tmp_path / "big.zarr")
    assert scene.mask is None and scene.lazy


# ------------------------------------------------------------------------------------- codec output
def _damaged_copy(src, dst, *, cut=None):
    data = bytearray(src.read_bytes())
    if cut is not None:
        data = data[:int(len(data) * cut)]
    else:
        mid = len(data) // 2
        data[mid:mid + 40] = bytes(40)
        data[mid + 60:mid + 100] = b"\xff" * 40
    dst.write_bytes(bytes(data))
    return dst


@pytest.fixture
def photos(tmp_path):
    img = (np.random.default_rng(1).random((64, 64)) * 255).astype(np.uint8)
    cv2.imwrite(str(tmp_path / "ok.png"), img)
    cv2.imwrite(str(tmp_path / "ok.jpg"), img)
    write_image(tmp_path / "ok.exr", np.random.default_rng(1).random((64, 64)).astype(np.float32))
    return tmp_path


@pytest.mark.parametrize("name, cut, fmt, reason", [
    ("ok.png", None, "PNG", "libpng error: bad adaptive filter value"),
    ("ok.jpg", None, "JPEG", "Corrupt JPEG data: premature end of data segment"),
    ("ok.exr", 0.5, "OpenEXR", "EXR_ERR_BAD_CHUNK_LEADER"),
])
def test_corrupt_photo_is_one_error_and_the_codec_is_silent(photos, capfd, name, cut, fmt, reason):
    bad = _damaged_copy(photos / name, photos / f"bad{os.path.splitext(name)[1]}", cut=cut)
    capfd.readouterr()
    with pytest.raises(ValueError) as info:
        read_image(bad)
    msg = str(info.value)
    assert msg.startswith(f"path {str(bad)!r} is not a readable {fmt} file") and reason in msg
    assert "\n" not in msg and msg.count(str(bad)) == 1   # the codec's "file: ..." prefix is not repeated
    assert capfd.readouterr() == ("", "")   # OpenEXR's binding warns on standard output: kept off it too


def test_file_descriptor_2_is_restored_after_a_decode(photos, capfd):
    bad = _damaged_copy(photos / "ok.png", photos / "bad.png")
    with pytest.raises(ValueError):
        read_image(bad)
    os.write(2, b"after\n")
    os.write(1, b"out\n")
    assert read_image(photos / "ok.png").shape == (64, 64)
    assert capfd.readouterr() == ("out\n", "after\n")


def test_intact_photos_read_as_before(photos, capfd):
    for name in ("ok.png", "ok.jpg", "ok.exr"):
        assert read_image(photos / name).shape == (64, 64)
    assert capfd.readouterr().err == ""


# ------------------------------------------------------------------------------------------ PNG bomb
def _zero_png(path, side):
    """A grey 8-bit PNG of side x side zeros, compressed in independent blocks of rows (fast to make)."""
    rows = 256
    block = bytes((side + 1) * rows)   # filter byte 0 and the zero samples of each row
    c = zlib.compressobj(9)
    head = c.compress(block) + c.flush(zlib.Z_FULL_FLUSH)
    body = c.compress(block) + c.flush(zlib.Z_FULL_FLUSH)   # the same bytes for every later block (no history)
    full, rest = divmod(side, rows)
    tail = c.compress(bytes((side + 1) * rest)) + c.flush()
    adler = 1
    for _ in range(full):
        adler = zlib.adler32(block, adler)
    adler = zlib.adler32(bytes((side + 1) * rest), adler)
    stream = head + body * (full - 1) + tail[:-4] + struct.pack(">I", adler)

    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    ihdr = struct.pack(">IIBBBBB", side, side, 8, 0, 0, 0, 0)
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", stream) + chunk(b"IEND", b""))
    return path


def test_zero_png_maker_makes_a_real_png(tmp_path):
    small = _zero_png(tmp_path / "small.png", 600)
    im = read_image(small)
    assert im.shape == (600, 600) and float(np.max(im.data)) == 0.0


def test_png_bomb_is_refused_before_it_is_decoded(tmp_path, monkeypatch):
    from pushbroom.io._readers import declared_samples

    bomb = _zero_png(tmp_path / "bomb.png", BOMB_SIDE)
    assert bomb.stat().st_size < 2_000_000                      # about 1 MB on disk, 900 MB of samples
    monkeypatch.setattr(_memory, "available_bytes", lambda: ONE_GB)

    def no_decode(*args, **kwargs):
        raise AssertionError("the file was decoded")

    monkeypatch.setattr(cv2, "imdecode", no_decode)
    with pytest.raises(_memory.NotEnoughMemory) as info:
        read_image(bomb)
    msg = str(info.value)
    # the file, its declared size, the bytes needed: 9e8 uint8 samples + two float32 copies
    assert f"reading {str(bomb)!r}, whose header declares 30000 x 30000 x 1 uint8 samples," in msg
    assert "needs about 8.1 GB of memory, 1 GB is available" in msg
    assert declared_samples(bomb, "png") == ((BOMB_SIDE, BOMB_SIDE, 1), np.dtype(np.uint8))


#: Memory that holds the bomb's decoded samples (8.1 GB) but not a simulation of them (about 30 GB).
NINE_GB = 9 * 10**9


def test_a_simulation_of_a_png_bomb_is_refused_before_it_is_decoded(tmp_path, monkeypatch, capfd):
    """The read would fit; the simulation would not: both `pushbroom.simulate(path)` and the command
    refuse by the simulation's estimate of the header's declared samples, with no decode and no output."""
    import pushbroom
    from pushbroom.io import declared_shape
    from pushbroom_cli.main import main

    bomb = _zero_png(tmp_path / "bomb.png", BOMB_SIDE)
    assert declared_shape(bomb) == ((BOMB_SIDE, BOMB_SIDE, 1), np.dtype(np.uint8))
    monkeypatch.setattr(_memory, "available_bytes", lambda: NINE_GB)

    def no_decode(*args, **kwargs):
        raise AssertionError("the file was decoded")

    monkeypatch.setattr(cv2, "imdecode", no_decode)
    s = pushbroom.Sensor(4.0, 4.0, 4.0, 1.0, 3.46, 3.46, scan_angle=60.0)
    with pytest.raises(_memory.NotEnoughMemory, match=r"simulating a 30000 x 30000 x 1 uint8 image .* needs about"):
        pushbroom.simulate(bomb, s, pixel_size=1.0)
    assert main(["simulate", str(bomb), "-o", str(tmp_path / "out")]) == 2
    line = _cli_one_line(capfd, "simulate")
    assert "INPUT: simulating a 30000 x 30000 x 1 uint8 image" in line and "9 GB is available" in line
    assert sorted(os.listdir(tmp_path)) == ["bomb.png"]


def test_declared_samples_of_every_format(photos, tmp_path):
    from pushbroom.io._readers import declared_samples

    np.save(tmp_path / "a.npy", np.zeros((5, 7, 2), np.float32))
    write_image(tmp_path / "a.tif", np.zeros((6, 4), np.float32))
    assert declared_samples(photos / "ok.png", "png") == ((64, 64, 1), np.dtype(np.uint8))
    assert declared_samples(photos / "ok.jpg", "jpeg") == ((64, 64, 1), np.dtype(np.uint8))
    assert declared_samples(photos / "ok.exr", "exr") == ((64, 64, 1), np.dtype(np.float32))
    assert declared_samples(tmp_path / "a.npy", "npy") == ((5, 7, 2), np.dtype(np.float32))
    assert declared_samples(tmp_path / "a.tif", "tiff") == ((6, 4), np.dtype(np.float32))
    (tmp_path / "bad.exr").write_bytes(b"\x76\x2f\x31\x01" + bytes(8))
    with pytest.raises(ValueError, match=r"'.*bad\.exr' is not a readable EXR file"):
        declared_samples(tmp_path / "bad.exr", "exr")


# ------------------------------------------------------------------------------------ the command line
def _cli_one_line(capfd, command):
    err = capfd.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"pushbroom {command}: error:"), err
    return err[0]


def test_cli_corrupt_png_is_one_line_on_file_descriptor_2(photos, capfd):
    from pushbroom_cli.main import main

    bad = _damaged_copy(photos / "ok.png", photos / "bad.png")
    capfd.readouterr()
    assert main(["simulate", str(bad), "-o", str(photos / "out")]) == 2
    line = _cli_one_line(capfd, "simulate")
    assert str(bad) in line and "libpng error: bad adaptive filter value" in line
    assert not (photos / "out").exists()


def test_cli_chunks_truncated_zarr_chunk_is_one_line(tmp_path, capfd):
    from pushbroom_cli.main import main

    store = _store(tmp_path / "s.zarr")
    _truncate(store / "c" / "1" / "0")
    capfd.readouterr()
    assert main(["simulate", str(store), "--chunks", "32", "--quiet", "-o", str(tmp_path / "out")]) == 2
    line = _cli_one_line(capfd, "simulate")
    assert str(store) in line and "its chunk 'c/1/0' cannot be decoded" in line
    assert not (tmp_path / "out").exists()
