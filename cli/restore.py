"""``pushbroom restore``: a simulation's lattice samples to a product image (resample, deconvolve, denoise).

Reads a ``pushbroom simulate`` OUTDIR (``metadata.json``, the charge image,
``positions.npy``; the DN when the run applied the radiometry) and writes
into PRODUCT_DIR the product image (``product.<ext>``), an 8-bit quick look
(``quicklook.png``) and ``metadata.json`` (the chain's parameters, the
predicted product MTF in every direction and the predicted noise). A
simulation of a georeferenced input gives a GeoTIFF product on the scene's
georeference (`Product.georeferenced`, `pushbroom.geo.product_transform`),
recorded in the metadata too. The outputs are made in a temporary folder next to PRODUCT_DIR and moved into
place at the end, so a failed run leaves PRODUCT_DIR as it was.
"""

from __future__ import annotations

import argparse
import datetime
import json
import shlex
from pathlib import Path

import numpy as np

import pushbroom
from pushbroom._shared.atomic import one_line

from ._environment import load
from ._common import UserError, dump_json, option_number, output_folder
from ._options import command, note, say

#: Image formats of the product, with their extension (as ``simulate``).
FORMATS = {"exr": ".exr", "tiff": ".tif", "png16": ".png", "npy": ".npy", "geotiff": ".tif", "cog": ".tif"}
#: The formats that carry the product's georeference (a GeoTIFF, or a Cloud Optimized GeoTIFF).
GEOTIFFS = ("geotiff", "cog")
#: Every name this command writes into PRODUCT_DIR (any format).
OUTPUTS = tuple(f"product{e}" for e in sorted(set(FORMATS.values()))) + ("quicklook.png", "metadata.json")
#: Names of a simulation's outputs: PRODUCT_DIR must not hold them.
SIMULATION_NAMES = ("positions.npy", "charge.exr", "charge.tif", "charge.png", "charge.npy")
#: Directions (deg from the array direction) and frequencies of the MTF table in metadata.json.
_TABLE_DIRECTIONS = tuple(float(d) for d in range(0, 180, 15))
_TABLE_FREQUENCIES = 33


def register(sub) -> None:
    p = command(
        sub, "restore",
        help="turn a simulation's lattice samples into a product image: resample, deconvolve, denoise",
        description="Read a 'pushbroom simulate' OUTDIR and write into PRODUCT_DIR the product image "
        "(product.<ext>: the samples resampled onto a square grid, deconvolved to a target MTF by a Wiener or CLS "
        "filter driven by the noise model, optionally wavelet-denoised), quicklook.png and metadata.json "
        "with the predicted product MTF in every direction and the predicted noise gain. "
        "When the simulation applied the radiometry (--noise), its DN are restored and its noise model "
        "drives the filter.",
        json="print what was written (the product's size, pixel size and noise) as JSON",
    )
    p.add_argument("simulation", metavar="SIMULATE_OUTDIR", help="output folder of 'pushbroom simulate'")
    p.add_argument("-o", "--output", dest="outdir", metavar="PRODUCT_DIR", required=True, help="output folder")
    p.add_argument("--spacing", metavar="X",
                   help="product pixel size in the sensor's length unit (default: the coarsest grid holding "
                   "the samples' cell)")
    p.add_argument("--kernel", default="exact", metavar="NAME",
                   help="resampling: exact (band-limited, default), keys (cubic convolution), spline (cubic "
                   "B-spline), linear")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--target-nyquist", dest="target_nyquist", metavar="M",
                   help="deconvolve to the Gaussian MTF that is M at the product's Nyquist frequency, e.g. 0.2")
    g.add_argument("--target-gaussian", dest="target_gaussian", metavar="SIGMA",
                   help="deconvolve to the Gaussian MTF of PSF standard deviation SIGMA (length unit)")
    p.add_argument("--noise", dest="noise_sigma", metavar="SIGMA",
                   help="noise of one sample, charge units (default: the simulation's radiometric model at the "
                   "mean charge; for a noise-free simulation 1e-3 of the mean charge)")
    p.add_argument("--scene-power", dest="scene_power", metavar="P",
                   help="scene spectrum at the product's Nyquist frequency (default: estimated from the samples)")
    p.add_argument("--method", default="wiener", choices=("wiener", "cls"),
                   help="deconvolution: wiener (a power-law scene spectrum, default) or cls (constrained least "
                   "squares: a Laplacian smoothness prior, its gamma set by the noise)")
    p.add_argument("--cls-gamma", dest="cls_gamma", metavar="G",
                   help="the CLS parameter gamma, > 0 (default: the residual at the samples equals their noise)")
    p.add_argument("--denoise", action="store_true",
                   help="wavelet denoising after the deconvolution (skimage.restoration.denoise_wavelet)")
    p.add_argument("--format", default=None, metavar="FMT",
                   help="product format: exr, tiff, png16, npy, geotiff, cog (default: geotiff, on the scene's "
                   "georeference, for a georeferenced INPUT of the simulation, else the simulation's format)")
    p.add_argument("--overwrite", action="store_true", help="replace a product already in PRODUCT_DIR")
    p.set_defaults(func=run)


def read_simulation(folder: Path, *, what: str = "SIMULATE_OUTDIR") -> dict:
    """metadata, sensor, charge (charge units), positions of a simulate OUTDIR; UserError if unusable.

    `what` names the folder in the messages: the argument it came from.
    """
    from pushbroom import Sensor

    if not folder.is_dir():
        raise UserError(f"{what} {str(folder)!r} is not a folder")
    meta_path = folder / "metadata.json"
    if not meta_path.is_file():
        if (folder / "simulation.zarr").exists():
            raise UserError(f"{what} {str(folder)!r} holds a --chunks run (simulation.zarr); "
                            "only an in-memory run's metadata.json, charge and positions.npy can be read")
        raise UserError(f"{what} {str(folder)!r} has no metadata.json: not a 'pushbroom simulate' output")
    from pushbroom._shared.atomic import _read_regular

    def refuse_constant(token):   # NaN and Infinity are no JSON
        raise ValueError(f"the token {token} is not JSON")

    try:
        raw = _read_regular(meta_path)
        if raw is None:
            raise UserError(f"{str(meta_path)!r} is not a regular file")
        meta = json.loads(raw.decode("utf-8"), parse_constant=refuse_constant)
        if not isinstance(meta, dict):
            raise UserError(f"{str(meta_path)!r} holds a JSON {type(meta).__name__}, not an object "
                            "(not a 'pushbroom simulate' metadata.json)")
        files = meta["files"]
        if not isinstance(files, dict):
            raise UserError(f"{str(meta_path)!r}: key 'files' must be an object of file names, got "
                            f"{type(files).__name__}")
        for key, name in files.items():   # every file inside SIMULATE_OUTDIR: a plain name, no path
            if not isinstance(name, str) or not name or "/" in name or "\\" in name or name in (".", ".."):
                raise UserError(f"{str(meta_path)!r}: files.{key} = {name!r} is not a file name inside "
                                f"{what}")
        sensor = Sensor.from_dict(meta["sensor"], source=str(meta_path))
        pixel_size = float(meta["pixel_size"])
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise UserError(f"{str(meta_path)!r} is not valid JSON: {one_line(exc)}") from None
    except (KeyError, TypeError) as exc:
        raise UserError(f"{str(meta_path)!r} lacks {exc} (not a 'pushbroom simulate' metadata.json)") from None
    except ValueError as exc:
        raise UserError(f"{str(meta_path)!r}: {one_line(exc)}") from None
    try:
        positions = np.load(folder / files["positions"], allow_pickle=False)
    except (OSError, ValueError, KeyError) as exc:
        raise UserError(f"{what} {str(folder)!r}: cannot read positions.npy ({one_line(exc)})") from None
    rad = meta.get("radiometry") or {}
    noise = None
    if rad.get("applied") and "charge_dn" in files:
        from pushbroom.radiometry import Radiometry

        from pushbroom import restore

        try:
            # strict JSON writes an infinite full well as null: a missing field takes its default (inf)
            params = {k: v for k, v in rad["parameters"].items() if v is not None}
            r = Radiometry.from_dict(params, source=str(meta_path))
            stages = int(rad.get("tdi_stages", 1))
            seconds = float(rad.get("integration_seconds") or 0.0)
            dn = _read_array(folder / files["charge_dn"])
            charge = restore.charge_from_dn(dn, r, tdi_stages=stages, integration_time=seconds)
            if rad.get("nodata_dn") is not None:   # samples a nodata pixel reached: NaN, as in the charge
                charge = np.where(np.asarray(dn) == int(rad["nodata_dn"]), np.nan, charge)
            noise = (r, stages, seconds)
        except (KeyError, TypeError, ValueError, OSError) as exc:
            raise UserError(f"{what} {str(folder)!r}: cannot read the DN ({one_line(exc)})") from None
        source = files["charge_dn"]
    else:
        try:
            charge = _read_array(folder / files["charge"])
        except (OSError, ValueError, KeyError) as exc:
            raise UserError(f"{what} {str(folder)!r}: cannot read the charge ({one_line(exc)})") from None
        source = files["charge"]
    charge = np.asarray(charge, dtype=np.float64)
    if charge.ndim == 3 and charge.shape[2] == 1:
        charge = charge[..., 0]
    return {"meta": meta, "sensor": sensor, "pixel_size": pixel_size, "charge": charge, "positions": positions,
            "noise_model": noise, "source": source}


def _read_array(path: Path) -> np.ndarray:
    """The values of a simulation's array file as stored: DN stay DN, NaN (nodata) stays NaN.

    A GeoTIFF is read as a raster (its transform is the lattice's, sheared: no image geometry is
    asked of it); the other formats as `pushbroom.io.read_image` reads them, linear.
    """
    if path.suffix.lower() == ".npy":
        return np.load(path, allow_pickle=False)
    from pushbroom.scene import is_georeferenced_raster

    if path.suffix.lower() in (".tif", ".tiff") and is_georeferenced_raster(path):
        import rasterio

        with rasterio.open(path) as ds:
            data = ds.read()
        return data[0] if data.shape[0] == 1 else np.moveaxis(data, 0, -1)
    from pushbroom.io import read_image

    return read_image(path, linear=True).data


def _target(args, spacing):
    from pushbroom import restore

    if args.target_nyquist is not None:
        v = option_number("target-nyquist", args.target_nyquist, kind="positive")
        if not v < 1:
            raise UserError(f"--target-nyquist must be in (0, 1) (the MTF at the product's Nyquist), "
                            f"got {args.target_nyquist!r}")
        return restore.target_nyquist(v, spacing)
    if args.target_gaussian is not None:
        return restore.target_gaussian(option_number("target-gaussian", args.target_gaussian, kind="non-negative"))
    return None


def _cls_gamma(args: argparse.Namespace) -> float | None:
    """``--cls-gamma`` as a positive number, or None; refused without ``--method cls``."""
    gamma = None if args.cls_gamma is None else option_number("cls-gamma", args.cls_gamma, kind="positive")
    if gamma is not None and args.method != "cls":
        raise UserError(f"--cls-gamma {args.cls_gamma} needs --method cls (got --method {args.method})")
    return gamma


def _check_outdir(outdir: Path, simulation: Path, overwrite: bool) -> None:
    if outdir.exists() and not outdir.is_dir():
        raise UserError(f"PRODUCT_DIR {str(outdir)!r} exists and is not a folder")
    if not outdir.parent.is_dir():
        raise UserError(f"the folder of PRODUCT_DIR {str(outdir.parent)!r} does not exist")
    if outdir.exists() and outdir.resolve() == simulation.resolve():
        raise UserError("PRODUCT_DIR must not be SIMULATE_OUTDIR: give the product its own folder")
    if outdir.is_dir():
        sims = [n for n in SIMULATION_NAMES if (outdir / n).exists()]
        if sims:
            raise UserError(f"PRODUCT_DIR {str(outdir)!r} holds a simulation ({', '.join(sims)}); "
                            "give the product its own folder")
        ours = [n for n in OUTPUTS if (outdir / n).exists()]
        if ours and not overwrite:
            raise UserError(f"PRODUCT_DIR {str(outdir)!r} already holds {', '.join(ours)}; pass --overwrite to replace")
    from pushbroom._shared.atomic import check_folder, manifest_names

    # before the work, as the commit will: a read-only place, a FIFO at an output's name, a dangling link
    check_folder(outdir, what="PRODUCT_DIR", overwrite=overwrite, names=OUTPUTS, previous=manifest_names,
                 hint="pass --overwrite to replace")


def _quicklook(image) -> np.ndarray:
    """The product stretched from its 1st to its 99th percentile into [0, 1] (RGB for 3 bands, else band 0)."""
    img = np.asarray(image, float)
    if img.ndim == 3:
        img = img[..., :3] if img.shape[2] >= 3 else img[..., 0]
    nodata = np.isnan(img)   # nodata pixels: black, outside the stretch
    if nodata.all():
        return np.zeros(img.shape)
    lo, hi = np.percentile(img[~nodata], [1, 99])
    if not hi > lo:
        return np.where(nodata, 0.0, 0.5)
    return np.where(nodata, 0.0, np.clip((img - lo) / (hi - lo), 0.0, 1.0))


def _mtf_table(product, sensor) -> dict:
    from pushbroom import theory

    f = np.linspace(0.0, product.nyquist, _TABLE_FREQUENCIES)
    phis = np.array(_TABLE_DIRECTIONS)
    prod = product.mtf_polar(f[None, :], phis[:, None])
    sens = theory.mtf_polar(sensor, f[None, :], phis[:, None], guard=False)
    cut = product.cutoff(phis)
    inside = np.minimum(cut, product.nyquist) * (1 - 1e-9)
    return {
        "frequency": f.tolist(),
        "directions_deg": phis.tolist(),
        "product": np.round(prod, 6).tolist(),
        "sensor": np.round(sens, 6).tolist(),
        "cutoff": cut.tolist(),
        "product_at_nyquist": np.round(product.mtf_polar(product.nyquist, phis), 6).tolist(),
        "product_inside_edge": np.round(product.mtf_polar(inside, phis), 6).tolist(),
        "sensor_at_cutoff": np.round(theory.nyquist_mtf(sensor, phis), 6).tolist(),
        "note": "MTF along directions phi from the array direction i (degrees); frequencies in cycles per the "
                "sensor's length unit on [0, Nyquist of the product grid]; 'product' is the predicted transfer "
                "|H K D_X| of the linear chain (resampling and deconvolution), 'sensor' eq. (21) without the "
                "guard filter; 'product_inside_edge' is taken just inside min(w_cut, Nyquist) (w_cut: the samples' cell edge, where the product's transfer steps to zero)",
    }


def run(args: argparse.Namespace) -> int:
    from pushbroom import restore
    from pushbroom.io import write_image

    simulation = Path(args.simulation)
    outdir = Path(args.outdir)
    if args.kernel not in restore.KERNELS:
        raise UserError(f"--kernel must be one of {', '.join(restore.KERNELS)}, got {args.kernel!r}")
    spacing = None if args.spacing is None else option_number("spacing", args.spacing, kind="positive")
    noise_opt = None if args.noise_sigma is None else option_number("noise", args.noise_sigma, kind="positive")
    power = None if args.scene_power is None else option_number("scene-power", args.scene_power, kind="positive")
    gamma = _cls_gamma(args)
    _check_outdir(outdir, simulation, args.overwrite)
    geo = (args.format or "").lower() in GEOTIFFS or (simulation / "charge.tif").is_file()
    load("fft", "scipy", "images", "restoration", *(("geo",) if geo else ()))
    sim = read_simulation(simulation)
    scene_geo = _scene_georeference(args, sim["meta"])
    sensor, charge, positions = sim["sensor"], sim["charge"], sim["positions"]
    if args.denoise:
        try:
            import pywt  # noqa: F401
        except ImportError:
            from pushbroom._shared.extras import install_command

            raise UserError(f"--denoise needs PyWavelets: {install_command('restore')}") from None
    if spacing is None:
        try:
            spacing = restore.default_spacing(restore.union_lattice(charge, positions).vectors)
        except ValueError as exc:
            raise UserError(f"SIMULATE_OUTDIR {str(simulation)!r}: {one_line(exc)}") from None
    target = _target(args, spacing)
    mean = float(np.nanmean(charge)) if np.isfinite(charge).any() else 0.0   # nodata samples are NaN
    if noise_opt is not None:
        sigma, noise_source = noise_opt, "--noise"
    elif sim["noise_model"] is not None:
        r, stages, seconds = sim["noise_model"]
        sigma = restore.noise_sigma(max(mean, 0.0), r, tdi_stages=stages, integration_time=seconds)
        noise_source = "the simulation's radiometric model at the mean charge (pushbroom.radiometry.noise_variance)"
    else:
        sigma = restore.default_noise(charge)
        noise_source = f"a noise-free simulation: {restore.DEFAULT_RELATIVE_NOISE:g} of the mean charge"
        if target is not None:
            note(args, f"the simulation is noise-free; the filter assumes a noise of {sigma:.4g} "
                 f"({noise_source}); pass --noise to change it")
    try:
        product = restore.restore(charge, positions, sensor, spacing=spacing, kernel=args.kernel, target=target,
                                  noise=sigma, scene_power=power, denoise="wavelet" if args.denoise else None,
                                  method=args.method, cls_gamma=gamma)
    except ValueError as exc:
        raise UserError(one_line(exc)) from None
    except MemoryError:
        raise UserError(f"not enough memory for a product of spacing {spacing!r}; use a coarser --spacing") from None
    product, dropped = _georeferenced(product, sim, scene_geo)
    fmt = _product_format(args, sim["meta"], product, dropped)
    ext = FORMATS[fmt]
    files = {"product": f"product{ext}", "quicklook": "quicklook.png", "metadata": "metadata.json"}

    def write(path_of) -> None:
        if fmt in GEOTIFFS:   # float32, as the other formats store it
            product.to_geotiff(path_of(files["product"]), dtype="float32", cog=fmt == "cog")
        else:
            write_image(path_of(files["product"]), product.image, format=fmt, encoding="linear")
        write_image(path_of(files["quicklook"]), _quicklook(product.image), format="png8", encoding="srgb")
        meta = _metadata(args, sim, product, files, fmt, sigma, noise_source, simulation)
        meta["georeference"] = _georeference_metadata(product, scene_geo, dropped, files["product"], fmt)
        path_of(files["metadata"]).write_text(dump_json(meta), encoding="utf-8")

    _write_outputs(outdir, list(files.values()), write, simulation=simulation, overwrite=args.overwrite)
    _summary(args, outdir, files, product, fmt, sigma, noise_source)
    return 0


def _summary(args, outdir: Path, files: dict, product, fmt: str, sigma: float, noise_source: str) -> None:
    """What the run wrote: one line, or the JSON of --json (with the product's transform and CRS)."""
    h, w = product.image.shape[:2]
    if args.json:
        g = product.georeference
        print(dump_json({"outdir": str(outdir), "files": files, "shape": [h, w], "pixel_size": product.pixel_size,
                         "kernel": product.kernel, "noise_sigma": sigma, "noise_source": noise_source,
                         "noise_gain": product.noise_gain, "crs": None if g is None else g.crs,
                         "transform": None if g is None else list(g.transform),
                         "written": [str(outdir / n) for n in files.values()]}),
              end="")
    where = "" if product.georeference is None or fmt not in GEOTIFFS else \
        f" (georeferenced, {product.georeference.pixel_size:.6g} CRS units a pixel)"
    say(args, f"wrote {outdir}/: {files['product']} {h}x{w} at {product.pixel_size:.6g}{where}, quicklook.png, "
        f"metadata.json; noise gain {product.noise_gain:.4g}")


def _write_outputs(outdir: Path, names, write, *, simulation: Path, overwrite: bool) -> None:
    """Write the outputs `names` (metadata last) with `write(path_of)` and move them into PRODUCT_DIR.

    Through the command line's one commit mechanism (``_common.output_folder``:
    exclusive, under a lock; ``--overwrite`` replaces only what a previous
    run's metadata.json lists).
    """
    from pushbroom._shared.atomic import manifest_names

    staging = output_folder(outdir, overwrite=overwrite, names=names, previous=manifest_names,
                                    what="PRODUCT_DIR")
    try:
        write(staging.file)
        staging.commit(names)
    except OSError as exc:
        raise staging.error(exc) from None
    finally:
        staging.discard()


def _scene_georeference(args, meta: dict) -> tuple | None:
    """(transform, crs) of the simulation's input when it was georeferenced, else None; --format checked.

    From ``georeference`` (a GeoTIFF run), else from ``input`` (the scene's own, whatever the run's format).
    """
    if args.format is not None and args.format.lower() not in FORMATS:
        raise UserError(f"--format must be one of {', '.join(FORMATS)}, got {args.format!r}")
    g = meta.get("georeference") if isinstance(meta.get("georeference"), dict) else {}
    scene = meta.get("input") if isinstance(meta.get("input"), dict) else {}
    t = g.get("input_transform", scene.get("transform"))
    if t is None and (args.format or "").lower() in GEOTIFFS:
        raise UserError(f"--format {args.format} needs a simulation of a GeoTIFF input (its metadata has no "
                        "georeference)")
    return None if t is None else (t, g.get("crs", scene.get("crs")))


def _georeferenced(product, sim, scene_geo):
    """The product with the scene's georeference (`Product.georeferenced`), and why not when it cannot carry it."""
    if scene_geo is None:
        return product, None
    meta = sim["meta"]
    names = (meta.get("input") or {}).get("bands") or None
    bands = 1 if product.image.ndim == 2 else product.image.shape[2]
    try:
        return product.georeferenced(
            transform=scene_geo[0], crs=scene_geo[1], pixel_size=sim["pixel_size"], units=meta.get("value_units"),
            band_names=names if names is not None and len(names) == bands else None), None
    except (ValueError, TypeError) as exc:
        return product, one_line(exc)


def _product_format(args, meta: dict, product, dropped) -> str:
    """The format: --format, else a GeoTIFF on the scene's georeference, else the simulation's; one line when
    the georeference is not in the product file."""
    own = str(meta.get("format", "exr")).lower()
    if args.format is not None:
        fmt = args.format.lower()
    elif product.georeference is not None:
        fmt = own if own in GEOTIFFS else "geotiff"
    else:
        fmt = own if own in FORMATS and own not in GEOTIFFS else "exr"
    if dropped is not None:
        if fmt in GEOTIFFS:
            raise UserError(f"--format {fmt}: the simulation's georeference cannot be carried to the product "
                            f"({dropped})")
        note(args, f"the simulation's georeference cannot be carried to the product ({dropped}); "
             f"product{FORMATS[fmt]} has none and metadata.json says why")
    elif product.georeference is not None and fmt not in GEOTIFFS:
        note(args, f"product{FORMATS[fmt]} holds no georeference; metadata.json records its transform and CRS "
             "(--format geotiff writes them into the file)")
    if fmt in GEOTIFFS:
        from pushbroom._shared.extras import require

        load("geo")
        require("geo", f"--format {fmt}")
    return fmt


def _georeference_metadata(product, scene_geo, dropped, name: str, fmt: str) -> dict | None:
    """What metadata.json records of the product's place in the world (None: the input had no georeference)."""
    if scene_geo is None:
        return None
    g = product.georeference
    if g is None:
        return {"carried": False, "reason": dropped, "input_transform": scene_geo[0], "crs": scene_geo[1]}
    return {"carried": True, "file": name if fmt in GEOTIFFS else None, **g.to_dict(),
            "nodata": None if product.nodata is None else "NaN"}


def _command(args) -> str:
    cmd = ["pushbroom", "restore", str(args.simulation), "-o", str(args.outdir), "--kernel", args.kernel]
    for opt in ("spacing", "target_nyquist", "target_gaussian", "noise_sigma", "scene_power", "method", "cls_gamma",
                "format"):
        v = getattr(args, opt)
        if v is not None:
            name = {"noise_sigma": "noise"}.get(opt, opt).replace("_", "-")
            cmd += ["--" + name, str(v)]
    for flag in ("denoise", "overwrite", "quiet"):
        if getattr(args, flag):
            cmd.append("--" + flag)
    return shlex.join(cmd)


def _deconvolution(args, product, m, sigma, noise_source) -> dict:
    """The metadata of the deconvolution filter: Wiener's scene model, or CLS's gamma and where it came from."""
    common = {"target": m["target"], "noise_sigma": sigma, "noise_source": noise_source}
    if product.method == "cls":
        return {"filter": "CLS: D = T S* / (|S|^2 + gamma |L|^2) inside the samples' cell, S = H K, L the 5-point "
                          "Laplacian on the product grid", **common, "cls_gamma": product.cls_gamma,
                "cls_gamma_source": "--cls-gamma" if getattr(args, "cls_gamma", None) is not None
                else "residual at the samples = their noise (Hunt's constraint)"}
    return {"filter": "Wiener: D = T S* / (|S|^2 + N / P) inside the samples' cell, S = H K", **common,
            "scene_power": product.scene_power, "scene_exponent": product.scene_exponent,
            "scene_power_source": "--scene-power" if args.scene_power is not None else "estimated from the samples"}


def _metadata(args, sim, product, files, fmt, sigma, noise_source, simulation) -> dict:
    sensor = sim["sensor"]
    m = product.metadata()
    return {
        "pushbroom_version": pushbroom.__version__,
        "created_utc": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "command": _command(args),
        "simulation": {"path": str(simulation), "samples": sim["source"],
                       "created_utc": sim["meta"].get("created_utc"), "command": sim["meta"].get("command"),
                       "guard": sim["meta"].get("guard")},
        "sensor": sensor.to_dict(),
        "product": m,
        "resampling": {"kernel": product.kernel,
                       "method": {"exact": "band-limited recovery filter (eq. (13)), finite sum over the samples",
                                  "keys": "Keys cubic convolution, a = -1/2, in lattice coordinates",
                                  "spline": "cubic B-spline interpolation (scipy.ndimage.map_coordinates, order 3)",
                                  "linear": "bilinear in lattice coordinates"}[product.kernel]},
        "deconvolution": None if product.target is None else _deconvolution(args, product, m, sigma, noise_source),
        "denoise": None if product.denoise is None else {
            "method": "skimage.restoration.denoise_wavelet", "wavelet": "db2", "mode": "soft",
            "threshold": "BayesShrink", "sigma": product.noise_gain * sigma,
            "note": "not linear: the predicted MTF and noise gain describe the chain before it"},
        "noise": {"sample_sigma": sigma, "noise_gain": product.noise_gain,
                  "product_sigma_predicted": product.noise_gain * sigma,
                  "note": "temporal noise, charge units; the gain is that of the linear chain"},
        "predicted_mtf": _mtf_table(product, sensor),
        "format": fmt,
        "files": files,
        "units": "Lengths (pixel_size, origin, lattice vectors) in the sensor's length unit, in the frame of the "
                 "simulation's positions; product pixel (row, col) centred at origin + (col, row) * pixel_size; "
                 "frequencies in cycles per that unit; values in charge units (the input's radiance units). "
                 "georeference.transform maps the product raster (col, row) to the scene's CRS (GDAL corner "
                 "convention).",
    }


#: The files of ``pushbroom verify --restore --report DIR``.
RESTORE_REPORT = ("verify_restore.md", "verify_restore.csv")


def _restore_report(folder) -> set[str]:
    """The files of a ``verify --restore`` report in `folder` (replaced with ``--overwrite``, refused without)."""
    return {name for name in RESTORE_REPORT if (Path(folder) / name).exists()}


def run_verify(args, sensor, *, directions, size, sigma, pixel_size, report_dir) -> int:
    """``pushbroom verify --restore``: `pushbroom.restore.verify`, printed (and written with --report)."""
    from pushbroom import restore

    if args.kernel not in restore.KERNELS:
        raise UserError(f"--kernel must be one of {', '.join(restore.KERNELS)}, got {args.kernel!r}")
    if report_dir is not None:   # before the work
        from pushbroom._shared.atomic import check_folder

        check_folder(report_dir, what="--report", overwrite=args.overwrite, names=RESTORE_REPORT,
                     previous=_restore_report, hint="pass --overwrite to replace the report")
    spacing = None if args.spacing is None else option_number("spacing", args.spacing, kind="positive")
    if args.method not in restore.METHODS:
        raise UserError(f"--method must be one of {', '.join(restore.METHODS)}, got {args.method!r}")
    gamma = _cls_gamma(args)
    m = option_number("target-nyquist", args.target_nyquist, kind="positive")
    if not m < 1:
        raise UserError(f"--target-nyquist must be in (0, 1), got {args.target_nyquist!r}")
    kw = {} if size is None else {"size": size}
    try:
        rep = restore.verify(sensor, directions=directions, sigma=sigma, pixel_size=pixel_size, spacing=spacing,
                             kernel=args.kernel, target_nyquist_mtf=m, method=args.method, cls_gamma=gamma, **kw)
    except ValueError as exc:
        raise UserError(one_line(exc)) from None
    how = "Wiener" if rep.method == "wiener" else f"CLS (gamma {rep.cls_gamma:.4g})"
    head = (f"sensor: {sensor.to_dict()}\nproduct: kernel {rep.kernel}, {how} filter, spacing {rep.spacing:.6g}, target MTF "
            f"{m:g} at Nyquist {0.5 / rep.spacing:.6g}, noise gain {rep.noise_gain:.4g}\n"
            f"edge images: {rep.size} x {rep.size} px, guard off; checked: max |measured - predicted| <= "
            f"{restore.MAX_ERROR:g} on [0, Nyquist] without [{restore.STEP_BAND[0]:g}, {restore.STEP_BAND[1]:g}] "
            f"w_cut; flat-field noise within {100 * restore.MAX_NOISE_ERROR:g} %\n"
            + (f"moved off a lattice row or a strong alias: {', '.join(f'{x:g}' for x in rep.skipped)}\n"
               if rep.skipped else ""))
    result = f"result: {'PASS' if rep.passed else 'FAIL'}\n"
    if report_dir is not None:   # both files or neither, in the folder's one commit
        rows = rep.rows()
        cols = sorted({k for r in rows for k in r}, key=lambda k: (k != "check", k))
        csv = ",".join(cols) + "\n" + "".join(",".join(str(r.get(c, "")) for c in cols) + "\n" for r in rows)
        with output_folder(report_dir, overwrite=args.overwrite, names=RESTORE_REPORT, previous=_restore_report,
                           what="--report", hint="pass --overwrite to replace the report") as folder:
            folder.file(RESTORE_REPORT[0]).write_text("# Restored-product verification\n\n" + head + "\n"
                                                      + rep.table_markdown() + "\n" + result, encoding="utf-8")
            folder.file(RESTORE_REPORT[1]).write_text(csv, encoding="utf-8")
            folder.commit(list(RESTORE_REPORT))
    if args.json:
        print(dump_json({"sensor": sensor.to_dict(), "passed": rep.passed, "kernel": rep.kernel,
                         "spacing": rep.spacing, "noise_gain": rep.noise_gain, "size": rep.size, "rows": rep.rows(),
                         "written": [] if report_dir is None else [str(report_dir / n) for n in RESTORE_REPORT]}),
              end="")
    else:
        print(head + rep.table_markdown() + result, end="")
    if report_dir is not None:
        say(args, f"wrote {' and '.join(RESTORE_REPORT)} into {report_dir}")
    return 0 if rep.passed else 1


__all__ = ["register", "run", "run_verify", "FORMATS"]
