"""The block of lattice points and the argument checks both simulators share.

Used by both simulators, the in-memory one (`pushbroom.simulator`) and the
out-of-core one (`pushbroom.scale`).  The simulator dispatches to scale
(lazily, for dask arrays and paths); scale takes what it needs from here and
never imports the simulator, so there is no import circle.  This module holds:

- :class:`LatticeBlock` and :func:`default_block`: the block of lattice
  points ``r0 + m r1 + n r2`` of eq. (1) inside the frame (largest, centred),
  with :func:`lattice_positions` and the bounding box ``_extent``;
- :func:`max_pixel_size` and the argument checks that both simulators make
  (sensor, flags, pixel size, counts, origin, the input fine enough for the
  guard cell, the block inside the frame).
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from pushbroom._shared.checks import positive
from pushbroom.sensor import Sensor
from pushbroom.simulation._engine.spectrum import guard_extent

__all__ = ["LatticeBlock", "RunOptions", "check_run_options", "check_span_fits", "default_block", "float_array",
           "lattice_positions", "max_pixel_size"]

#: Relative slack when testing whether a lattice point lies inside the frame
#: (points computed as r0 + m r1 + n r2 carry rounding of ~1e-15 relative).
_FIT_TOL = 1e-9

#: Boundary conventions: ``"reflect"`` reads the frame's half-sample-symmetric
#: extension (period 2H x 2W, continuous at the borders); ``"periodic"`` reads
#: the frame as one period of the scene.
BOUNDARIES = ("reflect", "periodic")


@dataclass(frozen=True)
class LatticeBlock:
    """A block of lattice points ``r0 + m r1 + n r2``, ``m < detectors``, ``n < lines`` (eq. (1)).

    Parameters
    ----------
    origin : (2,) ndarray of float64
        ``r0``, the point ``r_00`` in image coordinates ``(x, y)``, length unit.
    lines : int
        ``N``: lines ``n = 0 .. N-1``.
    detectors : int
        ``M``: photosites ``m = 0 .. M-1``.
    """

    origin: npt.NDArray[np.float64]
    lines: int
    detectors: int


class RunOptions(NamedTuple):
    """The options both simulators take, checked (`check_run_options`)."""

    guard: bool
    restored: bool
    pixel_size: float | None
    detectors: int | None
    lines: int | None
    origin: npt.NDArray[np.float64] | None


def check_run_options(*, boundary: str, guard: bool, restored: bool, pixel_size: float | None,
                      detectors: int | None, lines: int | None, origin: npt.ArrayLike | None) -> RunOptions:
    """Check the options of a run in the order `pushbroom.simulate` names them (the first wrong one raises).

    `pixel_size`, `detectors`, `lines` and `origin` may be None (not given).
    """
    _check_boundary(boundary)
    guard = _check_flag("guard", guard)
    restored = _check_flag("restored", restored)
    p = None if pixel_size is None else _check_pixel_size(pixel_size)
    return RunOptions(guard=guard, restored=restored, pixel_size=p, detectors=_check_count("detectors", detectors),
                      lines=_check_count("lines", lines), origin=_check_origin(origin))


def float_array(name: str, value: object, expected: str) -> npt.NDArray[np.float64]:
    """`value` as a new float64 array; if it is not numbers, ``ValueError("{name} must be {expected}, got ...")``."""
    try:
        return np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be {expected}, got {value!r}") from None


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
    expected = "a pair of finite numbers (x, y)"
    r0 = float_array("origin", origin, expected)
    if r0.shape != (2,) or not np.all(np.isfinite(r0)):
        raise ValueError(f"origin must be {expected}, got {origin!r}")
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
    check_span_fits(blk, lo, hi, L, _FIT_TOL * max(L.max(), np.abs(r1).max(), np.abs(r2).max()))


def check_span_fits(blk: LatticeBlock, lo: np.ndarray, hi: np.ndarray, frame: np.ndarray, slack: float, *,
                    what: str = "") -> None:
    """Raise unless the span ``[lo, hi]`` of `blk`'s points lies in ``[0, frame]`` (x, y), up to `slack`.

    `what` tells the message what else moves the points (arrays, line offsets).
    """
    L = frame
    if np.any(lo < -slack) or np.any(hi > L + slack):
        raise ValueError(
            f"the block of {blk.lines} lines x {blk.detectors} detectors at origin "
            f"({blk.origin[0]:.6g}, {blk.origin[1]:.6g}){what} does not fit: it spans x in [{lo[0]:.6g}, "
            f"{hi[0]:.6g}], y in [{lo[1]:.6g}, {hi[1]:.6g}], outside the frame [0, {L[0]:.6g}] x [0, {L[1]:.6g}]; "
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


def default_block(sensor: Sensor, shape: tuple[int, ...], *, pixel_size: float = 1.0, lines: int | None = None,
                  detectors: int | None = None, origin: npt.ArrayLike | None = None,
                  offsets: npt.ArrayLike | None = None) -> LatticeBlock:
    """The block of lattice points `simulate` uses when some of its size or origin is not given.

    Parameters
    ----------
    sensor : Sensor
        Its lattice vectors ``r1``, ``r2`` (eq. (1)), in the unit of `pixel_size`.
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


def lattice_positions(origin: npt.ArrayLike, r1: npt.ArrayLike, r2: npt.ArrayLike, lines: int, detectors: int,
                      *, n_start: int = 0) -> npt.NDArray[np.float64]:
    """``(lines, detectors, 2)`` array of ``r0 + m r1 + n r2``, lines ``n = n_start .. n_start+lines-1``."""
    m = np.arange(detectors)[None, :, None]
    n = (n_start + np.arange(lines))[:, None, None]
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
