"""``pushbroom`` console script: builds the parser, dispatches, returns an exit code."""

from __future__ import annotations

import argparse
import contextlib
import importlib
import os
import signal
import sys
from typing import NoReturn

import pushbroom
from pushbroom._shared import atomic as _atomic
from pushbroom._shared.atomic import one_line
from pushbroom._shared.extras import DISTRIBUTION

from . import _environment as _env
from ._common import UserError
from ._options import Parser, exit_codes_text

#: Subcommand modules of this package; each has ``register(subparsers)``
#: which adds its parser and sets ``func(args) -> int``.
COMMANDS = ("mtf", "simulate", "presets", "edge_mtf", "target", "verify", "restore")


def version_text() -> str:
    """What ``pushbroom --version`` prints: distribution, version, where it runs from.

    A second distribution providing the import package ``pushbroom`` (the
    unrelated ``pushbroom`` of the package index) overwrites this one's files
    or is overwritten by them; the text says so when one is installed.
    """
    from importlib import metadata

    where = os.path.dirname(pushbroom.__file__)
    text = f"{DISTRIBUTION} {pushbroom.__version__} (import package pushbroom from {where})"
    try:
        other = metadata.version("pushbroom")
    except metadata.PackageNotFoundError:
        return text
    return (text + f"\nwarning: the distribution 'pushbroom' {other} is installed too and provides the same "
            f"import package and command; remove both and reinstall this one: pip uninstall -y pushbroom "
            f"{DISTRIBUTION} && pip install {DISTRIBUTION}")


class _Version(argparse.Action):
    """``-V/--version``: `version_text` as it is (argparse's own action reflows it)."""

    def __init__(self, option_strings, dest, help=None):
        super().__init__(option_strings, dest, nargs=0, default=argparse.SUPPRESS, help=help)

    def __call__(self, parser, namespace, values, option_string=None):
        print(version_text())
        parser.exit(0)


def _requested(argv) -> str | None:
    """The subcommand module `argv` names (its first non-option word), or None."""
    for word in argv:
        if word.startswith("-"):
            continue
        name = word.replace("-", "_")
        return name if name in COMMANDS and word == name.replace("_", "-") else None
    return None


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The parser of every subcommand, or of one: importing one subcommand's module
    (and what it imports) instead of all keeps a run short.

    Parameters
    ----------
    only : str, optional
        A module of `COMMANDS`; None: every command.

    Returns
    -------
    argparse.ArgumentParser
        The parser.
    """
    parser = Parser(
        prog="pushbroom",
        description="What a pushbroom (line-array CCD) sensor sees: MTF theory, exact lattice simulation\n"
        "and slanted-edge measurement (Gu 1982). 'python -m pushbroom' runs the same command line;\n"
        "docs/cli.md describes its conventions (--json, -q, exit statuses).",
        epilog=exit_codes_text(),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("-V", "--version", action=_Version,
                        help="print the distribution, its version and location, and exit")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=Parser)
    for name in COMMANDS if only is None else (only,):
        importlib.import_module(f".{name}", __package__).register(sub)
    parser.commands = sub.choices   # a mistyped command is named with the nearest of these
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the command line; return the exit code.

    Parameters
    ----------
    argv : list of str, optional
        The words after ``pushbroom`` (default ``sys.argv[1:]``).

    Returns
    -------
    int
        `_options.EXIT_CODES`: 0 ok, 1 check failed, 2 bad input, 3 stdout or
        stderr unwritable, 128 + the signal's number when a signal stopped it.
    """
    return _main(argv, whole_process=argv is None)[0]


def entry() -> NoReturn:
    """The ``pushbroom`` console script and ``python -m pushbroom``: `main`, then the process ends with its code.

    A command that holds nothing for the interpreter's exit to release (no
    library's exit handler, thread or temporary left: ``edge-mtf``) ends the
    process at once once its streams are flushed, without tearing down the
    modules it loaded (10-20 ms of a 0.25 s run).
    """
    code, quick = _main(None, whole_process=True)
    if quick:
        for stream in (sys.stdout, sys.stderr):
            with contextlib.suppress(OSError, ValueError):   # already flushed by the command, or closed
                stream.flush()
        os._exit(code)
    sys.exit(code)


def _main(argv: list[str] | None, *, whole_process: bool) -> tuple[int, bool]:
    """`main`'s exit code, and whether the process may end without the interpreter's exit (`entry`).

    `whole_process`: the process is this command (not a caller's in-process call).
    """
    if not _env.stderr_usable():  # 2>&-: no error could be reported, so nothing is done
        return _env.STREAMS_EXIT, False
    argv = sys.argv[1:] if argv is None else list(argv)
    only = _requested(argv)
    prog = "pushbroom" if only is None else f"pushbroom {only.replace('_', '-')}"
    try:
        with _env.own_sigint_held("loading the command"):
            parser = build_parser(only=only)
    except (KeyboardInterrupt, Exception) as exc:  # a signal, or the modules (numpy, scipy) met a limit
        signum = _signal_behind(exc)   # Ctrl-C while the command loads, or an extension's import it cut short
        if signum is not None:   # nothing is written yet: one line, as later
            print(f"{prog}: {_stop_text(signum)}", file=sys.stderr)
            return 128 + signum, False
        if not _env.is_limit(exc):
            raise
        text = exc if isinstance(exc, _env.EnvironmentLimit) else _env.limit_text(exc, while_="loading the command")
        print(f"{prog}: error: {text}", file=sys.stderr)
        return 2, False
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version, usage errors: already printed
        return (exc.code if isinstance(exc.code, int) else 2), False
    if getattr(args, "func", None) is None:
        parser.print_help()
        return 2, False
    args.whole_process = whole_process
    stdout, sys.stdout = sys.stdout, _env.Results(sys.stdout)
    try:
        return _run(args), whole_process and getattr(args, "quick_exit", False)
    finally:
        sys.stdout = stdout


def _error(args: argparse.Namespace, text: str) -> None:
    """``pushbroom COMMAND: error: TEXT`` on stderr (a stderr that fails, /dev/full, is left silent)."""
    try:
        print(f"pushbroom {args.command}: {text}", file=sys.stderr, flush=True)
    except (OSError, ValueError):
        pass


def _run(args: argparse.Namespace) -> int:
    """The command of `args`, every failure of a user's or of the environment as one line and an exit status."""
    try:
        with _atomic.handle_termination():  # SIGTERM/SIGINT/SIGHUP/SIGQUIT: temporaries removed on the way out
            code = int(args.func(args) or 0)
            sys.stdout.flush()   # the results reach stdout now, or fail here with a message
            return code
    except BrokenPipeError:  # output piped into a reader that stopped (e.g. head)
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except _env.ResultsUnwritten as exc:  # the files written are complete and stay
        _error(args, f"error: cannot write the results to stdout: {one_line(exc.error)}")
        return _env.STREAMS_EXIT
    except (UserError, ValueError, OSError) as exc:
        text = one_line(exc)
        if isinstance(exc, _atomic.OutputExists):  # the library's wording, in options
            text = text.replace("overwrite=True", "--overwrite")
        if isinstance(exc, OSError) and _env.is_limit(exc) and not isinstance(exc, _atomic.OutputError):
            text = _env.limit_text(exc)
        _error(args, f"error: {text}")
        return 2
    except MemoryError as exc:  # an allocation the memory estimates did not foresee: still one line
        detail = f" ({exc})" if str(exc) else ""
        chunks = getattr(args, "chunks", None)
        way = f"a smaller --chunks than {chunks}" if chunks is not None else "--chunks N"
        _error(args, f"error: out of memory{detail}{_env.address_space_note()}; use a smaller input or {way}")
        return 2
    except ArithmeticError as exc:  # a magnitude no check foresaw (1e308 and the like): still one line
        _error(args, f"error: a value is out of range ({one_line(exc)}); check the magnitudes of the options "
               "and the input")
        return 2
    except (KeyboardInterrupt, _atomic.Terminated) as exc:
        return _stopped(args, getattr(exc, "signum", signal.SIGINT))
    except Exception as exc:  # an import, a thread or a library's allocation that a limit made fail
        signum = _signal_behind(exc)
        if signum is not None:
            return _stopped(args, signum)
        if not _env.is_limit(exc):
            raise
        _error(args, f"error: {_env.limit_text(exc)}")
        return 2


def _stop_text(signum: int) -> str:
    """What stopped the command: ``interrupted`` (SIGINT) or ``terminated by SIGTERM`` (and the like)."""
    return "interrupted" if signum == signal.SIGINT else f"terminated by {signal.Signals(signum).name}"


def _stopped(args: argparse.Namespace, signum: int) -> int:
    """One line for a run a signal stopped; its exit status, 128 + the signal's number."""
    _error(args, _stop_text(signum))
    return 128 + int(signum)


def _signal_behind(exc: BaseException) -> int | None:
    """The signal that caused `exc`, if one did: an extension module whose import a signal cut short
    reports "ImportError: initialization failed", the signal's exception as its cause."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        seen.add(id(exc))
        if isinstance(exc, _atomic.Terminated):
            return int(exc.signum)
        if isinstance(exc, KeyboardInterrupt):
            return int(signal.SIGINT)
        exc = exc.__cause__ or exc.__context__
    return None


if __name__ == "__main__":  # pragma: no cover
    entry()
