"""SIGTERM, SIGINT, SIGHUP and SIGQUIT as a `Terminated` exception, held back during a commit's renames.

Part of `pushbroom._shared.atomic` (its module docstring states the policy).
"""

from __future__ import annotations

import contextlib
import signal
import sys


class Terminated(BaseException):
    """SIGTERM, SIGINT, SIGHUP or SIGQUIT arrived (see `handle_termination`); `signum` says which."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


_critical = 0
_pending: int | None = None
_requested: int | None = None


#: The signals `handle_termination` turns into `Terminated` (those this platform has).
_SIGNALS = tuple(getattr(signal, name) for name in ("SIGTERM", "SIGINT", "SIGHUP", "SIGQUIT") if hasattr(signal, name))


def _on_signal(signum, frame):
    global _pending, _requested
    if _requested is not None:  # the first is being acted on (cleanup runs): a second changes nothing
        return
    _requested = signum  # remembered: a raise inside a callback Python ignores must not be lost
    if _critical:
        _pending = signum  # delivered when the commit is done
        return
    raise Terminated(signum)


@contextlib.contextmanager
def _commit_section():
    """Hold back `Terminated` while the renames of a commit run; never start a commit after one."""
    global _critical, _pending
    if _requested is not None and not _critical:
        raise Terminated(_requested)
    _critical += 1
    try:
        yield
    finally:
        _critical -= 1
        if not _critical and _pending is not None:
            signum, _pending = _pending, None
            raise Terminated(signum)


def _quiet_unraisable(hook):
    """An unraisable-exception hook that drops `Terminated` (raised where Python cannot propagate it)."""
    def unraisable(info):
        if not isinstance(info.exc_value, Terminated):
            hook(info)
    return unraisable


@contextlib.contextmanager
def handle_termination():
    """Within the block, SIGTERM, SIGINT, SIGHUP and SIGQUIT raise `Terminated` (main thread only; else a no-op).

    Cleanup code (``finally``, context managers) then runs, so the run's
    temporaries are removed; a commit in progress completes first. Only the
    first signal counts: those that follow while it is acted on are ignored,
    so the cleanup is never cut short. A signal that is ignored when the
    block starts (``nohup``, a background job) stays ignored.

    On leaving the block the previous handlers are restored; when it is left
    by a termination, those signals are ignored instead, since the process
    is on its way out (its exit status is the first signal's).
    """
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    global _requested
    _requested = None
    saved = {}
    for s in _SIGNALS:
        if signal.getsignal(s) is not signal.SIG_IGN:
            saved[s] = signal.signal(s, _on_signal)
    hook, sys.unraisablehook = sys.unraisablehook, _quiet_unraisable(sys.unraisablehook)
    try:
        yield
        if _requested is not None:  # arrived where it could not be raised: stop now
            raise Terminated(_requested)
    finally:
        ending = _requested is not None
        for s, handler in saved.items():
            signal.signal(s, signal.SIG_IGN if ending else handler)
        sys.unraisablehook = hook
        _requested = None
