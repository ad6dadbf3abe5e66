"""What `pushbroom.scale.simulate_chunked` returns: the results lazily, and `compute` (private).

`ChunkedSimulation` holds the dask arrays of a chunked run with the fields
every result has (`pushbroom.simulation._engine.result.ResultBase`); it
computes into a `SimulationResult`, or is written chunk by chunk into a zarr
group (`ChunkedSimulation.to_zarr`).
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import TYPE_CHECKING, Any

from pushbroom.simulation._engine.fourier import IndexBox
from pushbroom.simulation._engine.result import (
    ResultBase,
    SimulationResult,
    with_shared_fields,
)

if TYPE_CHECKING:
    import os

    import xarray as xr

__all__ = ["ChunkedSimulation", "compute"]


@with_shared_fields
@dataclass(frozen=True)
class ChunkedSimulation(ResultBase):
    """What `simulate_chunked` returns: the results of `pushbroom.simulate`, lazily.

    `charge`, `positions` and `restored` are dask arrays: `charge` chunked by
    blocks of lines, `restored` by blocks of rows.

    Parameters
    ----------
    <ResultBase fields>
    band : pushbroom.simulation._engine.fourier.IndexBox or None
        Guard on: the index box of the spectrum that is kept; None without
        the guard filter (the whole half plane).
    input_shape : tuple of int or None
        ``(H, W[, bands])`` of the input.
    """

    band: IndexBox | None = field(kw_only=True)
    input_shape: tuple[int, ...] | None = None

    def _result(self, **arrays: Any) -> SimulationResult:
        """The in-memory result type with this run's fields, `arrays` in place of its own."""
        shared = {f.name: getattr(self, f.name) for f in fields(ResultBase)}
        return SimulationResult(**{**shared, **arrays})

    def compute(self, *, progress: bool = False, scheduler: str | Any | None = None) -> SimulationResult:
        """Compute everything (the shared spectrum once) into a `SimulationResult`.

        Parameters
        ----------
        progress : bool, default False
            Show progress: dask's `ProgressBar` on a local scheduler, or
            `distributed.progress` when a distributed client is active.
        scheduler : str or distributed.Client, optional
            As for `dask.compute` (default: the active client, else threads).

        Returns
        -------
        pushbroom.simulator.SimulationResult
            numpy arrays; the whole charge and restored image must fit in
            memory (use `to_zarr` otherwise).  ``restored`` is None when
            `restored` is.
        """
        arrays = (self.charge, self.positions) + (() if self.restored is None else (self.restored,))
        charge, positions, *rest = compute(*arrays, progress=progress, scheduler=scheduler)
        return self._result(charge=charge, positions=positions, restored=rest[0] if rest else None)

    def lazy(self) -> SimulationResult:
        """The same results as a `SimulationResult` whose arrays are dask arrays.

        What `pushbroom.simulate` returns for a dask array or a path: the
        in-memory result type, computed when asked (``dask.compute``).

        Returns
        -------
        pushbroom.simulator.SimulationResult
            The same dask arrays and fields.
        """
        return self._result()

    def to_xarray(self, *, crs: object | None = None,
                  transform: tuple[float, ...] | None = None) -> xr.Dataset:
        """The results as a lazy `xarray.Dataset` (`SimulationResult.to_xarray` of `lazy`).

        Parameters
        ----------
        crs, transform : optional
            As for `SimulationResult.to_xarray`: the input's coordinate
            reference system and transform, by default the result's own.

        Returns
        -------
        xarray.Dataset
            dask-backed, as `pushbroom.xarray_io.to_dataset`.
        """
        return self.lazy().to_xarray(crs=crs, transform=transform)

    def to_zarr(self, path: str | os.PathLike[str], *, overwrite: bool = False, progress: bool = False,
                scheduler: str | Any | None = None, consolidated: bool = False) -> Path:
        """Write charge, restored and positions into a zarr group, chunk by chunk.

        The group is written into a temporary folder beside `path` and moved
        into place at the end, so a failed run leaves no partial store. Its
        attributes hold the sensor, lattice, origin, pixel size and modes.
        Without a restored image (``restored=False``) the group has no
        "restored" array (its attribute ``"restored"`` is false).

        Each array names its dims, so that `xarray.open_zarr` opens the
        store as a Dataset: ``charge`` ``("lines", "detectors"[, "band"])``,
        ``restored`` ``("y", "x"[, "band"])``, ``positions`` ``("lines",
        "detectors", "xy")``. `open_chunked` opens each array by its path
        (``path / "charge"``).

        Parameters
        ----------
        path : str or Path
            The group's folder (conventionally ``*.zarr``).
        overwrite : bool, default False
            Replace an existing `path`.
        progress, scheduler
            As for `compute`.
        consolidated : bool, default False
            Consolidate the group's metadata (zarr-python's consolidated
            metadata, in ``zarr.json``): ``xarray.open_zarr(path)`` then
            reads it at once, without asking for ``consolidated=False``.
            Arrays added to the group later are missing from it until
            ``zarr.consolidate_metadata(path)`` runs again.

        Returns
        -------
        Path

        Raises
        ------
        ValueError
            If `path` exists and `overwrite` is False.
        """
        import warnings

        import dask.array as da
        import zarr

        from pushbroom._shared.atomic import OutputTree

        path = Path(path)
        if path.exists() and not overwrite:
            raise ValueError(f"path {str(path)!r} exists; pass overwrite=True to replace it")
        with OutputTree(path, overwrite=overwrite) as out:
            group = zarr.open_group(str(out.tmp), mode="w")
            group.attrs.update(self.metadata())
            v2 = group.metadata.zarr_format == 2
            targets, sources = [], []
            for name, dims in (("charge", ("lines", "detectors")), ("restored", ("y", "x")),
                               ("positions", ("lines", "detectors", "xy"))):
                arr = getattr(self, name)
                if arr is None:
                    continue
                dims = dims + ("band",) * (arr.ndim - len(dims))
                chunks = tuple(c[0] for c in arr.chunks)
                # the dims name each array for xarray: zarr v3 metadata, or v2's _ARRAY_DIMENSIONS
                z = group.create_array(name, shape=arr.shape, dtype=arr.dtype, chunks=chunks,
                                       **({"attributes": {"_ARRAY_DIMENSIONS": list(dims)}} if v2
                                          else {"dimension_names": dims}))
                targets.append(z)
                sources.append(arr)
            stored = da.store(sources, targets, lock=False, compute=False)
            compute(stored, progress=progress, scheduler=scheduler)
            if consolidated:   # zarr-python keeps it in zarr.json of v3 stores, beyond the specification
                with warnings.catch_warnings():
                    warnings.filterwarnings("ignore", message="Consolidated metadata is currently not part",
                                            category=UserWarning)
                    zarr.consolidate_metadata(str(out.tmp))
            out.commit()
        return path

    def metadata(self) -> dict[str, Any]:
        """The run's parameters as plain JSON-able values.

        Returns
        -------
        dict
            The sensor (`Sensor.to_dict`), pixel size, guard, boundary, block,
            lattice vectors, period, input shape, the sensor's length unit, the
            values' unit (``value_units``), the band names, the count of nodata
            input pixels and, where the input declares nodata, ``"nodata":
            "NaN"`` (the value of the outputs it reaches), and the package
            version: the attributes of the group `to_zarr` writes.
        """
        from pushbroom import __version__

        r1, r2 = self.lattice_vectors
        return {
            "pushbroom_version": __version__,
            "sensor": self.sensor.to_dict(),
            "pixel_size": self.pixel_size,
            "guard": self.guard,
            "boundary": self.boundary,
            "origin": [float(v) for v in self.origin],
            "lines": self.lines,
            "detectors": self.detectors,
            "lattice_vectors": [[float(v) for v in r1], [float(v) for v in r2]],
            "period_shape": list(self.period_shape),
            "input_shape": list(self.input_shape if self.input_shape is not None else self.restored.shape),
            "restored": self.restored is not None,
            "units": "lengths in the sensor's unit; pixel (row, col) centred at (col p, row p)",
            "length_unit": self.length_unit,
            "value_units": self.units,
            "band_names": None if self.band_names is None else list(self.band_names),
            "nodata_pixels": int(self.nodata_pixels),
            # the input's nodata (masked pixels, or a declared value): the charge and restored samples it reaches
            "nodata": None if self.charge_mask is None else "NaN",
            "method": "guard on: exact band of the frame's DFT" if self.guard
            else "guard off: exact, the in-memory stages with transposes (docs/scale.md)",
        }


def compute(*arrays: Any, progress: bool = False, scheduler: str | Any | None = None) -> tuple[Any, ...]:
    """`dask.compute` with an optional progress display.

    Parameters
    ----------
    *arrays : dask collections
        Computed together, so shared parts of their graphs (the guard band's
        spectrum) are computed once.
    progress : bool, default False
        On a `dask.distributed` client (passed as `scheduler`, or active) the
        progress is `distributed.progress`; otherwise dask's `ProgressBar`;
        both on stderr, so that stdout holds results only.
    scheduler : str or distributed.Client, optional
        As for `dask.compute`.

    Returns
    -------
    tuple
        The computed values, one per argument.

    Examples
    --------
    >>> import dask.array as da
    >>> compute(da.ones(3, chunks=1).sum())
    (np.float64(3.0),)
    """
    import dask

    client = None
    try:
        from distributed import Client, default_client

        if isinstance(scheduler, Client):
            client = scheduler
        elif scheduler is None:
            client = default_client()
    except (ImportError, ValueError):
        client = None
    if client is not None:
        futures = client.compute(list(arrays))
        if progress:  # its text bar writes to sys.stdout: keep stdout for results
            import contextlib
            import sys

            from distributed import progress as dprogress

            with contextlib.redirect_stdout(sys.stderr):
                dprogress(futures)
        return tuple(client.gather(futures))
    if progress:
        import sys

        from dask.diagnostics import ProgressBar

        with ProgressBar(out=sys.stderr):
            return dask.compute(*arrays, scheduler=scheduler)
    return dask.compute(*arrays, scheduler=scheduler)
