"""``pushbroom edge-mtf SIMDIR``: the charge of a ``pushbroom simulate`` folder, measured on its lattice.

The folder is read by the one reader of a simulate output (``pushbroom
restore``'s): its charge (the DN turned back into charge when the run applied
the radiometry), the sample positions and the sensor. Each edge's curve is
then reported beside eq. (21) (`pushbroom.theory.mtf_polar`) along its own
normal, with the guard filter as the run had it, times the scene's own MTF
where the input says what it is (docs/theory.md sec. 4: the charge's
transfer is the sensor's times the scene's).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from ._common import UserError

__all__ = ["Expectation", "Lattice", "band_index", "is_folder", "read_lattice"]

#: Options that give what a simulate folder records itself.
_RECORDED = {"positions": "the sample positions (positions.npy)", "pixel_size": "its lengths",
             "sensor": "its sensor", "linear": "linear charge"}


@dataclass(frozen=True, repr=False, eq=False)   # never compared or shown: no generated code to load
class Expectation:
    """What the samples should show along an edge normal: eq. (21), times the scene's MTF where known.

    Parameters
    ----------
    sensor : pushbroom.Sensor
        The sensor, its lengths in the unit of the measurement (frequencies
        in cycles per that unit).
    guard : bool, default True
        The guard filter's rect in the theory, as the samples were taken.
    guard_cell : str, default "parallelogram"
        The guard filter's cell (`pushbroom.theory.mtf_polar`).
    scene_mtf : callable, optional
        ``scene_mtf(frequency, normal_angle) -> mtf``: the scene's own MTF
        (normal angle in degrees, image frame); None where it is unknown.
    scene : str, optional
        What `scene_mtf` is, in words.
    """

    sensor: object
    guard: bool = True
    guard_cell: str = "parallelogram"
    scene_mtf: Callable | None = None
    scene: str | None = None

    def theory(self, frequency, normal_angle: float) -> np.ndarray:
        """Eq. (21) along the normal `normal_angle` (degrees from image +x) at `frequency`."""
        from pushbroom import theory

        return np.asarray(theory.mtf_polar(self.sensor, frequency, normal_angle - self.sensor.array_angle,
                                           guard=self.guard, guard_cell=self.guard_cell), dtype=float)

    def expected(self, frequency, normal_angle: float) -> np.ndarray:
        """`theory` times the scene's MTF (the theory alone where the scene's is unknown)."""
        t = self.theory(frequency, normal_angle)
        if self.scene_mtf is None:
            return t
        return t * np.asarray(self.scene_mtf(np.asarray(frequency, dtype=float), normal_angle), dtype=float)

    def describe(self) -> str:
        """One sentence naming the curve the measurement stands beside."""
        text = ("eq. (21) along each edge's normal (pushbroom.theory.mtf_polar), guard "
                + ("on" if self.guard else "off") + ("" if self.guard_cell == "parallelogram"
                                                      else f" ({self.guard_cell} cell)"))
        return text if self.scene is None else f"{text}, times the scene's own MTF: {self.scene}"


@dataclass(frozen=True, repr=False, eq=False)   # never compared or shown: no generated code to load
class Lattice:
    """A simulate folder's samples in the unit they are measured in, and what they should show.

    Parameters
    ----------
    data : (lines, detectors) ndarray
        The charge of one band, NaN where no data reached a sample.
    positions : (lines, detectors, 2) ndarray
        The samples' (x, y), in `unit`.
    unit : str
        The length unit: the ground unit where the folder has one, else the sensor's.
    expectation : Expectation
        Eq. (21) of the folder's sensor and guard, times the scene's MTF where known.
    source : str
        The file the charge came from.
    """

    data: np.ndarray
    positions: np.ndarray
    unit: str
    expectation: Expectation
    source: str


def is_folder(path: str) -> bool:
    """True when IMAGE names a folder (a simulate output, or refused as not one)."""
    return Path(path).is_dir()


def read_lattice(args) -> Lattice:
    """The charge, positions, unit and theory of the simulate folder ``args.image``; UserError if unusable."""
    from .restore import read_simulation   # the reader of a simulate OUTDIR, shared with restore

    folder = Path(args.image)
    for name, what in _RECORDED.items():
        if getattr(args, name, None) not in (None, False):
            raise UserError(f"--{name.replace('_', '-')} is for an image file: SIMDIR {str(folder)!r} records "
                            f"{what}")
    sim = read_simulation(folder, what="IMAGE")
    meta, sensor = sim["meta"], sim["sensor"]
    guard = bool(meta.get("guard", True))
    if guard and not getattr(args, "guard", True):
        raise UserError(f"--no-guard: SIMDIR {str(folder)!r} was simulated with the guard filter on; its theory "
                        "is the guard-on one")
    data, positions = _one_band(sim["charge"], np.asarray(sim["positions"], dtype=float), args.band, folder)
    scale, unit = _ground_scale(meta, sensor, sim["pixel_size"])
    scene_mtf, scene = _scene_mtf(meta, sim["pixel_size"] * scale, unit, folder)
    expect = Expectation(sensor.scaled(scale) if scale != 1.0 else sensor, guard=guard,
                         guard_cell=str(meta.get("guard_cell", "parallelogram")), scene_mtf=scene_mtf, scene=scene)
    return Lattice(data=data, positions=positions * scale, unit=unit, expectation=expect,
                   source=str(folder / sim["source"]))


def _one_band(charge: np.ndarray, positions: np.ndarray, band: str | None, folder: Path):
    """The (lines, detectors) charge of one band (``--band K`` of a multi-band run) and its positions."""
    if positions.ndim != 3 or positions.shape[-1] != 2:
        raise UserError(f"SIMDIR {str(folder)!r} holds samples of {positions.shape[0]} arrays (positions "
                        f"{positions.shape}): edge-mtf measures one lattice")
    if charge.ndim == 2:
        if band not in (None, "0"):
            raise UserError(f"--band {band} given but SIMDIR {str(folder)!r} has one band")
        return charge, positions
    if band is None:
        raise UserError(f"SIMDIR {str(folder)!r} has {charge.shape[2]} bands; choose one with --band K")
    return charge[..., band_index(band, charge.shape[2])], positions


def band_index(band: str, count: int) -> int:
    """The 0-based band of ``--band K`` among `count` bands; UserError if it is not one."""
    try:
        k = int(band)
    except ValueError:
        raise UserError(f"--band must be an integer, got {band!r}") from None
    if not 0 <= k < count:
        raise UserError(f"--band must be in 0..{count - 1}, got {band!r}")
    return k


def _ground_scale(meta: dict, sensor, pixel_size: float) -> tuple[float, str]:
    """(ground units per sensor length unit, unit name) of the folder's lengths.

    A georeferenced input whose square pixels lie along the axes gives the
    ground unit of its CRS (lengths in the image's own frame, as
    ``edge-mtf`` measures a GeoTIFF); a focal-plane unit with its ground
    sample distance gives metres on the ground; otherwise the sensor's
    length unit (``px``: input pixels).
    """
    scale, own = _own_unit(sensor)
    g = meta.get("georeference") or {}
    t = g.get("input_transform")
    if not t or len(t) < 6:
        return scale, own
    a, b, _, d, e, _ = (float(v) for v in t[:6])
    if b != 0 or d != 0 or not abs(a) == abs(e) > 0:
        return scale, own
    unit = (meta.get("input") or {}).get("pixel_unit")
    return abs(a) / pixel_size, {"m": "m", None: "CRS unit"}.get(unit, unit)


def _own_unit(sensor) -> tuple[float, str]:
    """(factor, name) of the sensor's length unit: focal-plane lengths as metres on the ground where known."""
    u = sensor.length_unit
    if u is None:
        return 1.0, "length unit"
    if u.plane == "focal" and u.ground_sample_distance is not None:
        return float(u.ground_metres(sensor.pitch)), "m"
    return 1.0, u.symbol


def _scene_mtf(meta: dict, input_pixel: float, unit: str, folder: Path):
    """(scene MTF, what it is) from the input's description beside it, else (None, None).

    The simulate input ``X.png`` may come with ``X.json`` (as the bundled
    sample ``samples/calibration_site.json``) naming the file and the
    Gaussian blur of every target, ``blur_sigma_px``: the scene's MTF along
    any normal is then ``exp(-2 pi^2 sigma^2 f^2)``. It is taken only when
    the input still is the file the run read (its SHA-256 in metadata.json).
    `input_pixel` is the input pixel in the measurement's unit.
    """
    inp = meta.get("input") or {}
    path, digest = inp.get("path"), inp.get("sha256")
    if not isinstance(path, str) or not isinstance(digest, str):
        return None, None
    image = Path(path)
    candidates = [image] if image.is_absolute() else [image, folder.parent / image]
    for image in candidates:
        sigma = _described_sigma(image, digest)
        if sigma is not None:
            s = sigma * input_pixel

            def gaussian(frequency, normal_angle, s=s):
                from pushbroom import targets   # the blurred target's own MTF, point-sampled

                return targets.edge_mtf(frequency, sigma=s)

            size = "" if s == sigma and unit == "px" else f" = {s:.6g} {unit}"
            return gaussian, (f"exp(-2 pi^2 sigma^2 f^2), sigma = {sigma:g} input px{size} (blur_sigma_px "
                              f"of {image.with_suffix('.json').name})")
    return None, None


def _described_sigma(image: Path, digest: str) -> float | None:
    """``blur_sigma_px`` of the description ``image.json`` of `image`, if `image` has the SHA-256 `digest`."""
    from pushbroom._shared.atomic import _read_regular   # a FIFO is never opened

    from ._simulate_outputs import sha256

    try:
        raw = _read_regular(image.with_suffix(".json"))
        desc = json.loads(raw.decode("utf-8")) if raw is not None else None
        if not isinstance(desc, dict) or desc.get("file") != image.name or not image.is_file():
            return None
        sigma = float(desc["blur_sigma_px"])
        if not (math.isfinite(sigma) and sigma >= 0) or sha256(image) != digest:
            return None
        return sigma
    except (OSError, ValueError, KeyError, TypeError):
        return None
