"""Optional extras: whether one is installed, and the one-line error naming it when it is not.

The install command is built from `DISTRIBUTION`, the name the package is
published under, so that every message names the same thing.
"""

from __future__ import annotations

import importlib

__all__ = ["DISTRIBUTION", "EXTRAS", "MissingExtra", "install_command", "installed", "require"]

#: The distribution name (``pip install NAME``) that provides the import
#: package ``pushbroom`` and the command.  ``pushbroom`` alone on the package
#: index is an unrelated project with the same import name.
DISTRIBUTION = "pushbroom-mtf"

#: Each optional extra of pyproject.toml and the modules it brings.
EXTRAS = {
    "geo": ("rasterio",),
    "dask": ("dask", "dask.array", "distributed", "zarr"),
}


class MissingExtra(ImportError, ValueError):
    """An optional extra a feature needs is not installed.

    An `ImportError` (what it is) and a `ValueError` (so that the command line
    reports it in one line, exit 2, as any other input it cannot run).
    """


def install_command(extra: str) -> str:
    """The pip command that installs `extra`.

    Examples
    --------
    >>> install_command("geo")
    "pip install 'pushbroom-mtf[geo]'"
    """
    return f"pip install '{DISTRIBUTION}[{extra}]'"


def installed(extra: str) -> bool:
    """True if every module of `extra` imports."""
    try:
        for name in EXTRAS[extra]:
            importlib.import_module(name)
    except ImportError:
        return False
    return True


def require(extra: str, feature: str, modules: tuple[str, ...] | None = None) -> None:
    """Raise `MissingExtra` naming `feature` and the install command unless `extra` is installed.

    `modules` (default: all of the extra's) are the ones `feature` imports:
    only those are loaded here (``distributed``, for one, takes 0.4 s to
    import and a threaded run does not use it).

    Examples
    --------
    >>> require("geo", "GeoTIFF output") if installed("geo") else None
    """
    for name in EXTRAS[extra] if modules is None else modules:
        try:
            importlib.import_module(name)
        except ImportError as exc:
            raise MissingExtra(
                f"{feature} needs the optional extra '{extra}' ({name} is not installed): {install_command(extra)}",
                name=getattr(exc, "name", None) or name,
            ) from None
