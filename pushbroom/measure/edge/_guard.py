"""Checks at the entry of `pushbroom.edge.measure` for inputs it would get silently wrong.

* **Value range.** The fit squares values and residuals: values near 1e200
  overflow ("SVD did not converge"), values near 1e-200 underflow (an MTF of
  zeros). A float image whose largest magnitude lies outside
  ``[2^-64, 2^64]`` is measured divided by a power of two (exact), and the
  levels, contrast, noise and ESF are scaled back.
* **An edge along the samples.** When every row (or every column) of the
  samples holds the same values, the edge lies exactly along a lattice row:
  every sample projects to a whole number of sample spacings from it and the
  ESF is not oversampled at all. That is sound only for an edge band-limited
  to the samples (a restored image on a fine grid); otherwise its MTF cannot
  be told from its aliases (a perfect step would read 1/sinc(1/2) = 1.57 at
  Nyquist). Refused when the sampled line spread keeps more than
  `_ALIGNED_ALIAS` of its zero-frequency response at the Nyquist frequency.
* **Window and taper.** No sample lies farther from the edge than the ROI's
  diagonal, so a longer `window` or `taper` only adds empty spline knots:
  refused beyond it. The fit's memory (spline coefficients times
  frequencies) is estimated and refused beyond what is available
  (`pushbroom._shared.memory`).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from pushbroom._shared import memory as _memory
from pushbroom._shared.checks import non_negative, positive
from pushbroom.measure.edge._inputs import _parse_roi

#: Magnitudes of a float image outside [2^-_RANGE_EXP, 2^_RANGE_EXP] are
#: rescaled: squares and sums of squares then stay far inside float64
#: (which overflows at 1.8e308 and loses precision below 2.2e-308).
_RANGE_EXP = 64

#: Rows (or columns) equal to within this fraction of the value range count
#: as identical (an edge along the samples, noise-free).
_SAME_ROWS_TOL = 1e-9
#: An edge along the samples is measured only when its sampled line spread
#: keeps at most this fraction of its zero-frequency response at the samples'
#: Nyquist frequency: the aliased part then stays within 0.01, the accuracy
#: floor of a degenerate (critical-angle) measurement (docs/edge.md).
_ALIGNED_ALIAS = 0.01

#: Bytes per spline coefficient and output frequency of the noise debiasing
#: (complex phase table, the map g and its solve: four complex128 arrays).
_DEBIAS_BYTES = 64
#: Bytes per sample of the ROI for the fit's full-size temporaries.
_SAMPLE_BYTES = 200
#: Estimates up to this many bytes are not checked against the memory
#: available (reading it costs more than a small fit): a process that has
#: imported numpy holds more than this already.
_CHECK_ABOVE = 32e6


def entry(measure, image, *, positions, pixel_size, roi, window, taper, frequencies):
    """None when `measure` may go on as called; else the result of the rescaled call.

    Malformed arguments are left to `measure`'s own checks (this returns None).

    Raises
    ------
    ValueError
        If the edge lies exactly along a row or column of the samples and is
        not band-limited to them, or `window` or `taper` exceeds the ROI's
        diagonal.
    pushbroom._shared.memory.NotEnoughMemory
        If the fit would not fit in memory.
    """
    V_all = np.asarray(image)
    if V_all.ndim != 2 or V_all.dtype.kind not in "uif":
        return None
    try:
        x0, y0, w, h = _parse_roi(roi, V_all.shape)
    except (TypeError, ValueError):
        return None
    if w < 8 or h < 8:
        return None
    V = V_all[y0:y0 + h, x0:x0 + w]
    if not bool(np.all(np.isfinite(V))):
        return None
    geometry = _geometry(V_all.shape, (x0, y0, w, h), positions, pixel_size)
    if geometry is None:
        return None
    spacing, diag = geometry
    _check_window(window, taper, diag)
    try:
        freqs = None if frequencies is None else np.asarray(frequencies, dtype=float).ravel()
    except (TypeError, ValueError):
        return None
    if freqs is not None and (freqs.size == 0 or not np.all(np.isfinite(freqs)) or np.any(freqs < 0)):
        return None
    _check_memory((w, h), spacing, diag, window, taper, freqs)
    _check_along_samples(V)
    return _rescaled(measure, V, V_all, positions=positions, pixel_size=pixel_size, roi=roi, window=window,
                     taper=taper, frequencies=frequencies)


def _geometry(shape, box, positions, pixel_size):
    """(sample spacing, the ROI's diagonal) in length units; None if the arguments are malformed."""
    x0, y0, w, h = box
    if positions is None:
        try:
            p = positive("pixel_size", pixel_size)
        except ValueError:
            return None
        return p, p * math.hypot(w - 1, h - 1)
    P_all = np.asarray(positions, dtype=float)
    if P_all.shape != tuple(shape) + (2,):
        return None
    P = P_all[y0:y0 + h, x0:x0 + w]
    if not np.all(np.isfinite(P)):
        return None
    r1 = (P[0, -1] - P[0, 0]) / (w - 1)
    r2 = (P[-1, 0] - P[0, 0]) / (h - 1)
    spacing = math.sqrt(abs(r1[0] * r2[1] - r1[1] * r2[0]))
    ext = P.reshape(-1, 2).max(axis=0) - P.reshape(-1, 2).min(axis=0)
    diag = float(math.hypot(*ext))
    if not spacing > 0:
        return None
    return spacing, diag


def _check_window(window, taper, diag):
    """Refuse a `window` or `taper` longer than the ROI's diagonal `diag` (no sample lies farther)."""
    for name, value in (("window", window), ("taper", taper)):
        if value is None:
            continue
        x = positive(name, value) if name == "window" else non_negative(name, value)
        if x > diag:
            raise ValueError(
                f"{name} must be at most the ROI's diagonal {diag:.6g} (no sample lies farther from the edge), "
                f"got {value!r}"
            )


def _check_memory(size, spacing, diag, window, taper, freqs):
    """Refuse a fit (spline coefficients times frequencies, and the ROI's temporaries) beyond the memory."""
    w, h = size
    fmax = 1.0 / spacing if freqs is None else max(float(freqs.max()), 1.0 / spacing)
    knot_min = min(spacing / 8.0, 0.25 / fmax)
    if window is None:
        reach = diag
    else:
        W = float(window)
        reach = W + (float(taper) if taper is not None else max(0.25 * W, 0.25 * diag + spacing))
    n_coef = 2.0 * reach / knot_min + 3.0
    n_freq = 129 if freqs is None else freqs.size
    need = _DEBIAS_BYTES * n_coef * n_freq + _SAMPLE_BYTES * float(w) * float(h)
    if need > _CHECK_ABOVE:
        _memory.check(
            need,
            what=f"the slanted-edge fit of a {w} x {h} ROI with {n_coef:.3g} spline coefficients at {n_freq} "
            "frequencies",
            advice="give a shorter window, fewer or lower frequencies, or a smaller ROI",
        )


def _check_along_samples(V):
    """Refuse an edge exactly along the rows or columns of the ROI's samples `V`, unless band-limited."""
    lo, hi = float(V.min()), float(V.max())
    if not hi > lo:
        return
    tol = _SAME_ROWS_TOL * (hi - lo)
    for axis, what in ((0, "a column"), (1, "a row")):
        spread = np.max(V, axis=axis).astype(float) - np.min(V, axis=axis)  # no integer wrap-around
        if float(np.max(spread)) > tol:
            continue
        lsf = np.diff(np.mean(V, axis=axis, dtype=float))
        total = abs(float(lsf.sum()))
        alias = abs(float(np.sum(lsf * (-1.0) ** np.arange(lsf.size)))) / total if total > 0 else 0.0
        if alias > _ALIGNED_ALIAS:
            raise ValueError(
                f"the edge lies exactly along {what} of the samples (every {'row' if axis == 0 else 'column'} "
                f"of the ROI holds the same values) and is not band-limited to them (its line spread keeps "
                f"{alias:.3g} of its zero-frequency response at their Nyquist frequency): with no sub-sample "
                "phases its MTF cannot be told from its aliases; slant the edge (ISO 12233 suggests about 5 deg)"
            )


def _rescaled(measure, V, V_all, **kwargs):
    """`measure` of a float image beyond ``[2^-64, 2^64]`` divided by a power of two, scaled back; else None."""
    if V.dtype.kind != "f":
        return None
    amax = float(np.max(np.abs(V)))
    if amax > 0 and not 2.0 ** -_RANGE_EXP <= amax <= 2.0 ** _RANGE_EXP:
        scale = math.ldexp(1.0, math.frexp(amax)[1])   # a power of two: the division is exact
        m = measure(V_all.astype(float) / scale, **kwargs)
        return dataclasses.replace(
            m, levels=m.levels * scale, contrast=m.contrast * scale, noise=m.noise * scale, esf=m.esf * scale,
        )
    return None
