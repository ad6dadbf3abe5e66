"""Checks of scalar arguments at the public boundary, shared by every module.

Each returns the value as a float, or raises ValueError naming the parameter
and the value received. Text and booleans are refused even where ``float()``
would take them: ``"4.0"`` in a sensor file is a quoting mistake, not a length.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = ["finite", "non_negative", "positive"]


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
