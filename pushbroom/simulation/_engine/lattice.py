"""The block of lattice points, the result type, and the shared argument checks.

Used by both simulators, the in-memory one (`pushbroom.simulator`) and the
out-of-core one (`pushbroom.scale`).  The simulator dispatches to scale
(lazily, for dask arrays and paths); scale takes what it needs from here and
never imports the simulator, so there is no import circle.  This module holds:

- :class:`LatticeBlock` and :func:`default_block`: the block of lattice
  points ``r0 + m r1 + n r2`` of eq. (1) inside the frame (largest, centred),
  with :func:`lattice_positions` and the bounding box ``_extent``;
- :class:`SimulationResult`: what `pushbroom.simulate` returns;
- :func:`max_pixel_size` and the argument checks that both simulators make
  (sensor, flags, pixel size, counts, origin, the input fine enough for the
  guard cell, the block inside the frame).
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

import numpy as np

from pushbroom._shared.checks import positive
from pushbroom.sensor import Sensor
from pushbroom.simulation._engine.spectrum import guard_extent

__all__ = ["LatticeBlock", "SimulationResult", "default_block", "lattice_positions", "max_pixel_size"]

#: Relative slack when testing whether a lattice point lies inside the frame
#: (points computed as r0 + m r1 + n r2 carry rounding of ~1e-15 relative).
_FIT_TOL = 1e-9

#: Boundary conventions: ``"reflect"`` reads the frame's half-sample-symmetric
#: extension (period 2H x 2W, continuous at the borders); ``"periodic"`` reads
#: the frame as one period of the scene.
BOUNDARIES = ("reflect", "periodic")


@dataclass(frozen=True)
class LatticeBlock:
    """A block of lattice points ``r0 + m r1 + n r2``, ``m < detectors``, ``n < lines``."""

    origin: np.ndarray   # r0, (2,), image (x, y), length unit
    lines: int
    detectors: int


@dataclass(frozen=True)
class SimulationResult:
    """What `simulate` returns.

    Attributes
    ----------
    charge : (lines, detectors[, bands]) ndarray
        ``q(r_mn)``, eqs. (4)-(6): the sample of photosite ``m`` in line ``n``,
        in the input's units of radiance (a flat field L gives L).
    positions : (lines, detectors, 2) ndarray of float64
        ``(x, y)`` of each ``r_mn``, length unit (the unit of `pixel_size`).
    restored : (H, W[, bands]) ndarray or None
        The augmented system's output on the input grid: with the guard
        filter eq. (14), ``G H F`` transformed back; without it the aliased
        image (components at their folded frequencies, phases referred to
        the lattice origin).  None when simulated with ``restored=False``
        (charge and positions only), or with moved lines (``line_offsets``,
        ``line_smear``: the samples are then not a lattice).
    sensor : Sensor
    pixel_size : float
        ``p``: length unit per input pixel.
    guard : bool
        Whether the guard filter of eq. (13) was applied before sampling.
    boundary : str
        ``"reflect"`` or ``"periodic"``.
    origin : (2,) ndarray of float64
        ``r0``, the position of ``r_00``.
    lines, detectors : int
        The block's size.
    lattice_vectors : (2, 2) ndarray of float64
        Rows ``r1`` and ``r2`` (eq. (1)), length unit.
    period_shape : (int, int)
        The period of the scene in pixels: ``(H, W)`` periodic, ``(2H, 2W)`` reflect.
    crs : str or None
        The input's coordinate reference system (WKT), when `simulate` was
        given a georeferenced `xarray.DataArray`; else None.
    transform : tuple of 6 floats or None
        The input's transform ``(a, b, c, d, e, f)`` (GDAL corner
        convention, `pushbroom.geo`), when `simulate` was given a
        DataArray with coordinates; else None.
    guard_cell : str
        The cell of the guard and recovery filters, ``"parallelogram"`` or
        ``"voronoi"`` (docs/theory.md sec. 9).
    band_sensors : tuple of Sensor or None
        With one sensor per band (`pushbroom.bands`): each band's sensor
        (`sensor` is then the first); None otherwise.
    band_offsets : (bands, 2) ndarray or None
        The bands' registration offsets ``delta_k``: band k's sample
        ``(n, m)`` sits at ``positions[n, m] + delta_k``; None when none were
        given (every band at `positions`).
    line_offsets, line_smear : (lines, 2) ndarray or None
        The lines' moves and smears given to `simulate` (jitter), length unit.
    charge_mask : (lines, detectors) ndarray of bool or None
        True where a sample's footprint reaches a nodata pixel of the input
        (`pushbroom.scene`); those samples of `charge` are NaN. None when the
        input had no nodata.
    restored_mask : (H, W) ndarray of bool or None
        The same for the restored image.
    nodata_pixels : int
        Input pixels that were nodata (filled for the transform, docs/real-data.md).
    units : str or None
        The radiometric unit of the input's values, which charge and restored
        keep (``"DN"``, ``"reflectance"``, a file's unit tag); None when unknown.
    length_unit : str or None
        The sensor's length unit (``"m"``, ``"um"``, ``"px"``), None when the
        sensor does not say (`pushbroom.units`).
    band_names : tuple of str or None
        The input's band names (a raster's band descriptions), one per band.

    Notes
    -----
    A sensor of K > 1 arrays (``Sensor.arrays``) gives ``charge`` of shape
    ``(K, lines, detectors[, bands])`` and ``positions`` ``(K, lines,
    detectors, 2)``; array ``k``'s samples are at ``origin + d_k + m r1 + n r2``.
    """

    charge: np.ndarray
    positions: np.ndarray
    restored: np.ndarray | None
    sensor: Sensor
    pixel_size: float
    guard: bool
    boundary: str
    origin: np.ndarray
    lines: int
    detectors: int
    lattice_vectors: np.ndarray
    period_shape: tuple
    guard_cell: str = "parallelogram"
    band_sensors: tuple | None = None
    band_offsets: np.ndarray | None = None
    crs: str | None = None
    transform: tuple | None = None

    line_offsets: np.ndarray | None = None
    line_smear: np.ndarray | None = None
    charge_mask: np.ndarray | None = None
    restored_mask: np.ndarray | None = None
    nodata_pixels: int = 0
    units: str | None = None
    length_unit: str | None = None
    band_names: tuple | None = None

    def to_xarray(self, *, crs=None, transform=None):
        """The result as an `xarray.Dataset`: charge, restored image, sensor and lattice (extra ``xarray``).

        See `pushbroom.xarray_io.to_dataset` (`crs` and `transform` default
        to the result's own, e.g. from `pushbroom.geo.read_geotiff`).
        """
        from pushbroom.io.xarray_io import to_dataset

        return to_dataset(self, crs=crs, transform=transform)


# ---------------------------------------------------------------------------- checks

def _check_pixel_size(pixel_size) -> float:
    return positive("pixel_size", pixel_size)


def _check_count(name, value):
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise ValueError(f"{name} must be an integer >= 2, got {value!r}")
    if value < 2:
        raise ValueError(f"{name} must be an integer >= 2 (at least 2x2 samples), got {value!r}")
    return int(value)


def _check_origin(origin):
    if origin is None:
        return None
    try:
        r0 = np.asarray(origin, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"origin must be a pair of finite numbers (x, y), got {origin!r}") from None
    if r0.shape != (2,) or not np.all(np.isfinite(r0)):
        raise ValueError(f"origin must be a pair of finite numbers (x, y), got {origin!r}")
    return r0


def max_pixel_size(sensor: Sensor, guard_cell: str = "parallelogram") -> float:
    """Largest input pixel size whose Nyquist square contains the open guard cell.

    ``0.5 / max(|wx|, |wy|)`` over the cell's corners (eq. (13), docs/theory.md), in
    the sensor's length unit; `guard_cell` ``"parallelogram"`` (default) or
    ``"voronoi"`` (docs/theory.md sec. 9).

    Examples
    --------
    >>> max_pixel_size(Sensor(4.0, 4.0, 4.0, 1.0, 4.0, 4.0))   # pitch 4, vT 4
    4.0
    """
    ex, ey = guard_extent(sensor, guard_cell)
    return 0.5 / max(ex, ey)


def _check_sensor(sensor) -> Sensor:
    if not isinstance(sensor, Sensor):
        raise ValueError(f"sensor must be a pushbroom.Sensor, got {type(sensor).__name__}")
    return sensor


def _check_boundary(boundary) -> str:
    if boundary not in BOUNDARIES:
        raise ValueError(f"boundary must be one of {', '.join(map(repr, BOUNDARIES))}, got {boundary!r}")
    return boundary


def _check_flag(name, value) -> bool:
    """`value` as a bool: True, False or a numpy bool; anything else (1, "no") is an error."""
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name} must be True or False, got {value!r}")
    return bool(value)


def _check_fine_enough(sensor: Sensor, p: float, pixel_size, guard_cell: str = "parallelogram") -> None:
    """The open guard cell must lie inside the input's Nyquist square (`max_pixel_size`).

    `p` is the checked pixel size, `pixel_size` the value as given (for the message).
    """
    pmax = max_pixel_size(sensor, guard_cell)
    if p > pmax * (1 + 1e-12):
        ex, ey = guard_extent(sensor, guard_cell)
        raise ValueError(
            f"pixel_size {pixel_size!r} is too coarse for this sensor: its guard cell reaches "
            f"{max(ex, ey):.6g} cycles per unit, beyond the input's Nyquist frequency {0.5 / p:.6g}; "
            f"use pixel_size <= {pmax:.6g} (a finer input)"
        )


def _check_block_fits(blk: LatticeBlock, r1, r2, shape, p: float) -> None:
    """Every point of `blk` inside the frame ``[0, (W-1) p] x [0, (H-1) p]`` (``boundary="reflect"``)."""
    H, W = shape[:2]
    lo, hi = _extent(r1, r2, blk.detectors, blk.lines)
    lo, hi = blk.origin + lo, blk.origin + hi
    L = np.array([(W - 1) * p, (H - 1) * p])
    slack = _FIT_TOL * max(L.max(), np.abs(r1).max(), np.abs(r2).max())
    if np.any(lo < -slack) or np.any(hi > L + slack):
        raise ValueError(
            f"the block of {blk.lines} lines x {blk.detectors} detectors at origin "
            f"({blk.origin[0]:.6g}, {blk.origin[1]:.6g}) does not fit: it spans x in [{lo[0]:.6g}, {hi[0]:.6g}], "
            f"y in [{lo[1]:.6g}, {hi[1]:.6g}], outside the frame [0, {L[0]:.6g}] x [0, {L[1]:.6g}]; "
            f"use fewer lines/detectors, another origin, or boundary='periodic'"
        )


# ---------------------------------------------------------------------------- the block

def _max_counts(cons, lines, detectors):
    """Largest ``(M, N)`` with ``(M-1) al + (N-1) be <= ga`` for every constraint.

    Maximises ``M N`` (ties: more detectors); fixed counts are respected.
    Returns ``(M, N)``, possibly below 2 when nothing fits.
    """
    def n_for(M):
        best = None
        for al, be, ga in cons:
            rest = ga - (M - 1) * al
            if rest < 0:
                return 0
            if be > 0:
                k = int(math.floor(rest / be + 1e-9)) + 1
                best = k if best is None else min(best, k)
        return best if best is not None else 1 << 30

    def m_max():
        best = None
        for al, be, ga in cons:
            if al > 0:
                rest = ga - (0 if lines is None else (lines - 1) * be)
                k = int(math.floor(max(rest, -al) / al + 1e-9)) + 1
                best = k if best is None else min(best, k)
        return best if best is not None else 1 << 30

    if detectors is not None:
        N = n_for(detectors) if lines is None else lines
        return detectors, N
    Mtop = m_max()
    if lines is not None:
        return Mtop, lines
    best = (0, 0)
    for M in range(1, min(Mtop, 1 << 20) + 1):
        N = n_for(M)
        if N < 1:
            break
        if M * N >= best[0] * best[1]:
            best = (M, N)
    return best


def default_block(sensor: Sensor, shape, *, pixel_size: float = 1.0, lines=None, detectors=None, origin=None,
                  offsets=None) -> LatticeBlock:
    """The block of lattice points `simulate` uses when some of its size or origin is not given.

    Parameters
    ----------
    sensor : Sensor
    shape : (int, int)
        ``(H, W)`` of the input; the frame is ``[0, (W-1) p] x [0, (H-1) p]``
        (pixel centres).
    pixel_size : float
        ``p``, length unit.
    lines, detectors : int, optional
        Fixed sizes; the missing ones are made as large as fits.
    origin : (2,) array_like, optional
        Fixed ``r0``; otherwise the block is centred in the frame.
    offsets : (K, 2) array_like, optional
        Shifts of copies of the block (the bands' registration offsets,
        `pushbroom.bands`): all the shifted blocks must fit, and their union
        is what is centred.

    Returns
    -------
    LatticeBlock

    Notes
    -----
    The points of ``m < M, n < N`` span the parallelogram with corners
    ``r0 + {0, (M-1) r1} + {0, (N-1) r2}``; it fits when its bounding box
    does.  With the origin free, the rule is: maximise the number of samples
    ``M N`` (ties to more detectors), then centre the bounding box in the
    frame.  With the origin fixed, the same maximisation from that origin.
    The result may not fit (when sizes are fixed); `simulate` checks that.

    Examples
    --------
    >>> s = Sensor(4.0, 4.0, 4.0, 1.0, 4.0, 4.0)
    >>> b = default_block(s, (64, 64))
    >>> b.lines, b.detectors, b.origin.round(9).tolist()
    (16, 16, [1.5, 1.5])
    """
    H, W = shape[:2]
    p = pixel_size
    r1, r2 = sensor.lattice_vectors
    L = np.array([(W - 1) * p, (H - 1) * p])
    slack = _FIT_TOL * max(L.max(), np.abs(r1).max(), np.abs(r2).max())
    if offsets is None:
        dlo = dhi = np.zeros(2)
    else:
        off = np.asarray(offsets, dtype=float).reshape(-1, 2)
        dlo, dhi = off.min(axis=0), off.max(axis=0)
    if origin is None:
        cons = [(abs(r1[d]), abs(r2[d]), L[d] - (dhi[d] - dlo[d]) + slack) for d in range(2)]
    else:
        cons = []
        for d in range(2):
            cons.append((max(r1[d], 0.0), max(r2[d], 0.0), L[d] - origin[d] - dhi[d] + slack))
            cons.append((max(-r1[d], 0.0), max(-r2[d], 0.0), origin[d] + dlo[d] + slack))
    M, N = _max_counts(cons, lines, detectors)
    if origin is None:
        lo, hi = _extent(r1, r2, max(M, 1), max(N, 1))
        r0 = (L - (hi - lo) - (dhi - dlo)) / 2 - lo - dlo
    else:
        r0 = np.asarray(origin, dtype=float)
    return LatticeBlock(np.asarray(r0, dtype=float), int(N), int(M))


def _extent(r1, r2, M, N):
    e = np.array([(M - 1) * np.asarray(r1), (N - 1) * np.asarray(r2)])
    return np.minimum(e, 0).sum(0), np.maximum(e, 0).sum(0)


def lattice_positions(origin, r1, r2, lines: int, detectors: int) -> np.ndarray:
    """``(lines, detectors, 2)`` array of ``r0 + m r1 + n r2``."""
    m = np.arange(detectors)[None, :, None]
    n = np.arange(lines)[:, None, None]
    return np.asarray(origin, float) + m * np.asarray(r1, float) + n * np.asarray(r2, float)


def _check_value_range(values: np.ndarray, period, *, where: str = "", amax: float | None = None) -> None:
    """Refuse values whose spectrum would overflow the working precision.

    A DFT coefficient of the ``Py x Px`` period is at most ``Py Px max|x|``
    and the chirp-z passes sum up to ``Py + Px`` such terms again; beyond the
    dtype's largest value the outputs would be inf/NaN. `where` names the
    block (the out-of-core run checks each as it is read); `amax`, the
    largest ``|value|`` when the caller has it already.
    """
    if not values.size:
        return
    dtype = values.dtype if values.dtype in (np.float32, np.float64) else np.dtype(np.float64)
    if amax is None:
        amax = max(-float(values.min()), float(values.max()))    # no image-sized temporary
    Py, Px = period
    limit = float(np.finfo(dtype).max) / (float(Py) * float(Px) * float(Py + Px))
    if amax > limit:
        raise ValueError(
            f"image values reach {amax:.3g}{where}, beyond what a {dtype} spectrum of this {Py} x {Px} period "
            f"holds without overflow (|value| <= {limit:.3g}); scale the input down (the radiance unit is "
            "arbitrary)" + (" or pass float64" if dtype == np.float32 else "")
        )
