"""Evaluation of a half-plane series exactly at the pushbroom sampling lattice.

Part of the spectral machinery of the exact simulator (the stable contract
is stated in `pushbroom.simulation._engine.fourier`).  This module holds:

- :func:`sample_series`: the real series of a `HalfSpectrum` at the lattice
  points ``r_mn = r0 + m r1 + n r2`` of eq. (1), by two separable chirp-z
  passes when a lattice vector lies along an image axis, else by a NUFFT
  of type 2 (`pushbroom.simulation._engine.nufft`);
- :func:`czt`: the batched Bluestein chirp-z transform underneath (one FFT
  of length ``|P|`` when the points divide the period evenly);
- :class:`StreamedSampler`: the NUFFT path for a spectrum that arrives in
  blocks of columns.
"""

from __future__ import annotations

import functools

import numpy as np
import scipy.fft as sfft

from pushbroom.simulation._engine import fft as _fft
from pushbroom.simulation._engine import nufft as _nufft
from pushbroom.simulation._engine.spectrum import (
    HalfSpectrum,
    _axis_aligned,
    _cis,
    _frac,
    _real_dtype,
    _wrap_rows,
)
from pushbroom.simulation._engine.resources import block_elements, workers

__all__ = ["czt", "czt_chirps", "czt_work", "czt_finish", "aligned_vector", "charge_rows", "multiply_line_phases",
           "sample_series", "StreamedSampler"]



# ---------------------------------------------------------------------------- chirp-z

def czt(f, *, axis: int, k0: int, t0: float, step: float, period: float, n_out: int, out=None):
    """Batched Bluestein chirp-z: a 1-D band-limited series at uniformly spaced points.

    ``g[n] = sum_j f[j] exp(i 2 pi (k0 + j) (t0 + n step) / period)`` for
    ``n = 0 .. n_out-1`` along `axis`, for every index of the other axis.

    Parameters
    ----------
    f : (K, B) or (B, K) ndarray of complex64 or complex128
        Coefficients along `axis` (0 or 1); the dtype is kept.
    axis : {0, 1}
    k0 : int
        Frequency index of ``f[0]``.
    t0, step, period : float
        First point, spacing and period, one length unit (any real step).
    n_out : int
        Number of output points.
    out : ndarray, optional
        Where to write the result (its shape, any strides: a transposed view
        makes the output chirp write the transpose).

    Returns
    -------
    ndarray
        Same dtype as `f`, with `n_out` points along `axis` (`out` if given).

    Notes
    -----
    ``j n = (j^2 + n^2 - (n - j)^2) / 2`` turns the sum into a convolution
    with the chirp ``exp(-i pi beta l^2)``, ``beta = step / period``, done by
    FFTs of length ``next_fast_len(K + n_out - 1)``.  Chirp phases are reduced
    modulo one cycle in float64 before ``exp``.  When ``period / step`` is an
    integer ``P`` (the points divide the period evenly) the modes are folded
    modulo ``|P|`` and one FFT of that length does it.

    Examples
    --------
    >>> f = np.array([[1.0], [0.5j]])
    >>> g = czt(f, axis=0, k0=0, t0=0.0, step=0.25, period=1.0, n_out=3)
    >>> np.allclose(g[:, 0], [1 + 0.5j, 1 - 0.5, 1 - 0.5j])
    True
    """
    f = np.asarray(f)
    cdtype = f.dtype
    K = f.shape[axis]
    beta = step / period
    P = _folded_length(K, n_out, period, step)
    if P is not None:
        g = _czt_commensurate(f, axis=axis, k0=k0, t0=t0, period=period, P=P, n_out=n_out)
        if out is None:
            return g
        out[...] = g
        return out
    L, pre, post, Hf = _chirps(K, n_out, int(k0), float(t0), float(beta), float(period), np.dtype(cdtype))
    if axis == 1:      # along the contiguous axis: the transforms run on rows
        f2 = f.reshape(-1, K)
        if out is None:
            out = np.empty((f2.shape[0], n_out), cdtype)
        step_b = max(1, block_elements() // L)
        for b0 in range(0, f2.shape[0], step_b):
            b1 = min(f2.shape[0], b0 + step_b)
            a = czt_work((b1 - b0, L), K, axis=1, dtype=cdtype)
            np.multiply(f2[b0:b1], pre.T, out=a[:, :K])
            czt_finish(a, axis=1, Hf=Hf, post=post, out=out[b0:b1])
        return out
    B = f.shape[1] if f.ndim > 1 else 1
    f2 = f.reshape(K, B)
    o2 = np.empty((n_out, B), cdtype) if out is None else (out if out.ndim == 2 else out.reshape(n_out, B))
    step_b = max(1, block_elements() // L)
    for b0 in range(0, B, step_b):
        b1 = min(B, b0 + step_b)
        a = czt_work((L, b1 - b0), K, axis=0, dtype=cdtype)
        np.multiply(f2[:, b0:b1], pre, out=a[:K])
        czt_finish(a, axis=0, Hf=Hf, post=post, out=o2[:, b0:b1])
    return o2.reshape((n_out,) + f.shape[1:]) if out is None else out


def _points_per_period(period: float, step: float):
    """``period / step`` when it is a whole number of points (of either sign, not 0), else None."""
    Pb = period / step
    if abs(Pb - round(Pb)) <= 1e-12 * abs(Pb) and abs(round(Pb)) >= 1:
        return int(round(Pb))
    return None


def _folded_length(K: int, n_out: int, period: float, step: float):
    """``P = period / step`` when `czt` folds the modes onto one period: P is whole and its FFT is no
    longer than Bluestein's (a short block of a long period, as the chunked engine's row blocks,
    takes Bluestein's ``K + n_out - 1``); else None."""
    P = _points_per_period(period, step)
    return P if P is not None and abs(P) <= _fast_len(K + n_out - 1) else None


def czt_chirps(K: int, n_out: int, *, k0: int, t0: float, step: float, period: float, dtype):
    """``(L, pre, post, Hf)`` of a `czt` of `K` coefficients to `n_out` points, for callers that fill the
    transform's work array themselves (`czt_work`, then `czt_finish`).

    ``pre`` (K, 1) multiplies the coefficients into the first `K` entries of
    the work array (length `L` along the transform's axis); ``post`` and
    ``Hf`` are the output chirp and the chirp's transform.  None when the
    points divide the period evenly (`czt` then takes one FFT of the period;
    call `czt` itself).  The arrays are cached and read-only.
    """
    if _folded_length(int(K), int(n_out), period, step) is not None:
        return None
    return _chirps(int(K), int(n_out), int(k0), float(t0), float(step / period), float(period), np.dtype(dtype))


def czt_work(shape, K: int, *, axis: int, dtype):
    """An empty work array for `czt_finish` with its padding (entries ``K ..`` along `axis`) zeroed."""
    a = np.empty(shape, dtype)
    if axis == 1:
        a[:, K:] = 0
    else:
        a[K:] = 0
    return a


def czt_finish(a, *, axis: int, Hf, post, out):
    """The convolution and output chirp of a `czt` whose work array `a` holds the pre-chirped coefficients.

    `a` is overwritten; ``out`` receives the first ``len(post)`` points along `axis`.
    """
    n_out = post.shape[0]
    if axis == 1:
        a = _fft.fft(a, axis=1)
        a *= Hf.T
        a = _fft.ifft(a, axis=1)
        np.multiply(a[:, :n_out], post.T, out=out)
    else:
        a = sfft.fft(a, axis=0, overwrite_x=True, workers=workers())
        a *= Hf
        a = sfft.ifft(a, axis=0, overwrite_x=True, workers=workers())
        np.multiply(a[:n_out], post, out=out)
    return out


#: Odd parts of the transform lengths `czt` picks (times a power of two):
#: small products of 3, 5 and 7.  pocketfft's own next_fast_len also admits
#: factors 11 and 13, which measured 10-20% slower per point here (5280 vs
#: 5376, 9375 vs 9600 points, complex64, 2 workers).
_ODD_PARTS = (1, 3, 5, 7, 9, 15, 21, 25, 27, 45, 75)


def _fast_len(n: int) -> int:
    """The smallest ``m 2^k >= n`` with ``m`` in `_ODD_PARTS`."""
    best = None
    for m in _ODD_PARTS:
        L = m
        while L < n:
            L *= 2
        best = L if best is None else min(best, L)
    return best


@functools.lru_cache(maxsize=8)
def _chirps(K, n_out, k0, t0, beta, period, cdtype):
    """Length, pre- and post-chirps and the chirp's transform of one `czt` (cached: blocks reuse them)."""
    j = np.arange(K, dtype=np.int64)
    n = np.arange(n_out, dtype=np.int64)
    pre = _cis((k0 + j) * (t0 / period) + 0.5 * beta * (j * j).astype(np.float64), cdtype)[:, None]
    post = _cis(0.5 * beta * (n * n).astype(np.float64) + k0 * beta * n.astype(np.float64), cdtype)[:, None]
    L = _fast_len(K + n_out - 1)
    lpos = np.arange(n_out, dtype=np.int64)
    lneg = np.arange(1, K, dtype=np.int64)
    h = np.zeros(L, cdtype)
    h[:n_out] = _cis(-0.5 * beta * (lpos * lpos).astype(np.float64), cdtype)
    if K > 1:
        h[L - lneg] = _cis(-0.5 * beta * (lneg * lneg).astype(np.float64), cdtype)
    Hf = sfft.fft(h, workers=workers())[:, None]
    for a in (pre, post, Hf):
        a.setflags(write=False)
    return L, pre, post, Hf


def _czt_commensurate(f, *, axis, k0, t0, period, P, n_out):
    """`czt` when ``period / step = P`` is an integer: fold the modes modulo |P|, one FFT.

    ``exp(i 2 pi k n / P)`` depends on ``k mod |P|`` only, so the sum is a
    DFT of length ``|P|`` of the folded, pre-phased coefficients; outputs
    repeat with period ``|P|``.  Exact.  Along ``axis = 1`` the fold and the
    FFT run on rows (no transposed copies).
    """
    cdtype = f.dtype
    K = f.shape[axis]
    Pa = abs(P)
    pre = _cis((k0 + np.arange(K, dtype=np.int64)) * (t0 / period), cdtype)
    if axis == 1:
        f2 = f.reshape(-1, K)
        A = np.zeros((f2.shape[0], Pa), cdtype)
        a = 0
        while a < K:
            start = (k0 + a) % Pa
            length = min(K - a, Pa - start)
            A[:, start : start + length] += f2[:, a : a + length] * pre[a : a + length]
            a += length
        if P > 0:
            g = _fft.ifft(A, axis=1, norm="forward")
        else:
            g = _fft.fft(A, axis=1)
        out = g[:, np.arange(n_out) % Pa] if n_out > Pa else g[:, :n_out]
        return np.ascontiguousarray(out).reshape(f.shape[:-1] + (n_out,))
    B = f.shape[1] if f.ndim > 1 else 1
    f2 = f.reshape(K, B)
    rows = np.arange(n_out) % Pa if n_out > Pa else slice(0, n_out)
    out = np.empty((n_out, B), cdtype)
    step_b = max(1, block_elements() // Pa)
    for b0 in range(0, B, step_b):      # batches of columns: a period-long buffer for each
        b1 = min(B, b0 + step_b)
        A = _wrap_rows(f2[:, b0:b1] * pre[:, None], k0, Pa)
        if P > 0:
            g = sfft.ifft(A, axis=0, norm="forward", overwrite_x=True, workers=workers())
        else:
            g = sfft.fft(A, axis=0, overwrite_x=True, workers=workers())
        out[:, b0:b1] = g[rows]
    return out.reshape((n_out,) + f.shape[1:])


def aligned_vector(r1, r2):
    """``(vec_a, vec_b, a_is_r1)``: the first lattice vector along an image axis and the other, or None."""
    for vec_a, vec_b, a_is_r1 in ((r1, r2, True), (r2, r1, False)):
        if _axis_aligned(vec_a) is not None:
            return vec_a, vec_b, a_is_r1
    return None


def charge_rows(G1, *, aligned, A: int, k0: int, origin, periods, n_out: int, rdtype, n0: int = 0, scale=None):
    """The charge's second pass for first-pass rows ``n0 ..`` (points along r_b x lines along A).

    The phase ``exp(i 2 pi n r_bA k_A / P_A)`` of each row (times `scale`,
    a vector along A, if given), then the chirp-z along the aligned vector to
    its `n_out` points; ``(lines, detectors)`` rows of the charge
    (transposed when the aligned vector is r2).
    """
    vec_a, vec_b, a_is_r1 = aligned
    kA = k0 + np.arange(G1.shape[1])
    multiply_line_phases(G1, vec_b[A] / periods[A], kA, n0=n0, scale=scale)
    Q = czt(G1, axis=1, k0=k0, t0=origin[A], step=vec_a[A], period=periods[A], n_out=n_out).real
    return np.ascontiguousarray(Q if a_is_r1 else Q.T, dtype=rdtype)


def multiply_line_phases(G, delta, k, *, n0: int = 0, rows_per_table: int = 32, scale=None):
    """``G[n, j] *= exp(i 2 pi (n0 + n) delta k[j]) scale[j]`` in place, from two small exact tables.

    ``n = R q + r``: the factor is ``T1[q, j] T2[r, j]`` with both tables
    computed from phases reduced modulo one cycle (`_cis`), so each entry is
    one complex product instead of one exponential (``R = rows_per_table``);
    `scale` rides on ``T2``.
    """
    n = G.shape[0]
    R = max(1, int(rows_per_table))
    k = np.asarray(k, dtype=np.float64)
    T2 = _cis(np.outer(np.arange(R) * delta, k), G.dtype)
    if scale is not None:
        T2 *= np.asarray(scale, G.dtype)[None, :]
    for q0 in range(0, n, R):
        q1 = min(n, q0 + R)
        T1 = _cis((n0 + q0) * delta * k, G.dtype)
        G[q0:q1] *= T2[: q1 - q0] * T1[None, :]


def sample_series(spec: HalfSpectrum, *, origin, r1, r2, lines: int, detectors: int, method: str = "auto"):
    """The real series of `spec` at the lattice points ``r_mn = origin + m r1 + n r2``.

    Parameters
    ----------
    spec : HalfSpectrum
        Coefficients (any block); complex64 gives float32 samples.
    origin, r1, r2 : array_like, shape (2,)
        ``r0`` and the lattice vectors of eq. (1), image (x, y), length unit.
    lines, detectors : int
        ``n = 0 .. lines-1``, ``m = 0 .. detectors-1``.
    method : {"auto", "czt", "nufft"}
        ``"czt"``: two separable chirp-z passes, possible when r1 or r2 lies
        along an image axis (an axis-aligned array, or a scan along an axis);
        ``"nufft"``: a type-2 NUFFT (any lattice, `pushbroom.simulation._engine.nufft`);
        ``"auto"`` picks chirp-z
        when possible.

    Returns
    -------
    (lines, detectors) ndarray of float32 or float64

    Raises
    ------
    ValueError
        If ``method="czt"`` and neither lattice vector lies along an axis.

    Notes
    -----
    Chirp-z path, with ``a`` the axis-aligned vector along axis A and ``b``
    the other one: a chirp-z along the other axis B (index of ``b``,
    spacing ``b_B``), the phase ``exp(i 2 pi k_A n_b b_A / (P_A p))``, then a
    chirp-z along A (spacing ``a_A``).  NUFFT path: ``nufft2d2`` with
    ``isign=+1`` and centred modes; the index offset of the block is a phase
    factor per point.  Points are reduced modulo the period (the series is
    periodic), so a periodic scene may be sampled outside the frame.

    Examples
    --------
    >>> from pushbroom.simulation._engine.spectrum import half_spectrum
    >>> s = half_spectrum(np.full((8, 8), 3.0))
    >>> q = sample_series(s, origin=(0.5, 0.5), r1=(2.0, 0.0), r2=(1.0, 2.0), lines=2, detectors=3)
    >>> np.allclose(q, 3.0)
    True
    """
    r0 = np.asarray(origin, dtype=float)
    r1 = np.asarray(r1, dtype=float)
    r2 = np.asarray(r2, dtype=float)
    S = spec.coeffs
    rdtype = _real_dtype(S.dtype)
    if S.size == 0:
        return np.zeros((lines, detectors), rdtype)
    Py, Px = spec.period_shape
    p = spec.pixel_size
    periods = (Px * p, Py * p)  # along x (axis 0 of a vector), along y
    k0s = (spec.kx0, spec.ky0)
    aligned = aligned_vector(r1, r2) if method in ("auto", "czt") else None
    if aligned is None and method == "czt":
        raise ValueError("method='czt' needs r1 or r2 along an image axis")
    if aligned is not None:
        vec_a, vec_b, a_is_r1 = aligned
        A = _axis_aligned(vec_a)
        B = 1 - A
        na, nb = (detectors, lines) if a_is_r1 else (lines, detectors)
        # axis 0 of C: frequencies along B; S has ky (y) on axis 0, kx (x) on axis 1
        C = S if B == 1 else S.T
        G = czt(C, axis=0, k0=k0s[B], t0=r0[B], step=vec_b[B], period=periods[B], n_out=nb)
        return charge_rows(G, aligned=aligned, A=A, k0=k0s[A], origin=r0, periods=periods, n_out=na,
                           rdtype=rdtype)
    return _sample_nufft(spec, r0, r1, r2, lines, detectors)


def lattice_cycles(origin, r1, r2, lines: int, detectors: int, period_shape, pixel_size):
    """The points ``r_mn = origin + m r1 + n r2`` in cycles of the period, reduced modulo one.

    Returns ``(ty, tx)``, float64, flattened in ``(lines, detectors)`` order: the NUFFT
    coordinates of the lattice (``exp(i 2 pi (k_y ty + k_x tx))``).
    """
    Py, Px = period_shape
    p = float(pixel_size)
    r0 = np.asarray(origin, dtype=float)
    m = np.arange(detectors)
    n = np.arange(lines)[:, None]
    ty = _frac((r0[1] + m * r1[1] + n * r2[1]) / (Py * p)).ravel()
    tx = _frac((r0[0] + m * r1[0] + n * r2[0]) / (Px * p)).ravel()
    return ty, tx


def _sample_nufft(spec: HalfSpectrum, r0, r1, r2, lines, detectors):
    S = spec.coeffs
    rdtype = _real_dtype(S.dtype)
    ny, nx = S.shape
    ty, tx = lattice_cycles(r0, r1, r2, lines, detectors, spec.period_shape, spec.pixel_size)
    sy = spec.ky0 + ny // 2
    sx = spec.kx0 + nx // 2
    # centred modes: the block's index offset is a phase per point
    c = _nufft.type2(S, ty, tx)
    c *= _cis(sy * ty + sx * tx, c.dtype)
    return np.ascontiguousarray(c.real.reshape(lines, detectors), dtype=rdtype)


class StreamedSampler:
    """A type-2 NUFFT at the lattice points, fed with consecutive blocks of columns (``k_x``).

    The same sum as `sample_series` (NUFFT path) for a spectrum that arrives
    in column blocks: the columns are gathered into blocks of `block_cols`,
    and each full block is one execution of a single plan
    (`pushbroom.simulation._engine.nufft.Type2Plan`, points set once), its offset ``k_x0`` a
    phase per point.  Memory: one block and its oversampled grid, not the
    whole spectrum.

    Parameters
    ----------
    ky0, ny : int
        Rows of every block (``k_y = ky0 .. ky0 + ny - 1``).
    kx0 : int
        ``k_x`` of the first column fed.
    period_shape, pixel_size
        As in `HalfSpectrum`.
    origin, r1, r2, lines, detectors
        The lattice block, as in `sample_series`.
    block_cols : int
    dtype : complex64 or complex128
        Precision of the coefficients and of the NUFFT (`pushbroom.simulation._engine.nufft`).
    """

    def __init__(self, *, ky0, ny, kx0, period_shape, pixel_size, origin, r1, r2, lines, detectors,
                 block_cols, dtype):
        self.ty, self.tx = lattice_cycles(origin, r1, r2, lines, detectors, period_shape, pixel_size)
        self.shape = (lines, detectors)
        self.cdt = np.dtype(dtype)
        self.ky0, self.ny = int(ky0), int(ny)
        self.bc = max(1, int(block_cols))
        self.next_kx = self.block_kx = int(kx0)
        self.buf = np.zeros((self.ny, self.bc), self.cdt)
        self.fill = 0
        self.q = np.zeros(self.ty.size, np.float64)
        self.plan = _nufft.Type2Plan(self.ty, self.tx, (self.ny, self.bc), self.cdt)

    def add(self, cols):
        """Feed the next columns: ``cols[j, l]`` is row ``ky0 + j``, column ``next_kx + l``."""
        cols = np.asarray(cols)
        c0 = 0
        while c0 < cols.shape[1]:
            take = min(self.bc - self.fill, cols.shape[1] - c0)
            self.buf[:, self.fill : self.fill + take] = cols[:, c0 : c0 + take]
            self.fill += take
            c0 += take
            if self.fill == self.bc:
                self._execute()
        self.next_kx += cols.shape[1]

    def _execute(self):
        if self.fill < self.bc:
            self.buf[:, self.fill :] = 0
        c = self.plan.execute(self.buf)
        sy = self.ky0 + self.ny // 2
        sx = self.block_kx + self.bc // 2
        c *= _cis(sy * self.ty + sx * self.tx, self.cdt)
        self.q += c.real
        self.block_kx += self.bc
        self.fill = 0

    def result(self):
        """The samples ``(lines, detectors)`` (float32 for complex64 coefficients)."""
        if self.fill:
            self._execute()
        self.buf = self.plan = None
        return np.ascontiguousarray(self.q.reshape(self.shape), dtype=_real_dtype(self.cdt))
