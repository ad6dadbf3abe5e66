"""``pushbroom simulate``: image an input through a pushbroom sensor, write the results.

Writes into OUTDIR the charge image (one sample per photosite and line,
``charge.<ext>``), the restored image on the input grid (``restored.<ext>``),
the sample positions (``positions.npy``, (lines, detectors, 2): x, y in the
sensor's length unit), quick-look PNGs of the charge and the restored image
(``charge_quicklook.png``, ``restored_quicklook.png``: a percentile stretch,
sRGB 8-bit, recorded in the metadata) and ``metadata.json``; with ``--charge-only`` no
restored image (faster: without the guard filter the aliased restored image
is most of the cost). Everything is written into a temporary folder next to
OUTDIR first and moved into place at the end, under a lock, so a failed or
killed run leaves OUTDIR as it was and two runs never mix their files; with
``--overwrite`` only the files the previous run's ``metadata.json`` lists are
replaced (`pushbroom._shared.atomic.OutputFolder`).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from pushbroom.simulator import BOUNDARIES

from pushbroom._shared import atomic as _atomic
from pushbroom._shared.atomic import one_line

from . import _environment as _env
from . import _simulate_outputs as _out
from ._chain import (
    add_radiometry_arguments,
    apply_radiometry,
    radiometry_from_args,
    radiometry_metadata,
)
from ._common import (
    UserError,
    add_sensor_arguments,
    default_sensor_path,
    dump_json,
    option_int,
    option_number,
    output_folder,
    preset_pixel_size,
    sensor_from_args,
)
from ._explain import block_note
from ._options import add_guard_cell, command, say
from ._simulate_outputs import FORMATS, GEOTIFFS, QUICKLOOKS

if TYPE_CHECKING:
    from pushbroom.radiometry import Radiometry

    from pushbroom import Sensor


def register(sub) -> None:
    p = command(
        sub, "simulate",
        help="image INPUT through a pushbroom sensor: charge, restored image, positions, metadata",
        description="Simulate what a pushbroom sensor sees of INPUT (exact frequency-domain "
        "imaging on the oblique sampling lattice, Gu 1982) and write charge.<ext>, "
        "restored.<ext> (not with --charge-only), positions.npy and metadata.json into OUTDIR. "
        "8-bit PNG/JPEG/TIFF input is taken as sRGB and linearised; 16-bit and float input as linear.",
        json="print what was written (files, shapes, pixel size, the notes on the block and the scale) as JSON",
    )
    p.add_argument("input", metavar="INPUT",
                   help="image or raster: .png .jpg .tif (GeoTIFF, COG) .jp2 and other GDAL rasters, .exr, .npy, "
                   "a zarr store")
    p.add_argument("-o", "--output", dest="outdir", metavar="OUTDIR", required=True, help="output folder")
    add_sensor_arguments(p)
    p.add_argument(
        "--pixel-size", dest="pixel_size", metavar="X", default=None,
        help="input pixel size in the sensor's length unit (default: from a georeferenced INPUT's pixel size "
        "converted to the sensor's unit; for a plain picture 1, or the preset's default_pixel_size; a value "
        "that disagrees with the file is used, with a warning)",
    )
    p.add_argument("--no-guard", action="store_true", help="no guard filter: a real, aliasing sensor")
    add_guard_cell(p, "cell of the guard and recovery filters", note="; not with --chunks")
    p.add_argument(
        "--charge-only", action="store_true",
        help="write the charge, positions and metadata but no restored image: faster (with --no-guard the "
        "aliased restored image is most of the cost)",
    )
    p.add_argument("--boundary", default="reflect", metavar="MODE", help="reflect (default) or periodic")
    p.add_argument(
        "--format", default=None, metavar="FMT",
        help="image format: exr (default), tiff, png16, npy, geotiff (default for a georeferenced INPUT: the "
        "charge image's transform puts each sample at its ground position; needs the 'geo' extra), cog "
        "(a Cloud Optimized GeoTIFF)",
    )
    p.add_argument("--linear", action="store_true",
                   help="a photograph INPUT holds linear values already: no sRGB decoding (rasters are always linear)")
    p.add_argument("--reproject", metavar="CRS",
                   help="warp a georeferenced INPUT to this projected CRS first (e.g. EPSG:32633; GDAL's warper, "
                   "cubic, square pixels): for a scene in a geographic CRS (degrees). Resamples the scene")
    p.add_argument("--bands", metavar="B[,B...]",
                   help="bands of a multi-band INPUT to image, by name (a raster's band descriptions) or 0-based "
                   "index, in this order (default: every band but alpha)")
    p.add_argument("--overwrite", action="store_true", help="replace outputs already in OUTDIR")
    p.add_argument("--detectors", metavar="N", help="photosites per line (default: the largest block in the frame)")
    p.add_argument("--lines", metavar="N", help="number of lines (default: the largest block in the frame)")
    p.add_argument("--origin", metavar="X,Y", help="position of sample (0, 0), in the sensor's length unit")
    p.add_argument(
        "--line-offsets", dest="line_offsets", metavar="FILE",
        help="line-of-sight jitter: a (lines, 2) .npy or .csv of each line's (x, y) offset in the sensor's "
        "length unit (fixes the number of lines; no restored image: the samples are not a lattice)",
    )
    p.add_argument(
        "--line-smear", dest="line_smear", metavar="FILE",
        help="each line's own motion during its integration (length unit): a (lines, 2) .npy or .csv of its "
        "chord, or a (lines, K, 2) .npy of the chords of K equal parts of it (a path: fast jitter blurs as "
        "it should, docs/sensors.md)",
    )
    p.add_argument(
        "--chunks", metavar="N",
        help="out of core, on dask: blocks of N input rows (with --no-guard also slabs of N spectrum columns); "
        "INPUT may then be a zarr store; writes OUTDIR/simulation.zarr chunk by chunk (zarr, "
        "whatever --format; the run's metadata in its attributes)",
    )
    p.add_argument("--scheduler", metavar="ADDRESS", help="with --chunks: a dask.distributed scheduler address")
    add_radiometry_arguments(p)
    p.set_defaults(func=run)


# ---------------------------------------------------------------------- option parsing
def _line_vectors(option: str, path: str | None):
    """A (lines, 2) array from a .npy or .csv file (checked by `simulate`), or None."""
    if path is None:
        return None
    try:
        if str(path).lower().endswith(".npy"):
            return np.load(path, allow_pickle=False)
        return np.loadtxt(path, delimiter=",", ndmin=2)
    except (OSError, ValueError) as exc:
        raise UserError(f"--{option} {str(path)!r} cannot be read as a (lines, 2) .npy or .csv: {one_line(exc)}") from None


def _origin(text: str | None) -> tuple[float, float] | None:
    if text is None:
        return None
    parts = text.split(",")
    try:
        xy = tuple(float(t) for t in parts)
    except ValueError:
        xy = ()
    if len(xy) != 2 or not all(math.isfinite(v) for v in xy):
        raise UserError(f"--origin must be X,Y (two finite numbers), got {text!r}")
    return xy


def _simulate(image, sensor, **options):
    """The library call (a seam the tests can replace); its pixel-size warning was printed already."""
    import warnings

    from pushbroom.units import PixelSizeWarning

    from pushbroom import simulate

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PixelSizeWarning)
        return simulate(image, sensor, **options)


def _refuse_flattened_geotiff(path, *, chunked: bool) -> None:
    """A GeoTIFF INPUT whose georeferencing would be lost for want of the 'geo' extra is refused."""
    from pushbroom.geo import has_geokeys

    from pushbroom._shared.extras import install_command, installed

    if not has_geokeys(path) or installed("geo"):  # the header first: no rasterio import for other inputs
        return
    instead = ("" if chunked else "; or pass --format exr, tiff or npy to simulate its pixels without "
               "georeferencing")
    raise UserError(
        f"INPUT {str(path)!r} is a GeoTIFF; keeping its georeferencing needs the optional extra 'geo' "
        f"(rasterio is not installed): {install_command('geo')}{instead}"
    )


def require_extra(extra: str, feature: str) -> None:
    """`pushbroom._shared.extras.require` as a one-line UserError."""
    from pushbroom._shared.extras import MissingExtra, require

    try:
        require(extra, feature)
    except MissingExtra as exc:
        raise UserError(str(exc)) from None


def _check_float32_range(data: np.ndarray, fmt: str, path: Path) -> None:
    """EXR and TIFF store float32: an input beyond its range would come out as inf."""
    if fmt not in ("exr", "tiff", *GEOTIFFS) or data.dtype.itemsize <= 4:
        return
    top = float(np.finfo(np.float32).max)
    amax = float(np.max(np.abs(data)))
    if amax > top:
        raise UserError(
            f"INPUT {str(path)!r} has values up to {amax:.4g}, beyond the float32 range (|x| <= {top:.4g}) that "
            f"--format {fmt} stores: the outputs would be inf; pass --format npy (float64) or scale the input"
        )


# ---------------------------------------------------------------------- the command
class _Progress:
    """Stage progress on stderr (tqdm), silent with --quiet or without a terminal."""

    STAGES = ("read", "simulate", "write")

    def __init__(self, quiet: bool):
        from tqdm import tqdm

        tqdm.monitor_interval = 0   # no monitor thread: one less thread to start under a limit
        self.bar = tqdm(
            total=len(self.STAGES), file=sys.stderr, leave=False,
            disable=quiet or not sys.stderr.isatty(), bar_format="{desc:<22} {bar} {n}/{total} [{elapsed}]",
        )

    def stage(self, name: str) -> None:
        self.bar.set_description(f"pushbroom: {name}")

    def done(self) -> None:
        self.bar.update(1)

    def close(self) -> None:
        self.bar.close()


def _is_georeferenced(path) -> bool:
    """Whether INPUT is a raster with georeferencing (header only; False without the 'geo' extra)."""
    from pushbroom.scene import GDAL_SUFFIXES, is_georeferenced_raster

    return Path(path).suffix.lower() in GDAL_SUFFIXES and is_georeferenced_raster(path)


def _bands(args):
    """The bands --bands selects (names or 0-based indices), or None."""
    text = getattr(args, "bands", None)
    if text is None:
        return None
    parts = [t.strip() for t in str(text).split(",")]
    if not all(parts):
        raise UserError(f"--bands must be band names or 0-based indices separated by commas, got {text!r}")
    return [int(t) if t.lstrip("-").isdigit() else t for t in parts]


def _pixel_size(args, sensor, scene):
    """The input pixel size in the sensor's unit (`pushbroom.units.input_pixel_size`), a warning on stderr
    when --pixel-size disagrees with the file."""
    from pushbroom.units import input_pixel_size

    given = None if args.pixel_size is None else option_number("pixel-size", args.pixel_size, kind="positive")
    suggested = preset_pixel_size(args)
    try:
        sized = input_pixel_size(sensor, scene, pixel_size=given, default=1.0 if suggested is None else suggested)
    except ValueError as exc:
        raise UserError(f"INPUT {str(args.input)!r}: {one_line(exc).replace('pixel_size / --pixel-size', '--pixel-size')}") \
            from None
    if sized.warning is not None:
        print(f"pushbroom simulate: warning: --{sized.warning.replace('pixel_size', 'pixel-size', 1)}", file=sys.stderr)
    if sized.source != "file":
        args.pixel_size = repr(sized.value)
    return sized


@dataclass(frozen=True)
class _Plan:
    """The checked options of one run, known before any work.

    Parameters
    ----------
    fmt : str
        The image format (a key of `FORMATS`, or one of `GEOTIFFS`).
    outdir : Path
        OUTDIR.
    planned : list of str
        The names the run writes into OUTDIR.
    sensor : pushbroom.Sensor
        The sensor.
    radiometry : pushbroom.radiometry.Radiometry or None
        The radiometry and noise model, None: noise-free.
    block : dict
        ``detectors``, ``lines``, ``origin`` as given (None: the simulator chooses).
    bands : list or None
        The bands of ``--bands``.
    moved : dict
        ``line_offsets`` and ``line_smear`` arrays, those given.
    chunked : bool
        ``--chunks`` or ``--scheduler``: out of core.
    """

    fmt: str
    outdir: Path
    planned: list[str]
    sensor: Sensor
    radiometry: Radiometry | None
    block: dict
    bands: list | None
    moved: dict
    chunked: bool

    @property
    def arrays(self) -> int:
        """The sensor's number of arrays (several: the charge is one .npy)."""
        return len(self.sensor.arrays)


def _format(args: argparse.Namespace, *, chunked: bool) -> str:
    """The output format: --format, else GeoTIFF for a georeferenced INPUT and EXR for others; its extra checked."""
    if args.format is None or chunked:  # a GeoTIFF in, GeoTIFFs out (or its georeference in the store)
        _refuse_flattened_geotiff(args.input, chunked=chunked)
        if args.format is None:
            args.format = "geotiff" if _is_georeferenced(args.input) else "exr"
    fmt = str(args.format).lower()
    if fmt not in FORMATS and fmt not in GEOTIFFS:
        raise UserError(f"--format must be one of {', '.join(FORMATS)}, {', '.join(GEOTIFFS)}, got {args.format!r}")
    if chunked:
        require_extra("dask", "--chunks / --scheduler (out-of-core simulation)")
    elif fmt in GEOTIFFS:
        require_extra("geo", f"--format {fmt}")
    return fmt


#: Bytes each sample of a block given by --lines and --detectors holds at least in memory: its position
#: (two float64), its charge (float64) and the complex spectrum sample it is read from (complex128).
BLOCK_BYTES_PER_SAMPLE = 40


def _check_block_memory(lines: int | None, detectors: int | None) -> None:
    """A block of --lines x --detectors samples that cannot fit in memory is refused before the work."""
    if lines is None or detectors is None:
        return
    from pushbroom._shared import memory as _memory

    try:
        _memory.check(float(lines) * float(detectors) * BLOCK_BYTES_PER_SAMPLE,
                      what=f"the block of {lines} x {detectors} samples (--lines x --detectors)",
                      advice="it is too large; use fewer --lines or --detectors")
    except _memory.NotEnoughMemory as exc:
        raise UserError(str(exc)) from None


def _check_inputs_kept(args: argparse.Namespace, outdir: Path, planned) -> None:
    """Refuse an input (INPUT, --line-offsets, --line-smear) that is, or lies inside, an output this run replaces.

    ``--overwrite`` of a folder that holds the run's own input (its ``charge.exr`` simulated again, its
    ``simulation.zarr`` store) would lose the input at the commit.
    """
    if not outdir.is_dir():
        return
    replaced = set(planned) | _out.previous_outputs(outdir)
    real = Path(os.path.realpath(outdir))
    for option, given in (("INPUT", args.input), ("--line-offsets", getattr(args, "line_offsets", None)),
                          ("--line-smear", getattr(args, "line_smear", None))):
        if given is None:
            continue
        source = Path(os.path.realpath(given))
        hit = next((n for n in sorted(replaced) if source == real / n or real / n in source.parents), None)
        if hit is not None:
            raise UserError(f"{option} {str(given)!r} is {'' if source == real / hit else 'inside '}{hit!r} "
                            f"of OUTDIR {str(outdir)!r}, which this run replaces: write into another OUTDIR "
                            "(or copy the input out first)")


def _plan(args: argparse.Namespace) -> _Plan:
    """Every option checked, OUTDIR too, before the work (a mistake costs no simulation)."""
    from pushbroom.scene import check_input_path

    try:   # before anything opens it: a FIFO's open would block
        check_input_path(args.input)
    except ValueError as exc:
        raise UserError(f"INPUT: {one_line(exc)}") from None
    chunked = args.chunks is not None or args.scheduler is not None
    fmt = _format(args, chunked=chunked)
    if args.boundary not in BOUNDARIES:
        raise UserError(f"--boundary must be reflect or periodic, got {args.boundary!r}")
    if args.pixel_size is not None:
        option_number("pixel-size", args.pixel_size, kind="positive")
    bands = _bands(args)
    block = {"detectors": option_int("detectors", args.detectors), "lines": option_int("lines", args.lines),
             "origin": _origin(args.origin)}
    _check_block_memory(block["lines"], block["detectors"])
    outdir = Path(args.outdir)
    planned = _out.planned_outputs(fmt, args)
    _atomic.check_folder(outdir, what="OUTDIR", overwrite=args.overwrite, names=planned,
                         previous=_out.previous_outputs, hint="pass --overwrite to replace")
    _check_inputs_kept(args, outdir, planned)
    try:
        sensor = sensor_from_args(args, default=default_sensor_path())
    except ValueError as exc:
        raise UserError(one_line(exc)) from None
    radiometry = radiometry_from_args(args)
    if args.guard_cell not in ("parallelogram", "voronoi"):
        raise UserError(f"--guard-cell must be parallelogram or voronoi, got {args.guard_cell!r}")
    if args.guard_cell != "parallelogram" and chunked:
        raise UserError(f"--guard-cell {args.guard_cell} is for in-memory runs; --chunks uses the parallelogram cell")
    moved = {name: _line_vectors(name.replace("_", "-"), getattr(args, name, None))
             for name in ("line_offsets", "line_smear")}
    moved = {k: v for k, v in moved.items() if v is not None}
    arrays = len(sensor.arrays)
    if arrays > 1 and (fmt in GEOTIFFS or radiometry is not None):
        what = f"--format {fmt}" if fmt in GEOTIFFS else "radiometry and noise options"
        raise UserError(f"a sensor of {arrays} arrays is written as charge.npy (arrays, lines, detectors); "
                        f"{what} need a single array: use --format exr, tiff, png16 or npy without them")
    if moved and chunked:
        raise UserError("--line-offsets and --line-smear are simulated in memory only: drop --chunks")
    if getattr(args, "reproject", None) is not None and chunked:
        raise UserError("--reproject reads the scene in memory: drop --chunks, or reproject the file first "
                        "(gdalwarp -t_srs CRS -r cubic IN OUT)")
    if arrays > 1:   # the charge of several arrays is one .npy
        planned = ["charge.npy" if n == f"charge{FORMATS.get(fmt, '.tif')}" else n for n in planned]
    return _Plan(fmt=fmt, outdir=outdir, planned=planned, sensor=sensor, radiometry=radiometry, block=block,
                 bands=bands, moved=moved, chunked=chunked)


def _dependencies(args: argparse.Namespace, plan: _Plan) -> list[str]:
    """The groups of dependencies of this run (`pushbroom_cli._environment.GROUPS`)."""
    from pushbroom.scene import GDAL_SUFFIXES

    groups = ["fft", "scipy", "images", "simulation"]
    if plan.fmt in GEOTIFFS or Path(args.input).suffix.lower() in GDAL_SUFFIXES:
        groups.append("geo")
    if plan.chunked:
        groups += ["dask"] + (["distributed"] if args.scheduler is not None else [])
    return groups


def run(args: argparse.Namespace) -> int:
    plan = _plan(args)
    _env.load(*_dependencies(args, plan))   # every import now: a limit stops the run before any temporary
    if plan.chunked:
        return _run_chunked(args, plan.sensor, radiometry=plan.radiometry, bands=plan.bands, **plan.block)
    progress = _Progress(args.quiet)
    # checked again and the temporary folder made now, before the work; staging.file(name) is where
    # each output is written until the commit
    staging = output_folder(plan.outdir, overwrite=args.overwrite, names=plan.planned,
                            previous=_out.previous_outputs)
    try:
        progress.stage("read")
        scene, sized = _read_scene(args, plan)
        checksum = _out.sha256(Path(args.input))
        progress.done()
        progress.stage("simulate")
        result = _simulate_scene(args, plan, scene, sized.value)
        progress.done()
        progress.stage("write")
        files = _write_outputs(args, plan, staging, result, scene=scene, sized=sized, checksum=checksum)
        progress.done()
    except OSError as exc:
        raise staging.error(exc) from None
    finally:
        progress.close()
        staging.discard()
    _report(args, *_summary(args, plan, result, files, scene=scene, sized=sized))
    if _out.field(result, "charge_mask") is not None and bool(np.all(_out.field(result, "charge_mask"))):
        print("pushbroom simulate: warning: every charge sample reaches a nodata pixel (all NaN): the footprint "
              "of a sample spans the scene (with the guard filter about 32 lattice steps along each lattice "
              "vector, docs/real-data.md); use a larger scene or --no-guard", file=sys.stderr)
    return 0


def _read_scene(args: argparse.Namespace, plan: _Plan):
    """INPUT as a scene (`pushbroom.scene.open_scene`) and its pixel size, checked against the format."""
    from pushbroom.scene import open_scene
    from pushbroom.simulator import check_declared

    input_path, fmt = Path(args.input), plan.fmt
    try:
        check_declared(input_path, plan.sensor, guard=not args.no_guard, boundary=args.boundary,
                       restored=not args.charge_only, in_memory=True)
        scene = open_scene(input_path, bands=plan.bands, linear=args.linear, lazy=False,
                           reproject=getattr(args, "reproject", None))
    except ValueError as exc:
        raise UserError(f"INPUT: {one_line(exc)}") from None
    sized = _pixel_size(args, plan.sensor, scene)
    data = scene.data
    if scene.mask is not None and fmt == "png16":
        raise UserError(f"INPUT {str(input_path)!r} has {scene.masked_pixels()} nodata pixel(s) and --format "
                        "png16 cannot mark nodata samples (no NaN in PNG): use exr, tiff, geotiff or npy")
    _check_float32_range(data if scene.mask is None else np.where(
        scene.mask if data.ndim == 2 else scene.mask[..., None], 0, data), fmt, input_path)
    nbands = 1 if data.ndim == 2 else data.shape[2]
    if fmt == "png16" and nbands not in (1, 3, 4):
        raise UserError(f"--format png16 holds 1, 3 or 4 bands; INPUT has {nbands}: use exr, tiff or npy")
    lo, hi = (float(np.min(data)), float(np.max(data))) if fmt == "png16" and data.size else (0.0, 1.0)
    if lo < 0 or hi > 1:
        raise UserError(f"INPUT {str(input_path)!r} holds values in [{lo:.6g}, {hi:.6g}] and --format png16 "
                        "stores [0, 1] (value = code / 65535), so it would clip them: use exr, tiff, geotiff or npy")
    return scene, sized


def _simulate_scene(args: argparse.Namespace, plan: _Plan, scene, pixel_size: float):
    """The simulation of the scene (through the seam `_simulate`), its errors as one line."""
    options = dict(pixel_size=pixel_size, guard=not args.no_guard, boundary=args.boundary,
                   restored=not args.charge_only, **plan.block, **plan.moved)
    if args.guard_cell != "parallelogram":
        options["guard_cell"] = args.guard_cell
    try:
        return _simulate(scene, plan.sensor, **options)
    except ValueError as exc:
        raise UserError(one_line(exc)) from None
    except MemoryError:
        given = plan.block["lines"] is not None or plan.block["detectors"] is not None
        what = (f"a block of {plan.block['lines'] or 'the default'} lines x {plan.block['detectors'] or 'the default'} "
                "detectors (--lines, --detectors) of " if given else "")
        shape = " x ".join(str(n) for n in scene.data.shape)
        raise UserError(f"not enough memory to simulate {what}a {shape} {scene.data.dtype} image; use "
                        f"{'fewer --lines or --detectors' if given else 'a smaller input or --chunks N'}") from None


def _write_outputs(args, plan: _Plan, staging, result, *, scene, sized, checksum: str) -> dict:
    """Every output into the temporary folder, metadata.json last, then the commit; the names written."""
    from pushbroom.io import write_image

    fmt, sensor, arrays = plan.fmt, plan.sensor, plan.arrays
    charge = np.asarray(result.charge)
    restored = None if result.restored is None else np.asarray(result.restored)
    positions = np.asarray(result.positions, dtype=np.float64)
    ext = FORMATS.get(fmt, ".tif")
    # several arrays: one (arrays, lines, detectors[, bands]) array, which no image format holds
    files = {"charge": f"charge{ext}" if arrays == 1 else "charge.npy"}
    if restored is not None:
        files["restored"] = f"restored{ext}"
    files.update(positions="positions.npy", metadata="metadata.json")
    dn = None
    if plan.radiometry is not None:
        dn, negative = apply_radiometry(charge, plan.radiometry, sensor=sensor, args=args)
        files["charge_dn"] = "charge_dn.tif" if fmt in GEOTIFFS else "charge_dn.npy"
    georeference = None
    if fmt in GEOTIFFS:
        georeference = _out.write_geotiffs(staging.file, files, result, restored, dn, fmt=fmt)
    else:
        if arrays == 1:
            write_image(staging.file(files["charge"]), charge, format=fmt, encoding="linear")
        else:
            _atomic.save_npy(staging.file(files["charge"]), charge)
        if restored is not None:
            write_image(staging.file(files["restored"]), restored, format=fmt, encoding="linear")
        if dn is not None:
            _atomic.save_npy(staging.file(files["charge_dn"]), dn.dn)
        georeference = _out.georeference(result)   # the files hold none: metadata.json keeps it
    _atomic.save_npy(staging.file(files["positions"]), positions)
    looks, quicklook_meta = _out.write_quicklooks(staging.file, charge=charge if arrays == 1 else charge[0],
                                                  restored=restored)
    files.update(looks)
    meta = _out.metadata(args, sensor, result, scene, checksum, files, fmt, charge, restored, positions, sized)
    meta["quicklook"] = quicklook_meta
    meta["radiometry"] = {"applied": False} if dn is None else radiometry_metadata(
        plan.radiometry, dn, sensor=sensor, args=args, negative_fraction=negative)
    if dn is not None and _out.field(result, "charge_mask") is not None:
        from ._chain import nodata_dn

        meta["radiometry"]["nodata_dn"] = nodata_dn(dn.dn.dtype)
    if georeference is not None:
        meta["georeference"] = georeference
    staging.file(files["metadata"]).write_text(dump_json(meta), encoding="utf-8")
    # the manifest last: a reader that sees metadata.json sees the whole run
    staging.commit([name for key, name in files.items() if key != "metadata"] + [files["metadata"]])
    return files


def _summary(args, plan: _Plan, result, files: dict, *, scene, sized) -> tuple[dict, list[str]]:
    """What the run wrote: the ``--json`` document, and the same as the human output's lines."""
    charge, restored, arrays = result.charge, result.restored, plan.arrays
    lines_, dets = charge.shape[:2] if arrays == 1 else charge.shape[1:3]
    per = "" if arrays == 1 else f"{arrays} arrays x "
    looks = [files[k] for k in ("charge_quicklook", "restored_quicklook") if k in files]
    written = [f"{files['charge']} ({per}{lines_} lines x {dets} detectors)"]
    if restored is not None:
        written.append(f"{files['restored']} {restored.shape[0]}x{restored.shape[1]}")
    if "charge_dn" in files:
        written.append(files["charge_dn"])
    written += ["positions.npy", "metadata.json", *looks]
    why = None if restored is not None else "--charge-only" if args.charge_only else "moved lines are not a lattice"
    note = "" if why is None else f" (no restored image: {why})"
    notes = []
    if scene.georeferenced or sized.source == "file":   # where the ground scale came from
        notes.append(_scale_note(plan.sensor, scene, sized))
    if _out.field(result, "charge_mask") is not None:
        notes.append(_nodata_note(result))
    if all(v is None for v in plan.block.values()):   # the block simulate chose
        notes.append(block_note(plan.sensor, scene.data.shape, pixel_size=sized.value, lines=lines_, detectors=dets))
    doc = {"outdir": str(plan.outdir), "files": files, "written": [str(plan.outdir / n) for n in files.values()],
           "arrays": arrays, "lines": int(lines_), "detectors": int(dets), "charge_shape": list(charge.shape),
           "restored_shape": None if restored is None else list(restored.shape), "no_restored_image": why,
           "pixel_size": sized.value, "pixel_size_source": sized.source, "notes": notes}
    return doc, [f"wrote {plan.outdir}/: {', '.join(written)}{note}", *notes]


def _report(args: argparse.Namespace, doc: dict, lines: list[str]) -> None:
    """The summary: `doc` as JSON with ``--json``, else `lines` (none with ``-q``)."""
    if args.json:
        print(dump_json(doc), end="")
    for line in lines:
        say(args, line)


def _scale_note(sensor, scene, sized) -> str:
    """One line: the input pixel size the run used and where it came from, and the detector step on the ground."""
    from pushbroom.units import ground_step

    unit = sensor.length_unit
    sym = "(the sensor's unit)" if unit is None else unit.symbol
    where = {"given": "given (--pixel-size)", "input pixels": "the sensor is in input pixels",
             "scene": "the scene's own pixel spacing", "default": "default"}.get(sized.source)
    if sized.source == "file":
        where = f"from the file's {scene.ground_pixel_size:.6g} m pixels"
    text = f"input pixel size {sized.value:.6g} {sym} ({where})"
    metres = ground_step(sensor, sized.value, scene)
    if metres is not None:
        text += f"; detector pitch on the ground {sensor.pitch * metres:.6g} m"
    return text


def _nodata_note(result) -> str:
    from pushbroom.nodata import masked_fraction_note

    cm = np.asarray(_out.field(result, "charge_mask"))
    text = (f"nodata: {_out.field(result, 'nodata_pixels')} input pixel(s) masked; charge samples reaching them: "
            f"{masked_fraction_note(int(cm.sum()), cm.size)}")
    if _out.field(result, "restored_mask") is not None:
        rm = np.asarray(_out.field(result, "restored_mask"))
        text += f"; restored pixels: {masked_fraction_note(int(rm.sum()), rm.size)} (NaN in the outputs)"
    return text


def _run_chunked(args, sensor, *, radiometry, **block) -> int:
    """``--chunks``: `pushbroom.scale.simulate_chunked`, written to OUTDIR/simulation.zarr."""
    from pushbroom.scene import open_scene

    from pushbroom import scale

    chunks = option_int("chunks", args.chunks)
    outdir = Path(args.outdir)
    store = outdir / "simulation.zarr"
    bands = block.pop("bands", None)
    try:
        scene = open_scene(args.input, bands=bands, linear=args.linear)   # a path of any kind, out of core
    except ValueError as exc:
        raise UserError(f"INPUT: {one_line(exc)}") from None
    sized = _pixel_size(args, sensor, scene)
    pixel_size = sized.value
    source = scene
    try:
        import warnings

        from pushbroom.units import PixelSizeWarning

        with warnings.catch_warnings():   # printed by _pixel_size already
            warnings.simplefilter("ignore", PixelSizeWarning)
            result = scale.simulate_chunked(source, sensor, pixel_size=pixel_size,
                                            guard=not args.no_guard, boundary=args.boundary, chunks=chunks,
                                            restored=not args.charge_only, **block)
    except ValueError as exc:
        raise UserError(f"{one_line(exc)}") from None
    client = None
    if args.scheduler is not None:
        from distributed import Client

        try:
            client = Client(args.scheduler, timeout="5s")
        except (OSError, TimeoutError, ValueError) as exc:
            raise UserError(f"--scheduler {args.scheduler!r}: cannot connect ({one_line(exc)})") from None
    staging = None
    try:
        looks = [QUICKLOOKS["charge"]] + ([] if args.charge_only else [QUICKLOOKS["restored"]])
        staging = output_folder(outdir, overwrite=args.overwrite, names=["simulation.zarr", *looks],
                                previous=_out.previous_outputs)
        built = result.to_zarr(staging.file("simulation.zarr"), progress=not args.quiet, scheduler=client)
        if radiometry is not None:   # no store without what was asked for: all in the temporary folder
            _out.chunked_radiometry(built, radiometry, sensor=sensor, args=args)
        _out.chunked_georeference(built, args.input, result)
        _out.chunked_quicklooks(built, staging.file)
        _out.consolidate(built)
        staging.commit(["simulation.zarr", *looks])
    except ValueError as exc:
        raise UserError(one_line(exc)) from None
    except OSError as exc:
        raise (exc if staging is None else staging.error(exc)) from None
    finally:
        if client is not None:
            client.close()
        if staging is not None:
            staging.discard()
    restored = None if result.restored is None else list(result.restored.shape)
    rest = "" if restored is None else f"restored {restored[0]}x{restored[1]}, "
    note = " (no restored image: --charge-only)" if restored is None else ""
    notes = []
    if all(block.get(k) is None for k in ("detectors", "lines", "origin")):
        notes.append(block_note(sensor, source.shape, pixel_size=pixel_size, lines=result.lines,
                                detectors=result.detectors))
    files = {"store": "simulation.zarr", **{f"{k}_quicklook": v for k, v in QUICKLOOKS.items()
                                            if k == "charge" or not args.charge_only}}
    doc = {"outdir": str(outdir), "files": files, "written": [str(outdir / n) for n in files.values()],
           "arrays": 1, "lines": int(result.lines), "detectors": int(result.detectors), "restored_shape": restored,
           "no_restored_image": None if restored is not None else "--charge-only", "pixel_size": pixel_size,
           "pixel_size_source": sized.source, "notes": notes}
    wrote = f"wrote {store}: charge ({result.lines} lines x {result.detectors} detectors), {rest}positions{note}"
    _report(args, doc, [wrote, *notes])
    return 0


__all__ = ["register", "run", "FORMATS"]
