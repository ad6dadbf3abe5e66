"""Is a found edge straight? Sub-sample edge locations along it and a robust curve through them.

`pushbroom.edge.find_edges` (`pushbroom.measure.edge._find`) asks this of every
candidate band. Along the edge, the band is cut into slices; in each slice
the edge lies at the centroid of the gradient along the normal within a
window centred on the edge (`_locations`). A linear texture on either side
adds a gradient that is odd about the window's centre and cancels in the
centroid, and the slice's own step height divides it out, so the locations
do not move with the local levels (as mid-level crossings do). A robust
(Tukey biweight), gradient-weighted fit of a cubic in the position along the
edge, on Legendre polynomials (`_fit`), then gives the line (its slope
corrects the detected direction) and the departure from it: the quadratic and
cubic terms, with their covariance from the scatter of the locations about
the fit. The departure's peak-to-peak value is the edge's sagitta; it counts
as curvature only when it is significant (`_SIGNIFICANT` standard errors)
and when the smear it adds to the ESF biases the MTF by more than
`_MAX_BEND_BIAS` (`_bias`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pushbroom.measure.edge._numeric import _RECORD

#: Slices along the edge: one per `_SLICE` sample spacings, within these bounds.
_SLICE = 4.0
_MIN_SLICES, _MAX_SLICES = 8, 32
#: Slices whose gradient weight is under this fraction of the median hold no
#: clear step (an occluded or broken stretch); fewer than `_MIN_CLEAR` clear
#: slices leave the straightness untested.
_CLEAR_WEIGHT = 0.3
_MIN_CLEAR = 6
#: Tukey biweight constant (95 % efficiency for Gaussian scatter) and passes.
_TUKEY = 4.685
_IRLS_PASSES = 3
#: Residuals all within this many robust scales: no outlier for the biweight to down-weight.
_GAUSSIAN_TAIL = 3.0
#: A departure from the line is curvature when it exceeds this many standard
#: errors of its estimate...
_SIGNIFICANT = 4.0
#: ...and when the ESF smear it causes biases the MTF, at some frequency up to
#: Nyquist, by more than this (the floor of the measurement on clean charts).
_MAX_BEND_BIAS = 1e-3
#: A departure too uncertain to be called curvature but whose estimate exceeds this many sample
#: spacings (an ESF smear of 0.15 spacings RMS) leaves the edge ragged: texture or noise move its
#: locations too much to call it straight.
_MAX_RAGGED_SAGITTA = 0.5
#: Half-width of the first pass's window about the detected segment, sample spacings (its offset
#: is a fraction of a spacing; a wider blur is cut symmetrically, which leaves its centroid).
_FIRST_WINDOW = 3.5
#: The second pass's window about the first's locations: this many widths (sigma) of the edge's
#: gradient, at least `_MIN_WINDOW` sample spacings (at most the first window's samples).
_WINDOW_SIGMAS = 3.0
_MIN_WINDOW = 2.5
#: Points of the departure curve on which its peak-to-peak value is taken.
_CURVE_POINTS = 41


@dataclass(frozen=True, **_RECORD)
class _Straightness:
    """What `_straightness` reads from one band (lengths in the band's length unit)."""

    sagitta: float        # peak-to-peak departure of the fitted curve from its line
    significance: float   # sagitta over its standard error
    bias: float           # largest MTF bias up to Nyquist from the smear of that departure
    slope: float          # d(offset)/d(along) of the fitted line, in the normal's sign
    scatter: float        # robust rms of the locations about the fitted curve
    width: float          # sigma of the edge's gradient along the normal
    texture: float        # variation of the plateau levels along the edge, relative to the contrast
    clear: int            # slices holding a clear step
    slices: int
    spacing: float        # the sample spacing

    @property
    def curved(self) -> bool:
        return self.significance > _SIGNIFICANT and self.bias > _MAX_BEND_BIAS

    @property
    def ragged(self) -> bool:
        return not self.curved and self.sagitta > _MAX_RAGGED_SAGITTA * self.spacing


@dataclass(frozen=True, **_RECORD)
class _Band:
    """The samples of one band that `_straightness` reads.

    `flat` are the image's flat indices of the band's samples within
    `_FIRST_WINDOW` spacings of the detected segment, `tq`, `dq` their
    positions along and across it (towards the bright side), `nrm` the unit
    normal towards the bright side (physical), `plateau` the band's plateau
    samples (positions along, 1 on the bright side, values).
    """

    flat: np.ndarray
    tq: np.ndarray
    dq: np.ndarray
    nrm: np.ndarray
    plateau: tuple
    noise: float
    contrast: float


def _gradient(fr, flat, nrm):
    """Derivative of the image along the unit normals `nrm` (physical, one per sample) at flat indices `flat`.

    Central differences in index space (bands keep clear of the image border, so every neighbour is inside).
    """
    cols = fr.V.shape[1]
    Vf = fr.V.ravel()
    gc = 0.5 * (Vf.take(flat + 1, mode="clip").astype(float) - Vf.take(flat - 1, mode="clip"))
    gr = 0.5 * (Vf.take(flat + cols, mode="clip").astype(float) - Vf.take(flat - cols, mode="clip"))
    # index-space gradient to physical: grad_xy = M^-T grad_ij, so n . grad_xy = (M^-1 n) . grad_ij
    (a, c), (b, d) = fr.r1, fr.r2   # M = [[a, b], [c, d]]
    det = a * d - b * c
    w0, w1 = (d * nrm[:, 0] - b * nrm[:, 1]) / det, (a * nrm[:, 1] - c * nrm[:, 0]) / det
    return w0 * gc + w1 * gr, w0 * w0 + w1 * w1


def _locations(tq, r, g, K, size):
    """Per slice (index K): gradient weight, weighted position along the edge, offset (centroid of `g`
    over `r`), second moment about it, and the sum of r^2 (the noise of the centroid)."""
    W = np.bincount(K, g, size)
    ok = W > 0
    Ws = np.where(ok, W, 1.0)
    gr = g * r
    tk = np.bincount(K, g * tq, size) / Ws
    dk = np.bincount(K, gr, size) / Ws
    s2 = np.bincount(K, gr * r, size) / Ws - dk * dk
    q = np.bincount(K, r * r, size)
    return W, tk, dk, s2, q, ok


def _row_mid(A, sel):
    """Median of each row of `A` over its entries where `sel` (NaN for an empty row)."""
    B = np.sort(np.where(sel, A, np.inf), axis=1)
    n = sel.sum(axis=1)
    i = np.arange(A.shape[0])
    lo, hi = B[i, np.maximum((n - 1) // 2, 0)], B[i, np.maximum(n // 2, 0)]
    return np.where(n > 0, 0.5 * (lo + hi), np.nan)


def _legendre(u):
    X = np.empty(u.shape + (4,))
    X[..., 0] = 1.0
    X[..., 1] = u
    u2 = u * u
    X[..., 2] = 1.5 * u2 - 0.5
    X[..., 3] = (2.5 * u2 - 1.5) * u
    return X


#: The departure's Legendre terms P2, P3 on the points where its peak-to-peak value is taken.
_CURVE = _legendre(np.linspace(-1.0, 1.0, _CURVE_POINTS))[:, 2:]


def _solve(X, rw, d):
    """Weighted least squares of each row: coefficients and the inverse normal matrix."""
    XtW = np.swapaxes(X, 1, 2) * rw[:, None, :]
    A = XtW @ X + 1e-12 * np.eye(X.shape[2])   # the ridge keeps untested rows (no weight) invertible
    Ai = np.linalg.inv(A)
    return (Ai @ (XtW @ d[:, :, None]))[:, :, 0], Ai


def _fit(X, d, w, floor):
    """Tukey-robust weighted fits of d (rows) on X (rows of columns): coefficients, covariances, scatters.

    A row whose least-squares residuals all lie within `_GAUSSIAN_TAIL` robust scales has no outlier for
    the biweight to down-weight: its least-squares fit is kept.
    """
    sw, sel = np.sqrt(w), w > 0
    c, Ai = _solve(X, w, d)
    rw = w
    for it in range(_IRLS_PASSES):
        res = (d - (X @ c[:, :, None])[:, :, 0]) * sw
        s = np.maximum(1.4826 * _row_mid(np.abs(res), sel), floor)
        z = res / (_TUKEY * s[:, None])
        tukey = w * np.maximum(1.0 - z * z, 0.0) ** 2
        if it == 0:
            gauss = np.max(np.where(sel, np.abs(z), 0.0), axis=1) < _GAUSSIAN_TAIL / _TUKEY
        rw = np.where(gauss[:, None], w, tukey)
        c, Ai = _solve(X, rw, d)
    dof = np.maximum(1.0, np.count_nonzero(rw, axis=1) - X.shape[2])
    r = d - (X @ c[:, :, None])[:, :, 0]
    # scatter about the fit (biweight-weighted), never below the noise-propagated floor
    s = np.maximum(np.sqrt(np.sum(rw * r * r, axis=1) / dof), floor)
    return c, (s * s)[:, None, None] * Ai, s


def _bias(var, width, nyquist):
    """Largest ``2 pi^2 f^2 var exp(-2 pi^2 width^2 f^2)`` for f up to `nyquist`: the MTF bias of a smear."""
    f2 = np.minimum(1.0 / (2 * math.pi ** 2 * np.maximum(width, 1e-300) ** 2), nyquist ** 2)
    return 2 * math.pi ** 2 * f2 * var * np.exp(-2 * math.pi ** 2 * width ** 2 * f2)


def _plateau_texture(idx, v, E, M, noise, contrast):
    """Per band: RMS over both sides of the slices' plateau-level variation, noise removed, over the contrast.

    `idx` = 2 (e M + slice) + side (1 bright) of each plateau sample, `v` its value.
    """
    n = np.bincount(idx, minlength=2 * E * M).reshape(E, M, 2).astype(float)
    good = n >= 4
    cnt = good.sum(axis=1)
    mk = np.bincount(idx, v, 2 * E * M).reshape(E, M, 2) / np.maximum(n, 1.0)
    mean = np.where(good, mk, 0.0).sum(axis=1) / np.maximum(cnt, 1)
    var = np.where(good, (mk - mean[:, None, :]) ** 2 - (noise ** 2)[:, None, None] / np.maximum(n, 1.0), 0.0)
    var = var.sum(axis=1) / np.maximum(cnt, 1)
    tex = np.sqrt(np.maximum(0.5 * var.sum(axis=1), 0.0)) / np.where(contrast > 0, contrast, np.inf)
    return np.where(cnt.min(axis=1) >= 3, tex, 0.0)


def _straightness(fr, bands):
    """Straightness figures (`_Straightness`) of every `_Band` of `bands`, computed together."""
    E, M, sp = len(bands), _MAX_SLICES, fr.spacing
    if E == 0:
        return []
    sizes = np.array([b.tq.size for b in bands])
    e = np.repeat(np.arange(E), sizes)
    tq, dq = np.concatenate([b.tq for b in bands]), np.concatenate([b.dq for b in bands])
    g, wn = _gradient(fr, np.concatenate([b.flat for b in bands]), np.array([b.nrm for b in bands])[e])
    starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    t0, t1 = np.minimum.reduceat(tq, starts), np.maximum.reduceat(tq, starts)
    L = t1 - t0
    m = np.clip(np.round(L / (_SLICE * sp)), _MIN_SLICES, _MAX_SLICES).astype(np.intp)
    scale = m / np.maximum(L, 1e-300)
    K = e * M + np.minimum(((tq - t0[e]) * scale[e]).astype(np.intp), m[e] - 1)
    noise = np.array([b.noise for b in bands])
    contrast = np.array([b.contrast for b in bands])
    pe = np.repeat(np.arange(E), [b.plateau[0].size for b in bands])
    pt = np.concatenate([b.plateau[0] for b in bands])
    kp = np.clip(((pt - t0[pe]) * scale[pe]).astype(np.intp), 0, m[pe] - 1)
    tex = _plateau_texture(2 * (pe * M + kp) + np.concatenate([b.plateau[1] for b in bands]),
                           np.concatenate([b.plateau[2] for b in bands]), E, M, noise, contrast)
    # pass 1 about the detected line; pass 2 about pass 1's locations, in a window set by the width
    W, _, dk1, s2, _, ok = (a.reshape(E, M) for a in _locations(tq, dq, g, K, E * M))
    clear = ok & (W > _CLEAR_WEIGHT * _row_mid(W, ok)[:, None])
    width = np.sqrt(np.maximum(_row_mid(s2, clear) - sp * sp / 3.0, (0.3 * sp) ** 2))
    width = np.where(np.isfinite(width), width, sp)
    h = np.maximum(_WINDOW_SIGMAS * width, _MIN_WINDOW * sp)
    r = dq - np.where(clear, dk1, 0.0).ravel()[K]
    keep = np.abs(r) <= h[e]
    W, tk, dk, s2, q, ok = (a.reshape(E, M) for a in _locations(tq[keep], r[keep], g[keep], K[keep], E * M))
    dk += np.where(clear, dk1, 0.0)
    clear &= ok & (W > _CLEAR_WEIGHT * _row_mid(W, ok)[:, None])
    nclear = clear.sum(axis=1)
    # the noise floor of a slice's location, var = noise_g^2 sum(r^2) / W^2 with noise_g^2 = noise^2 |w|^2 / 2,
    # as a scatter s of the model var = s^2 / (W / mean W)
    wbar = np.where(clear, W, 0.0).sum(axis=1) / np.maximum(nclear, 1)
    wbar = np.where(wbar > 0, wbar, 1.0)
    wn_e = np.bincount(e, wn, E) / np.maximum(sizes, 1)
    floor = noise * np.sqrt(0.5 * wn_e * np.nan_to_num(_row_mid(q / np.where(clear, W, 1.0), clear)) / wbar)
    u = (tk - (0.5 * (t0 + t1))[:, None]) / (0.5 * np.maximum(L, 1e-300))[:, None]
    w = np.where(clear, W / wbar[:, None], 0.0)
    c, cov, s = _fit(_legendre(np.where(clear, u, 0.0)), np.where(clear, dk, 0.0), w, np.maximum(floor, 1e-4 * sp))
    dev = c[:, 2:] @ _CURVE.T
    i, j = np.argmax(dev, axis=1), np.argmin(dev, axis=1)
    rows = np.arange(E)
    sag = dev[rows, i] - dev[rows, j]
    du = _CURVE[i] - _CURVE[j]
    se = np.sqrt(np.maximum(np.einsum("ei,eij,ej->e", du, cov[:, 2:, 2:], du), 1e-300))
    bias = _bias(np.mean(dev * dev, axis=1), width, 0.5 / sp)
    slope = c[:, 1] / (0.5 * np.maximum(L, 1e-300))
    out = []
    for k in range(E):
        if nclear[k] < _MIN_CLEAR:
            out.append(_Straightness(math.nan, 0.0, 0.0, 0.0, math.nan, float(width[k]), float(tex[k]),
                                     int(nclear[k]), int(m[k]), sp))
        else:
            out.append(_Straightness(float(sag[k]), float(sag[k] / se[k]), float(bias[k]), float(slope[k]),
                                     float(s[k]), float(width[k]), float(tex[k]), int(nclear[k]), int(m[k]), sp))
    return out
