"""Real focal planes in the exact simulator: several arrays, line-of-sight jitter.

Used by `pushbroom.simulate` when the sensor has more than one array
(``Sensor.arrays``) or when the lines are moved (``line_offsets``,
``line_smear``).  Nothing here samples in a new way: each array's charge is
the same H-multiplied spectrum sampled by the existing exact machinery at its
own lattice ``r0 + d_k + m r1 + n r2`` (`pushbroom._sampling.sample_series`,
`pushbroom._guard_off.run`), and the guard cell, the fold and the restored
image are those of the union's lattice (``Sensor.sampling_vectors``).  Moved
lines are not a lattice: their charge is the series evaluated by finufft
type 2 at the exact moved positions, and a per-line smear gives each group
of lines of one smear its own H (docs/sensors.md).

Contents: :func:`focal_block` (the block that fits with every array and
offset), :func:`sample_points` (the series at arbitrary points),
:func:`simulate_focal` (one band's charge and restored image).
"""

from __future__ import annotations

import numpy as np

from . import _fourier, _guard_off
from ._lattice import _FIT_TOL, LatticeBlock, _extent, _max_counts
from ._sampling import NUFFT_OPTS
from ._spectrum import HalfSpectrum, _cis, _frac, _real_dtype
from .sensor import Sensor

__all__ = ["focal_block", "sample_points", "simulate_focal", "check_line_vectors"]


def check_line_vectors(name, value, lines):
    """`value` as a finite ``(lines, 2)`` float64 array (or None); `lines` may be None (then any length >= 2)."""
    if value is None:
        return None
    try:
        a = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a (lines, 2) array of finite lengths, got {value!r}") from None
    if a.ndim != 2 or a.shape[1] != 2 or a.shape[0] < 2:
        raise ValueError(f"{name} must be a (lines, 2) array with at least 2 lines, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite, got NaN/Inf")
    if lines is not None and a.shape[0] != lines:
        raise ValueError(f"{name} must have one row per line: got {a.shape[0]} rows for lines={lines}")
    return a


def focal_block(sensor: Sensor, shape, *, pixel_size: float, lines=None, detectors=None, origin=None,
                line_offsets=None) -> LatticeBlock:
    """The block of `pushbroom._lattice.default_block` with every array's offset and every line's move inside.

    Array ``k``'s point ``(m, n)`` is ``r0 + d_k + m r1 + n r2 + o_n``; the
    offsets ``d_k`` and ``o_n`` widen the block's bounding box by their own
    (componentwise) range, so the frame is shrunk by it.  Same rule as
    `default_block`: the most samples, then centred (or from a fixed `origin`).
    """
    H, W = shape[:2]
    p = pixel_size
    r1, r2 = sensor.lattice_vectors
    d = sensor.array_offsets
    e_lo, e_hi = d.min(axis=0), d.max(axis=0)
    if line_offsets is not None:
        e_lo = e_lo + line_offsets.min(axis=0)
        e_hi = e_hi + line_offsets.max(axis=0)
    L = np.array([(W - 1) * p, (H - 1) * p])
    slack = _FIT_TOL * max(L.max(), np.abs(r1).max(), np.abs(r2).max())
    if origin is None:
        Le = L - (e_hi - e_lo)
        cons = [(abs(r1[k]), abs(r2[k]), Le[k] + slack) for k in range(2)]
    else:
        cons = []
        for k in range(2):
            cons.append((max(r1[k], 0.0), max(r2[k], 0.0), L[k] - origin[k] - e_hi[k] + slack))
            cons.append((max(-r1[k], 0.0), max(-r2[k], 0.0), origin[k] + e_lo[k] + slack))
    M, N = _max_counts(cons, lines, detectors)
    if origin is None:
        lo, hi = _extent(r1, r2, max(M, 1), max(N, 1))
        r0 = (L - (hi - lo) - (e_hi - e_lo)) / 2 - lo - e_lo
    else:
        r0 = np.asarray(origin, dtype=float)
    return LatticeBlock(np.asarray(r0, dtype=float), int(N), int(M))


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
    slack = _FIT_TOL * max(L.max(), float(np.abs(flat).max()))
    if np.any(lo < -slack) or np.any(hi > L + slack):
        raise ValueError(
            f"the block of {blk.lines} lines x {blk.detectors} detectors at origin "
            f"({blk.origin[0]:.6g}, {blk.origin[1]:.6g}), with its arrays and line offsets, does not fit: "
            f"it spans x in [{lo[0]:.6g}, {hi[0]:.6g}], y in [{lo[1]:.6g}, {hi[1]:.6g}], outside the frame "
            f"[0, {L[0]:.6g}] x [0, {L[1]:.6g}]; use fewer lines/detectors, another origin, or boundary='periodic'"
        )


def sample_points(spec: HalfSpectrum, points) -> np.ndarray:
    """The real series of `spec` at arbitrary points ``(..., 2)`` (x, y), by finufft type 2.

    Same convention as the lattice sampler's NUFFT path (`pushbroom._sampling`):
    points reduced modulo the period, centred modes, the block's index offset
    a phase per point; the precision of ``NUFFT_OPTS``.
    """
    import finufft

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
    eps, up = NUFFT_OPTS[np.dtype(S.dtype)]
    f = np.ascontiguousarray(S, dtype=np.complex128)
    c = finufft.nufft2d2(2 * np.pi * ty, 2 * np.pi * tx, f, eps=eps, isign=1, modeord=0, upsampfac=up)
    c *= _cis(sy * ty + sx * tx, np.complex128)
    return np.ascontiguousarray(c.real.reshape(out_shape), dtype=rdtype)


class _SmearedSensor(Sensor):
    """A `Sensor` whose photosite path during one integration is ``v tau + extra`` (one line's smear).

    Only `smear_vector` differs, which is all that eqs. (18)-(19) take from the
    motion; the lattice, the guard cell and the other factors are the sensor's.
    """

    @property
    def smear_vector(self) -> np.ndarray:
        return self.velocity * self.integration_time + self._extra_smear


def smeared(sensor: Sensor, extra) -> Sensor:
    """`sensor` with the extra smear vector `extra` (length unit) added to ``v tau``."""
    obj = object.__new__(_SmearedSensor)
    obj.__dict__.update(sensor.__dict__)
    object.__setattr__(obj, "_extra_smear", np.asarray(extra, dtype=float))
    return obj


def simulate_focal(band, sensor: Sensor, p, guard, boundary, box, blk: LatticeBlock, pos, restored: bool,
                   line_offsets=None, line_smear=None):
    """``(charge (K, lines, detectors), restored or None)`` of one band.

    Without moved lines: the guard-on spectrum (the union's cell) sampled at
    each array's lattice, the restored image eq. (14) on it; guard off, the
    streamed run of `pushbroom._guard_off` once per array, the aliased restored
    image from the first (the fold is the union's).  With `line_offsets` or
    `line_smear`: the series at the moved points (`sample_points`), one H per
    distinct smear (a pass over the spectrum and a NUFFT each: random smears
    cost one per line); no restored image (the samples are not a lattice).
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
    full = _fourier.half_spectrum(band, boundary=boundary, pixel_size=p, box=box)
    rdtype = _real_dtype(full.coeffs.dtype)
    q = np.empty(pos.shape[:-1], rdtype)
    if line_smear is None:
        _fourier.apply_transfer(full, sensor, guard=guard)
        q[...] = sample_points(full, pos)
        return q, None
    # one H per distinct smear vector: the lines that share it are sampled together
    uniq, inverse = np.unique(line_smear, axis=0, return_inverse=True)
    inverse = np.asarray(inverse).ravel()
    for g in range(uniq.shape[0]):
        rows = np.nonzero(inverse == g)[0]
        spec = HalfSpectrum(full.coeffs.copy(), full.ky0, full.kx0, full.period_shape, full.pixel_size)
        _fourier.apply_transfer(spec, smeared(sensor, uniq[g]), guard=guard)
        q[:, rows] = sample_points(spec, pos[:, rows])
    return q, None
