"""`measure_edges`: every straight edge of an image, found and measured.

Each edge that `pushbroom.edge.find_edges` accepts is measured with the
stages of `pushbroom.edge.measure` on its band (the first estimate of the
line is the detected segment), shared with forked worker processes when
there are many (with the vetting of the detected segments, when the survey
searches for them itself).
"""

from __future__ import annotations

import contextlib
import math
import os
import pickle
import signal
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from pushbroom._shared.checks import positive
from pushbroom.measure.edge._find import (
    EdgeSearch,
    FoundEdge,
    _band_noise,
    _candidates,
    _found_edge,
    _frame,
    _in_band,
    _tails_options,
    _options,
    _reading_order,
    _vetted,
)
from pushbroom.measure.edge._inputs import scene_input
from pushbroom.measure.edge._measure import _measure_located
from pushbroom.measure.edge._numeric import _percentiles
from pushbroom.measure.edge._result import EdgeMTF
from pushbroom.measure.edge._stages import _Located, _Samples

if TYPE_CHECKING:
    from pushbroom.io.scene import Scene

__all__ = ["MeasuredEdge", "EdgeSurvey", "measure_edges"]

#: Edges per worker process below which the measurement stays in-process.
_PARALLEL_MIN = 8

#: Wider bands tried for an edge whose LSF tails reach past its band (`_measured_with_room`).
_MORE_LOOKS = 3


@dataclass(frozen=True)
class MeasuredEdge:
    """One measured edge of `measure_edges`: where it is and its `EdgeMTF`.

    Parameters
    ----------
    edge : FoundEdge
        The edge as `pushbroom.edge.find_edges` found it, with its band.
    result : EdgeMTF
        Its measurement (`pushbroom.edge.measure`'s stages on the band).
    """

    edge: FoundEdge
    result: EdgeMTF

    @property
    def id(self) -> int:
        """The edge's number, `FoundEdge.id`."""
        return self.edge.id


@dataclass(frozen=True)
class EdgeSurvey:
    """Result of `measure_edges`.

    Parameters
    ----------
    edges : tuple of MeasuredEdge
        The measured edges, in id order.
    rejected : tuple of FoundEdge
        Edges found unfit (or whose measurement failed), each with its reason.
    unit : str
        ``"px"`` for an image on its pixel grid at pixel size 1, else
        ``"length unit"``.
    """

    edges: tuple[MeasuredEdge, ...]
    rejected: tuple[FoundEdge, ...]
    unit: str


def _measure_one(fr, e, window, frequencies, tails=None):
    """Measure edge `e` on its band with the stages of `edge.measure` (`tails`: as `_measure_located`'s)."""
    a, b = e.p0, e.p1
    L = float(np.hypot(*(b - a)))
    t = (b - a) / L
    n = np.array([-t[1], t[0]])
    got = _in_band(fr, a, t, n, 0.0, L, e.half_width)
    (r0, r1, c0, c1), P, mask, _, pd = got
    V = fr.V[r0:r1, c0:c1].astype(float)
    if fr.grid:
        rr, cc = np.nonzero(mask)
        Pm = np.column_stack([(cc + c0) * fr.pixel_size, (rr + r0) * fr.pixel_size])
        origin, r1v, r2v, lattice = np.array([c0, r0], float) * fr.pixel_size, fr.r1, fr.r2, True
    else:
        Pm = P[mask]
        origin, r1v, r2v = fr.origin + c0 * fr.r1 + r0 * fr.r2, fr.r1, fr.r2
        lattice = fr.lattice
    XY = np.ascontiguousarray(Pm.T)
    cen = XY.mean(axis=1)
    XY -= cen[:, None]
    S = _Samples(V=V, X=XY[0], Y=XY[1], v=V[mask], centroid=cen, origin=origin,
                 r1=r1v, r2=r2v, spacing=fr.spacing, lattice=lattice, grid=fr.grid, int_limits=fr.int_limits,
                 code=fr.code,
                 XY=XY)
    phi = math.radians(e.normal_angle)
    nrm = np.array([math.cos(phi), math.sin(phi)])
    rho = float(nrm @ (a - cen))
    noise0 = _band_noise(V, mask)
    lo0, hi0 = _percentiles(S.v, (2.0, 98.0))
    loc = _Located(phi=phi, rho=rho, rows=int(L / fr.spacing), low=float(lo0), high=float(hi0), noise=noise0)
    freq = None if frequencies is None else np.asarray(frequencies, dtype=float).ravel()
    return _measure_located(S, loc, window=window, freq_req=freq, tails=tails)


_WORK = {}


def _worker_signals():
    """In a forked worker: SIGTERM kills (the parent's handler, such as the CLI's, would turn it into an
    exception in a process that must not clean up the parent's files), SIGINT is left to the parent."""
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _work(i):
    fr, edges, window, frequencies = _WORK["args"]
    try:
        return i, _measure_one(fr, edges[i], window, frequencies), None
    except ValueError as exc:
        return i, None, str(exc)


def _measured(chunk):
    """`_work` of the edges of `chunk` (indices of ``_WORK["args"]``'s edges)."""
    return [_work(i) for i in chunk]


def _searched(chunk):
    """The candidates of `chunk` (indices of ``_WORK["search"]``'s), vetted, and those accepted measured.

    Returns ``(k, [fields, reason], EdgeMTF or None, refusal or None)`` for each.
    """
    fr, cand, opts, window, frequencies = _WORK["search"]
    out = []
    for k, (fields, reason) in zip(chunk, _vetted(fr, cand, chunk, opts)):
        res = err = None
        if reason is None:   # measured as `measure_edges` measures a `FoundEdge` (its id comes later)
            fields, res, err = _measured_with_room(fr, cand, k, fields, opts, window, frequencies)
        out.append((k, [fields, reason], res, err))
    return out


def _measured_with_room(fr, cand, k, fields, opts, window, frequencies):
    """The measurement of the vetted candidate `k`, on a wider band where its LSF tails need one.

    While the measurement reports tails beyond its band (a restored
    product's ringing) and no `window` is given, the candidate is vetted
    again on the band that holds them (`_tails_options`, which a band's own
    report bounds: up to `_MORE_LOOKS` times); where that passes, the edge
    is measured on it, and kept when its window is the longer. Returns
    ``(fields, EdgeMTF or None, refusal or None)``.
    """
    tails = []
    try:
        res = _measure_one(fr, _found_edge(0, fields, None), window, frequencies, tails=tails)
    except ValueError as exc:
        return fields, None, str(exc)
    for _ in range(_MORE_LOOKS if window is None else 0):
        wide = _tails_options(fields, tails, opts)
        if wide is None:
            break
        ((wider, reason),) = _vetted(fr, cand, [k], wide)
        if reason is not None:
            break
        tails = []
        try:
            again = _measure_one(fr, _found_edge(0, wider, None), window, frequencies, tails=tails)
        except ValueError:
            break
        if not again.window + again.taper > res.window + res.taper:
            break
        fields, res = wider, again
    return fields, res, None


def _child(chunk, fd, work):
    """In a forked worker: `work` the indices of `chunk`, send ``("ok", results)`` or ``("error", exception)``
    through the pipe `fd`, and end the process (never returning into the parent's code)."""
    code = 1
    try:
        _worker_signals()
        try:
            reply = ("ok", work(chunk))
        except BaseException as exc:  # re-raised in the parent, as one process would raise it
            reply = ("error", exc)
        try:
            data = pickle.dumps(reply, protocol=pickle.HIGHEST_PROTOCOL)
        except Exception as exc:  # an exception that does not pickle: its text
            data = pickle.dumps(("error", RuntimeError(f"{type(exc).__name__}: {exc}")))
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        code = 0
    finally:
        os._exit(code)


def _in_workers(n, nw, work=_measured):
    """`work` of indices 0..n-1 on `nw` processes: this one and ``nw - 1`` forked workers.

    `work` maps a range of indices to a list of results, each a tuple whose
    first item is its index (`_measured`: the edges' measurements,
    `_searched`: the candidates' verdicts and measurements). Each process
    takes every ``nw``-th index; the workers send their results back through
    a pipe. A worker that ended without sending them (killed) has its indices
    worked here; on any exception here (an interrupt), the workers are killed
    before it propagates.
    """
    chunks = [range(k, n, nw) for k in range(nw)]
    children = []
    try:
        for chunk in chunks[1:]:
            r, w = os.pipe()
            pid = os.fork()
            if pid == 0:  # pragma: no cover - the worker (its coverage is not collected)
                os.close(r)
                _child(chunk, w, work)
            os.close(w)
            children.append((pid, r, chunk))
        out = work(chunks[0])
        while children:
            pid, r, chunk = children[0]
            children[0] = (pid, None, chunk)   # closed by the read below
            with os.fdopen(r, "rb") as f:
                data = f.read()
            os.waitpid(pid, 0)
            children.pop(0)
            status, value = pickle.loads(data) if data else ("lost", None)
            if status == "error":
                raise value
            out += value if status == "ok" else work(chunk)
    except BaseException:
        for pid, r, _ in children:
            with contextlib.suppress(OSError):
                os.kill(pid, signal.SIGKILL)
            if r is not None:
                with contextlib.suppress(OSError):
                    os.close(r)
            with contextlib.suppress(OSError):
                os.waitpid(pid, 0)
        raise
    return sorted(out, key=lambda item: item[0])


def _busy_tasks(path="/proc/loadavg"):
    """Tasks running on the machine now, this one excluded (``/proc/loadavg``; else the load average)."""
    try:
        with open(path, encoding="ascii") as f:
            running = int(f.read().split()[3].split("/")[0])
        return max(0, running - 1)
    except (OSError, ValueError, IndexError):
        try:
            return os.getloadavg()[0]
        except OSError:  # pragma: no cover
            return 0.0


def _workers(requested, n_edges):
    if requested is not None:
        w = int(requested)
        if w < 1:
            raise ValueError(f"workers must be at least 1, got {requested!r}")
        return w
    try:
        cpus = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        cpus = os.cpu_count() or 1
    # cores other jobs leave free (more workers than that only contend): the tasks running
    # now, this one aside; not the load average, which counts this process's own past runs
    free = cpus - _busy_tasks()
    return max(1, min(cpus, int(math.floor(free + 0.5)), n_edges // _PARALLEL_MIN))


def measure_edges(
    image: npt.ArrayLike | str | os.PathLike | Scene,
    found: EdgeSearch | None = None,
    *,
    positions: npt.ArrayLike | None = None,
    pixel_size: float | None = None,
    window: float | None = None,
    frequencies: npt.ArrayLike | None = None,
    workers: int | None = None,
    mask: npt.ArrayLike | None = None,
    **find_options: float | None,
) -> EdgeSurvey:
    """Find (or take) the straight edges of `image` and measure each one's MTF.

    Parameters
    ----------
    image : (M, N) array_like, path or Scene
        One band (as `find_edges`; NaN and `mask` are nodata).
    found : EdgeSearch, optional
        Edges from `find_edges`, measured on their bands; default:
        ``find_edges(image, positions=..., pixel_size=..., **find_options)``,
        and an edge whose LSF tails reach past its band (a restored
        product's ringing) measured again on a wider band where the image
        holds one (docs/edge.md, "Vetting").
    positions, pixel_size
        As `pushbroom.edge.measure` (lattice samples, or the pixel pitch).
    window, frequencies
        As `pushbroom.edge.measure`, for every edge.
    workers : int, optional
        Processes that measure the edges: this one and ``workers - 1``
        forked ones (without `found`, they vet the detected segments too,
        each its share). Default: one per core that other jobs leave free
        (the tasks running now), at most one per 8 edges (one process for
        fewer than 16 edges; without `found`, per 8 detected segments).
    mask : (M, N) array_like of bool, optional
        Nodata, as `find_edges`.
    **find_options
        `find_edges`' ``min_length``, ``max_half_width`` and ``min_cnr``,
        for the search when `found` is not given.

    Returns
    -------
    EdgeSurvey
        The measured edges and the rejected ones (an edge whose measurement
        refuses it, such as a second edge in its band, joins the rejected).

    Raises
    ------
    ValueError
        As `find_edges`, and if `workers` is below 1.

    Examples
    --------
    >>> import numpy as np
    >>> from pushbroom import targets
    >>> img, rects = targets.square_chart(256, count=1, angles=[8.0], sigma=1.0)
    >>> s = measure_edges(img)
    >>> f = s.edges[0].result.frequency
    >>> err = max(float(np.max(np.abs(e.result.mtf - targets.edge_mtf(f, sigma=1.0))[f <= 0.5])) for e in s.edges)
    >>> len(s.edges), err < 1e-3
    (4, True)
    """
    image, mask, pixel_size, stored = scene_input(image, mask, pixel_size)
    fr = _frame(image, positions, pixel_size, mask, stored)
    if found is None:
        opts = _options(fr, **find_options)
        cand = _candidates(fr, opts)
    if window is not None:
        positive("window", window)
    unit = "px" if positions is None and float(pixel_size) == 1.0 else "length unit"
    if found is None:   # each process vets and measures its share of the candidates (one: all of them)
        nw = _workers(workers, cand.count)
        return _search_and_measure(fr, cand, opts, nw if cand.count > 1 else 1, window, frequencies, unit)
    edges = list(found.edges)
    nw = _workers(workers, len(edges))
    _WORK["args"] = (fr, edges, window, frequencies)
    try:
        out = _in_workers(len(edges), nw) if nw > 1 and len(edges) > 1 else _measured(range(len(edges)))
    finally:
        _WORK.clear()
    return _survey(out, edges, list(found.rejected), unit)


def _survey(out, edges, rejected, unit):
    """The `EdgeSurvey` of the measurements `out` (``(i, EdgeMTF or None, refusal)``) of `edges`."""
    measured = []
    for i, res, err in out:
        if res is None:
            e = edges[i]
            rejected.append(FoundEdge(**{**e.__dict__, "reason": f"measurement refused: {err}"}))
        else:
            measured.append(MeasuredEdge(edge=edges[i], result=res))
    rejected.sort(key=lambda e: e.id)
    return EdgeSurvey(edges=tuple(measured), rejected=tuple(rejected), unit=unit)


def _search_and_measure(fr, cand, opts, nw, window, frequencies, unit):
    """`measure_edges` without `found`, on `nw` processes: each vets every ``nw``-th candidate and measures
    those it accepts (`_searched`); the ids are given here once every verdict is in (`_numbered`'s)."""
    _WORK["search"] = (fr, cand, opts, window, frequencies)
    try:
        out = _in_workers(cand.count, nw, work=_searched)
    finally:
        _WORK.clear()
    verdicts = [f for _, f, _, _ in out]
    edges, rejected, results = [], [], []
    for new_id, i in enumerate(_reading_order(fr, verdicts), start=1):
        (fields, reason), res, err = verdicts[i], out[i][2], out[i][3]
        if reason is not None:
            rejected.append(_found_edge(new_id, fields, reason))
        else:
            results.append((len(edges), res, err))
            edges.append(_found_edge(new_id, fields, None))
    return _survey(results, edges, rejected, unit)
