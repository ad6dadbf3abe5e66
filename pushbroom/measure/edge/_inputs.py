"""The inputs of the slanted-edge measurement: the image band, its nodata, the ROI.

Shared by `pushbroom.edge.measure` (one edge in a ROI), by its entry checks
(`pushbroom.measure.edge._guard`) and by `pushbroom.edge.find_edges` /
`pushbroom.edge.measure_edges` (every edge of an image).
"""

from __future__ import annotations

import numpy as np


def scene_values(image, mask=None, pixel_size=None):
    """(values, nodata mask or None, pixel size) of an image given as an array, a path or a `Scene`.

    A path or a `pushbroom.scene.Scene` gives its own nodata mask and, when
    `pixel_size` is None, its own pixel size (CRS units of a georeferenced
    raster, a DataArray's spacing); an array gives 1 and the `mask` given.
    """
    return scene_input(image, mask, pixel_size)[:3]


def scene_input(image, mask=None, pixel_size=None):
    """`scene_values` and the integer codes a file stored (`_stored_limits`; None for floats and arrays).

    A file of integer samples (``Scene.sample_format`` "uint" or "int",
    linear, no scale or offset) is read as floats; the codes' range, from
    its bit depth, lets the clipping check see samples at its limits, and
    the size of one code the quantisation check count codes.
    """
    import os
    import sys

    limits = None
    if isinstance(image, np.ndarray):   # an array is its own values: the scene reader is not even imported
        return image, mask, 1.0 if pixel_size is None else pixel_size, limits
    from pushbroom.io.scene import Scene, open_scene

    xr = sys.modules.get("xarray")   # a DataArray exists only once xarray is imported
    if isinstance(image, (str, os.PathLike, Scene)) or (xr is not None and isinstance(image, xr.DataArray)):
        scene = open_scene(image, lazy=False)
        own = scene.mask
        mask = own if mask is None else (np.asarray(mask, bool) if own is None else (own | np.asarray(mask, bool)))
        if pixel_size is None and scene.pixel_size is not None:
            pixel_size = scene.pixel_size
        image = scene.data
        limits = _stored_limits(scene)
    return image, mask, 1.0 if pixel_size is None else pixel_size, limits


def _stored_limits(scene):
    """``(lowest, highest, code)`` of the integer codes of the file `scene` was read from, in its values' units.

    A GDAL raster's values are its codes (``units="DN"``: one code is 1);
    `pushbroom.io.read_image` divides a file's codes by its stored type's
    largest (255 for 8 bits, 65535 for 16: one code is its inverse). None
    for floats, scaled or decoded (sRGB) values, and values outside the codes.
    """
    bits, kind = scene.bit_depth, scene.sample_format
    if kind not in ("uint", "int") or not bits or scene.scale is not None or scene.offset is not None:
        return None
    if scene.encoding != "linear":
        return None
    lo, hi = (0.0, 2.0 ** bits - 1.0) if kind == "uint" else (-(2.0 ** (bits - 1)), 2.0 ** (bits - 1) - 1.0)
    if "image" in scene.extra:   # normalised by the stored type's top code
        stored_bits = 8 * max(1, -(-int(bits) // 8))
        top = 2.0 ** stored_bits - 1.0 if kind == "uint" else 2.0 ** (stored_bits - 1) - 1.0
        lo, hi, code = lo / top, hi / top, 1.0 / top
    elif scene.units == "DN":
        code = 1.0
    else:
        return None
    data = np.asarray(scene.data)
    if data.size == 0 or data.dtype.kind not in "uif":
        return None
    with np.errstate(invalid="ignore"):
        inside = bool(np.nanmin(data) >= lo and np.nanmax(data) <= hi)
    return (lo, hi, code) if inside else None


def _integer_codes(int_limits, stored):
    """``(limits, code)`` of a band: its dtype's integer `int_limits` (one code is 1), else a file's `stored`
    codes (`_stored_limits`, read as floats), else ``(None, None)``."""
    if int_limits is not None:
        return int_limits, 1.0
    if stored is not None:
        return stored[:2], stored[2]
    return None, None


def _one_band(image):
    """`image` as an array of one band, checked, and its integer codes' range (None for floats)."""
    V = np.asarray(image)
    if V.ndim != 2:
        raise ValueError(f"image must be a 2-D array (one band), got shape {V.shape}")
    if not np.issubdtype(V.dtype, np.number) or np.iscomplexobj(V):
        raise ValueError(f"image must hold real numbers, got dtype {V.dtype}")
    int_limits = None
    if np.issubdtype(V.dtype, np.integer):
        ii = np.iinfo(V.dtype)
        int_limits = (float(ii.min), float(ii.max))
    return V, int_limits


def _whole(v):
    """`v` as an int when it is a whole number (not a string, a bool or a fraction, which `int` would cut)."""
    if isinstance(v, (str, bytes, bool, np.bool_)):
        raise TypeError(v)
    i = int(v)
    if i != v:
        raise ValueError(v)
    return i


def _parse_roi(roi, shape):
    """``(x, y, width, height)`` of `roi` inside an image of `shape` (the whole image for None).

    Raises
    ------
    ValueError
        If `roi` is not four integers, or does not lie inside the image
        with a positive size.
    """
    if roi is None:
        return 0, 0, shape[1], shape[0]
    try:
        x, y, w, h = (_whole(v) for v in roi)
    except (TypeError, ValueError):
        raise ValueError(f"roi must be four integers (x, y, width, height), got {roi!r}") from None
    if w <= 0 or h <= 0 or x < 0 or y < 0 or x + w > shape[1] or y + h > shape[0]:
        raise ValueError(
            f"roi must lie inside the image of {shape[1]} x {shape[0]} samples "
            f"(x, y, width, height with positive size), got {roi!r}"
        )
    return x, y, w, h
