"""The README runs top to bottom: its shell blocks pasted in order into a
shell in an empty folder (beside a copy of samples/), then its Python blocks
in one interpreter, every output name distinct."""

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
