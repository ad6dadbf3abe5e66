"""xarray in and out (optional extra ``xarray``): labelled results, labelled input.

`to_dataset` (`SimulationResult.to_xarray`) turns a simulation into an
`xarray.Dataset`:

- ``charge`` with dims ``("lines", "detectors"[, "band"])``, the 1-D
  index coordinates ``lines`` (``n``) and ``detectors`` (``m``) and the 2-D
  auxiliary coordinates ``sample_x``, ``sample_y`` of every sample ``r_mn``
  (named by its ``coordinates`` attribute);
- ``restored`` (when there is one) on the input grid, dims
  ``("y", "x"[, "band"])`` with 1-D coordinates ``x``, ``y`` of the pixel
  centres;
- ``charge_nodata``, ``restored_nodata`` when the result has nodata masks:
  CF flag variables (uint8, ``flag_values`` 0 and 1, ``flag_meanings``
  ``"valid nodata"``) named by the data variable's ``ancillary_variables``;
- the sensor, the lattice and the run's modes as attributes (numbers,
  strings and lists of numbers only, so that netCDF and zarr store them).

Both share one frame: the input's world coordinates when it was
georeferenced (a transform, with or without a CRS), otherwise the image
coordinates of `pushbroom.simulate` (pixel ``(row, col)`` at
``x = col p, y = row p``, the sensor's length unit; docs/theory.md sec. 6).
The attributes follow CF-1.8: the coordinates carry ``units`` (the CRS's
linear unit, ``degrees_east`` and ``degrees_north`` for a geographic CRS,
the sensor's length unit in image coordinates; none when the unit is not
known), ``standard_name`` (``projection_x_coordinate`` or ``longitude``,
and the same for y) when there is a CRS, and ``axis`` on ``x`` and ``y``;
``charge`` and ``restored`` carry the result's radiometric ``units``. A CRS
is written the CF way, as the scalar coordinate ``spatial_ref`` holding
``crs_wkt``, ``spatial_ref`` (the same WKT) and ``GeoTransform`` (GDAL
order), named by each variable's ``grid_mapping`` attribute: rioxarray and
GDAL read it without further help.

`read_dataarray` takes an `xarray.DataArray` apart for `pushbroom.simulate`:
the values (numpy or dask, ``(y, x[, band])``), the pixel size from the
coordinates' spacing, the transform they imply (docs/theory.md sec. 6
conventions, as in `pushbroom.geo`) and the CRS, if any.

xarray is imported inside the functions only.
"""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from pushbroom._shared.checks import positive
from pushbroom._shared.extras import install_command

if TYPE_CHECKING:
    import xarray as xr
    from affine import Affine

__all__ = ["to_dataset", "read_dataarray", "is_dataarray", "DataArrayInput", "SAMPLE_DIMS", "GRID_DIMS"]

#: Dims of the charge and of the restored image (a band axis adds "band").
SAMPLE_DIMS = ("lines", "detectors")
GRID_DIMS = ("y", "x")
BAND_DIM = "band"

#: Name of the CF grid-mapping coordinate that holds the CRS (rioxarray's default).
GRID_MAPPING = "spatial_ref"

#: Coordinates are regular when every step is within this fraction of the
#: mean step (plus 4 ulps of the largest coordinate, for float32 storage).
_REGULAR_RTOL = 1e-6

#: x and y spacings within this fraction of each other make a square pixel.
_SQUARE_RTOL = 1e-9

#: CF (UDUNITS) spellings of the linear units as pyproj names a CRS's axes.
_CF_LENGTH_UNITS = {"metre": "m", "meter": "m", "kilometre": "km", "kilometer": "km",
                    "US survey foot": "US_survey_foot", "foot": "ft"}

#: CF flag values and meanings of the nodata flags (``charge_nodata``, ``restored_nodata``).
_NODATA_FLAG_VALUES = (0, 1)
_NODATA_FLAG_MEANINGS = "valid nodata"


def _xarray():
    try:
        import xarray
    except ImportError:  # pragma: no cover - depends on the environment
        raise ValueError(f"xarray support needs xarray: install the 'xarray' extra ({install_command('xarray')})") \
            from None
    return xarray


def is_dataarray(obj: object) -> bool:
    """True if `obj` is an `xarray.DataArray` (xarray is not imported to find out).

    Parameters
    ----------
    obj : object
        Anything.

    Returns
    -------
    bool
    """
    xr = sys.modules.get("xarray")
    return xr is not None and isinstance(obj, xr.DataArray)


# ---------------------------------------------------------------------------- transforms
def _check_transform(transform):
    """Six finite numbers ``(a, b, c, d, e, f)`` (affine order, GDAL corner convention)."""
    try:
        t = tuple(float(v) for v in tuple(transform)[:6])
    except (TypeError, ValueError):
        raise ValueError(f"transform must be 6 numbers (a, b, c, d, e, f), got {transform!r}") from None
    if len(t) != 6 or not all(math.isfinite(v) for v in t):
        raise ValueError(f"transform must be 6 finite numbers (a, b, c, d, e, f), got {transform!r}")
    return t


def _world(t, x, y, p):
    """``A (x / p + 1/2, y / p + 1/2)``: image coordinates to the world (`pushbroom.geo`)."""
    u = x / p + 0.5
    v = y / p + 0.5
    return t[0] * u + t[1] * v + t[2], t[3] * u + t[4] * v + t[5]


def _gdal_order(t) -> str:
    """GDAL's GeoTransform string ``c a b f d e``."""
    a, b, c, d, e, f = t
    return " ".join(repr(v) for v in (c, a, b, f, d, e))


# ---------------------------------------------------------------------------- attributes
def _netcdf_value(value):
    """`value` as a netCDF attribute (str, int, float or a list of numbers), or None to leave it out."""
    if value is None:
        return None
    if isinstance(value, (bool, np.bool_)):
        return int(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value)
    if isinstance(value, str):
        return value
    arr = np.asarray(value)
    if arr.dtype.kind in "biuf" and arr.ndim == 1 and arr.size:
        return [float(v) for v in arr] if arr.dtype.kind == "f" else [int(v) for v in arr]
    return json.dumps(value, default=str)


def _attributes(result, crs, transform) -> dict:
    from pushbroom import __version__

    s = result.sensor
    r1, r2 = np.asarray(result.lattice_vectors, dtype=float)
    w1, w2 = s.reciprocal_vectors
    attrs = {
        "title": "pushbroom simulation: charge at the sampling lattice and the restored image",
        "Conventions": "CF-1.8",
        "pushbroom_version": __version__,
        "pixel_size": float(result.pixel_size),
        "guard": int(bool(result.guard)),
        "boundary": str(result.boundary),
        "origin": [float(v) for v in np.asarray(result.origin, dtype=float)],
        "lattice_vector_r1": [float(v) for v in r1],
        "lattice_vector_r2": [float(v) for v in r2],
        "reciprocal_vector_w1": [float(v) for v in w1],
        "reciprocal_vector_w2": [float(v) for v in w2],
        "cell_area": float(s.cell_area),
        "lines": int(result.lines),
        "detectors": int(result.detectors),
        "period_shape": [int(v) for v in result.period_shape],
        "sensor": json.dumps(s.to_dict(), default=str),
        "frame": "world: the input's georeferencing" if transform is not None else
                 "image: pixel (row, col) centred at x = col * pixel_size, y = row * pixel_size",
        "units": "lengths in the sensor's length unit (the unit of pixel_size); angles in degrees; "
                 "reciprocal vectors in cycles per length unit; guard is 1 (on) or 0 (off)",
    }
    length_unit = getattr(result, "length_unit", None)
    if length_unit is not None:
        attrs["length_unit"] = str(getattr(length_unit, "symbol", length_unit))
    for name, value in s.to_dict().items():
        v = _netcdf_value(value)
        if v is not None:
            attrs[f"sensor_{name}"] = v
    if transform is not None:
        from pushbroom.io.geo import charge_transform

        attrs["transform"] = list(transform)
        pos = np.array([[result.origin, result.origin + r1], [result.origin + r2, result.origin + r1 + r2]])
        attrs["charge_transform"] = list(charge_transform(pos, input_transform=transform,
                                                          pixel_size=result.pixel_size))[:6]
        attrs["transform_convention"] = (
            "affine (a, b, c, d, e, f), GDAL corner convention: world = (a u + b v + c, d u + e v + f) for raster "
            "column u and row v; charge_transform puts the centre (m + 1/2, n + 1/2) of charge cell "
            "(line n, detector m) at r_mn")
    if crs is not None:
        attrs["crs"] = crs
    return attrs


def _grid_mapping(crs, transform) -> dict:
    attrs = {"crs_wkt": crs, "spatial_ref": crs}
    try:
        from pyproj import CRS

        cf = CRS.from_user_input(crs).to_cf()
    except Exception:  # pyproj missing, or a CRS it cannot express in CF: the WKT is enough
        cf = {}
    for k, v in cf.items():
        v = _netcdf_value(v)
        if v is not None and k not in attrs:
            attrs[k] = v
    if transform is not None:
        attrs["GeoTransform"] = _gdal_order(transform)
    return attrs


def _crs_axes(crs):
    """Kind and axis unit of a CRS: (``"projected"``, ``"geographic"`` or ``"other"``, unit name).

    ``(None, None)`` when pyproj is missing or cannot read `crs`.
    """
    try:
        from pyproj import CRS

        c = CRS.from_user_input(crs)
        kind = "projected" if c.is_projected else "geographic" if c.is_geographic else "other"
        unit = c.axis_info[0].unit_name if c.axis_info else None
    except Exception:  # pyproj missing, or a CRS it cannot read: nothing is known of the axes
        return None, None
    return kind, unit


def _coordinate_attrs(crs, transform, length_unit):
    """CF attributes of the x and y coordinates, and the words naming their frame.

    Returns
    -------
    x, y : dict
        ``standard_name`` and ``units`` where they are known (no ``axis``:
        the 1-D ``x``, ``y`` add it, the 2-D ``sample_x``, ``sample_y`` do
        not).
    frame : str
        The end of each coordinate's ``long_name``: the frame, and the unit
        when there is no ``units`` to say it.
    """
    if transform is None:   # image coordinates, the sensor's length unit (docs/theory.md sec. 6)
        unit = None if length_unit is None else str(getattr(length_unit, "symbol", length_unit))
        if unit is None:
            return {}, {}, "image coordinates, in the sensor's length unit"
        if unit == "px":   # input pixels: no UDUNITS unit
            return {}, {}, "image coordinates, in input pixels"
        return {"units": unit}, {"units": unit}, "image coordinates"
    if crs is None:
        return {}, {}, "the input's georeferencing (its CRS, hence its unit, is not known)"
    kind, unit = _crs_axes(crs)
    if kind == "geographic":
        x, y = {"standard_name": "longitude"}, {"standard_name": "latitude"}
        if unit == "degree":
            x["units"], y["units"] = "degrees_east", "degrees_north"
    else:
        x, y = ({"standard_name": "projection_x_coordinate"}, {"standard_name": "projection_y_coordinate"}) \
            if kind == "projected" else ({}, {})
        cf = _CF_LENGTH_UNITS.get(unit)
        if cf is not None:
            x["units"] = y["units"] = cf
    if "units" in x:
        return x, y, "the input's CRS"
    return x, y, f"the input's CRS, in {unit}" if unit else "the input's CRS, in its units"


def _flag_nodata(xr, data_vars: dict, of: str, mask, *, dims, shape, attrs) -> None:
    """Add the CF flag variable ``{of}_nodata`` (uint8, 1 = nodata) of the mask ``{of}_mask`` of
    ``data_vars[of]``, and point that variable at it (`_mark_nodata`); no mask (None), no flag.

    A lazy (dask) mask is not computed to count its nodata samples.
    """
    if mask is None:
        return
    lazy = hasattr(mask, "dask")
    if not lazy:
        mask = np.asarray(mask, dtype=bool)
    if tuple(mask.shape) != tuple(shape):
        raise ValueError(f"{of}_mask must have the shape {tuple(shape)} of {of}, got {tuple(mask.shape)}")
    data_vars[f"{of}_nodata"] = xr.Variable(dims, mask.astype(np.uint8), {
        "long_name": f"nodata flag of {of}: 1 where {of} is nodata (NaN)",
        "flag_values": np.array(_NODATA_FLAG_VALUES, dtype=np.uint8),
        "flag_meanings": _NODATA_FLAG_MEANINGS, **attrs}, encoding={"_FillValue": None})
    _mark_nodata(data_vars[of], f"{of}_nodata", None if lazy else int(mask.sum()))


# ---------------------------------------------------------------------------- out
def to_dataset(result: Any, *, crs: object | None = None,
               transform: Affine | Sequence[float] | None = None) -> xr.Dataset:
    """The result as an `xarray.Dataset` (`SimulationResult.to_xarray`).

    Parameters
    ----------
    result : SimulationResult
        numpy or dask arrays (a dask-backed result stays lazy).
    crs : str or object with ``to_wkt()``, optional
        Coordinate reference system of the input; default the result's own
        (set when `pushbroom.simulate` was given a georeferenced DataArray).
    transform : affine.Affine or 6 numbers, optional
        The input's transform ``(a, b, c, d, e, f)``, GDAL corner convention
        (as `pushbroom.geo.GeoImage.transform`); default the result's own.
        It must not rotate or shear the grid (1-D coordinates cannot).

    Returns
    -------
    xarray.Dataset
        ``charge`` (dims ``lines, detectors[, band]``; index coordinates
        ``lines``, ``detectors``; 2-D coordinates ``sample_x``,
        ``sample_y``), ``restored`` if the result has it (dims ``y, x[,
        band]``; 1-D coordinates ``y``, ``x``), the flag variables
        ``charge_nodata`` and ``restored_nodata`` when the result has
        ``charge_mask`` and ``restored_mask``, the CF grid mapping
        ``spatial_ref`` when there is a CRS, and the attributes listed in the
        module docstring.

    Raises
    ------
    ValueError
        If xarray is missing, `transform` is not 6 finite numbers or
        rotates the grid, or a nodata mask does not have the shape of its
        array's first two axes.

    Notes
    -----
    The coordinates are the sample positions ``r_mn = r0 + m r1 + n r2``
    (eq. (1), docs/theory.md sec. 1) and the pixel centres, in the input's
    world coordinates when it was georeferenced, ``world = A (x / p + 1/2,
    y / p + 1/2)`` (`pushbroom.geo`), otherwise in image coordinates
    (docs/theory.md sec. 6).

    CF-1.8 attributes: ``x``, ``y``, ``sample_x``, ``sample_y`` carry
    ``units`` (the CRS's linear unit in CF spelling, e.g. ``"m"``,
    ``"US_survey_foot"``; ``degrees_east``, ``degrees_north`` for a
    geographic CRS; in image coordinates the result's ``length_unit``;
    left out when the unit is not known, the ``long_name`` then says which
    it is) and, with a CRS, ``standard_name`` (``projection_x_coordinate``,
    ``projection_y_coordinate``, or ``longitude``, ``latitude``); ``x`` and
    ``y`` carry ``axis``. ``charge`` and ``restored`` carry the result's
    ``units`` (radiometric) when it has one, ``grid_mapping`` with a CRS,
    and ``charge`` names ``sample_y sample_x`` in ``coordinates``.

    With a nodata mask (True = nodata) the data keep their NaN, declared by
    no ``_FillValue``: the data variable's ``ancillary_variables`` names a
    uint8 flag variable (1 = nodata) and, for a numpy mask, its
    ``nodata_samples`` counts the nodata samples (a dask mask is not
    computed to count them).

    Examples
    --------
    >>> from pushbroom import Sensor, simulate
    >>> r = simulate(np.full((32, 32), 2.0), Sensor(4.0, 4.0, 4.0, 1.0, 4.0, 4.0))
    >>> ds = to_dataset(r)
    >>> ds["charge"].dims, ds["restored"].dims, float(ds["sample_x"][0, 1] - ds["sample_x"][0, 0])
    (('lines', 'detectors'), ('y', 'x'), 4.0)
    """
    xr = _xarray()
    crs = getattr(result, "crs", None) if crs is None else crs
    transform = getattr(result, "transform", None) if transform is None else transform
    if crs is not None and not isinstance(crs, str):
        crs = crs.to_wkt() if hasattr(crs, "to_wkt") else str(crs)
    if transform is not None:
        transform = _check_transform(transform)
        if transform[1] != 0.0 or transform[3] != 0.0:
            raise ValueError(f"transform must not rotate or shear the grid (b = d = 0) for 1-D x and y "
                             f"coordinates, got {transform!r}")
    p = float(result.pixel_size)
    pos = result.positions
    sx, sy = pos[..., 0], pos[..., 1]
    if transform is not None:
        sx, sy = _world(transform, sx, sy, p)
    charge = result.charge
    cdims = SAMPLE_DIMS + ((BAND_DIM,) if charge.ndim == 3 else ())
    x_cf, y_cf, frame = _coordinate_attrs(crs, transform, getattr(result, "length_unit", None))
    lines, detectors = charge.shape[:2]
    coords = {
        "lines": ("lines", np.arange(lines), {"long_name": "line index n of r_mn = r0 + m r1 + n r2"}),
        "detectors": ("detectors", np.arange(detectors),
                      {"long_name": "photosite index m of r_mn = r0 + m r1 + n r2"}),
        "sample_x": (SAMPLE_DIMS, sx, {**x_cf, "long_name": f"x of sample r_mn, {frame}"}),
        "sample_y": (SAMPLE_DIMS, sy, {**y_cf, "long_name": f"y of sample r_mn, {frame}"}),
    }
    units = getattr(result, "units", None)
    radiometric = {} if units is None else {"units": str(units)}
    mapping = {"grid_mapping": GRID_MAPPING} if crs is not None else {}
    on_samples = {"coordinates": "sample_y sample_x", **mapping}
    data_vars = {"charge": xr.Variable(cdims, charge, {
        "long_name": "charge q(r_mn), eqs. (4)-(6): line n, photosite m"
                     + ("" if units is not None else ", in the input's radiance units"),
        **radiometric, **on_samples})}
    _flag_nodata(xr, data_vars, "charge", getattr(result, "charge_mask", None), dims=SAMPLE_DIMS,
                 shape=(lines, detectors), attrs=on_samples)
    restored = result.restored
    if restored is not None:
        H, W = restored.shape[:2]
        x, y = np.arange(W) * p, np.arange(H) * p
        if transform is not None:
            x = _world(transform, x, 0.0, p)[0]
            y = _world(transform, 0.0, y, p)[1]
        coords["x"] = ("x", x, {**x_cf, "axis": "X", "long_name": f"x of the pixel centre, {frame}"})
        coords["y"] = ("y", y, {**y_cf, "axis": "Y", "long_name": f"y of the pixel centre, {frame}"})
        rdims = GRID_DIMS + ((BAND_DIM,) if restored.ndim == 3 else ())
        data_vars["restored"] = xr.Variable(rdims, restored, {
            "long_name": "restored image on the input grid (eq. (14) with the guard filter, the aliased "
                         "image without it)", **radiometric, **mapping})
        _flag_nodata(xr, data_vars, "restored", getattr(result, "restored_mask", None), dims=GRID_DIMS,
                     shape=(H, W), attrs=mapping)
    if crs is not None:
        coords[GRID_MAPPING] = ((), np.int32(0), _grid_mapping(crs, transform))
    return xr.Dataset(data_vars=data_vars, coords=coords, attrs=_attributes(result, crs, transform))


def _mark_nodata(var, flag_name, count):
    """Point `var` at its nodata flag; its NaN stay as they are, with no ``_FillValue`` declared."""
    var.attrs["ancillary_variables"] = flag_name
    if count is not None:
        var.attrs["nodata_samples"] = count
    var.encoding["_FillValue"] = None


# ---------------------------------------------------------------------------- in
@dataclass(frozen=True)
class DataArrayInput:
    """What `read_dataarray` finds in a DataArray.

    Parameters
    ----------
    data : (H, W[, bands]) ndarray or dask array
        The values, spatial dims first (band last).
    pixel_size : float or None
        The coordinates' spacing (None when the spatial dims have no coordinates).
    transform : tuple of 6 floats or None
        ``(a, b, c, d, e, f)``, GDAL corner convention.
    crs : str or None
        WKT.
    """

    data: object
    pixel_size: float | None
    transform: tuple | None
    crs: str | None


def _spatial_dims(arr):
    dims = tuple(arr.dims)
    if "y" in dims and "x" in dims:
        spatial = ("y", "x")
    elif len(dims) == 2:
        spatial = dims
    else:
        raise ValueError(f"DataArray must have dims 'y' and 'x' (and at most one band dim), got dims {dims}")
    rest = tuple(d for d in dims if d not in spatial)
    if len(rest) > 1:
        raise ValueError(f"DataArray must have dims 'y' and 'x' and at most one band dim, got dims {dims}")
    return spatial, rest


def _step(name, values) -> float:
    v = np.asarray(values)
    if v.dtype.kind not in "iuf":
        raise ValueError(f"DataArray coordinate {name!r} must be numeric, got dtype {v.dtype}")
    v = v.astype(np.float64)
    if v.size < 2 or not np.all(np.isfinite(v)):
        raise ValueError(f"DataArray coordinate {name!r} must hold at least 2 finite values, got {v.size}")
    steps = np.diff(v)
    step = (v[-1] - v[0]) / (v.size - 1)
    eps = np.finfo(np.asarray(values).dtype if np.asarray(values).dtype.kind == "f" else np.float64).eps
    slack = _REGULAR_RTOL * abs(step) + 4 * eps * float(np.max(np.abs(v)))
    if step == 0 or float(np.max(np.abs(steps - step))) > slack:
        raise ValueError(
            f"DataArray coordinate {name!r} must be regular (equal steps), got steps from "
            f"{float(steps.min()):.6g} to {float(steps.max()):.6g}; resample to a regular grid first")
    return float(step)


def _crs_of(arr):
    if "rioxarray" in sys.modules:   # its accessor knows every way a CRS is stored
        try:
            crs = arr.rio.crs
        except Exception:  # a malformed CRS: fall back to the attributes below
            crs = None
        if crs is not None:
            return crs.to_wkt()
    name = arr.encoding.get("grid_mapping", arr.attrs.get("grid_mapping", GRID_MAPPING))
    if name in arr.coords:
        attrs = arr.coords[name].attrs
        for key in ("crs_wkt", "spatial_ref"):
            if isinstance(attrs.get(key), str):
                return attrs[key]
    crs = arr.attrs.get("crs")
    return crs if isinstance(crs, str) else None


def _rotation_of(arr):
    """The rotation terms ``(b, d)`` of a GDAL GeoTransform stored with the array, else None."""
    name = arr.encoding.get("grid_mapping", arr.attrs.get("grid_mapping", GRID_MAPPING))
    gt = arr.coords[name].attrs.get("GeoTransform") if name in arr.coords else None
    if gt is None:
        return None
    try:
        c, a, b, f, d, e = (float(v) for v in str(gt).split())
    except ValueError:
        return None
    return b, d


def read_dataarray(arr: xr.DataArray, *, pixel_size: float | None = None) -> DataArrayInput:
    """Values, pixel size, transform and CRS of a DataArray, for `pushbroom.simulate`.

    Parameters
    ----------
    arr : xarray.DataArray
        Dims ``("y", "x")`` plus at most one band dim in any order (or any
        two dims, taken as rows and columns); numpy- or dask-backed.
    pixel_size : float, optional
        Needed when the spatial dims have no coordinates (default then 1);
        with coordinates it must agree with their spacing.

    Returns
    -------
    DataArrayInput

    Raises
    ------
    ValueError
        If the dims are not as above; if the coordinates are 2-D (rotated or
        curvilinear), irregular, given on one axis only, or not square
        (``|dx| != |dy|``); if a stored GeoTransform rotates the grid; if
        `pixel_size` disagrees with the coordinates.

    Notes
    -----
    Pixel ``(row, col)`` of the array is at the coordinates ``(x[col],
    y[row])``, its centre; the transform is ``(dx, 0, x0 - dx/2, 0, dy,
    y0 - dy/2)`` (GDAL corner convention) and the pixel size ``|dx|``.

    Examples
    --------
    >>> import xarray as xr
    >>> a = xr.DataArray(np.zeros((3, 4)), dims=("y", "x"),
    ...                  coords={"y": [95.0, 85.0, 75.0], "x": [505.0, 515.0, 525.0, 535.0]})
    >>> got = read_dataarray(a)
    >>> got.pixel_size, got.transform
    (10.0, (10.0, 0.0, 500.0, 0.0, -10.0, 100.0))
    """
    (ydim, xdim), rest = _spatial_dims(arr)
    for name, c in arr.coords.items():
        if c.ndim >= 2 and ydim in c.dims and xdim in c.dims:
            raise ValueError(
                f"DataArray coordinate {name!r} is 2-D over ({ydim!r}, {xdim!r}): rotated or curvilinear grids "
                "are not supported; give 1-D x and y coordinates of a regular, axis-aligned grid")
    rot = _rotation_of(arr)
    if rot is not None and (rot[0] != 0.0 or rot[1] != 0.0):
        raise ValueError(f"DataArray's GeoTransform rotates the grid (terms b, d = {rot[0]!r}, {rot[1]!r}); "
                         "only axis-aligned grids are supported")
    has = [d in arr.coords for d in (ydim, xdim)]
    data = arr.transpose(ydim, xdim, *rest).data
    if not any(has):
        p = 1.0 if pixel_size is None else positive("pixel_size", pixel_size)
        # no coordinates: no georeferencing (a CRS without a transform places nothing)
        return DataArrayInput(data, None if pixel_size is None else p, None, None)
    if not all(has):
        missing = [d for d, h in zip((ydim, xdim), has) if not h]
        raise ValueError(f"DataArray has coordinates on one spatial dim only (none on {missing[0]!r}); "
                         "give both x and y coordinates or neither")
    dx = _step(xdim, arr.coords[xdim].values)
    dy = _step(ydim, arr.coords[ydim].values)
    if abs(abs(dx) - abs(dy)) > _SQUARE_RTOL * max(abs(dx), abs(dy)):
        raise ValueError(f"DataArray pixels must be square to simulate, got spacings {xdim} {abs(dx)!r} "
                         f"and {ydim} {abs(dy)!r}")
    p = abs(dx)
    if pixel_size is not None:
        given = positive("pixel_size", pixel_size)
        if abs(given - p) > _SQUARE_RTOL * p:
            raise ValueError(f"pixel_size {pixel_size!r} disagrees with the DataArray's coordinate spacing "
                             f"{p!r}; leave pixel_size out (it is taken from the coordinates)")
    x0 = float(arr.coords[xdim].values[0])
    y0 = float(arr.coords[ydim].values[0])
    transform = (dx, 0.0, x0 - dx / 2, 0.0, dy, y0 - dy / 2)
    return DataArrayInput(data, p, transform, _crs_of(arr))
