"""The guard cell's shape: the paper's parallelogram or the Voronoi (Brillouin) cell.

The guard filter of eq. (13) is the indicator of one fundamental cell of the
reciprocal lattice ``w_pq = p w1 + q w2`` (eqs. (10), (11)).  The paper takes
the parallelogram ``|w.r1| < 1/2, |w.r2| < 1/2``; any other cell whose
translates by ``w_pq`` tile the plane serves as well (docs/theory.md sec. 9).
The Voronoi cell, the points nearer to the origin than to any other
``w_pq``, is the most compact one.  This module holds its geometry (numpy
only), used by `pushbroom.theory`, the simulator and `reconstruct`:

- the Lagrange-Gauss reduced basis of the reciprocal lattice and the six
  (four for a rectangular lattice) Voronoi-relevant vectors;
- the nearest reciprocal-lattice point of a frequency, with the tie rule of
  the boundary (`nearest`);
- the cell's vertices, its distance from the origin along a direction
  (`cutoff`) and its bounding box (`extent`);
- the cell's indicator transformed to space (`kernel`), as the sum over the
  three parallelograms that tile a centrally symmetric hexagon.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

__all__ = ["GUARD_CELLS", "check_guard_cell", "voronoi", "nearest", "inside", "cutoff", "extent", "kernel",
           "in_parallelogram", "fold_order"]

#: The shapes of guard cell offered.
GUARD_CELLS = ("parallelogram", "voronoi")

#: Frequencies per block of `nearest` (its 3 x 3 candidate distances stay in cache).
_CHUNK = 1 << 15

#: Two squared distances to lattice points within this fraction of the
#: shortest reduced vector's squared length count as a tie (a frequency on the
#: Voronoi cell's boundary): well above the rounding of a squared distance,
#: ~1e-16 |w| |b1|, for any frequency within 1e6 cells of the origin.
TIE_TOL = 1e-9
#: A frequency whose ``w.r`` is within this of a half-integer is on an edge
#: of the parallelogram cell (``|w.r| = 1/2``, outside the open cell; the
#: fold sends it to -1/2): the rounding of ``w.r`` (~1e-16 per unit of
#: ``|w| |r|``) must not move an edge frequency of a commensurate lattice (a
#: pitch that divides the frame) to one side of the edge or the other
#: (docs/theory.md secs. 3, 6).
EDGE_TOL = 1e-12


def in_parallelogram(u1, u2) -> np.ndarray:
    """The open parallelogram cell ``|w.r1|, |w.r2| < 1/2`` from ``u = w.r``, within `EDGE_TOL` of an edge outside."""
    return (np.abs(u1) < 0.5 - EDGE_TOL) & (np.abs(u2) < 0.5 - EDGE_TOL)


def fold_order(u) -> np.ndarray:
    """The parallelogram fold's order of ``u = w.r``: ``floor(u + 1/2)``, within `EDGE_TOL` of an edge on it
    (sent to -1/2, eqs. (10), (11))."""
    return np.floor(u + (0.5 + EDGE_TOL))


def check_guard_cell(value) -> str:
    """`value` if it names a guard cell, else a ValueError naming the valid ones."""
    if not isinstance(value, str) or value not in GUARD_CELLS:
        raise ValueError(f"guard_cell must be one of {', '.join(map(repr, GUARD_CELLS))}, got {value!r}")
    return value


@dataclass(frozen=True)
class Voronoi:
    """The Voronoi cell of the lattice spanned by `w1`, `w2`.

    Attributes
    ----------
    w1, w2 : (2,) ndarray
        The lattice basis (the sensor's reciprocal vectors).
    reduced : (2, 2) ndarray of int
        Rows: the ``(p, q)`` of the reduced basis vectors ``b1, b2``
        (``b = p w1 + q w2``), ``|b1| <= |b2|``, ``|b1.b2| <= |b1|^2 / 2``.
    relevant : (6, 2) ndarray
        The Voronoi-relevant vectors ``+-b1, +-b2, +-b3`` in angular order
        (``b3 = b2 -+ b1``, the shorter); the cell is
        ``{w : |w.g| < |g|^2 / 2 for each}``.
    vertices : (6, 2) ndarray
        The cell's corners, counter-clockwise (a rectangular lattice has two
        pairs of coincident corners).
    """

    w1: np.ndarray
    w2: np.ndarray
    reduced: np.ndarray
    relevant: np.ndarray
    vertices: np.ndarray

    @property
    def area(self) -> float:
        return float(abs(self.w1[0] * self.w2[1] - self.w1[1] * self.w2[0]))


@functools.lru_cache(maxsize=64)
def _voronoi(key) -> Voronoi:
    w1 = np.array(key[:2], dtype=float)
    w2 = np.array(key[2:], dtype=float)
    # Lagrange-Gauss reduction, keeping the integer coordinates of b1, b2
    b = [w1.copy(), w2.copy()]
    c = [np.array([1, 0]), np.array([0, 1])]
    if b[0] @ b[0] > b[1] @ b[1]:
        b.reverse()
        c.reverse()
    for _ in range(200):
        mu = round(float(b[0] @ b[1]) / float(b[0] @ b[0]))
        if mu:
            b[1] = b[1] - mu * b[0]
            c[1] = c[1] - mu * c[0]
        if b[1] @ b[1] >= b[0] @ b[0]:
            break
        b.reverse()
        c.reverse()
    sgn = -1 if b[0] @ b[1] > 0 else 1
    c3 = c[1] + sgn * c[0]
    pqs = [c[0], c[1], c3, -c[0], -c[1], -c3]
    vecs = [p[0] * w1 + p[1] * w2 for p in pqs]
    order = sorted(range(6), key=lambda k: math.atan2(vecs[k][1], vecs[k][0]))
    rel = np.array([vecs[k] for k in order])
    verts = []
    for k in range(6):
        ga, gb = rel[k], rel[(k + 1) % 6]
        M = np.array([ga, gb])
        verts.append(np.linalg.solve(M, 0.5 * np.array([ga @ ga, gb @ gb])))
    return Voronoi(w1, w2, np.array([c[0], c[1]], dtype=np.int64), rel, np.array(verts))


def voronoi(w1, w2) -> Voronoi:
    """The Voronoi cell of the lattice spanned by `w1`, `w2` (cached)."""
    return _voronoi(tuple(float(x) for x in (*w1, *w2)))


def nearest(cell: Voronoi, wx, wy):
    """``(p, q, tied)``: the reciprocal-lattice point ``p w1 + q w2`` nearest to w.

    ``p, q`` are float arrays of integers, `tied` is True where two or more
    points are nearest within `TIE_TOL` (w on the cell's boundary).  Tie rule:
    among the nearest points the one with the largest ``p``, then the largest
    ``q``, so that the alias ``w - p w1 - q w2`` has the smallest ``w'.r1``,
    then the smallest ``w'.r2`` (as the parallelogram sends its edge to
    ``-1/2``).  The rule depends on the alias only, so it is the same for
    ``w`` and every translate ``w + w_pq``: the half-open cell it defines
    tiles the plane exactly.

    Notes
    -----
    With ``t`` the coordinates of w in the reduced basis ``b1, b2`` and
    ``(i0, j0)`` their rounding, the residual ``r = w - i0 b1 - j0 b2`` lies
    in the reduced parallelogram, and for a reduced basis the nearest point
    is a corner of the cell ``floor(t) + [0, 1]^2``; the 3 x 3 points
    ``(i0 + di, j0 + dj)`` include those four.  Their squared distances
    differ from ``|r|^2`` by ``|di b1 + dj b2|^2 - 2 di r.b1 - 2 dj r.b2``,
    which is what is compared (two arrays, ``r.b1`` and ``r.b2``, from the
    fractional coordinates), so the comparison is the same for every
    translate of w up to the rounding of ``t``.
    """
    wx, wy = np.broadcast_arrays(np.asarray(wx, dtype=float), np.asarray(wy, dtype=float))
    shape = wx.shape
    wx, wy = wx.ravel(), wy.ravel()
    w1, w2 = cell.w1, cell.w2
    (a1, a2), (c1, c2) = cell.reduced.tolist()
    b1 = a1 * w1 + a2 * w2
    b2 = c1 * w1 + c2 * w2
    Binv = np.linalg.inv(np.column_stack([b1, b2]))
    g11, g12, g22 = float(b1 @ b1), float(b1 @ b2), float(b2 @ b2)
    # the candidates in the tie rule's order: largest p first, then largest q
    offsets = sorted(((di, dj) for di in (-1, 0, 1) for dj in (-1, 0, 1)),
                     key=lambda o: (-(o[0] * a1 + o[1] * c1), -(o[0] * a2 + o[1] * c2)))
    DI = np.array([o[0] for o in offsets], dtype=float)
    DJ = np.array([o[1] for o in offsets], dtype=float)
    const = DI * DI * g11 + 2 * DI * DJ * g12 + DJ * DJ * g22
    tol = TIE_TOL * g11
    p_out = np.empty(wx.size)
    q_out = np.empty(wx.size)
    tied = np.empty(wx.size, bool)
    E = None
    for k0 in range(0, wx.size, _CHUNK):
        k1 = min(wx.size, k0 + _CHUNK)
        x, y = wx[k0:k1], wy[k0:k1]
        with np.errstate(invalid="ignore"):
            t1 = Binv[0, 0] * x + Binv[0, 1] * y
            t2 = Binv[1, 0] * x + Binv[1, 1] * y
            i0 = np.floor(t1 + 0.5)
            j0 = np.floor(t2 + 0.5)
            t1 -= i0
            t2 -= j0
        rb1 = t1 * (-2.0 * g11) + t2 * (-2.0 * g12)      # -2 r.b1
        rb2 = t1 * (-2.0 * g12) + t2 * (-2.0 * g22)      # -2 r.b2
        if E is None or E.shape[1] != k1 - k0:
            E = np.empty((len(offsets), k1 - k0))
        for n, (di, dj) in enumerate(offsets):
            e = E[n]
            if di:
                np.multiply(rb1, di, out=e)
                e += const[n]
            else:
                e.fill(const[n])
            if dj:
                e += dj * rb2 if dj != 1 else rb2
        lim = E.min(axis=0)
        lim += tol
        ok = E <= lim
        first = ok.argmax(axis=0)
        tied[k0:k1] = np.count_nonzero(ok, axis=0) > 1
        i = i0 + DI[first]
        j = j0 + DJ[first]
        with np.errstate(invalid="ignore"):      # an infinite frequency: nan, no warning
            p_out[k0:k1] = i * a1 + j * c1
            q_out[k0:k1] = i * a2 + j * c2
    return p_out.reshape(shape), q_out.reshape(shape), tied.reshape(shape)


def inside(cell: Voronoi, wx, wy):
    """True where w is inside the open cell: ``2 |w.g| < |g|^2 - tol`` for the relevant ``g``.

    The same boundary as `nearest`'s ties (two squared distances within
    ``tol = TIE_TOL |b1|^2``): w is inside exactly when the origin is its
    nearest lattice point and no other is as near.  Three linear forms
    (one per pair ``+-g``), so it broadcasts: a row of ``wx`` and a column of
    ``wy`` give the grid without forming it first.
    """
    wx = np.asarray(wx, dtype=float)
    wy = np.asarray(wy, dtype=float)
    b1 = cell.reduced[0, 0] * cell.w1 + cell.reduced[0, 1] * cell.w2
    tol = TIE_TOL * float(b1 @ b1)
    out = None
    with np.errstate(invalid="ignore"):
        for g in cell.relevant[:3]:          # the other three are their negatives
            u = np.abs(wx * (2.0 * g[0]) + wy * (2.0 * g[1]))
            ok = u < float(g @ g) - tol
            out = ok if out is None else out & ok
    return out


def cutoff(cell: Voronoi, ux, uy):
    """Distance from the origin to the cell's boundary along the unit vector ``(ux, uy)``.

    ``min over relevant g with u.g > 0 of |g|^2 / (2 u.g)``: the cell is the
    intersection of the half-planes ``w.g < |g|^2 / 2``.
    """
    ux = np.asarray(ux, dtype=float)
    uy = np.asarray(uy, dtype=float)
    out = np.full(np.broadcast(ux, uy).shape, np.inf)
    for g in cell.relevant:
        ug = ux * g[0] + uy * g[1]
        with np.errstate(divide="ignore", invalid="ignore"):
            r = np.where(ug > 0, 0.5 * float(g @ g) / ug, np.inf)
        out = np.minimum(out, r)
    return out


def extent(cell: Voronoi) -> tuple:
    """``(|wx|max, |wy|max)`` over the cell's corners."""
    v = cell.vertices
    return float(np.abs(v[:, 0]).max()), float(np.abs(v[:, 1]).max())


def tiles(cell: Voronoi):
    """The three parallelograms ``(centre, ea, eb)`` that tile the (hexagonal) cell.

    A centrally symmetric hexagon with corners ``v0 .. v5`` and edges
    ``e1, e2, e3, -e1, -e2, -e3`` is the union of the parallelograms spanned
    by ``(e1, e2)`` and ``(e2, e3)`` from ``v0`` and by ``(e1, e3)`` from
    ``v0 + e2``.  A rectangle has ``e2 = 0`` or the like: a tile of zero area.
    """
    v = cell.vertices
    e1, e2, e3 = v[1] - v[0], v[2] - v[1], v[3] - v[2]
    out = []
    for corner, ea, eb in ((v[0], e1, e2), (v[0], e2, e3), (v[0] + e2, e1, e3)):
        out.append((corner + 0.5 * (ea + eb), ea, eb))
    return out


def kernel(cell: Voronoi, dx, dy):
    """``A int_cell exp(i 2 pi w.x) dw`` at ``x = (dx, dy)``: the recovery filter's impulse response.

    ``A = 1 / area`` makes it 1 at ``x = 0``.  Each tile of `tiles`
    contributes ``area_t exp(i 2 pi m_t.x) sinc(ea.x) sinc(eb.x)``; the cell is
    centrally symmetric, so the sum is real and the cosines are kept.
    """
    dx = np.asarray(dx, dtype=float)
    dy = np.asarray(dy, dtype=float)
    out = np.zeros(np.broadcast(dx, dy).shape)
    for m, ea, eb in tiles(cell):
        area = abs(ea[0] * eb[1] - ea[1] * eb[0])
        if area == 0.0:
            continue
        out += area * np.cos(2 * np.pi * (m[0] * dx + m[1] * dy)) * np.sinc(ea[0] * dx + ea[1] * dy) \
            * np.sinc(eb[0] * dx + eb[1] * dy)
    return out / cell.area
