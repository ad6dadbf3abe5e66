"""The pushbroom sensor of Gu (1982): photosite geometry, scan and sampling lattice.

All lengths of one `Sensor` are in one unit (the caller's: metres in the focal
plane, metres on the ground, or input pixels); times in one unit; speeds in
length per time. Angles are in degrees at the interface (docs/theory.md sec. 6).
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from pushbroom._shared.checks import finite, positive

__all__ = ["Sensor", "load_sensor", "SENSOR_FIELDS"]

#: |sin(theta)| below this means the scan runs along the array and the
#: lattice collapses (r1 and r2 parallel to within ~0.06 deg).
_MIN_SIN_SCAN = 1e-3
#: The largest ratio of the lattice's two steps, the pitch c and the line step |v| T, that float64 keeps
#: apart: beyond 2**52 a sum of the two loses the smaller one, and the sample positions with it.
_MAX_STEP_RATIO = 2.0 ** 52

#: The numeric fields of a sensor file / constructor, in order.
SENSOR_FIELDS = (
    "pitch",
    "aperture_length",
    "aperture_width",
    "scan_speed",
    "integration_time",
    "line_period",
    "scan_angle",
    "array_angle",
)

#: The fields of a sensor file that name its length unit (`pushbroom.units`).
_UNIT_FIELDS = ("length_unit", "ground_sample_distance")


def _cos_sin(degrees: float) -> tuple[float, float]:
    """``(cos, sin)`` of an angle in degrees, exact at multiples of 90 deg.

    ``math.cos(math.radians(90))`` is 6e-17, not 0: a lattice along the image
    axes would get components of that size, and a frequency exactly on an
    edge of the open guard cell (``w.r = 1/2``, common when the pitch divides
    the frame) would then fall inside or outside it by rounding, depending on
    how the angle is written (0 or 360, 90 or -270; docs/theory.md sec. 3).
    """
    turns = degrees / 90.0
    if turns == math.floor(turns):
        return ((1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0))[int(turns % 4)]
    a = math.radians(degrees)
    return math.cos(a), math.sin(a)


def _check_scales(pitch: float, scan_speed: float, line_period: float, scan_angle: float) -> None:
    """Refuse lengths whose lattice float64 cannot hold: a line step |v| T or a cell area c |v| T sin(theta)
    (or its reciprocal) beyond the float64 range, or steps more than `_MAX_STEP_RATIO` apart."""
    step = scan_speed * line_period
    if not math.isfinite(step):
        raise ValueError(f"the line step scan_speed x line_period = {scan_speed!r} x {line_period!r} overflows "
                         "float64; express the lengths and times in other units")
    area = pitch * step * abs(math.sin(math.radians(scan_angle)))
    if not (math.isfinite(area) and math.isfinite(1.0 / area)):
        raise ValueError(f"the sampling cell's area pitch x line step x sin(scan_angle) = {pitch!r} x {step!r} x "
                         f"sin({scan_angle!r} deg) is beyond the float64 range; express the lengths in another unit")
    ratio = max(pitch, step) / min(pitch, step)
    if ratio > _MAX_STEP_RATIO:
        raise ValueError(f"pitch={pitch!r} and the line step scan_speed x line_period = {step!r} are {ratio:.3g} "
                         f"times apart, more than float64 resolves ({_MAX_STEP_RATIO:.3g}): the sample positions "
                         "would lose the smaller step")


@dataclass(frozen=True)
class Sensor:
    """A CCD line array scanned across the focal plane (Gu 1982, fig. 1).

    Parameters
    ----------
    pitch : float
        Centre-to-centre spacing of the photosites, ``c`` in eq. (1).
    aperture_length : float
        Photosite extent along the array direction **i**, ``a`` in eq. (3).
        At most `pitch` (photosites cannot overlap).
    aperture_width : float
        Photosite extent across the array (direction **j**), ``b`` in eq. (3).
    scan_speed : float
        Speed ``|v|`` of the array over the image plane, length per time.
    integration_time : float
        Charge integration time ``tau`` in eq. (4); at most `line_period`.
    line_period : float
        Readout period ``T`` in eq. (1).
    scan_angle : float, default 90
        Angle ``theta`` from **i** to **v**, degrees. 90 is the classic scan
        perpendicular to the array.
    array_angle : float, default 0
        Angle ``alpha`` of **i** from the image +x axis, degrees.
    factors : tuple, default ()
        Extra transfer-function factors of the image chain (optics, TDI, ...),
        each an object with a ``transfer(wx, wy)`` method returning the complex
        transfer at image-frame frequencies, normalised to 1 at zero. They
        multiply eq. (18); the paper's model has none. The simulator calls
        ``transfer`` on blocks of frequencies from several threads at once.
        A factor whose kernel is symmetric about a point other than the
        origin may also give ``centre`` (that point, image frame) and
        ``even_transfer(wx, wy)`` (the real transfer about it), as
        `pushbroom.chain.TDI` does; a real ``transfer`` needs neither.
    arrays : sequence of (s, t) pairs, default ((0, 0),)
        The focal plane's line arrays, each by its offset ``s r1 + t r2`` in
        lattice units (an integer part of ``t`` is a whole-line delay, as on a
        real focal plane).  ``((0, 0), (0.5, 0.5))`` is SPOT 5's quincunx
        (docs/sensors.md).  Offsets must differ modulo the lattice (two arrays
        at a whole number of pitches and lines apart sample the same points).
    length_unit : str or LengthUnit, optional
        The unit of every length (`pushbroom.units`): ``"px"`` (input
        pixels), a ground unit (``"m"``, ``"km"``, ``"ft"``) or a focal-plane
        unit (``"um"``, ``"mm"``) with `ground_sample_distance`. With a unit,
        a georeferenced scene gives the input pixel size itself
        (`pushbroom.units.input_pixel_size`). Default None: lengths are in
        the unit of the ``pixel_size`` a run is given.
    ground_sample_distance : float, optional
        Metres on the ground that one pitch covers at nadir; makes
        `length_unit` a focal-plane unit.

    Notes
    -----
    The sampling lattice is ``r_mn = m r1 + n r2`` with ``r1 = c i`` and
    ``r2 = T v`` (eq. (1)); **i** = (cos alpha, sin alpha), **j** = **i**
    turned by +90 deg, ``v = |v| (cos theta i + sin theta j)``.

    Raises
    ------
    ValueError
        If a length, time or speed is not positive and finite, if an angle is
        not finite, if ``aperture_length > pitch``, if ``integration_time >
        line_period``, if ``sin(scan_angle)`` is about zero (the lattice
        collapses), or if `arrays` is not a non-empty sequence of finite
        ``(s, t)`` pairs distinct modulo the lattice.

    Examples
    --------
    >>> s = Sensor(pitch=1.0, aperture_length=1.0, aperture_width=1.0,
    ...            scan_speed=1.0, integration_time=1.0, line_period=1.0)
    >>> s.cell_area
    1.0

    Two arrays offset by half a pixel both ways sample a quincunx, whose cell is half as large:

    >>> q = s.replace(arrays=((0, 0), (0.5, 0.5)))
    >>> q.sampling_cell_area, [v.tolist() for v in q.sampling_vectors]
    (0.5, [[0.5, 0.5], [-0.5, 0.5]])
    """

    pitch: float
    aperture_length: float
    aperture_width: float
    scan_speed: float
    integration_time: float
    line_period: float
    scan_angle: float = 90.0
    array_angle: float = 0.0
    factors: tuple = field(default=(), compare=True)
    arrays: tuple = ((0.0, 0.0),)
    length_unit: Any = None
    ground_sample_distance: float | None = None

    def __post_init__(self) -> None:
        if self.length_unit is not None or self.ground_sample_distance is not None:
            from pushbroom.sensor.units import length_unit

            if self.length_unit is None:
                raise ValueError("ground_sample_distance needs a length_unit (the focal-plane unit, e.g. 'um')")
            gsd = self.ground_sample_distance
            if hasattr(self.length_unit, "plane"):   # a LengthUnit already: its own GSD unless one is given
                gsd = self.length_unit.ground_sample_distance if gsd is None else gsd
                unit = length_unit(self.length_unit.symbol, ground_sample_distance=gsd)
            else:
                unit = length_unit(self.length_unit, ground_sample_distance=gsd)
            object.__setattr__(self, "length_unit", unit)
            object.__setattr__(self, "ground_sample_distance", unit.ground_sample_distance)
        for name in SENSOR_FIELDS[:6]:
            object.__setattr__(self, name, positive(name, getattr(self, name)))
        for name in SENSOR_FIELDS[6:]:
            object.__setattr__(self, name, finite(name, getattr(self, name)))
        if self.aperture_length > self.pitch * (1 + 1e-12):
            raise ValueError(
                f"aperture_length must not exceed pitch (photosites cannot overlap), "
                f"got aperture_length={self.aperture_length!r} > pitch={self.pitch!r}"
            )
        if self.integration_time > self.line_period * (1 + 1e-12):
            raise ValueError(
                f"integration_time must not exceed line_period, got "
                f"integration_time={self.integration_time!r} > line_period={self.line_period!r}"
            )
        if abs(math.sin(math.radians(self.scan_angle))) < _MIN_SIN_SCAN:
            raise ValueError(
                f"scan_angle must not be a multiple of 180 deg (the lattice collapses), "
                f"got {self.scan_angle!r}"
            )
        _check_scales(self.pitch, self.scan_speed, self.line_period, self.scan_angle)
        factors = tuple(self.factors)
        for f in factors:
            if not callable(getattr(f, "transfer", None)):
                raise ValueError(f"factors must have a transfer(wx, wy) method, got {f!r}")
        # factors that depend on the sensor's geometry (TDI) take it from here
        factors = tuple(f.bind(self) if callable(getattr(f, "bind", None)) else f for f in factors)
        object.__setattr__(self, "factors", factors)
        from pushbroom.sensor._arrays import check_arrays  # the focal plane of several arrays

        object.__setattr__(self, "arrays", check_arrays(self.arrays))

    # ------------------------------------------------------------------ constructors
    @classmethod
    def from_fill_factors(
        cls,
        pitch: float,
        *,
        fill_factor: float = 1.0,
        fill_factor_across: float | None = None,
        duty_cycle: float = 1.0,
        line_spacing: float | None = None,
        scan_angle: float = 90.0,
        array_angle: float = 0.0,
        scan_speed: float = 1.0,
        arrays: Sequence[Sequence[float]] = ((0.0, 0.0),),
    ) -> "Sensor":
        """A sensor from its pitch and dimensionless ratios.

        Parameters
        ----------
        pitch : float
            ``c``, the photosite pitch.
        fill_factor : float, default 1
            ``a / c``, in (0, 1].
        fill_factor_across : float, optional
            ``b / c``; defaults to `fill_factor` (square photosites).
        duty_cycle : float, default 1
            ``tau / T``, in (0, 1].
        line_spacing : float, optional
            Distance between successive lines measured across the array,
            ``|r2| sin(theta)``. Defaults to `pitch` (square sampling when
            theta = 90 deg).
        scan_angle, array_angle : float
            As in `Sensor`, degrees.
        scan_speed : float, default 1
            ``|v|``; only fixes the time unit.
        arrays : sequence of (s, t) pairs, default ((0, 0),)
            The focal plane's arrays, as in `Sensor`.

        Returns
        -------
        Sensor
            With ``a = fill_factor c``, ``b = fill_factor_across c``,
            ``T = line_spacing / (|v| |sin theta|)`` and ``tau = duty_cycle T``.

        Raises
        ------
        ValueError
            If a length, ratio or speed is not positive and finite, a ratio
            limited to (0, 1] exceeds 1, an angle is not finite, or
            ``sin(scan_angle)`` is about zero.

        Notes
        -----
        The line period follows from eq. (1): successive lines are ``r2 = T v``
        apart, ``T |v| |sin theta|`` across the array.

        Examples
        --------
        >>> s = Sensor.from_fill_factors(2.0, fill_factor=0.5, duty_cycle=0.5)
        >>> (s.aperture_length, s.line_period, s.integration_time)
        (1.0, 2.0, 1.0)
        """
        pitch = positive("pitch", pitch)
        ff = positive("fill_factor", fill_factor)
        ffa = ff if fill_factor_across is None else positive("fill_factor_across", fill_factor_across)
        duty = positive("duty_cycle", duty_cycle)
        if duty > 1:
            raise ValueError(f"duty_cycle must be in (0, 1], got {duty_cycle!r}")
        if ff > 1:
            raise ValueError(f"fill_factor must be in (0, 1], got {fill_factor!r}")
        spacing = pitch if line_spacing is None else positive("line_spacing", line_spacing)
        sin_t = abs(math.sin(math.radians(finite("scan_angle", scan_angle))))
        if sin_t < _MIN_SIN_SCAN:
            raise ValueError(
                f"scan_angle must not be a multiple of 180 deg (the lattice collapses), got {scan_angle!r}"
            )
        v = positive("scan_speed", scan_speed)
        T = spacing / (sin_t * v)
        return cls(
            pitch=pitch,
            aperture_length=ff * pitch,
            aperture_width=ffa * pitch,
            scan_speed=v,
            integration_time=duty * T,
            line_period=T,
            scan_angle=scan_angle,
            array_angle=array_angle,
            arrays=arrays,
        )

    def replace(self, **changes: Any) -> "Sensor":
        """A copy with some fields changed (validated again).

        Parameters
        ----------
        **changes
            Field names of `Sensor` and their new values.

        Returns
        -------
        Sensor
            The copy, checked as the constructor checks (its factors bound to it).

        Raises
        ------
        ValueError
            If the changed sensor is invalid (see `Sensor`).
        TypeError
            If a name is not a field.

        Examples
        --------
        >>> Sensor(1, 1, 1, 1, 1, 1).replace(scan_angle=45.0).scan_angle
        45.0
        """
        return dataclasses.replace(self, **changes)

    def scaled(self, factor: float) -> "Sensor":
        """The same sensor with every length multiplied by `factor` (a unit change).

        Parameters
        ----------
        factor : float
            New length units per old one (e.g. 1e-6 from micrometres to metres).

        Returns
        -------
        Sensor
            Times are kept; the speed scales with the lengths, so every MTF
            is the same at frequencies divided by `factor`. The copy has no
            `length_unit` (the new unit is the caller's).

        Raises
        ------
        ValueError
            If `factor` is not positive and finite.

        Examples
        --------
        >>> Sensor(1, 1, 1, 1, 1, 1).scaled(2.0).cell_area
        4.0
        """
        k = positive("factor", factor)
        return self.replace(
            length_unit=None, ground_sample_distance=None,   # the new unit is the caller's
            pitch=self.pitch * k,
            aperture_length=self.aperture_length * k,
            aperture_width=self.aperture_width * k,
            scan_speed=self.scan_speed * k,
            factors=tuple(f.scaled(k) for f in self.factors) if self.factors else (),
        )

    # ------------------------------------------------------------------ geometry
    @property
    def array_direction(self) -> np.ndarray:
        """Unit vector **i** in image (x, y)."""
        cos_a, sin_a = _cos_sin(self.array_angle)
        return np.array([cos_a, sin_a])

    @property
    def cross_direction(self) -> np.ndarray:
        """Unit vector **j**: **i** turned by +90 deg."""
        cos_a, sin_a = _cos_sin(self.array_angle)
        return np.array([-sin_a, cos_a])

    @property
    def velocity(self) -> np.ndarray:
        """Scan velocity **v** in image (x, y), length per time."""
        # cos(theta) i + sin(theta) j is the direction alpha + theta: exact for a scan along an image axis
        cos_v, sin_v = _cos_sin(self.array_angle + self.scan_angle)
        return self.scan_speed * np.array([cos_v, sin_v])

    @property
    def smear_vector(self) -> np.ndarray:
        """``v tau``: the path of a photosite during one integration."""
        return self.velocity * self.integration_time

    @property
    def lattice_vectors(self) -> tuple[np.ndarray, np.ndarray]:
        """``(r1, r2) = (c i, T v)``, eq. (1), each a length-2 array in image (x, y)."""
        return self.pitch * self.array_direction, self.line_period * self.velocity

    @property
    def lattice_matrix(self) -> np.ndarray:
        """2x2 matrix whose columns are r1 and r2: ``r_mn = R @ (m, n)``."""
        r1, r2 = self.lattice_vectors
        return np.column_stack([r1, r2])

    @property
    def reciprocal_vectors(self) -> tuple[np.ndarray, np.ndarray]:
        """``(w1, w2)`` with ``w_l . r_k = delta_lk``, eq. (11)."""
        W = np.linalg.inv(self.lattice_matrix)  # rows are w1, w2
        return W[0].copy(), W[1].copy()

    @property
    def cell_area(self) -> float:
        """``A = |r1 x r2|``, the area of one lattice cell (the guard gain, eq. (13))."""
        r1, r2 = self.lattice_vectors
        return float(abs(r1[0] * r2[1] - r1[1] * r2[0]))

    @property
    def line_spacing(self) -> float:
        """Distance between successive lines across the array: ``T |v| |sin theta|``."""
        return self.cell_area / self.pitch

    @property
    def along_track_direction(self) -> float:
        """Direction phi of the scan (the track), degrees from **i** in [0, 180): ``theta mod 180``.

        "Along-track" means along **v**; it is phi = 90 (perpendicular to the
        array) only when ``theta = 90``. MTFs are even, so phi and phi + 180
        are one direction.

        Examples
        --------
        >>> s = Sensor(1, 1, 1, 1, 1, 1, scan_angle=60.0)
        >>> s.along_track_direction, s.across_track_direction
        (60.0, 150.0)
        """
        return float(self.scan_angle % 180.0)

    @property
    def across_track_direction(self) -> float:
        """Direction phi perpendicular to the scan, degrees from **i** in [0, 180): ``(theta + 90) mod 180``.

        It is phi = 0 (along the array) only when ``theta = 90``.
        """
        return float((self.scan_angle + 90.0) % 180.0)

    # ------------------------------------------------------------------ focal plane of several arrays
    @property
    def array_offsets(self) -> np.ndarray:
        """``(K, 2)``: each array's offset ``s r1 + t r2`` in image (x, y), length unit."""
        st = np.asarray(self.arrays, dtype=float)
        return st @ self.lattice_matrix.T

    @property
    def union_is_lattice(self) -> bool:
        """True when the arrays' samples together form one lattice (always for one array)."""
        from pushbroom.sensor._arrays import union_basis

        return len(self.arrays) == 1 or union_basis(self.lattice_matrix, self.arrays) is not None

    @property
    def sampling_vectors(self) -> tuple[np.ndarray, np.ndarray]:
        """``(u1, u2)``: the lattice the guard cell, the fold and the cutoff refer to.

        For one array, `lattice_vectors`.  For several whose union is a
        lattice, its reduced basis (the two shortest independent vectors,
        oriented like ``(r1, r2)``); for a union that is a lattice with a
        basis, one array's lattice (docs/sensors.md).
        """
        if len(self.arrays) == 1:
            return self.lattice_vectors
        from pushbroom.sensor._arrays import union_basis

        u = union_basis(self.lattice_matrix, self.arrays)
        return self.lattice_vectors if u is None else u

    @property
    def sampling_reciprocal_vectors(self) -> tuple[np.ndarray, np.ndarray]:
        """The reciprocal basis of `sampling_vectors` (eq. (11))."""
        if len(self.arrays) == 1:
            return self.reciprocal_vectors
        W = np.linalg.inv(np.column_stack(self.sampling_vectors))
        return W[0].copy(), W[1].copy()

    @property
    def sampling_cell_area(self) -> float:
        """Area of one cell of `sampling_vectors`: `cell_area` / K for a union of K arrays."""
        u1, u2 = self.sampling_vectors
        return float(abs(u1[0] * u2[1] - u1[1] * u2[0]))

    # ------------------------------------------------------------------ files
    def to_dict(self) -> dict[str, Any]:
        """The fields as a plain dict (what a sensor file holds).

        Returns
        -------
        dict
            `SENSOR_FIELDS`, then ``arrays`` (several arrays only), ``factors``
            (each factor's ``to_dict()``, or its repr) and the unit's fields
            when there are any.
        """
        d: dict[str, Any] = {name: getattr(self, name) for name in SENSOR_FIELDS}
        if len(self.arrays) > 1:
            d["arrays"] = [list(a) for a in self.arrays]
        if self.factors:
            d["factors"] = [f.to_dict() if hasattr(f, "to_dict") else repr(f) for f in self.factors]
        if self.length_unit is not None:
            d.update(self.length_unit.to_dict())
        return d

    @classmethod
    def from_dict(cls, data: dict[str, Any], *, source: str = "sensor") -> "Sensor":
        """A sensor from a dict of its fields (unknown keys are an error).

        Parameters
        ----------
        data : dict
            The fields of `Sensor` (`SENSOR_FIELDS`, ``arrays``,
            ``length_unit``, ``ground_sample_distance``) and ``factors`` (a list
            of tables, `pushbroom.chain.factors_from_list`), or a dict with a
            ``[sensor]`` table holding them. Keys ``name``, ``description``,
            ``notes``, ``source``, ``sources``, ``units`` and ``assumptions``
            are ignored.
        source : str, default "sensor"
            Where `data` came from, named in error messages.

        Returns
        -------
        Sensor
            Checked as the constructor checks.

        Raises
        ------
        ValueError
            If a field is unknown or missing, a sensor field stands both at
            the top level and in a ``[sensor]`` table (ambiguous, not
            ignored), or a value is invalid; the message starts with `source`.

        Examples
        --------
        >>> Sensor.from_dict({"sensor": Sensor(2, 1, 1, 1, 1, 1).to_dict()}).pitch
        2.0
        """
        if "sensor" in data and isinstance(data["sensor"], dict):
            outside = [n for n in SENSOR_FIELDS + ("factors",) if n in data]
            if outside:  # which one is meant? refuse rather than ignore the top-level keys
                raise ValueError(
                    f"{source}: sensor field(s) {', '.join(outside)} at the top level beside a [sensor] table "
                    f"are ambiguous; put every sensor field in the [sensor] table"
                )
            data = data["sensor"]
        ignored = {"name", "description", "notes", "sources", "source", "units", "assumptions"}
        unknown = sorted(set(data) - set(SENSOR_FIELDS) - ignored - set(_UNIT_FIELDS) - {"factors", "arrays"})
        if unknown:
            raise ValueError(
                f"{source}: unknown sensor field(s) {', '.join(unknown)}; "
                f"valid fields are {', '.join(SENSOR_FIELDS)}"
            )
        missing = [n for n in SENSOR_FIELDS[:6] if n not in data]
        if missing:
            raise ValueError(f"{source}: missing sensor field(s) {', '.join(missing)}")
        kwargs = {n: data[n] for n in SENSOR_FIELDS if n in data}
        if "arrays" in data:
            kwargs["arrays"] = data["arrays"]
        kwargs.update({n: data[n] for n in _UNIT_FIELDS if n in data})
        if "factors" in data:
            from pushbroom.sensor.chain import factors_from_list  # image-chain extension, optional

            kwargs["factors"] = factors_from_list(data["factors"], source=source)
        return cls(**kwargs)

    @classmethod
    def from_toml(cls, path: str | Path) -> "Sensor":
        """Read a sensor file (TOML with the field names of `Sensor`): `load_sensor`.

        Parameters
        ----------
        path : str or Path
            The sensor file.

        Returns
        -------
        Sensor
            As `load_sensor` reads it.
        """
        return load_sensor(path)

    def to_toml(self) -> str:
        """The sensor as TOML text, readable by `from_toml`.

        Returns
        -------
        str
            A ``[sensor]`` table of the fields, then a ``[[sensor.factors]]``
            table per factor.

        Raises
        ------
        ValueError
            If a factor has no ``to_dict()``.
        """
        lines = ["[sensor]"]
        for name in SENSOR_FIELDS:
            lines.append(f"{name} = {getattr(self, name)!r}")
        if self.length_unit is not None:
            lines += [f"{k} = {_toml_value(v)}" for k, v in self.length_unit.to_dict().items()]
        if len(self.arrays) > 1:
            lines.append("arrays = [" + ", ".join(f"[{s!r}, {t!r}]" for s, t in self.arrays) + "]")
        for f in self.factors:
            if not hasattr(f, "to_dict"):
                raise ValueError(f"factor {f!r} has no to_dict() and cannot be written to TOML")
            lines.append("")
            lines.append("[[sensor.factors]]")
            for key, value in f.to_dict().items():
                lines.append(f"{key} = {_toml_value(value)}")
        return "\n".join(lines) + "\n"


def _toml_value(value: Any) -> str:
    """A scalar as TOML: strings quoted, bools lower-case, numbers by repr."""
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, bool):
        return "true" if value else "false"
    return repr(value)


def load_sensor(path: str | Path) -> Sensor:
    """Read a sensor from a TOML file.

    Parameters
    ----------
    path : str or Path
        A TOML file with the fields of `Sensor`, at the top level or in a
        ``[sensor]`` table; ``name``, ``description``, ``notes``, ``source``,
        ``sources``, ``units`` and ``assumptions`` keys are ignored.

    Returns
    -------
    Sensor
        The file's sensor, checked as the constructor checks.

    Raises
    ------
    ValueError
        If the file cannot be read, is not UTF-8 text or valid TOML, or its
        fields are missing, unknown or invalid; the message names the file.

    Examples
    --------
    >>> import pathlib, tempfile
    >>> with tempfile.TemporaryDirectory() as d:
    ...     p = pathlib.Path(d) / "s.toml"
    ...     _ = p.write_text(Sensor(2, 1, 1, 1, 1, 1).to_toml())
    ...     load_sensor(p).pitch
    2.0
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ValueError(f"sensor file {str(p)!r} cannot be read: {exc.strerror or exc}") from None
    except UnicodeDecodeError as exc:
        raise ValueError(f"sensor file {str(p)!r} is not UTF-8 text: {exc.reason}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"sensor file {str(p)!r} is not valid TOML: {exc}") from None
    try:
        return Sensor.from_dict(data, source=f"sensor file {str(p)!r}")
    except ValueError as exc:
        msg = str(exc)
        if not msg.startswith("sensor file"):
            msg = f"sensor file {str(p)!r}: {msg}"
        raise ValueError(msg) from None
