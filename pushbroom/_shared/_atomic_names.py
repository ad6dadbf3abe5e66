"""Temporary names of the atomic outputs, and the errors that name the user's path instead.

A temporary's name, ``.NAME.pushbroom-tmp.PID@HOST.HASH.TOKEN[.ext]``,
identifies its destination and its owner (`pushbroom._shared.atomic`); the
errors raised while one stands for a destination are translated back to the
destination the user named.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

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


class OutputError(OSError):
    """An output cannot be written: one line naming the user's path."""


class OutputExists(FileExistsError, ValueError):
    """An output exists and overwriting was not asked for (also a ValueError, as the writers documented)."""


def one_line(text: object) -> str:
    """`text` (an exception, a message) on one line: its runs of white space made single spaces.

    Parameters
    ----------
    text : object
        Anything with a ``str``.

    Returns
    -------
    str

    Examples
    --------
    >>> one_line(OSError("cannot write   'a.npy':  disk full"))
    "cannot write 'a.npy': disk full"
    """
    return " ".join(str(text).split())


def _host() -> str:
    import socket   # here, not at the top: importing it costs every command's start-up ~2 ms

    return re.sub(r"[^A-Za-z0-9-]", "-", socket.gethostname())[:64] or "host"


def _digest(path) -> str:
    """The hash that identifies the destination `path` in its temporaries' names."""
    import hashlib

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
    import secrets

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


#: The journal a folder's commit writes into its temporary folder before its first rename.
_JOURNAL = ".pushbroom-commit.json"


def _inside(folder: Path) -> Path:
    """The name, inside an existing output folder, of its temporaries where its parent is read-only:
    ``folder/.pushbroom-run.pushbroom-tmp.*``."""
    return folder / "pushbroom-run"


def _part_name(p: Path) -> str:
    """The name of the file that stands for the destination `p` inside its temporary folder,
    ``.NAME.pushbroom-tmp.ext`` (within 255 bytes; no temporary's name of its own)."""
    suffix = p.suffix if len(os.fsencode(p.suffix)) <= _SUFFIX_KEEP else ""
    tail = f".{_TAG}{suffix}"
    return f".{_cut(p.name, _NAME_MAX - 1 - len(os.fsencode(tail)))}{tail}"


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
        return type(exc)(_untemp(one_line(str(exc)), temps))
    filename = getattr(exc, "filename", None)
    user = default if filename is None else Path(_untemp(str(filename), temps))
    text = os.strerror(exc.errno) if exc.errno else _untemp(one_line(str(exc)), temps)
    if _SHORT_WRITE.fullmatch(text):  # numpy's report of a write the file system cut short
        text = f"short write ({text}): the disk is full or a file size limit was reached"
    return OutputError(f"cannot write {str(user)!r}: {text}")
