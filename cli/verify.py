"""``pushbroom verify``: the simulator's measured edge MTF against Gu's theory, per direction."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from pushbroom._shared import atomic as _atomic

from ._environment import load
from ._common import (
    UserError,
    add_sensor_arguments,
    default_sensor_path,
    dump_json,
    preset_pixel_size,
    sensor_from_args,
)
from ._options import add_guard_cell, command, say


def register(sub) -> None:
    p = command(
        sub, "verify",
        help="image edges at a sweep of directions, measure their MTF, compare with theory (exit 1 on failure)",
        description="For a sensor, image a band-limited edge at each direction (default every 15 deg and "
        "the across- and along-track directions, skipping edges along a lattice row: a track direction whose "
        "edge runs along one is measured 5 deg off it, as ISO 12233 slants its edge) with the guard filter "
        "on and off, measure the MTF on the charge and on the restored image, and compare with "
        "theory.mtf_polar times the edge's own MTF. "
        "Floors: guard off, max error <= 0.01 on [0, 2 w_cut]; guard on, <= 0.01 on [0, 0.85 w_cut] and "
        "mean MTF <= 0.03 on [1.15, 1.5] w_cut. Exit status 1 if any direction fails.",
        json="print the table as JSON",
    )
    add_sensor_arguments(p)
    p.add_argument("--directions", metavar="DEG,...", help="directions phi from the array, degrees")
    p.add_argument("--size", default=None, metavar="N",
                   help="side of the input edge image, pixels (default: from the sensor's line spread, at least 512)")
    p.add_argument("--sigma", default="1.0", metavar="S", help="Gaussian blur of the edge, pixels (default 1)")
    p.add_argument("--pixel-size", dest="pixel_size", metavar="X", default=None,
                   help="input pixel size in the sensor's length unit (default 1, or the preset's default_pixel_size)")
    p.add_argument("--report", metavar="DIR", help="write verify.csv, verify.md and plots into DIR")
    p.add_argument("--no-plots", action="store_true", help="with --report: tables only")
    p.add_argument("--overwrite", action="store_true", help="replace an existing report in DIR")
    add_guard_cell(p, "cell of the guard and recovery filters")
    g = p.add_argument_group("--restore: the ground-segment product instead of the charge (pushbroom restore)")
    g.add_argument("--restore", action="store_true",
                   help="restore each edge (guard off) and check the product's measured MTF against the predicted "
                   "product MTF on [0, Nyquist] in eight directions, and a noisy flat field's noise against the "
                   "predicted gain (within 5 %%)")
    g.add_argument("--kernel", metavar="NAME", help="with --restore: exact (default), keys, spline, linear")
    g.add_argument("--spacing", metavar="X", help="with --restore: product pixel size (default: holds the cell)")
    g.add_argument("--target-nyquist", dest="target_nyquist", metavar="M",
                   help="with --restore: target MTF at the product's Nyquist (default 0.2)")
    g.add_argument("--method", metavar="NAME",
                   help="with --restore: deconvolution, wiener (default) or cls (constrained least squares)")
    g.add_argument("--cls-gamma", dest="cls_gamma", metavar="G",
                   help="with --restore --method cls: the CLS filter's gamma (default: matched to the Wiener "
                   "filter of the same signal-to-noise ratio at Nyquist)")
    p.set_defaults(func=run)


def _directions(text):
    if text is None:
        return None
    try:
        vals = [float(t) for t in text.split(",") if t.strip()]
    except ValueError:
        raise UserError(f"--directions must be comma-separated degrees, got {text!r}") from None
    if not vals or not all(math.isfinite(v) for v in vals):
        raise UserError(f"--directions must be comma-separated finite degrees, got {text!r}")
    return vals


#: The options of --restore alone, and their defaults (None: chosen by the run).
RESTORE_OPTIONS = {"kernel": "exact", "spacing": None, "target_nyquist": "0.2", "method": "wiener", "cls_gamma": None}


def _restore_options(args: argparse.Namespace) -> None:
    """A warning for options of --restore given without it (a check of the charge ignores them); the defaults set."""
    given = [f"--{name.replace('_', '-')}" for name in RESTORE_OPTIONS if getattr(args, name) is not None]
    if given and not args.restore:
        print(f"pushbroom verify: warning: {', '.join(given)} {'has' if len(given) == 1 else 'have'} no effect "
              "without --restore: the run checks the charge", file=sys.stderr)
    for name, default in RESTORE_OPTIONS.items():
        if getattr(args, name) is None:
            setattr(args, name, default)


def run(args: argparse.Namespace) -> int:
    from pushbroom import verify

    _restore_options(args)
    directions = _directions(args.directions)
    size = None
    if args.size is not None:
        try:
            size = int(args.size)
        except ValueError:
            raise UserError(f"--size must be an integer number of pixels, got {args.size!r}") from None
    try:
        sigma = float(args.sigma)
    except ValueError:
        raise UserError(f"--sigma must be a number of pixels, got {args.sigma!r}") from None
    report_dir = None
    if args.report is not None:
        from pushbroom.verify import report_files

        report_dir = Path(args.report)
        if not args.restore:   # --restore writes its own report's files, checked by restore.run_verify first
            _atomic.check_folder(report_dir, what="--report", overwrite=args.overwrite,
                                 names=["verify.md", "verify.csv"], previous=report_files,
                                 hint="pass --overwrite to replace the report")
    sensor = sensor_from_args(args, default=default_sensor_path())
    load("fft", "scipy", "images", "simulation", "measure", *(("restoration",) if args.restore else ()),
         *(("plots",) if report_dir is not None and not args.no_plots else ()))
    # a preset is in physical units: image its edges at the preset's suggested input pixel size
    if args.pixel_size is not None:
        try:
            pixel_size = float(args.pixel_size)
        except ValueError:
            raise UserError(f"--pixel-size must be a positive number, got {args.pixel_size!r}") from None
    else:
        pixel_size = preset_pixel_size(args) or 1.0
    if args.guard_cell not in ("parallelogram", "voronoi"):
        raise UserError(f"--guard-cell must be parallelogram or voronoi, got {args.guard_cell!r}")
    if args.restore:
        from .restore import run_verify

        return run_verify(args, sensor, directions=directions, size=size, sigma=sigma, pixel_size=pixel_size,
                          report_dir=report_dir)
    rep = verify.run(sensor, directions=directions, size=size, sigma=sigma, pixel_size=pixel_size,
                     guard_cell=args.guard_cell)
    try:
        files = [] if report_dir is None else verify.write_report(rep, report_dir, plots=not args.no_plots,
                                                                  overwrite=args.overwrite)
    except _atomic.OutputExists:   # a run beside this one committed its report first
        raise UserError(f"--report {str(report_dir)!r} already holds a report (another run's, written during this "
                        "one); pass --overwrite to replace the report") from None
    if args.json:
        print(dump_json({"sensor": sensor.to_dict(), "passed": rep.passed, "size": rep.size,
                         "tail_fraction": rep.tail_fraction, "skipped": list(rep.skipped),
                         "track": [{"name": t.name, "direction_deg": t.direction, "measured_at_deg": t.measured_at,
                                    "reason": t.reason} for t in rep.track],
                         "rows": rep.rows(), "written": [str(f) for f in files]}), end="")
    else:
        print(f"sensor: {sensor.to_dict()}")
        if rep.skipped:
            print(f"skipped (edge along a lattice row): {', '.join(f'{x:g}' for x in rep.skipped)}")
        print(verify.track_summary(rep), end="")
        print(f"edge image: {rep.size} x {rep.size} px")
        print(verify.window_summary(rep))
        print(verify.table_markdown(rep), end="")
        print(f"result: {'PASS' if rep.passed else 'FAIL'}")
    if report_dir is not None:
        say(args, f"wrote {len(files)} files into {report_dir}")
    return 0 if rep.passed else 1
