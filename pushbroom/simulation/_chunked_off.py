"""The chunked engine, guard off: the in-memory guard-off stages as dask tasks, with transposes (private).

Every frequency reaches the samples, so the whole spectrum matters.  The
stages of `pushbroom.simulation._engine.guard_off.run` run as dask tasks:
the transform along the fold axis A of each input block; per slab of lines
of the fold the transform along the other axis, the weights and H(w) of
eqs. (18)-(19), the alias-zone fold's pass 1
(`pushbroom.simulation._engine.folding.AliasFold.contributions`) and, unless
the charge is read from the fold's buffers, its first chirp-z pass (or a
type-2 NUFFT); then per block of output positions the fold's pass 2, and per
block of lattice lines the charge (from the buffers, or the chirp-z's
second pass).  `pushbroom.scale.simulate_chunked` documents the method (its
Notes).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from pushbroom.io.chunked import _TARGET_BLOCK_BYTES
from pushbroom.sensor import Sensor
from pushbroom.simulation._chunking import chunk_sizes
from pushbroom.simulation._engine import fourier as fr
from pushbroom.simulation._engine.folding import AliasFold, _Layout, fold_axis
from pushbroom.simulation._engine import fft as _fft
from pushbroom.simulation._engine.guard_off import _Coefficients
from pushbroom.simulation._engine.lattice import LatticeBlock, _check_value_range
from pushbroom.simulation._engine.resources import Resources, block_elements, bound, use, workers
from pushbroom.simulation._engine.sampling import (
    aligned_vector,
    charge_rows,
    czt,
    sample_series,
)
from pushbroom.simulation._engine.spectrum import (
    HalfSpectrum,
    full_box,
    period_shape_for,
)

if TYPE_CHECKING:
    import dask.array as da

    from pushbroom.simulation._engine.plan import Plan

__all__ = ["exact_off"]

#: Target size of a slab of the guard-off spectrum (and of the other blocks
#: of that graph), bytes.
_SLAB_BYTES = 64 << 20


@dataclass(frozen=True)
class _OffGeometry:
    """What every task of the exact guard-off graph needs (picklable)."""

    sensor: Sensor
    frame: tuple[int, int]         # (H, W) of one band
    boundary: str
    p: float                       # pixel size, length unit
    cdt: np.dtype                  # complex64 or complex128
    box: IndexBox                  # the full half plane (`full_box`)
    period: tuple[int, int]
    origin: np.ndarray
    lines: int
    detectors: int
    A: int               # fold axis: lines of the fold are kx (0) or ky (1)
    aligned: tuple | None  # (vec_a, vec_b, a_is_r1) when the charge is a chirp-z along an aligned vector
    charge: str = "chirp-z"  # the plan's charge: "chirp-z", "slab-nufft" or "fold-buffers"
    resources: Resources = Resources()   # the plan's thread count and block sizes

    @property
    def periods(self):
        Py, Px = self.period
        return (Px * self.p, Py * self.p)

    @property
    def k0s(self):
        return (self.box.kx0, self.box.ky0)

    def points(self):
        """(na, nb): lattice points along the aligned vector and along the other."""
        a_is_r1 = self.aligned[2]
        return (self.detectors, self.lines) if a_is_r1 else (self.lines, self.detectors)


def _finite_or_raise(block, row0, col0):
    if not np.isfinite(block).all():
        bad = np.argwhere(~np.isfinite(block))[0]
        raise ValueError(f"image must be finite, got {float(block[tuple(bad)])!r} at row {row0 + int(bad[0])}, "
                         f"column {col0 + int(bad[1])} (a dask array's nodata must be declared: "
                         "pushbroom.scene.Scene(data=..., mask=...), or a nodata value)")


def _off_first(block, *, g: _OffGeometry, start: int):
    """Stage 1 of one input block: along x for A = 0 (rows ``start ..``), along y for A = 1 (columns ``start ..``).

    A = 0: ``rfft`` (periodic, kx = 0 .. W//2) or DCT-II (reflect, 0 .. W-1)
    of each row, written with rows of constant kx (``(kx, rows)``: the
    layout `pushbroom.simulation._engine.guard_off._Coefficients` keeps, so
    every later pass runs along contiguous rows).  A = 1: ``fft``
    (periodic) or DCT-II (reflect) of each column, its rows taken at the
    box's ky (``ky mod H``, or ``|ky|``).
    """
    import scipy.fft as sfft

    block = np.asarray(block)
    rdt = fr._real_dtype(g.cdt)
    _finite_or_raise(block, start if g.A == 0 else 0, 0 if g.A == 0 else start)
    _check_value_range(block, g.period, where=f" in the block from {'row' if g.A == 0 else 'column'} {start}")
    block = block.astype(rdt, copy=False)
    periodic = g.boundary == "periodic"
    if g.A == 0:
        return _fft.rfft(block.T, axis=0) if periodic else _fft.dct2(block.T, axis=0)
    H = g.frame[0]
    ky = g.box.ky0 + np.arange(g.box.ny)
    if periodic:
        return sfft.fft(block, axis=0, workers=workers())[np.mod(ky, H)]
    return sfft.dct(block, type=2, axis=0, workers=workers())[np.abs(ky)]


def _off_first_block(block, g, block_info=None):
    """`_off_first` of one dask block (A = 0: a block of the transposed input, transposed back)."""
    loc = block_info[0]["array-location"] if block_info else ((0, 0), (0, 0))
    with use(g.resources):   # dask passes block_info to this function itself, not to a wrapper
        if g.A == 0:
            return _off_first(np.asarray(block).T, g=g, start=loc[1][0])
        return _off_first(block, g=g, start=loc[1][0])


def _off_coefficients(slab, *, g: _OffGeometry, lo: int, hi: int):
    """Stage 2 of a slab of lines ``lo .. hi-1`` along A: the transform along B, ready for ``c = S H(w)``.

    Returns the `_Coefficients` of those lines, whose ``lines(b0, b1)`` gives
    the weighted coefficients of sub-blocks exactly as the in-memory run.
    A = 0: `slab` is stage 1's ``(kx, y)`` rows of the slab's kx; A = 1: its
    rows at the slab's ky by every x.
    """
    import scipy.fft as sfft

    H, W = g.frame
    periodic = g.boundary == "periodic"
    slab = np.asarray(slab)
    if periodic:
        if slab.dtype != g.cdt or not slab.flags.c_contiguous or not slab.flags.writeable or not slab.flags.owndata:
            slab = np.array(slab, dtype=g.cdt, order="C")   # transformed in place: the slab's own copy
        src = _fft.fft(slab, axis=1)
        if g.A == 1:
            src = src[:, : W // 2 + 1]
    else:
        src = sfft.dct(slab, type=2, axis=1, workers=workers())
    return _Coefficients.of_slab(src, sensor=g.sensor, boundary=g.boundary, pixel_size=g.p, A=g.A,
                                 shape=(H, W), lo=lo, hi=hi, dtype=g.cdt)


def _fold_plan(fold, g: _OffGeometry, lo: int, hi: int, rc: int):
    """Buffer rows that lines ``lo .. hi-1`` of `fold` may touch: ``{chunk: (row0, row1)}``.

    A superset from the geometry alone (orders of the slab's corners, +-1):
    zone ``(a, b)`` moves line ``i`` to buffer row ``kA0 + i - n + K`` with
    ``n`` the whole-bin part of ``(a w1 + b w2)_A P_A p``.
    """
    A, B = g.A, 1 - g.A
    Py, Px = g.period
    PA, PB = (Px, Py) if A == 0 else (Py, Px)
    kA0 = g.box.kx0 if A == 0 else g.box.ky0
    kB0 = g.box.ky0 if A == 0 else g.box.kx0
    wA = (kA0 + np.array([lo, hi - 1])) / (PA * g.p)
    wB = (kB0 + np.array([0, fold.nB - 1])) / (PB * g.p)
    r1, r2 = g.sensor.lattice_vectors
    w1, w2 = g.sensor.reciprocal_vectors
    orders = []
    for r in (r1, r2):
        u = wA[:, None] * r[A] + wB[None, :] * r[B]
        orders.append(range(int(np.floor(u.min() + 0.5)) - 1, int(np.floor(u.max() + 0.5)) + 2))
    K = fold.K
    spans = set()
    for a in orders[0]:
        for b in orders[1]:
            t = (a * w1[A] + b * w2[A]) * PA * g.p
            n = int(np.floor(t + 0.5))
            r0_ = max(0, kA0 + lo - n + K - 1)
            r1_ = min(2 * K + 1, kA0 + hi - n + K + 1)
            if r1_ > r0_:
                spans.add((r0_, r1_))
    plan = {}
    for s0, s1 in spans:
        for c in range(s0 // rc, (s1 - 1) // rc + 1):
            a0, a1 = max(s0, c * rc), min(s1, (c + 1) * rc)
            if c in plan:
                a0, a1 = min(a0, plan[c][0]), max(a1, plan[c][1])
            plan[c] = (a0, a1)
    return plan


def _off_slab(slab, *, g: _OffGeometry, lo: int, hi: int, fold, plan):
    """Stages 2 and 3 of one slab: the fold's pass 1 and, by the plan's charge, the charge's first pass.

    The slab's coefficients are made, and fed to both passes, in sub-blocks
    of lines of about `block_elements` entries, as the in-memory run feeds
    its blocks (`pushbroom.simulation._engine.guard_off._streamed`): each
    sub-block stays in cache through its uses.  Returns a dict: ``"g1"``
    (charge ``"chirp-z"``: the slab's columns of the first chirp-z pass,
    ``(nb, hi - lo)``) or ``"q"`` (``"slab-nufft"``: the slab's share of the
    charge, a type-2 NUFFT of its coefficients) or neither (``"fold-buffers"``:
    the charge is read from the fold's buffers), and, with `fold`,
    ``(target, chunk)`` -> ``(row0, partial buffer)`` for the buffer rows the
    slab touched (target: the class key, or None for the low-rank basis
    buffers).
    """
    import copy

    coef = _off_coefficients(slab, g=g, lo=lo, hi=hi)
    del slab
    n, B = hi - lo, 1 - g.A
    nB = g.box.ny if g.A == 0 else g.box.nx
    out, whole, g1 = {}, None, None
    if g.charge == "chirp-z":
        g1 = out["g1"] = np.empty((g.points()[1], n), g.cdt)
    elif g.charge == "slab-nufft":
        whole = np.empty((n, nB), g.cdt)      # the slab's coefficients, for its NUFFT
    f = None if fold is None else copy.deepcopy(fold)   # its work buffer is per task (threads share the fold)
    step = max(1, block_elements() // max(1, nB))
    for b0 in range(0, n, step):
        b1 = min(n, b0 + step)
        blk = coef.lines(b0, b1, out=None if whole is None else whole[b0:b1])
        if g1 is not None:
            vec_b = g.aligned[1]
            czt(blk, axis=1, k0=g.k0s[B], t0=g.origin[B], step=vec_b[B], period=g.periods[B],
                n_out=g1.shape[0], out=g1[:, b0:b1].T)
        if f is not None:
            _fold_lines(f, blk, lo + b0, g=g, plan=plan, out=out)
    coef.release()
    if whole is not None:
        r1, r2 = g.sensor.lattice_vectors
        ky0 = g.box.ky0 + (lo if g.A == 1 else 0)
        kx0 = g.box.kx0 + (lo if g.A == 0 else 0)
        spec = HalfSpectrum(whole.T if g.A == 0 else whole, ky0, kx0, g.period, g.p)
        out["q"] = sample_series(spec, origin=g.origin, r1=r1, r2=r2, lines=g.lines, detectors=g.detectors,
                                 method="nufft")
    return out


def _fold_lines(f: AliasFold, T, i0: int, *, g: _OffGeometry, plan: dict, out: dict) -> None:
    """The fold's pass 1 of lines ``i0 ..`` (`T`, one line a row), added into the slab's partial buffers
    `out` ``{(target, chunk): (row0, buffer)}`` over the rows `plan` foresaw."""
    rc = plan["rc"]
    L = f.new_buffers(columns=0).shape[0] if f.lowrank else None
    for key, idx, Y in f.contributions(T, i0=i0):
        t = None if f.lowrank else key
        cuts = np.r_[0, np.nonzero(np.diff(idx // rc))[0] + 1, idx.size]
        for s0, s1 in zip(cuts[:-1].tolist(), cuts[1:].tolist()):
            c = int(idx[s0] // rc)
            span = plan["chunks"].get(c)
            if span is None or idx[s0] < span[0] or idx[s1 - 1] >= span[1]:
                raise AssertionError(f"the fold touched buffer rows {idx[s0]}..{idx[s1 - 1]} outside the planned "
                                     f"ones ({span}) for lines from {i0}")
            if (t, c) not in out:
                width = f.nB_out + 2 * f.margin
                shape = (span[1] - span[0], width) if L is None else (L, span[1] - span[0], width)
                out[(t, c)] = (span[0], np.zeros(shape, g.cdt))
            r0_, buf = out[(t, c)]
            f.accumulate(buf if L is not None else {key: buf}, key, idx[s0:s1] - r0_, Y[s0:s1])


def _pick(d, key):
    return d.get(key)


def _off_sum(*pieces, c0: int, c1: int, lead: tuple, ncols: int, cdt):
    """One chunk of a pass-2 buffer (rows ``c0 .. c1-1``): the slabs' partial buffers summed."""
    out = np.zeros(lead + (c1 - c0, ncols), cdt)
    for piece in pieces:
        if piece is None:
            continue
        r0_, arr = piece
        n = arr.shape[-2]
        out[..., r0_ - c0 : r0_ - c0 + n, :] += arr
    return out


def _off_restored_rows(fold, *bufs, b0: int, b1: int, keys):
    """Pass 2 of the fold for output positions ``b0 .. b1-1`` along B: rows (A = 0) or columns of the image."""
    buffers = bufs[0] if fold.lowrank else dict(zip(keys, bufs))
    out = fold.rows(buffers, b0, b1, offset=b0)
    return out if fold.A == 0 else np.ascontiguousarray(out.T)


def _off_charge_rows(G1, *, g: _OffGeometry, n0: int):
    """Charge pass 2 for first-pass rows ``n0 ..``: the phase along A and the chirp-z along the aligned vector."""
    return charge_rows(np.array(G1, dtype=g.cdt), aligned=g.aligned, A=g.A, k0=g.k0s[g.A], origin=g.origin,
                       periods=g.periods, n_out=g.points()[0], rdtype=fr._real_dtype(g.cdt), n0=n0)


def _add_all(*qs):
    out = np.array(qs[0])
    for q in qs[1:]:
        out += q
    return out


def _off_geometry(plan: Plan, sensor: Sensor, p: float, blk: LatticeBlock, frame: tuple[int, int], boundary: str,
                  rdtype: np.dtype) -> _OffGeometry:
    """What every task of one band's guard-off graph needs; the charge by the plan's method."""
    H, W = frame
    r1, r2 = sensor.lattice_vectors
    aligned = None
    if plan.charge == "chirp-z":
        vec_a, vec_b, a_is_r1 = aligned_vector(r1, r2)
        aligned = (np.asarray(vec_a, float), np.asarray(vec_b, float), a_is_r1)
    return _OffGeometry(sensor=sensor, frame=(H, W), boundary=boundary, p=p, cdt=np.dtype(fr._complex_dtype(rdtype)),
                        box=full_box((H, W), boundary), period=period_shape_for((H, W), boundary),
                        origin=np.asarray(blk.origin, float), lines=blk.lines, detectors=blk.detectors,
                        A=fold_axis(sensor), aligned=aligned, charge=plan.charge, resources=plan.resources)


def _off_fold(g: _OffGeometry) -> AliasFold:
    """The zone fold of the restored image, its low-rank basis fixed once for every task."""
    box = g.box
    layout = _Layout(box.ky0, box.ny, box.kx0, box.nx, g.period, g.p)
    fold = AliasFold(layout, g.sensor, origin=g.origin, out_shape=g.frame, dtype=g.cdt, axis=g.A)
    r1, r2 = g.sensor.lattice_vectors
    if g.charge == "fold-buffers" and not fold.prepare_sample(r1=r1, r2=r2, lines=g.lines, detectors=g.detectors):
        raise AssertionError("the plan reads the charge from the zone fold's buffers, which do not hold it")
    fold.new_buffers(columns=0)
    return fold


def _lowrank_terms(fold: AliasFold | None) -> int:
    """Terms ``L`` of the low-rank fold's buffers (1 for the exact per-class pass, or no fold)."""
    return fold.new_buffers(columns=0).shape[0] if fold is not None and fold.lowrank else 1


def _off_lines(g: _OffGeometry) -> int:
    """Lines of the fold (kx indices for A = 0, ky for A = 1)."""
    return g.box.nx if g.A == 0 else g.box.ny


def _first_stage(band: da.Array, g: _OffGeometry, chunks: tuple[int, int] | None, rdtype: np.dtype) -> da.Array:
    """Stage 1 of one band: ``(kx, y)`` rows of the transform along x (A = 0) or ``(ky, x)`` (A = 1)."""
    import dask.array as da

    H, W = g.frame
    # stage-1 blocks (input rows for A = 0, columns for A = 1): about 32 MB of input each
    first = chunks[0] if chunks and g.A == 0 else (chunks[1] if chunks else None)
    first = min(first or max(16, _TARGET_BLOCK_BYTES // ((W if g.A == 0 else H) * rdtype.itemsize)),
                H if g.A == 0 else W)
    t1dtype = g.cdt if g.boundary == "periodic" else rdtype
    if g.A == 0:   # blocks of rows, transformed along x into rows of constant kx: (kx, y)
        x = band.rechunk((tuple(chunk_sizes(H, first)), (W,))).T
        ncol = W // 2 + 1 if g.boundary == "periodic" else W
        return da.map_blocks(_off_first_block, x, g=g, dtype=t1dtype, chunks=((ncol,), x.chunks[1]))
    x = band.rechunk(((H,), tuple(chunk_sizes(W, first))))
    return da.map_blocks(_off_first_block, x, g=g, dtype=t1dtype, chunks=((g.box.ny,), x.chunks[1]))


def _off_slabs(t1: da.Array, g: _OffGeometry, fold: AliasFold | None,
               chunks: tuple[int, int] | None) -> tuple[list, list[tuple[int, int]], dict[int, list[int]], int]:
    """Stages 2 and 3, from stage 1's `t1`: ``(outs, bounds, feeds, rc)``.

    `outs`: a delayed `_off_slab` per slab of lines ``bounds[i]``; `feeds`: the slabs that touch
    each chunk of `rc` rows of the fold's buffers.
    """
    import dask

    H, W = g.frame
    nA = _off_lines(g)
    nB = g.box.ny if g.A == 0 else g.box.nx
    # slabs of lines of the fold (kx for A = 0, ky for A = 1): about 64 MB each
    wide = chunks[1] if chunks and g.A == 0 else (chunks[0] if chunks else None)
    wide = min(wide or max(8, (_SLAB_BYTES // _lowrank_terms(fold)) // (max(nB, H if g.A == 0 else W)
                                                                        * g.cdt.itemsize)), nA)
    slabs = t1.rechunk((tuple(chunk_sizes(nA, wide)), (H if g.A == 0 else W,))).to_delayed()[:, 0]
    rc = wide
    outs, bounds, feeds = [], [], {}
    lo = 0
    for s in slabs:
        n = min(wide, nA - lo)
        slab_plan = None
        if fold is not None:
            slab_plan = {"rc": rc, "chunks": _fold_plan(fold, g, lo, lo + n, rc)}
            for c in slab_plan["chunks"]:
                feeds.setdefault(c, []).append(len(outs))
        outs.append(dask.delayed(bound(_off_slab, g.resources), pure=True)(s, g=g, lo=lo, hi=lo + n, fold=fold,
                                                                          plan=slab_plan))
        bounds.append((lo, lo + n))
        lo += n
    return outs, bounds, feeds, rc


def _off_charge(outs: list, bounds: list[tuple[int, int]], g: _OffGeometry, rdtype: np.dtype) -> da.Array:
    """Stage 4: the charge, from the slabs' first chirp-z passes or their NUFFT shares summed (plan charge
    ``"chirp-z"`` or ``"slab-nufft"``)."""
    import dask
    import dask.array as da

    cdt = g.cdt
    if g.charge == "slab-nufft":
        parts = [dask.delayed(_pick, pure=True)(o, "q") for o in outs]
        while len(parts) > 1:   # pairwise tree
            parts = [dask.delayed(_add_all, pure=True)(*parts[i:i + 2]) for i in range(0, len(parts), 2)]
        return da.from_delayed(parts[0], (g.lines, g.detectors), dtype=rdtype)
    nA = _off_lines(g)
    na, nb = g.points()
    g1 = da.concatenate([da.from_delayed(dask.delayed(_pick, pure=True)(o, "g1"), (nb, b1 - b0), dtype=cdt)
                         for o, (b0, b1) in zip(outs, bounds)], axis=1)
    rows = max(1, min(nb, _SLAB_BYTES // max(1, nA * cdt.itemsize)))
    g1 = g1.rechunk((tuple(chunk_sizes(nb, rows)), (nA,)))
    qs, n0 = [], 0
    # unoptimised: optimising would rename the slabs' tasks, which the restored image also reads (run twice)
    for d, m in zip(g1.to_delayed(optimize_graph=False)[:, 0], g1.chunks[0]):
        task = dask.delayed(bound(_off_charge_rows, g.resources), pure=True)(d, g=g, n0=n0)
        qs.append(da.from_delayed(task, (m, na) if g.aligned[2] else (na, m), dtype=rdtype))
        n0 += m
    return da.concatenate(qs, axis=0 if g.aligned[2] else 1)


def _off_buffers(outs: list, feeds: dict[int, list[int]], fold: AliasFold, g: _OffGeometry,
                 rc: int) -> tuple[list[da.Array], list]:
    """Stage 5: the fold's pass-2 buffers, partial pieces summed per chunk of `rc` rows.

    Returns ``(buffers, keys)``: one dask array per class key (or the low-rank
    basis buffers, key None), ``(2K + 1, n_B_out + 2 margin)``.
    """
    import dask
    import dask.array as da

    cdt = g.cdt
    L = _lowrank_terms(fold)
    keys = [None] if fold.lowrank else list(fold.new_buffers(columns=0))
    lead = (L,) if fold.lowrank else ()
    nrows, ncols = 2 * fold.K + 1, fold.nB_out + 2 * fold.margin
    buffers = []
    for t in keys:
        blocks = []
        for c in range(-(-nrows // rc)):
            c0, c1 = c * rc, min(nrows, (c + 1) * rc)
            pieces = [dask.delayed(_pick, pure=True)(outs[i], (t, c)) for i in feeds.get(c, [])]
            task = dask.delayed(_off_sum, pure=True)(*pieces, c0=c0, c1=c1, lead=lead, ncols=ncols, cdt=cdt)
            blocks.append(da.from_delayed(task, lead + (c1 - c0, ncols), dtype=cdt))
        buffers.append(da.concatenate(blocks, axis=len(lead)))
    return buffers, keys


def _per_task_columns(fold: AliasFold, g: _OffGeometry, keys: list) -> int:
    """Buffer columns of one pass-2 task (about `_SLAB_BYTES` of buffers and output)."""
    PA = g.period[1] if g.A == 0 else g.period[0]
    return max(1, _SLAB_BYTES // max(1, (PA + (2 * fold.K + 1) * len(keys) * _lowrank_terms(fold))
                                     * g.cdt.itemsize))


def _off_restored(buffers: list[da.Array], keys: list, fold: AliasFold, g: _OffGeometry,
                  rdtype: np.dtype) -> da.Array:
    """Stage 6: the buffers' columns of the output grid in blocks of positions along B, each through
    pass 2 (the restored image)."""
    import dask
    import dask.array as da

    H, W = g.frame
    m, ncols = fold.margin, fold.nB_out
    per_out = _per_task_columns(fold, g, keys)
    cols = []
    for buf in buffers:
        inner = buf[..., m : m + ncols]
        blocks = inner.rechunk(inner.shape[:-1] + (tuple(chunk_sizes(ncols, per_out)),))
        # unoptimised: the charge reads the same buffers, and optimising renames their tasks (computed twice)
        cols.append(blocks.to_delayed(optimize_graph=False).ravel())
    pieces, b0 = [], 0
    for j, n in enumerate(chunk_sizes(ncols, per_out)):
        task = dask.delayed(bound(_off_restored_rows, g.resources), pure=True)(
            fold, *[c[j] for c in cols], b0=b0, b1=b0 + n, keys=keys)
        pieces.append(da.from_delayed(task, (n, W) if g.A == 0 else (H, n), dtype=rdtype))
        b0 += n
    return da.concatenate(pieces, axis=0 if g.A == 0 else 1)


def _off_sample_rows(fold: AliasFold, *bufs, l0: int, l1: int, c0: int, keys):
    """The charge of lines ``l0 .. l1-1`` along b from the buffers' columns ``c0 ..`` (`AliasFold.sample_lines`)."""
    return fold.sample_lines(dict(zip(keys, bufs)), l0, l1, offset=c0)


def _off_sampled(buffers: list[da.Array], keys: list, fold: AliasFold, g: _OffGeometry,
                 rdtype: np.dtype) -> da.Array:
    """The charge read from the pass-2 buffers (plan charge ``"fold-buffers"``), in blocks of lines along b,
    each from the buffer columns its interpolation reaches."""
    import dask
    import dask.array as da

    (_, _, a_is_r1), u = fold._sample_plan[0], fold._sample_plan[1]
    nb, na = u.size, g.detectors if a_is_r1 else g.lines
    group = max(1, -(-nb * _per_task_columns(fold, g, keys) // max(1, fold.nB_out)))
    qs = []
    for l0 in range(0, nb, group):
        l1 = min(nb, l0 + group)
        c0, c1 = fold.sample_columns(l0, l1)
        parts = [b[:, c0:c1].rechunk((b.shape[0], c1 - c0)).to_delayed(optimize_graph=False).ravel()[0]
                 for b in buffers]
        task = dask.delayed(bound(_off_sample_rows, g.resources), pure=True)(fold, *parts, l0=l0, l1=l1, c0=c0,
                                                                            keys=keys)
        qs.append(da.from_delayed(task, (l1 - l0, na), dtype=rdtype))
    q = da.concatenate(qs, axis=0)
    return q if a_is_r1 else q.T


def exact_off(band: da.Array, *, plan: Plan, sensor: Sensor, p: float, blk: LatticeBlock, frame: tuple[int, int],
              boundary: str, rdtype: np.dtype, chunks: tuple[int, int] | None = None,
              restored: bool = True) -> tuple[da.Array, da.Array | None]:
    """Guard off, exact: the charge and the aliased restored image of one band (dask; image None without `restored`).

    The stages of `pushbroom.simulation._engine.guard_off.run` with transposes between them
    (see `pushbroom.scale.simulate_chunked`, Notes); the charge by the plan's method (from the
    fold's buffers, a chirp-z along an aligned vector, or a NUFFT per slab). Every task runs with
    the plan's resources.
    """
    g = _off_geometry(plan, sensor, p, blk, frame, boundary, rdtype)
    fold = _off_fold(g) if restored else None
    outs, bounds, feeds, rc = _off_slabs(_first_stage(band, g, chunks, rdtype), g, fold, chunks)
    if fold is None:
        return _off_charge(outs, bounds, g, rdtype), None
    buffers, keys = _off_buffers(outs, feeds, fold, g, rc)
    if g.charge == "fold-buffers":
        charge = _off_sampled(buffers, keys, fold, g, rdtype)
    else:
        charge = _off_charge(outs, bounds, g, rdtype)
    return charge, _off_restored(buffers, keys, fold, g, rdtype)

