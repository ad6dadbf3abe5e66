"""The thread count and block sizes the engine runs with, passed down with the plan.

One `Resources` value travels with a `pushbroom.simulation._engine.plan.Plan`;
`use` makes it the current one for the duration of a run (a context
variable, so concurrent runs on other threads keep theirs), and the engine's
transforms read `workers` and `block_elements` at call time. The engine's own
thread pools (`on_cores`, the guard-off run's read-ahead) and the chunked
engine's dask tasks (`bound`) carry the caller's value into their threads.

>>> with use(Resources(workers=1, block_elements=4096)):
...     workers(), block_elements()
(1, 4096)
>>> workers()
-1
"""

from __future__ import annotations

import contextlib
import contextvars
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

__all__ = ["Resources", "use", "current", "workers", "block_elements", "bound"]


@dataclass(frozen=True)
class Resources:
    """Threads and block sizes of one run.

    Parameters
    ----------
    workers : int, default -1
        Worker threads of each ``scipy.fft`` call (-1: every core).
    block_elements : int, default 2**20
        Entries of a block of rows (or columns) processed at once where a
        full-size temporary would otherwise be needed: bounds the memory of
        H(w), of the folds' and of the chirp-z transforms' work arrays.
    batch_elements : int, default 2**22
        Entries of the temporaries of one batch of rows inside a task of the
        chunked engine (its FFT buffers): about 32 MB in complex64.
    """

    workers: int = -1
    block_elements: int = 1 << 20
    batch_elements: int = 1 << 22

    def __post_init__(self) -> None:
        if int(self.workers) != self.workers or self.workers == 0 or self.workers < -1:
            raise ValueError(f"workers must be -1 or a positive integer, got {self.workers!r}")
        for name in ("block_elements", "batch_elements"):
            v = getattr(self, name)
            if int(v) != v or v < 1:
                raise ValueError(f"{name} must be a positive integer, got {v!r}")


_CURRENT: contextvars.ContextVar[Resources] = contextvars.ContextVar("pushbroom_resources", default=Resources())


def current() -> Resources:
    """The resources of the run on this thread (the defaults outside a run)."""
    return _CURRENT.get()


def workers() -> int:
    """``scipy.fft`` worker threads of the current run."""
    return _CURRENT.get().workers


def block_elements() -> int:
    """Block size (entries) of the current run's bounded-memory loops."""
    return _CURRENT.get().block_elements


@contextlib.contextmanager
def use(resources: Resources | None) -> Iterator[Resources]:
    """Within the block, `resources` are the current ones on this thread (None: leave them)."""
    if resources is None:
        yield current()
        return
    token = _CURRENT.set(resources)
    try:
        yield resources
    finally:
        _CURRENT.reset(token)


class _Bound:
    """`fn` run with fixed resources; picklable, and named as `fn` (dask names its tasks by it)."""

    def __init__(self, fn: Callable[..., Any], resources: Resources):
        self.fn, self.resources = fn, resources
        self.__name__ = getattr(fn, "__name__", type(fn).__name__)

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        with use(self.resources):
            return self.fn(*args, **kwargs)


def bound(fn: Callable[..., Any], resources: Resources | None = None) -> Callable[..., Any]:
    """`fn` that runs with `resources` (default: the current ones) wherever it is called.

    Parameters
    ----------
    fn : callable
        The work handed to another thread or process (a thread pool, a dask task).
    resources : Resources, optional
        What it runs with (default: the caller's current resources).

    Returns
    -------
    callable
        Picklable, so a distributed worker gets the value too; named as `fn`.
    """
    return _Bound(fn, current() if resources is None else resources)
