"""Sentences the commands print so that their choices are seen: the default
sensor, and why the simulated block has the size it has."""

from __future__ import annotations

import math

import numpy as np


def default_sensor_note(path) -> str:
    """What ``--sensor``'s help says about the sensor used when none is given.

    Parameters
    ----------
    path : os.PathLike or None
        The bundled default sensor file (`_common.default_sensor_path`).

    Returns
    -------
    str
        One sentence naming the file and its fields; argparse help text (no ``%``).
    """
    if path is None:
        return "no default sensor in this installation: give --sensor, --preset or all six fields"
    from pushbroom import load_sensor

    try:
        s = load_sensor(path)
    except (OSError, ValueError):
        return f"default: the bundled {path.name}, which cannot be read in this installation"
    return (
        f"default: the bundled sensor (samples/sensor.toml of the source tree), lengths in input pixels: "
        f"pitch c = {s.pitch:g}, photosite a x b = {s.aperture_length:g} x {s.aperture_width:g}, "
        f"speed |v| = {s.scan_speed:g}, integration tau = {s.integration_time:g}, line period T = "
        f"{s.line_period:g}, scan theta = {s.scan_angle:g} deg from the array, array alpha = "
        f"{s.array_angle:g} deg from +x"
    )


def block_note(sensor, shape, *, pixel_size: float, lines: int, detectors: int) -> str:
    """Why the default block is `detectors` x `lines`: the largest that fits the frame.

    Parameters
    ----------
    sensor : Sensor
    shape : (int, int)
        ``(H, W)`` of the input, pixels.
    pixel_size : float
        Input pixel size in the sensor's length unit.
    lines, detectors : int
        The block simulated (`pushbroom.simulator.default_block` with free sizes).

    Returns
    -------
    str
        One line: the rule, what a single line or detector column would hold,
        and, on the axis that binds, how much of the frame the line offsets
        ``(N - 1) r2`` take.

    Examples
    --------
    >>> from pushbroom import Sensor
    >>> s = Sensor(4.0, 3.6, 3.6, 1.0, 3.2, 4.0, scan_angle=60.0)
    >>> print(block_note(s, (1024, 1024), pixel_size=1.0, lines=256, detectors=129))  # doctest: +NORMALIZE_WHITESPACE
    block: 129 detectors x 256 lines, the most samples whose lattice parallelogram fits in the
    1024 x 1024 frame (one line alone would hold 256 detectors); each line is offset by
    r2 = (2, 3.464) px (scan at 60 deg), and the 255 offsets take 510 of the frame's 1023 px
    along x, leaving room for 129 detectors; --detectors and --lines choose other sizes
    """
    from pushbroom.simulator import default_block

    H, W = shape[:2]
    p = float(pixel_size)
    r1, r2 = (np.asarray(r, dtype=float) / p for r in sensor.lattice_vectors)   # in input pixels
    one_line = default_block(sensor, (H, W), pixel_size=p, lines=1).detectors
    text = (f"block: {detectors} detectors x {lines} lines, the most samples whose lattice parallelogram fits "
            f"in the {H} x {W} frame (one line alone would hold {one_line} detectors)")
    frame = np.array([W - 1, H - 1], dtype=float)
    used_by_lines = (lines - 1) * np.abs(r2)
    used = (detectors - 1) * np.abs(r1) + used_by_lines
    # the axis that binds: the one the block fills most, among those the lines' offsets take part of
    axes = [d for d in range(2) if used_by_lines[d] > 0 and abs(r1[d]) > 0]
    if axes and detectors < one_line:
        d = max(axes, key=lambda k: used[k] / frame[k])
        text += (f"; each line is offset by r2 = ({_g(r2[0])}, {_g(r2[1])}) px (scan at {sensor.scan_angle:g} deg), "
                 f"and the {lines - 1} offsets take {_g(used_by_lines[d])} of the frame's {_g(frame[d])} px "
                 f"along {'xy'[d]}, leaving room for {detectors} detectors")
    return text + "; --detectors and --lines choose other sizes"


def _g(x: float) -> str:
    return f"{x:.4g}" if math.isfinite(x) else str(x)
