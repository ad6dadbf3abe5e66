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
* **Stale temporaries are recognised.** A temporary name carries the
  writer's process id and host, ``.NAME.pushbroom-tmp.PID@HOST.TOKEN[.ext]``;
  a later write to the same destination removes those whose process is gone
  (same host) and says so on stderr.
* **The user's umask.** Files are created with mode 0666 and folders with
  0777, both less the umask, as any program's ordinary files are.
* **Errors name the user's path.** An I/O error (full disk, read-only file
  system, quota, file size limit) becomes one `OutputError` (an `OSError`)
  naming the destination, never the hidden temporary.

Termination: `handle_termination` (used by the command line) turns SIGTERM
and SIGINT into a `Terminated` exception, so temporaries are removed on the
way out; during the few renames of a commit the signal is held back until
the commit is complete. A SIGKILL leaves its temporaries, which the next run
removes as stale; one that lands within the renames of a folder's commit
leaves a journal in the temporary folder, and the next run completes that
commit before anything else, so the folder holds the killed run's outputs
whole, never a part of them.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import re
import secrets
import shutil
import signal
import socket
import sys
from pathlib import Path

try:  # POSIX advisory locks; elsewhere an exclusive lock file stands in
    import fcntl
except ImportError:  # pragma: no cover - Windows
    fcntl = None

__all__ = [
    "OutputError", "OutputExists", "Terminated", "OutputFiles", "OutputFolder", "OutputTree",
    "check_file", "check_folder", "remove_stale", "temp_path", "handle_termination",
]

_TAG = "pushbroom-tmp"
#: Longest part of a destination's name kept in its temporary names (file-name limits are 255 bytes).
_NAME_KEEP = 120
_TEMP_RE = re.compile(r"\.pushbroom-tmp\.(\d+)@([A-Za-z0-9-]+)\.[0-9a-f]{8}")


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
    return re.sub(r"[^A-Za-z0-9-]", "-", socket.gethostname()) or "host"


def temp_path(path, *, suffix: str | None = None) -> Path:
    """A fresh temporary name beside `path`: ``.NAME.pushbroom-tmp.PID@HOST.TOKEN`` + `suffix`.

    `suffix` defaults to the suffix of `path` (writers that choose the format
    by the extension see the right one).
    """
    p = Path(path)
    suffix = p.suffix if suffix is None else suffix
    token = secrets.token_hex(4)
    return p.parent / f".{p.name[:_NAME_KEEP]}.{_TAG}.{os.getpid()}@{_host()}.{token}{suffix}"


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


def remove_stale(path, *, quiet: bool = False, owner=None) -> list[Path]:
    """Remove the temporaries of `path` left by processes of this host that are gone.

    Parameters
    ----------
    path : str or os.PathLike
        A destination (file or folder); its folder is searched for
        ``.NAME.pushbroom-tmp.PID@HOST.*`` entries.
    quiet : bool, default False
        Do not report the removals on stderr.
    owner : path-like, optional
        The output folder whose interrupted commits a stale temporary folder
        may hold (default `path`).

    Returns
    -------
    list of Path
        What was removed.
    """
    p = Path(path)
    folder = p.parent
    prefix = f".{p.name[:_NAME_KEEP]}."
    try:
        entries = os.listdir(folder)
    except OSError:
        return []
    host, removed = _host(), []
    for entry in entries:
        m = _TEMP_RE.match(entry, len(prefix) - 1) if entry.startswith(prefix) else None
        if m is None or m.group(2) != host or not _gone(int(m.group(1))):
            continue
        stale = folder / entry
        if (stale / _JOURNAL).is_file():  # a commit cut short: complete it first
            _roll_forward(stale, Path(owner) if owner is not None else p, pid=m.group(1), quiet=quiet)
        try:
            if stale.is_dir() and not stale.is_symlink():
                shutil.rmtree(stale)
            else:
                stale.unlink()
        except FileNotFoundError:  # another run removed it first
            continue
        except OSError:
            continue
        removed.append(stale)
        if not quiet:
            print(f"pushbroom: removed the stale temporary {str(stale)!r} of process {m.group(1)}, "
                  "which is gone", file=sys.stderr)
    return removed


#: The journal a folder's commit writes into its temporary folder before its first rename.
_JOURNAL = ".pushbroom-commit.json"


def _inside(folder: Path) -> Path:
    """The name, inside an existing output folder, of its lock (and, where its parent is read-only,
    of its temporaries): ``folder/.pushbroom-run.pushbroom-lock``, ``.pushbroom-run.pushbroom-tmp.*``."""
    return folder / "pushbroom-run"


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path)
    else:
        path.unlink()


def _roll_forward(staging: Path, target: Path, *, pid: str, quiet: bool) -> None:
    """Finish the commit of a process killed between its renames (its journal says which)."""
    try:
        journal = json.loads((staging / _JOURNAL).read_text(encoding="utf-8"))
        held, names = [str(n) for n in journal["held"]], [str(n) for n in journal["names"]]
    except (OSError, ValueError, KeyError, TypeError):
        return
    if any("/" in n or n in ("", ".", "..") for n in held + names) or not target.is_dir():
        return
    with _locked([_inside(target)]):
        if not (staging / _JOURNAL).is_file():  # another run finished it meanwhile
            return
        for name in held:  # old outputs the dead commit had still to move out
            if name not in names and os.path.lexists(target / name):
                _remove(target / name)
        for name in names:  # a new output still here has not moved: the one in place is old
            if os.path.lexists(staging / name):
                if os.path.lexists(target / name):
                    _remove(target / name)
                os.rename(staging / name, target / name)
        os.unlink(staging / _JOURNAL)
    if not quiet:
        print(f"pushbroom: completed in {str(target)!r} the commit that process {pid} began before it died",
              file=sys.stderr)


# ---------------------------------------------------------------------- locks and signals
def _lock_name(path: Path) -> Path:
    return path.parent / f".{path.name[:_NAME_KEEP]}.pushbroom-lock"


def _acquire(lock: Path) -> int:
    """Hold an exclusive lock on the file `lock` (created if missing); returns its descriptor."""
    while True:
        if fcntl is None:  # pragma: no cover - Windows: the lock file itself is the lock
            try:
                return os.open(lock, os.O_RDWR | os.O_CREAT | os.O_EXCL, 0o666)
            except FileExistsError:
                import time

                time.sleep(0.01)
                continue
        fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX)
            held = os.fstat(fd)
            try:
                now = os.stat(lock)
            except FileNotFoundError:
                now = None
        except BaseException:
            os.close(fd)
            raise
        if now is not None and (now.st_dev, now.st_ino) == (held.st_dev, held.st_ino):
            return fd
        os.close(fd)  # the holder before us removed it: lock the new one


@contextlib.contextmanager
def _locked(paths):
    """Lock the destinations `paths` (in a fixed order, so two writers never deadlock)."""
    held = []
    try:
        for lock in sorted({_lock_name(Path(p)) for p in paths}, key=str):
            held.append((lock, _acquire(lock)))
        yield
    finally:
        for lock, fd in reversed(held):
            with contextlib.suppress(OSError):
                os.unlink(lock)  # waiters see a new inode and retry
            os.close(fd)


_critical = 0
_pending: int | None = None
_requested: int | None = None


def _on_signal(signum, frame):
    global _pending, _requested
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
    """Within the block, SIGTERM and SIGINT raise `Terminated` (main thread only; else a no-op).

    Cleanup code (``finally``, context managers) then runs, so the run's
    temporaries are removed; a commit in progress completes first.
    """
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    global _requested
    _requested = None
    saved = {s: signal.signal(s, _on_signal) for s in (signal.SIGTERM, signal.SIGINT)}
    hook, sys.unraisablehook = sys.unraisablehook, _quiet_unraisable(sys.unraisablehook)
    try:
        yield
        if _requested is not None:  # arrived where it could not be raised: stop now
            raise Terminated(_requested)
    finally:
        for s, handler in saved.items():
            signal.signal(s, handler)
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


def _probe(folder: Path, what: str, path: Path) -> None:
    """Create and remove a file in `folder`: can the run write there at all?

    A probe left by a process killed between the two (SIGKILL) is removed
    first, quietly: it is an empty file of no run's outputs.
    """
    remove_stale(folder / ".probe", quiet=True)
    probe = temp_path(folder / ".probe", suffix="")
    try:
        os.close(os.open(probe, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))
        os.unlink(probe)
    except OSError as exc:
        raise OutputError(f"cannot write {what} {str(path)!r}: {exc.strerror or exc} (folder {str(folder)!r})") \
            from None


def check_file(path, *, what: str = "path", overwrite: bool = False,
               hint: str = "pass overwrite=True to replace it") -> Path:
    """Check, before any work, that the file `path` can be written.

    Refuses a dangling symbolic link, a missing folder, a folder where the
    file should be, an existing file without `overwrite`, and a folder the
    process cannot create files in. Messages name `what` and `path`.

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
    folder should be, a folder that already holds any of `names` or a
    previous run's outputs (``previous(path)``) without `overwrite`, and a
    place the process cannot create files in.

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
        if held and not overwrite:
            raise OutputExists(f"{what} {str(p)!r} already holds {', '.join(held)}; {hint}")
        _probe(p, what, p)  # an existing folder is written into; its parent need not be writable
        return p
    _probe(parent, what, p)
    return p


def _ours(folder: Path, names, previous) -> list[str]:
    """Entries of `folder` that a commit of `names` replaces: `names` and the previous run's outputs."""
    try:
        present = set(os.listdir(folder))
    except OSError:
        return []
    listed = set(previous(folder)) if previous is not None else set()
    return sorted(present & (listed | set(names)))


_TEMP_IN_TEXT = re.compile(r"\.([^/\\'\"]+?)\.pushbroom-tmp\.\d+@[A-Za-z0-9-]+\.[0-9a-f]{8}[^/\\'\"\s]*")


_SHORT_WRITE = re.compile(r"\d+ requested and \d+ written")


def _untemp(text: str, temps: dict) -> str:
    """`text` with temporary folders and names replaced by the destinations they stand for."""
    for tmp, dest in temps.items():
        text = text.replace(str(tmp), str(dest))
    return _TEMP_IN_TEXT.sub(lambda m: m.group(1), text)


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
        try:
            for p in self.paths:
                remove_stale(p)
                t = temp_path(p)
                try:
                    os.close(os.open(t, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))
                except OSError as exc:
                    raise OutputError(f"cannot write {self.what[p]} {str(p)!r}: {exc.strerror or exc}") from None
                self._temps[p] = t
        except BaseException:
            self.discard()
            raise
        self.committed = False

    def temp(self, path) -> Path:
        """The temporary that stands for the destination `path` until the commit."""
        return self._temps[_named(path)]

    def commit(self) -> list[Path]:
        """Move every temporary into place (exclusively unless `overwrite`); returns the destinations."""
        with _locked(self.paths), _commit_section():
            if not self.overwrite:
                for p in self.paths:
                    if os.path.lexists(p):
                        raise _exists_error(self.what[p], p, self.hint)
            done = []
            try:
                for p in self.paths:
                    t = self._temps[p]
                    if self.overwrite:
                        os.replace(t, p)
                    else:
                        try:
                            os.link(t, p)  # fails if p appeared meanwhile: never clobber
                            os.unlink(t)
                        except FileExistsError:
                            raise _exists_error(self.what[p], p, self.hint) from None
                        except OSError:  # a file system without hard links: the lock keeps it exclusive
                            if os.path.lexists(p):
                                raise _exists_error(self.what[p], p, self.hint) from None
                            os.replace(t, p)
                    done.append(p)
            except BaseException:
                if not self.overwrite:  # all or nothing: take back what this commit created
                    for p in done:
                        with contextlib.suppress(OSError):
                            p.unlink()
                raise
        self.committed = True
        self._temps.clear()
        return list(self.paths)

    def discard(self) -> None:
        """Remove the temporaries."""
        for t in self._temps.values():
            with contextlib.suppress(OSError):
                os.unlink(t)
        self._temps.clear()

    def __enter__(self):
        return self

    def __exit__(self, et, ev, tb):
        temps = dict(self._temps)
        self.discard()
        if isinstance(ev, OSError):
            raise _translate(ev, {t: p for p, t in temps.items()}, self.paths[0]) from None
        return False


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
        remove_stale(self.target)
        if self.target.is_dir():
            remove_stale(_inside(self.target), owner=self.target)
        tmp = temp_path(self.target, suffix="")  # beside the folder: it stays untouched until the commit
        try:
            os.mkdir(tmp, 0o777)
        except OSError as exc:
            if not self.target.is_dir():
                raise OutputError(f"cannot write {what} {str(self.target)!r}: {exc.strerror or exc}") from None
            tmp = temp_path(_inside(self.target), suffix="")  # a read-only parent: inside, hidden
            try:
                os.mkdir(tmp, 0o777)
            except OSError as exc2:
                raise OutputError(f"cannot write {what} {str(self.target)!r}: {exc2.strerror or exc2}") from None
        self.tmp: Path | None = tmp
        self._tmp_seen: Path | None = None
        self._current = None

    def file(self, name: str) -> Path:
        """Where the writer puts the output `name` (inside the temporary folder)."""
        self._current = name
        return self.tmp / name

    def commit(self, names) -> Path:
        """Move the outputs `names` (in this order: put the manifest last) into place."""
        names = list(names)
        while True:  # an existing folder is locked inside (its parent may be read-only), a new one beside
            existed = self.target.is_dir()
            with _locked([_inside(self.target) if existed else self.target]), _commit_section():
                if self.target.is_dir() != existed:  # created meanwhile: take the other lock
                    continue
                if self._commit_locked(names):
                    return self.target
            break
        self.discard()
        return self.target

    def _commit_locked(self, names) -> bool:
        """The commit, under the lock; True when it was one rename of the whole folder."""
        if not os.path.lexists(self.target):
            os.rename(self.tmp, self.target)  # one step: the folder appears complete
            self.tmp = None
            return True
        if not self.target.is_dir():
            raise OutputError(f"{self.what} {str(self.target)!r} exists and is not a folder")
        held = _ours(self.target, names, self.previous)
        if held and not self.overwrite:
            raise OutputExists(f"{self.what} {str(self.target)!r} already holds {', '.join(held)}; {self.hint}")
        # the journal first (whole, by a rename): a run killed from here on is completed by the next one
        journal = self.tmp / (_JOURNAL + ".part")
        journal.write_text(json.dumps({"held": held, "names": names}), encoding="utf-8")
        os.rename(journal, self.tmp / _JOURNAL)
        trash = None
        if held:  # the old outputs go where the temporary is (a stale one is removed like it)
            inside = self.tmp.parent == self.target
            trash = temp_path(_inside(self.target) if inside else self.target, suffix="")
            os.mkdir(trash, 0o700)
            for name in held:
                os.rename(self.target / name, trash / name)
        for name in names:
            os.rename(self.tmp / name, self.target / name)
        if trash is not None:
            shutil.rmtree(trash, ignore_errors=True)
        return False

    def discard(self) -> None:
        """Remove the temporary folder."""
        if self.tmp is not None:
            shutil.rmtree(self.tmp, ignore_errors=True)
            self._tmp_seen = self.tmp
            self.tmp = None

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
    into place under a lock, exclusively unless `overwrite` (then the old
    folder is moved aside first and removed after).
    """

    def __init__(self, path, *, overwrite: bool = False, what: str = "path",
                 hint: str = "pass overwrite=True to replace it"):
        self.target = _named(path)
        self.overwrite, self.what, self.hint = bool(overwrite), what, hint
        _check_parent(self.target, what)
        if os.path.lexists(self.target) and not overwrite:
            raise _exists_error(what, self.target, hint)
        remove_stale(self.target)
        tmp = temp_path(self.target, suffix="")
        try:
            os.mkdir(tmp, 0o777)
        except OSError as exc:
            raise OutputError(f"cannot write {what} {str(self.target)!r}: {exc.strerror or exc}") from None
        self.tmp: Path | None = tmp

    def commit(self) -> Path:
        """Rename the temporary folder into place."""
        with _locked([self.target]), _commit_section():
            old = None
            if os.path.lexists(self.target):
                if not self.overwrite:
                    raise _exists_error(self.what, self.target, self.hint)
                old = temp_path(self.target, suffix="")
                os.rename(self.target, old)
            os.rename(self.tmp, self.target)
            self.tmp = None
        if old is not None:
            if old.is_dir() and not old.is_symlink():
                shutil.rmtree(old, ignore_errors=True)
            else:
                old.unlink(missing_ok=True)
        return self.target

    def discard(self) -> None:
        """Remove the temporary folder."""
        if self.tmp is not None:
            shutil.rmtree(self.tmp, ignore_errors=True)
            self.tmp = None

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
    nothing: then no file of the folder is taken for a previous output.
    """
    try:
        meta = json.loads((Path(folder) / manifest).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return set()
    files = meta.get(key) if isinstance(meta, dict) else None
    if isinstance(files, dict):
        files = list(files.values())
    if not isinstance(files, list) or "pushbroom_version" not in meta:
        return set()
    return {str(f) for f in files if isinstance(f, str) and "/" not in f and f not in ("", ".", "..")} | {manifest}
