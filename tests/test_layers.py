"""The layers of STYLE.md sec. 1, checked on the source (ast, nothing imported).

- nothing under pushbroom/ imports the command line (cli / pushbroom_cli);
- the theory layer (sensor/, theory/, _shared/checks.py, sensor/bands.py) imports the standard
  library and numpy at module level only; scipy is allowed lazily inside a
  function of theory/ (mtf50's root finder), and other modules of the package
  lazily;
- no two modules of the package import each other, at any level (no cycles).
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
            elif node.module.split(".")[0] == "pushbroom":   # the package's own modules count as relative
                yield node.module.partition(".")[2], True, id(node) in module_level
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
    names = {str(p.relative_to(PACKAGE)) for p in LIBRARY_FILES}
    assert {"__init__.py", "sensor/__init__.py", "theory/__init__.py"} <= names


@pytest.mark.parametrize("path", LIBRARY_FILES, ids=lambda p: str(p.relative_to(PACKAGE)))
def test_library_never_imports_the_command_line(path):
    if path == PACKAGE / "__main__.py":
        # `python -m pushbroom`: the command line's entry point, run as __main__ and never imported by the library
        return
    bad = sorted({name for name, rel, _ in _imports(_parse(path)) if not rel and name in CLI_NAMES})
    assert not bad, f"{path.name} imports {bad}: the library must not depend on the CLI"


THEORY_LAYER = ["sensor/__init__.py", "theory/__init__.py", "_shared/checks.py", "theory/_cells.py",
                "sensor/bands.py"]


@pytest.mark.parametrize("name", THEORY_LAYER)
def test_theory_layer_depends_on_numpy_and_stdlib_only(name):
    allowed_top = set(sys.stdlib_module_names) | {"numpy", "__future__"}
    lazy_ok = {"scipy"} if name == "theory/__init__.py" else set()
    for mod, rel, top in _imports(_parse(PACKAGE / name)):
        if rel:
            # the package's own modules: the theory layer may build on the sensor,
            # the theory and the shared argument checks at import time; anything else only lazily
            assert not top or mod in ("sensor", "_shared.checks", "theory._cells", "theory"), \
                f"{name} imports {mod} at module level"
            continue
        if top:
            assert mod in allowed_top, f"{name} imports {mod} at module level"
        else:
            assert mod in allowed_top | lazy_ok, f"{name} imports {mod} inside a function"


def test_checker_sees_module_level_and_lazy_imports():
    tree = ast.parse("import numpy\nfrom . import x\ndef f():\n    import scipy\n    from .chain import y\n")
    assert sorted(_imports(tree)) == [("", True, True), ("chain", True, False), ("numpy", False, True),
                                      ("scipy", False, False)]


def _short_paths() -> dict[str, str]:
    """pushbroom.MODULES (short path -> module), read from the source."""
    for node in _parse(PACKAGE / "__init__.py").body:
        if isinstance(node, ast.Assign) and getattr(node.targets[0], "id", "") == "MODULES":
            return ast.literal_eval(node.value)
    raise AssertionError("pushbroom/__init__.py defines no MODULES")


def _module_name(path: Path) -> str:
    """Dotted name under the package: sensor/__init__.py -> "sensor", io/geo.py -> "io.geo"."""
    parts = path.relative_to(PACKAGE).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULE_NAMES = {_module_name(p) for p in LIBRARY_FILES}


def _resolve(name: str) -> str:
    """A dotted name under the package -> the module that defines it (short paths followed)."""
    head, _, rest = name.partition(".")
    name = ".".join(filter(None, [_short_paths().get(head, head), rest]))
    while name and name not in MODULE_NAMES:
        name = name.rpartition(".")[0]
    return name


def _package_modules_imported(tree: ast.AST, here: str = ""):
    """Dotted names of the package's modules a module imports, at any level, in any form.

    ``from . import simulator``, ``from .simulator import x``, ``import
    pushbroom.simulator``, ``from pushbroom import simulator`` and
    ``importlib.import_module(".simulator", "pushbroom")`` all give
    ``"simulation.simulator"``; `here` is the importing module's dotted name
    (for relative imports).
    """
    package = here.rpartition(".")[0] if here else ""
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                parts = alias.name.split(".")
                if parts[0] == "pushbroom" and len(parts) > 1:
                    yield _resolve(".".join(parts[1:]))
        elif isinstance(node, ast.ImportFrom):
            module = node.module or ""
            if node.level == 0:
                if module.split(".")[0] != "pushbroom":
                    continue
                base = module.partition(".")[2]
            else:
                up = package.split(".") if package else []
                up = up[: len(up) - (node.level - 1)] if node.level > 1 else up
                base = ".".join(filter(None, [*up, module]))
            for alias in node.names:
                target = _resolve(".".join(filter(None, [base, alias.name])))
                yield target if target else _resolve(base)
        elif isinstance(node, ast.Call) and getattr(node.func, "attr", getattr(node.func, "id", "")) in (
            "import_module",
            "__import__",
        ):
            if node.args and isinstance(node.args[0], ast.Constant) and isinstance(node.args[0].value, str):
                name = node.args[0].value.lstrip(".")
                name = name.partition(".")[2] if name.startswith("pushbroom.") else name
                yield _resolve(name)


@pytest.mark.parametrize("name", ["simulation/scale.py", "simulation/_engine/lattice.py"])
def test_scale_never_imports_the_in_memory_simulator(name):
    """simulator.py dispatches to scale.py (lazily); the way back would be a circle.

    What both need (the block, the result type, the shared checks) lives in
    _engine/lattice.py, which imports neither.
    """
    imported = set(_package_modules_imported(_parse(PACKAGE / name)))
    forbidden = {"simulation.simulator"} | ({"simulation.scale"} if name.endswith("lattice.py") else set())
    assert not imported & forbidden, f"{name} imports {sorted(imported & forbidden)}"


def test_package_import_checker_sees_every_form():
    tree = ast.parse("from . import simulator as sim\nfrom pushbroom.simulation.simulator import x\n"
                     "import pushbroom.simulator\nfrom pushbroom import scale\ndef f():\n    import importlib\n"
                     "    importlib.import_module('.geo', 'pushbroom')\nimport numpy\n"
                     "from pushbroom.simulation._engine import fft\n")
    assert sorted(_package_modules_imported(tree)) == [
        "io.geo", "simulation._engine.fft", "simulation.scale", "simulation.simulator",
        "simulation.simulator", "simulation.simulator"]


def _import_graph() -> dict[str, set[str]]:
    graph = {}
    for path in LIBRARY_FILES:
        here = _module_name(path) if path.name != "__init__.py" else _module_name(path) + ".__init__"
        me = _module_name(path)
        # a package's own submodules are its parts, not a dependency of it
        graph[me] = {m for m in _package_modules_imported(_parse(path), here)
                     if m and m != me and not (path.name == "__init__.py" and m.startswith(me + "."))
                     and not (me == "" or m == "")}
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Every strongly connected component of more than one module (Tarjan)."""
    index, low, stack, on, out, counter = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_cycle_finder_finds_a_cycle_and_only_it():
    assert _cycles({"a": {"b"}, "b": {"a", "c"}, "c": set(), "d": {"c"}}) == [["a", "b"]]


def test_no_two_modules_import_each_other():
    """Lazy imports included: a cycle at any level makes the layers unreadable."""
    assert _cycles(_import_graph()) == []


#: The size a newcomer reads at once: a function's code lines (no docstring, blank or comment lines)
#: and a module's lines.
MAX_FUNCTION_LINES, MAX_MODULE_LINES = 80, 800
CLI_FILES = sorted((PACKAGE.parent / "cli").rglob("*.py"))


def _code_lines(node: ast.AST, lines: list[str]) -> int:
    body = node.body
    if body and isinstance(body[0], ast.Expr) and isinstance(getattr(body[0], "value", None), ast.Constant) \
            and isinstance(body[0].value.value, str):
        body = body[1:]
    if not body:
        return 0
    return sum(1 for text in lines[body[0].lineno - 1: node.end_lineno]
               if text.strip() and not text.strip().startswith("#"))


@pytest.mark.parametrize("path", LIBRARY_FILES + CLI_FILES, ids=lambda p: str(p.relative_to(PACKAGE.parent)))
def test_no_long_function_and_no_long_module(path):
    text = path.read_text(encoding="utf-8")
    lines = text.splitlines()
    assert len(lines) <= MAX_MODULE_LINES, f"{path.name}: {len(lines)} lines"
    long = [(node.name, n) for node in ast.walk(ast.parse(text))
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef))
            and (n := _code_lines(node, lines)) > MAX_FUNCTION_LINES]
    assert not long, f"{path.name}: functions over {MAX_FUNCTION_LINES} code lines: {long}"


def test_the_length_counter_skips_docstrings_blank_lines_and_comments():
    src = 'def f():\n    """Doc.\n\n    more\n    """\n    # note\n\n    a = 1\n    return a\n'
    node = ast.parse(src).body[0]
    assert _code_lines(node, src.splitlines()) == 2
