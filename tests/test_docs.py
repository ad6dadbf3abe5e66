"""The docs: the Sphinx build (user guide and API reference from the
docstrings) passes with warnings as errors, and nothing users read cites a
file or a discussion they do not have."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
#: The user guide pages that the Sphinx index must include.
GUIDE = ("theory", "simulator", "edge", "sensors", "scale", "restore", "reliability")
#: Public modules, each with an API page.
API_MODULES = ("theory", "sensor", "simulator", "chain", "radiometry", "presets", "edge", "targets",
               "verify", "scale", "io", "geo", "plot", "colour", "bands", "quicklook", "xarray_io", "jitter",
               "restore")
#: Citations of what users do not have: the project's internal theory notes,
#: the shared folder of its developers, its issue tracker.
#: (docs/theory.md is the users' reference; the notes were THEORY.md, in capitals.)
FORBIDDEN = re.compile(r"THEORY\.md|\.\./shared|(?i:\bthe issue\b|\bissues? #?[0-9])")
#: A whole build of the docs takes ~10 s on the project's 2-core machine.
BUILD_TIMEOUT_S = 300


def _user_facing_files():
    yield ROOT / "README.md"
    for pattern in ("docs/**/*.md", "docs/**/*.rst", "docs/*.py", "pushbroom/**/*.py", "pushbroom/**/*.toml",
                    "cli/*.py"):
        yield from sorted(ROOT.glob(pattern))


def test_no_citation_of_files_or_threads_users_do_not_have():
    hits = []
    for path in _user_facing_files():
        for k, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
            if FORBIDDEN.search(line):
                hits.append(f"{path.relative_to(ROOT)}:{k}: {line.strip()}")
    assert not hits, "\n".join(hits)


@pytest.mark.slow
def test_sphinx_builds_with_warnings_as_errors(tmp_path):
    pytest.importorskip("sphinx", reason="the 'docs' extra (part of 'all') builds the docs")
    out = tmp_path / "html"
    res = subprocess.run(
        [sys.executable, "-m", "sphinx", "-W", "--keep-going", "-E", "-q", "-b", "html",
         "-d", str(tmp_path / "doctrees"), str(ROOT / "docs"), str(out)],
        capture_output=True, text=True, timeout=BUILD_TIMEOUT_S,
    )
    assert res.returncode == 0, res.stderr
    for page in GUIDE:
        assert (out / f"{page}.html").is_file(), page
    # every public module's page holds the reference of its documented objects
    for module in API_MODULES:
        html = (out / "api" / f"{module}.html").read_text(encoding="utf-8")
        assert f'id="pushbroom.{module}.' in html, module
    theory = (out / "api" / "theory.html").read_text(encoding="utf-8")
    for name in ("mtf_polar", "cutoff", "nyquist_mtf", "equivalent_bandwidth", "mtf50", "isotropy"):
        assert f'id="pushbroom.theory.{name}"' in theory, name
    assert 'id="pushbroom.simulator.simulate"' in (out / "api" / "simulator.html").read_text(encoding="utf-8")


@pytest.mark.parametrize("line, cites", [
    ("Notes: see THEORY.md sec. 2.", True),
    ("the issue's floors on the edge MTF", True),
    ("the verification floor of issue 4", True),
    ("as asked in issue #13", True),
    ("from ../shared/paper.pdf", True),
    ("the sampling lattice (docs/theory.md sec. 1)", False),
    ("tissue 3 and theory.md", False),
])
def test_the_citation_check_tells_them_apart(line, cites):
    assert bool(FORBIDDEN.search(line)) is cites
