"""Regenerate docs/figures/ and print the isotropy tables of docs/theory.md.

    python docs/make_figures.py            # figures and tables
    python docs/make_figures.py --tables   # tables only (no matplotlib needed)

The paper's figs. 5 and 7 take a = b = v tau; here also c = a and v T = v tau
(continuous sampling, full fill), lengths in units of c.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from pushbroom import Sensor, theory

HERE = Path(__file__).resolve().parent
THETAS = (90.0, 75.0, 60.0, 45.0, 30.0)
FREQUENCIES = (0.25, 0.35, 0.45)  # cycles per c


def paper_sensor(theta: float) -> Sensor:
    """a = b = v tau = c = v T = 1 at scan angle `theta` (figs. 5-7)."""
    return Sensor(pitch=1.0, aperture_length=1.0, aperture_width=1.0, scan_speed=1.0,
                  integration_time=1.0, line_period=1.0, scan_angle=theta)


def isotropy_table(thetas=THETAS, frequencies=FREQUENCIES, *, guard: bool = False) -> str:
    """Markdown table: spread of MTF_phi(w) over phi, and the worst direction."""
    head = "| theta (deg) | " + " | ".join(f"w = {w}/c: spread (worst phi)" for w in frequencies) + " |"
    lines = [head, "|---" * (len(frequencies) + 1) + "|"]
    for th in thetas:
        cells = []
        for w in frequencies:
            iso = theory.isotropy(paper_sensor(th), w, guard=guard)
            cells.append(f"{iso.spread:.4f} ({iso.worst_direction:.1f})")
        lines.append(f"| {th:g} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def theta_scan(w: float = 0.35, step: float = 5.0) -> str:
    """The spread at `w` for theta from `step` to 90 deg, and the most isotropic theta."""
    thetas = np.arange(step, 90.0 + step / 2, step)
    spreads = np.array([theory.isotropy(paper_sensor(t), w).spread for t in thetas])
    best = thetas[int(np.argmin(spreads))]
    row = ", ".join(f"{t:g}: {s:.4f}" for t, s in zip(thetas, spreads))
    return (f"spread at w = {w}/c by theta (deg): {row}\n"
            f"most isotropic: theta = {best:g} deg (spread {spreads.min():.4f}); "
            f"range over theta {spreads.max() - spreads.min():.4f}")


#: The guard cells compared in docs/theory.md sec. 9.
CELL_CASES = ((90.0, "parallelogram"), (90.0, "voronoi"), (45.0, "parallelogram"), (45.0, "voronoi"))


def guard_cell_table(step: float = 0.25) -> str:
    """Markdown table: spread over phi of the cell-dependent figures, per scan angle and cell.

    For each, ``min - max`` and ``min / max`` over phi in [0, 180) of the
    cutoff w_cut(phi), the MTF at the cutoff (eq. (24)) and the equivalent
    bandwidth N_e with the guard filter (eq. (26)).
    """
    phi = np.arange(0.0, 180.0, step)
    coarse = phi[:: max(1, int(round(2.0 / step)))]
    lines = ["| theta (deg) | cell | w_cut: min-max (min/max) | MTF at w_cut: min-max (spread) "
             "| N_e, guard on: min-max (spread) |", "|---|---|---|---|---|"]
    for th, cell in CELL_CASES:
        s = paper_sensor(th)
        wc = theory.cutoff(s, phi, guard_cell=cell)
        ny = theory.nyquist_mtf(s, phi, guard_cell=cell)
        ne = theory.equivalent_bandwidth(s, coarse, guard_cell=cell)
        lines.append(f"| {th:g} | {cell} | {wc.min():.4f}-{wc.max():.4f} ({wc.min() / wc.max():.3f}) | "
                     f"{ny.min():.4f}-{ny.max():.4f} ({ny.max() - ny.min():.4f}) | "
                     f"{ne.min():.4f}-{ne.max():.4f} ({ne.max() - ne.min():.4f}) |")
    return "\n".join(lines)


def guard_cell_figure():
    """The two cells at theta = 45 deg beside the square of theta = 90, and w_cut(phi) of each."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax, bx) = plt.subplots(1, 2, figsize=(10, 4.4))
    s45, s90 = paper_sensor(45.0), paper_sensor(90.0)
    w1, w2 = s45.reciprocal_vectors
    pts = np.array([p * w1 + q * w2 for p in range(-3, 4) for q in range(-3, 4)])
    ax.plot(pts[:, 0], pts[:, 1], "k.", ms=4, label="reciprocal lattice, theta = 45")
    styles = {("parallelogram", 45.0): ("C0", "-"), ("voronoi", 45.0): ("C3", "-"),
              ("parallelogram", 90.0): ("0.5", ":")}
    for (cell, th), (col, ls) in styles.items():
        s = s45 if th == 45.0 else s90
        v = theory.guard_cell_vertices(s, guard_cell=cell)
        v = np.vstack([v, v[:1]])
        ax.plot(v[:, 0], v[:, 1], color=col, ls=ls, lw=1.5, label=f"{cell}, theta = {th:g}")
    ax.set_aspect("equal")
    ax.set_xlim(-1.6, 1.6)
    ax.set_ylim(-1.6, 1.6)
    ax.set_xlabel("w_x (cycles per c)")
    ax.set_ylabel("w_y (cycles per c)")
    ax.legend(fontsize=7, loc="upper right")
    ax.set_title("guard cells (a = b = v tau = c = v T)", fontsize=9)
    phi = np.arange(0.0, 180.0, 0.25)
    for th, cell in CELL_CASES:
        if (th, cell) == (90.0, "voronoi"):
            continue  # the square lattice's Voronoi cell is its parallelogram
        col, ls = styles[(cell, th)]
        bx.plot(phi, theory.cutoff(paper_sensor(th), phi, guard_cell=cell), color=col, ls=ls,
                label=f"{cell}, theta = {th:g}" + (" (= voronoi)" if th == 90.0 else ""))
    bx.set_xlabel("phi (deg from the array direction i)")
    bx.set_ylabel("w_cut (cycles per c)")
    bx.set_xlim(0, 180)
    bx.legend(fontsize=7)
    bx.set_title("cutoff along phi: the cell's edge", fontsize=9)
    fig.tight_layout()
    return fig


def make_figures(out: Path, dpi: float) -> list[Path]:
    from pushbroom import plot

    out.mkdir(parents=True, exist_ok=True)
    s90, s45 = paper_sensor(90.0), paper_sensor(45.0)
    figures = {
        "fig5_theta90.png": plot.mtf_surface(s90, unit="c"),
        "fig7_theta45.png": plot.mtf_surface(s45, unit="c"),
        "lattice_theta45.png": plot.lattice(s45, cells=2, unit="c"),
        "polar_theta90.png": plot.polar_cuts(s90, FREQUENCIES, guard=False, unit="c"),
        "polar_theta45.png": plot.polar_cuts(s45, FREQUENCIES, guard=False, unit="c"),
        "guard_cells.png": guard_cell_figure(),
    }
    written = []
    for name, fig in figures.items():
        path = out / name
        fig.savefig(path, dpi=dpi)
        written.append(path)
    return written


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=HERE / "figures", help="folder for the PNGs")
    p.add_argument("--dpi", type=float, default=80.0)
    p.add_argument("--tables", action="store_true", help="print the tables only")
    args = p.parse_args(argv)
    print("Isotropy of MTF_phi (a = b = v tau = c = v T), guard filter off:\n")
    print(isotropy_table())
    print("\nSame, guard filter on:\n")
    print(isotropy_table(guard=True))
    print()
    print(theta_scan())
    print("\nThe guard cell's shape (docs/theory.md sec. 9), guard filter on:\n")
    print(guard_cell_table())
    if not args.tables:
        for path in make_figures(args.out, args.dpi):
            print(f"wrote {path.relative_to(HERE.parent) if path.is_relative_to(HERE.parent) else path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
