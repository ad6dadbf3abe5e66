"""Figures of docs/edge.md's whole-image section: an overview of `pushbroom edge-mtf --auto`.

    python docs/make_edge_figures.py [--out docs/figures]

Renders a 512 x 512 16-bit chart of four rotated dark squares (Gaussian
sigma 0.6 to 1.3 px, `pushbroom.targets.rectangles`) with one side partly
covered by a bright patch and a square too small to measure, finds and measures its edges (`pushbroom.edge.measure_edges`)
and writes `edge_overview.png` (edges outlined, numbered, coloured by MTF50)
and `edge_directions.png` (MTF50 against the direction of the normal).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from pushbroom import edge, targets
from pushbroom.measure.edge._plots import survey_directions, survey_overview


def chart():
    """Four squares blurred by sigma 0.6, 0.8, 1.0, 1.3 px, one side half covered, one square too small."""
    bg = 0.8
    img = np.full((512, 512), bg)
    squares = [(128.0, 128.0, 4.0, 0.6), (384.0, 128.0, 17.0, 0.8), (128.0, 384.0, 29.0, 1.0), (384.0, 384.0, 41.0, 1.3)]
    for cx, cy, ang, sigma in squares:
        img += targets.rectangles(512, [(cx, cy, 160.0, 160.0, ang, 0.1)], sigma=sigma, background=bg) - bg
    # a bright patch over part of one side: the band of that side keeps clear of it
    img += targets.rectangles(512, [(150.0, 48.0, 40.0, 30.0, 0.0, 0.2)], sigma=0.7, background=0.0)
    # a square too small to measure: rejected, with its reason
    img += targets.rectangles(512, [(256.0, 256.0, 20.0, 20.0, 10.0, -0.7)], sigma=0.7, background=0.0)
    return np.round(np.clip(img, 0, 1) * 65535).astype(np.uint16)


def make(out: Path) -> list[Path]:
    img = chart()
    survey = edge.measure_edges(img)
    paths = []
    for name, fig in (("edge_overview.png", survey_overview(img, survey)),
                      ("edge_directions.png", survey_directions(survey))):
        path = out / name
        fig.savefig(path, dpi=64)
        paths.append(path)
    return paths


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parent / "figures")
    a = ap.parse_args(argv)
    for p in make(a.out):
        print(f"wrote {p} ({p.stat().st_size // 1024} KiB)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
