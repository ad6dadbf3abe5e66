"""Docstring pieces written once and shared by several functions.

A docstring line that holds only ``%(name)s`` stands for the piece `name`;
a decorator made by `filler` puts the piece there, indented like that line
(the scheme of scipy's ``doccer``).  `pushbroom.theory` and
`pushbroom.chain` describe their shared parameters this way.  Depends on
the standard library only.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Mapping
from typing import TypeVar

__all__ = ["filler"]

F = TypeVar("F", bound=Callable[..., object])

_PLACEHOLDER = re.compile(r"^([ \t]*)%\((\w+)\)s[ \t]*$", re.MULTILINE)


def filler(pieces: Mapping[str, str]) -> Callable[[F], F]:
    """A decorator that fills a function's docstring from `pieces`.

    Parameters
    ----------
    pieces : mapping of str to str
        Name -> numpydoc text, unindented.

    Returns
    -------
    callable
        Returns the function it decorates itself, each ``%(name)s`` line of
        its docstring replaced by ``pieces[name]`` (KeyError for an unknown
        name, at import); on a class, the docstrings of its methods.
    """
    def indented(match: re.Match[str]) -> str:
        indent, name = match.groups()
        return "\n".join(indent + line if line else line for line in pieces[name].splitlines())

    def fill(obj: F) -> F:
        functions = [v for v in vars(obj).values() if callable(v)] if isinstance(obj, type) else [obj]
        for func in functions:
            if func.__doc__:   # None under python -OO
                func.__doc__ = _PLACEHOLDER.sub(indented, func.__doc__)
        return obj

    return fill
