"""Stale temporaries: found by their free locks, removed, and their cut-short commits completed.

Part of `pushbroom._shared.atomic` (its module docstring states the policy).
"""

from __future__ import annotations

import json
import os
import stat
import sys
from pathlib import Path

from pushbroom._shared._atomic_fs import (
    _DIR_FLAGS,
    _NOFOLLOW,
    _NONBLOCK,
    _held,
    _lock,
    _lstat_at,
    _open_dir,
    _read_regular,
    _remove_at,
    _rename_at,
    _same,
)
from pushbroom._shared._atomic_names import (
    _JOURNAL,
    _OLD_NAME_KEEP,
    _OLD_TEMP_RE,
    _TEMP_RE,
    _digest,
    _gone,
    _host,
    _inside,
    one_line,
)


def _claim(dfd, entry: str):
    """Open the temporary `entry` of the folder open as `dfd` and try its owner's lock.

    Returns
    -------
    (int or None, bool or None)
        A descriptor of it, and True when the lock was free (it is now held through the descriptor:
        the owner is gone), False when another process holds it, None when the file system has no locks.
        (None, None) for an entry that is not a file or folder (never opened) or cannot be opened.
    """
    try:
        st = _lstat_at(dfd, entry)
    except OSError:
        return None, None
    if st is None:
        return None, None
    if stat.S_ISDIR(st.st_mode):
        flags = _DIR_FLAGS
    elif stat.S_ISREG(st.st_mode):
        flags = os.O_RDONLY | os.O_CLOEXEC | _NONBLOCK
    else:
        return None, None
    try:
        fd = os.open(entry, flags | _NOFOLLOW, dir_fd=dfd)
    except OSError:
        return None, None
    if not _same(st, fd):
        os.close(fd)
        return None, None
    return fd, _lock(fd, wait=False)


def remove_stale(path, *, quiet: bool = False, owner=None) -> list[Path]:
    """Remove the temporaries in the folder of `path` whose owners are gone.

    Parameters
    ----------
    path : str or os.PathLike
        A destination (file or folder); its folder is searched.
    quiet : bool, default False
        Do not report the removals on stderr (a write probe's is never reported).
    owner : path-like, optional
        For a temporary folder of the older naming (below) found for `path`: the output folder whose
        interrupted commit it may hold (default `path`).

    Returns
    -------
    list of Path
        What was removed.

    Notes
    -----
    A temporary (`temp_path`) of any destination in that folder is stale when
    the lock its owner holds on it is free: the owner is gone, whatever its
    PID namespace or host. The other temporaries of one destination that
    carry the same PID and host (a writer's own intermediate copy) count as
    held while one of them is. A stale temporary folder that holds a commit's
    journal is first completed into the folder the journal names (and only
    that one). A temporary of the older naming, ``.NAME.pushbroom-tmp.PID@HOST.TOKEN``
    with no hash, is stale when it is one of `path` and its process, on this
    host, no longer runs; so is a temporary on a file system that refuses
    locks.
    """
    p = Path(path)
    folder = p.parent
    try:
        dfd = _open_dir(folder)
    except OSError:
        return []
    try:
        return _remove_stale_in(dfd, folder, p, quiet=quiet, owner=owner)
    finally:
        os.close(dfd)


#: Seconds for which a temporary whose lock is free but whose named process may live is left alone: its
#: owner takes the lock an instant after creating it (a run in another PID namespace waits this long).
_STALE_GRACE = 10.0


def _young(fd) -> bool:
    """Whether the entry open as `fd` changed less than `_STALE_GRACE` seconds ago."""
    import time

    try:
        return time.time() - os.fstat(fd).st_ctime < _STALE_GRACE
    except OSError:
        return False


def _remove_stale_in(dfd, folder: Path, p: Path, *, quiet: bool, owner) -> list[Path]:
    try:
        entries = os.listdir(dfd)
    except OSError:
        return []
    host, old_prefix = _host(), f".{p.name[:_OLD_NAME_KEEP]}."
    stale, live = [], set()  # (entry, descriptor, pid, (pid, host, hash) or None); keys of held ones
    for entry in entries:
        m = _TEMP_RE.search(entry) if entry.startswith(".") else None
        if m is not None:
            fd, free = _claim(dfd, entry)
            if fd is None:
                continue
            if free is None:  # no locks on this file system: by the PID and host of its name
                free = m.group(2) == host and _gone(int(m.group(1)))
            elif free and int(m.group(1)) != os.getpid() and not (m.group(2) == host and _gone(int(m.group(1)))) \
                    and _young(fd):
                free = False  # made an instant ago by another process, its lock not yet taken: it is starting
            if free:
                stale.append((entry, fd, m.group(1), m.groups()))
            else:
                live.add(m.groups())
                os.close(fd)
            continue
        old = _OLD_TEMP_RE.match(entry, len(old_prefix) - 1) if entry.startswith(old_prefix) else None
        if old is not None and old.group(2) == host and _gone(int(old.group(1))):
            fd, free = _claim(dfd, entry)  # its lock keeps two runs from removing it at once
            if fd is not None and free is False:
                os.close(fd)
            elif fd is not None:
                stale.append((entry, fd, old.group(1), None))
    removed = []
    for entry, fd, pid, key in stale:
        try:
            if key in live or not _same(_lstat_at(dfd, entry), fd):
                continue  # a sibling of a held temporary (its owner lives), or replaced meanwhile
            if stat.S_ISDIR(os.fstat(fd).st_mode) and _lstat_at(fd, _JOURNAL) is not None:
                try:  # a commit cut short: complete it first
                    _complete(dfd, folder, fd, p=p, owner=owner, digest=key and key[2], pid=pid, quiet=quiet)
                except OSError as exc:
                    if not quiet:
                        print(f"pushbroom: could not complete the commit that process {pid} began before it "
                              f"died ({one_line(exc)}); its temporary {str(folder / entry)!r} is left",
                              file=sys.stderr)
                    continue
            _remove_at(dfd, entry)
        except OSError:
            continue
        finally:
            os.close(fd)
        removed.append(folder / entry)
        if not (quiet or entry.startswith("..probe.")):
            print(f"pushbroom: removed the stale temporary {str(folder / entry)!r} of process {pid}, "
                  "which is gone", file=sys.stderr)
    return removed


def _complete(dfd, folder: Path, sfd, *, p: Path, owner, digest, pid: str, quiet: bool) -> None:
    """Finish the commit that the stale temporary folder open as `sfd` (in `folder`, open as `dfd`)
    journals, in the folder its journal names: the one beside it whose absolute path hashes to the
    temporary's `digest`, or the folder it is in (``"inside"``), and only if that is still the folder
    the journal recorded (device and inode). A journal without a destination (the older naming,
    `digest` None) is completed into `owner` (default `p`)."""
    try:
        journal = json.loads((_read_regular(_JOURNAL, dir_fd=sfd) or b"").decode("utf-8"))
        held, names = [str(n) for n in journal["held"]], [str(n) for n in journal["names"]]
    except (ValueError, KeyError, TypeError):
        return
    if any("/" in n or n in ("", ".", "..") for n in held + names):
        return
    try:
        if digest is None:
            shown = Path(owner) if owner is not None else p
            tfd = _open_dir(shown)
        else:
            target = journal.get("target")
            if not isinstance(target, str):
                return
            if journal.get("inside"):
                expected, shown = _digest(os.path.join(target, _inside(Path(target)).name)), folder
                tfd = os.dup(dfd)
            else:
                expected, shown = _digest(target), folder / os.path.basename(target)
                tfd = _open_dir(os.path.basename(target), dir_fd=dfd)
    except OSError:  # its folder is gone: nothing to complete
        return
    try:
        fs = os.fstat(tfd)
        if digest is not None and (expected != digest or [journal.get("dev"), journal.get("ino")]
                                   != [fs.st_dev, fs.st_ino]):
            return  # not the folder this commit was for
        with _held([tfd]):
            if _lstat_at(sfd, _JOURNAL) is None:  # finished meanwhile
                return
            for name in held:  # old outputs the dead commit had still to move out
                if name not in names:
                    _remove_at(tfd, name)
            for name in names:  # a new output still here has not moved: the one in place is old
                if _lstat_at(sfd, name) is not None:
                    _remove_at(tfd, name)
                    _rename_at(sfd, name, tfd, name, shown / name)
            os.unlink(_JOURNAL, dir_fd=sfd)
    finally:
        os.close(tfd)
    if not quiet:
        print(f"pushbroom: completed in {str(shown)!r} the commit that process {pid} began before it died",
              file=sys.stderr)
