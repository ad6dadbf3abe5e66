"""The README runs top to bottom: its shell blocks pasted in order into a
shell in an empty folder (beside a copy of samples/), then its Python blocks
in one interpreter, every output name distinct; and every output it quotes
is what the command prints."""

from __future__ import annotations

import os
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
#: Lines the test does not run, and why: the install is the environment the
#: test runs in; the test suite and the docs build are this suite (test_docs).
NOT_RUN = {
    "pip install": "the environment running this test is the installed project",
    "python -m pytest": "the test suite itself",
    "python -m sphinx": "tests/test_docs.py runs the same build",
}
#: Every command of the README on the 1024^2 sample takes ~1-2 min on the
#: project's 2-core machine; a hung one is stopped well inside CI's limit.
README_TIMEOUT_S = 600


def _blocks(lang: str) -> list[str]:
    text = README.read_text(encoding="utf-8")
    return re.findall(rf"^```{lang}\n(.*?)^```", text, flags=re.S | re.M)


def _commands() -> list[str]:
    """The shell lines in README order, continuation lines joined, the setup step cut off."""
    out = []
    for block in _blocks("sh"):
        for line in block.replace("\\\n", " ").splitlines():
            line = line.strip()
            if not line or line.startswith("#"):
                continue
            if line.startswith("pip install") and "&&" in line:   # install && first run: keep the run
                line = line.split("&&", 1)[1].strip()
            if any(line.startswith(k) for k in NOT_RUN):
                continue
            out.append(line)
    return out


def _outputs(command: str) -> list[str]:
    """The files and folders a command names as its outputs."""
    words = shlex.split(command, comments=True)
    names = []
    for opt in ("-o", "--output", "--truth", "--plot", "--csv", "--report"):
        names += [words[k + 1] for k, w in enumerate(words[:-1]) if w == opt]
    return names


def test_readme_commands_write_distinct_outputs():
    commands = _commands()
    assert len(commands) >= 15, commands      # the blocks were found
    outputs = [name for c in commands for name in _outputs(c)]
    repeated = sorted({n for n in outputs if outputs.count(n) > 1})
    assert not repeated, f"README commands reuse {repeated}: pasted in order, the second one fails"


def test_readme_shell_blocks_name_only_files_they_have():
    """Every input a command reads is in samples/ or written by an earlier command."""
    made = set()
    for command in _commands():
        words = shlex.split(command, comments=True)
        for w in words[2:]:
            if re.search(r"\.(png|jpe?g|tiff?|exr|npy|toml|zarr)$", w) and w not in _outputs(command):
                assert w.startswith("samples/") or w in made, f"{command!r} reads {w!r}, which nothing made"
        made.update(_outputs(command))
        made.update(str(Path(o).with_name(Path(o).stem + ".positions.npy")) for o in _outputs(command))


@pytest.mark.slow
def test_readme_runs_top_to_bottom(tmp_path):
    shutil.copytree(ROOT / "samples", tmp_path / "samples")
    env = dict(os.environ, PATH=os.path.dirname(sys.executable) + os.pathsep + os.environ.get("PATH", ""),
               MPLBACKEND="Agg")
    script = "set -euo pipefail\n" + "\n".join(_commands()) + "\n"
    res = subprocess.run(["bash", "-c", script], cwd=tmp_path, env=env, capture_output=True, text=True,
                         timeout=README_TIMEOUT_S)
    assert res.returncode == 0, f"exit {res.returncode}\n{res.stdout[-3000:]}\n{res.stderr[-3000:]}"
    for name in ("out/charge.exr", "out-aliased/restored.tif", "out-chunked/simulation.zarr",
                 "out-spot5/metadata.json", "out-noise/charge_dn.npy", "mtf.png", "edge-mtf.png",
                 "edge-mtf.csv", "c.positions.npy", "p.positions.npy", "verify-report/verify.md"):
        assert (tmp_path / name).exists(), name
    assert "result: PASS" in res.stdout
    # the Python blocks, in order, in one interpreter, in the same folder
    code = "\n".join(_blocks("python"))
    res = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True,
                         timeout=README_TIMEOUT_S)
    assert res.returncode == 0, res.stderr[-3000:]


# ------------------------------------------------------------------ what the README quotes is what the commands print
#: The README quotes what a command prints in ```text blocks: a `$ COMMAND` line, then lines of its
#: output in the order it prints them (other lines may come between); `...` stands for any text.
#: Inline, "`pushbroom ...` prints `...`" quotes a whole line the same way.
INLINE_QUOTE = re.compile(r"`(pushbroom [^`]+)` prints `([^`]+)`")
#: The quoted commands with the earlier README commands that make their inputs take ~25 s on the
#: project's 2-core machine (the 512^2 GeoTIFF through Sentinel-2 and verify's 8 directions the most).
QUOTES_TIMEOUT_S = 300


def _normal(text: str) -> str:
    return " ".join(text.split())


def _quotes() -> list[tuple[str, list[str]]]:
    """(command, quoted lines) of every ```text block, then of every inline quote, in README order."""
    out: list[tuple[str, list[str]]] = []
    for block in _blocks("text"):
        for line in block.splitlines():
            if line.startswith("$ "):
                out.append((line[2:].strip(), []))
            elif line.strip() and line.strip() != "...":
                assert out, f"README quotes {line!r} before naming its command ($ ...)"
                out[-1][1].append(line)
    text = _normal(README.read_text(encoding="utf-8"))
    out += [(m.group(1), [m.group(2)]) for m in INLINE_QUOTE.finditer(text)]
    return out


def _pattern(quoted: str) -> re.Pattern:
    return re.compile(".*".join(re.escape(p) for p in _normal(quoted).split("...")))


def _mismatch(quoted: list[str], printed: str) -> str | None:
    """The first quoted line not printed, in order, by the command; None when all are."""
    lines = [_normal(x) for x in printed.splitlines()]
    k = 0
    for q in quoted:
        pat = _pattern(q)
        while k < len(lines) and not pat.fullmatch(lines[k]):
            k += 1
        if k == len(lines):
            return q
        k += 1
    return None


def _same_command(a: str, b: str) -> bool:
    return shlex.split(a, comments=True) == shlex.split(b, comments=True)


def _inputs(command: str) -> list[str]:
    words = shlex.split(command, comments=True)
    return [w for w in words[2:] if re.search(r"\.(png|jpe?g|tiff?|exr|npy|toml|zarr)$", w)
            and w not in _outputs(command) and not w.startswith("samples/")]


def _with_what_they_read(quoted: list[str]) -> list[str]:
    """The README commands to run, in README order: the quoted ones and those making their inputs."""
    commands = _commands()
    need: set[int] = set()
    todo = [next(k for k, c in enumerate(commands) if _same_command(c, q)) for q in quoted]
    while todo:
        k = todo.pop()
        if k in need:
            continue
        need.add(k)
        for name in _inputs(commands[k]):
            todo += [j for j in range(k) if name in _outputs(commands[j])
                     or name in (str(Path(o).with_name(Path(o).stem + ".positions.npy")) for o in _outputs(commands[j]))]
    return [commands[k] for k in sorted(need)]


def test_readme_quotes_commands_it_runs():
    quotes = _quotes()
    assert len(quotes) >= 6, quotes          # the blocks were found
    commands = _commands()
    for command, lines in quotes:
        assert lines, f"README names `$ {command}` without quoting what it prints"
        if command != "pushbroom --version":
            assert any(_same_command(command, c) for c in commands), \
                f"README quotes `{command}`, which none of its shell blocks runs"


@pytest.mark.parametrize("quoted, printed, first_missing", [
    (["a 1", "c ... 3"], "a 1\nb 2\nc  and 3\n", None),
    (["c 3", "a 1"], "a 1\nc 3\n", "a 1"),                  # out of order
    (["a 1"], "a 12\n", "a 1"),                              # a whole line, not a part of one
    (["x (1) [2]"], "x (1) [2]\n", None),                    # no regex in the quote
])
def test_the_quote_check_tells_them_apart(quoted, printed, first_missing):
    assert _mismatch(quoted, printed) == first_missing


@pytest.mark.slow
def test_readme_quoted_outputs_are_what_the_commands_print(tmp_path):
    shutil.copytree(ROOT / "samples", tmp_path / "samples")
    env = dict(os.environ, PATH=os.path.dirname(sys.executable) + os.pathsep + os.environ.get("PATH", ""),
               MPLBACKEND="Agg")
    quotes = _quotes()
    printed: dict[str, str] = {}
    for command in _with_what_they_read([c for c, _ in quotes if c != "pushbroom --version"]) + ["pushbroom --version"]:
        res = subprocess.run(["bash", "-c", command], cwd=tmp_path, env=env, capture_output=True, text=True,
                             timeout=QUOTES_TIMEOUT_S)
        assert res.returncode == 0, f"{command}: exit {res.returncode}\n{res.stderr[-3000:]}"
        printed[" ".join(shlex.split(command, comments=True))] = res.stdout + res.stderr
    for command, lines in quotes:
        out = printed[" ".join(shlex.split(command, comments=True))]
        missing = _mismatch(lines, out)
        assert missing is None, f"README quotes {missing!r} from `{command}`, which printed:\n{out[-3000:]}"
    # the directions the README says verify measures are the rows of its table
    verify = next(c for c in printed if c.startswith("pushbroom verify --scan-angle"))
    measured = sorted({float(m) for m in re.findall(r"^\| ([0-9.]+) \|", printed[verify], flags=re.M)})
    listed = re.search(r"that leaves ([0-9, and]+)°", _normal(README.read_text(encoding="utf-8")))
    assert listed, "README lists the directions verify measures"
    assert [float(x) for x in re.split(r", | and ", listed.group(1))] == measured
