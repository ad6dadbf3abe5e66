"""pushbroom: what a pushbroom (line-array CCD) sensor sees.

The physics is Gu Tianzhu's general MTF of pushbroom imaging at any angle
between scan and array (see docs/theory.md in the project docs).
"""

from importlib import import_module as _import_module

from . import theory
from .sensor import Sensor, load_sensor

__version__ = "0.1.0"

__all__ = ["Sensor", "load_sensor", "theory", "__version__"]

# Names provided by later layers, imported lazily so that `import pushbroom`
# stays light (numpy only) and optional dependencies load where used.
_LAZY = {
    "simulate": ("simulator", "simulate"),
    "simulator": ("simulator", None),
    "reconstruct": ("simulator", "reconstruct"),
    "SimulationResult": ("simulator", "SimulationResult"),
    "edge": ("edge", None),
    "targets": ("targets", None),
    "verify": ("verify", None),
    "io": ("io", None),
    "colour": ("colour", None),
    "plot": ("plot", None),
    "chain": ("chain", None),
    "radiometry": ("radiometry", None),
    "restore": ("restore", None),
    "presets": ("presets", None),
    "geo": ("geo", None),
    "scale": ("scale", None),
    "jitter": ("jitter", None),
    "simulate_chunked": ("scale", "simulate_chunked"),
    "open_chunked": ("scale", "open_chunked"),
    "scene": ("scene", None),
    "units": ("units", None),
    "nodata": ("nodata", None),
    "open_scene": ("scene", "open_scene"),
    "Scene": ("scene", "Scene"),
}


def __getattr__(name):
    try:
        module, attr = _LAZY[name]
    except KeyError:
        raise AttributeError(f"module 'pushbroom' has no attribute {name!r}") from None
    mod = _import_module(f".{module}", __name__)
    return mod if attr is None else getattr(mod, attr)
