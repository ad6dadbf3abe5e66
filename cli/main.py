"""``pushbroom`` console script: builds the parser, dispatches, returns an exit code."""

from __future__ import annotations

import argparse
import importlib
import os
import signal
import sys

import pushbroom
from pushbroom._shared import atomic as _atomic
from pushbroom._shared.atomic import one_line
from pushbroom._shared.extras import DISTRIBUTION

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
    """The parser of every subcommand, or of `only` (a module of COMMANDS): importing
    one subcommand's module (and what it imports) instead of all keeps a run short."""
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
    """Run the command line; return the exit code (`_options.EXIT_CODES`: 0 ok, 1 check failed, 2 bad input,
    128 + the signal's number when a signal stopped it)."""
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(only=_requested(argv))
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version, usage errors: already printed
        return exc.code if isinstance(exc.code, int) else 2
    if getattr(args, "func", None) is None:
        parser.print_help()
        return 2
    try:
        with _atomic.handle_termination():  # SIGTERM/SIGINT/SIGHUP: temporaries removed on the way out
            return int(args.func(args) or 0)
    except BrokenPipeError:  # output piped into a reader that stopped (e.g. head)
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except (UserError, ValueError, OSError) as exc:
        text = one_line(exc)
        if isinstance(exc, _atomic.OutputExists):  # the library's wording, in options
            text = text.replace("overwrite=True", "--overwrite")
        print(f"pushbroom {args.command}: error: {text}", file=sys.stderr)
        return 2
    except ArithmeticError as exc:  # a magnitude no check foresaw (1e308 and the like): still one line
        print(f"pushbroom {args.command}: error: a value is out of range ({one_line(exc)}); "
              "check the magnitudes of the options and the input", file=sys.stderr)
        return 2
    except MemoryError as exc:  # an allocation the memory estimates did not foresee: still one line
        detail = f" ({exc})" if str(exc) else ""
        print(f"pushbroom {args.command}: error: out of memory{detail}; use a smaller input or --chunks N",
              file=sys.stderr)
        return 2
    except (KeyboardInterrupt, _atomic.Terminated) as exc:
        signum = getattr(exc, "signum", signal.SIGINT)
        what = "interrupted" if signum == signal.SIGINT else f"terminated by {signal.Signals(signum).name}"
        print(f"pushbroom {args.command}: {what}", file=sys.stderr)
        return 128 + int(signum)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
