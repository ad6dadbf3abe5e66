"""Whole scenes beyond memory: the simulator on dask arrays and chunked stores.

The in-memory simulator (`pushbroom.simulate`) holds the whole image and its
spectrum. This module computes the same charge and restored images from a
dask array, a zarr store or a tiled GeoTIFF, lazily, chunk by chunk, on any
dask scheduler (threads, processes or a ``dask.distributed`` cluster).

Guard filter on (exact)
    Only the spectrum inside the guard cell reaches the output (eq. (13),
    (14)), and the cell is a small part of the input's band when the input is
    finer than the sensor. Pass 1 transforms each block of rows along x and
    keeps only the columns ``kx`` of the cell's bounding box; pass 2 sums, over
    the row blocks, each block's exact partial DFT along y at the rows ``ky``
    of that box (a chirp-z transform of the block). The result is the exact
    DFT of the whole frame restricted to the box, a block far smaller than the
    full spectrum; no tiling approximation is made. The charge samples that
    block at the lattice points, line block by line block, and the restored
    image is its inverse transform, row block by row block.

Guard filter off (tiled)
    The kernel (aperture times smear) has compact support, so each block of
    the charge is computed from its own window of input: the block's extent
    plus the kernel's reach plus a margin. The in-memory simulator reads the
    whole frame as one period of a band-limited scene; the tiled path reads
    each window as its own band-limited periodic scene, so the sinc
    interpolant between pixels differs from the whole frame's by the tails
    of the pixels outside the window. The restored image (the aliased one)
    is the exact in-cell part (as with the guard filter) plus the aliased
    part computed by tiles in the same way. `docs/scale.md` has the measured
    error against the margin; `GUARD_OFF_TOLERANCE` the documented bound.

Both paths read the boundary's extension ("periodic" wrap, "reflect"
mirror) virtually, by index arithmetic on the stored blocks.
"""

from __future__ import annotations

import math
import os
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType

import numpy as np

from . import _fourier as fr
from . import theory
from ._lattice import (
    SimulationResult,
    _check_block_fits,
    _check_count,
    _check_fine_enough,
    _check_flag,
    _check_origin,
    _check_pixel_size,
    _check_sensor,
    _extent,
    default_block,
)
from .sensor import Sensor

__all__ = [
    "BOUNDARIES",
    "DEFAULT_MARGIN",
    "GUARD_OFF_TOLERANCE",
    "ChunkedSimulation",
    "band_spectrum",
    "compute",
    "linear_values",
    "open_chunked",
    "simulate_chunked",
]

#: Boundary conventions, as in `pushbroom.simulate`: ``"periodic"`` reads the
#: frame as one period of the scene; ``"reflect"`` reads its
#: half-sample-symmetric extension (period 2H x 2W, continuous at the borders).
BOUNDARIES = ("periodic", "reflect")

#: Default margin (input pixels, beyond the kernel's own reach) of the tiles
#: of the guard-off path; see `GUARD_OFF_TOLERANCE` and docs/scale.md.
DEFAULT_MARGIN = 64

#: The documented accuracy of the guard-off (tiled) path at `DEFAULT_MARGIN`:
#: relative RMS difference from the in-memory simulator (restored image:
#: about its mean) on white noise, the worst case (a flat spectrum up to the
#: input's Nyquist frequency), for photosites of at least 1.5 input pixels
#: (a, b >= 1.5 p), scan angles 30 to 120 deg and rotated arrays (measured:
#: charge 1e-4 to 7e-3, restored 0.07 to 0.12; docs/scale.md). Smaller
#: photosites smooth the input's Nyquist band less and need a wider margin
#: (a = b = 1 p: charge 2e-2 at margin 64). Scenes whose spectrum falls like
#: natural images (power ~ 1/w^2) do about 10x better for the charge and 3x
#: better for the restored image.
GUARD_OFF_TOLERANCE = MappingProxyType({"charge": 1e-2, "restored": 0.15})

#: Elements of the temporaries of one batch of rows inside a task (FFT
#: buffers of pass 1 and of the inverse along x): keeps them near 32 MB.
_BATCH_ELEMENTS = 1 << 22

#: Largest default row block (guard on), bytes of input.
_MAX_BLOCK_BYTES = 256 << 20

#: Smallest default row block (guard on), and the size the row blocks of a
#: tiled TIFF are grouped to, bytes of input.
_TARGET_BLOCK_BYTES = 32 << 20


# ---------------------------------------------------------------------------
# Reading chunked inputs


class _RasterWindowReader:
    """Array-like view of a raster file that reads windows on demand (picklable).

    `dask.array.from_array` slices it chunk by chunk; each slice opens the
    file, reads the window of every band and closes it, so the object can be
    sent to worker processes.
    """

    def __init__(self, path: str):
        self.path = str(path)
        with self._open() as ds:
            self.count = ds.count
            self.height, self.width = ds.height, ds.width
            self.dtype = np.dtype(ds.dtypes[0])
            self.block_shape = ds.block_shapes[0]
        self.shape = (self.height, self.width) if self.count == 1 else (self.height, self.width, self.count)
        self.ndim = len(self.shape)

    def _open(self):
        import warnings

        import rasterio
        from rasterio.errors import NotGeoreferencedWarning

        # only pixel values are read: a plain (not georeferenced) tiled TIFF is fine
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", NotGeoreferencedWarning)
            return rasterio.open(self.path)

    def __getitem__(self, key):
        from rasterio.windows import Window

        key = key if isinstance(key, tuple) else (key,)
        key = key + (slice(None),) * (self.ndim - len(key))
        rows = range(self.height)[key[0]]
        cols = range(self.width)[key[1]]
        if len(rows) == 0 or len(cols) == 0 or rows.step != 1 or cols.step != 1:
            # dask asks for empty or strided slices only for metadata
            full = np.zeros((len(rows), len(cols)) + ((self.count,) if self.ndim == 3 else ()), self.dtype)
            return full[(slice(None), slice(None)) + tuple(key[2:])]
        win = Window(cols.start, rows.start, len(cols), len(rows))
        with self._open() as ds:
            data = ds.read(window=win)  # (bands, rows, cols)
        data = data[0] if self.ndim == 2 else np.moveaxis(data, 0, -1)
        return data[(slice(None), slice(None)) + tuple(key[2:])]


def _is_zarr(path: Path) -> bool:
    return path.suffix.lower() == ".zarr" or (path.is_dir() and any(
        (path / name).exists() for name in ("zarr.json", ".zarray", ".zgroup")))


def open_chunked(source, *, chunks=None):
    """A dask array over an image held anywhere: in memory, in a chunked store or a file.

    Parameters
    ----------
    source : dask array, ndarray, str or Path
        A (H, W) or (H, W, bands) array; or the path of a zarr array
        (``*.zarr`` or a folder with zarr metadata; a group with exactly one
        array is opened at that array), a tiled (Geo)TIFF read window by
        window with rasterio, or an ``.npy`` file (memory-mapped).
    chunks : int, tuple or str, optional
        Chunks of the returned array (as in `dask.array.rechunk`); by default
        those of the store (zarr, TIFF tiles grouped to about 32 MB) or
        dask's ``"auto"``.

    Returns
    -------
    dask.array.Array
        (H, W) or (H, W, bands), the stored dtype.

    Raises
    ------
    ValueError
        If the path does not exist, its kind is not known, a zarr group does
        not hold exactly one array, or the array is not 2-D or 3-D.

    Examples
    --------
    >>> a = open_chunked(np.zeros((4, 6)), chunks=2)
    >>> a.shape, a.chunks[0]
    ((4, 6), (2, 2))
    """
    import dask.array as da

    if isinstance(source, da.Array):
        arr = source
    elif isinstance(source, np.ndarray):
        arr = da.from_array(source, chunks="auto" if chunks is None else chunks)
    elif isinstance(source, (str, os.PathLike)):
        path = Path(source)
        if not path.exists():
            raise ValueError(f"source {str(path)!r} does not exist")
        suffix = path.suffix.lower()
        if _is_zarr(path):
            import zarr

            node = zarr.open(str(path), mode="r")
            if isinstance(node, zarr.Group):
                names = [name for name, _ in node.arrays()]
                if len(names) != 1:
                    raise ValueError(
                        f"source {str(path)!r} is a zarr group with {len(names)} arrays "
                        f"({', '.join(names) or 'none'}); give the path of one array")
                node = node[names[0]]
            arr = da.from_zarr(node)
        elif suffix in (".tif", ".tiff"):
            from dask.base import tokenize

            reader = _RasterWindowReader(path)
            bh, bw = reader.block_shape
            per_row_block = max(1, _TARGET_BLOCK_BYTES // max(1, bh * reader.width * reader.dtype.itemsize))
            default = (min(reader.height, bh * per_row_block), reader.width) + ((reader.count,) if reader.ndim == 3 else ())
            st = path.stat()
            token = f"{path.resolve()}-{st.st_size}-{st.st_mtime_ns}"
            arr = da.from_array(reader, chunks=default, asarray=True, fancy=False,
                                name=f"raster-{path.name}-{tokenize(token)}")
        elif suffix == ".npy":
            arr = da.from_array(np.load(path, mmap_mode="r"), chunks="auto")
        else:
            raise ValueError(
                f"source {str(path)!r}: unknown kind (expected a zarr store, a .tif/.tiff or a .npy file)")
    else:
        raise ValueError(f"source must be a dask array, an ndarray or a path, got {type(source).__name__}")
    if arr.ndim not in (2, 3):
        raise ValueError(f"source must be (H, W) or (H, W, bands), got shape {arr.shape}")
    if chunks is not None and not isinstance(source, np.ndarray):
        arr = arr.rechunk(chunks)
    return arr


def linear_values(arr, *, linear: bool = False):
    """Stored samples to linear radiance, lazily, by the policy of `pushbroom.io.read_image`.

    Parameters
    ----------
    arr : dask array
        As `open_chunked` returns it.
    linear : bool, default False
        The stored values are linear already: integers are only scaled.

    Returns
    -------
    (dask array, str)
        The values (float32 for 8/16-bit integers and floats up to 32 bits,
        float64 otherwise) and the encoding they were read with
        (``"srgb"`` or ``"linear"``).

    Notes
    -----
    8-bit unsigned integers are sRGB-encoded (IEC 61966-2-1, decoded through
    a lookup table) unless `linear`; other integers are linear, scaled by the
    largest value of their type; floats are kept. File hints (PNG chunks, TIFF
    descriptions) are not read here.

    Examples
    --------
    >>> import dask.array as da
    >>> v, enc = linear_values(da.from_array(np.array([[0, 255]], np.uint8)))
    >>> enc, v.dtype, v.compute().tolist()
    ('srgb', dtype('float32'), [[0.0, 1.0]])
    """
    from .colour import srgb_to_linear

    dt = np.dtype(arr.dtype)
    if dt.kind == "u" and dt.itemsize == 1 and not linear:
        lut = srgb_to_linear(np.arange(256, dtype=np.float64) / 255.0).astype(np.float32)
        return arr.map_blocks(lambda b: lut[b], dtype=np.float32), "srgb"
    if dt.kind in "ui":
        top = float(np.iinfo(dt).max)
        out = np.float32 if dt.itemsize <= 2 else np.float64
        return (arr.astype(out) / out(top)).astype(out), "linear"
    if dt.kind == "f" and dt.itemsize < 4:
        return arr.astype(np.float32), "linear"
    return arr, "linear"


# ---------------------------------------------------------------------------
# Exact band-limited transforms of row blocks (numpy; each runs in one task)


def _band_weights(ky, kx, frame, boundary):
    """The weights of the half-plane series (`pushbroom._fourier` contract) on a box."""
    H, W = frame
    if boundary == "periodic":
        return fr._periodic_weights(ky, kx, H, W) / (H * W)
    w = np.where(np.asarray(kx) > 0, 2.0, 1.0)[None, :] / (4.0 * H * W)
    return np.broadcast_to(w, (len(ky), len(kx)))


def _czt(x, *, j0, n0, q, n_out):
    """Affine DFT along axis 0: ``out[n] = sum_j x[j] exp(2 pi i q (j0 + j)(n0 + n))``.

    Bluestein's chirp-z (``j n = (j^2 + n^2 - (n - j)^2) / 2``) with FFTs of
    length ``next_fast_len(J + n_out - 1)`` on batches of columns, so its
    memory stays near `_BATCH_ELEMENTS` whatever the period (unlike folding
    onto a whole period, which for a long frame costs a period-long buffer
    per column). Phases are reduced modulo one cycle in float64.
    """
    import scipy.fft as sfft

    x = np.asarray(x)
    cdtype = x.dtype
    J, cols = x.shape
    j = np.arange(J, dtype=np.float64)
    n = np.arange(n_out, dtype=np.float64)
    pre = fr._cis(q * (n0 * j + 0.5 * j * j), cdtype)
    post = fr._cis(q * (j0 * n0 + j0 * n + 0.5 * n * n), cdtype)
    L = sfft.next_fast_len(J + n_out - 1)
    m = np.concatenate([np.arange(n_out), np.arange(-(J - 1), 0)]).astype(np.float64)
    b = np.zeros(L, dtype=cdtype)
    b[:n_out] = fr._cis(-0.5 * q * m[:n_out] ** 2, cdtype)
    if J > 1:
        b[L - (J - 1):] = fr._cis(-0.5 * q * m[n_out:] ** 2, cdtype)
    B = sfft.fft(b, workers=fr.WORKERS)[:, None]
    out = np.empty((n_out, cols), dtype=cdtype)
    step = max(1, _BATCH_ELEMENTS // L)
    for c0 in range(0, cols, step):
        c1 = min(cols, c0 + step)
        buf = np.zeros((L, c1 - c0), dtype=cdtype)
        np.multiply(x[:, c0:c1], pre[:, None], out=buf[:J])
        buf = sfft.fft(buf, axis=0, overwrite_x=True, workers=fr.WORKERS)
        buf *= B
        buf = sfft.ifft(buf, axis=0, overwrite_x=True, workers=fr.WORKERS)
        np.multiply(buf[:n_out], post[:, None], out=out[:, c0:c1])
    return out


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
    rdtype = np.float32 if block.dtype == np.float32 else np.float64
    cdtype = fr._complex_dtype(rdtype)
    block = block.astype(rdtype, copy=False)
    kx = box.kx0 + np.arange(box.nx)
    R = block.shape[0]
    # pass 1 in row batches (bounded temporaries): keep the box's columns
    spec = np.empty((R, box.nx), cdtype)
    step = max(1, _BATCH_ELEMENTS // max(1, W))
    for a in range(0, R, step):
        rows = block[a:a + step]
        if boundary == "periodic":
            spec[a:a + step] = sfft.rfft(rows, axis=1, workers=fr.WORKERS)[:, box.kx0:box.kx0 + box.nx]
        else:
            spec[a:a + step] = sfft.dct(rows, type=2, axis=1, workers=fr.WORKERS)[:, box.kx0:box.kx0 + box.nx]
    if boundary == "periodic":
        return _czt(spec, j0=row0, n0=box.ky0, q=-1.0 / Py, n_out=box.ny)
    # "reflect": along x the mirror extension's DFT is exp(i pi kx / 2W) times
    # the DCT-II, which is real; along y the block's rows y and their mirror
    # rows 2H-1-y give D(k) + exp(2 pi i k / Py) D(-k) with D the block's
    # partial DFT of that real data, so D(-k) = conj D(k): only k >= 0 is
    # transformed, and only k >= 0 is returned (see `_full_box`).
    K = box.ny // 2  # the box is ky = -K .. K
    d = _czt(spec, j0=row0, n0=0, q=-1.0 / Py, n_out=K + 1)
    del spec
    ph = fr._cis(np.arange(K + 1) / float(Py), cdtype)
    phx = fr._cis(kx / (2.0 * Px), cdtype)[None, :]
    step = max(1, _BATCH_ELEMENTS // max(1, box.nx))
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
    e = _czt(coeffs, j0=box.ky0, n0=row0, q=1.0 / Py, n_out=nrows)
    kx = box.kx0 + np.arange(box.nx)
    scale = np.where((kx == 0) | ((Px % 2 == 0) & (kx == Px // 2)), 1.0, 0.5).astype(rdtype)
    e *= scale
    out = np.empty((nrows, W), rdtype)
    step = max(1, _BATCH_ELEMENTS // max(1, Px))
    for a in range(0, nrows, step):
        zx = np.zeros((min(step, nrows - a), Px // 2 + 1), coeffs.dtype)
        zx[:, box.kx0:box.kx0 + box.nx] = e[a:a + step]
        out[a:a + step] = sfft.irfft(zx, n=Px, axis=1, norm="forward", overwrite_x=True,
                                     workers=fr.WORKERS)[:, :W]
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
        # H(w) row group by row group on all cores (numpy releases the GIL;
        # nothing else of the graph can run while this block is pending)
        from concurrent.futures import ThreadPoolExecutor

        S = spec.coeffs
        n = max(1, min(os.cpu_count() or 1, S.shape[0] // 64))
        edges = np.linspace(0, S.shape[0], n + 1).astype(int)
        views = [fr.HalfSpectrum(S[a:b], box.ky0 + int(a), box.kx0, spec.period_shape, spec.pixel_size)
                 for a, b in zip(edges[:-1], edges[1:]) if b > a]
        with ThreadPoolExecutor(max_workers=n) as pool:
            list(pool.map(lambda v: fr.apply_transfer(v, sensor, guard=guard), views))
    return spec.coeffs


def band_spectrum(image, *, box, boundary="periodic", pixel_size=1.0, sensor=None, guard=True):
    """Out-of-core, exact: the weighted half-plane series of an image on an index box.

    The same coefficients as ``pushbroom._fourier.half_spectrum(image,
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
    box : pushbroom._fourier.IndexBox
        Rows ``ky0 .. ky0+ny-1`` (for "reflect" symmetric about 0), columns
        ``kx0 .. kx0+nx-1`` with ``kx0 >= 0``; clipped to the full half plane.
    pixel_size : float
        ``p``, length unit per pixel (sets the frequencies ``k / (P p)``).
    sensor : Sensor, optional
        If given, the coefficients are multiplied by its transfer function
        H(w) of eqs. (18)-(19) (`pushbroom.theory.transfer`).
    guard : bool, default True
        With `sensor`: include the guard filter of eq. (13).

    Returns
    -------
    dask.array.Array
        (ny, nx) complex, one chunk: the coefficients ``S`` of the
        `pushbroom._fourier` contract (weights and ``1/(Py Px)`` included).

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
    parts = []
    row0 = 0
    for blk, nrows in zip(img.to_delayed()[:, 0], img.chunks[0]):
        part = dask.delayed(_forward_rows, pure=True)(blk, row0=row0, frame=frame, boundary=boundary, box=box)
        rows = box.ny if boundary == "periodic" else box.ny // 2 + 1  # "reflect": ky >= 0
        parts.append(da.from_delayed(part, (rows, box.nx), dtype=cdtype))
        row0 += nrows
    # pairwise tree: at most three box-sized sums alive per reduction step
    total = da.stack(parts).sum(axis=0, split_every=2, dtype=cdtype)
    return total.map_blocks(_weighted_transfer, box=box, frame=frame, boundary=boundary,
                            pixel_size=pixel_size, sensor=sensor, guard=guard, dtype=cdtype,
                            chunks=((box.ny,), (box.nx,)))


def _check_boundary(boundary):
    if boundary not in BOUNDARIES:
        raise ValueError(f"boundary must be one of {', '.join(map(repr, BOUNDARIES))}, got {boundary!r}")


# ---------------------------------------------------------------------------
# Tasks of the simulation graph (numpy in, numpy out)


def _charge_task(coeffs, *, box, period, pixel_size, origin, r1, r2, lines, detectors):
    spec = fr.HalfSpectrum(coeffs, box.ky0, box.kx0, period, pixel_size)
    return fr.sample_series(spec, origin=origin, r1=r1, r2=r2, lines=lines, detectors=detectors)


def _positions_task(*, origin, r1, r2, n_start, lines, detectors):
    """Lines ``n_start ..`` of ``r0 + m r1 + n r2`` (same arithmetic as in memory)."""
    m = np.arange(detectors)[None, :, None]
    n = (n_start + np.arange(lines))[:, None, None]
    return np.asarray(origin, float) + m * np.asarray(r1, float) + n * np.asarray(r2, float)


def _tile_spectrum(tile, sensor, pixel_size, *, aliased_only):
    tile = np.asarray(tile)
    if not np.isfinite(tile).all():
        raise ValueError("image must be finite, got NaN/Inf pixel(s) in a tile")
    rdtype = np.float32 if tile.dtype == np.float32 else np.float64
    spec = fr.half_spectrum(np.ascontiguousarray(tile, dtype=rdtype), boundary="periodic", pixel_size=pixel_size)
    fr.apply_transfer(spec, sensor, guard=False)
    if aliased_only:
        # keep the aliased part only: the components inside the guard cell
        # come exactly from the whole frame's band (the guarded path)
        wy, wx = spec.frequencies()
        spec.coeffs[theory.in_guard_cell(sensor, wx[None, :], wy[:, None])] = 0
    return spec


def _tile_charge(tile, *, sensor, pixel_size, origin, lines, detectors):
    """Guard off: the charge of a block of lattice points from its own tile (one period)."""
    spec = _tile_spectrum(tile, sensor, pixel_size, aliased_only=False)
    r1, r2 = sensor.lattice_vectors
    return fr.sample_series(spec, origin=origin, r1=r1, r2=r2, lines=lines, detectors=detectors)


def _tile_restored(tile, *, sensor, pixel_size, origin, crop):
    """Guard off: the aliased part of the restored image of a tile, cropped to its interior."""
    spec = _tile_spectrum(tile, sensor, pixel_size, aliased_only=True)
    out = fr.folded_grid_series(spec, sensor, origin=origin, out_shape=np.asarray(tile).shape)
    (y0, y1), (x0, x1) = crop
    return np.ascontiguousarray(out[y0:y1, x0:x1])


# ---------------------------------------------------------------------------
# Virtual reads beyond the frame (the boundary's extension, never stored)


def _source_index(idx, n, boundary):
    """Frame index that the (possibly outside) index `idx` reads, per `boundary`."""
    if boundary == "periodic":
        return np.mod(idx, n)
    k = np.mod(idx, 2 * n)  # half-sample-symmetric extension, period 2n
    return np.where(k < n, k, 2 * n - 1 - k)


def _runs(src):
    """Split an index array into maximal runs of step +1 or -1: (start, stop, step)."""
    runs = []
    i = 0
    while i < len(src):
        j = i + 1
        step = int(src[j] - src[i]) if j < len(src) else 1
        if step not in (1, -1):
            step = 1
        else:
            while j < len(src) and src[j] - src[j - 1] == step:
                j += 1
        runs.append((int(src[i]), int(src[j - 1]) + step, step, j - i))
        i = j
    return runs


def _read_window(img, rows, cols, boundary):
    """``img`` at frame rows ``rows[0] .. rows[1]-1`` and columns likewise, beyond the frame too.

    Outside the frame the boundary's extension is read (wrap for
    "periodic", mirror for "reflect") by slicing the stored array; nothing
    is padded in storage.
    """
    import dask.array as da

    H, W = img.shape[:2]
    parts = []
    for axis, (lo, hi), n in ((0, rows, H), (1, cols, W)):
        src = _source_index(np.arange(lo, hi), n, boundary)
        parts.append(_runs(src))
    row_blocks = []
    for r0, r1, rs, _ in parts[0]:
        rsl = slice(r0, r1 if r1 >= 0 else None, rs)
        pieces = []
        for c0, c1, cs, _ in parts[1]:
            csl = slice(c0, c1 if c1 >= 0 else None, cs)
            pieces.append(img[rsl, csl])
        row_blocks.append(pieces[0] if len(pieces) == 1 else da.concatenate(pieces, axis=1))
    return row_blocks[0] if len(row_blocks) == 1 else da.concatenate(row_blocks, axis=0)


def _kernel_reach(sensor, pixel_size):
    """Pixels from a sample position to the far edge of what it integrates, per axis.

    The photosite (a x b, along i and j) moves over ``v tau`` during the
    integration, ending at the readout position (THEORY.md sec. 2).
    """
    i, j = sensor.array_direction, sensor.cross_direction
    vt = sensor.smear_vector
    half = 0.5 * (sensor.aperture_length * np.abs(i) + sensor.aperture_width * np.abs(j))
    return np.ceil((half + np.abs(vt)) / pixel_size).astype(int) + 1


# ---------------------------------------------------------------------------
# The chunked simulator


@dataclass(frozen=True)
class ChunkedSimulation:
    """What `simulate_chunked` returns: the results of `pushbroom.simulate`, lazily.

    Attributes
    ----------
    charge : dask array, (lines, detectors[, bands])
        ``q(r_mn)``, eqs. (4)-(6), chunked by blocks of lines.
    positions : dask array of float64, (lines, detectors, 2)
        ``(x, y)`` of each ``r_mn``, length unit.
    restored : dask array, (H, W[, bands]), or None
        The augmented system's output on the input grid (eq. (14) with the
        guard filter; the aliased image without it).  None with
        ``restored=False`` (charge and positions only).
    sensor : Sensor
    pixel_size : float
        ``p``, length unit per input pixel.
    guard : bool
    boundary : str
    origin : (2,) ndarray of float64
        ``r0``, position of ``r_00``.
    lines, detectors : int
    lattice_vectors : (2, 2) ndarray of float64
        Rows ``r1``, ``r2`` (eq. (1)).
    period_shape : (int, int)
        Period of the scene in pixels.
    margin : int or None
        Guard off: the tiles' margin in pixels beyond the kernel's reach;
        None with the guard filter (exact, no tiles).
    band : pushbroom._fourier.IndexBox or None
        Guard on: the index box of the spectrum that is kept.
    input_shape : tuple of int or None
        ``(H, W[, bands])`` of the input.
    """

    charge: object
    positions: object
    restored: object
    sensor: Sensor
    pixel_size: float
    guard: bool
    boundary: str
    origin: np.ndarray
    lines: int
    detectors: int
    lattice_vectors: np.ndarray
    period_shape: tuple
    margin: int | None
    band: object
    input_shape: tuple | None = None

    def compute(self, *, progress: bool = False, scheduler=None):
        """Compute everything (the shared spectrum once) into a `SimulationResult`.

        Parameters
        ----------
        progress : bool, default False
            Show progress: dask's `ProgressBar` on a local scheduler, or
            `distributed.progress` when a distributed client is active.
        scheduler : str or distributed.Client, optional
            As for `dask.compute` (default: the active client, else threads).

        Returns
        -------
        pushbroom.simulator.SimulationResult
            numpy arrays; the whole charge and restored image must fit in
            memory (use `to_zarr` otherwise).  ``restored`` is None when
            `restored` is.
        """
        arrays = (self.charge, self.positions) + (() if self.restored is None else (self.restored,))
        charge, positions, *rest = compute(*arrays, progress=progress, scheduler=scheduler)
        restored = rest[0] if rest else None
        return SimulationResult(
            charge=charge, positions=positions, restored=restored, sensor=self.sensor,
            pixel_size=self.pixel_size, guard=self.guard, boundary=self.boundary,
            origin=self.origin, lines=self.lines, detectors=self.detectors,
            lattice_vectors=self.lattice_vectors, period_shape=self.period_shape)

    def lazy(self):
        """The same results as a `SimulationResult` whose arrays are dask arrays.

        What `pushbroom.simulate` returns for a dask array or a path: the
        in-memory result type, computed when asked (``dask.compute``).
        """
        return SimulationResult(
            charge=self.charge, positions=self.positions, restored=self.restored, sensor=self.sensor,
            pixel_size=self.pixel_size, guard=self.guard, boundary=self.boundary,
            origin=self.origin, lines=self.lines, detectors=self.detectors,
            lattice_vectors=self.lattice_vectors, period_shape=self.period_shape)

    def to_zarr(self, path, *, overwrite: bool = False, progress: bool = False, scheduler=None) -> Path:
        """Write charge, restored and positions into a zarr group, chunk by chunk.

        The group is written into a temporary folder beside `path` and moved
        into place at the end, so a failed run leaves no partial store. Its
        attributes hold the sensor, lattice, origin, pixel size and modes.
        Without a restored image (``restored=False``) the group has no
        "restored" array (its attribute ``"restored"`` is false).

        Parameters
        ----------
        path : str or Path
            The group's folder (conventionally ``*.zarr``).
        overwrite : bool, default False
            Replace an existing `path`.
        progress, scheduler
            As for `compute`.

        Returns
        -------
        Path

        Raises
        ------
        ValueError
            If `path` exists and `overwrite` is False.
        """
        import dask.array as da
        import zarr

        path = Path(path)
        if path.exists() and not overwrite:
            raise ValueError(f"path {str(path)!r} exists; pass overwrite=True to replace it")
        parent = path.parent if str(path.parent) else Path(".")
        tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", dir=parent))
        try:
            group = zarr.open_group(str(tmp), mode="w")
            group.attrs.update(self.metadata())
            targets, sources = [], []
            for name in ("charge", "restored", "positions"):
                arr = getattr(self, name)
                if arr is None:
                    continue
                chunks = tuple(c[0] for c in arr.chunks)
                z = group.create_array(name, shape=arr.shape, dtype=arr.dtype, chunks=chunks)
                targets.append(z)
                sources.append(arr)
            stored = da.store(sources, targets, lock=False, compute=False)
            compute(stored, progress=progress, scheduler=scheduler)
            if path.exists():
                shutil.rmtree(path)
            os.replace(tmp, path)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        return path

    def metadata(self) -> dict:
        """The run's parameters as plain JSON-able values."""
        from . import __version__

        r1, r2 = self.lattice_vectors
        return {
            "pushbroom_version": __version__,
            "sensor": self.sensor.to_dict(),
            "pixel_size": self.pixel_size,
            "guard": self.guard,
            "boundary": self.boundary,
            "origin": [float(v) for v in self.origin],
            "lines": self.lines,
            "detectors": self.detectors,
            "lattice_vectors": [[float(v) for v in r1], [float(v) for v in r2]],
            "period_shape": list(self.period_shape),
            "margin": self.margin,
            "input_shape": list(self.input_shape if self.input_shape is not None else self.restored.shape),
            "restored": self.restored is not None,
            "units": "lengths in the sensor's unit; pixel (row, col) centred at (col p, row p)",
            "method": "guard on: exact band of the frame's DFT" if self.guard
            else f"guard off: tiles with a margin of {self.margin} px (docs/scale.md)",
        }


def compute(*arrays, progress: bool = False, scheduler=None):
    """`dask.compute` with an optional progress display.

    Parameters
    ----------
    *arrays : dask collections
        Computed together, so shared parts of their graphs (the guard band's
        spectrum) are computed once.
    progress : bool, default False
        On a `dask.distributed` client (passed as `scheduler`, or active) the
        progress is `distributed.progress`; otherwise dask's `ProgressBar`
        (on stdout).
    scheduler : str or distributed.Client, optional
        As for `dask.compute`.

    Returns
    -------
    tuple
        The computed values, one per argument.

    Examples
    --------
    >>> import dask.array as da
    >>> compute(da.ones(3, chunks=1).sum())
    (np.float64(3.0),)
    """
    import dask

    client = None
    try:
        from distributed import Client, default_client

        if isinstance(scheduler, Client):
            client = scheduler
        elif scheduler is None:
            client = default_client()
    except (ImportError, ValueError):
        client = None
    if client is not None:
        futures = client.compute(list(arrays))
        if progress:
            from distributed import progress as dprogress

            dprogress(futures)
        return tuple(client.gather(futures))
    if progress:
        from dask.diagnostics import ProgressBar

        with ProgressBar():
            return dask.compute(*arrays, scheduler=scheduler)
    return dask.compute(*arrays, scheduler=scheduler)


def _chunk_sizes(n, size):
    """Split ``n`` into chunks of `size` (the last one shorter)."""
    size = max(1, int(size))
    return [min(size, n - k) for k in range(0, n, size)]


def _check_chunks(chunks):
    if chunks is None:
        return None
    if isinstance(chunks, (int, np.integer)) and not isinstance(chunks, bool):
        pair = (int(chunks), int(chunks))
    else:
        try:
            pair = tuple(int(c) for c in chunks)
        except (TypeError, ValueError):
            raise ValueError(f"chunks must be a positive integer or a pair (rows, columns), got {chunks!r}") from None
        if len(pair) != 2 or any(isinstance(c, bool) for c in chunks):
            raise ValueError(f"chunks must be a positive integer or a pair (rows, columns), got {chunks!r}")
    if min(pair) < 1:
        raise ValueError(f"chunks must be positive, got {chunks!r}")
    return pair



def _guarded(band, *, sensor, p, blk, frame, boundary, rdtype, box, row_sizes, line_sizes, restored=True):
    """Exact charge and restored image of the spectrum inside the guard cell (dask; image None without `restored`)."""
    import dask
    import dask.array as da

    H, W = frame
    r1, r2 = sensor.lattice_vectors
    period = fr.period_shape_for(frame, boundary)
    band = band.rechunk((tuple(row_sizes), (W,)))
    z = band_spectrum(band, box=box, boundary=boundary, pixel_size=p, sensor=sensor, guard=True)
    zd = z.to_delayed().ravel()[0]
    qs, n0 = [], 0
    for nl in line_sizes:
        task = dask.delayed(_charge_task, pure=True)(
            zd, box=box, period=period, pixel_size=p, origin=blk.origin + n0 * r2,
            r1=r1, r2=r2, lines=nl, detectors=blk.detectors)
        qs.append(da.from_delayed(task, (nl, blk.detectors), dtype=rdtype))
        n0 += nl
    if not restored:
        return da.concatenate(qs, axis=0), None
    rs, y0 = [], 0
    for nr in row_sizes:
        task = dask.delayed(_rows_of_series, pure=True)(
            zd, box=box, row0=y0, nrows=nr, frame=frame, boundary=boundary)
        rs.append(da.from_delayed(task, (nr, W), dtype=rdtype))
        y0 += nr
    return da.concatenate(qs, axis=0), da.concatenate(rs, axis=0)


def _aliased(band, *, sensor, p, blk, frame, boundary, rdtype, margin, line_sizes, det_sizes, row_sizes, col_sizes,
             restored=True):
    """Guard off, by tiles: the whole charge, and the aliased part of the restored image (None without `restored`)."""
    import dask
    import dask.array as da

    r1, r2 = sensor.lattice_vectors
    reach = _kernel_reach(sensor, p)  # (x, y) pixels
    pad_x, pad_y = int(reach[0]) + margin, int(reach[1]) + margin
    qrows, n0 = [], 0
    for nl in line_sizes:
        qrow, m0 = [], 0
        for nd in det_sizes:
            o = blk.origin + m0 * r1 + n0 * r2
            lo, hi = _extent(r1, r2, nd, nl)
            xlo = int(math.floor((o[0] + lo[0]) / p)) - pad_x
            xhi = int(math.ceil((o[0] + hi[0]) / p)) + pad_x + 1
            ylo = int(math.floor((o[1] + lo[1]) / p)) - pad_y
            yhi = int(math.ceil((o[1] + hi[1]) / p)) + pad_y + 1
            tile = _read_window(band, (ylo, yhi), (xlo, xhi), boundary)
            task = dask.delayed(_tile_charge, pure=True)(
                tile, sensor=sensor, pixel_size=p, origin=o - np.array([xlo * p, ylo * p]),
                lines=nl, detectors=nd)
            qrow.append(da.from_delayed(task, (nl, nd), dtype=rdtype))
            m0 += nd
        qrows.append(da.concatenate(qrow, axis=1))
        n0 += nl
    if not restored:
        return da.concatenate(qrows, axis=0), None
    pad = max(pad_x, pad_y)
    rrows, y0 = [], 0
    for nr in row_sizes:
        rrow, x0 = [], 0
        for nc in col_sizes:
            tile = _read_window(band, (y0 - pad, y0 + nr + pad), (x0 - pad, x0 + nc + pad), boundary)
            o = blk.origin - np.array([(x0 - pad) * p, (y0 - pad) * p])
            task = dask.delayed(_tile_restored, pure=True)(
                tile, sensor=sensor, pixel_size=p, origin=o, crop=((pad, pad + nr), (pad, pad + nc)))
            rrow.append(da.from_delayed(task, (nr, nc), dtype=rdtype))
            x0 += nc
        rrows.append(da.concatenate(rrow, axis=1))
        y0 += nr
    return da.concatenate(qrows, axis=0), da.concatenate(rrows, axis=0)


def simulate_chunked(
    image,
    sensor: Sensor,
    *,
    pixel_size: float = 1.0,
    guard: bool = True,
    boundary: str = "reflect",
    chunks=None,
    margin: int | None = None,
    detectors: int | None = None,
    lines: int | None = None,
    origin=None,
    restored: bool = True,
) -> ChunkedSimulation:
    """`pushbroom.simulate` for images beyond memory: lazy charge and restored images.

    Parameters
    ----------
    image : dask array, ndarray, str or Path
        (H, W) or (H, W, bands): anything `open_chunked` reads (a zarr store,
        a tiled GeoTIFF, an .npy file, an array). float32 stays float32,
        float64 stays float64, integers become float64.
    sensor : Sensor
        Lengths in the unit of `pixel_size`.
    pixel_size : float, default 1
        ``p``: length of one input pixel.
    guard : bool, default True
        Guard filter of eq. (13) before sampling: exact path. Without it, the
        tiled path (see Notes).
    boundary : {"reflect", "periodic"}, default "reflect"
        As in `pushbroom.simulate`; the mirror extension is read virtually.
    chunks : int or (int, int), optional
        Guard on: height of the row blocks (input pixels; the rows span the
        whole width). Guard off: the tiles' shape. Default: row blocks of
        about 32 MB of input, tiles of 1024 x 1024.
    margin : int, optional
        Guard off only: pixels of input around each tile beyond the kernel's
        reach (default `DEFAULT_MARGIN`).
    detectors, lines, origin
        The block of lattice points, as in `pushbroom.simulate` (by default
        the largest block in the frame, centred).
    restored : bool, default True
        Also compute the restored image. ``restored=False``: charge and
        positions only, faster (without the guard filter the restored image
        needs the guarded band as well as every tile's aliased part); the
        result's ``restored`` is then None.

    Returns
    -------
    ChunkedSimulation
        dask arrays: nothing is computed until asked (``.compute()``,
        ``.to_zarr()``, or dask's own functions).

    Raises
    ------
    ValueError
        As `pushbroom.simulate` for the sensor, pixel size, boundary, guard,
        restored, block and counts; if `chunks` or `margin` are invalid, or
        `margin` is given with the guard filter on. A NaN/Inf pixel raises at compute
        time (the image is not read before).

    Notes
    -----
    With the guard filter the result is that of `pushbroom.simulate` up to
    rounding: the spectrum on the guard cell's index box is the exact DFT
    of the (extended) frame (`band_spectrum`), H(w) of eqs. (18)-(19) and
    the guard of eq. (13) multiply it, the charge is its exact evaluation at
    the lattice points of each block of lines (chirp-z or NUFFT), and the
    restored image (eq. (14)) its inverse DFT on each block of rows.

    Without the guard filter every input frequency reaches the samples, so
    the whole spectrum matters. Then each block of the charge (lines x
    detectors) is computed from its own window of input: the block's
    extent, plus the kernel's reach (aperture and smear), plus `margin`,
    each window read as one period of its own band-limited scene (eqs. (4)-
    (6) on that scene). Inside the kernel's reach the samples integrate the
    same pixels as in memory; what changes is the sinc interpolant between
    pixels, whose tails from pixels beyond the window are dropped (and the
    window's wrap added). The restored image is the exact part inside the
    guard cell (the guarded path) plus the aliased part (the components
    folded into the cell, THEORY.md sec. 6) of each tile plus margin; that
    part is not local (the recovery filter's sinc reaches far), so it is
    the less accurate one. At `DEFAULT_MARGIN` the results meet
    `GUARD_OFF_TOLERANCE` (docs/scale.md has the error against the margin).
    Extra factors in ``sensor.factors`` that are not compact (diffraction,
    blur) reach further than the aperture and smear: give a larger margin.

    Examples
    --------
    >>> s = Sensor(4.0, 4.0, 4.0, 1.0, 4.0, 4.0)
    >>> r = simulate_chunked(np.full((32, 32), 2.0), s, chunks=8)
    >>> r.charge.shape, r.restored.chunks[0]
    ((8, 8), (8, 8, 8, 8))
    >>> bool(np.allclose(r.charge.compute(), 2.0))
    True
    """
    import dask
    import dask.array as da

    _check_sensor(sensor)
    _check_boundary(boundary)
    guard = _check_flag("guard", guard)
    want_restored = _check_flag("restored", restored)
    p = _check_pixel_size(pixel_size)
    detectors = _check_count("detectors", detectors)
    lines = _check_count("lines", lines)
    r0 = _check_origin(origin)
    pair = _check_chunks(chunks)
    if margin is not None:
        if guard:
            raise ValueError(f"margin applies to guard=False only (the guarded path is exact), got margin={margin!r}")
        if isinstance(margin, bool) or not isinstance(margin, (int, np.integer)) or margin < 0:
            raise ValueError(f"margin must be a non-negative integer (pixels), got {margin!r}")
    img = open_chunked(image)
    if img.shape[0] < 2 or img.shape[1] < 2:
        raise ValueError(f"image must be at least 2 x 2 pixels, got shape {img.shape}")
    if img.dtype.kind == "c" or img.dtype.kind not in "biuf":
        raise ValueError(f"image must be real and numeric, got dtype {img.dtype}")
    if img.dtype.kind == "f" and img.dtype.itemsize < 4:
        img = img.astype(np.float32)
    elif img.dtype not in (np.float32, np.float64):
        img = img.astype(np.float64)
    _check_fine_enough(sensor, p, pixel_size)
    H, W = (int(n) for n in img.shape[:2])
    blk = default_block(sensor, (H, W), pixel_size=p, lines=lines, detectors=detectors, origin=r0)
    if blk.lines < 2 or blk.detectors < 2:
        raise ValueError(
            f"fewer than 2 x 2 samples fit in the {H} x {W} frame at pixel_size {p!r}: "
            f"got {blk.lines} line(s) x {blk.detectors} detector(s); use a larger image or a finer sensor")
    r1, r2 = sensor.lattice_vectors
    if boundary == "reflect":
        _check_block_fits(blk, r1, r2, (H, W), p)
    period = fr.period_shape_for((H, W), boundary)
    bands = [img] if img.ndim == 2 else [img[:, :, k] for k in range(img.shape[2])]
    rdtype = np.dtype(img.dtype)
    box = fr.guard_box(sensor, period, p).intersect(fr.full_box((H, W), boundary))
    geo = dict(sensor=sensor, p=p, blk=blk, frame=(H, W), boundary=boundary, rdtype=rdtype)
    if guard:
        if pair:
            rows = pair[0]
        else:
            # each block's chirp-z costs ~(rows + ny) per column: blocks of
            # about ny rows keep the y pass within 2x of one FFT, capped by memory
            rows = min(box.ny, _MAX_BLOCK_BYTES // (W * rdtype.itemsize))
            rows = max(rows, 16, _TARGET_BLOCK_BYTES // (W * rdtype.itemsize))
            rows = -(-H // -(-H // rows))  # the same number of blocks, balanced
        row_sizes = _chunk_sizes(H, min(rows, H))
        # the chirp-z over ky costs ~(ny + lines) per chunk: few, large chunks
        # of lines (their temporaries are ~16 bytes per sample)
        n_line_chunks = max(1, -(-blk.lines * blk.detectors * 16 // _MAX_BLOCK_BYTES))
        line_sizes = _chunk_sizes(blk.lines, -(-blk.lines // n_line_chunks))
        parts = [_guarded(band, box=box, row_sizes=row_sizes, line_sizes=line_sizes, restored=want_restored, **geo)
                 for band in bands]
        used_margin, band_box = None, box
    else:
        used_margin = DEFAULT_MARGIN if margin is None else int(margin)
        th, tw = pair if pair else (1024, 1024)
        th, tw = min(th, H), min(tw, W)
        # blocks of lines and detectors spanning about one tile each
        ext_m = max(abs(r1[0]) / (tw * p), abs(r1[1]) / (th * p))
        ext_n = max(abs(r2[0]) / (tw * p), abs(r2[1]) / (th * p))
        line_sizes = _chunk_sizes(blk.lines, max(1, int(1.0 / ext_n)) if ext_n > 0 else blk.lines)
        det_sizes = _chunk_sizes(blk.detectors, max(1, int(1.0 / ext_m)) if ext_m > 0 else blk.detectors)
        row_sizes = _chunk_sizes(H, th)
        col_sizes = _chunk_sizes(W, tw)
        parts = []
        for band in bands:
            q_al, r_al = _aliased(band, margin=used_margin, line_sizes=line_sizes, det_sizes=det_sizes,
                                  row_sizes=row_sizes, col_sizes=col_sizes, restored=want_restored, **geo)
            if not want_restored:
                parts.append((q_al, None))
                continue
            _, r_in = _guarded(band, box=box, row_sizes=row_sizes, line_sizes=line_sizes, **geo)
            parts.append((q_al, r_in.rechunk(r_al.chunks) + r_al))
        band_box = box
    charges = [q for q, _ in parts]
    restoreds = [r for _, r in parts]
    if img.ndim == 2:
        charge, rest_image = charges[0], restoreds[0]
    else:
        charge = da.stack(charges, axis=-1)
        rest_image = da.stack(restoreds, axis=-1) if want_restored else None
    ps, n0 = [], 0
    for nl in _chunk_sizes(blk.lines, charge.chunks[0][0]):
        task = dask.delayed(_positions_task, pure=True)(
            origin=blk.origin, r1=r1, r2=r2, n_start=n0, lines=nl, detectors=blk.detectors)
        ps.append(da.from_delayed(task, (nl, blk.detectors, 2), dtype=np.float64))
        n0 += nl
    positions = da.concatenate(ps, axis=0)
    return ChunkedSimulation(
        charge=charge, positions=positions, restored=rest_image, sensor=sensor, pixel_size=p,
        guard=guard, boundary=boundary, origin=np.array(blk.origin, dtype=float),
        lines=blk.lines, detectors=blk.detectors, lattice_vectors=np.array([r1, r2], dtype=float),
        period_shape=period, margin=used_margin, band=band_box, input_shape=tuple(int(n) for n in img.shape))
