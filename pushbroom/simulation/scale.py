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

Guard filter off (exact)
    Every frequency reaches the samples, so the whole spectrum matters. The
    stages of the in-memory run (`pushbroom.simulation._engine.guard_off`) run as dask tasks
    with transposes (rechunks) between them: the transform along x of each
    block of rows; per slab of kx columns the transform along y, the weights
    and H(w), the charge's first chirp-z pass and the restored image's
    alias-zone pass 1 (`pushbroom.simulation._engine.folding.AliasFold.contributions`); then
    per block of lattice lines the charge's second pass, and per block of
    output rows the fold's pass 2. The results equal `pushbroom.simulate`
    with ``guard=False`` up to rounding. For a lattice vector along y the
    axes swap; for a rotated array the charge is a type-2 NUFFT per slab,
    summed.

Neither path stores the boundary's extension ("reflect": the DCT-II is
the mirror's transform).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pushbroom.io.chunked import _TARGET_BLOCK_BYTES, linear_values, open_chunked
from pushbroom.sensor import Sensor
from pushbroom.simulation._engine import fourier as fr
from pushbroom.simulation._engine.folding import AliasFold, _Layout, fold_axis
from pushbroom.simulation._engine.guard_off import weighted_block
from pushbroom.simulation._engine.lattice import (
    BOUNDARIES,
    _check_boundary,
    SimulationResult,
    _check_block_fits,
    _check_count,
    _check_fine_enough,
    _check_flag,
    _check_origin,
    _check_pixel_size,
    _check_sensor,
    _check_value_range,
    default_block,
)
from pushbroom.simulation._engine.plan import make_plan
from pushbroom.simulation._engine.resources import Resources, bound, current, use, workers
from pushbroom.simulation._engine.sampling import aligned_vector, charge_rows, czt, sample_series
from pushbroom.simulation._engine.spectrum import (
    HalfSpectrum,
    _axis_aligned,
    full_box,
    period_shape_for,
)

__all__ = [
    "BOUNDARIES",
    "ChunkedSimulation",
    "band_spectrum",
    "compute",
    "linear_values",
    "open_chunked",
    "simulate_chunked",
]



#: Largest default row block (guard on), bytes of input.
_MAX_BLOCK_BYTES = 256 << 20

#: Target size of a slab of the guard-off spectrum (and of the other blocks
#: of that graph), bytes.
_SLAB_BYTES = 64 << 20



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


def band_spectrum(image, *, box, boundary="periodic", pixel_size=1.0, sensor=None, guard=True, resources=None):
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
    band : pushbroom.simulation._engine.fourier.IndexBox or None
        Guard on: the index box of the spectrum that is kept; None without
        the guard filter (the whole half plane).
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
    band: object
    input_shape: tuple | None = None
    crs: str | None = None
    transform: tuple | None = None
    units: str | None = None
    length_unit: str | None = None
    band_names: tuple | None = None
    charge_mask: np.ndarray | None = None
    restored_mask: np.ndarray | None = None
    nodata_pixels: int = 0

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
            lattice_vectors=self.lattice_vectors, period_shape=self.period_shape, **self._labels())

    def _labels(self) -> dict:
        """What the result carries besides its arrays: georeference, units, bands, nodata masks."""
        return dict(crs=self.crs, transform=self.transform, units=self.units, length_unit=self.length_unit,
                    band_names=self.band_names, charge_mask=self.charge_mask, restored_mask=self.restored_mask,
                    nodata_pixels=self.nodata_pixels)

    def lazy(self):
        """The same results as a `SimulationResult` whose arrays are dask arrays.

        What `pushbroom.simulate` returns for a dask array or a path: the
        in-memory result type, computed when asked (``dask.compute``).
        """
        return SimulationResult(
            charge=self.charge, positions=self.positions, restored=self.restored, sensor=self.sensor,
            pixel_size=self.pixel_size, guard=self.guard, boundary=self.boundary,
            origin=self.origin, lines=self.lines, detectors=self.detectors,
            lattice_vectors=self.lattice_vectors, period_shape=self.period_shape, **self._labels())

    def to_xarray(self, *, crs=None, transform=None):
        """The results as a lazy `xarray.Dataset` (`SimulationResult.to_xarray` of `lazy`)."""
        return self.lazy().to_xarray(crs=crs, transform=transform)

    def to_zarr(self, path, *, overwrite: bool = False, progress: bool = False, scheduler=None,
                consolidated: bool = False) -> Path:
        """Write charge, restored and positions into a zarr group, chunk by chunk.

        The group is written into a temporary folder beside `path` and moved
        into place at the end, so a failed run leaves no partial store. Its
        attributes hold the sensor, lattice, origin, pixel size and modes.
        Without a restored image (``restored=False``) the group has no
        "restored" array (its attribute ``"restored"`` is false).

        Each array names its dims, so that `xarray.open_zarr` opens the
        store as a Dataset: ``charge`` ``("lines", "detectors"[, "band"])``,
        ``restored`` ``("y", "x"[, "band"])``, ``positions`` ``("lines",
        "detectors", "xy")``. `open_chunked` opens each array by its path
        (``path / "charge"``).

        Parameters
        ----------
        path : str or Path
            The group's folder (conventionally ``*.zarr``).
        overwrite : bool, default False
            Replace an existing `path`.
        progress, scheduler
            As for `compute`.
        consolidated : bool, default False
            Consolidate the group's metadata (zarr-python's consolidated
            metadata, in ``zarr.json``): ``xarray.open_zarr(path)`` then
            reads it at once, without asking for ``consolidated=False``.
            Arrays added to the group later are missing from it until
            ``zarr.consolidate_metadata(path)`` runs again.

        Returns
        -------
        Path

        Raises
        ------
        ValueError
            If `path` exists and `overwrite` is False.
        """
        import warnings

        import dask.array as da
        import zarr

        from pushbroom._shared.atomic import OutputTree

        path = Path(path)
        if path.exists() and not overwrite:
            raise ValueError(f"path {str(path)!r} exists; pass overwrite=True to replace it")
        with OutputTree(path, overwrite=overwrite) as out:
            group = zarr.open_group(str(out.tmp), mode="w")
            group.attrs.update(self.metadata())
            v2 = group.metadata.zarr_format == 2
            targets, sources = [], []
            for name, dims in (("charge", ("lines", "detectors")), ("restored", ("y", "x")),
                               ("positions", ("lines", "detectors", "xy"))):
                arr = getattr(self, name)
                if arr is None:
                    continue
                dims = dims + ("band",) * (arr.ndim - len(dims))
                chunks = tuple(c[0] for c in arr.chunks)
                # the dims name each array for xarray: zarr v3 metadata, or v2's _ARRAY_DIMENSIONS
                z = group.create_array(name, shape=arr.shape, dtype=arr.dtype, chunks=chunks,
                                       **({"attributes": {"_ARRAY_DIMENSIONS": list(dims)}} if v2
                                          else {"dimension_names": dims}))
                targets.append(z)
                sources.append(arr)
            stored = da.store(sources, targets, lock=False, compute=False)
            compute(stored, progress=progress, scheduler=scheduler)
            if consolidated:   # zarr-python keeps it in zarr.json of v3 stores, beyond the specification
                with warnings.catch_warnings():
                    warnings.filterwarnings("ignore", message="Consolidated metadata is currently not part",
                                            category=UserWarning)
                    zarr.consolidate_metadata(str(out.tmp))
            out.commit()
        return path

    def metadata(self) -> dict:
        """The run's parameters as plain JSON-able values."""
        from pushbroom import __version__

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
            "input_shape": list(self.input_shape if self.input_shape is not None else self.restored.shape),
            "restored": self.restored is not None,
            "units": "lengths in the sensor's unit; pixel (row, col) centred at (col p, row p)",
            "method": "guard on: exact band of the frame's DFT" if self.guard
            else "guard off: exact, the in-memory stages with transposes (docs/scale.md)",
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
        progress is `distributed.progress`; otherwise dask's `ProgressBar`;
        both on stderr, so that stdout holds results only.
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
        if progress:  # its text bar writes to sys.stdout: keep stdout for results
            import contextlib
            import sys

            from distributed import progress as dprogress

            with contextlib.redirect_stdout(sys.stderr):
                dprogress(futures)
        return tuple(client.gather(futures))
    if progress:
        import sys

        from dask.diagnostics import ProgressBar

        with ProgressBar(out=sys.stderr):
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



def _guarded(band, *, sensor, p, blk, frame, boundary, rdtype, box, row_sizes, line_sizes, restored=True,
             resources=None):
    """Exact charge and restored image of the spectrum inside the guard cell (dask; image None without `restored`)."""
    import dask
    import dask.array as da

    H, W = frame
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


# ---------------------------------------------------------------------------
# Guard off, exact: the in-memory `_guard_off.run` as dask stages


@dataclass(frozen=True)
class _OffGeometry:
    """What every task of the exact guard-off graph needs (picklable)."""

    sensor: Sensor
    frame: tuple
    boundary: str
    p: float
    cdt: np.dtype
    box: object          # the full half plane (`full_box`)
    period: tuple
    origin: np.ndarray
    lines: int
    detectors: int
    A: int               # fold axis: lines of the fold are kx (0) or ky (1)
    aligned: tuple | None  # (vec_a, vec_b, a_is_r1) when a lattice vector lies along an axis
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

    A = 0: ``rfft`` (periodic, columns kx = 0 .. W//2) or DCT-II (reflect, columns
    0 .. W-1) of each row.  A = 1: ``fft`` (periodic) or DCT-II (reflect) of
    each column, its rows taken at the box's ky (``ky mod H``, or ``|ky|``).
    """
    import scipy.fft as sfft

    block = np.asarray(block)
    rdt = fr._real_dtype(g.cdt)
    _finite_or_raise(block, start if g.A == 0 else 0, 0 if g.A == 0 else start)
    _check_value_range(block, g.period, where=f" in the block from {'row' if g.A == 0 else 'column'} {start}")
    block = block.astype(rdt, copy=False)
    periodic = g.boundary == "periodic"
    if g.A == 0:
        if periodic:
            return sfft.rfft(block, axis=1, workers=workers())
        return sfft.dct(block, type=2, axis=1, workers=workers())
    H = g.frame[0]
    ky = g.box.ky0 + np.arange(g.box.ny)
    if periodic:
        return sfft.fft(block, axis=0, workers=workers())[np.mod(ky, H)]
    return sfft.dct(block, type=2, axis=0, workers=workers())[np.abs(ky)]


def _off_first_block(block, g, block_info=None):
    loc = block_info[0]["array-location"] if block_info else ((0, 0), (0, 0))
    with use(g.resources):   # dask passes block_info to this function itself, not to a wrapper
        return _off_first(block, g=g, start=loc[0][0] if g.A == 0 else loc[1][0])


def _off_coefficients(slab, *, g: _OffGeometry, lo: int, hi: int):
    """Stage 2: ``c = S H(w)`` on a slab of the half plane, exactly as `_guard_off._Coefficients.lines`.

    A = 0: all ky by kx indices ``lo .. hi-1``; A = 1: ky indices ``lo .. hi-1``
    by all kx.  `slab` is stage 1's output on those columns (A = 0) or rows.
    """
    import scipy.fft as sfft

    H, W = g.frame
    box, cdt = g.box, g.cdt
    ky = box.ky0 + np.arange(box.ny)
    kx = box.kx0 + np.arange(box.nx)
    slab = np.asarray(slab)
    periodic = g.boundary == "periodic"
    if g.A == 0:
        kx = kx[lo:hi]
        if periodic:
            blk = sfft.fft(slab, axis=0, workers=workers())[np.mod(ky, H)]
        else:
            blk = sfft.dct(slab, type=2, axis=0, workers=workers())[np.abs(ky)]
    else:
        ky = ky[lo:hi]
        if periodic:
            blk = np.ascontiguousarray(sfft.fft(slab, axis=1, workers=workers())[:, : W // 2 + 1])
        else:
            blk = sfft.dct(slab, type=2, axis=1, workers=workers())
    return weighted_block(blk, False, ky, kx, shape=(H, W), periodic=periodic, sensor=g.sensor,
                          period=g.period, pixel_size=g.p, dtype=cdt)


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
    """Stages 2 and 3 of one slab: the charge's first pass and the fold's pass 1.

    Returns a dict: ``"g1"`` (aligned lattice: the slab's columns of the first
    chirp-z pass, ``(nb, hi - lo)``) or ``"q"`` (rotated: the slab's share of
    the charge, a type-2 NUFFT), and, with `fold`, ``(target, chunk)`` ->
    ``(row0, partial buffer)`` for the buffer rows the slab touched
    (target: the class key, or None for the low-rank basis buffers).
    """
    import copy

    C = _off_coefficients(slab, g=g, lo=lo, hi=hi)
    del slab
    out = {}
    A, B = g.A, 1 - g.A
    if g.aligned is not None:
        vec_a, vec_b, _ = g.aligned
        nb = g.points()[1]
        along_b = C if A == 0 else C.T
        out["g1"] = czt(along_b, axis=0, k0=g.k0s[B], t0=g.origin[B], step=vec_b[B], period=g.periods[B], n_out=nb)
    else:
        r1, r2 = g.sensor.lattice_vectors
        ky0 = g.box.ky0 + (lo if A == 1 else 0)
        kx0 = g.box.kx0 + (lo if A == 0 else 0)
        spec = HalfSpectrum(C, ky0, kx0, g.period, g.p)
        out["q"] = sample_series(spec, origin=g.origin, r1=r1, r2=r2, lines=g.lines, detectors=g.detectors,
                                 method="nufft")
        del spec
    if fold is None:
        return out
    f = copy.deepcopy(fold)       # its work buffer is per task (threads share the graph's object)
    T = np.ascontiguousarray(C.T) if A == 0 else C
    del C
    rc = plan["rc"]
    nB_out = f.nB_out
    L = f.new_buffers(columns=0).shape[0] if f.lowrank else None
    for key, idx, Y in f.contributions(T, i0=lo):
        t = None if f.lowrank else key
        cuts = np.r_[0, np.nonzero(np.diff(idx // rc))[0] + 1, idx.size]
        for s0, s1 in zip(cuts[:-1].tolist(), cuts[1:].tolist()):
            c = int(idx[s0] // rc)
            span = plan["chunks"].get(c)
            if span is None or idx[s0] < span[0] or idx[s1 - 1] >= span[1]:
                raise AssertionError(f"the fold touched buffer rows {idx[s0]}..{idx[s1 - 1]} outside the planned "
                                     f"ones ({span}) for lines {lo}..{hi - 1}")
            if (t, c) not in out:
                shape = (span[1] - span[0], nB_out) if L is None else (L, span[1] - span[0], nB_out)
                out[(t, c)] = (span[0], np.zeros(shape, g.cdt))
            r0_, buf = out[(t, c)]
            f.accumulate(buf if L is not None else {key: buf}, key, idx[s0:s1] - r0_, Y[s0:s1])
    return out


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


def _exact_off(band, *, plan, sensor, p, blk, frame, boundary, rdtype, chunks=None, restored=True):
    """Guard off, exact: the charge and the aliased restored image of one band (dask; image None without `restored`).

    The stages of `pushbroom.simulation._engine.guard_off.run` with transposes between them
    (see `simulate_chunked`, Notes); the charge by the plan's method (chirp-z along an aligned
    vector, else a NUFFT per slab). Every task runs with the plan's resources.
    """
    import dask
    import dask.array as da

    H, W = frame
    cdt = fr._complex_dtype(rdtype)
    box = full_box((H, W), boundary)
    period = period_shape_for((H, W), boundary)
    r1, r2 = sensor.lattice_vectors
    aligned = None
    if plan.charge == "chirp-z":
        vec_a, vec_b, a_is_r1 = aligned_vector(r1, r2)
        aligned = (np.asarray(vec_a, float), np.asarray(vec_b, float), a_is_r1)
    A = fold_axis(sensor)
    g = _OffGeometry(sensor=sensor, frame=(H, W), boundary=boundary, p=p, cdt=np.dtype(cdt), box=box,
                     period=period, origin=np.asarray(blk.origin, float), lines=blk.lines,
                     detectors=blk.detectors, A=A, aligned=aligned, resources=plan.resources)
    nA = box.nx if A == 0 else box.ny
    nB = box.ny if A == 0 else box.nx
    fold = None
    if restored:
        layout = _Layout(box.ky0, box.ny, box.kx0, box.nx, period, p)
        fold = AliasFold(layout, sensor, origin=g.origin, out_shape=(H, W), dtype=cdt, axis=A)
        fold.new_buffers(columns=0)     # fixes the low-rank basis once, for every task
    L = fold.new_buffers(columns=0).shape[0] if fold is not None and fold.lowrank else 1
    csize = np.dtype(cdt).itemsize
    # stage-1 blocks (input rows for A = 0, columns for A = 1) and slabs of
    # lines of the fold (kx for A = 0, ky for A = 1): about 64 MB each
    in_len = W if A == 0 else H
    first = chunks[0] if chunks and A == 0 else (chunks[1] if chunks else None)
    first = first or max(16, _TARGET_BLOCK_BYTES // (in_len * rdtype.itemsize))
    wide = chunks[1] if chunks and A == 0 else (chunks[0] if chunks else None)
    wide = wide or max(8, (_SLAB_BYTES // L) // (max(nB, H if A == 0 else W) * csize))
    first, wide = min(first, H if A == 0 else W), min(wide, nA)
    if A == 0:
        x = band.rechunk((tuple(_chunk_sizes(H, first)), (W,)))
        ncol = W // 2 + 1 if boundary == "periodic" else W
        t1 = da.map_blocks(_off_first_block, x, g=g, dtype=cdt if boundary == "periodic" else rdtype, chunks=(x.chunks[0], (ncol,)))
        t1 = t1.rechunk(((H,), tuple(_chunk_sizes(nA, wide))))
        slabs = t1.to_delayed()[0]
    else:
        x = band.rechunk(((H,), tuple(_chunk_sizes(W, first))))
        t1 = da.map_blocks(_off_first_block, x, g=g, dtype=cdt if boundary == "periodic" else rdtype, chunks=((box.ny,), x.chunks[1]))
        t1 = t1.rechunk((tuple(_chunk_sizes(nA, wide)), (W,)))
        slabs = t1.to_delayed()[:, 0]
    rc = wide
    nchunks = -(-(2 * fold.K + 1) // rc) if fold is not None else 0
    outs, bounds, feeds = [], [], {}
    lo = 0
    for s in slabs:
        n = min(wide, nA - lo)
        slab_plan = None
        if fold is not None:
            slab_plan = {"rc": rc, "chunks": _fold_plan(fold, g, lo, lo + n, rc)}
            for c in slab_plan["chunks"]:
                feeds.setdefault(c, []).append(len(outs))
        outs.append(dask.delayed(bound(_off_slab, plan.resources), pure=True)(s, g=g, lo=lo, hi=lo + n, fold=fold,
                                                                             plan=slab_plan))
        bounds.append((lo, lo + n))
        lo += n
    # the charge
    if aligned is not None:
        na, nb = g.points()
        g1 = da.concatenate([da.from_delayed(dask.delayed(_pick, pure=True)(o, "g1"), (nb, b1 - b0), dtype=cdt)
                             for o, (b0, b1) in zip(outs, bounds)], axis=1)
        rows = max(1, min(nb, _SLAB_BYTES // max(1, nA * csize)))
        g1 = g1.rechunk((tuple(_chunk_sizes(nb, rows)), (nA,)))
        qs, n0 = [], 0
        for d, m in zip(g1.to_delayed()[:, 0], g1.chunks[0]):
            task = dask.delayed(bound(_off_charge_rows, plan.resources), pure=True)(d, g=g, n0=n0)
            qs.append(da.from_delayed(task, (m, na) if aligned[2] else (na, m), dtype=rdtype))
            n0 += m
        charge = da.concatenate(qs, axis=0 if aligned[2] else 1)
    else:
        parts = [dask.delayed(_pick, pure=True)(o, "q") for o in outs]
        while len(parts) > 1:   # pairwise tree
            parts = [dask.delayed(_add_all, pure=True)(*parts[i:i + 2]) for i in range(0, len(parts), 2)]
        charge = da.from_delayed(parts[0], (blk.lines, blk.detectors), dtype=rdtype)
    if fold is None:
        return charge, None
    # the fold's buffers: partial pieces summed per chunk of rows, then
    # rechunked to blocks of output positions along B for pass 2
    keys = [None] if fold.lowrank else list(fold.new_buffers(columns=0))
    lead = (L,) if fold.lowrank else ()
    nrows, ncols = 2 * fold.K + 1, fold.nB_out
    PA = period[1] if A == 0 else period[0]
    buffers = []
    for t in keys:
        blocks = []
        for c in range(nchunks):
            c0, c1 = c * rc, min(nrows, (c + 1) * rc)
            pieces = [dask.delayed(_pick, pure=True)(outs[i], (t, c)) for i in feeds.get(c, [])]
            task = dask.delayed(_off_sum, pure=True)(*pieces, c0=c0, c1=c1, lead=lead, ncols=ncols, cdt=cdt)
            blocks.append(da.from_delayed(task, lead + (c1 - c0, ncols), dtype=cdt))
        buf = da.concatenate(blocks, axis=len(lead))
        per_out = max(1, _SLAB_BYTES // max(1, (PA + nrows * len(keys) * L) * csize))
        buf = buf.rechunk(lead + (nrows, tuple(_chunk_sizes(ncols, per_out))))
        buffers.append(buf.to_delayed().ravel())
    pieces, b0 = [], 0
    for j, m in enumerate(_chunk_sizes(ncols, per_out)):
        task = dask.delayed(bound(_off_restored_rows, plan.resources), pure=True)(fold, *[b[j] for b in buffers], b0=b0, b1=b0 + m,
                                                           keys=keys)
        pieces.append(da.from_delayed(task, (m, W) if A == 0 else (H, m), dtype=rdtype))
        b0 += m
    return charge, da.concatenate(pieces, axis=0 if A == 0 else 1)


def simulate_chunked(
    image,
    sensor: Sensor,
    *,
    pixel_size: float | None = None,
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
    pixel_size : float, optional
        ``p``: length of one input pixel in the sensor's unit; by default
        from the scene's georeference (`pushbroom.units.input_pixel_size`),
        else 1.
    guard : bool, default True
        Guard filter of eq. (13) before sampling. Both settings are exact
        (see Notes).
    boundary : {"reflect", "periodic"}, default "reflect"
        As in `pushbroom.simulate`; the mirror extension is read virtually.
    chunks : int or (int, int), optional
        Guard on: height of the row blocks (input pixels; the rows span the
        whole width). Guard off: ``(rows, columns)``, the height of the
        blocks of input rows of the first stage and the width (kx indices)
        of the slabs of the spectrum (a lattice vector along y: the width
        of the blocks of input columns and the height, ky indices, of the
        slabs). Default: row blocks of about 32 MB of input; guard off,
        slabs of about 64 MB.
    margin : None
        No longer used: the guard-off path is exact (it was the tiles'
        margin). Anything but None raises ValueError.
    detectors, lines, origin
        The block of lattice points, as in `pushbroom.simulate` (by default
        the largest block in the frame, centred).
    restored : bool, default True
        Also compute the restored image. ``restored=False``: charge and
        positions only, faster (without the guard filter the restored image
        is the costlier output); the result's ``restored`` is then None.

    Returns
    -------
    ChunkedSimulation
        dask arrays: nothing is computed until asked (``.compute()``,
        ``.to_zarr()``, or dask's own functions).

    Raises
    ------
    ValueError
        As `pushbroom.simulate` for the sensor, pixel size, boundary, guard,
        restored, block and counts; if `chunks` is invalid or `margin` is
        given. A NaN/Inf pixel raises at compute time (the image is not
        read before).

    Notes
    -----
    With the guard filter the result is that of `pushbroom.simulate` up to
    rounding: the spectrum on the guard cell's index box is the exact DFT
    of the (extended) frame (`band_spectrum`), H(w) of eqs. (18)-(19) and
    the guard of eq. (13) multiply it, the charge is its exact evaluation at
    the lattice points of each block of lines (chirp-z or NUFFT), and the
    restored image (eq. (14)) its inverse DFT on each block of rows.

    Without the guard filter every input frequency reaches the samples, so
    the whole spectrum matters. The stages of the in-memory run
    (`pushbroom.simulation._engine.guard_off.run`) become dask tasks with transposes between
    them. With the fold axis A along x (a lattice vector along x, the
    common case): (1) per block of input rows, the ``rfft`` (periodic) or
    DCT-II (reflect) along x; a rechunk to slabs of kx columns; (2) per
    slab, the transform along y, the series weights and H(w) of eqs.
    (18)-(19): the slab of the half-plane coefficients ``c = S H``, exactly
    the in-memory values; (3) from the slab, the charge's first chirp-z
    pass (along y, at the lattice's lines) and pass 1 of the alias-zone fold
    (`pushbroom.simulation._engine.folding.AliasFold.contributions`), accumulated into
    partial buffers of the rows it touches; (4) the first pass rechunked to
    blocks of lattice lines, each then phased and transformed along x (the
    charge); (5) the fold's buffers summed per chunk of rows, rechunked to
    blocks of output rows and put through pass 2 (`AliasFold.rows`), the
    rows of the restored image. A lattice vector along y swaps the axes; a
    rotated array takes a type-2 NUFFT per slab for the charge (summed by a
    tree) and the low-rank fold. Held between stages: the first stage's
    transform (the size of the image's spectrum), the charge's first pass
    and the fold's buffers, all chunked (a distributed cluster spills them).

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
    if len(sensor.arrays) > 1:
        raise ValueError(f"sensor must have one array out of core (a focal plane of several is simulated in "
                         f"memory), got arrays={sensor.arrays!r}")
    _check_boundary(boundary)
    guard = _check_flag("guard", guard)
    want_restored = _check_flag("restored", restored)
    if pixel_size is not None:
        _check_pixel_size(pixel_size)
    detectors = _check_count("detectors", detectors)
    lines = _check_count("lines", lines)
    r0 = _check_origin(origin)
    pair = _check_chunks(chunks)
    if margin is not None:
        raise ValueError(f"margin no longer applies: the guard-off path is exact, not tiled "
                         f"(leave it out), got margin={margin!r}")
    from pushbroom.io.scene import open_scene
    from pushbroom.sensor.units import input_pixel_size

    if isinstance(image, np.ndarray) and (image.dtype.kind == "c" or image.dtype.kind not in "biuf"):
        raise ValueError(f"image must be real and numeric, got dtype {image.dtype}")
    scene = open_scene(image, lazy=True)
    sized = input_pixel_size(sensor, scene, pixel_size=pixel_size)
    if sized.warning is not None:
        import warnings

        from pushbroom.sensor.units import PixelSizeWarning

        warnings.warn(sized.warning, PixelSizeWarning, stacklevel=2)
    p = sized.value
    img = open_chunked(scene.data)
    mask = _in_memory_mask(scene)
    if img.shape[0] < 2 or img.shape[1] < 2:
        raise ValueError(f"image must be at least 2 x 2 pixels, got shape {img.shape}")
    if img.dtype.kind == "c" or img.dtype.kind not in "biuf":
        raise ValueError(f"image must be real and numeric, got dtype {img.dtype}")
    if img.dtype.kind == "f" and img.dtype.itemsize < 4:
        img = img.astype(np.float32)
    elif img.dtype not in (np.float32, np.float64):
        img = img.astype(np.float64)
    _check_fine_enough(sensor, p, p)
    if mask is not None:
        img = _filled(img, mask)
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
    plan = make_plan(sensor, (H, W), pixel_size=p, dtype=rdtype, guard=guard, boundary=boundary,
                     restored=want_restored, bands=1 if img.ndim == 2 else int(img.shape[2]), block=blk,
                     engine="chunked")
    geo = dict(sensor=sensor, p=p, blk=blk, frame=(H, W), boundary=boundary, rdtype=rdtype)
    if plan.route == "chunked-box":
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
        parts = [_guarded(band, box=box, row_sizes=row_sizes, line_sizes=line_sizes, restored=want_restored,
                          resources=plan.resources, **geo) for band in bands]
        band_box = box
    else:
        parts = [_exact_off(band, plan=plan, chunks=pair, restored=want_restored, **geo) for band in bands]
        band_box = None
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
    charge_mask = restored_mask = None
    if mask is not None:   # the outputs a masked pixel reaches: NaN (`pushbroom.nodata`)
        from pushbroom.io.nodata import output_masks
        from pushbroom.simulation._engine.lattice import lattice_positions

        charge_mask, restored_mask = output_masks(
            mask, sensor, p, guard=guard, boundary=boundary,
            positions=lattice_positions(blk.origin, r1, r2, blk.lines, blk.detectors),
            restored_shape=(H, W) if want_restored else None)
        charge = _masked(charge, charge_mask)
        rest_image = None if rest_image is None else _masked(rest_image, restored_mask)
    unit = getattr(sensor, "length_unit", None)
    return ChunkedSimulation(
        charge=charge, positions=positions, restored=rest_image, sensor=sensor, pixel_size=p,
        guard=guard, boundary=boundary, origin=np.array(blk.origin, dtype=float),
        lines=blk.lines, detectors=blk.detectors, lattice_vectors=np.array([r1, r2], dtype=float),
        period_shape=period, band=band_box, input_shape=tuple(int(n) for n in img.shape),
        crs=scene.crs, transform=scene.transform, units=scene.units,
        length_unit=None if unit is None else unit.symbol,
        band_names=tuple(scene.band_names) or None,
        charge_mask=charge_mask, restored_mask=restored_mask,
        nodata_pixels=0 if mask is None else int(np.count_nonzero(mask)))


def _in_memory_mask(scene):
    """The scene's nodata mask as a numpy array (a lazy one computed: one pass), None when nothing is masked."""
    if scene.mask is None:
        return None
    m = scene.mask
    mask = np.asarray(m.compute() if hasattr(m, "dask") else m, dtype=bool)
    if mask.all():
        raise ValueError(f"{scene.source or 'image'} is nodata everywhere ({mask.size} pixels): nothing to image")
    return mask if mask.any() else None


def _filled(img, mask):
    """`img` with its masked pixels filled by `pushbroom.nodata.fill`'s rule, block by block.

    The blocks overlap by `pushbroom.nodata.FILL_REACH` pixels, so a masked
    pixel within reach of valid data sees its nearest valid pixel as in
    memory; farther pixels take the band's mean over the whole image.
    """
    import dask.array as da

    from pushbroom.io.nodata import FILL_REACH, fill

    m = da.from_array(mask, chunks=img.chunks[:2])
    valid = ~m if img.ndim == 2 else (~m)[..., None]
    total = da.where(valid, img, 0).sum(axis=(0, 1), dtype=np.float64)
    means = (total / float(np.count_nonzero(~mask))).compute()

    def block(values, bmask):
        return fill(values, bmask, means=means)

    ry, rx = (min(FILL_REACH, int(n) - 1) for n in img.shape[:2])   # the whole axis when it is shorter
    depth = {0: ry, 1: rx} if img.ndim == 2 else {0: ry, 1: rx, 2: 0}
    mdepth = {0: ry, 1: rx}
    if img.ndim == 3:
        m = m[..., None]
        mdepth[2] = 0
    return da.map_overlap(lambda v, b: block(v, b if b.ndim == 2 else b[..., 0]), img, m, depth=[depth, mdepth],
                          boundary="none", dtype=img.dtype, trim=True)


def _masked(arr, mask):
    """`arr` (dask) with NaN where `mask` (numpy, the leading dims) is True."""
    import dask.array as da

    m = da.from_array(mask, chunks=arr.chunks[:mask.ndim])
    if arr.ndim > mask.ndim:
        m = m[..., None]
    return da.where(m, np.asarray(np.nan, arr.dtype), arr)
