"""Folder descriptors, ``flock`` locks and renames through descriptors, for `pushbroom._shared.atomic`.

Every rename and removal of a commit is made relative to descriptors of the
folders opened at the check, so a folder swapped meanwhile cannot redirect
it; a temporary's owner holds an exclusive ``flock`` on it while it lives.
"""

from __future__ import annotations

import contextlib
import errno
import os
import shutil
import stat

try:  # POSIX advisory locks
    import fcntl
except ImportError:  # pragma: no cover - not POSIX: no locks, owners judged by PID and host
    fcntl = None

#: Largest manifest or journal read, bytes (a larger file is no manifest of pushbroom's).
_READ_LIMIT = 1 << 24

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
