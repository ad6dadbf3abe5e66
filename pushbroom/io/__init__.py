"""Reading and writing images: PNG, JPEG, TIFF, OpenEXR and NPY.

The simulator works on linear radiance, so reading an image decides what its
stored values mean. One policy, applied in `read_image`:

* **8-bit (and lower) integer data is sRGB-encoded** (PNG, TIFF, NPY), and
  JPEG always is: it is scaled to [0, 1] and decoded with the IEC 61966-2-1
  curve (`pushbroom.colour.srgb_to_linear`).
* **16-bit integer and floating-point data is linear**: 16-bit integers are
  scaled to [0, 1]; floats are kept as they are.
* A PNG file that says what it holds overrides the bit-depth default: an
  ``sRGB`` chunk, or a ``gAMA`` chunk of 1/2.2 (what sRGB encoders write),
  means sRGB; ``gAMA`` = 1 means linear; any other ``gAMA`` g means the power
  law ``linear = value ** (1/g)``. An ICC profile (``iCCP``) alone is not
  interpreted: the bit-depth default applies. TIFF and EXR files written by
  `write_image` record their encoding (TIFF description, EXR ``encoding``
  attribute) and it is honoured the same way.
* ``linear=True`` says the values are linear already and skips any decoding.
* Alpha channels are never decoded (they are coverage, not radiance).
* Other integer depths (32-bit) are scaled by the largest value of their type;
  signed integers by their largest positive value.

Data types: 8- and 16-bit integers and half floats are returned as float32,
float32 as float32, float64 as float64, 32-bit integers as float64. Images
are (H, W) for one band, (H, W, C) for C bands; the pixel (row, col) has its
centre at x = col p, y = row p (docs/theory.md sec. 6). A JPEG file's EXIF
orientation tag is applied as image viewers apply it: rows and columns are
those of the picture as displayed, not as stored.

`write_image` writes EXR (float32), TIFF (float32), PNG16 (16-bit),
PNG8 (8-bit) and NPY, atomically (a temporary file in the destination folder,
then a rename) and never over an existing file unless ``overwrite=True``.
"""

from __future__ import annotations

import os
import struct
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from pushbroom._shared.atomic import OutputFiles, save_npy
from pushbroom.io._readers import (  # noqa: F401 - imported from here by geo, scene, chunked and the CLI
    _READERS,
    _npy_header,
    declared_samples,
    _read_npy,
    _rgb_names,
    quiet_tifffile,
)
from pushbroom.io.colour import linear_to_srgb, srgb_to_linear

__all__ = ["Image", "read_image", "write_image", "declared_shape", "READ_FORMATS", "WRITE_FORMATS"]

#: Formats `read_image` knows, by file-name suffix (lower case).
READ_FORMATS = {
    ".png": "png",
    ".jpg": "jpeg",
    ".jpeg": "jpeg",
    ".tif": "tiff",
    ".tiff": "tiff",
    ".exr": "exr",
    ".npy": "npy",
}

#: Formats `write_image` writes, with the suffix each uses.
WRITE_FORMATS = {"exr": ".exr", "tiff": ".tif", "png16": ".png", "png8": ".png", "npy": ".npy"}

_SUFFIX_TO_WRITE = {".exr": "exr", ".tif": "tiff", ".tiff": "tiff", ".npy": "npy"}

_MAGIC = {
    "png": (b"\x89PNG\r\n\x1a\n",),
    "jpeg": (b"\xff\xd8",),
    "tiff": (b"II*\x00", b"MM\x00*", b"II+\x00", b"MM\x00+"),
    "exr": (b"\x76\x2f\x31\x01",),
    "npy": (b"\x93NUMPY",),
}


@dataclass(frozen=True)
class Image:
    """An image read by `read_image`, with what is known about its values.

    Parameters
    ----------
    data : (H, W) or (H, W, C) ndarray of float32 or float64
        Linear values (radiance in arbitrary units; [0, 1] for integer files)
        unless `linearised` is False and `encoding` is not ``"linear"``.
    encoding : str
        How the stored values were interpreted: ``"srgb"``, ``"linear"`` or
        ``"gamma G"`` (a PNG power law).
    linearised : bool
        Whether a decoding curve was applied to reach `data`.
    bit_depth : int
        Bits per stored sample (8, 16, 32, 64; 16 for half floats).
    sample_format : str
        ``"uint"``, ``"int"`` or ``"float"``: the stored sample type.
    channels : tuple of str
        Channel names, one per band: ``("Y",)``, ``("R", "G", "B")``,
        ``("R", "G", "B", "A")``, EXR channel names, or ``band0``...
    format : str
        ``"png"``, ``"jpeg"``, ``"tiff"``, ``"exr"`` or ``"npy"``.
    source : str
        The path read.
    pixel_size : float or None
        Pixel size from the file (GeoTIFF ModelPixelScale, square pixels
        only), in the file's map units; None when the file does not say.
    transform : tuple of 6 floats or None
        GeoTIFF affine transform in GDAL order ``(x0, dx, 0, y0, 0, -dy)``
        of the pixel corner, when the file has a tie point and a scale
        (a PixelIsPoint tie point is moved to the corner).
    crs : str or None
        ``"EPSG:n"`` from the GeoTIFF projected or geographic CRS key; None
        when absent or user-defined (`pushbroom.geo` reads full georeferencing).
    """

    data: np.ndarray
    encoding: str
    linearised: bool
    bit_depth: int
    sample_format: str
    channels: tuple
    format: str
    source: str
    pixel_size: float | None = None
    transform: tuple | None = None
    crs: str | None = None

    @property
    def shape(self) -> tuple:
        """Shape of `data`."""
        return self.data.shape

    @property
    def alpha(self) -> int | None:
        """Index of the alpha channel in the last axis, or None."""
        return self.channels.index("A") if "A" in self.channels and self.data.ndim == 3 else None


# ---------------------------------------------------------------------- reading
def _check_path(path, what: str = "path") -> Path:
    try:
        p = Path(os.fspath(path))
    except TypeError:
        raise ValueError(f"{what} must be a file path, got {path!r}") from None
    return p


def _format_of(p: Path) -> str:
    suffix = p.suffix.lower()
    if suffix not in READ_FORMATS:
        known = ", ".join(sorted(READ_FORMATS))
        raise ValueError(f"path {str(p)!r} has an unknown image extension {p.suffix!r}; known: {known}")
    return READ_FORMATS[suffix]


def _sniff(p: Path, fmt: str) -> None:
    if not p.exists():
        raise ValueError(f"path {str(p)!r} does not exist")
    if not p.is_file():
        raise ValueError(f"path {str(p)!r} is not a file")
    try:
        with open(p, "rb") as f:
            head = f.read(8)
    except OSError as exc:
        raise ValueError(f"path {str(p)!r} cannot be read: {exc.strerror or exc}") from None
    if not any(head.startswith(m) for m in _MAGIC[fmt]):
        found = next((k for k, ms in _MAGIC.items() if any(head.startswith(m) for m in ms)), None)
        what = f"{found.upper()} data" if found else f"not {fmt.upper()} data"
        raise ValueError(f"path {str(p)!r} has a {fmt.upper()} extension but holds {what}")


def _lut_decode(arr: np.ndarray, curve) -> np.ndarray:
    """Apply `curve` to unsigned 8/16-bit codes through a lookup table (exact)."""
    top = np.iinfo(arr.dtype).max
    lut = curve(np.arange(top + 1, dtype=np.float64) / top).astype(np.float32)
    return lut[arr]


def declared_shape(path: str | os.PathLike[str]) -> tuple[tuple[int, ...], np.dtype] | None:
    """``(shape, dtype)`` of the samples an image file's header declares, without decoding them.

    What a caller checks its own memory estimate against before reading a
    file whose decoded size may be far beyond its size on disk (a small PNG
    can declare 30000 x 30000 samples): PNG, JPEG, TIFF, EXR and NPY headers.

    Parameters
    ----------
    path : str or os.PathLike
        An image file of a `READ_FORMATS` suffix.

    Returns
    -------
    tuple or None
        ``(shape, dtype)``, shape ``(H, W)`` or ``(H, W, channels)``; None
        when the header does not say (a JPEG whose frame header follows its
        scan) or the suffix is not one `read_image` knows.

    Raises
    ------
    ValueError
        If the header cannot be read.
    """
    p = Path(path)
    if p.suffix.lower() not in READ_FORMATS or not p.is_file():
        return None
    return declared_samples(p, _format_of(p))


def read_image(path: str | os.PathLike[str], *, linear: bool = False) -> Image:
    """Read an image file as linear values for the simulator.

    Parameters
    ----------
    path : str or os.PathLike
        A ``.png``, ``.jpg``/``.jpeg``, ``.tif``/``.tiff``, ``.exr`` or
        ``.npy`` file. The content must match the extension.
    linear : bool, default False
        The stored values are linear already: scale integers to [0, 1] but
        apply no decoding curve, whatever the bit depth or PNG chunks say.

    Returns
    -------
    Image
        ``data`` is (H, W) or (H, W, C), float32 (8/16-bit integers, half and
        single floats) or float64 (double floats, 32-bit integers).

    Raises
    ------
    ValueError
        If the path does not exist or is not a file, the extension is unknown,
        the content does not match the extension or cannot be decoded, the
        array is not (H, W) or (H, W, C) with H, W >= 1, or the samples are
        not real numbers (bool, complex, object, EXR UINT); if an NPY header
        declares more data than the file holds.
    pushbroom._shared.memory.NotEnoughMemory
        (a ValueError) If the file's header (NPY, PNG IHDR, JPEG SOF, TIFF
        series, EXR data window) declares more samples than the memory
        available holds: checked before anything is decoded.

    Notes
    -----
    The decoding policy is in the module docstring: 8-bit integers are
    sRGB-encoded, 16-bit integers and floats are linear, unless a PNG
    ``sRGB``/``gAMA`` chunk says otherwise or `linear` is True. sRGB decoding
    is the piecewise curve of IEC 61966-2-1, applied exactly through a lookup
    table on the integer codes.

    Examples
    --------
    >>> import numpy as np, tempfile, os
    >>> d = tempfile.mkdtemp()
    >>> _ = write_image(os.path.join(d, "a.png"), np.full((2, 3), 0.5), format="png8")
    >>> im = read_image(os.path.join(d, "a.png"))
    >>> im.encoding, im.data.dtype, im.data.shape
    ('srgb', dtype('float32'), (2, 3))
    >>> round(float(im.data[0, 0]), 2)
    0.5
    """
    p = _check_path(path)
    fmt = _format_of(p)
    _sniff(p, fmt)
    arr, names, hint, extra = _READERS[fmt](p)
    arr = np.asarray(arr)
    if arr.ndim not in (2, 3) or arr.shape[0] < 1 or arr.shape[1] < 1 or (arr.ndim == 3 and arr.shape[2] < 1):
        raise ValueError(f"path {str(p)!r} holds an array of shape {arr.shape}; expected (H, W) or (H, W, C)")
    if arr.ndim == 3 and arr.shape[2] == 1:
        arr = arr[..., 0]
        names = names[:1]
    kind = arr.dtype.kind
    if kind not in "uif":
        raise ValueError(f"path {str(p)!r} holds samples of type {arr.dtype}; expected integers or real floats")
    bits = int(extra.get("_bits", arr.dtype.itemsize * 8))
    sample_format = {"f": "float", "u": "uint", "i": "int"}[kind]
    default = "srgb" if (kind in "ui" and arr.dtype.itemsize == 1) else "linear"
    encoding = "linear" if linear else (hint or default)
    alpha = names.index("A") if (arr.ndim == 3 and "A" in names) else None

    if kind == "u" and arr.dtype.itemsize <= 2:
        top = float(np.iinfo(arr.dtype).max)
        if encoding == "linear":
            data = arr.astype(np.float32) / np.float32(top)
        else:
            curve = _decoder(encoding, extra.get("_exponent"))
            data = _lut_decode(arr, curve)
            if alpha is not None:
                data[..., alpha] = arr[..., alpha].astype(np.float32) / np.float32(top)
    else:
        if kind in "ui":
            top = float(np.iinfo(arr.dtype).max)
            data = arr.astype(np.float32 if arr.dtype.itemsize <= 2 else np.float64) / top
        elif arr.dtype.itemsize <= 4:
            data = arr.astype(np.float32, copy=False)
        else:
            data = arr.astype(np.float64, copy=False)
        if encoding != "linear":
            colour = _decoder(encoding, extra.get("_exponent"))(data).astype(data.dtype, copy=False)
            if alpha is not None:
                colour[..., alpha] = data[..., alpha]
            data = colour
    data = np.ascontiguousarray(data)
    return Image(
        data=data,
        encoding=encoding,
        linearised=encoding != "linear",
        bit_depth=bits,
        sample_format=sample_format,
        channels=tuple(names),
        format=fmt,
        source=str(p),
        pixel_size=extra.get("pixel_size"),
        transform=extra.get("transform"),
        crs=extra.get("crs"),
    )


def _decoder(encoding: str, exponent: float | None):
    if encoding == "srgb":
        return srgb_to_linear

    def power(v):
        return np.sign(v) * np.abs(v) ** exponent

    return power


# ---------------------------------------------------------------------- writing
def _png_chunk(kind: bytes, body: bytes) -> bytes:
    return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body) & 0xFFFFFFFF)


def _encode_png(q: np.ndarray, encoding: str) -> bytes:
    import cv2

    if q.ndim == 3:
        q = q[..., [2, 1, 0] + list(range(3, q.shape[2]))]
    ok, buf = cv2.imencode(".png", np.ascontiguousarray(q), [cv2.IMWRITE_PNG_COMPRESSION, 6])
    if not ok:  # pragma: no cover - OpenCV refuses only unsupported layouts, checked before
        raise ValueError("PNG encoding failed")
    raw = buf.tobytes()
    # colour chunks go right after IHDR (8-byte signature + 25-byte IHDR chunk)
    if encoding == "srgb":
        extra = _png_chunk(b"sRGB", b"\x00") + _png_chunk(b"gAMA", struct.pack(">I", 45455))
    else:
        extra = _png_chunk(b"gAMA", struct.pack(">I", 100000))
    return raw[:33] + extra + raw[33:]


def _check_storable(arr: np.ndarray, fmt: str) -> None:
    """Refuse finite values that the format's float32 would turn into inf."""
    if fmt in ("exr", "tiff") and arr.dtype.itemsize > 4:
        top = float(np.finfo(np.float32).max)
        over = np.abs(arr) > top
        if over.any():
            k = int(np.count_nonzero(over & np.isfinite(arr)))
            if k:
                raise ValueError(
                    f"data for {fmt} (stored as float32) has {k} value(s) beyond float32's range "
                    f"(|x| <= {top:.4g}, largest {float(np.nanmax(np.abs(arr[np.isfinite(arr)]))):.4g}): they would "
                    "be stored as inf; scale the data or write npy (float64)"
                )


def _write_payload(tmp: str, fmt: str, data: np.ndarray, encoding: str) -> None:
    if fmt == "npy":
        save_npy(tmp, data)
    elif fmt == "tiff":
        import tifffile

        n = 1 if data.ndim == 2 else data.shape[2]
        tifffile.imwrite(
            tmp,
            np.ascontiguousarray(data, dtype=np.float32),
            photometric="rgb" if n in (3, 4) else "minisblack",
            planarconfig="contig" if n > 1 else None,
            extrasamples=("unassalpha",) if n in (2, 4) else None,
            compression="zlib",
            metadata={"encoding": encoding},
        )
    elif fmt == "exr":
        import OpenEXR

        planes = [data] if data.ndim == 2 else [data[..., k] for k in range(data.shape[2])]
        names = _rgb_names(len(planes))
        channels = {nm: np.ascontiguousarray(pl, dtype=np.float32) for nm, pl in zip(names, planes)}
        header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage, "encoding": encoding}
        try:
            OpenEXR.File(header, channels).write(tmp)
        except RuntimeError as exc:  # OpenEXR reports I/O errors (full disk, quota) so
            raise OSError(_exr_reason(str(exc))) from None
    else:
        if fmt == "png16":
            q = np.rint(np.clip(data, 0.0, 1.0) * 65535.0).astype(np.uint16)
        else:
            q = np.rint(np.clip(data, 0.0, 1.0) * 255.0).astype(np.uint8)
        with open(tmp, "wb") as f:
            f.write(_encode_png(q, encoding))


def _exr_reason(message: str) -> str:
    """The cause in an OpenEXR error message ("Failed to write ... "x.exr". File too large.")."""
    tail = message.rsplit('". ', 1)
    return tail[1].rstrip(".") if len(tail) == 2 and tail[1].strip() else message


def write_image(path: str | os.PathLike[str], data: npt.ArrayLike, *, format: str | None = None,
                encoding: str | None = None, overwrite: bool = False) -> Path:
    """Write an image atomically.

    Parameters
    ----------
    path : str or os.PathLike
        Destination file; its folder must exist.
    data : (H, W) or (H, W, C) array_like of real numbers
        Linear values (radiance). For PNG, [0, 1] maps to the full code range
        and values outside are clipped.
    format : {"exr", "tiff", "png16", "png8", "npy"}, optional
        (``"tif"`` and ``"png"`` are read as the suffixes are.) Default from
        the suffix of `path`: ``.exr``, ``.tif``/``.tiff``,
        ``.npy``; ``.png`` means ``png8`` when `encoding` is ``"srgb"`` and
        ``png16`` otherwise. EXR and TIFF store float32; NPY stores float32 or
        float64 as given (other types as float64).
    encoding : {"linear", "srgb"}, optional
        ``"srgb"`` encodes the values with the IEC 61966-2-1 curve before
        they are stored; ``"linear"`` stores them as they are. Default
        ``"srgb"`` for png8, ``"linear"`` for every other format. The file
        records the choice (PNG ``sRGB`` + ``gAMA`` 1/2.2 or ``gAMA`` 1, a
        TIFF description, an EXR ``encoding`` attribute) so that
        `read_image` reads it back as linear values; NPY cannot record it
        and takes ``"linear"`` only. An alpha band (the last of 2 or 4 in
        TIFF and EXR, of 4 in PNG) is never encoded.
    overwrite : bool, default False
        Replace an existing file. Without it an existing `path` is an error
        and is left untouched.

    Returns
    -------
    pathlib.Path
        The path written.

    Raises
    ------
    ValueError
        If `format` or `encoding` is unknown, the suffix does not name a
        format, `encoding` is ``"srgb"`` for NPY, `data` is not (H, W) or (H, W, C) of real numbers, a PNG gets
        a band count other than 1, 3 or 4 or non-finite values, EXR or TIFF
        (float32) gets finite values beyond float32's range, or the
        folder does not exist.
    FileExistsError
        If `path` exists and `overwrite` is False (decided at the rename, so
        of two writers racing for one new `path` exactly one succeeds).
    OSError
        If the file cannot be written (full disk, quota, read-only folder,
        file size limit; OpenEXR's errors included): one line naming `path`;
        nothing is left behind.

    Notes
    -----
    PNG16 stores ``round(65535 clip(x, 0, 1))`` (linear) and PNG8 stores
    ``round(255 clip(srgb(x), 0, 1))``: the quantisation step is 1/65535
    (linear) and 1/255 (encoded) respectively. The file is first written to a
    temporary file in the same folder and then renamed over `path`, so no
    reader ever sees a partial file; it is created with the user's umask.

    Examples
    --------
    >>> import numpy as np, tempfile, os
    >>> d = tempfile.mkdtemp()
    >>> p = write_image(os.path.join(d, "x.exr"), np.ones((4, 5, 3)))
    >>> read_image(p).channels
    ('R', 'G', 'B')
    """
    p = _check_path(path)
    if encoding not in (None, "linear", "srgb"):
        raise ValueError(f"encoding must be 'linear' or 'srgb', got {encoding!r}")
    if format is None:
        suffix = p.suffix.lower()
        if suffix == ".png":
            fmt = "png8" if encoding == "srgb" else "png16"
        elif suffix in _SUFFIX_TO_WRITE:
            fmt = _SUFFIX_TO_WRITE[suffix]
        else:
            raise ValueError(
                f"path {str(p)!r}: cannot tell the format from the extension {p.suffix!r}; "
                f"use .exr, .tif, .tiff, .png or .npy, or pass format= one of {', '.join(WRITE_FORMATS)}"
            )
    else:
        fmt = str(format).lower()
        fmt = {"tif": "tiff", "png": "png8" if encoding == "srgb" else "png16"}.get(fmt, fmt)
        if fmt not in WRITE_FORMATS:
            raise ValueError(f"format must be one of {', '.join(WRITE_FORMATS)}, got {format!r}")
    if encoding is None:
        encoding = "srgb" if fmt == "png8" else "linear"
    if fmt == "npy" and encoding == "srgb":
        raise ValueError("encoding='srgb' needs a format that records it (exr, tiff, png16, png8), got format 'npy'")

    arr = np.asarray(data)
    if arr.dtype.kind not in "uif" or arr.dtype == np.bool_:
        raise ValueError(f"data must hold real numbers, got dtype {arr.dtype}")
    if arr.ndim not in (2, 3) or 0 in arr.shape:
        raise ValueError(f"data must be (H, W) or (H, W, C) with no empty axis, got shape {arr.shape}")
    if arr.ndim == 3 and arr.shape[2] == 1:
        arr = arr[..., 0]
    if arr.dtype.kind in "ui" or arr.dtype.itemsize > 8:
        arr = arr.astype(np.float64)
    elif arr.dtype == np.float16:
        arr = arr.astype(np.float32)
    if fmt.startswith("png"):
        n = 1 if arr.ndim == 2 else arr.shape[2]
        if n not in (1, 3, 4):
            raise ValueError(f"data for {fmt} must have 1, 3 or 4 bands (grey, RGB, RGBA), got shape {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"data for {fmt} must be finite (PNG has no NaN or Inf), got {int(np.sum(~np.isfinite(arr)))} non-finite values")
    _check_storable(arr, fmt)
    if encoding == "srgb":
        enc = linear_to_srgb(arr)
        if fmt != "npy" and arr.ndim == 3 and arr.shape[2] in (2, 4):  # alpha stays linear
            enc[..., -1] = arr[..., -1]
        arr = enc

    folder = p.parent if str(p.parent) else Path(".")
    if not folder.is_dir():
        raise ValueError(f"path {str(p)!r}: folder {str(folder)!r} does not exist")
    with OutputFiles([p], overwrite=overwrite) as out:
        _write_payload(str(out.temp(p)), fmt, arr, encoding)
        out.commit()
    return p
