"""``pushbroom edge-mtf``: slanted-edge MTF of an image (or of lattice samples)."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

from ._common import UserError, check_output_files, dump_json, option_number, output_files


def register(sub) -> None:
    p = sub.add_parser(
        "edge-mtf",
        help="measure the MTF along the normal of a straight edge (slanted-edge method)",
        description="Find the edge in IMAGE (or in --roi), fit it, and print MTF50, the MTF at "
        "Nyquist and the quality figures; optionally write the curve (CSV) and a plot of "
        "ESF, LSF and MTF. Frequencies are in cycles per length unit (--pixel-size, or the "
        "unit of --positions).",
    )
    p.add_argument("image", metavar="IMAGE", help="image: .png .tif .exr .npy (one band, or pick one with --band)")
    p.add_argument("--roi", metavar="X,Y,W,H", help="region of interest: first column, first row, width, height")
    p.add_argument("--positions", metavar="FILE.npy",
                   help="sample positions (rows, cols, 2): x, y of each sample, e.g. positions.npy of 'pushbroom simulate'")
    p.add_argument("--pixel-size", dest="pixel_size", metavar="X", default="1",
                   help="pixel pitch of IMAGE in the length unit (default 1: cycles per pixel)")
    p.add_argument("--band", metavar="K", help="band of a multi-band IMAGE to measure (0-based)")
    p.add_argument("--window", metavar="L", help="half-width of the flat LSF window, length units (default: adaptive)")
    p.add_argument("--linear", action="store_true", help="IMAGE holds linear values: no sRGB decoding of 8-bit data")
    p.add_argument("--csv", metavar="OUT.csv", help="write frequency, MTF")
    p.add_argument("--plot", metavar="OUT.png", help="write a figure of the ESF, LSF and MTF (.png, .pdf, .svg)")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument("--overwrite", action="store_true", help="replace existing --csv / --plot files")
    p.set_defaults(func=run)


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


def _read(path: str, *, linear: bool, band: str | None) -> np.ndarray:
    from pushbroom.io import read_image

    data = np.asarray(read_image(path, linear=linear).data)
    if data.ndim == 3:
        if band is None:
            if data.shape[2] == 1:
                return data[..., 0]
            raise UserError(f"{path!r} has {data.shape[2]} bands; choose one with --band K")
        try:
            k = int(band)
        except ValueError:
            raise UserError(f"--band must be an integer, got {band!r}") from None
        if not 0 <= k < data.shape[2]:
            raise UserError(f"--band must be in 0..{data.shape[2] - 1}, got {band!r}")
        return data[..., k]
    if band is not None and band not in ("0",):
        raise UserError(f"--band {band} given but {path!r} has one band")
    return data


def _check_out(path: str | None, suffixes, what: str, overwrite: bool) -> Path | None:
    if path is None:
        return None
    p = Path(path)
    if p.suffix.lower() not in suffixes:
        raise UserError(f"{what} must end in {', '.join(suffixes)}, got {path!r}")
    check_output_files([p], overwrite=overwrite, what=what)
    return p


def curve_csv(m) -> str:
    """The measured curve as CSV text, with a header naming the units."""
    lines = [
        "# slanted-edge MTF along the edge normal",
        f"# normal_angle_deg = {m.normal_angle:.6f} (from image +x towards +y)",
        "# frequency in cycles per length unit; mtf normalised to 1 at zero frequency",
        "frequency,mtf",
    ]
    lines += [f"{f:.10g},{v:.10g}" for f, v in zip(m.frequency, m.mtf)]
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
    return out


def save_plot(m, path: Path, *, overwrite: bool = True) -> None:
    """Figure of ESF, LSF and MTF, written through a temporary file (an existing file only with `overwrite`)."""
    with output_files([Path(path)], overwrite=overwrite, what="--plot") as files:
        _draw_plot(m, files.temp(path))
        files.commit()


def _draw_plot(m, path: Path) -> None:
    """Draw the figure of ESF, LSF and MTF into the file `path`."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 3, figsize=(11, 3.2))
    ax[0].plot(m.esf_position, m.esf, "k-", lw=1)
    ax[0].set_title("ESF")
    ax[0].set_xlabel("distance to the edge")
    ax[1].plot(m.lsf_position, m.lsf, "k-", lw=1)
    ax[1].set_title("LSF (unit area)")
    ax[1].set_xlabel("distance to the edge")
    ax[2].plot(m.frequency, m.mtf, "k-", lw=1)
    if math.isfinite(m.nyquist):
        ax[2].axvline(m.nyquist, color="0.6", lw=0.8)
    ax[2].set_title(f"MTF (normal {m.normal_angle:.2f} deg)")
    ax[2].set_xlabel("cycles per length unit")
    ax[2].set_ylim(0, 1.05)
    fig.tight_layout()
    try:
        fig.savefig(path, dpi=100)
    finally:
        plt.close(fig)


def run(args: argparse.Namespace) -> int:
    from pushbroom import edge

    p = option_number("pixel-size", args.pixel_size, kind="positive")
    window = None if args.window is None else option_number("window", args.window, kind="positive")
    roi = _roi(args.roi)
    csv_path = _check_out(args.csv, (".csv",), "--csv", args.overwrite)
    plot_path = _check_out(args.plot, (".png", ".pdf", ".svg"), "--plot", args.overwrite)
    data = _read(args.image, linear=args.linear, band=args.band)
    positions = None
    if args.positions is not None:
        try:
            positions = np.load(args.positions, allow_pickle=False)
        except (OSError, ValueError) as exc:
            raise UserError(f"--positions {args.positions!r} cannot be read as .npy: {exc}") from None
    m = edge.measure(data, positions=positions, pixel_size=p, roi=roi, window=window)
    written = [p for p in (csv_path, plot_path) if p is not None]
    if written:  # both or neither
        labels = [w for w, p in (("--csv", csv_path), ("--plot", plot_path)) if p is not None]
        with output_files(written, overwrite=args.overwrite, what=labels) as files:
            if csv_path is not None:
                files.temp(csv_path).write_text(curve_csv(m), encoding="utf-8")
            if plot_path is not None:
                _draw_plot(m, files.temp(plot_path))
            files.commit()
    if args.json:
        out = summary(m)
        out["frequency"] = [float(x) for x in m.frequency]
        out["mtf"] = [float(x) for x in m.mtf]
        print(dump_json(out), end="")
    else:
        s = summary(m)
        unit = "cycles/px" if positions is None and p == 1.0 else "cycles per length unit"
        print(f"edge normal      {s['normal_angle']:.3f} deg (edge {s['edge_angle']:.2f} deg from the nearest lattice row)")
        print(f"MTF50            {s['mtf50']:.4f} {unit}")
        print(f"MTF at Nyquist   {s['mtf_at_nyquist']:.4f} at {s['nyquist']:.4f} {unit}")
        print(f"MTF at cutoff    {s['mtf_at_cutoff']:.4f} at {s['cutoff']:.4f} {unit}")
        print(f"oversampling     {s['oversampling']:.2f}x ({s['method']}, spacing {s['knot_spacing']:.4g}, "
              f"{s['empty_bins']} empty bins)")
        print(f"levels           {s['levels'][0]:.5g} .. {s['levels'][1]:.5g} (contrast {s['contrast']:.5g}, "
              f"noise {s['noise']:.3g})")
        print(f"samples          {s['samples']} (window +-{s['window']:.3g} + taper {s['taper']:.3g})")
        for path in (csv_path, plot_path):
            if path is not None:
                print(f"wrote {path}")
    for w in m.warnings:
        print(f"pushbroom edge-mtf: warning: {w}", file=sys.stderr)
    return 0
