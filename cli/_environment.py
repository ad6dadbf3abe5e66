"""The run's environment: its heavy dependencies loaded before the work, its limits and its output streams.

A command imports every compiled dependency it will need (`load`) before it
reads its input or makes a temporary, so that a failure to load one (an
address-space limit, ``ulimit -v``, too small for OpenCV, say) is one line
on stderr and leaves nothing behind. `limit_text` turns the same failures met
later in the run (a thread that cannot start, an allocation of a library)
into that line too. `Results` stands for stdout while a command runs: a
failure to print the results becomes `ResultsUnwritten`, which names stdout
(docs/cli.md, "Exit statuses"; docs/reliability.md).
"""

from __future__ import annotations

import contextlib
import importlib
import os
import signal
import sys
import threading
from collections.abc import Iterator

from pushbroom._shared.atomic import one_line

from ._common import UserError

#: The exit status of a run whose stdout or stderr cannot be written (docs/cli.md).
STREAMS_EXIT = 3

#: What each group of dependencies (a key of `load`) imports, with the name the messages give it.
GROUPS = {
    "fft": (("numpy.fft", "numpy's FFT"), ("scipy.fft", "scipy's FFT"), ("ducc0", "the FFT library ducc0")),
    "scipy": (("scipy.special", "scipy.special"), ("scipy.linalg", "scipy.linalg"),
              ("scipy.ndimage", "scipy.ndimage")),
    "images": (("cv2", "OpenCV (cv2, PNG and JPEG)"), ("OpenEXR", "OpenEXR"), ("tifffile", "tifffile")),
    "png": (("cv2", "OpenCV (cv2, PNG and JPEG)"),),
    "jpeg": (("cv2", "OpenCV (cv2, PNG and JPEG)"),),
    "tiff": (("tifffile", "tifffile"),),
    "exr": (("OpenEXR", "OpenEXR"),),
    "npy": (),
    "simulation": (("pushbroom.simulation.simulator", "pushbroom's simulator"),
                   ("pushbroom.io", "pushbroom's image files"), ("pushbroom.io.scene", "pushbroom's scenes"),
                   ("pushbroom.io.quicklook", "pushbroom's quick looks")),
    "measure": (("pushbroom.measure.edge", "pushbroom's edge measurement"),
                ("pushbroom.measure.targets", "pushbroom's targets")),
    "edge": (("pushbroom.measure.edge", "pushbroom's edge measurement"),),
    "edge_search": (("cv2", "OpenCV (cv2, EDLines)"),),
    "restoration": (("pushbroom.restoration.restore", "pushbroom's restoration"),
                    ("scipy.spatial", "scipy.spatial (the product grid's hull)")),
    "plots": (("matplotlib", "matplotlib"), ("matplotlib.figure", "matplotlib's figures"),
              ("matplotlib.backends.backend_agg", "matplotlib's Agg renderer"), ("pushbroom.plot", "pushbroom's plots")),
    "geo": (("rasterio", "rasterio (GeoTIFF)"),),
    "dask": (("dask", "dask"), ("dask.array", "dask.array"), ("dask.diagnostics", "dask.diagnostics"),
             ("zarr", "zarr"), ("pushbroom.simulation.scale", "pushbroom's out-of-core simulation")),
    "distributed": (("distributed", "dask.distributed"),),
}

#: Words of an exception's text that mean the process ran into a limit of its environment (memory, address
#: space, threads) rather than a mistake: a shared object that cannot be mapped, a thread that cannot start.
LIMIT_WORDS = ("failed to map segment", "cannot allocate memory", "resource temporarily unavailable",
               "can't start new thread", "bad_alloc", "insufficient memory", "out of memory")


class EnvironmentLimit(UserError):
    """A limit of the environment (memory, address space, threads) stopped the run: one line, exit 2."""


class ResultsUnwritten(Exception):
    """Stdout did not take the results (a full disk; a pipe whose reader stopped is not this).

    Parameters
    ----------
    error : OSError
        Why.
    """

    def __init__(self, error: OSError):
        super().__init__(error)
        self.error = error


def address_space_note() -> str:
    """`` (the address-space limit is N MB)`` under ``ulimit -v``, else ``""``."""
    try:
        import resource

        limit = resource.getrlimit(resource.RLIMIT_AS)[0]
    except (ImportError, OSError, ValueError):  # pragma: no cover - not POSIX
        return ""
    if limit == resource.RLIM_INFINITY or limit < 0:
        return ""
    return f" (the address-space limit is {limit / 2**20:.0f} MB)"


def is_limit(exc: BaseException) -> bool:
    """Whether `exc` is an environment limit (a MemoryError, or an error whose text says so, `LIMIT_WORDS`).

    Parameters
    ----------
    exc : BaseException
        The failure.

    Returns
    -------
    bool
        True for a limit of memory, address space or threads.
    """
    if isinstance(exc, MemoryError):
        return True
    if not isinstance(exc, (ImportError, RuntimeError, OSError)) and type(exc).__module__.split(".")[0] != "cv2":
        return False
    text = str(exc).lower()
    return any(word in text for word in LIMIT_WORDS)


def limit_text(exc: BaseException, *, while_: str = "") -> str:
    """The one line for an environment limit.

    Parameters
    ----------
    exc : BaseException
        The failure (`is_limit`).
    while_ : str, optional
        What the run was doing ("loading OpenCV"), or empty.

    Returns
    -------
    str
        ``out of memory while ... (the address-space limit is N MB): DETAIL``.
    """
    what = "out of memory" if isinstance(exc, MemoryError) or "thread" not in str(exc) else "cannot start a thread"
    doing = f" while {while_}" if while_ else ""
    detail = one_line(exc) if str(exc) else type(exc).__name__
    return f"{what}{doing}{address_space_note()}: {detail}"


@contextlib.contextmanager
def _single_threaded_blas():
    """OpenBLAS libraries loaded in the block start one thread, under an address-space limit only.

    OpenCV and scipy bring OpenBLAS libraries of their own, which reserve a
    buffer per thread when they load; under ``ulimit -v`` a reservation that
    fails crashes the process (OpenCV's), so there they start with one thread.
    """
    if not address_space_note() or "OPENBLAS_NUM_THREADS" in os.environ:
        yield
        return
    os.environ["OPENBLAS_NUM_THREADS"] = "1"
    try:
        yield
    finally:
        os.environ.pop("OPENBLAS_NUM_THREADS", None)


#: glibc's `mallopt` parameter for the largest number of malloc arenas (malloc.h).
_M_ARENA_MAX = -8
#: Arenas allowed under an address-space limit: glibc reserves 64 MB of address space for each arena, and makes
#: up to eight per core as threads start, which alone fills a limit of a gigabyte; two keep threads from
#: waiting on one lock while reserving 128 MB.
_ARENAS_UNDER_LIMIT = 2


def _few_malloc_arenas() -> None:
    """Under an address-space limit only, bound glibc's malloc arenas (`_ARENAS_UNDER_LIMIT`).

    Each thread that allocates may get an arena of its own, a 64 MB
    reservation of address space that ``ulimit -v`` counts, though little of
    it is ever used: a run that fits the limit would fail for want of address
    space in a thread where no error can be reported. Elsewhere (no limit, or
    a C library other than glibc) nothing changes.
    """
    if not address_space_note():
        return
    try:
        import ctypes

        mallopt = ctypes.CDLL(None).mallopt
    except (ImportError, OSError, AttributeError):  # pragma: no cover - not glibc
        return
    mallopt(_M_ARENA_MAX, _ARENAS_UNDER_LIMIT)


def _warm_up(groups) -> None:
    """Start the thread pools the work will use, now: numpy's BLAS, ducc0's and scipy.fft's workers, dask's
    scheduler."""
    import numpy as np

    a = np.ones((64, 64))
    with own_sigint_held("starting numpy's BLAS"):
        _ = a @ a   # OpenBLAS reserves its buffers on the first product
    if "fft" in groups and "ducc0" in sys.modules:
        import ducc0
        import scipy.fft

        z = np.ones((64, 64), complex)
        ducc0.fft.c2c(z, out=z, nthreads=os.cpu_count() or 1)   # ducc0's thread pool starts once
        scipy.fft.fft(z, workers=-1)
    if "dask" in groups and "dask.array" in sys.modules:
        import dask.array as da

        da.ones(2 * (os.cpu_count() or 1), chunks=1).sum().compute()   # the threaded scheduler's pool
    if "dask" in groups and "zarr" in sys.modules:
        from pushbroom.io._zarr import start_io_threads

        start_io_threads()   # zarr's I/O thread and its pool: a thread started mid-run that fails hangs the run


@contextlib.contextmanager
def own_sigint_held(doing: str) -> Iterator[None]:
    """SIGINT is held in the block; one the process raised itself becomes `EnvironmentLimit`.

    OpenBLAS raises SIGINT in its own process when it cannot start its
    threads (``blas_thread_init``): that is a limit of the environment, not an
    interrupt. A SIGINT from elsewhere (Ctrl-C, ``kill -INT``) is delivered
    when the block ends.

    Parameters
    ----------
    doing : str
        What the block does, for the message ("loading OpenCV").

    Yields
    ------
    None
    """
    main_thread = threading.current_thread() is threading.main_thread()
    if not (main_thread and hasattr(signal, "pthread_sigmask") and hasattr(signal, "sigtimedwait")):
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    own = outside = False
    try:
        yield
    finally:
        while (info := signal.sigtimedwait({signal.SIGINT}, 0)) is not None:
            own, outside = own or info.si_pid == os.getpid(), outside or info.si_pid != os.getpid()
        signal.pthread_sigmask(signal.SIG_SETMASK, old)
        if outside:
            signal.raise_signal(signal.SIGINT)   # acted on as any interrupt
    if own:
        raise EnvironmentLimit(f"cannot start a thread while {doing}{address_space_note()}: a library "
                               "(OpenBLAS) could not start its worker threads")


def reading(path: str | os.PathLike[str]) -> tuple[str, ...]:
    """The groups of `load` that reading the image file `path` needs: its format's codec.

    The format is the one `pushbroom.io.read_image` reads from the file's
    suffix (``.png``: OpenCV, none for a small file that pushbroom decodes
    itself, ``.tif``: tifffile, ``.npy``: none); a folder
    (a zarr store, a simulation's output) or another suffix needs every
    codec (``"images"``). Loading one codec instead of three keeps the
    start of a command that reads one file short (docs/edge.md, "Speed").

    Parameters
    ----------
    path : str or os.PathLike
        The input.

    Returns
    -------
    tuple of str
        Keys of `GROUPS`.
    """
    from pushbroom.io import READ_FORMATS, _png

    fmt = READ_FORMATS.get(os.path.splitext(os.fspath(path))[1].lower())
    if fmt is None or os.path.isdir(path):
        return ("images",)
    if fmt == "png" and _png.small_enough(path):
        return ()   # a small PNG: decoded without OpenCV (`pushbroom.io._png`), else OpenCV loads then
    return (fmt,)


def load(*groups: str) -> None:
    """Import the dependencies of `groups` and start their thread pools now.

    Parameters
    ----------
    *groups : str
        Keys of `GROUPS`.

    Raises
    ------
    EnvironmentLimit
        When one cannot be loaded for want of memory, address space or threads
        (`is_limit`); other import errors (a missing extra) are left to the
        checks that name the extra.
    """
    _few_malloc_arenas()
    with _single_threaded_blas():
        for group in groups:
            for module, name in GROUPS[group]:
                with own_sigint_held(f"loading {name}"):
                    _import(module, f"loading {name}")
    try:
        _warm_up(groups)
    except (ImportError, MemoryError, RuntimeError, OSError) as exc:
        if not is_limit(exc):
            raise
        raise EnvironmentLimit(limit_text(exc, while_="starting the worker threads")) from None


def _import(module: str, doing: str) -> None:
    """Import `module` (one that is not installed is left to the checks that name its extra)."""
    try:
        importlib.import_module(module)
    except ModuleNotFoundError as exc:
        if exc.name is None or not module.startswith(exc.name):
            raise
    except (ImportError, MemoryError, RuntimeError, OSError) as exc:
        if not is_limit(exc):
            raise
        raise EnvironmentLimit(limit_text(exc, while_=doing)) from None


# ---------------------------------------------------------------------- the output streams
def stderr_usable() -> bool:
    """Whether stderr is open (``2>&-`` closes it: then no error could be reported)."""
    stream = sys.stderr
    if stream is None:
        return False
    try:
        fd = stream.fileno()
    except (OSError, ValueError, AttributeError):  # a stream of its own (io.StringIO, a test's capture)
        return True
    try:
        os.fstat(fd)
    except OSError:
        return False
    return True


class Results:
    """Stdout while a command runs: its writes, and a failure of them as `ResultsUnwritten`.

    Parameters
    ----------
    stream : text stream
        The real stdout.
    """

    def __init__(self, stream):
        self.stream = stream

    def write(self, text: str) -> int:
        """Write `text` to the stream; an OSError (a full disk) becomes `ResultsUnwritten`.

        Parameters
        ----------
        text : str
            What to write.

        Returns
        -------
        int
            The characters written.
        """
        try:
            return self.stream.write(text)
        except BrokenPipeError:
            raise
        except OSError as exc:
            raise ResultsUnwritten(exc) from None

    def flush(self) -> None:
        """Flush the stream (a failure as in `write`)."""
        try:
            self.stream.flush()
        except BrokenPipeError:
            raise
        except OSError as exc:
            raise ResultsUnwritten(exc) from None

    def isatty(self) -> bool:
        """Whether the stream is a terminal."""
        return self.stream.isatty()

    def fileno(self) -> int:
        """The stream's descriptor."""
        return self.stream.fileno()

    def __getattr__(self, name):
        return getattr(self.stream, name)


__all__ = ["EnvironmentLimit", "GROUPS", "Results", "ResultsUnwritten", "STREAMS_EXIT", "address_space_note",
           "is_limit", "limit_text", "load", "own_sigint_held", "reading", "stderr_usable"]
