"""``pushbroom restore`` and ``pushbroom verify --restore``: outputs, metadata, refusals, one-line errors."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest
from numpy.testing import assert_allclose

from pushbroom import restore as R
from pushbroom.io import read_image
from pushbroom.sensor import Sensor
from pushbroom_cli.main import main

#: A generic lattice (pitch and line spacing dividing nothing, rotated array, oblique scan), input pixels.
SENSOR = ["--pitch", "4.3", "--aperture-length", "3.87", "--aperture-width", "3.9", "--scan-speed", "1",
          "--integration-time", "3.0", "--line-period", "3.83", "--scan-angle", "75", "--array-angle", "20"]
#: EXR stores float32.
F32 = 2e-7


def _sensor():
    return Sensor(4.3, 3.87, 3.9, 1.0, 3.0, 3.83, 75.0, 20.0)


@pytest.fixture(scope="module")
def simulation(tmp_path_factory):
    """A guard-off, charge-only simulation of a smooth random scene (and one with noise)."""
    base = tmp_path_factory.mktemp("sim")
    rng = np.random.default_rng(5)
    from scipy.ndimage import gaussian_filter

    scene = 0.5 + 2.0 * gaussian_filter(rng.normal(size=(160, 160)), 2.0)
    np.save(base / "scene.npy", scene)
    out = base / "plain"
    assert main(["simulate", str(base / "scene.npy"), "-o", str(out), "--no-guard", "--charge-only", "--quiet",
                 *SENSOR]) == 0
    noisy = base / "noisy"
    assert main(["simulate", str(base / "scene.npy"), "-o", str(noisy), "--no-guard", "--charge-only", "--quiet",
                 "--noise", "--electrons-per-unit", "20000", "--read-noise", "30", "--adc-gain", "8",
                 "--adc-bits", "16", "--seed", "3", *SENSOR]) == 0
    return {"plain": out, "noisy": noisy, "base": base}


def test_writes_product_quicklook_and_metadata(simulation, tmp_path, capsys):
    out = tmp_path / "prod"
    assert main(["restore", str(simulation["plain"]), "-o", str(out), "--target-nyquist", "0.2",
                 "--noise", "0.002", "--scene-power", "0.05"]) == 0
    captured = capsys.readouterr()
    assert captured.out.startswith(f"wrote {out}/: product.exr") and captured.err == ""
    assert sorted(os.listdir(out)) == ["metadata.json", "product.exr", "quicklook.png"]
    meta = json.loads((out / "metadata.json").read_text())
    assert meta["product"]["kernel"] == "exact"
    assert meta["deconvolution"]["noise_source"] == "--noise"
    assert meta["deconvolution"]["scene_power_source"] == "--scene-power"
    # the product is the library's, for the same samples
    charge = read_image(simulation["plain"] / "charge.exr", linear=True).data
    pos = np.load(simulation["plain"] / "positions.npy")
    X = R.default_spacing(_sensor().lattice_vectors)
    lib = R.restore(charge, pos, _sensor(), target=R.target_nyquist(0.2, X), noise=0.002, scene_power=0.05)
    img = read_image(out / "product.exr", linear=True).data
    assert img.shape == lib.image.shape
    assert_allclose(img, lib.image, rtol=F32, atol=F32)
    assert meta["product"]["pixel_size"] == pytest.approx(X)
    assert meta["noise"]["noise_gain"] == pytest.approx(lib.noise_gain, rel=1e-12)
    # the MTF table: the predicted product MTF on [0, Nyquist] in 12 directions, 1 at 0
    t = meta["predicted_mtf"]
    assert len(t["directions_deg"]) == 12 and t["frequency"][-1] == pytest.approx(0.5 / X)
    assert [row[0] for row in t["product"]] == pytest.approx([1.0] * 12)
    assert t["product"][3][10] == pytest.approx(float(lib.mtf_polar(t["frequency"][10], 45.0)), abs=1e-6)
    ql = read_image(out / "quicklook.png")
    assert ql.bit_depth == 8 and ql.data.shape == img.shape


def test_noisy_simulation_restores_the_dn_with_its_noise_model(simulation, tmp_path):
    out = tmp_path / "prod"
    assert main(["restore", str(simulation["noisy"]), "-o", str(out), "--target-nyquist", "0.2", "--quiet"]) == 0
    meta = json.loads((out / "metadata.json").read_text())
    assert meta["simulation"]["samples"] == "charge_dn.npy"
    assert "radiometric model" in meta["deconvolution"]["noise_source"]
    sim = json.loads((simulation["noisy"] / "metadata.json").read_text())
    from pushbroom.radiometry import Radiometry

    r = Radiometry.from_dict({k: v for k, v in sim["radiometry"]["parameters"].items() if v is not None})
    dn = np.load(simulation["noisy"] / "charge_dn.npy")
    q = R.charge_from_dn(dn, r)
    assert meta["deconvolution"]["noise_sigma"] == pytest.approx(R.noise_sigma(float(q.mean()), r), rel=1e-12)


def test_noise_free_simulation_says_what_noise_it_assumes(simulation, tmp_path, capsys):
    assert main(["restore", str(simulation["plain"]), "-o", str(tmp_path / "p"), "--target-gaussian", "2.0",
                 "--kernel", "keys"]) == 0
    err = capsys.readouterr().err
    assert "noise-free" in err and "--noise" in err
    meta = json.loads((tmp_path / "p" / "metadata.json").read_text())
    assert meta["product"]["kernel"] == "keys" and meta["product"]["target"]["sigma"] == 2.0


def test_refuses_to_overwrite_and_touches_nothing(simulation, tmp_path, capsys):
    out = tmp_path / "prod"
    assert main(["restore", str(simulation["plain"]), "-o", str(out), "--quiet"]) == 0
    before = {n: (out / n).read_bytes() for n in os.listdir(out)}
    capsys.readouterr()
    assert main(["restore", str(simulation["plain"]), "-o", str(out), "--quiet", "--spacing", "2.0"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "pass --overwrite" in err
    assert {n: (out / n).read_bytes() for n in os.listdir(out)} == before
    assert not [n for n in os.listdir(tmp_path) if n.startswith(".")]        # no temporary folder left
    assert main(["restore", str(simulation["plain"]), "-o", str(out), "--quiet", "--spacing", "2.0",
                 "--overwrite"]) == 0
    assert json.loads((out / "metadata.json").read_text())["product"]["pixel_size"] == 2.0


def test_user_file_of_the_same_name_is_not_replaced(simulation, tmp_path, capsys):
    out = tmp_path / "prod"
    out.mkdir()
    (out / "quicklook.png").write_bytes(b"mine")
    assert main(["restore", str(simulation["plain"]), "-o", str(out), "--quiet"]) == 2
    assert (out / "quicklook.png").read_bytes() == b"mine"


@pytest.mark.parametrize("extra, fragment", [
    (["--spacing", "-2"], "--spacing must be a positive number, got '-2'"),
    (["--spacing", "abc"], "--spacing must be a positive number, got 'abc'"),
    (["--target-nyquist", "1.5"], "--target-nyquist must be in (0, 1)"),
    (["--target-nyquist", "0.2", "--target-gaussian", "1"], "not allowed with argument"),
    (["--kernel", "cubic"], "--kernel must be one of exact, keys, spline, linear, got 'cubic'"),
    (["--format", "gif"], "--format must be one of"),
    (["--format", "geotiff"], "needs a simulation of a GeoTIFF input"),
    (["--noise", "0"], "--noise must be a positive number, got '0'"),
    (["--spacing", "1e5"], "too coarse"),
])
def test_bad_options_are_one_line_exit_2(simulation, tmp_path, capsys, extra, fragment):
    out = tmp_path / "prod"
    assert main(["restore", str(simulation["plain"]), "-o", str(out), *extra]) == 2
    err = capsys.readouterr().err
    assert fragment in err and err.count("\n") == 1
    assert not out.exists()
    assert not [n for n in os.listdir(tmp_path) if n.startswith(".")]


def test_bad_folders(simulation, tmp_path, capsys):
    empty = tmp_path / "empty"
    empty.mkdir()
    cases = [
        ([str(tmp_path / "none"), "-o", str(tmp_path / "p")], "is not a folder"),
        ([str(empty), "-o", str(tmp_path / "p")], "has no metadata.json"),
        ([str(simulation["plain"]), "-o", str(simulation["plain"])], "must not be SIMULATE_OUTDIR"),
        ([str(simulation["plain"]), "-o", str(simulation["noisy"])], "holds a simulation"),
        ([str(simulation["plain"]), "-o", str(tmp_path / "no" / "such")], "does not exist"),
    ]
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "metadata.json").write_text("{not json")
    cases.append(([str(tmp_path / "bad"), "-o", str(tmp_path / "p")], "is not valid JSON"))
    for argv, fragment in cases:
        assert main(["restore", *argv]) == 2
        err = capsys.readouterr().err
        assert fragment in err and err.count("\n") == 1, (argv, err)


def test_verify_restore_passes_and_reports(tmp_path, capsys):
    rep = tmp_path / "rep"
    code = main(["verify", "--restore", *SENSOR, "--size", "384", "--directions", "12.5", "--report", str(rep)])
    out = capsys.readouterr().out
    assert code == 0, out
    assert "result: PASS" in out and "flat field" in out
    assert sorted(os.listdir(rep)) == ["verify_restore.csv", "verify_restore.md"]
    capsys.readouterr()
    assert main(["verify", "--restore", *SENSOR, "--size", "384", "--directions", "12.5", "--report", str(rep)]) == 2
    assert "pass --overwrite" in capsys.readouterr().err
    assert main(["verify", "--restore", *SENSOR, "--size", "384", "--directions", "12.5", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["passed"] and data["rows"][-1]["check"] == "flat field"


def test_verify_restore_bad_kernel(capsys):
    assert main(["verify", "--restore", *SENSOR, "--kernel", "nearest"]) == 2
    assert "--kernel must be one of" in capsys.readouterr().err


def test_geotiff_product_puts_each_pixel_at_its_ground_position(tmp_path):
    pytest.importorskip("rasterio")
    import rasterio
    from affine import Affine
    from scipy.ndimage import gaussian_filter

    from pushbroom import geo

    rng = np.random.default_rng(1)
    img = (0.4 + gaussian_filter(rng.normal(size=(120, 130)), 2.0)).astype(np.float32)
    t_in = Affine(0.5, 0.0, 1000.0, 0.0, -0.5, 2000.0)
    geo.write_geotiff(tmp_path / "g.tif", img, transform=t_in, crs="EPSG:32631")
    sim, prod = tmp_path / "sim", tmp_path / "prod"
    assert main(["simulate", str(tmp_path / "g.tif"), "-o", str(sim), "--no-guard", "--charge-only", "--quiet",
                 *SENSOR]) == 0
    assert main(["restore", str(sim), "-o", str(prod), "--quiet"]) == 0
    meta = json.loads((prod / "metadata.json").read_text())
    assert meta["format"] == "geotiff"
    (x0, y0), X = meta["product"]["origin"], meta["product"]["pixel_size"]
    with rasterio.open(prod / "product.tif") as ds:
        t = ds.transform
        assert ds.crs.to_epsg() == 32631
    # the centre of product pixel (row 3, col 5) is at (x0 + 5 X, y0 + 3 X) in input pixels, whose
    # centres are at corner coordinates + 1/2
    assert t @ (5.5, 3.5) == pytest.approx(t_in @ ((x0 + 5 * X) + 0.5, (y0 + 3 * X) + 0.5), abs=1e-9)


def test_bands_and_denoise(tmp_path):
    pytest.importorskip("pywt")
    from scipy.ndimage import gaussian_filter

    rng = np.random.default_rng(2)
    img = 0.5 + gaussian_filter(rng.normal(size=(110, 110, 3)), (2.0, 2.0, 0.0))
    np.save(tmp_path / "rgb.npy", img)
    sim, prod = tmp_path / "sim", tmp_path / "prod"
    assert main(["simulate", str(tmp_path / "rgb.npy"), "-o", str(sim), "--no-guard", "--charge-only", "--quiet",
                 "--format", "npy", *SENSOR]) == 0
    assert main(["restore", str(sim), "-o", str(prod), "--quiet", "--target-nyquist", "0.3", "--noise", "0.01",
                 "--denoise"]) == 0
    out = np.load(prod / "product.npy")
    assert out.ndim == 3 and out.shape[2] == 3
    meta = json.loads((prod / "metadata.json").read_text())
    assert meta["denoise"]["method"] == "skimage.restoration.denoise_wavelet"
    assert meta["product"]["denoise"] == "wavelet"
    ql = read_image(prod / "quicklook.png")
    assert ql.data.shape == out.shape


def test_restores_a_spot5_thr_simulation_of_two_arrays(tmp_path):
    # `pushbroom simulate --preset spot5_hrg_thr` writes charge.npy as (arrays, lines, detectors)
    from pushbroom import presets

    rng = np.random.default_rng(11)
    from scipy.ndimage import gaussian_filter

    scene = 0.4 + gaussian_filter(rng.normal(size=(320, 320)), 3.0)
    np.save(tmp_path / "scene.npy", scene)
    sim = tmp_path / "sim"
    assert main(["simulate", str(tmp_path / "scene.npy"), "-o", str(sim), "--preset", "spot5_hrg_thr",
                 "--no-guard", "--charge-only", "--quiet"]) == 0
    charge = np.load(sim / "charge.npy")
    pos = np.load(sim / "positions.npy")
    assert charge.shape[0] == 2 and pos.shape == (*charge.shape, 2)
    out = tmp_path / "prod"
    assert main(["restore", str(sim), "-o", str(out), "--target-nyquist", "0.2", "--noise", "0.003",
                 "--kernel", "keys", "--quiet"]) == 0
    meta = json.loads((out / "metadata.json").read_text())
    s = presets.load("spot5_hrg_thr")
    # the default grid of the quincunx: half the 5 m pitch
    assert meta["product"]["pixel_size"] == pytest.approx(2.5, rel=1e-12)
    assert meta["product"]["arrays"] == 2
    lib = R.restore(charge, pos, s, kernel="keys", target=R.target_nyquist(0.2, 2.5), noise=0.003)
    img = read_image(out / "product.exr", linear=True).data
    assert img.shape == lib.image.shape
    assert_allclose(img, lib.image, rtol=F32, atol=F32)
    assert meta["noise"]["noise_gain"] == pytest.approx(lib.noise_gain, rel=1e-12)
