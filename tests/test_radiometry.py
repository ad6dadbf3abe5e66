"""Radiometry and noise model (pushbroom.radiometry): flat-field statistics."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from pushbroom.radiometry import Radiometry, apply, noise_variance

#: a flat field of 400 x 400 samples: the sample variance has a relative
#: standard error sqrt(2/n) = 0.35 %; 2 % is over 5 standard errors
VAR_RTOL = 0.02
#: the sample mean of n = 160000 samples of variance v is within
#: 5 sqrt(v/n) of the truth; written per test from that rule
N_FLAT = (400, 400)


def test_noise_free_default_is_exact_scaling():
    r = Radiometry(electrons_per_unit=8.0, adc_gain=2.0, shot_noise=False)
    q = np.array([[0.0, 1.0, 2.5], [10.0, 100.0, 0.125]])
    res = apply(q, r)
    assert_allclose(res.electrons, 8.0 * q, rtol=1e-15)
    assert_array_equal(res.dn, np.rint(8.0 * q / 2.0).astype(np.uint16))
    assert res.dn.dtype == np.uint16
    assert_array_equal(res.gain_map, np.ones(3))
    assert not res.saturated.any()


def test_flat_field_mean_and_variance_match_the_model():
    r = Radiometry(electrons_per_unit=50.0, read_noise=12.0, dark_current=2000.0, adc_gain=3.0,
                   offset=40.0, adc_bits=14)
    level, stages, t = 20.0, 4, 0.01       # S = 4000 e-, D = 80 e-
    res = apply(np.full(N_FLAT, level), r, tdi_stages=stages, integration_time=t, seed=1)
    dn = res.dn.astype(float)
    s, d = 50.0 * level * stages, 2000.0 * t * stages
    mean_expect = (s + d) / 3.0 + 40.0
    var_e = s + d + 12.0**2
    var_dn = var_e / 9.0 + 1.0 / 12.0
    n = dn.size
    assert abs(dn.mean() - mean_expect) < 5 * math.sqrt(var_dn / n)
    assert_allclose(dn.var(), var_dn, rtol=VAR_RTOL)
    assert_allclose(noise_variance(level, r, tdi_stages=stages, integration_time=t), var_dn, rtol=1e-12)
    assert_allclose(res.electrons.var(), var_e, rtol=VAR_RTOL)


def test_shot_noise_variance_equals_signal_at_low_counts():
    r = Radiometry(electrons_per_unit=1.0)
    res = apply(np.full(N_FLAT, 3.0), r, seed=7)
    assert_allclose(res.electrons.mean(), 3.0, atol=5 * math.sqrt(3.0 / res.electrons.size))
    assert_allclose(res.electrons.var(), 3.0, rtol=VAR_RTOL)


def test_prnu_gives_per_detector_stripes_of_the_configured_amplitude():
    prnu = 0.02
    r = Radiometry(electrons_per_unit=1000.0, prnu=prnu, adc_bits=16, adc_gain=1.0)
    lines, dets = 2000, 300
    res = apply(np.full((lines, dets), 10.0), r, seed=11)
    col = res.dn.astype(float).mean(axis=0)
    rel = col / col.mean()
    # the stripes are the gain map: the temporal noise of a column mean is
    # sqrt(1e4)/1e4/sqrt(2000) = 2e-4 relative
    assert_allclose(rel, res.gain_map / res.gain_map.mean(), atol=1.5e-3)
    # amplitude: the standard deviation of 300 draws is within 4 sigma/sqrt(2*300)
    assert abs(rel.std() - prnu) < 4 * prnu / math.sqrt(2 * dets)
    # stripes run along the track: every line sees the same pattern
    assert np.corrcoef(res.dn[:1000].mean(axis=0), res.dn[1000:].mean(axis=0))[0, 1] > 0.99


def test_dsnu_offsets_are_per_detector_electrons():
    r = Radiometry(electrons_per_unit=1.0, dsnu=30.0, shot_noise=False, adc_bits=16)
    res = apply(np.full((5, 400), 1000.0), r, seed=5)
    assert_allclose(res.noise_free, np.broadcast_to(1000.0 + res.offset_map, (5, 400)), rtol=1e-12)
    assert abs(res.offset_map.std() - 30.0) < 4 * 30.0 / math.sqrt(800)


def test_seed_reproduces_and_differs():
    r = Radiometry(electrons_per_unit=100.0, read_noise=5.0, prnu=0.01, dsnu=2.0)
    q = np.full((20, 30, 2), 7.0)
    a = apply(q, r, seed=42)
    b = apply(q, r, seed=42)
    c = apply(q, r, seed=43)
    assert_array_equal(a.dn, b.dn)
    assert_array_equal(a.gain_map, b.gain_map)
    assert not np.array_equal(a.dn, c.dn)
    assert a.dn.shape == q.shape


def test_saturation_clips_at_full_well_and_adc_top():
    r = Radiometry(electrons_per_unit=1.0, full_well=1000.0, adc_gain=1.0, adc_bits=12, shot_noise=False)
    res = apply(np.array([[500.0, 2000.0, 1000.0]]), r)
    assert_allclose(res.electrons, [[500.0, 1000.0, 1000.0]])
    assert_array_equal(res.saturated, [[False, True, True]])
    r2 = Radiometry(electrons_per_unit=1.0, adc_gain=1.0, adc_bits=8, shot_noise=False)
    res2 = apply(np.array([[100.0, 300.0]]), r2)
    assert_array_equal(res2.dn, [[100, 255]])
    assert_array_equal(res2.saturated, [[False, True]])


def test_quantisation_adds_one_twelfth_dn_squared():
    # Gaussian read noise of 3 DN, no shot noise: var = 9 + 1/12 DN^2
    r = Radiometry(electrons_per_unit=1.0, read_noise=3.0, shot_noise=False, offset=100.0)
    res = apply(np.full(N_FLAT, 0.0), r, seed=3)
    assert_allclose(res.dn.astype(float).var(), 9.0 + 1 / 12, rtol=VAR_RTOL)


def test_wide_adc_uses_uint32():
    r = Radiometry(adc_bits=20, shot_noise=False)
    assert apply(np.ones((2, 2)) * 1e6, r).dn.dtype == np.uint32


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(electrons_per_unit=0.0), "electrons_per_unit must be positive, got 0.0"),
        (dict(read_noise=-1.0), "read_noise must be a non-negative finite number, got -1.0"),
        (dict(full_well=float("nan")), "full_well must be a non-negative number, got nan"),
        (dict(adc_bits=0), "adc_bits must be an integer in 1..32, got 0"),
        (dict(adc_bits=12.0), r"adc_bits must be an integer in 1..32, got 12.0"),
        (dict(prnu="a"), "prnu must be a non-negative number, got 'a'"),
    ],
)
def test_radiometry_errors(kwargs, match):
    with pytest.raises(ValueError, match=match):
        Radiometry(**kwargs)


@pytest.mark.parametrize(
    "charge, kwargs, match",
    [
        (np.ones(5), {}, r"charge must be \(lines, detectors\[, bands\]\), got shape \(5,\)"),
        (np.array([[1.0, np.nan]]), {}, "charge must be finite"),
        (np.array([[1.0, -2.0]]), {}, "charge must be non-negative"),
        (np.ones((2, 2)), {"tdi_stages": 0}, "tdi_stages must be an integer >= 1, got 0"),
    ],
)
def test_apply_errors(charge, kwargs, match):
    with pytest.raises(ValueError, match=match):
        apply(charge, Radiometry(), **kwargs)


def test_dark_current_needs_integration_time():
    r = Radiometry(dark_current=10.0)
    with pytest.raises(ValueError, match="integration_time .* is required when dark_current > 0"):
        apply(np.ones((2, 2)), r)
    with pytest.raises(ValueError, match="integration_time must be a non-negative finite number, got -1.0"):
        apply(np.ones((2, 2)), r, integration_time=-1.0)


def test_from_dict_and_errors():
    r = Radiometry.from_dict({"read_noise": 3, "adc_bits": 10})
    assert r.read_noise == 3.0 and r.dn_max == 1023
    assert Radiometry.from_dict(r.to_dict()) == r
    with pytest.raises(ValueError, match="cam.toml: unknown radiometry field.s. gain"):
        Radiometry.from_dict({"gain": 2}, source="cam.toml")
    with pytest.raises(ValueError, match="unit must be 'dn' or 'electrons', got 'e'"):
        noise_variance(1.0, r, unit="e")


# --------------------------------------------------------------------------- command line
def _scene(tmp_path, value=0.5, shape=(64, 64)):
    p = tmp_path / "flat.npy"
    np.save(p, np.full(shape, value, dtype=np.float64))
    return p


def _err_line(capsys):
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


def test_cli_noise_free_by_default(tmp_path):
    pytest.importorskip("pushbroom.simulator")
    import json

    from pushbroom_cli.main import main

    src = _scene(tmp_path)
    assert main(["simulate", str(src), "-o", str(tmp_path / "o"), "--format", "npy", "--quiet"]) == 0
    assert not (tmp_path / "o" / "charge_dn.npy").exists()
    assert json.loads((tmp_path / "o" / "metadata.json").read_text())["radiometry"] == {"applied": False}


def test_cli_noise_writes_dn_with_the_model_statistics(tmp_path):
    pytest.importorskip("pushbroom.simulator")
    import json

    from pushbroom_cli.main import main

    src = _scene(tmp_path, value=0.5, shape=(128, 128))
    args = ["simulate", str(src), "--format", "npy", "--quiet", "--noise", "--electrons-per-unit", "8000",
            "--read-noise", "20", "--adc-gain", "2", "--adc-bits", "14", "--seed", "9",
            "--pitch", "2", "--aperture-length", "2", "--aperture-width", "2", "--scan-speed", "1",
            "--integration-time", "2", "--line-period", "2"]
    assert main(args + ["-o", str(tmp_path / "a")]) == 0
    assert main(args + ["-o", str(tmp_path / "b")]) == 0
    a = np.load(tmp_path / "a" / "charge_dn.npy")
    b = np.load(tmp_path / "b" / "charge_dn.npy")
    assert a.dtype == np.uint16 and np.array_equal(a, b)      # the seed reproduces
    r = Radiometry(electrons_per_unit=8000, read_noise=20, adc_gain=2, adc_bits=14)
    mean_dn = 0.5 * 8000 / 2
    var_dn = float(noise_variance(0.5, r))
    x = a.astype(float)
    assert abs(x.mean() - mean_dn) < 5 * math.sqrt(var_dn / x.size)
    # a few thousand samples: the variance to 5 standard errors sqrt(2/n)
    assert_allclose(x.var(), var_dn, rtol=5 * math.sqrt(2 / x.size))
    meta = json.loads((tmp_path / "a" / "metadata.json").read_text())
    assert meta["radiometry"]["applied"] and meta["radiometry"]["seed"] == 9
    assert meta["files"]["charge_dn"] == "charge_dn.npy"


def test_cli_preset_radiometry_table_is_used(tmp_path):
    pytest.importorskip("pushbroom.simulator")
    import json

    from pushbroom_cli.main import main

    src = _scene(tmp_path, value=0.9)
    assert main(["simulate", str(src), "-o", str(tmp_path / "o"), "--preset", "worldview1", "--format", "npy",
                 "--quiet", "--noise", "--seed", "1"]) == 0
    meta = json.loads((tmp_path / "o" / "metadata.json").read_text())
    assert meta["radiometry"]["parameters"]["adc_bits"] == 11
    assert meta["radiometry"]["tdi_stages"] == 64
    assert np.load(tmp_path / "o" / "charge_dn.npy").max() <= 2047


@pytest.mark.parametrize(
    "extra, fragment",
    [
        (["--read-noise", "x"], "--read-noise must be a number, got 'x'"),
        (["--adc-bits", "12.5"], "--adc-bits must be an integer, got '12.5'"),
        (["--prnu", "-0.1"], "prnu must be a non-negative finite number, got -0.1"),
        (["--noise", "--dark-current", "5"], "needs --integration-seconds S"),
        (["--noise", "--seed", "-2"], "--seed must be a non-negative integer, got '-2'"),
        (["--radiometry", "missing.toml"], "--radiometry 'missing.toml' cannot be read"),
    ],
)
def test_cli_radiometry_errors(tmp_path, capsys, extra, fragment):
    pytest.importorskip("pushbroom.simulator")
    from pushbroom_cli.main import main

    src = _scene(tmp_path)
    out = tmp_path / "o"
    assert main(["simulate", str(src), "-o", str(out), "--format", "npy", "--quiet", *extra]) == 2
    assert fragment in _err_line(capsys)
    assert not out.exists()


def test_cli_radiometry_file_unknown_field(tmp_path, capsys):
    pytest.importorskip("pushbroom.simulator")
    from pushbroom_cli.main import main

    cam = tmp_path / "cam.toml"
    cam.write_text("[radiometry]\nread_noise = 3\ngain = 2\n")
    src = _scene(tmp_path)
    assert main(["simulate", str(src), "-o", str(tmp_path / "o"), "--format", "npy", "--quiet",
                 "--radiometry", str(cam)]) == 2
    assert "unknown radiometry field(s) gain" in _err_line(capsys)
