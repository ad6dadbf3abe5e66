"""Atomic, exclusive outputs: the one mechanism behind every file pushbroom writes.

Every writer of the library (`pushbroom.io.write_image`, the GeoTIFF, zarr,
plot and report writers) and every command of the CLI commits its outputs
through this module, so they share one policy:

* **Nothing partial.** Outputs are written under temporary names beside their
  destination and renamed into place only when complete. A failed, killed
  or interrupted run leaves the destination as it was.
* **Exclusive.** Without ``overwrite`` an existing output is an error, decided
  at the moment of the commit under a lock, so of two runs racing for one
  destination exactly one wins; the other gets `OutputExists`.
* **Overwrite never mixes two runs.** The commit of a folder holds a lock on
  it; the previous run's outputs (the names its manifest lists, given by the
  caller) are moved out and the new ones in, so the folder holds one run's
  outputs, never a blend. Files the manifest does not list (the user's own)
  are left alone.
* **Only files and folders are replaced.** A FIFO, socket or device where an
  output (or a manifest) would be is refused, even with ``overwrite``, and is
  never opened: its type is read with ``lstat`` first.
* **The commit goes where the check looked.** The folders of the outputs are
  opened at the check and the commit's renames are made relative to those
  descriptors; a folder replaced meanwhile (by a symbolic link to another
  one, say) is refused, and a swap during the renames cannot redirect them.
* **Stale temporaries are recognised by a lock.** A temporary's name,
  ``.NAME.pushbroom-tmp.PID@HOST.HASH.TOKEN[.ext]``, identifies its
  destination (``HASH``: of the destination's absolute path; ``NAME`` is
  cut to keep the whole within 255 bytes); it is a folder (a file's
  temporary is a file inside one) on which its owner holds an exclusive
  ``flock`` for as long as it lives. Any later run writing into that folder
  removes the temporaries whose lock is free (their owner is gone, whatever
  its PID namespace or host) and says so on stderr. No lock file is ever
  created: commits lock the folders themselves.
* **The user's umask.** Files are created with mode 0666 and folders with
  0777, both less the umask, as any program's ordinary files are.
* **Errors name the user's path.** An I/O error (full disk, read-only file
  system, quota, file size limit) becomes one `OutputError` (an `OSError`)
  naming the destination, never the hidden temporary.

Termination: `handle_termination` (used by the command line) turns SIGTERM,
SIGINT and SIGHUP into a `Terminated` exception, so temporaries are removed
on the way out; during the few renames of a commit the signal is held back
until the commit is complete, and further signals are ignored while the
first is acted on. A SIGKILL leaves its temporaries, which the next run
removes as stale; one that lands within the renames of a folder's commit
leaves a journal (naming the destination) in the temporary folder, and the
next run into that folder completes that commit before anything else, so
the folder holds the killed run's outputs whole, never a part of them.

Everything here is POSIX (``fcntl.flock``, descriptors of folders); where
the file system refuses locks, a temporary's owner is judged by the PID and
host of its name instead.
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import json
import os
import re
import secrets
import shutil
import signal
import socket
import stat
import sys
from pathlib import Path

try:  # POSIX advisory locks
    import fcntl
except ImportError:  # pragma: no cover - not POSIX: no locks, owners judged by PID and host
    fcntl = None

__all__ = [
    "OutputError", "OutputExists", "OutputFiles", "OutputFolder", "OutputTree", "Terminated",
    "check_file", "check_folder", "handle_termination", "manifest_names", "remove_stale", "temp_path",
]

_TAG = "pushbroom-tmp"
#: Longest file name, bytes (of ``os.fsencode``), that file systems take.
_NAME_MAX = 255
#: Hex digits of the destination's hash (sha256 of its absolute path) in a temporary's name.
_HASH_HEX = 12
#: Longest suffix (extension) of a destination kept in its temporary names, bytes; a longer one is dropped.
_SUFFIX_KEEP = 32
#: Temporary names: ``.NAME.pushbroom-tmp.PID@HOST.HASH.TOKEN[.ext]`` (NAME cut to fit in 255 bytes).
_TEMP_RE = re.compile(r"\.pushbroom-tmp\.(\d+)@([A-Za-z0-9-]+)\.([0-9a-f]{12})\.[0-9a-f]{8}(?:\.[^.]*)?\Z")
#: Temporary names without a hash, ``.NAME.pushbroom-tmp.PID@HOST.TOKEN[.ext]`` (NAME: at most the first
#: `_OLD_NAME_KEEP` characters), held by no lock: judged by their PID and host, for the destination they name.
_OLD_TEMP_RE = re.compile(r"\.pushbroom-tmp\.(\d+)@([A-Za-z0-9-]+)\.[0-9a-f]{8}(?![0-9a-f])")
_OLD_NAME_KEEP = 120
#: Largest manifest or journal read, bytes (a larger file is no manifest of pushbroom's).
_READ_LIMIT = 1 << 24


class OutputError(OSError):
    """An output cannot be written: one line naming the user's path."""


class OutputExists(FileExistsError, ValueError):
    """An output exists and overwriting was not asked for (also a ValueError, as the writers documented)."""


class Terminated(BaseException):
    """SIGTERM or SIGINT arrived (see `handle_termination`); `signum` says which."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


# ---------------------------------------------------------------------- temporary names
def _host() -> str:
    return re.sub(r"[^A-Za-z0-9-]", "-", socket.gethostname())[:64] or "host"


def _digest(path) -> str:
    """The hash that identifies the destination `path` in its temporaries' names."""
    return hashlib.sha256(os.fsencode(os.path.abspath(path))).hexdigest()[:_HASH_HEX]


def _cut(name: str, room: int) -> str:
    """The longest start of `name` whose file-system encoding takes at most `room` bytes."""
    used = 0
    for k, ch in enumerate(name):
        used += len(os.fsencode(ch))
        if used > room:
            return name[:k]
    return name


#: The destination's name of each temporary name this process made (for messages), newest last.
_SHOWN: dict[str, str] = {}


def temp_path(path, *, suffix: str | None = None) -> Path:
    """A fresh temporary name beside `path`: ``.NAME.pushbroom-tmp.PID@HOST.HASH.TOKEN`` + `suffix`.

    ``HASH`` identifies the destination (12 hex digits of the sha256 of its
    absolute path), so two destinations never share a temporary's name,
    however long a start their names share; ``NAME`` is the destination's
    name, cut (at a character) so that the whole name takes at most 255
    bytes.

    Parameters
    ----------
    path : str or os.PathLike
        The destination.
    suffix : str, optional
        Ends the name; default the suffix of `path` (writers that choose the
        format by the extension see the right one). One longer than 32 bytes
        is dropped.

    Returns
    -------
    Path
        In the folder of `path`; nothing is created.

    Examples
    --------
    >>> t = temp_path("/data/out/charge.exr")
    >>> t.parent, t.name.startswith(".charge.exr.pushbroom-tmp."), t.suffix
    (PosixPath('/data/out'), True, '.exr')
    """
    p = Path(path)
    suffix = p.suffix if suffix is None else suffix
    if len(os.fsencode(suffix)) > _SUFFIX_KEEP:
        suffix = ""
    tail = f".{_TAG}.{os.getpid()}@{_host()}.{_digest(p)}.{secrets.token_hex(4)}{suffix}"
    name = f".{_cut(p.name, _NAME_MAX - 1 - len(os.fsencode(tail)))}{tail}"
    _SHOWN[name] = p.name
    while len(_SHOWN) > 4096:
        del _SHOWN[next(iter(_SHOWN))]
    return p.parent / name


def _gone(pid: int) -> bool:
    """Whether process `pid` (on this host) no longer runs (a zombie counts as gone)."""
    if pid == os.getpid():
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    except OSError:  # exists, another user's
        return False
    try:
        with open(f"/proc/{pid}/stat", encoding="ascii", errors="replace") as f:
            return f.read().rsplit(")", 1)[-1].split()[0] == "Z"
    except (OSError, IndexError):
        return False


# ---------------------------------------------------------------------- descriptors and locks
_DIR_FLAGS = os.O_RDONLY | getattr(os, "O_DIRECTORY", 0) | getattr(os, "O_CLOEXEC", 0)
_NOFOLLOW = getattr(os, "O_NOFOLLOW", 0)
#: Opening a file that may be a FIFO or a terminal never waits for a writer nor takes the terminal.
_NONBLOCK = getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_NOCTTY", 0)


def _open_dir(path, *, dir_fd=None, follow: bool = True) -> int:
    """A descriptor of the folder `path` (relative to the folder `dir_fd`); a final symbolic link is
    followed unless not `follow`."""
    return os.open(path, _DIR_FLAGS | (0 if follow else _NOFOLLOW), dir_fd=dir_fd)


def _same(st, fd) -> bool:
    """Whether the status `st` (None: nothing there) is that of the file open as `fd`."""
    if st is None:
        return False
    fs = os.fstat(fd)
    return (st.st_dev, st.st_ino) == (fs.st_dev, fs.st_ino)


def _lstat_at(dfd, name):
    """``lstat`` of `name` in the folder open as `dfd`; None if nothing is there."""
    try:
        return os.stat(name, dir_fd=dfd, follow_symlinks=False)
    except FileNotFoundError:
        return None


def _lock(fd, *, wait: bool = True):
    """Take an exclusive ``flock`` on `fd`: True when taken, False when another holds it (only without
    `wait`), None when the file system has no such locks."""
    if fcntl is None:  # pragma: no cover - not POSIX
        return None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | (0 if wait else fcntl.LOCK_NB))
    except BlockingIOError:
        return False
    except OSError as exc:
        return False if exc.errno in (errno.EAGAIN, errno.EWOULDBLOCK) else None
    return True


def _unlock(fd) -> None:
    if fcntl is not None:
        with contextlib.suppress(OSError):
            fcntl.flock(fd, fcntl.LOCK_UN)


#: The temporaries this process owns: (device, inode) -> the descriptor that holds their lock.
_OWNED: dict[tuple[int, int], int] = {}


def _own(fd) -> int:
    st = os.fstat(fd)
    _OWNED[(st.st_dev, st.st_ino)] = fd
    return fd


def _disown(fd) -> None:
    """Close the descriptor `fd` of a temporary this process owns: its lock goes."""
    if fd is None:
        return
    for key in [k for k, v in list(_OWNED.items()) if v == fd]:
        del _OWNED[key]
    with contextlib.suppress(OSError):
        os.close(fd)


@contextlib.contextmanager
def _held(fds):
    """Hold the commit locks of the folders open as `fds`: a ``flock`` on each folder itself (each once,
    in the order of their inodes, so two writers never deadlock). No lock file is made. A temporary
    folder of this process (a writer committing its own file inside it) is already locked by its
    owner's lock, and locked again by nobody else: it is not locked twice."""
    unique = {}
    for fd in fds:
        st = os.fstat(fd)
        if (st.st_dev, st.st_ino) not in _OWNED:
            unique.setdefault((st.st_dev, st.st_ino), fd)
    taken = []
    try:
        for key in sorted(unique):
            _lock(unique[key])
            taken.append(unique[key])
        yield
    finally:
        for fd in reversed(taken):
            _unlock(fd)


def _fd_path(fd) -> str | None:
    """``/proc/self/fd/N``: a path that leads to the folder open as `fd` itself, not by its name (None
    where the kernel offers none)."""
    path = f"/proc/self/fd/{fd}"
    try:
        return path if _same(os.stat(path), fd) else None
    except OSError:
        return None


def _rename_at(sfd, src: str, dfd, dst: str, shown) -> None:
    """Rename the entry `src` of the folder open as `sfd` to `dst` of the folder open as `dfd`.

    Both are reached through the descriptors, never through the folders' names, so a folder swapped
    meanwhile cannot redirect the rename: by their ``/proc/self/fd`` paths where the kernel offers them
    (a two-argument `os.rename`, the call the fault tests intercept), else by ``src_dir_fd`` and
    ``dst_dir_fd``. An error names `shown`.
    """
    sp, dp = _fd_path(sfd), _fd_path(dfd)
    try:
        if sp is not None and dp is not None:
            os.rename(f"{sp}/{src}", f"{dp}/{dst}")
        else:
            os.rename(src, dst, src_dir_fd=sfd, dst_dir_fd=dfd)
    except OSError as exc:
        raise type(exc)(exc.errno, exc.strerror, str(shown)) from None


def _remove_at(dfd, name: str) -> None:
    """Remove the entry `name` of the folder open as `dfd`: a folder with all it holds, a symbolic link
    (not what it leads to), a file; nothing is opened but folders."""
    st = _lstat_at(dfd, name)
    if st is None:
        return
    if stat.S_ISDIR(st.st_mode):
        shutil.rmtree(name, dir_fd=dfd)
    else:
        os.unlink(name, dir_fd=dfd)


def _create(dfd, name_of, *, folder: bool, mode: int) -> tuple[str, int]:
    """Create a temporary named ``name_of()`` in the folder open as `dfd` and take its owner's lock.

    Returns
    -------
    (str, int)
        Its name and a descriptor of it: the lock lasts while that is open. A temporary that another run
        took for a stale one in the instant before it was locked, and removed, is noticed (its name no
        longer leads to the locked entry) and another is made.
    """
    while True:
        name = name_of()
        if folder:
            os.mkdir(name, mode, dir_fd=dfd)
            try:
                fd = _open_dir(name, dir_fd=dfd, follow=False)
            except FileNotFoundError:
                continue
            except BaseException:
                with contextlib.suppress(OSError):
                    os.rmdir(name, dir_fd=dfd)
                raise
        else:
            fd = os.open(name, os.O_RDWR | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC | _NOFOLLOW, mode, dir_fd=dfd)
        try:
            _lock(fd)
            if _same(_lstat_at(dfd, name), fd):
                return name, _own(fd)
        except BaseException:
            os.close(fd)
            with contextlib.suppress(OSError):
                _remove_at(dfd, name)
            raise
        os.close(fd)


def _read_regular(name, *, dir_fd=None, limit: int = _READ_LIMIT) -> bytes | None:
    """The bytes of the regular file `name` (relative to the folder `dir_fd`), None for anything else.

    Its type is read first (``stat``, which opens nothing): a FIFO, socket or device is never opened,
    and one swapped in before the opening is opened without waiting and refused. Larger than `limit`
    bytes, or unreadable: None.
    """
    try:
        st = os.stat(name, dir_fd=dir_fd)
    except (OSError, ValueError):
        return None
    if not stat.S_ISREG(st.st_mode) or st.st_size > limit:
        return None
    try:
        fd = os.open(name, os.O_RDONLY | os.O_CLOEXEC | _NONBLOCK, dir_fd=dir_fd)
    except (OSError, ValueError):
        return None
    try:
        if not _same(st, fd):
            return None
        chunks, size = [], 0
        while True:
            chunk = os.read(fd, 1 << 20)
            if not chunk:
                return b"".join(chunks)
            size += len(chunk)
            if size > limit:
                return None
            chunks.append(chunk)
    except OSError:
        return None
    finally:
        os.close(fd)


# ---------------------------------------------------------------------- stale temporaries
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
                              f"died ({_one_line(exc)}); its temporary {str(folder / entry)!r} is left",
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


#: The journal a folder's commit writes into its temporary folder before its first rename.
_JOURNAL = ".pushbroom-commit.json"


def _inside(folder: Path) -> Path:
    """The name, inside an existing output folder, of its temporaries where its parent is read-only:
    ``folder/.pushbroom-run.pushbroom-tmp.*``."""
    return folder / "pushbroom-run"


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


# ---------------------------------------------------------------------- signals
_critical = 0
_pending: int | None = None
_requested: int | None = None


#: The signals `handle_termination` turns into `Terminated` (those this platform has).
_SIGNALS = tuple(getattr(signal, name) for name in ("SIGTERM", "SIGINT", "SIGHUP") if hasattr(signal, name))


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
    """Within the block, SIGTERM, SIGINT and SIGHUP raise `Terminated` (main thread only; else a no-op).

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


# ---------------------------------------------------------------------- checks before the work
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


_TEMP_IN_TEXT = re.compile(
    r"\.([^/\\'\"]+?)\.pushbroom-tmp\.\d+@[A-Za-z0-9-]+\.(?:[0-9a-f]{12}\.)?[0-9a-f]{8}[^/\\'\"\s]*")


_SHORT_WRITE = re.compile(r"\d+ requested and \d+ written")


def _untemp(text: str, temps: dict) -> str:
    """`text` with temporary folders and names replaced by the destinations they stand for."""
    for tmp, dest in temps.items():
        text = text.replace(str(tmp), str(dest))
    return _TEMP_IN_TEXT.sub(lambda m: _SHOWN.get(m.group(0), m.group(1)), text)


def _translate(exc: OSError, temps: dict, default: Path) -> OSError:
    """`exc` as one line naming the user's path instead of a temporary."""
    if isinstance(exc, (OutputError, OutputExists)):
        return type(exc)(_untemp(_one_line(str(exc)), temps))
    filename = getattr(exc, "filename", None)
    user = default if filename is None else Path(_untemp(str(filename), temps))
    text = os.strerror(exc.errno) if exc.errno else _untemp(_one_line(str(exc)), temps)
    if _SHORT_WRITE.fullmatch(text):  # numpy's report of a write the file system cut short
        text = f"short write ({text}): the disk is full or a file size limit was reached"
    return OutputError(f"cannot write {str(user)!r}: {text}")


# ---------------------------------------------------------------------- files
class OutputFiles:
    """A set of files written under temporary names and committed together.

    Checks every destination at once (`check_file`), removes stale
    temporaries and reserves one temporary per destination; `temp` gives it
    to a writer; `commit` moves all into place under locks, exclusively
    unless `overwrite`; leaving the block without `commit` (or on an error)
    removes the temporaries. Inside the block an `OSError` becomes an
    `OutputError` naming the destination.

    A destination's temporary is a file inside a hidden temporary folder
    beside it (``.NAME.pushbroom-tmp.PID@HOST.HASH.TOKEN/.NAME.pushbroom-tmp.ext``,
    the destination's extension kept), and the owner's lock is on that
    folder: a writer may replace the file (write it through a temporary of
    its own) without losing the lock. Files a writer leaves beside it
    (GDAL's side files) go with the folder.

    Parameters
    ----------
    paths : sequence of path-like
        The destinations (different files).
    overwrite : bool, default False
        Replace existing destinations.
    what : str or sequence of str, optional
        How the messages call each destination (an option name, "path").
    hint : str
        What an "exists" error suggests.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> with OutputFiles([d / "a.txt"]) as out:
    ...     _ = out.temp(d / "a.txt").write_text("hello")
    ...     _ = out.commit()
    >>> sorted(p.name for p in d.iterdir()), (d / "a.txt").read_text()
    (['a.txt'], 'hello')
    """

    def __init__(self, paths, *, overwrite: bool = False, what=None,
                 hint: str = "pass overwrite=True to replace it"):
        self.paths = [_named(p) for p in paths]
        whats = [what or "path"] * len(self.paths) if what is None or isinstance(what, str) else list(what)
        if len({os.path.abspath(p) for p in self.paths}) != len(self.paths):
            raise ValueError(f"the outputs must be different files, got {[str(p) for p in self.paths]}")
        self.overwrite, self.hint, self.what = bool(overwrite), hint, dict(zip(self.paths, whats))
        for p in self.paths:
            check_file(p, what=self.what[p], overwrite=self.overwrite, hint=hint)
        self._temps: dict[Path, Path] = {}
        self._locks: dict[Path, int] = {}  # destination -> its temporary folder (whose lock is the owner's)
        self._dirs: dict[Path, int] = {}   # destination -> its folder, opened at the check
        self.committed = False
        try:
            opened: dict[str, int] = {}
            for p in self.paths:
                try:
                    key = os.path.abspath(p.parent)
                    if key not in opened:
                        opened[key] = _open_dir(p.parent)
                    dfd = self._dirs[p] = opened[key]
                    remove_stale(p)
                    name, self._locks[p] = _create(dfd, lambda p=p: temp_path(p, suffix="").name, folder=True,
                                                   mode=0o700)
                    self._temps[p] = p.parent / name / _part_name(p)
                    os.close(os.open(self._temps[p].name, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC | _NOFOLLOW,
                                     0o666, dir_fd=self._locks[p]))
                except OSError as exc:
                    raise OutputError(f"cannot write {self.what[p]} {str(p)!r}: {exc.strerror or exc}") from None
        except BaseException:
            self.discard()
            raise

    def temp(self, path) -> Path:
        """The temporary that stands for the destination `path` until the commit."""
        return self._temps[_named(path)]

    def commit(self) -> list[Path]:
        """Move every temporary into place (exclusively unless `overwrite`); returns the destinations.

        Under the locks of the destinations' folders, through the descriptors
        opened at the check: a folder whose path leads elsewhere now is
        refused (`OutputError`), and so is a FIFO, socket or device that
        appeared at a destination.
        """
        with _held(self._dirs.values()), _commit_section():
            for p in self.paths:
                _unmoved(p.parent, self._dirs[p], self.what[p], p)
                kind = _special_at(self._dirs[p], p.name)
                if kind is not None:
                    raise _special_error(self.what[p], p, kind)
            if not self.overwrite:
                for p in self.paths:
                    if _lstat_at(self._dirs[p], p.name) is not None:
                        raise _exists_error(self.what[p], p, self.hint)
            done = []
            try:
                for p in self.paths:
                    t, at = self._temps[p].name, {"src_dir_fd": self._locks[p], "dst_dir_fd": self._dirs[p]}
                    if self.overwrite:
                        os.replace(t, p.name, **at)
                    else:
                        try:
                            os.link(t, p.name, **at)  # fails if p appeared meanwhile: never clobber
                        except FileExistsError:
                            raise _exists_error(self.what[p], p, self.hint) from None
                        except OSError:  # a file system without hard links: the lock keeps it exclusive
                            if _lstat_at(self._dirs[p], p.name) is not None:
                                raise _exists_error(self.what[p], p, self.hint) from None
                            os.replace(t, p.name, **at)
                    done.append(p)
            except BaseException:
                if not self.overwrite:  # all or nothing: take back what this commit created
                    for p in done:
                        with contextlib.suppress(OSError):
                            os.unlink(p.name, dir_fd=self._dirs[p])
                raise
        self.committed = True
        self.discard()
        return list(self.paths)

    def discard(self) -> None:
        """Remove the temporaries (and release the folders)."""
        for p in self._temps:
            dfd, tfd = self._dirs.get(p), self._locks.get(p)
            if dfd is not None and tfd is not None:  # by its name, which is this run's alone
                shutil.rmtree(self._temps[p].parent.name, dir_fd=dfd, ignore_errors=True)
        self._temps.clear()
        for fd in self._locks.values():
            _disown(fd)
        for fd in set(self._dirs.values()):
            with contextlib.suppress(OSError):
                os.close(fd)
        self._locks.clear()
        self._dirs.clear()

    def __enter__(self):
        return self

    def __exit__(self, et, ev, tb):
        temps = dict(self._temps)
        self.discard()
        if isinstance(ev, OSError):
            raise _translate(ev, {t: p for p, t in temps.items()}, self.paths[0]) from None
        return False


def _part_name(p: Path) -> str:
    """The name of the file that stands for the destination `p` inside its temporary folder,
    ``.NAME.pushbroom-tmp.ext`` (within 255 bytes; no temporary's name of its own)."""
    suffix = p.suffix if len(os.fsencode(p.suffix)) <= _SUFFIX_KEEP else ""
    tail = f".{_TAG}{suffix}"
    return f".{_cut(p.name, _NAME_MAX - 1 - len(os.fsencode(tail)))}{tail}"


def _unmoved(path: Path, fd, what: str, shown: Path) -> None:
    """Refuse a commit when the folder `path` no longer leads to the folder open as `fd` since the check."""
    try:
        st = os.stat(path)
    except OSError:
        st = None
    if not _same(st, fd):
        which = "it" if Path(path) == Path(shown) else f"its folder {str(path)!r}"
        raise OutputError(f"{what} {str(shown)!r} was not written: {which} was moved or replaced during the run")


# ---------------------------------------------------------------------- folders
class OutputFolder:
    """Outputs written into a temporary folder and committed into the folder `path` together.

    Checks `path` before the work (`check_folder`), removes stale
    temporaries and creates the temporary folder `tmp`; the writer puts its
    files there (`file`); `commit` moves them into `path` under a lock: a
    missing `path` is created by one rename of the whole folder, an existing
    one receives the files (the previous run's outputs, as `previous` lists
    them, are moved out first with `overwrite`, refused without), after a
    journal that lets the next run complete a commit killed half-way. Files
    of `path` that neither `names` nor `previous` lists stay. Leaving the
    block without `commit` removes `tmp`; inside it an `OSError` becomes an
    `OutputError` naming the destination.

    `tmp` is made beside `path`, so `path` is untouched until the commit;
    only when `path` exists and its parent is read-only does it go inside
    `path` (hidden, ``.pushbroom-run.pushbroom-tmp.*``).

    Parameters
    ----------
    path : path-like
        The output folder.
    overwrite : bool, default False
    names : sequence of str, optional
        The outputs the run will write, for the check before the work.
    previous : callable, optional
        ``previous(folder) -> iterable of str``: the names a previous run
        wrote there (read from its manifest).
    what, hint : str
        How messages call the folder; what an "exists" error suggests.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> d = pathlib.Path(tempfile.mkdtemp()) / "out"
    >>> with OutputFolder(d, names=["a.txt"]) as out:
    ...     _ = out.file("a.txt").write_text("hello")
    ...     _ = out.commit(["a.txt"])
    >>> sorted(p.name for p in d.iterdir())
    ['a.txt']
    """

    def __init__(self, path, *, overwrite: bool = False, names=(), previous=None, what: str = "path",
                 hint: str = "pass overwrite=True to replace them"):
        self.target = _named(path)
        self.overwrite, self.previous, self.what, self.hint = bool(overwrite), previous, what, hint
        check_folder(self.target, what=what, overwrite=overwrite, names=names, previous=previous, hint=hint)
        self._abs = Path(os.path.abspath(self.target))  # what the temporaries' names and the journal identify
        self._pfd = self._tfd = self._home = self._tmp_fd = self._trash_fd = None
        self.tmp: Path | None = None
        self._tmp_seen: Path | None = None
        self._current = None
        self._journaled = False
        try:
            self._open()
        except BaseException:
            self._close()
            raise

    def _open(self) -> None:
        """Open the folders (the parent, and `path` if it exists) and make the temporary folder."""
        target, what = self.target, self.what
        try:
            self._pfd = _open_dir(target.parent)
            if target.is_dir():
                self._tfd = _open_dir(target.name, dir_fd=self._pfd) if target.name else _open_dir(target)
        except OSError as exc:
            raise OutputError(f"cannot write {what} {str(target)!r}: {exc.strerror or exc}") from None
        remove_stale(target)
        if self._tfd is not None:
            remove_stale(_inside(target), owner=target)
        try:  # beside the folder: it stays untouched until the commit
            name, self._tmp_fd = _create(self._pfd, lambda: temp_path(self._abs, suffix="").name,
                                         folder=True, mode=0o777)
            self._home, self.tmp = self._pfd, target.parent / name
        except OSError as exc:
            if self._tfd is None:
                raise OutputError(f"cannot write {what} {str(target)!r}: {exc.strerror or exc}") from None
            try:  # a read-only parent: inside, hidden
                name, self._tmp_fd = _create(self._tfd, lambda: temp_path(_inside(self._abs), suffix="").name,
                                             folder=True, mode=0o777)
            except OSError as exc2:
                raise OutputError(f"cannot write {what} {str(target)!r}: {exc2.strerror or exc2}") from None
            self._home, self.tmp = self._tfd, target / name

    def file(self, name: str) -> Path:
        """Where the writer puts the output `name` (inside the temporary folder)."""
        self._current = name
        return self.tmp / name

    def commit(self, names) -> Path:
        """Move the outputs `names` (in this order: put the manifest last) into place.

        Through the descriptors of the folders opened at the check, under
        the lock of the folder that changes: a folder whose path leads
        elsewhere now is refused (`OutputError`), as is a FIFO, socket or
        device among the outputs to replace. A commit that fails after its
        journal is written is left, whole, for the next run to complete;
        one that fails before removes the temporary folder.
        """
        names = list(names)
        try:
            while True:
                if self._tfd is None:  # no folder at the check: it appears by one rename in its parent
                    with _held([self._pfd]), _commit_section():
                        made = self._commit_new()
                    if made:
                        break
                    continue  # made meanwhile by another run: commit into it
                with _held([self._tfd]), _commit_section():
                    self._commit_into(names)
                break
        except BaseException:
            if self._journaled:  # the next run completes it: release its locks, leave it whole
                self._tmp_seen, self.tmp = self.tmp, None
                self._close()
            else:
                self.discard()
            raise
        self.discard()
        return self.target

    def _commit_new(self) -> bool:
        """Under the parent's lock: rename the temporary folder into place (True), or open the folder
        that another run made meanwhile (False)."""
        target = self.target
        _unmoved(target.parent, self._pfd, self.what, target)
        st = _lstat_at(self._pfd, target.name)
        if st is None:
            _rename_at(self._home, self.tmp.name, self._pfd, target.name, target)  # the folder appears complete
            self.tmp = None
            _disown(self._tmp_fd)  # it is no temporary now: its lock goes
            self._tmp_fd = None
            return True
        if stat.S_ISLNK(st.st_mode):
            raise OutputError(f"{self.what} {str(target)!r} was not written: a symbolic link appeared there "
                              "during the run")
        if not stat.S_ISDIR(st.st_mode):
            raise OutputError(f"{self.what} {str(target)!r} exists and is not a folder")
        self._tfd = _open_dir(target.name, dir_fd=self._pfd, follow=False)
        return False

    def _commit_into(self, names) -> None:
        """Under the folder's lock: move the previous outputs out and the new ones in, after a journal."""
        target, tfd = self.target, self._tfd
        # `previous` reads the manifest through the descriptor's path where there is one, else by the
        # folder's name: checked after the reading, so a manifest read from a folder swapped in is refused
        held = _ours(Path(_fd_path(tfd) or target), names, self.previous, listing=tfd)
        _unmoved(target, tfd, self.what, target)
        _refuse_special(tfd, target, held, self.what, target)
        if held and not self.overwrite:
            raise OutputExists(f"{self.what} {str(target)!r} already holds {', '.join(held)}; {self.hint}")
        # the journal first (whole, by a rename): a run killed from here on is completed by the next one
        inside, fs = self._home == tfd, os.fstat(tfd)
        journal = {"target": str(self._abs), "inside": inside, "dev": fs.st_dev, "ino": fs.st_ino,
                   "held": held, "names": names}
        part = _JOURNAL + ".part"
        fd = os.open(part, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC | _NOFOLLOW, 0o666,
                     dir_fd=self._tmp_fd)
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(json.dumps(journal))
        _rename_at(self._tmp_fd, part, self._tmp_fd, _JOURNAL, target)
        self._journaled = True
        trash = None
        if held:  # the old outputs go where the temporary is (a stale one is removed like it)
            base = _inside(self._abs) if inside else self._abs
            trash, self._trash_fd = _create(self._home, lambda: temp_path(base, suffix="").name,
                                            folder=True, mode=0o700)
            for name in held:
                _rename_at(tfd, name, self._trash_fd, name, target / name)
        for name in names:
            _rename_at(self._tmp_fd, name, tfd, name, target / name)
        os.unlink(_JOURNAL, dir_fd=self._tmp_fd)
        self._journaled = False
        if trash is not None:
            shutil.rmtree(trash, dir_fd=self._home, ignore_errors=True)

    def discard(self) -> None:
        """Remove the temporary folder (and release the folders)."""
        if self.tmp is not None:
            if self._home is not None:  # by its name, which is this run's alone
                shutil.rmtree(self.tmp.name, dir_fd=self._home, ignore_errors=True)
            self._tmp_seen = self.tmp
            self.tmp = None
        self._close()

    def _close(self) -> None:
        _disown(self._trash_fd)
        _disown(self._tmp_fd)
        for fd in {self._tfd, self._pfd} - {None}:
            with contextlib.suppress(OSError):
                os.close(fd)
        self._pfd = self._tfd = self._home = self._tmp_fd = self._trash_fd = None

    def error(self, exc: OSError) -> OSError:
        """`exc` naming the user's path, if it arose in writing the outputs (else `exc` itself)."""
        tmp = self.tmp if self.tmp is not None else getattr(self, "_tmp_seen", None)
        if tmp is None:
            return exc
        mentions = str(tmp) in str(exc) or str(tmp) in str(getattr(exc, "filename", None) or "")
        if not (mentions or self._current is not None or isinstance(exc, (OutputError, OutputExists))):
            return exc
        default = self.target / self._current if self._current else self.target
        return _translate(exc, {tmp: self.target}, default)

    def __enter__(self):
        return self

    def __exit__(self, et, ev, tb):
        if isinstance(ev, OSError):
            err = self.error(ev)
            self.discard()
            if err is not ev:
                raise err from None
            return False
        self.discard()
        return False


class _Writes:
    """A binary file seen only through ``write``: numpy then writes it in chunks through Python's file
    object, which reports a short write (full disk, file size limit) as an OSError; given the file
    itself, ``ndarray.tofile`` can lose the error and leave a truncated file."""

    def __init__(self, file):
        self.write = file.write


def save_npy(path, array) -> None:
    """``numpy.save`` of `array` to the file `path` (no pickles), every write checked.

    Raises
    ------
    OSError
        If the file cannot be written completely.
    """
    import numpy as np

    with open(path, "wb") as f:
        np.save(_Writes(f), np.asarray(array), allow_pickle=False)


class OutputTree:
    """One output that is a folder (a zarr store): built as a temporary folder, committed by a rename.

    Like `OutputFiles` for one destination: checked before the work, stale
    temporaries removed, `tmp` created for the writer; `commit` renames it
    into place under the lock of its folder (opened at the check, and reached
    through that descriptor), exclusively unless `overwrite` (then the old
    folder is moved aside first and removed after). A FIFO, socket or
    device at `path` is refused.

    `tmp` is a folder inside a hidden temporary folder beside `path`
    (``.NAME.pushbroom-tmp.PID@HOST.HASH.TOKEN/.NAME.pushbroom-tmp.ext``),
    and the owner's lock is on the latter: a writer may remove and make
    `tmp` again (zarr's ``mode="w"``) without losing it.
    """

    def __init__(self, path, *, overwrite: bool = False, what: str = "path",
                 hint: str = "pass overwrite=True to replace it"):
        self.target = _named(path)
        self.overwrite, self.what, self.hint = bool(overwrite), what, hint
        _check_parent(self.target, what)
        kind = _special_at(None, self.target)
        if kind is not None:
            raise _special_error(what, self.target, kind)
        if os.path.lexists(self.target) and not overwrite:
            raise _exists_error(what, self.target, hint)
        self.tmp: Path | None = None
        self._pfd = self._tmp_fd = self._wrap = None
        try:
            self._pfd = _open_dir(self.target.parent)
            remove_stale(self.target)
            self._wrap, self._tmp_fd = _create(self._pfd, lambda: temp_path(self.target, suffix="").name,
                                               folder=True, mode=0o700)
            os.mkdir(_part_name(self.target), 0o777, dir_fd=self._tmp_fd)
        except OSError as exc:
            self.discard()
            raise OutputError(f"cannot write {what} {str(self.target)!r}: {exc.strerror or exc}") from None
        except BaseException:
            self.discard()
            raise
        self.tmp = self.target.parent / self._wrap / _part_name(self.target)

    def commit(self) -> Path:
        """Rename the temporary folder into place."""
        target, pfd, old, old_fd = self.target, self._pfd, None, None
        try:
            with _held([pfd]), _commit_section():
                _unmoved(target.parent, pfd, self.what, target)
                if _lstat_at(pfd, target.name) is not None:
                    kind = _special_at(pfd, target.name)
                    if kind is not None:
                        raise _special_error(self.what, target, kind)
                    if not self.overwrite:
                        raise _exists_error(self.what, target, self.hint)
                    old = temp_path(target, suffix="").name
                    old_fd, _ = _claim(pfd, target.name)  # locked as a temporary while it is set aside
                    _rename_at(pfd, target.name, pfd, old, target)
                try:
                    _rename_at(self._tmp_fd, self.tmp.name, pfd, target.name, target)
                except BaseException:
                    if old is not None:  # put the old one back
                        with contextlib.suppress(OSError):
                            _rename_at(pfd, old, pfd, target.name, target)
                        old = None
                    raise
                self.tmp = None
            if old is not None:
                with contextlib.suppress(OSError):
                    _remove_at(pfd, old)
        finally:
            if old_fd is not None:
                os.close(old_fd)
            self.discard()
        return self.target

    def discard(self) -> None:
        """Remove the temporary folder (and release its folder)."""
        if self._wrap is not None and self._pfd is not None:
            shutil.rmtree(self._wrap, dir_fd=self._pfd, ignore_errors=True)
        self.tmp = self._wrap = None
        self._close()

    def _close(self) -> None:
        _disown(self._tmp_fd)
        if self._pfd is not None:
            with contextlib.suppress(OSError):
                os.close(self._pfd)
        self._pfd = self._tmp_fd = None

    def __enter__(self):
        return self

    def __exit__(self, et, ev, tb):
        tmp = self.tmp
        self.discard()
        if isinstance(ev, OSError) and tmp is not None:
            raise _translate(ev, {tmp: self.target}, self.target) from None
        return False


def manifest_names(folder, manifest: str = "metadata.json", key: str = "files") -> set[str]:
    """The names a previous run listed in ``folder/manifest`` (a JSON object whose `key` lists them).

    The manifest itself is included. A missing or unreadable manifest lists
    nothing: then no file of the folder is taken for a previous output. So
    does one that is not a regular file (a FIFO, socket or device: its type
    is read first, and it is never opened) or that is larger than 16 MiB.
    """
    raw = _read_regular(Path(folder) / manifest)
    try:
        meta = json.loads(raw.decode("utf-8")) if raw is not None else None
    except ValueError:
        return set()
    files = meta.get(key) if isinstance(meta, dict) else None
    if isinstance(files, dict):
        files = list(files.values())
    if not isinstance(files, list) or "pushbroom_version" not in meta:
        return set()
    return {str(f) for f in files if isinstance(f, str) and "/" not in f and f not in ("", ".", "..")} | {manifest}
