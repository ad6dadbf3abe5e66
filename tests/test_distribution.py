"""The distribution: its own name on the package index, a wheel that installs
and runs in a fresh virtual environment, ``pushbroom --version`` naming it."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
import tomllib
import zipfile
from pathlib import Path

import pytest

import pushbroom
from pushbroom_cli.main import DISTRIBUTION, main

ROOT = Path(__file__).resolve().parent.parent
#: What the wheel build needs from the source tree (a copy: the build writes
#: build/ and *.egg-info next to pyproject.toml, never into the checkout).
SOURCES = ("pyproject.toml", "README.md", "LICENSE", "pushbroom", "cli")
#: Building, creating the venv and running the command take ~15 s on the
#: project's 2-core machine; a hung pip is stopped well before CI's limit.
STEP_TIMEOUT_S = 180


def test_pyproject_names_the_distribution():
    meta = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["project"]
    assert meta["name"] == DISTRIBUTION == "pushbroom-mtf"
    assert meta["scripts"] == {"pushbroom": "pushbroom_cli.main:entry"}
    extras = meta["optional-dependencies"]
    assert {"geo", "dask", "test", "docs", "all"} <= set(extras)
    # `all` installs every other extra of this distribution, by its own name
    (requirement,) = extras["all"]
    name, _, listed = requirement.partition("[")
    assert name == "pushbroom-mtf" and listed.endswith("]")
    assert set(listed[:-1].split(",")) == set(extras) - {"all"}


def test_version_names_the_distribution(capsys):
    assert main(["--version"]) == 0
    out = capsys.readouterr().out
    assert out.startswith(f"pushbroom-mtf {pushbroom.__version__} (import package pushbroom from ")
    assert os.path.dirname(pushbroom.__file__) in out


def _copy_sources(dest: Path) -> Path:
    dest.mkdir()
    for name in SOURCES:
        src = ROOT / name
        if src.is_dir():  # symlinks (cli/default_sensor.toml) become the files they name
            shutil.copytree(src, dest / name, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
        else:
            shutil.copy2(src, dest / name)
    return dest


def _run(cmd, **kw):
    res = subprocess.run([str(c) for c in cmd], capture_output=True, text=True, timeout=STEP_TIMEOUT_S, **kw)
    assert res.returncode == 0, f"{cmd}: exit {res.returncode}\n{res.stdout}\n{res.stderr}"
    return res


@pytest.mark.slow
def test_wheel_installs_under_its_own_name_in_a_fresh_venv(tmp_path):
    src = _copy_sources(tmp_path / "src")
    wheels = tmp_path / "wheels"
    _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "--quiet",
          "--wheel-dir", wheels, src])
    (wheel,) = wheels.glob("*.whl")
    assert wheel.name == f"pushbroom_mtf-{pushbroom.__version__}-py3-none-any.whl"
    with zipfile.ZipFile(wheel) as z:
        names = set(z.namelist())
        metadata = z.read(f"pushbroom_mtf-{pushbroom.__version__}.dist-info/METADATA").decode()
    assert {"pushbroom/__init__.py", "pushbroom_cli/main.py", "pushbroom_cli/default_sensor.toml",
            "pushbroom/sensor/presets/fig5.toml", "pushbroom/py.typed",
            "pushbroom/simulation/_engine/fft.py", "pushbroom/measure/edge/_find.py"} <= names
    assert "Name: pushbroom-mtf\n" in metadata and f"Version: {pushbroom.__version__}\n" in metadata

    # a fresh venv, the wheel installed into it; then its dependencies come from this
    # environment, after its own site-packages (added after the install, so that pip does
    # not take this environment's copy of the project for the one to install)
    venv = tmp_path / "venv"
    _run([sys.executable, "-m", "venv", "--without-pip", venv])
    python = venv / "bin" / "python"
    site = Path(_run([python, "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"]).stdout.strip())
    _run([sys.executable, "-m", "pip", "--python", python, "install", "--no-deps", "--no-index", "--quiet", wheel])
    assert (site / f"pushbroom_mtf-{pushbroom.__version__}.dist-info" / "RECORD").is_file()
    outer = {sysconfig.get_path("purelib"), sysconfig.get_path("platlib")}
    (site / "zz_outer_environment.pth").write_text("\n".join(sorted(outer)) + "\n", encoding="utf-8")

    probe = ("import importlib.metadata as m, pushbroom, pushbroom_cli.main as c; "
             "d = m.distribution('pushbroom-mtf'); "
             "print(d.metadata['Name'], d.version, pushbroom.__file__, c.__file__, "
             "m.distribution('pushbroom-mtf').locate_file('pushbroom/__init__.py'))")
    name, version, module, cli_module, located = _run([python, "-c", probe], cwd=tmp_path).stdout.split()
    assert (name, version) == ("pushbroom-mtf", pushbroom.__version__)
    for path in (module, cli_module, located):   # the wheel's copy, not the checkout's
        assert Path(path).resolve().is_relative_to(site.resolve()), path

    script = venv / "bin" / "pushbroom"
    out = _run([script, "--version"], cwd=tmp_path).stdout
    assert out.startswith(f"pushbroom-mtf {pushbroom.__version__} (import package pushbroom from {site}")
    assert "warning" not in out
    # the bundled default sensor ships in the wheel: a command that needs it runs
    out = _run([script, "mtf", "--directions", "0"], cwd=tmp_path).stdout
    assert "sensor:" in out

    # the unrelated 'pushbroom' of the package index installed beside it: --version says so
    other = site / "pushbroom-1.0.0.dist-info"
    other.mkdir()
    (other / "METADATA").write_text("Metadata-Version: 2.1\nName: pushbroom\nVersion: 1.0.0\n", encoding="utf-8")
    out = _run([script, "--version"], cwd=tmp_path).stdout
    assert "warning: the distribution 'pushbroom' 1.0.0 is installed too" in out
    assert "pip uninstall -y pushbroom pushbroom-mtf && pip install pushbroom-mtf" in out
