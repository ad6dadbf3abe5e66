"""The readers behind `pushbroom.io.read_image`: one per format, each checking its header first.

Each reader returns ``(array, channel names, encoding hint, extra)``: the
stored samples, their names, what the file says of its encoding (None: the
bit-depth default of `pushbroom.io` applies) and what else it knows (the PNG
bit depth, a power-law exponent, GeoTIFF georeferencing). A header that
declares more samples than the memory holds is refused before anything is
decoded.
"""

from __future__ import annotations

import contextlib
import io
import os
import struct
import sys
import tempfile
import threading
from pathlib import Path

import numpy as np

from pushbroom._shared import memory as _memory
from pushbroom.io import _png

#: A PNG gAMA value this close to 1/2.2 is read as sRGB (encoders that
#: write sRGB files store gAMA = 45455 alongside, or alone).
_SRGB_GAMA_TOL = 5e-3

#: One decode at a time while a codec's standard error is captured: the file
#: descriptor 2 it writes to is shared by every thread of the process.
_CODEC_LOCK = threading.Lock()

#: The file descriptors a codec's own lines go to: standard error, and standard
#: output (where OpenEXR's binding writes its warnings), kept for results.
_CODEC_FDS = (2, 1)

#: Characters of a codec's own message kept in the error (one line).
_CODEC_MESSAGE_CHARS = 240

#: What libjpeg writes when it decodes damaged data (missing or garbled
#: entropy-coded segments, a file cut short): it fills the gaps and returns an
#: image, which is refused instead of simulated.
_JPEG_DAMAGE = ("Corrupt JPEG data", "Premature end of JPEG file")


class _CodecOutput:
    """What a C codec wrote on file descriptor 2 during `_codec_stderr`, as one line (``text``)."""

    def __init__(self):
        self.text = ""


@contextlib.contextmanager
def _codec_stderr(p: Path):
    """Keep a codec's own lines (libpng, libjpeg, OpenCV, OpenEXR) off the terminal, kept for the message.

    File descriptors 2 and 1 (OpenEXR's binding warns on standard output)
    are pointed at a temporary file for the block (under `_CODEC_LOCK`), and
    Python's `sys.stdout` and `sys.stderr` at a buffer; both are restored in
    a ``finally``, and the captured lines become the reason of the error
    that names the file. Without the descriptors (or a temporary
    file) the block runs as it is.
    """
    out = _CodecOutput()
    with _CODEC_LOCK:
        sink, saved = None, []
        try:
            sink = tempfile.TemporaryFile()  # noqa: SIM115 - closed in the finally below
            for fd in _CODEC_FDS:
                saved.append(os.dup(fd))
        except OSError:
            for dup in saved:
                os.close(dup)
            if sink is not None:
                sink.close()
            saved = []
        if not saved:
            yield out
            return
        try:
            _flush_streams()
            for fd in _CODEC_FDS:
                os.dup2(sink.fileno(), fd)
            python = io.StringIO()   # a binding that prints through sys.stdout / sys.stderr
            try:
                with contextlib.redirect_stdout(python), contextlib.redirect_stderr(python):
                    yield out
            finally:
                _flush_streams()   # what a codec wrote through C's buffers
                for fd, dup in zip(_CODEC_FDS, saved):
                    os.dup2(dup, fd)
            sink.seek(0)
            out.text = _codec_line(sink.read().decode("utf-8", "replace") + python.getvalue(), p)
        finally:
            for dup in saved:
                os.close(dup)
            sink.close()


def _flush_streams() -> None:
    """Flush Python's standard streams and C's (``fflush(NULL)``: a codec's ``std::cout`` is buffered there)."""
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
    with contextlib.suppress(Exception):
        import ctypes

        ctypes.CDLL(None).fflush(None)


def _codec_line(text: str, p: Path) -> str:
    """A codec's lines as one, without the file's name some codecs start them with."""
    lines = []
    for line in text.splitlines():
        line = line.strip()
        for prefix in (f"{p}: ", f"{p.name}: "):
            line = line.removeprefix(prefix)
        if line and line not in lines:
            lines.append(line)
    text = "; ".join(lines)
    return text if len(text) <= _CODEC_MESSAGE_CHARS else text[:_CODEC_MESSAGE_CHARS - 3] + "..."


def _check_declared(p: Path, shape, dtype) -> None:
    """Refuse, before decoding, a file whose header declares more samples than memory holds.

    The peak of `read_image` is the decoded samples plus two float copies
    (the conversion and the contiguous result): ``n (stored + 2 out)`` bytes
    for ``n`` samples, ``out`` 4 or 8 bytes (float32 up to 4-byte samples,
    else float64).
    """
    dt = np.dtype(dtype)
    n = float(np.prod([float(k) for k in shape])) if len(shape) else 1.0
    out = 4 if dt.itemsize <= 4 else 8
    dims = " x ".join(str(int(k)) for k in shape)
    _memory.check(
        n * (dt.itemsize + 2 * out),
        what=f"reading {str(p)!r}, whose header declares {dims} {dt.name} samples,",
        advice="check that the file is what it claims; an image this large is simulated out of core "
        "(pushbroom simulate --chunks N on a zarr store, tiled TIFF or .npy)",
    )


def _png_info(p: Path) -> dict:
    """IHDR bit depth and colour type, and the colour chunks before IDAT."""
    info = {"bit_depth": None, "colour_type": None, "srgb": False, "gamma": None, "iccp": False, "size": None}
    with open(p, "rb") as f:
        f.read(8)
        while True:
            head = f.read(8)
            if len(head) < 8:
                break
            length, kind = struct.unpack(">I4s", head)
            if kind == b"IDAT" or kind == b"IEND":
                break
            body = f.read(length)
            f.read(4)  # CRC
            if len(body) < length:
                break
            if kind == b"IHDR" and length >= 10:
                info["bit_depth"], info["colour_type"] = body[8], body[9]
                info["size"] = struct.unpack(">II", body[:8])  # width, height
            elif kind == b"sRGB":
                info["srgb"] = True
            elif kind == b"gAMA" and length == 4:
                info["gamma"] = struct.unpack(">I", body)[0] / 100000.0
            elif kind == b"iCCP":
                info["iccp"] = True
    if info["bit_depth"] is None:
        raise ValueError(f"path {str(p)!r} is not a readable PNG file (no IHDR chunk)")
    return info


def _cv2_decode(p: Path, fmt: str, flags: int | None = None) -> np.ndarray:
    """The samples of a PNG or JPEG file through OpenCV, its codec's lines on stderr kept for the error."""
    import cv2

    failure = None
    buf = np.fromfile(p, dtype=np.uint8)
    with _codec_stderr(p) as codec:
        try:
            arr = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED if flags is None else flags)
        except cv2.error as exc:  # OpenCV raises on some corrupt streams
            arr, failure = None, " ".join(str(exc).split())
    if arr is not None and fmt == "jpeg" and any(word in codec.text for word in _JPEG_DAMAGE):
        arr = None   # libjpeg filled the damaged part in: not the picture the file held
    if arr is None:
        reason = codec.text or failure or "decoding failed"
        raise ValueError(f"path {str(p)!r} is not a readable {fmt.upper()} file ({reason})")
    if arr.ndim == 3:
        order = [2, 1, 0] + list(range(3, arr.shape[2]))
        arr = arr[..., order] if arr.shape[2] >= 3 else arr
    return np.ascontiguousarray(arr)


def _rgb_names(n: int) -> tuple:
    if n == 1:
        return ("Y",)
    if n == 2:
        return ("Y", "A")
    if n == 3:
        return ("R", "G", "B")
    if n == 4:
        return ("R", "G", "B", "A")
    return tuple(f"band{k}" for k in range(n))


def _png_samples(info: dict) -> tuple:
    """(shape, dtype) of the samples OpenCV decodes from a PNG of IHDR `info`."""
    width, height = info["size"]
    samples = {0: 1, 2: 3, 3: 3, 4: 4, 6: 4}.get(info["colour_type"], 4)  # as OpenCV decodes them
    return (height, width, samples), np.dtype(np.uint16 if info["bit_depth"] == 16 else np.uint8)


def declared_samples(p: Path, fmt: str) -> tuple | None:
    """``(shape, dtype)`` of the samples a file's header declares, read without decoding any; None if unknown.

    What `read_image` checks against the memory before it decodes; a caller
    can check its own estimate (a simulation of the image) first the same
    way. PNG IHDR, JPEG SOF (None when no frame header precedes the scan),
    the first TIFF series, the EXR data window and channels (float32), the
    NPY header.

    Raises
    ------
    ValueError
        If the header cannot be read.
    """
    if fmt == "png":
        return _png_samples(_png_info(p))
    if fmt == "jpeg":
        size = _jpeg_size(p)
        return None if size is None else (size, np.dtype(np.uint8))
    if fmt == "npy":
        return _npy_header(p, memory=False)
    try:
        if fmt == "tiff":
            import tifffile

            with quiet_tifffile(), tifffile.TiffFile(p) as tf:
                return tuple(tf.series[0].shape), np.dtype(tf.series[0].dtype)
        if fmt == "exr":
            import OpenEXR

            with _codec_stderr(p):
                head = OpenEXR.File(str(p), header_only=True).header()
            (x0, y0), (x1, y1) = head["dataWindow"]
            return (int(y1) - int(y0) + 1, int(x1) - int(x0) + 1, len(head["channels"])), np.dtype(np.float32)
    except Exception as exc:  # tifffile's and OpenEXR's errors on a damaged header
        raise ValueError(f"path {str(p)!r} is not a readable {fmt.upper()} file: {' '.join(str(exc).split())}") from None
    return None


def _read_png(p: Path):
    info = _png_info(p)
    _check_declared(p, *_png_samples(info))
    arr = None
    if "cv2" not in sys.modules and _png.small_enough(p):   # a small file: OpenCV not loaded for it
        arr = _png.decode(p.read_bytes())
    if arr is None:
        arr = _cv2_decode(p, "png")
    if info["colour_type"] == 4 and arr.ndim == 3 and arr.shape[2] == 4:  # grey + alpha, expanded
        arr = np.ascontiguousarray(arr[..., [0, 3]])
    names = _rgb_names(1 if arr.ndim == 2 else arr.shape[2])
    hint, extra = None, {"_bits": 8 if info["colour_type"] == 3 else int(info["bit_depth"])}
    g = info["gamma"]
    if info["srgb"]:
        hint = "srgb"
    elif g is not None and g > 0:
        if abs(g - 1.0) < 1e-3:
            hint = "linear"
        elif abs(g * 2.2 - 1.0) < _SRGB_GAMA_TOL:
            hint = "srgb"
        else:
            hint = f"gamma {1.0 / g:.4g}"
            extra["_exponent"] = 1.0 / g
    return arr, names, hint, extra


def _jpeg_size(p: Path):
    """(height, width, components) from the first SOF segment, or None if not found before the scan."""
    with open(p, "rb") as f:
        f.read(2)  # SOI
        while True:
            head = f.read(4)
            if len(head) < 4 or head[0] != 0xFF:
                return None
            marker, length = head[1], struct.unpack(">H", head[2:])[0]
            if marker in (0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF):
                body = f.read(6)
                if len(body) < 6:
                    return None
                height, width = struct.unpack(">HH", body[1:5])
                return height, width, body[5]
            if marker == 0xDA or length < 2:  # start of scan: no frame header before it
                return None
            f.seek(length - 2, os.SEEK_CUR)


def _read_jpeg(p: Path):
    size = _jpeg_size(p)
    if size is not None:
        _check_declared(p, size, np.uint8)
    import cv2

    # JPEG is display-referred: always sRGB. Any flags but IMREAD_UNCHANGED make
    # OpenCV apply the EXIF orientation, as viewers do (native depth and bands kept).
    arr = _cv2_decode(p, "jpeg", cv2.IMREAD_ANYDEPTH | cv2.IMREAD_ANYCOLOR)
    return arr, _rgb_names(1 if arr.ndim == 2 else arr.shape[2]), "srgb", {}


@contextlib.contextmanager
def quiet_tifffile():
    """tifffile's log of a damaged file (a warning per bad tag) kept off stderr: the error names the file."""
    import logging   # here: a PNG or an NPY is read without it

    log = logging.getLogger("tifffile")
    level = log.level
    log.setLevel(logging.CRITICAL)
    try:
        yield
    finally:
        log.setLevel(level)


#: TIFF compressions tifffile decodes without imagecodecs: none, deflate/zlib (8, 32946) and packbits
#: (with no floating-point predictor).
TIFFFILE_CODECS = (1, 8, 32946, 32773)


def tifffile_decodes(compression: int, predictor: int) -> bool:
    """Whether tifffile decodes a TIFF page of this compression and predictor without imagecodecs."""
    return compression in TIFFFILE_CODECS and predictor != 3


class _NoCodec(ValueError):
    pass


def _refuse_missing_codec(p: Path, page) -> None:
    """Refuse a TIFF whose compression tifffile decodes only with imagecodecs, naming the codec and the fixes."""
    compression, predictor = int(page.compression), int(getattr(page, "predictor", 1) or 1)
    if tifffile_decodes(compression, predictor):
        return
    try:
        import imagecodecs  # noqa: F401
    except ImportError:
        what = getattr(page.compression, "name", str(compression))
        if compression in TIFFFILE_CODECS:
            what = f"{what} with the floating-point predictor"
        raise _NoCodec(f"path {str(p)!r} is a TIFF compressed with {what}, which read_image decodes only with "
                       "imagecodecs (pip install imagecodecs); pushbroom.scene.open_scene reads it through GDAL "
                       "(the 'geo' extra)") from None


def _read_tiff(p: Path):
    import tifffile

    try:
        with quiet_tifffile(), tifffile.TiffFile(p) as tf:
            series = tf.series[0]
            axes = series.axes
            _check_declared(p, series.shape, series.dtype)
            _refuse_missing_codec(p, tf.pages[0])
            arr = series.asarray()
            page = tf.pages[0]
            photometric = getattr(page.photometric, "name", str(page.photometric))
            extrasamples = tuple(getattr(page, "extrasamples", ()) or ())
            tags = page.tags
            scale = tags.get(33550)
            tie = tags.get(33922)
            scale = tuple(scale.value) if scale is not None else None
            tie = tuple(tie.value) if tie is not None else None
            crs, point = _geokeys(tf)
            shaped = tf.shaped_metadata or ({},)
            hint = shaped[0].get("encoding") if isinstance(shaped[0], dict) else None
    except (MemoryError, _NoCodec):  # NotEnoughMemory included: not a decoding failure
        raise
    except Exception as exc:  # tifffile raises TiffFileError, struct.error, KeyError...
        raise ValueError(f"path {str(p)!r} is not a readable TIFF file: {exc}") from None
    # bring samples / channels last, refuse stacks
    keep = [i for i, ax in enumerate(axes) if not (arr.shape[i] == 1 and ax not in "YX")]
    axes = "".join(axes[i] for i in keep)
    arr = arr.reshape([arr.shape[i] for i in keep])
    if axes in ("SYX", "CYX"):
        arr = np.moveaxis(arr, 0, -1)
    elif axes not in ("YX", "YXS", "YXC"):
        raise ValueError(
            f"path {str(p)!r} holds a TIFF series with axes {series.axes!r} and shape "
            f"{tuple(series.shape)}; expected one image (Y, X[, samples])"
        )
    n = 1 if arr.ndim == 2 else arr.shape[2]
    if photometric.upper() == "RGB" and n >= 3:
        names = ("R", "G", "B") + tuple("A" if k == 0 and extrasamples and int(extrasamples[0]) in (1, 2) else f"band{3 + k}" for k in range(n - 3))
    elif n == 1:
        names = ("Y",)
    elif n == 2 and extrasamples and int(extrasamples[0]) in (1, 2):
        names = ("Y", "A")
    else:
        names = tuple(f"band{k}" for k in range(n))
    geo = {}
    if scale is not None and len(scale) >= 2:
        sx, sy = float(scale[0]), float(scale[1])
        if sx > 0 and np.isclose(sx, sy, rtol=1e-9):
            geo["pixel_size"] = sx
        if tie is not None and len(tie) >= 6:
            i0, j0, x0, y0 = float(tie[0]), float(tie[1]), float(tie[3]), float(tie[4])
            if point:  # PixelIsPoint: the tie point is a pixel centre
                i0, j0 = i0 + 0.5, j0 + 0.5
            geo["transform"] = (x0 - i0 * sx, sx, 0.0, y0 + j0 * sy, 0.0, -sy)
    if crs is not None:
        geo["crs"] = crs
    return arr, names, hint if hint in ("srgb", "linear") else None, geo


def _geokeys(tf) -> tuple:
    """(``"EPSG:n"`` or None, whether the raster is PixelIsPoint) from GeoTIFF keys."""
    if not getattr(tf, "is_geotiff", False):
        return None, False
    keys = tf.geotiff_metadata or {}
    crs = None
    for key in ("ProjectedCSTypeGeoKey", "GeographicTypeGeoKey"):
        try:
            code = int(keys.get(key))
        except (TypeError, ValueError):
            continue
        if 1024 <= code < 32767:  # 32767 is "user-defined"
            crs = f"EPSG:{code}"
            break
    try:
        point = int(keys.get("GTRasterTypeGeoKey", 1)) == 2
    except (TypeError, ValueError):
        point = False
    return crs, point


def _exr_key(name: str):
    base = name.rsplit(".", 1)[-1]
    rank = {"Y": 0, "R": 1, "G": 2, "B": 3, "A": 4}.get(base, 5)
    # natural order of numbered names (band2 before band10)
    digits = "".join(ch for ch in name if ch.isdigit())
    return (rank, name.rstrip("0123456789"), int(digits) if digits else -1, name)


def _read_exr(p: Path):
    import OpenEXR

    failure = None
    with _codec_stderr(p) as codec:
        try:
            head = OpenEXR.File(str(p), header_only=True).header()
            (x0, y0), (x1, y1) = head["dataWindow"]
            _check_declared(p, (int(y1) - int(y0) + 1, int(x1) - int(x0) + 1, len(head["channels"])), np.float32)
            f = OpenEXR.File(str(p), separate_channels=True)
            chans = f.channels()
            header = f.header()
        except MemoryError:
            raise
        except Exception as exc:  # OpenEXR raises RuntimeError on corrupt files
            failure = " ".join(str(exc).split()) or type(exc).__name__
    if failure is not None:   # the codec's own account first: its exception is often generic ("0 parts")
        raise ValueError(f"path {str(p)!r} is not a readable OpenEXR file: {codec.text or failure}")
    if len(getattr(f, "parts", [None])) > 1:
        raise ValueError(f"path {str(p)!r} is a multi-part OpenEXR file; only single-part files are read")
    if not chans:
        raise ValueError(f"path {str(p)!r} is an OpenEXR file with no channels")
    names = sorted(chans, key=_exr_key)
    planes = []
    for name in names:
        px = np.asarray(chans[name].pixels)
        if px.dtype.kind != "f":
            raise ValueError(
                f"path {str(p)!r}: OpenEXR channel {name!r} holds {px.dtype} samples (UINT), not radiance"
            )
        planes.append(px)
    shapes = {x.shape for x in planes}
    if len(shapes) != 1:
        raise ValueError(f"path {str(p)!r}: OpenEXR channels are subsampled differently {sorted(shapes)}")
    depth = max(x.dtype.itemsize * 8 for x in planes)
    arr = planes[0] if len(planes) == 1 else np.stack(planes, axis=-1)
    hint = header.get("encoding")
    hint = hint if hint in ("srgb", "linear") else None
    return arr, tuple(names), hint, {"_bits": depth}


def _npy_header(p: Path, *, memory: bool = True) -> tuple | None:
    """Check an NPY header's declared shape against the file's size and (`memory`) the memory available.

    Returns its ``(shape, dtype)``; None for an object array (refused by `np.load`).
    """
    fmt = np.lib.format
    try:
        with open(p, "rb") as f:
            version = fmt.read_magic(f)
            read = fmt.read_array_header_1_0 if version == (1, 0) else fmt.read_array_header_2_0
            shape, _, dtype = read(f)
            start = f.tell()
    except Exception as exc:
        raise ValueError(f"path {str(p)!r} is not a readable NPY file: {exc}") from None
    if dtype.hasobject:
        return None  # refused by np.load (allow_pickle=False) with its own message
    declared = float(np.prod([float(k) for k in shape])) * dtype.itemsize
    held = p.stat().st_size - start
    if declared > held:
        dims = " x ".join(str(int(k)) for k in shape)
        raise ValueError(
            f"path {str(p)!r} is not a readable NPY file: its header declares {dims} {dtype.name} samples "
            f"({_memory.format_bytes(declared)}) but the file holds {_memory.format_bytes(held)} of data"
        )
    if memory:
        _check_declared(p, shape, dtype)
    return tuple(int(k) for k in shape), dtype


def _read_npy(p: Path):
    _npy_header(p)
    try:
        arr = np.load(p, allow_pickle=False)
    except MemoryError:
        raise
    except Exception as exc:
        raise ValueError(f"path {str(p)!r} is not a readable NPY file: {exc}") from None
    if not isinstance(arr, np.ndarray):
        raise ValueError(f"path {str(p)!r} is not a single NPY array")
    n = 1 if arr.ndim == 2 else (arr.shape[-1] if arr.ndim == 3 else 0)
    names = ("Y",) if n == 1 else (("R", "G", "B") if n == 3 else tuple(f"band{k}" for k in range(n)))
    return arr, names, None, {}


_READERS = {"png": _read_png, "jpeg": _read_jpeg, "tiff": _read_tiff, "exr": _read_exr, "npy": _read_npy}
