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
import datetime
import hashlib
import json
import math
import shlex
import sys
from pathlib import Path

import numpy as np

import pushbroom
from pushbroom._shared import atomic as _atomic
from pushbroom.sensor import SENSOR_FIELDS

from ._chain import add_radiometry_arguments, apply_radiometry, radiometry_from_args, radiometry_metadata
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

#: Output formats of the images, with the extension each writes.
FORMATS = {"exr": ".exr", "tiff": ".tif", "png16": ".png", "npy": ".npy"}
#: GeoTIFF outputs (optional extra 'geo'), written by pushbroom.geo; extension ".tif": a tiled GeoTIFF, or a
#: Cloud Optimized GeoTIFF
GEOTIFF = "geotiff"
GEOTIFFS = (GEOTIFF, "cog")
BOUNDARIES = ("reflect", "periodic")
#: Every name this command may write into OUTDIR (any format).
IMAGE_STEMS = ("charge", "restored", "charge_dn")
#: Quick-look pictures (`pushbroom.quicklook`), one per image, and what each shows.
QUICKLOOKS = {"charge": "charge_quicklook.png", "restored": "restored_quicklook.png"}
QUICKLOOK_GEOMETRY = {
    "charge": "lines x detectors as stored: row n is line n, column m photosite m (not resampled onto "
              "the ground; positions give where each sample lies)",
    "restored": "the input grid: row and column of the input pixel",
}
OTHER_OUTPUTS = ("positions.npy", "metadata.json", *QUICKLOOKS.values())



def register(sub) -> None:
    p = sub.add_parser(
        "simulate",
        help="image INPUT through a pushbroom sensor: charge, restored image, positions, metadata",
        description="Simulate what a pushbroom sensor sees of INPUT (exact frequency-domain "
        "imaging on the oblique sampling lattice, Gu 1982) and write charge.<ext>, "
        "restored.<ext> (not with --charge-only), positions.npy and metadata.json into OUTDIR. "
        "8-bit PNG/JPEG/TIFF input is taken as sRGB and linearised; 16-bit and float input as linear.",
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
    p.add_argument(
        "--guard-cell", default="parallelogram", metavar="CELL",
        help="cell of the guard and recovery filters: parallelogram (default, the paper's) or voronoi "
        "(the most compact cell, docs/theory.md sec. 9; not with --chunks)",
    )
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
        help="a (lines, 2) .npy or .csv of each line's own motion during its integration (length unit)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress and no summary")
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
def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split())


def _line_vectors(option: str, path: str | None):
    """A (lines, 2) array from a .npy or .csv file (checked by `simulate`), or None."""
    if path is None:
        return None
    try:
        if str(path).lower().endswith(".npy"):
            return np.load(path, allow_pickle=False)
        return np.loadtxt(path, delimiter=",", ndmin=2)
    except (OSError, ValueError) as exc:
        raise UserError(f"--{option} {str(path)!r} cannot be read as a (lines, 2) .npy or .csv: {_one_line(exc)}") from None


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


def previous_outputs(outdir: Path) -> set[str]:
    """The files a previous run wrote into `outdir`: those its ``metadata.json`` lists, and a
    ``simulation.zarr`` store of a ``--chunks`` run. Nothing else of the folder is ever removed."""
    from pushbroom._shared.atomic import manifest_names

    names = manifest_names(outdir)
    from pushbroom._shared.atomic import _read_regular  # a FIFO named zarr.json is never opened

    try:
        attrs = json.loads((_read_regular(outdir / "simulation.zarr" / "zarr.json") or b"{}").decode("utf-8"))
        if "pushbroom_version" in attrs.get("attributes", {}):
            names.add("simulation.zarr")
            names.update(n for n in QUICKLOOKS.values() if (outdir / n).exists())   # written beside it
    except (OSError, ValueError, AttributeError):
        pass
    return names


def _planned_outputs(fmt: str, args) -> list[str]:
    """What this run writes into OUTDIR (known before the work; radiometry adds ``charge_dn``)."""
    looks = [QUICKLOOKS["charge"]] + ([] if args.charge_only else [QUICKLOOKS["restored"]])
    if args.chunks is not None or args.scheduler is not None:
        return ["simulation.zarr", *looks]
    ext = FORMATS.get(fmt, ".tif")
    return [f"charge{ext}"] + ([] if args.charge_only else [f"restored{ext}"]) + list(OTHER_OUTPUTS) + looks


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _command(args: argparse.Namespace) -> str:
    """The command line that reproduces this run (options as resolved)."""
    cmd = ["pushbroom", "simulate", str(args.input), "-o", str(args.outdir)]
    if getattr(args, "preset", None) is not None:
        cmd += ["--preset", str(args.preset)]
    if args.sensor is not None:
        cmd += ["--sensor", str(args.sensor)]
    for name in SENSOR_FIELDS:
        value = getattr(args, name, None)
        if value is not None:
            cmd += ["--" + name.replace("_", "-"), repr(value)]
    if args.pixel_size is not None:   # given, or a preset's default; from a file it is the file's again
        cmd += ["--pixel-size", str(args.pixel_size)]
    cmd += ["--boundary", args.boundary, "--format", args.format]
    for flag in ("no_guard", "charge_only", "linear", "overwrite", "quiet"):
        if getattr(args, flag):
            cmd.append("--" + flag.replace("_", "-"))
    for opt in ("detectors", "lines", "origin", "line_offsets", "line_smear", "reproject", "bands"):
        if getattr(args, opt, None) is not None:
            cmd += ["--" + opt.replace("_", "-"), str(getattr(args, opt))]
    if getattr(args, "guard_cell", "parallelogram") != "parallelogram":
        cmd += ["--guard-cell", args.guard_cell]
    return shlex.join(cmd)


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
        raise UserError(f"INPUT {str(args.input)!r}: {_one_line(exc).replace('pixel_size / --pixel-size', '--pixel-size')}") \
            from None
    if sized.warning is not None:
        print(f"pushbroom simulate: warning: --{sized.warning.replace('pixel_size', 'pixel-size', 1)}", file=sys.stderr)
    if sized.source != "file":
        args.pixel_size = repr(sized.value)
    return sized


def run(args: argparse.Namespace) -> int:
    from pushbroom.scene import check_input_path, open_scene

    from pushbroom.io import write_image

    try:   # before anything opens it: a FIFO's open would block
        check_input_path(args.input)
    except ValueError as exc:
        raise UserError(f"INPUT: {_one_line(exc)}") from None
    chunked = args.chunks is not None or args.scheduler is not None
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
    if args.boundary not in BOUNDARIES:
        raise UserError(f"--boundary must be reflect or periodic, got {args.boundary!r}")
    if args.pixel_size is not None:
        option_number("pixel-size", args.pixel_size, kind="positive")
    bands = _bands(args)
    detectors = option_int("detectors", args.detectors)
    lines = option_int("lines", args.lines)
    origin = _origin(args.origin)
    outdir = Path(args.outdir)
    planned = _planned_outputs(fmt, args)
    _atomic.check_folder(outdir, what="OUTDIR", overwrite=args.overwrite, names=planned,
                         previous=previous_outputs, hint="pass --overwrite to replace")
    try:
        sensor = sensor_from_args(args, default=default_sensor_path())
    except ValueError as exc:
        raise UserError(_one_line(exc)) from None
    input_path = Path(args.input)
    radiometry = radiometry_from_args(args)
    if args.guard_cell not in ("parallelogram", "voronoi"):
        raise UserError(f"--guard-cell must be parallelogram or voronoi, got {args.guard_cell!r}")
    if args.guard_cell != "parallelogram" and (args.chunks is not None or args.scheduler is not None):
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
    if chunked:
        return _run_chunked(args, sensor, detectors=detectors, lines=lines, origin=origin, radiometry=radiometry,
                            bands=bands)

    progress = _Progress(args.quiet)
    # checked again and the temporary folder made now, before the work; staging.file(name) is where
    # each output is written until the commit
    staging = output_folder(outdir, overwrite=args.overwrite, names=planned, previous=previous_outputs)
    try:
        progress.stage("read")
        try:
            scene = open_scene(input_path, bands=bands, linear=args.linear, lazy=False,
                               reproject=getattr(args, "reproject", None))
        except ValueError as exc:
            raise UserError(f"INPUT: {_one_line(exc)}") from None
        sized = _pixel_size(args, sensor, scene)
        pixel_size = sized.value
        data = scene.data
        if scene.mask is not None and fmt == "png16":
            raise UserError(f"INPUT {str(input_path)!r} has {scene.masked_pixels()} nodata pixel(s) and --format "
                            "png16 cannot mark nodata samples (no NaN in PNG): use exr, tiff, geotiff or npy")
        _check_float32_range(data if scene.mask is None else np.where(
            scene.mask if data.ndim == 2 else scene.mask[..., None], 0, data), fmt, input_path)
        nbands = 1 if data.ndim == 2 else data.shape[2]
        if fmt == "png16" and nbands not in (1, 3, 4):
            raise UserError(f"--format png16 holds 1, 3 or 4 bands; INPUT has {nbands}: use exr, tiff or npy")
        checksum = _sha256(input_path)
        progress.done()

        progress.stage("simulate")
        options = dict(pixel_size=pixel_size, guard=not args.no_guard, boundary=args.boundary,
                       detectors=detectors, lines=lines, origin=origin, restored=not args.charge_only,
                       **moved)
        if args.guard_cell != "parallelogram":
            options["guard_cell"] = args.guard_cell
        try:
            result = _simulate(scene, sensor, **options)
        except ValueError as exc:
            raise UserError(_one_line(exc)) from None
        except MemoryError:
            raise UserError(
                f"not enough memory to simulate a {data.shape} {data.dtype} image; use a smaller input"
            ) from None
        progress.done()

        progress.stage("write")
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
        if radiometry is not None:
            dn, negative = apply_radiometry(charge, radiometry, sensor=sensor, args=args)
            files["charge_dn"] = "charge_dn.tif" if fmt in GEOTIFFS else "charge_dn.npy"
        georeference = None
        if fmt in GEOTIFFS:
            georeference = _write_geotiffs(staging.file, files, result, restored, dn, fmt=fmt)
        else:
            if arrays == 1:
                write_image(staging.file(files["charge"]), charge, format=fmt, encoding="linear")
            else:
                _atomic.save_npy(staging.file(files["charge"]), charge)
            if restored is not None:
                write_image(staging.file(files["restored"]), restored, format=fmt, encoding="linear")
            if dn is not None:
                _atomic.save_npy(staging.file(files["charge_dn"]), dn.dn)
        _atomic.save_npy(staging.file(files["positions"]), positions)
        looks, quicklook_meta = _write_quicklooks(staging.file, charge=charge if arrays == 1 else charge[0],
                                                  restored=restored)
        files.update(looks)
        meta = _metadata(args, sensor, result, scene, checksum, files, fmt, charge, restored, positions, sized)
        meta["quicklook"] = quicklook_meta
        meta["radiometry"] = {"applied": False} if dn is None else radiometry_metadata(
            radiometry, dn, sensor=sensor, args=args, negative_fraction=negative)
        if dn is not None and _field(result, "charge_mask") is not None:
            from ._chain import nodata_dn

            meta["radiometry"]["nodata_dn"] = nodata_dn(dn.dn.dtype)
        if georeference is not None:
            meta["georeference"] = georeference
        staging.file(files["metadata"]).write_text(dump_json(meta), encoding="utf-8")
        # the manifest last: a reader that sees metadata.json sees the whole run
        staging.commit([name for key, name in files.items() if key != "metadata"] + [files["metadata"]])
        progress.done()
    except OSError as exc:
        raise staging.error(exc) from None
    finally:
        progress.close()
        staging.discard()

    if not args.quiet:
        lines_, dets = charge.shape[:2] if arrays == 1 else charge.shape[1:3]
        per = "" if arrays == 1 else f"{arrays} arrays x "
        written = [f"{files['charge']} ({per}{lines_} lines x {dets} detectors)"]
        if restored is not None:
            written.append(f"{files['restored']} {restored.shape[0]}x{restored.shape[1]}")
        if "charge_dn" in files:
            written.append(files["charge_dn"])
        written += ["positions.npy", "metadata.json", *looks.values()]
        why = "--charge-only" if args.charge_only else "moved lines are not a lattice"
        note = f" (no restored image: {why})" if restored is None else ""
        print(f"wrote {outdir}/: {', '.join(written)}{note}")
        if scene.georeferenced or sized.source == "file":   # where the ground scale came from
            print(_scale_note(sensor, scene, sized))
        if _field(result, "charge_mask") is not None:
            print(_nodata_note(result))
        if detectors is None and lines is None and origin is None:   # the block simulate chose
            print(block_note(sensor, data.shape, pixel_size=pixel_size, lines=lines_, detectors=dets))
    if _field(result, "charge_mask") is not None and bool(np.all(_field(result, "charge_mask"))):
        print("pushbroom simulate: warning: every charge sample reaches a nodata pixel (all NaN): the footprint "
              "of a sample spans the scene (with the guard filter about 32 lattice steps along each lattice "
              "vector, docs/real-data.md); use a larger scene or --no-guard", file=sys.stderr)
    return 0


def _field(result, name: str):
    """A labelled field of the library's result (georeference, units, bands, nodata masks), None if absent."""
    return getattr(result, name, 0 if name == "nodata_pixels" else None)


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

    cm = np.asarray(_field(result, "charge_mask"))
    text = (f"nodata: {_field(result, 'nodata_pixels')} input pixel(s) masked; charge samples reaching them: "
            f"{masked_fraction_note(int(cm.sum()), cm.size)}")
    if _field(result, "restored_mask") is not None:
        rm = np.asarray(_field(result, "restored_mask"))
        text += f"; restored pixels: {masked_fraction_note(int(rm.sum()), rm.size)} (NaN in the outputs)"
    return text


def _write_geotiffs(path_of, files, result, restored, dn, *, fmt: str) -> dict:
    """charge (and restored, charge_dn) as GeoTIFFs on the scene's georeference; what metadata records of it."""
    from affine import Affine

    from pushbroom import geo

    transform = Affine.identity() if _field(result, "transform") is None else Affine(*_field(result, "transform"))
    crs = _field(result, "crs")
    nodata = float("nan") if _field(result, "charge_mask") is not None else None
    extra = dict(nodata=nodata, band_names=_field(result, "band_names"), units=_field(result, "units"), cog=fmt == "cog")
    geo.write_charge_geotiff(path_of(files["charge"]), result, input_transform=transform, crs=crs, **extra)
    if restored is not None:
        geo.write_restored_geotiff(path_of(files["restored"]), restored, input_transform=transform, crs=crs, **extra)
    charge_t = geo.charge_transform(result.positions, input_transform=transform, pixel_size=result.pixel_size)
    if dn is not None:
        from ._chain import nodata_dn

        geo.write_geotiff(path_of(files["charge_dn"]), dn.dn, crs=crs, transform=charge_t,
                          band_names=_field(result, "band_names"), units="DN", cog=fmt == "cog",
                          nodata=None if nodata is None else nodata_dn(dn.dn.dtype))
    return {
        "crs": crs,
        "input_transform": list(transform)[:6],
        "charge_transform": list(charge_t)[:6],
        "convention": "GDAL corner convention: the centre of charge cell (line n, detector m) "
        "is at (m + 1/2, n + 1/2) and maps to the ground position of r_mn",
        "nodata": "NaN" if nodata is not None else None,
    }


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
        raise UserError(f"INPUT: {_one_line(exc)}") from None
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
        raise UserError(f"{_one_line(exc)}") from None
    client = None
    if args.scheduler is not None:
        from distributed import Client

        try:
            client = Client(args.scheduler, timeout="5s")
        except (OSError, TimeoutError, ValueError) as exc:
            raise UserError(f"--scheduler {args.scheduler!r}: cannot connect ({_one_line(exc)})") from None
    staging = None
    try:
        looks = [QUICKLOOKS["charge"]] + ([] if args.charge_only else [QUICKLOOKS["restored"]])
        staging = output_folder(outdir, overwrite=args.overwrite, names=["simulation.zarr", *looks],
                                previous=previous_outputs)
        built = result.to_zarr(staging.file("simulation.zarr"), progress=not args.quiet, scheduler=client)
        if radiometry is not None:   # no store without what was asked for: all in the temporary folder
            _chunked_radiometry(built, radiometry, sensor=sensor, args=args)
        _chunked_georeference(built, args.input, result)
        _chunked_quicklooks(built, staging.file)
        _consolidate(built)
        staging.commit(["simulation.zarr", *looks])
    except ValueError as exc:
        raise UserError(_one_line(exc)) from None
    except OSError as exc:
        raise (exc if staging is None else staging.error(exc)) from None
    finally:
        if client is not None:
            client.close()
        if staging is not None:
            staging.discard()
    if not args.quiet:
        rest = ("" if result.restored is None
                else f"restored {result.restored.shape[0]}x{result.restored.shape[1]}, ")
        note = " (no restored image: --charge-only)" if result.restored is None else ""
        print(f"wrote {store}: charge ({result.lines} lines x {result.detectors} detectors), {rest}positions{note}")
        if block.get("detectors") is None and block.get("lines") is None and block.get("origin") is None:
            print(block_note(sensor, source.shape, pixel_size=pixel_size, lines=result.lines,
                             detectors=result.detectors))
    return 0


def _write_quicklooks(path_of, **images) -> tuple[dict, dict]:
    """Quick-look PNGs of the images given (None: skipped), each at ``path_of(name)``: their file names and stretches.

    Numpy or dask arrays; a dask array is reduced chunk by chunk (`pushbroom.quicklook`).
    """
    from pushbroom.quicklook import write_quicklook

    files, meta = {}, {}
    for name, image in images.items():
        if image is not None:
            files[f"{name}_quicklook"] = QUICKLOOKS[name]
            meta[name] = {"file": QUICKLOOKS[name], "geometry": QUICKLOOK_GEOMETRY[name],
                          **write_quicklook(path_of(QUICKLOOKS[name]), image, overwrite=True)}
    return files, meta


def _chunked_quicklooks(store: Path, path_of) -> None:
    """Quick-look PNGs of the stored charge and restored image (each at ``path_of(name)``), their
    stretches in the store's ``quicklook`` attribute. Read back from the store and block-averaged chunk by chunk,
    so only the reduced pictures are held in memory."""
    import dask.array as da
    import zarr

    group = zarr.open_group(str(store), mode="r+")
    images = {name: da.from_zarr(group[name]) for name in QUICKLOOKS if name in group}
    _, meta = _write_quicklooks(path_of, **images)
    group.attrs["quicklook"] = meta


def _consolidate(store: Path) -> None:
    """The store's metadata consolidated once it is whole, so that ``xarray.open_zarr(store)`` reads it at once."""
    import warnings

    import zarr

    with warnings.catch_warnings():   # zarr-python keeps it in zarr.json of v3 stores, beyond the specification
        warnings.filterwarnings("ignore", message="Consolidated metadata is currently not part", category=UserWarning)
        zarr.consolidate_metadata(str(store))


def _chunked_radiometry(store: Path, radiometry, *, sensor, args) -> None:
    """Radiometry and noise on the stored charge (as in memory: the charge, lines x detectors, is read
    whole; it is the sensor's samples, far smaller than the input), written as ``charge_dn``."""
    import zarr

    group = zarr.open_group(str(store), mode="r+")
    charge = group["charge"][...]
    dn, negative = apply_radiometry(charge, radiometry, sensor=sensor, args=args)
    dims = ("lines", "detectors", "band")[:dn.dn.ndim]   # as the store's charge, for xarray.open_zarr
    z = group.create_array("charge_dn", shape=dn.dn.shape, dtype=dn.dn.dtype, chunks=group["charge"].chunks,
                           dimension_names=dims)
    z[...] = dn.dn
    group.attrs["radiometry"] = radiometry_metadata(radiometry, dn, sensor=sensor, args=args,
                                                    negative_fraction=negative)


def _chunked_georeference(store: Path, input_path, result) -> None:
    """A georeferenced input: its CRS and transform, and the charge's, as the store's ``georeference`` attribute.

    The same values as ``metadata.json`` of the in-memory command.
    """
    import zarr
    from affine import Affine

    from pushbroom import geo

    if _field(result, "transform") is None:
        return
    transform = Affine(*_field(result, "transform"))
    r0 = np.asarray(result.origin, float)
    r1, r2 = np.asarray(result.lattice_vectors, float)
    corner = np.array([[r0, r0 + r1], [r0 + r2, r0 + r1 + r2]])   # r_00, r_01, r_10, r_11
    charge_t = geo.charge_transform(corner, input_transform=transform, pixel_size=result.pixel_size)
    group = zarr.open_group(str(store), mode="r+")
    group.attrs["georeference"] = {
        "crs": _field(result, "crs"),
        "input_transform": [float(v) for v in list(transform)[:6]],
        "charge_transform": [float(v) for v in list(charge_t)[:6]],
        "convention": "GDAL corner convention: the centre of charge cell (line n, detector m) "
        "is at (m + 1/2, n + 1/2) and maps to the ground position of r_mn; the restored image "
        "has the input's transform",
    }


def _as_list(x):
    return None if x is None else np.asarray(x, dtype=float).tolist()


def _metadata(args, sensor, result, scene, checksum, files, fmt, charge, restored, positions, sized) -> dict:
    from pushbroom import nodata

    r1, r2 = sensor.lattice_vectors
    w1, w2 = sensor.reciprocal_vectors
    pixel_size = sized.value
    clipped = None
    if fmt == "png16":
        clipped = {k: None if v is None else float(np.mean((v < 0) | (v > 1)))
                   for k, v in (("charge", charge), ("restored", restored))}
    linearisation = ("IEC 61966-2-1 sRGB decoding" if scene.encoding == "srgb"
                     else f"PNG power law ({scene.encoding})" if scene.encoding != "linear"
                     else "none (values taken as linear)")
    masks = {}
    if _field(result, "charge_mask") is not None:
        masks = {
            "input_pixels": int(_field(result, "nodata_pixels")),
            "charge_samples": int(np.count_nonzero(_field(result, "charge_mask"))),
            "restored_pixels": None if _field(result, "restored_mask") is None else int(np.count_nonzero(_field(result, "restored_mask"))),
            "value": "NaN",
            "fill": f"nearest valid pixel within {nodata.FILL_REACH} px, else the band's mean of valid pixels",
            "footprint_threshold": nodata.FOOTPRINT_THRESHOLD,
        }
    return {
        "pushbroom_version": pushbroom.__version__,
        "version": pushbroom.__version__,
        "created_utc": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "command": _command(args),
        "input": {
            **scene.metadata(),
            "path": str(args.input),
            "sha256": checksum,
            "channels": list(scene.band_names) + list(scene.dropped),
            "channels_imaged": list(scene.band_names),
            "channels_dropped": list(scene.dropped),
            "linearised": scene.encoding != "linear",
            "linearisation": linearisation,
            "file_pixel_size": scene.pixel_size,
        },
        "pixel_size_source": sized.source,
        "nodata": masks or None,
        "value_units": _field(result, "units"),
        "sensor": sensor.to_dict(),
        "lattice_vectors": {"r1": _as_list(r1), "r2": _as_list(r2)},
        "reciprocal_vectors": {"w1": _as_list(w1), "w2": _as_list(w2)},
        "cell_area": sensor.cell_area,
        "origin": _as_list(getattr(result, "origin", None)),
        "pixel_size": pixel_size,
        "units": (
            "Lengths (sensor lengths, lattice vectors, origin, positions, pixel_size) are in the "
            "sensor's length unit; the input pixel (row, col) has its centre at "
            "x = col * pixel_size, y = row * pixel_size. Reciprocal vectors in cycles per that unit. "
            "Times in the sensor's time unit; angles in degrees. Images hold linear values in the "
            "input's units (value_units: digital numbers with the file's scale and offset for rasters, "
            "[0, 1] for photographs)."
        ),
        "guard": bool(getattr(result, "guard", not args.no_guard)),
        "guard_cell": str(getattr(result, "guard_cell", "parallelogram")),
        "boundary": str(getattr(result, "boundary", args.boundary)),
        "restored": restored is not None,
        "format": fmt,
        "files": files,
        "shapes": {
            "input": list(scene.shape),
            "charge": list(charge.shape),
            "restored": None if restored is None else list(restored.shape),
            "positions": list(positions.shape),
        },
        "axes": {
            "charge": "(lines, detectors[, bands]): line n, photosite m" if len(sensor.arrays) == 1 else
                      "(arrays, lines, detectors[, bands]): array k, line n, photosite m",
            "positions": "(lines, detectors, 2): x, y of sample r_mn = origin + m r1 + n r2"
                         if len(sensor.arrays) == 1 else
                         "(arrays, lines, detectors, 2): x, y of sample origin + d_k + m r1 + n r2",
        },
        "dtype": {
            "charge": str(charge.dtype),
            "restored": None if restored is None else str(restored.dtype),
            "stored": ("float32" if fmt in ("exr", "tiff") else "uint16, value = round(65535 clip(x, 0, 1))"
                       if fmt == "png16" else str(charge.dtype)),
        },
        "value_range": {
            "charge": [float(np.min(charge)), float(np.max(charge))],
            "restored": None if restored is None else [float(np.min(restored)), float(np.max(restored))],
        },
        "clipped_fraction": clipped,
    }


__all__ = ["register", "run", "FORMATS"]
