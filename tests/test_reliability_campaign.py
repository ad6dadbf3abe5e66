"""Reliability of the commands that write: outputs checked before the work, inputs never replaced, memory
estimated before allocating, an interrupt while loading in one line (docs/reliability.md)."""

from __future__ import annotations

import json
import os
import re
from pathlib import Path

import numpy as np
import pytest
from pushbroom_cli import main as cli_main
from pushbroom_cli.main import main

import pushbroom
from pushbroom import restore
from pushbroom._shared import memory as _memory
from pushbroom.io.chunked import open_chunked

#: A machine of 1 GB available: the memory guards are checked against it, nothing that large is allocated.
SMALL_MACHINE = 10 ** 9
#: Most digits in a row that an error line may hold: a readable figure, not an integer spelled out in full.
MAX_DIGITS = 20


def _one_line(capsys, command: str) -> str:
    """The one error line of a CLI run (captured stderr)."""
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"pushbroom {command}: error:"), err
    assert "Traceback" not in err[0] and not re.search(rf"\d{{{MAX_DIGITS + 1}}}", err[0]), err[0]
    return err[0]


@pytest.fixture()
def simulation(tmp_path) -> Path:
    """A small simulation OUTDIR (noise-free, EXR)."""
    np.save(tmp_path / "in.npy", np.random.default_rng(0).random((96, 96)))
    sim = tmp_path / "sim"
    assert main(["simulate", str(tmp_path / "in.npy"), "-o", str(sim), "--quiet"]) == 0
    return sim


def _no_work(monkeypatch) -> None:
    """Make the restoration itself fail: a refusal that comes first was taken before the work."""
    def work(*args, **kwargs):
        raise AssertionError("the work started")

    monkeypatch.setattr(restore, "restore", work)


def test_restore_refuses_a_fifo_at_an_output_before_the_work(simulation, tmp_path, monkeypatch, capsys):
    prod = tmp_path / "prod"
    prod.mkdir()
    os.mkfifo(prod / "product.exr")
    _no_work(monkeypatch)
    assert main(["restore", str(simulation), "-o", str(prod), "--overwrite"]) == 2
    line = _one_line(capsys, "restore")
    assert "FIFO" in line and "product.exr" in line
    assert sorted(os.listdir(prod)) == ["product.exr"] and not [n for n in os.listdir(tmp_path) if n[0] == "."]


def test_restore_refuses_an_unwritable_product_dir_before_the_work(simulation, tmp_path, monkeypatch, capsys):
    from pushbroom._shared import _atomic_checks

    def refuse(folder, what, path):
        raise _atomic_checks.OutputError(f"cannot write {what} {str(path)!r}: Permission denied")

    monkeypatch.setattr(_atomic_checks, "_probe", refuse)   # what a read-only folder answers
    _no_work(monkeypatch)
    assert main(["restore", str(simulation), "-o", str(tmp_path / "prod")]) == 2
    assert "Permission denied" in _one_line(capsys, "restore")
    assert not (tmp_path / "prod").exists()


def test_restore_refuses_a_product_beyond_memory_with_its_estimate(simulation, tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(_memory, "available_bytes", lambda: SMALL_MACHINE)
    assert main(["restore", str(simulation), "-o", str(tmp_path / "prod"), "--spacing", "0.002"]) == 2
    line = _one_line(capsys, "restore")
    assert "product of 1 band(s) at spacing 0.002 needs about" in line and "1 GB is available" in line
    assert "use a coarser spacing" in line
    assert not (tmp_path / "prod").exists()


@pytest.mark.parametrize("spacing", ["1e-300", "1e-320"])
def test_restore_refuses_a_tiny_spacing_in_a_short_line(simulation, tmp_path, capsys, spacing):
    assert main(["restore", str(simulation), "-o", str(tmp_path / "prod"), "--spacing", spacing]) == 2
    line = _one_line(capsys, "restore")
    assert "gives a product of more than" in line and "use a coarser spacing" in line


def test_restore_verify_refuses_a_large_size_before_the_flat_field(monkeypatch):
    from pushbroom.restoration import restore as _restore_module

    monkeypatch.setattr(_memory, "available_bytes", lambda: SMALL_MACHINE)
    monkeypatch.setattr(_restore_module, "_flat_field", lambda *a, **k: pytest.fail("the flat field was made"))
    sensor = pushbroom.Sensor.from_fill_factors(4.0, scan_angle=60.0)
    with pytest.raises(_memory.NotEnoughMemory, match="rendering a 30000 x 30000 target needs about"):
        restore.verify(sensor, directions=[45.0], size=30000)


def test_verify_restore_report_goes_beside_a_charge_report(tmp_path, monkeypatch, capsys):
    report = tmp_path / "rep"
    report.mkdir()
    for name in ("verify.md", "verify.csv"):   # a charge report: --restore writes other files
        (report / name).write_text("mine")

    def work(*args, **kwargs):
        raise ValueError("the work started")

    monkeypatch.setattr(restore, "verify", work)
    assert main(["verify", "--restore", "--directions", "45", "--report", str(report)]) == 2
    assert "the work started" in _one_line(capsys, "verify")   # not "already holds verify.csv, verify.md"
    (report / "verify_restore.md").write_text("a previous --restore report")
    assert main(["verify", "--restore", "--directions", "45", "--report", str(report)]) == 2
    assert "already holds verify_restore.md" in _one_line(capsys, "verify")


def test_simulate_refuses_an_input_that_its_overwrite_would_replace(simulation, capsys):
    before = {n: (simulation / n).read_bytes() for n in os.listdir(simulation)}
    for name in ("charge.exr", "restored.exr"):
        assert main(["simulate", str(simulation / name), "-o", str(simulation), "--overwrite", "--quiet"]) == 2
        line = _one_line(capsys, "simulate")
        assert f"INPUT {str(simulation / name)!r} is {name!r} of OUTDIR" in line and "another OUTDIR" in line
    assert {n: (simulation / n).read_bytes() for n in os.listdir(simulation)} == before


def test_simulate_refuses_an_input_inside_a_store_that_it_would_replace(tmp_path, capsys):
    pytest.importorskip("zarr")
    pytest.importorskip("dask")
    np.save(tmp_path / "in.npy", np.random.default_rng(1).random((64, 64)))
    out = tmp_path / "out"
    assert main(["simulate", str(tmp_path / "in.npy"), "-o", str(out), "--chunks", "32", "--quiet"]) == 0
    meta = json.loads((out / "simulation.zarr" / "zarr.json").read_text())
    store = out / "simulation.zarr" / "charge"
    assert main(["simulate", str(store), "-o", str(out), "--chunks", "32", "--overwrite", "--quiet"]) == 2
    assert "is inside 'simulation.zarr' of OUTDIR" in _one_line(capsys, "simulate")
    assert json.loads((out / "simulation.zarr" / "zarr.json").read_text()) == meta


def test_an_interrupt_while_the_command_loads_is_one_line(monkeypatch, capsys):
    def interrupted(only=None):
        raise KeyboardInterrupt

    monkeypatch.setattr(cli_main, "build_parser", interrupted)
    assert main(["restore", "sim", "-o", "prod"]) == 130
    assert capsys.readouterr().err.strip().splitlines() == ["pushbroom restore: interrupted"]


@pytest.mark.parametrize("fortran", [False, True])
def test_a_slice_of_an_npy_maps_only_its_rows(tmp_path, monkeypatch, fortran):
    from pushbroom.io.chunked import _NpyReader

    data = np.arange(64 * 8 * 3, dtype=np.float32).reshape(64, 8, 3)
    np.save(tmp_path / "a.npy", np.asfortranarray(data) if fortran else data)
    mapped = []
    memmap = np.memmap

    def recording(*args, **kwargs):
        mapped.append(kwargs["shape"][0])
        return memmap(*args, **kwargs)

    reader = _NpyReader(tmp_path / "a.npy")
    monkeypatch.setattr(np, "memmap", recording)
    for key in [(slice(16, 32), slice(0, 8), slice(0, 3)), (slice(5, 41, 3), slice(2, 7)), (17,), 17,
                slice(48, 64), (slice(60, 70), Ellipsis, slice(1, 2))]:
        assert np.array_equal(reader[key], data[key]), key
    rows = [16, 64, 64, 64, 16, 4]   # a block of rows maps those rows alone; a step or an index, the whole file
    assert mapped == ([64] * len(rows) if fortran else rows)   # Fortran order: the whole file
    assert np.array_equal(open_chunked(tmp_path / "a.npy").compute(scheduler="synchronous"), data)


def test_an_import_that_a_signal_cut_short_is_the_signal_not_a_traceback(monkeypatch, capsys):
    from pushbroom_cli import restore as cli_restore

    from pushbroom._shared.atomic import Terminated

    def run(args):   # what an extension module's import reports when SIGTERM's handler raised inside it
        try:
            raise Terminated(15)
        except Terminated as exc:
            raise ImportError("initialization failed") from exc

    monkeypatch.setattr(cli_restore, "run", run)
    assert main(["restore", "sim", "-o", "prod"]) == 143
    assert capsys.readouterr().err.strip().splitlines() == ["pushbroom restore: terminated by SIGTERM"]


def test_an_mtf_plot_another_run_committed_first_is_named_as_the_option(tmp_path, monkeypatch, capsys):
    from pushbroom import plot

    from pushbroom._shared.atomic import OutputExists

    def committed_first(sensor, path, **kwargs):
        raise OutputExists(f"path {str(path)!r} exists; pass overwrite=True to replace it")

    monkeypatch.setattr(plot, "save_overview", committed_first)
    out = tmp_path / "m.png"
    assert main(["mtf", "--plot", str(out)]) == 2
    assert f"--plot {str(out)!r} exists; pass --overwrite to replace it" in _one_line(capsys, "mtf")


def test_a_verify_report_another_run_committed_first_is_named_as_the_option(tmp_path, monkeypatch, capsys):
    from pushbroom import verify

    from pushbroom._shared.atomic import OutputExists

    def committed_first(rep, folder, **kwargs):
        raise OutputExists(f"path {str(folder)!r} already holds verify.csv, verify.md; pass overwrite=True")

    monkeypatch.setattr(verify, "run", lambda *args, **kwargs: object())
    monkeypatch.setattr(verify, "write_report", committed_first)
    assert main(["verify", "--directions", "45", "--report", str(tmp_path / "rep")]) == 2
    line = _one_line(capsys, "verify")
    assert f"--report {str(tmp_path / 'rep')!r} already holds a report" in line and "--overwrite" in line


@pytest.mark.parametrize("output", ["--plot", "--report"])
def test_edge_mtf_refuses_an_output_that_is_its_own_input(tmp_path, capsys, output):
    """With --overwrite a figure at IMAGE's path (through a link too) would replace the data measured."""
    from pushbroom import targets
    from pushbroom.io import write_image

    img = tmp_path / ("overview.png" if output == "--report" else "e.png")
    write_image(img, targets.edge(128, normal=7.0, sigma=0.8), encoding="linear")
    before = img.read_bytes()
    (tmp_path / "link.png").symlink_to(img)
    if output == "--plot":
        argv = ["edge-mtf", str(img), "--plot", str(tmp_path / "link.png"), "--overwrite"]
    else:   # the report's overview.png in IMAGE's folder
        argv = ["edge-mtf", str(img), "--auto", "--report", str(tmp_path), "--overwrite"]
    assert main(argv) == 2
    assert "the data this run measures" in _one_line(capsys, "edge-mtf")
    assert img.read_bytes() == before
