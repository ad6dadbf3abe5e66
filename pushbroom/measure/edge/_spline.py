"""The penalised cubic B-spline of the edge-spread function and its banded solves.

`_spline_fit` fits the ESF by least squares with a third-difference penalty
on a uniform knot grid; its normal matrix is banded (bandwidth 3) and is
factored once (`_banded_ldl`), which serves the coefficients and, in the
noise-power debiasing of `pushbroom.edge.measure`, the quadratic forms of
their covariance (`_ldl_quadratic`).
"""

from __future__ import annotations

import functools

import numpy as np

#: Third-difference penalty of the spline fit, relative to the mean number
#: of samples per knot interval: it only decides the fit where there are no
#: data; elsewhere its effect on the MTF is below 1e-4 for f <= 1/(2 knot).
_PENALTY = 1e-3


def _bspline_weights(t):
    """Cubic B-spline weights of the four basis functions k0-1..k0+2 at t in [0, 1)."""
    t2 = t * t
    t3 = t2 * t
    return (
        (1.0 - t) ** 3 / 6.0,
        (3.0 * t3 - 6.0 * t2 + 4.0) / 6.0,
        (-3.0 * t3 + 3.0 * t2 + 3.0 * t + 1.0) / 6.0,
        t3 / 6.0,
    )


def _bspline_dweights(t):
    """Derivatives (per knot spacing) of `_bspline_weights`."""
    t2 = t * t
    return (
        -0.5 * (1.0 - t) ** 2,
        1.5 * t2 - 2.0 * t,
        -1.5 * t2 + t + 0.5,
        0.5 * t2,
    )


def _spline_fit(u, y, n_coef, lam):
    """Penalised least-squares cubic B-spline on knots 0..n_coef-3 (u in knot units).

    Coefficient k belongs to the basis function centred at knot k - 1.
    Returns the coefficients, the samples per knot interval and the LDL^T
    factor of the banded normal matrix (for the coefficients' covariance).
    """
    k0 = np.floor(u).astype(np.intp)
    t = u - k0
    w = _bspline_weights(t)
    band = np.zeros((4, n_coef))  # upper banded form: band[3 + i - j, j] = M[i, j]
    rhs = np.zeros(n_coef)
    m = n_coef - 3   # weight a of a sample in interval k0 belongs to coefficient k0 + a (k0 <= m - 1)
    for a in range(4):
        rhs[a:a + m] += np.bincount(k0, weights=w[a] * y, minlength=m)
        for b in range(a, 4):
            acc = np.bincount(k0, weights=w[a] * w[b], minlength=m)
            # M[k0 + a, k0 + b] lives in column k0 + b, row 3 - (b - a)
            band[3 - (b - a), b:b + m] += acc
    per = max(u.size / max(n_coef - 3, 1), 1.0)
    band += (_PENALTY * per) * _penalty_band(n_coef)
    factor = _banded_ldl(band)
    coef = _ldl_solve(factor, rhs)
    counts = np.bincount(k0, minlength=n_coef)
    return coef, counts, factor


@functools.lru_cache(maxsize=32)
def _penalty_band(n_coef):
    """The third-difference penalty D3^T D3 (stencil -1, 3, -3, 1) in `_spline_fit`'s banded form."""
    d3 = np.array([-1.0, 3.0, -3.0, 1.0])
    pen = np.zeros((4, n_coef))
    nr = n_coef - 3
    for a in range(4):
        for b in range(a, 4):
            pen[3 - (b - a), b:b + nr] += d3[a] * d3[b]
    pen.flags.writeable = False   # shared by the fits of one size
    return pen


def _banded_ldl(band):
    """LDL^T factor of a symmetric banded matrix (bandwidth 3, upper form).

    `band[3 - k, j]` holds ``M[j - k, j]`` (k = 0..3), as `_spline_fit`
    builds it. Returns ``(L, D)``: ``L[k - 1][j]`` is ``L[j, j - k]`` of the
    unit lower-triangular factor, `D` the diagonal. A plain loop over the
    rows (the matrix is at most a few hundred rows wide): O(n), and no
    import of a linear-algebra package for one small solve.
    """
    n = band.shape[1]
    m0, m1, m2, m3 = (band[3 - k].tolist() for k in range(4))
    l1, l2, l3, dd = [0.0] * n, [0.0] * n, [0.0] * n, [0.0] * n
    # rows before the first are unit rows (d = 1, L = 0): no cases at the start
    d1 = d2 = d3 = 1.0          # dd[j-1], dd[j-2], dd[j-3]
    p1 = p2 = q1 = 0.0          # l1[j-1], l2[j-1], l1[j-2]
    for j in range(min(n, 3)):
        # L[j, j-3], L[j, j-2], L[j, j-1] from M[j-k, j] and the earlier rows
        a3 = 0.0
        a2 = ((m2[j] - a3 * d3 * q1) / d2) if j >= 2 else 0.0
        a1 = ((m1[j] - a2 * d2 * p1 - a3 * d3 * p2) / d1) if j >= 1 else 0.0
        dj = m0[j] - a1 * a1 * d1 - a2 * a2 * d2 - a3 * a3 * d3
        l1[j], l2[j], l3[j], dd[j] = a1, a2, a3, dj
        d3, d2, d1 = d2, d1, dj
        q1, p1, p2 = p1, a1, a2
    for j in range(3, n):   # the same rows past the start, without its cases
        a3 = m3[j] / d3
        a2 = (m2[j] - a3 * d3 * q1) / d2
        a1 = (m1[j] - a2 * d2 * p1 - a3 * d3 * p2) / d1
        dj = m0[j] - a1 * a1 * d1 - a2 * a2 * d2 - a3 * a3 * d3
        l1[j], l2[j], l3[j], dd[j] = a1, a2, a3, dj
        d3, d2, d1 = d2, d1, dj
        q1, p1, p2 = p1, a1, a2
    return (l1, l2, l3), dd


def _ldl_forward(factor, rhs, *, overwrite=False):
    """``y = L^-1 rhs`` for an `_banded_ldl` factor; `rhs` is (n, K) (`_ldl_solve` solves a vector).

    With `overwrite`, a float `rhs` is solved in place (one pass over it: the
    rows are read and written once, which is what costs at K ~ 260 columns).
    """
    (l1, l2, l3), _ = factor
    if overwrite and isinstance(rhs, np.ndarray) and rhs.dtype == float:
        y = rhs
    else:
        y = np.array(rhs, dtype=np.result_type(rhs, float), copy=True)
    n = y.shape[0]
    if n > 1:
        y[1] -= l1[1] * y[0]
    if n > 2:
        y[2] -= l1[2] * y[1] + l2[2] * y[0]
    if n > 3:
        # one (3,) x (3, K) product per row: rows j-3, j-2, j-1
        lc = np.column_stack([l3, l2, l1])
        for j in range(3, n):
            y[j] -= lc[j] @ y[j - 3:j]
    return y


def _ldl_solve(factor, rhs):
    """``M^-1 rhs`` for a vector `rhs` and an `_banded_ldl` factor of M."""
    (l1, l2, l3), dd = factor
    y = np.asarray(rhs, dtype=float).tolist()
    n = len(y)
    y1 = y2 = y3 = 0.0   # y[j-1], y[j-2], y[j-3] (zero before the first row): `_ldl_forward` on a list
    for j in range(n):
        yj = y[j] - l1[j] * y1 - l2[j] * y2 - l3[j] * y3
        y[j] = yj
        y3, y2, y1 = y2, y1, yj
    x = [0.0] * n
    x1 = x2 = x3 = 0.0   # x[j+1], x[j+2], x[j+3] (zero past the last row)
    r1 = r2 = r3 = 0.0   # l1[j+1], l2[j+2], l3[j+3]
    for j in range(n - 1, -1, -1):
        xj = y[j] / dd[j] - r1 * x1 - r2 * x2 - r3 * x3
        x[j] = xj
        x3, x2, x1 = x2, x1, xj
        r1 = l1[j]
        r2 = l2[j + 1] if j + 1 < n else 0.0
        r3 = l3[j + 2] if j + 2 < n else 0.0
    return np.array(x)


def _ldl_quadratic(factor, g, *, overwrite=False):
    """``g^H M^-1 g`` for every column of `g` (n, K), real or complex.

    With `overwrite` a C-contiguous float or complex `g` is used as the
    solve's work space (its values are lost).
    """
    g = np.asarray(g)
    cplx = np.iscomplexobj(g)
    if cplx:  # real and imaginary parts as interleaved real columns (n, 2K)
        g = np.ascontiguousarray(g, dtype=complex).view(float)
    y = _ldl_forward(factor, g, overwrite=overwrite and g.flags.c_contiguous)
    q = (1.0 / np.asarray(factor[1])) @ (y * y)
    return q[0::2] + q[1::2] if cplx else q


def _spline_eval(coef, u, *, derivative=False):
    k0 = np.floor(u).astype(np.intp)
    np.clip(k0, 0, coef.size - 4, out=k0)
    t = u - k0
    w = _bspline_dweights(t) if derivative else _bspline_weights(t)
    out = w[0] * coef.take(k0)
    for a in range(1, 4):
        k0 += 1
        out += w[a] * coef.take(k0)
    return out
