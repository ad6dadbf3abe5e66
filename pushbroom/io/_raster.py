"""Rasters read through GDAL (rasterio) and TIFF headers read with tifffile, for `pushbroom.io.scene`.

Whether a path needs GDAL at all (a georeferenced or GDAL-only-codec TIFF),
the geometry of an affine transform (square pixels, the ground pixel size
of a projected CRS), the nodata value checked against the sample type, a
TIFF's own tags (encoding, transform, nodata) and a raster's mask read
window by window.
"""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import numpy as np

#: A transform whose two axes' cross product is below this fraction of the
#: product of their lengths is degenerate (the pixels have no area).
_DEGENERATE = 1e-12

#: Pixel axes whose lengths differ by more than this fraction are not square.
_SQUARE_RTOL = 1e-9


def _geometry(transform, crs_obj) -> dict:
    """pixel_size, pixel_unit, ground_pixel_size, geographic of an affine transform and a rasterio CRS."""
    t = tuple(float(v) for v in transform)[:6]
    a, b, c, d, e, f = t
    if not all(math.isfinite(v) for v in t):
        raise ValueError(f"its geotransform is not finite: {t!r}; fix the file's georeferencing")
    sx, sy = math.hypot(a, d), math.hypot(b, e)
    cross = abs(a * e - b * d)
    if sx == 0 or sy == 0 or cross <= _DEGENERATE * sx * sy:
        raise ValueError(f"its geotransform {t!r} is degenerate (pixels of zero area); fix the file's "
                         "georeferencing")
    if abs(sx - sy) > _SQUARE_RTOL * max(sx, sy) or abs(a * b + d * e) > _SQUARE_RTOL * sx * sy:
        angle = math.degrees(math.acos(max(-1.0, min(1.0, (a * b + d * e) / (sx * sy)))))
        raise ValueError(
            f"its pixels are not square ({sx!r} x {sy!r}, axes at {angle:.6g} deg): the simulator works on a "
            f"square grid; resample first (gdalwarp -tr {min(sx, sy):.6g} {min(sx, sy):.6g} -r cubic IN OUT)")
    out = {"pixel_size": sx, "transform": t, "pixel_unit": None, "ground_pixel_size": None, "geographic": False}
    if crs_obj is None:
        return out
    if getattr(crs_obj, "is_geographic", False):
        out.update(pixel_unit="degree", geographic=True)
        return out
    try:
        name, factor = crs_obj.linear_units_factor
    except Exception:  # a CRS without a linear unit (rasterio raises CRSError)
        return out
    out["pixel_unit"] = {"metre": "m", "meter": "m"}.get(str(name).lower(), str(name))
    out["ground_pixel_size"] = sx * float(factor)
    return out


def _crs_wkt(crs_obj):
    return None if crs_obj is None else crs_obj.to_wkt()


def _rasterio_open(path):
    from pushbroom._shared.extras import require

    require("geo", f"reading {str(path)!r} (a GDAL raster)")
    import rasterio
    from rasterio.errors import NotGeoreferencedWarning, RasterioIOError

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", NotGeoreferencedWarning)
            return rasterio.open(path)
    except (RasterioIOError, OSError) as exc:
        raise ValueError(f"path {str(path)!r} cannot be read as a raster: {' '.join(str(exc).split())}") from None


def _value_dtype(dtype) -> np.dtype:
    """float32 for samples of up to 16 bits and float32, float64 otherwise (the policy of `read_image`)."""
    dt = np.dtype(dtype)
    return np.dtype(np.float32) if dt.itemsize <= 2 or dt == np.float32 else np.dtype(np.float64)


def _check_nodata_value(nodata, dtype, path) -> float | None:
    if nodata is None:
        return None
    v = float(nodata)
    dt = np.dtype(dtype)
    if math.isnan(v):
        if dt.kind != "f":
            raise ValueError(f"path {str(path)!r}: its nodata value NaN cannot be represented in {dt.name} samples")
        return v
    if dt.kind in "ui":
        info = np.iinfo(dt)
        if not (v == math.floor(v) and info.min <= v <= info.max):
            raise ValueError(f"path {str(path)!r}: its nodata value {nodata!r} cannot be represented in {dt.name} "
                             f"samples ({info.min}..{info.max}); fix the file's nodata tag")
    elif dt.kind == "f" and math.isfinite(v) and float(np.asarray(v, dt)) != v:
        raise ValueError(f"path {str(path)!r}: its nodata value {nodata!r} cannot be represented in {dt.name} "
                         "samples; fix the file's nodata tag")
    return v


def is_georeferenced_raster(path) -> bool:
    """Whether rasterio is installed and `path` has a CRS, a non-identity transform, GCPs or RPCs."""
    try:
        import rasterio  # noqa: F401
    except ImportError:
        return False
    try:
        ds = _rasterio_open(path)
    except ValueError:
        return False
    with ds:
        return ds.crs is not None or not ds.transform.is_identity or bool(ds.gcps[0]) or ds.rpcs is not None


#: TIFF tags that georeference an image: ModelPixelScale, ModelTiepoint, ModelTransformation, GeoKeyDirectory,
#: and GDAL's RPCCoefficientTag.
_GEOTIFF_TAGS = (33550, 33922, 34264, 34735, 50844)


def may_be_georeferenced(path) -> bool:
    """False when the TIFF `path` is surely not georeferenced: no GeoTIFF tags and no sidecar (world file,
    ``.aux.xml``) that GDAL would read. Reads the header with tifffile: no rasterio import."""
    pp = Path(path)
    sidecars = [pp.with_suffix(s) for s in (".tfw", ".tifw", ".tiffw", ".wld")] + [Path(str(pp) + ".aux.xml")]
    if any(s.exists() for s in sidecars):
        return True
    try:
        import tifffile

        from pushbroom.io._readers import quiet_tifffile

        with quiet_tifffile(), tifffile.TiffFile(pp) as tf:
            return any(code in tf.pages[0].tags for code in _GEOTIFF_TAGS)
    except Exception:  # unreadable here: let GDAL decide
        return True


def _tiff_needs_gdal(path: Path) -> bool:
    """A TIFF that tifffile cannot read here (a codec without imagecodecs) or that is georeferenced."""
    try:
        import tifffile

        from pushbroom.io._readers import quiet_tifffile

        with quiet_tifffile(), tifffile.TiffFile(path) as tf:
            page = tf.pages[0]
            compression = int(getattr(page, "compression", 1))
            predictor = int(getattr(page, "predictor", 1))
    except Exception:
        compression, predictor = 1, 1
    from pushbroom.io._readers import tifffile_decodes

    if not tifffile_decodes(compression, predictor):
        return _gdal_installed() or _no_codec(path)
    return may_be_georeferenced(path) and is_georeferenced_raster(path)


def _gdal_installed() -> bool:
    try:
        import rasterio  # noqa: F401
    except ImportError:
        return False
    return True


def _no_codec(path) -> bool:
    """Refuse a compressed TIFF that neither GDAL (rasterio) nor tifffile (without imagecodecs) can decode."""
    try:
        import imagecodecs  # noqa: F401
    except ImportError:
        from pushbroom._shared.extras import install_command

        raise ValueError(f"path {str(path)!r} is a compressed TIFF whose codec needs GDAL or imagecodecs: "
                         f"{install_command('geo')} (or pip install imagecodecs)") from None
    return False


def _tiff_encoding_hint(ds) -> str | None:
    """The encoding a TIFF written by `pushbroom.io.write_image` records in its description."""
    import json

    text = ds.tags().get("TIFFTAG_IMAGEDESCRIPTION")
    try:
        hint = json.loads(text).get("encoding") if text else None
    except (ValueError, AttributeError):
        return None
    return hint if hint in ("linear", "srgb") else None


def _tiff_tag_transform(path):
    """The affine transform (a, b, c, d, e, f) a TIFF's GeoTIFF tags state, or None (tifffile: the header only)."""
    if Path(path).suffix.lower() not in (".tif", ".tiff"):
        return None
    try:
        import tifffile

        from pushbroom.io._readers import quiet_tifffile

        with quiet_tifffile(), tifffile.TiffFile(path) as tf:
            tags = tf.pages[0].tags
            matrix, scale, tie = (tags.get(k) for k in (34264, 33550, 33922))
            if matrix is not None:
                m = [float(v) for v in matrix.value]
                return (m[0], m[1], m[3], m[4], m[5], m[7])
            if scale is None or tie is None:
                return None
            sx, sy = float(scale.value[0]), float(scale.value[1])
            i0, j0, _, x0, y0, _ = (float(v) for v in tie.value[:6])
            return (sx, 0.0, x0 - i0 * sx, 0.0, -sy, y0 + j0 * sy)
    except Exception:  # an unreadable header: GDAL read the file, its word stands
        return None


def _tiff_nodata_tag(path):
    """The GDAL_NODATA tag (42113) of a TIFF as a float, or None (read with tifffile: the header only)."""
    try:
        import tifffile

        from pushbroom.io._readers import quiet_tifffile

        with quiet_tifffile(), tifffile.TiffFile(path) as tf:
            tag = tf.pages[0].tags.get(42113)
            return None if tag is None else float(str(tag.value).strip().strip("\x00"))
    except Exception:  # no tifffile, no tag, or tifffile's own errors on an odd file: GDAL's word stands
        return None


def _warped(ds, crs: str):
    """`ds` reprojected to `crs` on square pixels (GDAL's warper, cubic; the source's nodata and masks kept)."""
    from rasterio.crs import CRS
    from rasterio.enums import Resampling
    from rasterio.vrt import WarpedVRT
    from rasterio.warp import calculate_default_transform

    try:
        target = CRS.from_user_input(crs)
    except Exception as exc:  # rasterio's CRSError
        raise ValueError(f"reproject must name a CRS (e.g. 'EPSG:32633'), got {crs!r}: {exc}") from None
    if not target.is_projected:
        raise ValueError(f"reproject must name a projected CRS (lengths, not degrees), got {crs!r}")
    with warnings.catch_warnings():   # rasterio's own use of affine's deprecated '*' (not ours to change)
        warnings.filterwarnings("ignore", message="Use `@` matmul", category=PendingDeprecationWarning)
        t, w, h = calculate_default_transform(ds.crs, target, ds.width, ds.height, *ds.bounds)
    res = min(abs(t.a), abs(t.e))     # square pixels no coarser than GDAL's choice
    from affine import Affine

    x0, y0 = t.c, t.f
    w = int(math.ceil(w * abs(t.a) / res))
    h = int(math.ceil(h * abs(t.e) / res))
    return WarpedVRT(ds, crs=target, transform=Affine(res, 0.0, x0, 0.0, -res, y0), width=w, height=h,
                     resampling=Resampling.cubic)


class _RasterMaskReader:
    """Array-like of a raster's nodata mask (True = no data), read window by window (picklable)."""

    def __init__(self, path: str, bands, shape):
        self.path, self.bands = str(path), [k + 1 for k in bands]
        self.shape, self.ndim, self.dtype = tuple(shape[:2]), 2, np.dtype(bool)

    def __getitem__(self, key):
        from rasterio.windows import Window

        key = key if isinstance(key, tuple) else (key,)
        key = key + (slice(None),) * (2 - len(key))
        rows, cols = range(self.shape[0])[key[0]], range(self.shape[1])[key[1]]
        if len(rows) == 0 or len(cols) == 0 or rows.step != 1 or cols.step != 1:
            return np.zeros((len(rows), len(cols)), bool)
        with _rasterio_open(self.path) as ds:
            valid = ds.read_masks(self.bands, window=Window(cols.start, rows.start, len(cols), len(rows)))
        return ~np.all(valid != 0, axis=0)


def _or_nan(mask, raw):
    """`mask` (lazy or None) joined with the NaN of a float file's values (a file's NaN is nodata)."""
    import dask.array as da

    if np.dtype(raw.dtype).kind != "f":
        return mask
    nan = da.isnan(raw) if raw.ndim == 2 else da.isnan(raw).any(axis=-1)
    return nan if mask is None else (mask | nan)
