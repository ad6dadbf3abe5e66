"""The samples' noise and charge from the radiometric model (`pushbroom.radiometry`), for `pushbroom.restore`."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from pushbroom._shared.checks import non_negative

if TYPE_CHECKING:
    from pushbroom.sensor.radiometry import Radiometry


def _check_radiometry(radiometry: object) -> None:
    """Raise the ValueError naming the type received unless `radiometry` is a `Radiometry`."""
    from pushbroom.sensor.radiometry import Radiometry

    if not isinstance(radiometry, Radiometry):
        raise ValueError(f"radiometry must be a Radiometry, got {type(radiometry).__name__}")


def noise_sigma(mean_signal: float, radiometry: Radiometry, *, tdi_stages: int = 1,
                integration_time: float = 0.0) -> float:
    """Temporal noise of one sample, in charge units, from the radiometric model.

    Parameters
    ----------
    mean_signal : float
        Charge (input radiance units) at which the noise is evaluated, e.g.
        the scene's mean.
    radiometry : pushbroom.radiometry.Radiometry
        The noise model: electrons per unit charge ``K``, ADC gain ``G``,
        read noise, dark current, ADC bits.
    tdi_stages : int, default 1
        TDI stages ``N`` summed per sample.
    integration_time : float, default 0
        Seconds per stage (for the dark current).

    Returns
    -------
    float
        ``sqrt(var_DN) G / (K N)``: the standard deviation of
        `pushbroom.radiometry.noise_variance` (shot, dark, read and
        quantisation noise, DN) converted back to charge units.

    Raises
    ------
    ValueError
        If `radiometry` is not a `pushbroom.radiometry.Radiometry` or
        `mean_signal` is negative.

    Examples
    --------
    >>> from pushbroom.radiometry import Radiometry
    >>> r = Radiometry(electrons_per_unit=100.0, read_noise=10.0, adc_gain=4.0)
    >>> round(noise_sigma(50.0, r), 6)     # sqrt(5100 / 16 + 1/12) * 4 / 100
    0.714236
    """
    from pushbroom.sensor.radiometry import noise_variance

    _check_radiometry(radiometry)
    q = non_negative("mean_signal", mean_signal)
    var = float(noise_variance(q, radiometry, tdi_stages=tdi_stages, integration_time=integration_time, unit="dn"))
    return math.sqrt(var) * radiometry.adc_gain / (radiometry.electrons_per_unit * tdi_stages)


def charge_from_dn(dn: npt.ArrayLike, radiometry: Radiometry, *, tdi_stages: int = 1,
                   integration_time: float = 0.0) -> npt.NDArray[np.float64]:
    """Digital numbers back to charge units: ``((DN - offset) G - i_d t N) / (K N)``.

    The inverse of the mean path of `pushbroom.radiometry.apply` (PRNU and
    DSNU, fixed per detector, are not removed: their maps are not in the DN).

    Parameters
    ----------
    dn : array_like
        Digital numbers, any shape (e.g. ``(lines, detectors)``).
    radiometry : pushbroom.radiometry.Radiometry
        The model that made them: its offset, ADC gain ``G``, dark current
        ``i_d`` and electrons per unit charge ``K``.
    tdi_stages : int, default 1
        TDI stages ``N`` summed per sample.
    integration_time : float, default 0
        Seconds per stage ``t`` (for the dark current).

    Returns
    -------
    ndarray of float64
        The charge, the shape of `dn`.

    Raises
    ------
    ValueError
        If `radiometry` is not a `pushbroom.radiometry.Radiometry`.

    Examples
    --------
    >>> from pushbroom.radiometry import Radiometry
    >>> r = Radiometry(electrons_per_unit=10.0, adc_gain=2.0, offset=5.0)
    >>> charge_from_dn(np.array([30.0]), r).tolist()
    [5.0]
    """
    _check_radiometry(radiometry)
    e = (np.asarray(dn, dtype=float) - radiometry.offset) * radiometry.adc_gain
    e = e - radiometry.dark_current * float(integration_time) * tdi_stages
    return e / (radiometry.electrons_per_unit * tdi_stages)

