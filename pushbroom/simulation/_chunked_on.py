"""The chunked engine, guard on: the exact spectrum on the guard cell's box, summed over row blocks (private).

Only the spectrum inside the guard cell reaches the output (eqs. (13),
(14)).  `band_spectrum` computes the exact DFT of the whole (extended) frame
restricted to the cell's bounding box: pass 1 transforms each block of rows
along x and keeps the box's columns, pass 2 sums each block's exact partial
DFT along y at the box's rows (a chirp-z transform of the block).
`guarded` samples that block at the lattice points, block of lines by block
of lines, and transforms it back row block by row block (the restored
image); `pushbroom.scale` documents the method.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from pushbroom.io.chunked import _TARGET_BLOCK_BYTES, open_chunked
from pushbroom.sensor import Sensor
from pushbroom.simulation._chunking import chunk_sizes
from pushbroom.simulation._engine import fourier as fr
from pushbroom.simulation._engine.lattice import (
    LatticeBlock,
    _check_boundary,
    _check_value_range,
)
from pushbroom.simulation._engine.resources import Resources, bound, current, workers
from pushbroom.simulation._engine.sampling import czt

if TYPE_CHECKING:
    import dask.array as da

    from pushbroom.simulation._engine.plan import Plan

__all__ = ["band_spectrum", "guarded", "guarded_sizes"]

#: Largest default row block (guard on), bytes of input.
_MAX_BLOCK_BYTES = 256 << 20


# ---------------------------------------------------------------------------
# Exact band-limited transforms of row blocks (numpy; each runs in one task)


def _band_weights(ky, kx, frame, boundary):
    """The weights of the half-plane series (`pushbroom.simulation._engine.fourier` contract) on a box."""
    H, W = frame
    if boundary == "periodic":
        return fr._periodic_weights(ky, kx, H, W) / (H * W)
    return np.broadcast_to(fr.reflect_weights(kx, H, W)[None, :], (len(ky), len(kx)))


def _forward_rows(block, *, row0, frame, boundary, box):
    """One row block's exact share of the frame's DFT on `box` (unweighted).

    ``D[ky, kx] = sum over the block's rows y (and, for "reflect", their
    mirror rows 2H-1-y) and over all columns x of the period of
    f[y, x] exp(-2 pi i (kx x / Px + ky y / Py))``. Summed over the row
    blocks this is the DFT of the whole period restricted to `box`.
    """
    import scipy.fft as sfft

    H, W = frame
    Py, Px = fr.period_shape_for(frame, boundary)
    block = np.asarray(block)
    if not np.isfinite(block).all():
        bad = np.argwhere(~np.isfinite(block))[0]
        raise ValueError(
            f"image must be finite, got {float(block[tuple(bad)])!r} at row {row0 + int(bad[0])}, column {int(bad[1])}")
    _check_value_range(block, (Py, Px), where=f" in rows {row0}..{row0 + block.shape[0] - 1}")
    rdtype = np.float32 if block.dtype == np.float32 else np.float64
    cdtype = fr._complex_dtype(rdtype)
    block = block.astype(rdtype, copy=False)
    kx = box.kx0 + np.arange(box.nx)
    R = block.shape[0]
    # pass 1 in row batches (bounded temporaries): keep the box's columns
    spec = np.empty((R, box.nx), cdtype)
    step = max(1, current().batch_elements // max(1, W))
    for a in range(0, R, step):
        rows = block[a:a + step]
        if boundary == "periodic":
            spec[a:a + step] = sfft.rfft(rows, axis=1, workers=workers())[:, box.kx0:box.kx0 + box.nx]
        else:
            spec[a:a + step] = sfft.dct(rows, type=2, axis=1, workers=workers())[:, box.kx0:box.kx0 + box.nx]
    if boundary == "periodic":
        return czt(spec, axis=0, k0=row0, t0=box.ky0, step=1.0, period=-float(Py), n_out=box.ny)
    # "reflect": along x the mirror extension's DFT is exp(i pi kx / 2W) times
    # the DCT-II, which is real; along y the block's rows y and their mirror
    # rows 2H-1-y give D(k) + exp(2 pi i k / Py) D(-k) with D the block's
    # partial DFT of that real data, so D(-k) = conj D(k): only k >= 0 is
    # transformed, and only k >= 0 is returned (see `_full_box`).
    K = box.ny // 2  # the box is ky = -K .. K
    d = czt(spec, axis=0, k0=row0, t0=0.0, step=1.0, period=-float(Py), n_out=K + 1)
    del spec
    ph = fr._cis(np.arange(K + 1) / float(Py), cdtype)
    phx = fr._cis(kx / (2.0 * Px), cdtype)[None, :]
    step = max(1, current().batch_elements // max(1, box.nx))
    for a in range(0, K + 1, step):
        blk = d[a:a + step]
        blk += ph[a:a + step, None] * np.conj(blk)
        blk *= phx
    return d


def _full_box(half, *, box, period):
    """"reflect": the box ky = -K .. K from its half ky = 0 .. K.

    The half-sample-symmetric extension g(2H-1-y) = g(y) has
    ``G(-k) = exp(-2 pi i k / Py) G(k)``.
    """
    Py = period[0]
    K = box.ny // 2
    out = np.empty((box.ny, box.nx), half.dtype)
    out[K:] = half
    ph = fr._cis(-np.arange(1, K + 1) / float(Py), half.dtype)
    out[:K] = (ph[:, None] * half[1:])[::-1]
    return out


def _rows_of_series(coeffs, *, box, row0, nrows, frame, boundary):
    """Rows ``row0 .. row0+nrows-1`` of the real series of a weighted half-plane block."""
    import scipy.fft as sfft

    H, W = frame
    Py, Px = fr.period_shape_for(frame, boundary)
    rdtype = fr._real_dtype(coeffs.dtype)
    e = czt(coeffs, axis=0, k0=box.ky0, t0=row0, step=1.0, period=float(Py), n_out=nrows)
    kx = box.kx0 + np.arange(box.nx)
    scale = np.where((kx == 0) | ((Px % 2 == 0) & (kx == Px // 2)), 1.0, 0.5).astype(rdtype)
    e *= scale
    out = np.empty((nrows, W), rdtype)
    step = max(1, current().batch_elements // max(1, Px))
    for a in range(0, nrows, step):
        zx = np.zeros((min(step, nrows - a), Px // 2 + 1), coeffs.dtype)
        zx[:, box.kx0:box.kx0 + box.nx] = e[a:a + step]
        out[a:a + step] = sfft.irfft(zx, n=Px, axis=1, norm="forward", overwrite_x=True,
                                     workers=workers())[:, :W]
    return out


def _weighted_transfer(total, *, box, frame, boundary, pixel_size, sensor, guard):
    """Weights of the series and H(w) applied to a summed band block (a new array)."""
    ky = box.ky0 + np.arange(box.ny)
    kx = box.kx0 + np.arange(box.nx)
    period = fr.period_shape_for(frame, boundary)
    full = _full_box(total, box=box, period=period) if boundary == "reflect" else np.array(total)
    full *= _band_weights(ky, kx, frame, boundary).astype(full.real.dtype)
    spec = fr.HalfSpectrum(full, box.ky0, box.kx0, period, float(pixel_size))
    if sensor is not None:
        # H(w) (`apply_transfer` shares its row blocks among the cores; nothing
        # else of the graph can run while this block is pending)
        fr.apply_transfer(spec, sensor, guard=guard)
    return spec.coeffs


def band_spectrum(image: npt.ArrayLike, *, box: fr.IndexBox, boundary: str = "periodic", pixel_size: float = 1.0,
                  sensor: Sensor | None = None, guard: bool = True, resources: Resources | None = None) -> da.Array:
    """Out-of-core, exact: the weighted half-plane series of an image on an index box.

    The same coefficients as ``pushbroom.simulation._engine.fourier.half_spectrum(image,
    boundary=boundary, box=box)``, computed from row blocks of `image`
    (pass 1: a real FFT, or for "reflect" a DCT-II, along x, keeping the box's
    columns; pass 2: each block's chirp-z transform along y at the box's
    rows, summed over the blocks by a tree reduction). Memory is one row
    block plus a few box-sized partial sums; no tiling approximation.

    Parameters
    ----------
    image : (H, W) dask array or ndarray
        One band, float32 (complex64 coefficients) or float64.
    boundary : {"periodic", "reflect"}
        As in `pushbroom.simulate`.
    box : pushbroom.simulation._engine.fourier.IndexBox
        Rows ``ky0 .. ky0+ny-1`` (for "reflect" symmetric about 0), columns
        ``kx0 .. kx0+nx-1`` with ``kx0 >= 0``; clipped to the full half plane.
    pixel_size : float
        ``p``, length unit per pixel (sets the frequencies ``k / (P p)``).
    sensor : Sensor, optional
        If given, the coefficients are multiplied by its transfer function
        H(w) of eqs. (18)-(19) (`pushbroom.theory.transfer`).
    guard : bool, default True
        With `sensor`: include the guard filter of eq. (13).
    resources : pushbroom.simulation._engine.resources.Resources, optional
        Thread count and block sizes of the tasks (default: the caller's current ones).

    Returns
    -------
    dask.array.Array
        (ny, nx) complex, one chunk: the coefficients ``S`` of the
        `pushbroom.simulation._engine.fourier` contract (weights and ``1/(Py Px)`` included).

    Raises
    ------
    ValueError
        If `boundary` is unknown, the image is not 2-D, or (for "reflect")
        the box is not symmetric in ky. A non-finite pixel raises at compute
        time, naming its row and column.

    Notes
    -----
    The DFT of a block of rows ``y0 .. y0+R-1`` at ``ky`` is
    ``sum_j g_j exp(-2 pi i ky (y0 + j) / Py)``, a chirp-z transform of
    length ``R + ny - 1``; the blocks' shares add up to the DFT of the whole
    frame exactly. For "reflect" the mirror rows add ``exp(2 pi i ky / Py)``
    times the share at ``-ky``.

    Examples
    --------
    >>> img = np.random.default_rng(0).normal(size=(16, 12))
    >>> box = fr.IndexBox(-3, 7, 0, 4)
    >>> s = band_spectrum(img, box=box).compute()
    >>> bool(np.allclose(s, fr.half_spectrum(img, box=box).coeffs))
    True
    """
    import dask
    import dask.array as da

    _check_boundary(boundary)
    img = open_chunked(image)
    if img.ndim != 2:
        raise ValueError(f"image must be (H, W) for band_spectrum, got shape {img.shape}")
    frame = tuple(int(n) for n in img.shape)
    box = box.intersect(fr.full_box(frame, boundary))
    if boundary == "reflect" and box.ky0 != -(box.ny - 1) // 2:
        raise ValueError(f"box must be symmetric in ky for boundary='reflect', got ky0={box.ky0}, ny={box.ny}")
    if img.chunks[1] != (frame[1],):
        img = img.rechunk({1: -1})
    if not np.issubdtype(img.dtype, np.floating):
        img = img.astype(np.float64)
    cdtype = fr._complex_dtype(img.dtype)
    resources = current() if resources is None else resources
    parts = []
    row0 = 0
    for blk, nrows in zip(img.to_delayed()[:, 0], img.chunks[0]):
        part = dask.delayed(bound(_forward_rows, resources), pure=True)(blk, row0=row0, frame=frame,
                                                                          boundary=boundary, box=box)
        rows = box.ny if boundary == "periodic" else box.ny // 2 + 1  # "reflect": ky >= 0
        parts.append(da.from_delayed(part, (rows, box.nx), dtype=cdtype))
        row0 += nrows
    # pairwise tree: at most three box-sized sums alive per reduction step
    total = da.stack(parts).sum(axis=0, split_every=2, dtype=cdtype)
    return total.map_blocks(_weighted_transfer, box=box, frame=frame, boundary=boundary,
                            pixel_size=pixel_size, sensor=sensor, guard=guard, dtype=cdtype,
                            chunks=((box.ny,), (box.nx,)))


def _charge_task(coeffs, *, box, period, pixel_size, origin, r1, r2, lines, detectors):
    spec = fr.HalfSpectrum(coeffs, box.ky0, box.kx0, period, pixel_size)
    return fr.sample_series(spec, origin=origin, r1=r1, r2=r2, lines=lines, detectors=detectors)


def guarded_sizes(chunks: tuple[int, int] | None, *, box: fr.IndexBox, frame: tuple[int, int], rdtype: np.dtype,
                  blk: LatticeBlock) -> tuple[list[int], list[int]]:
    """The guard-on graph's blocks: heights of the input's row blocks and of the charge's line blocks."""
    H, W = frame
    if chunks:
        rows = chunks[0]
    else:
        # each block's chirp-z costs ~(rows + ny) per column: blocks of
        # about ny rows keep the y pass within 2x of one FFT, capped by memory
        rows = min(box.ny, _MAX_BLOCK_BYTES // (W * rdtype.itemsize))
        rows = max(rows, 16, _TARGET_BLOCK_BYTES // (W * rdtype.itemsize))
        rows = -(-H // -(-H // rows))  # the same number of blocks, balanced
    row_sizes = chunk_sizes(H, min(rows, H))
    # the chirp-z over ky costs ~(ny + lines) per chunk: few, large chunks
    # of lines (their temporaries are ~16 bytes per sample)
    n_line_chunks = max(1, -(-blk.lines * blk.detectors * 16 // _MAX_BLOCK_BYTES))
    return row_sizes, chunk_sizes(blk.lines, -(-blk.lines // n_line_chunks))


def guarded(band: da.Array, *, plan: Plan, sensor: Sensor, p: float, blk: LatticeBlock, frame: tuple[int, int],
            boundary: str, rdtype: np.dtype, box: fr.IndexBox, chunks: tuple[int, int] | None = None,
            restored: bool = True) -> tuple[da.Array, da.Array | None]:
    """Exact charge and restored image of the spectrum inside the guard cell (dask; image None without `restored`).

    The plan's route ``"chunked-box"``; every task runs with the plan's resources.
    """
    import dask
    import dask.array as da

    H, W = frame
    resources = plan.resources
    row_sizes, line_sizes = guarded_sizes(chunks, box=box, frame=frame, rdtype=rdtype, blk=blk)
    r1, r2 = sensor.lattice_vectors
    period = fr.period_shape_for(frame, boundary)
    band = band.rechunk((tuple(row_sizes), (W,)))
    z = band_spectrum(band, box=box, boundary=boundary, pixel_size=p, sensor=sensor, guard=True,
                      resources=resources)
    zd = z.to_delayed().ravel()[0]
    qs, n0 = [], 0
    for nl in line_sizes:
        task = dask.delayed(bound(_charge_task, resources), pure=True)(
            zd, box=box, period=period, pixel_size=p, origin=blk.origin + n0 * r2,
            r1=r1, r2=r2, lines=nl, detectors=blk.detectors)
        qs.append(da.from_delayed(task, (nl, blk.detectors), dtype=rdtype))
        n0 += nl
    if not restored:
        return da.concatenate(qs, axis=0), None
    rs, y0 = [], 0
    for nr in row_sizes:
        task = dask.delayed(bound(_rows_of_series, resources), pure=True)(
            zd, box=box, row0=y0, nrows=nr, frame=frame, boundary=boundary)
        rs.append(da.from_delayed(task, (nr, W), dtype=rdtype))
        y0 += nr
    return da.concatenate(qs, axis=0), da.concatenate(rs, axis=0)
