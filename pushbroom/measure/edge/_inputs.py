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
    import os

    from pushbroom.io.scene import Scene, open_scene
    from pushbroom.io.xarray_io import is_dataarray

    if isinstance(image, (str, os.PathLike, Scene)) or is_dataarray(image):
        scene = open_scene(image, lazy=False)
        own = scene.mask
        mask = own if mask is None else (np.asarray(mask, bool) if own is None else (own | np.asarray(mask, bool)))
        if pixel_size is None and scene.pixel_size is not None:
            pixel_size = scene.pixel_size
        image = scene.data
    return image, mask, 1.0 if pixel_size is None else pixel_size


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
        x, y, w, h = (int(v) for v in roi)
    except (TypeError, ValueError):
        raise ValueError(f"roi must be four integers (x, y, width, height), got {roi!r}") from None
    if w <= 0 or h <= 0 or x < 0 or y < 0 or x + w > shape[1] or y + h > shape[0]:
        raise ValueError(
            f"roi must lie inside the image of {shape[1]} x {shape[0]} samples "
            f"(x, y, width, height with positive size), got {roi!r}"
        )
    return x, y, w, h
