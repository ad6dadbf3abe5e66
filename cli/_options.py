"""What every subcommand shares: its parser, ``--json`` and ``-q/--quiet``, one-line usage errors, exit codes.

Each command's ``register`` calls `command` once; docs/cli.md describes the
conventions for users.
"""

from __future__ import annotations

import argparse
import re
import sys
from collections.abc import Mapping, Sequence
from types import MappingProxyType
from typing import NoReturn

__all__ = ["EXIT_CODES", "Parser", "add_guard_cell", "command", "exit_codes_text", "note", "say"]

#: The exit statuses of ``pushbroom`` (`pushbroom_cli.main.main`, `pushbroom_cli.main.entry`), with what each means.
EXIT_CODES = (
    (0, "success (verify: every check passed)"),
    (1, "verify: a check failed; any command: an internal error, a bug (Python prints a traceback)"),
    (2, ("user error: an unknown or mistyped option or command, a bad value, an unreadable input, an output "
         "that exists or cannot be written, too little memory; one line on stderr")),
    (3, ("stdout or stderr cannot be written: the results could not be printed (the files written are complete "
         "and kept), or stderr is closed (nothing is done)")),
    (129, "hung up (SIGHUP): 128 + 1; the run's temporaries are removed"),
    (130, "interrupted (Ctrl-C, SIGINT): 128 + 2; the run's temporaries are removed"),
    (131, "quit (Ctrl-\\, SIGQUIT): 128 + 3; the run's temporaries are removed"),
    (143, "terminated (SIGTERM): 128 + 15; the run's temporaries are removed"),
)

#: A word that is an option (``-q``, ``--pitch``) rather than a value (``-1``, ``-0.5``, ``-3,4``).
_OPTION_WORD = re.compile(r"-{1,2}[A-Za-z]")


def exit_codes_text() -> str:
    """The exit statuses as the epilog of ``pushbroom --help`` shows them."""
    import textwrap

    rows = (textwrap.fill(text, width=90, initial_indent=f"  {code:>3}  ", subsequent_indent=" " * 7)
            for code, text in EXIT_CODES)
    return "exit status:\n" + "\n".join(rows)


_NUMBER = r"(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?"
#: A negative number, or a comma-separated list of numbers that starts with one.
_NEGATIVE_VALUE = re.compile(rf"^-{_NUMBER}(,[-+]?{_NUMBER})*$")


class Parser(argparse.ArgumentParser):
    """An argument parser whose usage errors are one line on stderr, exit 2.

    A mistyped option is named with the nearest one (`difflib`), a mistyped
    command with the nearest command, before any other complaint about the
    same command line (a required option it then lacks, say).

    Parameters
    ----------
    prog, usage, description, epilog, parents, formatter_class, prefix_chars, fromfile_prefix_chars, \
argument_default, conflict_handler, add_help, allow_abbrev, exit_on_error : object
        As `argparse.ArgumentParser`'s.
    """

    #: The subcommands' parsers by name (set on the top-level parser by `pushbroom_cli.main.build_parser`).
    commands: Mapping[str, argparse.ArgumentParser] = MappingProxyType({})

    def __init__(self, *args: object, **kwargs: object) -> None:
        super().__init__(*args, **kwargs)
        # a word such as "-5,0,50,50" (a ROI) or "-1e-3" is an option's value, which its check then names:
        # argparse's own test takes only a plain negative number for one, and the rest for an option
        self._negative_number_matcher = _NEGATIVE_VALUE

    def parse_known_args(self, args: Sequence[str] | None = None, namespace: argparse.Namespace | None = None
                         ) -> tuple[argparse.Namespace, list[str]]:
        """As argparse's, remembering the words for `error` and refusing an unknown command first.

        Parameters
        ----------
        args : sequence of str, optional
            The words (default ``sys.argv[1:]``).
        namespace : argparse.Namespace, optional
            Where the values go.

        Returns
        -------
        tuple of (argparse.Namespace, list of str)
            The values, and the words no option took.
        """
        self._seen = list(sys.argv[1:] if args is None else args)
        if self.commands:
            self._check_command(self._seen)
        return super().parse_known_args(args, namespace)

    def parse_args(self, args: Sequence[str] | None = None, namespace: argparse.Namespace | None = None
                   ) -> argparse.Namespace:
        """As argparse's; words left over are refused by the (sub)command they were given to.

        Parameters
        ----------
        args, namespace : optional
            As `parse_known_args`'s.

        Returns
        -------
        argparse.Namespace
            The values.
        """
        ns, extras = self.parse_known_args(args, namespace)
        if extras:
            owner = self.commands.get(getattr(ns, "command", None), self)
            option = owner._unknown_option(extras)
            if option is not None:
                owner._refuse_option(option)
            owner.error(f"unrecognized arguments: {' '.join(extras)}")
        return ns

    def error(self, message: str) -> NoReturn:
        """One line on stderr, exit 2; a mistyped option in the command line is what it names.

        Parameters
        ----------
        message : str
            argparse's complaint.
        """
        option = self._unknown_option(getattr(self, "_seen", ()))
        if option is not None and not self.commands:
            self._refuse_option(option)
        self.exit(2, f"{self.prog}: error: {message} (see '{self.prog} --help')\n")

    # ------------------------------------------------------------------ the suggestions
    def _options(self) -> list[str]:
        return [o for action in self._actions for o in action.option_strings]

    def _unknown_option(self, words) -> str | None:
        """The first word of `words` that looks like an option and is none of this parser's, or None."""
        known = set(self._options())
        for word in words:
            if word == "--":
                return None
            if not _OPTION_WORD.match(word):
                continue
            if word.startswith("--"):
                name = word.split("=", 1)[0]
                # argparse takes a prefix of a long option (and complains itself of an ambiguous one)
                if any(o.startswith(name) for o in known if o.startswith("--")):
                    continue
            elif word[:2] in known:   # -q, or a short option with its value attached
                continue
            else:
                name = word
            return name
        return None

    def _refuse_option(self, option: str) -> NoReturn:
        # difflib for the suggestion of a mistyped option alone (3 ms of every start)
        import difflib

        near = difflib.get_close_matches(option, [o for o in self._options() if o.startswith("--")] if
                                         option.startswith("--") else self._options(), n=1)
        hint = f"; did you mean {near[0]}?" if near else f" (see '{self.prog} --help')"
        self.exit(2, f"{self.prog}: unrecognized option {option}{hint}\n")

    def _check_command(self, words) -> None:
        """Refuse an unknown command word, or an unknown option before it, naming the nearest."""
        for k, word in enumerate(words):
            if word.startswith("-"):
                continue
            option = self._unknown_option(words[:k])
            if option is not None:
                self._refuse_option(option)
            if word not in self.commands:
                import difflib

                names = list(self.commands)
                near = difflib.get_close_matches(word, names, n=1)
                hint = f"did you mean {near[0]}?" if near else f"the commands are {', '.join(names)}"
                self.exit(2, f"{self.prog}: unrecognized command {word}; {hint}\n")
            return


def command(sub: argparse._SubParsersAction, name: str, *, help: str, description: str, json: str | None = "print the results as one JSON "
            "document on stdout", quiet: bool = True) -> argparse.ArgumentParser:
    """The parser of one subcommand, with ``--json`` (unless `json` is None) and ``-q/--quiet`` (if `quiet`).

    Parameters
    ----------
    sub : argparse._SubParsersAction
        The top-level parser's subparsers.
    name, help, description : str
        The command word, its line in ``pushbroom --help``, and the text of ``pushbroom NAME --help``.
    json : str or None
        The help of ``--json``; None: no ``--json``.
    quiet : bool
        Whether the command has ``-q/--quiet``.

    Returns
    -------
    argparse.ArgumentParser
        The command's parser (a `Parser`), for its own options.
    """
    p = sub.add_parser(name, help=help, description=description)
    if json is not None:
        p.add_argument("--json", action="store_true", help=json)
    if quiet:
        p.add_argument("-q", "--quiet", action="store_true",
                       help="no progress, no notes and no 'wrote ...' summary (warnings and errors are still "
                       "printed on stderr)")
    return p


def add_guard_cell(parser: argparse.ArgumentParser, what: str, *, note: str = "") -> None:
    """``--guard-cell CELL``: parallelogram (the paper's, default) or voronoi (docs/theory.md sec. 9).

    Parameters
    ----------
    parser : argparse.ArgumentParser
        The command's parser.
    what : str
        What the cell is of, in this command (the start of the help text).
    note : str
        A restriction of this command, appended to the help (``"; not with --chunks"``).
    """
    parser.add_argument("--guard-cell", default="parallelogram", metavar="CELL",
                        help=f"{what}: parallelogram (default, the paper's) or voronoi (the most compact cell, "
                        f"docs/theory.md sec. 9{note})")


def note(args: argparse.Namespace, text: str) -> None:
    """Print a note on stderr (what the run chose or skipped), unless ``-q``; warnings and errors are printed always.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed command line (its ``quiet``, where the command has it).
    text : str
        The line, without the ``pushbroom COMMAND:`` prefix.
    """
    if not getattr(args, "quiet", False):
        print(f"pushbroom {args.command}: {text}", file=sys.stderr)


def say(args: argparse.Namespace, text: str) -> None:
    """Print a note of the human output ("wrote ..."), unless ``-q`` or ``--json`` keeps stdout for results.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed command line (its ``quiet`` and ``json``, where the command has them).
    text : str
        The line.
    """
    if not (getattr(args, "quiet", False) or getattr(args, "json", False)):
        print(text)
