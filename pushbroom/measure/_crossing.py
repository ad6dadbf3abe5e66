"""Where a sampled MTF curve first falls to a level (MTF50): one search for every caller.

`pushbroom.edge.measure` scans its measured transfer, then refines inside
the bracketing interval; `pushbroom.verify` reads the measured and the
theoretical curves on their common frequency grid.
"""

from __future__ import annotations

import math

import numpy as np


def first_below(m, level=0.5):
    """Index of the first sample of `m` at or below `level`; None if there is none."""
    below = np.nonzero(np.asarray(m) <= level)[0]
    return int(below[0]) if below.size else None


def level_crossing(f, m, level=0.5, *, at_start=math.nan):
    """Lowest frequency where the samples `m` at `f` fall to `level` (linear interpolation).

    The crossing lies between the last sample above `level` and the first
    at or below it. nan when no sample falls to `level`; `at_start` when the
    first one already does (nothing brackets the crossing).
    """
    k = first_below(m, level)
    if k is None:
        return math.nan
    if k == 0:
        return at_start
    return float(f[k - 1] + (m[k - 1] - level) / (m[k - 1] - m[k]) * (f[k] - f[k - 1]))
