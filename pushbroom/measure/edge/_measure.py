"""`measure`: the MTF along the normal of one straight edge (slanted-edge method).

The stages run in order on the samples of the ROI: locate the edge, fit it
(`pushbroom.measure.edge._stages`), window the LSF, fit the ESF, refine the
line against it and transform (`pushbroom.measure.edge._esf`), then read the
one-number figures and vet the result (`_quality`). `_measure_located` runs
stages 2-6 from a first estimate of the line; it also serves
`pushbroom.edge.measure_edges`, whose first estimate is a detected segment.
"""

from __future__ import annotations

import dataclasses
import math
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from pushbroom._shared.checks import non_negative, positive
from pushbroom.measure.edge._esf import (
    _KNOT_MIN,
    _MTF50_SCAN,
    _cell_cutoff,
    _edge_angle,
    _fit_esf,
    _mtf50,
    _refine_line,
    _transfer,
)
from pushbroom.measure.edge._guard import entry
from pushbroom.measure.edge._inputs import _integer_codes, _one_band, _parse_roi, scene_input
from pushbroom.measure.edge._numeric import _median, _short_vectors
from pushbroom.measure.edge._result import EdgeMTF
from pushbroom.measure.edge._stages import (
    _MIN_EDGE_ROWS,
    _check_single_edge,
    _choose_window,
    _distance,
    _fit_edge,
    _locate,
    _samples,
    _within,
)

if TYPE_CHECKING:
    import os

    from pushbroom.io.scene import Scene

__all__ = ["measure"]

#: Below this oversampling (sample spacing / largest phase gap) the
#: measurement is flagged.
_MIN_OVERSAMPLING = 4.0

#: Contrast-to-noise ratio below which the MTF's upper end is flagged.
_LOW_CNR = 50.0

#: Lattice samples: "MTF at Nyquist" is read this far inside the sampling
#: cutoff (fractions of it), where the window resolves the guard's drop.
_NYQ_INSIDE = (0.8, 0.98)

#: Integer samples with a contrast under this many codes and noise under this many codes
#: (standard deviation) are flagged: noise-free edges of 120 codes (8 bits) measure 0.005-0.014
#: off the truth (the staircase of the codes, which averaging along the edge does not remove),
#: of 2000 codes 0.0006, within the 1e-3 floor; the error falls about as 1 / contrast.
_QUANTISED_CODES = 1000.0
_QUANTISED_NOISE = 0.5

#: Frequencies in the default output grid.
_N_FREQ = 129

#: Clipping (`_cut_plateau`): the fraction of a side's samples piled on its
#: extreme value, and the fall of the ESF within half an edge width of that
#: plateau (fraction of the contrast) beyond which the plateau is cut. A
#: sharp edge (a square pixel and a 0.3 px Gaussian) falls by 5e-5 there in
#: 16 bits and 0.005-0.01 in 8 bits; an edge clipped 5 % inside its levels
#: by 0.03-0.04, 20 % inside by 0.07.
_CLIP_PILED = 0.05
_CLIP_FALL = 0.02


def measure(
    image: npt.ArrayLike | str | os.PathLike | Scene,
    *,
    positions: npt.ArrayLike | None = None,
    pixel_size: float | None = None,
    roi: tuple[int, int, int, int] | None = None,
    window: float | None = None,
    taper: float | None = None,
    frequencies: npt.ArrayLike | None = None,
) -> EdgeMTF:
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
        errors of the noise, in its means over quarter-spacing bins, so that
        ringing counts) for a long-tailed one (diffraction, a guard filter's
        or a restored product's ringing), bounded by the ROI: when the tails reach past the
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
    image, nodata, pixel_size, stored_limits = scene_input(image, None, pixel_size)
    if nodata is not None:   # a path's nodata: NaN, which the ROI may not hold
        _one_band(image)   # several bands: that error, before the one-band mask meets them
        image = np.where(nodata, np.nan, np.asarray(image, dtype=float))
    # the entry checks: value range, an edge along the samples, window and memory
    guarded = entry(measure, image, positions=positions, pixel_size=pixel_size, roi=roi, window=window,
                    taper=taper, frequencies=frequencies)
    if guarded is not None:
        return guarded
    V_all, int_limits = _one_band(image)
    int_limits, code = _integer_codes(int_limits, stored_limits)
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
        S = _samples(V, P, grid=True, origin=(x0 * p, y0 * p), pixel_size=p, int_limits=int_limits, code=code)
    else:
        S = _samples(V, P, grid=False, int_limits=int_limits, code=code)
    return _measure_located(S, _locate(S), window=window, taper=taper, freq_req=freq_req)


def _measure_located(S, loc, *, window=None, taper=None, freq_req=None, tails=None):
    """Stages 2-6 of `measure` on the samples `S`, from the first estimate `loc`.

    Also serves `find_edges`' measurements, whose samples are an oriented
    band about a detected segment and whose first estimate is the segment.
    A list `tails` receives how far from the edge the ESF still approaches
    its plateaus when that is beyond what the samples hold (`_Window.tails`;
    nothing otherwise): `measure_edges` then looks for a wider band.
    """
    spacing = S.spacing
    fit = _fit_edge(S, loc)
    d = _distance(S, fit.phi, fit.rho)
    win = _choose_window(S, fit, d, loc.noise, window=window, taper=taper)
    if tails is not None and win.tails is not None:
        tails.append(float(win.tails))
    _check_single_edge(S, fit, d)
    fmax_default, knot_min = _frequency_range(S, fit, freq_req)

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
    scan = plain[0] if plain and freq_req is None and _N_FREQ == _MTF50_SCAN else None
    mtf50 = _mtf50(transfer, fmax_default, scan=scan)
    nvec = np.array([math.cos(phi), math.sin(phi)])
    reading = _readings(S, transfer, nvec, win)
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
        **reading,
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
    )


def _frequency_range(S, fit, freq_req):
    """The default frequency range's end, and the finest knots the range asked for needs.

    One cycle per sample spacing; for lattice samples at least twice the
    sampling cutoff along the normal, where the pre-sampling MTF of eq. (21)
    is still worth seeing.
    """
    spacing = S.spacing
    fmax_default = 1.0 / spacing
    if S.lattice and not S.grid:
        nv0 = np.array([math.cos(fit.phi), math.sin(fit.phi)])
        fmax_default = max(fmax_default, 2.0 * _cell_cutoff(nv0, S.r1, S.r2))
    fmax_req = float(freq_req.max()) if freq_req is not None else fmax_default
    knot_min = min(_KNOT_MIN * spacing, 0.25 / max(fmax_req, 1e-300))
    return fmax_default, knot_min


def _readings(S, transfer, nvec, win):
    """`EdgeMTF`'s Nyquist and cutoff fields: where the MTF is read, and its values there.

    On a pixel grid at ``1/(2p)``; for lattice samples just inside the
    sampling cutoff (`_NYQ_INSIDE`), where the window resolves the guard's
    drop; nan off a lattice.
    """
    cut = _cell_cutoff(nvec, S.r1, S.r2) if S.lattice else math.nan
    nyq = 0.5 / S.spacing if S.grid else cut
    if S.grid:
        f_read, nyq_label = nyq, f"at 1/(2p) = {nyq:.6g}"
    elif math.isfinite(cut):
        f_read = cut * float(np.clip(1.0 - 2.0 / (cut * win.total), _NYQ_INSIDE[0], _NYQ_INSIDE[1]))
        nyq_label = (f"just inside the sampling cutoff {cut:.6g}: read at {f_read:.6g} "
                     f"({f_read / cut:.3f} of it)")
    else:
        f_read, nyq_label = math.nan, "no sampling lattice"
    # the two readings in one evaluation
    reads = [x for x in (f_read, cut) if math.isfinite(x)]
    vals = transfer(reads).tolist() if reads else []
    mtf_nyq = vals.pop(0) if math.isfinite(f_read) else math.nan
    mtf_cut = vals.pop(0) if math.isfinite(cut) else math.nan
    return dict(nyquist=float(nyq), mtf_at_nyquist=mtf_nyq, cutoff=float(cut), mtf_at_cutoff=mtf_cut,
                nyquist_label=nyq_label, nyquist_read=float(f_read))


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
    at_limits = False
    if S.int_limits is not None:
        lo_i, hi_i = S.int_limits
        if lo_i < float(v.min()) and float(v.max()) < hi_i:   # no sample at the limits (the usual case)
            at_limits = False
        else:
            band_sel = _within(d, 2.0 * s + spacing)
            clip_frac = np.mean((v[band_sel] <= lo_i) | (v[band_sel] >= hi_i)) if band_sel.any() else 0.0
            at_limits = bool(clip_frac > 0 or np.mean((v <= lo_i) | (v >= hi_i)) > 0.01)
        if at_limits:
            warnings.append("clipping: samples at the limits of the integer range; the ESF is distorted")
        code = S.code
        if contrast < _QUANTISED_CODES * code and noise < _QUANTISED_NOISE * code:
            warnings.append(
                f"quantised: a contrast of {contrast / code:.0f} integer codes with noise of {noise / code:.2f} "
                "codes: the ESF "
                "keeps the codes' staircase, which no noise dithers away (an MTF error up to about 1e-2 at 8 "
                "bits); data with more codes or some noise measure it"
            )
    cut = None if at_limits else _cut_plateau(d, v, s, contrast)
    if cut is not None:
        warnings.append(
            f"clipping: the ESF is cut flat at {cut[0]:.6g} (the samples' {cut[1]}): it still falls by "
            f"{cut[2]:.2g} of the contrast within half an edge width of the plateau; the ESF is distorted"
        )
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


def _cut_plateau(d, v, s, contrast):
    """A plateau cut flat at the samples' extreme value (clipping), or None.

    Clipping piles the samples of one side on one value, the largest (or the
    smallest) of the ROI, and reaches that plateau with the ESF still
    steep. A sharp edge reaches its plateau too, but smoothly: within half
    an edge width `s` of where the samples first sit on it, the ESF differs
    from it by a few quantisation steps at most. A side counts as cut when
    beyond some distance at least half of its samples (and `_CLIP_PILED` of
    all of them) hold its extreme value, and the samples not on it within
    ``s / 2`` inside that distance fall short of it by more than
    `_CLIP_FALL` of the contrast and three quantisation steps on average.

    Returns (value, "largest" or "smallest", fall) of the first side cut.
    """
    for sgn, ext, name in ((1.0, float(v.max()), "largest"), (-1.0, float(v.min()), "smallest")):
        side = d > 0 if sgn > 0 else d < 0
        a, vs = sgn * d[side], v[side]
        on = vs == ext
        if a.size < 20 or np.count_nonzero(on) < max(20, _CLIP_PILED * a.size):
            continue
        # beyond the farthest sample off the plateau every one is on it: those are counted, not sorted
        off = ~on
        far = a > (float(a[off].max()) if off.any() else -math.inf)
        n_far = int(np.count_nonzero(far))
        mixed = ~far
        a_far_min = float(a[far].min()) if n_far else math.inf
        a, vs, on = a[mixed], vs[mixed], on[mixed]
        order = np.argsort(a, kind="stable")
        a, vs, on = a[order], vs[order], on[order]
        # from the far end inwards: the nearest distance beyond which half the samples are on the plateau
        n_beyond = np.arange(a.size, 0, -1) + n_far
        frac = (np.cumsum(on[::-1])[::-1] + n_far) / n_beyond
        low = np.nonzero((frac < 0.5) & (n_beyond >= 20))[0]
        k0 = int(low[-1]) + 1 if low.size else 0
        if np.count_nonzero(on[k0:]) + n_far < max(20, _CLIP_PILED * (a.size + n_far)):
            continue
        start = float(a[k0:][on[k0:]].min()) if np.any(on[k0:]) else a_far_min
        inside = (a < start) & (a >= start - 0.5 * s) & ~on
        if not inside.any():
            continue
        short = np.abs(ext - vs[inside])
        levels = np.sort(np.append(vs[inside], ext))   # (np.unique would import numpy.ma: 12 ms)
        steps = np.diff(levels)
        steps = steps[steps > 0]
        quantum = float(steps.min()) if steps.size else 0.0
        fall = float(short.mean())
        if fall > max(_CLIP_FALL * contrast, 3.0 * quantum):
            return ext, name, fall / contrast
    return None
