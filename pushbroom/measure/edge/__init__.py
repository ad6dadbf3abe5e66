"""Slanted-edge MTF on pixel grids and on pushbroom sampling lattices.

The ISO 12233 slanted-edge (e-SFR) method rebuilds the edge-spread function
(ESF) from samples at many sub-sample phases, so it measures the
*pre-sampling* transfer along the edge normal (docs/theory.md sec. 7). This module
follows it where it is sound and departs from it where it is not:

* **Sample positions are physical.** An ordinary image has its samples on the
  pixel grid (``x = col p``, ``y = row p``); lattice samples (the charge of
  `pushbroom.simulate`) come with their positions, and the distance of each
  sample to the edge is measured in the lattice's own length unit.
* **The edge is fitted, not just located.** Per-row gradient centroids and a
  robust line fit give a first estimate; a least-squares fit of an erf ESF
  model to every sample near the edge, then a Gauss-Newton refinement of the
  edge line against the measured ESF itself, give the angle and offset to
  sub-sample accuracy (the second pass removes the bias of the erf model for
  non-Gaussian line spreads).
* **No fixed 4x binning.** The ESF is fitted by penalised least squares with
  a cubic B-spline on a uniform knot grid whose spacing follows the phase
  coverage actually reached; the MTF is the exact Fourier transform of the
  fitted spline's derivative, so there is no finite-difference or bin-width
  response to correct. When the projected sample positions are degenerate
  (the edge lies along a short lattice vector: 45 deg or 26.57 deg on a square
  grid), the samples fall on a uniform 1-D grid of spacing ``h``: their exact
  ESF values are differenced and divided by the difference filter's response
  ``sinc(f h)``; what is left is the aliasing that such a sampling cannot
  avoid (reported in the warnings).
* **A window that does not bias.** The line-spread function is multiplied by
  a Tukey window that is flat over the LSF's support and tapers only where
  the LSF is negligible, so it cuts noise without reshaping the response.
  The support is read from the data: the fitted edge width for a compact
  LSF (a little shorter when the noise estimate is high), grown to where
  the ESF's distance-binned means reach their far plateaus within noise for
  long-tailed responses (the 1/x^2 tails of diffraction, the ringing of an
  ideal guard filter), bounded by the ROI. ``window=`` and ``taper=``
  override it.
* **Noise-power debiasing.** ``|MTF|^2`` of a noisy edge is biased upwards by
  the estimator's noise power, which the fit knows (noise estimate times the
  coefficients' covariance); it is subtracted before the square root.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from pushbroom._shared.checks import non_negative, positive

__all__ = ["EdgeMTF", "measure", "find_edges", "measure_edges", "FoundEdge", "EdgeSearch", "MeasuredEdge",
           "EdgeSurvey"]

#: Whole-image edge search and measurement live in `pushbroom.measure.edge._find`
#: (it needs OpenCV); imported on first use.
_FIND_NAMES = ("find_edges", "measure_edges", "FoundEdge", "EdgeSearch", "MeasuredEdge", "EdgeSurvey")


def __getattr__(name):
    if name in _FIND_NAMES:
        from pushbroom.measure.edge import _find as _edge_find

        return getattr(_edge_find, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")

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

#: Positions closer than this (times the sample spacing) are one phase.
_CLUSTER_TOL = 1e-5

#: Finest and coarsest B-spline knot spacing, in units of the sample spacing.
_KNOT_MIN = 1.0 / 8.0
_KNOT_MAX = 1.0 / 2.5

#: Third-difference penalty of the spline fit, relative to the mean number
#: of samples per knot interval: it only decides the fit where there are no
#: data; elsewhere its effect on the MTF is below 1e-4 for f <= 1/(2 knot).
_PENALTY = 1e-3

#: Below this oversampling (sample spacing / largest phase gap) the
#: measurement is flagged.
_MIN_OVERSAMPLING = 4.0

#: Contrast-to-noise ratio below which the MTF's upper end is flagged.
_LOW_CNR = 50.0

#: Adaptive window (`_tail_extent`): the ESF counts as on its plateau when a
#: bin's mean is within this fraction of the contrast of the far plateau
#: (a 1/x^2 LSF tail beyond the window then biases the MTF by at most about
#: twice this) and within `_TAIL_SIGMAS` standard errors of it.
_TAIL_LEVEL = 2e-4
_TAIL_SIGMAS = 5.0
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

#: Lattice samples: "MTF at Nyquist" is read this far inside the sampling
#: cutoff (fractions of it), where the window resolves the guard's drop.
_NYQ_INSIDE = (0.8, 0.98)

#: Frequencies in the default output grid.
_N_FREQ = 129

#: Relative convergence tolerance of the erf fit's second pass, and of its
#: first (which only places the second's band of samples and starts it).
_ERF_TOL = 1e-12
_ERF_TOL_FIRST = 1e-6

_SQRT_HALF = math.sqrt(0.5)
_INV_SQRT_2PI = 1.0 / math.sqrt(2.0 * math.pi)


@dataclass(frozen=True)
class EdgeMTF:
    """Result of a slanted-edge measurement (`measure`).

    Attributes
    ----------
    frequency : (F,) ndarray
        Spatial frequency along the edge normal, cycles per length unit.
    mtf : (F,) ndarray
        Modulation transfer along the normal, 1 at zero frequency.
    normal_angle : float
        Direction of the edge normal (pointing from the dark to the bright
        side), degrees from the image +x axis (counter-clockwise towards +y).
    edge_point : (2,) ndarray
        A point of the fitted edge line (x, y), length units: the foot of the
        perpendicular from the centroid of the ROI's samples.
    esf_position, esf : ndarray
        The fitted edge-spread function (image units) against the signed
        distance to the edge (length units, positive on the bright side).
    lsf_position, lsf : ndarray
        Its derivative divided by the contrast (unit area), per length unit.
    mtf50 : float
        Lowest frequency where the MTF falls to 0.5 (nan if it does not
        within the frequency range).
    nyquist : float
        ``1/(2p)`` for an image on the pixel grid; for lattice samples the
        sampling cutoff along the normal (the distance to the edge of the
        lattice's guard cell, as `pushbroom.theory.cutoff`).
    mtf_at_nyquist : float
        The MTF at `nyquist` for an image on its pixel grid. For lattice
        samples the MTF just inside the sampling cutoff, read at
        ``nyquist - 2 / (window + taper)`` (within [0.8, 0.98] of it): a
        guard-filtered response drops to zero at the cutoff itself, and the
        window resolves that drop to about ``2 / (window + taper)``.
        `nyquist_label` says where it was read.
    cutoff, mtf_at_cutoff : float
        The distance from the origin to the guard-cell edge along the normal
        (for a pixel grid, the square cell ``|w_x|, |w_y| < 1/(2p)``) and the
        MTF there (nan if the samples are not on a lattice).
    edge_angle : float
        Angle between the edge and the nearest lattice row (pixel row or
        column for a grid), degrees in [0, 45] for a square grid.
    oversampling : float
        Sample spacing divided by the largest gap between the projected
        sample positions near the edge (ISO 12233 aims at 4).
    sample_spacing : float
        The sample spacing used as reference: ``p`` for a grid, the square
        root of the lattice cell area otherwise, length units.
    knot_spacing : float
        Spacing of the ESF representation (spline knots, or the degenerate
        sample grid), length units.
    method : str
        ``"spline"`` (penalised B-spline ESF) or ``"degenerate"`` (projected
        positions on a uniform 1-D grid).
    empty_bins : int
        Knot intervals (or grid nodes) inside the window that hold no sample.
    levels : (2,) ndarray
        Fitted dark and bright levels, image units.
    contrast : float
        ``levels[1] - levels[0]``.
    noise : float
        Robust standard deviation of the samples about the fitted ESF.
    window : float
        Half-width of the flat part of the LSF window, length units (the
        cosine taper adds `taper`).
    taper : float
        Length of the window's cosine taper, length units.
    samples : int
        Samples used for the ESF.
    warnings : tuple of str
        Reasons the measurement may not be trusted (empty when it can).
    nyquist_label : str
        Where `mtf_at_nyquist` was read (``"1/(2p)"``, or the frequency just
        inside the sampling cutoff for lattice samples).
    """

    frequency: np.ndarray
    mtf: np.ndarray
    normal_angle: float
    edge_point: np.ndarray
    esf_position: np.ndarray
    esf: np.ndarray
    lsf_position: np.ndarray
    lsf: np.ndarray
    mtf50: float
    nyquist: float
    mtf_at_nyquist: float
    cutoff: float
    mtf_at_cutoff: float
    edge_angle: float
    oversampling: float
    sample_spacing: float
    knot_spacing: float
    method: str
    empty_bins: int
    levels: np.ndarray
    contrast: float
    noise: float
    window: float
    taper: float
    samples: int
    warnings: tuple
    nyquist_label: str = ""

    def at(self, frequency):
        """The measured MTF interpolated at `frequency` (cycles per length unit).

        Examples
        --------
        >>> from pushbroom import targets
        >>> m = measure(targets.edge(64, normal=5.0, sigma=1.0))
        >>> round(float(m.at(0.0)), 6)
        1.0
        """
        return np.interp(np.asarray(frequency, dtype=float), self.frequency, self.mtf)


# ----------------------------------------------------------------------------- helpers
def _parse_roi(roi, shape):
    if roi is None:
        return 0, 0, shape[1], shape[0]
    try:
        x, y, w, h = (int(v) for v in roi)
    except (TypeError, ValueError):
        raise ValueError(f"roi must be four integers (x, y, width, height), got {roi!r}") from None
    if w <= 0 or h <= 0 or x < 0 or y < 0 or x + w > shape[1] or y + h > shape[0]:
        raise ValueError(
            f"roi must lie inside the image of {shape[1]} x {shape[0]} samples "
            f"(x, y, width, height with positive size), got {roi!r}"
        )
    return x, y, w, h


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
    for a in range(4):
        ia = k0 + a  # coefficient index of weight a (k0 - 1 + a, shifted by 1)
        rhs += np.bincount(ia, weights=w[a] * y, minlength=n_coef)
        for b in range(a, 4):
            acc = np.bincount(ia, weights=w[a] * w[b], minlength=n_coef)
            # M[ia, ia + (b - a)] lives in column ia + (b - a), row 3 - (b - a)
            off = b - a
            band[3 - off, off:] += acc[: n_coef - off]
    per = max(u.size / max(n_coef - 3, 1), 1.0)
    # third-difference penalty D3^T D3 (stencil -1, 3, -3, 1)
    d3 = np.array([-1.0, 3.0, -3.0, 1.0])
    pen = np.zeros((4, n_coef))
    nr = n_coef - 3
    for a in range(4):
        for b in range(a, 4):
            pen[3 - (b - a), b:b + nr] += d3[a] * d3[b]
    band += (_PENALTY * per) * pen
    factor = _banded_ldl(band)
    coef = _ldl_solve(factor, rhs)
    counts = np.bincount(k0, minlength=n_coef)
    return coef, counts, factor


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
    for j in range(n):
        # L[j, j-3], L[j, j-2], L[j, j-1] from M[j-k, j] and the earlier rows
        a3 = m3[j] / d3 if j >= 3 else 0.0
        a2 = ((m2[j] - a3 * d3 * q1) / d2) if j >= 2 else 0.0
        a1 = ((m1[j] - a2 * d2 * p1 - a3 * d3 * p2) / d1) if j >= 1 else 0.0
        dj = m0[j] - a1 * a1 * d1 - a2 * a2 * d2 - a3 * a3 * d3
        l1[j], l2[j], l3[j], dd[j] = a1, a2, a3, dj
        d3, d2, d1 = d2, d1, dj
        q1, p1, p2 = p1, a1, a2
    return (l1, l2, l3), dd


def _ldl_forward(factor, rhs, *, overwrite=False):
    """``y = L^-1 rhs`` for an `_banded_ldl` factor; `rhs` is (n,) or (n, K).

    With `overwrite`, a float (n, K) `rhs` is solved in place (one pass over
    it: the rows are read and written once, which is what costs at
    K ~ 260 columns).
    """
    (l1, l2, l3), _ = factor
    if overwrite and isinstance(rhs, np.ndarray) and rhs.dtype == float and rhs.ndim == 2:
        y = rhs
    else:
        y = np.array(rhs, dtype=np.result_type(rhs, float), copy=True)
    if y.ndim == 1:
        yl = y.tolist()
        y1 = y2 = y3 = 0.0   # y[j-1], y[j-2], y[j-3] (zero before the first row)
        for j in range(len(yl)):
            yj = yl[j] - l1[j] * y1 - l2[j] * y2 - l3[j] * y3
            yl[j] = yj
            y3, y2, y1 = y2, y1, yj
        return np.array(yl)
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
    y = _ldl_forward(factor, rhs).tolist()
    n = len(y)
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
    k0 = np.clip(np.floor(u).astype(np.intp), 0, coef.size - 4)
    t = u - k0
    w = _bspline_dweights(t) if derivative else _bspline_weights(t)
    return sum(w[a] * coef[k0 + a] for a in range(4))


def _tukey(x, flat, taper):
    ax = np.abs(x)
    w = np.ones_like(ax)
    if taper > 0:
        m = ax > flat
        w[m] = 0.5 * (1.0 + np.cos(np.pi * np.minimum((ax[m] - flat) / taper, 1.0)))
    else:
        w[ax > flat] = 0.0
    return w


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
    u = np.asarray(z, dtype=float) * (1.0 / _PHI_STEP) + _PHI_RANGE / _PHI_STEP
    np.clip(u, 0.0, val.size - 1.0, out=u)
    k = u.astype(np.intp)
    np.minimum(k, val.size - 2, out=k)
    u -= k
    out = c3.take(k)
    out *= u
    out += c2.take(k)
    out *= u
    out += c1.take(k)
    out *= u
    out += c0.take(k)
    return out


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
        dA = np.diag(A).copy()
        dA[dA <= 0] = 1.0
        try:
            step = np.linalg.solve(A + lam * np.diag(dA), -g)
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


def _tail_extent(d, v, w0, spacing, contrast, noise):
    """How far from the edge the ESF still approaches its plateaus.

    On each side the samples beyond `w0` are grouped in bins of growing width
    (ratio `_TAIL_BIN_RATIO`, at least one sample spacing) and each bin's
    samples are compared with the side's far plateau (the mean of the outer
    `_TAIL_PLATEAU` of the side's extent). A bin is still on the tail when
    its mean deviates by more than ``_TAIL_LEVEL`` of the contrast and by
    more than ``_TAIL_SIGMAS`` standard errors (from `noise`), or when its
    RMS deviation does (mean square beyond the noise's ``noise^2``, against
    ``_TAIL_SIGMAS`` standard errors of a mean square): the second catches
    ringing tails, which a bin's mean averages out. The noise is estimated
    from samples adjacent in distance beyond `w0` (`noise`, the ROI's first
    figure, when there are too few).

    Returns (extent, reach): the distance beyond which every bin is on the
    plateau (at least `w0`), and the distance to the ROI's border along the
    normal on the shorter side (the longest window the ROI can hold).
    """
    reach = _TAIL_REACH * min(float(d.max()), float(-d.min()))
    extent = w0
    # the noise of the tails from samples adjacent in distance: smooth (and
    # ringing) structure in d cancels there, white noise does not
    out = (d > w0) | (d < -w0)
    if np.count_nonzero(out) >= 20:
        # (one ROI-sized temporary at a time: fresh memory is what costs here)
        vo = v[out]
        order = _order(d[out])
        vs = vo[order]
        del vo, order
        dv = np.diff(vs)
        del vs
        noise = float(1.4826 * _median(np.abs(dv, out=dv), overwrite=True) / math.sqrt(2.0))
        del dv
    for sgn in (1.0, -1.0):
        sel = d > w0 if sgn > 0 else d < -w0
        a, va = sgn * d[sel], v[sel]
        if a.size < 20:
            continue
        top = float(a.max())
        inner = top * (1.0 - _TAIL_PLATEAU)
        far = a >= inner
        if inner <= w0 or far.sum() < 10:
            continue
        plateau = float(va[far].mean())
        n_far = int(far.sum())
        edges = [w0]
        while edges[-1] < inner:
            edges.append(min(inner, max(edges[-1] * _TAIL_BIN_RATIO, edges[-1] + spacing)))
        edges = np.asarray(edges)
        k = np.searchsorted(edges, a[~far], side="right") - 1
        k = np.clip(k, 0, edges.size - 2)
        cnt = np.bincount(k, minlength=edges.size - 1)
        r = va[~far] - plateau
        tot = np.bincount(k, weights=r, minlength=edges.size - 1)
        sq = np.bincount(k, weights=r * r, minlength=edges.size - 1)
        have = cnt > 0
        nb = cnt[have]
        # a slow approach shows in the bin's mean; a ringing tail (which the
        # mean averages out) in its mean square beyond the noise's
        dev = np.abs(tot[have] / nb)
        excess = sq[have] / nb - noise * noise
        level = _TAIL_LEVEL * contrast
        off = (dev > np.maximum(level, _TAIL_SIGMAS * noise * np.sqrt(1.0 / nb + 1.0 / n_far))) | (
            excess > np.maximum(level * level, _TAIL_SIGMAS * noise * noise * np.sqrt(2.0 / nb)))
        off = np.nonzero(off)[0]
        if off.size:
            last = np.nonzero(have)[0][off[-1]]
            # still on the tail next to the plateau region: the tail reaches the ROI's border
            extent = max(extent, top if last == edges.size - 2 else float(edges[last + 1]))
    return extent, reach


def _phases(n, step, f):
    """``exp(-2 pi i f k step)`` for k = 0..n-1, as an (n, F) array.

    Two small tables of exponentials, ``k = a B + b`` with ``B ~ sqrt(n)``:
    one complex product per entry instead of one exponential (the products'
    rounding error is a few units of 1e-16).
    """
    f = np.asarray(f, dtype=float)
    B = max(1, int(math.isqrt(max(n - 1, 0))) + 1)
    nA = -(-n // B)
    inner = np.exp(-2j * np.pi * step * np.outer(np.arange(B), f))        # (B, F)
    outer = np.exp(-2j * np.pi * step * B * np.outer(np.arange(nA), f))   # (nA, F)
    return (outer[:, None, :] * inner[None, :, :]).reshape(nA * B, f.size)[:n]


def _dtft(a, step, f):
    """``sum_k a_k exp(-2 pi i f k step)`` at every frequency `f` (real `a`).

    Split ``k = a B + b`` as in `_phases`: a (nA, B) x (B, F) product and a
    weighted sum over the outer index.
    """
    f = np.asarray(f, dtype=float)
    n = a.size
    B = max(1, int(math.isqrt(max(n - 1, 0))) + 1)
    nA = -(-n // B)
    A = np.zeros(nA * B)
    A[:n] = a
    inner = np.exp(-2j * np.pi * step * np.outer(np.arange(B), f))        # (B, F)
    outer = np.exp(-2j * np.pi * step * B * np.outer(np.arange(nA), f))   # (nA, F)
    part = A.reshape(nA, B) @ inner.real + 1j * (A.reshape(nA, B) @ inner.imag)
    return np.sum(part * outer, axis=0)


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


def _short_vectors(r1, r2, n=4):
    out = []
    for m in range(0, n + 1):
        for k in range(-n, n + 1):
            if (m == 0 and k <= 0) or math.gcd(m, abs(k)) != 1:
                continue
            out.append((m, k, m * r1 + k * r2))
    return out


# ----------------------------------------------------------------------------- stages
@dataclass(frozen=True)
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


def _samples(V, P, *, grid, origin=None, pixel_size=1.0, int_limits=None):
    """Gather the ROI's samples and the lattice they sit on.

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
                    grid=bool(grid), int_limits=int_limits, XY=XY)


@dataclass(frozen=True)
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
    noise0 = 1.4826 * _median(adx, overwrite=True) / math.sqrt(2.0)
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


@dataclass(frozen=True)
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


@dataclass(frozen=True)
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
    else:
        W = float(window)
        tp = max(0.25 * W, 1.5 * s + 0.5 * spacing)
    if taper is not None:
        tp = float(taper)
    return _Window(flat=float(W), taper=float(tp), tails=tails, reach=reach)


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


@dataclass(frozen=True)
class _ESF:
    """An ESF fitted to the projected samples (`_fit_esf`)."""

    method: str                 # "spline" or "degenerate"
    knot: float                 # knot spacing, or the degenerate grid spacing h
    position: np.ndarray        # knots (or grid nodes), length units
    value: np.ndarray           # the ESF there
    empty: int                  # empty knot intervals (grid nodes) inside the flat window
    step: float                 # smallest distinct gap between projected positions
    max_gap: float              # largest gap inside the flat window
    selected: np.ndarray        # (n,) bool: the samples used (inside the window)
    coef: np.ndarray | None = None      # spline coefficients (coefficient k centred at knot k - 1)
    factor: tuple | None = None         # LDL^T of the spline's normal matrix
    counts: np.ndarray | None = None    # samples per grid node (degenerate)

    def __call__(self, dd, *, derivative=False):
        """The ESF (or its slope, per length unit) at signed distances `dd`."""
        if self.method == "degenerate":
            if not derivative:
                return np.interp(dd, self.position, self.value)
            return np.interp(dd, self.position, np.gradient(self.value, self.position))
        n_int = self.position.size - 1
        u = np.clip((dd - self.position[0]) / self.knot, 0.0, n_int - 1e-9)
        out = _spline_eval(self.coef, u, derivative=derivative)
        return out / self.knot if derivative else out


def _phase_regime(dd, flat, total, spacing, knot_min):
    """Are the projected positions within the window on a uniform 1-D grid?

    Returns (degenerate, h, max_gap): h the smallest distinct gap, max_gap
    the largest gap inside the flat part.
    """
    inw = np.sort(dd[_within(dd, total)])
    gaps = np.diff(inw)
    tol = _CLUSTER_TOL * spacing
    distinct = gaps[gaps > tol]
    if distinct.size == 0:
        raise ValueError("edge too short: all samples project to one distance from the edge")
    hh = float(distinct.min())
    ratio = distinct / hh
    degenerate = hh > knot_min and bool(np.all(np.abs(ratio - np.round(ratio)) < 1e-3))
    central = inw[np.abs(inw) < flat]
    cg = np.diff(central)
    maxgap = float(cg.max()) if cg.size else float(distinct.max())
    return degenerate, hh, maxgap


def _fit_esf(S, d, win, knot_min):
    """Stage 3, ESF: the edge-spread function of the samples within the window.

    Degenerate phases (all projected positions on a uniform grid of spacing
    ``h``): the mean of the samples at each node (empty nodes interpolated).
    Otherwise a penalised least-squares cubic B-spline whose knot spacing is
    1.5 times the largest gap of the positions, within [`knot_min`,
    `_KNOT_MAX` p].
    """
    degenerate, hh, maxgap = _phase_regime(d, win.flat, win.total, S.spacing, knot_min)
    sel = _within(d, win.total)
    ds, vs = d[sel], S.v[sel]
    if degenerate:
        ref = ds[np.argmin(np.abs(ds))]
        kk = np.round((ds - ref) / hh).astype(np.intp)
        kmin = kk.min()
        kk -= kmin
        cnt = np.bincount(kk)
        sums = np.bincount(kk, weights=vs)
        nodes = ref + (np.arange(cnt.size) + kmin) * hh
        have = cnt > 0
        e = np.interp(nodes, nodes[have], sums[have] / cnt[have])
        empty = int(np.sum(~have & (np.abs(nodes) < win.flat)))
        return _ESF(method="degenerate", knot=hh, position=nodes, value=e, empty=empty, step=hh,
                    max_gap=maxgap, selected=sel, counts=np.maximum(cnt, 1))
    knot = float(np.clip(1.5 * maxgap, knot_min, _KNOT_MAX * S.spacing))
    n_int = int(math.ceil(2.0 * win.total / knot))
    d0 = -0.5 * n_int * knot
    u = np.clip((ds - d0) / knot, 0.0, n_int - 1e-9)
    coef, counts, factor = _spline_fit(u, vs, n_int + 3, _PENALTY)
    centers = d0 + (np.arange(n_int) + 0.5) * knot
    empty = int(np.sum((counts[:n_int] == 0) & (np.abs(centers) < win.flat)))
    return _ESF(method="spline", knot=knot, position=d0 + np.arange(n_int + 1) * knot,
                value=_spline_eval(coef, np.arange(n_int + 1, dtype=float)), empty=empty, step=hh,
                max_gap=maxgap, selected=sel, coef=coef, factor=factor)


def _refine_line(S, phi, rho, d, esf, flat):
    """Stage 3b: one Gauss-Newton step of the edge line against the measured ESF.

    Minimises ``sum (v - ESF(d))^2`` over the samples within `flat` of the
    edge in the angle and the offset; the step is skipped when its 2 x 2
    system is ill-conditioned. Returns the new (phi, rho).
    """
    inner = _within(d, flat)
    g = esf(d[inner], derivative=True)
    r = S.v[inner] - esf(d[inner])
    tt = -math.sin(phi) * S.X[inner] + math.cos(phi) * S.Y[inner]
    j0, j1 = g * tt, -g
    a, b, c = float(j0 @ j0), float(j0 @ j1), float(j1 @ j1)
    # condition number of the symmetric 2 x 2 system from its eigenvalues
    mean, half = 0.5 * (a + c), math.hypot(0.5 * (a - c), b)
    lo_eig, hi_eig = mean - half, mean + half
    if lo_eig > 0 and hi_eig / lo_eig < 1e12:
        det = a * c - b * b
        g0, g1 = float(j0 @ r), float(j1 @ r)
        phi += (c * g0 - b * g1) / det
        rho += (a * g1 - b * g0) / det
    return phi, rho


@dataclass(frozen=True)
class _Transfer:
    """The windowed LSF and its transform (`_transfer`)."""

    lsf_position: np.ndarray
    lsf: np.ndarray
    fold: float          # highest measurable frequency (inf unless degenerate)
    _mids: np.ndarray
    _diffs: np.ndarray   # windowed first differences of the ESF (coefficients)
    _wmid: np.ndarray
    _esf: _ESF
    _noise: float

    def __call__(self, f, *, debias=False, plain=None):
        """The MTF at frequencies `f`; `debias` subtracts the noise power.

        With `debias`, a list `plain` receives the MTF without the
        subtraction as well (the same transform: no second evaluation).
        """
        f = np.asarray(f, dtype=float)
        esf, diffs, mids, knot, noise = self._esf, self._diffs, self._mids, self._esf.knot, self._noise
        if esf.method == "degenerate":
            fold = self.fold
            if not debias:
                z2 = np.abs(_dtft(diffs, knot, f)) ** 2
            else:
                # z = sum_j c_j e_j with c_j = w_{j-1} ph_{j-1} - w_j ph_j (independent means)
                ph = _phases(mids.size, knot, f).T
                z2 = np.abs((ph * diffs).sum(axis=1)) ** 2
                ph *= self._wmid
                c = np.zeros((f.size, mids.size + 1), complex)
                c[:, 1:] += ph
                c[:, :-1] -= ph
                z2 = np.maximum(z2 - noise ** 2 * np.sum((c.real ** 2 + c.imag ** 2) / esf.counts, axis=1), 0.0)
            m = np.sqrt(z2) / abs(diffs.sum()) / np.abs(np.sinc(np.minimum(f, fold) * knot))
            return np.where(f <= fold * (1 + 1e-12), m, np.nan)
        s3 = np.sinc(f * knot) ** 3
        if not debias:
            z2 = np.abs(_dtft(diffs, knot, f) * s3) ** 2
        else:
            # var z = noise^2 g^H M^-1 g, g the map from coefficients to z(f):
            # g = s3 (w ph shifted down one row - w ph), s3 applied to the quadratic
            z2 = np.abs(_dtft(diffs, knot, f) * s3) ** 2
            if plain is not None:
                plain.append(np.sqrt(z2) / abs(diffs.sum()))
            n = mids.size
            ph = _phases(n, knot, f)
            ph *= self._wmid[:, None]
            g = np.empty((n + 1, f.size), complex)
            np.negative(ph[0], out=g[0])
            np.subtract(ph[:-1], ph[1:], out=g[1:n])
            g[n] = ph[n - 1]
            del ph
            z2 = np.maximum(z2 - noise ** 2 * (s3 * s3) * _ldl_quadratic(esf.factor, g, overwrite=True), 0.0)
        return np.sqrt(z2) / abs(diffs.sum())


def _transfer(esf, win, contrast, noise):
    """Stage 5, MTF: window the LSF and transform it.

    Spline: the derivative of the ESF is a quadratic B-spline with
    coefficients ``c[k+1] - c[k]``; its transform is the DTFT of the windowed
    differences times ``sinc^3(f knot)``. Degenerate: the differences of the
    node means, divided by the difference filter's ``sinc(f h)``; frequencies
    above the fold ``1/(2h)`` are nan.
    """
    knot = esf.knot
    if esf.method == "degenerate":
        mids = 0.5 * (esf.position[1:] + esf.position[:-1])
        wmid = _tukey(mids, win.flat, win.taper)
        diffs = np.diff(esf.value) * wmid
        return _Transfer(lsf_position=mids, lsf=np.diff(esf.value) / (knot * contrast), fold=0.5 / knot,
                         _mids=mids, _diffs=diffs, _wmid=wmid, _esf=esf, _noise=noise)
    # coefficient k is the B-spline centred at knot k-1: the derivative's
    # quadratic B-spline of dc[k] = c[k+1] - c[k] is centred at d0 + (k - 1/2) knot
    dc = np.diff(esf.coef)
    mids = esf.position[0] + (np.arange(dc.size) - 0.5) * knot
    wmid = _tukey(mids, win.flat, win.taper)
    return _Transfer(lsf_position=esf.position, lsf=esf(esf.position, derivative=True) / contrast, fold=math.inf,
                     _mids=mids, _diffs=dc * wmid, _wmid=wmid, _esf=esf, _noise=noise)


def _mtf50(mtf_at, fmax, *, scan=None):
    """Lowest frequency in [0, fmax] where ``mtf_at`` falls to 0.5 (nan if none).

    A 129-point scan, then 33 points within the bracketing interval and
    linear interpolation (error ~ (df/32)^2). `scan` may give ``mtf_at``
    on the scan's grid ``linspace(0, fmax, 129)`` (computed otherwise).
    """
    coarse = np.linspace(0.0, fmax, 129)
    mc = mtf_at(coarse) if scan is None else scan
    below = np.nonzero(mc <= 0.5)[0]
    if not (below.size and below[0] > 0):
        return math.nan
    k = below[0]
    fine = np.linspace(coarse[k - 1], coarse[k], 33)
    mf = mtf_at(fine)
    j = int(np.nonzero(mf <= 0.5)[0][0])
    if not j:
        return float(fine[0])
    return float(fine[j - 1] + (mf[j - 1] - 0.5) / (mf[j - 1] - mf[j]) * (fine[j] - fine[j - 1]))


def _cell_cutoff(nvec, r1, r2):
    """Distance from the origin to the guard-cell edge ``|w.r1|, |w.r2| = 1/2`` along `nvec`."""
    return min(0.5 / max(abs(nvec @ r1), 1e-300), 0.5 / max(abs(nvec @ r2), 1e-300))


def _edge_angle(tdir, r1, r2):
    """Angle between the edge direction `tdir` and the nearer of r1 and r2, degrees."""
    ang = []
    for r in (r1, r2):
        c = abs(tdir @ r) / np.hypot(*r)
        ang.append(math.degrees(math.acos(min(1.0, c))))
    return float(min(ang))


def _quality(S, fit, d, esf, win, *, oversampling, noise, rows):
    """Stage 6, quality: the reasons the measurement may not be trusted.

    Phase coverage, empty bins, contrast-to-noise, clipping, a short edge,
    few samples, LSF tails beyond the ROI, a window beyond the ROI. (The
    degenerate sampling's fold is flagged where the frequencies are chosen.)
    """
    warnings = []
    nvec = np.array([math.cos(fit.phi), math.sin(fit.phi)])
    tdir = np.array([-nvec[1], nvec[0]])
    degenerate = esf.method == "degenerate"
    v, spacing, s, contrast = S.v, S.spacing, fit.width, fit.contrast
    if oversampling < _MIN_OVERSAMPLING:
        best = min(_short_vectors(S.r1, S.r2), key=lambda mk: abs(abs(tdir @ mk[2]) / np.hypot(*mk[2]) - 1.0))
        c = min(1.0, abs(tdir @ best[2]) / np.hypot(*best[2]))
        warnings.append(
            f"poor phase coverage: oversampling {oversampling:.2f}x (< {_MIN_OVERSAMPLING:g}x); the edge is "
            f"{math.degrees(math.acos(c)):.2f} deg from the lattice vector {best[0]} r1 + {best[1]} r2, "
            f"so the response above {0.5 / esf.step:.3g} cycles per unit (the fold frequency) folds back onto "
            "the frequencies below it: the MTF below the fold is contaminated too (at f, by the response at "
            f"{1.0 / esf.step:.3g} - f), and above it is not measured"
            if degenerate
            else f"poor phase coverage: oversampling {oversampling:.2f}x (< {_MIN_OVERSAMPLING:g}x); the edge is "
            f"{math.degrees(math.acos(c)):.2f} deg from the lattice vector {best[0]} r1 + {best[1]} r2"
        )
    if esf.empty and not degenerate:
        warnings.append(f"{esf.empty} empty ESF bins inside the window (the spline bridges them)")
    if noise > 0 and contrast / noise < _LOW_CNR:
        warnings.append(
            f"low contrast-to-noise ratio {contrast / noise:.1f} (< {_LOW_CNR:g}): the upper MTF is noise-dominated"
        )
    band_sel = _within(d, 2.0 * s + spacing)
    if S.int_limits is not None:
        lo_i, hi_i = S.int_limits
        clip_frac = np.mean((v[band_sel] <= lo_i) | (v[band_sel] >= hi_i)) if band_sel.any() else 0.0
        plateau_clip = np.mean((v <= lo_i) | (v >= hi_i))
        if clip_frac > 0 or plateau_clip > 0.01:
            warnings.append("clipping: samples at the limits of the integer range; the ESF is distorted")
    else:
        vmax, vmin = v.max(), v.min()
        atx = (v == vmax) | (v == vmin)
        if atx.mean() > 0.05 and band_sel.any() and np.mean(atx[band_sel]) > 0.05:
            warnings.append("clipping: many samples share the extreme values; the ESF may be distorted")
    nsel = int(esf.selected.sum())
    if rows < 4 * _MIN_EDGE_ROWS:
        warnings.append(f"short edge: {rows} rows cross it; the angle and the MTF are uncertain")
    if nsel < 500:
        warnings.append(f"few samples: {nsel} near the edge")
    if win.tails is not None:
        warnings.append(
            f"the ESF still approaches its plateaus {win.tails:.3g} from the edge, beyond what the ROI holds "
            f"(+-{win.reach:.3g}): the LSF's tails are cut there; a larger ROI measures them"
        )
    Wt = win.total
    if d.max() < Wt or d.min() > -Wt:
        warnings.append(
            f"the window (+-{Wt:.3g}) reaches beyond the ROI on one side of the edge; the LSF is truncated"
        )
    return warnings


# ----------------------------------------------------------------------------- main

def _one_band(image):
    """`image` as an array of one band, checked, and its integer codes' range (None for floats)."""
    V = np.asarray(image)
    if V.ndim != 2:
        raise ValueError(f"image must be a 2-D array (one band), got shape {V.shape}")
    if not np.issubdtype(V.dtype, np.number) or np.iscomplexobj(V):
        raise ValueError(f"image must hold real numbers, got dtype {V.dtype}")
    int_limits = None
    if np.issubdtype(V.dtype, np.integer):
        ii = np.iinfo(V.dtype)
        int_limits = (float(ii.min), float(ii.max))
    return V, int_limits


def measure(image, *, positions=None, pixel_size=None, roi=None, window=None, taper=None, frequencies=None):
    """Measure the MTF along the normal of a straight edge (slanted-edge method).

    Parameters
    ----------
    image : (M, N) array_like, path or Scene
        Sample values (any real dtype; converted to float64). One band. A
        path (or a `pushbroom.scene.Scene`) is read by
        `pushbroom.scene.open_scene`: its nodata is NaN, which the ROI may
        not hold.
    positions : (M, N, 2) array_like, optional
        x, y of every sample, length units (e.g. ``SimulationResult.positions``).
        Default: the pixel grid, ``x = col * pixel_size``, ``y = row * pixel_size``.
    pixel_size : float, optional
        Pixel pitch ``p`` of an ordinary image, length units (ignored when
        `positions` is given); default 1, or a path's own pixel size (a
        georeferenced raster's, in its CRS units).
    roi : (x, y, width, height), optional
        Region of interest in sample indices (column, row, columns, rows).
        Default: the whole image. It must hold one edge.
    window : float, optional
        Half-width of the flat part of the LSF window, length units. Default:
        chosen from the data: flat to ``(2.5..3) s`` (``s`` the fitted edge
        width) for a compact LSF, and grown to the distance beyond which the
        ESF sits on its plateaus (within 2e-4 of the contrast and 5 standard
        errors of the noise) for a long-tailed one (diffraction, a guard
        filter's ringing), bounded by the ROI: when the tails reach past the
        ROI the window takes the longest extent it holds (40 % flat, 60 %
        taper) and a warning says so.
    taper : float, optional
        Length of the window's cosine taper beyond `window`, length units.
        Default: ``(1..1.5) s`` for a compact LSF; for a grown window from a
        quarter of the flat part (grown little) to all of it (grown to three
        times the short window or more: a guard filter's ringing); with an
        explicit `window`,
        ``max(window / 4, 1.5 s + p/2)`` (a long taper lowers the leakage of
        a response that drops abruptly, such as the guard cell's rect).
    frequencies : array_like, optional
        Frequencies (cycles per length unit, >= 0) at which to evaluate the
        MTF. Default: 129 points from 0 to one cycle per sample spacing (for
        lattice samples at least twice the sampling cutoff along the normal;
        at most ``1/(2h)`` for a degenerate sampling of spacing ``h``).

    Returns
    -------
    EdgeMTF
        The curve, the fitted edge, the ESF/LSF and the quality figures.

    Raises
    ------
    ValueError
        If `image` is not 2-D, has non-finite values or fewer than 8 x 8
        samples in the ROI; if `positions` does not have shape (M, N, 2) or is
        not finite; if `pixel_size` or `window` is not positive and finite; if
        `roi` is malformed or outside the image; if `taper` is negative; if
        `frequencies` is negative
        or not finite; if no edge is found (flat ROI, contrast below 5x the
        noise, a transition wider than a sixth of the ROI), the edge is too
        short, or the ROI holds a second edge; if the edge lies exactly along
        a row or column of the samples (no sub-sample phases) and is not
        band-limited to them; if `window` or
        `taper` exceeds the ROI's diagonal, or the fit would not fit in
        memory (`pushbroom._shared.memory.NotEnoughMemory`). A float image of
        magnitude beyond 2^64 or below 2^-64 is measured rescaled by a power
        of two (exact), so any finite range works.

    Notes
    -----
    The samples' signed distances to the fitted edge line rebuild the
    pre-sampling ESF; its derivative is the line-spread function and the
    modulus of its Fourier transform, normalised at zero, the MTF along the
    normal. On a pushbroom lattice this is eq. (21) of Gu (1982) at the
    normal's angle to the array, times the target's own MTF (docs/theory.md sec. 7).

    Examples
    --------
    >>> import numpy as np
    >>> from pushbroom import targets
    >>> img = targets.edge(96, normal=8.0, sigma=1.0)
    >>> m = measure(img)
    >>> round(m.normal_angle, 2)
    8.0
    >>> truth = targets.edge_mtf(m.frequency, sigma=1.0)
    >>> bool(np.max(np.abs(m.mtf - truth)[m.frequency <= 0.5]) < 0.005)
    True
    """
    from pushbroom.measure.edge._find import scene_values
    from pushbroom.measure.edge._guard import entry  # value range, an edge along the samples, window and memory

    image, nodata, pixel_size = scene_values(image, None, pixel_size)
    if nodata is not None:   # a path's nodata: NaN, which the ROI may not hold
        image = np.where(nodata, np.nan, np.asarray(image, dtype=float))
    guarded = entry(measure, image, positions=positions, pixel_size=pixel_size, roi=roi, window=window,
                    taper=taper, frequencies=frequencies)
    if guarded is not None:
        return guarded
    V_all, int_limits = _one_band(image)
    x0, y0, w, h = _parse_roi(roi, V_all.shape)
    if w < 8 or h < 8:
        raise ValueError(f"the ROI must hold at least 8 x 8 samples, got {w} x {h}")
    V = V_all[y0:y0 + h, x0:x0 + w].astype(float)  # the ROI only: no float copy of the whole image
    if not np.all(np.isfinite(V)):
        raise ValueError("image must be finite: the ROI holds nodata (NaN) or Inf values; choose an ROI inside "
                         "the data")
    if positions is None:
        p = positive("pixel_size", pixel_size if np.isscalar(pixel_size) else math.nan)
        P = None  # the pixel grid: `_samples` builds the positions from the origin and the pitch
        grid = True
    else:
        P_all = np.asarray(positions, dtype=float)
        if P_all.shape != V_all.shape + (2,):
            raise ValueError(
                f"positions must have shape {V_all.shape + (2,)} (image shape + (2,)), got {P_all.shape}"
            )
        P = P_all[y0:y0 + h, x0:x0 + w]
        if not np.all(np.isfinite(P)):
            raise ValueError("positions must be finite: the ROI holds NaN or Inf values")
        grid = False
    if window is not None:
        positive("window", window)
    if taper is not None:
        non_negative("taper", taper)
    if frequencies is not None:
        freq_req = np.asarray(frequencies, dtype=float).ravel()
        if freq_req.size == 0 or not np.all(np.isfinite(freq_req)) or np.any(freq_req < 0):
            raise ValueError(f"frequencies must be finite and >= 0, got {frequencies!r}")
    else:
        freq_req = None

    # ---- the stages: locate, fit the edge, window, ESF (and the line against it), MTF, quality
    if grid:
        S = _samples(V, P, grid=True, origin=(x0 * p, y0 * p), pixel_size=p, int_limits=int_limits)
    else:
        S = _samples(V, P, grid=False, int_limits=int_limits)
    return _measure_located(S, _locate(S), window=window, taper=taper, freq_req=freq_req)


def _measure_located(S, loc, *, window=None, taper=None, freq_req=None):
    """Stages 2-6 of `measure` on the samples `S`, from the first estimate `loc`.

    Also serves `find_edges`' measurements, whose samples are an oriented
    band about a detected segment and whose first estimate is the segment.
    """
    spacing, grid = S.spacing, S.grid
    fit = _fit_edge(S, loc)
    d = _distance(S, fit.phi, fit.rho)
    win = _choose_window(S, fit, d, loc.noise, window=window, taper=taper)
    _check_single_edge(S, fit, d)

    # the frequency range, and the finest knots it needs
    fmax_default = 1.0 / spacing
    if S.lattice and not S.grid:
        # lattice samples: reach twice the sampling cutoff along the normal,
        # where the pre-sampling MTF of eq. (21) is still worth seeing
        nv0 = np.array([math.cos(fit.phi), math.sin(fit.phi)])
        fmax_default = max(fmax_default, 2.0 * _cell_cutoff(nv0, S.r1, S.r2))
    fmax_req = float(freq_req.max()) if freq_req is not None else fmax_default
    knot_min = min(_KNOT_MIN * spacing, 0.25 / max(fmax_req, 1e-300))

    esf = _fit_esf(S, d, win, knot_min)
    phi, rho = _refine_line(S, fit.phi, fit.rho, d, esf, win.flat)
    fit = dataclasses.replace(fit, phi=phi, rho=rho)
    d = _distance(S, phi, rho)
    esf = _fit_esf(S, d, win, knot_min)
    degenerate = esf.method == "degenerate"

    # noise about the fitted ESF (robust)
    sel = esf.selected
    resid_v = S.v[sel] - esf(d[sel])
    noise = float(1.4826 * _median(np.abs(resid_v - _median(resid_v))))

    transfer = _transfer(esf, win, fit.contrast, noise)
    warnings: list[str] = []
    if degenerate:
        fmax_default = min(fmax_default, transfer.fold)
    freq = freq_req if freq_req is not None else np.linspace(0.0, fmax_default, _N_FREQ)
    plain = []
    mtf = transfer(freq, debias=True, plain=plain)
    if degenerate and np.any(freq > transfer.fold * (1 + 1e-12)):
        warnings.append(
            f"frequencies above {transfer.fold:.4g} (half the inverse spacing of the projected samples) cannot be "
            "measured on this edge: their MTF is nan"
        )

    # one-number figures
    # the default grid is the MTF50 scan's own (spline ESF: its plain MTF came with the debiased one)
    scan = plain[0] if plain and freq_req is None and _N_FREQ == 129 else None
    mtf50 = _mtf50(transfer, fmax_default, scan=scan)
    nvec = np.array([math.cos(phi), math.sin(phi)])
    cut = _cell_cutoff(nvec, S.r1, S.r2) if S.lattice else math.nan
    nyq = 0.5 / spacing if grid else cut
    if grid:
        f_read, nyq_label = nyq, f"at 1/(2p) = {nyq:.6g}"
    elif math.isfinite(cut):
        # just inside the cutoff, where the window resolves the guard's drop
        f_read = cut * float(np.clip(1.0 - 2.0 / (cut * win.total), _NYQ_INSIDE[0], _NYQ_INSIDE[1]))
        nyq_label = (f"just inside the sampling cutoff {cut:.6g}: read at {f_read:.6g} "
                     f"({f_read / cut:.3f} of it)")
    else:
        f_read, nyq_label = math.nan, "no sampling lattice"
    # the two one-number readings in one evaluation
    reads = [x for x in (f_read, cut) if math.isfinite(x)]
    vals = transfer(reads).tolist() if reads else []
    mtf_nyq = vals.pop(0) if math.isfinite(f_read) else math.nan
    mtf_cut = vals.pop(0) if math.isfinite(cut) else math.nan
    tdir = np.array([-nvec[1], nvec[0]])
    oversampling = float(spacing / (esf.step if degenerate else max(esf.max_gap, 1e-12 * spacing)))
    warnings += _quality(S, fit, d, esf, win, oversampling=oversampling, noise=noise, rows=loc.rows)

    return EdgeMTF(
        frequency=freq,
        mtf=mtf,
        normal_angle=float(math.degrees(math.atan2(nvec[1], nvec[0]))),
        edge_point=S.centroid + rho * nvec,
        esf_position=esf.position,
        esf=esf.value,
        lsf_position=transfer.lsf_position,
        lsf=transfer.lsf,
        mtf50=mtf50,
        nyquist=float(nyq),
        mtf_at_nyquist=mtf_nyq,
        cutoff=float(cut),
        mtf_at_cutoff=mtf_cut,
        edge_angle=_edge_angle(tdir, S.r1, S.r2),
        oversampling=oversampling,
        sample_spacing=float(spacing),
        knot_spacing=float(esf.knot),
        method=esf.method,
        empty_bins=esf.empty,
        levels=np.array([fit.low, fit.high]),
        contrast=float(fit.contrast),
        noise=noise,
        window=win.flat,
        taper=win.taper,
        samples=int(sel.sum()),
        warnings=tuple(warnings),
        nyquist_label=nyq_label,
    )
