"""``pushbroom simulate``: outputs, metadata, atomic writes, refusals and one-line errors.

Most tests replace the library call by a small stand-in (the command's job is
reading, validating, writing); the end-to-end tests at the bottom run the real
simulator.
"""

from __future__ import annotations

import ast
import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

import pushbroom
from pushbroom.io import read_image, write_image
from pushbroom_cli import simulate as cli_simulate
from pushbroom_cli.main import main

ROOT = Path(__file__).resolve().parent.parent
# float32 storage of float64 values (EXR, TIFF): relative rounding of float32.
F32_ROUND = 6e-8


@dataclass(frozen=True)
class _Result:
    charge: np.ndarray
    positions: np.ndarray
    restored: np.ndarray | None
    sensor: object
    pixel_size: float
    guard: bool
    origin: np.ndarray
    boundary: str


class _FakeSimulate:
    """Stand-in for pushbroom.simulate: samples the nearest pixel on the lattice."""

    def __init__(self):
        self.calls = []

    def __call__(self, image, sensor, *, pixel_size, guard, boundary, detectors, lines, origin, restored=True):
        image = getattr(image, "data", image)   # the command hands the library a Scene
        self.calls.append(dict(image=image, sensor=sensor, pixel_size=pixel_size, guard=guard,
                               boundary=boundary, detectors=detectors, lines=lines, origin=origin,
                               restored=restored))
        r1, r2 = sensor.lattice_vectors
        o = np.array([0.0, 0.0] if origin is None else origin)
        m = np.arange(detectors or 3)
        n = np.arange(lines or 2)
        pos = o + m[None, :, None] * r1 + n[:, None, None] * r2
        col = np.clip(np.rint(pos[..., 0] / pixel_size).astype(int), 0, image.shape[1] - 1)
        row = np.clip(np.rint(pos[..., 1] / pixel_size).astype(int), 0, image.shape[0] - 1)
        return _Result(image[row, col], pos, image.copy() if restored else None, sensor, pixel_size, guard, o,
                       boundary)


@pytest.fixture
def fake(monkeypatch):
    f = _FakeSimulate()
    monkeypatch.setattr(cli_simulate, "_simulate", f)
    return f


@pytest.fixture
def scene(tmp_path):
    rng = np.random.default_rng(7)
    x = rng.random((40, 48)).astype(np.float32)
    p = tmp_path / "scene.exr"
    write_image(p, x)
    return p, x


def _listing(folder: Path) -> dict:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())} if folder.exists() else {}


def _one_line_error(capsys, *fragments):
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert lines[0].startswith("pushbroom simulate: error: "), err
    assert "Traceback" not in err
    for frag in fragments:
        assert frag in lines[0], (frag, lines[0])
    return lines[0]


# ---------------------------------------------------------------------- outputs
@pytest.mark.parametrize("fmt, ext", [("exr", ".exr"), ("tiff", ".tif"), ("png16", ".png"), ("npy", ".npy")])
def test_writes_the_four_outputs(tmp_path, fake, scene, fmt, ext):
    src, x = scene
    out = tmp_path / "out"
    assert main(["simulate", str(src), "-o", str(out), "--format", fmt, "--quiet"]) == 0
    assert sorted(os.listdir(out)) == sorted([f"charge{ext}", f"restored{ext}", "positions.npy", "metadata.json",
                                              "charge_quicklook.png", "restored_quicklook.png"])
    result = fake.calls[0]
    charge = read_image(out / f"charge{ext}").data
    assert charge.shape == (2, 3)
    restored = read_image(out / f"restored{ext}").data
    tol = 0.5 / 65535 + 1e-9 if fmt == "png16" else F32_ROUND
    assert np.max(np.abs(restored - x)) <= tol * (1 if fmt == "png16" else 1)
    positions = np.load(out / "positions.npy")
    assert positions.shape == (2, 3, 2) and positions.dtype == np.float64
    r1, r2 = result["sensor"].lattice_vectors
    assert_allclose(positions[1, 2], 2 * r1 + r2, rtol=1e-12)
    # nothing else left next to OUTDIR
    assert sorted(os.listdir(tmp_path)) == ["out", "scene.exr"]


def test_metadata_records_the_run(tmp_path, fake, scene):
    src, x = scene
    out = tmp_path / "out"
    assert main(["simulate", str(src), "-o", str(out), "--quiet", "--no-guard", "--boundary", "periodic",
                 "--pixel-size", "0.5", "--detectors", "4", "--lines", "3", "--origin", "1.5,2"]) == 0
    meta = json.loads((out / "metadata.json").read_text())
    sensor = fake.calls[0]["sensor"]
    assert meta["sensor"] == sensor.to_dict()
    r1, r2 = sensor.lattice_vectors
    w1, w2 = sensor.reciprocal_vectors
    assert_allclose(meta["lattice_vectors"]["r1"], r1)
    assert_allclose(meta["lattice_vectors"]["r2"], r2)
    assert_allclose(meta["reciprocal_vectors"]["w1"], w1)
    assert_allclose(meta["reciprocal_vectors"]["w2"], w2)
    assert meta["cell_area"] == sensor.cell_area
    assert meta["origin"] == [1.5, 2.0]
    assert meta["pixel_size"] == 0.5
    assert meta["guard"] is False and meta["boundary"] == "periodic"
    assert meta["shapes"] == {"input": [40, 48], "charge": [3, 4], "restored": [40, 48], "positions": [3, 4, 2]}
    assert meta["dtype"]["charge"] == "float32"
    assert meta["pushbroom_version"] == pushbroom.__version__
    assert meta["input"]["sha256"] == hashlib.sha256(src.read_bytes()).hexdigest()
    assert meta["input"]["encoding"] == "linear" and meta["input"]["linearised"] is False
    assert "length unit" in meta["units"]
    assert meta["command"].startswith("pushbroom simulate ") and "--no-guard" in meta["command"]
    assert "--origin 1.5,2" in meta["command"]
    call = fake.calls[0]
    assert (call["guard"], call["boundary"], call["pixel_size"]) == (False, "periodic", 0.5)
    assert (call["detectors"], call["lines"], call["origin"]) == (4, 3, (1.5, 2.0))


@pytest.mark.parametrize("fmt, ext", [("exr", ".exr"), ("npy", ".npy"), ("png16", ".png")])
def test_charge_only_writes_no_restored_image(tmp_path, fake, scene, capsys, fmt, ext):
    src, _ = scene
    out = tmp_path / "out"
    assert main(["simulate", str(src), "-o", str(out), "--charge-only", "--format", fmt]) == 0
    assert sorted(os.listdir(out)) == sorted([f"charge{ext}", "positions.npy", "metadata.json",
                                              "charge_quicklook.png"])
    assert fake.calls[0]["restored"] is False
    meta = json.loads((out / "metadata.json").read_text())
    assert meta["restored"] is False
    assert "restored" not in meta["files"]
    assert meta["shapes"]["restored"] is None and meta["dtype"]["restored"] is None
    assert meta["value_range"]["restored"] is None
    assert "--charge-only" in meta["command"]
    summary = capsys.readouterr().out
    assert f"charge{ext} (2 lines x 3 detectors)" in summary and "positions.npy, metadata.json" in summary
    assert f"restored{ext}" not in summary and "no restored image" in summary
    # without the option the restored image is asked for, written and recorded
    assert main(["simulate", str(src), "-o", str(tmp_path / "full"), "--quiet", "--format", fmt]) == 0
    assert fake.calls[1]["restored"] is True
    assert json.loads((tmp_path / "full" / "metadata.json").read_text())["restored"] is True


def test_charge_only_overwrite_removes_an_old_restored_image(tmp_path, fake, scene):
    src, _ = scene
    out = tmp_path / "out"
    assert main(["simulate", str(src), "-o", str(out), "--quiet"]) == 0
    assert (out / "restored.exr").exists()
    assert main(["simulate", str(src), "-o", str(out), "--quiet", "--charge-only", "--overwrite"]) == 0
    assert sorted(os.listdir(out)) == ["charge.exr", "charge_quicklook.png", "metadata.json", "positions.npy"]


def test_default_sensor_is_the_bundled_file(tmp_path, fake, scene):
    from pushbroom import load_sensor

    src, _ = scene
    assert main(["simulate", str(src), "-o", str(tmp_path / "o"), "--quiet"]) == 0
    assert fake.calls[0]["sensor"] == load_sensor(ROOT / "samples" / "sensor.toml")
    assert main(["simulate", str(src), "-o", str(tmp_path / "o2"), "--quiet", "--scan-angle", "90"]) == 0
    assert fake.calls[1]["sensor"].scan_angle == 90.0
    assert fake.calls[1]["sensor"].pitch == fake.calls[0]["sensor"].pitch


def test_8bit_input_is_linearised_unless_linear(tmp_path, fake):
    p = tmp_path / "g.png"
    write_image(p, np.full((16, 16), 0.5), format="png8")  # stored as sRGB code 188
    assert main(["simulate", str(p), "-o", str(tmp_path / "a"), "--quiet"]) == 0
    assert main(["simulate", str(p), "-o", str(tmp_path / "b"), "--quiet", "--linear"]) == 0
    assert_allclose(fake.calls[0]["image"], 0.5, atol=2.3 / 510)
    assert_allclose(fake.calls[1]["image"], 188 / 255, rtol=1e-6)
    meta = json.loads((tmp_path / "a" / "metadata.json").read_text())
    assert meta["input"]["encoding"] == "srgb" and meta["input"]["linearised"] is True
    assert "IEC 61966-2-1" in meta["input"]["linearisation"]


def test_alpha_channel_is_not_imaged(tmp_path, fake):
    x = np.zeros((8, 9, 4))
    x[..., 3] = 1.0
    p = tmp_path / "rgba.exr"
    write_image(p, x)
    assert main(["simulate", str(p), "-o", str(tmp_path / "o"), "--quiet"]) == 0
    assert fake.calls[0]["image"].shape == (8, 9, 3)
    meta = json.loads((tmp_path / "o" / "metadata.json").read_text())
    assert meta["input"]["channels_dropped"] == ["A"]


def test_summary_on_stdout_and_quiet(tmp_path, fake, scene, capsys):
    src, _ = scene
    assert main(["simulate", str(src), "-o", str(tmp_path / "o")]) == 0
    out = capsys.readouterr()
    assert "wrote" in out.out and "2 lines x 3 detectors" in out.out
    assert out.err == ""  # no progress bar without a terminal
    assert main(["simulate", str(src), "-o", str(tmp_path / "q"), "--quiet"]) == 0
    assert capsys.readouterr().out == ""


# ---------------------------------------------------------------------- overwriting
def test_refuses_to_overwrite_and_touches_nothing(tmp_path, fake, scene, capsys):
    src, _ = scene
    out = tmp_path / "out"
    assert main(["simulate", str(src), "-o", str(out), "--quiet"]) == 0
    before = _listing(out)
    assert main(["simulate", str(src), "-o", str(out), "--quiet", "--scan-angle", "90"]) == 2
    _one_line_error(capsys, "already holds", "--overwrite")
    assert _listing(out) == before
    assert len(fake.calls) == 1  # refused before any work
    assert sorted(os.listdir(tmp_path)) == ["out", "scene.exr"]


def test_overwrite_replaces_and_removes_stale_formats(tmp_path, fake, scene):
    src, _ = scene
    out = tmp_path / "out"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    assert main(["simulate", str(src), "-o", str(out), "--quiet"]) == 0
    assert main(["simulate", str(src), "-o", str(out), "--quiet", "--overwrite", "--format", "npy"]) == 0
    assert sorted(os.listdir(out)) == ["charge.npy", "charge_quicklook.png", "metadata.json", "notes.txt", "positions.npy",
                                      "restored.npy", "restored_quicklook.png"]
    assert (out / "notes.txt").read_text() == "mine"
    assert json.loads((out / "metadata.json").read_text())["format"] == "npy"


def test_existing_unrelated_folder_is_used(tmp_path, fake, scene):
    src, _ = scene
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.dat").write_bytes(b"x")
    assert main(["simulate", str(src), "-o", str(out), "--quiet"]) == 0
    assert (out / "keep.dat").read_bytes() == b"x" and (out / "charge.exr").exists()


def test_failure_while_writing_leaves_no_outdir(tmp_path, fake, scene, monkeypatch):
    src, _ = scene
    import pushbroom.io as pio

    def boom(path, *a, **k):
        if "restored" in str(path):
            raise OSError(28, "No space left on device")
        return real(path, *a, **k)

    real = pio.write_image
    monkeypatch.setattr(pio, "write_image", boom)
    assert main(["simulate", str(src), "-o", str(tmp_path / "out"), "--quiet"]) == 2
    assert sorted(os.listdir(tmp_path)) == ["scene.exr"]


# ---------------------------------------------------------------------- bad input
@pytest.mark.parametrize(
    "extra, fragments",
    [
        (["--format", "jpeg"], ["--format must be one of exr, tiff, png16, npy, geotiff, cog, got 'jpeg'"]),
        (["--boundary", "wrap"], ["--boundary must be reflect or periodic, got 'wrap'"]),
        (["--origin", "1"], ["--origin must be X,Y", "'1'"]),
        (["--origin", "a,b"], ["--origin must be X,Y", "'a,b'"]),
        (["--detectors", "0"], ["--detectors must be a positive integer, got '0'"]),
        (["--lines", "2.5"], ["--lines must be a positive integer, got '2.5'"]),
        (["--pixel-size", "-1"], ["--pixel-size must be a positive number, got '-1'"]),
        (["--pixel-size", "nan"], ["--pixel-size must be a positive number, got 'nan'"]),
        (["--pitch", "-4"], ["pitch must be a positive finite number, got -4.0"]),
        (["--aperture-length", "5"], ["aperture_length must not exceed pitch"]),
    ],
)
def test_bad_options(tmp_path, fake, scene, capsys, extra, fragments):
    src, _ = scene
    assert main(["simulate", str(src), "-o", str(tmp_path / "out"), *extra]) == 2
    _one_line_error(capsys, *fragments)
    assert not (tmp_path / "out").exists() and not fake.calls


def test_bad_files(tmp_path, fake, capsys):
    out = str(tmp_path / "out")
    assert main(["simulate", str(tmp_path / "nope.png"), "-o", out]) == 2
    _one_line_error(capsys, "INPUT", "does not exist")
    (tmp_path / "x.gif").write_bytes(b"GIF89a")
    assert main(["simulate", str(tmp_path / "x.gif"), "-o", out]) == 2
    _one_line_error(capsys, "unknown image extension '.gif'")
    (tmp_path / "bad.png").write_bytes(b"\x89PNG\r\n\x1a\n garbage")
    assert main(["simulate", str(tmp_path / "bad.png"), "-o", out]) == 2
    _one_line_error(capsys, "bad.png")
    good = tmp_path / "g.npy"
    np.save(good, np.zeros((8, 8)))
    (tmp_path / "s.toml").write_text("[sensor]\npitch = 1\n")
    assert main(["simulate", str(good), "-o", out, "--sensor", str(tmp_path / "s.toml")]) == 2
    _one_line_error(capsys, "missing sensor field")
    assert main(["simulate", str(good), "-o", out, "--sensor", str(tmp_path / "none.toml")]) == 2
    _one_line_error(capsys, "cannot be read")
    (tmp_path / "file").write_text("")
    assert main(["simulate", str(good), "-o", str(tmp_path / "file")]) == 2
    _one_line_error(capsys, "exists and is not a folder")
    assert main(["simulate", str(good), "-o", str(tmp_path / "no" / "such" / "out")]) == 2
    _one_line_error(capsys, "does not exist")
    assert not fake.calls and not (tmp_path / "out").exists()


def test_nan_pixels_are_refused(tmp_path, fake, capsys):
    x = np.zeros((8, 8))
    x[2, 3] = np.nan          # nodata: imaged around, not refused
    x[4, 4] = np.inf          # not a radiance: refused
    np.save(tmp_path / "n.npy", x)
    assert main(["simulate", str(tmp_path / "n.npy"), "-o", str(tmp_path / "out")]) == 2
    _one_line_error(capsys, "has 1 infinite pixel value(s) (first at (4, 4))")
    assert not fake.calls and not (tmp_path / "out").exists()


def test_png16_needs_1_3_or_4_bands(tmp_path, fake, capsys):
    np.save(tmp_path / "two.npy", np.zeros((8, 8, 2)))
    assert main(["simulate", str(tmp_path / "two.npy"), "-o", str(tmp_path / "out"), "--format", "png16"]) == 2
    _one_line_error(capsys, "png16 holds 1, 3 or 4 bands; INPUT has 2")


def test_library_errors_become_one_line(tmp_path, scene, capsys, monkeypatch):
    src, _ = scene

    def too_coarse(*a, **k):
        raise ValueError("input too coarse for the sensor:\n the guard cell leaves the Nyquist square;\n"
                         " use pixel_size <= 0.25")

    monkeypatch.setattr(cli_simulate, "_simulate", too_coarse)
    assert main(["simulate", str(src), "-o", str(tmp_path / "out")]) == 2
    _one_line_error(capsys, "input too coarse for the sensor: the guard cell", "pixel_size <= 0.25")
    assert sorted(os.listdir(tmp_path)) == ["scene.exr"]


# ---------------------------------------------------------------------- layering
def test_library_never_imports_the_cli():
    for path in sorted((ROOT / "pushbroom").rglob("*.py")):
        if path == ROOT / "pushbroom" / "__main__.py":   # `python -m pushbroom`: the command line's entry point
            continue
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            for name in names:
                assert name.split(".")[0] not in ("pushbroom_cli", "cli"), f"{path.name} imports {name}"


# ---------------------------------------------------------------------- end to end (real simulator)
def _real_simulator():
    try:
        from pushbroom.simulator import simulate  # noqa: F401
    except ImportError:
        pytest.skip("pushbroom.simulate is not available")


def _band_limited(h, w, *, bands=None, seed=0, dtype=np.float32):
    """A smooth random scene: white noise low-passed well inside the input's Nyquist square."""
    rng = np.random.default_rng(seed)
    shape = (h, w) if bands is None else (bands, h, w)
    spec = np.fft.rfft2(rng.standard_normal(shape))
    fy = np.fft.fftfreq(h)[:, None]
    fx = np.fft.rfftfreq(w)[None, :]
    spec *= np.exp(-((fx**2 + fy**2) / (2 * 0.08**2)))
    img = np.fft.irfft2(spec, s=(h, w))
    img = 0.5 + 0.2 * img / np.max(np.abs(img))
    return (img if bands is None else np.moveaxis(img, 0, -1)).astype(dtype)


@pytest.mark.parametrize("guard", [True, False])
def test_end_to_end_matches_the_library(tmp_path, guard):
    _real_simulator()
    from pushbroom import load_sensor, simulate

    x = _band_limited(96, 112)
    src = tmp_path / "in.npy"
    np.save(src, x)
    out = tmp_path / "out"
    argv = ["simulate", str(src), "-o", str(out), "--quiet", "--format", "npy"] + ([] if guard else ["--no-guard"])
    assert main(argv) == 0
    r = simulate(x, load_sensor(ROOT / "samples" / "sensor.toml"), guard=guard)
    assert_array_equal(np.load(out / "charge.npy"), r.charge)
    assert_array_equal(np.load(out / "restored.npy"), r.restored)
    assert_array_equal(np.load(out / "positions.npy"), r.positions)
    meta = json.loads((out / "metadata.json").read_text())
    assert_allclose(meta["origin"], np.asarray(r.origin, float))
    assert meta["guard"] is guard


@pytest.mark.parametrize("guard", [True, False])
def test_end_to_end_charge_only_matches_the_library(tmp_path, guard):
    _real_simulator()
    from pushbroom import load_sensor, simulate

    x = _band_limited(96, 112)
    src = tmp_path / "in.npy"
    np.save(src, x)
    out = tmp_path / "out"
    argv = ["simulate", str(src), "-o", str(out), "--quiet", "--format", "npy", "--charge-only"]
    assert main(argv + ([] if guard else ["--no-guard"])) == 0
    assert sorted(os.listdir(out)) == ["charge.npy", "charge_quicklook.png", "metadata.json", "positions.npy"]
    r = simulate(x, load_sensor(ROOT / "samples" / "sensor.toml"), guard=guard, restored=False)
    assert_array_equal(np.load(out / "charge.npy"), r.charge)
    assert_array_equal(np.load(out / "positions.npy"), r.positions)
    meta = json.loads((out / "metadata.json").read_text())
    assert meta["restored"] is False and meta["guard"] is guard


def test_end_to_end_physics_flat_field(tmp_path):
    _real_simulator()
    src = tmp_path / "flat.exr"
    write_image(src, np.full((64, 72, 3), 0.25))
    out = tmp_path / "out"
    assert main(["simulate", str(src), "-o", str(out), "--quiet"]) == 0
    charge = read_image(out / "charge.exr").data
    assert charge.ndim == 3 and charge.shape[2] == 3
    assert_allclose(charge, 0.25, rtol=1e-5)  # a flat field images to itself (float32 path)
    assert_allclose(read_image(out / "restored.exr").data, 0.25, rtol=1e-5)


def test_progress_on_a_terminal(tmp_path, fake, scene, capsys, monkeypatch):
    import sys

    src, _ = scene
    monkeypatch.setattr(sys.stderr, "isatty", lambda: True, raising=False)
    assert main(["simulate", str(src), "-o", str(tmp_path / "o")]) == 0
    err = capsys.readouterr().err
    assert "pushbroom: " in err  # the stage bar went to stderr
    assert main(["simulate", str(src), "-o", str(tmp_path / "q"), "--quiet"]) == 0
    assert capsys.readouterr().err == ""


def test_end_to_end_too_coarse_input_is_one_line(tmp_path, capsys):
    _real_simulator()
    src = tmp_path / "in.npy"
    np.save(src, _band_limited(64, 64))
    # pixels of 10 sensor length units: the default sensor (pitch 4) needs finer input
    assert main(["simulate", str(src), "-o", str(tmp_path / "out"), "--pixel-size", "10"]) == 2
    line = _one_line_error(capsys)
    assert "pixel" in line.lower()
    assert sorted(os.listdir(tmp_path)) == ["in.npy"]
