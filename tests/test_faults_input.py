"""Faults of input, resources, numeric range and output streams: each ends in a clear error or a flagged result.

One test (or a parametrised group) per case of docs/reliability.md's rows on
input: memory refusals (checked through the estimate, never by allocating:
huge images are zero-stride views, huge files are headers), numeric range,
strict JSON, stdout for results only, missing optional extras (their import
made to fail), and the silent wrong results that became errors or warnings.
"""

from __future__ import annotations

import itertools
import json
import math
import re
import struct
import sys
import tracemalloc
import zlib
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose

import pushbroom
from pushbroom import _extras, _memory, edge, radiometry, targets
from pushbroom.io import read_image, write_image
from pushbroom_cli.main import main

ROOT = Path(__file__).resolve().parent.parent

#: The generic sensor of docs/simulator.md: a 60 deg scan, line spacing 3.464 px (divides nothing).
SENSOR = pushbroom.Sensor(4.0, 3.6, 3.6, 1.0, 3.2, 4.0, scan_angle=60.0)
#: The same sensor with its array rotated by 20 deg (the finufft paths).
ROTATED = SENSOR.replace(array_angle=20.0)

#: A machine with 1 GB free, for refusals that must not depend on the test machine.
SMALL_MACHINE = 10**9

#: The generic accuracy floor of docs/edge.md (noise-free edges, [0, 0.5] cycles/px).
ALIGNED_FLOOR = 0.005

#: Power-of-two rescaling is exact; what remains is the fit's own rounding
#: on a different path of float operations.
RESCALE_RTOL = 1e-9


def _one_line_error(capsys, command):
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"pushbroom {command}: error:"), err
    assert "Traceback" not in err[0]
    return err[0]


def _strict_json(text):
    """json.loads that refuses NaN/Infinity tokens (not RFC 8259 JSON)."""
    def refuse(token):
        raise AssertionError(f"non-strict JSON token {token}")

    return json.loads(text, parse_constant=refuse)


@pytest.fixture
def small_machine(monkeypatch):
    monkeypatch.setattr(_memory, "available_bytes", lambda: SMALL_MACHINE)


def _edge_file(tmp_path, normal=5.0, size=64, sigma=1.0, name="e.npy"):
    path = tmp_path / name
    np.save(path, targets.edge(size, normal=normal, sigma=sigma))
    return path


# ------------------------------------------------------------------------- memory: simulate
@pytest.mark.parametrize("guard,boundary,restored", list(itertools.product((True, False), ("periodic", "reflect"),
                                                                         (True, False))))
@pytest.mark.parametrize("sensor", [SENSOR, ROTATED], ids=["aligned", "rotated"])
def test_simulate_estimate_bounds_numpys_peak(guard, boundary, restored, sensor):
    # tracemalloc sees every numpy allocation (not finufft's own): the estimate must cover their peak
    img = np.random.default_rng(1).random((150, 187)).astype(np.float32)
    pushbroom.simulate(img, sensor, guard=guard, boundary=boundary, restored=restored)  # warm caches
    tracemalloc.start()
    try:
        pushbroom.simulate(img, sensor, guard=guard, boundary=boundary, restored=restored)
        peak = tracemalloc.get_traced_memory()[1] + img.nbytes
    finally:
        tracemalloc.stop()
    rotated = sensor is ROTATED
    est = _memory.simulate_bytes(img.shape, img.dtype, guard=guard, boundary=boundary, restored=restored,
                                 rotated=rotated)
    assert peak <= est
    # and the proportional part is the measured multiple of the band
    band = img.nbytes
    assert est == pytest.approx(band * _memory._SIMULATE_PEAK[(guard, rotated, boundary, restored)]
                                + _memory._SIMULATE_FIXED, rel=1e-12)


def test_simulate_estimate_orders_and_bands():
    def est(**kw):
        base = dict(guard=False, boundary="reflect", restored=True, rotated=False)
        base.update(kw)
        return _memory.simulate_bytes((4000, 3000), np.float32, **base) - _memory._SIMULATE_FIXED

    band = 4000 * 3000 * 4
    assert est(rotated=True) > est() > est(boundary="periodic", restored=False)
    assert est(restored=False) < est()
    # float64 doubles the band; an integer input is converted to float64 and kept beside it
    assert _memory.simulate_bytes((4000, 3000), np.float64, guard=True, boundary="periodic", restored=True,
                                  rotated=False) - _memory._SIMULATE_FIXED == pytest.approx(2 * band * 3.9)
    assert _memory.simulate_bytes((4000, 3000), np.uint8, guard=True, boundary="periodic", restored=True,
                                  rotated=False) - _memory._SIMULATE_FIXED == pytest.approx(2 * band * 3.9 + band / 4)
    # three bands: one band's peak, two more input bands, two finished restored bands and the stack of three
    three = _memory.simulate_bytes((4000, 3000, 3), np.float32, guard=True, boundary="periodic", restored=True,
                                   rotated=False) - _memory._SIMULATE_FIXED
    assert three == pytest.approx(band * (3.9 + 2 * 2 + 3))


@pytest.mark.parametrize("guard,boundary,restored", [(True, "reflect", True), (False, "periodic", False),
                                                     (False, "reflect", True)])
def test_simulate_refuses_a_run_beyond_memory_before_allocating(guard, boundary, restored):
    huge = np.broadcast_to(np.float32(0.5), (100_000, 100_000))  # a zero-stride view: 4 bytes of data
    with pytest.raises(_memory.NotEnoughMemory) as info:
        pushbroom.simulate(huge, SENSOR, guard=guard, boundary=boundary, restored=restored)
    msg = str(info.value)
    assert "100000 x 100000 float32" in msg and "GB of memory" in msg and "is available" in msg
    assert "--chunks" in msg
    assert ("restored=False" in msg) == restored
    assert isinstance(info.value, MemoryError) and isinstance(info.value, ValueError)


def test_simulate_refusal_uses_the_available_memory(monkeypatch):
    img = np.ones((64, 64))
    need = _memory.simulate_bytes(img.shape, img.dtype, guard=True, boundary="reflect", restored=True, rotated=False)
    monkeypatch.setattr(_memory, "available_bytes", lambda: int(need) - 1)
    with pytest.raises(_memory.NotEnoughMemory, match=re.escape(f"{_memory.format_bytes(need - 1)} is available")):
        pushbroom.simulate(img, SENSOR)
    monkeypatch.setattr(_memory, "available_bytes", lambda: int(need) + 1)
    assert pushbroom.simulate(img, SENSOR).charge.shape == (16, 9)


def test_cli_simulate_memory_refusal_is_one_line_and_writes_nothing(tmp_path, capsys, monkeypatch):
    np.save(tmp_path / "in.npy", np.full((64, 64), 0.5))
    monkeypatch.setattr(_memory, "available_bytes", lambda: 10**6)
    out = tmp_path / "out"
    assert main(["simulate", str(tmp_path / "in.npy"), "-o", str(out), "--quiet"]) == 2
    line = _one_line_error(capsys, "simulate")
    assert "needs about" in line and "1 MB is available" in line and "--chunks" in line
    assert not out.exists() and sorted(p.name for p in tmp_path.iterdir()) == ["in.npy"]


def test_available_bytes_reads_meminfo_and_the_cgroup(monkeypatch, tmp_path):
    if Path("/proc/meminfo").exists():
        avail = _memory.available_bytes()
        assert avail is not None and avail > 0
    # the smaller of MemAvailable and the cgroup's room
    monkeypatch.setattr(_memory, "_cgroup_room", lambda: 12345)
    assert _memory.available_bytes() == 12345


def test_cgroup_room_v2_v1_and_no_limit(tmp_path):
    assert _memory._cgroup_room(tmp_path) is None                    # no files: no limit
    (tmp_path / "memory.max").write_text("max\n")
    assert _memory._cgroup_room(tmp_path) is None                    # v2 without a limit
    (tmp_path / "memory.max").write_text("1000000\n")
    (tmp_path / "memory.current").write_text("250000\n")
    assert _memory._cgroup_room(tmp_path) == 750000                  # v2: limit - usage
    (tmp_path / "memory.max").unlink()
    (tmp_path / "memory").mkdir()
    (tmp_path / "memory" / "memory.limit_in_bytes").write_text(f"{2**63 - 4096}\n")
    assert _memory._cgroup_room(tmp_path) is None                    # v1's "unlimited"
    (tmp_path / "memory" / "memory.limit_in_bytes").write_text("4000\n")
    (tmp_path / "memory" / "memory.usage_in_bytes").write_text("5000\n")
    assert _memory._cgroup_room(tmp_path) == 0                       # over the limit: no room


def test_check_refuses_an_unbounded_estimate_even_without_meminfo(monkeypatch):
    monkeypatch.setattr(_memory, "available_bytes", lambda: None)
    _memory.check(1e15, what="a run", advice="none")  # unknown memory: not refused
    with pytest.raises(_memory.NotEnoughMemory, match="unbounded"):
        _memory.check(math.inf, what="a run", advice="none")


# ------------------------------------------------------------------------- memory: target
@pytest.mark.parametrize("size", ["50000", "200000"])
def test_target_size_refused_by_the_estimate(tmp_path, capsys, small_machine, size):
    out, truth = tmp_path / "e.npy", tmp_path / "t.csv"
    assert main(["target", "--normal", "5", "--size", size, "-o", str(out), "--truth", str(truth)]) == 2
    line = _one_line_error(capsys, "target")
    n = int(size)
    need = _memory.format_bytes(n * n * 8.0 * targets._RENDER_ARRAYS)
    assert f"rendering a {size} x {size} target needs about {need}" in line and "1 GB is available" in line
    assert not out.exists() and not truth.exists()


def test_target_through_a_sensor_refused_before_rendering(tmp_path, capsys, monkeypatch):
    sensor = tmp_path / "s.toml"
    sensor.write_text(ROTATED.to_toml())
    render = 1000.0 * 1000 * 8 * targets._RENDER_ARRAYS
    run = _memory.simulate_bytes((1000, 1000), np.float64, guard=False, boundary="reflect", restored=True,
                                 rotated=True)
    # room for the rendering but not for the guard-off simulation of it
    monkeypatch.setattr(_memory, "available_bytes", lambda: 2 * 10**8)
    assert render < 2e8 < run
    assert main(["target", "--normal", "5", "--size", "1000", "--through", str(sensor), "--no-guard", "-o",
                 str(tmp_path / "e.npy"), "--truth", str(tmp_path / "t.csv")]) == 2
    line = _one_line_error(capsys, "target")
    assert f"simulating a 1000 x 1000 float64 image (guard off, reflect) needs about {_memory.format_bytes(run)}" in line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.toml"]


# ------------------------------------------------------------------------- memory: edge-mtf --window
@pytest.mark.parametrize("window", ["1e4", "1e5", "1e9"])
def test_edge_mtf_window_beyond_the_roi_refused(tmp_path, capsys, window):
    img = _edge_file(tmp_path)
    assert main(["edge-mtf", str(img), "--window", window]) == 2
    diag = math.hypot(63, 63)
    assert f"error: --window must be at most the ROI's diagonal {diag:.6g}" in _one_line_error(capsys, "edge-mtf")


def test_edge_window_at_the_diagonal_still_measures():
    img = targets.edge(64, normal=5.0, sigma=1.0)
    diag = math.hypot(63, 63)
    m = edge.measure(img, window=diag)
    assert m.window == diag and np.all(np.isfinite(m.mtf))
    with pytest.raises(ValueError, match="taper must be at most the ROI's diagonal"):
        edge.measure(img, window=10.0, taper=diag * 1.01)


def test_edge_fit_memory_estimate_refuses_a_knot_explosion(small_machine):
    # a frequency of 1e6 cycles/px asks for knots 2.5e-7 px apart over the whole window
    img = targets.edge(64, normal=5.0, sigma=1.0)
    with pytest.raises(_memory.NotEnoughMemory, match="spline coefficients at 1 frequencies"):
        edge.measure(img, frequencies=[1e6])


# ------------------------------------------------------------------------- memory: header bombs
def _npy_bomb(path, shape=(100_000, 100_000)):
    header = "{'descr': '<f8', 'fortran_order': False, 'shape': %r, }" % (shape,)
    header = header.ljust(117) + "\n"  # 10 + 118 bytes: the 64-byte alignment np.save uses
    path.write_bytes(b"\x93NUMPY\x01\x00" + struct.pack("<H", len(header)) + header.encode() + bytes(72))
    return path


def test_npy_header_bomb_refused(tmp_path, capsys):
    bomb = _npy_bomb(tmp_path / "bomb.npy")
    assert bomb.stat().st_size == 200
    with pytest.raises(ValueError, match=r"declares 100000 x 100000 float64 samples \(80 GB\) but the file holds 72 B"):
        read_image(bomb)
    assert main(["edge-mtf", str(bomb)]) == 2
    assert "80 GB" in _one_line_error(capsys, "edge-mtf")
    assert main(["simulate", str(bomb), "-o", str(tmp_path / "out")]) == 2
    assert "80 GB" in _one_line_error(capsys, "simulate")
    img = _edge_file(tmp_path)
    assert main(["edge-mtf", str(img), "--positions", str(bomb)]) == 2
    assert "--positions" in _one_line_error(capsys, "edge-mtf")
    if _extras.installed("dask"):  # out of core the file is memory-mapped: its size is checked all the same
        assert main(["simulate", str(bomb), "-o", str(tmp_path / "out"), "--chunks", "32"]) == 2
        assert "80 GB) but the file holds 72 B" in _one_line_error(capsys, "simulate")
        assert not (tmp_path / "out").exists()


def test_npy_whole_but_beyond_memory_refused(tmp_path, small_machine):
    # a real file that declares what it holds, but more than the (patched) machine has
    path = tmp_path / "big.npy"
    np.save(path, np.zeros((8, 8)))
    with open(path, "r+b") as f:  # same header, larger shape: then extend the file to match (sparse)
        data = f.read()
        head = data[:data.index(b"\n") + 1].replace(b"(8, 8), }      ", b"(9000, 9000), }")
        assert len(head) == data.index(b"\n") + 1
        f.seek(0)
        f.write(head)
        f.truncate(len(head) + 9000 * 9000 * 8)
    with pytest.raises(_memory.NotEnoughMemory, match="9000 x 9000 float64 samples"):
        read_image(path)


def _chunk(kind, body):
    return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body) & 0xFFFFFFFF)


def test_png_header_bomb_refused(tmp_path):
    png = tmp_path / "bomb.png"
    png.write_bytes(b"\x89PNG\r\n\x1a\n" + _chunk(b"IHDR", struct.pack(">IIBBBBB", 100_000, 100_000, 16, 0, 0, 0, 0))
                    + _chunk(b"IDAT", zlib.compress(bytes(10))) + _chunk(b"IEND", b""))
    # 1e10 uint16 samples: 2 bytes stored + two float32 copies = 100 GB
    with pytest.raises(_memory.NotEnoughMemory, match=r"100000 x 100000 x 1 uint16 samples, needs about 100 GB"):
        read_image(png)


def test_tiff_header_bomb_refused(tmp_path):
    entries = [(256, 4, 100_000), (257, 4, 100_000), (258, 3, 8), (259, 3, 8), (262, 3, 1), (273, 4, 8),
               (277, 3, 1), (278, 4, 100_000), (279, 4, 16)]
    ifd = struct.pack("<H", len(entries)) + b"".join(
        struct.pack("<HHI", tag, typ, 1) + (struct.pack("<HH", v, 0) if typ == 3 else struct.pack("<I", v))
        for tag, typ, v in entries) + struct.pack("<I", 0)
    tif = tmp_path / "bomb.tif"
    tif.write_bytes(b"II*\x00" + struct.pack("<I", 24) + b"\x78\x9c" + bytes(14) + ifd)
    assert tif.stat().st_size < 200
    with pytest.raises(_memory.NotEnoughMemory, match=r"100000 x 100000 uint8 samples, needs about 90 GB"):
        read_image(tif)


def test_jpeg_header_bomb_refused(tmp_path, small_machine):
    import cv2

    small = tmp_path / "s.jpg"
    cv2.imwrite(str(small), np.full((8, 8, 3), 128, np.uint8))
    data = bytearray(small.read_bytes())
    sof = data.index(b"\xff\xc0")
    assert struct.unpack(">HH", data[sof + 5:sof + 9]) == (8, 8)
    data[sof + 5:sof + 9] = struct.pack(">HH", 65535, 65535)   # the largest frame JPEG can declare
    bomb = tmp_path / "bomb.jpg"
    bomb.write_bytes(bytes(data))
    with pytest.raises(_memory.NotEnoughMemory, match=r"65535 x 65535 x 3 uint8 samples, needs about 116 GB"):
        read_image(bomb)
    assert read_image(small).shape == (8, 8, 3)


def test_exr_header_bomb_refused(tmp_path):
    small = write_image(tmp_path / "s.exr", np.ones((4, 4), np.float32))
    data = bytearray(small.read_bytes())
    key = b"dataWindow\x00box2i\x00"
    at = data.index(key) + len(key)
    assert struct.unpack("<i4i", data[at:at + 20]) == (16, 0, 0, 3, 3)
    data[at + 4:at + 20] = struct.pack("<4i", 0, 0, 99_999, 99_999)
    bomb = tmp_path / "bomb.exr"
    bomb.write_bytes(bytes(data))
    with pytest.raises(_memory.NotEnoughMemory, match=r"100000 x 100000 x 1 float32 samples, needs about 120 GB"):
        read_image(bomb)


# ------------------------------------------------------------------------- numeric range
@pytest.mark.parametrize("value", [1e308, 1e302])
def test_simulate_refuses_values_whose_spectrum_overflows(tmp_path, capsys, value):
    img = np.full((64, 64), value)
    with pytest.raises(ValueError, match="beyond what a float64 spectrum of this 128 x 128 period holds"):
        pushbroom.simulate(img, SENSOR)
    np.save(tmp_path / "in.npy", img)
    assert main(["simulate", str(tmp_path / "in.npy"), "-o", str(tmp_path / "out"), "--format", "npy"]) == 2
    assert "scale the input down" in _one_line_error(capsys, "simulate")
    assert not (tmp_path / "out").exists()


def test_simulate_large_values_in_range_stay_exact():
    # the flat field in, flat field out at 1e290: no overflow, the same relative accuracy as at 1
    r = pushbroom.simulate(np.full((64, 64), 1e290), SENSOR)
    assert np.all(np.isfinite(r.charge)) and np.all(np.isfinite(r.restored))
    assert_allclose(r.charge / 1e290, 1.0, rtol=1e-12)


def test_float32_storage_overflow_refused(tmp_path, capsys):
    data = np.random.default_rng(2).random((16, 16)) * 1e39
    with pytest.raises(ValueError, match=r"beyond float32's range .* would be stored as inf"):
        write_image(tmp_path / "x.exr", data)
    with pytest.raises(ValueError, match="stored as float32"):
        write_image(tmp_path / "x.tif", data)
    write_image(tmp_path / "x.npy", data)  # float64 holds it
    assert not (tmp_path / "x.exr").exists() and not (tmp_path / "x.tif").exists()
    np.save(tmp_path / "in.npy", np.full((64, 64), 1e39))
    assert main(["simulate", str(tmp_path / "in.npy"), "-o", str(tmp_path / "out")]) == 2
    assert "beyond the float32 range" in _one_line_error(capsys, "simulate")
    assert not (tmp_path / "out").exists()
    assert main(["simulate", str(tmp_path / "in.npy"), "-o", str(tmp_path / "out"), "--format", "npy",
                 "--quiet"]) == 0
    charge = np.load(tmp_path / "out" / "charge.npy")
    assert_allclose(charge, 1e39, rtol=1e-12)


def test_metadata_json_is_strict_with_infinite_full_well(tmp_path):
    np.save(tmp_path / "in.npy", np.full((64, 64), 0.5))
    # radiometry on, full_well left at its default inf: JSON has no Infinity, it is null
    assert main(["simulate", str(tmp_path / "in.npy"), "-o", str(tmp_path / "out"), "--quiet", "--noise",
                 "--seed", "1", "--electrons-per-unit", "1000"]) == 0
    meta = _strict_json((tmp_path / "out" / "metadata.json").read_text())
    assert meta["radiometry"]["parameters"]["full_well"] is None
    assert meta["radiometry"]["parameters"]["electrons_per_unit"] == 1000.0


def test_edge_mtf_json_is_strict_when_a_figure_does_not_exist(tmp_path, capsys):
    # a sharp edge (sigma 0.15 px): the MTF stays above 0.5 up to 1 cycle/px, MTF50 is NaN, null in JSON
    img = tmp_path / "e.npy"
    np.save(img, targets.edge(96, normal=5.0, sigma=0.15))
    m = edge.measure(np.load(img))
    assert math.isnan(m.mtf50)
    assert main(["edge-mtf", str(img), "--json"]) == 0
    res = _strict_json(capsys.readouterr().out)
    assert res["mtf50"] is None and res["mtf_at_nyquist"] == pytest.approx(m.mtf_at_nyquist, rel=1e-15)


def test_dump_json_maps_every_non_finite_value_to_null():
    from pushbroom_cli._common import dump_json

    text = dump_json({"a": math.nan, "b": [1.0, -math.inf, np.float64(math.inf)], "c": np.array([np.nan, 2.0]),
                      "d": np.float32(1.5), "e": "NaN"})
    assert _strict_json(text) == {"a": None, "b": [1.0, None, None], "c": [None, 2.0], "d": 1.5, "e": "NaN"}


# ------------------------------------------------------------------------- stdout for results only
def test_edge_mtf_json_parses_with_warnings_triggered(tmp_path, capsys):
    img = tmp_path / "e.npy"
    # 45 deg: poor phase coverage; a short ROI: short-edge and few-sample warnings
    np.save(img, targets.edge(96, normal=45.0, sigma=1.0))
    assert main(["edge-mtf", str(img), "--json", "--roi", "30,30,24,24"]) == 0
    cap = capsys.readouterr()
    res = _strict_json(cap.out)
    assert res["warnings"] and all(f"warning: {w}" in cap.err for w in res["warnings"])


def test_noise_floor_warning_goes_to_stderr(tmp_path, capsys):
    np.save(tmp_path / "in.npy", np.full((64, 64), 0.5))
    assert main(["simulate", str(tmp_path / "in.npy"), "-o", str(tmp_path / "out"), "--noise", "--seed", "1",
                 "--read-noise", "20"]) == 0
    cap = capsys.readouterr()
    # results only: what was written and why the block has its size
    lines = cap.out.splitlines()
    assert lines[0].startswith("wrote ") and len(lines) == 2 and "leaving room for" in lines[1]
    assert "warning:" not in cap.out
    # 0.5 e- of signal against sqrt(20^2 + 1/12) e- of floor
    floor = math.sqrt(400 + 1 / 12)
    assert f"the mean signal is 0.5 e- per sample, below its noise floor of {floor:.3g} e- RMS" in cap.err


def test_chunked_progress_bar_on_stderr(capfd):
    da = pytest.importorskip("dask.array")
    from pushbroom import scale

    (total,) = scale.compute(da.ones(8, chunks=1).sum(), progress=True, scheduler="sync")
    out, err = capfd.readouterr()
    assert total == 8.0 and out == "" and "100%" in err


def test_cli_chunked_progress_and_summary_streams(tmp_path, capfd):
    pytest.importorskip("zarr")
    np.save(tmp_path / "in.npy", np.random.default_rng(3).random((96, 96)))
    assert main(["simulate", str(tmp_path / "in.npy"), "-o", str(tmp_path / "out"), "--chunks", "48"]) == 0
    out, err = capfd.readouterr()
    lines = out.strip().splitlines()   # results only: what was written and why the block has its size
    assert lines[0].startswith("wrote ") and len(lines) == 2 and "leaving room for" in lines[1]
    assert "100%" in err


# ------------------------------------------------------------------------- missing optional extras
def _block(monkeypatch, *modules):
    for name in modules:  # a None entry makes `import name` raise ImportError
        monkeypatch.setitem(sys.modules, name, None)


def test_missing_extra_messages_come_from_one_constant(monkeypatch):
    assert _extras.install_command("geo") == f"pip install '{_extras.DISTRIBUTION}[geo]'"
    monkeypatch.setattr(_extras, "DISTRIBUTION", "renamed")
    _block(monkeypatch, "rasterio")
    with pytest.raises(_extras.MissingExtra, match=re.escape("pip install 'renamed[geo]'")) as info:
        _extras.require("geo", "GeoTIFF support")
    assert isinstance(info.value, ImportError) and info.value.name == "rasterio"


def test_format_geotiff_without_the_geo_extra(tmp_path, capsys, monkeypatch):
    np.save(tmp_path / "in.npy", np.full((64, 64), 0.5))
    _block(monkeypatch, "rasterio", "affine")
    assert main(["simulate", str(tmp_path / "in.npy"), "-o", str(tmp_path / "out"), "--format", "geotiff"]) == 2
    line = _one_line_error(capsys, "simulate")
    assert "--format geotiff needs the optional extra 'geo'" in line and "pip install 'pushbroom-mtf[geo]'" in line
    assert not (tmp_path / "out").exists()
    from pushbroom import geo

    with pytest.raises(ValueError, match=re.escape("pip install 'pushbroom-mtf[geo]'")):
        geo.read_geotiff(tmp_path / "in.npy")


@pytest.mark.parametrize("blocked", ["dask", "zarr", "distributed"])
def test_chunks_without_the_dask_extra(tmp_path, capsys, monkeypatch, blocked):
    np.save(tmp_path / "in.npy", np.full((64, 64), 0.5))
    _block(monkeypatch, blocked, *(["dask.array"] if blocked == "dask" else []))
    assert main(["simulate", str(tmp_path / "in.npy"), "-o", str(tmp_path / "out"), "--chunks", "32"]) == 2
    line = _one_line_error(capsys, "simulate")
    assert "--chunks / --scheduler (out-of-core simulation) needs the optional extra 'dask'" in line
    assert "pip install 'pushbroom-mtf[dask]'" in line and not (tmp_path / "out").exists()
    with pytest.raises(_extras.MissingExtra, match="pushbroom-mtf\\[dask\\]"):
        pushbroom.simulate(str(tmp_path / "in.npy"), SENSOR)


def test_geotiff_input_without_the_geo_extra_is_refused_not_flattened(tmp_path, capsys, monkeypatch):
    pytest.importorskip("rasterio")
    from pushbroom import geo

    tif = tmp_path / "scene.tif"
    geo.write_geotiff(tif, np.full((64, 64), 0.5, np.float32), transform=(10.0, 0.0, 500000.0, 0.0, -10.0, 4e6),
                      crs="EPSG:32633")
    assert geo.has_geokeys(tif) and not geo.has_geokeys(tmp_path / "none.npy")
    _block(monkeypatch, "rasterio", "affine")
    assert main(["simulate", str(tif), "-o", str(tmp_path / "out")]) == 2
    line = _one_line_error(capsys, "simulate")
    assert "is a GeoTIFF; keeping its georeferencing needs the optional extra 'geo'" in line
    assert "--format exr, tiff or npy" in line and not (tmp_path / "out").exists()
    # flattening it is the user's explicit choice
    assert main(["simulate", str(tif), "-o", str(tmp_path / "out"), "--format", "npy", "--quiet"]) == 0
    assert (tmp_path / "out" / "charge.npy").exists()


# ------------------------------------------------------------------------- silent wrong results
@pytest.mark.parametrize("sigma", [0.0, 0.5])
def test_edge_exactly_along_the_samples_refused(tmp_path, capsys, sigma):
    # a step (or a 0.5 px blur) along the columns: the pixel grid aliases its ESF
    img = targets.edge(64, normal=0.0, sigma=sigma)
    with pytest.raises(ValueError, match="lies exactly along a column of the samples .* not band-limited"):
        edge.measure(img)
    with pytest.raises(ValueError, match="lies exactly along a row of the samples"):
        edge.measure(img.T)
    path = _edge_file(tmp_path, normal=0.0, sigma=sigma)
    assert main(["edge-mtf", str(path)]) == 2
    assert "slant the edge" in _one_line_error(capsys, "edge-mtf")


@pytest.mark.parametrize("sigma", [1.5, 2.0])
def test_edge_along_the_samples_but_band_limited_measures_the_truth(sigma):
    # a blur of 1.5 px or more: the grid's samples hold the whole ESF, the measurement is sound
    img = targets.edge(96, normal=0.0, sigma=sigma)
    m = edge.measure(img)
    sel = m.frequency <= 0.5
    assert np.max(np.abs(m.mtf - targets.edge_mtf(m.frequency, sigma=sigma))[sel]) <= ALIGNED_FLOOR
    assert any("phase coverage" in w for w in m.warnings)


def test_verify_measures_a_restored_edge_along_the_grid():
    # a rotated array at phi = 70 deg puts the edge along the image rows; the restored image is band-limited
    from pushbroom import verify

    rep = verify.run(SENSOR.replace(array_angle=20.0), directions=[70.0], size=192, guards=(True,),
                     sources=("restored",))
    assert rep.rows()[0]["normal_deg"] == pytest.approx(90.0) and rep.passed


def test_slanted_int8_edge_is_not_mistaken_for_an_aligned_one():
    # the spread of signed integers is taken in float: int8 127 - (-128) would wrap to -1 and look flat
    img = np.rint(targets.edge(64, normal=85.0, sigma=0.5, low=0.0, high=1.0) * 255.0 - 128.0).astype(np.int8)
    assert img.min() == -128 and img.max() == 127
    m = edge.measure(img)
    assert m.normal_angle == pytest.approx(85.0, abs=0.1)


def test_edge_along_the_samples_on_a_lattice_refused():
    # lattice samples whose rows are identical: the edge is parallel to r1
    r1, r2 = SENSOR.lattice_vectors
    m, n = np.meshgrid(np.arange(40), np.arange(30))
    pos = m[..., None] * r1 + n[..., None] * r2
    values = np.broadcast_to((np.arange(30) >= 15).astype(float)[:, None], (30, 40))
    with pytest.raises(ValueError, match="lies exactly along a row"):
        edge.measure(values, positions=pos)


@pytest.mark.parametrize("offset", ["1000", "-40"])
def test_target_offset_without_an_edge_refused(tmp_path, capsys, offset):
    assert main(["target", "--normal", "5", "--size", "64", "--offset", offset, "-o", str(tmp_path / "e.npy"),
                 "--truth", str(tmp_path / "t.csv")]) == 2
    assert "offset must keep the edge inside the 64 x 64 image" in _one_line_error(capsys, "target")
    assert not (tmp_path / "e.npy").exists()


def test_target_offset_at_the_last_pixel_keeps_an_edge():
    reach = 0.5 * (math.cos(math.radians(5.0)) * 63 + math.sin(math.radians(5.0)) * 63)
    img = targets.edge(64, normal=5.0, sigma=0.0, low=0.0, high=1.0, offset=reach * (1 - 1e-9))
    assert img.max() == 1.0 and img.min() == 0.0   # the far corner is on the bright side


@pytest.mark.parametrize("factor", [1e-300, 1e300, 1e-200, 1e200])
def test_edge_measure_at_extreme_scales_matches_unit_scale(factor):
    img = targets.edge(64, normal=5.0, sigma=1.0)
    ref = edge.measure(img)
    m = edge.measure(img * factor)
    assert_allclose(m.mtf, ref.mtf, rtol=RESCALE_RTOL, atol=1e-12)
    assert m.mtf50 == pytest.approx(ref.mtf50, rel=RESCALE_RTOL)
    assert_allclose(m.levels / factor, ref.levels, rtol=RESCALE_RTOL)
    assert m.contrast / factor == pytest.approx(ref.contrast, rel=RESCALE_RTOL)
    assert_allclose(m.esf / factor, ref.esf, rtol=RESCALE_RTOL, atol=1e-12)


def test_sensor_file_with_top_level_fields_beside_a_table_refused(tmp_path, capsys):
    path = tmp_path / "s.toml"
    path.write_text("pitch = 99\n" + SENSOR.to_toml())
    with pytest.raises(ValueError, match=r"sensor field\(s\) pitch at the top level beside a \[sensor\] table are "
                                         "ambiguous"):
        pushbroom.load_sensor(path)
    assert main(["mtf", "--sensor", str(path)]) == 2
    assert "ambiguous" in _one_line_error(capsys, "mtf")
    # either form alone is fine
    path.write_text(SENSOR.to_toml().replace("[sensor]\n", ""))
    assert pushbroom.load_sensor(path) == SENSOR


def test_masked_array_refused_or_taken_whole():
    img = np.ma.masked_array(np.random.default_rng(4).random((64, 64)), mask=np.zeros((64, 64), bool))
    # nothing masked: the data, exactly
    assert_allclose(pushbroom.simulate(img, SENSOR).charge, pushbroom.simulate(img.data, SENSOR).charge, rtol=0)
    img[3, 5] = np.ma.masked
    img[10, 1] = np.ma.masked
    with pytest.raises(ValueError, match=r"masked array with 2 masked pixel\(s\).*image.filled"):
        pushbroom.simulate(img, SENSOR)


def test_huge_electrons_per_unit_saturates_and_says_so(tmp_path, capsys):
    np.save(tmp_path / "in.npy", np.full((64, 64), 0.5))
    assert main(["simulate", str(tmp_path / "in.npy"), "-o", str(tmp_path / "out"), "--noise", "--seed", "1",
                 "--electrons-per-unit", "1e30"]) == 0
    err = capsys.readouterr().err
    assert "100% of the samples are saturated" in err and "Traceback" not in err
    assert np.all(np.load(tmp_path / "out" / "charge_dn.npy") == 4095)


def test_poisson_beyond_numpys_range_uses_the_normal_limit():
    lam = np.full(20000, 1e16)
    draws = radiometry._poisson(np.random.default_rng(5), lam)
    # mean and variance of the Poisson law (both lam): standard errors sqrt(lam/n) and lam sqrt(2/n)
    assert abs(draws.mean() - 1e16) < 5 * math.sqrt(1e16 / lam.size)
    assert draws.var() == pytest.approx(1e16, rel=5 * math.sqrt(2 / lam.size))
    small = radiometry._poisson(np.random.default_rng(5), np.full(5, 3.0))
    assert np.array_equal(small, np.random.default_rng(5).poisson(np.full(5, 3.0)).astype(float))
    with pytest.raises(ValueError, match="overflows float64"):
        radiometry.apply(np.full((2, 2), 1e10), radiometry.Radiometry(electrons_per_unit=1e300))


def test_readme_noise_example_is_above_its_noise_floor(tmp_path, capsys):
    text = (ROOT / "README.md").read_text(encoding="utf-8").replace("\\\n", " ")
    line = next(ln for ln in text.splitlines() if "--noise" in ln and "--read-noise" in ln)
    opts = line.split("#")[0].split()
    given = {opts[i]: opts[i + 1] for i in range(len(opts) - 1)
             if opts[i].startswith("--") and re.fullmatch(r"[0-9.e+-]+", opts[i + 1])}
    values = {k: float(v) for k, v in given.items()}
    r = radiometry.Radiometry(electrons_per_unit=values["--electrons-per-unit"], read_noise=values["--read-noise"],
                              full_well=values.get("--full-well", math.inf), adc_gain=values.get("--adc-gain", 1.0))
    # a mid-grey scene: signal far above the floor, bright white below the full well and the ADC's top code
    floor = math.sqrt(r.read_noise ** 2 + r.adc_gain ** 2 / 12)
    assert 0.18 * r.electrons_per_unit > 10 * floor
    assert r.electrons_per_unit <= r.full_well and r.full_well / r.adc_gain <= r.dn_max
    # the same options on the command line: no warning
    np.save(tmp_path / "in.npy", np.full((64, 64), 0.18))
    argv = ["simulate", str(tmp_path / "in.npy"), "-o", str(tmp_path / "out"), "--quiet", "--noise", "--seed", "1"]
    argv += [t for k, v in given.items() if k != "--seed" for t in (k, v)]
    assert main(argv) == 0
    assert "warning" not in capsys.readouterr().err


def test_chunked_run_refuses_values_whose_spectrum_overflows(tmp_path, capsys):
    da = pytest.importorskip("dask.array")
    from pushbroom import scale

    img = da.from_array(np.full((64, 64), 1e308), chunks=32)
    for guard in (True, False):
        with pytest.raises(ValueError, match="image values reach 1e\\+308 in .*128 x 128 period"):
            scale.simulate_chunked(img, SENSOR, chunks=32, guard=guard).compute()
    np.save(tmp_path / "in.npy", np.full((64, 64), 1e308))
    assert main(["simulate", str(tmp_path / "in.npy"), "-o", str(tmp_path / "out"), "--chunks", "32",
                 "--quiet"]) == 2
    assert "scale the input down" in _one_line_error(capsys, "simulate")
    assert not (tmp_path / "out").exists()


def test_an_unforeseen_memory_error_is_one_line(tmp_path, capsys, monkeypatch):
    from pushbroom_cli import edge_mtf

    def exhausted(*args, **kwargs):
        raise MemoryError("Unable to allocate 80.0 GiB")

    monkeypatch.setattr(edge_mtf, "_read", exhausted)
    assert main(["edge-mtf", str(tmp_path / "e.npy")]) == 2
    line = _one_line_error(capsys, "edge-mtf")
    assert "out of memory (Unable to allocate 80.0 GiB)" in line
