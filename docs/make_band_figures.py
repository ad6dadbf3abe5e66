"""Regenerate the figure of docs/sensors.md sec. 8 (per-band MTFs) and print its table.

    python docs/make_band_figures.py            # figure and table
    python docs/make_band_figures.py --tables   # table only (no matplotlib needed)

Per-band MTFs of a multispectral instrument: the `sentinel2_b4` preset (10 m
at nadir, 150 mm pupil from 786 km, in metres on the ground) with its
diffraction factor at the wavelength of each 10 m band of the Sentinel-2 MSI,
B2 490 nm, B3 560 nm, B4 665 nm and B8 842 nm (the preset's [ESA-RES]).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from pushbroom import presets, theory
from pushbroom.bands import band_sensors

HERE = Path(__file__).resolve().parent
#: The 10 m bands of the Sentinel-2 MSI: name, centre wavelength in metres.
BANDS = (("B2", 490e-9), ("B3", 560e-9), ("B4", 665e-9), ("B8", 842e-9))


def sentinel2_bands():
    """One sensor per 10 m band: the sentinel2_b4 preset at each band's wavelength."""
    return band_sensors(presets.load("sentinel2_b4"), wavelengths=[lam for _, lam in BANDS])


def band_table() -> str:
    """Markdown: per band, the diffraction cutoff and the MTF at Nyquist across and along."""
    lines = ["| band | wavelength (nm) | diffraction cutoff (cycles/m) | MTF at Nyquist, phi = 0 | phi = 90 | "
             "MTF50 phi = 0 (cycles/m, guard off) |", "|---|---|---|---|---|---|"]
    for (name, lam), s in zip(BANDS, sentinel2_bands()):
        cut = s.factors[0].cutoff
        m50 = float(theory.mtf50(s, 0.0, guard=False))
        lines.append(f"| {name} | {lam * 1e9:.0f} | {cut:.4f} | {float(theory.nyquist_mtf(s, 0.0)):.3f} | "
                     f"{float(theory.nyquist_mtf(s, 90.0)):.3f} | {m50:.4f} |")
    return "\n".join(lines)


def band_figure():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8), sharey=True)
    w = np.linspace(0.0, 0.1, 401)
    for ax, phi in zip(axes, (0.0, 90.0)):
        for (name, lam), s in zip(BANDS, sentinel2_bands()):
            ax.plot(w, theory.mtf_polar(s, w, phi, guard=False), lw=1.3, label=f"{name} ({lam * 1e9:.0f} nm)")
        nyq = float(theory.cutoff(sentinel2_bands()[0], phi))
        ax.axvline(nyq, color="0.5", lw=0.8, ls=":")
        ax.text(nyq, 0.95, " Nyquist", fontsize=7, color="0.4")
        ax.set_xlabel("cycles per ground metre")
        ax.set_title(f"phi = {phi:g} deg from the array, guard off (pre-sampling)", fontsize=9)
        ax.set_xlim(0, 0.1)
        ax.set_ylim(0, 1.02)
    axes[0].set_ylabel("MTF")
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    return fig


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=HERE / "figures", help="folder for the PNGs")
    p.add_argument("--dpi", type=float, default=80.0)
    p.add_argument("--tables", action="store_true", help="print the table only")
    args = p.parse_args(argv)
    print(band_table())
    if not args.tables:
        args.out.mkdir(parents=True, exist_ok=True)
        path = args.out / "band_mtfs.png"
        band_figure().savefig(path, dpi=args.dpi)
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
