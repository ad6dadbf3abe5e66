"""The zarr arrays behind `pushbroom.io.chunked.open_chunked`: opened with their metadata checked, read chunk by chunk.

A store whose metadata zarr cannot parse (a ``fill_value`` its data type
cannot hold, a metadata file that is not JSON) is refused when it is opened,
and a chunk that cannot be decoded (a truncated or overwritten file) when a
task reads it: one `ValueError` naming the store and the metadata file or the
chunk's key, never the codec's own exception. A chunk that is missing reads
as the array's fill value: zarr's own semantics (a writer may skip the chunks
that hold the fill value alone).
"""

from __future__ import annotations

import json
import math
import os
import warnings
from pathlib import Path

import numpy as np

#: The metadata files of one zarr node, by format (3, then 2).
_METADATA = ("zarr.json", ".zarray")

#: The special fill values of a floating-point array in zarr metadata (both formats).
_FLOAT_WORDS = ("NaN", "Infinity", "-Infinity")


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return text or type(exc).__name__


def _fill_problem(fill, dtype: np.dtype, *, optional: bool) -> str | None:
    """Why `fill` (as the JSON holds it) is not a value of `dtype`, or None when it is one (or cannot be judged).

    `optional`: null is allowed (format 2: no fill value declared).
    """
    if fill is None:
        return None if optional else "a format 3 array needs one"
    if dtype.kind == "b":
        return None if isinstance(fill, bool) else "expected true or false"
    if dtype.kind in "iu":
        if not isinstance(fill, int) or isinstance(fill, bool):
            return "expected an integer"
        info = np.iinfo(dtype)
        return None if info.min <= fill <= info.max else f"beyond its range {info.min}..{info.max}"
    if dtype.kind == "f":
        if isinstance(fill, str):
            digits = 2 * dtype.itemsize
            if fill in _FLOAT_WORDS:
                return None
            if fill.startswith("0x") and len(fill) == 2 + digits and all(c in "0123456789abcdefABCDEF" for c in fill[2:]):
                return None
            return f"expected a number, \"NaN\", \"Infinity\", \"-Infinity\" or \"0x\" and {digits} hexadecimal digits"
        if not isinstance(fill, (int, float)) or isinstance(fill, bool):
            return "expected a number"
        top = float(np.finfo(dtype).max)
        return None if not math.isfinite(fill) or abs(fill) <= top else f"beyond its largest value, {top:.3g}"
    return None


def _metadata_problem(path: Path) -> str | None:
    """The first metadata file of the store (its root and the arrays of a root group) that is not valid, and why."""
    candidates = [path / name for name in _METADATA]
    if path.is_dir():
        candidates += [child / name for child in sorted(path.iterdir()) if child.is_dir() for name in _METADATA]
    for meta in candidates:
        if not meta.is_file():
            continue
        shown = meta.relative_to(path).as_posix()
        try:
            doc = json.loads(meta.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, ValueError) as exc:
            return f"{shown} is not readable JSON ({_one_line(exc)})"
        if not isinstance(doc, dict) or "fill_value" not in doc:
            continue
        try:
            dtype = np.dtype(doc.get("data_type") if meta.name == "zarr.json" else doc.get("dtype"))
        except TypeError:
            continue   # an extension data type: zarr's own message stands
        reason = _fill_problem(doc["fill_value"], dtype, optional=meta.name != "zarr.json")
        if reason is not None:
            return f"{shown} declares fill_value {json.dumps(doc['fill_value'])}, invalid for data type {dtype.name} ({reason})"
    return None


#: How long the threads of zarr's I/O get to start before the limit of the environment is blamed, seconds
#: (they start in milliseconds; a thread whose start fails inside the interpreter never reports).
_START_TIMEOUT = 10.0


def start_io_threads() -> None:
    """Start zarr's I/O thread and every thread of its executor now, before any work.

    zarr runs its file I/O on an event loop in a thread of its own, which
    hands each read and write to a thread pool. Started lazily in the middle
    of a computation, a thread that an address-space limit does not let start
    leaves the computation waiting forever; started here, it is an error at
    once. The pool is bounded (zarr's ``threading.max_workers``; where the
    user did not set it, one thread per core, as many as dask's threads that
    hand it their chunks) so that its size is known and all of it can be
    started.

    Raises
    ------
    RuntimeError
        ``can't start new thread ...`` when one of them cannot start.
    """
    import threading

    import zarr

    try:
        from zarr.core import sync
        get_executor = sync._get_executor
    except (ImportError, AttributeError):   # a zarr without this layout: its threads start when used
        return
    workers = zarr.config.get("threading.max_workers", None)
    if workers is None:
        workers = os.cpu_count() or 1
        zarr.config.set({"threading.max_workers": workers})
    try:
        executor = get_executor()   # starts the I/O thread and makes the pool its loop's executor
    except RuntimeError:
        _forget_unstarted_loop(sync)
        raise
    barrier = threading.Barrier(workers + 1, timeout=_START_TIMEOUT)
    for _ in range(workers):   # each task holds its thread until all are running: the pool starts every thread
        executor.submit(barrier.wait)
    try:
        barrier.wait()
    except threading.BrokenBarrierError:
        raise RuntimeError(f"can't start new thread: zarr's {workers} I/O threads did not all start "
                           f"within {_START_TIMEOUT:g} s") from None


def _forget_unstarted_loop(sync) -> None:
    """Drop zarr's event loop whose thread did not start, so that zarr's exit handler has nothing to join.

    zarr records the loop and its thread before starting the thread; left
    recorded, its exit handler joins a thread that never started and prints
    a traceback after the command's one-line error.
    """
    thread, loop = sync.iothread[0], sync.loop[0]
    if thread is not None and thread.ident is None:
        sync.iothread[0] = sync.loop[0] = None
        if loop is not None:
            loop.close()


def open_array(path: Path):
    """The zarr array at `path` (a root group of exactly one array: that array) and its path inside the store.

    Raises
    ------
    ValueError
        If the store's metadata cannot be parsed (naming the metadata file
        and its ``fill_value`` when that is the fault), or a group does not
        hold exactly one array.
    """
    import zarr

    try:
        with warnings.catch_warnings():
            # a fill_value that overflows its type warns while zarr parses it: an error here, not a line on stderr
            warnings.simplefilter("error")
            node = zarr.open(str(path), mode="r")
            names = [name for name, _ in node.arrays()] if isinstance(node, zarr.Group) else None
    except MemoryError:
        raise
    except Exception as exc:   # zarr raises TypeError, ValueError, OverflowError, KeyError, JSON errors...
        raise ValueError(f"zarr store {str(path)!r} cannot be opened: "
                         f"{_metadata_problem(path) or _one_line(exc)}") from None
    if names is None:
        return node, ""
    if len(names) != 1:
        raise ValueError(f"source {str(path)!r} is a zarr group with {len(names)} arrays "
                         f"({', '.join(names) or 'none'}); give the path of one array")
    return node[names[0]], names[0]


class ZarrReader:
    """Array-like view of one zarr array that reads its chunks on demand (picklable).

    Holds the store's path, the array's path inside it and its layout, never
    pixels: worker processes open the store themselves. A chunk that cannot
    be decoded raises one `ValueError` naming the store and the chunk's key;
    a missing chunk reads as the fill value (zarr's semantics).
    """

    def __init__(self, path: Path, array, component: str):
        self.shown = str(path)                 # the path as the user gave it, for messages
        self.path = os.path.abspath(path)      # workers started elsewhere open the same store
        self.component = component
        self.shape = tuple(int(n) for n in array.shape)
        self.dtype = np.dtype(array.dtype)
        self.chunks = tuple(int(n) for n in array.chunks)
        self.ndim = len(self.shape)
        self._array = array

    def __getstate__(self):
        state = dict(self.__dict__)
        state["_array"] = None                 # reopened where the reader runs
        return state

    def _open(self):
        if self._array is None:
            import zarr

            self._array = zarr.open_array(self.path, path=self.component or None, mode="r")
        return self._array

    def __getitem__(self, key):
        view = np.broadcast_to(np.empty((), self.dtype), self.shape)[key]
        if view.size == 0:   # dask asks for empty slices for metadata
            return np.empty(view.shape, self.dtype)
        arr = self._open()
        try:
            return np.asarray(arr[key])
        except MemoryError:
            raise
        except Exception as exc:   # codecs raise RuntimeError, ValueError, zarr its own errors...
            raise ValueError(self._damaged(arr, key, exc)) from None

    def _damaged(self, arr, key, exc: Exception) -> str:
        """The message for a read of `key` that failed with `exc`: the first chunk of it that cannot be read."""
        key = key if isinstance(key, tuple) else (key,)
        spans = [range(self.shape[d])[key[d]] if d < len(key) else range(self.shape[d]) for d in range(self.ndim)]
        grid = tuple(int(n) for n in (getattr(arr, "shards", None) or arr.chunks))
        first = [range(s.start // g, (s[-1] // g) + 1) for s, g in zip(spans, grid)]
        for coords in np.ndindex(*(len(r) for r in first)):
            at = tuple(r[i] for r, i in zip(first, coords))
            region = tuple(slice(c * g, min((c + 1) * g, n)) for c, g, n in zip(at, grid, self.shape))
            try:
                arr[region]
            except MemoryError:
                raise
            except Exception as chunk_exc:
                name = arr.metadata.encode_chunk_key(at)
                name = f"{self.component}/{name}" if self.component else name
                return (f"zarr store {self.shown!r}: its chunk {name!r} cannot be decoded "
                        f"({_one_line(chunk_exc)}); the store is damaged: write it again")
        return f"zarr store {self.shown!r}: reading {key!r} failed ({_one_line(exc)})"

    def token(self) -> str:
        """What identifies the stored array for dask's names: its path and its metadata file's size and time."""
        folder = Path(self.path) / self.component
        stats = [(folder / name).stat() for name in _METADATA if (folder / name).is_file()]
        return f"{self.path}-{self.component}-" + "-".join(f"{s.st_size}-{s.st_mtime_ns}" for s in stats)
