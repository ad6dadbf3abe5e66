"""The guard-off run: charge and aliased restored image from a streamed spectrum.

A real sensor has no guard filter, so every frequency of the input reaches
the samples.  `run` computes, from one transform of the image, both outputs
of `pushbroom.simulate` with ``guard=False``:

- the charge ``q(r_mn) = Re sum_k c_k exp(i 2 pi w_k . r_mn)``,
  ``c_k = S_k H(w_k)`` (eqs. (4)-(6), (18)-(19));
- the restored image, every component at its alias in the cell
  (`pushbroom.simulation._engine.folding.AliasFold`, docs/theory.md sec. 6).

The weighted, H-multiplied coefficients ``c_k`` are never stored whole: they
are made block by block of lines from the image's rfft2 (periodic) or
DCT-II (reflect), and each block feeds the first pass of the charge and the
first pass of the restored image at once.  Memory: the input, its transform
(released after the last block), the restored image's buffers along the
cell, the charge's intermediate (lines x frequencies) and one block.

Charge: two batched chirp-z passes (`pushbroom.simulation._engine.sampling.czt`) when a
lattice vector lies along an image axis; otherwise a type-2 NUFFT
(`pushbroom.simulation._engine.nufft`) on a few large blocks of the spectrum, summed (the
NUFFT's memory is that of its block).  The charge alone skips the streamed
machinery: `charge_aligned` (chirp-z passes straight from the transform,
no weighted block) or, for a rotated array, `charge_nufft`.

Restored image: the zone fold when a lattice vector lies along an image axis
(few classes of sub-bin modulation); for a rotated array the spread fold
(`pushbroom.simulation._engine.spread_fold`) in float32, and in float64 a type-1 NUFFT from
the folded frequencies of the whole spectrum (docs/simulator.md).
"""

from __future__ import annotations

import functools
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import scipy.fft as sfft

from pushbroom import theory
from pushbroom.sensor import Sensor
from pushbroom.simulation._engine import fft as _fft
from pushbroom.simulation._engine.fft import on_cores
from pushbroom.simulation._engine.folding import AliasFold, _folded_nufft, _Layout, fold_axis
from pushbroom.simulation._engine.nufft import Type2Plan, mirrored_coords, type2_at
from pushbroom.simulation._engine.sampling import (
    StreamedSampler,
    aligned_vector,
    charge_rows,
    czt,
    czt_chirps,
    czt_finish,
    czt_work,
    lattice_cycles,
    sample_series,
)
from pushbroom.simulation._engine.spectrum import (
    HalfSpectrum,
    _apply_periodic_weights,
    _axis_aligned,
    _cis,
    _complex_dtype,
    _layout,
    _real_dtype,
    _transfer_factors,
    full_box,
    kernel_centre,
    period_shape_for,
    real_kernel,
    reflect_weights,
    y_factor,
)
from pushbroom.simulation._engine.spread_fold import SpreadFold
from pushbroom.simulation._engine.lattice import LatticeBlock
from pushbroom.simulation._engine.plan import Plan, make_plan
from pushbroom.simulation._engine.resources import block_elements, bound, use, workers

__all__ = ["run"]

#: Coefficients per NUFFT execution of the streamed charge on a rotated
#: lattice: each execution interpolates every lattice point, so few large
#: ones; its memory is about 36 bytes per coefficient in float32 (the block
#: and the NUFFT's grid), twice that in float64.
_NUFFT_BLOCK = 1 << 22

#: Most NUFFT executions of one streamed charge: each interpolates every
#: point, so with a fixed block size the work would grow as the square of the
#: image's size (8 blocks took 15.3 s at 8192^2, rotated, periodic, against
#: 11.9 s with 3).
_NUFFT_MAX_BLOCKS = 3


#: Coefficients per block when the guard-off run weights the half spectrum:
#: the chain of products over a block of 2^17 stays in the cache (0.095 s of
#: CPU at 4096^2, rotated array, against 0.111 s in blocks of 2^20).  The
#: charge alone shares its blocks among the cores by threads (the sincs'
#: sines are bound by the CPU): at 4096^2, float32, rotated, periodic, best
#: of 7 in one process, 0.46-0.48 s -> 0.42-0.44 s.
_WEIGHT_BLOCK = 1 << 17


#: Column blocks of `charge_nufft`'s box, one NUFFT each (each interpolates
#: every lattice point again, about 0.05 s at 4096^2; its oversampled grid is
#: about 4x its block). The periodic box is the input's size in float32: whole,
#: the run peaked at 6.1-6.4x the input at 4096^2; in two blocks, each made
#: on its own from the transform along x (`_periodic_blocks`, no full 2-D
#: transform beside them), 4.6x. The reflect box is 4x the input; four blocks
#: give 7.4x.
_CHARGE_BLOCKS = {"periodic": 2, "reflect": 4}

#: Column blocks of each of `charge_mirrored`'s two grids, one NUFFT each (each again at every lattice
#: point and its mirror image).  At 4096^2, float32, rotated, best of 5 in one process: whole grids
#: 0.91 s and 8.0x the input's memory, two blocks 1.04 s and 5.7x (the cell grid's route: 1.25 s, 4.9x).
_MIRRORED_BLOCKS = 2


def weighted_block(raw, transposed: bool, ky, kx, *, shape, periodic: bool, sensor: Sensor, period,
                   pixel_size: float, dtype, out=None, cache=None):
    """``c = S H(w)`` from a block of the image's transform at rows `ky` and columns `kx`.

    `raw` holds the 2-D transform's values (``rfft2`` for periodic, DCT-II
    for reflect, already gathered at ``ky mod H`` or ``|ky|``), as
    ``(ky, kx)`` or, with `transposed`, ``(kx, ky)``; the result has the same
    layout (the periodic block is weighted in place); with `out` (the
    block's shape and layout, complex) the result is written there.  The
    half-plane weights and the separable factors of H (phases, sincs along
    an axis, the reflect phases) are applied as one vector per axis, only the
    rest in 2-D.  `cache` (a dict, see `separable_factors`) keeps the vector
    along ky from block to block.
    """
    cdt = np.dtype(dtype)
    ky, kx = np.asarray(ky), np.asarray(kx)
    fy, fx, full = separable_factors(sensor, ky, kx, shape=shape, periodic=periodic, period=period,
                                     pixel_size=pixel_size, dtype=cdt, transposed=transposed, cache=cache)
    H, W = shape
    ycol, xrow = _layout(transposed)
    if periodic:
        if out is not None:
            if out is not raw:
                np.copyto(out, raw)
            blk = out
        else:
            blk = raw if raw.dtype == cdt else raw.astype(cdt)
        fy *= _apply_periodic_weights(blk.T if transposed else blk, ky, kx, H, W, interior=False)
        blk *= ycol(fy)
    else:             # real DCT rows: a real 2-D factor first (real products), then the complex block
        blk = np.empty(raw.shape, cdt) if out is None else out
        real2d = next((i for i, f in enumerate(full) if f.dtype == raw.dtype and f.shape == raw.shape), None)
        if real2d is not None:          # a fresh array of _transfer_factors: the product goes into it
            f = full.pop(real2d)
            raw = np.multiply(raw, f, out=f)
        np.multiply(raw, ycol(fy), out=blk)
    blk *= xrow(fx)
    for f in full:
        blk *= f
    return blk


def separable_factors(sensor: Sensor, ky, kx, *, shape, periodic: bool, period, pixel_size: float, dtype,
                      transposed: bool = False, cache=None):
    """H(w) at rows `ky` and columns `kx` as ``(fy, fx, full)``: one vector per axis and the 2-D rest.

    ``fy`` (along ky) and ``fx`` (along kx) hold every factor of H that
    depends on one axis only (phases, sincs along an axis) and, with
    reflect, the DCT-II's phases and weights; ``full`` lists the 2-D
    factors, laid out ``(ky, kx)`` or, with `transposed`, ``(kx, ky)``.  The
    periodic half-plane weights depend on the block's special rows and
    columns and are left to `_apply_periodic_weights`.

    `cache`, a dict that a caller keeps between blocks of the same `ky` (the
    lines along kx of one transform), holds ``fy`` once made: the blocks
    then compute only the factors that depend on kx.
    """
    H, W = shape
    Py, Px = period
    cdt = np.dtype(dtype)
    ky, kx = np.asarray(ky), np.asarray(kx)
    wy = ky / (Py * pixel_size)
    key = (ky.size, int(ky[0]) if ky.size else 0, int(ky[-1]) if ky.size else 0, cdt.str)
    if cache is not None and cache.get("key") != key:
        fy = y_factor(sensor, wy, dtype=cdt).ravel()
        if not periodic:
            fy *= _cis(ky / (4 * H), cdt)
        cache.clear()
        cache.update(key=key, fy=fy)
    fy = cache["fy"].copy() if cache is not None else np.ones(ky.size, cdt)
    fx = np.ones(kx.size, cdt)
    full = []
    # the factors come in the block's own layout, so that every product runs along memory
    yax, xax = (0, 1) if transposed else (1, 0)      # the axis of length 1 of a y (x) vector
    for f in _transfer_factors(sensor, wy, kx / (Px * pixel_size), guard=False, dtype=cdt,
                               transposed=transposed, skip_y=cache is not None):
        if f.shape[yax] == 1:
            fy *= f.ravel()
        elif f.shape[xax] == 1:
            fx *= f.ravel()
        else:
            full.append(f)
    if not periodic:
        if cache is None:
            fy *= _cis(ky / (4 * H), cdt)
        fx *= _cis(kx / (4 * W), cdt) * reflect_weights(kx, H, W).astype(_real_dtype(cdt))
    return fy, fx, full


def _transform(img, periodic: bool, *, transposed: bool):
    """The image's rfft2 (periodic) or DCT-II (reflect): rows ``ky mod H`` (``|ky|``) by ``kx``, or with
    `transposed` rows of constant ``kx`` (the transform along x of the transposed view comes out with kx
    rows: no transposed copy of the spectrum).  The transform along x of the transposed view is written
    straight into rows by ducc0 (`pushbroom.simulation._engine.fft`); the one along those rows is ducc0's in place
    (periodic) or scipy.fft's (reflect: ducc0's contiguous DCT is the slower).  At 4096^2 float32, best
    of 25 interleaved: 0.067 -> 0.046 s periodic and 0.080 -> 0.062 s reflect against scipy.fft with a
    transposed copy."""
    if periodic:
        if transposed:
            return _fft.fft(_fft.rfft(img.T, axis=0), axis=1)
        return sfft.rfft2(img, workers=workers())
    if transposed:
        return sfft.dct(_fft.dct2(img.T, axis=0), type=2, axis=1, overwrite_x=True, workers=workers())
    return sfft.dctn(img, type=2, workers=workers())


def _index_runs(idx):
    """An index vector as runs ``(start, stop, step, n)`` of step +-1 (a gather by slices beats fancy indexing)."""
    r = np.asarray(idx).tolist()
    runs, i = [], 0
    while i < len(r):
        j, step = i + 1, 1
        if j < len(r) and abs(r[j] - r[i]) == 1:
            step = r[j] - r[i]
            while j < len(r) and r[j] - r[j - 1] == step:
                j += 1
        stop = r[j - 1] + step
        runs.append((r[i], stop if stop >= 0 else None, step, j - i))
        i = j
    return runs


def _run_pieces(runs, a0: int, a1: int):
    """``(dst, src)`` slice pairs that gather entries ``a0 .. a1-1`` of an index vector given as `_index_runs`."""
    d = 0
    for start, _, step, n in runs:
        lo, hi = max(a0, d), min(a1, d + n)
        if lo < hi:
            s0, s1 = start + (lo - d) * step, start + (hi - d) * step
            yield slice(lo - a0, hi - a0), slice(s0, s1 if s1 >= 0 else None, step)
        d += n


class _Coefficients:
    """``c_k = S_k H(w_k)`` of the guard-off run, made on demand by blocks of lines along axis `A`.

    The image's transform is kept with the lines along its contiguous axis:
    for ``A = 0`` (lines of constant ``kx``) the transform along x is
    transposed once before the one along y, so every later transform and
    product runs on contiguous rows.
    """

    def __init__(self, image, sensor: Sensor, boundary: str, pixel_size: float, A: int):
        img = np.asarray(image)
        self._set_up(sensor, boundary, pixel_size, A, img.shape, _complex_dtype(img.dtype))
        self.src = _transform(img, self.periodic, transposed=A == 0)

    def _set_up(self, sensor: Sensor, boundary: str, pixel_size: float, A: int, shape, cdt) -> None:
        """The full box's indices, the rows of the transform they take, and the run's constants."""
        H, W = shape
        self.cdt = np.dtype(cdt)
        self.sensor = sensor
        self.A = A
        self.box = fb = full_box(shape, boundary)
        self.period = period_shape_for(shape, boundary)
        self.p = float(pixel_size)
        self.ky = fb.ky0 + np.arange(fb.ny)
        self.kx = fb.kx0 + np.arange(fb.nx)
        self.shape = (H, W)
        self.periodic = boundary == "periodic"
        self.rows = np.mod(self.ky, H) if self.periodic else np.abs(self.ky)
        self._fy_cache = {}        # lines along kx (A = 0) all take every ky: H's factors along ky once

    @classmethod
    def of_slab(cls, src, *, sensor: Sensor, boundary: str, pixel_size: float, A: int, shape, lo: int, hi: int,
                dtype):
        """The coefficients of lines ``lo .. hi-1`` of the full box along A, from their transform `src`.

        `src` holds those lines transformed along both axes, laid out as
        `_transform`'s: for ``A = 0`` rows of constant ``kx`` by all the
        transform's rows along y (``ky mod H``, or ``|ky|``, are gathered
        here); for ``A = 1`` the lines' rows, already at their ``ky``, by
        ``kx``.  `lines` then takes indices relative to `lo`; `dtype` is the complex dtype of the run.
        """
        self = cls.__new__(cls)
        self._set_up(sensor, boundary, pixel_size, A, shape, dtype)
        if A == 0:
            self.kx = self.kx[lo:hi]
        else:
            self.ky, self.rows = self.ky[lo:hi], np.arange(hi - lo)
        self.src = src
        return self

    @property
    def row_runs(self):
        """`rows` as slices ``(start, stop, step)`` (a gather by slices beats fancy indexing)."""
        if not hasattr(self, "_row_runs"):
            self._row_runs = [(a, b, st) for a, b, st, _ in _index_runs(self.rows)]
        return self._row_runs

    @property
    def n_lines(self) -> int:
        return self.box.nx if self.A == 0 else self.box.ny

    def lines(self, a0: int, a1: int, out: np.ndarray | None = None) -> np.ndarray:
        """Lines ``a0 .. a1-1`` along A: ``(a1 - a0, n_B)``, contiguous (``(kx, ky)`` for A = 0).

        The lines are gathered and weighted in cache-sized sub-blocks
        (`_WEIGHT_BLOCK`), straight into the result (`out` when given: C-contiguous, the dtype).
        """
        nB = self.box.ny if self.A == 0 else self.box.nx
        if out is None:
            out = np.empty((a1 - a0, nB), self.cdt)
        step = max(1, _WEIGHT_BLOCK // max(1, nB))

        for b0 in range(a0, a1, step):
            b1 = min(a1, b0 + step)
            sl = slice(b0, b1)
            dst = out[b0 - a0 : b1 - a0]
            # periodic: gathered straight into the output and weighted there; reflect: real DCT rows
            into = dst if self.periodic else None
            if self.A == 0:
                src = self.src[sl]
                blk = np.concatenate([src[:, a:b:s] for a, b, s in self.row_runs], axis=1, out=into)
                rsel, csel = slice(None), sl
            else:
                blk = np.take(self.src, self.rows[sl], axis=0, out=into)
                rsel, csel = sl, slice(None)
            weighted_block(blk, self.A == 0, self.ky[rsel], self.kx[csel], shape=self.shape,
                           periodic=self.periodic, sensor=self.sensor, period=self.period,
                           pixel_size=self.p, dtype=self.cdt, out=dst,
                           cache=self._fy_cache if self.A == 0 else None)
        return out

    def release(self):
        self.src = None


def run(image, sensor: Sensor, *, boundary: str, pixel_size: float, origin, lines: int, detectors: int,
        restored: bool = True, guard_cell: str = "parallelogram", plan: Plan | None = None):
    """Guard-off charge (and restored image) of one band, by the route of its `Plan`.

    Parameters
    ----------
    image : (H, W) ndarray of float32 or float64
    sensor : Sensor
    boundary : {"periodic", "reflect"}
    pixel_size : float
    origin : (2,) array_like
        ``r0``, length unit.
    lines, detectors : int
        The block of lattice points ``r0 + m r1 + n r2``.
    restored : bool, default True
        Also compute the aliased restored image.
    guard_cell : {"parallelogram", "voronoi"}, default "parallelogram"
        The cell the restored image folds every alias into; the charge does
        not depend on it.  The Voronoi cell takes the NUFFT path from the
        whole spectrum (the zone fold `AliasFold` is the parallelogram's).
    plan : Plan, optional
        The run's plan (`pushbroom.simulation._engine.plan.make_plan` with
        ``guard=False``); made from the arguments above when not given.

    Returns
    -------
    (charge, restored) : ``(lines, detectors)`` ndarray and ``(H, W)`` ndarray or None
    """
    img = np.asarray(image)
    if plan is None:
        plan = make_plan(sensor, img.shape, pixel_size=pixel_size, dtype=img.dtype, guard=False, boundary=boundary,
                         restored=restored, guard_cell=guard_cell, one_lattice=True,
                         block=LatticeBlock(np.asarray(origin, dtype=float), int(lines), int(detectors)))
    with use(plan.resources):
        if plan.route == "off-charge":
            blk = plan.block
            kw = dict(pixel_size=pixel_size, origin=blk.origin, lines=blk.lines, detectors=blk.detectors)
            if plan.charge == "mirrored":
                return charge_mirrored(img, sensor, **kw), None
            charge = charge_aligned if plan.charge == "chirp-z-alone" else charge_nufft
            return charge(img, sensor, boundary=plan.boundary, **kw), None
        return _streamed(img, sensor, plan, float(pixel_size))


class _Stream:
    """What the streamed run feeds, block of lines by block of lines: set up from the plan's route and charge."""

    def __init__(self, img, sensor: Sensor, plan: Plan, p: float):
        H, W = img.shape
        blk = plan.block
        self.plan, self.sensor, self.p = plan, sensor, p
        self.r1, self.r2 = sensor.lattice_vectors
        self.r0 = np.asarray(blk.origin, dtype=float)
        self.A = A = fold_axis(sensor)
        self.B = 1 - A
        self.coef = coef = _Coefficients(img, sensor, plan.boundary, p, A)
        self.cdt = cdt = coef.cdt
        Py, Px = coef.period
        self.periods = (Px * p, Py * p)
        self.k0s = (coef.box.kx0, coef.box.ky0)
        self.nA = coef.n_lines
        self.nB = coef.box.ny if A == 0 else coef.box.nx
        layout = _Layout(coef.box.ky0, coef.box.ny, coef.box.kx0, coef.box.nx, coef.period, coef.p)
        self.fold = self.whole = self.sampler = self.G = self.aligned = None
        if plan.route == "off-fold":
            self.fold = AliasFold(layout, sensor, origin=self.r0, out_shape=(H, W), dtype=cdt, axis=A)
            if plan.charge == "fold-buffers" and not self.fold.prepare_sample(
                    r1=self.r1, r2=self.r2, lines=blk.lines, detectors=blk.detectors):
                raise AssertionError("the plan reads the charge from the zone fold's buffers, which do not hold it")
        elif plan.route == "off-spread":
            self.fold = SpreadFold(layout, sensor, origin=self.r0, out_shape=(H, W), dtype=cdt, axis=A)
        else:                         # off-nufft, off-voronoi: a type-1 NUFFT from the whole spectrum
            self.whole = np.empty((coef.box.ny, coef.box.nx), cdt)
        if plan.charge == "chirp-z":
            self.aligned = aligned_vector(self.r1, self.r2)
            a_is_r1 = self.aligned[2]
            self.na_pts, self.nb_pts = (blk.detectors, blk.lines) if a_is_r1 else (blk.lines, blk.detectors)
            # first pass, written transposed by its output chirp: points along B x lines along A
            self.G = np.empty((self.nb_pts, self.nA), cdt)
        elif plan.charge == "streamed-nufft":
            self.sampler = StreamedSampler(
                ky0=coef.box.ky0, ny=coef.box.ny, kx0=coef.box.kx0, period_shape=coef.period, pixel_size=p,
                origin=self.r0, r1=self.r1, r2=self.r2, lines=blk.lines, detectors=blk.detectors,
                block_cols=_nufft_block_cols(coef.box.ny, coef.box.nx), dtype=cdt)

    def feed(self, a0: int, a1: int, blk) -> None:
        """One block of lines ``a0 .. a1-1`` of the H-multiplied coefficients, to every consumer."""
        view = blk.T if self.A == 0 else blk                 # (ky, kx)
        if self.whole is not None:
            if self.A == 0:
                self.whole[:, a0:a1] = view
            else:
                self.whole[a0:a1] = view
        if self.G is not None:
            B = self.B
            czt(blk, axis=1, k0=self.k0s[B], t0=self.r0[B], step=self.aligned[1][B], period=self.periods[B],
                n_out=self.nb_pts, out=self.G[:, a0:a1].T)
        if self.sampler is not None:
            self.sampler.add(view)
        if self.fold is not None:
            self.fold.add(blk)

    def results(self):
        """``(charge, restored or None)`` once every line is fed."""
        plan, blk, coef = self.plan, self.plan.block, self.coef
        q = rest = None
        fold = self.fold
        if plan.charge == "cell-grid":
            q = fold.sample(r1=self.r1, r2=self.r2, lines=blk.lines, detectors=blk.detectors)
            if not plan.restored:
                fold = None
        elif plan.charge == "fold-buffers":
            q = fold.sample()
        elif plan.charge == "streamed-nufft":
            q = self.sampler.result()
        if self.whole is not None:
            spec = HalfSpectrum(self.whole, coef.box.ky0, coef.box.kx0, coef.period, coef.p)
            if plan.charge == "whole-nufft":
                q = sample_series(spec, origin=self.r0, r1=self.r1, r2=self.r2, lines=blk.lines,
                                  detectors=blk.detectors, method="nufft")
            fold_fn = functools.partial(theory.fold, guard_cell="voronoi") if plan.route == "off-voronoi" else None
            rest = _folded_nufft(spec, self.sensor, self.r0, plan.frame, fold=fold_fn)
            self.whole = None
            del spec
        elif fold is not None:
            rest = fold.result()
        if self.G is not None:
            q = charge_rows(self.G, aligned=self.aligned, A=self.A, k0=self.k0s[self.A], origin=self.r0,
                            periods=self.periods, n_out=self.na_pts, rdtype=_real_dtype(self.cdt))
        return q, rest


def _streamed(img, sensor: Sensor, plan: Plan, p: float):
    """The streamed guard-off run: the spectrum made block by block of lines, each block fed to the fold
    (or kept whole) and to the charge's first pass."""
    st = _Stream(img, sensor, plan, p)
    coef, nA = st.coef, st.nA
    step = max(1, block_elements() // max(1, st.nB))
    # the next block is weighted on another thread while this one is folded (4096^2 float32, best of
    # 9 in one process: 0.86 -> 0.82 s reflect along x, 1.28 -> 1.17 s reflect rotated)
    with ThreadPoolExecutor(max_workers=1) as ahead:
        pending = None
        for a0 in range(0, nA, step):
            a1 = min(nA, a0 + step)
            blk = pending.result() if pending is not None else coef.lines(a0, a1)
            pending = ahead.submit(bound(coef.lines), a1, min(nA, a1 + step)) if a1 < nA else None
            if a1 == nA:
                coef.release()
            st.feed(a0, a1, blk)
            del blk
    return st.results()


def _charge_inputs(image, boundary: str, pixel_size: float, origin):
    """``(image, complex dtype, full_box, period, pixel size, origin)`` of a charge-only run."""
    img = np.asarray(image)
    return (img, _complex_dtype(img.dtype), full_box(img.shape, boundary), period_shape_for(img.shape, boundary),
            float(pixel_size), np.asarray(origin, dtype=float))


def charge_aligned(image, sensor: Sensor, *, boundary: str, pixel_size: float, origin, lines: int,
                   detectors: int):
    """The guard-off charge alone of a lattice with a vector along an image axis A: two chirp-z passes.

    The image's rfft2 (periodic) or DCT-II (reflect) is laid out with the
    lines of constant ``k_A`` on rows (for A = x the transform along x of the
    transposed view gives them with no transposed copy).  The first pass runs
    along each row: a block of rows is gathered into the chirp-z's work array
    by one product with the pre-chirp times H's factors along B, and
    multiplied there by H's 2-D factors (eqs. (18)-(19)).  H's factors along
    A ride on the second pass's line phases (`charge_rows`).  No weighted
    block is made, and the first pass's output chirp writes it transposed,
    as the second pass reads it.  Memory: the input, its transform, the
    first pass's ``(points along B) x (lines along A)`` and one work block.
    """
    img, cdt, fb, period, p, r0 = _charge_inputs(image, boundary, pixel_size, origin)
    H, W = img.shape
    periodic = boundary == "periodic"
    Py, Px = period
    aligned = aligned_vector(*sensor.lattice_vectors)
    vec_a, vec_b, a_is_r1 = aligned
    A = _axis_aligned(vec_a)
    B = 1 - A
    transposed = A == 0                  # rows of constant kx: the spectrum as (kx, ky)
    na_pts, nb_pts = (detectors, lines) if a_is_r1 else (lines, detectors)
    periods = (Px * p, Py * p)
    ky = fb.ky0 + np.arange(fb.ny)
    kx = fb.kx0 + np.arange(fb.nx)       # kx0 = 0: the transform's own columns
    src = _transform(img, periodic, transposed=transposed)
    runs = _index_runs(np.mod(ky, H) if periodic else np.abs(ky))
    nA, nB = (fb.nx, fb.ny) if transposed else (fb.ny, fb.nx)
    k0B = (fb.kx0, fb.ky0)[B]
    chirps = czt_chirps(nB, nb_pts, k0=k0B, t0=r0[B], step=vec_b[B], period=periods[B], dtype=cdt)
    # the first pass, written transposed by its output chirp: points along B x lines along A
    G = np.empty((nb_pts, nA), cdt)
    along_a = np.empty(nA, cdt)          # H's factors along A, for the second pass
    step = max(1, block_elements() // (chirps[0] if chirps is not None else nB))

    def first_pass(a0):
        a1 = min(nA, a0 + step)
        kyb, kxb = (ky, kx[a0:a1]) if transposed else (ky[a0:a1], kx)
        fy, fx, full = separable_factors(sensor, kyb, kxb, shape=(H, W), periodic=periodic, period=period,
                                         pixel_size=p, dtype=cdt, transposed=transposed)
        f_b, f_a = (fy, fx) if transposed else (fx, fy)
        if chirps is None:               # the points divide the period: `czt` folds the modes
            work = np.empty((a1 - a0, nB), cdt)
            pre = f_b
        else:
            L, pre0, post, Hf = chirps
            work = czt_work((a1 - a0, L), nB, axis=1, dtype=cdt)
            pre = pre0[:, 0] * f_b
        coef = work[:, :nB]
        if transposed:  # rows a0 .. a1-1, the box's ky gathered along them
            for dst, cols in _run_pieces(runs, 0, nB):
                np.multiply(src[a0:a1, cols], pre[None, dst], out=coef[:, dst])
        else:           # the box's rows a0 .. a1-1, every column
            for dst, rows in _run_pieces(runs, a0, a1):
                np.multiply(src[rows], pre[None, :], out=coef[dst])
        if periodic:
            f_a *= _apply_periodic_weights(coef.T if transposed else coef, kyb, kxb, H, W, interior=False)
        for f in full:
            coef *= f
        along_a[a0:a1] = f_a
        if chirps is None:
            czt(coef, axis=1, k0=k0B, t0=r0[B], step=vec_b[B], period=periods[B], n_out=nb_pts, out=G[:, a0:a1].T)
        else:
            czt_finish(work, axis=1, Hf=Hf, post=post, out=G[:, a0:a1].T)

    # blocks shared among the cores, each block's transforms on one thread, so that the products and
    # sincs between the transforms run in parallel too (4096^2 float32 along x, best of 7 in one
    # process: reflect 0.52 -> 0.38 s, periodic 0.142 -> 0.115 s)
    on_cores(first_pass, range(0, nA, step))
    del src
    return charge_rows(G, aligned=aligned, A=A, k0=(fb.kx0, fb.ky0)[A], origin=r0,
                       periods=periods, n_out=na_pts, rdtype=_real_dtype(cdt), scale=along_a)


def charge_nufft(image, sensor: Sensor, *, boundary: str, pixel_size: float, origin, lines: int,
                 detectors: int):
    """The guard-off charge of any lattice by type-2 NUFFTs (`pushbroom.simulation._engine.nufft`) from the half spectrum.

    Periodic: the image's rfft2 is weighted into the half-plane box of
    `full_box` (rows in centred order, eqs. (18)-(19) applied in blocks of
    `_WEIGHT_BLOCK`), and a NUFFT evaluates the series at every lattice
    point; the transform is released after the last block.  Memory: the
    input, its transform, one block and the NUFFT's oversampled grid (3-4x
    the block).

    Reflect: the period is ``2H x 2W`` and the box ``(2H - 1) x W``, four
    times the periodic one, made from the DCT-II.  Both go in blocks of
    columns (`_CHARGE_BLOCKS`), one NUFFT each, summed.
    """
    img, cdt, fb, period, p, r0 = _charge_inputs(image, boundary, pixel_size, origin)
    H, W = img.shape
    periodic = boundary == "periodic"
    r1, r2 = sensor.lattice_vectors
    ky = fb.ky0 + np.arange(fb.ny)
    kx = fb.kx0 + np.arange(fb.nx)
    cols = -(-fb.nx // _CHARGE_BLOCKS[boundary])
    if periodic:      # each block of columns of the centred transform, made on its own
        parts = _periodic_blocks(img, fb, cols, cdt)
    else:
        src = sfft.dctn(img, type=2, workers=workers())
        rows = np.abs(ky)
    ty, tx = lattice_cycles(r0, r1, r2, lines, detectors, period, p)
    plan = Type2Plan(ty, tx, (fb.ny, cols), cdt)     # the last block is padded to the plan's shape
    ty, tx = plan.ty, plan.tx                        # the plan's (centred) copies: the same phases
    q = np.zeros(ty.size, np.float64)
    for c0 in range(0, fb.nx, cols):
        c1 = min(fb.nx, c0 + cols)
        if periodic:
            box = parts.pop(0)               # weighted in place, released after its NUFFT
        else:
            box = np.zeros((fb.ny, cols), cdt) if c1 - c0 < cols else np.empty((fb.ny, cols), cdt)
        step = max(1, _WEIGHT_BLOCK // cols)

        def weigh(a0):
            a1 = min(fb.ny, a0 + step)
            raw = box[a0:a1, : c1 - c0] if periodic else src[rows[a0:a1], c0:c1]
            weighted_block(raw, False, ky[a0:a1], kx[c0:c1], shape=(H, W), periodic=periodic,
                           sensor=sensor, period=period, pixel_size=p, dtype=cdt, out=box[a0:a1, : c1 - c0])

        on_cores(weigh, range(0, fb.ny, step))
        if not periodic and c1 == fb.nx:
            del src
        c = plan.execute(box)
        del box
        # centred modes: the block's index offset is a phase per point
        c *= _cis((fb.ky0 + fb.ny // 2) * ty + (c0 + cols // 2) * tx, cdt)
        q += c.real
        del c
    return np.ascontiguousarray(q.reshape(lines, detectors), dtype=_real_dtype(cdt))


def _periodic_blocks(img, fb, cols: int, cdt) -> list:
    """The periodic half plane of `fb` as blocks of `cols` columns, rows in centred order (``ky0 ..``).

    The transform along x, then per block: the rows multiplied by
    ``exp(i 2 pi s y / H)`` (``s = -ky0``), so that the transform along y
    in place gives ``ky = ky0 + j`` at row ``j`` with no gathered copy; an
    even H's Nyquist row ``ky = H/2`` repeats ``ky0 = -H/2``.  The last block
    is padded with zeros to `cols` columns.
    """
    H = img.shape[0]
    half = sfft.rfft(img, axis=1, workers=workers())
    phase = _cis(np.mod(-fb.ky0 * np.arange(H, dtype=np.int64), H) / H, cdt)[:, None]
    parts = []
    for c0 in range(0, fb.nx, cols):
        c1 = min(fb.nx, c0 + cols)
        part = np.zeros((fb.ny, cols), cdt) if c1 - c0 < cols else np.empty((fb.ny, cols), cdt)
        np.multiply(half[:, c0:c1], phase, out=part[:H, : c1 - c0])
        parts.append(part)
    del half
    for part in parts:
        rows = part[:H]
        done = sfft.fft(rows, axis=0, overwrite_x=True, workers=workers())
        if not np.shares_memory(done, rows):
            rows[...] = done
        if fb.ny > H:
            part[H] = part[0]
    return parts


def charge_mirrored(image, sensor: Sensor, *, pixel_size: float, origin, lines: int, detectors: int):
    """The guard-off reflect charge alone of a sensor with `real_kernel`, by NUFFTs from two quarter planes.

    The reflect series has ``(2H - 1) x W`` complex coefficients
    ``D(u, |v|) H(u, v)`` (D the DCT-II; `charge_nufft`).  With
    ``H = exp(-i 2 pi w.c) R``, R real and c the kernel's centre
    (`kernel_centre`: the smear's middle, TDI's stages), that phase and the
    DCT's half sample move onto the points, and the coefficients of ``v >= 0`` and
    of ``v < 0`` are two real quarter planes ``c+ = D R(u, v)`` and
    ``c- = D R(u, -v)``, each ``W x H``; the charge is
    ``Re S+(t) + Re S-(t')`` with ``t' = (t_x, -t_y)``.  A series S with
    real coefficients has ``S(-t) = conj S(t)``, so each quarter's two
    halves in v ride on the real and imaginary parts of one
    ``W x ceil(H/2)`` grid: one NUFFT at the points ``t`` and ``-t`` gives
    both halves' series (``(Z(t) +- conj Z(-t)) / 2``).  Two grids the size
    of the periodic half plane at twice its points, in place of NUFFTs over
    the ``(2H - 1) x W`` box; each grid goes in `_MIRRORED_BLOCKS` blocks of
    columns.  Memory: the input, its DCT (which, H even, becomes ``c+``'s
    grid), a block of ``c-``'s grid and one block's NUFFT (5.7x the input at
    4096^2 in float32, 4.9x at 2048^2 in float64).
    """
    img, cdt, _, period, p, r0 = _charge_inputs(image, "reflect", pixel_size, origin)
    H, W = img.shape
    Py, Px = period
    rdt = _real_dtype(cdt)
    r1, r2 = sensor.lattice_vectors
    Hl = (H + 1) // 2                      # the grids' columns: v < Hl (real parts) and v - Hl (imaginary)
    src = _transform(img, False, transposed=True)       # D as (u, v)
    wy = np.arange(H) / (Py * p)
    wx = np.arange(W) / (Px * p)
    weights = reflect_weights(np.arange(W), H, W).astype(rdt)[:, None]      # along u
    # H even: c+'s grid takes the DCT's place, each block of rows once both products are made
    plus = src.view(cdt) if H % 2 == 0 else np.empty((W, Hl), cdt)
    step = max(1, _WEIGHT_BLOCK // H)

    def weigh(u0, u1, minus, m0):
        """Rows u0 .. u1-1 of both grids (`minus` holds rows from m0)."""
        weighted = src[u0:u1] * weights[u0:u1]
        blocks = []
        for sign in (-1.0, 1.0):            # v < 0 on a copy, v >= 0 on the product itself
            blk = weighted.copy() if sign < 0 else weighted
            for f in _transfer_factors(sensor, sign * wy, wx[u0:u1], guard=False, dtype=cdt, transposed=True,
                                       phases=False):
                blk *= f
            blocks.append(blk)
        for g, blk in ((minus[u0 - m0: u1 - m0], blocks[0]), (plus[u0:u1], blocks[1])):
            g.real = blk[:, :Hl]
            g.imag[:, : H - Hl] = blk[:, Hl:]
            g.imag[:, H - Hl:] = 0

    # H's phase (the kernel's centre: v tau / 2, and TDI's) and the DCT's half sample, onto the points
    shifted = r0 - kernel_centre(sensor) + 0.5 * p
    ty, tx = lattice_cycles(shifted, r1, r2, lines, detectors, period, p)
    n = ty.size
    q = np.zeros(n, np.float64)

    def add(grid, u0, coords, sy):
        """The grid of rows u0 .. at the points ``(tx, sy)`` and their negatives, into the charge."""
        z = type2_at(grid, coords)
        # centred modes (`pushbroom.simulation._engine.nufft`): the grid's index offset, a phase per point (conjugate at -t)
        shift = _cis((u0 + grid.shape[0] // 2) * tx + (Hl // 2) * sy, cdt)
        z1, z2 = z[:n], z[n:]
        z1 *= shift
        z2 *= shift.conj()
        # Re S = Re (Z_re + exp(i 2 pi Hl t_y) Z_im) at t, both halves from Z(t) and Z(-t)
        turn = _cis(Hl * sy, cdt)
        q[:] += 0.5 * (z1.real + z2.real)
        q[:] += 0.5 * (turn.real * (z1.imag + z2.imag) + turn.imag * (z1.real - z2.real))

    edges = np.unique(np.linspace(0, W, min(W, _MIRRORED_BLOCKS) + 1).astype(int))   # no empty block
    coords = mirrored_coords(tx, -ty)      # c-: the series at t' = (t_x, -t_y)
    for a, b in zip(edges[:-1], edges[1:]):
        minus = np.empty((b - a, Hl), cdt)
        # the sincs' sines bind the weighting to the CPU, not to memory: its blocks shared among the cores
        on_cores(lambda u0: weigh(u0, min(b, u0 + step), minus, a), range(a, b, step))
        minus.real[:, 0] = 0               # v = 0 belongs to c+ alone
        add(minus, a, coords, -ty)
        del minus
    del src
    coords[:, 1] *= -1                     # c+: the series at t
    for a, b in zip(edges[:-1], edges[1:]):
        add(plus[a:b], a, coords, ty)
    return np.ascontiguousarray(q.reshape(lines, detectors), dtype=rdt)


def _nufft_block_cols(ny: int, nx: int) -> int:
    """Columns per NUFFT execution of the streamed rotated charge: `_NUFFT_BLOCK` coefficients, in at most
    `_NUFFT_MAX_BLOCKS` executions (each interpolates every point, and the points grow with the image)."""
    blocks = min(-(-ny * nx // _NUFFT_BLOCK), _NUFFT_MAX_BLOCKS)
    return -(-nx // blocks)
