"""FFTs along one axis written into a given array, for the simulator's batched 1-D passes.

The chirp-z passes (`pushbroom.simulation._engine.sampling`) and the folds' first passes
(`pushbroom.simulation._engine.folding`, `pushbroom.simulation._engine.spread_fold`) transform many rows of a
work array that is theirs to overwrite.  ducc0 (already the NUFFT library of
`pushbroom.simulation._engine.nufft`, and the successor of the pocketfft that scipy.fft wraps)
writes the transform into the same array; measured in place along rows of
complex64, 2 threads: 1.3x (4096 points), 1.4-1.7x (5280 / 5292) and 1.4x
(8192) faster than ``scipy.fft`` with ``overwrite_x=True``.  Along a strided
axis, and for the real transforms, the two are on par, and scipy.fft stays.

The real transforms `rfft` and `dct2` write a C-contiguous result from any
view: the transform along x of a transposed image comes out with rows of
constant ``kx`` and no transposed copy (with the transform along the rows
after it, best of 25 at 4096^2 float32: 0.067 -> 0.046 s for an rfft and an
FFT, 0.080 -> 0.062 s for two DCTs, the second by scipy.fft; ducc0's DCT
along contiguous rows is the slower one).

Conventions are scipy.fft's: ``fft`` has the exponent ``-1``, ``ifft`` ``+1``;
``norm="backward"`` divides the inverse by the length, ``norm="forward"``
divides neither (the two used here); ``rfft`` and ``dct2`` (type II) are
unnormalised, as scipy.fft's defaults.
"""

from __future__ import annotations

import contextlib
import os
import threading

import numpy as np

from pushbroom.simulation._engine.resources import workers

__all__ = ["fft", "ifft", "rfft", "dct2", "on_cores", "single_threaded", "threads", "usable_cores"]

#: Below this many complex entries one thread is faster (thread start-up dominates).
_ONE_THREAD = 1 << 16


def usable_cores() -> int:
    """The cores this process may run on (its CPU affinity where the OS tells it)."""
    return max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1))


_local = threading.local()


@contextlib.contextmanager
def single_threaded():
    """Within the block, this thread's transforms run on one thread (a caller that shares its blocks of
    work among the cores itself)."""
    before = getattr(_local, "one", False)
    _local.one = True
    try:
        yield
    finally:
        _local.one = before


def on_cores(fn, items) -> list:
    """``[fn(x) for x in items]``, the items shared among a thread per core, each item's transforms on
    one thread (`single_threaded`); a single item runs here, with every core for its transforms.

    An exception, an interrupt (`pushbroom._shared.atomic.Terminated`) included, cancels the items not yet
    started and is raised once the running ones end.
    """
    from concurrent.futures import ThreadPoolExecutor

    items = list(items)
    if len(items) <= 1:
        return [fn(x) for x in items]

    from pushbroom.simulation._engine.resources import bound

    def one(x):
        with single_threaded():
            return fn(x)

    one = bound(one)     # the caller's thread count and block sizes, in the pool's threads

    pool = ThreadPoolExecutor(max_workers=min(usable_cores(), len(items)))
    try:
        return list(pool.map(one, items))
    except BaseException:
        pool.shutdown(wait=True, cancel_futures=True)
        raise
    finally:
        pool.shutdown(wait=True)


def threads(size: int) -> int:
    """Threads of one transform of `size` entries: one below `_ONE_THREAD` or within `single_threaded`,
    else the current run's ``workers`` (`pushbroom.simulation._engine.resources`; -1: every usable core)."""
    if size < _ONE_THREAD or getattr(_local, "one", False):
        return 1
    n = workers()
    return usable_cores() if n == -1 else max(1, min(n, usable_cores()))


def _c2c(a, axis, forward, inorm):
    import ducc0

    a = np.asarray(a)
    if a.dtype not in (np.complex64, np.complex128) or not a.flags.writeable:
        raise TypeError(f"an in-place FFT needs a writable complex64/complex128 array, got {a.dtype}")
    return ducc0.fft.c2c(a, axes=(axis,), forward=forward, inorm=inorm, out=a, nthreads=threads(a.size))


def fft(a, axis: int = -1):
    """``scipy.fft.fft(a, axis=axis)``, written into `a` (complex64 or complex128); returns `a`."""
    return _c2c(a, axis, True, 0)


def ifft(a, axis: int = -1, norm: str = "backward"):
    """``scipy.fft.ifft(a, axis=axis, norm=norm)``, written into `a`; returns `a`.

    ``norm`` is ``"backward"`` (divided by the length) or ``"forward"`` (not divided).
    """
    if norm not in ("backward", "forward"):
        raise ValueError(f"norm must be 'backward' or 'forward', got {norm!r}")
    return _c2c(a, axis, False, 2 if norm == "backward" else 0)


def _real_input(a):
    a = np.asarray(a)
    if a.dtype not in (np.float32, np.float64):
        raise TypeError(f"a real transform needs float32/float64 input, got {a.dtype}")
    return a


def rfft(a, axis: int = -1):
    """``scipy.fft.rfft(a, axis=axis)`` as a new C-contiguous array, from any (strided) view `a`."""
    import ducc0

    a = _real_input(a)
    ax = axis % a.ndim
    shape = a.shape[:ax] + (a.shape[ax] // 2 + 1,) + a.shape[ax + 1 :]
    out = np.empty(shape, np.complex64 if a.dtype == np.float32 else np.complex128)
    return ducc0.fft.r2c(a, axes=(ax,), forward=True, inorm=0, out=out, nthreads=threads(a.size))


def dct2(a, axis: int = -1, out=None):
    """``scipy.fft.dct(a, type=2, axis=axis)`` into `out` (default a new C-contiguous array; may be `a`)."""
    import ducc0

    a = _real_input(a)
    if out is None:
        out = np.empty(a.shape, a.dtype)
    return ducc0.fft.dct(a, type=2, axes=(axis % a.ndim,), inorm=0, out=out, nthreads=threads(a.size))
