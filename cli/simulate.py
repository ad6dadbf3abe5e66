"""``pushbroom simulate``: image an input through a pushbroom sensor, write the results.

Writes into OUTDIR the charge image (one sample per photosite and line,
``charge.<ext>``), the restored image on the input grid (``restored.<ext>``),
the sample positions (``positions.npy``, (lines, detectors, 2): x, y in the
sensor's length unit) and ``metadata.json``; with ``--charge-only`` no
restored image (faster: without the guard filter the aliased restored image
is most of the cost). Everything is written into a temporary folder next to
OUTDIR first and moved into place at the end, so a failed run leaves OUTDIR
as it was.
"""

from __future__ import annotations

import argparse
import datetime
import hashlib
import math
import os
import shlex
import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np

import pushbroom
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
    preset_pixel_size,
    sensor_from_args,
)

#: Output formats of the images, with the extension each writes.
FORMATS = {"exr": ".exr", "tiff": ".tif", "png16": ".png", "npy": ".npy"}
#: GeoTIFF output (optional extra 'geo'), written by pushbroom.geo; extension ".tif"
GEOTIFF = "geotiff"
BOUNDARIES = ("reflect", "periodic")
#: Every name this command may write into OUTDIR (any format).
IMAGE_STEMS = ("charge", "restored", "charge_dn")
OTHER_OUTPUTS = ("positions.npy", "metadata.json")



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


def _existing_outputs(outdir: Path) -> list[str]:
    if not outdir.is_dir():
        return []
    names = set(os.listdir(outdir))
    ours = {stem + ext for stem in IMAGE_STEMS for ext in FORMATS.values()} | set(OTHER_OUTPUTS)
    return sorted(names & ours)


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
    return shlex.join(cmd)


def _simulate(image, sensor, **options):
    """The library call (a seam the tests can replace)."""
    from pushbroom import simulate

    return simulate(image, sensor, **options)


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

    if args.format is None:  # a GeoTIFF in, GeoTIFFs out
        from pushbroom.geo import is_geotiff

        args.format = "geotiff" if is_geotiff(args.input) else "exr"
    fmt = str(args.format).lower()
    if fmt not in FORMATS and fmt != GEOTIFF:
        raise UserError(f"--format must be one of {', '.join(FORMATS)}, {GEOTIFF}, got {args.format!r}")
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
    if outdir.exists() and not outdir.is_dir():
        raise UserError(f"OUTDIR {str(outdir)!r} exists and is not a folder")
    if not outdir.parent.is_dir():
        raise UserError(f"the folder of OUTDIR {str(outdir.parent)!r} does not exist")
    existing = _existing_outputs(outdir)
    if existing and not args.overwrite:
        raise UserError(f"OUTDIR {str(outdir)!r} already holds {', '.join(existing)}; pass --overwrite to replace")
    try:
        sensor = sensor_from_args(args, default=default_sensor_path())
    except ValueError as exc:
        raise UserError(_one_line(exc)) from None
    input_path = Path(args.input)
    radiometry = radiometry_from_args(args)
    moved = {name: _line_vectors(name.replace("_", "-"), getattr(args, name, None))
             for name in ("line_offsets", "line_smear")}
    moved = {k: v for k, v in moved.items() if v is not None}
    arrays = len(sensor.arrays)
    if arrays > 1 and (fmt == GEOTIFF or radiometry is not None):
        what = "--format geotiff" if fmt == GEOTIFF else "radiometry and noise options"
        raise UserError(f"a sensor of {arrays} arrays is written as charge.npy (arrays, lines, detectors); "
                        f"{what} need a single array: use --format exr, tiff, png16 or npy without them")
    if moved and (args.chunks is not None or args.scheduler is not None):
        raise UserError("--line-offsets and --line-smear are simulated in memory only: drop --chunks")
    if args.chunks is not None or args.scheduler is not None:
        return _run_chunked(args, sensor, pixel_size=pixel_size, detectors=detectors, lines=lines,
                            origin=origin, radiometry=radiometry)

    progress = _Progress(args.quiet)
    tmpdir = None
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
        bands = 1 if data.ndim == 2 else data.shape[2]
        if fmt == "png16" and bands not in (1, 3, 4):
            raise UserError(f"--format png16 holds 1, 3 or 4 bands; INPUT has {bands}: use exr, tiff or npy")
        checksum = _sha256(input_path)
        progress.done()

        progress.stage("simulate")
        options = dict(pixel_size=pixel_size, guard=not args.no_guard, boundary=args.boundary,
                       detectors=detectors, lines=lines, origin=origin, restored=not args.charge_only,
                       **moved)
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
        tmpdir = Path(tempfile.mkdtemp(prefix=f".{outdir.name}.tmp-", dir=outdir.parent))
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
            geo.write_charge_geotiff(tmpdir / files["charge"], result, input_transform=transform, crs=crs)
            if restored is not None:
                geo.write_restored_geotiff(tmpdir / files["restored"], restored, input_transform=transform, crs=crs)
            if dn is not None:
                geo.write_geotiff(tmpdir / files["charge_dn"], dn.dn, crs=crs, transform=geo.charge_transform(
                    positions, input_transform=transform, pixel_size=pixel_size))
        else:
            if arrays == 1:
                write_image(tmpdir / files["charge"], charge, format=fmt, encoding="linear")
            else:
                with open(tmpdir / files["charge"], "wb") as f:
                    np.save(f, charge, allow_pickle=False)
            if restored is not None:
                write_image(tmpdir / files["restored"], restored, format=fmt, encoding="linear")
            if dn is not None:
                with open(tmpdir / files["charge_dn"], "wb") as f:
                    np.save(f, dn.dn, allow_pickle=False)
        with open(tmpdir / files["positions"], "wb") as f:
            np.save(f, positions, allow_pickle=False)
        meta = _metadata(args, sensor, result, image, channels, dropped, checksum, files, fmt,
                         charge, restored, positions, pixel_size)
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
        (tmpdir / files["metadata"]).write_text(dump_json(meta), encoding="utf-8")
        _move_into_place(tmpdir, outdir, list(files.values()), overwrite=args.overwrite)
        tmpdir = None
        progress.done()
    finally:
        progress.close()
        if tmpdir is not None:
            shutil.rmtree(tmpdir, ignore_errors=True)

    if not args.quiet:
        lines_, dets = charge.shape[:2] if arrays == 1 else charge.shape[1:3]
        per = "" if arrays == 1 else f"{arrays} arrays x "
        written = [f"{files['charge']} ({per}{lines_} lines x {dets} detectors)"]
        if restored is not None:
            written.append(f"{files['restored']} {restored.shape[0]}x{restored.shape[1]}")
        if "charge_dn" in files:
            written.append(files["charge_dn"])
        written += ["positions.npy", "metadata.json"]
        why = "--charge-only" if args.charge_only else "moved lines are not a lattice"
        note = f" (no restored image: {why})" if restored is None else ""
        print(f"wrote {outdir}/: {', '.join(written)}{note}")
    return 0


def _run_chunked(args, sensor, *, radiometry, **block) -> int:
    """``--chunks``: `pushbroom.scale.simulate_chunked`, written to OUTDIR/simulation.zarr."""
    from pushbroom import scale

    chunks = option_int("chunks", args.chunks)
    outdir = Path(args.outdir)
    store = outdir / "simulation.zarr"
    if store.exists() and not args.overwrite:
        raise UserError(f"{str(store)!r} exists; pass --overwrite to replace it")
    suffix = Path(args.input).suffix.lower()
    try:
        if suffix in (".zarr", ".npy", ".tif", ".tiff") or Path(args.input).is_dir():
            # stored integers are read as `read_image` reads them (8-bit sRGB, else scaled)
            source, _ = scale.linear_values(scale.open_chunked(args.input), linear=args.linear)
        else:
            from pushbroom.io import read_image

            source = read_image(args.input, linear=args.linear).data
        result = scale.simulate_chunked(source, sensor, pixel_size=block.pop("pixel_size"),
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
    created = not outdir.exists()
    try:
        outdir.mkdir(exist_ok=True)
        result.to_zarr(store, overwrite=args.overwrite, progress=not args.quiet, scheduler=client)
        try:
            if radiometry is not None:
                _chunked_radiometry(store, radiometry, sensor=sensor, args=args)
            _chunked_georeference(store, args.input, result)
        except BaseException:
            shutil.rmtree(store, ignore_errors=True)   # no store without what was asked for
            raise
    except ValueError as exc:
        raise UserError(_one_line(exc)) from None
    finally:
        if client is not None:
            client.close()
        if created and not store.exists():
            shutil.rmtree(outdir, ignore_errors=True)
    if not args.quiet:
        rest = ("" if result.restored is None
                else f"restored {result.restored.shape[0]}x{result.restored.shape[1]}, ")
        note = " (no restored image: --charge-only)" if result.restored is None else ""
        print(f"wrote {store}: charge ({result.lines} lines x {result.detectors} detectors), {rest}positions{note}")
    return 0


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


def _move_into_place(tmpdir: Path, outdir: Path, names: list[str], *, overwrite: bool) -> None:
    """Move the finished outputs from `tmpdir` into `outdir` (metadata last)."""
    existing = _existing_outputs(outdir)
    if existing and not overwrite:  # appeared while we worked
        raise UserError(f"OUTDIR {str(outdir)!r} already holds {', '.join(existing)}; pass --overwrite to replace")
    if not outdir.exists():
        mode = 0o777 & ~_umask()
        os.chmod(tmpdir, mode)
        try:
            os.rename(tmpdir, outdir)  # one atomic step
            return
        except OSError:
            if not outdir.is_dir():
                raise
    # OUTDIR exists: replace file by file, stale images of another format first
    for stale in existing:
        if stale not in names:
            (outdir / stale).unlink(missing_ok=True)
    for name in names:
        os.replace(tmpdir / name, outdir / name)
    shutil.rmtree(tmpdir, ignore_errors=True)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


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
