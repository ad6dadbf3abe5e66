"""Lazy (dask) readers of inputs too large for memory: zarr, npy, tiled GeoTIFF.

`open_chunked` gives a dask array over a file without reading its pixels;
`linear_values` applies the same value policy as the in-memory readers
(`pushbroom.io.read_image`), lazily. `pushbroom.io.scene.open_scene` uses
both for out-of-core scenes, and `pushbroom.simulate_chunked` runs on what
they give.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    import dask.array as da

__all__ = ["open_chunked", "linear_values"]

#: Smallest default row block (guard on), and the size the row blocks of a
#: tiled TIFF are grouped to, bytes of input.
_TARGET_BLOCK_BYTES = 32 << 20


class _RasterWindowReader:
    """Array-like view of a raster file that reads windows on demand (picklable).

    `dask.array.from_array` slices it chunk by chunk; each slice opens the
    file, reads the window of every band and closes it, so the object can be
    sent to worker processes.
    """

    def __init__(self, path: str):
        self.path = os.path.abspath(path)   # workers started elsewhere open the same file
        with self._open() as ds:
            self.count = ds.count
            self.height, self.width = ds.height, ds.width
            self.dtype = np.dtype(ds.dtypes[0])
            self.block_shape = ds.block_shapes[0]
        self.shape = (self.height, self.width) if self.count == 1 else (self.height, self.width, self.count)
        self.ndim = len(self.shape)

    def _open(self):
        import warnings

        import rasterio
        from rasterio.errors import NotGeoreferencedWarning

        # only pixel values are read: a plain (not georeferenced) tiled TIFF is fine
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", NotGeoreferencedWarning)
            return rasterio.open(self.path)

    def __getitem__(self, key):
        from rasterio.windows import Window

        key = key if isinstance(key, tuple) else (key,)
        key = key + (slice(None),) * (self.ndim - len(key))
        rows = range(self.height)[key[0]]
        cols = range(self.width)[key[1]]
        if len(rows) == 0 or len(cols) == 0 or rows.step != 1 or cols.step != 1:
            # dask asks for empty or strided slices only for metadata
            full = np.zeros((len(rows), len(cols)) + ((self.count,) if self.ndim == 3 else ()), self.dtype)
            return full[(slice(None), slice(None)) + tuple(key[2:])]
        win = Window(cols.start, rows.start, len(cols), len(rows))
        with self._open() as ds:
            data = ds.read(window=win)  # (bands, rows, cols)
        data = data[0] if self.ndim == 2 else np.moveaxis(data, 0, -1)
        return data[(slice(None), slice(None)) + tuple(key[2:])]


class _NpyReader:
    """Array-like view of an ``.npy`` file that maps it on demand (picklable).

    Holds only the file's absolute path and its header (dtype, shape, Fortran
    order, offset of the data), so pickling it (into a dask graph sent to a
    cluster) costs a few hundred bytes whatever the array's size. Each slice
    maps the file read-only, copies the slice into a plain ndarray and drops
    the map: worker processes read their chunks from the file themselves.
    """

    def __init__(self, path):
        self.path = os.path.abspath(path)
        mm = np.load(self.path, mmap_mode="r")  # parses and checks the header (every NPY version)
        self.dtype = mm.dtype
        self.shape = tuple(int(n) for n in mm.shape)
        self.fortran_order = bool(mm.flags.f_contiguous and not mm.flags.c_contiguous)
        self.offset = int(mm.offset)
        del mm
        self.ndim = len(self.shape)

    def __getitem__(self, key):
        # the slice's shape without touching the file (dask asks for empty
        # slices for metadata; an empty array has nothing to map)
        view = np.broadcast_to(np.empty((), self.dtype), self.shape)[key]
        if view.size == 0:
            return np.empty(view.shape, self.dtype)
        offset, shape, key = self._rows(key)
        mm = np.memmap(self.path, dtype=self.dtype, mode="r", offset=offset, shape=shape,
                       order="F" if self.fortran_order else "C")
        try:
            return np.array(mm[key])
        finally:
            del mm

    def _rows(self, key):
        """``(offset, shape, key)`` of the map a slice needs: its rows alone for a C-order file.

        A slice of a block of rows maps those rows, not the whole file: an
        address-space limit (``ulimit -v``) then bounds the blocks read at
        once, not the file's size times the threads reading it.
        """
        whole = (self.offset, self.shape, key)
        first = key[0] if isinstance(key, tuple) and key else key
        if self.fortran_order or not isinstance(first, slice):
            return whole
        start, stop, step = first.indices(self.shape[0])
        if step != 1 or stop <= start:
            return whole
        row = int(np.prod(self.shape[1:], dtype=np.int64)) * self.dtype.itemsize
        rest = tuple(key[1:]) if isinstance(key, tuple) else ()
        return self.offset + start * row, (stop - start, *self.shape[1:]), (slice(None), *rest)


def _is_zarr(path: Path) -> bool:
    return path.suffix.lower() == ".zarr" or (path.is_dir() and any(
        (path / name).exists() for name in ("zarr.json", ".zarray", ".zgroup")))


def open_chunked(source: da.Array | np.ndarray | str | os.PathLike[str], *,
                 chunks: int | tuple | str | None = None) -> da.Array:
    """A dask array over an image held anywhere: in memory, in a chunked store or a file.

    Parameters
    ----------
    source : dask array, ndarray, str or Path
        A (H, W) or (H, W, bands) array; or the path of a zarr array
        (``*.zarr`` or a folder with zarr metadata; a group with exactly one
        array is opened at that array), a tiled (Geo)TIFF read window by
        window with rasterio, or an ``.npy`` file (memory-mapped by each task
        that reads a chunk). For paths the graph holds a reader (path,
        header, layout), not the pixels: the workers of a cluster read the
        file themselves. A zarr chunk that is missing reads as the array's
        ``fill_value``, as zarr defines it (a writer may skip the chunks
        that hold the fill value alone); one that cannot be decoded raises
        `ValueError` when it is computed.
    chunks : int, tuple or str, optional
        Chunks of the returned array (as in `dask.array.rechunk`); by default
        those of the store (zarr, TIFF tiles grouped to about 32 MB) or
        dask's ``"auto"``.

    Returns
    -------
    dask.array.Array
        (H, W) or (H, W, bands), the stored dtype.

    Raises
    ------
    ValueError
        If the path does not exist, its kind is not known, a zarr store's
        metadata cannot be parsed (its file and, for a bad ``fill_value``,
        that value named), a zarr group does not hold exactly one array, or
        the array is not 2-D or 3-D; when computed, if a zarr chunk cannot be
        decoded (a truncated or overwritten chunk file: the store and the
        chunk's key named).

    Examples
    --------
    >>> a = open_chunked(np.zeros((4, 6)), chunks=2)
    >>> a.shape, a.chunks[0]
    ((4, 6), (2, 2))
    """
    import dask.array as da

    if isinstance(source, da.Array):
        arr = source
    elif isinstance(source, np.ndarray):
        arr = da.from_array(source, chunks="auto" if chunks is None else chunks)
    elif isinstance(source, (str, os.PathLike)):
        path = Path(source)
        if not path.exists():
            raise ValueError(f"source {str(path)!r} does not exist")
        suffix = path.suffix.lower()
        if _is_zarr(path):
            from dask.base import tokenize

            from pushbroom.io._zarr import ZarrReader, open_array

            reader = ZarrReader(path, *open_array(path))
            arr = da.from_array(reader, chunks=reader.chunks, asarray=True, fancy=False,
                                name=f"zarr-{path.name}-{tokenize(reader.token())}")
        elif suffix in (".tif", ".tiff"):
            from dask.base import tokenize

            reader = _RasterWindowReader(path)
            bh, bw = reader.block_shape
            per_row_block = max(1, _TARGET_BLOCK_BYTES // max(1, bh * reader.width * reader.dtype.itemsize))
            default = (min(reader.height, bh * per_row_block), reader.width) + ((reader.count,) if reader.ndim == 3 else ())
            st = path.stat()
            token = f"{path.resolve()}-{st.st_size}-{st.st_mtime_ns}"
            arr = da.from_array(reader, chunks=default, asarray=True, fancy=False,
                                name=f"raster-{path.name}-{tokenize(token)}")
        elif suffix == ".npy":
            from dask.base import tokenize

            from pushbroom.io import _npy_header

            _npy_header(path, memory=False)  # the declared shape against the file's size
            # the graph holds the reader (path and header), not the data:
            # each task maps the file where it runs
            reader = _NpyReader(path)
            st = path.stat()
            token = f"{path.resolve()}-{st.st_size}-{st.st_mtime_ns}"
            arr = da.from_array(reader, chunks="auto", asarray=True, fancy=False,
                                name=f"npy-{path.name}-{tokenize(token)}")
        else:
            raise ValueError(
                f"source {str(path)!r}: unknown kind (expected a zarr store, a .tif/.tiff or a .npy file)")
    else:
        raise ValueError(f"source must be a dask array, an ndarray or a path, got {type(source).__name__}")
    if arr.ndim not in (2, 3):
        raise ValueError(f"source must be (H, W) or (H, W, bands), got shape {arr.shape}")
    if chunks is not None and not isinstance(source, np.ndarray):
        arr = arr.rechunk(chunks)
    return arr


def linear_values(arr: da.Array, *, linear: bool = False) -> tuple[da.Array, str]:
    """Stored samples to linear radiance, lazily, by the policy of `pushbroom.io.read_image`.

    Parameters
    ----------
    arr : dask array
        As `open_chunked` returns it.
    linear : bool, default False
        The stored values are linear already: integers are only scaled.

    Returns
    -------
    (dask array, str)
        The values (float32 for 8/16-bit integers and floats up to 32 bits,
        float64 otherwise) and the encoding they were read with
        (``"srgb"`` or ``"linear"``).

    Notes
    -----
    8-bit unsigned integers are sRGB-encoded (IEC 61966-2-1, decoded through
    a lookup table) unless `linear`; other integers are linear, scaled by the
    largest value of their type; floats are kept. File hints (PNG chunks, TIFF
    descriptions) are not read here.

    Examples
    --------
    >>> import dask.array as da
    >>> v, enc = linear_values(da.from_array(np.array([[0, 255]], np.uint8)))
    >>> enc, v.dtype, v.compute().tolist()
    ('srgb', dtype('float32'), [[0.0, 1.0]])
    """
    from pushbroom.io.colour import srgb_to_linear

    dt = np.dtype(arr.dtype)
    if dt.kind == "u" and dt.itemsize == 1 and not linear:
        lut = srgb_to_linear(np.arange(256, dtype=np.float64) / 255.0).astype(np.float32)
        return arr.map_blocks(lambda b: lut[b], dtype=np.float32), "srgb"
    if dt.kind in "ui":
        top = float(np.iinfo(dt).max)
        out = np.float32 if dt.itemsize <= 2 else np.float64
        return (arr.astype(out) / out(top)).astype(out), "linear"
    if dt.kind == "f" and dt.itemsize < 4:
        return arr.astype(np.float32), "linear"
    return arr, "linear"
