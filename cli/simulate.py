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
replaced (`pushbroom._atomic.OutputFolder`).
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
from pushbroom import _atomic
from pushbroom.sensor import SENSOR_FIELDS

from ._chain import add_radiometry_arguments, apply_radiometry, input_georeference, radiometry_from_args, \
    radiometry_metadata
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
#: GeoTIFF output (optional extra 'geo'), written by pushbroom.geo; extension ".tif"
GEOTIFF = "geotiff"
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
    p.add_argument("input", metavar="INPUT", help="image: .png .jpg .tif .exr .npy")
    p.add_argument("-o", "--output", dest="outdir", metavar="OUTDIR", required=True, help="output folder")
    add_sensor_arguments(p)
    p.add_argument(
        "--pixel-size", dest="pixel_size", metavar="X", default=None,
        help="input pixel size in the sensor's length unit (default 1: sensor lengths in input pixels; "
        "with --preset, the preset's default_pixel_size, see 'pushbroom presets')",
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
        help="image format: exr (default), tiff, png16, npy, geotiff (default for a GeoTIFF INPUT: the charge "
        "image's transform puts each sample at its ground position; needs the 'geo' extra)",
    )
    p.add_argument("--linear", action="store_true", help="INPUT holds linear values already: no sRGB decoding")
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
    from pushbroom._atomic import manifest_names

    names = manifest_names(outdir)
    try:
        attrs = json.loads((outdir / "simulation.zarr" / "zarr.json").read_text(encoding="utf-8"))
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
    cmd += ["--pixel-size", str(args.pixel_size), "--boundary", args.boundary, "--format", args.format]
    for flag in ("no_guard", "charge_only", "linear", "overwrite", "quiet"):
        if getattr(args, flag):
            cmd.append("--" + flag.replace("_", "-"))
    for opt in ("detectors", "lines", "origin", "line_offsets", "line_smear"):
        if getattr(args, opt, None) is not None:
            cmd += ["--" + opt.replace("_", "-"), str(getattr(args, opt))]
    if getattr(args, "guard_cell", "parallelogram") != "parallelogram":
        cmd += ["--guard-cell", args.guard_cell]
    return shlex.join(cmd)


def _simulate(image, sensor, **options):
    """The library call (a seam the tests can replace)."""
    from pushbroom import simulate

    return simulate(image, sensor, **options)


def _refuse_flattened_geotiff(path, *, chunked: bool) -> None:
    """A GeoTIFF INPUT whose georeferencing would be lost for want of the 'geo' extra is refused."""
    from pushbroom._extras import install_command, installed
    from pushbroom.geo import has_geokeys

    if not has_geokeys(path) or installed("geo"):  # the header first: no rasterio import for other inputs
        return
    instead = ("" if chunked else "; or pass --format exr, tiff or npy to simulate its pixels without "
               "georeferencing")
    raise UserError(
        f"INPUT {str(path)!r} is a GeoTIFF; keeping its georeferencing needs the optional extra 'geo' "
        f"(rasterio is not installed): {install_command('geo')}{instead}"
    )


def require_extra(extra: str, feature: str) -> None:
    """`pushbroom._extras.require` as a one-line UserError."""
    from pushbroom._extras import MissingExtra, require

    try:
        require(extra, feature)
    except MissingExtra as exc:
        raise UserError(str(exc)) from None


def _check_float32_range(data: np.ndarray, fmt: str, path: Path) -> None:
    """EXR and TIFF store float32: an input beyond its range would come out as inf."""
    if fmt not in ("exr", "tiff", GEOTIFF) or data.dtype.itemsize <= 4:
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


def run(args: argparse.Namespace) -> int:
    from pushbroom.io import read_image, write_image

    chunked = args.chunks is not None or args.scheduler is not None
    if args.format is None or chunked:  # a GeoTIFF in, GeoTIFFs out (or its georeference in the store)
        from pushbroom.geo import is_geotiff

        _refuse_flattened_geotiff(args.input, chunked=chunked)
        if args.format is None:
            args.format = "geotiff" if is_geotiff(args.input) else "exr"
    fmt = str(args.format).lower()
    if fmt not in FORMATS and fmt != GEOTIFF:
        raise UserError(f"--format must be one of {', '.join(FORMATS)}, {GEOTIFF}, got {args.format!r}")
    if chunked:
        require_extra("dask", "--chunks / --scheduler (out-of-core simulation)")
    elif fmt == GEOTIFF:
        require_extra("geo", "--format geotiff")
    if args.boundary not in BOUNDARIES:
        raise UserError(f"--boundary must be reflect or periodic, got {args.boundary!r}")
    if args.pixel_size is None:  # a preset is in physical units: take its suggested input pixel
        suggested = preset_pixel_size(args)
        args.pixel_size = "1" if suggested is None else repr(suggested)
    pixel_size = option_number("pixel-size", args.pixel_size, kind="positive")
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
    if arrays > 1 and (fmt == GEOTIFF or radiometry is not None):
        what = "--format geotiff" if fmt == GEOTIFF else "radiometry and noise options"
        raise UserError(f"a sensor of {arrays} arrays is written as charge.npy (arrays, lines, detectors); "
                        f"{what} need a single array: use --format exr, tiff, png16 or npy without them")
    if moved and chunked:
        raise UserError("--line-offsets and --line-smear are simulated in memory only: drop --chunks")
    if arrays > 1:   # the charge of several arrays is one .npy
        planned = ["charge.npy" if n == f"charge{FORMATS.get(fmt, '.tif')}" else n for n in planned]
    if chunked:
        return _run_chunked(args, sensor, pixel_size=pixel_size, detectors=detectors, lines=lines,
                            origin=origin, radiometry=radiometry)

    progress = _Progress(args.quiet)
    # checked again and the temporary folder made now, before the work; staging.file(name) is where
    # each output is written until the commit
    staging = output_folder(outdir, overwrite=args.overwrite, names=planned, previous=previous_outputs)
    try:
        progress.stage("read")
        try:
            image = read_image(input_path, linear=args.linear)
        except ValueError as exc:
            raise UserError(f"INPUT: {_one_line(exc)}") from None
        data, channels, dropped = image.data, list(image.channels), []
        if image.alpha is not None:  # coverage, not radiance: not imaged
            keep = [k for k in range(data.shape[2]) if k != image.alpha]
            dropped = [channels[image.alpha]]
            channels = [channels[k] for k in keep]
            data = data[..., keep[0]] if len(keep) == 1 else np.ascontiguousarray(data[..., keep])
        bad = int(np.count_nonzero(~np.isfinite(data)))
        if bad:
            raise UserError(f"INPUT {str(input_path)!r} has {bad} NaN/Inf pixel values; the scene must be finite")
        _check_float32_range(data, fmt, input_path)
        bands = 1 if data.ndim == 2 else data.shape[2]
        if fmt == "png16" and bands not in (1, 3, 4):
            raise UserError(f"--format png16 holds 1, 3 or 4 bands; INPUT has {bands}: use exr, tiff or npy")
        checksum = _sha256(input_path)
        progress.done()

        progress.stage("simulate")
        options = dict(pixel_size=pixel_size, guard=not args.no_guard, boundary=args.boundary,
                       detectors=detectors, lines=lines, origin=origin, restored=not args.charge_only,
                       **moved)
        if args.guard_cell != "parallelogram":
            options["guard_cell"] = args.guard_cell
        try:
            result = _simulate(data, sensor, **options)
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
            files["charge_dn"] = "charge_dn.tif" if fmt == "geotiff" else "charge_dn.npy"
        if fmt == "geotiff":
            from pushbroom import geo

            transform, crs = input_georeference(input_path)
            geo.write_charge_geotiff(staging.file(files["charge"]), result, input_transform=transform, crs=crs)
            if restored is not None:
                geo.write_restored_geotiff(staging.file(files["restored"]), restored, input_transform=transform, crs=crs)
            if dn is not None:
                geo.write_geotiff(staging.file(files["charge_dn"]), dn.dn, crs=crs, transform=geo.charge_transform(
                    positions, input_transform=transform, pixel_size=pixel_size))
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
        meta = _metadata(args, sensor, result, image, channels, dropped, checksum, files, fmt,
                         charge, restored, positions, pixel_size)
        meta["quicklook"] = quicklook_meta
        meta["radiometry"] = {"applied": False} if dn is None else radiometry_metadata(
            radiometry, dn, sensor=sensor, args=args, negative_fraction=negative)
        if fmt == "geotiff":
            meta["georeference"] = {
                "crs": crs,
                "input_transform": list(transform)[:6],
                "charge_transform": list(geo.charge_transform(positions, input_transform=transform,
                                                              pixel_size=pixel_size))[:6],
                "convention": "GDAL corner convention: the centre of charge cell (line n, detector m) "
                "is at (m + 1/2, n + 1/2) and maps to the ground position of r_mn",
            }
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
        if detectors is None and lines is None and origin is None:   # the block simulate chose
            print(block_note(sensor, data.shape, pixel_size=pixel_size, lines=lines_, detectors=dets))
    return 0


def _run_chunked(args, sensor, *, radiometry, **block) -> int:
    """``--chunks``: `pushbroom.scale.simulate_chunked`, written to OUTDIR/simulation.zarr."""
    from pushbroom import scale

    chunks = option_int("chunks", args.chunks)
    outdir = Path(args.outdir)
    store = outdir / "simulation.zarr"
    suffix = Path(args.input).suffix.lower()
    try:
        if suffix in (".zarr", ".npy", ".tif", ".tiff") or Path(args.input).is_dir():
            # stored integers are read as `read_image` reads them (8-bit sRGB, else scaled)
            source, _ = scale.linear_values(scale.open_chunked(args.input), linear=args.linear)
        else:
            from pushbroom.io import read_image

            source = read_image(args.input, linear=args.linear).data
        pixel_size = block.pop("pixel_size")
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


def _chunked_radiometry(store: Path, radiometry, *, sensor, args) -> None:
    """Radiometry and noise on the stored charge (as in memory: the charge, lines x detectors, is read
    whole; it is the sensor's samples, far smaller than the input), written as ``charge_dn``."""
    import zarr

    group = zarr.open_group(str(store), mode="r+")
    charge = group["charge"][...]
    dn, negative = apply_radiometry(charge, radiometry, sensor=sensor, args=args)
    z = group.create_array("charge_dn", shape=dn.dn.shape, dtype=dn.dn.dtype, chunks=group["charge"].chunks)
    z[...] = dn.dn
    group.attrs["radiometry"] = radiometry_metadata(radiometry, dn, sensor=sensor, args=args,
                                                    negative_fraction=negative)


def _chunked_georeference(store: Path, input_path, result) -> None:
    """A GeoTIFF input: its CRS and transform, and the charge's, as the store's ``georeference`` attribute.

    The same values as ``metadata.json`` of the in-memory command; only the
    file's header is read.
    """
    import warnings

    import zarr

    from pushbroom import geo

    if not geo.is_geotiff(input_path):
        return
    import rasterio
    from rasterio.errors import NotGeoreferencedWarning

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NotGeoreferencedWarning)
        with rasterio.open(input_path) as ds:
            crs = ds.crs.to_wkt() if ds.crs is not None else None
            transform = ds.transform
    r0 = np.asarray(result.origin, float)
    r1, r2 = np.asarray(result.lattice_vectors, float)
    corner = np.array([[r0, r0 + r1], [r0 + r2, r0 + r1 + r2]])   # r_00, r_01, r_10, r_11
    charge_t = geo.charge_transform(corner, input_transform=transform, pixel_size=result.pixel_size)
    group = zarr.open_group(str(store), mode="r+")
    group.attrs["georeference"] = {
        "crs": crs,
        "input_transform": [float(v) for v in list(transform)[:6]],
        "charge_transform": [float(v) for v in list(charge_t)[:6]],
        "convention": "GDAL corner convention: the centre of charge cell (line n, detector m) "
        "is at (m + 1/2, n + 1/2) and maps to the ground position of r_mn; the restored image "
        "has the input's transform",
    }


def _as_list(x):
    return None if x is None else np.asarray(x, dtype=float).tolist()


def _metadata(args, sensor, result, image, channels, dropped, checksum, files, fmt,
              charge, restored, positions, pixel_size) -> dict:
    r1, r2 = sensor.lattice_vectors
    w1, w2 = sensor.reciprocal_vectors
    clipped = None
    if fmt == "png16":
        clipped = {k: None if v is None else float(np.mean((v < 0) | (v > 1)))
                   for k, v in (("charge", charge), ("restored", restored))}
    return {
        "pushbroom_version": pushbroom.__version__,
        "version": pushbroom.__version__,
        "created_utc": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "command": _command(args),
        "input": {
            "path": str(args.input),
            "sha256": checksum,
            "format": image.format,
            "shape": list(image.shape),
            "bit_depth": image.bit_depth,
            "sample_format": image.sample_format,
            "channels": list(image.channels),
            "channels_imaged": channels,
            "channels_dropped": dropped,
            "encoding": image.encoding,
            "linearised": image.linearised,
            "linearisation": (
                "IEC 61966-2-1 sRGB decoding" if image.encoding == "srgb"
                else f"PNG power law ({image.encoding})" if image.linearised
                else "none (values taken as linear)"
            ),
            "file_pixel_size": image.pixel_size,
        },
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
            "input's units ([0, 1] for integer files)."
        ),
        "guard": bool(getattr(result, "guard", not args.no_guard)),
        "guard_cell": str(getattr(result, "guard_cell", "parallelogram")),
        "boundary": str(getattr(result, "boundary", args.boundary)),
        "restored": restored is not None,
        "format": fmt,
        "files": files,
        "shapes": {
            "input": list(image.shape),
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
