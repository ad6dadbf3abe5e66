"""``pushbroom presets``: list the bundled sensor presets, or show one."""

from __future__ import annotations

import argparse

from pushbroom import presets, theory

from ._common import UserError, dump_json
from ._options import command


def register(sub) -> None:
    p = command(
        sub, "presets",
        help="list the bundled sensor presets (paper figures, published instruments)",
        description="List the bundled sensor presets: name, units, modelled MTF at Nyquist "
        "across and along the track (the scan direction theta; phi = 0 and 90 deg from the array when "
        "theta = 90) and the published value where known. "
        "Use one with --preset NAME wherever a sensor is taken.",
        json="print JSON instead of a table (with NAME: the preset's figures instead of its file)",
        quiet=False,   # no notes, no progress and no files: nothing to silence
    )
    p.add_argument("name", nargs="?", metavar="NAME", help="show this preset's file (sources, assumptions)")
    p.set_defaults(func=run)


def _factor_label(f) -> str:
    """A factor's kind, with the obscuration ratio for diffraction (0: a clear pupil)."""
    if getattr(f, "kind", None) == "diffraction":
        return f"diffraction (eps {f.obscuration:g})"
    return str(getattr(f, "kind", type(f).__name__))


def _row(name: str) -> dict:
    i = presets.info(name)
    pf = i.published_mtf_frequency
    return {
        "name": name,
        "description": i.description,
        "length_unit": i.length_unit,
        "time_unit": i.time_unit,
        "default_pixel_size": i.default_pixel_size,
        "mtf_nyquist_across": float(theory.nyquist_mtf(i.sensor, i.sensor.across_track_direction)),
        "mtf_nyquist_along": float(theory.nyquist_mtf(i.sensor, i.sensor.along_track_direction)),
        "published_mtf": i.published_mtf,
        "published_mtf_note": i.published_mtf_note,
        "published_mtf_frequency": pf,
        "mtf_at_published_frequency_across": None if pf is None else
        float(theory.mtf_polar(i.sensor, pf, 0.0, guard=False)),
        "mtf_at_published_frequency_along": None if pf is None else
        float(theory.mtf_polar(i.sensor, pf, 90.0, guard=False)),
        "optics": ", ".join(_factor_label(f) for f in i.sensor.factors) if i.sensor.factors else "none",
        "has_optics": i.has_optics,
        "path": str(i.path),
    }


def run(args: argparse.Namespace) -> int:
    if args.name is not None:
        if args.name not in presets.names():
            raise UserError(f"unknown preset {args.name!r}; valid presets are {', '.join(presets.names())}")
        if args.json:
            print(dump_json(_row(args.name)), end="")
        else:
            print(presets.path(args.name).read_text(encoding="utf-8"), end="")
        return 0
    rows = [_row(n) for n in presets.names()]
    if args.json:
        print(dump_json(rows), end="")
        return 0
    print(f"{'preset':<14} {'MTF@Nyq across':>14} {'along':>7} {'published':>10} {'optics':<26}  "
          f"units / description   (across and along the track)")
    notes = []
    for r in rows:
        pub = "-" if r["published_mtf"] is None else f"{r['published_mtf']:.2f}"
        if r["published_mtf_frequency"] is not None:
            notes.append(r)
            pub += f" ({len(notes)})"
        optics = r["optics"] if r["has_optics"] else "NONE (no optics)*"
        print(
            f"{r['name']:<14} {r['mtf_nyquist_across']:14.3f} {r['mtf_nyquist_along']:7.3f} {pub:>10} "
            f"{optics:<26}  [{r['length_unit']}] {r['description']}"
        )
    print("MTF@Nyq: the model at the lattice's cutoff along phi = 0 (the array) and 90 deg.")
    print("* no optics factor: detector and smear only (eq. (21)), an upper bound of the instrument's MTF;")
    print("  not comparable with the presets that include diffraction.")
    for k, r in enumerate(notes, start=1):
        print(f"({k}) {r['name']}: the published value refers to {r['published_mtf_frequency']:.6g} cycles per "
              f"length unit, where the model gives {r['mtf_at_published_frequency_across']:.3f} (phi = 0) and "
              f"{r['mtf_at_published_frequency_along']:.3f} (phi = 90); {r['published_mtf_note']}")
    return 0
