"""Real focal planes in the exact simulator: several arrays, line-of-sight jitter.

Used by `pushbroom.simulate` when the sensor has more than one array
(``Sensor.arrays``) or when the lines are moved (``line_offsets``,
``line_smear``).  Nothing here samples in a new way: each array's charge is
the same H-multiplied spectrum sampled by the existing exact machinery at its
own lattice ``r0 + d_k + m r1 + n r2`` (`pushbroom.simulation._engine.sampling.sample_series`,
`pushbroom.simulation._engine.guard_off.run`), and the guard cell, the fold and the restored
image are those of the union's lattice (``Sensor.sampling_vectors``).  Moved
lines are not a lattice: their charge is the series evaluated by a type-2
NUFFT at the exact moved positions; a per-line smear is the average of the
motion-free series along each line's path (one chord, or K straight
sub-steps), by a Gauss-Legendre rule exact to `PATH_TOL` (docs/sensors.md).

Contents: :func:`focal_block` (the block that fits with every array and
offset), :func:`sample_points` (the series at arbitrary points),
:func:`simulate_focal` (one band's charge and restored image).
"""

from __future__ import annotations

import math

import numpy as np

from pushbroom.sensor import Sensor
from pushbroom.sensor.jitter import _path_geometry
from pushbroom.simulation._engine import fourier as _fourier
from pushbroom.simulation._engine import guard_off as _guard_off
from pushbroom.simulation._engine import nufft as _nufft
from pushbroom.simulation._engine.lattice import (
    _FIT_TOL,
    LatticeBlock,
    check_span_fits,
    default_block,
    float_array,
)
from pushbroom.simulation._engine.spectrum import HalfSpectrum, _cis, _frac, _real_dtype, full_box

__all__ = ["focal_block", "sample_points", "simulate_focal", "check_line_vectors"]

def check_line_vectors(name, value, lines, path=False):
    """`value` as a finite ``(lines, 2)`` float64 array (or None); `lines` may be None (then any length >= 2).

    With `path`, a ``(lines, K, 2)`` array (K sub-steps' chords, K >= 1) is taken too, unchanged.
    """
    if value is None:
        return None
    shape = "a (lines, 2) or (lines, K, 2)" if path else "a (lines, 2)"
    a = float_array(name, value, f"{shape} array of finite lengths")
    if not ((a.ndim == 2 or (path and a.ndim == 3 and a.shape[1] >= 1)) and a.shape[-1] == 2 and a.shape[0] >= 2):
        raise ValueError(f"{name} must be {shape} array with at least 2 lines, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite, got NaN/Inf")
    if lines is not None and a.shape[0] != lines:
        raise ValueError(f"{name} must have one row per line: got {a.shape[0]} rows for lines={lines}")
    return a


def focal_block(sensor: Sensor, shape, *, pixel_size: float, lines=None, detectors=None, origin=None,
                line_offsets=None) -> LatticeBlock:
    """The block of `pushbroom.simulation._engine.lattice.default_block` with every array's offset and every line's move inside.

    Array ``k``'s point ``(m, n)`` is ``r0 + d_k + m r1 + n r2 + o_n``; the
    offsets ``d_k`` and ``o_n`` widen the block's bounding box by their own
    (componentwise) range, so the frame is shrunk by it.  Same rule as
    `default_block`: the most samples, then centred (or from a fixed `origin`).
    """
    d = sensor.array_offsets
    e_lo, e_hi = d.min(axis=0), d.max(axis=0)
    if line_offsets is not None:
        e_lo = e_lo + line_offsets.min(axis=0)
        e_hi = e_hi + line_offsets.max(axis=0)
    # default_block fits every offset copy of the block: only their range counts
    return default_block(sensor, shape, pixel_size=pixel_size, lines=lines, detectors=detectors, origin=origin,
                         offsets=np.array([e_lo, e_hi]))


def positions(sensor: Sensor, blk: LatticeBlock, line_offsets=None) -> np.ndarray:
    """``(K, lines, detectors, 2)``: ``r0 + d_k + m r1 + n r2 (+ o_n)``."""
    r1, r2 = sensor.lattice_vectors
    m = np.arange(blk.detectors)[None, None, :, None]
    n = np.arange(blk.lines)[None, :, None, None]
    d = sensor.array_offsets[:, None, None, :]
    pos = blk.origin + d + m * r1 + n * r2
    if line_offsets is not None:
        pos = pos + line_offsets[None, :, None, :]
    return pos


def check_fits(pos, shape, p, blk: LatticeBlock) -> None:
    """Every position inside the frame ``[0, (W-1) p] x [0, (H-1) p]`` (``boundary="reflect"``)."""
    H, W = shape[:2]
    L = np.array([(W - 1) * p, (H - 1) * p])
    flat = pos.reshape(-1, 2)
    lo, hi = flat.min(axis=0), flat.max(axis=0)
    check_span_fits(blk, lo, hi, L, _FIT_TOL * max(L.max(), float(np.abs(flat).max())),
                    what=", with its arrays and line offsets,")


def sample_points(spec: HalfSpectrum, points) -> np.ndarray:
    """The real series of `spec` at arbitrary points ``(..., 2)`` (x, y), by a type-2 NUFFT.

    Same convention as the lattice sampler's NUFFT path (`pushbroom.simulation._engine.sampling`):
    points reduced modulo the period, centred modes, the block's index offset
    a phase per point; the precision of `pushbroom.simulation._engine.nufft` (that of the
    coefficients).
    """
    pts = np.asarray(points, dtype=float)
    S = spec.coeffs
    rdtype = _real_dtype(S.dtype)
    out_shape = pts.shape[:-1]
    if S.size == 0:
        return np.zeros(out_shape, rdtype)
    ny, nx = S.shape
    Py, Px = spec.period_shape
    p = spec.pixel_size
    ty = _frac(pts[..., 1].ravel() / (Py * p))
    tx = _frac(pts[..., 0].ravel() / (Px * p))
    sy = spec.ky0 + ny // 2
    sx = spec.kx0 + nx // 2
    c = _nufft.type2(S, ty, tx)
    c *= _cis(sy * ty + sx * tx, c.dtype)
    return np.ascontiguousarray(c.real.reshape(out_shape), dtype=rdtype)


class _MotionlessSensor(Sensor):
    """A `Sensor` whose photosite does not move during the integration (smear vector zero).

    Only `smear_vector` differs, which is all that eqs. (18)-(19) take from the
    motion (``exp(-i pi w.v tau) sinc(w.v tau)`` becomes 1); the lattice, the
    guard cell and the other factors (bound to the sensor) are the sensor's.
    """

    @property
    def smear_vector(self) -> np.ndarray:
        return np.zeros(2)


def motionless(sensor: Sensor) -> Sensor:
    """`sensor` without the motion factor of H (`_MotionlessSensor`)."""
    obj = object.__new__(_MotionlessSensor)
    obj.__dict__.update(sensor.__dict__)
    return obj


def simulate_focal(band, sensor: Sensor, p, guard, boundary, box, blk: LatticeBlock, pos, restored: bool,
                   line_offsets=None, line_smear=None):
    """``(charge (K, lines, detectors), restored or None)`` of one band.

    Without moved lines: the guard-on spectrum (the union's cell) sampled at
    each array's lattice, the restored image eq. (14) on it; guard off, the
    streamed run of `pushbroom.simulation._engine.guard_off` once per array, the aliased restored
    image from the first (the fold is the union's).  With `line_offsets` or
    `line_smear`: the series at the moved points (`sample_points`); with a
    smear, the motion-free series averaged along each line's path
    (`path_nodes`: a few to a few tens of nodes per sample, one NUFFT for
    all); no restored image (the samples are not a lattice).
    """
    r1, r2 = sensor.lattice_vectors
    d = sensor.array_offsets
    K = d.shape[0]
    moved = line_offsets is not None or line_smear is not None
    if not moved:
        charges, rest = [], None
        if guard:
            spec = _fourier.half_spectrum(band, boundary=boundary, pixel_size=p, box=box)
            _fourier.apply_transfer(spec, sensor, guard=True)
            for k in range(K):
                charges.append(_fourier.sample_series(spec, origin=blk.origin + d[k], r1=r1, r2=r2,
                                                      lines=blk.lines, detectors=blk.detectors))
            rest = _fourier.grid_series(spec, band.shape) if restored else None
        else:
            for k in range(K):
                q, r = _guard_off.run(band, sensor, boundary=boundary, pixel_size=p, origin=blk.origin + d[k],
                                      lines=blk.lines, detectors=blk.detectors, restored=restored and k == 0)
                charges.append(q)
                rest = r if k == 0 else rest
        return np.stack(charges), rest
    spec = _fourier.half_spectrum(band, boundary=boundary, pixel_size=p, box=box)
    rdtype = _real_dtype(spec.coeffs.dtype)
    if line_smear is None:
        _fourier.apply_transfer(spec, sensor, guard=guard)
        return _sample_blocks(spec, pos, rdtype), None
    # H without the motion factor; the motion is the average along each line's path
    _fourier.apply_transfer(spec, motionless(sensor), guard=guard)
    disp, weights = path_displacements(spec, sensor, line_smear)      # (nodes, lines, 2), (nodes,)
    K, N, M = pos.shape[:3]
    q = np.empty((K, N, M), rdtype)
    step = max(1, _POINTS_PER_CALL // max(1, K * M * weights.size))
    for n0 in range(0, N, step):     # every node's points of a block of lines in one NUFFT
        n1 = min(N, n0 + step)
        pts = pos[None, :, n0:n1] - disp[:, None, n0:n1, None, :]
        q[:, n0:n1] = np.tensordot(weights, sample_points(spec, pts).astype(np.float64), axes=(0, 0))
    return q, None


def path_displacements(spec: HalfSpectrum, sensor: Sensor, line_smear):
    """``(nodes, lines, 2)`` displacements ``D`` and ``(nodes,)`` weights ``W``: ``q_n(r) = sum_j W_j q0(r - D_jn)``.

    `line_smear` is ``(lines, 2)`` (one straight sub-step) or ``(lines, K, 2)``:
    the chords ``s_nk`` of the line of sight's motion in the K equal parts of
    line ``n``'s integration, in time order.  Sub-step ``k`` of the photosite
    moves along ``c_nk = v tau / K + s_nk`` and ends ``E_nk = sum_{j>k} c_nj``
    behind the line's readout point, so its charge is
    ``(1 / K) sum_k int_0^1 q0(r - E_nk - u c_nk) du``: the plane wave
    ``exp(2 pi i w.r)`` becomes ``(1 / K) sum_k exp(-2 pi i w.m_nk) sinc(w.c_nk)``
    with ``m_nk = E_nk + c_nk / 2`` (`pushbroom.jitter.path_transfer`).  Each
    sub-step takes the Gauss-Legendre rule of `path_nodes` for the longest
    chord, so the sum is exact to `PATH_TOL`; K = 1 is the single chord
    ``P_n = v tau + s_n``, node for node.
    """
    chords, behind, longest = _sub_steps(line_smear, sensor)                # (lines, K, 2) each
    N, S = chords.shape[:2]
    u, weights = path_nodes(spec, longest)
    disp = u[None, None, :, None] * chords[:, :, None, :] + behind[:, :, None, :]   # (lines, K, Q, 2)
    disp = np.moveaxis(disp.reshape(N, S * u.size, 2), 1, 0)
    return disp, np.tile(weights / S, S)


def _sub_steps(line_smear, sensor: Sensor):
    """``(chords, ends, longest chord)`` of `line_smear`'s sub-steps (``(lines, 2)``: one each), `_path_geometry`."""
    s = line_smear if line_smear.ndim == 3 else line_smear[:, None, :]
    chords, behind = _path_geometry(s, sensor)
    return chords, behind, float(np.hypot(chords[..., 0], chords[..., 1]).max(initial=0.0))


#: Points per NUFFT call (bounds its memory: `POINT_BYTES` per point).
_POINTS_PER_CALL = 1 << 22

#: Peak bytes per point of a moved lines' NUFFT call: the points (16), their reduced coordinates, the
#: complex values and their phases, the real samples summed over the path's nodes. Measured at 2^22
#: points: numpy's allocations (tracemalloc) 97 bytes a point in float64 (68 in float32), the NUFFT
#: library's own about 5 more (the growth of the resident set).
POINT_BYTES = 104.0

#: The path quadrature's error bound relative to a mode's amplitude.
PATH_TOL = 1e-15


def _sample_blocks(spec, pos, rdtype):
    """`sample_points` over the lines of ``pos (K, lines, detectors, 2)`` in blocks of lines."""
    K, N, M = pos.shape[:3]
    out = np.empty((K, N, M), rdtype)
    step = max(1, _POINTS_PER_CALL // max(1, K * M))
    for n0 in range(0, N, step):
        out[:, n0:n0 + step] = sample_points(spec, pos[:, n0:n0 + step])
    return out


def path_nodes(spec: HalfSpectrum, length: float):
    """Gauss-Legendre nodes and weights on [0, 1] that integrate ``exp(-i 2 pi u w.P)`` to `PATH_TOL`.

    The charge of a line whose photosite moves along ``P`` during the
    integration is ``int_0^1 q0(r - u P) du`` with ``q0`` the series without
    the motion factor (eq. (4)-(6): ``exp(-i pi w.P) sinc(w.P)`` is that
    average of plane waves).  For ``a = 2 pi |w| |P|`` at most over the
    spectrum's block, the Q-node rule's error is at most
    ``(Q!)^4 a^(2Q) / ((2Q + 1) ((2Q)!)^3)`` (the Gauss-Legendre remainder on
    [0, 1]); the smallest Q below `PATH_TOL` is used.
    """
    wy, wx = spec.frequencies()
    wmax = math.hypot(float(np.abs(wx).max(initial=0.0)), float(np.abs(wy).max(initial=0.0)))
    x, w = np.polynomial.legendre.leggauss(_path_order(2 * math.pi * wmax * length))
    return (x + 1) / 2, w / 2


def _path_order(a: float) -> int:
    """The fewest Gauss-Legendre nodes on [0, 1] whose error for ``exp(-i a u)`` is below `PATH_TOL` (`path_nodes`)."""
    Q = 1
    while a > 0 and Q < 200:
        log_err = (4 * math.lgamma(Q + 1) + 2 * Q * math.log(a) - math.log(2 * Q + 1)
                   - 3 * math.lgamma(2 * Q + 1))
        if log_err < math.log(PATH_TOL):
            break
        Q += 1
    return Q


def moved_points_bytes(sensor: Sensor, block: LatticeBlock, frame, pixel_size: float, *, boundary: str, guard: bool,
                       line_smear=None) -> float:
    """Peak bytes of the moved lines' sampling beyond the spectrum: its largest NUFFT call.

    The points are every array's samples of a call's lines, and with
    `line_smear` each sample's path nodes (`path_displacements`, their count
    from the highest frequency of the spectrum's block: the guard's box, or
    the whole half plane). One call takes the points of as many lines as
    `_POINTS_PER_CALL` holds (one line at least), `POINT_BYTES` each.
    """
    per_line = len(sensor.arrays) * block.detectors
    if line_smear is not None:
        period = _fourier.period_shape_for(frame, boundary)
        box = _fourier.guard_box(sensor, period, pixel_size) if guard else None
        box = full_box(frame, boundary) if box is None else box.intersect(full_box(frame, boundary))
        wy = max(abs(box.ky0), abs(box.ky0 + box.ny - 1)) / (period[0] * pixel_size)
        wx = max(abs(box.kx0), abs(box.kx0 + box.nx - 1)) / (period[1] * pixel_size)
        chords, _, longest = _sub_steps(line_smear, sensor)
        per_line *= chords.shape[1] * _path_order(2 * math.pi * math.hypot(wx, wy) * longest)
    lines = min(block.lines, max(1, _POINTS_PER_CALL // max(1, per_line)))   # as the calls take them
    return float(lines) * per_line * POINT_BYTES
