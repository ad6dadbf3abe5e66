"""The first stages of `pushbroom.edge.measure`: the samples, the edge, the window.

* **Samples** (`_samples`): the ROI's values and positions, and the lattice
  they sit on (the pixel grid, or an affine fit to lattice positions).
* **Stage 1, locate** (`_locate`): robust levels, a first noise figure and
  the edge line from per-row gradient centroids.
* **Stage 2, fit the edge** (`_fit_edge`): an erf ESF model fitted to every
  sample near the line (angle, offset, levels, width), twice; a ROI whose
  far field holds another feature is refused (`_check_single_edge`).
* **Stage 4, window** (`_choose_window`): the Tukey window of the
  line-spread function, flat over its support and grown over long tails
  (`_tail_extent`), bounded by the ROI. It is chosen before the ESF is
  fitted (stage 3), which it bounds.

Stages 3 and 5, the ESF and the transform, are in
`pushbroom.measure.edge._esf` (docs/edge.md, docs/theory.md sec. 7).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pushbroom.measure.edge._numeric import (
    _INV_SQRT_2PI,
    _RECORD,
    _affine_fit,
    _line_fit,
    _median,
    _noise_of_differences,
    _norm_cdf,
    _percentiles,
)

#: Fewest usable rows (or columns) crossing the edge: below this the edge
#: line cannot be fitted reliably ("edge too short").
_MIN_EDGE_ROWS = 8

#: The edge contrast must exceed this many times the noise estimate.
_MIN_CONTRAST_TO_NOISE = 5.0

#: A far-field sample deviating by more than this fraction of the contrast
#: from its plateau belongs to another feature; more than `_TWO_EDGE_FRACTION`
#: of such samples on one side means the ROI holds a second edge.
_TWO_EDGE_LEVEL = 0.5
_TWO_EDGE_FRACTION = 0.05

#: The fitted edge width (erf sigma) must be below the ROI's extent along
#: the normal divided by this: a wider transition is a gradient, not an edge.
_MAX_WIDTH_FRACTION = 6.0

#: Adaptive window (`_tail_extent`): the ESF counts as on its plateau when a
#: bin's mean is within this fraction of the contrast of the far plateau
#: (a 1/x^2 LSF tail beyond the window then biases the MTF by at most about
#: twice this) and within `_TAIL_SIGMAS` standard errors of it.
_TAIL_LEVEL = 2e-4
_TAIL_SIGMAS = 5.0
#: A bin's noise is the scatter within its fine bins when it has this many
#: degrees of freedom, else that of the side's fine bins pooled.
_TAIL_DOF = 50
#: Growth ratio of the distance bins, and the outer fraction of each side's
#: extent that serves as its plateau.
_TAIL_BIN_RATIO = 1.2
_TAIL_PLATEAU = 0.15
#: The window ends within this fraction of the ROI's extent along the normal
#: (shorter side), so that the ESF is sampled over the whole window.
_TAIL_REACH = 0.95
#: Taper of a grown window, as a fraction of its flat half-width: a quarter
#: when it grew little (a compact LSF a little wider than its erf fit), as
#: long as the flat part when it grew to three times the short window or
#: more (a long-tailed response: a guard filter's 1/x ringing, whose cell
#: edge leaks through a short taper; 0.005 at 0.85 w_cut on guard-on lattice
#: samples with a quarter, 0.001 with the long one), linear in between. When
#: the tails reach past the ROI, `_ROI_FLAT` is the flat fraction of the
#: longest window it holds (0.4: the long taper again, which keeps a guard's
#: drop from leaking below 0.85 w_cut; 0.003 there with half flat, 0.0016 with 0.4).
_TAIL_TAPER = 0.25
_TAIL_TAPER_LONG = 1.0
_TAIL_GROWTH = 3.0
_ROI_FLAT = 0.4

#: Relative convergence tolerance of the erf fit's second pass, and of its
#: first (which only places the second's band of samples and starts it).
_ERF_TOL = 1e-12
_ERF_TOL_FIRST = 1e-6


@dataclass(frozen=True, **_RECORD)
class _Samples:
    """The ROI's samples: values, positions about their centroid, lattice."""

    V: np.ndarray          # (h, w) values
    X: np.ndarray          # (h*w,) x - centroid
    Y: np.ndarray
    v: np.ndarray          # (h*w,) values
    centroid: np.ndarray   # (2,)
    origin: np.ndarray     # position of sample (0, 0) of the ROI (lattice fit)
    r1: np.ndarray         # lattice step along a ROI row (next column)
    r2: np.ndarray         # lattice step along a ROI column (next row)
    spacing: float
    lattice: bool          # positions on a lattice (within 1e-6 spacing)
    grid: bool             # the pixel grid of an ordinary image
    int_limits: tuple | None
    XY: np.ndarray | None = None   # (2, h*w): X and Y as the rows of one array (one product per distance)
    code: float | None = None      # one integer code in the values' units (None: not integer codes)


def _samples(V, P, *, grid, origin=None, pixel_size=1.0, int_limits=None, code=None):
    """Gather the ROI's samples and the lattice they sit on (`int_limits`, `code`: as `_integer_codes` gives them).

    `P` holds (h, w, 2) positions; on a pixel grid `origin` and `pixel_size`
    give the lattice directly (and `P` may be None: the positions are
    ``origin + (col, row) pixel_size``), otherwise it is an affine fit to `P`.
    """
    h, w = V.shape
    if grid:
        p = float(pixel_size)
        o, r1, r2, resid = np.asarray(origin, dtype=float), np.array([p, 0.0]), np.array([0.0, p]), 0.0
    else:
        o, r1, r2, resid = _affine_fit(P)
    area = abs(r1[0] * r2[1] - r1[1] * r2[0])
    if not area > 0:
        raise ValueError("positions must span a 2-D region (they are collinear)")
    spacing = float(pixel_size) if grid else math.sqrt(area)
    lattice = resid <= 1e-6 * spacing * max(1.0, math.sqrt(w * h))
    XY = np.empty((2, h * w))
    if grid and P is None:
        cen = o + 0.5 * p * np.array([w - 1.0, h - 1.0])
        XY[0].reshape(h, w)[:] = o[0] + p * np.arange(w) - cen[0]
        XY[1].reshape(h, w)[:] = (o[1] + p * np.arange(h) - cen[1])[:, None]
    else:
        # the centroid as two dot products (a strided mean over (n, 2) is several times slower)
        Pf = P.reshape(-1, 2)
        ones = np.full(Pf.shape[0], 1.0 / Pf.shape[0])
        cen = np.array([ones @ Pf[:, 0], ones @ Pf[:, 1]])
        np.subtract(Pf[:, 0], cen[0], out=XY[0])
        np.subtract(Pf[:, 1], cen[1], out=XY[1])
    return _Samples(V=V, X=XY[0], Y=XY[1], v=V.ravel(),
                    centroid=cen, origin=o, r1=r1, r2=r2, spacing=spacing, lattice=bool(lattice),
                    grid=bool(grid), int_limits=int_limits, XY=XY, code=code)


@dataclass(frozen=True, **_RECORD)
class _Located:
    """First estimate of the edge (`_locate`)."""

    phi: float      # normal angle, radians, pointing to the bright side
    rho: float      # offset of the line from the centroid along the normal
    rows: int       # rows (or columns) of the ROI whose centroids fit the line
    low: float      # robust levels (2nd and 98th percentiles)
    high: float
    noise: float    # first noise figure (adjacent-sample differences)


def _locate(S):
    """Stage 1, locate: robust levels, a first noise figure and the edge line.

    Per-row gradient centroids and a robust line fit in index space
    (`_initial_edge`), mapped to physical coordinates through the lattice,
    oriented from the dark to the bright side.

    Raises
    ------
    ValueError
        If the ROI is flat, its contrast is below `_MIN_CONTRAST_TO_NOISE`
        times the noise, or the edge is too short.
    """
    V = S.V
    lo0, hi0 = _percentiles(V.ravel(), (2.0, 98.0))
    dx = np.diff(V, axis=1)
    adx = np.abs(dx).ravel()
    adx_sum = float(adx.sum())
    noise0 = _noise_of_differences(adx)
    del adx
    if not hi0 - lo0 > 0:
        raise ValueError("no edge in the ROI: it is flat")
    if hi0 - lo0 < _MIN_CONTRAST_TO_NOISE * noise0:
        raise ValueError(
            f"no edge in the ROI: contrast {hi0 - lo0:.4g} is below {_MIN_CONTRAST_TO_NOISE:g}x "
            f"the noise {noise0:.4g}"
        )
    transposed, a, b, n_rows, i_lo, i_hi = _initial_edge(V, dx, adx_sum)
    del dx

    def to_xy(i, j):
        if transposed:  # the array analysed was V.T: its rows are V's columns
            i, j = j, i
        return S.origin + j * S.r1 + i * S.r2

    pa, pb = to_xy(i_lo, a + b * i_lo), to_xy(i_hi, a + b * i_hi)
    t = pb - pa
    t = t / np.hypot(*t)
    nrm = np.array([-t[1], t[0]])
    rho = float(nrm @ (pa - S.centroid))
    d = _distance(S, math.atan2(nrm[1], nrm[0]), rho)
    pos, neg = d > 0, d < 0
    if not (pos.any() and neg.any()):
        raise ValueError("edge too short: no line through the ROI separates two sides")
    if S.v[pos].mean() < S.v[neg].mean():
        nrm, rho = -nrm, -rho
    return _Located(phi=math.atan2(nrm[1], nrm[0]), rho=rho, rows=n_rows, low=float(lo0), high=float(hi0),
                    noise=float(noise0))


def _initial_edge(V, dx=None, abs_dx_sum=None):
    """Per-row gradient centroids and a robust line fit, in index space.

    `dx` may give ``np.diff(V, axis=1)`` and `abs_dx_sum` the sum of its
    magnitudes (computed otherwise).
    Returns (transposed, a, b, n_rows, i_first, i_last): the edge runs along
    j = a + b i in the (possibly transposed) array, fitted on n_rows rows
    from i_first to i_last.
    """
    dx = np.diff(V, axis=1) if dx is None else dx
    if abs_dx_sum is None:
        abs_dx_sum = float(np.abs(dx).sum())
    dy = np.diff(V, axis=0)
    gx = abs_dx_sum / max(V.shape[1] - 1, 1) / V.shape[0]
    gy = float(np.add.reduce(np.abs(dy).ravel())) / max(V.shape[0] - 1, 1) / V.shape[1]
    transposed = bool(gy > gx)
    A = V.T if transposed else V
    R, C = A.shape
    if C < 4 or R < 2:
        raise ValueError(f"the ROI is too small to hold an edge: {V.shape[1]} x {V.shape[0]} samples")
    D = dy.T if transposed else dx   # np.diff(A, axis=1)
    del dx, dy
    if D.sum() < 0:
        D = -D
    Ds = D.copy()
    if C > 4:
        # 1-2-1 smoothing along the row: Ds = (D[:-2] + 2 D[1:-1] + D[2:]) / 4
        mid = Ds[:, 1:-1]
        mid += D[:, :-2]
        mid += D[:, 1:-1]
        mid += D[:, 2:]
        mid *= 0.25
    k = np.argmax(Ds, axis=1)
    peak = Ds[np.arange(R), k]
    hw = 4
    idx = k[:, None] + np.arange(-hw, hw + 1)[None, :]
    inside = (idx >= 0) & (idx < C - 1)
    idxc = np.clip(idx, 0, C - 2)
    wts = np.where(inside, np.maximum(D[np.arange(R)[:, None], idxc], 0.0), 0.0)
    tot = wts.sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        jc = (wts * (idxc + 0.5)).sum(axis=1) / tot
    good = (tot > 0) & (peak > 0.3 * _median(peak[peak > 0])) if np.any(peak > 0) else np.zeros(R, bool)
    good &= (k >= 1) & (k <= C - 3)
    rows = np.nonzero(good)[0]
    if rows.size < _MIN_EDGE_ROWS:
        raise ValueError(
            f"edge too short: it crosses only {rows.size} rows of the ROI "
            f"(at least {_MIN_EDGE_ROWS} are needed)"
        )
    i = rows.astype(float)
    j = jc[rows]
    keep = np.ones(i.size, bool)
    for _ in range(3):
        b, a = _line_fit(i[keep], j[keep])
        r = j - (a + b * i)
        mad = 1.4826 * _median(np.abs(r[keep] - _median(r[keep])))
        new = np.abs(r) <= max(3.0 * mad, 0.75)
        if new.sum() < _MIN_EDGE_ROWS or np.array_equal(new, keep):
            break
        keep = new
    b, a = _line_fit(i[keep], j[keep])
    return transposed, float(a), float(b), int(keep.sum()), float(i[keep].min()), float(i[keep].max())


def _distance(S, phi, rho):
    """Signed distance of every sample to the line n(phi).(x - centroid) = rho."""
    if S.XY is not None:  # one product, one array
        d = np.array([math.cos(phi), math.sin(phi)]) @ S.XY
    else:
        d = math.cos(phi) * S.X
        d += math.sin(phi) * S.Y
    d -= rho
    return d


def _within(d, lim):
    """``|d| < lim`` without a float temporary the size of `d`."""
    m = d < lim
    m &= d > -lim
    return m


@dataclass(frozen=True, **_RECORD)
class _Edge:
    """The edge line and erf model fitted to the samples (`_fit_edge`)."""

    phi: float
    rho: float
    low: float
    high: float
    width: float    # erf sigma s, length units

    @property
    def contrast(self):
        return self.high - self.low


def _fit_edge(S, loc):
    """Stage 2, fit the edge: erf model on every sample near the line, twice.

    A band of ``3 s + 4 p`` then ``4 s + 2 p`` about the line (``s`` the
    width of the previous pass, starting at the sample spacing ``p``).

    Raises
    ------
    ValueError
        If fewer than 20 samples lie near the edge, or the fitted transition
        is wider than the ROI's extent along the normal over
        `_MAX_WIDTH_FRACTION` (a gradient, not an edge).
    """
    spacing = S.spacing
    phi, rho, s, lo, hi = loc.phi, loc.rho, spacing, loc.low, loc.high
    d = _distance(S, phi, rho)
    # the first pass only places the second's band (and starts it): a looser tolerance
    for band, tol in ((3.0 * s + 4.0 * spacing, _ERF_TOL_FIRST), (None, _ERF_TOL)):
        lim = band if band is not None else 4.0 * s + 2.0 * spacing
        sel = _within(d, lim)
        n_sel = int(np.count_nonzero(sel))
        if n_sel < 20:
            raise ValueError(f"edge too short: only {n_sel} samples lie near it")
        phi, rho, lo, hi, s = _erf_fit((S.X[sel], S.Y[sel]), S.v[sel], phi, rho, lo, hi, s, tol=tol)
        d = _distance(S, phi, rho)
    if hi < lo:
        phi, rho, lo, hi = phi + math.pi, -rho, hi, lo
        d = -d
    s = max(s, 0.05 * spacing)
    span = float(d.max() - d.min())
    if s > span / _MAX_WIDTH_FRACTION:
        raise ValueError(
            f"no edge in the ROI: the fitted transition (erf width {s:.4g}) is not short against the ROI's "
            f"extent {span:.4g} along its normal (a gradient, or an edge too blurred for this ROI)"
        )
    return _Edge(phi=phi, rho=rho, low=lo, high=hi, width=s)


def _erf_fit(xy, v, phi, rho, lo, hi, s, *, tol=1e-12):
    """Least-squares fit of lo + (hi - lo) Phi(d / s), d = n(phi).xy - rho.

    Levenberg-Marquardt on the five parameters with the analytic Jacobian
    (Marquardt's diagonal scaling), stopped when a step changes the
    parameters or the cost by less than `tol` relative.
    """
    x, y = xy
    J = np.empty((5, v.size))

    def evaluate(p):
        ph, rh, l, h, ss = p
        sa = abs(ss) + 1e-12
        c, sn = math.cos(ph), math.sin(ph)
        z = x * (c / sa)
        z += y * (sn / sa)
        z -= rh / sa
        cdf = _norm_cdf(z)
        r = cdf * (h - l)
        r += l
        r -= v
        dm = z * z
        dm *= -0.5
        np.exp(dm, out=dm)
        dm *= (h - l) * (_INV_SQRT_2PI / sa)
        tt = y * c
        tt -= x * sn
        np.multiply(dm, tt, out=J[0])
        np.negative(dm, out=J[1])
        np.subtract(1.0, cdf, out=J[2])
        J[3] = cdf
        np.multiply(dm, z, out=J[4])
        if ss >= 0:
            J[4] *= -1.0
        return r, J @ J.T, J @ r

    p = np.array([phi, rho, lo, hi, s], dtype=float)
    r, A, g = evaluate(p)
    cost = float(r @ r)
    lam = 1e-3
    for _ in range(200):
        dA = A.diagonal().copy()
        dA[dA <= 0] = 1.0
        damped = A.copy()
        damped.flat[::6] += lam * dA   # A + lam diag(dA): the 5 x 5 diagonal, every 6th entry
        try:
            step = np.linalg.solve(damped, -g)
        except np.linalg.LinAlgError:
            lam *= 10.0
            continue
        # the fall of the cost the linear model predicts for this step: when it
        # is negligible with little damping, the fit has converged (no evaluation needed)
        predicted = float(-(step @ g)) - 0.5 * float(step @ (A @ step))
        if lam <= 1e-3 and predicted <= tol * cost:
            break
        p_new = p + step
        r_new, A_new, g_new = evaluate(p_new)
        cost_new = float(r_new @ r_new)
        if cost_new <= cost:
            # converged: the step is negligible, or the cost no longer falls and
            # the linear model predicts no further fall (MINPACK's xtol, ftol)
            small = bool(np.all(np.abs(step) <= tol * (np.abs(p) + 1e-12))) or (
                cost - cost_new <= tol * cost and predicted <= tol * cost)
            p, r, A, g, cost = p_new, r_new, A_new, g_new, cost_new
            lam = max(lam * 0.1, 1e-15)
            if small:
                break
        elif predicted <= tol * cost:
            break  # at the minimum to rounding: the step's rise is the cost's rounding error
        else:
            lam *= 10.0
            if lam > 1e15:
                break
    ph, rh, l, h, ss = p
    return float(ph), float(rh), float(l), float(h), float(abs(ss))


def _check_single_edge(S, fit, d):
    """Stage 2b: refuse a ROI whose far field holds another feature.

    Raises
    ------
    ValueError
        If more than `_TWO_EDGE_FRACTION` of the samples on either side,
        beyond ``4 s + 2 p`` from the edge, deviate from that side's level by
        more than `_TWO_EDGE_LEVEL` of the contrast.
    """
    lim = 4.0 * fit.width + 2.0 * S.spacing
    far = (d > lim) | (d < -lim)
    for side, level in ((d > 0, fit.high), (d < 0, fit.low)):
        m = far & side
        if m.sum() >= 20:
            off = np.abs(S.v[m] - level) > _TWO_EDGE_LEVEL * fit.contrast
            if off.mean() > _TWO_EDGE_FRACTION:
                raise ValueError(
                    "the ROI holds more than one edge: "
                    f"{100 * off.mean():.0f}% of the samples away from the fitted edge are not on its plateau; "
                    "choose a ROI around a single edge"
                )


@dataclass(frozen=True, **_RECORD)
class _Window:
    """The LSF window (`_choose_window`): flat to `flat`, cosine taper `taper`."""

    flat: float
    taper: float
    tails: float | None = None   # where the ESF still approaches its plateaus, when past the ROI
    reach: float | None = None   # the longest extent the ROI holds along the normal

    @property
    def total(self):
        return self.flat + self.taper


def _choose_window(S, fit, d, noise0, *, window=None, taper=None):
    """Stage 4, window: the Tukey window's flat half-width and taper.

    Default: from the edge width, shorter when the contrast-to-noise ratio
    is low, then grown as far as the ESF still approaches its plateaus
    (`_tail_extent`), bounded by the ROI. An explicit `window` sets the flat
    part (taper ``max(window / 4, 1.5 s + p / 2)``); an explicit `taper`
    overrides the taper either way.
    """
    s, spacing, contrast = fit.width, S.spacing, fit.contrast
    # The short window trades truncation bias against noise: with a clean edge
    # (contrast-to-noise >= 1000) it stays flat to 3 s and tapers over 1.5 s;
    # with noise of 1 % of the contrast (CNR 100) it shrinks to 2.5 s + s,
    # which cuts the noise by ~20 % for a bias below 0.003 on a Gaussian LSF.
    q = float(np.clip(math.log10(max(contrast / max(noise0, 1e-300), 1.0)) - 2.0, 0.0, 1.0))
    tails = reach = None
    if window is None:
        W = (2.5 + 0.5 * q) * s + 0.25 * (1.0 + q) * spacing
        tp = (1.0 + 0.5 * q) * s + 0.25 * (1.0 + q) * spacing
        # then grow it as far as the ESF still approaches its plateaus
        # (long-tailed responses: diffraction, a guard filter's ringing)
        ext, reach_roi = _tail_extent(d, S.v, W, spacing, contrast, noise0)
        if ext > W:
            grown = float(np.clip((ext / W - 1.0) / (_TAIL_GROWTH - 1.0), 0.0, 1.0))
            W = ext
            tp = max(tp, (_TAIL_TAPER + (_TAIL_TAPER_LONG - _TAIL_TAPER) * grown) * ext)
            if W + tp > reach_roi:
                tails, reach = ext, reach_roi
                W, tp = _ROI_FLAT * reach_roi, (1.0 - _ROI_FLAT) * reach_roi
        if W + tp > reach_roi:
            # the ROI does not hold even the short window of the edge's width: beyond the samples the spline
            # runs on as a polynomial (it may rise without bound), so the window shrinks, flat and taper
            # alike, to the longest the ROI holds
            tails, reach = W + tp, reach_roi
            W, tp = W * reach_roi / (W + tp), tp * reach_roi / (W + tp)
    else:
        W = float(window)
        tp = max(0.25 * W, 1.5 * s + 0.5 * spacing)
    if taper is not None:
        tp = float(taper)
    return _Window(flat=float(W), taper=float(tp), tails=tails, reach=reach)


def _tail_extent(d, v, w0, spacing, contrast, noise):
    """How far from the edge the ESF still approaches its plateaus.

    On each side the samples beyond `w0` are grouped in bins of growing width
    (ratio `_TAIL_BIN_RATIO`, at least one sample spacing) and each bin's
    samples are compared with the side's far plateau (the mean of the outer
    `_TAIL_PLATEAU` of the side's extent), bin by bin (`_side_tail`): a bin
    is still on the tail when its mean deviates by more than ``_TAIL_LEVEL``
    of the contrast and by more than ``_TAIL_SIGMAS`` standard errors, or
    when the means of its fine bins (a quarter spacing wide) do, in mean
    square: the second catches ringing tails, which a bin's mean averages
    out. The noise is the scatter of the samples within the fine bins
    (`noise`, the ROI's first figure, when there are too few).

    Returns (extent, reach): the distance beyond which every bin is on the
    plateau (at least `w0`), and the distance to the ROI's border along the
    normal on the shorter side (the longest window the ROI can hold).
    """
    reach = _TAIL_REACH * min(float(d.max()), float(-d.min()))
    extent = w0
    for sgn in (1.0, -1.0):
        sel = d > w0 if sgn > 0 else d < -w0
        a, va = sgn * d[sel], v[sel]
        if a.size < 20:
            continue
        extent = max(extent, _side_tail(a, va, w0, spacing, _TAIL_LEVEL * contrast, noise))
    return extent, reach


def _side_tail(a, va, w0, spacing, level, noise):
    """`_tail_extent` on one side: how far beyond `w0` the ESF still approaches its plateau.

    `a` holds the samples' distances into the side (all beyond `w0`), `va`
    their values. Returns `w0` when every bin is on the plateau, the side's
    farthest distance when the tail reaches the plateau region.

    Each coarse bin is cut into fine bins of a quarter sample spacing (eight
    to a period at the samples' Nyquist frequency). Their means against the
    plateau hold the ESF's structure in `a`, ringing included; the scatter
    within them is the noise, with whatever varies along the edge rather
    than with the distance (the texture of a restored product, aliasing).
    A coarse bin is on the tail when its mean deviates by more than `level`
    and `_TAIL_SIGMAS` standard errors, or when the mean square of its fine
    bins' means beyond what the noise gives exceeds ``level^2`` and is
    `_TAIL_SIGMAS` standard deviations of a chi-square above it.
    """
    top = float(a.max())
    inner = top * (1.0 - _TAIL_PLATEAU)
    far = a >= inner
    n_far = int(np.count_nonzero(far))
    if inner <= w0 or n_far < 10:
        return w0
    plateau = float(va[far].mean())
    edges = [w0]
    while edges[-1] < inner:
        edges.append(min(inner, max(edges[-1] * _TAIL_BIN_RATIO, edges[-1] + spacing)))
    edges = np.asarray(edges)
    near = ~far
    an, r = a[near], va[near] - plateau
    fine_w = 0.25 * spacing
    j = ((an - w0) / fine_w).astype(np.intp)
    n_fine = math.ceil((inner - w0) / fine_w) + 1
    cnt_f = np.bincount(j, minlength=n_fine)
    tot_f = np.bincount(j, weights=r, minlength=n_fine)
    sq_f = np.bincount(j, weights=r * r, minlength=n_fine)
    kc = np.clip(np.searchsorted(edges, w0 + (np.arange(n_fine) + 0.5) * fine_w, side="right") - 1,
                 0, edges.size - 2)
    nb = np.bincount(kc, weights=cnt_f, minlength=edges.size - 1)
    have_f = cnt_f > 0
    between_f = np.zeros(n_fine)
    between_f[have_f] = tot_f[have_f] ** 2 / cnt_f[have_f]
    between = np.bincount(kc, weights=between_f, minlength=edges.size - 1)      # sum n_j m_j^2
    k = np.bincount(kc, weights=have_f.astype(float), minlength=edges.size - 1)  # fine bins holding samples
    within = np.bincount(kc, weights=sq_f, minlength=edges.size - 1) - between
    tot = np.bincount(kc, weights=tot_f, minlength=edges.size - 1)
    have = nb > 0
    nb, k, between, within, tot = nb[have], k[have], between[have], within[have], tot[have]
    dof = nb - k
    within = np.maximum(within, 0.0)
    pooled = float(within.sum() / dof.sum()) if dof.sum() >= _TAIL_DOF else noise * noise
    var = np.where(dof >= _TAIL_DOF, within / np.maximum(dof, 1.0), pooled)
    var = np.maximum(var, max((1e-12 * level) ** 2, 1e-300))   # a floor relative to the data: no overflow at 2^62
    # a slow approach shows in the bin's mean; a ringing tail (which the
    # mean averages out) in its fine bins' means beyond the noise's
    dev = np.abs(tot / nb)
    excess = (between - var * (k + nb / n_far)) / nb
    # the fine means' chi-square (k degrees of freedom, the plateau's own
    # error taken out), its upper tail by the Wilson-Hilferty cube root
    chi = np.maximum(between / var - nb / n_far, 0.0) / k
    z = (np.cbrt(chi) - (1.0 - 2.0 / (9.0 * k))) / np.sqrt(2.0 / (9.0 * k))
    off = (dev > np.maximum(level, _TAIL_SIGMAS * np.sqrt(var * (1.0 / nb + 1.0 / n_far)))) | (
        (excess > level * level) & (z > _TAIL_SIGMAS))
    off = np.nonzero(off)[0]
    if not off.size:
        return w0
    last = np.nonzero(have)[0][off[-1]]
    # still on the tail next to the plateau region: the tail reaches the ROI's border
    return top if last == edges.size - 2 else float(edges[last + 1])
