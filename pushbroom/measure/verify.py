"""Verification suite: the simulator's measured edge MTF against Gu's theory.

For a sensor, an analytic band-limited edge (`pushbroom.targets.edge`) is
imaged by `pushbroom.simulate` at a sweep of normal directions, with the
guard filter on and off; `pushbroom.edge.measure` measures it on the charge
(the lattice samples, with their positions) and on the restored image, and
the result is compared with ``theory.mtf_polar`` times the edge's own MTF
``exp(-2 pi^2 sigma^2 f^2)``.

Floors (a direction passes when all its checked rows pass):

* guard off, charge: ``max |measured - theory| <= 0.01`` on ``[0, 2 w_cut]``.
  The charge samples the pre-sampling edge, so the edge MTF is eq. (21)
  without its rect factors, well beyond the cutoff (docs/theory.md sec. 7).
* guard on, charge, and the restored image with the guard on or off:
  ``max |measured - theory| <= 0.01`` on ``[0, 0.85 w_cut]`` and mean
  measured MTF ``<= 0.03`` on ``[1.15 w_cut, 1.5 w_cut]``: the cell's rect
  cuts the response at ``w_cut(phi)``, and a finite window smears that step
  over a few ``1/L``.

The restored image is band-limited to the cell in both modes, so it is
compared with the guarded theory. Without the guard it also holds every
aliased component at its folded frequency ``w - w_pq`` (docs/theory.md sec. 6);
the folded copies of an edge's spectrum run parallel to the normal but off
it (``w_pq`` is not along the normal unless the edge lies along a lattice
row), so averaging along the edge, which is what the edge method does,
cancels them: the slanted edge measures the in-cell transfer of an aliased
sensor too.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from pushbroom import theory
from pushbroom.measure._crossing import level_crossing
from pushbroom.measure._verify_report import (
    DirectionResult,
    TrackCheck,
    VerifyReport,
    _same_direction,
    report_files,
    table_csv,
    table_markdown,
    track_summary,
    window_summary,
    write_report,
)
from pushbroom.sensor import Sensor

__all__ = ["DirectionResult", "VerifyReport", "TrackCheck", "run", "default_directions", "track_checks",
           "track_summary", "lsf_half_width", "window_summary",
           "write_report", "table_markdown", "table_csv", "report_files",
           "MAX_ERROR", "MAX_MEAN_BEYOND", "GUARD_OFF_RANGE", "GUARD_ON_BELOW", "GUARD_ON_BEYOND",
           "TRACK_SLANT_DEG", "TAIL_FRACTION"]

#: Floor of every checked row: the largest ``|measured - theory|`` on its checked range.
MAX_ERROR: float = 0.01
#: Floor of the rows compared with the guarded theory: the largest mean
#: measured MTF on `GUARD_ON_BEYOND`, beyond the cutoff.
MAX_MEAN_BEYOND: float = 0.03
#: Checked range without the guard, in units of the cutoff: ``[0, 2 w_cut]``.
GUARD_OFF_RANGE: float = 2.0
#: Checked range of the error against the guarded theory, in units of the
#: cutoff: ``[0, 0.85 w_cut]``.
GUARD_ON_BELOW: float = 0.85
#: Range of the mean measured MTF beyond the cutoff (guarded theory), in
#: units of the cutoff: ``[1.15, 1.5] w_cut``.
GUARD_ON_BEYOND: tuple[float, float] = (1.15, 1.5)

#: Directions whose edge lies within this angle of a short lattice row (_ROWS)
#: are skipped: the projected sample phases are degenerate there.
_ROW_ALIGNED_DEG = 1.0

#: A track direction (across- or along-track) whose edge runs along a lattice
#: row is measured this far off it instead (and then twice, three times as
#: far, both ways, while that runs along a row too): the 5 deg slant of the
#: ISO 12233 edge.
TRACK_SLANT_DEG: float = 5.0
_TRACK_STEPS = (1, -1, 2, -2, 3, -3)

#: Central fraction of the charge / restored image used as the ROI: the
#: reflected boundary bends the edge near the frame's border.
_ROI_FRACTION = 0.8

#: Flat half-width and cosine-taper length of the LSF window, as fractions
#: of the ROI's half-extent along the normal: the rect of the guard cell makes
#: the LSF ring with 1/x tails, so the window must be long, and a long taper
#: keeps the leakage of the cell's step away from 0.85 w_cut (measured: max
#: error 0.002 at 512 px against 0.008 with a 25 % taper).
_WINDOW = 0.3
_TAPER = 0.5

#: The flat part of the LSF window must hold all but this fraction of the
#: sensor's theoretical line spread (guard off, with every factor and the
#: target's blur, `lsf_half_width`): a 1/x^2 tail (diffraction) cut at the
#: window biases the measured MTF by about this much, a fifth of the floor.
TAIL_FRACTION: float = 0.002
#: With a window grown to hold the tails, the taper is at least this
#: fraction of the flat half-width (and what is left of the ROI otherwise).
_TAPER_MIN = 0.5
#: The window (flat + taper) ends within this fraction of the ROI's
#: half-extent along the normal.
_REACH = 0.95
#: Automatic image size: at least this, in multiples of `_SIZE_STEP` pixels.
_SIZE_MIN = 512
_SIZE_STEP = 64

_FREQS = 151

#: Lattice rows (primitive vectors m r1 + k r2) along which an edge is not
#: measured: its samples project onto a grid of spacing A/|m r1 + k r2|,
#: too coarse for frequencies up to twice the cutoff when |m|, |k| <= 2.
_ROWS = ((1, 0), (0, 1), (1, 1), (1, -1), (1, 2), (1, -2), (2, 1), (2, -1))


def _row_aligned(sensor: Sensor, phi: float) -> bool:
    """True if the edge of normal `phi` (deg from i) runs within 1 deg of a short lattice row."""
    ang = math.radians(phi + sensor.array_angle)
    t = np.array([-math.sin(ang), math.cos(ang)])
    r1, r2 = sensor.sampling_vectors
    for m, k in _ROWS:
        r = m * r1 + k * r2
        c = min(1.0, abs(float(t @ r)) / float(np.hypot(*r)))
        if math.degrees(math.acos(c)) < _ROW_ALIGNED_DEG:
            return True
    return False


def default_directions(sensor: Sensor, *, step: float = 15.0) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """Directions phi = 0, step, ... < 180 deg, split into (used, skipped as row-aligned).

    Parameters
    ----------
    sensor : Sensor
        Its sampling lattice decides which directions are skipped.
    step : float, default 15
        Spacing of the directions, degrees, in (0, 180].

    Returns
    -------
    used, skipped : tuple of float
        Directions phi (degrees from the array direction **i**) whose edge
        does not, and does, run within 1 deg of a short lattice row (the
        projected sample phases are degenerate there).

    Raises
    ------
    ValueError
        If `step` is not in (0, 180].

    Examples
    --------
    >>> s = Sensor(1, 1, 1, 1, 1, 1)                 # square lattice
    >>> used, skipped = default_directions(s, step=30.0)
    >>> used, skipped
    ((30.0, 60.0, 120.0, 150.0), (0.0, 90.0))
    """
    if not (math.isfinite(step) and 0 < step <= 180):
        raise ValueError(f"step must be in (0, 180] degrees, got {step!r}")
    phis = [k * step for k in range(int(math.ceil(180.0 / step - 1e-9)))]
    used = tuple(float(p) for p in phis if not _row_aligned(sensor, p))
    skipped = tuple(float(p) for p in phis if _row_aligned(sensor, p))
    return used, skipped


def track_checks(sensor: Sensor, directions: Sequence[float] | None = None) -> tuple[TrackCheck, TrackCheck]:
    """How a sweep checks the across- and along-track directions of `sensor`.

    Parameters
    ----------
    sensor : Sensor
        Its across- and along-track directions and sampling lattice.
    directions : sequence of float, optional
        The directions given to `run`; None for its default sweep.

    Returns
    -------
    (TrackCheck, TrackCheck)
        Across-track, then along-track. By default each is measured at its
        own direction unless its edge runs along a short lattice row (the
        projected sample phases are degenerate there: the slanted-edge
        method cannot measure it); it is then measured `TRACK_SLANT_DEG` off
        it, the slant ISO 12233 gives its edge, where the theory is compared
        at that direction. With `directions` given, a track direction is
        measured only if it is among them.

    Examples
    --------
    >>> s = Sensor(1, 1, 1, 1, 1, 1, scan_angle=90.0)   # square lattice
    >>> [(t.name, t.direction, t.measured_at) for t in track_checks(s)]
    [('across-track', 0.0, 5.0), ('along-track', 90.0, 95.0)]
    """
    out = []
    for name, phi in (("across-track", sensor.across_track_direction),
                      ("along-track", sensor.along_track_direction)):
        if directions is not None:
            given = [float(d) for d in directions if _same_direction(float(d), phi)]
            if not given:
                out.append(TrackCheck(name, phi, None, "not among the directions given"))
            elif _row_aligned(sensor, phi):
                out.append(TrackCheck(name, phi, None, "its edge runs along a lattice row (degenerate sample "
                                      "phases): the slanted-edge method cannot measure it"))
            else:
                out.append(TrackCheck(name, phi, given[0], ""))
            continue
        if not _row_aligned(sensor, phi):
            out.append(TrackCheck(name, phi, phi, ""))
            continue
        for k in _TRACK_STEPS:
            alt = float((phi + k * TRACK_SLANT_DEG) % 180.0)
            if not _row_aligned(sensor, alt):
                out.append(TrackCheck(name, phi, alt, f"its edge runs along a lattice row (degenerate sample "
                                      f"phases), so it is measured {k * TRACK_SLANT_DEG:+g} deg off it, "
                                      f"the slant of the ISO 12233 edge"))
                break
        else:
            out.append(TrackCheck(name, phi, None, f"its edge and those up to {3 * TRACK_SLANT_DEG:g} deg off "
                                  f"it run along lattice rows (degenerate sample phases)"))
    return tuple(out)


def lsf_half_width(sensor: Sensor, phi: float, *, sigma: float, fraction: float = TAIL_FRACTION) -> float:
    """Half-width of the window that holds the sensor's line spread to `fraction`.

    Parameters
    ----------
    sensor : Sensor
        With its extra factors (optics, TDI, ...).
    phi : float
        Direction of the edge normal, degrees from the array direction **i**.
    sigma : float
        Gaussian blur of the target edge, length units, > 0 (its LSF is
        convolved in; it also bounds the band to integrate).
    fraction : float, default `TAIL_FRACTION`
        Largest share of the LSF's area allowed outside ``[c - W, c + W]``,
        in (0, 0.5); ``c`` is the LSF's centroid.

    Returns
    -------
    float
        The smallest ``W`` (length units) such that every longer window of
        the trial sequence (ratio 1.05) also leaves at most `fraction` out.

    Raises
    ------
    ValueError
        If `fraction` is not in (0, 0.5), `sigma` is not positive, or the
        response is so long-tailed that no window up to 10^5 sample
        spacings holds it.

    Notes
    -----
    The pre-sampling transfer along the normal (guard off: eq. (21)'s
    smear and aperture factors, every factor of ``sensor.factors``, and
    ``exp(-2 pi^2 sigma^2 f^2)``) gives the area inside the window directly,

        int_{c-W}^{c+W} LSF = 2 int_0^inf Re[H(f) e^{2 pi i f c}] sin(2 pi W f) / (pi f) df,

    evaluated by the trapezoid rule on a grid fine against ``1/W``. With the
    guard the LSF also rings with the cell's 1/x tails; those are handled by
    the window's long taper, not by this width.

    Examples
    --------
    >>> s = Sensor(1, 1, 1, 1, 1, 1)
    >>> round(lsf_half_width(s, 30.0, sigma=1.0), 1)   # box smear and apertures, blurred
    3.3
    """
    fr = float(fraction)
    if not (math.isfinite(fr) and 0 < fr < 0.5):
        raise ValueError(f"fraction must be in (0, 0.5), got {fraction!r}")
    sg = float(sigma)
    if not (math.isfinite(sg) and sg > 0):
        raise ValueError(f"sigma must be a positive finite length, got {sigma!r}")
    ang = math.radians(float(phi) + sensor.array_angle)
    cs, sn = math.cos(ang), math.sin(ang)
    spacing = math.sqrt(sensor.sampling_cell_area)
    # the band to integrate: the target's Gaussian is below 1e-12 beyond 1.18 / sigma
    fmax = 1.18 / sg
    h0 = 1e-7 * fmax
    hd = complex(theory.transfer(sensor, h0 * cs, h0 * sn, guard=False))
    centre = -math.atan2(hd.imag, hd.real) / (2.0 * math.pi * h0)
    w_lo = 0.25 * max(sg, 0.1 * spacing)
    w_hi = 1e5 * spacing
    while w_lo < w_hi:
        # one decade of trial windows, on a grid of >= 16 nodes per period of the longest
        trial = w_lo * 1.05 ** np.arange(48)
        n = int(max(16.0 * fmax * trial[-1], 4096))
        if n > 4_000_000:
            break
        f = np.linspace(0.0, fmax, n)
        h = theory.transfer(sensor, f * cs, f * sn, guard=False) * np.exp(-2.0 * math.pi ** 2 * sg ** 2 * f ** 2)
        g = np.real(h * np.exp(2j * math.pi * f * centre))
        g[0] *= 0.5
        g[-1] *= 0.5
        g *= f[1] - f[0]
        fi = 1.0 / (math.pi * np.maximum(f, 1e-300))
        inside = np.empty(trial.size)
        for k, W in enumerate(trial):
            ker = np.sin((2.0 * math.pi * W) * f) * fi
            ker[0] = 2.0 * W
            inside[k] = 2.0 * float(g @ ker)
        bad = np.abs(1.0 - inside) > fr
        if not bad[-10:].any():
            last = np.nonzero(bad)[0]
            return float(trial[last[-1] + 1] if last.size else trial[0])
        w_lo = float(trial[-10])
    raise ValueError(
        f"the line spread of this sensor along phi = {phi!r} deg is not held to fraction {fr!r} by any window "
        f"up to {w_hi:.4g} length units"
    )


def _roi(shape):
    rows, cols = shape[:2]
    x0, y0 = int(round(0.5 * (1 - _ROI_FRACTION) * cols)), int(round(0.5 * (1 - _ROI_FRACTION) * rows))
    return x0, y0, max(8, int(round(_ROI_FRACTION * cols))), max(8, int(round(_ROI_FRACTION * rows)))


def _window(width, half):
    """Flat half-width and taper of the LSF window for a line spread `width` and ROI half-extent `half`."""
    w = max(width, _WINDOW * half)
    t = _TAPER * half
    if w + t > _REACH * half:
        t = max(_REACH * half - w, _TAPER_MIN * w)
        k = min(1.0, _REACH * half / (w + t))
        w, t = k * w, k * t
    return w, t


def _interleaved(charge, positions):
    """``(K, N, M)`` charge and positions of K arrays as ``(N, M K)``: line n holds every array's line n."""
    K, N, M = charge.shape
    return (np.moveaxis(charge, 0, -1).reshape(N, M * K),
            np.moveaxis(positions, 0, 2).reshape(N, M * K, 2))


def _half_extent(pos, roi, nvec):
    x0, y0, w, h = roi
    pr = pos[y0:y0 + h, x0:x0 + w].reshape(-1, 2) @ nvec
    return 0.5 * float(pr.max() - pr.min())


def run(sensor: Sensor, *, directions: Sequence[float] | None = None, size: int | None = None,
        sigma: float = 1.0, pixel_size: float = 1.0, guards: Sequence[bool] = (False, True),
        sources: Sequence[str] = ("charge", "restored"), offset: float = 0.37,
        tail_fraction: float = TAIL_FRACTION, guard_cell: str = "parallelogram") -> VerifyReport:
    """Image edges with `sensor` at a sweep of directions and compare with theory.

    Parameters
    ----------
    sensor : Sensor
        Lengths in the unit of `pixel_size`.
    directions : sequence of float, optional
        phi, degrees from the array direction. Default: every 15 deg, and
        the across- and along-track directions (or, where their edge runs
        along a lattice row, a direction 5 deg off it; see `track_checks`,
        recorded in ``track``). Either way, directions whose edge runs along
        a short lattice row are skipped (listed in ``skipped``; see
        `default_directions`).
    size : int, optional
        Side of the square input edge image, pixels. Default: from the
        sensor's line spread, the smallest multiple of 64 (at least 512) whose
        ROI holds, along every direction measured, a window flat over
        `lsf_half_width` plus a taper of half that.
    sigma : float, default 1
        Gaussian blur of the target edge, pixels (>= 0.7 keeps the input
        band-limited; the target's MTF is ``exp(-2 pi^2 sigma^2 f^2)``).
    pixel_size : float, default 1
        Input pixel size in the sensor's length unit.
    guards : sequence of bool, default (False, True)
    sources : sequence of {"charge", "restored"}
    offset : float, default 0.37
        Edge offset from the image centre along the normal, pixels.
    tail_fraction : float, default `TAIL_FRACTION`
        Share of the theoretical line spread the window's flat part may leave
        out (`lsf_half_width`).
    guard_cell : {"parallelogram", "voronoi"}, default "parallelogram"
        The cell of the guard and recovery filters (docs/theory.md sec. 9),
        in the simulation and in the theory it is compared with (the cutoff
        ``w_cut(phi)`` is that cell's).

    Returns
    -------
    VerifyReport

    Raises
    ------
    ValueError
        If `size` < 64, `sigma` or `pixel_size` is not positive, `guard_cell` is unknown,
        `tail_fraction` is not in (0, 0.5), a direction
        is not finite, every direction given runs along a lattice row,
        `sources` names an unknown source, or the simulator
        refuses the sensor (e.g. the input is too coarse for it).

    Notes
    -----
    Theory: eq. (21) (``theory.mtf_polar``) at the direction phi, times the
    target's own MTF; the cutoff ``w_cut(phi)`` of docs/theory.md sec. 5.

    The LSF window of every measurement is explicit and recorded in its row:
    flat over ``W = max(lsf_half_width, 0.3 h)`` and tapering over
    ``max(0.5 h, ...)`` within ``0.95 h``, ``h`` the ROI's half-extent along
    the normal. The flat part holds the sensor's own tails (diffraction gives
    the LSF 1/x^2 tails, cut at ``W`` they bias the MTF by about
    `tail_fraction`); the long taper keeps the leakage of the guard cell's
    step (1/x ringing) away from ``0.85 w_cut``. A `size` too small for the
    window shrinks it; the row's ``window`` then falls below ``lsf_width``.

    Examples
    --------
    >>> s = Sensor.from_fill_factors(4.0, fill_factor=0.9, duty_cycle=0.8)
    >>> rep = run(s, directions=[30.0], size=128, guards=(False,), sources=("charge",))
    >>> rep.passed
    True
    """
    from pushbroom.theory._cells import check_guard_cell

    check_guard_cell(guard_cell)
    if size is not None and not int(size) >= 64:
        raise ValueError(f"size must be at least 64 pixels, got {size!r}")
    sg = float(sigma)
    if not (math.isfinite(sg) and sg > 0):
        raise ValueError(f"sigma must be a positive finite number of pixels, got {sigma!r}")
    p = float(pixel_size)
    if not (math.isfinite(p) and p > 0):
        raise ValueError(f"pixel_size must be a positive finite number, got {pixel_size!r}")
    for src in sources:
        if src not in ("charge", "restored"):
            raise ValueError(f"sources must be 'charge' and/or 'restored', got {src!r}")
    track, used, skipped = _sweep(sensor, directions)
    tf = float(tail_fraction)
    if not (math.isfinite(tf) and 0 < tf < 0.5):
        raise ValueError(f"tail_fraction must be in (0, 0.5), got {tail_fraction!r}")
    widths = {phi: lsf_half_width(sensor, phi, sigma=sg * p, fraction=tf) for phi in used}
    if size is None:
        # the ROI's half-extent along the normal is at least half its side
        need = (1.0 + _TAPER_MIN) * max(widths.values()) / (_REACH * 0.5 * _ROI_FRACTION * p)
        n = max(_SIZE_MIN, _SIZE_STEP * int(math.ceil(need / _SIZE_STEP)))
    else:
        n = int(size)
    edge = _Edge(size=n, sigma=sg * p, offset=offset * p, pixel_size=p)
    results = []
    for phi in used:
        results += _direction(sensor, phi, edge, guards=guards, sources=sources, width=widths[phi],
                              guard_cell=guard_cell)
    return VerifyReport(
        sensor=sensor, sigma=sg, size=n, pixel_size=p, tail_fraction=tf, directions=used, skipped=skipped,
        results=tuple(results), track=track,
    )


def _sweep(sensor, directions):
    """The track checks, and the directions `run` measures and skips (row-aligned)."""
    track = track_checks(sensor, directions)
    if directions is None:
        used, skipped = default_directions(sensor)
        # the track directions (or their stand-ins a slant off a lattice row) join the sweep
        extra = [t.measured_at for t in track
                 if t.measured_at is not None and not any(_same_direction(t.measured_at, u) for u in used)]
        used = tuple(sorted(set(used) | set(extra)))
    else:
        given = tuple(float(d) for d in directions)
        if not all(math.isfinite(d) for d in given) or not given:
            raise ValueError(f"directions must be finite degrees, got {directions!r}")
        used = tuple(d for d in given if not _row_aligned(sensor, d))
        skipped = tuple(d for d in given if _row_aligned(sensor, d))
        if not used:
            raise ValueError(
                f"directions must include one whose edge is not along a lattice row, got {directions!r}"
            )
    return track, used, skipped


@dataclass(frozen=True)
class _Edge:
    """The target edge of a sweep: image side (pixels), blur, offset and pixel size (length units)."""

    size: int
    sigma: float
    offset: float
    pixel_size: float


def _direction(sensor, phi, edge, *, guards, sources, width, guard_cell):
    """The rows of direction `phi`: its edge simulated in each guard mode, measured on each source."""
    from pushbroom.measure import targets
    from pushbroom.simulation.simulator import simulate

    p = edge.pixel_size
    nang = phi + sensor.array_angle
    img = targets.edge(edge.size, normal=nang, sigma=edge.sigma, offset=edge.offset, pixel_size=p)
    wc = float(theory.cutoff(sensor, phi, guard_cell=guard_cell))
    # the restored image only when measured on (without the guard it is most of the cost)
    need_restored = "restored" in sources
    rows = []
    for guard in guards:
        sim = simulate(img, sensor, pixel_size=p, guard=bool(guard), restored=need_restored, guard_cell=guard_cell)
        hi = GUARD_ON_BEYOND[1] if guard else GUARD_OFF_RANGE
        f = np.linspace(0.0, hi * wc, _FREQS)
        for src in sources:
            if src == "charge":
                data, pos = sim.charge, sim.positions
                if data.ndim == 3:      # several arrays: their union's samples, interleaved per line
                    data, pos = _interleaved(data, pos)
            else:
                data, pos = sim.restored, None
            m = _measure(data, pos, p, phi + sensor.array_angle, f, width)
            rows.append(_compare(sensor, phi, m, f, wc, edge.sigma, guard=bool(guard), source=src, width=width,
                                 guard_cell=guard_cell))
    return rows


def _measure(data, pos, p, nang, f, width):
    """`pushbroom.edge.measure` on the charge (positions `pos`) or the restored image (pixel size `p`).

    A long window in every mode: with the guard (and in the restored image,
    band-limited to the cell) the LSF rings with 1/x tails, and optics
    factors such as diffraction give 1/x^2 tails; the images are noise-free,
    so the length costs nothing.
    """
    from pushbroom.measure import edge

    nvec = np.array([math.cos(math.radians(nang)), math.sin(math.radians(nang))])
    roi = _roi(data.shape)
    if pos is not None:
        half = _half_extent(pos, roi, nvec)
    else:
        rows, cols = np.mgrid[0:data.shape[0], 0:data.shape[1]]
        half = _half_extent(np.stack([cols * p, rows * p], axis=-1), roi, nvec)
    window, taper = _window(width, half)
    kw = {"positions": pos} if pos is not None else {"pixel_size": p}
    return edge.measure(data, roi=roi, frequencies=f, window=window, taper=taper, **kw)


def _compare(sensor, phi, m, f, wc, sigma, *, guard, source, width, guard_cell):
    """The row of one measurement `m`: against theory times the target's MTF, and whether it passes."""
    from pushbroom.measure import targets

    th_guard = True if source == "restored" else guard
    truth = targets.edge_mtf(f, sigma=sigma) * theory.mtf_polar(sensor, f, phi, guard=th_guard,
                                                                 guard_cell=guard_cell)
    err = np.abs(m.mtf - truth)
    if th_guard:
        below = f <= GUARD_ON_BELOW * wc
        beyond = (f >= GUARD_ON_BEYOND[0] * wc) & (f <= GUARD_ON_BEYOND[1] * wc)
        max_err = float(err[below].max())
        mean_beyond = float(m.mtf[beyond].mean())
        ok = max_err <= MAX_ERROR and mean_beyond <= MAX_MEAN_BEYOND
    else:
        max_err = float(err.max())
        mean_beyond = math.nan
        ok = max_err <= MAX_ERROR
    tcut = float(targets.edge_mtf(wc, sigma=sigma) * theory.nyquist_mtf(sensor, phi, guard_cell=guard_cell))
    return DirectionResult(
        direction=float(phi),
        normal_angle=float(phi + sensor.array_angle),
        guard=guard,
        source=source,
        frequency=f,
        measured=m.mtf,
        theory=truth,
        cutoff=wc,
        max_error=max_err,
        mean_beyond=mean_beyond,
        mtf50_measured=level_crossing(f, m.mtf),
        mtf50_theory=level_crossing(f, truth),
        mtf_cut_measured=float(np.interp(wc, f, m.mtf)),
        mtf_cut_theory=tcut,
        window=float(m.window),
        taper=float(m.taper),
        lsf_width=float(width),
        checked=True,
        passed=bool(ok),
        warnings=m.warnings,
    )
