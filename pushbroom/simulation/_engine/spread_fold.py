"""The guard-off restored image of a rotated array, by zone-wise separable spreading.

`pushbroom.simulation._engine.folding.AliasFold` moves every zone of the half plane (one alias
order ``(p, q)``, one reciprocal-lattice shift ``g``) to the cell exactly, with
one class of sub-bin modulation per zone.  For a rotated array every zone
has its own sub-bin shift along both axes, and the classes are many.  This
module evaluates the same series

    R(r) = Re sum_k c_k exp(i 2 pi w_k . r0) exp(i 2 pi w'_k . (r - r0))

(docs/theory.md sec. 6) as a non-uniform inverse DFT whose points are the
folded frequencies ``w'_k``, with the one structure that general NUFFT codes
cannot use: inside a zone the folded frequencies are a *uniform* grid (the
input's bins) shifted by one sub-bin offset.  Each zone is spread onto a grid
of the cell ``sigma`` times finer than the bins (its period at least twice the
outputs: ``sigma = 2`` periodic, 1 reflect), with the "exponential of
semicircle" kernel

    phi(z) = exp(beta (sqrt(1 - (2 z / w)^2) - 1)),  |z| < w / 2,

separably: along B within each line, then along A across lines.  Because the
points of a zone are uniformly spaced, a block of ``b`` of them always has the
same weight matrix (up to a shift of ``sigma b`` fine bins), so the spreading is a
few large matrix products (BLAS) and overlap-adds, not a loop over points.
When every zone moves by whole bins along A (a lattice vector along A whose
pitch divides the period) the lines are placed on their fine rows instead,
with no kernel along A and nothing to divide out there.
Only the cell's part of the fine grid is stored; a pruned inverse FFT along
B, a real one along A and a division by the kernel's Fourier transform give
``R`` on the input grid (outputs centred, so that the kernel's transform is
used only where it is large).

Accuracy: the kernel width ``w`` and ``beta`` follow the usual rules for the
exponential-of-semicircle kernel at tolerance ``eps`` and oversampling
``s = M / n_out`` (``w = ceil(-ln eps / (pi sqrt(1 - 1/s)))``,
``beta = 0.97 pi (1 - 1/(2 s)) w``).  With
``eps = 1e-7`` (w = 8) the complex64 result is within float32 rounding of the
exact one (measured 1e-7 to 3e-7 relative RMS); complex128 reaches 2e-12 at
``eps = 1e-12``.  `pushbroom.simulation._engine.guard_off` uses it for complex64 (float32
images); float64 keeps a type-1 NUFFT at 1e-12.
"""

from __future__ import annotations

import cmath
import math
from collections import defaultdict

import numpy as np
import scipy.fft as sfft

from pushbroom.simulation._engine import fft as _fft
from pushbroom.simulation._engine.folding import AliasFold
from pushbroom.simulation._engine.sampling import aligned_vector, charge_rows, czt
from pushbroom.simulation._engine.spectrum import _axis_aligned, _cis, _frac
from pushbroom.simulation._engine.resources import workers

__all__ = ["SpreadFold"]

#: Spreading tolerance for complex64 coefficients: the kernel's relative
#: error, below the float32 rounding of the result (~1e-7 relative RMS).
SPREAD_EPS = 1e-7

#: Oversampling of the fine grid against the output: its period M is at least
#: this many times the outputs along the axis (M = sigma P for the smallest
#: whole sigma, P the period in bins: sigma = 2 periodic, 1 reflect, whose
#: outputs fill half the period).  The kernel's transform then falls to 36% of
#: its peak at the output's edge (to 0.4% at 5/4): dividing by it multiplies
#: the rounding of the fine grid, so 5/4 would leave complex64 at 9e-5
#: relative RMS (2.6e-7 with 2) and complex128 at 3e-10.
OVERSAMPLING = 2

#: Points per block of the spreading products (along B and along A): larger
#: blocks mean fewer, larger products with more zeros.
_BLOCK_B = 16
_BLOCK_A = 8

#: Spacing of the table of the kernel's transform read at arbitrary points
#: (`_FineAxis.transform_at`), cycles per fine bin: the transform varies on a
#: scale of about 1 / (pi w), so linear interpolation errs by ~1e-9.
_TABLE_STEP = 1e-5

#: Block weight matrices kept per fine axis (`_FineAxis.block_matrix`): one
#: per zone's sub-bin fraction, a few hundred at most on a 4096^2 frame.
_MATRIX_CACHE = 4096

#: Lines per spreading chunk: a zone's lines are spread in chunks whose
#: bounding box along B is tight (a zone's edges are slanted).
_CHUNK_LINES = 48


class _FineAxis:
    """The oversampled grid along one axis: kernel, stored range, output map.

    `exact`: every point lands on a fine bin (zones that move by whole bins along this axis), so
    there is no kernel: points are placed, not spread, and nothing is divided out.
    """

    def __init__(self, period: int, K: int, n_out: int, eps: float, *, exact: bool = False):
        self.exact = bool(exact)
        self.sigma = max(1, -(-OVERSAMPLING * n_out // period))    # fine bins per bin
        self.M = period * self.sigma
        s = self.M / n_out                                           # >= OVERSAMPLING
        self.w = 0 if exact else int(math.ceil(-math.log(eps) / (math.pi * math.sqrt(1.0 - 1.0 / s))))
        self.beta = 0.97 * math.pi * (1.0 - 1.0 / (2.0 * s)) * self.w
        s = self.sigma
        # folded positions lie in [-K, K] bins: fine indices -h .. h (lo .. lo + n - 1)
        self.h = int(math.ceil(K * s + self.w / 2.0))
        self.lo, self.n = -self.h, 2 * self.h + 1
        # outputs t = 0 .. n_out - 1 are evaluated at t' = t - shift (centred)
        self.shift = n_out // 2
        self.deconv = self._ft_uniform(-self.shift / self.M, 1.0 / self.M, n_out)
        # room past the cell for the zero tails of the last spreading blocks
        self.slack = 3 * self.sigma * max(_BLOCK_A, _BLOCK_B) + self.w + 2
        self._matrices = {}

    def transform_at(self, nu):
        """The kernel's transform at any `nu` (cycles per fine bin): linear interpolation in a table
        of spacing `_TABLE_STEP` (error below 1e-8 of the peak); 1 on an exact axis."""
        nu = np.asarray(nu, dtype=np.float64)
        if self.exact:
            return np.ones(nu.shape)
        lo, hi = float(nu.min(initial=0.0)), float(nu.max(initial=0.0))
        i0, i1 = math.floor(lo / _TABLE_STEP) - 1, math.ceil(hi / _TABLE_STEP) + 2
        grid = np.arange(i0, i1) * _TABLE_STEP
        return np.interp(nu, grid, self._ft_uniform(i0 * _TABLE_STEP, _TABLE_STEP, i1 - i0))

    def phi(self, z):
        z = np.asarray(z, dtype=np.float64)
        x = 2.0 * z / self.w
        inside = np.abs(x) < 1.0
        return np.where(inside, np.exp(self.beta * (np.sqrt(np.clip(1.0 - x * x, 0.0, None)) - 1.0)), 0.0)

    def _nodes(self):
        """Gauss-Legendre nodes ``z`` on ``[0, w/2]`` and the weights ``phi(z) dz`` of `_ft`."""
        x, wt = np.polynomial.legendre.leggauss(2 * self.w + 40)
        z = 0.25 * self.w * (x + 1.0)
        return z, self.phi(z) * wt * (0.25 * self.w)

    def _ft(self, nu):
        """``int phi(z) exp(i 2 pi z nu) dz`` (real, even) by Gauss-Legendre quadrature."""
        z, f = self._nodes()
        return 2.0 * (np.cos(2 * np.pi * np.outer(nu, z)) @ f)

    def _ft_uniform(self, nu0: float, dnu: float, n: int):
        """`_ft` at ``nu0 + i dnu``, ``i < n``, by angle addition: ``i = b T + t`` gives
        ``cos(a_b + c_t) = cos a_b cos c_t - sin a_b sin c_t``, so two small products replace
        ``n`` cosines per node (the same quadrature, to float64 rounding); 1 on an exact axis."""
        if self.exact:
            return np.ones(n)
        z, f = self._nodes()
        T = max(1, math.isqrt(max(n, 1)))
        nb = -(-n // T)
        a = 2 * np.pi * np.outer(nu0 + np.arange(nb) * (T * dnu), z)      # (blocks, nodes)
        c = 2 * np.pi * np.outer(np.arange(T) * dnu, z)                  # (T, nodes)
        out = (np.cos(a) * f) @ np.cos(c).T - (np.sin(a) * f) @ np.sin(c).T
        return 2.0 * out.reshape(-1)[:n]

    def span(self, n: int, b: int) -> int:
        """Fine bins that `_spread_rows` writes for `n` points in blocks of `b` (block tails included)."""
        step = self.sigma * b
        nf = int(math.ceil(self.sigma * (b - 1) + self.w)) + 1
        return (-(-n // b) + -(-nf // step)) * step

    def block_matrix(self, u0: float, b: int, dtype=np.float64):
        """Weights of a block of `b` uniform points ``u = u0 + sigma s``, ``s < b``.

        Returns ``(f0, ST)``: ``ST[f, s]`` (in `dtype`, contiguous, read-only)
        is the weight of point ``s`` on fine index ``f0 + f``.  The next block
        (``u0 + sigma b``) has the same weights shifted by ``step = sigma b``
        fine indices (an integer).  The weights depend on the fraction of
        `u0` only, so a zone's chunks (whose `u0` differ by whole fine bins)
        share one matrix from a small cache; fractions within 1e-13 share it
        (the kernel then moves by less than 1e-11 of its peak).
        """
        w = self.w
        whole = math.floor(u0)
        frac = u0 - whole
        key = (round(frac, 13), b, np.dtype(dtype).str)
        hit = self._matrices.get(key)
        if hit is None:
            f0 = int(math.floor(frac - w / 2.0)) + 1
            nf = int(math.floor(frac + self.sigma * (b - 1) + w / 2.0)) - f0 + 1
            z = f0 + np.arange(nf)[:, None] - (frac + self.sigma * np.arange(b))[None, :]
            ST = np.ascontiguousarray(self.phi(z), dtype=dtype)
            ST.setflags(write=False)
            if len(self._matrices) >= _MATRIX_CACHE:
                self._matrices.clear()
            hit = self._matrices[key] = (f0, ST)
        return int(whole) + hit[0], hit[1]


def _spread_rows(dst, row0: int, src, fine: _FineAxis, u0: float, b: int):
    """Add the points ``src[s]`` (rows, real) at fine positions ``u0 + sigma s`` into ``dst``.

    ``dst[f - row0]`` is fine index ``f``; `dst` has room for the trailing
    zero rows of the last block.  In blocks of `b` points: one batched
    product with the block's weight matrix (the same for every block), then
    an overlap-add of the blocks, which lie ``step = sigma b`` rows apart.
    """
    n = src.shape[0]
    nblk = -(-n // b)
    if nblk * b != n:
        src = np.concatenate([src, np.zeros((nblk * b - n,) + src.shape[1:], src.dtype)])
    f0, ST = fine.block_matrix(u0, b, src.dtype)
    step = fine.sigma * b
    nf = ST.shape[0]
    tail = src.shape[1:]
    R = (ST @ src.reshape(nblk, b, -1)).reshape((nblk, nf) + tail)
    start = f0 - row0
    if start < 0 or start + (nblk + -(-nf // step)) * step > dst.shape[0]:
        raise AssertionError("folded bin outside the cell")   # the cell lies in [-K, K]
    for d in range(-(-nf // step)):
        part = R[:, d * step : (d + 1) * step]
        pw = part.shape[1]
        view = dst[start + d * step : start + (d + nblk) * step].reshape((nblk, step) + tail)
        view[:, :pw] += part


#: Blocks of the cell grid's rows in `SpreadFold.sample`, one NUFFT each
#: (the NUFFT's own grid is about 3.5x its block).
_SAMPLE_BLOCKS = 2


class SpreadFold(AliasFold):
    """`AliasFold`'s zones, spread onto an oversampled cell grid (complex64; see the module docstring).

    Same parameters and use as `AliasFold` (`add` consecutive blocks of
    lines, then `result`).
    """

    def __init__(self, layout, sensor, *, origin, out_shape, dtype, axis=None, eps: float = SPREAD_EPS):
        super().__init__(layout, sensor, origin=origin, out_shape=out_shape, dtype=dtype, axis=axis)
        B = self.B
        extB = 0.5 * (abs(self.w1[B]) + abs(self.w2[B]))
        KB = int(math.ceil(extB * self.PB * self.p)) + 1
        # with a lattice vector along A whose fold orders move by whole bins along A (its pitch
        # divides the period), every zone lands on the fine bins along A: placed, not spread
        AliasFold._setup_classes(self)
        exact_A = self.keys == [0.0]
        self._setup_classes()
        self.fa = _FineAxis(self.PA, self.K, self.nA_out, eps, exact=exact_A)
        self.fb = _FineAxis(self.PB, KB, self.nB_out, eps)
        self.F = None
        # centring phases exp(i 2 pi k shift / P), exact from integer arithmetic
        kA = self.kA0 + np.arange(self.nA)
        kB = self.kB0 + np.arange(self.nB)
        self._rowvec = _cis(np.mod(kA * self.fa.shift, self.PA) / self.PA, self.cdt)
        self._colvec = _cis(np.mod(kB * self.fb.shift, self.PB) / self.PB, self.cdt)

    def _setup_classes(self):      # no classes: every zone is spread
        self.keys, self.lowrank, self.buffers = [], False, None

    # ---------------------------------------------------------------- spreading
    def add(self, T):
        """Feed the next block of lines (as `AliasFold.add`): spread its zones onto the cell grid."""
        T, i0 = self._take(T)
        if T.shape[0] == 0:
            return
        if self.F is None:      # the cell's fine grid, with room for the block tails
            self.F = np.zeros((self.fa.n + self.fa.slack, self.fb.n + self.fb.slack), self.cdt)
        pieces, scale, mirror = self._plan(np.arange(i0, i0 + T.shape[0]))
        for z in set(pieces) | set(mirror):
            rows = defaultdict(lambda: ([], []))     # line -> (pieces, point corrections)
            for i, j0, j1 in pieces.get(z, ()):
                rows[i][0].append((j0, j1))
            for i, j, sh in scale.get(z, ()):
                rows[i][1].append((j, sh - 1.0))
            for i, j, sh in mirror.get(z, ()):
                rows[i][1].append((j, sh))
            chunk = []
            for i in sorted(rows):
                if chunk and i - chunk[0] >= _CHUNK_LINES:
                    self._spread_chunk(T, i0, z, chunk, rows)
                    chunk = []
                chunk.append(i)
            if chunk:
                self._spread_chunk(T, i0, z, chunk, rows)

    def _spread_chunk(self, T, i0, z, lines, rows):
        cdt = self.cdt
        ilo, ihi = lines[0], lines[-1] + 1
        js = [j for i in lines for a, b in rows[i][0] for j in (a, b - 1)]
        js += [j for i in lines for j, _ in rows[i][1]]
        jlo, jhi = min(js), max(js) + 1
        L = np.zeros((ihi - ilo, jhi - jlo), cdt)
        for i in lines:
            pcs, pts = rows[i]
            src, dst = T[i - i0], L[i - ilo]
            for a, b in pcs:
                dst[a - jlo : b - jlo] = src[a:b]
            for j, s in pts:           # cell-edge entries: own share minus one, or the mirror's share
                dst[j - jlo] += s * src[j]
        g = z[0] * self.w1 + z[1] * self.w2
        tA = g[self.A] * self.PA * self.p
        tB = g[self.B] * self.PB * self.p
        # the zone's phase exp(i 2 pi g.r0) and the centring phase of its shift
        c = cmath.exp(2j * math.pi * float(_frac(g @ self.r0 - tA * self.fa.shift / self.PA
                                                 - tB * self.fb.shift / self.PB)))
        L *= self._rowvec[ilo:ihi, None]
        L *= (self._colvec[jlo:jhi] * c).astype(cdt)[None, :]
        fb, fa = self.fb, self.fa
        # along B: entries j at fine positions sigma (k_B - t_B); the lines'
        # real and imaginary parts are the columns of one real product
        nl, nj = L.shape
        uB = fb.sigma * (self.kB0 + jlo - tB)
        fB0 = int(math.floor(uB - fb.w / 2.0)) + 1
        nfb = fb.span(nj, _BLOCK_B)
        tmpT = np.zeros((nfb, nl), cdt)
        _spread_rows(tmpT.view(self.rdt), fB0, np.ascontiguousarray(L.T).view(self.rdt), fb, uB, _BLOCK_B)
        del L
        # along A: lines i at fine positions sigma (k_A - t_A), into the cell grid
        cb = fB0 - fb.lo
        if cb < 0 or cb + nfb > self.F.shape[1]:
            raise AssertionError("folded bin outside the cell")   # the cell lies in [-K, K]
        if fa.exact:       # whole fine bins along A: each line added at its row
            uA = fa.sigma * (self.kA0 + ilo - tA)
            r0 = int(round(uA)) - fa.lo
            if abs(uA - round(uA)) > 1e-6 or r0 < 0 or r0 + fa.sigma * (nl - 1) >= self.F.shape[0]:
                raise AssertionError("folded bin outside the cell")
            self.F[r0 : r0 + fa.sigma * (nl - 1) + 1 : fa.sigma, cb : cb + nfb] += tmpT.T
            return
        tmp = np.ascontiguousarray(tmpT.T).view(self.rdt)
        del tmpT
        _spread_rows(self.F[:, cb : cb + nfb].view(self.rdt), fa.lo, tmp, fa,
                     fa.sigma * (self.kA0 + ilo - tA), _BLOCK_A)

    # ---------------------------------------------------------------- samples
    @property
    def wraps(self) -> bool:
        """Whether the cell's fine grid wraps around its period (small frames): then `sample` does not apply."""
        return not (2 * self.fa.h < self.fa.M and 2 * self.fb.h < self.fb.M)

    def sample(self, *, r1, r2, lines: int, detectors: int):
        """The series at the lattice points ``origin + m r1 + n r2`` (the charge), from the cell grid.

        Read at a lattice point the restored image is the charge (every alias
        moves by a reciprocal-lattice vector, whose phase there is that of
        ``r0``).  The cell grid holds its spectrum convolved with the kernel:
        the series of the grid at the points' centred positions, divided by
        the kernel's transform there.  With a lattice vector along axis A (an
        array along an image axis) the series is two chirp-z passes, as the
        charge from the image's transform (`pushbroom.simulation._engine.sampling.czt`: along B
        to the lines, along A to the detectors); otherwise a type-2 NUFFT on
        the grid (in `_SAMPLE_BLOCKS` contiguous blocks of its rows).  Call
        after the last `add` and before `result`.
        """
        from pushbroom.simulation._engine import nufft as _nufft

        fa, fb, p = self.fa, self.fb, self.p
        if self.next_line != self.nA:
            raise ValueError(f"fed {self.next_line} of {self.nA} lines")
        F = self.F if self.F is not None else np.zeros((fa.n, fb.n), self.cdt)
        # outputs along A are at t' = t - shift (t in pixels): the origin moves by the shifts
        sx, sy = (fa.shift, fb.shift) if self.A == 0 else (fb.shift, fa.shift)
        m = np.arange(detectors)
        n = np.arange(lines)[:, None]
        tx = ((self.r0[0] + m * r1[0] + n * r2[0]) / p - sx).ravel()     # centred positions, pixels
        ty = ((self.r0[1] + m * r1[1] + n * r2[1]) / p - sy).ravel()
        tA, tB = (tx, ty) if self.A == 0 else (ty, tx)
        cA, cB = tA / fa.M, tB / fb.M                                    # cycles of the fine periods
        nrows, ncols = F.shape
        aligned = aligned_vector(np.asarray(r1, float), np.asarray(r2, float))
        if aligned is not None and _axis_aligned(aligned[0]) == self.A:
            q = self._sample_aligned(F, aligned, lines, detectors).ravel()
        else:
            # F's rows (fine bins along A) in a few contiguous blocks, one NUFFT each: the
            # grid of a block is a few times its size (the cell grid is about the input's)
            rows = -(-nrows // _SAMPLE_BLOCKS)
            q = np.zeros(tx.size, np.float64)
            for i0 in range(0, nrows, rows):
                blk = F[i0 : i0 + rows]
                c = _nufft.type2(blk, cA, cB)
                c *= _cis((fa.lo + i0 + blk.shape[0] // 2) * cA + (fb.lo + ncols // 2) * cB, c.dtype)
                q += c.real
        q /= fa.transform_at(cA) * fb.transform_at(cB)
        q = q.reshape(lines, detectors)
        return q.astype(self.rdt)

    def _sample_aligned(self, F, aligned, lines: int, detectors: int):
        """`sample`'s series of the grid `F` when the lattice vector ``aligned[0]`` lies along A: ``(lines,
        detectors)`` float64, before the kernel's division."""
        vec_a, vec_b, a_is_r1 = aligned
        fa, fb, p, A, B = self.fa, self.fb, self.p, self.A, self.B
        na, nb = (detectors, lines) if a_is_r1 else (lines, detectors)
        # the grid's bins along each axis, in the length unit: period M p, the origin moved by the shift
        origin, periods = np.empty(2), np.empty(2)
        origin[A], origin[B] = self.r0[A] - fa.shift * p, self.r0[B] - fb.shift * p
        periods[A], periods[B] = fa.M * p, fb.M * p
        G = np.empty((nb, F.shape[0]), self.cdt)             # points along b x fine bins along A
        czt(F, axis=1, k0=fb.lo, t0=origin[B], step=vec_b[B], period=periods[B], n_out=nb, out=G.T)
        return charge_rows(G, aligned=aligned, A=A, k0=fa.lo, origin=origin, periods=periods, n_out=na,
                           rdtype=np.float64)

    # ---------------------------------------------------------------- transforms
    def result(self):
        """The restored image ``(H, W)``."""
        if self.next_line != self.nA:
            raise ValueError(f"fed {self.next_line} of {self.nA} lines")
        fa, fb, cdt = self.fa, self.fb, self.cdt
        F = self.F if self.F is not None else np.zeros((fa.n + fa.slack, fb.n + fb.slack), cdt)
        self.F = self._work = None
        if np.any(F[fa.n :]) or np.any(F[:, fb.n :]):
            raise AssertionError("folded bin outside the cell")   # the cell lies in [-K, K]
        if 2 * fa.h < fa.M and 2 * fb.h < fb.M:
            return self._hermitian_result(F)
        return self._wrapped_result(F[: fa.n, : fb.n])

    def _hermitian_result(self, F):
        """The transforms of the Hermitian part of F (no fine bin wraps): half the rows along B.

        ``Re sum F e = sum G e`` with ``G(f) = (F(f) + conj F(-f)) / 2``; the
        rows ``f_A = 0 .. h`` of G go through the inverse FFT along B, and
        the real inverse FFT along A supplies the negative ones.
        """
        fa, fb, cdt = self.fa, self.fb, self.cdt
        ha, hb, MB, MA = fa.h, fb.h, fb.M, fa.M
        invB = (0.5 / fb.deconv).astype(self.rdt)         # the 1/2 of G
        sh, nB_out = fb.shift, self.nB_out
        Yt = np.empty((nB_out, ha + 1), cdt)
        step = max(1, (1 << 21) // MB)
        for a0 in range(0, ha + 1, step):
            a1 = min(ha + 1, a0 + step)
            up = F[ha + a0 : ha + a1]                      # rows f_A = a0 .. a1-1
            down = F[ha - a1 + 1 : ha - a0 + 1][::-1]      # rows -f_A
            buf = np.zeros((a1 - a0, MB), cdt)
            np.add(up[:, hb : 2 * hb + 1], np.conj(down[:, hb::-1]), out=buf[:, : hb + 1])
            np.add(up[:, :hb], np.conj(down[:, 2 * hb : hb : -1]), out=buf[:, MB - hb :])
            buf = _fft.ifft(buf, axis=1, norm="forward")
            buf[:, MB - sh :] *= invB[None, :sh]
            buf[:, : nB_out - sh] *= invB[None, sh:]
            Yt[:sh, a0:a1] = buf[:, MB - sh :].T
            Yt[sh:, a0:a1] = buf[:, : nB_out - sh].T
        del F, buf
        out = np.empty(self.out_shape, self.rdt)
        nh = MA // 2 + 1
        invA = (1.0 / fa.deconv).astype(self.rdt)
        sh = fa.shift
        step = max(1, (1 << 21) // MA)
        for b0 in range(0, nB_out, step):
            b1 = min(nB_out, b0 + step)
            G = np.zeros((b1 - b0, nh), cdt)
            G[:, : ha + 1] = Yt[b0:b1]
            r = sfft.irfft(G, n=MA, axis=1, norm="forward", overwrite_x=True, workers=workers())
            self._store(out, b0, b1, r, invA)
        return out

    def _store(self, out, b0, b1, r, invA):
        """Output columns ``b0 .. b1-1`` along B from the centred real transform `r`, / phi-hat."""
        M, sh, nA_out = self.fa.M, self.fa.shift, self.nA_out
        if self.A == 0:
            blk = out[b0:b1]
            np.multiply(r[:, M - sh :], invA[None, :sh], out=blk[:, :sh])
            np.multiply(r[:, : nA_out - sh], invA[None, sh:], out=blk[:, sh:])
        else:
            out[:sh, b0:b1] = (r[:, M - sh :] * invA[None, :sh]).T
            out[sh:, b0:b1] = (r[:, : nA_out - sh] * invA[None, sh:]).T

    def _wrapped_result(self, F):
        """The transforms when fine bins wrap modulo the fine period (small frames)."""
        fa, fb, cdt = self.fa, self.fb, self.cdt
        # along B: each fine line (its bins folded modulo the fine period) to
        # the output positions (centred), / phi-hat; kept transposed for A
        Yt = np.empty((self.nB_out, fa.n), cdt)
        invB = (1.0 / fb.deconv).astype(self.rdt)
        sh, nB_out = fb.shift, self.nB_out
        runs = _periodic_runs(fb.lo, fb.n, fb.M)
        step = max(1, (1 << 21) // fb.M)
        for a0 in range(0, fa.n, step):
            a1 = min(fa.n, a0 + step)
            buf = np.zeros((a1 - a0, fb.M), cdt)
            for t, c0, c1 in runs:
                buf[:, t : t + c1 - c0] += F[a0:a1, c0:c1]
            buf = _fft.ifft(buf, axis=1, norm="forward")
            buf[:, fb.M - sh :] *= invB[None, :sh]
            buf[:, : nB_out - sh] *= invB[None, sh:]
            Yt[:sh, a0:a1] = buf[:, fb.M - sh :].T
            Yt[sh:, a0:a1] = buf[:, : nB_out - sh].T
        del F
        # along A: Re of the inverse DFT as an irfft of the Hermitian part
        # G_k = (Z_k + conj Z_-k) / 2 (Z: the bins folded modulo the fine
        # period), then / phi-hat
        out = np.empty(self.out_shape, self.rdt)
        M = fa.M
        nh = M // 2 + 1
        invA = (1.0 / fa.deconv).astype(self.rdt)
        sh = fa.shift
        runs = _periodic_runs(fa.lo, fa.n, M)
        step = max(1, (1 << 21) // M)
        for b0 in range(0, self.nB_out, step):
            b1 = min(self.nB_out, b0 + step)
            Yb = Yt[b0:b1]
            Z = np.zeros((b1 - b0, M), cdt)
            for t, c0, c1 in runs:
                Z[:, t : t + c1 - c0] += Yb[:, c0:c1]
            G = np.empty((b1 - b0, nh), cdt)
            G[:, 0] = Z[:, 0].real
            np.add(Z[:, 1:nh], np.conj(Z[:, M - 1 : M - nh : -1]), out=G[:, 1:])
            G[:, 1:] *= 0.5
            del Z
            r = sfft.irfft(G, n=M, axis=1, norm="forward", overwrite_x=True, workers=workers())
            self._store(out, b0, b1, r, invA)
        return out


def _periodic_runs(lo: int, n: int, M: int):
    """Fine indices ``lo .. lo + n - 1`` modulo `M` as runs ``(target, c0, c1)`` of region columns."""
    runs, c0 = [], 0
    while c0 < n:
        t = (lo + c0) % M
        c1 = min(n, c0 + M - t)
        runs.append((t, c0, c1))
        c0 = c1
    return runs
