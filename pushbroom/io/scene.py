"""One input path: any image, array or raster becomes a `Scene`.

Every entry point (`pushbroom.simulate`, `pushbroom.scale.simulate_chunked`,
`pushbroom.edge.measure`, `pushbroom.edge.find_edges`, `pushbroom.restore`
and every command of the command line) turns its input into a `Scene` with
`open_scene`, so that what a file says about its values reaches the engine
whichever way it came in:

* **values** in the data's own radiometric units: georeferenced rasters and
  scientific files are linear (digital numbers with the file's scale and
  offset applied, reflectance, radiance), never sRGB-decoded; photographs
  (PNG, JPEG, 8-bit TIFF without georeference) follow the sRGB policy of
  `pushbroom.io.read_image`;
* **nodata**: a nodata value, an internal mask, an alpha band or NaN, as one
  boolean mask (True where there is no data), and the value the file used.
  A file's NaN is nodata whether it is read in memory or out of core (out of
  core its values are read once before the run to find them); a dask array
  the caller gives is not read ahead: only a declared nodata value is
  nodata there, and a NaN met during the run is an error naming its pixel;
* **geometry**: the pixel size and its unit, the ground pixel size in metres
  for a projected CRS, the CRS (WKT) and the affine transform (GDAL corner
  convention, `pushbroom.geo`);
* **bands**: their names (a raster's band descriptions), with `bands`
  selecting some of them.

Sources: a path (PNG, JPEG, TIFF/GeoTIFF/COG, JPEG 2000 and the other GDAL
rasters by extension, OpenEXR, NPY, a zarr store), an ndarray (a masked
array's mask and NaN are nodata), an `xarray.DataArray`, a dask array.
Georeferenced rasters are read through rasterio (the ``geo`` extra), with
every codec GDAL has (LZW, DEFLATE, ZSTD, JPEG, LERC, JPEG 2000, ...).
"""

from __future__ import annotations

import math
import os
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import numpy.typing as npt

from pushbroom.io._raster import (  # noqa: F401 - is_georeferenced_raster, may_be_georeferenced: the CLI's
    _check_nodata_value,
    _crs_wkt,
    _geometry,
    _or_nan,
    _rasterio_open,
    _RasterMaskReader,
    _tiff_encoding_hint,
    _tiff_needs_gdal,
    _tiff_nodata_tag,
    _tiff_tag_transform,
    _value_dtype,
    _warped,
    is_georeferenced_raster,
    may_be_georeferenced,
)

__all__ = ["Scene", "open_scene", "check_values", "check_input_path", "GDAL_SUFFIXES"]

#: Extensions read through GDAL (rasterio): TIFF/GeoTIFF/COG when georeferenced
#: or compressed with a codec tifffile lacks, JPEG 2000, VRT, ERDAS Imagine,
#: NITF, ENVI/BIL/BSQ/BIP, Arc/Info ASCII grids, SRTM tiles, IDRISI.
GDAL_SUFFIXES = (".tif", ".tiff", ".jp2", ".j2k", ".jpx", ".vrt", ".img", ".ntf", ".nitf", ".bil", ".bsq", ".bip",
                 ".asc", ".hgt", ".rst")


@dataclass(frozen=True)
class Scene:
    """An input image with what is known about its values and its geometry.

    Parameters
    ----------
    data : (H, W) or (H, W, bands) ndarray or dask array of float32/float64
        Linear values in `units`. Pixels under `mask` hold what the source
        held there (a nodata value, NaN); the simulator fills them.
    mask : (H, W) ndarray or dask array of bool, or None
        True where any selected band has no data; None when nothing is masked.
    nodata : float or None
        The nodata value the source declared (None when it declared none).
    pixel_size : float or None
        The pixel's side in `pixel_unit` (CRS units, or a DataArray's
        coordinate spacing); None when the source does not say.
    pixel_unit : str or None
        ``"m"``, ``"ft"``, ``"degree"``, ... or None when unknown.
    ground_pixel_size : float or None
        The pixel's side in metres on the ground: a projected CRS with a
        known linear unit (what `pushbroom.units.input_pixel_size` converts).
    geographic : bool
        The CRS is geographic (pixel size in degrees).
    crs : str or None
        WKT.
    transform : tuple of 6 floats or None
        ``(a, b, c, d, e, f)``, GDAL corner convention: raster ``(col, row)``
        to world ``(a col + b row + c, d col + e row + f)``.
    units : str or None
        Radiometric unit of `data` (``"DN"`` for integer digital numbers, a
        file's unit tag); None when unknown.
    encoding : str
        ``"linear"`` or what was decoded (``"srgb"``, ``"gamma G"``).
    scale, offset : tuple of float or None
        Per band, the file's scale and offset applied (``value = DN scale + offset``).
    band_names : tuple of str
        One name per band of `data`.
    dropped : tuple of str
        Bands not imaged (alpha).
    source : str or None
        The path read, or what kind of object was given.
    format : str
        ``"gdal:GTiff"``, ``"png"``, ``"ndarray"``, ``"dataarray"``, ...
    bit_depth : int or None
        Bits per stored sample; None when unknown.
    sample_format : str or None
        ``"uint"``, ``"int"`` or ``"float"`` as stored.
    labelled : bool
        `pixel_size` comes from coordinates the caller attached (a
        DataArray's): a sensor without a length unit takes it as is.
    extra : dict
        What a reader passes along, not compared: the `pushbroom.io.Image`
        read (``"image"``), and ``"unchecked"`` while the values are still to
        be scanned (`check_values`).
    """

    data: object
    mask: object = None
    nodata: float | None = None
    pixel_size: float | None = None
    pixel_unit: str | None = None
    ground_pixel_size: float | None = None
    geographic: bool = False
    crs: str | None = None
    transform: tuple | None = None
    units: str | None = None
    encoding: str = "linear"
    scale: tuple | None = None
    offset: tuple | None = None
    band_names: tuple = ()
    dropped: tuple = ()
    source: str | None = None
    format: str = "ndarray"
    bit_depth: int | None = None
    sample_format: str | None = None
    labelled: bool = False
    extra: dict = field(default_factory=dict, compare=False)

    @property
    def shape(self) -> tuple:
        """Shape of `data`."""
        return tuple(self.data.shape)

    @property
    def lazy(self) -> bool:
        """Whether `data` is a dask array (simulated out of core)."""
        return hasattr(self.data, "dask")

    @property
    def georeferenced(self) -> bool:
        """Whether the scene has a transform."""
        return self.transform is not None

    def masked_pixels(self) -> int:
        """How many pixels are nodata (computes a lazy mask)."""
        if self.mask is None:
            return 0
        return int(np.asarray(self.mask.sum()) if not hasattr(self.mask, "dask") else self.mask.sum().compute())

    def metadata(self) -> dict:
        """What a run's metadata records of its input (plain JSON values)."""
        return {
            "source": self.source,
            "format": self.format,
            "shape": list(self.shape),
            "bands": list(self.band_names),
            "bands_dropped": list(self.dropped),
            "bit_depth": self.bit_depth,
            "sample_format": self.sample_format,
            "encoding": self.encoding,
            "units": self.units,
            "scale": None if self.scale is None else list(self.scale),
            "offset": None if self.offset is None else list(self.offset),
            "nodata": self.nodata,
            "pixel_size": self.pixel_size,
            "pixel_unit": self.pixel_unit,
            "ground_pixel_size_m": self.ground_pixel_size,
            "crs": self.crs,
            "transform": None if self.transform is None else list(self.transform),
        }


# ---------------------------------------------------------------------------- selection
def _band_index(names: Sequence[str], bands, source: str | None) -> tuple[list, list[int]]:
    """The bands asked for (names or 0-based indices) and their 0-based indices among `names`, in that order."""
    wanted = [bands] if isinstance(bands, (str, int, np.integer)) else list(bands)
    if not wanted:
        raise ValueError("bands must name at least one band")
    index = []
    for b in wanted:
        if isinstance(b, (int, np.integer)) and not isinstance(b, bool):
            k = int(b)
            if not 0 <= k < len(names):
                raise ValueError(f"band {b!r} is out of range: {source or 'the scene'} has {len(names)} "
                                 f"band(s), 0..{len(names) - 1} ({', '.join(names)})")
        elif isinstance(b, str) and b in names:
            k = list(names).index(b)
        elif isinstance(b, str) and b.strip().lstrip("-").isdigit():
            return _band_index(names, [int(x) if x.strip().lstrip("-").isdigit() else x for x in wanted], source)
        else:
            raise ValueError(f"band {b!r} is not a band of {source or 'the scene'}; its bands are "
                             f"{', '.join(names)} (names, or 0-based indices)")
        index.append(k)
    return wanted, index


def _select(scene: Scene, bands) -> Scene:
    """`scene` restricted to `bands` (names or 0-based indices), in that order."""
    if bands is None:
        return scene
    names = list(scene.band_names) or [f"band{k + 1}" for k in range(_band_count(scene.data))]
    wanted, index = _band_index(names, bands, scene.source)
    data = scene.data
    if data.ndim == 2:
        if index != [0]:
            raise ValueError(f"bands {wanted!r}: {scene.source or 'the scene'} has one band")
        return scene
    data = data[..., index[0]] if len(index) == 1 else data[..., index]
    pick = (lambda t: None if t is None else tuple(t[k] for k in index))
    return replace(scene, data=data, band_names=tuple(names[k] for k in index), scale=pick(scene.scale),
                   offset=pick(scene.offset))


def _band_count(data) -> int:
    return 1 if data.ndim == 2 else int(data.shape[2])


def _read_gdal(path: Path, *, linear: bool, lazy: bool, reproject=None, bands=None) -> Scene:
    """A raster through rasterio: DN x scale + offset, nodata mask, band names, georeference."""
    ds = _rasterio_open(path)
    if reproject is not None:
        if lazy:
            ds.close()
            raise ValueError("reproject reads the scene in memory: drop --chunks (or reproject the file first "
                             "with gdalwarp)")
        if ds.crs is None:
            ds.close()
            raise ValueError(f"path {str(path)!r} has no CRS to reproject from")
        with ds:   # the source stays open while its warped view is read
            return _read_dataset(_warped(ds, reproject), path, linear=linear, lazy=False, reprojected=reproject,
                                 bands=bands)
    return _read_dataset(ds, path, linear=linear, lazy=lazy, bands=bands)


def _read_dataset(ds, path: Path, *, linear: bool, lazy: bool, reprojected=None, bands=None) -> Scene:
    """`_read_gdal` of an open dataset (closed on return); the nodata mask of the `bands` to be selected only."""
    with ds:
        count, dtypes = ds.count, ds.dtypes
        if count < 1:
            raise ValueError(f"path {str(path)!r} holds no raster band")
        dtype = np.dtype(dtypes[0])
        if any(np.dtype(d) != dtype for d in dtypes):
            raise ValueError(f"path {str(path)!r} has bands of several types ({', '.join(sorted(set(dtypes)))}); "
                             "convert them to one type first")
        if dtype.kind not in "uif":
            raise ValueError(f"path {str(path)!r} holds samples of type {dtype.name}; expected integers or real floats")
        interp = [getattr(ci, "name", str(ci)) for ci in ds.colorinterp]
        keep = [k for k in range(count) if interp[k] != "alpha"]
        dropped = tuple(f"alpha (band {k + 1})" for k in range(count) if interp[k] == "alpha")
        if not keep:
            raise ValueError(f"path {str(path)!r} holds an alpha band only")
        # a band's description, else its colour interpretation (red, green, blue, ...), else band<k>
        names = tuple(ds.descriptions[k] or (interp[k] if interp[k] not in ("undefined", "gray", "grey") else
                                             f"band{k + 1}") for k in keep)
        # the nodata of the bands that will be imaged (`_select` picks their values): positions in `keep`
        masked = list(range(len(keep))) if bands is None else sorted(set(_band_index(names, bands, str(path))[1]))
        scales = tuple(float(ds.scales[k]) for k in keep)
        offsets = tuple(float(ds.offsets[k]) for k in keep)
        units = {u for u in (ds.units[k] for k in keep) if u}
        driver = "VRT (reprojected)" if reprojected is not None else ds.driver
        declared = ds.nodata
        if declared is None and driver == "GTiff":   # GDAL drops a GDAL_NODATA tag its type cannot hold
            declared = _tiff_nodata_tag(path)
        nodata = _check_nodata_value(declared, dtype, path)
        t = ds.transform
        crs = ds.crs
        georef = crs is not None or not t.is_identity
        control = None if georef else _control_points(ds)
        hint = None if georef else _tiff_encoding_hint(ds)
        height, width = ds.height, ds.width
        # the mask: GDAL's per-band masks (nodata value, internal mask, alpha), 0 = no data
        from rasterio.enums import MaskFlags

        flags = [ds.mask_flag_enums[keep[i]] for i in masked]
        has_mask = any(MaskFlags.all_valid not in f for f in flags)
        if not lazy:
            from pushbroom._shared import memory as _memory

            _memory.check(float(height) * width * len(keep) * (dtype.itemsize + 2 * _value_dtype(dtype).itemsize),
                          what=f"reading {str(path)!r} ({height} x {width} x {len(keep)} {dtype.name})",
                          advice="simulate it out of core (pushbroom simulate --chunks N)")
            raw = ds.read([k + 1 for k in keep])
            valid = ds.read_masks([keep[i] + 1 for i in masked]) if has_mask else None
    try:
        geometry = _geometry(t, crs) if georef else {}
        tagged = None if georef or reprojected is not None else _tiff_tag_transform(path)
        if tagged is not None:   # GeoTIFF tags GDAL dropped as unusable (a zero or NaN scale)
            _geometry(tagged, None)
    except ValueError as exc:
        raise ValueError(f"path {str(path)!r}: {exc}") from None
    if control is not None:   # after the tags' own refusal: GDAL makes a GCP of a degenerate tie point
        raise ValueError(f"path {str(path)!r} is georeferenced by {control}, not by a geotransform: its ground "
                         "scale and positions cannot be carried to the outputs; warp it to a grid first "
                         "(gdalwarp -t_srs EPSG:<code> -r cubic IN OUT), or, to image its pixels alone, strip them "
                         "(gdal_translate -co PROFILE=BASELINE --config GDAL_PAM_ENABLED NO IN OUT)")
    photo = not georef and dtype.kind == "u" and dtype.itemsize == 1 and not linear and hint != "linear"
    if not georef:   # a plain TIFF read through GDAL for its codec: the photo policy of read_image
        if photo or (dtype.kind in "ui" and not linear and hint is None and dtype.itemsize <= 2):
            return _photo_from_gdal(path, raw if not lazy else None, names, dropped, dtype, srgb=photo)
    unit = units.pop() if len(units) == 1 else ("DN" if dtype.kind in "ui" and all(
        s == 1 and o == 0 for s, o in zip(scales, offsets)) else None)
    scaled = any(s != 1 or o != 0 for s, o in zip(scales, offsets))
    out_dt = np.dtype(np.float64) if scaled and dtype.itemsize > 2 else _value_dtype(dtype)
    common = dict(nodata=nodata, units=unit, encoding="linear", scale=scales if scaled else None,
                  offset=offsets if scaled else None, band_names=names, dropped=dropped, source=str(path),
                  format=f"gdal:{driver}", bit_depth=dtype.itemsize * 8,
                  sample_format={"u": "uint", "i": "int", "f": "float"}[dtype.kind], crs=_crs_wkt(crs),
                  **geometry)
    if lazy:
        return _lazy_gdal(path, keep, scales, offsets, out_dt, has_mask, common, masked=masked)
    values = np.moveaxis(raw, 0, -1).astype(out_dt)
    if scaled:
        values = values * np.asarray(scales, out_dt) + np.asarray(offsets, out_dt)
    mask = None if valid is None else ~np.all(valid != 0, axis=0)
    if dtype.kind == "f":
        nan = np.isnan(raw[masked]).any(axis=0)
        mask = nan if mask is None else (mask | nan)
    data = values[..., 0] if values.shape[2] == 1 else np.ascontiguousarray(values)
    return Scene(data=data, mask=_none_if_empty(mask), **common)   # checked once its bands are selected


def _control_points(ds) -> str | None:
    """What georeferences a raster without a geotransform: its ground control points or RPCs, else None."""
    gcps = ds.gcps[0]
    if gcps:
        return f"{len(gcps)} ground control points"
    return "rational polynomial coefficients (RPCs)" if ds.rpcs is not None else None


def _photo_from_gdal(path, raw, names, dropped, dtype, *, srgb: bool) -> Scene:
    """A plain (not georeferenced) integer TIFF that only GDAL could decode, by the policy of `read_image`."""
    from pushbroom.io import _lut_decode
    from pushbroom.io.colour import srgb_to_linear

    if raw is None:   # out of core: the same policy, lazily (`pushbroom.io.chunked.linear_values`)
        _require_dask(path)
        from pushbroom.io.chunked import linear_values, open_chunked

        data, encoding = linear_values(open_chunked(path), linear=not srgb)
        return Scene(data=data, encoding=encoding, band_names=names, dropped=dropped, source=str(path),
                     format="gdal:GTiff", bit_depth=dtype.itemsize * 8,
                     sample_format="uint" if dtype.kind == "u" else "int")
    arr = np.moveaxis(raw, 0, -1)
    if srgb:
        data = _lut_decode(arr, srgb_to_linear)
    else:
        data = arr.astype(np.float32) / np.float32(np.iinfo(dtype).max)
    data = data[..., 0] if data.shape[2] == 1 else np.ascontiguousarray(data)
    return Scene(data=data, encoding="srgb" if srgb else "linear", band_names=names, dropped=dropped,
                 source=str(path), format="gdal:GTiff", bit_depth=dtype.itemsize * 8,
                 sample_format="uint" if dtype.kind == "u" else "int")


def _lazy_gdal(path, keep, scales, offsets, out_dt, has_mask, common, *, masked) -> Scene:
    _require_dask(path)
    import dask.array as da

    from pushbroom.io.chunked import open_chunked

    raw = open_chunked(path)
    if raw.ndim == 3:
        raw = raw[..., keep] if len(keep) > 1 else raw[..., keep[0]]
    s = np.asarray(scales if len(keep) > 1 else scales[0], out_dt)
    o = np.asarray(offsets if len(keep) > 1 else offsets[0], out_dt)
    data = raw.astype(out_dt)
    if common["scale"] is not None:
        data = data * s + o
    mask = None
    if has_mask:
        reader = _RasterMaskReader(path, [keep[i] for i in masked], raw.shape)
        mask = da.from_array(reader, chunks=raw.chunks[:2], asarray=True, fancy=False,
                             name=f"mask-{Path(path).name}-{data.name}-{'.'.join(map(str, masked))}")
    held = raw if raw.ndim == 2 or len(masked) == raw.shape[2] else raw[..., masked]
    return _check_held_mask(Scene(data=data, mask=_or_nan(mask, held), **common), stored=np.dtype(raw.dtype))


# ---------------------------------------------------------------------------- other sources
def _none_if_empty(mask):
    if mask is None:
        return None
    return mask if bool(np.any(mask)) else None


#: Elements of one block of rows in the scan for NaN and Inf (bounded temporaries).
_SCAN_ELEMENTS = 1 << 22


def _checked(scene: Scene) -> Scene:
    """Refuse, for an in-memory scene, infinite valid values and a mask that covers everything; NaN is nodata.

    The values are scanned in blocks of rows (no image-sized temporary); a
    mask is made only when a NaN is found.
    """
    if scene.lazy:
        return scene
    data = scene.data
    mask = scene.mask
    if 0 in data.shape[:2]:
        raise ValueError(f"{scene.source or 'image'} holds no pixels (shape {data.shape}): nothing to image")
    if data.dtype.kind == "f":
        H = data.shape[0]
        per = max(1, _SCAN_ELEMENTS // max(1, data[0].size))
        for r0 in range(0, H, per):
            block = data[r0:r0 + per]
            with np.errstate(invalid="ignore", over="ignore"):
                if np.isfinite(np.sum(block, dtype=np.float64)):   # the common case: one reduction
                    continue
            finite = np.isfinite(block) if block.ndim == 2 else np.isfinite(block).all(axis=-1)
            if finite.all():
                continue
            nan = np.isnan(block) if block.ndim == 2 else np.isnan(block).any(axis=-1)
            inf = ~finite & ~nan
            if mask is not None:
                inf &= ~mask[r0:r0 + per]
            if inf.any():
                first = tuple(int(i) for i in np.argwhere(inf)[0])
                first = (first[0] + r0,) + first[1:]
                total = int(np.count_nonzero(inf)) + sum(
                    int(np.count_nonzero(np.isinf(data[r:r + per]) if data.ndim == 2 else
                                         np.isinf(data[r:r + per]).any(axis=-1))) for r in range(r0 + per, H, per))
                raise ValueError(f"{scene.source or 'image'} has {total} infinite pixel value(s) (first at {first}); "
                                 "the scene must be finite where it has data")
            if nan.any():
                if mask is None:
                    mask = np.zeros(data.shape[:2], bool)
                else:
                    mask = np.array(mask, copy=True) if mask is scene.mask else mask
                mask[r0:r0 + per] |= nan
    if mask is not None and bool(np.all(mask)):
        raise ValueError(f"{scene.source or 'image'} is nodata everywhere ({mask.size} pixels): nothing to image")
    return replace(scene, mask=_none_if_empty(mask), extra={k: v for k, v in scene.extra.items() if k != "unchecked"})


def check_values(scene: Scene) -> Scene:
    """`scene` with its values scanned (NaN as nodata, Inf refused) if `open_scene` was told not to yet.

    Parameters
    ----------
    scene : Scene
        From ``open_scene(..., check=False)``; a scene already scanned is
        returned as it is.

    Returns
    -------
    Scene
        NaN pixels joined to `mask`.

    Raises
    ------
    ValueError
        If a pixel with data holds an infinite value, or every pixel is nodata.
    """
    return _checked(scene) if scene.extra.get("unchecked") else scene


def _from_array(arr, *, source: str) -> Scene:
    ma = sys.modules.get("numpy.ma")   # no masked array exists before numpy.ma is imported (12 ms to import)
    if ma is not None and isinstance(arr, ma.MaskedArray):
        m = np.ma.getmaskarray(arr)
        data = np.asarray(np.ma.getdata(arr))
        mask = m if m.ndim == 2 else m.any(axis=-1)
    else:
        data, mask = np.asarray(arr), None
    if data.ndim not in (2, 3):
        raise ValueError(f"image must be (H, W) or (H, W, bands), got shape {data.shape}")
    if data.dtype.kind == "c":
        raise ValueError(f"image must be real, got dtype {data.dtype}")
    if data.dtype.kind not in "biuf":
        raise ValueError(f"image must be numeric, got dtype {data.dtype}")
    names = tuple(f"band{k}" for k in range(_band_count(data)))
    if data.dtype.kind == "f":   # scanned for NaN and Inf by `check_values` (after a memory check)
        return Scene(data=data, mask=_none_if_empty(mask), band_names=names, source=source,
                     sample_format="float", bit_depth=data.dtype.itemsize * 8, extra={"unchecked": True})
    return Scene(data=data, mask=_none_if_empty(mask), band_names=names, source=source,
                 sample_format={"u": "uint", "i": "int", "b": "uint"}[data.dtype.kind],
                 bit_depth=data.dtype.itemsize * 8)


def _from_dataarray(arr) -> Scene:
    from pushbroom.io.xarray_io import read_dataarray

    given = read_dataarray(arr)
    data = given.data
    band_dim = next((d for d in arr.dims if d not in ("y", "x") and arr.ndim == 3), None)
    names = ()
    if band_dim is not None and band_dim in arr.coords:
        names = tuple(str(v) for v in arr.coords[band_dim].values)
    elif data.ndim == 3:
        names = tuple(f"band{k}" for k in range(data.shape[2]))
    nodata = None
    for key in ("_FillValue", "nodata", "missing_value"):
        v = arr.encoding.get(key, arr.attrs.get(key))
        if v is not None:
            nodata = float(np.asarray(v).ravel()[0])
            break
    crs_obj = None
    if given.crs is not None:
        try:
            from rasterio.crs import CRS

            crs_obj = CRS.from_wkt(given.crs)
        except Exception:  # rasterio missing or a CRS it cannot parse: no ground scale from it
            crs_obj = None
    geometry = _geometry(given.transform, crs_obj) if given.transform is not None else {}
    if given.transform is None and given.pixel_size is not None:
        geometry = {"pixel_size": given.pixel_size}
    units = arr.attrs.get("units")
    scene = Scene(data=data, nodata=nodata, units=str(units) if units else None, band_names=names,
                  source="DataArray" if arr.name is None else f"DataArray {arr.name!r}", format="dataarray",
                  crs=given.crs, sample_format="float" if np.dtype(data.dtype).kind == "f" else "int",
                  labelled=geometry.get("pixel_size") is not None, **geometry)
    return _nodata_mask(scene)


def _nodata_mask(scene: Scene) -> Scene:
    """The mask of `scene.nodata` and NaN in `scene.data` (numpy: now; dask: lazily)."""
    data = scene.data
    if scene.lazy:   # out of core only a declared nodata value is a mask: NaN is not looked for ahead
        if scene.nodata is None or math.isnan(scene.nodata):
            return scene
        m = data == scene.nodata
        return replace(scene, mask=m if m.ndim == 2 else m.any(axis=-1))
    if scene.nodata is not None and not math.isnan(scene.nodata):
        hit = data == scene.nodata
        hit = hit if hit.ndim == 2 else hit.any(axis=-1)
        scene = replace(scene, mask=hit if scene.mask is None else (scene.mask | hit))
    return _checked(scene)


def _from_image_file(path: Path, *, linear: bool) -> Scene:
    from pushbroom.io import READ_FORMATS, read_image

    if path.suffix.lower() not in READ_FORMATS:   # the extensions every entry point reads, not read_image's alone
        known = ", ".join(sorted(set(READ_FORMATS) | set(GDAL_SUFFIXES)))
        raise ValueError(f"path {str(path)!r} has an unknown image extension {path.suffix!r}; known: {known}, "
                         "or a zarr store")
    im = read_image(path, linear=linear)
    data, names, dropped = im.data, tuple(im.channels), ()
    if im.alpha is not None:  # coverage, not radiance: its zeros are nodata, the band is not imaged
        alpha = data[..., im.alpha]
        keep = [k for k in range(data.shape[2]) if k != im.alpha]
        dropped = (names[im.alpha],)
        names = tuple(names[k] for k in keep)
        data = data[..., keep[0]] if len(keep) == 1 else np.ascontiguousarray(data[..., keep])
        mask = alpha == 0
    else:
        mask = None
    geometry = {}
    if im.transform is not None:   # GeoTIFF tags read without GDAL (GDAL order): checked as GDAL's would be
        x0, dx, rx, y0, ry, dy = im.transform
        try:
            geometry = _geometry((dx, rx, x0, ry, dy, y0), None)
        except ValueError as exc:
            raise ValueError(f"path {str(path)!r}: {exc}") from None
        geometry["ground_pixel_size"] = None   # the CRS's unit is not read here (the 'geo' extra reads it)
    scene = Scene(data=data, mask=_none_if_empty(mask), encoding=im.encoding, band_names=names, dropped=dropped,
                  source=str(path), format=im.format, bit_depth=im.bit_depth, sample_format=im.sample_format,
                  crs=im.crs, extra={"image": im}, **({"pixel_size": im.pixel_size} | geometry))
    return _checked(scene)


def _from_npy(path: Path) -> Scene:
    """An ``.npy`` file in memory: values as stored (a scientific array is linear)."""
    from pushbroom.io import _read_npy  # the header checked against the file and the memory, then np.load

    arr = _read_npy(path)[0]
    scene = _from_array(arr, source=str(path))
    dt = np.dtype(arr.dtype)
    data = scene.data if dt.kind == "f" and dt.itemsize >= 4 else scene.data.astype(_value_dtype(dt))
    return check_values(replace(scene, data=data, format="npy", units="DN" if dt.kind in "ui" else None))


def check_input_path(path: str | os.PathLike) -> None:
    """Refuse a missing path, a FIFO, a socket or a device as input before anything opens it.

    Parameters
    ----------
    path : str or path-like
        The input file or folder.

    Raises
    ------
    ValueError
        Naming the path and what it is.
    """
    p = Path(os.fspath(path))
    if not os.path.lexists(p):
        raise ValueError(f"path {str(p)!r} does not exist")
    _regular_or_folder(p)


def _regular_or_folder(path: Path) -> None:
    """Refuse a FIFO, socket or device as input before anything opens it (an open could block for ever)."""
    import stat

    try:
        mode = os.stat(path).st_mode
    except OSError as exc:
        raise ValueError(f"path {str(path)!r} cannot be read: {exc.strerror or exc}") from None
    if not (stat.S_ISREG(mode) or stat.S_ISDIR(mode)):
        kind = "a FIFO" if stat.S_ISFIFO(mode) else "a socket" if stat.S_ISSOCK(mode) else "a device"
        raise ValueError(f"path {str(path)!r} is {kind}, not a file: give the image file itself")


def _require_dask(path) -> None:
    from pushbroom._shared.extras import require
    from pushbroom.io.chunked import _is_zarr

    zarr = ("zarr",) if _is_zarr(Path(path)) else ()
    require("dask", f"out-of-core reading of {str(path)!r} (a zarr store, .npy or raster path as the image)",
            modules=("dask", "dask.array") + zarr)


def _from_store(path: Path) -> Scene:
    _require_dask(path)
    from pushbroom.io.chunked import open_chunked

    raw = open_chunked(path)
    dt = np.dtype(raw.dtype)
    data = raw.astype(_value_dtype(dt)) if dt.kind in "ui" or (dt.kind == "f" and dt.itemsize < 4) else raw
    names = tuple(f"band{k}" for k in range(_band_count(data)))
    # NaN is looked for in stored floats only: integers hold none (the converted values neither)
    return _check_held_mask(_nodata_mask(Scene(
        data=data, mask=_or_nan(None, raw), band_names=names, source=str(path),
        format="npy" if path.suffix.lower() == ".npy" else "zarr",
        sample_format={"u": "uint", "i": "int", "f": "float"}.get(dt.kind),
        bit_depth=dt.itemsize * 8, units="DN" if dt.kind in "ui" else None)), stored=dt)


#: Peak bytes per pixel of an out-of-core scene's nodata mask computed whole, as
#: `pushbroom.scale.simulate_chunked` holds it in memory: the mask's pieces and
#: their concatenation (1 byte each) and the chunks being read; tracemalloc's
#: peak is 2.19 at 8000 x 8000 float32 in 1000 x 1000 chunks.
_HELD_MASK_PEAK = 2.2


def _check_held_mask(scene: Scene, *, stored: np.dtype) -> Scene:
    """Refuse an out-of-core scene whose nodata mask (one byte a pixel) cannot be held in memory.

    The samples stay on disk, read chunk by chunk, but a run holds the mask
    of the whole frame: a store that declares more pixels than that allows is
    refused when it is opened, with both sizes, not when the run computes it.
    """
    if not scene.lazy or scene.mask is None:
        return scene
    from pushbroom._shared import memory as _memory

    shape = tuple(int(n) for n in scene.data.shape)
    pixels = float(shape[0]) * float(shape[1])
    dims = " x ".join(str(n) for n in shape)
    _memory.check(pixels * _HELD_MASK_PEAK,
                  what=f"the {shape[0]} x {shape[1]} nodata mask of {scene.source!r} (its NaN or nodata pixels), "
                  f"which an out-of-core run holds in memory while the {dims} {stored.name} samples "
                  f"({_memory.format_bytes(pixels * (1 if len(shape) == 2 else shape[2]) * stored.itemsize)}) "
                  "stay on disk,",
                  advice="give a crop of it, or samples without nodata (integers hold no NaN; "
                  "no nodata value or mask)")
    return scene


# ---------------------------------------------------------------------------- the one entry point
def open_scene(source: Scene | str | os.PathLike[str] | npt.ArrayLike, *,
               bands: str | int | Sequence[str | int] | None = None, linear: bool = False,
               lazy: bool | None = None, check: bool = True, reproject: str | None = None) -> Scene:
    """Turn any supported input into a `Scene` (module docstring).

    Parameters
    ----------
    source : Scene, str, os.PathLike, ndarray, masked array, xarray.DataArray or dask array
        A path in any supported format (PNG, JPEG, TIFF/GeoTIFF/COG, the
        GDAL rasters of `GDAL_SUFFIXES`, OpenEXR, NPY, a zarr store), or
        values, ``(H, W[, bands])``.
    bands : str, int or sequence of them, optional
        Bands to keep, by name (a raster's band description, else its
        colour interpretation such as ``red``, else ``band1`` ...) or
        0-based index, in the order given.
    linear : bool, default False
        A photograph's values are linear already (no sRGB decoding); rasters
        are linear whatever this says.
    lazy : bool, optional
        Return the values of a path as a dask array (out of core). Default:
        lazy for zarr stores, ``.npy`` files and GDAL rasters, in memory for
        the other formats.
    check : bool, default True
        Scan an array's values now: NaN is nodata, Inf an error. False
        leaves the scan to `check_values` (the simulator runs its memory
        estimate first).
    reproject : str, optional
        A projected CRS (``"EPSG:32633"``) to warp a GDAL raster to first
        (`rasterio.vrt.WarpedVRT`, cubic, on square pixels no coarser than
        GDAL's default resolution; nodata and masks follow): for a scene in
        a geographic CRS. The values are resampled, so the scene is no
        longer the file's own pixels; read in memory.

    Returns
    -------
    Scene

    Raises
    ------
    ValueError
        If the path does not exist, cannot be read or decoded, its bands are
        of mixed types, its geotransform is zero, NaN or not square, its
        nodata value cannot be represented in its samples, it is nodata
        everywhere or holds infinite values, or `bands` names no band of it;
        if an array is not ``(H, W[, bands])`` of real numbers; if
        `reproject` is given for a source that is not a GDAL raster.
    pushbroom._shared.extras.MissingExtra
        If a GDAL raster is given and rasterio is not installed.

    Examples
    --------
    >>> s = open_scene(np.ma.masked_invalid([[1.0, np.nan], [2.0, 3.0]]))
    >>> s.mask.tolist(), s.units
    ([[False, True], [False, False]], None)
    """
    if reproject is not None and not (isinstance(source, (str, os.PathLike))
                                      and Path(os.fspath(source)).suffix.lower() in GDAL_SUFFIXES):
        what = f"path {os.fspath(source)!r}" if isinstance(source, (str, os.PathLike)) else "an in-memory source"
        raise ValueError(f"reproject={reproject!r}: {what} is no GDAL raster (a CRS to reproject from): "
                         "reprojection applies to GDAL rasters (GeoTIFF, JPEG 2000, ...)")
    if isinstance(source, Scene):
        return _select(source, bands)
    xr = sys.modules.get("xarray")   # as `pushbroom.io.xarray_io.is_dataarray`, without importing that module
    if xr is not None and isinstance(source, xr.DataArray):
        return _select(_from_dataarray(source), bands)
    if hasattr(source, "dask") and hasattr(source, "ndim"):
        if source.ndim not in (2, 3):
            raise ValueError(f"image must be (H, W) or (H, W, bands), got shape {source.shape}")
        names = tuple(f"band{k}" for k in range(_band_count(source)))
        return _select(_nodata_mask(Scene(data=source, band_names=names, source="dask array", format="dask")),
                       bands)
    if isinstance(source, (str, os.PathLike)):
        path = Path(os.fspath(source))
        if not os.path.lexists(path):
            raise ValueError(f"path {str(path)!r} does not exist")
        _regular_or_folder(path)
        suffix = path.suffix.lower()
        from pushbroom.io.chunked import _is_zarr

        if _is_zarr(path):
            if lazy is False:
                raise ValueError(f"path {str(path)!r} is a zarr store: it is read out of core (lazy)")
            return _select(_from_store(path), bands)
        if suffix == ".npy":
            if lazy is not False:
                return _select(_from_store(path), bands)
            return _select(_from_npy(path), bands)
        if suffix in GDAL_SUFFIXES and (suffix not in (".tif", ".tiff") or reproject is not None
                                        or _tiff_needs_gdal(path)):
            return _checked(_select(_read_gdal(path, linear=linear, lazy=(reproject is None) if lazy is None
                                               else lazy, reproject=reproject, bands=bands), bands))
        if suffix in (".tif", ".tiff") and lazy is not False:   # a plain TIFF out of core: the photo policy
            _require_dask(path)
            from pushbroom.io.chunked import linear_values, open_chunked

            data, encoding = linear_values(open_chunked(path), linear=linear)
            names = tuple(f"band{k}" for k in range(_band_count(data)))
            return _select(_nodata_mask(Scene(data=data, encoding=encoding, band_names=names, source=str(path),
                                              format="tiff")), bands)
        return _select(_from_image_file(path, linear=linear), bands)
    scene = _select(_from_array(source, source="ndarray"), bands)
    return check_values(scene) if check else scene
