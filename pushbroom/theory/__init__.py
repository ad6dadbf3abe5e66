"""Closed-form transfer function and MTF of pushbroom imaging (Gu 1982).

Every function takes a `Sensor` and frequencies in cycles per the sensor's
length unit, broadcasts over numpy arrays, and depends on numpy only (and
scipy's root finder for `mtf50`). Equation numbers are the paper's; see
docs/theory.md for the corrected forms used here.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from pushbroom.sensor import Sensor
from pushbroom.theory import _bandwidth, _docstrings
from pushbroom.theory._cells import GUARD_CELLS, check_guard_cell, fold_order, in_parallelogram
from pushbroom.theory._cells import cutoff as _cell_cutoff
from pushbroom.theory._cells import inside as _inside
from pushbroom.theory._cells import nearest as _nearest
from pushbroom.theory._cells import voronoi as _voronoi_cell

__all__ = [
    "transfer",
    "mtf",
    "mtf_polar",
    "direction_factors",
    "cutoff",
    "nyquist_mtf",
    "equivalent_bandwidth",
    "mtf50",
    "isotropy",
    "Isotropy",
    "in_guard_cell",
    "fold",
    "guard_cell_vertices",
    "GUARD_CELLS",
    "alias_weight",
]


def _rect_open(x: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """1 where |x| < 1/2, else 0: the open guard cell (docs/theory.md sec. 3)."""
    return (np.abs(x) < 0.5).astype(float)


def _dots(s: Sensor, wx, wy):
    """w.i, w.j, w.(v tau), w.r1, w.r2 for image-frame frequencies."""
    wx = np.asarray(wx, dtype=float)
    wy = np.asarray(wy, dtype=float)
    i, j = s.array_direction, s.cross_direction
    vt = s.smear_vector
    r1, r2 = s.sampling_vectors   # (r1, r2) for one array; the union's lattice for several
    with np.errstate(invalid="ignore"):  # inf * 0 (an infinite frequency on an axis) -> nan
        wi = wx * i[0] + wy * i[1]
        wj = wx * j[0] + wy * j[1]
        wvt = wx * vt[0] + wy * vt[1]
        w1 = wx * r1[0] + wy * r1[1]
        w2 = wx * r2[0] + wy * r2[1]
    return wi, wj, wvt, w1, w2


def _voronoi(s: Sensor):
    return _voronoi_cell(*s.sampling_reciprocal_vectors)


@_docstrings.fill
def in_guard_cell(s: Sensor, wx: npt.ArrayLike, wy: npt.ArrayLike, *,
                  guard_cell: str = "parallelogram") -> npt.NDArray[np.bool_]:
    """True where w is inside the open guard cell.

    Parameters
    ----------
    %(s_wx_wy)s
    guard_cell : {"parallelogram", "voronoi"}, default "parallelogram"
        The paper's cell ``|w.r1| < 1/2, |w.r2| < 1/2``, or the Voronoi
        (Brillouin) cell of the reciprocal lattice: the frequencies nearer to
        the origin than to any other ``w_pq`` (docs/theory.md sec. 9).

    Returns
    -------
    ndarray of bool
        The broadcast shape of `wx`, `wy`.

    %(raises_guard_cell)s

    Notes
    -----
    The support of the guard filter, eqs. (13) and (A-5), taken open
    (docs/theory.md sec. 3): frequencies on an edge alias onto their mirror
    image.  A frequency within ``1e-12`` of an edge of the parallelogram
    (``|w.r| = 1/2``) is on it, so that rounding keeps the edge frequencies of
    a commensurate lattice out.  The Voronoi cell's boundary is where two
    lattice points are equally near (to a relative ``1e-9`` of the cell's size).

    Examples
    --------
    >>> s = Sensor(1, 1, 1, 1, 1, 1)
    >>> bool(in_guard_cell(s, 0.49, 0.0)), bool(in_guard_cell(s, 0.5, 0.0))
    (True, False)
    >>> s45 = s.replace(scan_angle=45.0)     # a long parallelogram; the Voronoi cell is a hexagon
    >>> bool(in_guard_cell(s45, -0.4, 1.0)), bool(in_guard_cell(s45, -0.4, 1.0, guard_cell="voronoi"))
    (True, False)
    >>> bool(in_guard_cell(s45, 0.55, 0.0)), bool(in_guard_cell(s45, 0.55, 0.0, guard_cell="voronoi"))
    (False, True)
    """
    if check_guard_cell(guard_cell) == "voronoi":
        return _inside(_voronoi(s), wx, wy)
    _, _, _, w1, w2 = _dots(s, wx, wy)
    return in_parallelogram(w1, w2)


@_docstrings.fill
def guard_cell_vertices(s: Sensor, *, guard_cell: str = "parallelogram") -> npt.NDArray[np.float64]:
    """The guard cell's corners, counter-clockwise, image-frame frequencies.

    Parameters
    ----------
    %(s)s
    guard_cell : {"parallelogram", "voronoi"}, default "parallelogram"
        The paper's parallelogram or the Voronoi hexagon (docs/theory.md sec. 9).

    Returns
    -------
    (4, 2) or (6, 2) ndarray
        Cycles per length unit: ``(+-w1 +- w2) / 2`` for the parallelogram;
        the six corners of the Voronoi hexagon (a rectangular lattice has
        two pairs of coincident corners).

    %(raises_guard_cell)s

    Examples
    --------
    >>> s = Sensor(1, 1, 1, 1, 1, 1, scan_angle=45.0)
    >>> guard_cell_vertices(s).shape, guard_cell_vertices(s, guard_cell="voronoi").shape
    ((4, 2), (6, 2))
    """
    if check_guard_cell(guard_cell) == "voronoi":
        return _voronoi(s).vertices.copy()
    w1, w2 = s.sampling_reciprocal_vectors
    v = 0.5 * np.array([-w1 - w2, w1 - w2, w1 + w2, -w1 + w2])
    if w1[0] * w2[1] - w1[1] * w2[0] < 0:
        v = v[::-1]
    return v


@_docstrings.fill
def fold(s: Sensor, wx: npt.ArrayLike, wy: npt.ArrayLike, *,
         guard_cell: str = "parallelogram") -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """The alias of w inside the guard cell: ``w - p w1 - q w2`` (docs/theory.md sec. 6).

    Parameters
    ----------
    %(s_wx_wy)s
    guard_cell : {"parallelogram", "voronoi"}, default "parallelogram"
        The cell to fold into (docs/theory.md sec. 9).

    Returns
    -------
    (fx, fy) : tuple of ndarray
        The folded frequency, image frame.

    %(raises_guard_cell)s

    Notes
    -----
    Parallelogram: ``p, q`` are the integers nearest to ``w.r1, w.r2``
    (eq. (10), (11)); a frequency on a cell edge (``w.r = k + 1/2``, to
    ``1e-12``, as in `in_guard_cell`) goes to the edge at ``-1/2``.
    Voronoi: ``p w1 + q w2`` is the reciprocal-lattice point nearest to
    ``w``; on the boundary (two or more equally near) the
    alias with the smallest ``w'.r1``, then the smallest ``w'.r2``, is taken
    (docs/theory.md sec. 9).  Either rule depends on the alias only, so every
    frequency has exactly one alias in the half-open cell it defines.
    Sampling without the guard filter moves a component at `w` to this
    frequency (docs/theory.md sec. 6).

    Examples
    --------
    >>> s = Sensor(1, 1, 1, 1, 1, 1)
    >>> [round(float(f), 12) for f in fold(s, 0.7, -1.2)]
    [-0.3, -0.2]
    """
    wx = np.asarray(wx, dtype=float)
    wy = np.asarray(wy, dtype=float)
    if check_guard_cell(guard_cell) == "voronoi":
        p, q, _ = _nearest(_voronoi(s), wx, wy)
    else:
        _, _, _, u1, u2 = _dots(s, wx, wy)
        p = fold_order(u1)   # within EDGE_TOL of an edge: on it, sent to -1/2
        q = fold_order(u2)
    w1, w2 = s.sampling_reciprocal_vectors
    return wx - p * w1[0] - q * w2[0], wy - p * w1[1] - q * w2[1]


@_docstrings.fill
def transfer(s: Sensor, wx: npt.ArrayLike, wy: npt.ArrayLike, *, guard: bool = True,
             guard_cell: str = "parallelogram") -> npt.NDArray[np.complex128]:
    """Complex transfer function H(w)/H(0) of the augmented system, eqs. (18)-(19).

    Parameters
    ----------
    %(s_wx_wy)s
    guard : bool, default True
        Include the guard filter rect(w.r1) rect(w.r2) (open cell).
    guard_cell : {"parallelogram", "voronoi"}, default "parallelogram"
        The guard filter's cell (`in_guard_cell`, docs/theory.md sec. 9).

    Returns
    -------
    ndarray of complex
        ``exp(-i pi w.v tau) sinc(w.v tau) sinc(a w.i) sinc(b w.j)`` times the
        guard factor and any extra factors of ``s.factors``.

    %(raises_guard_cell)s

    Notes
    -----
    The phase puts the response of the sample at ``r_mn`` at ``r_mn - v tau/2``
    (docs/theory.md sec. 2); the copy of the paper has the opposite sign.

    Examples
    --------
    >>> s = Sensor(1, 1, 1, 1, 1, 1)
    >>> complex(transfer(s, 0.0, 0.0))
    (1+0j)
    """
    voronoi = check_guard_cell(guard_cell) == "voronoi"
    wi, wj, wvt, w1, w2 = _dots(s, wx, wy)
    a, b = s.aperture_length, s.aperture_width
    wx = np.asarray(wx, dtype=float)
    wy = np.asarray(wy, dtype=float)
    with np.errstate(invalid="ignore"):  # infinite frequencies: fixed below
        h = np.exp(-1j * np.pi * wvt) * (np.sinc(wvt) * np.sinc(a * wi) * np.sinc(b * wj))
        if guard and voronoi:
            h = h * in_guard_cell(s, wx, wy, guard_cell="voronoi")
        elif guard:
            h = h * in_parallelogram(w1, w2)
        for f in s.factors:
            h = h * f.transfer(wx, wy)
    return _zero_at_infinity(h, np.isinf(wx) | np.isinf(wy), np.isnan(wx) | np.isnan(wy))


def _zero_at_infinity(h, infinite, nan):
    """The limit 0 of the response at infinite frequency (a nan input stays nan).

    The aperture sincs of eq. (18) cannot all have a zero length along one
    direction (a cos phi and b sin phi), so |H| -> 0 as |w| -> infinity.
    """
    mask = infinite & ~nan
    if np.any(mask):
        h = np.where(mask, 0.0, h)
    return h


@_docstrings.fill
def mtf(s: Sensor, wx: npt.ArrayLike, wy: npt.ArrayLike, *, guard: bool = True,
        guard_cell: str = "parallelogram") -> npt.NDArray[np.float64]:
    """MTF(w) = ``|H(w)/H(0)|`` at image-frame frequencies, eq. (20).

    Parameters
    ----------
    %(s_wx_wy)s
    guard : bool, default True
        Include the guard-cell factors ``rect(c w.i) rect(T w.v)``.
    guard_cell : {"parallelogram", "voronoi"}, default "parallelogram"
        The guard filter's cell (docs/theory.md sec. 9); the Voronoi cell
        replaces the two rect factors by its indicator.

    Returns
    -------
    ndarray of float
        In [0, 1], the broadcast shape of `wx`, `wy`.

    %(raises_guard_cell)s

    Notes
    -----
    ``|sinc(w.v tau) sinc(a w.i) sinc(b w.j)| rect(c w.i) rect(T w.v)``
    (eq. (20)), times ``|f.transfer|`` of any extra factors of ``s.factors``.

    Examples
    --------
    >>> s = Sensor(1, 1, 1, 1, 1, 1)
    >>> round(float(mtf(s, 0.25, 0.0)), 6) == round(float(np.sinc(0.25)), 6)
    True
    """
    return np.abs(transfer(s, wx, wy, guard=guard, guard_cell=guard_cell))


@_docstrings.fill
def direction_factors(s: Sensor, phi: npt.ArrayLike) -> tuple[npt.NDArray[np.float64], ...]:
    """Projections along a direction at angle `phi` (deg) from **i**.

    Parameters
    ----------
    %(s_phi)s

    Returns
    -------
    tuple of 5 ndarray
        ``(a cos phi, b sin phi, v tau cos(phi - theta), c cos phi,
        v T cos(phi - theta))``, in the sensor's length unit.

    Notes
    -----
    The lengths of eq. (21): frequency ``w`` along the direction meets them
    as ``sinc(w * length)`` (first three) and ``rect(w * length)`` (last two).
    For a focal plane of several arrays the last two are the projections of
    the sampling lattice's ``u1``, ``u2`` (``Sensor.sampling_vectors``).

    Examples
    --------
    >>> s = Sensor(2.0, 1.0, 1.5, 1.0, 0.5, 1.0)
    >>> [round(float(x), 12) + 0.0 for x in direction_factors(s, 0.0)]
    [1.0, 0.0, 0.0, 2.0, 0.0]
    """
    ph = np.radians(np.asarray(phi, dtype=float))
    th = math.radians(s.scan_angle)
    cph = np.cos(ph)
    sph = np.sin(ph)
    cpt = np.cos(ph - th)
    vtau = s.scan_speed * s.integration_time
    vT = s.scan_speed * s.line_period
    if len(s.arrays) > 1:
        # several arrays: the cell of their sampling lattice (docs/sensors.md), u1 and u2 projected
        u = np.array(s.sampling_vectors)
        ang = ph + math.radians(s.array_angle)
        proj = [u[k, 0] * np.cos(ang) + u[k, 1] * np.sin(ang) for k in (0, 1)]
        return s.aperture_length * cph, s.aperture_width * sph, vtau * cpt, proj[0], proj[1]
    return s.aperture_length * cph, s.aperture_width * sph, vtau * cpt, s.pitch * cph, vT * cpt


@_docstrings.fill
def mtf_polar(s: Sensor, w: npt.ArrayLike, phi: npt.ArrayLike, *, guard: bool = True,
              guard_cell: str = "parallelogram") -> npt.NDArray[np.float64]:
    """MTF along a direction at angle `phi` from **i**, eq. (21).

    ``|sinc(w v tau cos(phi-theta)) sinc(w a cos phi) sinc(w b sin phi)|
    rect(w c cos phi) rect(w v T cos(phi-theta))``.

    Parameters
    ----------
    %(s)s
    w : array_like
        Frequency (cycles per length unit) along the direction; broadcast with `phi`.
    phi : array_like
        Direction of the grating's wave vector from **i**, degrees.
    guard : bool, default True
        Include the two rect factors.
    guard_cell : {"parallelogram", "voronoi"}, default "parallelogram"
        The guard filter's cell; with ``"voronoi"`` the rect factors become
        ``|w| < cutoff(s, phi, guard_cell="voronoi")`` (docs/theory.md sec. 9).

    Returns
    -------
    ndarray of float
        In [0, 1], the broadcast shape of `w` and `phi`.

    %(raises_guard_cell)s

    Notes
    -----
    The copy of the paper drops the ``c`` of ``rect(w c cos phi)``
    (docs/theory.md sec. 4). Extra factors of ``s.factors`` are evaluated at the
    same image-frame frequency.

    Examples
    --------
    >>> s = Sensor(1, 1, 1, 1, 1, 1)
    >>> float(mtf_polar(s, 0.0, 30.0))
    1.0
    """
    voronoi = check_guard_cell(guard_cell) == "voronoi"
    w = np.asarray(w, dtype=float)
    la, lb, lvt, lc, lvT = direction_factors(s, phi)
    with np.errstate(invalid="ignore"):  # infinite frequencies: fixed below
        m = np.abs(np.sinc(w * lvt) * np.sinc(w * la) * np.sinc(w * lb))
        if guard and voronoi:
            m = m * (np.abs(w) < cutoff(s, phi, guard_cell="voronoi"))
        elif guard:
            m = m * _rect_open(w * lc) * _rect_open(w * lvT)
        if s.factors:
            ang = np.radians(np.asarray(phi, dtype=float) + s.array_angle)
            wx, wy = w * np.cos(ang), w * np.sin(ang)
            for f in s.factors:
                m = m * np.abs(f.transfer(wx, wy))
    return _zero_at_infinity(m, np.isinf(w) & np.isfinite(phi), np.isnan(w) | np.isnan(phi))


@_docstrings.fill
def cutoff(s: Sensor, phi: npt.ArrayLike, *, guard_cell: str = "parallelogram") -> npt.NDArray[np.float64]:
    """Distance from the origin to the guard-cell edge along `phi` (deg from **i**).

    Parameters
    ----------
    %(s_phi)s
    guard_cell : {"parallelogram", "voronoi"}, default "parallelogram"
        The guard filter's cell (docs/theory.md sec. 9).

    Returns
    -------
    ndarray of float
        Cycles per length unit, the shape of `phi`.

    %(raises_guard_cell)s

    Notes
    -----
    ``w_cut(phi) = min(1/(2 c |cos phi|), 1/(2 v T |cos(phi - theta)|))``
    (docs/theory.md sec. 5): the guard cell of eq. (13) is open, so MTF_phi is
    zero from `w_cut` on.  The Voronoi cell is the intersection of the
    half-planes ``w.g < |g|^2 / 2`` of its six relevant vectors ``g``, so
    ``w_cut(phi) = min |g|^2 / (2 u.g)`` over those with ``u.g > 0``, ``u``
    the unit vector along `phi` (docs/theory.md sec. 9).

    Examples
    --------
    >>> s = Sensor(2.0, 2.0, 2.0, 1.0, 2.0, 2.0)
    >>> float(cutoff(s, 0.0)), float(cutoff(s, 90.0))
    (0.25, 0.25)
    """
    if check_guard_cell(guard_cell) == "voronoi":
        ang = np.radians(np.asarray(phi, dtype=float) + s.array_angle)
        return _cell_cutoff(_voronoi(s), np.cos(ang), np.sin(ang))
    _, _, _, lc, lvT = direction_factors(s, phi)
    with np.errstate(divide="ignore"):
        return np.minimum(0.5 / np.abs(lc), 0.5 / np.abs(lvT))


@_docstrings.fill
def nyquist_mtf(s: Sensor, phi: npt.ArrayLike, *, guard_cell: str = "parallelogram") -> npt.NDArray[np.float64]:
    """MTF_phi at the cutoff, approached from inside the cell, eq. (24).

    Parameters
    ----------
    %(s_phi)s
    %(guard_cell_cutoff)s

    Returns
    -------
    ndarray of float
        The shape of `phi`.

    %(raises_guard_cell)s

    Notes
    -----
    For theta = 90 deg this is ``sinc(a/2c)`` along **i** and
    ``sinc(tau/2T) sinc(b/(2 v T))`` across it, eq. (24).

    Examples
    --------
    >>> s = Sensor(1.0, 1.0, 1.0, 1.0, 1.0, 1.0)
    >>> round(float(nyquist_mtf(s, 0.0)), 12) == round(float(np.sinc(0.5)), 12)
    True
    """
    return mtf_polar(s, cutoff(s, phi, guard_cell=guard_cell), phi, guard=False)


def _per_direction(one: Callable[[float], float], phi: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """`one(p)` for every direction `p` of `phi`: the shape of `phi`, a numpy scalar for a scalar."""
    out = np.vectorize(lambda p: one(float(p)), otypes=[float])(np.asarray(phi, dtype=float))
    return out[()] if out.ndim == 0 else out


def _ne_one(s: Sensor, phi: float, guard: bool, guard_cell: str = "parallelogram") -> float:
    """N_e along one direction `phi` (`pushbroom.theory._bandwidth`)."""
    lengths = direction_factors(s, phi)[:3]
    if guard:
        w_cut = float(cutoff(s, phi, guard_cell=guard_cell))
        return _bandwidth.up_to_cutoff(lambda w: mtf_polar(s, w, phi, guard=False), w_cut, lengths)
    if s.factors:
        return _bandwidth.with_factors(s.factors, phi + s.array_angle, lengths)
    return _bandwidth.parseval(lengths)


@_docstrings.fill
def equivalent_bandwidth(s: Sensor, phi: npt.ArrayLike, *, guard: bool = True,
                         guard_cell: str = "parallelogram") -> npt.NDArray[np.float64]:
    """Equivalent square bandwidth ``N_e = int_0^inf MTF_phi(w)^2 dw``, eq. (25).

    Parameters
    ----------
    %(s_phi)s
    guard : bool, default True
        Stop the integral at the guard-cell cutoff.
    %(guard_cell_cutoff)s

    Returns
    -------
    ndarray of float
        Cycles per length unit, the shape of `phi` (a numpy scalar for a scalar `phi`).

    %(raises_guard_cell)s

    Notes
    -----
    With the guard filter the integral stops at the cutoff (eq. (26) for
    theta = 90 deg along **i**), by composite Gauss-Legendre quadrature with
    a panel per zero of the integrand; without it, it is computed in closed
    form from the line-spread function (Parseval: half the integral of the
    squared convolution of three boxes), which along **i** for theta = 90 deg
    is exactly ``1/(2a)``, eq. (27).  With extra factors (optics, TDI) and no
    guard filter it is integrated numerically to about 1e-6 relative: the
    tail beyond ``4000`` periods of the longest sinc comes from the closed
    form.

    Examples
    --------
    >>> s = Sensor(1.0, 0.5, 1.0, 1.0, 1.0, 1.0)
    >>> round(float(equivalent_bandwidth(s, 0.0, guard=False)), 12)
    1.0
    """
    check_guard_cell(guard_cell)
    return _per_direction(lambda p: _ne_one(s, p, guard, guard_cell), phi)


def _mtf50_one(s: Sensor, phi: float, guard: bool, level: float, guard_cell: str = "parallelogram") -> float:
    from scipy.optimize import brentq

    la, lb, lvt, _, _ = direction_factors(s, phi)
    longest = max(abs(float(la)), abs(float(lb)), abs(float(lvt)))
    w_end = float(cutoff(s, phi, guard_cell=guard_cell)) if guard else 1.0 / longest
    if not s.factors:
        # the sinc product is decreasing up to the first zero 1/longest
        w_end = min(w_end, 1.0 / longest)
        grid = np.linspace(0.0, w_end, 257)
    else:
        grid = np.linspace(0.0, w_end, 4097)
    m = mtf_polar(s, grid, phi, guard=False) - level
    below = np.nonzero(m[1:] <= 0)[0]
    if below.size == 0:
        return math.nan
    k = int(below[0]) + 1
    if m[k] == 0:
        return float(grid[k])
    return float(brentq(lambda w: float(mtf_polar(s, w, phi, guard=False)) - level, grid[k - 1], grid[k], xtol=1e-15, rtol=1e-13))


@_docstrings.fill
def mtf50(s: Sensor, phi: npt.ArrayLike, *, guard: bool = True, level: float = 0.5,
          guard_cell: str = "parallelogram") -> npt.NDArray[np.float64]:
    """Lowest frequency where MTF_phi falls to `level` (0.5), nan if it never does.

    Parameters
    ----------
    %(s_phi)s
    guard : bool, default True
        Include the guard filter.
    level : float, default 0.5
        The MTF level, in (0, 1).
    %(guard_cell_cutoff)s

    Returns
    -------
    ndarray of float
        Cycles per length unit, the shape of `phi`; nan where MTF_phi never
        falls to `level`.

    Raises
    ------
    ValueError
        If `level` is not in (0, 1), or `guard_cell` is not one of `GUARD_CELLS`.

    Notes
    -----
    Without extra factors the sinc product of eq. (21) decreases
    monotonically up to its first zero, so the root is bracketed on a grid
    and refined with Brent's method. With the guard filter, a response still
    above `level` at the cutoff gives nan: the MTF drops to zero there rather
    than passing through the level.

    Examples
    --------
    >>> s = Sensor(1.0, 1.0, 1.0, 1.0, 1.0, 1.0)
    >>> bool(np.isnan(mtf50(s, 0.0)))        # sinc(0.5) = 0.64 > 0.5 at cutoff
    True
    >>> round(float(mtf50(s, 0.0, guard=False)), 4)
    0.6034
    """
    if not 0.0 < level < 1.0:
        raise ValueError(f"level must be in (0, 1), got {level!r}")
    check_guard_cell(guard_cell)
    return _per_direction(lambda p: _mtf50_one(s, p, guard, level, guard_cell), phi)


@dataclass(frozen=True)
class Isotropy:
    """How MTF_phi at one frequency varies with direction (docs/theory.md sec. 8).

    Parameters
    ----------
    frequency : float
        The frequency ``w``, cycles per length unit.
    spread : float
        ``maximum - minimum`` of MTF_phi(w) over phi.
    worst_direction : float
        Direction phi where MTF_phi(w) is lowest, degrees from **i** in [0, 180).
    best_direction : float
        Direction phi where MTF_phi(w) is highest, degrees from **i** in [0, 180).
    minimum : float
        The lowest MTF_phi(w).
    maximum : float
        The highest MTF_phi(w).
    """

    frequency: float
    spread: float
    worst_direction: float
    best_direction: float
    minimum: float
    maximum: float


@_docstrings.fill
def isotropy(s: Sensor, w: float, *, guard: bool = False, samples: int = 3600,
             guard_cell: str = "parallelogram") -> Isotropy:
    """Spread of MTF_phi(w) over all directions phi, and the worst direction.

    Parameters
    ----------
    %(s)s
    w : float
        Frequency, cycles per length unit.
    guard : bool, default False
        Include the guard-cell factors (by default the response of the
        pre-sampling chain, as in the paper's sec. 5).
    samples : int, default 3600
        Directions sampled on [0, 180) deg (MTF_phi = MTF_{phi+180}).
    guard_cell : {"parallelogram", "voronoi"}, default "parallelogram"
        The guard filter's cell, with ``guard=True`` (docs/theory.md sec. 9).

    Returns
    -------
    Isotropy
        Spread ``max - min`` of MTF_phi(w) over phi, the worst and best
        directions (degrees from **i**) and the extreme values.

    Raises
    ------
    ValueError
        If `w` is negative or not finite, `samples` is not an integer of
        at least 4, or `guard_cell` is not one of `GUARD_CELLS`.

    Notes
    -----
    Tests the claim of the paper's sec. 5 (fig. 7) that turning the scan by
    45 deg makes the response nearly the same in all directions
    (docs/theory.md sec. 8; docs/theory.md has the finding).

    Examples
    --------
    >>> s = Sensor(1.0, 1.0, 1.0, 1.0, 1.0, 1.0)            # a = b = v tau = c
    >>> round(isotropy(s, 0.35).spread, 3)
    0.154
    """
    w = float(w)
    if not math.isfinite(w) or w < 0:
        raise ValueError(f"w must be a non-negative finite frequency, got {w!r}")
    if isinstance(samples, bool) or not isinstance(samples, (int, np.integer)) or samples < 4:
        raise ValueError(f"samples must be at least 4, got {samples!r}")
    phi = np.arange(samples) * (180.0 / samples)
    m = mtf_polar(s, w, phi, guard=guard, guard_cell=guard_cell)
    k_lo, k_hi = int(np.argmin(m)), int(np.argmax(m))
    return Isotropy(
        frequency=w,
        spread=float(m[k_hi] - m[k_lo]),
        worst_direction=float(phi[k_lo]),
        best_direction=float(phi[k_hi]),
        minimum=float(m[k_lo]),
        maximum=float(m[k_hi]),
    )


def alias_weight(s: Sensor, p: npt.ArrayLike, q: npt.ArrayLike) -> npt.NDArray[np.complex128]:
    """Weight of the alias at ``g = p w1 + q w2`` in the spectrum of a focal plane's samples.

    Parameters
    ----------
    s : Sensor
        Its ``arrays`` give the offsets ``d_k = s_k r1 + t_k r2``.
    p, q : array_like of int
        Orders along the array lattice's reciprocal vectors ``w1, w2`` (eq. (11)); broadcast.

    Returns
    -------
    ndarray of complex
        ``(1/K) sum_k exp(-i 2 pi g . d_k) = (1/K) sum_k exp(-i 2 pi (p s_k + q t_k))``.

    Notes
    -----
    The K arrays sample ``Lambda + {d_k}``; the Fourier transform of that set
    of Dirac impulses is ``(K/A) sum_g alias_weight(g) delta(w - g)`` over the
    array lattice's reciprocal lattice, so a scene component at ``w`` is
    sampled as copies at ``w - g`` weighted by it (the structure factor of a
    lattice with a basis).  1 at ``g = 0``; when the union is a lattice, 1 on
    its reciprocal lattice and 0 elsewhere (the quincunx:
    ``(1 + (-1)^(p+q)) / 2``), which is why its cell is K times larger
    (docs/sensors.md sec. 6).  For a single array its modulus is 1 everywhere.

    Examples
    --------
    >>> s = Sensor(1, 1, 1, 1, 1, 1, arrays=((0, 0), (0.5, 0.5)))
    >>> np.round(alias_weight(s, [0, 1, 1], [0, 0, 1]).real, 12) + 0.0
    array([1., 0., 1.])
    """
    st = np.asarray(s.arrays, dtype=float)
    p = np.asarray(p, dtype=float)[..., None]
    q = np.asarray(q, dtype=float)[..., None]
    ph = p * st[:, 0] + q * st[:, 1]
    ph = ph - np.floor(ph)
    return np.exp(-2j * np.pi * ph).mean(axis=-1)
