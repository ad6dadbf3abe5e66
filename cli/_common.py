"""Helpers shared by the subcommands: sensor options, output guards."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import TYPE_CHECKING

from pushbroom._shared import atomic as _atomic

if TYPE_CHECKING:
    from pushbroom import Sensor

# numpy and the sensor package are imported where they are used: the command line's start-up does not
# load them before the command's own module does (which may set up their libraries first)

#: The default sensor of the subcommands, shipped inside this package: in the
#: source tree a link to ``samples/sensor.toml``, in a wheel a copy of it.
DEFAULT_SENSOR = Path(__file__).resolve().parent / "default_sensor.toml"


def default_sensor_path() -> Path | None:
    """The bundled default sensor file, or None if this installation lacks it."""
    return DEFAULT_SENSOR if DEFAULT_SENSOR.is_file() else None


class UserError(Exception):
    """A mistake in the command line or its files: reported in one line, exit 2."""


_HELP = {
    "pitch": "photosite pitch c",
    "aperture_length": "photosite length a along the array",
    "aperture_width": "photosite width b across the array",
    "scan_speed": "scan speed |v| (length per time)",
    "integration_time": "integration time tau",
    "line_period": "line period T",
    "scan_angle": "angle theta from the array to the scan velocity, degrees",
    "array_angle": "angle alpha of the array from image +x, degrees",
}


def add_sensor_arguments(parser: argparse.ArgumentParser, *, required: bool = False) -> None:
    """Add ``--sensor FILE`` and one option per sensor field (overrides the file)."""
    g = parser.add_argument_group("sensor (a TOML file, with options overriding its fields)")
    from pushbroom.sensor import SENSOR_FIELDS

    from ._explain import default_sensor_note

    g.add_argument("--sensor", metavar="FILE.toml",
                   help=f"sensor file (TOML, fields as below); {default_sensor_note(default_sensor_path())}")
    g.add_argument(
        "--preset", metavar="NAME",
        help="a bundled sensor instead of a file ('pushbroom presets' lists them); options override its fields",
    )
    for name in SENSOR_FIELDS:
        g.add_argument(
            "--" + name.replace("_", "-"), dest=name, type=float, metavar="X", help=_HELP[name]
        )


def sensor_from_args(args: argparse.Namespace, *, default: Path | None = None) -> Sensor:
    """The sensor named by the options: file (or `default`), then field overrides."""
    from pushbroom import Sensor, load_sensor
    from pushbroom.sensor import SENSOR_FIELDS

    overrides = {n: getattr(args, n) for n in SENSOR_FIELDS if getattr(args, n, None) is not None}
    path = getattr(args, "sensor", None)
    preset = getattr(args, "preset", None)
    if preset is not None:
        if path is not None:
            raise UserError("give either --sensor or --preset, not both")
        from pushbroom import presets

        base = presets.load(preset)
        return base.replace(**overrides) if overrides else base
    if path is None and default is not None and len(overrides) < 6:
        path = default
    if path is not None:
        base = load_sensor(path)
        return base.replace(**overrides) if overrides else base
    missing = [n for n in SENSOR_FIELDS[:6] if n not in overrides]
    if missing:
        raise UserError(
            "no sensor given: pass --sensor FILE.toml or all of "
            + ", ".join("--" + n.replace("_", "-") for n in missing)
        )
    return Sensor(**overrides)


def preset_pixel_size(args: argparse.Namespace) -> float | None:
    """The input pixel size a ``--preset`` suggests (its ``default_pixel_size``), else None."""
    preset = getattr(args, "preset", None)
    if preset is None:
        return None
    from pushbroom import presets

    return presets.info(preset).default_pixel_size


#: What an "exists" refusal of the command line suggests.
OVERWRITE_HINT = "pass --overwrite to replace it"


def output_files(paths, *, overwrite: bool, what=None) -> _atomic.OutputFiles:
    """The files a command writes, checked now and committed together (`pushbroom._shared.atomic.OutputFiles`)."""
    return _atomic.OutputFiles(paths, overwrite=overwrite, what=what, hint=OVERWRITE_HINT)


def output_folder(path, *, overwrite: bool, names=(), previous=None, what: str = "OUTDIR",
                  hint: str = "pass --overwrite to replace") -> _atomic.OutputFolder:
    """The folder a command writes into, checked now and committed at the end (`pushbroom._shared.atomic.OutputFolder`)."""
    return _atomic.OutputFolder(path, overwrite=overwrite, names=names, previous=previous, what=what, hint=hint)


def check_output_files(paths, *, overwrite: bool, what=None) -> None:
    """Refuse, before any work, outputs that cannot be written (`pushbroom._shared.atomic.check_file`)."""
    whats = [what] * len(paths) if what is None or isinstance(what, str) else list(what)
    for path, w in zip(paths, whats):
        if path is not None:
            _atomic.check_file(path, what=w or "path", overwrite=overwrite, hint=OVERWRITE_HINT)


def strict_json_values(obj):
    """`obj` with every non-finite float (NaN, +-inf) replaced by None.

    JSON has no NaN or Infinity: a value that does not exist (an MTF50 the
    curve never reaches, a cutoff of a grid image) is written as ``null``.
    Numpy scalars and arrays become plain numbers and lists.
    """
    import numpy as np

    def strict(obj):
        if isinstance(obj, dict):
            return {k: strict(v) for k, v in obj.items()}
        if isinstance(obj, (list, tuple)):
            return [strict(v) for v in obj]
        if isinstance(obj, np.ndarray):
            return strict(obj.tolist())
        if isinstance(obj, np.generic):
            obj = obj.item()
        if isinstance(obj, float) and not math.isfinite(obj):
            return None
        return obj

    return strict(obj)


def dump_json(obj) -> str:
    """Strict JSON text (RFC 8259: no NaN/Infinity tokens; those values are ``null``)."""
    return json.dumps(strict_json_values(obj), indent=2, allow_nan=False) + "\n"


_NUMBER_KINDS = {
    "finite": ("a finite number", lambda x: True),
    "positive": ("a positive number", lambda x: x > 0),
    "non-negative": ("a non-negative number", lambda x: x >= 0),
}


def option_number(option: str, text: str, *, kind: str = "finite") -> float:
    """The value of ``--option`` as a float of the given kind, or a UserError naming it.

    `kind` is ``"finite"``, ``"positive"`` or ``"non-negative"``.
    """
    what, ok = _NUMBER_KINDS[kind]
    try:
        x = float(text)
    except (TypeError, ValueError):
        raise UserError(f"--{option} must be {what}, got {text!r}") from None
    if not (math.isfinite(x) and ok(x)):
        raise UserError(f"--{option} must be {what}, got {text!r}")
    return x


def option_int(option: str, text: str | None, *, minimum: int = 1) -> int | None:
    """The value of ``--option`` as an int >= `minimum` (None stays None), or a UserError."""
    if text is None:
        return None
    what = "a positive integer" if minimum == 1 else ("a non-negative integer" if minimum == 0 else f"an integer >= {minimum}")
    try:
        n = int(text)
    except (TypeError, ValueError):
        raise UserError(f"--{option} must be {what}, got {text!r}") from None
    if n < minimum:
        raise UserError(f"--{option} must be {what}, got {text!r}")
    return n
