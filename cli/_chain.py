"""Options of ``pushbroom simulate`` for the image chain: radiometry and noise, GeoTIFF output."""

from __future__ import annotations

import argparse
import math
import sys
import tomllib
from pathlib import Path

import numpy as np

from pushbroom._shared.atomic import one_line

from ._common import UserError, option_int

#: option name -> (Radiometry field, type, help)
RADIOMETRY_OPTIONS = {
    "electrons-per-unit": ("electrons_per_unit", float, "mean electrons per unit of charge per TDI stage"),
    "full-well": ("full_well", float, "full well, electrons"),
    "dark-current": ("dark_current", float, "dark current, electrons per second (needs --integration-seconds)"),
    "read-noise": ("read_noise", float, "read noise, electrons RMS"),
    "prnu": ("prnu", float, "per-detector gain non-uniformity, relative sigma (along-track stripes)"),
    "dsnu": ("dsnu", float, "per-detector dark offset non-uniformity, electrons sigma"),
    "adc-bits": ("adc_bits", int, "ADC bit depth"),
    "adc-gain": ("adc_gain", float, "electrons per DN"),
    "adc-offset": ("offset", float, "ADC offset, DN"),
}


def add_radiometry_arguments(parser: argparse.ArgumentParser) -> None:
    g = parser.add_argument_group(
        "radiometry and noise (off by default; any of these switches it on, then charge_dn.* holds the DN)"
    )
    g.add_argument("--noise", action="store_true",
                   help="apply the radiometry: electrons, shot/dark/read noise, PRNU/DSNU, ADC")
    g.add_argument("--radiometry", metavar="FILE.toml",
                   help="a [radiometry] table (fields of pushbroom.radiometry.Radiometry); "
                        "default: the preset's [radiometry] table, if any")
    for opt, (dest, _, text) in RADIOMETRY_OPTIONS.items():
        g.add_argument("--" + opt, dest="rad_" + dest, metavar="X", help=text)
    g.add_argument("--integration-seconds", dest="integration_seconds", metavar="S",
                   help="integration time of one stage, seconds (for the dark current)")
    g.add_argument("--seed", metavar="N", help="seed of the noise (reproducible runs)")


def _number(opt: str, text: str, kind):
    try:
        x = kind(text)
    except ValueError:
        raise UserError(f"--{opt} must be {'an integer' if kind is int else 'a number'}, got {text!r}") from None
    if kind is float and math.isnan(x):
        raise UserError(f"--{opt} must be a number, got {text!r}")
    return x


def radiometry_from_args(args: argparse.Namespace):
    """The `Radiometry` the options ask for, or None (noise-free, the default)."""
    from pushbroom.radiometry import Radiometry

    given = {dest: (opt, kind, getattr(args, "rad_" + dest, None))
             for opt, (dest, kind, _) in RADIOMETRY_OPTIONS.items()}
    overrides = {dest: _number(opt, text, kind) for dest, (opt, kind, text) in given.items() if text is not None}
    path = getattr(args, "radiometry", None)
    if not (getattr(args, "noise", False) or path is not None or overrides):
        seed_from_args(args), integration_seconds(args)   # a bad value is refused even where none is used
        unused = [f"--{opt}" for opt, dest in (("seed", "seed"), ("integration-seconds", "integration_seconds"))
                  if getattr(args, dest, None) is not None]
        if unused:   # a run the user may think noisy: say it is not
            print(f"pushbroom {args.command}: warning: {' and '.join(unused)} {'has' if len(unused) == 1 else 'have'} "
                  "no effect without --noise (or another radiometry option): the run is noise-free, with no "
                  "charge_dn", file=sys.stderr)
        return None
    base = {}
    if path is not None:
        try:
            data = tomllib.loads(Path(path).read_text(encoding="utf-8"))
        except OSError as exc:
            raise UserError(f"--radiometry {str(path)!r} cannot be read: {exc.strerror or exc}") from None
        except tomllib.TOMLDecodeError as exc:
            raise UserError(f"--radiometry {str(path)!r} is not valid TOML: {exc}") from None
        base = data.get("radiometry", data)
    elif getattr(args, "preset", None) is not None:
        from pushbroom import presets

        r = presets.info(args.preset).radiometry
        base = r.to_dict() if r is not None else {}
    base = dict(base)
    base.update(overrides)
    try:
        radiometry = Radiometry.from_dict(base, source=f"--radiometry {path}" if path else "radiometry options")
    except ValueError as exc:
        raise UserError(one_line(exc)) from None
    if radiometry.dark_current > 0 and integration_seconds(args) is None:
        where = ("--dark-current" if "dark_current" in overrides else
                 f"--radiometry {path}" if path is not None else f"--preset {args.preset}")
        raise UserError(f"a dark current ({where}: {radiometry.dark_current:g} electrons per second) needs "
                        f"--integration-seconds S, the integration time of one stage in seconds: the dark "
                        f"charge is their product")
    return radiometry


def seed_from_args(args: argparse.Namespace) -> int | None:
    return option_int("seed", getattr(args, "seed", None), minimum=0)


def integration_seconds(args: argparse.Namespace) -> float | None:
    text = getattr(args, "integration_seconds", None)
    if text is None:
        return None
    x = _number("integration-seconds", text, float)
    if not math.isfinite(x) or x < 0:
        raise UserError(f"--integration-seconds must be a non-negative number, got {text!r}")
    return x


def tdi_stages(sensor) -> int:
    """Stages of the sensor's TDI factor (product if several), 1 without TDI."""
    from pushbroom.chain import TDI

    n = 1
    for f in sensor.factors:
        if isinstance(f, TDI):
            n *= f.stages
    return n


def apply_radiometry(charge, radiometry, *, sensor, args):
    """`pushbroom.radiometry.apply` with the stages of the sensor and the options' seed."""
    from pushbroom.radiometry import apply

    q = np.asarray(charge, dtype=float)
    nodata = np.isnan(q)   # samples a nodata pixel reaches: no signal, and the DN marks them (`NODATA_DN`)
    q = np.where(nodata, 0.0, q) if nodata.any() else q
    # band-limited imaging of a sharp input can ring slightly below zero; a
    # radiance cannot be negative, so those samples collect no charge
    negative = float(np.mean(q[~nodata] < 0)) if (~nodata).any() else 0.0
    q = np.maximum(q, 0.0)
    try:
        res = apply(q, radiometry, tdi_stages=tdi_stages(sensor),
                    integration_time=integration_seconds(args), seed=seed_from_args(args))
    except ValueError as exc:
        raise UserError(one_line(exc)) from None
    if nodata.any():
        res.dn[nodata] = nodata_dn(res.dn.dtype)
    for text in radiometry_warnings(q, res, radiometry, stages=tdi_stages(sensor),
                                    seconds=integration_seconds(args)):
        print(f"pushbroom simulate: warning: {text}", file=sys.stderr)
    return res, negative


def _dn_range(dn) -> list:
    """[min, max] of the DN of samples with data (the nodata code left out)."""
    valid = dn[dn != nodata_dn(dn.dtype)]
    return [int(valid.min()), int(valid.max())] if valid.size else [None, None]


def nodata_dn(dtype) -> int:
    """The DN that marks a nodata sample: the top code of the stored type, above any ADC's range in it
    (12- or 14-bit codes in uint16, 16 bits and more in uint32: an ADC of exactly 16 or 32 bits shares it)."""
    return int(np.iinfo(dtype).max)


#: Saturated samples above this fraction are reported.
SATURATED_WARN = 0.01


def radiometry_warnings(q, res, radiometry, *, stages: int, seconds: float | None) -> list[str]:
    """What a user should hear about a radiometric run: a signal below its noise floor, saturation.

    The noise floor is the signal-independent temporal noise of one sample:
    read noise, dark shot noise and the ADC's quantisation
    (``sqrt(read^2 + D + G^2 / 12)`` electrons, `pushbroom.radiometry.noise_variance`).
    """
    out = []
    signal = float(np.mean(q)) * radiometry.electrons_per_unit * stages
    dark = radiometry.dark_current * (seconds or 0.0) * stages
    floor = math.sqrt(radiometry.read_noise ** 2 + (dark if radiometry.shot_noise else 0.0)
                      + radiometry.adc_gain ** 2 / 12.0)
    if signal < floor:
        out.append(
            f"the mean signal is {signal:.3g} e- per sample, below its noise floor of {floor:.3g} e- RMS (read "
            f"noise, dark shot noise, quantisation): the DN are mostly noise; --electrons-per-unit "
            f"(e- per unit of the input's values, now {radiometry.electrons_per_unit:g}) sets the signal"
        )
    saturated = float(np.mean(res.saturated))
    if saturated > SATURATED_WARN:
        out.append(
            f"{100 * saturated:.3g}% of the samples are saturated (full well or the ADC's top code "
            f"{radiometry.dn_max}): lower --electrons-per-unit or raise --adc-gain / --full-well"
        )
    return out


def radiometry_metadata(radiometry, result, *, sensor, args, negative_fraction: float) -> dict:
    return {
        "applied": True,
        "negative_charge_clipped_fraction": negative_fraction,
        "parameters": radiometry.to_dict(),
        "tdi_stages": tdi_stages(sensor),
        "integration_seconds": integration_seconds(args),
        "seed": seed_from_args(args),
        "dn_range": _dn_range(result.dn),
        "saturated_fraction": float(np.mean(result.saturated)),
        "electrons": "shot (Poisson) and dark noise, full well, read noise, PRNU/DSNU per detector, ADC",
    }
