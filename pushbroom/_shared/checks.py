"""Checks of scalar arguments at the public boundary, shared by every module.

Each returns the value as a float, or raises ValueError naming the parameter
and the value received. Text and booleans are refused even where ``float()``
would take them: ``"4.0"`` in a sensor file is a quoting mistake, not a length.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import DTypeLike

__all__ = ["finite", "non_negative", "positive", "working_dtype"]


def _as_float(value: Any) -> float:
    if isinstance(value, (str, bytes, bool, np.bool_)):
        raise TypeError(value)
    return float(value)


def _checked(name: str, value: Any, kind: str, ok) -> float:
    try:
        x = _as_float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a {kind} number, got {value!r}") from None
    if not (math.isfinite(x) and ok(x)):
        raise ValueError(f"{name} must be a {kind} number, got {value!r}")
    return x


def positive(name: str, value: Any) -> float:
    """`value` as a float if it is finite and > 0.

    Examples
    --------
    >>> positive("pitch", 2)
    2.0
    >>> positive("pitch", -1)
    Traceback (most recent call last):
    ...
    ValueError: pitch must be a positive finite number, got -1
    """
    return _checked(name, value, "positive finite", lambda x: x > 0.0)


def non_negative(name: str, value: Any) -> float:
    """`value` as a float if it is finite and >= 0."""
    return _checked(name, value, "non-negative finite", lambda x: x >= 0.0)


def finite(name: str, value: Any) -> float:
    """`value` as a float if it is finite."""
    return _checked(name, value, "finite", lambda x: True)


def working_dtype(dtype: DTypeLike) -> np.dtype:
    """The real dtype a simulation of `dtype` input runs in: the one home of the dtype rule.

    Parameters
    ----------
    dtype : dtype
        The input image's dtype.

    Returns
    -------
    numpy.dtype
        float32 for float32 (which stays as it is: complex64 spectra,
        float32 outputs) and float16; float64 for everything else (float64,
        integers, booleans).

    Examples
    --------
    >>> working_dtype(np.float16), working_dtype(np.uint8), working_dtype(np.float32)
    (dtype('float32'), dtype('float64'), dtype('float32'))
    """
    dt = np.dtype(dtype)
    return np.dtype(np.float32) if dt.kind == "f" and dt.itemsize <= 4 else np.dtype(np.float64)
