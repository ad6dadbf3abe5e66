"""Every straight edge of an image fit for slanted-edge MTF: found and vetted.

`find_edges` detects straight segments (EDLines, `cv2.ximgproc`'s edge
drawing, on an 8-bit copy normalised to the image's range;
`pushbroom.measure.edge._detect`), joins collinear pieces, and for each
segment chooses the oriented band of samples it will be measured on: along
the segment, short of its ends, and across it, as wide as the other edges,
corners and the image border allow (the weak segments of a textured ground,
whose step is under 15 % of the edge's, do not cut it short). A segment
is rejected, with the reason, when that band is too short or too narrow (too
near a corner or another edge), its contrast-to-noise ratio is low, it lies
so close to a lattice row that its samples do not cover the phases (its
lateral shift over its length is under `_MIN_PHASE_CYCLES` sample spacings),
or it is not straight: curved (a significant sagitta that biases the MTF),
ragged (locations too scattered to call it straight) or untested (too few
slices of it hold a clear step); the test is
`pushbroom.measure.edge._straight`'s, on sub-sample edge locations from the
gradient, which texture does not move as it moves mid-level crossings.

`pushbroom.edge.measure_edges` (`pushbroom.measure.edge._survey`) measures
every accepted edge on its band. Lattice samples (an image with its sample
positions) are detected in index space and measured in physical space, like
`pushbroom.edge.measure` does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from pushbroom._shared.checks import positive
from pushbroom.measure.edge._detect import _join, _lattice_segments, _segments
from pushbroom.measure.edge._esf import _edge_angle
from pushbroom.measure.edge._inputs import _integer_codes, _one_band, scene_input
from pushbroom.measure.edge._numeric import _RECORD, _affine_fit, _median, _noise_of_differences
from pushbroom.measure.edge._straight import (
    _FIRST_WINDOW,
    _MIN_CLEAR,
    _WINDOW_SIGMAS,
    _Band,
    _straightness,
)

if TYPE_CHECKING:
    import os

    from pushbroom.io.scene import Scene

__all__ = ["FoundEdge", "EdgeSearch", "find_edges"]

#: Shortest usable stretch of an edge (after trimming its ends), in sample
#: spacings: `edge.measure` flags edges crossing fewer than 32 rows.
_MIN_LENGTH = 32.0
#: Half-width of the band across an edge, in sample spacings: the most it
#: takes, and the least it accepts (the LSF window of a blur of ~1 px).
_MAX_HALF_WIDTH = 16.0
_MIN_HALF_WIDTH = 7.0
#: Lattice samples (charge) get bands this much wider: a guard filter's
#: ideal cut rings with 1/x tails that a short band cuts off.
_LATTICE_WIDER = 2.0
#: Clearance kept from other edges' samples and the ends of the edge itself,
#: in sample spacings (a few sigma of the blur), and as a fraction of its length.
_CLEARANCE = 4.0
_END_FRACTION = 0.06
#: A wide edge (a blur of a few sample spacings) is given a band of at least this many widths
#: (sigma of its ESF) to either side, where the image allows, and keeps this many widths clear of
#: other edges and corners: the measurement's window spans about 4.5 widths plus its growth, and a
#: neighbour's blurred step reaches 1 - Phi(4) = 3e-5 of its contrast at 4 widths.
_WIDE_SIGMAS = 7.0
_WIDE_CLEAR = 4.0
#: ...at most this many times the default band (`_MAX_HALF_WIDTH`).
_WIDE_MOST = 4.0
#: An edge whose LSF tails reach past its band (a restored product's ringing, diffraction) is looked
#: at again on a band of this many times their extent to either side (the grown window's flat part
#: and taper each span up to the extent; the window ends within 0.95 of the band).
_TAILS_BAND = 2.1
#: ...unless its plateaus vary along it by this fraction of its contrast or more (`FoundEdge.texture`):
#: on a textured ground the "tails" are the texture, whose error (1.4-1.75 times its level) a wider band
#: only adds to (a restored product's edges: texture below 1e-4; a ground of 2 % texture: 0.02).
_TAILS_TEXTURE = 0.005
#: The ESF's rise from 25 % to 75 % of the contrast, in widths (sigma) of a Gaussian edge.
_QUARTILE_RISE = 1.349
#: Another segment cuts an edge's band only when its step is at least this fraction of the edge's own
#: (steps read `_STRENGTH_OFFSET` spacings to either side): the weak segments of a textured ground
#: within the band add texture, not a second edge, and the measurement reads through them (a bar of
#: 12 % of the contrast across a band biases the MTF by under 1e-3, tests/test_edge_charts.py).
_WEAK_OBSTACLE = 0.15
_STRENGTH_OFFSET = 3.0
#: Contrast-to-noise ratio below which an edge is rejected.
_MIN_CNR = 10.0
#: The lateral shift of the edge over its usable length must cover this many
#: sample spacings (phase coverage); fewer means it lies along a lattice row.
_MIN_PHASE_CYCLES = 2.0


@dataclass(frozen=True)
class FoundEdge:
    """A detected straight edge and the band of samples chosen for it (`find_edges`).

    Parameters
    ----------
    id : int
        1, 2, ... in reading order of the centres (top to bottom, left to right),
        the usable edges first, then the rejected ones.
    center : (2,) ndarray
        Centre of the measured stretch (x, y), length units.
    p0, p1 : (2,) ndarray
        Its end points, length units.
    normal_angle : float
        Direction of the normal from the dark to the bright side, degrees
        from +x towards +y (as `pushbroom.edge.EdgeMTF.normal_angle`).
    length : float
        Length of the measured stretch, length units.
    half_width : float
        Half-width of the band across the edge, length units.
    contrast : float
        Bright minus dark level, image units.
    cnr : float
        Contrast over the noise (robust, from adjacent samples).
    bend : float
        Sagitta of the edge: the peak-to-peak departure from its line of a
        robust cubic through its sub-sample locations along it, length units
        (NaN when not measured).
    edge_angle : float
        Angle between the edge and the nearest lattice row, degrees.
    reason : str or None
        Why the edge is rejected; None when it is fit for measurement.
    bend_sigma : float, default NaN
        `bend` over its standard error (from the scatter of the locations
        about the fit): the significance of the curvature.
    texture : float, default NaN
        Variation of the plateau levels along the edge (RMS over slices of
        both sides, noise removed), as a fraction of `contrast`.
    scatter : float, default NaN
        Robust RMS of the edge's sub-sample locations about the fitted
        curve, length units (texture and noise moving them).
    phase_cycles : float, default NaN
        Sample spacings the edge shifts across the lattice over its length:
        the phase coverage (at least 2 are required).
    """

    id: int
    center: npt.NDArray[np.float64]
    p0: npt.NDArray[np.float64]
    p1: npt.NDArray[np.float64]
    normal_angle: float
    length: float
    half_width: float
    contrast: float
    cnr: float
    bend: float
    edge_angle: float
    reason: str | None
    bend_sigma: float = math.nan
    texture: float = math.nan
    scatter: float = math.nan
    phase_cycles: float = math.nan


@dataclass(frozen=True)
class EdgeSearch:
    """Result of `find_edges`: the usable edges and the rejected ones.

    Parameters
    ----------
    edges : tuple of FoundEdge
        The edges fit for measurement (``reason`` None), in id order.
    rejected : tuple of FoundEdge
        The others, each with the reason it was rejected, in id order.
    """

    edges: tuple[FoundEdge, ...]
    rejected: tuple[FoundEdge, ...]


# ----------------------------------------------------------------------------- geometry
@dataclass(frozen=True, **_RECORD)
class _Frame:
    """Image values and the map from (col, row) indices to positions."""

    V: np.ndarray
    origin: np.ndarray
    r1: np.ndarray   # position step to the next column
    r2: np.ndarray   # to the next row
    spacing: float
    grid: bool
    pixel_size: float
    positions: np.ndarray | None
    int_limits: tuple | None
    lattice: bool = True   # positions within 1e-6 spacing of a lattice (as edge.measure's test)
    nodata: np.ndarray | None = None   # samples with no data, grown by the clearance; None: all valid
    code: float | None = None          # one integer code in the values' units (None: not integer codes)

    def to_xy(self, col, row):
        col, row = np.asarray(col, float), np.asarray(row, float)
        return self.origin + col[..., None] * self.r1 + row[..., None] * self.r2


def _nodata_of(V, mask):
    """The nodata mask of a band (given mask | NaN), refusing Inf; None when all is valid."""
    bad = None
    if V.dtype.kind == "f" and not (np.isfinite(V.min()) and np.isfinite(V.max())):  # NaN propagates
        if np.isinf(V).any():
            raise ValueError("image must be finite where it has data: it holds Inf values")
        bad = np.isnan(V)
    if mask is not None:
        m = np.asarray(mask, bool)
        if m.shape != V.shape:
            raise ValueError(f"mask must have the image's shape {V.shape}, got {m.shape}")
        bad = m if bad is None else (bad | m)
    if bad is None or not bad.any():
        return None
    if bad.all():
        raise ValueError("image is nodata everywhere: no edge to find")
    return bad


def _frame(image, positions, pixel_size, mask=None, stored=None):
    """The `_Frame` of a band; `stored`: a file's integer codes (`scene_input`'s), when its values are floats."""
    V, int_limits = _one_band(image)
    int_limits, code = _integer_codes(int_limits, stored)
    # kept in its own dtype (a float64 copy of a whole chart is what costs): each band is
    # converted on its own, and the detector's 8-bit copy is made without one
    if V.shape[0] < 16 or V.shape[1] < 16:
        raise ValueError(f"image must hold at least 16 x 16 samples, got {V.shape[1]} x {V.shape[0]}")
    nodata = _nodata_of(V, mask)
    if nodata is not None:
        # filled for the detector (continuous at the border of the data: no edge of its own there), and
        # every band that reaches it, or comes within the clearance of it, is refused (`_vet`)
        from scipy.ndimage import binary_dilation

        from pushbroom.io.nodata import fill

        V = fill(V.astype(np.float64) if V.dtype.kind != "f" else V, nodata)
        r = int(math.ceil(_CLEARANCE))
        nodata = binary_dilation(nodata, structure=np.ones((2 * r + 1, 2 * r + 1), bool))
    if positions is None:
        p = positive("pixel_size", pixel_size if np.isscalar(pixel_size) else math.nan)
        return _Frame(V, np.zeros(2), np.array([p, 0.0]), np.array([0.0, p]), p, True, p, None, int_limits,
                      nodata=nodata, code=code)
    P = np.asarray(positions, dtype=float)
    if P.shape != V.shape + (2,):
        raise ValueError(f"positions must have shape {V.shape + (2,)} (image shape + (2,)), got {P.shape}")
    if not np.all(np.isfinite(P)):
        raise ValueError("positions must be finite: they hold NaN or Inf values")
    o, r1, r2, resid = _affine_fit(P)
    area = abs(r1[0] * r2[1] - r1[1] * r2[0])
    if not area > 0:
        raise ValueError("positions must span a 2-D region (they are collinear)")
    spacing = math.sqrt(area)
    if resid > 1e-3 * spacing:
        raise ValueError(
            "positions must lie on a lattice (an affine map of the sample indices) for find_edges, "
            f"got deviations up to {resid:.3g}"
        )
    lattice = resid <= 1e-6 * spacing * max(1.0, math.sqrt(V.size))
    return _Frame(V, o, r1, r2, spacing, False, 1.0, P, int_limits, bool(lattice), nodata=nodata, code=code)


def _points_along(seg, step, extend):
    """Points every `step` along each segment, extended by `extend` at both ends."""
    pts = []
    for s in seg:
        a, b = s[:2], s[2:]
        L = float(np.hypot(*(b - a)))
        t = (b - a) / max(L, 1e-300)
        k = np.arange(-extend, L + extend + 0.5 * step, step)
        pts.append(a[None, :] + k[:, None] * t[None, :])
    return np.concatenate(pts) if pts else np.zeros((0, 2))


def _border_sides(fr, step):
    """Points along each of the four sides of the sampled region (physical)."""
    rows, cols = fr.V.shape
    n = max(2, int(max(rows, cols) * fr.spacing / step))
    u = np.linspace(0, 1, n)
    c1, r1 = cols - 1.0, rows - 1.0
    sides = [(u * c1, 0 * u), (u * c1, 0 * u + r1), (0 * u, u * r1), (0 * u + c1, u * r1)]
    return [fr.to_xy(c, r) for c, r in sides]


def _strengths(fr, xy):
    """Step across each segment: |mean value 3 spacings to one side - to the other| at 8 points along it."""
    if not len(xy):
        return np.zeros(0)
    a, b = xy[:, None, :2], xy[:, None, 2:]
    u = np.linspace(0.1, 0.9, 8)[None, :, None]
    L = np.hypot(*(xy[:, 2:] - xy[:, :2]).T)[:, None, None]
    t = (b - a) / np.maximum(L, 1e-300)
    n = np.concatenate([-t[..., 1:], t[..., :1]], axis=-1)
    Minv = np.linalg.inv(np.column_stack([fr.r1, fr.r2]))
    rows, cols = fr.V.shape
    out = []
    for sgn in (1.0, -1.0):
        ij = (a + u * (b - a) + sgn * _STRENGTH_OFFSET * fr.spacing * n - fr.origin) @ Minv.T
        c = np.clip(np.rint(ij[..., 0]).astype(np.intp), 0, cols - 1)
        r = np.clip(np.rint(ij[..., 1]).astype(np.intp), 0, rows - 1)
        out.append(fr.V[r, c].astype(float).mean(axis=1))
    return np.abs(out[0] - out[1])


def _band(a, b, others, fr, *, max_half, min_half, clear, end_trim):
    """The widest-longest band about segment a-b free of `others` (points).

    Returns (t0, t1, half) along the segment's axis (t from a) or None.
    """
    L = float(np.hypot(*(b - a)))
    t = (b - a) / L
    n = np.array([-t[1], t[0]])
    rel = others - a
    pt, pd = rel @ t, rel @ n
    halves = max_half * np.array([1.0, 0.8, 0.64, 0.5, 0.4, 0.32, 0.25])
    halves = halves[:np.count_nonzero(halves >= min_half)]   # the widths tried, widest first
    # a point across the band's axis cuts the band short on its side of the centre: the nearest
    # such point on either side, for every width at once
    near = np.abs(pd)[None, :] < (halves + clear)[:, None]
    low = pt <= 0.5 * L
    left = np.where(near & low, pt, -np.inf).max(axis=1, initial=-np.inf)
    right = np.where(near & ~low, pt, np.inf).min(axis=1, initial=np.inf)
    best = None
    for half, left_end, right_end in zip(halves, left.tolist(), right.tolist()):
        lo, hi = end_trim, L - end_trim
        if left_end > -math.inf:
            lo = max(lo, left_end + clear)
        if right_end < math.inf:
            hi = min(hi, right_end - clear)
        if hi - lo <= 0:
            continue
        score = (hi - lo) * half
        if best is None or score > best[3]:
            best = (lo, hi, half, score)
    return None if best is None else best[:3]


def _in_band(fr, a, t, n, t0, t1, half):
    """Index box and mask of the samples within the band."""
    corners = np.array([a + t0 * t + half * n, a + t0 * t - half * n, a + t1 * t + half * n, a + t1 * t - half * n])
    # corners back to index space through the inverse lattice map
    M = np.column_stack([fr.r1, fr.r2])
    ij = np.linalg.solve(M, (corners - fr.origin).T).T  # (col, row)
    rows, cols = fr.V.shape
    c0 = max(0, int(math.floor(ij[:, 0].min())) - 1)
    c1 = min(cols, int(math.ceil(ij[:, 0].max())) + 2)
    r0 = max(0, int(math.floor(ij[:, 1].min())) - 1)
    r1 = min(rows, int(math.ceil(ij[:, 1].max())) + 2)
    if c1 - c0 < 2 or r1 - r0 < 2:
        return None
    if fr.positions is None:
        p = fr.pixel_size
        x = np.arange(c0, c1, dtype=float) * p - a[0]
        y = np.arange(r0, r1, dtype=float) * p - a[1]
        pt = t[0] * x[None, :] + t[1] * y[:, None]
        pd = n[0] * x[None, :] + n[1] * y[:, None]
        P = None
    else:
        P = fr.positions[r0:r1, c0:c1]
        rel = P - a
        pt, pd = rel @ t, rel @ n
    mask = (pt >= t0) & (pt <= t1) & (np.abs(pd) <= half)
    return (r0, r1, c0, c1), P, mask, pt, pd


def _band_noise(V, mask):
    """Robust noise figure of the band's samples (`mask` within the box `V`) from horizontal neighbours."""
    pair = mask[:, 1:] & mask[:, :-1]
    dv = np.diff(V, axis=1)[pair]
    return _noise_of_differences(np.abs(dv)) if dv.size else 0.0


def _vet(fr, seg_xy, k, others, opts):
    """Choose the band of segment `k` and vet it.

    Returns the edge's fields and either the reason it is rejected or, for a band still in the running,
    what `_conclude` needs once its straightness is known: (`_Band`, direction, normal, sign, length,
    width of the rise).
    """
    sp = fr.spacing
    a, b = seg_xy[k, :2], seg_xy[k, 2:]
    L = float(np.hypot(*(b - a)))
    t = (b - a) / L
    n = np.array([-t[1], t[0]])
    fields = dict(center=0.5 * (a + b), p0=a, p1=b, normal_angle=math.degrees(math.atan2(n[1], n[0])),
                  length=L, half_width=0.0, contrast=math.nan, cnr=math.nan, bend=math.nan,
                  edge_angle=_edge_angle(t, fr.r1, fr.r2), bend_sigma=math.nan, texture=math.nan, scatter=math.nan,
                  phase_cycles=math.nan)
    end_trim = max(opts["clear"], _END_FRACTION * L)
    if L - 2 * end_trim < opts["min_length"]:
        return fields, f"too short: {L / sp:.0f} samples long ({(L - 2 * end_trim) / sp:.0f} usable, " \
                       f"< {opts['min_length'] / sp:.0f})"
    band = _band(a, b, others, fr, max_half=opts["max_half"], min_half=opts["min_half"], clear=opts["clear"],
                 end_trim=end_trim)
    if band is None:
        return fields, "too near a corner or another edge: no band of samples clear of them"
    t0, t1, half = band
    fields.update(p0=a + t0 * t, p1=a + t1 * t, center=a + 0.5 * (t0 + t1) * t, length=t1 - t0, half_width=half)
    if t1 - t0 < opts["min_length"]:
        return fields, (f"too near a corner or another edge: {(t1 - t0) / sp:.0f} samples of it are clear "
                        f"(< {opts['min_length'] / sp:.0f})")
    got = _in_band(fr, a, t, n, t0, t1, half)
    if got is None:
        return fields, "too short: no samples in its band"
    (r0, r1, c0, c1), P, mask, pt, pd = got
    if fr.nodata is not None:
        touched = int(np.count_nonzero(fr.nodata[r0:r1, c0:c1] & mask))
        if touched:
            return fields, (f"touches nodata: {touched} samples of its band have no data or lie within "
                            f"{_CLEARANCE:g} spacings of it")
    V = fr.V[r0:r1, c0:c1].astype(float)
    flat = np.flatnonzero(mask)
    v, ptm, pdm = V.ravel()[flat], pt.ravel()[flat], pd.ravel()[flat]
    apd = np.abs(pdm)
    outer = apd > 0.5 * half
    side = pdm > 0
    if np.count_nonzero(outer & side) < 10 or np.count_nonzero(outer & ~side) < 10:
        return fields, "too short: too few samples on its sides"
    lv, rv = _median(v[outer & ~side]), _median(v[outer & side])
    contrast = abs(rv - lv)
    noise = _band_noise(V, mask)
    # quantisation of integer data sets a floor to the noise figure
    noise = max(noise, fr.code / math.sqrt(12.0) if fr.int_limits is not None else 0.0)
    cnr = contrast / noise if noise > 0 else math.inf
    if rv < lv:  # the normal points to the bright side
        n = -n
    fields.update(normal_angle=math.degrees(math.atan2(n[1], n[0])), contrast=contrast, cnr=cnr)
    if not cnr >= opts["min_cnr"]:
        return fields, f"low contrast: contrast-to-noise ratio {cnr:.1f} (< {opts['min_cnr']:g})"
    sgn = 1.0 if rv >= lv else -1.0
    # the straightness test's samples: `_FIRST_WINDOW` spacings about the segment, or the window its
    # second pass takes about a wide edge (`_WINDOW_SIGMAS` widths), so that it is not cut there
    width = _rise_width(v, lv, rv, half)
    near = apd <= min(half, max(_FIRST_WINDOW * sp, _WINDOW_SIGMAS * width))
    bcols = V.shape[1]   # the box's flat indices to the image's
    band = _Band(flat=(flat[near] // bcols + r0) * fr.V.shape[1] + flat[near] % bcols + c0,
                 tq=ptm[near], dq=sgn * pdm[near], nrm=n, noise=noise, contrast=contrast,
                 plateau=_every_other(ptm[outer], (side[outer] == (sgn > 0)).astype(np.intp), v[outer]))
    return fields, (band, t, n, sgn, t1 - t0, width)


def _rise_width(v, lv, rv, half):
    """The edge's width (sigma of a Gaussian ESF) from the share of a band's samples `v` on its rise.

    The band's samples are spread evenly across its full width ``2 half``: the share of them between
    25 % and 75 % of the way from level `lv` to `rv` is the rise's extent over that width.
    """
    u = (v - lv) / (rv - lv)
    share = np.count_nonzero((u > 0.25) & (u < 0.75)) / max(v.size, 1)
    return share * 2.0 * half / _QUARTILE_RISE


def _every_other(*arrays):
    """Every other sample of each array: the plateau statistics need no more, and cost half."""
    return tuple(a[::2] for a in arrays)


def _conclude(fr, fields, st, pending):
    """The verdict on a band `_vet` left pending, given its straightness `st` (`_straightness`)."""
    sp = fr.spacing
    _, t, n, sgn, length, _ = pending
    fields.update(bend=st.sagitta, bend_sigma=st.significance, texture=st.texture, scatter=st.scatter)
    # the fitted line's slope along the segment corrects its direction
    tt = t + sgn * st.slope * n
    tt /= np.hypot(*tt)
    fields["edge_angle"] = _edge_angle(tt, fr.r1, fr.r2)
    nn = sgn * np.array([-tt[1], tt[0]])
    fields["normal_angle"] = math.degrees(math.atan2(nn[1], nn[0]))
    cycles = length * math.sin(math.radians(fields["edge_angle"])) / sp
    fields["phase_cycles"] = cycles
    if cycles < _MIN_PHASE_CYCLES:
        return (f"too near 0 or 90 deg for phase coverage: {fields['edge_angle']:.2f} deg from a lattice "
                f"row, its samples shift by {cycles:.2f} spacings over its length (< {_MIN_PHASE_CYCLES:g})")
    if st.clear < _MIN_CLEAR:
        return (f"straightness untested: {st.clear} of its {st.slices} slices hold a clear step "
                f"(< {_MIN_CLEAR}; an occluded or broken stretch, texture {100 * st.texture:.0f} % of the contrast)")
    if st.curved:
        return (f"curved: sagitta {st.sagitta / sp:.2f} spacings over its length ({st.significance:.1f} sigma), "
                f"an MTF bias up to {st.bias:.4f}")
    if st.ragged:
        return (f"ragged: its locations scatter by {st.scatter / sp:.2f} spacings about a curve of sagitta "
                f"{st.sagitta / sp:.2f} spacings ({st.significance:.1f} sigma), too uncertain to call it straight "
                f"(texture {100 * st.texture:.0f} % of the contrast)")
    return None


def find_edges(
    image: npt.ArrayLike | str | os.PathLike | Scene,
    *,
    positions: npt.ArrayLike | None = None,
    pixel_size: float | None = None,
    min_length: float | None = None,
    max_half_width: float | None = None,
    min_cnr: float = _MIN_CNR,
    mask: npt.ArrayLike | None = None,
) -> EdgeSearch:
    """Find every straight edge of `image` fit for slanted-edge MTF.

    Parameters
    ----------
    image : (M, N) array_like, path or Scene
        One band (any real dtype): a chart, a calibration site, a scene;
        a path or a `pushbroom.scene.Scene` is read by
        `pushbroom.scene.open_scene` (its nodata mask and pixel size kept).
        NaN samples are nodata.
    positions : (M, N, 2) array_like, optional
        Sample positions (lattice samples, e.g. ``SimulationResult.positions``);
        default the pixel grid at `pixel_size`.
    pixel_size : float, optional
        Pixel pitch, length units (ignored with `positions`); default 1, or
        a path's own pixel size.
    min_length : float, optional
        Shortest usable stretch of an edge, length units (default 32 sample
        spacings).
    max_half_width : float, optional
        Widest half-band across an edge, length units (default 16 sample
        spacings, 32 for lattice samples; at least 7 are required).
    min_cnr : float, default 10
        Lowest accepted contrast-to-noise ratio.
    mask : (M, N) array_like of bool, optional
        True where the image has no data (besides its NaN samples). An edge
        whose band reaches nodata, or comes within 4 spacings of it, is
        rejected ("touches nodata"): the border of the data is never taken
        for an edge.

    Returns
    -------
    EdgeSearch
        ``edges``: the usable edges (`FoundEdge`, ``reason`` None);
        ``rejected``: the others, each with its reason (too short, too near a
        corner or another edge, low contrast, too near 0 or 90 deg for phase
        coverage, straightness untested, curved, ragged, touches nodata).

    Raises
    ------
    ValueError
        If `image` is not 2-D, not real, not finite or under 16 x 16
        samples; if `positions` is malformed or off a lattice; if
        `pixel_size`, `min_length`, `max_half_width` or `min_cnr` is not
        positive.

    Notes
    -----
    Segments come from EDLines (`cv2.ximgproc` edge drawing) on an 8-bit copy
    of the image; collinear pieces with a short gap are joined. Each edge is
    then measured, by `measure_edges`, on the samples of a band about it:
    along it, short of its ends by 4 spacings or 6 % of its length and of any
    other edge's samples (and the image border) by 4 spacings; across it, the
    widest of 16 x 0.8^k spacings that keeps the band longest times widest.
    Another segment counts only when its step is at least 15 % of the
    edge's: texture is read through, not avoided.

    Straightness: the band is cut into slices along the edge (one per 4
    spacings, 8 to 32); in each, the edge lies at the centroid of the
    gradient along the normal within a window about it (3 widths of the
    gradient), which a linear texture does not move (its gradient is even
    about the centre) and the slice's own step normalises. A robust (Tukey),
    gradient-weighted cubic through these locations gives the line and the
    departure from it, whose peak-to-peak value is the sagitta ``bend``, with
    its standard error from the locations' scatter about the fit. The edge is
    curved when the sagitta exceeds 4 standard errors and its ESF smear, of
    variance ``var``, biases the MTF by more than 1e-3 at some frequency up to
    Nyquist (``2 pi^2 f^2 var`` times the edge's own Gaussian-like MTF);
    ragged when a sagitta above 0.5 spacings is not significant.

    Examples
    --------
    >>> from pushbroom import targets
    >>> img, rects = targets.square_chart(256, count=1, angles=[8.0])
    >>> found = find_edges(img)
    >>> len(found.edges), sorted(round(e.normal_angle) for e in found.edges)
    (4, [-172, -82, 8, 98])
    """
    image, mask, pixel_size, stored = scene_input(image, mask, pixel_size)
    return _find(_frame(image, positions, pixel_size, mask, stored), min_length=min_length, max_half_width=max_half_width,
                 min_cnr=min_cnr)


def _find(fr, *, min_length=None, max_half_width=None, min_cnr=_MIN_CNR):
    """`find_edges` on a `_frame`."""
    opts = _options(fr, min_length=min_length, max_half_width=max_half_width, min_cnr=min_cnr)
    cand = _candidates(fr, opts)
    return _numbered(fr, _vetted(fr, cand, range(cand.count), opts))


def _options(fr, *, min_length=None, max_half_width=None, min_cnr=_MIN_CNR):
    """The search's settings in length units (`find_edges`' defaults where None), checked."""
    sp = fr.spacing
    opts = dict(
        min_length=_MIN_LENGTH * sp if min_length is None else positive("min_length", min_length),
        max_half=(_MAX_HALF_WIDTH * (1.0 if fr.grid else _LATTICE_WIDER) * sp if max_half_width is None
                  else positive("max_half_width", max_half_width)),
        min_half=_MIN_HALF_WIDTH * sp, clear=_CLEARANCE * sp,
        min_cnr=positive("min_cnr", min_cnr),
    )
    opts["min_half"] = min(opts["min_half"], opts["max_half"])
    return opts


@dataclass(frozen=True, **_RECORD)
class _Candidates:
    """The joined segments of the search (`_candidates`) and what vetting each one needs."""

    xy: np.ndarray          # (K, 4) end points (x0, y0, x1, y1), length units
    groups: list            # points along each segment (then along the four borders)
    boxes: np.ndarray       # bounding box (x0, y0, x1, y1) of each group
    strength: np.ndarray    # step across each segment (`_strengths`)
    strong: np.ndarray      # the same for every group (the borders: inf)

    @property
    def count(self):
        return len(self.xy)


def _candidates(fr, opts):
    """Detect and join the segments, and the points of every obstacle a band keeps clear of."""
    sp = fr.spacing
    if fr.grid:
        seg = _segments(fr.V)
        xy = np.concatenate([fr.to_xy(seg[:, 0], seg[:, 1]), fr.to_xy(seg[:, 2], seg[:, 3])], axis=1)
    else:
        xy = _lattice_segments(fr)
    if xy.size:
        xy = _join(xy, sp)
    else:
        xy = np.zeros((0, 4))
    pts = [_points_along(xy[k:k + 1], 0.5 * sp, opts["clear"]) for k in range(len(xy))]
    border = _border_sides(fr, 0.5 * sp)
    groups = pts + border
    # the bounding box of every group: one reduction over the groups' points (none is empty)
    allp = np.concatenate(groups)
    starts = np.cumsum([0] + [len(g) for g in groups[:-1]])
    boxes = np.concatenate([np.minimum.reduceat(allp, starts), np.maximum.reduceat(allp, starts)], axis=1)
    strength = _strengths(fr, xy)
    return _Candidates(xy=xy, groups=groups, boxes=boxes, strength=strength,
                       strong=np.concatenate([strength, np.full(len(border), np.inf)]))


def _obstacles(cand, k, opts):
    """Other edges' points (and the border's) within reach of segment `k`'s band, as `_band` takes them."""
    xy, groups, boxes, strong = cand.xy, cand.groups, cand.boxes, cand.strong
    reach = opts["max_half"] + 2 * opts["clear"]
    lo = np.minimum(xy[k, :2], xy[k, 2:]) - reach
    hi = np.maximum(xy[k, :2], xy[k, 2:]) + reach
    near = [groups[j] for j in np.nonzero((boxes[:, 0] <= hi[0]) & (boxes[:, 2] >= lo[0]) & (boxes[:, 1] <= hi[1])
                                          & (boxes[:, 3] >= lo[1]) & (strong >= _WEAK_OBSTACLE * cand.strength[k]))[0]
            if j != k]
    others = np.concatenate(near) if near else np.zeros((0, 2))
    if others.size:
        ox, oy = others[:, 0], others[:, 1]
        others = others[(ox >= lo[0]) & (ox <= hi[0]) & (oy >= lo[1]) & (oy <= hi[1])]
    return others


def _wide_options(fields, verdict, opts):
    """The search's settings for a second look at an edge too wide for its band, or None.

    An edge still in the running whose rise (`_rise_width`) needs a band wider than the one it got
    (`_WIDE_SIGMAS` widths to either side) is given the bands of at least 0.8 of that width (the
    next narrower one `_band` tries), and a clearance of `_WIDE_CLEAR` widths from other edges and
    its ends.
    """
    if not isinstance(verdict, tuple):
        return None
    width = verdict[-1]
    return _wider_band(fields, _WIDE_SIGMAS * width, opts, clear=max(opts["clear"], _WIDE_CLEAR * width))


def _tails_options(fields, tails, opts):
    """The search's settings for a second look at a measured edge whose LSF tails reach past its band, or None.

    `tails` holds what the measurement reported (`_measure_located`): how far
    from the edge its ESF still approaches the plateaus. The window that holds
    them spans up to twice that (flat part and taper), within `_TAILS_BAND`
    of it for the band's half-width, at most `_WIDE_MOST` times the default;
    None when that is not 1.25 times the band the edge had, or when the edge
    lies on a textured ground (`_TAILS_TEXTURE`).
    """
    if not tails or not fields["texture"] < _TAILS_TEXTURE:
        return None
    return _wider_band(fields, _TAILS_BAND * tails[0], opts)


def _wider_band(fields, need, opts, **extra):
    """The search's settings for bands of 0.8-1 times the half-width `need` (at most `_WIDE_MOST` times the
    default), with `extra` settings; None unless that is 1.25 times the band the edge had."""
    need = min(need, _WIDE_MOST * opts["max_half"])
    if not need > 1.25 * fields["half_width"]:
        return None
    return dict(opts, max_half=max(need, opts["max_half"]), min_half=0.8 * need, **extra)


def _vetted(fr, cand, ks, opts):
    """``[fields, reason]`` of the candidates `ks` (indices of `cand`): vetted, then tested for straightness."""
    found, wider = [], []
    for k in ks:
        fields, reason = _vet(fr, cand.xy, k, _obstacles(cand, k, opts), opts)
        found.append([fields, reason])
        wide = _wide_options(fields, reason, opts)
        if wide is not None:   # a wide edge: vetted again on a band sized from its width
            again = list(_vet(fr, cand.xy, k, _obstacles(cand, k, wide), wide))
            if isinstance(again[1], tuple):
                wider.append((len(found) - 1, again))
    # the bands still in the running are tested for straightness together (`_straightness`)
    pending = [f for f in found if isinstance(f[1], tuple)] + [f for _, f in wider]
    for f, st in zip(pending, _straightness(fr, [f[1][0] for f in pending])):
        f[1] = _conclude(fr, f[0], st, f[1])
    for i, f in wider:   # the wider band where it passes; else the verdict on the first band stands
        if f[1] is None:
            found[i] = f
    return found


def _found_edge(new_id, fields, reason):
    """The `FoundEdge` of a vetted candidate's fields."""
    return FoundEdge(id=new_id, reason=reason, **{k: (np.asarray(v, float) if k in ("center", "p0", "p1")
                                                     else float(v)) for k, v in fields.items()})


def _reading_order(fr, found):
    """The indices of `found` (``[fields, reason]``) in id order: the usable edges in reading order, then the rest."""
    sp = fr.spacing

    def reading(i):
        c = found[i][0]["center"]
        return (round(float(c[1]) / (8 * sp)), float(c[0]))

    order = sorted((i for i in range(len(found)) if found[i][1] is None), key=reading)
    return order + sorted((i for i in range(len(found)) if found[i][1] is not None), key=reading)


def _numbered(fr, found):
    """The `EdgeSearch` of the vetted candidates `found`: ids 1..N in `_reading_order`."""
    edges, rejected = [], []
    for new_id, i in enumerate(_reading_order(fr, found), start=1):
        fields, reason = found[i]
        (edges if reason is None else rejected).append(_found_edge(new_id, fields, reason))
    return EdgeSearch(edges=tuple(edges), rejected=tuple(rejected))
