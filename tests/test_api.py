"""The public API users lean on: short import paths, complete __all__, annotations, py.typed.

- every short path of `pushbroom.MODULES` (``pushbroom.edge``, ...) is the
  very module of its subpackage, by ``import`` and by attribute;
- every public module's ``__all__`` names what it defines publicly, and
  nothing it does not have;
- every public function and method in an ``__all__`` is annotated, every
  parameter and the return (numpydoc's parameter sections are checked by the
  docs build, tests/test_docs.py);
- the package ships ``py.typed``.
"""

from __future__ import annotations

import importlib
import inspect
from pathlib import Path

import pytest

import pushbroom

PUBLIC_MODULES = sorted({"pushbroom", "pushbroom.sensor", "pushbroom.theory", "pushbroom.plot",
                         *(f"pushbroom.{full}" for full in pushbroom.MODULES.values())})


@pytest.mark.parametrize("short,full", sorted(pushbroom.MODULES.items()))
def test_short_paths_are_the_modules_themselves(short, full):
    by_import = importlib.import_module(f"pushbroom.{short}")
    assert by_import is importlib.import_module(f"pushbroom.{full}")
    assert getattr(pushbroom, short) is by_import
    assert by_import.__name__ == f"pushbroom.{full}" and by_import.__spec__.name == f"pushbroom.{full}"


def test_short_paths_take_from_imports_and_unknown_names_fail():
    from pushbroom.edge import measure
    from pushbroom.geo import write_geotiff  # noqa: F401

    assert measure is pushbroom.measure.edge.measure
    with pytest.raises(ModuleNotFoundError):
        importlib.import_module("pushbroom.no_such_module")
    with pytest.raises(AttributeError, match="no attribute 'no_such_name'"):
        pushbroom.no_such_name  # noqa: B018


def test_top_level_names():
    assert {"simulate", "reconstruct", "Sensor", "load_sensor", "theory", "SimulationResult",
            "simulate_chunked", "open_chunked", "open_scene", "Scene"} <= set(pushbroom.__all__)
    for name in pushbroom.__all__:
        assert getattr(pushbroom, name) is not None


def _defined_public(mod):
    """Public functions and classes a module defines itself (not imported ones)."""
    for name, obj in vars(mod).items():
        if name.startswith("_") or not (inspect.isfunction(obj) or inspect.isclass(obj)):
            continue
        if getattr(obj, "__module__", None) == mod.__name__:
            yield name


@pytest.mark.parametrize("name", PUBLIC_MODULES)
def test_all_is_complete_and_exists(name):
    mod = importlib.import_module(name)
    assert hasattr(mod, "__all__"), f"{name} has no __all__"
    missing = sorted(set(_defined_public(mod)) - set(mod.__all__))
    assert not missing, f"{name} defines public {missing} outside its __all__"
    absent = sorted(n for n in mod.__all__ if not hasattr(mod, n))
    assert not absent, f"{name}.__all__ lists {absent}, which it does not have"


def _callables(mod):
    for attr in mod.__all__:
        obj = getattr(mod, attr)
        if inspect.isclass(obj):
            for m, v in vars(obj).items():
                if m.startswith("_") and m != "__init__":
                    continue
                fn = v.fget if isinstance(v, property) else getattr(v, "__func__", v)
                if inspect.isfunction(fn) and not (m == "__init__" and "__dataclass_fields__" in vars(obj)):
                    yield f"{attr}.{m}", fn
        elif inspect.isfunction(obj) and obj.__module__.startswith("pushbroom"):
            yield attr, obj


@pytest.mark.parametrize("name", PUBLIC_MODULES)
def test_public_callables_are_annotated(name):
    mod = importlib.import_module(name)
    bad = []
    for qual, fn in _callables(mod):
        sig = inspect.signature(fn)
        missing = [p for p, v in sig.parameters.items()
                   if p not in ("self", "cls") and v.annotation is inspect.Parameter.empty]
        if sig.return_annotation is inspect.Signature.empty and fn.__name__ != "__init__":
            missing.append("return")
        if missing:
            bad.append(f"{qual}: {', '.join(missing)}")
    assert not bad, f"{name}: not annotated: " + "; ".join(bad)


def test_the_package_ships_py_typed():
    assert (Path(pushbroom.__file__).parent / "py.typed").is_file()
