"""Checks before the work: can an output file or folder be written at all?

Part of `pushbroom._shared.atomic` (its module docstring states the policy).
"""

from __future__ import annotations

import contextlib
import os
import stat
from pathlib import Path

from pushbroom._shared._atomic_fs import _NOFOLLOW, _lock
from pushbroom._shared._atomic_names import OutputError, OutputExists, temp_path
from pushbroom._shared._atomic_stale import remove_stale


def _exists_error(what: str, path: Path, hint: str) -> OutputExists:
    return OutputExists(f"{what} {str(path)!r} exists; {hint}")


def _named(path) -> Path:
    """`path` as given, or absolute where it has no name of its own (``.``, ``..``, ``/``)."""
    p = Path(os.fspath(path))
    return Path(os.path.abspath(p)) if p.name in ("", ".", "..") else p


def _check_parent(path: Path, what: str) -> Path:
    if os.path.islink(path) and not path.exists():
        raise OutputError(f"{what} {str(path)!r} is a symbolic link to {os.readlink(path)!r}, which does not exist")
    parent = path.parent
    if not parent.exists():
        raise OutputError(f"the folder of {what} {str(path)!r} ({str(parent)!r}) does not exist")
    if not parent.is_dir():
        raise OutputError(f"the folder of {what} {str(path)!r} ({str(parent)!r}) is not a folder")
    return parent


def _kind(mode: int) -> str | None:
    """What a file of `mode` is, when it is neither a regular file, a folder nor a symbolic link."""
    if stat.S_ISREG(mode) or stat.S_ISDIR(mode) or stat.S_ISLNK(mode):
        return None
    for test, kind in ((stat.S_ISFIFO, "a FIFO (named pipe)"), (stat.S_ISSOCK, "a socket"),
                       (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device")):
        if test(mode):
            return kind
    return "a special file"


def _special_at(dfd, name) -> str | None:
    """What the entry `name` (of the folder open as `dfd`, or a path with `dfd` None) is when it is a FIFO,
    socket or device, or a symbolic link to one; None for anything else. Read by ``stat``: nothing is
    opened."""
    try:
        st = os.stat(name, dir_fd=dfd, follow_symlinks=False)
    except (OSError, ValueError):
        return None
    if not stat.S_ISLNK(st.st_mode):
        return _kind(st.st_mode)
    try:
        kind = _kind(os.stat(name, dir_fd=dfd).st_mode)
    except (OSError, ValueError):
        return None
    return None if kind is None else f"a symbolic link to {kind}"


def _special_error(what: str, path: Path, kind: str, entry: Path | None = None) -> OutputError:
    if entry is None:
        return OutputError(f"{what} {str(path)!r} is {kind}, not a regular file; pushbroom neither opens "
                           "nor replaces it: remove it or choose another path")
    return OutputError(f"{what} {str(path)!r} holds {str(entry)!r}, which is {kind}, not a regular file, where "
                       "an output goes; pushbroom neither opens nor replaces it: remove it or choose another folder")


def _refuse_special(dfd, folder: Path, entries, what: str, shown: Path) -> None:
    """Refuse the outputs `entries` of `folder` (open as `dfd`, or None) that are FIFOs, sockets or devices."""
    for name in entries:
        kind = _special_at(dfd, name if dfd is not None else folder / name)
        if kind is not None:
            raise _special_error(what, shown, kind, folder / name)


def _probe(folder: Path, what: str, path: Path) -> None:
    """Create and remove a file in `folder`: can the run write there at all?

    The stale temporaries of the folder are removed first (`remove_stale`;
    a probe left by a process killed between the two steps is an empty file
    of no run's outputs: removed without a word). The probe is locked while
    it exists, as every temporary is.
    """
    remove_stale(folder / ".probe")
    probe = temp_path(folder / ".probe", suffix="")
    try:
        fd = os.open(probe, os.O_RDWR | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC | _NOFOLLOW, 0o666)
    except OSError as exc:
        raise OutputError(f"cannot write {what} {str(path)!r}: {exc.strerror or exc} (folder {str(folder)!r})") \
            from None
    try:
        _lock(fd, wait=False)
        with contextlib.suppress(FileNotFoundError):  # taken for a stale one in the instant before its lock
            os.unlink(probe)
    except OSError as exc:
        raise OutputError(f"cannot write {what} {str(path)!r}: {exc.strerror or exc} (folder {str(folder)!r})") \
            from None
    finally:
        os.close(fd)


def check_file(path, *, what: str = "path", overwrite: bool = False,
               hint: str = "pass overwrite=True to replace it") -> Path:
    """Check, before any work, that the file `path` can be written.

    Refuses a dangling symbolic link, a missing folder, a folder where the
    file should be, a FIFO, socket or device there (or a symbolic link to
    one; even with `overwrite`, and without opening it), an existing file
    without `overwrite`, and a folder the process cannot create files in.
    Messages name `what` and `path`.

    Returns
    -------
    Path

    Raises
    ------
    OutputExists
        If `path` exists and `overwrite` is False.
    OutputError
        For every other reason it cannot be written.
    """
    p = _named(path)
    parent = _check_parent(p, what)
    kind = _special_at(None, p)
    if kind is not None:
        raise _special_error(what, p, kind)
    if p.is_dir():
        raise OutputError(f"{what} {str(p)!r} is a folder; a file is written there")
    if os.path.lexists(p) and not overwrite:
        raise _exists_error(what, p, hint)
    _probe(parent, what, p)
    return p


def check_folder(path, *, what: str = "path", overwrite: bool = False, names=(), previous=None,
                 hint: str = "pass overwrite=True to replace them") -> Path:
    """Check, before any work, that the outputs `names` can be committed into the folder `path`.

    Refuses a dangling symbolic link, a missing parent, a file where the
    folder should be, a folder where any of `names` or a previous run's
    outputs (``previous(path)``) is a FIFO, socket or device (even with
    `overwrite`; never opened), a folder that already holds any of them
    without `overwrite`, and a place the process cannot create files in.

    Returns
    -------
    Path

    Raises
    ------
    OutputExists, OutputError
        As in `check_file`.
    """
    p = _named(path)
    parent = _check_parent(p, what)
    if p.exists() and not p.is_dir():
        raise OutputError(f"{what} {str(p)!r} exists and is not a folder")
    if p.is_dir():
        held = _ours(p, names, previous)
        _refuse_special(None, p, held, what, p)
        if held and not overwrite:
            raise OutputExists(f"{what} {str(p)!r} already holds {', '.join(held)}; {hint}")
        _probe(p, what, p)  # an existing folder is written into; its parent need not be writable
        return p
    _probe(parent, what, p)
    return p


def _ours(folder: Path, names, previous, *, listing=None) -> list[str]:
    """Entries of `folder` (listed through the descriptor `listing` if given) that a commit of `names`
    replaces: `names` and the previous run's outputs."""
    try:
        present = set(os.listdir(folder if listing is None else listing))
    except OSError:
        return []
    listed = set(previous(folder)) if previous is not None else set()
    return sorted(present & (listed | set(names)))
