"""The guard-off (aliased) restored image: every component moved to its alias in the cell.

Part of the spectral machinery of the exact simulator (the stable contract
is stated in `pushbroom.simulation._engine.fourier`).  Without the guard filter a real sensor
aliases: a component of the scene at ``w`` is sampled as its alias
``w' = w - p w1 - q w2`` inside the guard cell (``theory.fold``, eq. (13),
docs/theory.md sec. 6).  The restored image of that case is

    R(r) = Re sum_k c_k exp(i 2 pi w_k . r0) exp(i 2 pi w'_k . (r - r0))

on the input grid.  This module evaluates it exactly:

- :class:`AliasFold`: the exact evaluation for any lattice, fed with the
  H-multiplied half-plane coefficients line by line (so that a caller can
  stream the spectrum, see `pushbroom.simulation._engine.guard_off`);
- :func:`folded_grid_series`: the same from a whole `HalfSpectrum`, or by
  a type-1 NUFFT (``method="nufft"``, an independent reference).

The method (``AliasFold``)
--------------------------
The alias orders ``(p, q)`` cut the half plane into *zones*; inside a zone
every component moves by the same reciprocal-lattice vector
``g = p w1 + q w2``, so the zone's part of ``R`` is the inverse DFT of the
zone's coefficients times the plane wave ``exp(-i 2 pi g . (r - r0))``, which
is separable: ``exp(-i 2 pi g_A (t_A - r0_A)) exp(-i 2 pi g_B (t_B - r0_B))``.

Pass 1, along axis B, per line of constant ``k_A``: each zone's stretch of
the line is placed in a zero line of the period's length, one batched
inverse FFT per zone gives it on the output grid along B, and the B factor
of the plane wave multiplies it exactly (a 1-D vector per zone).

Pass 2, along axis A: a zone's lines land at ``k_A - n`` with ``n`` the
integer part of ``g_A P_A p`` (in bins); the rest ``phi`` (``|phi| <= 1/2``)
is the sub-bin modulation ``exp(-i 2 pi phi j / P_A)`` along A.  Zones of one
``phi`` (a *class*) share a buffer; for a lattice vector along axis A the
classes are the few fold orders of that vector (``g_A`` depends on ``p``
alone), and each class costs one real inverse FFT (``phi = 0``) or two (the
real and imaginary parts, then ``cos`` and ``sin`` of the modulation).  A
rotated array has a class per zone; its modulations are then expanded in a
real basis ``b_l(j)`` from the SVD of the set (``L`` terms, ``L`` fixed by the
tolerance, 1e-8 for complex64 and 1e-15 for complex128 relative to the
largest singular value), and each term costs one real inverse FFT:
``R = sum_l b_l(j) Re IDFT_A(sum_z a_zl Z_z)``.

Zones are found per line from the exact ``theory.fold`` arithmetic: the
first index of each new fold order by bisection (the order is monotone along
a line), entry by entry on lines where ``w.r`` is nearly constant at a
half-integer.  A component on a cell edge (``w.r_l = k + 1/2`` exactly) and
its mirror fold onto the same edge, so the real series is not conjugate
symmetric there: the half-plane coefficient is split into the part of index
``k`` (at ``fold(w)``) and the part of ``-k`` (at ``-fold(-w)``), which gives
``Re`` of the full-plane sum over numpy ``fftfreq`` indices.
"""

from __future__ import annotations

import math
from collections import defaultdict
from dataclasses import dataclass

import numpy as np
import scipy.fft as sfft
from scipy.linalg import blas as _blas

from pushbroom import theory
from pushbroom.sensor import Sensor
from pushbroom.simulation._engine import fft as _fft
from pushbroom.simulation._engine import nufft as _nufft
from pushbroom.theory import _cells
from pushbroom.simulation._engine.interpolation import interpolate_columns, interpolation_taps, interpolation_weights
from pushbroom.simulation._engine.sampling import aligned_vector, czt, multiply_line_phases
from pushbroom.simulation._engine.spectrum import (
    HalfSpectrum,
    _axis_aligned,
    _cis,
    _frac,
    _real_dtype,
)
from pushbroom.simulation._engine.resources import block_elements, workers

__all__ = ["AliasFold", "folded_grid_series", "fold_axis"]

#: Relative tolerance of the low-rank expansion of the sub-bin modulations
#: (rotated arrays), per coefficient dtype: singular values below this
#: fraction of the largest are dropped.  1e-8 keeps the complex64 result
#: within its own rounding (~1e-7); 1e-15 is at float64 rounding.
LOWRANK_TOL = {np.dtype(np.complex64): 1e-8, np.dtype(np.complex128): 1e-15}

#: The exact per-class pass (a buffer of the cell's width per class of
#: sub-bin modulation, up to two real inverse FFTs each) is used while its
#: buffers hold at most this many times the period along A: with a lattice
#: vector along A the classes are that vector's fold orders, each as wide as
#: its stretch of the cell, so their widths add up to about one period
#: whatever the pitch; a rotated array has a class per zone, each the width of
#: the whole cell, and goes to the low-rank expansion.
_MAX_EXACT_WIDTH = 2.0

_AXPY = {np.dtype(np.complex64): _blas.caxpy, np.dtype(np.complex128): _blas.zaxpy}


def _index_share(ky, kx, Py, Px):
    """``1_K(k) / (1_K(k) + 1_K(-k))`` on a block: the part of a half-plane weight
    that comes from the index ``k`` itself (K the numpy ``fftfreq`` set of the
    period) rather than from its mirror ``-k``.  1/2 except on Nyquist rows and
    columns of even periods."""
    return _share_of(np.asarray(ky)[:, None], np.asarray(kx)[None, :], Py, Px)


def _share_of(ky, kx, Py, Px):
    """`_index_share` at the index pairs ``(ky, kx)``, broadcast (elementwise, not outer)."""
    ky, kx = np.asarray(ky), np.asarray(kx)

    def in_k(k, n):
        return (k >= -(n // 2)) & (k <= (n - 1) // 2)

    own = (in_k(ky, Py) & in_k(kx, Px)).astype(float)
    tot = own + (in_k(-ky, Py) & in_k(-kx, Px))
    return np.divide(own, tot, out=np.full(tot.shape, 0.5), where=tot > 0)


def _p_own(u):
    """theory.fold's order of w: floor(w.r + 1/2), within `_cells.EDGE_TOL` of an edge counting as on it."""
    return _cells.fold_order(u).astype(np.int64)


def _p_mirror(u):
    """Minus the order of -w: differs from `_p_own` only on a cell edge."""
    return -_cells.fold_order(-u).astype(np.int64)


@dataclass(frozen=True)
class _Layout:
    """Index ranges of a half spectrum without its coefficients (see `HalfSpectrum`)."""

    ky0: int
    ny: int
    kx0: int
    nx: int
    period_shape: tuple
    pixel_size: float



def fold_axis(sensor: Sensor) -> int:
    """The axis (0: x, 1: y) along which `AliasFold` runs its second pass.

    The axis of a lattice vector that lies along one (its fold order then
    fixes the modulation along that axis), else x.
    """
    for r in sensor.lattice_vectors:
        ax = _axis_aligned(r)
        if ax is not None:
            return ax
    return 0


class AliasFold:
    """The exact guard-off restored image, fed line by line (see the module docstring).

    Parameters
    ----------
    layout : _Layout or HalfSpectrum
        Index ranges, period and pixel size of the coefficients.
    sensor : Sensor
    origin : (2,) array_like
        ``r0``, length unit.
    out_shape : (int, int)
        ``(H, W)`` of the output grid (pixel centres, ``H <= Py``, ``W <= Px``).
    dtype : complex64 or complex128
        Precision of the coefficients and of the result (float32 / float64).
    axis : int, optional
        Axis A of the second pass (default `fold_axis`): lines are indexed
        by ``k_A``, entries by ``k_B``.

    Use `add` with consecutive blocks of lines (``(lines, n_B)`` arrays,
    contiguous along B, H applied), then `result`.
    """

    def __init__(self, layout, sensor: Sensor, *, origin, out_shape, dtype, axis: int | None = None):
        Py, Px = layout.period_shape
        p = float(layout.pixel_size)
        ny, nx = (layout.coeffs.shape if isinstance(layout, HalfSpectrum) else (layout.ny, layout.nx))
        A = fold_axis(sensor) if axis is None else int(axis)
        self.A, self.B = A, 1 - A
        self.p, self.Py, self.Px = p, Py, Px
        if A == 0:
            self.kA0, self.nA, self.PA = layout.kx0, nx, Px
            self.kB0, self.nB, self.PB = layout.ky0, ny, Py
        else:
            self.kA0, self.nA, self.PA = layout.ky0, ny, Py
            self.kB0, self.nB, self.PB = layout.kx0, nx, Px
        if self.nB > self.PB + 1:
            raise ValueError(f"{self.nB} coefficients along one axis exceed the period {self.PB} + 1")
        self.wA = (self.kA0 + np.arange(self.nA)) / (self.PA * p)
        self.wB = (self.kB0 + np.arange(self.nB)) / (self.PB * p)
        self.cdt = np.dtype(dtype)
        self.rdt = _real_dtype(self.cdt)
        self.r1, self.r2 = sensor.sampling_vectors
        self.w1, self.w2 = sensor.sampling_reciprocal_vectors
        self.r0 = np.asarray(origin, dtype=float)
        H, W = out_shape
        self.out_shape = (int(H), int(W))
        self.nA_out, self.nB_out = (W, H) if A == 0 else (H, W)
        # buffers along A hold the folded bins k' = k_A - n in [-K, K]
        ext = 0.5 * (abs(self.w1[A]) + abs(self.w2[A]))
        # (|k' + phi| < ext P_A p <= P_A / 2 when the cell lies in the input's Nyquist square)
        self.K = min(int(math.ceil(ext * self.PA * p)) + 1, self.PA // 2)
        self._setup_classes()
        self.next_line = 0
        self._work = None
        #: output positions kept past each end along B (`prepare_sample`); the buffers hold
        #: positions ``-margin .. n_B_out + margin - 1``
        self.margin = 0
        self._sample_plan = None

    # ---------------------------------------------------------------- classes
    def _fold_range(self, r):
        us = [self._u(r, i, j) for i in (0, self.nA - 1) for j in (0, self.nB - 1)]
        return int(np.floor(min(us) + 0.5)) - 1, int(np.floor(max(us) + 0.5)) + 1

    def _class_key(self, g_A):
        t = g_A * self.PA * self.p
        n = int(np.floor(t + 0.5))
        return n, round(float(t - n), 12)

    def _setup_classes(self):
        lo1, hi1 = self._fold_range(self.r1)
        lo2, hi2 = self._fold_range(self.r2)
        self.keys = sorted({self._class_key((a * self.w1 + b * self.w2)[self.A])[1]
                            for a in range(lo1, hi1 + 1) for b in range(lo2, hi2 + 1)})
        #: True when the sub-bin modulations along A are expanded in a real basis (many classes)
        self.lowrank = len(self.keys) * (2 * self.K + 1) > _MAX_EXACT_WIDTH * self.PA
        self.buffers = None

    def _allocate(self):
        self.buffers = self.new_buffers()

    def new_buffers(self, columns: int | None = None):
        """Zeroed pass-2 buffers: one per class, or one per basis function (low rank).

        Each is ``(2K + 1, columns)`` (default: the whole output along B).
        """
        shape = (2 * self.K + 1, self.nB_out + 2 * self.margin if columns is None else int(columns))
        if self.lowrank:
            if not hasattr(self, "basis"):
                a, basis = _real_basis(np.array(self.keys), self.nA_out, self.PA, LOWRANK_TOL[self.cdt])
                self.coef = {k: a[c].astype(self.cdt) for c, k in enumerate(self.keys)}
                self.basis = basis.astype(self.rdt)
            return np.zeros((self.basis.shape[0],) + shape, self.cdt)
        return {k: np.zeros(shape, self.cdt) for k in self.keys}

    @property
    def transforms_per_line(self) -> float:
        """About how many inverse FFTs pass 1 makes per line: one per alias zone of the line
        (``1 + (|r1_B| + |r2_B|) / p``, the fold orders a line crosses over the band), or one when
        every zone has the same sub-bin shift along B (a lattice commensurate with the period along B).
        """
        B, PB, p = self.B, self.PB, self.p
        shifts = (self.w1[B] * PB * p, self.w2[B] * PB * p)
        if all(abs(s - round(s)) <= 1e-9 * max(1.0, abs(s)) for s in shifts):
            return 1.0
        return 1.0 + (abs(self.r1[B]) + abs(self.r2[B])) / p

    # ---------------------------------------------------------------- zones
    def _u(self, r, i, j):
        """w.r with theory.fold's arithmetic (``wx r[0] + wy r[1]``) at lines i, entries j."""
        wa = self.wA[i]
        wb = self.wB[j]
        if self.A == 0:
            return wa * r[0] + wb * r[1]
        return wb * r[0] + wa * r[1]

    def _share(self, i, j):
        kA = self.kA0 + np.asarray(i)
        kB = self.kB0 + np.asarray(j)
        if self.A == 0:
            return _share_of(kB, kA, self.Py, self.Px)
        return _share_of(kA, kB, self.Py, self.Px)

    def _boundaries(self, r, lines):
        """(lines, n) first entries of each next fold order along B (``n_B``: none), by bisection."""
        nB = self.nB
        p0 = _p_own(self._u(r, lines, 0))
        p1 = _p_own(self._u(r, lines, nB - 1))
        cnt = np.abs(p1 - p0)
        nmax = int(cnt.max()) if cnt.size else 0
        if nmax == 0:
            return np.full((lines.size, 0), nB, np.int64)
        step = np.sign(p1 - p0)[:, None]
        k = np.arange(1, nmax + 1)[None, :]
        target = p0[:, None] + step * k
        valid = k <= cnt[:, None]
        lo = np.zeros(target.shape, np.int64)
        hi = np.full(target.shape, nB - 1, np.int64)
        ii = np.broadcast_to(lines[:, None], target.shape)
        inc = step > 0
        while True:
            gap = (hi - lo > 1) & valid
            if not gap.any():
                break
            mid = (lo + hi) // 2
            pm = _p_own(self._u(r, ii, mid))
            reached = np.where(inc, pm >= target, pm <= target)
            hi = np.where(gap & reached, mid, hi)
            lo = np.where(gap & ~reached, mid, lo)
        return np.where(valid, hi, nB)

    def _special(self, r, lines):
        """Lines along which w.r is nearly constant at a half-integer (checked entry by entry)."""
        u0 = self._u(r, lines, 0)
        u1 = self._u(r, lines, self.nB - 1)
        lo, hi = np.minimum(u0, u1) - 1e-9, np.maximum(u0, u1) + 1e-9
        return (np.abs(u1 - u0) < 1e-6) & (np.floor(hi + 0.5) != np.floor(lo + 0.5))

    def _plan(self, lines):
        """Zones of a block of lines: pieces, own-share corrections, mirror entries."""
        nB = self.nB
        r1, r2 = self.r1, self.r2
        special = self._special(r1, lines) | self._special(r2, lines)
        pieces = defaultdict(list)      # zone -> [(line, j0, j1)]
        scale = defaultdict(list)       # zone -> [(line, j, own share)]
        mirror = defaultdict(list)      # zone -> [(line, j, mirror share)]
        norm = lines[~special]
        if norm.size:
            nl = norm.size
            cuts = np.concatenate([np.zeros((nl, 1), np.int64), self._boundaries(r1, norm),
                                   self._boundaries(r2, norm), np.full((nl, 1), nB, np.int64)], axis=1)
            cuts.sort(axis=1)
            starts, ends = cuts[:, :-1], cuts[:, 1:]
            keep = ends > starts
            ii = np.broadcast_to(norm[:, None], starts.shape)[keep]
            j0s, j1s = starts[keep], ends[keep]
            P1 = _p_own(self._u(r1, ii, j0s))
            P2 = _p_own(self._u(r2, ii, j0s))
            for a, b, i, j0, j1 in zip(P1.tolist(), P2.tolist(), ii.tolist(), j0s.tolist(), j1s.tolist()):
                pieces[(a, b)].append((i, j0, j1))
            # an edge entry starts a new order, ends the previous one, or ends the line
            cj = np.concatenate([j0s, np.maximum(j0s - 1, 0), np.full(nl, nB - 1)])
            ci = np.concatenate([ii, ii, norm])
            self._edges(ci, cj, scale, mirror)
        for i in lines[special].tolist():
            j = np.arange(nB)
            iv = np.full(nB, i)
            o1, o2 = _p_own(self._u(r1, iv, j)), _p_own(self._u(r2, iv, j))
            cut = np.r_[0, np.nonzero((o1[1:] != o1[:-1]) | (o2[1:] != o2[:-1]))[0] + 1, nB]
            for j0, j1 in zip(cut[:-1].tolist(), cut[1:].tolist()):
                pieces[(int(o1[j0]), int(o2[j0]))].append((i, j0, j1))
            self._edges(iv, j, scale, mirror)
        return pieces, scale, mirror

    def _edges(self, ci, cj, scale, mirror):
        key = np.unique(np.asarray(ci, np.int64) * (self.nB + 1) + np.asarray(cj, np.int64))
        ci, cj = key // (self.nB + 1), key % (self.nB + 1)
        u1, u2 = self._u(self.r1, ci, cj), self._u(self.r2, ci, cj)
        o1, o2, m1, m2 = _p_own(u1), _p_own(u2), _p_mirror(u1), _p_mirror(u2)
        e = (o1 != m1) | (o2 != m2)
        if not e.any():
            return
        ci, cj, o1, o2, m1, m2 = ci[e], cj[e], o1[e], o2[e], m1[e], m2[e]
        share = self._share(ci, cj)
        for i, j, a, b, c, d, s in zip(ci.tolist(), cj.tolist(), o1.tolist(), o2.tolist(),
                                       m1.tolist(), m2.tolist(), share.tolist()):
            scale[(a, b)].append((i, j, s))
            mirror[(c, d)].append((i, j, 1.0 - s))

    # ---------------------------------------------------------------- passes
    def _take(self, T):
        """Check the next block of lines `T` and move past it: ``(T as an array, its first line)``."""
        T = np.asarray(T)
        i0 = self.next_line
        if T.shape[1] != self.nB or i0 + T.shape[0] > self.nA:
            raise ValueError(f"block of shape {T.shape} does not fit lines {i0}..{i0 + T.shape[0] - 1} "
                             f"of {self.nA} x {self.nB}")
        self.next_line = i0 + T.shape[0]
        return T, i0

    def add(self, T):
        """Feed the next block of lines: ``T[l, j]`` is the coefficient of line ``next_line + l``, entry ``j``."""
        T, i0 = self._take(T)
        if T.shape[0] == 0:
            return
        if self.buffers is None:
            self._allocate()
        for key, idx, Y in self.contributions(T, i0):
            self.accumulate(self.buffers, key, idx, Y)

    def accumulate(self, buffers, key, idx, Y):
        """Add one contribution of `contributions` into `buffers` (as `new_buffers` makes them)."""
        if self.lowrank:
            axpy = _AXPY[self.cdt]
            cut = np.r_[0, np.nonzero(np.diff(idx) != 1)[0] + 1, idx.size]
            for s0, s1 in zip(cut[:-1].tolist(), cut[1:].tolist()):
                yf, t0 = Y[s0:s1].reshape(-1), int(idx[s0])
                for buf, a in zip(buffers, self.coef[key]):
                    axpy(yf, buf[t0 : t0 + s1 - s0].reshape(-1), a=a)
        elif idx[-1] - idx[0] + 1 == len(idx):
            buffers[key][idx[0] : idx[-1] + 1] += Y
        else:
            buffers[key][idx] += Y

    def contributions(self, T, i0: int):
        """Pass 1 of lines ``i0 .. i0 + len(T) - 1``: yields ``(class key, rows k' + K, values)``.

        ``values`` is ``(rows, n_B_out)``: the lines' zones on the output
        grid along B, to be added at buffer rows ``k' + K`` of the class
        (`accumulate`).  Any set of lines may be passed, in any order.  A
        ``values`` array may live in the work buffer: use it before drawing
        the next item.
        """
        T = np.asarray(T)
        i1 = i0 + T.shape[0]
        PB, p, A, B, K, cdt = self.PB, self.p, self.A, self.B, self.K, self.cdt
        pieces, scale, mirror = self._plan(np.arange(i0, i1))
        # zones that share the fractional shifts along A and B (and the whole
        # one along A) share a transform: along B each is placed at its
        # whole-bin shift (commensurate lattices share a lot)
        groups = defaultdict(lambda: ([], [], []))
        info = {}
        for z in set(pieces) | set(mirror):
            g = z[0] * self.w1 + z[1] * self.w2
            nA_, keyA = self._class_key(g[A])
            tB = g[B] * PB * p
            mB = int(np.floor(tB + 0.5))
            keyB = round(float(tB - mB), 12)
            info[z] = (mB, complex(np.exp(2j * np.pi * _frac(g @ self.r0))))
            gk = (nA_, keyA, keyB)
            groups[gk][0].extend((z, i, j0, j1) for i, j0, j1 in pieces.get(z, ()))
            groups[gk][1].extend((z, i, j, sh) for i, j, sh in scale.get(z, ()))
            groups[gk][2].extend((z, i, j, sh) for i, j, sh in mirror.get(z, ()))
        m = self.margin
        jB = np.arange(-m, self.nB_out + m)
        for (nA_, keyA, keyB), (plist, slist, mlist) in groups.items():
            rows = sorted({q[1] for q in plist} | {q[1] for q in mlist})
            rix = {i: k for k, i in enumerate(rows)}
            layer = self._work_rows(len(rows))
            segs = defaultdict(list)      # row -> [(src line, a, b, target, c)]
            count = defaultdict(int)      # row -> pieces
            for z, i, j0, j1 in plist:
                mB, c = info[z]
                start = (self.kB0 + j0 - mB) % PB
                r = rix[i]
                count[r] += 1
                segs[r].extend((i - i0, a, b, t, c) for a, b, t in _wrapped(j0, j1, start, PB))
            for r in range(len(rows)):
                row, lst = layer[r], sorted(segs.get(r, ()), key=lambda q: q[3])
                if count.get(r, 0) == 1:  # the common case: one stretch (maybe wrapped), zeros around it
                    end = 0
                    for li, a, b, t, c in lst:
                        row[end:t] = 0
                        np.multiply(T[li, a:b], c, out=row[t : t + b - a])
                        end = t + b - a
                    row[end:] = 0
                    continue
                row.fill(0)
                for li, a, b, t, c in lst:   # stretches may overlap (aliases of one line that coincide)
                    row[t : t + b - a] += T[li, a:b] * c
            for z, i, j, sh in slist:
                mB, c = info[z]
                layer[rix[i], (self.kB0 + j - mB) % PB] -= (1.0 - sh) * c * T[i - i0, j]
            for z, i, j, sh in mlist:
                mB, c = info[z]
                layer[rix[i], (self.kB0 + j - mB) % PB] += sh * c * T[i - i0, j]
            Y = _fft.ifft(layer, axis=1, norm="forward")
            if m:      # positions -m .. -1 and P_B .. P_B + m - 1 are those of the period's other end
                full = self._work[: len(rows)]
                full[:, :m] = full[:, PB : PB + m]
                full[:, m + PB :] = full[:, m : 2 * m]
                Y = full
            Y = Y[:, : self.nB_out + 2 * m]
            if keyB != 0.0:
                Y *= _cis(-keyB * jB / PB, cdt)[None, :]
            idx = self.kA0 + np.asarray(rows) - nA_ + K
            if idx[0] < 0 or idx[-1] > 2 * K:
                raise AssertionError("folded bin outside the cell")   # the cell lies in [-K, K]
            yield keyA, idx, Y

    def _work_rows(self, n):
        """An (n, P_B) work array, reused between transforms (no fresh pages each time); not zeroed.

        A view of columns ``margin .. margin + P_B - 1`` of ``self._work``, whose other columns take the
        positions past the ends (`contributions`).
        """
        width = self.PB + 2 * self.margin
        if self._work is None or self._work.shape[0] < n or self._work.shape[1] != width:
            self._work = np.empty((max(n, 64), width), self.cdt)
        return self._work[:n, self.margin : self.margin + self.PB]

    # ---------------------------------------------------------------- samples
    def prepare_sample(self, *, r1, r2, lines: int, detectors: int) -> bool:
        """Arrange for `sample` to give the charge at ``origin + m r1 + n r2``; call before the first `add`.

        Applies (returns True) to complex64 coefficients, a lattice vector
        along axis A, the exact per-class pass (not the low-rank one), a
        band along B that a short interpolation filter holds
        (`interpolation_taps`) and lines whose filters stay within
        `margin` positions of the output grid; the buffers then keep
        `margin` positions past each end along B.
        """
        if self.cdt != np.complex64 or self.lowrank or self.buffers is not None or self.next_line:
            return False
        r1, r2 = np.asarray(r1, float), np.asarray(r2, float)
        aligned = aligned_vector(r1, r2)
        if aligned is None or _axis_aligned(aligned[0]) != self.A:
            return False
        vec_a, vec_b, a_is_r1 = aligned
        B = self.B
        band = 0.5 * (abs(self.w1[B]) + abs(self.w2[B])) * self.p      # cycles per pixel
        taps = interpolation_taps(band)
        if taps is None:
            return False
        nb = lines if a_is_r1 else detectors
        u = (self.r0[B] + np.arange(nb) * vec_b[B]) / self.p            # each line's position along B, pixels
        m = taps // 2 + 1
        first = np.floor(u) - (taps // 2 - 1)
        if m >= self.PB // 2 or first.min() < -m or first.max() + taps > self.nB_out + m:
            return False
        self.margin = m
        self._sample_plan = (aligned, u, band, taps, lines, detectors)
        return True

    def sample(self):
        """The charge ``(lines, detectors)`` that `prepare_sample` arranged, from the pass-2 buffers.

        Read at a lattice point the restored image is the charge (every alias
        moves by a reciprocal-lattice vector, whose phase there is that of
        ``r0``).  Along B the buffers are band-limited to the cell (``|f_B| <=
        (|w1_B| + |w2_B|) / 2``), well inside the pixels' Nyquist frequency, so
        an interpolation filter of a few taps moves them exactly (to
        `INTERPOLATION_TOL`) to each line; along A each class is the series
        ``Re sum_k' Z_k' exp(i 2 pi (k' - phi) t_A / P_A)``, summed at the
        detectors by a chirp-z with the line phases (`pushbroom.simulation._engine.sampling`).
        Call after the last `add` and before `result`.
        """
        if self._sample_plan is None:
            raise ValueError("sample() needs prepare_sample() before the first add()")
        if self.next_line != self.nA:
            raise ValueError(f"fed {self.next_line} of {self.nA} lines")
        if self.buffers is None:
            self._allocate()
        a_is_r1 = self._sample_plan[0][2]
        q = self.sample_lines(self.buffers, 0, self._sample_plan[1].size)
        return np.ascontiguousarray(q if a_is_r1 else q.T)

    def _first_taps(self, l0: int, l1: int) -> np.ndarray:
        """The buffer column of tap 0 of each line ``l0 .. l1-1`` along b of `sample` (int64)."""
        _, u, _, taps, _, _ = self._sample_plan
        return (np.floor(u[l0:l1]) - (taps // 2 - 1) + self.margin).astype(np.int64)

    def sample_columns(self, l0: int, l1: int) -> tuple[int, int]:
        """Buffer columns ``c0 .. c1-1`` that the lines ``l0 .. l1-1`` along b of `sample` read."""
        first = self._first_taps(l0, l1)
        return int(first.min()), int(first.max()) + self._sample_plan[3]

    def sample_lines(self, buffers, l0: int, l1: int, *, offset: int = 0) -> np.ndarray:
        """`sample`'s charge of the lines ``l0 .. l1-1`` along b: ``(l1 - l0, points along a)``.

        `buffers` (one per class) hold the buffer columns from `offset` on, at
        least `sample_columns` of those lines (a caller may pass just those).
        """
        (vec_a, vec_b, a_is_r1), u, band, taps, lines, detectors = self._sample_plan
        A, K, p, cdt = self.A, self.K, self.p, self.cdt
        na = detectors if a_is_r1 else lines
        u = u[l0:l1]
        first = self._first_taps(l0, l1) - offset                               # buffer column of tap 0
        weights = interpolation_weights(u - np.floor(u), band, taps).astype(self.rdt)
        PAp = self.PA * p
        kk = np.arange(2 * K + 1, dtype=np.float64) - K
        ma = np.arange(na)
        q = np.zeros((u.size, na), np.float64)
        for key, buf in buffers.items():
            G = interpolate_columns(buf, first, weights)                     # (lines along b, 2K + 1)
            multiply_line_phases(G, vec_b[A] / PAp, kk - key)
            Z = czt(G, axis=1, k0=-K, t0=self.r0[A], step=vec_a[A], period=PAp, n_out=na)
            if key != 0.0:
                Z *= _cis(-key * (self.r0[A] + ma * vec_a[A]) / PAp, cdt)[None, :]
            q += Z.real
        return q.astype(self.rdt)

    def result(self):
        """The restored image ``(H, W)`` (float32 for complex64 coefficients, float64 otherwise)."""
        if self.next_line != self.nA:
            raise ValueError(f"fed {self.next_line} of {self.nA} lines")
        if self.buffers is None:
            self._allocate()
        out = np.empty(self.out_shape, self.rdt)
        nh = self.PA // 2 + 1
        step = max(1, block_elements() // nh)
        for b0 in range(0, self.nB_out, step):
            b1 = min(self.nB_out, b0 + step)
            acc = self.rows(self.buffers, b0, b1, offset=-self.margin)
            if self.A == 0:
                out[b0:b1] = acc
            else:
                out[:, b0:b1] = acc.T
        self.buffers = self._work = None
        return out

    def rows(self, buffers, b0: int, b1: int, *, offset: int = 0):
        """Pass 2 for the output positions ``b0 .. b1-1`` along B: ``(b1 - b0, n_A_out)`` real.

        `buffers` hold those columns at ``b0 - offset .. b1 - offset - 1``
        (``offset`` lets a caller pass buffers of just these columns).
        """
        K, PA, cdt, rdt = self.K, self.PA, self.cdt, self.rdt
        nA_out = self.nA_out
        jA = np.arange(nA_out)
        # terms: (buffer, modulation along A or None, real part or imaginary part)
        terms = []
        if self.lowrank:
            terms = [(buf, b, True) for buf, b in zip(buffers, self.basis)]
        else:
            for key, buf in buffers.items():
                if key == 0.0:
                    terms.append((buf, None, True))
                else:
                    th = 2 * np.pi * key * jA / PA
                    terms.append((buf, np.cos(th).astype(rdt), True))
                    terms.append((buf, np.sin(th).astype(rdt), False))
        nh = PA // 2 + 1
        c0, c1 = b0 - offset, b1 - offset
        acc = None
        plain = None     # unmodulated real parts share one transform
        for buf, mod, real in terms:
            Zp, Zm = buf[K:, c0:c1], buf[K::-1, c0:c1]
            if real:     # Re sum_k' Z e^{i k' t} as an irfft: G_k = (Z_k + conj Z_-k) / 2
                half = 0.5 * (Zp + np.conj(Zm))
                dc = Zp[0]
            else:        # Im: the same of -i Z
                half = -0.5j * (Zp - np.conj(Zm))
                dc = -1j * Zp[0]
            if 2 * K == PA:   # the Nyquist bin of an even period is not doubled by irfft
                half[K] *= 2
            if mod is None and plain is not None:
                plain[:, : K + 1] += half.T
                plain[:, 0] += dc - half[0]
                continue
            G = np.zeros((b1 - b0, nh), cdt)
            G[:, : K + 1] = half.T
            G[:, 0] = dc
            if mod is None:
                plain = G
                continue
            r = sfft.irfft(G, n=PA, axis=1, norm="forward", overwrite_x=True, workers=workers())[:, :nA_out]
            r *= mod[None, :]
            acc = r if acc is None else np.add(acc, r, out=acc)
        if plain is not None:
            r = sfft.irfft(plain, n=PA, axis=1, norm="forward", overwrite_x=True, workers=workers())[:, :nA_out]
            acc = r if acc is None else np.add(acc, r, out=acc)
        return np.zeros((b1 - b0, nA_out), rdt) if acc is None else acc


def _wrapped(j0, j1, start, P):
    """Split entries ``j0 .. j1-1`` placed from index `start` modulo `P` into ``(a, b, target)`` runs."""
    out = []
    a, t = j0, start
    while a < j1:
        b = min(j1, a + P - t)
        out.append((a, b, t))
        a, t = b, 0
    return out


def _real_basis(phis, n, P, tol):
    """Real ``b_l(j)``, ``j < n``, and complex ``a[c, l]`` with ``exp(-i 2 pi phi_c j / P) ~ sum_l a[c, l] b_l(j)``.

    From the SVD of the real and imaginary parts of the set; singular values
    below ``tol`` times the largest are dropped.
    """
    th = 2 * np.pi * np.outer(phis, np.arange(n)) / P
    M = np.concatenate([np.cos(th), -np.sin(th)], axis=0)
    U, sv, Vt = np.linalg.svd(M, full_matrices=False)
    L = max(1, int(np.sum(sv > tol * sv[0])))
    J = len(phis)
    return (U[:J, :L] + 1j * U[J:, :L]) * sv[:L], Vt[:L]


def folded_grid_series(spec: HalfSpectrum, sensor: Sensor, *, origin, out_shape, method: str = "auto",
                       fold=None) -> np.ndarray:
    """On the pixel grid, the series with each component moved to its alias in the cell.

    ``sum_k S_k exp(i 2 pi w_k . r0) exp(i 2 pi w'_k . (r - r0))``, real part,
    with ``w'_k = theory.fold(sensor, w_k)`` (eq. (13), docs/theory.md sec. 6):
    the output of the augmented system without the guard filter, phases
    referred to the lattice origin ``r0``.

    Parameters
    ----------
    spec : HalfSpectrum
    sensor : Sensor
        Gives the lattice (its reciprocal vectors fold the frequencies).
    origin : array_like, shape (2,)
        ``r0``, length unit.
    out_shape : (int, int)
        ``(H, W)``: pixel centres ``(col p, row p)``, ``0 <= row < H``,
        ``0 <= col < W``.
    method : {"auto", "zones", "nufft"}
        ``"zones"``: `AliasFold`, exact for any lattice; ``"nufft"``:
        a type-1 NUFFT (as exact as its tolerance, `pushbroom.simulation._engine.nufft`);
        ``"auto"``: zones where the sub-bin modulations along the second
        axis are few (a lattice vector along an image axis), the NUFFT
        otherwise (a rotated array: there the expansion costs more than the
        NUFFT, measured).
    fold : callable, optional
        ``fold(sensor, wx, wy) -> (fx, fy)``, the alias of each frequency
        (default `theory.fold`, the parallelogram cell); any other fold
        (e.g. into the Voronoi cell) needs ``method="nufft"``.

    Returns
    -------
    (H, W) ndarray
        The real dtype of the coefficients (float32 for complex64).

    Raises
    ------
    ValueError
        If `method` is unknown, or a `fold` is given with another method.

    Notes
    -----
    See the module docstring for the zone method.  NUFFT path: ``nufft2d1``
    (``isign=+1``) from the folded frequencies (radians per pixel
    ``2 pi w' p``, inside ``(-pi, pi)`` because the cell lies in the input's
    Nyquist square) to the ``H x W`` output "modes", the centred mode range
    moved to ``0 .. H-1`` by a phase on each coefficient.  Both split a
    component on a cell edge between its own alias and its mirror's.  Read
    at the lattice points the result equals the charge.
    """
    S = spec.coeffs
    H, W = out_shape
    rdtype = _real_dtype(S.dtype)
    if method not in ("auto", "zones", "nufft"):
        raise ValueError(f"method must be 'auto', 'zones' or 'nufft', got {method!r}")
    if fold is not None and method != "nufft":
        raise ValueError(f"a fold function needs method='nufft', got method={method!r}")
    if S.size == 0:
        return np.zeros((H, W), rdtype)
    r0 = np.asarray(origin, dtype=float)
    if method == "nufft":
        return _folded_nufft(spec, sensor, r0, out_shape, fold=fold)
    fold = AliasFold(spec, sensor, origin=r0, out_shape=out_shape, dtype=S.dtype)
    if method == "auto" and fold.lowrank:
        return _folded_nufft(spec, sensor, r0, out_shape)
    step = max(1, block_elements() // max(1, fold.nB))
    for a0 in range(0, fold.nA, step):
        a1 = min(fold.nA, a0 + step)
        fold.add(np.ascontiguousarray(S[:, a0:a1].T) if fold.A == 0 else S[a0:a1])
    return fold.result()


def _folded_nufft(spec, sensor, r0, out_shape, fold=None):
    """A type-1 NUFFT from the folded frequencies; `fold` as in `folded_grid_series`."""
    fold = theory.fold if fold is None else fold
    S = spec.coeffs
    H, W = out_shape
    rdtype = _real_dtype(S.dtype)
    p = spec.pixel_size
    Py, Px = spec.period_shape
    wy, wx = spec.frequencies()
    ky = spec.ky0 + np.arange(S.shape[0])
    kx = spec.kx0 + np.arange(S.shape[1])
    ny, nx = S.shape
    M = ny * nx
    X = np.empty(M, np.float64)
    Y = np.empty(M, np.float64)
    c = np.empty(M, S.dtype)
    extra = []
    step = max(1, block_elements() // nx)
    for a0 in range(0, ny, step):
        a1 = min(ny, a0 + step)
        gx, gy = np.broadcast_arrays(wx[None, :], wy[a0:a1, None])
        fx, fy = fold(sensor, gx, gy)
        # the mirror -w folds to -(w's alias) except on a cell edge, where
        # both go to the same edge: there the two halves of the real
        # component (from k and from -k) land on different aliases
        mx, my = fold(sensor, -gx, -gy)
        edge = (fx != -mx) | (fy != -my)
        coef = S[a0:a1]
        if edge.any():
            share = _index_share(ky[a0:a1], kx, Py, Px)
            coef = np.where(edge, coef * share.astype(rdtype), coef)
            ia, ib = np.nonzero(edge)
            ex, ey = -mx[ia, ib], -my[ia, ib]
            bx, by = gx[ia, ib], gy[ia, ib]
            ce = S[a0:a1][ia, ib] * (1.0 - share[ia, ib]).astype(rdtype)
            phe = (bx - ex) * r0[0] + (by - ey) * r0[1] + (W // 2) * ex * p + (H // 2) * ey * p
            extra.append((ex, ey, ce * _cis(phe, np.complex128)))
        ph = (gx - fx) * r0[0] + (gy - fy) * r0[1] + (W // 2) * fx * p + (H // 2) * fy * p
        sl = slice(a0 * nx, a1 * nx)
        c[sl] = (coef * _cis(ph, S.dtype)).ravel()
        X[sl] = (p * fx).ravel()          # cycles per pixel
        Y[sl] = (p * fy).ravel()
    if extra:
        X = np.concatenate([X] + [p * e[0] for e in extra])
        Y = np.concatenate([Y] + [p * e[1] for e in extra])
        c = np.concatenate([c] + [e[2].astype(S.dtype) for e in extra])
    f = _nufft.type1(c, Y, X, (H, W))
    del X, Y, c
    return np.ascontiguousarray(f.real, dtype=rdtype)


