"""Length units of a sensor, and the input pixel size a scene gives in them.

A `Sensor` holds every length in one unit (docs/theory.md sec. 6). For a
georeferenced scene the simulator needs that unit's relation to the ground,
which `LengthUnit` states:

* **input pixels** (``"px"``): the sensor is drawn on the input's own grid;
  the pixel size is 1 whatever the file says;
* **ground lengths** (``"m"``, ``"km"``, ``"ft"``, ...): lengths on the ground
  at nadir, as a ground sample distance is quoted;
* **focal-plane lengths** (``"um"``, ``"mm"``, or ``"m"`` with a ground
  sample distance): photosites as built, with `ground_sample_distance`, the
  ground metres one pitch covers at nadir (pitch x altitude / focal length).

`input_pixel_size` turns a scene's pixel size (metres on the ground, from a
projected CRS) into the sensor's unit; that is how a 0.5 m orthophoto is
seen by a 10 m ground-unit sensor, or by 13 um photosites of 0.7 m GSD.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pushbroom.sensor._typing import SensorLike

__all__ = ["LengthUnit", "length_unit", "PIXELS", "PixelSize", "PixelSizeWarning", "input_pixel_size", "ground_step",
           "PIXEL_SIZE_RTOL"]

#: Relative difference between a given pixel size and the file's beyond
#: which they are said to disagree (double rounding of a GeoTIFF's scale
#: is ~1e-15; a user's rounded value such as 0.5 for 0.4999999 is ~1e-7).
PIXEL_SIZE_RTOL = 1e-6

#: Names of length units, their canonical symbol and metres per unit (None: input pixels).
_UNITS = {
    "px": ("px", None), "pixel": ("px", None), "pixels": ("px", None), "input pixel": ("px", None),
    "m": ("m", 1.0), "metre": ("m", 1.0), "meter": ("m", 1.0), "metres": ("m", 1.0), "meters": ("m", 1.0),
    "km": ("km", 1e3), "kilometre": ("km", 1e3), "kilometer": ("km", 1e3),
    "mm": ("mm", 1e-3), "millimetre": ("mm", 1e-3), "millimeter": ("mm", 1e-3),
    "um": ("um", 1e-6), "µm": ("um", 1e-6), "micrometre": ("um", 1e-6), "micrometer": ("um", 1e-6),
    "micron": ("um", 1e-6),
    "ft": ("ft", 0.3048), "foot": ("ft", 0.3048), "feet": ("ft", 0.3048),
    "us_survey_foot": ("us_survey_foot", 1200.0 / 3937.0), "us survey foot": ("us_survey_foot", 1200.0 / 3937.0),
}
#: Units too small to be lengths on the ground: they name focal-plane lengths.
_FOCAL_ONLY = ("um", "mm")


@dataclass(frozen=True)
class LengthUnit:
    """The length unit of a sensor, and its relation to the ground.

    Parameters
    ----------
    symbol : str
        ``"px"``, ``"m"``, ``"km"``, ``"mm"``, ``"um"``, ``"ft"`` or ``"us_survey_foot"``.
    plane : str
        ``"image"`` (input pixels), ``"ground"`` or ``"focal"``.
    metres : float or None
        Metres per unit (in its plane); None for input pixels.
    ground_sample_distance : float or None, default None
        Focal plane only: metres on the ground that one pitch covers at nadir.

    Examples
    --------
    >>> u = length_unit("um", ground_sample_distance=0.7)
    >>> u.plane, round(u.ground_metres(13.0), 6)    # 13 um photosites, 0.7 m GSD
    ('focal', 0.053846)
    """

    symbol: str
    plane: str
    metres: float | None
    ground_sample_distance: float | None = None

    def ground_metres(self, pitch: float) -> float | None:
        """Metres on the ground per unit for a sensor of pitch `pitch` (None for input pixels).

        Parameters
        ----------
        pitch : float
            The sensor's pitch in this unit (a focal-plane unit divides the
            ground sample distance by it).

        Returns
        -------
        float or None
            `metres` on the ground, ``ground_sample_distance / pitch`` in the
            focal plane, None for input pixels.
        """
        if self.plane == "image":
            return None
        if self.plane == "ground":
            return self.metres
        return self.ground_sample_distance / float(pitch)

    def to_dict(self) -> dict[str, str | float]:
        """The fields a sensor file holds: ``length_unit`` and, for the focal plane, ``ground_sample_distance``."""
        d = {"length_unit": self.symbol}
        if self.ground_sample_distance is not None:
            d["ground_sample_distance"] = self.ground_sample_distance
        return d


#: The unit of a sensor drawn on the input grid.
PIXELS = LengthUnit("px", "image", None)


def length_unit(name: str | LengthUnit, *, ground_sample_distance: float | None = None) -> LengthUnit:
    """The `LengthUnit` a sensor file names.

    Parameters
    ----------
    name : str or LengthUnit
        A unit name (``"px"``, ``"m"``/``"metre"``, ``"km"``, ``"ft"``,
        ``"mm"``, ``"um"``/``"micrometre"``, ...), case-insensitive.
    ground_sample_distance : float, optional
        Metres on the ground per pitch at nadir: makes the unit a
        focal-plane unit. Required for ``"um"`` and ``"mm"``.

    Returns
    -------
    LengthUnit
        `name` itself when it is one; else the canonical symbol, its plane
        (focal with a ground sample distance) and metres per unit.

    Raises
    ------
    ValueError
        If the name is unknown, a focal-plane unit has no positive finite
        ground sample distance, or input pixels are given one.

    Examples
    --------
    >>> length_unit("metre").plane, length_unit("px").plane
    ('ground', 'image')
    """
    if isinstance(name, LengthUnit):
        return name
    key = str(name).strip().lower()
    if key not in _UNITS:
        known = ", ".join(sorted({v[0] for v in _UNITS.values()}))
        raise ValueError(f"length_unit must be one of {known} (or their full names), got {name!r}")
    symbol, metres = _UNITS[key]
    if ground_sample_distance is None:
        if symbol in _FOCAL_ONLY:
            raise ValueError(f"length_unit {name!r} is a focal-plane unit: give ground_sample_distance, the "
                             "metres on the ground that one pitch covers at nadir")
        return LengthUnit(symbol, "image" if metres is None else "ground", metres)
    gsd = _positive("ground_sample_distance", ground_sample_distance, kind="a positive number of metres")
    if metres is None:
        raise ValueError("ground_sample_distance is for focal-plane units; a sensor in input pixels has none")
    return LengthUnit(symbol, "focal", metres, gsd)


class PixelSizeWarning(UserWarning):
    """A given pixel size disagrees with the scene's own (the given one is used)."""


@dataclass(frozen=True)
class PixelSize:
    """The input pixel size a run uses, and where it comes from.

    Parameters
    ----------
    value : float
        Length of one input pixel in the sensor's unit.
    source : str
        ``"given"``, ``"file"`` (the scene's ground scale in the sensor's
        unit), ``"input pixels"`` (a sensor in input pixels), ``"scene"``
        (a sensor without a unit and a DataArray's coordinate spacing) or
        ``"default"``.
    warning : str or None, default None
        A disagreement between a given value and the file's, in words.
    """

    value: float
    source: str
    warning: str | None = None


def _positive(name: str, value: object, *, kind: str = "a positive finite number") -> float:
    """`value` as a float if it is finite and > 0 (a numeric string counts), else ValueError naming `kind`."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        v = math.nan
    if not (math.isfinite(v) and v > 0):
        raise ValueError(f"{name} must be {kind}, got {value!r}")
    return v


def input_pixel_size(sensor: SensorLike, scene: object | None = None, *, pixel_size: float | None = None,
                     default: float = 1.0) -> PixelSize:
    """The length of one input pixel in `sensor`'s unit, from the scene's georeference or as given.

    Parameters
    ----------
    sensor : Sensor
        Its ``length_unit`` (None: lengths in the unit of `pixel_size`).
    scene : pushbroom.scene.Scene, optional
        Its ``ground_pixel_size`` (metres, from a projected CRS),
        ``pixel_size`` and ``geographic`` flag.
    pixel_size : float, optional
        Given by the caller: it wins, with a `PixelSize.warning` when it
        disagrees with the file.
    default : float, default 1
        Used when neither the scene nor the caller says (a plain picture).

    Returns
    -------
    PixelSize
        The value in the sensor's unit, where it came from and any
        disagreement between a given value and the file's.

    Raises
    ------
    ValueError
        If `pixel_size` is not positive and finite, or the scene is in a
        geographic CRS (degrees) and the sensor in ground or focal-plane
        lengths and no `pixel_size` is given: the message names the fix.

    Examples
    --------
    >>> from pushbroom import Sensor
    >>> s = Sensor(10, 10, 10, 10, 1, 1, length_unit="m")
    >>> input_pixel_size(s, pixel_size=2.5).value
    2.5
    """
    unit = getattr(sensor, "length_unit", None)
    plane = None if unit is None else unit.plane
    metres = None if scene is None else getattr(scene, "ground_pixel_size", None)
    geographic = scene is not None and getattr(scene, "geographic", False)
    from_file, own = None, "file's"
    if metres is not None and plane in ("ground", "focal"):
        from_file = metres / unit.ground_metres(sensor.pitch)
    elif plane is None and scene is not None and getattr(scene, "labelled", False) and not geographic:
        from_file, own = float(scene.pixel_size), "coordinates'"
    if pixel_size is not None:
        p = _positive("pixel_size", pixel_size)
        warning = None
        if from_file is not None and abs(p - from_file) > PIXEL_SIZE_RTOL * from_file:
            if unit is None:
                warning = (f"pixel_size {p!r} disagrees with the scene's {own} spacing {from_file!r}; the "
                           "given value is used")
            else:
                warning = (f"pixel_size {p!r} {unit.symbol} disagrees with the {own} {metres!r} m pixels "
                           f"({from_file:.10g} {unit.symbol} for this sensor); the given value is used")
        return PixelSize(p, "given", warning)
    if plane == "image":
        return PixelSize(1.0, "input pixels")
    if from_file is not None:
        return PixelSize(from_file, "file")
    if plane in ("ground", "focal") and not geographic and scene is not None and metres is None and (
            getattr(scene, "labelled", False) or getattr(scene, "transform", None) is not None):
        raise ValueError(
            f"the scene's coordinates have no CRS, so their unit is unknown and the sensor's lengths are in "
            f"{unit.symbol} ({unit.plane}): give the pixel size in the sensor's unit (pixel_size / --pixel-size), "
            "or give the scene a projected CRS (rio.write_crs, gdal_edit.py -a_srs)")
    if geographic and plane in ("ground", "focal"):
        raise ValueError(
            f"the scene is in a geographic CRS (degrees) and the sensor's lengths are in {unit.symbol} "
            f"({unit.plane}): degrees are not lengths; reproject the scene to a projected CRS first "
            "(gdalwarp -t_srs EPSG:<UTM zone>, or pushbroom simulate --reproject EPSG:<code>), or give the "
            "pixel size in the sensor's unit (pixel_size / --pixel-size)")
    if scene is not None and plane is None and getattr(scene, "labelled", False):
        if geographic:
            raise ValueError(
                "the scene is in a geographic CRS (degrees): give the pixel size in the sensor's unit "
                "(pixel_size / --pixel-size), or reproject the scene to a projected CRS first")
        return PixelSize(float(scene.pixel_size), "scene")
    return PixelSize(_positive("default pixel size", default), "default")


def ground_step(sensor: SensorLike, pixel_size: float, scene: object | None) -> float | None:
    """Metres on the ground per sensor length unit implied by a run (None when unknown).

    Parameters
    ----------
    sensor : Sensor
        Its ``length_unit``, when it has one, gives the answer.
    pixel_size : float
        The run's input pixel size, in the sensor's unit.
    scene : pushbroom.scene.Scene or None
        Else its ``ground_pixel_size`` (metres) divided by `pixel_size`.

    Returns
    -------
    float or None
        Metres per length unit; None for a sensor in input pixels or without
        a unit when the scene has no ground pixel size.

    Examples
    --------
    >>> from pushbroom import Sensor
    >>> ground_step(Sensor(10, 10, 10, 10, 1, 1, length_unit="km"), 0.5, None)
    1000.0
    """
    unit = getattr(sensor, "length_unit", None)
    if unit is not None and unit.plane != "image":
        return unit.ground_metres(sensor.pitch)
    metres = None if scene is None else getattr(scene, "ground_pixel_size", None)
    return None if metres is None else metres / float(pixel_size)
