"""Exact pushbroom imaging of an input image (Gu 1982, eqs. (4)-(6), (14), (18)-(19)).

`simulate` applies the full transfer function H(w) of the sensor in the
frequency domain and evaluates the result *exactly* at the oblique sampling
lattice ``r_mn = r0 + m r1 + n r2`` of eq. (1): no spatial interpolation.
The input image is one period of a band-limited real scene (docs/theory.md
sec. 6), or, with ``boundary="reflect"``, its half-sample-symmetric extension
is.  `reconstruct` rebuilds an image on a grid from lattice samples with the
recovery filter (the ideal low-pass of the guard cell).

Conventions: pixel ``(row, col)`` has its centre at ``x = col p``,
``y = row p`` (``p`` the pixel size); the sensor's lengths are in the unit of
``p``.  See docs/simulator.md for the algorithm, its exactness and its speed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pushbroom._shared import memory as _memory
from pushbroom.sensor import Sensor
from pushbroom.sensor.bands import check_band_offsets, check_bands
from pushbroom.simulation._engine import focal as _focal
from pushbroom.simulation._engine import fourier as _fourier
from pushbroom.simulation._engine import guard_off as _guard_off
from pushbroom.simulation._engine.fourier import IndexBox
from pushbroom.simulation._engine.plan import Plan, make_plan
from pushbroom.simulation._engine.resources import use

# the block, the result type and the checks shared with pushbroom.scale,
# re-exported under their old names (pushbroom.simulator.SimulationResult, ...)
from pushbroom.simulation._engine.lattice import (
    BOUNDARIES,
    _check_boundary,
    _FIT_TOL,
    LatticeBlock,
    SimulationResult,
    _check_block_fits,
    _check_count,
    _check_fine_enough,
    _check_flag,
    _check_origin,
    _check_pixel_size,
    _check_sensor,
    _check_value_range,
    _extent,
    _max_counts,
    default_block,
    lattice_positions,
    max_pixel_size,
)
from pushbroom.theory import _cells

__all__ = ["simulate", "reconstruct", "SimulationResult", "default_block", "LatticeBlock", "BOUNDARIES"]


#: Relative slack when checking that positions form a lattice in `reconstruct`.
_LATTICE_TOL = 1e-7


# ---------------------------------------------------------------------------- checks

def _check_image(image) -> tuple[np.ndarray, float]:
    """The image as float32/float64, checked, and a bound on its largest magnitude (for `_check_value_range`)."""
    img = np.asarray(image)
    if img.ndim not in (2, 3):
        raise ValueError(f"image must be (H, W) or (H, W, bands), got shape {img.shape}")
    if img.shape[0] < 2 or img.shape[1] < 2 or (img.ndim == 3 and img.shape[2] < 1):
        raise ValueError(f"image must be at least 2 x 2 pixels with one band, got shape {img.shape}")
    if img.dtype.kind == "c":
        raise ValueError(f"image must be real, got dtype {img.dtype}")
    if img.dtype.kind not in "biuf":
        raise ValueError(f"image must be numeric, got dtype {img.dtype}")
    if img.dtype == np.float32 or img.dtype == np.float64:
        out = img
    elif img.dtype.kind == "f" and img.dtype.itemsize < 4:
        out = img.astype(np.float32)
    else:
        out = img.astype(np.float64)
    # one pass where it settles both checks: the sum of squares is finite only
    # if every pixel is, and bounds max |x| from above (amax^2 <= sum x^2; twice
    # the root for the sum's rounding); it settles `_check_value_range` when the
    # bound is below that check's smallest limit (the reflect period 2H x 2W)
    if out.flags.c_contiguous and out.size:
        flat = out.reshape(-1)
        with np.errstate(over="ignore", invalid="ignore"):     # inf / NaN: decided below
            bound = 2.0 * math.sqrt(float(np.dot(flat, flat)))
        H, W = out.shape[:2]
        if bound <= float(np.finfo(out.dtype).max) / (4.0 * H * W * 2.0 * (H + W)):
            return out, bound
    # not finite, or squares beyond the dtype: min and max carry any NaN or Inf
    # and need no image-sized temporary
    lo, hi = float(out.min()), float(out.max())
    if not (np.isfinite(lo) and np.isfinite(hi)):
        bad = ~np.isfinite(out)
        k = int(np.count_nonzero(bad))
        first = tuple(int(i) for i in np.argwhere(bad)[0])
        raise ValueError(f"image must be finite, got {k} NaN/Inf pixel(s) (first at {first})")
    return out, max(-lo, hi)


def _check_finite_outputs(charge, restored) -> None:
    """The outputs are finite for a finite input in range; never hand back NaN/Inf silently."""
    for name, arr in (("charge", charge), ("restored image", restored)):
        # a sum is NaN/Inf if any value is (and needs no array-sized temporary)
        if arr is not None and arr.size and not np.isfinite(np.sum(arr, dtype=np.float64)):  # pragma: no cover
            raise ValueError(f"the simulation overflowed: the {name} holds NaN/Inf values; scale the input down")


# ---------------------------------------------------------------------------- simulate

def simulate(
    image,
    sensor: Sensor,
    *,
    pixel_size: float | None = None,
    guard: bool = True,
    boundary: str = "reflect",
    detectors: int | None = None,
    lines: int | None = None,
    origin=None,
    restored: bool = True,
    guard_cell: str = "parallelogram",
    band_offsets=None,
    line_offsets=None,
    line_smear=None,
    bands=None,
) -> SimulationResult:
    """Image `image` with the pushbroom `sensor`: charge at the lattice, restored image.

    Parameters
    ----------
    image : (H, W) or (H, W, bands) array_like
        Input radiance on a square grid; pixel ``(row, col)`` centred at
        ``(col p, row p)``.  float32 stays float32 (complex64 spectra,
        float32 outputs), float64 stays float64; integer, boolean and float16
        input are converted (integers and booleans to float64, float16 to
        float32).  Bands share one lattice.
        The path of a PNG, JPEG or OpenEXR file is read with
        `pushbroom.io.read_image` (8-bit values sRGB-decoded, alpha dropped)
        and simulated in memory. A dask array, or the path of a zarr store,
        TIFF or .npy file, is simulated out of core
        (`pushbroom.scale.simulate_chunked`): the result's charge, positions
        and restored image are then dask arrays.
        An `xarray.DataArray` (dims ``y, x[, band]``) gives its pixel size,
        transform and CRS from its coordinates (`pushbroom.xarray_io`), and
        is simulated out of core when it is dask-backed.
    sensor : Sensor or sequence of Sensor
        Lengths in the unit of `pixel_size`.  For an ``(H, W, bands)`` image,
        one sensor per band may be given (`pushbroom.bands`): each with its
        own factors (diffraction at its wavelength), photosite size and
        integration time, all on one sampling lattice (same pitch, line
        period, scan speed and angles).
    pixel_size : float, optional
        ``p``: length of one input pixel in the sensor's length unit; default
        1, or a DataArray's coordinate spacing.
    guard : bool, default True
        Apply the guard filter (eq. (13)) before sampling.  A real sensor has
        none: ``guard=False`` samples the aliased scene.
    boundary : {"reflect", "periodic"}, default "reflect"
        ``"periodic"``: the image is one period of the scene.  ``"reflect"``:
        the half-sample-symmetric extension (``2H x 2W``) is the period, which
        keeps a non-periodic photo free of wrap-around ringing; every sample
        must then lie inside the frame.
    detectors, lines : int, optional
        Number of photosites ``m = 0 .. detectors-1`` and lines
        ``n = 0 .. lines-1``; by default as many as fit (see `default_block`).
    origin : (2,) array_like, optional
        ``r0 = r_00`` in image coordinates (length unit); by default the block
        is centred in the frame.
    restored : bool, default True
        Also compute the restored image on the input grid.
        ``restored=False``: charge and positions only, faster (the guard-off
        aliased restored image is most of the cost); the result's
        ``restored`` is then None.
    guard_cell : {"parallelogram", "voronoi"}, default "parallelogram"
        The cell of the guard and recovery filters (docs/theory.md sec. 9):
        the paper's parallelogram ``|w.r1| < 1/2, |w.r2| < 1/2`` or the
        Voronoi cell of the reciprocal lattice.  With the guard, G is the
        cell's indicator; without it, the restored image folds every alias
        into the cell (`theory.fold`).  The charge without the guard does
        not depend on it.  In-memory input only.
    band_offsets : (bands, 2) array_like, optional
        Each band's registration offset ``delta_k`` (x, y, length unit): band
        k is sampled at ``r_mn + delta_k``.  ``positions`` stay the nominal
        ``r_mn``; the default block is sized so that every band's block fits.
        In-memory input only.
    line_offsets : (lines, 2) array_like, optional
        Line-of-sight jitter as data: line ``n`` (of every array) is moved by
        ``(x, y)``, length unit, and its charge is sampled exactly at the moved
        points (``positions`` holds them).  Fixes `lines`.  The moved samples
        are not a lattice, so the result's ``restored`` is None
        (`pushbroom.jitter` makes offsets from a model; docs/sensors.md).
    line_smear : (lines, 2) array_like, optional
        The line of sight's own motion during line ``n``'s integration (end
        minus start), length unit: the photosite's path becomes
        ``v tau + s_n``, a straight path (the approximation: the motion within
        one integration is taken as linear).  ``restored`` is then None.

    Returns
    -------
    SimulationResult

    Raises
    ------
    ValueError
        If `image` is not 2-D or 3-D, smaller than 2 x 2, complex, contains
        NaN/Inf, has values so large that its spectrum would overflow, or is
        a masked array with masked pixels; if `sensor` is not a `Sensor`; if
        `pixel_size` is not
        positive and finite or the input is too coarse (the guard cell must
        lie inside the input's Nyquist square; the message gives the largest
        pixel size that would do); if `boundary`, `guard` or `restored` is
        invalid; if `guard_cell` is not "parallelogram" or "voronoi", or is
        "voronoi" for out-of-core input; if per-band sensors are not Sensors,
        not one per band or not on one lattice, or `band_offsets` is not a
        finite ``(bands, 2)`` array (or is given for a 2-D image, or with
        out-of-core input); if `detectors`/`lines` are not integers >= 2 or `origin` is
        not a finite pair; if fewer than 2x2 samples fit; if the block leaves
        the frame with ``boundary="reflect"``; if a DataArray's coordinates
        are irregular, rotated, not square or disagree with `pixel_size`; if
        `image` names an image file that `pushbroom.io.read_image` cannot
        read; if `line_offsets` or `line_smear` is not a finite
        ``(lines, 2)`` array with one row per line; if moved lines or
        several arrays are asked of an out-of-core input, or together with
        one sensor per band, band offsets or the Voronoi cell.
    pushbroom._shared.memory.NotEnoughMemory
        (a ValueError and a MemoryError) If the run's estimated memory
        exceeds what the machine has available; checked before anything is
        allocated, the message gives both figures.

    Notes
    -----
    The charge is ``q(r_mn) = Re sum_k H(w_k) F_k exp(i 2 pi w_k . r_mn)`` (the
    inverse DFT over numpy ``fftfreq`` indices, ``1/(HW)`` included), H of
    eqs. (18)-(19) from `theory.transfer` (with ``sensor.factors``): the
    moving photosite's integral of eqs. (4)-(6) evaluated in the frequency
    domain.  It is evaluated exactly: two separable Bluestein chirp-z passes
    when ``r1`` or ``r2`` lies along an image axis, a type-2 NUFFT otherwise
    (float64 at 1e-12, float32 on a single-precision grid with float64
    coordinates, docs/simulator.md).
    With the guard filter only the block of indices holding the guard cell is
    transformed; the restored image is eq. (14).  Without it, the restored
    image puts every component at its folded frequency ``w - w_pq`` with the
    phase referred to ``r0`` (docs/theory.md sec. 6): by the alias zones' exact
    shifts and two FFT passes when a lattice vector lies along an axis, by
    zone-wise spreading onto the cell's fine grid for a rotated array (and for
    reflect) in float32, by a type-1 NUFFT for a rotated array in float64;
    read at the lattice points it equals the charge.  A sample at ``r_mn`` sees the scene
    centred at ``r_mn - v tau / 2`` (docs/theory.md sec. 2).

    A sensor of K arrays (``Sensor.arrays``) gives charge
    ``(K, lines, detectors[, bands])`` and positions
    ``(K, lines, detectors, 2)``: array ``k`` samples the same spectrum at
    ``r0 + d_k + m r1 + n r2`` with the exact machinery above, and the guard
    cell and the restored image are those of the union's lattice
    (``Sensor.sampling_vectors``, docs/sensors.md).  Moved lines are sampled
    by a type-2 NUFFT at the exact points; a line's smear averages the
    motion-free series along its path ``v tau + s_n`` (eqs. (4)-(6)) by a
    Gauss-Legendre rule exact to 1e-15.

    Examples
    --------
    >>> s = Sensor(4.0, 4.0, 4.0, 1.0, 4.0, 4.0)
    >>> r = simulate(np.full((32, 32), 2.0), s)
    >>> r.charge.shape, bool(np.allclose(r.charge, 2.0)), bool(np.allclose(r.restored, 2.0))
    ((8, 8), True, True)
    """
    from pushbroom.io.scene import open_scene

    scene = open_scene(image, bands=bands, check=False)
    return simulate_scene(scene, sensor, pixel_size=pixel_size, guard=guard, boundary=boundary,
                          detectors=detectors, lines=lines, origin=origin, restored=restored,
                          guard_cell=guard_cell, band_offsets=band_offsets, line_offsets=line_offsets,
                          line_smear=line_smear)


def _reference_sensor(sensor):
    return sensor[0] if isinstance(sensor, (list, tuple)) and sensor else sensor


def simulate_scene(scene, sensor, *, pixel_size=None, **options) -> SimulationResult:
    """`simulate` of a `pushbroom.scene.Scene`: the pixel size from its georeference, its nodata honoured.

    The one path every input takes (`simulate` opens the scene first).
    Parameters as `simulate`. The result keeps the scene's CRS, transform,
    units and band names; with nodata, `SimulationResult.charge_mask` and
    ``restored_mask`` say which outputs a masked pixel reaches (those hold
    NaN; `pushbroom.nodata`).
    """
    import dataclasses
    import warnings

    from pushbroom.io import nodata
    from pushbroom.sensor.units import PixelSizeWarning, input_pixel_size

    ref = _reference_sensor(sensor)
    _check_sensor(ref)
    ps = input_pixel_size(ref, scene, pixel_size=pixel_size)
    if ps.warning is not None:
        warnings.warn(ps.warning, PixelSizeWarning, stacklevel=3)
    p = ps.value
    if scene.lazy:
        out = _simulate_lazy(scene, sensor, p, options)
    else:
        from pushbroom.io.scene import check_values

        data = scene.data
        run = _prepare(np.shape(data), data.dtype, sensor, p, **options)
        _check_memory(run.plan)       # the estimate before the scan, the scan before the fill
        scene = check_values(scene)
        mask = scene.mask
        if mask is not None:
            _memory.check(float(np.size(data)) * data.dtype.itemsize + 24.0 * mask.size,
                          what=f"filling the {int(np.count_nonzero(mask))} nodata pixels of a {np.shape(data)} image",
                          advice="simulate it out of core (--chunks N)")
            data = nodata.fill(data, mask)
        out = _execute(data, run)
        if mask is not None:
            out = _apply_masks(out, mask, sensor, options)
    unit = getattr(ref, "length_unit", None)
    return dataclasses.replace(
        out, crs=scene.crs, transform=scene.transform, units=scene.units,
        length_unit=None if unit is None else unit.symbol,
        band_names=tuple(scene.band_names) or None,
        nodata_pixels=0 if scene.mask is None else int(np.count_nonzero(np.asarray(scene.mask))))


def _apply_masks(result, mask, sensor, options) -> SimulationResult:
    """The result with every sample and restored pixel that a masked pixel reaches set to NaN."""
    import dataclasses

    from pushbroom.io import nodata

    sensors = list(sensor) if isinstance(sensor, (list, tuple)) else [sensor]
    pos = np.asarray(result.positions, dtype=float)
    shifts = [np.zeros(2)] if result.band_offsets is None else list(np.asarray(result.band_offsets, float))
    charge_mask, restored_mask = None, None
    rshape = None if result.restored is None else result.restored.shape[:2]
    for s in sensors:
        for d in shifts:
            cm, rm = nodata.output_masks(mask, s, result.pixel_size, guard=result.guard, boundary=result.boundary,
                                         positions=pos + d, restored_shape=rshape, guard_cell=result.guard_cell)
            charge_mask = cm if charge_mask is None else (charge_mask | cm)
            if rm is not None:
                restored_mask = rm if restored_mask is None else (restored_mask | rm)
    charge = np.array(result.charge, copy=True)
    charge[charge_mask] = np.nan
    restored = result.restored
    if restored is not None:
        restored = np.array(restored, copy=True)
        restored[restored_mask] = np.nan
    return dataclasses.replace(result, charge=charge, restored=restored, charge_mask=charge_mask,
                               restored_mask=restored_mask)


def _simulate_lazy(scene, sensor, p, options) -> SimulationResult:
    """An out-of-core scene: `pushbroom.scale.simulate_chunked`, lazily."""
    guard_cell = options.get("guard_cell", "parallelogram")
    if guard_cell != "parallelogram":
        raise ValueError(f"guard_cell={guard_cell!r} is for in-memory input; out-of-core input "
                         f"(a dask array or a path) uses the parallelogram cell")
    if isinstance(sensor, (list, tuple)) or options.get("band_offsets") is not None:
        raise ValueError("one sensor per band and band_offsets are for in-memory input; out-of-core "
                         "input (a dask array or a path) takes one Sensor for every band")
    if options.get("line_offsets") is not None or options.get("line_smear") is not None \
            or len(getattr(sensor, "arrays", ())) > 1:
        raise ValueError("line_offsets, line_smear and sensors of several arrays are simulated in memory "
                         "only; pass a numpy array as the image")
    from pushbroom._shared.extras import require
    from pushbroom.simulation.scale import simulate_chunked

    require("dask", "out-of-core simulation (a dask array, a zarr store or a file path as the image)")
    keys = ("guard", "boundary", "detectors", "lines", "origin", "restored")
    return simulate_chunked(scene, sensor, pixel_size=p, **{k: options[k] for k in keys if k in options}).lazy()


@dataclass(frozen=True)
class _Run:
    """One in-memory run, its options checked and its plan made (`_prepare`), before any pixel is read."""

    plan: Plan
    sensor: Sensor
    sensors: tuple
    per_band: bool
    offsets: np.ndarray | None
    pixel_size: float
    line_offsets: np.ndarray | None
    line_smear: np.ndarray | None


def _check_shape(shape) -> tuple[int, ...]:
    shape = tuple(int(n) for n in shape)
    if len(shape) not in (2, 3):
        raise ValueError(f"image must be (H, W) or (H, W, bands), got shape {shape}")
    if shape[0] < 2 or shape[1] < 2 or (len(shape) == 3 and shape[2] < 1):
        raise ValueError(f"image must be at least 2 x 2 pixels with one band, got shape {shape}")
    return shape


def _prepare(
    shape,
    dtype,
    sensor,
    pixel_size: float = 1.0,
    *,
    guard: bool = True,
    boundary: str = "reflect",
    detectors: int | None = None,
    lines: int | None = None,
    origin=None,
    restored: bool = True,
    guard_cell: str = "parallelogram",
    band_offsets=None,
    line_offsets=None,
    line_smear=None,
) -> _Run:
    """The options of an in-memory run checked, its block of lattice points fixed and its `Plan` made."""
    guard_cell = _cells.check_guard_cell(guard_cell)
    per_band = isinstance(sensor, (list, tuple))
    if not per_band:
        _check_sensor(sensor)
    _check_boundary(boundary)
    guard = _check_flag("guard", guard)
    want_restored = _check_flag("restored", restored)
    p = _check_pixel_size(pixel_size)
    detectors = _check_count("detectors", detectors)
    lines = _check_count("lines", lines)
    r0 = _check_origin(origin)
    shape = _check_shape(shape)
    sensors, offsets = check_bands(sensor, band_offsets, shape[2] if len(shape) == 3 else None)
    if per_band:
        sensor = sensors[0]
    _check_fine_enough(sensor, p, pixel_size, guard_cell)
    H, W = shape[:2]
    line_offsets = _focal.check_line_vectors("line_offsets", line_offsets, lines)
    line_smear = _focal.check_line_vectors("line_smear", line_smear,
                                           lines if line_offsets is None else line_offsets.shape[0])
    moved = line_offsets is not None or line_smear is not None
    if moved or len(sensor.arrays) > 1:
        if per_band or band_offsets is not None or guard_cell != "parallelogram":
            raise ValueError("line_offsets, line_smear and sensors of several arrays do not combine yet with "
                             "one sensor per band, band_offsets or guard_cell='voronoi'")
        blk = _focal_block(sensor, (H, W), p, lines, detectors, r0, line_offsets, line_smear)
    else:
        blk = default_block(sensor, (H, W), pixel_size=p, lines=lines, detectors=detectors, origin=r0,
                            offsets=offsets)
        if blk.lines < 2 or blk.detectors < 2:
            raise ValueError(
                f"fewer than 2x2 samples fit in the {H} x {W} frame at pixel_size {p!r}: "
                f"got {blk.lines} line(s) x {blk.detectors} detector(s); use a larger image or a finer sensor"
            )
    plan = make_plan(sensor, (H, W), pixel_size=p, dtype=dtype, guard=guard, boundary=boundary,
                     restored=want_restored, guard_cell=guard_cell, bands=shape[2] if len(shape) == 3 else 1,
                     block=blk, moved_lines=moved)
    return _Run(plan=plan, sensor=sensor, sensors=tuple(sensors), per_band=per_band, offsets=offsets, pixel_size=p,
                line_offsets=line_offsets, line_smear=line_smear)


def _check_memory(plan: Plan) -> None:
    """Refuse a run whose estimated peak (`Plan.memory_bytes`) exceeds what the machine has."""
    H, W = plan.frame
    dims = f"{H} x {W}" + (f" x {plan.bands}" if plan.bands > 1 else "")
    _memory.check(
        plan.memory_bytes,
        what=f"simulating a {dims} {plan.input_dtype.name} image (guard {'on' if plan.guard else 'off'}, "
        f"{plan.boundary}{'' if plan.restored else ', charge only'})",
        advice="simulate it out of core (pushbroom.scale.simulate_chunked; the CLI's --chunks N)"
        + (", without the restored image (restored=False, --charge-only)" if plan.restored else "")
        + " or on a smaller crop",
    )


def _simulate_array(image, sensor, *, pixel_size: float = 1.0, **options) -> SimulationResult:
    """The in-memory engine of `simulate` on an array of values (no nodata)."""
    return _execute(image, _prepare(np.shape(image), np.asarray(image).dtype, sensor, pixel_size, **options))


def _execute(image, run: _Run) -> SimulationResult:
    """Run a prepared in-memory simulation (`_prepare`) on the image's values."""
    plan, sensor, p = run.plan, run.sensor, run.pixel_size
    img, amax = _check_image(image)   # its memory was estimated with the plan, before the scan
    H, W = img.shape[:2]
    if plan.route == "focal":
        return _simulate_focal_plane(img, run)
    blk = plan.block
    r1, r2 = sensor.lattice_vectors
    positions = lattice_positions(blk.origin, r1, r2, blk.lines, blk.detectors)
    blocks = [blk] * len(run.sensors) if run.offsets is None else [
        LatticeBlock(blk.origin + d, blk.lines, blk.detectors) for d in run.offsets]
    if plan.boundary != "periodic":
        for b in blocks:
            _check_block_fits(b, r1, r2, (H, W), p)
    period = _fourier.period_shape_for((H, W), plan.boundary)
    _check_value_range(img, period, amax=amax)
    box = _fourier.guard_box(sensor, period, p, plan.guard_cell) if plan.guard else None
    bands = [img] if img.ndim == 2 else [img[:, :, k] for k in range(img.shape[2])]
    charges, restoreds = [], []
    for band, band_sensor, band_block in zip(bands, run.sensors, blocks):
        # a band of its own sensor or block runs by its own plan (the same choice, for its lattice)
        band_plan = plan if (band_sensor is sensor and band_block is blk) else make_plan(
            band_sensor, (H, W), pixel_size=p, dtype=img.dtype, guard=plan.guard, boundary=plan.boundary,
            restored=plan.restored, guard_cell=plan.guard_cell, block=band_block, resources=plan.resources)
        q, rest = _simulate_band(np.ascontiguousarray(band), band_sensor, p, box, band_plan)
        charges.append(q)
        restoreds.append(rest)
    if img.ndim == 2:
        charge, rest_image = charges[0], restoreds[0]
    else:
        charge = np.stack(charges, axis=-1)
        rest_image = np.stack(restoreds, axis=-1) if plan.restored else None
    _check_finite_outputs(charge, rest_image)
    return SimulationResult(
        charge=charge,
        positions=positions,
        restored=rest_image,
        sensor=sensor,
        pixel_size=p,
        guard=plan.guard,
        boundary=plan.boundary,
        origin=np.array(blk.origin, dtype=float),
        lines=blk.lines,
        detectors=blk.detectors,
        lattice_vectors=np.array([r1, r2], dtype=float),
        period_shape=period,
        guard_cell=plan.guard_cell,
        band_sensors=run.sensors if run.per_band else None,
        band_offsets=run.offsets,
    )


def _focal_block(sensor, frame, p, lines, detectors, r0, line_offsets, line_smear) -> LatticeBlock:
    """The block of a focal plane's arrays (or of moved lines), checked to hold 2 x 2 samples."""
    H, W = frame
    moved = line_offsets if line_offsets is not None else line_smear
    if moved is not None:
        lines = moved.shape[0]
    blk = _focal.focal_block(sensor, (H, W), pixel_size=p, lines=lines, detectors=detectors, origin=r0,
                             line_offsets=line_offsets)
    if blk.lines < 2 or blk.detectors < 2:
        raise ValueError(
            f"fewer than 2x2 samples fit in the {H} x {W} frame at pixel_size {p!r} with the sensor's arrays "
            f"and line offsets: got {blk.lines} line(s) x {blk.detectors} detector(s); use a larger image"
        )
    return blk


def _simulate_focal_plane(img, run: _Run) -> SimulationResult:
    """`simulate` for several arrays or moved lines (`pushbroom.simulation._engine.focal`)."""
    plan, sensor, p = run.plan, run.sensor, run.pixel_size
    line_offsets, line_smear = run.line_offsets, run.line_smear
    H, W = img.shape[:2]
    moved = line_offsets if line_offsets is not None else line_smear
    blk = plan.block
    pos = _focal.positions(sensor, blk, line_offsets)
    if plan.boundary != "periodic":
        _focal.check_fits(pos, (H, W), p, blk)
    period = _fourier.period_shape_for((H, W), plan.boundary)
    box = _fourier.guard_box(sensor, period, p) if plan.guard else None
    want_restored = plan.restored and moved is None
    bands = [img] if img.ndim == 2 else [img[:, :, k] for k in range(img.shape[2])]
    with use(plan.resources):
        outs = [_focal.simulate_focal(np.ascontiguousarray(b), sensor, p, plan.guard, plan.boundary, box, blk, pos,
                                      want_restored, line_offsets, line_smear) for b in bands]
    if img.ndim == 2:
        charge, rest_image = outs[0]
    else:
        charge = np.stack([o[0] for o in outs], axis=-1)
        rest_image = np.stack([o[1] for o in outs], axis=-1) if want_restored else None
    if len(sensor.arrays) == 1:
        charge, pos = charge[0], pos[0]
    r1, r2 = sensor.lattice_vectors
    return SimulationResult(
        charge=charge, positions=pos, restored=rest_image, sensor=sensor, pixel_size=p, guard=plan.guard,
        boundary=plan.boundary, origin=np.array(blk.origin, dtype=float), lines=blk.lines, detectors=blk.detectors,
        lattice_vectors=np.array([r1, r2], dtype=float), period_shape=period,
        line_offsets=line_offsets, line_smear=line_smear,
    )


def _simulate_band(band, sensor, p, box: IndexBox | None, plan: Plan):
    """``(charge, restored)`` of one band by its plan; ``(charge, None)`` without the restored image."""
    blk = plan.block
    if not plan.guard:
        # every frequency reaches the samples: the spectrum is streamed into
        # the charge and the aliased restored image (pushbroom.simulation._engine.guard_off)
        return _guard_off.run(band, sensor, boundary=plan.boundary, pixel_size=p, origin=blk.origin,
                              lines=blk.lines, detectors=blk.detectors, plan=plan)
    r1, r2 = sensor.lattice_vectors
    with use(plan.resources):
        spec = _fourier.half_spectrum(band, boundary=plan.boundary, pixel_size=p, box=box)
        _fourier.apply_transfer(spec, sensor, guard=True, guard_cell=plan.guard_cell)
        q = _fourier.sample_series(spec, origin=blk.origin, r1=r1, r2=r2, lines=blk.lines, detectors=blk.detectors)
        return q, (_fourier.grid_series(spec, band.shape) if plan.restored else None)


# ---------------------------------------------------------------------------- reconstruct

def _infer_lattice(positions):
    pos = np.asarray(positions, dtype=float)
    if pos.ndim != 3 or pos.shape[2] != 2 or pos.shape[0] < 2 or pos.shape[1] < 2:
        raise ValueError(f"positions must be (lines, detectors, 2) with at least 2 x 2 points, got shape {pos.shape}")
    if not np.all(np.isfinite(pos)):
        raise ValueError("positions must be finite, got NaN/Inf")
    N, M = pos.shape[:2]
    r0 = pos[0, 0]
    r1 = (pos[0, -1] - pos[0, 0]) / (M - 1)
    r2 = (pos[-1, 0] - pos[0, 0]) / (N - 1)
    det = r1[0] * r2[1] - r1[1] * r2[0]
    scale = max(np.abs(r1).max(), np.abs(r2).max())
    if abs(det) <= 1e-12 * scale * scale:
        raise ValueError("positions must form a lattice: the first row and column are parallel (collapsed lattice)")
    model = lattice_positions(r0, r1, r2, N, M)
    err = float(np.abs(model - pos).max())
    if err > _LATTICE_TOL * max(scale, float(np.abs(pos).max())):
        raise ValueError(
            f"positions must form a lattice r0 + m r1 + n r2, got a deviation of {err:.3g} "
            f"(length unit) from the lattice through the corners"
        )
    return r0, r1, r2


def reconstruct(charge, positions, shape, *, pixel_size: float = 1.0, periodic: bool | None = None,
                guard_cell: str = "parallelogram", band_offsets=None):
    """Rebuild an image on the grid from lattice samples with the recovery filter.

    Parameters
    ----------
    charge : (lines, detectors[, bands]) or (arrays, lines, detectors[, bands]) array_like
        Samples ``q(r_mn)``; of each array for a focal plane of several.
    positions : (lines, detectors, 2) or (arrays, lines, detectors, 2) array_like
        ``(x, y)`` of each sample, length unit; must be a lattice
        ``r0 + m r1 + n r2`` (inferred from the corners, then checked).
        Several arrays: each a lattice with the same ``r1, r2``, their union
        a lattice (``Sensor.sampling_vectors``), whose recovery filter is used.
    shape : (int, int)
        ``(H, W)`` of the output grid; pixel ``(row, col)`` at ``(col p, row p)``.
    pixel_size : float, default 1
        ``p``, length unit per output pixel.
    periodic : bool or None, default None
        True: sum the periodic images of the block as well; the frame
        ``W p x H p`` must be commensurate with the lattice and the block must
        tile it (one sample per lattice point of the period).  This is the
        exact inverse of sampling a periodic scene band-limited to the cell
        (it matches `simulate`'s ``restored`` with ``boundary="periodic"``).
        False: the finite block only.  None: True exactly when the block
        tiles the frame, False otherwise.
    guard_cell : {"parallelogram", "voronoi"}, default "parallelogram"
        The recovery filter's cell (docs/theory.md sec. 9), as in `simulate`.
    band_offsets : (bands, 2) array_like, optional
        Band k's samples sit at ``positions + band_offsets[k]`` (as
        `simulate` records them); default: every band at `positions`.

    Returns
    -------
    (H, W[, bands]) ndarray
        float32 for float32 charge, float64 otherwise.

    Raises
    ------
    ValueError
        If the shapes disagree, positions are not a lattice, charge is not
        finite, `pixel_size`, `shape`, `periodic` or `guard_cell` is invalid,
        or ``periodic=True`` and the block does not tile the frame.

    Notes
    -----
    The recovery filter is ``G(w) = A rect(w.r1) rect(w.r2)`` (eq. (13));
    its impulse response, in lattice coordinates ``(u, v) = R^{-1} (r - r0)``,
    is ``sinc(u) sinc(v)``, so
    ``f(r) = sum_{n, m} q_mn sinc(u - m) sinc(v - n)``, an exact finite sum
    done as matrix products per block of output rows (two matrix products in
    all when the lattice is rectangular along the image axes).  A finite block truncates
    the infinite sum of eq. (14): the error falls with the distance from the
    block's edge (docs/simulator.md).  With ``periodic=True`` the sum over
    the periodic images is done in the frequency domain: the block's DFT at
    the frame frequencies inside the open cell, times ``A / (H W p^2)``.

    With ``guard_cell="voronoi"`` the impulse response is the transform of
    the hexagon, ``A int_cell exp(i 2 pi w.x) dw``, the sum over the three
    parallelograms that tile it of ``area exp(i 2 pi m.x) sinc(e_a.x)
    sinc(e_b.x)`` (docs/theory.md sec. 9).  It is not separable in lattice
    coordinates, so the finite-block sum costs ``H W M N`` kernel values
    (done in blocks of output rows); the periodic sum is the same frequency
    -domain product over the Voronoi cell's frame frequencies.

    Examples
    --------
    >>> s = Sensor(4.0, 4.0, 4.0, 1.0, 4.0, 4.0)
    >>> r = simulate(np.full((32, 32), 1.0), s, boundary="periodic", origin=(0.0, 0.0))
    >>> f = reconstruct(r.charge, r.positions, (32, 32), periodic=True)
    >>> bool(np.allclose(f, 1.0))
    True

    Several arrays (a quincunx) reconstruct on their union's lattice:

    >>> q = Sensor(4.0, 4.0, 4.0, 1.0, 4.0, 4.0, arrays=((0, 0), (0.5, 0.5)))
    >>> r = simulate(np.full((32, 32), 1.0), q, boundary="periodic", origin=(0.0, 0.0))
    >>> bool(np.allclose(reconstruct(r.charge, r.positions, (32, 32)), 1.0))
    True
    """
    p = _check_pixel_size(pixel_size)
    try:
        H, W = (int(shape[0]), int(shape[1]))
        ok = len(shape) == 2 and H >= 1 and W >= 1
    except (TypeError, ValueError, IndexError):
        ok = False
    if not ok:
        raise ValueError(f"shape must be (H, W) with positive integers, got {shape!r}")
    q = np.asarray(charge)
    if q.dtype.kind not in "biuf":
        raise ValueError(f"charge must be real numbers, got dtype {q.dtype}")
    rdtype = np.float32 if q.dtype == np.float32 else np.float64
    q = q.astype(rdtype, copy=False)
    pos = np.asarray(positions, dtype=float)
    if pos.ndim == 4:
        return _reconstruct_union(q, pos, H, W, p, periodic, rdtype)
    if q.ndim not in (2, 3) or pos.ndim != 3 or q.shape[:2] != pos.shape[:2]:
        raise ValueError(
            f"charge must be (lines, detectors[, bands]) matching positions (lines, detectors, 2), "
            f"got charge shape {q.shape} and positions shape {pos.shape}"
        )
    if not np.all(np.isfinite(q)):
        raise ValueError("charge must be finite, got NaN/Inf")
    guard_cell = _cells.check_guard_cell(guard_cell)
    r0, r1, r2 = _infer_lattice(pos)
    if periodic is None:
        periodic = _tiling_problem(q.shape[0], q.shape[1], r1, r2, H, W, p) is None
    elif not isinstance(periodic, (bool, np.bool_)):
        raise ValueError(f"periodic must be True, False or None, got {periodic!r}")
    bands = [q] if q.ndim == 2 else [q[:, :, k] for k in range(q.shape[2])]
    if band_offsets is None:
        origins = [r0] * len(bands)
    else:
        origins = [r0 + d for d in check_band_offsets(band_offsets, q.shape[2] if q.ndim == 3 else None)]
    if guard_cell == "voronoi":
        fn = _reconstruct_periodic if periodic else _reconstruct_block_voronoi
        outs = [fn(b.astype(np.float64), o, r1, r2, H, W, p, guard_cell="voronoi").astype(rdtype)
                for b, o in zip(bands, origins)]
    else:
        fn = _reconstruct_periodic if periodic else _reconstruct_block
        outs = [fn(b.astype(np.float64), o, r1, r2, H, W, p).astype(rdtype) for b, o in zip(bands, origins)]
    return outs[0] if q.ndim == 2 else np.stack(outs, axis=-1)


def _reconstruct_union(q, pos, H, W, p, periodic, rdtype):
    """`reconstruct` for ``(arrays, lines, detectors[, bands])`` samples: the union's recovery filter."""
    from pushbroom.sensor._arrays import union_basis

    if q.ndim not in (3, 4) or pos.shape[-1] != 2 or q.shape[:3] != pos.shape[:3]:
        raise ValueError(
            f"charge must be (arrays, lines, detectors[, bands]) matching positions (arrays, lines, detectors, 2), "
            f"got charge shape {q.shape} and positions shape {pos.shape}"
        )
    if not np.all(np.isfinite(q)):
        raise ValueError("charge must be finite, got NaN/Inf")
    lat = [_infer_lattice(pk) for pk in pos]
    r1, r2 = lat[0][1], lat[0][2]
    scale = max(np.abs(r1).max(), np.abs(r2).max())
    for _, a1, a2 in lat[1:]:
        if max(np.abs(a1 - r1).max(), np.abs(a2 - r2).max()) > _LATTICE_TOL * scale:
            raise ValueError("positions of every array must form lattices with the same r1 and r2")
    R = np.column_stack([r1, r2])
    st = np.linalg.solve(R, np.array([lk[0] - lat[0][0] for lk in lat]).T).T
    u = union_basis(R, st)
    if u is None:
        raise ValueError(
            f"positions of the {len(lat)} arrays together are not a lattice (offsets {st.round(6).tolist()} in "
            f"lattice units): a lattice with a basis has no single recovery filter; reconstruct one array at a time"
        )
    u1, u2 = u
    N, M = q.shape[1:3]
    if periodic is None:
        periodic = _tiling_problem(N, M, r1, r2, H, W, p) is None
    elif not isinstance(periodic, (bool, np.bool_)):
        raise ValueError(f"periodic must be True, False or None, got {periodic!r}")
    if periodic:
        problem = _tiling_problem(N, M, r1, r2, H, W, p)
        if problem:
            raise ValueError(problem)
    bands = [q] if q.ndim == 3 else [q[..., k] for k in range(q.shape[3])]
    outs = []
    for b in bands:
        b = b.astype(np.float64)
        if periodic:
            # each array's block tiles the frame on (r1, r2); their sum is the union's DFT
            f = sum(_reconstruct_periodic(b[k], lat[k][0], r1, r2, H, W, p, cell=(u1, u2)) for k in range(len(lat)))
        else:
            f = _reconstruct_scattered(b.ravel(), pos.reshape(-1, 2), u1, u2, H, W, p)
        outs.append(f.astype(rdtype))
    return outs[0] if q.ndim == 3 else np.stack(outs, axis=-1)


def _reconstruct_scattered(qv, pts, u1, u2, H, W, p):
    """``sum_j q_j sinc(u_j) sinc(v_j)``, ``(u_j, v_j) = U^{-1} (r - p_j)``: the recovery filter of the
    lattice ``(u1, u2)`` from samples at points of it (a finite block: eq. (14) truncated)."""
    Uinv = np.linalg.inv(np.column_stack([u1, u2]))
    a = pts @ Uinv.T                                   # (J, 2) sample points in union coordinates
    cols = np.arange(W) * p
    out = np.empty((H, W))
    rows_per = max(1, (1 << 21) // max(1, W * qv.size))
    for y0 in range(0, H, rows_per):
        y1 = min(H, y0 + rows_per)
        X, Y = np.meshgrid(cols, np.arange(y0, y1) * p)
        uu = Uinv[0, 0] * X + Uinv[0, 1] * Y
        vv = Uinv[1, 0] * X + Uinv[1, 1] * Y
        K = np.sinc(uu[..., None] - a[:, 0]) * np.sinc(vv[..., None] - a[:, 1])
        out[y0:y1] = K @ qv
    return out


def _reconstruct_block(q, r0, r1, r2, H, W, p):
    N, M = q.shape
    Rinv = np.linalg.inv(np.column_stack([r1, r2]))
    cols = np.arange(W) * p
    m = np.arange(M)
    n = np.arange(N)
    scale = np.abs(Rinv).max()
    if abs(Rinv[0, 1]) <= 1e-14 * scale and abs(Rinv[1, 0]) <= 1e-14 * scale:
        # rectangular lattice along the axes: u depends on x only, v on y only
        Su = np.sinc(Rinv[0, 0] * (cols - r0[0])[:, None] - m)              # (W, M)
        Sv = np.sinc(Rinv[1, 1] * (np.arange(H) * p - r0[1])[:, None] - n)  # (H, N)
        return (Sv @ q) @ Su.T
    out = np.empty((H, W))
    rows_per = max(1, (1 << 21) // max(1, W * max(M, N)))
    for y0 in range(0, H, rows_per):
        y1 = min(H, y0 + rows_per)
        ys = np.arange(y0, y1) * p
        dx = cols[None, :] - r0[0]
        dy = ys[:, None] - r0[1]
        u = Rinv[0, 0] * dx + Rinv[0, 1] * dy           # (rows, W)
        v = Rinv[1, 0] * dx + Rinv[1, 1] * dy
        Su = np.sinc(u[..., None] - m)                 # (rows, W, M)
        Sv = np.sinc(v[..., None] - n)                 # (rows, W, N)
        T = np.einsum("rwm,nm->rwn", Su, q, optimize=True)
        out[y0:y1] = np.einsum("rwn,rwn->rw", T, Sv)
    return out


def _reconstruct_block_voronoi(q, r0, r1, r2, H, W, p, guard_cell="voronoi"):
    """``sum_{n, m} q_mn K(r - r_mn)`` with K the Voronoi cell's impulse response (`_cells.kernel`)."""
    N, M = q.shape
    cell = _cells.voronoi(*np.linalg.inv(np.column_stack([r1, r2])))
    pts = lattice_positions(r0, r1, r2, N, M).reshape(-1, 2)
    qf = q.ravel()
    cols = np.arange(W) * p
    out = np.empty((H, W))
    rows_per = max(1, (1 << 21) // max(1, W * N * M))
    for y0 in range(0, H, rows_per):
        y1 = min(H, y0 + rows_per)
        X = np.broadcast_to(cols[None, :], (y1 - y0, W)).reshape(-1)
        Y = np.broadcast_to((np.arange(y0, y1) * p)[:, None], (y1 - y0, W)).reshape(-1)
        K = _cells.kernel(cell, X[:, None] - pts[None, :, 0], Y[:, None] - pts[None, :, 1])
        out[y0:y1] = (K @ qf).reshape(y1 - y0, W)
    return out


def _tiling_problem(N, M, r1, r2, H, W, p):
    """None when the N x M block tiles the H x W frame (commensurate lattice), else why not."""
    R = np.column_stack([r1, r2])
    Rinv = np.linalg.inv(R)
    # the frame's periods in lattice coordinates must be integers
    P = Rinv @ np.array([[W * p, 0.0], [0.0, H * p]])
    Pi = np.rint(P)
    if np.abs(P - Pi).max() > 1e-6 or abs(round(np.linalg.det(Pi))) != M * N:
        return (
            f"periodic=True needs a lattice commensurate with the {H} x {W} frame whose "
            f"{N} x {M} block tiles it; the frame periods in lattice units are {P.round(6).tolist()}"
        )
    # every block point must be a distinct class modulo the period lattice
    mm, nn = np.meshgrid(np.arange(M), np.arange(N))
    frac = np.linalg.solve(Pi, np.stack([mm.ravel(), nn.ravel()]).astype(float))
    frac -= np.floor(frac + 1e-9)
    d = int(abs(round(np.linalg.det(Pi))))
    keys = np.rint(frac * d).astype(np.int64) % d
    if np.unique(keys[0] * d + keys[1]).size != M * N:
        return f"periodic=True needs the {N} x {M} block to tile the {H} x {W} frame; it repeats lattice points"
    return None


def _reconstruct_periodic(q, r0, r1, r2, H, W, p, guard_cell="parallelogram", cell=None):
    """`cell`: the basis of the lattice whose recovery filter is used (default ``(r1, r2)``;
    one array of a union, whose arrays' results add); `guard_cell` its shape."""
    N, M = q.shape
    R = np.column_stack([r1, r2])
    problem = _tiling_problem(N, M, r1, r2, H, W, p)
    if problem:
        raise ValueError(problem)
    g1, g2 = (r1, r2) if cell is None else cell
    ky = np.fft.fftfreq(H) * H
    kx = np.fft.fftfreq(W) * W
    wy = ky[:, None] / (H * p)
    wx = kx[None, :] / (W * p)
    u1 = wx * g1[0] + wy * g1[1]
    u2 = wx * g2[0] + wy * g2[1]
    if guard_cell == "voronoi":
        w1, w2 = np.linalg.inv(np.column_stack([g1, g2]))
        inside = np.broadcast_to(_cells.inside(_cells.voronoi(w1, w2), wx, wy), u1.shape)
    else:
        inside = (np.abs(u1) < 0.5 - 1e-12) & (np.abs(u2) < 0.5 - 1e-12)
    iy, ix = np.nonzero(inside)
    w1 = (wx * r1[0] + wy * r1[1])[iy, ix]
    w2 = (wx * r2[0] + wy * r2[1])[iy, ix]
    e1 = np.exp(-2j * np.pi * np.outer(w1, np.arange(M)))   # (K, M)
    e2 = np.exp(-2j * np.pi * np.outer(w2, np.arange(N)))   # (K, N)
    ck = np.einsum("kn,nm,km->k", e2, q, e1, optimize=True)
    ck *= np.exp(-2j * np.pi * (wx[0, ix] * r0[0] + wy[iy, 0] * r0[1]))
    A = abs(g1[0] * g2[1] - g1[1] * g2[0])
    Z = np.zeros((H, W), complex)
    Z[iy, ix] = ck * (A / (H * W * p * p))
    return np.fft.ifft2(Z, norm="forward").real
