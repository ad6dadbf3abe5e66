"""Quick-look pictures: a linear display stretch of an image, sRGB-encoded 8-bit PNG.

The simulator's outputs hold linear radiance in the input's units (floats,
often a narrow range); a viewer shows them as black or washed out. A
quick-look maps the range between two percentiles of the values linearly
onto display-linear ``[0, 1]`` (clipping outside), encodes it with the sRGB
curve of IEC 61966-2-1 (`pushbroom.colour.linear_to_srgb`) and stores 8-bit
codes, ``code = round(255 srgb(clip((x - low) / (high - low), 0, 1)))``.
The percentiles are taken over the pixels of the picture itself, so the
0.5 % darkest land on code 0 and the 0.5 % brightest on 255 by default.

Images larger than `MAX_SIZE` on a side are reduced by averaging blocks of
``k x k`` pixels first (``k`` the smallest integer that brings both sides
within it; a side shorter than ``k`` is averaged whole). A dask array is reduced chunk by chunk, so only the reduced
picture is ever held in memory.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

__all__ = ["MAX_SIZE", "PERCENTILES", "QuickLook", "quicklook", "write_quicklook"]

#: Longest side of a quick-look, pixels: larger images are block-averaged.
MAX_SIZE = 2048

#: Default stretch: the values at these percentiles map to codes 0 and 255.
PERCENTILES = (0.5, 99.5)

#: Input elements converted to float64 at a time when block-averaging an
#: in-memory image (about 32 MB).
_STRIP_ELEMENTS = 1 << 22


@dataclass(frozen=True)
class QuickLook:
    """A display picture of an image (`quicklook`).

    Parameters
    ----------
    codes : (h, w) or (h, w, 3) ndarray of uint8
        sRGB-encoded 8-bit codes: grey for one band, RGB for three or more
        (the first three bands).
    low, high : float
        The values (input units) mapped to display 0 and 1: the percentiles
        `percentiles` of the picture's pixels (all bands together, so colour
        balance is kept).
    percentiles : (float, float)
        The percentiles `low` and `high` are taken at.
    decimation : (int, int)
        ``(k_rows, k_cols)``: each code is the mean of a block of that many
        input rows and columns; ``(k, k)`` with ``k`` the factor that brings
        the longer side within `MAX_SIZE` (``(1, 1)``: none), the block
        height (width) capped at the image's (a few lines of a long array).
    bands : tuple of int
        The input bands shown.
    """

    codes: np.ndarray
    low: float
    high: float
    percentiles: tuple
    decimation: tuple
    bands: tuple

    def metadata(self) -> dict:
        """The stretch as plain JSON values (recorded beside the picture)."""
        return {
            "stretch": "linear",
            "percentiles": [float(p) for p in self.percentiles],
            "low": float(self.low),
            "high": float(self.high),
            "formula": "code = round(255 * srgb(clip((value - low) / (high - low), 0, 1))), srgb the "
                       "IEC 61966-2-1 encoding; when high == low every code is srgb(1/2)",
            "encoding": "sRGB (IEC 61966-2-1), 8-bit",
            "decimation": [int(k) for k in self.decimation],
            "resampling": "none" if tuple(self.decimation) == (1, 1) else
                          f"mean of blocks of {self.decimation[0]} rows x {self.decimation[1]} columns "
                          "(trailing rows/columns dropped)",
            "bands": [int(b) for b in self.bands],
            "shape": list(self.codes.shape),
        }


def _block_mean(arr, ky: int, kx: int) -> np.ndarray:
    """Mean of ``ky x kx`` blocks over the first two axes (a dask array chunk by chunk)."""
    if ky == kx == 1:
        return np.asarray(arr.compute() if hasattr(arr, "dask") else arr, dtype=np.float64)
    h, w = (arr.shape[0] // ky) * ky, (arr.shape[1] // kx) * kx
    if hasattr(arr, "dask"):
        import dask.array as da

        small = da.coarsen(np.mean, arr[:h, :w], {0: ky, 1: kx}, trim_excess=True, dtype=np.float64)
        return np.asarray(small.compute())
    # strips of whole blocks, so that only one strip is ever held in float64
    rest = tuple(arr.shape[2:])
    out = np.empty((h // ky, w // kx) + rest)
    per_strip = max(1, _STRIP_ELEMENTS // (ky * w * int(np.prod(rest, dtype=np.int64))))
    for i0 in range(0, h // ky, per_strip):
        i1 = min(h // ky, i0 + per_strip)
        strip = np.asarray(arr[i0 * ky:i1 * ky, :w], dtype=np.float64)
        out[i0:i1] = strip.reshape((i1 - i0, ky, w // kx, kx) + rest).mean(axis=(1, 3))
    return out


def quicklook(image: npt.ArrayLike, *, percentiles: Sequence[float] = PERCENTILES,
              max_size: int = MAX_SIZE) -> QuickLook:
    """A percentile-stretched, sRGB-encoded 8-bit picture of `image`.

    Parameters
    ----------
    image : (H, W) or (H, W, bands) array_like or dask array
        Linear values (any units), finite; NaN marks nodata, drawn black and
        left out of the stretch (a block holding one is nodata).
    percentiles : (float, float), default (0.5, 99.5)
        Percentiles of the picture's values mapped to display 0 and 1;
        ``0 <= low < high <= 100``.
    max_size : int, default `MAX_SIZE`
        Longest side of the picture; a larger image is block-averaged by the
        smallest integer factor that fits.

    Returns
    -------
    QuickLook

    Raises
    ------
    ValueError
        If `image` is not 2-D or 3-D, is empty, not real or holds Inf;
        if `percentiles` is not an increasing pair in [0, 100]; if `max_size`
        is not an integer >= 1.

    Examples
    --------
    >>> q = quicklook(np.linspace(0.0, 2.0, 201).reshape(1, 201))
    >>> q.codes.dtype, q.codes.shape, round(q.low, 3), round(q.high, 3)
    (dtype('uint8'), (1, 201), 0.01, 1.99)
    >>> int(q.codes[0, 0]), int(q.codes[0, 100]), int(q.codes[0, -1])
    (0, 188, 255)
    """
    return _stretched(image, percentiles=percentiles, max_size=max_size)[0]


def _stretched(image, *, percentiles, max_size):
    """`quicklook` and the display-linear picture in [0, 1] its codes encode."""
    if not hasattr(image, "dask"):
        image = np.asarray(image)
    if image.ndim not in (2, 3) or 0 in image.shape:
        raise ValueError(f"image must be (H, W) or (H, W, bands) and not empty, got shape {image.shape}")
    if np.dtype(image.dtype).kind not in "biuf":
        raise ValueError(f"image must hold real numbers, got dtype {image.dtype}")
    try:
        lo_p, hi_p = (float(p) for p in percentiles)
    except (TypeError, ValueError):
        raise ValueError(f"percentiles must be a pair (low, high) of numbers, got {percentiles!r}") from None
    if not (0.0 <= lo_p < hi_p <= 100.0):
        raise ValueError(f"percentiles must satisfy 0 <= low < high <= 100, got {percentiles!r}")
    if isinstance(max_size, bool) or not isinstance(max_size, (int, np.integer)) or max_size < 1:
        raise ValueError(f"max_size must be an integer >= 1, got {max_size!r}")
    bands = (0,) if image.ndim == 2 else ((0,) if image.shape[2] < 3 else (0, 1, 2))
    if image.ndim == 3:
        image = image[:, :, bands[0]] if len(bands) == 1 else image[:, :, :3]
    k = max(1, math.ceil(max(image.shape[0], image.shape[1]) / max_size))
    ky, kx = min(k, image.shape[0]), min(k, image.shape[1])
    small = _block_mean(image, ky, kx)
    if np.isinf(small).any():
        raise ValueError("image must be finite: it holds Inf values")
    nodata = np.isnan(small)   # nodata samples (NaN): black, and left out of the stretch
    low, high = (float(v) for v in np.percentile(small[~nodata], [lo_p, hi_p])) if not nodata.all() else (0.0, 0.0)
    from pushbroom.io.colour import linear_to_srgb

    if high > low:
        display = np.clip((small - low) / (high - low), 0.0, 1.0)
    else:  # a flat picture: mid-grey, not black
        display = np.full(small.shape, 0.5)
    display[nodata] = 0.0
    codes = np.rint(255.0 * linear_to_srgb(display)).astype(np.uint8)
    q = QuickLook(codes=codes, low=low, high=high, percentiles=(lo_p, hi_p), decimation=(ky, kx), bands=bands)
    return q, display


def write_quicklook(path: str | os.PathLike[str], image: npt.ArrayLike, *,
                    percentiles: Sequence[float] = PERCENTILES, max_size: int = MAX_SIZE,
                    overwrite: bool = False) -> dict:
    """Write the quick-look of `image` as an sRGB 8-bit PNG; return its stretch.

    Parameters
    ----------
    path : str or Path
        A ``.png`` file; its folder must exist. Written atomically (with the
        PNG ``sRGB`` and ``gAMA`` chunks).
    image, percentiles, max_size
        As in `quicklook`.
    overwrite : bool, default False
        Replace an existing file.

    Returns
    -------
    dict
        `QuickLook.metadata`: the stretch, for the run's metadata.

    Raises
    ------
    ValueError
        As `quicklook`; if `path` does not end in ``.png``.
    FileExistsError
        If `path` exists and `overwrite` is False.

    Examples
    --------
    >>> import tempfile, os
    >>> from pushbroom.io import read_image
    >>> d = tempfile.mkdtemp()
    >>> meta = write_quicklook(os.path.join(d, "q.png"), np.arange(12.0).reshape(3, 4))
    >>> meta["low"], read_image(os.path.join(d, "q.png")).bit_depth
    (0.055, 8)
    """
    from pushbroom.io import write_image

    p = Path(path)
    if p.suffix.lower() != ".png":
        raise ValueError(f"path must end in .png, got {str(path)!r}")
    q, display = _stretched(image, percentiles=percentiles, max_size=max_size)
    # write_image's png8 encodes exactly as `quicklook` does: round(255 srgb(display))
    write_image(p, display, format="png8", encoding="srgb", overwrite=overwrite)
    return q.metadata()
