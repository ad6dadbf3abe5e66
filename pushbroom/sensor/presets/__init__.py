"""Bundled sensor presets: the paper's figure settings and published instruments.

Each preset is a TOML sensor file in this folder with, besides the
``[sensor]`` table that `pushbroom.load_sensor` reads,

- ``[preset]``: ``name``, ``description``, ``length_unit``, ``time_unit``,
  ``default_pixel_size`` (input pixel size, in the preset's length unit, that
  ``pushbroom simulate --preset`` uses when ``--pixel-size`` is not given) and,
  where one is published, ``published_mtf`` with ``published_mtf_note`` and,
  where the frequency it refers to differs from the lattice's cutoff,
  ``published_mtf_frequency`` (cycles per length unit);
- ``[sources]``: where each number comes from; ``[assumptions]``: what is
  assumed rather than published (a preset never invents a value);
- optionally ``[radiometry]``: fields of `pushbroom.radiometry.Radiometry`
  that are published (e.g. the ADC bit depth).

Examples
--------
>>> "fig5" in names()
True
>>> load("fig5").scan_angle
90.0
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from importlib import resources
from importlib.resources.abc import Traversable
from pathlib import Path
from typing import Any

from pushbroom.sensor import Sensor
from pushbroom.sensor._docstrings import filler
from pushbroom.sensor.radiometry import Radiometry

__all__ = ["names", "path", "load", "info", "PresetInfo"]

#: Fills the docstrings of the functions that take a preset's name.
_fill = filler({
    "name": """\
Parameters
----------
name : str
    A bundled preset, one of `names`.""",
    "raises": """\
Raises
------
ValueError
    If there is no such preset; the message lists the valid names.""",
})


def _folder() -> Traversable:
    return resources.files(__name__)


def names() -> tuple[str, ...]:
    """Names of the bundled presets, sorted."""
    return tuple(sorted(p.name[:-5] for p in _folder().iterdir() if p.name.endswith(".toml")))


@_fill
def path(name: str) -> Path:
    """The file of preset `name`.

    %(name)s

    Returns
    -------
    Path
        The preset's TOML file.

    %(raises)s
    """
    if not isinstance(name, str) or name not in names():
        raise ValueError(f"unknown preset {name!r}; valid presets are {', '.join(names())}")
    return Path(str(_folder().joinpath(name + ".toml")))


@dataclass(frozen=True)
class PresetInfo:
    """A preset's sensor and what its file says about it.

    Parameters
    ----------
    name : str
        The preset's name (one of `names`).
    description : str
        One line on the instrument or figure.
    sensor : Sensor
        The preset's sensor, lengths in its `length_unit`.
    length_unit : str
        The unit of the sensor's lengths, in words.
    time_unit : str
        The unit of its times, in words.
    default_pixel_size : float
        Input pixel size, in `length_unit`, that ``pushbroom simulate
        --preset`` uses when ``--pixel-size`` is not given.
    published_mtf : float or None
        The instrument's published MTF, None where none is published.
    published_mtf_note : str
        Where `published_mtf` comes from and what it refers to.
    sources : dict
        Where each number comes from (not compared).
    assumptions : dict
        What is assumed rather than published (not compared).
    radiometry : Radiometry or None
        The published fields of the ``[radiometry]`` table, None without one.
    path : Path
        The preset's file.
    published_mtf_frequency : float or None, default None
        The frequency `published_mtf` refers to, cycles per length unit;
        None: at the lattice's cutoff.
    """

    name: str
    description: str
    sensor: Sensor
    length_unit: str
    time_unit: str
    default_pixel_size: float
    published_mtf: float | None
    published_mtf_note: str
    sources: dict[str, Any] = field(compare=False)
    assumptions: dict[str, Any] = field(compare=False)
    radiometry: Radiometry | None
    path: Path
    published_mtf_frequency: float | None = None

    @property
    def has_optics(self) -> bool:
        """True when the sensor carries a diffraction factor (an optics model)."""
        return any(getattr(f, "kind", None) == "diffraction" for f in self.sensor.factors)


def _read(name: str) -> tuple[dict[str, Any], Path]:
    p = path(name)
    with open(p, "rb") as f:
        return tomllib.load(f), p


@_fill
def load(name: str) -> Sensor:
    """The `Sensor` of preset `name` (lengths in its ``length_unit``).

    %(name)s

    Returns
    -------
    Sensor
        As `pushbroom.load_sensor` reads the preset's file.

    %(raises)s

    Examples
    --------
    >>> s = load("fig7")
    >>> (s.pitch, s.scan_angle)
    (1.0, 45.0)
    """
    data, p = _read(name)
    return Sensor.from_dict(data, source=f"preset {name!r}")


@_fill
def info(name: str) -> PresetInfo:
    """Everything about preset `name`: sensor, units, default pixel size, sources.

    %(name)s

    Returns
    -------
    PresetInfo
        The sensor and the ``[preset]``, ``[sources]``, ``[assumptions]`` and
        ``[radiometry]`` tables of its file.

    %(raises)s

    Examples
    --------
    >>> i = info("spot5_hrs")
    >>> (i.length_unit, i.default_pixel_size)
    ('micrometre (focal plane)', 1.625)
    """
    data, p = _read(name)
    meta = data.get("preset", {})
    radiometry = None
    if "radiometry" in data:
        radiometry = Radiometry.from_dict(data["radiometry"], source=f"preset {name!r}")
    pm = meta.get("published_mtf")
    pf = meta.get("published_mtf_frequency")
    return PresetInfo(
        name=name,
        description=str(meta.get("description", "")),
        sensor=Sensor.from_dict(data, source=f"preset {name!r}"),
        length_unit=str(meta.get("length_unit", "")),
        time_unit=str(meta.get("time_unit", "")),
        default_pixel_size=float(meta["default_pixel_size"]),
        published_mtf=None if pm is None else float(pm),
        published_mtf_note=str(meta.get("published_mtf_note", "")),
        sources=dict(data.get("sources", {})),
        assumptions=dict(data.get("assumptions", {})),
        radiometry=radiometry,
        path=p,
        published_mtf_frequency=None if pf is None else float(pf),
    )
