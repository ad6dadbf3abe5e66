"""What ``pushbroom simulate`` writes: its output names, ``metadata.json``, GeoTIFFs, quick looks, the zarr
store's attributes (`pushbroom_cli.simulate` runs the command)."""

from __future__ import annotations

import argparse
import datetime
import hashlib
import json
import shlex
from pathlib import Path

import numpy as np

import pushbroom
from pushbroom.sensor import SENSOR_FIELDS

from ._chain import apply_radiometry, radiometry_metadata

#: Output formats of the images, with the extension each writes.
FORMATS = {"exr": ".exr", "tiff": ".tif", "png16": ".png", "npy": ".npy"}
#: GeoTIFF outputs (optional extra 'geo'), written by pushbroom.geo; extension ".tif": a tiled GeoTIFF, or a
#: Cloud Optimized GeoTIFF
GEOTIFF = "geotiff"
GEOTIFFS = (GEOTIFF, "cog")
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


def previous_outputs(outdir: Path) -> set[str]:
    """The files a previous run wrote into `outdir`: those its ``metadata.json`` lists, and a
    ``simulation.zarr`` store of a ``--chunks`` run. Nothing else of the folder is ever removed."""
    from pushbroom._shared.atomic import manifest_names

    names = manifest_names(outdir)
    from pushbroom._shared.atomic import (
        _read_regular,  # a FIFO named zarr.json is never opened
    )

    try:
        attrs = json.loads((_read_regular(outdir / "simulation.zarr" / "zarr.json") or b"{}").decode("utf-8"))
        if "pushbroom_version" in attrs.get("attributes", {}):
            names.add("simulation.zarr")
            names.update(n for n in QUICKLOOKS.values() if (outdir / n).exists())   # written beside it
    except (OSError, ValueError, AttributeError):
        pass
    return names


def planned_outputs(fmt: str, args) -> list[str]:
    """What this run writes into OUTDIR (known before the work; radiometry adds ``charge_dn``)."""
    looks = [QUICKLOOKS["charge"]] + ([] if args.charge_only else [QUICKLOOKS["restored"]])
    if args.chunks is not None or args.scheduler is not None:
        return ["simulation.zarr", *looks]
    ext = FORMATS.get(fmt, ".tif")
    return [f"charge{ext}"] + ([] if args.charge_only else [f"restored{ext}"]) + list(OTHER_OUTPUTS) + looks


def sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def command_line(args: argparse.Namespace) -> str:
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


def field(result, name: str):
    """A labelled field of the library's result (georeference, units, bands, nodata masks), None if absent."""
    return getattr(result, name, 0 if name == "nodata_pixels" else None)


def write_geotiffs(path_of, files, result, restored, dn, *, fmt: str) -> dict:
    """charge (and restored, charge_dn) as GeoTIFFs on the scene's georeference; what metadata records of it."""
    from affine import Affine

    from pushbroom import geo

    transform = Affine.identity() if field(result, "transform") is None else Affine(*field(result, "transform"))
    crs = field(result, "crs")
    nodata = float("nan") if field(result, "charge_mask") is not None else None
    extra = dict(nodata=nodata, band_names=field(result, "band_names"), units=field(result, "units"), cog=fmt == "cog")
    geo.write_charge_geotiff(path_of(files["charge"]), result, input_transform=transform, crs=crs, **extra)
    if restored is not None:
        geo.write_restored_geotiff(path_of(files["restored"]), restored, input_transform=transform, crs=crs, **extra)
    meta = georeference(result, transform)
    if dn is not None:
        from ._chain import nodata_dn

        geo.write_geotiff(path_of(files["charge_dn"]), dn.dn, crs=crs, transform=Affine(*meta["charge_transform"]),
                          band_names=field(result, "band_names"), units="DN", cog=fmt == "cog",
                          nodata=None if nodata is None else nodata_dn(dn.dn.dtype))
    return meta


def georeference(result, transform=None) -> dict | None:
    """What ``metadata.json`` records of the run's CRS and transforms: the scene's, else `transform`; None: neither."""
    try:
        from affine import Affine
    except ImportError:   # without the 'geo' extra: metadata.json's "input" holds the file's transform alone
        return None
    from pushbroom import geo

    if field(result, "transform") is not None:
        transform = Affine(*field(result, "transform"))
    if transform is None:
        return None
    positions = np.asarray(result.positions)
    each = [geo.charge_transform(p, input_transform=transform, pixel_size=result.pixel_size)
            for p in (positions if positions.ndim == 4 else [positions])]
    charge = {"charge_transform": list(each[0])[:6]} if positions.ndim == 3 else {
        "charge_transforms": [list(t)[:6] for t in each]}   # several arrays: one each, in the charge's order
    return {
        "crs": field(result, "crs"),
        "input_transform": list(transform)[:6],
        **charge,
        "convention": "GDAL corner convention: the centre of charge cell (line n, detector m) "
        "is at (m + 1/2, n + 1/2) and maps to the ground position of r_mn",
        "nodata": "NaN" if field(result, "charge_mask") is not None else None,
    }


def write_quicklooks(path_of, **images) -> tuple[dict, dict]:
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


def chunked_quicklooks(store: Path, path_of) -> None:
    """Quick-look PNGs of the stored charge and restored image (each at ``path_of(name)``), their
    stretches in the store's ``quicklook`` attribute. Read back from the store and block-averaged chunk by chunk,
    so only the reduced pictures are held in memory."""
    import dask.array as da
    import zarr

    group = zarr.open_group(str(store), mode="r+")
    images = {name: da.from_zarr(group[name]) for name in QUICKLOOKS if name in group}
    _, meta = write_quicklooks(path_of, **images)
    group.attrs["quicklook"] = meta


def consolidate(store: Path) -> None:
    """The store's metadata consolidated once it is whole, so that ``xarray.open_zarr(store)`` reads it at once."""
    import warnings

    import zarr

    with warnings.catch_warnings():   # zarr-python keeps it in zarr.json of v3 stores, beyond the specification
        warnings.filterwarnings("ignore", message="Consolidated metadata is currently not part", category=UserWarning)
        zarr.consolidate_metadata(str(store))


def chunked_radiometry(store: Path, radiometry, *, sensor, args) -> None:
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


def chunked_georeference(store: Path, input_path, result) -> None:
    """A georeferenced input: its CRS and transform, and the charge's, as the store's ``georeference`` attribute.

    The same values as ``metadata.json`` of the in-memory command.
    """
    import zarr
    from affine import Affine

    from pushbroom import geo

    if field(result, "transform") is None:
        return
    transform = Affine(*field(result, "transform"))
    r0 = np.asarray(result.origin, float)
    r1, r2 = np.asarray(result.lattice_vectors, float)
    corner = np.array([[r0, r0 + r1], [r0 + r2, r0 + r1 + r2]])   # r_00, r_01, r_10, r_11
    charge_t = geo.charge_transform(corner, input_transform=transform, pixel_size=result.pixel_size)
    group = zarr.open_group(str(store), mode="r+")
    group.attrs["georeference"] = {
        "crs": field(result, "crs"),
        "input_transform": [float(v) for v in list(transform)[:6]],
        "charge_transform": [float(v) for v in list(charge_t)[:6]],
        "convention": "GDAL corner convention: the centre of charge cell (line n, detector m) "
        "is at (m + 1/2, n + 1/2) and maps to the ground position of r_mn; the restored image "
        "has the input's transform",
    }


def _as_list(x):
    return None if x is None else np.asarray(x, dtype=float).tolist()


def _nodata_metadata(result) -> dict | None:
    """What ``metadata.json`` says of the scene's nodata pixels and the samples they reach (None: none)."""
    from pushbroom import nodata

    if field(result, "charge_mask") is None:
        return None
    restored_mask = field(result, "restored_mask")
    return {
        "input_pixels": int(field(result, "nodata_pixels")),
        "charge_samples": int(np.count_nonzero(field(result, "charge_mask"))),
        "restored_pixels": None if restored_mask is None else int(np.count_nonzero(restored_mask)),
        "value": "NaN",
        "fill": f"nearest valid pixel within {nodata.FILL_REACH} px, else the band's mean of valid pixels",
        "footprint_threshold": nodata.FOOTPRINT_THRESHOLD,
    }


def _input_metadata(args, scene, checksum: str) -> dict:
    """What ``metadata.json`` says of INPUT: the scene's own description, the file, its bands, its decoding."""
    linearisation = ("IEC 61966-2-1 sRGB decoding" if scene.encoding == "srgb"
                     else f"PNG power law ({scene.encoding})" if scene.encoding != "linear"
                     else "none (values taken as linear)")
    return {
        **scene.metadata(),
        "path": str(args.input),
        "sha256": checksum,
        "channels": list(scene.band_names) + list(scene.dropped),
        "channels_imaged": list(scene.band_names),
        "channels_dropped": list(scene.dropped),
        "linearised": scene.encoding != "linear",
        "linearisation": linearisation,
        "file_pixel_size": scene.pixel_size,
    }


def metadata(args, sensor, result, scene, checksum, files, fmt, charge, restored, positions, sized) -> dict:
    r1, r2 = sensor.lattice_vectors
    w1, w2 = sensor.reciprocal_vectors
    pixel_size = sized.value
    clipped = None
    if fmt == "png16":
        clipped = {k: None if v is None else float(np.mean((v < 0) | (v > 1)))
                   for k, v in (("charge", charge), ("restored", restored))}
    return {
        "pushbroom_version": pushbroom.__version__,
        "version": pushbroom.__version__,
        "created_utc": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "command": command_line(args),
        "input": _input_metadata(args, scene, checksum),
        "pixel_size_source": sized.source,
        "nodata": _nodata_metadata(result),
        "value_units": field(result, "units"),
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
