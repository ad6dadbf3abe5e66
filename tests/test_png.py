"""The PNG decoder without OpenCV (`pushbroom.io._png`): bit-identical to OpenCV's, or it declines."""

import itertools
import struct
import subprocess
import sys
import zlib

import cv2
import numpy as np
import pytest

from pushbroom.io import _png, read_image

#: Samples per pixel of each colour type (grey, RGB, grey + alpha, RGBA).
COLOURS = {0: 1, 2: 3, 4: 2, 6: 4}


def _paeth(a, b, c):
    p = a + b - c
    pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
    return a if pa <= pb and pa <= pc else b if pb <= pc else c


def _filtered(row, prev, kind, bpp):
    """One row filtered with filter `kind` (the PNG specification's definitions, byte by byte)."""
    out = bytearray(len(row))
    for i, x in enumerate(row):
        a = row[i - bpp] if i >= bpp else 0
        b = prev[i]
        c = prev[i - bpp] if i >= bpp else 0
        pred = (0, a, b, (a + b) // 2, _paeth(a, b, c))[kind]
        out[i] = (x - pred) % 256
    return bytes(out)


def _chunk(kind, body):
    return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body))


def _encode(samples, depth, colour, kinds, *, extra=()):
    """A PNG of `samples` (H, W[, spp]) whose row r is filtered with ``kinds[r % len(kinds)]``."""
    h, w = samples.shape[:2]
    bpp = COLOURS[colour] * depth // 8
    raw = samples.astype(">u2" if depth == 16 else np.uint8).tobytes()
    stride = w * bpp
    prev, body = bytes(stride), b""
    for r in range(h):
        row = raw[r * stride:(r + 1) * stride]
        kind = kinds[r % len(kinds)]
        body += bytes([kind]) + _filtered(row, prev, kind, bpp)
        prev = row
    head = struct.pack(">IIBBBBB", w, h, depth, colour, 0, 0, 0)
    return (b"\x89PNG\r\n\x1a\n" + _chunk(b"IHDR", head) + b"".join(_chunk(k, v) for k, v in extra)
            + _chunk(b"IDAT", zlib.compress(body)) + _chunk(b"IEND", b""))


def _opencv(data):
    arr = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    if arr.ndim == 3:
        arr = arr[..., [2, 1, 0] + list(range(3, arr.shape[2]))] if arr.shape[2] >= 3 else arr
    return arr


def _samples(h, w, colour, depth, seed):
    shape = (h, w) if COLOURS[colour] == 1 else (h, w, COLOURS[colour])
    top = 65535 if depth == 16 else 255
    return np.random.default_rng(seed).integers(0, top + 1, size=shape)


@pytest.mark.parametrize("colour,depth", list(itertools.product(COLOURS, (8, 16))))
def test_every_filter_of_every_plain_colour_type_decodes_as_opencv_does(colour, depth):
    samples = _samples(9, 7, colour, depth, seed=colour * 17 + depth)
    for kinds in ([0], [1], [2], [3], [4], [4, 3, 2, 1, 0]):
        data = _encode(samples, depth, colour, kinds)
        got = _png.decode(data)
        assert got is not None and got.dtype == (np.uint16 if depth == 16 else np.uint8)
        assert np.array_equal(got, samples), kinds
        ref = _opencv(data)
        if colour == 4:   # OpenCV expands grey + alpha to four channels; the reader keeps grey and alpha
            ref = ref[..., [0, 3]]
        assert np.array_equal(got, ref), kinds


@pytest.mark.parametrize("shape", [(128, 128), (37, 53, 3), (64, 48, 4)])
def test_files_that_opencv_writes_decode_as_opencv_reads_them(tmp_path, shape):
    rng = np.random.default_rng(len(shape))
    smooth = np.cumsum(np.cumsum(rng.normal(size=shape), axis=0), axis=1)   # rows that Paeth and Average suit
    for dtype, top in ((np.uint8, 255), (np.uint16, 65535)):
        img = np.round((smooth - smooth.min()) / np.ptp(smooth) * top).astype(dtype)
        for level in (0, 3, 9):
            _, buf = cv2.imencode(".png", img, [cv2.IMWRITE_PNG_COMPRESSION, level])
            data = buf.tobytes()
            got = _png.decode(data)
            assert got is not None and np.array_equal(got, _opencv(data))


def test_files_outside_the_plain_cases_are_left_to_opencv():
    samples = _samples(6, 5, 0, 8, seed=1)
    good = _encode(samples, 8, 0, [4])
    assert _png.decode(good) is not None
    damaged = bytearray(good)
    damaged[-20] ^= 0xFF                                   # a byte of the IDAT data: its CRC fails
    assert _png.decode(bytes(damaged)) is None
    assert _png.decode(good[:-12]) is None                 # no IEND
    assert _png.decode(b"GIF89a" + good[6:]) is None
    with_trns = _encode(samples, 8, 0, [0], extra=[(b"tRNS", b"\x00\x05")])
    assert _png.decode(with_trns) is None                  # a transparency key: OpenCV may add alpha
    head = bytearray(good)
    head[8 + 8 + 12] = 1                                   # interlace method 1 (Adam7)
    head[8 + 8 + 13:8 + 8 + 17] = struct.pack(">I", zlib.crc32(bytes(head[12:29])))
    assert _png.decode(bytes(head)) is None
    many = _encode(_samples(200, 200, 0, 8, seed=2), 8, 0, [4])   # 40 000 Paeth bytes: OpenCV is faster
    assert _png.decode(many) is None and 200 * 200 > _png._LOOP_BYTES


def test_reading_a_small_png_loads_no_opencv_and_reads_what_opencv_reads(tmp_path):
    img = _samples(128, 128, 0, 16, seed=3).astype(np.uint16)   # a one-edge ROI image
    path = tmp_path / "roi.png"
    path.write_bytes(_encode(img, 16, 0, [2, 1, 0, 4, 3]))
    code = (f"import sys, numpy as np; from pushbroom.io import read_image; im = read_image({str(path)!r}); "
            f"np.save({str(tmp_path / 'fast.npy')!r}, np.asarray(im.data)); print('cv2' in sys.modules, im.encoding)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out[0] == "False"
    assert "cv2" in sys.modules    # here OpenCV is loaded, so read_image decodes with it
    ref = read_image(path)
    assert out[1] == str(ref.encoding)
    fast = np.load(tmp_path / "fast.npy")
    assert fast.dtype == np.asarray(ref.data).dtype and np.array_equal(fast, np.asarray(ref.data))
