"""``pushbroom edge-mtf``: slanted-edge MTF of an image (or of lattice samples)."""

from __future__ import annotations

import argparse
import contextlib
import gc
import math
import os
import sys
from pathlib import Path


@contextlib.contextmanager
def _one_blas_thread():
    """OpenBLAS libraries loaded in the block (numpy's, OpenCV's own) start one thread, unless the
    environment chooses. This command's products are of a few samples or a few hundred, which no
    thread pool speeds up, while starting one (threads that spin on a busy machine) costs more than
    measuring one edge: 60 ms of a 0.2 s run. The environment is as it was after the block (child
    processes see the user's settings)."""
    ours = "OPENBLAS_NUM_THREADS" not in os.environ
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    try:
        yield
    finally:
        if ours:
            os.environ.pop("OPENBLAS_NUM_THREADS", None)


if "numpy" not in sys.modules:   # the command line running edge-mtf: this module loads numpy first
    with _one_blas_thread():
        import numpy  # noqa: F401

import numpy as np  # noqa: E402 - after the BLAS set-up above

from pushbroom._shared.atomic import one_line

from ._environment import load, reading
from ._common import (
    UserError,
    check_output_files,
    dump_json,
    option_number,
    output_files,
)
from ._options import command, say


def register(sub) -> None:
    p = command(
        sub, "edge-mtf",
        help="measure the MTF along the normal of a straight edge (slanted-edge method)",
        description="Find the edge in IMAGE (or in --roi), fit it, and print MTF50, the MTF at "
        "Nyquist and the quality figures; optionally write the curve (CSV) and a plot of "
        "ESF, LSF and MTF. Frequencies are in cycles per length unit (--pixel-size, or the "
        "unit of --positions, or the length unit of a simulate OUTDIR).",
        json="print the result as JSON (with the curve, the warnings and the files written)",
    )
    p.add_argument("image", metavar="IMAGE",
                   help="image: .png .tif .exr .npy (one band, or pick one with --band); or a 'pushbroom simulate' "
                   "OUTDIR: its charge on its lattice, beside eq. (21) of its sensor (times the scene's MTF where "
                   "the input's description gives it)")
    p.add_argument("--roi", metavar="X,Y,W,H", help="region of interest: first column, first row, width, height")
    p.add_argument("--positions", metavar="FILE.npy",
                   help="sample positions (rows, cols, 2): x, y of each sample, e.g. positions.npy of 'pushbroom simulate'")
    p.add_argument("--pixel-size", dest="pixel_size", metavar="X", default=None,
                   help="pixel pitch of IMAGE in the length unit (default 1: cycles per pixel; for a GeoTIFF "
                   "its ground sampling distance from the geotransform: cycles per CRS unit)")
    p.add_argument("--band", metavar="K", help="band of a multi-band IMAGE to measure (0-based)")
    p.add_argument("--window", metavar="L", help="half-width of the flat LSF window, length units (default: adaptive)")
    p.add_argument("--linear", action="store_true", help="IMAGE holds linear values: no sRGB decoding of 8-bit data")
    p.add_argument("--csv", metavar="OUT.csv", help="write frequency, MTF")
    p.add_argument("--plot", metavar="OUT.png", help="write a figure of the ESF, LSF and MTF (.png, .pdf, .svg)")
    p.add_argument("--unit", metavar="NAME",
                   help="name of the length unit, for the plot's labels (default: pixel, or 'length unit' "
                   "with --pixel-size or --positions)")
    p.add_argument("--overwrite", action="store_true", help="replace existing --csv / --plot files")
    g = p.add_argument_group("whole image (--auto): every straight edge found and measured")
    g.add_argument("--auto", action="store_true",
                   help="find every straight edge fit for e-SFR and measure each; --csv then writes the per-edge "
                   "table and --plot an overview of the edges coloured by MTF50")
    g.add_argument("--curves", metavar="OUT.csv", help="with --auto: write every edge's curve (id, frequency, mtf)")
    g.add_argument("--direction-plot", dest="direction_plot", metavar="OUT.png",
                   help="with --auto: write a plot of MTF50 against the edge direction")
    g.add_argument("--sensor", metavar="FILE.toml",
                   help="with --auto on lattice samples: the sensor that took them; each edge's curve is reported "
                   "beside eq. (21) (theory.mtf_polar) along its own normal")
    g.add_argument("--no-guard", dest="guard", action="store_false",
                   help="with --sensor: the theory without the guard filter's rect")
    g.add_argument("--report", metavar="DIR",
                   help="with --auto: write edges.csv, edges.json, curves.csv, overview.png and mtf50_direction.png "
                   "into the folder DIR (created if missing; other files of an existing DIR are kept)")
    # nothing of this command needs the interpreter's exit: its process ends at once (`main.entry`)
    p.set_defaults(func=run, quick_exit=True)


def _roi(text: str | None):
    if text is None:
        return None
    try:
        vals = [int(t) for t in text.split(",")]
    except ValueError:
        raise UserError(f"--roi must be four integers X,Y,W,H, got {text!r}") from None
    if len(vals) != 4:
        raise UserError(f"--roi must be four integers X,Y,W,H, got {text!r}")
    return tuple(vals)


def _read(path: str, *, linear: bool, band: str | None):
    """The scene of IMAGE (`pushbroom.scene.open_scene`), one band of it; its nodata mask stays with it."""
    from pushbroom.scene import open_scene

    try:
        scene = open_scene(path, linear=linear, lazy=False)
    except ValueError as exc:
        folder = Path(path).parent
        if "pixels are not square" in str(exc) and (folder / "metadata.json").is_file() \
                and (folder / "positions.npy").is_file():   # a simulate run's GeoTIFF of an oblique lattice
            raise UserError(f"{path!r} holds the samples of an oblique lattice (its grid is sheared, not an image's "
                            f"square pixels); measure them at their positions from the simulate folder: pushbroom "
                            f"edge-mtf {str(folder)!r}") from None
        raise UserError(one_line(exc)) from None
    data = np.asarray(scene.data)
    if data.ndim == 3:
        if band is None:
            names = list(scene.band_names)
            listed = ", ".join(names if len(names) <= 8 else names[:3] + ["...", names[-1]])
            raise UserError(f"{path!r} has {data.shape[2]} bands ({listed}; rows x columns x bands "
                            f"{' x '.join(str(n) for n in data.shape)}); choose one with --band K")
        from ._edge_folder import band_index

        scene = open_scene(scene, bands=[band_index(band, data.shape[2])])
    elif band is not None and band not in ("0",):
        raise UserError(f"--band {band} given but {path!r} has one band")
    return scene


def _ground_units(scene, shape, p: float):
    """(pixel_size, positions, unit name) of a georeferenced scene from its transform, else (p, None, None).

    Square pixels along the axes give the pixel size (the image's own frame,
    cycles per CRS unit); a rotated transform gives the world position of
    every pixel centre, ``A (col + 1/2, row + 1/2)``.
    """
    t = scene.transform
    if t is None or tuple(t) == (1.0, 0.0, 0.0, 0.0, 1.0, 0.0):
        return p, None, None
    unit = {"m": "m", None: "CRS unit"}.get(scene.pixel_unit, scene.pixel_unit)
    a, b, c, d, e, f = t
    if b == 0 and d == 0:
        return float(scene.pixel_size), None, unit
    rows, cols = shape
    cc, rr = np.meshgrid(np.arange(cols) + 0.5, np.arange(rows) + 0.5)
    pos = np.stack([a * cc + b * rr + c, d * cc + e * rr + f], axis=-1)
    return 1.0, pos, unit


def _check_out(path: str | None, suffixes, what: str, overwrite: bool) -> Path | None:
    if path is None:
        return None
    p = Path(path)
    if p.suffix.lower() not in suffixes:
        raise UserError(f"{what} must end in {', '.join(suffixes)}, got {path!r}")
    check_output_files([p], overwrite=overwrite, what=what)
    return p


def curve_csv(m, beside: dict | None = None) -> str:
    """The measured curve as CSV text, with a header naming the units.

    `beside` (`_edge_auto.theory_record`): the theory's curve (and theory x
    scene's) in further columns.
    """
    lines = [
        "# slanted-edge MTF along the edge normal",
        f"# normal_angle_deg = {m.normal_angle:.6f} (from image +x towards +y)",
        "# frequency in cycles per length unit; mtf normalised to 1 at zero frequency",
    ]
    cols = [m.frequency, m.mtf]
    names = ["frequency", "mtf"]
    for key in ("theory_mtf", "expected_mtf"):
        if beside is not None and key in beside:
            cols.append(beside[key])
            names.append(key)
    if len(names) > 2:
        lines.append("# theory_mtf: eq. (21) along the normal; expected_mtf: theory_mtf times the scene's own MTF")
    lines.append(",".join(names))
    lines += [",".join(f"{v:.10g}" for v in row) for row in zip(*cols)]
    return "\n".join(lines) + "\n"


def summary(m) -> dict:
    """The scalar results of a measurement as a plain dict."""
    keys = ("normal_angle", "mtf50", "nyquist", "mtf_at_nyquist", "cutoff", "mtf_at_cutoff", "edge_angle",
            "oversampling", "sample_spacing", "knot_spacing", "method", "empty_bins", "contrast", "noise",
            "window", "taper", "samples")
    out = {k: getattr(m, k) for k in keys}
    for k, v in out.items():
        if isinstance(v, (np.floating, np.integer)):
            out[k] = v.item()
    out["levels"] = [float(x) for x in m.levels]
    out["edge_point"] = [float(x) for x in m.edge_point]
    out["warnings"] = list(m.warnings)
    out["nyquist_label"] = m.nyquist_label
    return out


def save_plot(m, path: Path, *, overwrite: bool = True, **figure) -> None:
    """Figure of ESF (with the samples), LSF and MTF, written through a temporary file (an existing file only with `overwrite`).

    `figure`: keywords of `pushbroom.plot.edge_mtf` (image, positions, pixel_size, roi, unit).
    """
    with output_files([Path(path)], overwrite=overwrite, what="--plot") as files:
        _draw_plot(m, files.temp(path), **figure)
        files.commit()


def _draw_plot(m, path: Path, *, image=None, **figure) -> None:
    """Draw the figure (`pushbroom.plot.edge_mtf`) into the file `path`."""
    import matplotlib.pyplot as plt

    from pushbroom import plot

    fig = plot.edge_mtf(m, image, **figure)
    try:
        fig.savefig(path, dpi=100)
    finally:
        plt.close(fig)


def length_unit(args, *, positions, pixel_size: float, ground: str | None = None) -> str:
    """The name of the length unit: --unit, else a GeoTIFF's ground unit, else pixel for a plain image, else 'length unit'.

    `positions` is anything but None when the samples come with positions.
    """
    if args.unit is not None:
        if not args.unit.strip():
            raise UserError(f"--unit must be a non-empty name, got {args.unit!r}")
        return args.unit.strip()
    if ground:
        return ground
    return "pixel" if positions is None and float(pixel_size) == 1.0 else "length unit"


def _outputs(args, roi) -> tuple[Path | None, Path | None, dict | None]:
    """The checked --csv and --plot paths, and with --auto every output it writes (before the work)."""
    csv_path = _check_out(args.csv, (".csv",), "--csv", args.overwrite)
    plot_path = _check_out(args.plot, (".png", ".pdf", ".svg"), "--plot", args.overwrite)
    _check_not_inputs(args, {"--csv": csv_path, "--plot": plot_path})
    if not args.auto:
        for name in ("curves", "direction_plot", "report", "sensor"):
            if getattr(args, name) is not None:
                raise UserError(f"--{name.replace('_', '-')} needs --auto")
        return csv_path, plot_path, None
    from ._edge_auto import REPORT_FILES, check_report_dir

    if roi is not None:
        raise UserError("--roi and --auto exclude each other (--auto searches the whole image)")
    auto = {
        "csv": csv_path, "plot": plot_path,
        "curves": _check_out(args.curves, (".csv",), "--curves", args.overwrite),
        "directions": _check_out(args.direction_plot, (".png", ".pdf", ".svg"), "--direction-plot", args.overwrite),
        "report": check_report_dir(args.report, args.overwrite),
    }
    _check_not_inputs(args, {"--curves": auto["curves"], "--direction-plot": auto["directions"], **(
        {} if auto["report"] is None else {"--report": [auto["report"] / name for name in REPORT_FILES]})})
    return csv_path, plot_path, auto


def _check_not_inputs(args, outputs: dict) -> None:
    """Refuse an output (a path, or a list of them) that is IMAGE or --positions: the data the run measures.

    With --overwrite it would be replaced by a figure or a table (and the next run would read that).
    """
    inputs = {os.path.realpath(p): (name, p) for name, p in (("IMAGE", args.image), ("--positions", args.positions))
              if p is not None}
    for what, paths in outputs.items():
        for path in (paths if isinstance(paths, list) else [paths]):
            if path is not None and os.path.realpath(path) in inputs:
                name, given = inputs[os.path.realpath(path)]
                raise UserError(f"{what} {str(path)!r} is {name} {given!r}, the data this run measures: write it "
                                "elsewhere")


def _read_positions(path: str):
    """The sample positions of --positions (a .npy, its declared shape checked first)."""
    from pushbroom.io import (
        _npy_header,  # the declared shape against the file and the memory
    )

    try:
        _npy_header(Path(path))
        return np.load(path, allow_pickle=False)
    except (OSError, ValueError) as exc:
        raise UserError(f"--positions {path!r} cannot be read as .npy: {exc}") from None


def run(args: argparse.Namespace) -> int:
    from pushbroom.scene import check_input_path

    from pushbroom import edge

    try:   # before anything opens it: a FIFO's open would block
        check_input_path(args.image)
    except ValueError as exc:
        raise UserError(one_line(exc)) from None

    p = 1.0 if args.pixel_size is None else option_number("pixel-size", args.pixel_size, kind="positive")
    window = None if args.window is None else option_number("window", args.window, kind="positive")
    roi = _roi(args.roi)
    csv_path, plot_path, auto_paths = _outputs(args, roi)
    draws = plot_path is not None or (auto_paths is not None and (auto_paths["directions"] is not None
                                                                  or auto_paths["report"] is not None))
    # what every run of this command imports (scipy for the theory of --sensor, matplotlib for a figure);
    # the rest of scipy only for nodata, lazily: loading it here would add 0.5 s to measuring one edge
    from ._edge_folder import is_folder

    theory = getattr(args, "sensor", None) or is_folder(args.image)
    with _one_blas_thread():
        load(*reading(args.image), "edge", *(("edge_search",) if args.auto else ()),
             *(("scipy",) if theory else ()), *(("plots",) if draws else ()))
    # what the imports made lives to the end: out of the collector's sight, no collection during the
    # run and none at the interpreter's exit walks it (30 ms of a 0.2 s run). Only where the process
    # is the command: a caller's own objects would never be collected again
    if getattr(args, "whole_process", False):
        gc.freeze()
    length_unit(args, positions=args.positions, pixel_size=p)     # --unit checked before the work
    data, mask, positions, p, expect = _samples(args, p)
    unit = length_unit(args, positions=positions, pixel_size=p, ground=args.unit_name)
    if auto_paths is not None:
        from ._edge_auto import run_auto

        return run_auto(args, data, positions, p, window, paths=auto_paths, mask=mask, expect=expect)
    if mask is not None:   # nodata is NaN, which the ROI may not hold (edge.measure says so)
        data = np.where(mask, np.nan, data.astype(float))
    # a file's scene is measured as such: its integer codes' limits and size are known (clipping, quantisation)
    measured = data if args.scene is None else args.scene
    try:
        m = edge.measure(measured, positions=positions, pixel_size=p, roi=roi, window=window)
    except ValueError as exc:  # name the option the library's parameter comes from
        raise UserError(f"--{exc}" if str(exc).startswith("window ") else str(exc)) from None
    beside = None
    if expect is not None:
        from ._edge_auto import theory_record

        beside = theory_record(m, expect)
    written = [p for p in (csv_path, plot_path) if p is not None]
    if written:  # both or neither
        labels = [w for w, p in (("--csv", csv_path), ("--plot", plot_path)) if p is not None]
        with output_files(written, overwrite=args.overwrite, what=labels) as files:
            if csv_path is not None:
                files.temp(csv_path).write_text(curve_csv(m, beside), encoding="utf-8")
            if plot_path is not None:
                _draw_plot(m, files.temp(plot_path), image=data, positions=positions, pixel_size=p, roi=roi,
                           unit=unit)
            files.commit()
    if args.json:
        out = summary(m)
        out["frequency"] = [float(x) for x in m.frequency]
        out["mtf"] = [float(x) for x in m.mtf]
        if expect is not None:
            out.update(unit=unit, theory=expect.describe(), guard=expect.guard, scene_mtf=expect.scene, **beside)
        out["written"] = [str(w) for w in written]
        print(dump_json(out), end="")
    else:
        unit = "cycles/px" if positions is None and p == 1.0 else "cycles per length unit"
        unit = f"cycles per {args.unit_name}" if args.unit_name else unit
        _print_summary(summary(m), m, unit=unit, positions=positions)
        if expect is not None:
            _print_theory(beside, expect, unit=unit)
        for path in written:
            say(args, f"wrote {path}")
    for w in m.warnings:
        print(f"pushbroom edge-mtf: warning: {w}", file=sys.stderr)
    return 0


def _samples(args, p: float):
    """(values, nodata mask, positions, pixel size, expectation) of IMAGE, a file or a simulate folder.

    Sets ``args.unit_name``: the ground unit of a GeoTIFF or the folder's
    length unit, else None; and ``args.scene``: the file's scene (None for a
    folder), which one ROI is measured from (its integer codes known).
    """
    from ._edge_folder import is_folder, read_lattice

    args.unit_name = args.scene = None
    if is_folder(args.image):
        lattice = read_lattice(args)
        args.unit_name = lattice.unit
        return lattice.data, None, lattice.positions, 1.0, lattice.expectation
    scene = args.scene = _read(args.image, linear=args.linear, band=args.band)
    data, mask = np.asarray(scene.data), scene.mask
    positions = None
    if args.positions is None and args.pixel_size is None:
        p, positions, args.unit_name = _ground_units(scene, data.shape, p)
    if args.positions is not None:
        positions = _read_positions(args.positions)
    return data, mask, positions, p, None


def _print_theory(beside: dict, expect, *, unit: str) -> None:
    """The theory's MTF50 beside the measurement, and the difference at Nyquist (human output)."""
    def num(key):
        return math.nan if beside.get(key) is None else beside[key]

    print(f"beside           {expect.describe()}")
    print(f"theory MTF50     {num('theory_mtf50'):.4f} {unit} (eq. (21) alone)")
    if "expected_mtf50" in beside:
        print(f"theory x scene   MTF50 {num('expected_mtf50'):.4f} {unit}")
    print(f"at Nyquist       measured - expected {num('error_at_nyquist'):+.4f}")


def _print_summary(s: dict, m, *, unit: str, positions) -> None:
    """The human output of one measurement: one figure a line."""
    print(f"edge normal      {s['normal_angle']:.3f} deg (edge {s['edge_angle']:.2f} deg from the nearest lattice row)")
    print(f"MTF50            {s['mtf50']:.4f} {unit}")
    if positions is None:
        print(f"MTF at Nyquist   {s['mtf_at_nyquist']:.4f} at {s['nyquist']:.4f} {unit}")
    else:
        print(f"MTF at Nyquist   {s['mtf_at_nyquist']:.4f} ({m.nyquist_label}, {unit})")
    print(f"MTF at cutoff    {s['mtf_at_cutoff']:.4f} at {s['cutoff']:.4f} {unit}")
    print(f"oversampling     {s['oversampling']:.2f}x ({s['method']}, spacing {s['knot_spacing']:.4g}, "
          f"{s['empty_bins']} empty bins)")
    print(f"levels           {s['levels'][0]:.5g} .. {s['levels'][1]:.5g} (contrast {s['contrast']:.5g}, "
          f"noise {s['noise']:.3g})")
    print(f"samples          {s['samples']} (window +-{s['window']:.3g} + taper {s['taper']:.3g})")
