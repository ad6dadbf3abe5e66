"""``pushbroom target``: an edge of exactly known MTF, optionally imaged by a sensor."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from pushbroom import load_sensor
from pushbroom._shared import atomic as _atomic
from pushbroom._shared.atomic import one_line

from ._environment import load
from ._common import (
    UserError,
    check_output_files,
    dump_json,
    option_number,
    output_files,
)
from ._options import command, say

_IMAGE_SUFFIXES = (".png", ".tif", ".tiff", ".exr", ".npy")


def register(sub) -> None:
    p = command(
        sub, "target",
        help="write a slanted edge of known MTF (optionally imaged by a sensor) and its theoretical MTF",
        description="Render a Gaussian-blurred straight edge analytically (point-sampled: its MTF is "
        "exp(-2 pi^2 sigma^2 f^2)), or the charge a sensor records of it (--through: the MTF is then "
        "that times Gu's eq. (21) along the normal), and write the MTF it should show (--truth).",
        json="print what was written, and the target's parameters, as JSON",
    )
    p.add_argument("--normal", required=True, metavar="DEG", help="edge normal, degrees from image +x (dark to bright)")
    p.add_argument("--size", required=True, metavar="N", help="image side, pixels")
    p.add_argument("--sigma", default="1.0", metavar="S", help="Gaussian blur, pixels (default 1; >= 0.7 with --through)")
    p.add_argument("--contrast", default="0.8", metavar="C", help="high - low around mid-grey 0.5 (default 0.8)")
    p.add_argument("--offset", default="0.0", metavar="D", help="edge offset from the image centre along the normal, pixels")
    p.add_argument("--sampling", default="point", choices=("point", "area"),
                   help="point: value at the pixel centre (default); area: mean over the pixel")
    p.add_argument("--through", metavar="SENSOR.toml", help="image the edge with this sensor (lengths in pixels)")
    p.add_argument("--preset", metavar="NAME",
                   help="image the edge with a bundled sensor ('pushbroom presets' lists them), its input pixel "
                   "the preset's default_pixel_size unless --pixel-size is given; positions and the truth's "
                   "frequencies are then in pixels of the target image")
    p.add_argument("--pixel-size", dest="pixel_size", metavar="X",
                   help="with --through or --preset: the target's pixel size in the sensor's length unit "
                   "(default 1 with --through, the preset's default_pixel_size with --preset)")
    p.add_argument("--no-guard", action="store_true",
                   help="with --through or --preset: no guard filter (a real, aliasing sensor)")
    p.add_argument("-o", "--output", required=True, metavar="EDGE", help="image file: .png (16-bit) .tif .exr .npy")
    p.add_argument("--truth", required=True, metavar="TRUTH.csv", help="theoretical MTF: frequency, mtf")
    p.add_argument("--overwrite", action="store_true", help="replace existing output files")
    p.set_defaults(func=run)


def positions_path(image_path: Path) -> Path:
    """Where the sample positions of an imaged target go: ``<stem>.positions.npy``."""
    return image_path.with_name(image_path.stem + ".positions.npy")


def truth_csv(freq, mtf, *, normal, sigma, through=None, guard=None, pixel_size=1.0) -> str:
    head = [
        "# theoretical MTF of the edge along its normal",
        f"# normal_angle_deg = {normal:.6f} (from image +x towards +y)",
        "# frequency in cycles per pixel of the target image; mtf normalised to 1 at zero frequency",
        f"# target: Gaussian-blurred edge, sigma = {sigma:g} px, truth exp(-2 pi^2 sigma^2 f^2)",
    ]
    if through is not None:
        head.append(f"# imaged by {through} (guard {'on' if guard else 'off'}): times theory.mtf_polar, eq. (21)")
        if pixel_size != 1.0:
            head.append(f"# target pixel = {pixel_size:g} sensor length units: theory.mtf_polar at frequency / "
                        f"{pixel_size:g}; positions in target pixels")
    head.append("frequency,mtf")
    return "\n".join(head + [f"{f:.10g},{m:.10g}" for f, m in zip(freq, mtf)]) + "\n"


def _sensor(args: argparse.Namespace):
    """(sensor or None, target pixel size in its length unit, how the truth's header names it) of
    --through / --preset / --pixel-size."""
    if args.through is not None and args.preset is not None:
        raise UserError("give either --through or --preset, not both")
    if args.no_guard and args.through is None and args.preset is None:
        raise UserError("--no-guard needs --through SENSOR.toml or --preset NAME")
    if args.pixel_size is not None and args.through is None and args.preset is None:
        raise UserError("--pixel-size needs --through SENSOR.toml or --preset NAME")
    sensor, pixel_size, through = None, 1.0, args.through
    if args.through is not None:
        sensor = load_sensor(args.through)
    elif args.preset is not None:
        from pushbroom import presets

        sensor = presets.load(args.preset)
        pixel_size = presets.info(args.preset).default_pixel_size or 1.0
        through = f"preset {args.preset}"
    if args.pixel_size is not None:
        pixel_size = option_number("pixel-size", args.pixel_size, kind="positive")
    return sensor, pixel_size, through


#: The widest blur of a target, in multiples of its size: wider, the image holds no edge to measure.
MAX_SIGMA_SIZES = 1.0


def run(args: argparse.Namespace) -> int:
    from pushbroom import targets, theory
    from pushbroom.io import write_image

    normal = option_number("normal", args.normal)
    try:
        size = int(args.size)
    except ValueError:
        raise UserError(f"--size must be an integer number of pixels, got {args.size!r}") from None
    if size < 16:
        raise UserError(f"--size must be at least 16 pixels, got {args.size!r}")
    sigma = option_number("sigma", args.sigma, kind="non-negative")
    if sigma > MAX_SIGMA_SIZES * size:
        raise UserError(f"--sigma must be at most {MAX_SIGMA_SIZES * size:g} px ({MAX_SIGMA_SIZES:g} x --size): a "
                        f"wider blur leaves no edge in the {size} x {size} image, got {args.sigma!r}")
    contrast = option_number("contrast", args.contrast, kind="positive")
    if contrast > 1:
        raise UserError(f"--contrast must be in (0, 1], got {args.contrast!r}")
    offset = option_number("offset", args.offset)
    out = Path(args.output)
    if out.suffix.lower() not in _IMAGE_SUFFIXES:
        raise UserError(f"-o must end in {', '.join(_IMAGE_SUFFIXES)}, got {args.output!r}")
    truth = Path(args.truth)
    if truth.suffix.lower() != ".csv":
        raise UserError(f"--truth must end in .csv, got {args.truth!r}")
    sensor, pixel_size, through = _sensor(args)
    if sensor is not None and sigma < 0.7:
        raise UserError(f"--sigma must be at least 0.7 px with --through or --preset (a band-limited input), "
                        f"got {args.sigma!r}")
    outputs = [out, truth] + ([positions_path(out)] if sensor is not None else [])
    if len({str(p.resolve()) for p in outputs}) != len(outputs):
        raise UserError("-o and --truth must name different files")
    whats = ["-o", "--truth", "the positions of -o"][:len(outputs)]
    check_output_files(outputs, overwrite=args.overwrite, what=whats)  # before the work
    load("scipy", "images", "measure", *(("fft", "simulation") if sensor is not None else ()))
    if sensor is not None:  # before rendering: the run's memory is the simulation's
        from pushbroom._shared import memory as _memory

        _memory.check_simulate((size, size), np.float64, sensor, guard=not args.no_guard, boundary="reflect",
                               restored=True)

    img = targets.edge(size, normal=normal, sigma=sigma, low=0.5 - contrast / 2, high=0.5 + contrast / 2,
                       offset=offset, sampling=args.sampling)
    freq = np.linspace(0.0, 1.0 if sensor is None else 0.5, 257)
    mtf = targets.edge_mtf(freq, sigma=sigma, normal=normal, sampling=args.sampling)
    if sensor is None:
        data, positions = img, None
    else:
        from pushbroom.simulator import simulate

        guard = not args.no_guard
        try:
            r = simulate(img, sensor, guard=guard, pixel_size=pixel_size)
        except ValueError as exc:
            raise UserError(one_line(exc)) from None
        data, positions = r.charge, np.asarray(r.positions) / pixel_size   # in target pixels
        mtf = mtf * theory.mtf_polar(sensor, freq / pixel_size, normal - sensor.array_angle, guard=guard)
    text = truth_csv(freq, mtf, normal=normal, sigma=sigma, through=through,
                     guard=None if sensor is None else not args.no_guard, pixel_size=pixel_size)
    fmt = "png16" if out.suffix.lower() == ".png" else None
    with output_files(outputs, overwrite=args.overwrite, what=whats) as files:  # all or nothing
        write_image(files.temp(out), np.asarray(data), format=fmt, overwrite=True)
        if positions is not None:
            _atomic.save_npy(files.temp(positions_path(out)), positions)
        files.temp(truth).write_text(text, encoding="utf-8")
        files.commit()
    written = [out] + ([positions_path(out)] if positions is not None else []) + [truth]
    if args.json:
        print(dump_json({"image": str(out), "positions": None if positions is None else str(positions_path(out)),
                         "truth": str(truth), "normal_deg": normal, "size": size, "sigma": sigma,
                         "contrast": contrast, "offset": offset, "sampling": args.sampling, "through": through,
                         "guard": None if sensor is None else not args.no_guard, "pixel_size": pixel_size,
                         "written": [str(w) for w in written]}), end="")
    say(args, "wrote " + ", ".join(str(w) for w in written))
    return 0
