"""Radiometry and noise after sampling: electrons, shot and read noise, PRNU/DSNU, ADC.

The simulator returns the *charge image* ``q(r_mn)`` in the input's radiance
units (eqs. (4)-(6) of Gu 1982: the mean irradiance over the photosite and
the integration). This module turns it into what a camera delivers:

1. mean signal electrons ``S = K N g_m q`` with ``K`` the electrons per unit
   of `q` collected in one stage, ``N`` the TDI stages and ``g_m`` the
   per-detector gain (PRNU);
2. mean dark electrons ``D = i_d t N + o_m`` with the dark current ``i_d``,
   the integration time ``t`` of one stage and the per-detector dark offset
   ``o_m`` (DSNU);
3. shot noise: the collected electrons are Poisson with mean ``S + D``;
4. saturation at the full well; read noise (Gaussian, electrons RMS);
5. the ADC: ``DN = round(e / G + offset)``, clipped to ``[0, 2^bits - 1]``.

Per-detector maps are fixed along the line (axis 1 of the charge image,
detector m), so they show as along-track stripes. Noise-free stays the
default: nothing here runs unless called.

Depends on numpy only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

__all__ = ["Radiometry", "RadiometryResult", "apply", "noise_variance"]


def _nonneg(name: str, value: Any, *, allow_inf: bool = False) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a non-negative number, got {value!r}") from None
    if math.isnan(x) or x < 0 or (math.isinf(x) and not allow_inf):
        raise ValueError(f"{name} must be a non-negative {'number' if allow_inf else 'finite number'}, got {value!r}")
    return x


@dataclass(frozen=True)
class Radiometry:
    """Camera radiometry: conversion to electrons, noise sources and the ADC.

    Parameters
    ----------
    electrons_per_unit : float, default 1
        ``K``: mean electrons collected in one stage per unit of the charge
        image (the input's radiance unit), e-/unit. It folds together
        radiance, optics throughput, quantum efficiency and integration time.
    full_well : float, default inf
        Saturation level of one output sample, electrons.
    dark_current : float, default 0
        Mean dark current, e-/s (per stage).
    read_noise : float, default 0
        Read noise, e- RMS per output sample.
    prnu : float, default 0
        Photo-response non-uniformity: relative standard deviation of the
        per-detector gain ``g_m`` (e.g. 0.01 for 1 %).
    dsnu : float, default 0
        Dark-signal non-uniformity: standard deviation of the per-detector
        dark offset ``o_m``, electrons.
    adc_bits : int, default 12
        ADC resolution; DN are in ``[0, 2^adc_bits - 1]``.
    adc_gain : float, default 1
        ``G``: electrons per DN.
    offset : float, default 0
        ADC offset (bias), DN.
    shot_noise : bool, default True
        Draw Poisson photon and dark shot noise (switch off to study fixed
        pattern noise alone).

    Raises
    ------
    ValueError
        If a number is negative or not finite (`full_well` may be inf),
        `electrons_per_unit` or `adc_gain` is zero, or `adc_bits` is not an
        integer in 1..32.

    Examples
    --------
    >>> r = Radiometry(electrons_per_unit=1000.0, full_well=1e5, read_noise=20.0)
    >>> r.dn_max
    4095
    """

    electrons_per_unit: float = 1.0
    full_well: float = math.inf
    dark_current: float = 0.0
    read_noise: float = 0.0
    prnu: float = 0.0
    dsnu: float = 0.0
    adc_bits: int = 12
    adc_gain: float = 1.0
    offset: float = 0.0
    shot_noise: bool = True

    def __post_init__(self) -> None:
        for name in ("electrons_per_unit", "dark_current", "read_noise", "prnu", "dsnu", "adc_gain", "offset"):
            object.__setattr__(self, name, _nonneg(name, getattr(self, name)))
        object.__setattr__(self, "full_well", _nonneg("full_well", self.full_well, allow_inf=True))
        for name in ("electrons_per_unit", "adc_gain", "full_well"):
            if getattr(self, name) == 0.0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)!r}")
        bits = self.adc_bits
        if isinstance(bits, bool) or not isinstance(bits, (int, np.integer)) or not 1 <= bits <= 32:
            raise ValueError(f"adc_bits must be an integer in 1..32, got {self.adc_bits!r}")
        object.__setattr__(self, "adc_bits", int(bits))
        object.__setattr__(self, "shot_noise", bool(self.shot_noise))

    @property
    def dn_max(self) -> int:
        """Largest code of the ADC, ``2^adc_bits - 1``."""
        return (1 << self.adc_bits) - 1

    @classmethod
    def from_dict(cls, data: dict[str, Any], *, source: str = "radiometry") -> "Radiometry":
        """From a ``[radiometry]`` table; unknown keys are an error naming `source`.

        Parameters
        ----------
        data : dict
            Fields of `Radiometry`; keys ``note``, ``source`` and ``sources``
            are ignored.
        source : str, default "radiometry"
            The file or preset the table is from, for the error messages.

        Returns
        -------
        Radiometry
            The camera model, each field checked.

        Raises
        ------
        ValueError
            If a key is unknown or a value invalid.

        Examples
        --------
        >>> Radiometry.from_dict({"adc_bits": 10, "note": "published"}).dn_max
        1023
        """
        fields = cls.__dataclass_fields__
        unknown = sorted(set(data) - set(fields) - {"note", "source", "sources"})
        if unknown:
            raise ValueError(f"{source}: unknown radiometry field(s) {', '.join(unknown)}; "
                             f"valid fields are {', '.join(fields)}")
        return cls(**{k: v for k, v in data.items() if k in fields})

    def to_dict(self) -> dict[str, Any]:
        """The fields as a plain dict (a ``[radiometry]`` table), readable by `from_dict`."""
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


@dataclass(frozen=True)
class RadiometryResult:
    """What `apply` returns; arrays have the shape of the charge image.

    Parameters
    ----------
    dn : ndarray of uint16 (adc_bits <= 16) or uint32
        The digital numbers.
    electrons : ndarray of float64
        Electrons of each sample after shot noise, saturation and read noise,
        before quantisation.
    noise_free : ndarray of float64
        Mean electrons ``S + D`` (with the fixed per-detector maps, without
        temporal noise and saturation).
    gain_map : ndarray, shape (detectors,)
        Per-detector relative gain ``g_m`` (PRNU), mean 1 in expectation.
    offset_map : ndarray, shape (detectors,)
        Per-detector dark offset ``o_m``, electrons (DSNU).
    saturated : ndarray of bool
        Samples clipped at the full well or at the top code of the ADC.
    seed : int or None
        The seed used (None: fresh entropy).
    """

    dn: npt.NDArray[np.unsignedinteger]
    electrons: npt.NDArray[np.float64]
    noise_free: npt.NDArray[np.float64]
    gain_map: npt.NDArray[np.float64]
    offset_map: npt.NDArray[np.float64]
    saturated: npt.NDArray[np.bool_]
    seed: int | None


def noise_variance(mean_signal: npt.ArrayLike, radiometry: Radiometry, *, tdi_stages: int = 1,
                   integration_time: float = 0.0, unit: str = "dn") -> npt.NDArray[np.float64]:
    """Temporal noise variance of a flat field predicted by the model.

    Parameters
    ----------
    mean_signal : array_like
        Charge-image value (input radiance unit) of the flat field.
    radiometry : Radiometry
        The camera model.
    tdi_stages : int, default 1
        TDI stages N summed per output sample: signal and dark scale with N.
    integration_time : float, default 0
        Integration time of one stage, seconds (for the dark current).
    unit : {"dn", "electrons"}, default "dn"
        ``"electrons"``: ``S + D + sigma_read^2``; ``"dn"``: that divided by
        ``G^2`` plus the quantisation variance ``1/12`` DN^2.

    Returns
    -------
    ndarray
        Variance, e-^2 or DN^2 (without saturation and PRNU/DSNU, which are
        fixed patterns, not temporal noise).

    Raises
    ------
    ValueError
        If `unit` is not ``"dn"`` or ``"electrons"``, or `tdi_stages` is not
        an integer >= 1.

    Notes
    -----
    Shot noise is Poisson, so its variance equals its mean, for the photo
    electrons ``S`` and the dark electrons ``D`` alike; read noise adds
    ``sigma_read^2``; a uniform quantiser adds ``1/12`` DN^2 (valid when the
    noise spans several DN).

    Examples
    --------
    >>> r = Radiometry(electrons_per_unit=100.0, read_noise=10.0, adc_gain=4.0)
    >>> float(noise_variance(50.0, r, unit="electrons"))        # 5000 + 100
    5100.0
    """
    if unit not in ("dn", "electrons"):
        raise ValueError(f"unit must be 'dn' or 'electrons', got {unit!r}")
    n = _check_stages(tdi_stages)
    s = np.asarray(mean_signal, dtype=float) * radiometry.electrons_per_unit * n
    d = radiometry.dark_current * float(integration_time) * n
    shot = (s + d) if radiometry.shot_noise else 0.0 * s
    var_e = shot + radiometry.read_noise**2
    if unit == "electrons":
        return np.asarray(var_e)
    return np.asarray(var_e / radiometry.adc_gain**2 + 1.0 / 12.0)


#: Means above this are drawn from the normal law N(lam, lam): numpy's Poisson
#: sampler refuses means near 2^63, and at 1e14 the Poisson law's skewness
#: 1/sqrt(lam) is 1e-7, far below what float64 counts of that size resolve.
_POISSON_MAX = 1e14


def _poisson(rng: np.random.Generator, lam: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """Poisson draws of mean `lam` as floats; the normal limit beyond `_POISSON_MAX`."""
    big = lam > _POISSON_MAX
    if not big.any():
        return rng.poisson(lam).astype(float)
    out = np.empty(lam.shape)
    out[~big] = rng.poisson(lam[~big])
    out[big] = lam[big] + np.sqrt(lam[big]) * rng.standard_normal(int(np.count_nonzero(big)))
    return out


def _check_stages(tdi_stages: Any) -> int:
    if isinstance(tdi_stages, bool) or not isinstance(tdi_stages, (int, np.integer)) or tdi_stages < 1:
        raise ValueError(f"tdi_stages must be an integer >= 1, got {tdi_stages!r}")
    return int(tdi_stages)


def apply(charge: npt.ArrayLike, radiometry: Radiometry, *, tdi_stages: int = 1, integration_time: float | None = None,
          seed: int | None = None) -> RadiometryResult:
    """Turn a charge image into electrons and digital numbers, with noise.

    Parameters
    ----------
    charge : (lines, detectors[, bands]) array_like
        The sampled charge image ``q(r_mn)`` from `pushbroom.simulate`
        (input radiance unit), non-negative and finite.
    radiometry : Radiometry
        The camera model.
    tdi_stages : int, default 1
        TDI stages N summed per output sample: signal and dark scale with N.
        Use the ``stages`` of the sensor's `pushbroom.chain.TDI` factor.
    integration_time : float, optional
        Integration time of one stage, seconds; required when
        ``radiometry.dark_current > 0``.
    seed : int, optional
        Seed of the random generator: the same seed gives the same noise and
        the same PRNU/DSNU maps.

    Returns
    -------
    RadiometryResult
        The digital numbers, the electrons before quantisation, the mean
        electrons, the per-detector maps, the saturated samples and `seed`.

    Raises
    ------
    ValueError
        If `charge` has fewer than 2 dimensions, NaN/Inf or negative values,
        `tdi_stages` is not an integer >= 1, `integration_time` is missing
        or negative while dark current is set, or the mean electrons
        overflow float64.

    Notes
    -----
    With perfect TDI synchrony the MTF is unchanged and the signal and shot
    variance both scale with N, so the shot-limited SNR grows as sqrt(N),
    while read noise is added once per output sample. Shot noise is drawn
    exactly (Poisson) up to a mean of 1e14 electrons and from its normal
    limit above (skewness below 1e-7; numpy's sampler stops near 2^63). PRNU and DSNU are drawn once
    per detector (normal; gains below zero are clipped to zero) and are the
    effective non-uniformity of each output column (with TDI, of the sum of
    its N stages). The order is: mean electrons, Poisson draw, clip at the
    full well, add read noise, quantise and clip to the ADC range.

    Examples
    --------
    >>> r = Radiometry(electrons_per_unit=10.0, adc_gain=2.0, shot_noise=False)
    >>> apply(np.full((2, 3), 5.0), r).dn.tolist()
    [[25, 25, 25], [25, 25, 25]]
    """
    if not isinstance(radiometry, Radiometry):
        raise ValueError(f"radiometry must be a Radiometry, got {type(radiometry).__name__}")
    q = np.asarray(charge, dtype=float)
    if q.ndim not in (2, 3):
        raise ValueError(f"charge must be (lines, detectors[, bands]), got shape {q.shape}")
    if not np.all(np.isfinite(q)):
        raise ValueError("charge must be finite, got NaN or Inf values")
    if np.any(q < 0):
        raise ValueError(f"charge must be non-negative (a radiance), got minimum {float(q.min())!r}")
    n = _check_stages(tdi_stages)
    r = radiometry
    if r.dark_current > 0:
        if integration_time is None:
            raise ValueError("integration_time (seconds per stage) is required when dark_current > 0")
        t = float(integration_time)
        if not math.isfinite(t) or t < 0:
            raise ValueError(f"integration_time must be a non-negative finite number, got {integration_time!r}")
    else:
        t = 0.0
    rng = np.random.default_rng(seed)
    m = q.shape[1]
    gain = np.maximum(1.0 + r.prnu * rng.standard_normal(m), 0.0) if r.prnu > 0 else np.ones(m)
    off = r.dsnu * rng.standard_normal(m) if r.dsnu > 0 else np.zeros(m)
    shape_m = (1, m) + (1,) * (q.ndim - 2)
    with np.errstate(over="ignore"):  # an overflow is refused just below
        mean_e = q * (r.electrons_per_unit * n) * gain.reshape(shape_m) + (r.dark_current * t * n
                                                                          + off.reshape(shape_m))
    mean_e = np.maximum(mean_e, 0.0)
    if not np.all(np.isfinite(mean_e)):
        raise ValueError(
            f"electrons_per_unit {r.electrons_per_unit!r} times the charge (up to {float(q.max())!r}) overflows "
            "float64: the mean electrons are infinite"
        )
    e = _poisson(rng, mean_e) if r.shot_noise else mean_e.copy()
    sat = e >= r.full_well
    e = np.minimum(e, r.full_well)
    if r.read_noise > 0:
        e = e + r.read_noise * rng.standard_normal(e.shape)
    code = np.rint(e / r.adc_gain + r.offset)
    sat |= code >= r.dn_max
    code = np.clip(code, 0, r.dn_max)
    dtype = np.uint16 if r.adc_bits <= 16 else np.uint32
    return RadiometryResult(
        dn=code.astype(dtype),
        electrons=e,
        noise_free=mean_e,
        gain_map=gain,
        offset_map=off,
        saturated=sat,
        seed=seed,
    )
