"""``python -m pushbroom``: the ``pushbroom`` command line (`pushbroom_cli.main.entry`), its exit code the process's.

This module is the command line's second entry point, beside the ``pushbroom``
console script; nothing in the library imports it (it runs only as
``__main__``), so the library still depends on no part of the command line.
"""

from __future__ import annotations

__all__: list[str] = []

if __name__ == "__main__":
    from pushbroom_cli.main import entry

    entry()
