"""The layers of STYLE.md sec. 1, checked on the source (ast, nothing imported).

- nothing under pushbroom/ imports the command line (cli / pushbroom_cli);
- the theory layer (sensor.py, theory.py, _cells.py, bands.py) imports the standard library and
  numpy at module level only; scipy is allowed lazily inside a function of
  theory.py (mtf50's root finder), and sibling modules of the package lazily.
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parent.parent / "pushbroom"
LIBRARY_FILES = sorted(PACKAGE.rglob("*.py"))
CLI_NAMES = {"cli", "pushbroom_cli"}


def _imports(tree: ast.AST):
    """(top-level name, is_relative, at_module_level) for every import in a module."""
    module_level = {id(node) for node in getattr(tree, "body", [])}
    # imports directly under module-level `if`/`try` blocks also run at import time
    for node in getattr(tree, "body", []):
        if isinstance(node, (ast.If, ast.Try)):
            module_level.update(id(n) for n in ast.walk(node))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name.split(".")[0], False, id(node) in module_level
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                yield (node.module or "").split(".")[0], True, id(node) in module_level
            else:
                yield node.module.split(".")[0], False, id(node) in module_level
        elif isinstance(node, ast.Call) and getattr(node.func, "attr", getattr(node.func, "id", "")) in (
            "import_module",
            "__import__",
        ):
            if node.args and isinstance(node.args[0], ast.Constant) and isinstance(node.args[0].value, str):
                name = node.args[0].value
                yield name.lstrip(".").split(".")[0], name.startswith("."), False


def _parse(path: Path) -> ast.AST:
    return ast.parse(path.read_text(encoding="utf-8"), filename=str(path))


def test_library_files_found():
    names = {p.name for p in LIBRARY_FILES}
    assert {"__init__.py", "sensor.py", "theory.py"} <= names


@pytest.mark.parametrize("path", LIBRARY_FILES, ids=lambda p: str(p.relative_to(PACKAGE)))
def test_library_never_imports_the_command_line(path):
    bad = sorted({name for name, rel, _ in _imports(_parse(path)) if not rel and name in CLI_NAMES})
    assert not bad, f"{path.name} imports {bad}: the library must not depend on the CLI"


@pytest.mark.parametrize("name", ["sensor.py", "theory.py", "_checks.py", "_cells.py", "bands.py"])
def test_theory_layer_depends_on_numpy_and_stdlib_only(name):
    allowed_top = set(sys.stdlib_module_names) | {"numpy", "__future__"}
    lazy_ok = {"scipy"} if name == "theory.py" else set()
    for mod, rel, top in _imports(_parse(PACKAGE / name)):
        if rel:
            # sibling modules: the theory layer may build on sensor.py and the
            # shared argument checks at import time; anything else only lazily
            assert not top or mod in ("sensor", "_checks", "_cells", "theory"), f"{name} imports .{mod} at module level"
            continue
        if top:
            assert mod in allowed_top, f"{name} imports {mod} at module level"
        else:
            assert mod in allowed_top | lazy_ok, f"{name} imports {mod} inside a function"


def test_checker_sees_module_level_and_lazy_imports():
    tree = ast.parse("import numpy\nfrom . import x\ndef f():\n    import scipy\n    from .chain import y\n")
    assert sorted(_imports(tree)) == [("", True, True), ("chain", True, False), ("numpy", False, True),
                                      ("scipy", False, False)]


def _package_modules_imported(tree: ast.AST):
    """Names of the package's modules a module imports, at any level, in any form.

    ``from . import simulator``, ``from .simulator import x``, ``import
    pushbroom.simulator``, ``from pushbroom import simulator`` and
    ``importlib.import_module(".simulator", ...)`` all give ``"simulator"``.
    """
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                parts = alias.name.split(".")
                if parts[0] == "pushbroom" and len(parts) > 1:
                    yield parts[1]
        elif isinstance(node, ast.ImportFrom):
            module = node.module or ""
            if node.level == 0:
                if module.split(".")[0] != "pushbroom":
                    continue
                module = module.partition(".")[2]
            if module:
                yield module.split(".")[0]
            else:   # from . import a, b  /  from pushbroom import a, b
                yield from (alias.name for alias in node.names)
        elif isinstance(node, ast.Call) and getattr(node.func, "attr", getattr(node.func, "id", "")) in (
            "import_module",
            "__import__",
        ):
            if node.args and isinstance(node.args[0], ast.Constant) and isinstance(node.args[0].value, str):
                name = node.args[0].value.lstrip(".")
                name = name.partition(".")[2] if name.startswith("pushbroom.") else name
                yield name.split(".")[0]


@pytest.mark.parametrize("name", ["scale.py", "_lattice.py"])
def test_scale_never_imports_the_in_memory_simulator(name):
    """simulator.py dispatches to scale.py (lazily); the way back would be a circle.

    What both need (the block, the result type, the shared checks) lives in
    _lattice.py, which imports neither.
    """
    imported = set(_package_modules_imported(_parse(PACKAGE / name)))
    forbidden = {"simulator"} | ({"scale"} if name == "_lattice.py" else set())
    assert not imported & forbidden, f"{name} imports {sorted(imported & forbidden)}"


def test_package_import_checker_sees_every_form():
    tree = ast.parse("from . import simulator as sim\nfrom .simulator import x\nimport pushbroom.simulator\n"
                     "from pushbroom import scale\ndef f():\n    import importlib\n"
                     "    importlib.import_module('.geo', 'pushbroom')\nimport numpy\n")
    assert sorted(_package_modules_imported(tree)) == ["geo", "scale", "simulator", "simulator", "simulator"]
