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
SIGINT, SIGHUP and SIGQUIT into a `Terminated` exception, so temporaries are removed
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
import json
import os
import shutil
import stat
from pathlib import Path

from pushbroom._shared import _atomic_fs
from pushbroom._shared._atomic_checks import (
    _check_parent,
    _exists_error,
    _named,
    _ours,
    _refuse_special,
    _special_at,
    _special_error,
    check_file,
    check_folder,
)
from pushbroom._shared._atomic_fs import (
    _NOFOLLOW,
    _create,
    _disown,
    _held,
    _lstat_at,
    _open_dir,
    _read_regular,
    _remove_at,
    _rename_at,
    _same,
)
from pushbroom._shared._atomic_names import (  # noqa: F401 - `_digest`, `_host`: the tests reach them here
    _JOURNAL,
    OutputError,
    OutputExists,
    _digest,
    _host,
    _inside,
    _part_name,
    _translate,
    one_line,
    temp_path,
)
from pushbroom._shared._atomic_signals import (
    Terminated,
    _commit_section,
    handle_termination,
)
from pushbroom._shared._atomic_stale import _claim, remove_stale

__all__ = [
    "OutputError", "OutputExists", "OutputFiles", "OutputFolder", "OutputTree", "Terminated",
    "check_file", "check_folder", "handle_termination", "manifest_names", "one_line", "remove_stale", "save_npy",
    "temp_path",
]


# ---------------------------------------------------------------------- commits
def _unmoved(path: Path, fd, what: str, shown: Path) -> None:
    """Refuse a commit when the folder `path` no longer leads to the folder open as `fd` since the check."""
    try:
        st = os.stat(path)
    except OSError:
        st = None
    if not _same(st, fd):
        which = "it" if Path(path) == Path(shown) else f"its folder {str(path)!r}"
        raise OutputError(f"{what} {str(shown)!r} was not written: {which} was moved or replaced during the run")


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
        held = _ours(Path(_atomic_fs._fd_path(tfd) or target), names, self.previous, listing=tfd)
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
