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

import os
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from pushbroom.io.chunked import linear_values, open_chunked
from pushbroom.sensor import Sensor
from pushbroom.simulation._chunked_off import exact_off
from pushbroom.simulation._chunked_on import band_spectrum, guarded
from pushbroom.simulation._chunked_result import ChunkedSimulation, compute
from pushbroom.simulation._chunking import check_chunks, chunk_sizes
from pushbroom.simulation._engine import fourier as fr
from pushbroom.simulation._engine.lattice import (
    BOUNDARIES,
    LatticeBlock,
    _check_block_fits,
    _check_fine_enough,
    _check_sensor,
    check_run_options,
    default_block,
    lattice_positions,
)
from pushbroom.simulation._engine.plan import make_plan, working_dtype

if TYPE_CHECKING:
    import dask.array as da

    from pushbroom.io.scene import Scene
    from pushbroom.simulation._engine.plan import Plan

__all__ = [
    "BOUNDARIES",
    "ChunkedSimulation",
    "band_spectrum",
    "compute",
    "linear_values",
    "open_chunked",
    "simulate_chunked",
]


def simulate_chunked(
    image: npt.ArrayLike | str | os.PathLike[str] | Scene,
    sensor: Sensor,
    *,
    pixel_size: float | None = None,
    guard: bool = True,
    boundary: str = "reflect",
    chunks: int | tuple[int, int] | None = None,
    margin: int | None = None,
    detectors: int | None = None,
    lines: int | None = None,
    origin: npt.ArrayLike | None = None,
    restored: bool = True,
) -> ChunkedSimulation:
    """`pushbroom.simulate` for images beyond memory: lazy charge and restored images.

    Parameters
    ----------
    image : dask array, ndarray, str, Path or pushbroom.scene.Scene
        (H, W) or (H, W, bands): anything `open_chunked` reads (a zarr store,
        a tiled GeoTIFF, an .npy file, an array), or a scene. float32 stays
        float32, float64 stays float64, float16 becomes float32, integers
        float64 (`pushbroom.simulator.make_plan`'s working dtype).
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
        ``.to_zarr()``, or dask's own functions).  Its ``plan`` is the
        `pushbroom.simulator.Plan` the graph executes (``engine="chunked"``).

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
    DCT-II (reflect) along x, written as rows of constant kx; a rechunk to
    slabs of kx rows; (2) per slab, the transform along y, then in
    sub-blocks of lines the series weights and H(w) of eqs. (18)-(19): the
    half-plane coefficients ``c = S H``, exactly the in-memory values; (3)
    each sub-block into pass 1 of the alias-zone fold
    (`pushbroom.simulation._engine.folding.AliasFold.contributions`),
    accumulated into partial buffers of the rows it touches (and, where
    the charge is not read from the fold, into the charge's first chirp-z
    pass along y); (4) the fold's buffers summed per chunk of rows, then
    put through pass 2 (`AliasFold.rows`) in blocks of output rows, the
    rows of the restored image; (5) the charge: interpolated from the same
    buffers at the lattice's lines (float32, as in memory: the plan's
    charge ``"fold-buffers"``), else the first pass rechunked to blocks of
    lattice lines, each phased and transformed along x. A lattice vector
    along y swaps the axes; a rotated array takes a type-2 NUFFT per slab
    for the charge (summed by a tree) and the low-rank fold. Every slab
    runs once for both outputs. Held between stages: the first stage's
    transform (the size of the image's spectrum), the fold's buffers (and
    the charge's first pass), all chunked (a distributed cluster spills
    them).

    Examples
    --------
    >>> s = Sensor(4.0, 4.0, 4.0, 1.0, 4.0, 4.0)
    >>> r = simulate_chunked(np.full((32, 32), 2.0), s, chunks=8)
    >>> r.charge.shape, r.restored.chunks[0]
    ((8, 8), (8, 8, 8, 8))
    >>> bool(np.allclose(r.charge.compute(), 2.0))
    True
    """
    _check_sensor(sensor)
    if len(sensor.arrays) > 1:
        raise ValueError(f"sensor must have one array out of core (a focal plane of several is simulated in "
                         f"memory), got arrays={sensor.arrays!r}")
    opts = check_run_options(boundary=boundary, guard=guard, restored=restored, pixel_size=pixel_size,
                             detectors=detectors, lines=lines, origin=origin)
    pair = check_chunks(chunks)
    if margin is not None:
        raise ValueError(f"margin no longer applies: the guard-off path is exact, not tiled "
                         f"(leave it out), got margin={margin!r}")
    scene, img, mask, p = _open_input(image, sensor, pixel_size)
    H, W = (int(n) for n in img.shape[:2])
    blk = default_block(sensor, (H, W), pixel_size=p, lines=opts.lines, detectors=opts.detectors, origin=opts.origin)
    if blk.lines < 2 or blk.detectors < 2:
        raise ValueError(
            f"fewer than 2 x 2 samples fit in the {H} x {W} frame at pixel_size {p!r}: "
            f"got {blk.lines} line(s) x {blk.detectors} detector(s); use a larger image or a finer sensor")
    r1, r2 = sensor.lattice_vectors
    if boundary == "reflect":
        _check_block_fits(blk, r1, r2, (H, W), p)
    period = fr.period_shape_for((H, W), boundary)
    rdtype = np.dtype(img.dtype)
    box = fr.guard_box(sensor, period, p).intersect(fr.full_box((H, W), boundary))
    plan = make_plan(sensor, (H, W), pixel_size=p, dtype=rdtype, guard=opts.guard, boundary=boundary,
                     restored=opts.restored, bands=1 if img.ndim == 2 else int(img.shape[2]), block=blk,
                     engine="chunked")
    charge, rest_image = _graphs(img, plan=plan, sensor=sensor, p=p, box=box, chunks=pair, rdtype=rdtype)
    positions = _positions(blk, r1, r2, charge.chunks[0][0])
    charge_mask = restored_mask = None
    if mask is not None:   # the outputs a masked pixel reaches: NaN (`pushbroom.nodata`)
        charge, rest_image, charge_mask, restored_mask = _mask_outputs(charge, rest_image, mask, plan, sensor, p)
    elif scene.nodata is not None:   # declared, and no pixel holds it: the outputs declare it too
        from pushbroom.io.nodata import declared_masks

        charge_mask, restored_mask = declared_masks((blk.lines, blk.detectors), plan.frame if plan.restored else None)
    unit = getattr(sensor, "length_unit", None)
    return ChunkedSimulation(
        charge=charge, positions=positions, restored=rest_image, sensor=sensor, pixel_size=p,
        guard=opts.guard, boundary=boundary, origin=np.array(blk.origin, dtype=float),
        lines=blk.lines, detectors=blk.detectors, lattice_vectors=np.array([r1, r2], dtype=float),
        period_shape=period, band=box if plan.route == "chunked-box" else None,
        input_shape=tuple(int(n) for n in img.shape),
        crs=scene.crs, transform=scene.transform, units=scene.units,
        length_unit=None if unit is None else unit.symbol,
        band_names=tuple(scene.band_names) or None,
        charge_mask=charge_mask, restored_mask=restored_mask,
        nodata_pixels=0 if mask is None else int(np.count_nonzero(mask)), plan=plan)


def _open_input(image: object, sensor: Sensor,
                pixel_size: float | None) -> tuple[Scene, da.Array, np.ndarray | None, float]:
    """``(scene, values, mask, p)``: the values a dask array in the working dtype, nodata filled, checked."""
    from pushbroom.io.scene import open_scene
    from pushbroom.sensor.units import input_pixel_size

    if isinstance(image, np.ndarray) and (image.dtype.kind == "c" or image.dtype.kind not in "biuf"):
        raise ValueError(f"image must be real and numeric, got dtype {image.dtype}")
    scene = open_scene(image, lazy=True)
    sized = input_pixel_size(sensor, scene, pixel_size=pixel_size)
    if sized.warning is not None:
        import warnings

        from pushbroom.sensor.units import PixelSizeWarning

        warnings.warn(sized.warning, PixelSizeWarning, stacklevel=3)   # the caller of simulate_chunked
    p = sized.value
    img = open_chunked(scene.data)
    mask = _in_memory_mask(scene)
    if img.shape[0] < 2 or img.shape[1] < 2:
        raise ValueError(f"image must be at least 2 x 2 pixels, got shape {img.shape}")
    if img.dtype.kind == "c" or img.dtype.kind not in "biuf":
        raise ValueError(f"image must be real and numeric, got dtype {img.dtype}")
    work = working_dtype(img.dtype)
    if img.dtype != work:
        img = img.astype(work)
    _check_fine_enough(sensor, p, p)
    if mask is not None:
        img = _filled(img, mask)
    return scene, img, mask, p


def _graphs(img: da.Array, *, plan: Plan, sensor: Sensor, p: float, box: fr.IndexBox, chunks: tuple[int, int] | None,
            rdtype: np.dtype) -> tuple[da.Array, da.Array | None]:
    """Charge and restored image of every band by the plan's route (bands stacked along a last axis)."""
    import dask.array as da

    run = dict(plan=plan, sensor=sensor, p=p, blk=plan.block, frame=plan.frame, boundary=plan.boundary,
               rdtype=rdtype, chunks=chunks, restored=plan.restored)
    bands = [img] if img.ndim == 2 else [img[:, :, k] for k in range(img.shape[2])]
    if plan.route == "chunked-box":
        parts = [guarded(band, box=box, **run) for band in bands]
    else:
        parts = [exact_off(band, **run) for band in bands]
    if img.ndim == 2:
        return parts[0]
    restored = da.stack([r for _, r in parts], axis=-1) if plan.restored else None
    return da.stack([q for q, _ in parts], axis=-1), restored


def _positions(blk: LatticeBlock, r1: npt.ArrayLike, r2: npt.ArrayLike, lines_per_chunk: int) -> da.Array:
    """``r0 + m r1 + n r2`` as a dask array of blocks of `lines_per_chunk` lines (the charge's)."""
    import dask
    import dask.array as da

    ps, n0 = [], 0
    for nl in chunk_sizes(blk.lines, lines_per_chunk):
        task = dask.delayed(lattice_positions, pure=True)(blk.origin, r1, r2, nl, blk.detectors, n_start=n0)
        ps.append(da.from_delayed(task, (nl, blk.detectors, 2), dtype=np.float64))
        n0 += nl
    return da.concatenate(ps, axis=0)


def _mask_outputs(charge: da.Array, restored: da.Array | None, mask: np.ndarray, plan: Plan, sensor: Sensor,
                  p: float) -> tuple[da.Array, da.Array | None, np.ndarray, np.ndarray | None]:
    """Charge and restored image with NaN where a masked pixel reaches, and those masks (`pushbroom.nodata`)."""
    from pushbroom.io.nodata import output_masks

    blk = plan.block
    r1, r2 = sensor.lattice_vectors
    charge_mask, restored_mask = output_masks(
        mask, sensor, p, guard=plan.guard, boundary=plan.boundary,
        positions=lattice_positions(blk.origin, r1, r2, blk.lines, blk.detectors),
        restored_shape=plan.frame if plan.restored else None)
    return (_masked(charge, charge_mask), None if restored is None else _masked(restored, restored_mask),
            charge_mask, restored_mask)


def _in_memory_mask(scene):
    """The scene's nodata mask as a numpy array (a lazy one computed: one pass), None when nothing is masked."""
    if scene.mask is None:
        return None
    m = scene.mask
    mask = np.asarray(m.compute() if hasattr(m, "dask") else m, dtype=bool)
    if mask.size and mask.all():   # an empty scene: refused by its size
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
