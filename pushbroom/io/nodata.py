"""Nodata in a scene: how masked pixels are filled, and which outputs they reach.

The simulator images a complete, band-limited scene (docs/theory.md sec. 6),
so a masked pixel (a nodata value, an internal mask, alpha, NaN;
`pushbroom.scene`) must hold some value for the transform. Two rules,
documented in docs/real-data.md:

**The fill.** A masked pixel within `FILL_REACH` pixels of valid data takes
the value of the nearest valid pixel (Euclidean distance,
`scipy.ndimage.distance_transform_edt`); one farther away takes the mean of
the valid pixels of its band. The fill is continuous at the border of the
valid data, so it adds no edge of its own there.

**The footprint.** Every output sample is a weighted sum of the input pixels,
``q(r) = sum_j f_j k(r - x_j)``, with ``k`` the inverse DFT of the transfer
function on the input grid: the photosite aperture, the smear, the optics
and TDI factors, and, with the guard filter, its cell (eqs. (13), (18)-(19)).
A sample is **nodata** when a masked pixel lies where ``|k|`` is at least
`FOOTPRINT_THRESHOLD` of its largest value, at any sub-pixel position of the
sample (``k`` is evaluated at the four half-pixel phases and its support
grown by one pixel). Without the guard filter the restored image adds the
recovery filter's footprint (the ideal low-pass of the cell, thresholded the
same way) around every nodata sample. Every nodata output holds NaN.

The footprint's weights below the threshold are where a valid sample still
depends on the fill: the band-limited scene gives every pixel a weight in
every sample, with tails that fall as the inverse of the distance. The
residual is measured in docs/real-data.md.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

if TYPE_CHECKING:
    from pushbroom.sensor import Sensor

__all__ = ["FILL_REACH", "FOOTPRINT_THRESHOLD", "fill", "footprint", "output_masks", "declared_masks", "Footprint",
           "recovery_footprint", "sample_lookup", "masked_fraction_note"]

#: Pixels: a masked pixel this close to valid data takes the nearest valid value; farther, the band's mean.
FILL_REACH = 64

#: Fraction of the sample kernel's largest weight above which a masked pixel makes the sample nodata.
FOOTPRINT_THRESHOLD = 1e-2

#: Smallest and largest side of the frame the kernel is computed on (pixels); the frame doubles until the
#: thresholded kernel stays clear of its border.
_FRAME_MIN, _FRAME_MAX = 64, 4096


def fill(data: np.ndarray, mask: np.ndarray, *, means: npt.ArrayLike | None = None) -> np.ndarray:
    """A copy of `data` with the pixels under `mask` filled by the module's rule.

    Parameters
    ----------
    data : (H, W) or (H, W, bands) ndarray of float
    mask : (H, W) ndarray of bool
        True where there is no data.
    means : float or (bands,) array_like, optional
        The bands' means of valid data for the far pixels (default: of `data`).

    Returns
    -------
    ndarray
        Same shape and dtype; unmasked pixels unchanged.

    Examples
    --------
    >>> d = np.array([[1.0, 2.0, 9.0], [3.0, 4.0, 9.0]])
    >>> fill(d, np.array([[False, False, True], [False, False, True]])).tolist()
    [[1.0, 2.0, 2.0], [3.0, 4.0, 4.0]]
    """
    from scipy.ndimage import distance_transform_edt

    out = np.array(data, copy=True)
    if mask is None or not mask.any():
        return out
    dist, (iy, ix) = distance_transform_edt(mask, return_distances=True, return_indices=True)
    near = mask & (dist <= FILL_REACH)
    far = mask & ~near
    out[near] = out[iy[near], ix[near]]
    if far.any():
        if means is None:
            means = out[~mask].mean(axis=0)
        out[far] = np.asarray(means).astype(out.dtype)
    return out


class Footprint:
    """The thresholded support of a sample's weights on the input grid.

    Parameters
    ----------
    element : 2-D ndarray of bool, odd sides
        Offsets ``d = r - x_j`` (pixels; the centre is 0) where a masked
        pixel ``x_j`` makes the sample at ``r`` nodata.

    Attributes
    ----------
    element : 2-D ndarray of bool
        As given.
    radius : (int, int)
        Half-sizes (rows, cols) of `element`.
    """

    def __init__(self, element: np.ndarray):
        self.element = element
        self.radius = (element.shape[0] // 2, element.shape[1] // 2)

    def spread(self, mask: np.ndarray, boundary: str) -> np.ndarray:
        """Pixels whose sample position would see a masked pixel: ``mask`` grown by `element`.

        Parameters
        ----------
        mask : (H, W) ndarray of bool
            True where the input has no data.
        boundary : {"reflect", "periodic"}
            How the image continues past its edges (as in `pushbroom.simulate`).

        Returns
        -------
        (H, W) ndarray of bool

        Raises
        ------
        pushbroom._shared.memory.NotEnoughMemory
            If the padded mask's convolution does not fit in the memory available.
        """
        from scipy.signal import fftconvolve

        from pushbroom._shared import memory as _memory

        ry, rx = self.radius
        mode = "symmetric" if boundary == "reflect" else "wrap"
        H, W = mask.shape
        # the padded mask (float32), its element and the two half-plane spectra (complex64) of the convolution
        n = float(H + 2 * ry) * float(W + 2 * rx)
        _memory.check(n * (4 + 4 + 2 * 8), what=f"the nodata footprint of a {H} x {W} mask "
                      f"(grown by {2 * ry + 1} x {2 * rx + 1} pixels)",
                      advice="simulate without the guard filter (a smaller footprint) or a smaller scene")
        padded = np.pad(mask.astype(np.float32), ((ry, ry), (rx, rx)), mode=mode) if (ry < H and rx < W) else \
            _pad_repeat(mask, ry, rx, mode)
        grown = fftconvolve(padded, self.element.astype(np.float32), mode="same") > 0.5
        return grown[ry:ry + H, rx:rx + W]


def _pad_repeat(mask, ry, rx, mode):
    """np.pad for pads wider than the array (np.pad's symmetric/wrap take at most the array's size at once)."""
    out = mask.astype(np.float32)
    while ry > 0 or rx > 0:
        py, px = min(ry, out.shape[0]), min(rx, out.shape[1])
        out = np.pad(out, ((py, py), (px, px)), mode=mode)
        ry, rx = ry - py, rx - px
    return out


def _kernel_support(transfer, pixel_size: float, threshold: float) -> np.ndarray:
    """Offsets where ``|ifft2(transfer)|`` at any half-pixel phase reaches `threshold` of its peak, plus one pixel."""
    L = _FRAME_MIN
    while True:
        f = np.fft.fftfreq(L, d=pixel_size)
        wx, wy = np.meshgrid(f, f)
        base = transfer(wx, wy)
        keep = np.zeros((L, L), bool)
        for dy in (0.0, 0.5):
            for dx in (0.0, 0.5):
                k = np.abs(np.fft.ifft2(base * np.exp(2j * np.pi * (wx * dx + wy * dy) * pixel_size)))
                keep |= k >= threshold * k.max()
        keep = np.fft.fftshift(keep)
        edge = keep[:2].any() or keep[-2:].any() or keep[:, :2].any() or keep[:, -2:].any()
        if not edge or L >= _FRAME_MAX:
            break
        L *= 2
    rows, cols = np.nonzero(keep)
    c = L // 2
    ry = int(max(abs(rows - c).max(), 0)) + 1
    rx = int(max(abs(cols - c).max(), 0)) + 1
    element = np.zeros((2 * ry + 1, 2 * rx + 1), bool)
    element[rows - c + ry, cols - c + rx] = True
    from scipy.ndimage import binary_dilation

    return binary_dilation(element, structure=np.ones((3, 3), bool))   # the sample anywhere within its pixel


def footprint(sensor: Sensor, pixel_size: float, *, guard: bool, guard_cell: str = "parallelogram",
              threshold: float = FOOTPRINT_THRESHOLD) -> Footprint:
    """The footprint of one charge sample on the input grid (module docstring).

    Parameters
    ----------
    sensor : Sensor
        The sensor whose transfer function (eqs. (18)-(19), `pushbroom.theory.transfer`) weights the sample.
    pixel_size : float
        Input pixel size in the sensor's length unit.
    guard : bool
        Include the guard filter (its kernel's tails widen the footprint).
    guard_cell : {"parallelogram", "voronoi"}
        The guard filter's cell (as in `pushbroom.theory.transfer`).
    threshold : float
        Fraction of the kernel's peak weight (`FOOTPRINT_THRESHOLD`).

    Returns
    -------
    Footprint

    Examples
    --------
    >>> from pushbroom import Sensor
    >>> fp = footprint(Sensor(4, 4, 4, 1, 4, 4), 1.0, guard=False)
    >>> fp.element.shape[0] >= 5      # a 4-pixel photosite and its smear, plus the tails
    True
    """
    from pushbroom import theory

    def transfer(wx, wy):
        return theory.transfer(sensor, wx, wy, guard=guard, guard_cell=guard_cell)

    return Footprint(_kernel_support(transfer, float(pixel_size), threshold))


def recovery_footprint(sensor: Sensor, pixel_size: float, *, guard_cell: str = "parallelogram",
                       threshold: float = FOOTPRINT_THRESHOLD) -> Footprint:
    """The footprint of the recovery filter (the cell's ideal low-pass) around one sample.

    Parameters
    ----------
    sensor : Sensor
        Its cell (eq. (13); the union's cell for several arrays) is the filter's pass band.
    pixel_size : float
        Input pixel size, the sensor's length unit.
    guard_cell : {"parallelogram", "voronoi"}, default "parallelogram"
        The cell's shape.
    threshold : float, default FOOTPRINT_THRESHOLD
        The kernel's magnitude, relative to its peak, below which it counts as zero.

    Returns
    -------
    Footprint
        The pixels a sample's value reaches in the restored image.
    """
    from pushbroom import theory

    vectors = sensor.sampling_vectors if len(sensor.arrays) > 1 else None

    def transfer(wx, wy):
        if vectors is None:
            return theory.in_guard_cell(sensor, wx, wy, guard_cell=guard_cell).astype(complex)
        r1, r2 = vectors
        u, v = wx * r1[0] + wy * r1[1], wx * r2[0] + wy * r2[1]
        return ((np.abs(u) < 0.5) & (np.abs(v) < 0.5)).astype(complex)

    return Footprint(_kernel_support(transfer, float(pixel_size), threshold))


def sample_lookup(grown: np.ndarray, positions: np.ndarray, pixel_size: float, boundary: str) -> np.ndarray:
    """`grown` at the pixel nearest each position ``(..., 2)`` (x, y in the length unit).

    Parameters
    ----------
    grown : (H, W) ndarray
        A mask (or any image) on the input grid.
    positions : (..., 2) ndarray
        ``(x, y)`` of each sample, length unit.
    pixel_size : float
        Input pixel size, length unit.
    boundary : {"periodic", "reflect"}
        Positions past the frame wrap around (periodic) or take the nearest border pixel.

    Returns
    -------
    ndarray
        ``grown`` at each position, of the positions' leading shape.
    """
    H, W = grown.shape
    pos = np.asarray(positions, dtype=float)
    col = np.rint(pos[..., 0] / pixel_size).astype(np.int64)
    row = np.rint(pos[..., 1] / pixel_size).astype(np.int64)
    if boundary == "periodic":
        row, col = row % H, col % W
    else:
        row, col = np.clip(row, 0, H - 1), np.clip(col, 0, W - 1)
    return grown[row, col]


def output_masks(mask: npt.ArrayLike, sensor: Sensor, pixel_size: float, *, guard: bool, boundary: str,
                 positions: npt.ArrayLike, restored_shape: tuple[int, int] | None = None,
                 guard_cell: str = "parallelogram") -> tuple[np.ndarray, np.ndarray | None]:
    """The nodata masks of the charge and of the restored image.

    Parameters
    ----------
    mask : (H, W) ndarray of bool
        True where the input has no data.
    sensor, pixel_size, guard, boundary, guard_cell
        As given to `pushbroom.simulate`.
    positions : (..., 2) ndarray
        The samples' positions (`SimulationResult.positions`).
    restored_shape : tuple, optional
        ``(H, W)`` when there is a restored image.

    Returns
    -------
    (ndarray of bool, ndarray of bool or None)
        The charge's mask, shaped as `positions` without its last axis, and
        the restored image's ``(H, W)`` mask (None without one).
    """
    fp = footprint(sensor, pixel_size, guard=guard, guard_cell=guard_cell)
    grown = fp.spread(np.asarray(mask, bool), boundary)
    charge_mask = sample_lookup(grown, positions, pixel_size, boundary)
    restored_mask = None
    if restored_shape is not None:
        if guard:   # eq. (14): the restored image is the same kernel read at the pixel centres
            restored_mask = grown
        else:
            restored_mask = recovery_footprint(sensor, pixel_size, guard_cell=guard_cell).spread(grown, boundary)
    return charge_mask, restored_mask


def declared_masks(charge_shape: tuple[int, ...],
                   restored_shape: tuple[int, int] | None) -> tuple[np.ndarray, np.ndarray | None]:
    """The output masks of a scene that declares a nodata value no pixel holds: no sample set.

    Parameters
    ----------
    charge_shape : tuple of int
        The charge's sample axes (``(lines, detectors)``, or with a leading
        axis of arrays), the positions' shape without its last axis.
    restored_shape : (H, W) or None
        The restored image's, None without one.

    Returns
    -------
    (charge_mask, restored_mask) : ndarray of bool
        All False. A result with them declares nodata in its outputs (files,
        metadata), as the same source's scenes that hold nodata pixels do.
    """
    charge = np.zeros(tuple(int(n) for n in charge_shape), dtype=bool)
    return charge, None if restored_shape is None else np.zeros(tuple(int(n) for n in restored_shape), dtype=bool)


def masked_fraction_note(n: int, total: int) -> str:
    """How many of `total` outputs are masked, for a user: ``"12 of 4096 (0.293 %)"``.

    Parameters
    ----------
    n : int
        Masked outputs.
    total : int
        All outputs.

    Returns
    -------
    str

    Examples
    --------
    >>> masked_fraction_note(12, 4096)
    '12 of 4096 (0.293 %)'
    """
    return f"{n} of {total} ({100.0 * n / max(total, 1):.3g} %)" if total else "0"
