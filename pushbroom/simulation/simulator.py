"""Exact pushbroom imaging of an input image (Gu 1982, eqs. (4)-(6), (14), (18)-(19)).

`simulate` applies the full transfer function H(w) of the sensor in the
frequency domain and evaluates the result *exactly* at the oblique sampling
lattice ``r_mn = r0 + m r1 + n r2`` of eq. (1): no spatial interpolation.
The input image is one period of a band-limited real scene (docs/theory.md
sec. 6), or, with ``boundary="reflect"``, its half-sample-symmetric extension
is.  `reconstruct` rebuilds an image on a grid from lattice samples with the
recovery filter (the ideal low-pass of the guard cell).

Each run is chosen once by `make_plan` (the route of the restored image,
the method of the charge, the memory estimate and the cost) and executes
that `Plan`; the result keeps it (``result.plan.route``,
``result.plan.describe()``).

Conventions: pixel ``(row, col)`` has its centre at ``x = col p``,
``y = row p`` (``p`` the pixel size); the sensor's lengths are in the unit of
``p``.  See docs/simulator.md for the algorithm, its exactness and its speed.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from pushbroom._shared import memory as _memory
from pushbroom.sensor import Sensor
from pushbroom.sensor.bands import check_bands
from pushbroom.simulation._engine import focal as _focal
from pushbroom.simulation._engine import fourier as _fourier
from pushbroom.simulation._engine import guard_off as _guard_off
from pushbroom.simulation._engine.fourier import IndexBox

# the block, the result type and the plan shared with pushbroom.scale, public here
from pushbroom.simulation._engine.lattice import (  # noqa: F401 - lattice_positions, max_pixel_size: importable here
    BOUNDARIES,
    LatticeBlock,
    _check_block_fits,
    _check_fine_enough,
    _check_sensor,
    _check_value_range,
    check_run_options,
    default_block,
    lattice_positions,
    max_pixel_size,
)
from pushbroom.simulation._engine.plan import Plan, make_plan, working_dtype
from pushbroom.simulation._engine.resources import use
from pushbroom.simulation._engine.result import SimulationResult
from pushbroom.simulation._reconstruct import _infer_lattice, reconstruct  # noqa: F401 - restoration's
from pushbroom.theory import _cells

if TYPE_CHECKING:
    from pushbroom.io.scene import Scene

__all__ = ["simulate", "reconstruct", "SimulationResult", "default_block", "LatticeBlock", "BOUNDARIES", "Plan",
           "make_plan", "check_declared"]


# ---------------------------------------------------------------------------- checks

def _check_image(image) -> tuple[np.ndarray, float]:
    """The image as float32/float64, checked, and a bound on its largest magnitude (for `_check_value_range`)."""
    img = np.asarray(image)
    _check_shape(img.shape)
    if img.dtype.kind == "c":
        raise ValueError(f"image must be real, got dtype {img.dtype}")
    if img.dtype.kind not in "biuf":
        raise ValueError(f"image must be numeric, got dtype {img.dtype}")
    out = img.astype(working_dtype(img.dtype), copy=False)     # float32 and float64 as they are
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
    image: npt.ArrayLike | str | os.PathLike[str],
    sensor: Sensor | Sequence[Sensor],
    *,
    pixel_size: float | None = None,
    guard: bool = True,
    boundary: str = "reflect",
    detectors: int | None = None,
    lines: int | None = None,
    origin: npt.ArrayLike | None = None,
    restored: bool = True,
    guard_cell: str = "parallelogram",
    band_offsets: npt.ArrayLike | None = None,
    line_offsets: npt.ArrayLike | None = None,
    line_smear: npt.ArrayLike | None = None,
    bands: str | int | Sequence[str | int] | None = None,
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
    line_smear : (lines, 2) or (lines, K, 2) array_like, optional
        The line of sight's own motion during line ``n``'s integration (end
        minus start), length unit: ``(lines, 2)``, a straight path
        ``v tau + s_n``; ``(lines, K, 2)``, a path of K straight sub-steps,
        the chords ``s_nk`` of the K equal parts of the integration in time
        order (``Jitter.path``), each adding ``v tau / K``.  Each line's
        transfer is the exact average of its path's plane waves, a
        phase-weighted sum of the sub-steps' sincs (docs/sensors.md, sec. 7).
        ``restored`` is then None.
    bands : str, int or sequence of them, optional
        The bands of a file or DataArray to simulate, by name (a raster's
        band description, else its colour interpretation such as ``red``)
        or 0-based index, in the order given (`pushbroom.scene.open_scene`);
        default every band.

    Returns
    -------
    SimulationResult
        Its ``plan`` is the `Plan` the run executed (``result.plan.route``,
        ``result.plan.describe()``).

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
    motion-free series along its path ``v tau + s_n`` (eqs. (4)-(6)), or
    along each straight sub-step of a ``(lines, K, 2)`` path, by a
    Gauss-Legendre rule exact to 1e-15.

    Examples
    --------
    >>> s = Sensor(4.0, 4.0, 4.0, 1.0, 4.0, 4.0)
    >>> r = simulate(np.full((32, 32), 2.0), s)
    >>> r.charge.shape, bool(np.allclose(r.charge, 2.0)), bool(np.allclose(r.restored, 2.0))
    ((8, 8), True, True)
    """
    from pushbroom.io.scene import open_scene

    check_declared(image, sensor, guard=guard, boundary=boundary, restored=restored)
    scene = open_scene(image, bands=bands, check=False)
    return _simulate_scene(scene, sensor, pixel_size=pixel_size, guard=guard, boundary=boundary,
                          detectors=detectors, lines=lines, origin=origin, restored=restored,
                          guard_cell=guard_cell, band_offsets=band_offsets, line_offsets=line_offsets,
                          line_smear=line_smear)


def _reference_sensor(sensor):
    return sensor[0] if isinstance(sensor, (list, tuple)) and sensor else sensor


#: Image files that are always decoded into memory (their headers declare the decoded samples).
_DECODED_SUFFIXES = (".png", ".jpg", ".jpeg", ".exr")


def check_declared(path: object, sensor: object, *, guard: bool = True, boundary: str = "reflect",
                   restored: bool = True, in_memory: bool = False) -> None:
    """Refuse, before it is decoded, an image file whose header declares more samples than a run can hold.

    A small file can declare 30000 x 30000 samples; the simulation's own
    estimate (`pushbroom._shared.memory.check_simulate`) of the declared
    samples decides, before any pixel is read.

    Parameters
    ----------
    path : object
        The input; anything but a path (an array, a scene) and a path whose header says nothing pass.
    sensor : object
        The sensor (one sensor per band: not checked here, `simulate` checks the decoded image).
    guard, boundary, restored : optional
        As for `simulate`.
    in_memory : bool, default False
        The file will be read into memory whatever its format (the command line's reading);
        otherwise only the formats that are always decoded (PNG, JPEG, EXR) are checked, as TIFF
        and NPY inputs may be read out of core.

    Raises
    ------
    pushbroom._shared.memory.NotEnoughMemory
        (a ValueError) With the estimate and the memory available.
    """
    if not isinstance(path, (str, os.PathLike)) or not isinstance(sensor, Sensor):
        return
    if not in_memory and not os.fspath(path).lower().endswith(_DECODED_SUFFIXES):
        return
    from pushbroom.io import declared_shape

    declared = declared_shape(path)
    if declared is not None and len(declared[0]) in (2, 3):   # another shape: the reader names it
        _memory.check_simulate(declared[0], declared[1], sensor, guard=bool(guard), boundary=boundary,
                               restored=bool(restored))


def _simulate_scene(scene: Scene, sensor: Sensor | Sequence[Sensor], *, pixel_size: float | None = None,
                   **options: Any) -> SimulationResult:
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
    if out.charge_mask is None and scene.nodata is not None:
        out = _declared_masks(out)
    unit = getattr(ref, "length_unit", None)
    return dataclasses.replace(
        out, crs=scene.crs, transform=scene.transform, units=scene.units,
        length_unit=None if unit is None else unit.symbol,
        band_names=tuple(scene.band_names) or None,
        nodata_pixels=0 if scene.mask is None else int(np.count_nonzero(np.asarray(scene.mask))))


def _declared_masks(result):
    """The result of a scene that declares a nodata value no pixel holds (`pushbroom.nodata.declared_masks`)."""
    import dataclasses

    from pushbroom.io import nodata

    charge_mask, restored_mask = nodata.declared_masks(
        np.shape(result.positions)[:-1], None if result.restored is None else np.shape(result.restored)[:2])
    return dataclasses.replace(result, charge_mask=charge_mask, restored_mask=restored_mask)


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

    require("dask", "out-of-core simulation (a dask array, a zarr store or a file path as the image)",
            modules=("dask", "dask.array"))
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
    opts = check_run_options(boundary=boundary, guard=guard, restored=restored, pixel_size=pixel_size,
                             detectors=detectors, lines=lines, origin=origin)
    guard, want_restored, p = opts.guard, opts.restored, opts.pixel_size
    detectors, lines, r0 = opts.detectors, opts.lines, opts.origin
    shape = _check_shape(shape)
    sensors, offsets = check_bands(sensor, band_offsets, shape[2] if len(shape) == 3 else None)
    if per_band:
        sensor = sensors[0]
    _check_fine_enough(sensor, p, pixel_size, guard_cell)
    H, W = shape[:2]
    line_offsets = _focal.check_line_vectors("line_offsets", line_offsets, lines)
    line_smear = _focal.check_line_vectors("line_smear", line_smear,
                                           lines if line_offsets is None else line_offsets.shape[0], path=True)
    moved = line_offsets is not None or line_smear is not None
    if moved or len(sensor.arrays) > 1:
        if per_band or band_offsets is not None or guard_cell != "parallelogram":
            raise ValueError("line_offsets, line_smear and sensors of several arrays do not combine with "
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
                     block=blk, moved_lines=moved,
                     moved_bytes=_focal.moved_points_bytes(sensor, blk, (H, W), p, boundary=boundary, guard=guard,
                                                            line_smear=line_smear) if moved else 0.0)
    return _Run(plan=plan, sensor=sensor, sensors=tuple(sensors), per_band=per_band, offsets=offsets, pixel_size=p,
                line_offsets=line_offsets, line_smear=line_smear)


def _check_memory(plan: Plan) -> None:
    """Refuse a run whose estimated peak (`Plan.memory_bytes`) exceeds what the machine has."""
    shape = plan.frame + ((plan.bands,) if plan.bands > 1 else ())
    _memory.check_simulate_bytes(plan.memory_bytes, shape, plan.input_dtype, guard=plan.guard,
                                 boundary=plan.boundary, restored=plan.restored)


#: An image whose largest magnitude is below this runs scaled by a power of two: the spectrum's weights
#: (1 / (H W), the transfer's small values) would otherwise take its values into the subnormal range,
#: where they keep few significant bits (a constant 5e-324 image gave a charge of 1e-323).
_TINY = 2.0 ** -64


def _execute(image, run: _Run) -> SimulationResult:
    """Run a prepared in-memory simulation (`_prepare`) on the image's values."""
    img, amax = _check_image(image)   # its memory was estimated with the plan, before the scan
    shift = 0
    if amax < _TINY and img.size:     # the bound may have underflowed: the values themselves
        amax = max(-float(img.min()), float(img.max()))
    if 0.0 < amax < _TINY:
        # exact: scaled by 2^shift here and by 2^-shift at the end (the run is linear)
        shift = -math.frexp(amax)[1]
        img, amax = np.ldexp(img, shift).astype(img.dtype, copy=False), math.ldexp(amax, shift)
    out = _simulate_focal_plane(img, run) if run.plan.route == "focal" else _run_bands(img, amax, run)
    if shift:
        out = dataclasses.replace(out, charge=np.ldexp(out.charge, -shift).astype(out.charge.dtype, copy=False),
                                  restored=None if out.restored is None else
                                  np.ldexp(out.restored, -shift).astype(out.restored.dtype, copy=False))
    return out


def _run_bands(img, amax: float, run: _Run) -> SimulationResult:
    """The lattice run of every band of a checked image, each by its plan."""
    plan, sensor, p = run.plan, run.sensor, run.pixel_size
    H, W = img.shape[:2]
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
        plan=plan,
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
        line_offsets=line_offsets, line_smear=line_smear, plan=plan,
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
