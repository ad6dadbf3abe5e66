"""Line-of-sight jitter: per-line offsets and smears from a model, and their MTF.

`pushbroom.simulate` takes the jitter as data (``line_offsets``, ``line_smear``,
both ``(lines, 2)`` in the length unit).  This module makes that data from a
model of the pointing error ``o(t)`` (image-frame x, y, length unit):

- :func:`sinusoidal`: a sum of sinusoids per axis;
- :func:`random`: a seeded Gaussian process of given power spectral density
  per axis.

Line ``n`` is read at ``t_n = n T``; its offset is ``o(t_n)`` and its smear
the chord ``o(t_n) - o(t_n - tau)`` of the path during its integration (the
simulator takes the motion within one integration as linear: docs/sensors.md).

And the closed-form MTF of jitter that is slow against the integration time
(the image is blurred by the distribution of the offsets over many lines):
:func:`sinusoidal_mtf` (``|J0(2 pi w A)|``) and :func:`gaussian_mtf`
(``exp(-2 pi^2 sigma^2 w^2)``); see docs/sensors.md for the measured ones
beside them.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from pushbroom.sensor import Sensor
from pushbroom.sensor._docstrings import filler

__all__ = ["Jitter", "sinusoidal", "random", "sinusoidal_mtf", "gaussian_mtf"]

#: Fills the docstrings of the jitter models: the sensor and the run they sample.
_fill = filler({"sensor_lines": """\
sensor : Sensor
    Gives ``T`` and ``tau`` (its time unit).
lines : int
    Number of lines read, at least 2: line ``n`` at ``t_n = n T``."""})


@dataclass(frozen=True)
class Jitter:
    """Per-line pointing error of a pushbroom run.

    Parameters
    ----------
    offsets : (lines, 2) ndarray
        ``o(t_n)``, x and y, length unit: `simulate`'s ``line_offsets``.
    smear : (lines, 2) ndarray
        ``o(t_n) - o(t_n - tau)``: `simulate`'s ``line_smear``.
    times : (lines,) ndarray
        ``t_n = n T``, the sensor's time unit.
    """

    offsets: npt.NDArray[np.float64]
    smear: npt.NDArray[np.float64]
    times: npt.NDArray[np.float64]


def _lines(lines) -> int:
    if isinstance(lines, bool) or not isinstance(lines, (int, np.integer)) or lines < 2:
        raise ValueError(f"lines must be an integer >= 2, got {lines!r}")
    return int(lines)


def _pairs(name, value, n=None):
    a = np.atleast_2d(np.asarray(value, dtype=float))
    if a.shape[-1] != 2 or a.ndim != 2 or not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite (x, y) pairs, got {value!r}")
    if n is not None and a.shape[0] not in (1, n):
        raise ValueError(f"{name} must have one (x, y) pair per component ({n}), got {a.shape[0]}")
    return a


@_fill
def sinusoidal(sensor: Sensor, lines: int, *, amplitude: npt.ArrayLike, frequency: npt.ArrayLike,
               phase: npt.ArrayLike = 0.0) -> Jitter:
    """Offsets ``o(t) = sum_c A_c sin(2 pi f_c t + phi_c)``, per axis.

    Parameters
    ----------
    %(sensor_lines)s
    amplitude : (2,) or (C, 2) array_like
        ``A_c`` along x and y, length unit.
    frequency : float or (C,) array_like
        ``f_c``, cycles per time unit (positive).
    phase : float, (2,) or (C, 2) array_like, default 0
        ``phi_c``, degrees, per axis.

    Returns
    -------
    Jitter
        ``o(t_n)`` and the chords ``o(t_n) - o(t_n - tau)`` of the sum of
        sinusoids, exactly.

    Raises
    ------
    ValueError
        If `lines` is not an integer >= 2, or an amplitude, frequency or
        phase is not finite (frequencies positive) or their counts differ.

    Examples
    --------
    >>> s = Sensor(1, 1, 1, 1, 1, 1)
    >>> j = sinusoidal(s, 4, amplitude=(0.5, 0.0), frequency=0.25)
    >>> j.offsets[:, 0].round(12).tolist()
    [0.0, 0.5, 0.0, -0.5]
    """
    n = _lines(lines)
    f = np.atleast_1d(np.asarray(frequency, dtype=float))
    if f.ndim != 1 or not np.all(np.isfinite(f)) or np.any(f <= 0):
        raise ValueError(f"frequency must be positive finite cycles per time unit, got {frequency!r}")
    A = np.broadcast_to(_pairs("amplitude", amplitude, f.size), (f.size, 2))
    if np.ndim(phase) == 0:
        phase = (phase, phase)
    ph = np.broadcast_to(np.radians(_pairs("phase", phase, f.size)), (f.size, 2))
    t = np.arange(n) * sensor.line_period

    def o(tt):
        arg = 2 * np.pi * tt[:, None, None] * f[None, :, None] + ph[None]
        return (A[None] * np.sin(arg)).sum(axis=1)

    off = o(t)
    return Jitter(offsets=off, smear=off - o(t - sensor.integration_time), times=t)


@_fill
def random(sensor: Sensor, lines: int, *,
           psd: Callable[..., npt.ArrayLike] | tuple[Callable[..., npt.ArrayLike], Callable[..., npt.ArrayLike]],
           seed: int | None, max_frequency: float | None = None, oversample: int = 4) -> Jitter:
    """A seeded Gaussian pointing error of one-sided power spectral density `psd`, per axis.

    Parameters
    ----------
    %(sensor_lines)s
    psd : callable or (callable, callable)
        ``S(f)``: one-sided PSD, length^2 per (cycle per time unit), of x and
        y (one callable for both, or one per axis); vectorised over `f`.
        The variance of each axis is ``integral_0^fmax S(f) df``.
    seed : int or None
        Seed of numpy's default generator (None: fresh entropy).
    max_frequency : float, optional
        Highest frequency, cycles per time unit; default the line rate's
        Nyquist ``1 / (2 T)`` raised to ``1 / tau`` (so the smear of one
        integration sees the motion within it).
    oversample : int, default 4
        The frequencies are spaced ``1 / (oversample lines T)``: the lowest
        one's period is `oversample` times the run.

    Returns
    -------
    Jitter
        One realisation of the process: the same `seed` gives the same
        offsets and smears.

    Raises
    ------
    ValueError
        If `lines` is not an integer >= 2 or `oversample` >= 1,
        `max_frequency` is not positive and finite or below the spacing, or
        `psd` returns a negative or non-finite value.

    Notes
    -----
    ``o(t) = sum_k sqrt(S(f_k) df) (a_k cos 2 pi f_k t + b_k sin 2 pi f_k t)``
    with ``a_k, b_k`` independent standard normals and ``f_k = k df``: a
    stationary Gaussian process with the PSD sampled at ``f_k``.  With
    ``df T = 1 / L`` (``L = oversample lines``) the values at ``t_n = n T``
    are a DFT of length L of the coefficients folded modulo L, and those at
    ``t_n - tau`` the same with each coefficient times
    ``exp(-i 2 pi f_k tau)``: exact, in ``O(L log L)``.

    Examples
    --------
    >>> s = Sensor(1, 1, 1, 1, 1, 1)
    >>> j = random(s, 8, psd=lambda f: 0.01 + 0 * f, seed=1)
    >>> j.offsets.shape, j.smear.shape
    ((8, 2), (8, 2))
    """
    n = _lines(lines)
    T, tau = sensor.line_period, sensor.integration_time
    if isinstance(oversample, bool) or not isinstance(oversample, (int, np.integer)) or oversample < 1:
        raise ValueError(f"oversample must be an integer >= 1, got {oversample!r}")
    L = int(oversample) * n
    df = 1.0 / (L * T)
    fmax = max(0.5 / T, 1.0 / tau) if max_frequency is None else float(max_frequency)
    if not (math.isfinite(fmax) and fmax >= df):
        raise ValueError(f"max_frequency must be finite and at least the spacing {df:.6g}, got {max_frequency!r}")
    fns = (psd, psd) if callable(psd) else tuple(psd)
    if len(fns) != 2 or not all(callable(g) for g in fns):
        raise ValueError(f"psd must be a callable or a pair of callables (x, y), got {psd!r}")
    k = np.arange(1, int(math.floor(fmax / df * (1 + 1e-12))) + 1)
    f = k * df
    delay = np.exp(-2j * np.pi * f * tau)
    rng = np.random.default_rng(seed)
    off = np.empty((n, 2))
    smear = np.empty((n, 2))
    for ax, g in enumerate(fns):
        S = np.asarray(g(f), dtype=float) * np.ones_like(f)
        if not np.all(np.isfinite(S)) or np.any(S < 0):
            raise ValueError("psd must return finite non-negative values")
        amp = np.sqrt(S * df)
        z = (rng.standard_normal(k.size) - 1j * rng.standard_normal(k.size)) * amp   # o = Re sum z e^{i 2 pi f t}
        now, before = (np.fft.ifft(np.bincount(k % L, weights=c.real, minlength=L)
                                   + 1j * np.bincount(k % L, weights=c.imag, minlength=L), norm="forward")[:n].real
                       for c in (z, z * delay))
        off[:, ax] = now
        smear[:, ax] = now - before
    return Jitter(offsets=off, smear=smear, times=np.arange(n) * T)


def sinusoidal_mtf(w: npt.ArrayLike, amplitude: float) -> npt.NDArray[np.float64]:
    """``|J0(2 pi w A)|``: the MTF of a sinusoidal jitter of amplitude ``A`` along ``w``.

    Parameters
    ----------
    w : array_like
        Frequency along the jitter's direction, cycles per length unit.
    amplitude : float
        ``A``, length unit (the projection of the jitter on the direction).

    Returns
    -------
    ndarray of float
        The shape of `w`, in [0, 1].

    Notes
    -----
    A slow sinusoid seen over many lines displaces each by ``A sin(phase)``
    with the phase uniform: the characteristic function of that (arcsine)
    distribution is ``J0(2 pi w A)`` (e.g. Holst, *Electro-optical imaging
    system performance*, sec. on vibration; Wulich and Kopeika, Opt. Eng. 26, 1987).

    Examples
    --------
    >>> float(sinusoidal_mtf(0.0, 2.0))
    1.0
    """
    from scipy.special import j0

    return np.abs(j0(2 * np.pi * np.asarray(w, dtype=float) * float(amplitude)))


def gaussian_mtf(w: npt.ArrayLike, sigma: float) -> npt.NDArray[np.float64]:
    """``exp(-2 pi^2 sigma^2 w^2)``: the MTF of random Gaussian jitter of RMS ``sigma`` along ``w``.

    Parameters
    ----------
    w : array_like
        Frequency along the direction, cycles per length unit.
    sigma : float
        RMS of the offsets projected on the direction, length unit.

    Returns
    -------
    ndarray of float
        The shape of `w`, in (0, 1].

    Notes
    -----
    The characteristic function of a normal law of standard deviation
    ``sigma``: slow jitter spreads the lines' offsets over it
    (`pushbroom.chain.GaussianBlur` is the same transfer in two dimensions).

    Examples
    --------
    >>> round(float(gaussian_mtf(1.0, 1 / (2 * 3.141592653589793))), 12) == round(float(np.exp(-0.5)), 12)
    True
    """
    w = np.asarray(w, dtype=float)
    return np.exp(-2.0 * np.pi**2 * float(sigma) ** 2 * w * w)
