"""GeoTIFF input and output (optional extra ``geo``: rasterio).

Conventions (docs/theory.md sec. 6): input pixel ``(row, col)`` has its centre at
image coordinates ``x = col p, y = row p`` (``p`` the pixel size given to
`pushbroom.simulate`). GDAL's geotransform ``A`` maps *corner* coordinates:
raster position ``(col, row)`` is the top-left corner of that pixel and
``(col + 1/2, row + 1/2)`` its centre. So an image point maps to the world as

    world(x, y) = A (x / p + 1/2, y / p + 1/2).

The charge image is written with the geotransform ``G`` that sends the
centre ``(m + 1/2, n + 1/2)`` of cell (line n, detector m) to the ground
position of ``r_mn = r0 + m r1 + n r2``:

    G(u, v) = world(r0 + (u - 1/2) r1 + (v - 1/2) r2),

an affine map with the lattice's shear and rotation, exact up to rounding.
The restored image lies on the input grid and keeps the input's transform.

rasterio is imported inside the functions; everything else of the package
works without it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ._checks import positive

__all__ = [
    "GeoImage",
    "read_geotiff",
    "image_to_world",
    "charge_transform",
    "write_charge_geotiff",
    "write_restored_geotiff",
    "is_geotiff",
    "has_geokeys",
    "write_geotiff",
]


def _rasterio():
    from ._extras import require

    require("geo", "GeoTIFF support")
    import rasterio

    return rasterio


def has_geokeys(path) -> bool:
    """True if `path` is a TIFF carrying GeoTIFF tags (read with tifffile: no rasterio needed)."""
    if Path(path).suffix.lower() not in (".tif", ".tiff"):
        return False
    import tifffile

    try:
        with tifffile.TiffFile(path) as tf:
            return bool(tf.is_geotiff)
    except Exception:  # not a readable TIFF: the reader says why
        return False


def _affine(t):
    from affine import Affine

    if isinstance(t, Affine):
        return t
    try:
        vals = [float(v) for v in t]
    except (TypeError, ValueError):
        raise ValueError(f"transform must be an Affine or 6 numbers (a, b, c, d, e, f), got {t!r}") from None
    if len(vals) not in (6, 9) or not all(math.isfinite(v) for v in vals):
        raise ValueError(f"transform must be an Affine or 6 finite numbers (a, b, c, d, e, f), got {t!r}")
    return Affine(*vals[:6])


@dataclass(frozen=True)
class GeoImage:
    """A GeoTIFF read by `read_geotiff`.

    Attributes
    ----------
    image : (H, W) or (H, W, bands) ndarray of float64 (float32 stays float32)
    crs : str or None
        The coordinate reference system as WKT, None if the file has none.
    transform : affine.Affine
        GDAL geotransform (corner convention): raster ``(col, row)`` -> world.
    pixel_size_x, pixel_size_y : float
        Lengths (CRS units) of one pixel step along a row and down a column,
        from the transform: ``hypot(a, d)`` and ``hypot(b, e)``.
    nodata : float or None
    """

    image: np.ndarray
    crs: str | None
    transform: object
    pixel_size_x: float
    pixel_size_y: float
    nodata: float | None

    @property
    def pixel_size(self) -> float:
        """The (square) pixel size, CRS units.

        Raises
        ------
        ValueError
            If the pixels are not square or the axes are not perpendicular
            (the simulator works on a square grid).
        """
        t = self.transform
        dot = t.a * t.b + t.d * t.e
        sx, sy = self.pixel_size_x, self.pixel_size_y
        if abs(sx - sy) > 1e-9 * max(sx, sy) or abs(dot) > 1e-9 * sx * sy:
            raise ValueError(
                f"GeoTIFF pixels must be square with perpendicular axes to simulate, got pixel sizes "
                f"{sx!r} x {sy!r} and axes at {math.degrees(math.acos(max(-1.0, min(1.0, dot / (sx * sy))))):.6f} deg"
            )
        return sx


def is_geotiff(path) -> bool:
    """True if `path` is a TIFF with georeferencing (a CRS or a non-trivial transform) and rasterio is there."""
    if Path(path).suffix.lower() not in (".tif", ".tiff"):
        return False
    try:
        import rasterio
        from rasterio.errors import NotGeoreferencedWarning, RasterioIOError
    except ImportError:
        return False
    import warnings

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", NotGeoreferencedWarning)
            with rasterio.open(path) as ds:
                return ds.crs is not None or not ds.transform.is_identity
    except (RasterioIOError, OSError):
        return False


def read_geotiff(path) -> GeoImage:
    """Read a GeoTIFF: image, CRS and geotransform.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    GeoImage

    Raises
    ------
    ValueError
        If rasterio is missing or the file cannot be read as a raster.

    Notes
    -----
    Bands come last, ``(H, W, bands)``; a single band gives ``(H, W)``.
    Integer data are converted to float64 without scaling (digital numbers,
    a linear signal); float32 stays float32.

    Examples
    --------
    >>> import tempfile, os
    >>> from affine import Affine
    >>> d = tempfile.mkdtemp()
    >>> g = GeoImage(np.ones((4, 5)), None, Affine(2.0, 0, 100.0, 0, -2.0, 50.0), 2.0, 2.0, None)
    >>> write_restored_geotiff(os.path.join(d, "r.tif"), g.image, input_transform=g.transform, crs=None)
    >>> r = read_geotiff(os.path.join(d, "r.tif"))
    >>> (r.image.shape, r.pixel_size, r.transform.c)
    ((4, 5), 2.0, 100.0)
    """
    rasterio = _rasterio()
    import warnings

    from rasterio.errors import NotGeoreferencedWarning, RasterioIOError

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", NotGeoreferencedWarning)
            with rasterio.open(path) as ds:
                data = ds.read()
                crs = ds.crs.to_wkt() if ds.crs is not None else None
                t = ds.transform
                nodata = ds.nodata
    except (RasterioIOError, OSError) as exc:
        raise ValueError(f"GeoTIFF {str(path)!r} cannot be read: {exc}") from None
    if data.dtype != np.float32:
        data = data.astype(np.float64)
    image = data[0] if data.shape[0] == 1 else np.moveaxis(data, 0, -1)
    return GeoImage(
        image=np.ascontiguousarray(image),
        crs=crs,
        transform=t,
        pixel_size_x=math.hypot(t.a, t.d),
        pixel_size_y=math.hypot(t.b, t.e),
        nodata=None if nodata is None else float(nodata),
    )


def image_to_world(x, y, *, input_transform, pixel_size: float):
    """World coordinates of image points ``(x, y)`` (length unit, pixel-centre convention).

    ``world = A (x / p + 1/2, y / p + 1/2)`` (module docstring).

    Examples
    --------
    >>> from affine import Affine
    >>> image_to_world(0.0, 0.0, input_transform=Affine(10, 0, 500, 0, -10, 900), pixel_size=1.0)
    (505.0, 895.0)
    """
    a = _affine(input_transform)
    p = float(pixel_size)
    u = np.asarray(x, dtype=float) / p + 0.5
    v = np.asarray(y, dtype=float) / p + 0.5
    wx = a.a * u + a.b * v + a.c
    wy = a.d * u + a.e * v + a.f
    if wx.ndim == 0:
        return float(wx), float(wy)
    return wx, wy


def _lattice_from_positions(positions):
    pos = np.asarray(positions, dtype=float)
    if pos.ndim != 3 or pos.shape[2] != 2 or pos.shape[0] < 2 or pos.shape[1] < 2:
        raise ValueError(f"positions must be (lines >= 2, detectors >= 2, 2), got shape {pos.shape}")
    r0 = pos[0, 0]
    r1 = pos[0, 1] - pos[0, 0]
    r2 = pos[1, 0] - pos[0, 0]
    return r0, r1, r2


def charge_transform(positions, *, input_transform, pixel_size: float):
    """The geotransform of the charge image: cell centre (m + 1/2, n + 1/2) -> world of r_mn.

    Parameters
    ----------
    positions : (lines, detectors, 2) array_like
        ``r_mn`` in image coordinates (`SimulationResult.positions`), length unit.
    input_transform : affine.Affine or 6 numbers
        The input GeoTIFF's transform (GDAL corner convention).
    pixel_size : float
        The pixel size `simulate` was given (length unit per input pixel).

    Returns
    -------
    affine.Affine
        Sheared and rotated in general.

    Examples
    --------
    >>> from affine import Affine
    >>> pos = np.array([[[0.0, 0.0], [2.0, 0.0]], [[1.0, 2.0], [3.0, 2.0]]])
    >>> g = charge_transform(pos, input_transform=Affine.identity(), pixel_size=1.0)
    >>> (g.a, g.b, g.c, g.d, g.e, g.f)        # centre (1/2, 1/2) -> r_00 = (0, 0) + (1/2, 1/2)
    (2.0, 1.0, -1.0, 0.0, 2.0, -0.5)
    """
    a = _affine(input_transform)
    from affine import Affine

    p = positive("pixel_size", pixel_size)
    r0, r1, r2 = _lattice_from_positions(positions)
    q0 = r0 - 0.5 * r1 - 0.5 * r2
    # S: charge raster (u, v) -> input raster (corner convention); G = A o S
    s = (r1[0] / p, r2[0] / p, q0[0] / p + 0.5, r1[1] / p, r2[1] / p, q0[1] / p + 0.5)
    return Affine(
        a.a * s[0] + a.b * s[3], a.a * s[1] + a.b * s[4], a.a * s[2] + a.b * s[5] + a.c,
        a.d * s[0] + a.e * s[3], a.d * s[1] + a.e * s[4], a.d * s[2] + a.e * s[5] + a.f,
    )


def _write(path, data, transform, crs, *, overwrite: bool, nodata=None) -> None:
    rasterio = _rasterio()
    path = Path(path)
    if path.exists() and not overwrite:
        raise ValueError(f"{str(path)!r} exists; pass overwrite=True to replace it")
    arr = np.asarray(data)
    if arr.ndim == 2:
        arr = arr[None]
    elif arr.ndim == 3:
        arr = np.moveaxis(arr, -1, 0)
    else:
        raise ValueError(f"image must be (rows, cols[, bands]), got shape {np.asarray(data).shape}")
    if arr.dtype not in (np.float32, np.float64, np.uint8, np.uint16, np.uint32):
        arr = arr.astype(np.float64)
    import warnings

    from rasterio.errors import NotGeoreferencedWarning, RasterioError

    from ._atomic import OutputFiles

    with OutputFiles([path], overwrite=overwrite) as out:
        tmp = out.temp(path)
        try:
            with warnings.catch_warnings():
                # an identity transform is "no georeferencing": GDAL may drop it, as intended
                warnings.simplefilter("ignore", NotGeoreferencedWarning)
                ds = rasterio.open(
                    tmp, "w", driver="GTiff", width=arr.shape[2], height=arr.shape[1], count=arr.shape[0],
                    dtype=arr.dtype.name, crs=crs, transform=_affine(transform), nodata=nodata,
                )
                with ds:
                    ds.write(np.ascontiguousarray(arr))
                _check_complete(tmp, arr.shape)
        except RasterioError as exc:  # GDAL's I/O errors (full disk, quota)
            raise OSError(str(exc)) from None
        out.commit()


def _check_complete(path, shape) -> None:
    """Read back the last row of every band: GDAL reports a short write (full disk, file size limit)
    only on its log and leaves a truncated file, which then cannot be read."""
    import warnings

    import rasterio
    from rasterio.errors import NotGeoreferencedWarning, RasterioError
    from rasterio.windows import Window

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", NotGeoreferencedWarning)
            with rasterio.open(path) as ds:
                ok = ds.count == shape[0] and ds.read(window=Window(0, ds.height - 1, ds.width, 1)).size > 0
    except RasterioError:
        ok = False
    if not ok:
        raise OSError("the file was cut short (the disk is full or a file size limit was reached)")


def write_geotiff(path, data, *, transform, crs, overwrite: bool = False) -> None:
    """Write any (rows, cols[, bands]) array as a GeoTIFF with the given transform.

    Float32/float64 and unsigned integer arrays keep their type; other types
    are stored as float64. Written through a temporary file in the same
    folder; an existing `path` is an error unless `overwrite`.

    Raises
    ------
    ValueError
        If rasterio is missing, `data` is not 2-D or 3-D, or `path` exists
        and `overwrite` is False.
    """
    _write(path, data, transform, crs, overwrite=overwrite)


def write_charge_geotiff(path, result, *, input_transform, crs, overwrite: bool = False) -> None:
    """Write the charge image as a GeoTIFF whose transform puts each sample at r_mn.

    Parameters
    ----------
    path : str or Path
    result : SimulationResult
        From `pushbroom.simulate` (uses ``charge``, ``positions``, ``pixel_size``).
    input_transform : affine.Affine or 6 numbers
        The input GeoTIFF's transform.
    crs : str, rasterio CRS or None
        The input's CRS.
    overwrite : bool, default False
        Replace an existing file (written through a temporary file either way).

    Raises
    ------
    ValueError
        If rasterio is missing, the file exists and `overwrite` is False, or
        the result's arrays have the wrong shapes.

    Notes
    -----
    Raster row n is line n, column m detector m; the geotransform is
    `charge_transform`, so GDAL's centre of cell (n, m) is the ground position
    of ``r_mn``. Exact when the lattice positions are exact (they are: eq. (1)).
    """
    g = charge_transform(result.positions, input_transform=input_transform, pixel_size=result.pixel_size)
    _write(path, np.asarray(result.charge), g, crs, overwrite=overwrite)


def write_restored_geotiff(path, restored, *, input_transform, crs, overwrite: bool = False) -> None:
    """Write an image on the input grid (the restored image) with the input's georeferencing.

    Parameters
    ----------
    path : str or Path
    restored : (H, W[, bands]) array_like or SimulationResult
        The image, or a result whose ``restored`` is written.
    input_transform, crs, overwrite
        As in `write_charge_geotiff`.

    Raises
    ------
    ValueError
        As in `write_charge_geotiff`; if there is no image (a result
        simulated with ``restored=False``, or None).
    """
    data = getattr(restored, "restored", restored)
    if data is None:
        raise ValueError("restored is None: the result has no restored image (simulated with restored=False); "
                         "simulate with restored=True to write it")
    _write(path, np.asarray(data), input_transform, crs, overwrite=overwrite)
