"""Spectral machinery of the exact simulator (private, but with a stable contract).

A discrete input is one period of a band-limited real scene (docs/simulator.md,
"What is computed").  The machinery writes that scene as a *weighted
half-plane series* and evaluates it exactly, with no spatial interpolation,
at the pushbroom sampling lattice or on the input grid.  This module is the
façade that keeps the contract; the code lives in four modules, one job
each:

- `pushbroom.simulation._engine.spectrum`: the half-plane coefficients and H(w) —
  `HalfSpectrum`, `IndexBox`, `half_spectrum`, `full_box`,
  `period_shape_for`, `guard_extent`, `guard_box`, `apply_transfer`,
  `transfer_grid`, and the series on the input grid, `grid_series`;
- `pushbroom.simulation._engine.sampling`: the series at the lattice points — `sample_series`
  and the chirp-z transform `czt`;
- `pushbroom.simulation._engine.folding`: the guard-off (aliased) restored image,
  `AliasFold` and `folded_grid_series`;
- `pushbroom.simulation._engine.guard_off`: the guard-off run, `guard_off_run` (charge and
  restored image from a spectrum streamed block by block).

The contract (kept stable for the out-of-core simulator)
--------------------------------------------------------
A :class:`HalfSpectrum` ``S`` with integer index origins ``ky0, kx0``, a period
``(Py, Px)`` in input pixels and a pixel size ``p`` stands for the real scene

    q(x, y) = Re sum_{a, b} S[a, b] exp(i 2 pi ((kx0 + b) x / (Px p)
                                               + (ky0 + a) y / (Py p)))

with ``x, y`` in the length unit of ``p``.  Every weight (the 1/(Py Px) of the
inverse DFT, the factor 2 of the half plane, the Nyquist bookkeeping) is
inside ``S``, so a block cut out of ``S`` (with its own ``ky0, kx0``) is the
series of the corresponding band, and sums of blocks add.

- :func:`half_spectrum` builds ``S`` (or a block of it) from an image,
  for the periodic or the half-sample-symmetric (``"reflect"``) period.
- :func:`guard_box` gives the index block that contains the open guard cell.
- :func:`apply_transfer` multiplies a block by H(w) of eqs. (18)-(19).
- :func:`sample_series` evaluates the series at the lattice points
  ``r_mn = r0 + m r1 + n r2``.
- :func:`grid_series` evaluates it on the input grid (pixel centres).
- :func:`folded_grid_series` evaluates, on the grid, the series whose every
  component is moved to its alias inside the guard cell (sampling without the
  guard filter, eq. (13), docs/theory.md).
- :func:`czt` is the batched Bluestein chirp-z transform underneath.
- :func:`guard_off_run` runs the guard-off charge and restored image from
  block-wise coefficients (no full copy of the H-multiplied spectrum), any
  lattice.

Thread count and block sizes come with the run (`pushbroom.simulation._engine.resources`).
"""

from __future__ import annotations

# Re-exports: the public contract below, and the private helpers that
# pushbroom.scale and the tests use through this module.
from pushbroom.simulation._engine.folding import AliasFold, folded_grid_series
from pushbroom.simulation._engine.guard_off import run as guard_off_run
from pushbroom.simulation._engine.sampling import czt, sample_series
from pushbroom.simulation._engine.spectrum import (
    HalfSpectrum,
    IndexBox,
    _cis,
    _complex_dtype,
    _periodic_weights,
    _real_dtype,
    _wrap_rows,
    apply_transfer,
    full_box,
    grid_series,
    guard_box,
    guard_extent,
    half_spectrum,
    period_shape_for,
    reflect_weights,
    transfer_grid,
)

__all__ = [
    "HalfSpectrum",
    "IndexBox",
    "full_box",
    "half_spectrum",
    "guard_box",
    "guard_extent",
    "apply_transfer",
    "transfer_grid",
    "czt",
    "sample_series",
    "grid_series",
    "folded_grid_series",
    "AliasFold",
    "guard_off_run",
]

