"""Multispectral bands: one sensor per band on a shared sampling lattice.

A multispectral focal plane images every band through the same scan and line
period, so the bands share the sampling lattice of eq. (1), but each band has

- its own transfer factors: diffraction scales with the wavelength
  (`pushbroom.chain.DiffractionOptics`, cutoff ``1 / (lambda N)``);
- its own photosite size (``a``, ``b`` of eq. (3)) and integration time;
- its own registration error: band k's lattice is offset by ``delta_k``
  from the nominal one, ``r_mn + delta_k``.

Give `pushbroom.simulate` (and `reconstruct`) one `Sensor` per band and the
offsets (``band_offsets``); build the sensors with `band_sensors` or by hand.
The theory of each band is that of its own sensor (`pushbroom.theory`); seen
from the nominal lattice, a band's transfer carries the linear phase of its
offset (`band_transfer`): the MTF is unchanged, the band is shifted by
``-delta_k`` (docs/sensors.md sec. 8).

Examples
--------
>>> from pushbroom import Sensor
>>> from pushbroom.chain import DiffractionOptics
>>> s = Sensor(10.0, 10.0, 10.0, 10.0, 1.0, 1.0, factors=(DiffractionOptics(6.65e-7, 5.24e6),))
>>> [b.factors[0].wavelength for b in band_sensors(s, wavelengths=(4.9e-7, 8.42e-7))]
[4.9e-07, 8.42e-07]
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from pushbroom.sensor import Sensor
from pushbroom.theory import transfer

__all__ = ["band_sensors", "band_transfer", "check_bands", "check_band_offsets"]

#: Relative slack when checking that the bands' lattice vectors agree
#: (a sensor rebuilt from the same numbers agrees to rounding, ~1e-16).
_LATTICE_TOL = 1e-12


def band_sensors(sensor: Sensor, *, wavelengths: Sequence[float] | None = None,
                 aperture_lengths: Sequence[float] | None = None, aperture_widths: Sequence[float] | None = None,
                 integration_times: Sequence[float] | None = None) -> tuple[Sensor, ...]:
    """Per-band copies of `sensor` on its lattice, each with its own wavelength and photosite.

    Parameters
    ----------
    sensor : Sensor
        The nominal band; its lattice (pitch, line period, scan) is shared.
    wavelengths : sequence of float, optional
        One per band, in the sensor's length unit: every
        `~pushbroom.chain.DiffractionOptics` factor of `sensor` takes it.
    aperture_lengths, aperture_widths, integration_times : sequence of float, optional
        ``a``, ``b`` and ``tau`` per band (eq. (3), (4)); default: the sensor's.

    Returns
    -------
    tuple of Sensor
        As many as the longest sequence given.

    Raises
    ------
    ValueError
        If no sequence is given, the sequences differ in length, `wavelengths`
        is given and `sensor` has no diffraction factor, or a band's value
        is invalid (see `Sensor`, `DiffractionOptics`).

    Examples
    --------
    >>> s = Sensor(1.0, 1.0, 1.0, 1.0, 1.0, 1.0)
    >>> [b.aperture_length for b in band_sensors(s, aperture_lengths=(1.0, 0.8))]
    [1.0, 0.8]
    """
    from pushbroom.sensor.chain import DiffractionOptics

    given = {name: v for name, v in (("wavelengths", wavelengths), ("aperture_lengths", aperture_lengths),
                                      ("aperture_widths", aperture_widths),
                                      ("integration_times", integration_times)) if v is not None}
    if not given:
        raise ValueError("band_sensors needs at least one of wavelengths, aperture_lengths, aperture_widths, "
                         "integration_times")
    lengths = {name: len(tuple(v)) for name, v in given.items()}
    n = max(lengths.values())
    if any(k != n for k in lengths.values()) or n < 1:
        raise ValueError(f"band_sensors: the per-band sequences must have one common length, got {lengths}")
    if wavelengths is not None and not any(isinstance(f, DiffractionOptics) for f in sensor.factors):
        raise ValueError("wavelengths needs a sensor with a DiffractionOptics factor, got factors "
                         f"{sensor.factors!r}")
    out = []
    for k in range(n):
        changes = {}
        if wavelengths is not None:
            lam = tuple(wavelengths)[k]
            changes["factors"] = tuple(dataclasses.replace(f, wavelength=lam) if isinstance(f, DiffractionOptics)
                                       else f for f in sensor.factors)
        for name, field in (("aperture_lengths", "aperture_length"), ("aperture_widths", "aperture_width"),
                            ("integration_times", "integration_time")):
            if name in given:
                changes[field] = tuple(given[name])[k]
        out.append(sensor.replace(**changes))
    return tuple(out)


def check_bands(sensor: Sensor | Sequence[Sensor], band_offsets: npt.ArrayLike | None,
                bands: int | None) -> tuple[tuple[Sensor, ...], npt.NDArray[np.float64] | None]:
    """``(sensors, offsets)``: one `Sensor` and one ``(x, y)`` offset per band, checked.

    Parameters
    ----------
    sensor : Sensor or sequence of Sensor
        One sensor for every band, or one per band sharing the lattice.
    band_offsets : (bands, 2) array_like or None
        Each band's registration offset ``delta_k``, length unit.
    bands : int or None
        The image's band count; None for a 2-D image (then a single sensor
        and no offsets are allowed).

    Returns
    -------
    (tuple of Sensor, (bands, 2) ndarray or None)
        `offsets` is None when `band_offsets` is.

    Raises
    ------
    ValueError
        If an entry is not a `Sensor`, the count differs from the bands, the
        lattices differ, or the offsets are not a finite ``(bands, 2)`` array.
    """
    n = 1 if bands is None else int(bands)
    if isinstance(sensor, Sensor):
        sensors = (sensor,) * n
        per_band = False
    elif isinstance(sensor, (list, tuple)):
        sensors = tuple(sensor)
        per_band = True
        for k, s in enumerate(sensors):
            if not isinstance(s, Sensor):
                raise ValueError(f"sensor[{k}] must be a pushbroom.Sensor, got {type(s).__name__}")
        if bands is None:
            raise ValueError(f"one sensor per band needs an (H, W, bands) image, got a 2-D image and "
                             f"{len(sensors)} sensors")
        if len(sensors) != n:
            raise ValueError(f"sensor must be one Sensor or one per band: the image has {n} band(s), "
                             f"got {len(sensors)} sensors")
    else:
        raise ValueError(f"sensor must be a pushbroom.Sensor, got {type(sensor).__name__}")
    if per_band:
        R0 = sensors[0].lattice_matrix
        scale = float(np.abs(R0).max())
        for k, s in enumerate(sensors[1:], start=1):
            if float(np.abs(s.lattice_matrix - R0).max()) > _LATTICE_TOL * scale:
                raise ValueError(
                    f"sensor[{k}] must share the sampling lattice of sensor[0] (pitch, line period, scan "
                    f"speed and angles): got r1, r2 = {s.lattice_matrix.T.round(12).tolist()} against "
                    f"{R0.T.round(12).tolist()}")
    return sensors, check_band_offsets(band_offsets, bands)


def check_band_offsets(band_offsets: npt.ArrayLike | None, bands: int | None) -> npt.NDArray[np.float64] | None:
    """`band_offsets` as a finite ``(bands, 2)`` float array, or None.

    Parameters
    ----------
    band_offsets : (bands, 2) array_like or None
        Each band's registration offset ``delta_k``, length unit.
    bands : int or None
        The image's band count; None for a 2-D image (then no offsets are
        allowed).

    Returns
    -------
    (bands, 2) ndarray or None
        None when `band_offsets` is.

    Raises
    ------
    ValueError
        If the offsets are given for a 2-D image or are not a finite ``(bands, 2)`` array.
    """
    if band_offsets is None:
        return None
    if bands is None:
        raise ValueError("band_offsets needs an (H, W, bands) image, got a 2-D image")
    n = int(bands)
    try:
        off = np.asarray(band_offsets, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"band_offsets must be a ({n}, 2) array of finite lengths, got {band_offsets!r}") from None
    if off.shape != (n, 2) or not np.all(np.isfinite(off)):
        raise ValueError(f"band_offsets must be a ({n}, 2) array of finite lengths, got shape {off.shape}"
                         + ("" if off.shape != (n, 2) else " with NaN/Inf"))
    return off


def band_transfer(sensor: Sensor, wx: npt.ArrayLike, wy: npt.ArrayLike, *, offset: npt.ArrayLike = (0.0, 0.0),
                  guard: bool = True, guard_cell: str = "parallelogram") -> npt.NDArray[np.complex128]:
    """A band's transfer seen from the nominal lattice: ``H_k(w) exp(i 2 pi w.delta_k)``.

    Parameters
    ----------
    sensor : Sensor
        The band's sensor.
    wx, wy : array_like
        Image-frame frequencies, cycles per length unit; broadcast.
    offset : (2,) array_like, default (0, 0)
        The band's registration offset ``delta_k``, length unit.
    guard : bool, default True
        Include the guard filter (`pushbroom.theory.transfer`).
    guard_cell : {"parallelogram", "voronoi"}, default "parallelogram"
        The guard filter's cell (docs/theory.md sec. 9).

    Returns
    -------
    ndarray of complex
        The broadcast shape of `wx`, `wy`.

    Raises
    ------
    ValueError
        If `offset` is not a pair of finite lengths, or `guard_cell` is not
        one of `pushbroom.theory.GUARD_CELLS`.

    Notes
    -----
    Band k samples at ``r_mn + delta_k``: ``q_k(r_mn + delta) = Re sum
    H_k(w) F(w) exp(i 2 pi w.(r_mn + delta))``, so read at the nominal
    ``r_mn`` its transfer is `theory.transfer` times ``exp(i 2 pi w.delta)``:
    the same MTF, a phase that shifts the band by ``-delta`` (a feature at
    ``x`` shows at ``x - delta`` on the nominal lattice).

    Examples
    --------
    >>> s = Sensor(1.0, 1.0, 1.0, 1.0, 1.0, 1.0)
    >>> h = band_transfer(s, 0.25, 0.0, offset=(0.5, 0.0))
    >>> from pushbroom import theory
    >>> round(float(abs(h)), 12) == round(float(theory.mtf(s, 0.25, 0.0)), 12)
    True
    """
    d = np.asarray(offset, dtype=float)
    if d.shape != (2,) or not np.all(np.isfinite(d)):
        raise ValueError(f"offset must be a pair of finite lengths (x, y), got {offset!r}")
    wx = np.asarray(wx, dtype=float)
    wy = np.asarray(wy, dtype=float)
    h = transfer(sensor, wx, wy, guard=guard, guard_cell=guard_cell)
    return h * np.exp(2j * math.pi * (wx * d[0] + wy * d[1]))
