"""``pushbroom mtf``: the theory's one-number summaries per direction, and figures."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from pushbroom import theory

from ._environment import load
from ._common import (
    OVERWRITE_HINT,
    UserError,
    add_sensor_arguments,
    check_output_files,
    default_sensor_path,
    dump_json,
    sensor_from_args,
)
from ._options import add_guard_cell, command, say


def register(sub) -> None:
    p = command(
        sub, "mtf",
        help="cutoff, MTF at cutoff, MTF50 and N_e per direction (Gu 1982 eqs. 21-26)",
        description="Print, for a set of directions phi (degrees from the array), the "
        "guard-cell cutoff, the MTF at the cutoff, MTF50 and the equivalent bandwidth N_e.",
        json="print JSON instead of a table (mtf50 is null where the MTF never falls to 0.5)",
    )
    add_sensor_arguments(p)
    p.add_argument(
        "--directions", metavar="DEG,...", default="0,15,30,45,60,75,90,105,120,135,150,165",
        help="directions phi from the array, degrees (default every 15)",
    )
    p.add_argument("--no-guard", action="store_true", help="MTF50 and N_e without the guard filter")
    add_guard_cell(p, "the guard cell whose edge is the cutoff")
    p.add_argument("--plot", metavar="OUT.png", help="write the MTF surface, polar cuts and lattice figure")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --plot file")
    p.set_defaults(func=run)


def _directions(text: str) -> np.ndarray:
    try:
        phi = np.array([float(t) for t in text.split(",") if t.strip()])
    except ValueError:
        raise UserError(f"--directions must be comma-separated degrees, got {text!r}") from None
    if phi.size == 0 or not np.all(np.isfinite(phi)):
        raise UserError(f"--directions must be comma-separated finite degrees, got {text!r}")
    return phi


def summary(sensor, phi, *, guard: bool = True, guard_cell: str = "parallelogram") -> list[dict]:
    """One row per direction: the figures `pushbroom mtf` prints."""
    rows = []
    kw = {} if guard_cell == "parallelogram" else {"guard_cell": guard_cell}
    for p in phi:
        rows.append(
            {
                "direction_deg": float(p),
                "cutoff": float(theory.cutoff(sensor, p, **kw)),
                "mtf_at_cutoff": float(theory.nyquist_mtf(sensor, p, **kw)),
                "mtf50": float(theory.mtf50(sensor, p, guard=guard, **kw)),
                "equivalent_bandwidth": float(theory.equivalent_bandwidth(sensor, p, guard=guard, **kw)),
            }
        )
    return rows


#: Significant digits of the table: a fixed number of decimals would print a
#: 1000 m pitch's cutoff (0.0005 cycles per metre) with one digit.
TABLE_DIGITS = 4


def nyquist_line(sensor, guard_cell: str = "parallelogram") -> str:
    """"MTF at Nyquist" across and along the track, and along and across the array where they differ.

    Along-track is the scan direction theta (phi = theta from the array);
    across-track is perpendicular to it. Only at theta = 90 are they the
    array's own directions phi = 90 and phi = 0.
    """
    def nyq(phi):
        return float(theory.nyquist_mtf(sensor, phi, guard_cell=guard_cell))

    across, along = sensor.across_track_direction, sensor.along_track_direction
    text = f"MTF at Nyquist: across-track {nyq(across):.4f}, along-track {nyq(along):.4f}   "
    if across == 0.0 and along == 90.0:
        return text + "(phi = 0 and 90 deg from the array: the scan is perpendicular to it)"
    return text + (f"(phi = {across:g} and {along:g} deg from the array, the scan at theta = {sensor.scan_angle:g}); "
                   f"along the array (phi = 0) {nyq(0.0):.4f}, across it (phi = 90) {nyq(90.0):.4f}")


def _fmt(x: float) -> str:
    return f"{'-':>10}" if math.isnan(x) else f"{x:#10.{TABLE_DIGITS}g}"


def run(args: argparse.Namespace) -> int:
    phi = _directions(args.directions)
    if args.plot is not None:
        if Path(args.plot).suffix.lower() not in (".png", ".pdf", ".svg"):
            raise UserError(f"--plot must end in .png, .pdf or .svg, got {args.plot!r}")
        check_output_files([Path(args.plot)], overwrite=args.overwrite, what="--plot")
    if args.guard_cell not in theory.GUARD_CELLS:
        raise UserError(f"--guard-cell must be parallelogram or voronoi, got {args.guard_cell!r}")
    sensor = sensor_from_args(args, default=default_sensor_path())
    load("scipy", *(("plots",) if args.plot is not None else ()))
    guard = not args.no_guard
    cell = args.guard_cell
    rows = summary(sensor, phi, guard=guard, guard_cell=cell)
    if args.plot is not None:   # before the results: stdout never claims a figure that failed
        from pushbroom import plot
        from pushbroom._shared.atomic import OutputExists

        try:
            plot.save_overview(sensor, args.plot, overwrite=args.overwrite)
        except OutputExists:   # a run beside this one committed it first: named as the check before the work names it
            raise UserError(f"--plot {args.plot!r} exists; {OVERWRITE_HINT}") from None
    if args.json:
        nyq = {"across_track": float(theory.nyquist_mtf(sensor, sensor.across_track_direction, guard_cell=cell)),
               "along_track": float(theory.nyquist_mtf(sensor, sensor.along_track_direction, guard_cell=cell)),
               "across_track_direction_deg": sensor.across_track_direction,
               "along_track_direction_deg": sensor.along_track_direction,
               "along_array": float(theory.nyquist_mtf(sensor, 0.0, guard_cell=cell)),
               "across_array": float(theory.nyquist_mtf(sensor, 90.0, guard_cell=cell))}
        # strict JSON (RFC 8259) has no NaN: "never falls to 0.5" is null
        rows = [{k: (None if isinstance(x, float) and math.isnan(x) else x) for k, x in r.items()} for r in rows]
        print(dump_json({"sensor": sensor.to_dict(), "guard": guard, "guard_cell": cell, "mtf_at_nyquist": nyq,
                         "directions": rows, "written": [] if args.plot is None else [args.plot]}), end="")
    else:
        print(f"sensor: {sensor.to_dict()}")
        cell_text = "" if cell == "parallelogram" else f", {cell} cell"
        print(f"guard filter: {'on' if guard else 'off'}{cell_text}   (frequencies in cycles per length unit)")
        print(nyquist_line(sensor, cell))
        print(f"{'phi(deg)':>9} {'cutoff':>10} {'MTF@cut':>10} {'MTF50':>10} {'N_e':>10}")
        for r in rows:
            print(
                f"{r['direction_deg']:9.2f} {_fmt(r['cutoff'])} {_fmt(r['mtf_at_cutoff'])} "
                f"{_fmt(r['mtf50'])} {_fmt(r['equivalent_bandwidth'])}"
            )
    if args.plot is not None:
        say(args, f"wrote {args.plot}")
    return 0
