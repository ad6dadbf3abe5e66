"""``pushbroom`` console script: builds the parser, dispatches, returns an exit code."""

from __future__ import annotations

import argparse
import importlib
import os
import sys

import pushbroom

from ._common import UserError

#: Subcommand modules of this package; each has ``register(subparsers)``
#: which adds its parser and sets ``func(args) -> int``.
COMMANDS = ("mtf", "simulate", "presets", "edge_mtf", "target", "verify", "restore")


class _Parser(argparse.ArgumentParser):
    """An argument parser whose usage errors are one line on stderr, exit 2."""

    def error(self, message: str):  # noqa: D401 - argparse's hook
        self.exit(2, f"{self.prog}: error: {message} (see '{self.prog} --help')\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="pushbroom",
        description="What a pushbroom (line-array CCD) sensor sees: MTF theory, "
        "exact lattice simulation and slanted-edge measurement (Gu 1982).",
    )
    parser.add_argument("--version", action="version", version=f"pushbroom {pushbroom.__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for name in COMMANDS:
        importlib.import_module(f".{name}", __package__).register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the command line; return the exit code (0 ok, 1 check failed, 2 bad input)."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version, usage errors: already printed
        return exc.code if isinstance(exc.code, int) else 2
    if getattr(args, "func", None) is None:
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except BrokenPipeError:  # output piped into a reader that stopped (e.g. head)
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except (UserError, ValueError, OSError) as exc:
        print(f"pushbroom {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"pushbroom {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
