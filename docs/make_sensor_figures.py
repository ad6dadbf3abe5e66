"""Regenerate the focal-plane figures of docs/sensors.md (sec. 6 and 7).

    python docs/make_sensor_figures.py [--out docs/figures] [--dpi 80]

Writes ``quincunx_lattice.png`` (the SPOT 5 THR quincunx: the two arrays'
samples, the union's lattice, its reciprocal lattice and guard cell against
one array's) and ``jitter_distortion.png`` (a grid imaged with sinusoidal
line-of-sight jitter and rebuilt at the nominal lattice, as a processor that
ignores the jitter would), and prints the jitter MTF table of sec. 7.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from pushbroom import Sensor, edge, jitter, presets, reconstruct, simulate, targets, theory

HERE = Path(__file__).resolve().parent


def quincunx_figure():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s = presets.load("spot5_hrg_thr")
    c = s.pitch
    one = s.replace(arrays=((0.0, 0.0),))
    fig, (a, b) = plt.subplots(1, 2, figsize=(8.4, 4.0))
    r1, r2 = s.lattice_vectors
    for k, (mark, col) in enumerate((("o", "C0"), ("s", "C1"))):
        d = s.array_offsets[k]
        pts = np.array([d + m * r1 + n * r2 for m in range(-2, 3) for n in range(-2, 3)])
        a.plot(pts[:, 0], pts[:, 1], mark, color=col, label=f"array {k + 1}, offset {s.arrays[k]}")
    for u, name in zip(s.sampling_vectors, ("u1", "u2")):
        a.annotate("", xy=u, xytext=(0, 0), arrowprops=dict(arrowstyle="->", color="k"))
        a.text(*(1.1 * u), name)
    a.set(title="samples: quincunx (2.5 m on the diagonals)", xlabel="x (m)", ylabel="y (m)", aspect="equal")
    a.legend(loc="lower left", fontsize=7)
    w = np.linspace(-0.3, 0.3, 601)
    WX, WY = np.meshgrid(w, w)
    b.contourf(WX, WY, theory.in_guard_cell(s, WX, WY), levels=[0.5, 1.5], colors=["C1"], alpha=0.35)
    b.contour(WX, WY, theory.in_guard_cell(one, WX, WY), levels=[0.5], colors="C0")
    g1, g2 = s.sampling_reciprocal_vectors
    rec = np.array([p * g1 + q * g2 for p in range(-2, 3) for q in range(-2, 3)])
    b.plot(rec[:, 0], rec[:, 1], "k.", ms=4)
    b.set(title="guard cells: union (shaded), one array (line)", xlabel="wx (cycles/m)", ylabel="wy (cycles/m)",
          aspect="equal", xlim=(-0.3, 0.3), ylim=(-0.3, 0.3))
    fig.tight_layout()
    return fig


def _grid_target(n=160, period=20, sigma=1.2):
    y, x = np.mgrid[0:n, 0:n]
    d = np.minimum(np.abs((x % period) - period / 2), np.abs((y % period) - period / 2))
    img = (d < 1.5).astype(float)
    from scipy.ndimage import gaussian_filter

    return gaussian_filter(img, sigma, mode="wrap")


def jitter_figure():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s = Sensor.from_fill_factors(2.0, fill_factor=1.0, duty_cycle=1.0)
    img = _grid_target()
    lines = 70
    j = jitter.sinusoidal(s, lines, amplitude=[(1.6, 0.0), (0.0, 0.9)], frequency=[1 / 60.0, 1 / 25.0],
                          phase=[(0.0, 0.0), (90.0, 90.0)])
    r = simulate(img, s, boundary="periodic", origin=(4.0, 10.0), lines=lines, detectors=76,
                 line_offsets=j.offsets)
    nominal = r.positions - j.offsets[:, None, :]
    seen = reconstruct(r.charge, nominal, img.shape, periodic=False)
    fig, (a, b, c) = plt.subplots(1, 3, figsize=(10.5, 3.6))
    a.imshow(img, cmap="gray")
    a.set(title="input (grid, 20 px)")
    b.imshow(seen, cmap="gray", vmin=seen.min(), vmax=seen.max())
    b.set(title="rebuilt at the nominal lattice")
    for ax in (a, b):
        ax.set(xlim=(0, 159), ylim=(159, 0), xticks=[], yticks=[])
    y = r.origin[1] + np.arange(lines) * s.line_spacing     # each line's nominal y, as in the images
    c.plot(j.offsets[:, 0], y, label="x offset")
    c.plot(j.offsets[:, 1], y, label="y offset")
    c.set(title="line offsets", xlabel="offset (px)", ylabel="nominal y of the line (px)", ylim=(159, 0))
    c.legend(fontsize=7)
    fig.tight_layout()
    return fig


def jitter_mtf_table() -> str:
    """The slanted-edge MTF of a sensor with jitter against theory times the jitter's closed form."""
    s = Sensor.from_fill_factors(2.0, fill_factor=0.9, duty_cycle=0.8)
    n, normal, sig, lines = 256, 100.0, 1.0, 120
    img = targets.edge(n, normal=normal, sigma=sig, offset=0.3)
    e = np.array([math.cos(math.radians(normal)), math.sin(math.radians(normal))])
    f = np.array([0.05, 0.1, 0.15, 0.2, 0.25])
    base = targets.edge_mtf(f, sigma=sig) * theory.mtf_polar(s, f, normal, guard=False)
    rows = ["| jitter | w (cycles/px) | measured | theory x realised | theory x closed form | closed form |",
            "|---|---|---|---|---|---|"]
    cases = [("sinusoid A = 0.8 px", jitter.sinusoidal(s, lines, amplitude=0.8 * e, frequency=1 / (2 * math.pi * 3.7)),
              jitter.sinusoidal_mtf(f, 0.8)),
             ("Gaussian sigma = 0.5 px", jitter.random(s, lines, psd=lambda w: 0.25 / 0.5 + 0 * w, seed=3,
                                                        max_frequency=0.5), jitter.gaussian_mtf(f, 0.5))]
    for name, j, closed in cases:
        off = (j.offsets @ e)[:, None] * e[None, :]     # the component along the edge normal
        r = simulate(img, s, guard=False, restored=False, line_offsets=off)
        nominal = r.positions - off[:, None, :]
        m = edge.measure(r.charge, positions=nominal, frequencies=f, roi=(10, 10, r.detectors - 20, lines - 20))
        # the characteristic function of the offsets of the lines measured (the ROI's)
        real = np.abs(np.exp(-2j * np.pi * np.outer(f, j.offsets[10:-10] @ e)).mean(axis=1))
        for k in range(f.size):
            rows.append(f"| {name} | {f[k]:.2f} | {m.mtf[k]:.3f} | {base[k] * real[k]:.3f} | "
                        f"{base[k] * closed[k]:.3f} | {closed[k]:.3f} |")
    return "\n".join(rows)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=HERE / "figures")
    p.add_argument("--dpi", type=float, default=80.0)
    args = p.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    print(jitter_mtf_table())
    for name, make in (("quincunx_lattice.png", quincunx_figure), ("jitter_distortion.png", jitter_figure)):
        path = args.out / name
        make().savefig(path, dpi=args.dpi)
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
