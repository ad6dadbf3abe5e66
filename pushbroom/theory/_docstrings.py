"""Docstring pieces shared by the functions of `pushbroom.theory`.

A docstring line that holds only ``%(name)s`` stands for the piece `name`
of `PIECES`; `fill` puts the piece there (`pushbroom.sensor._docstrings`).
Each piece is written once, so every function describes the sensor, a
frequency, a direction and the guard-cell error in the same words.
"""

from __future__ import annotations

from pushbroom.sensor._docstrings import filler

_SENSOR = """\
s : Sensor
    The sensor; frequencies are in cycles per its length unit (docs/theory.md sec. 1)."""

#: Name -> numpydoc text, unindented; ``%(name)s`` on a line of its own stands for it.
PIECES = {
    "s": _SENSOR,
    "s_wx_wy": _SENSOR + """
wx, wy : array_like
    Image-frame frequency components, cycles per length unit; broadcast.""",
    "s_phi": _SENSOR + """
phi : array_like
    Direction from **i**, degrees.""",
    "guard_cell_cutoff": """\
guard_cell : {"parallelogram", "voronoi"}, default "parallelogram"
    The cell whose edge is the cutoff (docs/theory.md sec. 9).""",
    "raises_guard_cell": """\
Raises
------
ValueError
    If `guard_cell` is not one of `GUARD_CELLS`.""",
}

#: The decorator that fills a docstring of `pushbroom.theory` from `PIECES`.
fill = filler(PIECES)
