"""What the modules below `pushbroom.sensor.Sensor` read of a sensor, as a type.

`pushbroom.sensor` imports `units` and `chain` (lazily), so they cannot import
`Sensor` back; they annotate a sensor argument with `SensorLike`, which every
`Sensor` satisfies.  Depends on the standard library and numpy only.
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np
import numpy.typing as npt

__all__ = ["SensorLike"]


class SensorLike(Protocol):
    """A `pushbroom.sensor.Sensor`, as far as `units` and `chain` read one."""

    @property
    def pitch(self) -> float:
        """``c``, the photosite pitch."""

    @property
    def length_unit(self) -> Any:
        """The `pushbroom.units.LengthUnit` of every length, or None."""

    @property
    def lattice_vectors(self) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
        """``(r1, r2) = (c i, T v)``, eq. (1)."""
