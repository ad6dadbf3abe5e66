"""Numerical helpers of the slanted-edge measurement (`pushbroom.edge.measure`).

Order statistics from one sort, least-squares fits of a line and of a
sampling lattice, the standard normal CDF from a Hermite table, short DTFTs
from two tables of exponentials, and the Tukey window of the line-spread
function (docs/edge.md). numpy only: a measurement needs no scipy.
"""

from __future__ import annotations

import math

import numpy as np

#: The dataclass options of the package's private records (`_stages._Samples`, `_esf._ESF`, ...):
#: frozen values that are never compared or shown, so without the generated ``__eq__``, ``__hash__``
#: and ``__repr__``, whose code costs about a millisecond of start-up per class.
_RECORD = {"repr": False, "eq": False}

_SQRT_HALF = math.sqrt(0.5)
_INV_SQRT_2PI = 1.0 / math.sqrt(2.0 * math.pi)

#: Standard normal CDF as a table for cubic Hermite interpolation (values
#: and exact slopes at nodes 1/128 apart on [-10, 10]): the interpolation
#: error is below h^4/384 times the largest fourth derivative, ~1.4e-11,
#: and a measurement needs no scipy.special.
_PHI_STEP = 1.0 / 128.0
_PHI_RANGE = 10.0
_PHI_TABLE = []


def _phi_table():
    """Values and slopes (per node step) of the standard normal CDF at the nodes."""
    if not _PHI_TABLE:
        z = np.arange(-_PHI_RANGE, _PHI_RANGE + 0.5 * _PHI_STEP, _PHI_STEP)
        val = np.array([0.5 * math.erfc(-zi * _SQRT_HALF) for zi in z.tolist()])
        slope = _PHI_STEP * _INV_SQRT_2PI * np.exp(-0.5 * z * z)
        # the cubic Hermite interpolant on each interval as a polynomial in t (Horner form)
        dv = val[1:] - val[:-1]
        poly = (val[:-1], slope[:-1], 3.0 * dv - 2.0 * slope[:-1] - slope[1:], slope[:-1] + slope[1:] - 2.0 * dv)
        _PHI_TABLE.append((val, slope, poly))
    return _PHI_TABLE[0]


def _norm_cdf(z):
    """Standard normal CDF (absolute error below 2e-11; see `_PHI_STEP`)."""
    val, _, (c0, c1, c2, c3) = _phi_table()
    u = np.multiply(z, 1.0 / _PHI_STEP, dtype=float)
    u += _PHI_RANGE / _PHI_STEP
    np.clip(u, 0.0, val.size - 1.0, out=u)
    k = u.astype(np.intp)
    np.minimum(k, val.size - 2, out=k)
    u -= k
    out = c3.take(k)
    out *= u
    tmp = c2.take(k)
    out += tmp
    out *= u
    c1.take(k, out=tmp)
    out += tmp
    out *= u
    c0.take(k, out=tmp)
    out += tmp
    return out


def _percentiles(a, qs):
    """``np.percentile(a, qs)`` (linear interpolation) of a 1-D array, from one sort.

    A sort, not a partition: numpy's introselect slows down ~20x on data with
    many equal values (the plateaus of a noise-free edge), its SIMD sort does not.
    """
    n = a.size
    pos = [q / 100.0 * (n - 1) for q in qs]
    part = np.sort(a)
    out = []
    for p in pos:
        k = int(p)
        lo, hi = float(part[k]), float(part[min(k + 1, n - 1)])
        out.append(lo + (hi - lo) * (p - k))
    return out


def _median(a, *, overwrite=False):
    """``np.median`` of a 1-D array (a sorted copy, or `a` sorted in place with `overwrite`).

    Sorted, not partitioned: see `_percentiles`.
    """
    n = a.size
    k = n // 2
    if overwrite:
        a.sort()
        part = a
    else:
        part = np.sort(a)
    if n % 2:
        return float(part[k])
    return 0.5 * (float(part[k - 1]) + float(part[k]))


def _noise_of_differences(abs_diffs):
    """Robust noise figure from the magnitudes of differences of adjacent samples (sorted in place).

    1.4826 times their median estimates the differences' standard deviation
    for Gaussian noise, which is sqrt(2) times that of the samples.
    """
    return float(1.4826 * _median(abs_diffs, overwrite=True) / math.sqrt(2.0))


def _order(a):
    """A permutation that sorts the 1-D float array `a` (as ``np.argsort``, ties in index order).

    The values (to 2^-40 of their range, or finer) and their indices are
    packed into one int64 key, whose sort is several times faster than an
    argsort; values closer than that resolution count as ties.
    """
    n = a.size
    bits = max(1, (n - 1).bit_length())
    lo, hi = float(a.min()), float(a.max())
    if n < 2 or not hi > lo or bits > 22:
        return np.argsort(a, kind="stable")
    key = a - lo
    key *= (2.0 ** (62 - bits) - 1.0) / (hi - lo)
    key = key.astype(np.int64)
    key <<= bits
    key |= np.arange(n, dtype=np.int64)
    key.sort()
    key &= (1 << bits) - 1
    return key


def _line_fit(x, y):
    """Least-squares y = a + b x; returns (b, a)."""
    xm, ym = x.mean(), y.mean()
    dx = x - xm
    b = float(np.dot(dx, y - ym) / np.dot(dx, dx))
    return b, float(ym - b * xm)


def _affine_fit(pos):
    """Fit pos[i, j] = o + j r1 + i r2; return o, r1, r2 and the max residual."""
    R, C = pos.shape[:2]
    jj = np.arange(C, dtype=float) - 0.5 * (C - 1)
    ii = np.arange(R, dtype=float) - 0.5 * (R - 1)
    # separable least squares on a full index grid (centred indices are orthogonal)
    mean = pos.mean(axis=(0, 1))
    r1 = np.einsum("j,ijk->k", jj, pos) / (R * np.sum(jj * jj))
    r2 = np.einsum("i,ijk->k", ii, pos) / (C * np.sum(ii * ii))
    o = mean - 0.5 * (C - 1) * r1 - 0.5 * (R - 1) * r2
    fit = o + np.arange(C)[None, :, None] * r1 + np.arange(R)[:, None, None] * r2
    resid = np.abs(fit - pos).max()
    return o, r1, r2, float(resid)


def _short_vectors(r1, r2, n=4):
    out = []
    for m in range(0, n + 1):
        for k in range(-n, n + 1):
            if (m == 0 and k <= 0) or math.gcd(m, abs(k)) != 1:
                continue
            out.append((m, k, m * r1 + k * r2))
    return out


def _exp_tables(n, step, f):
    """The two tables of exponentials of `_phases` and `_dtft`: (B, nA, inner (B, F), outer (nA, F))."""
    f = np.asarray(f, dtype=float)
    B = max(1, int(math.isqrt(max(n - 1, 0))) + 1)
    nA = -(-n // B)
    inner = np.exp(-2j * np.pi * step * np.outer(np.arange(B), f))        # (B, F)
    outer = np.exp(-2j * np.pi * step * B * np.outer(np.arange(nA), f))   # (nA, F)
    return B, nA, inner, outer


def _phases(n, step, f, *, tables=None):
    """``exp(-2 pi i f k step)`` for k = 0..n-1, as an (n, F) array.

    Two small tables of exponentials, ``k = a B + b`` with ``B ~ sqrt(n)``:
    one complex product per entry instead of one exponential (the products'
    rounding error is a few units of 1e-16). `tables` may give
    ``_exp_tables(n, step, f)``.
    """
    B, nA, inner, outer = _exp_tables(n, step, f) if tables is None else tables
    return (outer[:, None, :] * inner[None, :, :]).reshape(nA * B, inner.shape[1])[:n]


def _dtft(a, step, f, *, tables=None):
    """``sum_k a_k exp(-2 pi i f k step)`` at every frequency `f` (real `a`).

    Split ``k = a B + b`` as in `_phases`: a (nA, B) x (B, F) product and a
    weighted sum over the outer index. `tables` may give
    ``_exp_tables(a.size, step, f)``.
    """
    n = a.size
    B, nA, inner, outer = _exp_tables(n, step, f) if tables is None else tables
    A = np.zeros(nA * B)
    A[:n] = a
    part = A.reshape(nA, B) @ inner.real + 1j * (A.reshape(nA, B) @ inner.imag)
    return np.sum(part * outer, axis=0)


def _tukey(x, flat, taper):
    ax = np.abs(x)
    w = np.ones_like(ax)
    if taper > 0:
        m = ax > flat
        w[m] = 0.5 * (1.0 + np.cos(np.pi * np.minimum((ax[m] - flat) / taper, 1.0)))
    else:
        w[ax > flat] = 0.0
    return w
