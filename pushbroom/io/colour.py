"""The sRGB transfer curve of IEC 61966-2-1 (display encoding <-> linear radiance).

A pushbroom sensor integrates radiance, so an 8-bit display-encoded image must
be decoded to linear values before it is simulated, and linear results must be
encoded again where they are written to an 8-bit display format. The
functions here are the standard's piecewise curve; they are exact inverses of
each other up to floating-point rounding and are extended to negative values
by odd symmetry (``f(-x) = -f(x)``), as in scRGB, so that the slight
undershoot of a band-limited image survives a round trip.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import numpy.typing as npt

__all__ = ["srgb_to_linear", "linear_to_srgb", "SRGB_DECODE_BREAK", "SRGB_ENCODE_BREAK"]

#: Encoded value below which the decoding curve is linear (IEC 61966-2-1).
SRGB_DECODE_BREAK = 0.04045
#: Linear value below which the encoding curve is linear (IEC 61966-2-1).
SRGB_ENCODE_BREAK = 0.0031308
_SLOPE = 12.92
_OFFSET = 0.055
_GAMMA = 2.4


def _float_array(x, name: str) -> np.ndarray:
    a = np.asarray(x)
    if a.dtype.kind == "f":
        return a
    if a.dtype.kind in "biu":
        return a.astype(np.float64)
    raise ValueError(f"{name} must be real and numeric, got dtype {a.dtype}")


def _odd(x, name: str, curve: Callable[[np.ndarray, type], np.ndarray]) -> np.ndarray:
    """``curve(|x|, t)`` with the sign of `x` (odd symmetry), in the float type ``t`` of `x`; NaN propagates."""
    v = _float_array(x, name)
    with np.errstate(invalid="ignore"):
        out = curve(np.abs(v), v.dtype.type)
    return np.copysign(out, v).astype(v.dtype, copy=False)


def srgb_to_linear(encoded: npt.ArrayLike) -> npt.NDArray[np.floating]:
    """Decode sRGB-encoded values to linear radiance (IEC 61966-2-1).

    Parameters
    ----------
    encoded : array_like
        Encoded values, nominally in [0, 1] (divide 8-bit codes by 255 first).
        Values outside are extended by odd symmetry. float32 stays float32;
        other float types keep their type; integers are converted to float64.

    Returns
    -------
    ndarray
        Linear values, same shape as `encoded`.

    Raises
    ------
    ValueError
        If `encoded` is complex or not numeric.

    Notes
    -----
    ``L = V / 12.92`` for ``|V| <= 0.04045``, otherwise
    ``L = ((|V| + 0.055) / 1.055) ** 2.4`` with the sign of V. The two
    branches of the standard meet at the breakpoint to within 1e-7 (the
    standard rounds its constants). NaN propagates.

    Examples
    --------
    >>> float(srgb_to_linear(0.5))  # doctest: +ELLIPSIS
    0.21404...
    >>> float(srgb_to_linear(1.0))
    1.0
    """
    def decode(mag, t):
        high = ((mag + t(_OFFSET)) / t(1 + _OFFSET)) ** t(_GAMMA)
        return np.where(mag <= t(SRGB_DECODE_BREAK), mag / t(_SLOPE), high)

    return _odd(encoded, "encoded", decode)


def linear_to_srgb(linear: npt.ArrayLike) -> npt.NDArray[np.floating]:
    """Encode linear radiance with the sRGB curve (IEC 61966-2-1).

    Parameters
    ----------
    linear : array_like
        Linear values, nominally in [0, 1]. Values outside are extended by odd
        symmetry (clip before quantising to a display format). float32 stays
        float32; integers are converted to float64.

    Returns
    -------
    ndarray
        Encoded values, same shape as `linear`, in its float type (float64
        for integers).

    Raises
    ------
    ValueError
        If `linear` is complex or not numeric.

    See Also
    --------
    srgb_to_linear : The inverse curve.

    Notes
    -----
    ``V = 12.92 L`` for ``|L| <= 0.0031308``, otherwise
    ``V = 1.055 |L| ** (1 / 2.4) - 0.055`` with the sign of L.

    Examples
    --------
    >>> float(linear_to_srgb(0.001))  # doctest: +ELLIPSIS
    0.01292...
    >>> round(float(linear_to_srgb(srgb_to_linear(0.5))), 12)
    0.5
    """
    def encode(mag, t):
        high = t(1 + _OFFSET) * mag ** t(1 / _GAMMA) - t(_OFFSET)
        return np.where(mag <= t(SRGB_ENCODE_BREAK), mag * t(_SLOPE), high)

    return _odd(linear, "linear", encode)
