"""A PNG decoder for small images that needs no OpenCV: zlib and the five row filters.

Measuring one edge in a ROI image of a few kilobytes would otherwise load
OpenCV (about 60 ms, more than the measurement itself) only to decode it.
`decode` takes the plain cases of the PNG specification (ISO/IEC 15948:
IHDR, IDAT, IEND and the ancillary chunks OpenCV ignores, every CRC right;
greyscale, grey + alpha, RGB or RGBA of 8 or 16 bits, not interlaced) and
returns None for anything else, which OpenCV then decodes. The Average and
Paeth filters predict a byte from the one decoded before it, so their rows
are decoded byte by byte in Python: a file with many such bytes goes to
OpenCV too (`_LOOP_BYTES`).
"""

from __future__ import annotations

import os
import struct
import zlib

import numpy as np

__all__ = ["decode", "small_enough"]

#: Bytes of rows filtered with Average or Paeth (decoded byte by byte, about
#: 0.4 us each) above which OpenCV decodes faster, its import included.
_LOOP_BYTES = 1 << 15

#: Largest image data (decompressed, as IHDR declares it) and file decoded here: a 256 x 256
#: 16-bit grey image, a 128 x 128 16-bit RGBA one. Beyond, the rows that Average or Paeth filter
#: are too many for the byte loop in most files (`_LOOP_BYTES`), and OpenCV decodes them.
MAX_BYTES = 1 << 18

#: Chunks that do not change the samples OpenCV decodes (``IMREAD_UNCHANGED``):
#: colour space, physical size, text and time. Any other chunk (a palette, a
#: transparency key, significant bits, ...) leaves the file to OpenCV.
_PLAIN_CHUNKS = frozenset({b"IHDR", b"IDAT", b"IEND", b"gAMA", b"sRGB", b"cHRM", b"iCCP", b"pHYs", b"tEXt",
                           b"zTXt", b"iTXt", b"tIME"})

#: Samples per pixel of the colour types decoded here: grey, RGB, grey + alpha, RGBA.
_SAMPLES = {0: 1, 2: 3, 4: 2, 6: 4}

_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def small_enough(path: str | os.PathLike) -> bool:
    """Whether the file `path` is small enough for `decode` to be tried on it (`MAX_BYTES`), not OpenCV first.

    Parameters
    ----------
    path : str or os.PathLike
        A PNG file.

    Returns
    -------
    bool
        True for an existing file of at most `MAX_BYTES`.
    """
    return os.path.isfile(path) and os.path.getsize(path) <= MAX_BYTES


def decode(data: bytes) -> np.ndarray | None:
    """The samples of the PNG file `data`, as OpenCV decodes them (RGB order), or None.

    Parameters
    ----------
    data : bytes
        The whole file.

    Returns
    -------
    (H, W) or (H, W, samples) ndarray of uint8 or uint16, or None
        None when the file is not one of the plain cases (see the module's
        docstring), is damaged in any way, or holds many Average or Paeth
        rows: OpenCV decodes it then, and reports the damage.
    """
    if len(data) < 33 or data[8:16] != b"\x00\x00\x00\rIHDR":   # IHDR first, 13 bytes: its size before all else
        return None
    width, height, depth, colour, method, filtering, interlace = struct.unpack(">IIBBBBB", data[16:29])
    spp = _SAMPLES.get(colour)
    if spp is None or depth not in (8, 16) or method or filtering or interlace or not width or not height:
        return None
    bpp = spp * depth // 8
    stride = width * bpp
    if height * (stride + 1) > MAX_BYTES:
        return None
    parts = _chunks(data)
    if parts is None:
        return None
    _, idat = parts
    try:
        raw = zlib.decompress(idat)
    except zlib.error:
        return None
    if len(raw) != height * (stride + 1):
        return None
    rows = np.frombuffer(raw, dtype=np.uint8).reshape(height, stride + 1)
    kinds = rows[:, 0]
    if kinds.max() > 4 or int(np.count_nonzero(kinds >= 3)) * stride > _LOOP_BYTES:
        return None
    out = _unfilter(rows[:, 1:], kinds.tolist(), bpp)
    if depth == 16:
        out = out.view(">u2").astype(np.uint16)
    return out.reshape(height, width) if spp == 1 else out.reshape(height, width, spp)


def _chunks(data):
    """(IHDR body, the IDAT bodies joined) of a file whose chunks are all plain and sound, else None."""
    if data[:8] != _SIGNATURE:
        return None
    pos, ihdr, idat = 8, None, []
    while True:
        if pos + 12 > len(data):
            return None
        length, kind = struct.unpack_from(">I4s", data, pos)
        end = pos + 12 + length
        if end > len(data) or kind not in _PLAIN_CHUNKS:
            return None
        if zlib.crc32(data[pos + 4:pos + 8 + length]) != struct.unpack_from(">I", data, pos + 8 + length)[0]:
            return None
        body = data[pos + 8:pos + 8 + length]
        if kind == b"IHDR":
            if ihdr is not None or pos != 8:
                return None
            ihdr = body
        elif kind == b"IDAT":
            idat.append(body)
        elif kind == b"IEND":
            return (ihdr, b"".join(idat)) if ihdr is not None and idat else None
        pos = end


def _unfilter(filtered, kinds, bpp):
    """The rows of `filtered` (H, stride) uint8 with their filter types `kinds` undone (PNG sec. 9.2)."""
    height, stride = filtered.shape
    out = np.empty((height, stride), dtype=np.uint8)
    prev = np.zeros(stride, dtype=np.uint8)
    for r, kind in enumerate(kinds):
        line = filtered[r]
        if kind == 0:
            out[r] = line
        elif kind == 1:   # Sub: a running sum along each byte of the pixel, modulo 256
            out[r] = line.reshape(-1, bpp).cumsum(axis=0, dtype=np.uint8).ravel()
        elif kind == 2:   # Up
            np.add(line, prev, out=out[r])
        else:
            out[r] = np.frombuffer(_predicted(bytearray(line.tobytes()), prev.tobytes(), bpp, kind), dtype=np.uint8)
        prev = out[r]
    return out


def _predicted(cur, up, bpp, kind):
    """One Average (3) or Paeth (4) row `cur` decoded in place, `up` the row above."""
    if kind == 3:
        for i in range(bpp):
            cur[i] = (cur[i] + (up[i] >> 1)) & 255
        for i in range(bpp, len(cur)):
            cur[i] = (cur[i] + ((cur[i - bpp] + up[i]) >> 1)) & 255
        return cur
    for i in range(bpp):   # no left neighbour: the predictor is the byte above
        cur[i] = (cur[i] + up[i]) & 255
    for i in range(bpp, len(cur)):
        a, b, c = cur[i - bpp], up[i], up[i - bpp]
        pa, pb, pc = abs(b - c), abs(a - c), abs(a + b - c - c)
        cur[i] = (cur[i] + (a if pa <= pb and pa <= pc else b if pb <= pc else c)) & 255
    return cur
