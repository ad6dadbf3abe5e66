"""What a simulation returns: the fields every result has, and the in-memory result type.

`ResultBase` holds what both engines record of a run (the charge of eqs.
(4)-(6) at the lattice ``r_mn = r0 + m r1 + n r2`` of eq. (1), the restored
image of eq. (14), the sensor, the block, the georeference and the `Plan`
executed), documented once here; `SimulationResult` (`pushbroom.simulate`)
and `pushbroom.scale.ChunkedSimulation` (`pushbroom.simulate_chunked`) add
their own fields.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, TypeVar

import numpy as np
import numpy.typing as npt

from pushbroom.sensor import Sensor

if TYPE_CHECKING:
    import dask.array as da
    import xarray as xr

    from pushbroom.simulation._engine.plan import Plan

__all__ = ["ResultBase", "SimulationResult", "with_shared_fields", "shared_fields"]

#: The Parameters section of `ResultBase`'s fields, indented as a class docstring's body.
_SHARED_FIELDS = """\
    charge : (lines, detectors[, bands]) ndarray or dask array
        ``q(r_mn)``, eqs. (4)-(6): the sample of photosite ``m`` in line ``n``,
        in the input's units of radiance (a flat field L gives L).  Out of
        core a dask array, chunked by blocks of lines.
    positions : (lines, detectors, 2) ndarray or dask array of float64
        ``(x, y)`` of each ``r_mn``, length unit (the unit of `pixel_size`).
    restored : (H, W[, bands]) ndarray or dask array, or None
        The augmented system's output on the input grid: with the guard
        filter eq. (14), ``G H F`` transformed back; without it the aliased
        image (components at their folded frequencies, phases referred to
        the lattice origin).  None when simulated with ``restored=False``
        (charge and positions only), or with moved lines (``line_offsets``,
        ``line_smear``: the samples are then not a lattice).
    sensor : Sensor
        The sensor simulated (the first band's, with one sensor per band).
    pixel_size : float
        ``p``: length unit per input pixel.
    guard : bool
        Whether the guard filter of eq. (13) was applied before sampling.
    boundary : str
        ``"reflect"`` or ``"periodic"``.
    origin : (2,) ndarray of float64
        ``r0``, the position of ``r_00``.
    lines, detectors : int
        The block's size.
    lattice_vectors : (2, 2) ndarray of float64
        Rows ``r1`` and ``r2`` (eq. (1)), length unit.
    period_shape : (int, int)
        The period of the scene in pixels: ``(H, W)`` periodic, ``(2H, 2W)`` reflect.
    crs : str or None
        The input's coordinate reference system (WKT), when the scene was
        georeferenced (a GeoTIFF, an `xarray.DataArray` with a CRS); else None.
    transform : tuple of 6 floats or None
        The input's transform ``(a, b, c, d, e, f)`` (GDAL corner
        convention, `pushbroom.geo`), when the scene had one; else None.
    units : str or None
        The radiometric unit of the input's values, which charge and restored
        keep (``"DN"``, ``"reflectance"``, a file's unit tag); None when unknown.
    length_unit : str or None
        The sensor's length unit (``"m"``, ``"um"``, ``"px"``), None when the
        sensor does not say (`pushbroom.units`).
    band_names : tuple of str or None
        The input's band names (a raster's band descriptions), one per band.
    charge_mask : (lines, detectors) ndarray of bool or None
        True where a sample's footprint reaches a nodata pixel of the input
        (`pushbroom.scene`); those samples of `charge` are NaN. None when the
        input had no nodata; all False when it declared a nodata value that
        no pixel holds (its outputs still declare nodata).
    restored_mask : (H, W) ndarray of bool or None
        The same for the restored image.
    nodata_pixels : int
        Input pixels that were nodata (filled for the transform, docs/real-data.md).
    plan : Plan or None
        The plan the run executed (`pushbroom.simulator.make_plan`): its
        ``route``, ``charge``, memory estimate and cost, ``plan.describe()``
        in one line.  None for a result made by hand.
"""

_MARK = "    <ResultBase fields>\n"

_T = TypeVar("_T")


def shared_fields() -> str:
    """The numpydoc entries of `ResultBase`'s fields (a class docstring's indentation)."""
    return _SHARED_FIELDS


def with_shared_fields(cls: type[_T]) -> type[_T]:
    """`cls` with the line ``<ResultBase fields>`` of its docstring replaced by `shared_fields`."""
    if cls.__doc__ is None or _MARK not in cls.__doc__:
        raise AssertionError(f"{cls.__name__}'s docstring must hold the line {_MARK.strip()!r}")
    cls.__doc__ = cls.__doc__.replace(_MARK, _SHARED_FIELDS)
    return cls


@with_shared_fields
@dataclass(frozen=True)
class ResultBase:
    """What every simulation records: the samples, the restored image, the run's geometry and plan.

    Parameters
    ----------
    <ResultBase fields>
    """

    charge: npt.NDArray[Any] | da.Array       # numpy in memory, dask out of core (`pushbroom.simulate_chunked`)
    positions: npt.NDArray[np.float64] | da.Array
    restored: npt.NDArray[Any] | da.Array | None
    sensor: Sensor
    pixel_size: float
    guard: bool
    boundary: str
    origin: npt.NDArray[np.float64]
    lines: int
    detectors: int
    lattice_vectors: npt.NDArray[np.float64]
    period_shape: tuple[int, int]
    crs: str | None = None
    transform: tuple[float, ...] | None = None
    units: str | None = None
    length_unit: str | None = None
    band_names: tuple[str, ...] | None = None
    charge_mask: npt.NDArray[np.bool_] | None = None
    restored_mask: npt.NDArray[np.bool_] | None = None
    nodata_pixels: int = 0
    plan: Plan | None = field(default=None, compare=False, repr=False)


@with_shared_fields
@dataclass(frozen=True)
class SimulationResult(ResultBase):
    """What `simulate` returns.

    Parameters
    ----------
    <ResultBase fields>
    guard_cell : str
        The cell of the guard and recovery filters, ``"parallelogram"`` or
        ``"voronoi"`` (docs/theory.md sec. 9).
    band_sensors : tuple of Sensor or None
        With one sensor per band (`pushbroom.bands`): each band's sensor
        (`sensor` is then the first); None otherwise.
    band_offsets : (bands, 2) ndarray or None
        The bands' registration offsets ``delta_k``: band k's sample
        ``(n, m)`` sits at ``positions[n, m] + delta_k``; None when none were
        given (every band at `positions`).
    line_offsets, line_smear : ndarray or None
        The lines' moves, ``(lines, 2)``, and smears, ``(lines, 2)`` or a
        path of K chords per integration ``(lines, K, 2)``, given to
        `simulate` (jitter), length unit.

    Notes
    -----
    A sensor of K > 1 arrays (``Sensor.arrays``) gives ``charge`` of shape
    ``(K, lines, detectors[, bands])`` and ``positions`` ``(K, lines,
    detectors, 2)``; array ``k``'s samples are at ``origin + d_k + m r1 + n r2``.
    """

    guard_cell: str = "parallelogram"
    band_sensors: tuple[Sensor, ...] | None = None
    band_offsets: npt.NDArray[np.float64] | None = None
    line_offsets: npt.NDArray[np.float64] | None = None
    line_smear: npt.NDArray[np.float64] | None = None

    def to_xarray(self, *, crs: object | None = None,
                  transform: tuple[float, ...] | None = None) -> xr.Dataset:
        """The result as an `xarray.Dataset`: charge, restored image, sensor and lattice (extra ``xarray``).

        Parameters
        ----------
        crs : str or object with ``to_wkt()``, optional
            The input's coordinate reference system; default the result's own.
        transform : 6 numbers, optional
            The input's transform ``(a, b, c, d, e, f)``, GDAL corner
            convention (e.g. from `pushbroom.geo.read_geotiff`); default the
            result's own.

        Returns
        -------
        xarray.Dataset
            As `pushbroom.xarray_io.to_dataset`.
        """
        from pushbroom.io.xarray_io import to_dataset

        return to_dataset(self, crs=crs, transform=transform)
