"""The sensor model: lattice of eq. (1), frames of docs/theory.md sec. 6, validation, files."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose

from pushbroom import Sensor, load_sensor
from pushbroom.sensor import SENSOR_FIELDS

#: Trigonometry of degrees converted to radians: a few ulps.
TRIG_ATOL = 1e-14

SAMPLE = Path(__file__).resolve().parent.parent / "samples" / "sensor.toml"

GOOD = dict(pitch=2.0, aperture_length=1.5, aperture_width=2.5, scan_speed=3.0,
            integration_time=0.4, line_period=0.5, scan_angle=60.0, array_angle=30.0)


def good(**changes):
    return Sensor(**{**GOOD, **changes})


# --------------------------------------------------------------------------- geometry
def test_frames_and_lattice_eq1():
    s = good()
    al, th = math.radians(30.0), math.radians(60.0)
    i = np.array([math.cos(al), math.sin(al)])
    j = np.array([-math.sin(al), math.cos(al)])
    assert_allclose(s.array_direction, i, atol=TRIG_ATOL)
    assert_allclose(s.cross_direction, j, atol=TRIG_ATOL)
    v = 3.0 * (math.cos(th) * i + math.sin(th) * j)
    assert_allclose(s.velocity, v, atol=TRIG_ATOL)
    assert_allclose(s.smear_vector, 0.4 * v, atol=TRIG_ATOL)
    r1, r2 = s.lattice_vectors
    assert_allclose(r1, 2.0 * i, atol=TRIG_ATOL)
    assert_allclose(r2, 0.5 * v, atol=TRIG_ATOL)
    assert_allclose(s.lattice_matrix @ [3, -2], 3 * r1 - 2 * r2, atol=1e-13)
    # v makes the angle theta with i
    assert math.degrees(math.acos(s.velocity @ i / 3.0)) == pytest.approx(60.0, abs=1e-10)
    assert s.cell_area == pytest.approx(2.0 * 0.5 * 3.0 * math.sin(th), rel=1e-14)
    assert s.line_spacing == pytest.approx(0.5 * 3.0 * math.sin(th), rel=1e-14)


def test_classic_scan_is_square_lattice():
    s = Sensor(1.0, 1.0, 1.0, 1.0, 1.0, 1.0)
    r1, r2 = s.lattice_vectors
    assert_allclose(r1, [1, 0], atol=TRIG_ATOL)
    assert_allclose(r2, [0, 1], atol=TRIG_ATOL)
    w1, w2 = s.reciprocal_vectors
    assert_allclose(w1, [1, 0], atol=TRIG_ATOL)
    assert_allclose(w2, [0, 1], atol=TRIG_ATOL)


def test_negative_scan_angle_mirrors_the_lattice():
    s = good(scan_angle=-60.0, array_angle=0.0)
    assert s.velocity[1] < 0
    assert s.cell_area == pytest.approx(good(array_angle=0.0).cell_area, rel=1e-14)


def test_frozen_and_hashable():
    s = good()
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.pitch = 3.0  # type: ignore[misc]
    assert hash(s) == hash(good()) and s == good()


def test_numpy_scalars_and_ints_are_accepted_as_floats():
    s = Sensor(np.float32(1.0), np.int64(1), 1, 1, 1, 1, scan_angle=np.float64(45))
    assert type(s.pitch) is float and type(s.aperture_length) is float and s.scan_angle == 45.0


def test_replace_and_scaled():
    s = good()
    assert s.replace(pitch=4.0).pitch == 4.0
    with pytest.raises(ValueError, match="aperture_length must not exceed pitch"):
        s.replace(pitch=1.0)
    k = s.scaled(10.0)
    assert (k.pitch, k.aperture_length, k.aperture_width, k.scan_speed) == pytest.approx((20.0, 15.0, 25.0, 30.0))
    assert (k.integration_time, k.line_period) == (s.integration_time, s.line_period)
    assert k.cell_area == pytest.approx(100 * s.cell_area, rel=1e-14)
    with pytest.raises(ValueError, match="factor must be a positive finite number, got -1"):
        s.scaled(-1)


# --------------------------------------------------------------------------- validation
BAD_POSITIVE = [0, -1.0, -1e-300, math.nan, math.inf, -math.inf, None, "1.0", "abc", True, [1.0]]


@pytest.mark.parametrize("name", SENSOR_FIELDS[:6])
@pytest.mark.parametrize("value", BAD_POSITIVE, ids=repr)
def test_lengths_and_times_must_be_positive_finite_numbers(name, value):
    with pytest.raises(ValueError, match=rf"^{name} must be a positive finite number, got {re_repr(value)}$"):
        good(**{name: value})


@pytest.mark.parametrize("name", SENSOR_FIELDS[6:])
@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf, None, "90", False], ids=repr)
def test_angles_must_be_finite_numbers(name, value):
    with pytest.raises(ValueError, match=rf"^{name} must be a finite number, got {re_repr(value)}$"):
        good(**{name: value})


def re_repr(value):
    import re

    return re.escape(repr(value))


def test_integration_time_longer_than_line_period():
    with pytest.raises(ValueError, match=r"integration_time must not exceed line_period, got integration_time=0.6 > line_period=0.5"):
        good(integration_time=0.6)
    assert good(integration_time=0.5).integration_time == 0.5  # equal is allowed


def test_aperture_longer_than_pitch():
    with pytest.raises(ValueError, match=r"aperture_length must not exceed pitch .*got aperture_length=2.5 > pitch=2.0"):
        good(aperture_length=2.5)
    assert good(aperture_length=2.0).aperture_length == 2.0
    assert good(aperture_width=20.0).aperture_width == 20.0  # b is not bounded by c


@pytest.mark.parametrize("theta", [0.0, 180.0, 360.0, -180.0, 1e-5, 180.0 + 1e-5, 720.0, -0.03])
def test_scan_along_the_array_collapses_the_lattice(theta):
    with pytest.raises(ValueError, match=rf"scan_angle must not be a multiple of 180 deg .*got {re_repr(float(theta))}"):
        good(scan_angle=theta)


@pytest.mark.parametrize("theta", [0.1, 90.0, -90.0, 179.9, 270.0, 450.0])
def test_scan_angles_away_from_the_array_are_fine(theta):
    assert good(scan_angle=theta).cell_area > 0


def test_factors_need_a_transfer_method():
    with pytest.raises(ValueError, match="factors must have a transfer"):
        good(factors=(object(),))


# --------------------------------------------------------------------------- from_fill_factors
def test_from_fill_factors_builds_the_ratios():
    s = Sensor.from_fill_factors(2.0, fill_factor=0.5, fill_factor_across=0.8, duty_cycle=0.25,
                                 scan_angle=60.0, scan_speed=4.0)
    assert s.aperture_length == pytest.approx(1.0) and s.aperture_width == pytest.approx(1.6)
    assert s.integration_time / s.line_period == pytest.approx(0.25)
    assert s.line_spacing == pytest.approx(2.0, rel=1e-14)  # default: square spacing across
    t = Sensor.from_fill_factors(1.0, line_spacing=3.0)
    assert t.line_spacing == pytest.approx(3.0) and t.aperture_width == t.aperture_length == 1.0


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(pitch=0.0), "pitch must be a positive finite number, got 0.0"),
        (dict(pitch="2"), "pitch must be a positive finite number, got '2'"),
        (dict(fill_factor=0.0), "fill_factor must be a positive finite number, got 0.0"),
        (dict(fill_factor=1.2), r"fill_factor must be in \(0, 1\], got 1.2"),
        (dict(fill_factor_across=-1.0), "fill_factor_across must be a positive finite number, got -1.0"),
        (dict(duty_cycle=1.5), r"duty_cycle must be in \(0, 1\], got 1.5"),
        (dict(duty_cycle=math.nan), "duty_cycle must be a positive finite number, got nan"),
        (dict(line_spacing=0.0), "line_spacing must be a positive finite number, got 0.0"),
        (dict(scan_angle=180.0), "scan_angle must not be a multiple of 180 deg"),
        (dict(scan_angle=math.inf), "scan_angle must be a finite number, got inf"),
        (dict(scan_speed=-2.0), "scan_speed must be a positive finite number, got -2.0"),
        (dict(array_angle=math.nan), "array_angle must be a finite number, got nan"),
    ],
)
def test_from_fill_factors_errors(kwargs, message):
    kwargs = {"pitch": 2.0, **kwargs}
    pitch = kwargs.pop("pitch")
    with pytest.raises(ValueError, match=message):
        Sensor.from_fill_factors(pitch, **kwargs)


# --------------------------------------------------------------------------- files
def test_sample_file_loads():
    s = load_sensor(SAMPLE)
    assert (s.pitch, s.aperture_length, s.scan_angle) == (4.0, 3.6, 60.0)
    assert Sensor.from_toml(SAMPLE) == s


def test_toml_round_trip(tmp_path):
    s = good()
    p = tmp_path / "s.toml"
    p.write_text(s.to_toml(), encoding="utf-8")
    assert load_sensor(p) == s
    assert Sensor.from_dict(s.to_dict()) == s


def test_top_level_fields_and_ignored_keys(tmp_path):
    p = tmp_path / "flat.toml"
    p.write_text('name = "x"\ndescription = "flat"\n' + "\n".join(f"{k} = {v}" for k, v in GOOD.items()))
    assert load_sensor(p) == good()


def _write(tmp_path, text, name="s.toml"):
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


def test_file_missing_field(tmp_path):
    p = _write(tmp_path, "[sensor]\npitch = 1.0\naperture_length = 1.0\n")
    with pytest.raises(ValueError, match=r"sensor file .*s\.toml.*: missing sensor field\(s\) aperture_width, scan_speed"):
        load_sensor(p)


def test_file_unknown_field(tmp_path):
    text = Sensor(1, 1, 1, 1, 1, 1).to_toml() + "pixel_pitch = 3.0\n"
    with pytest.raises(ValueError, match=r"sensor file .*: unknown sensor field\(s\) pixel_pitch; valid fields are pitch"):
        load_sensor(_write(tmp_path, text))


def test_file_bad_toml(tmp_path):
    with pytest.raises(ValueError, match=r"sensor file .*s\.toml' is not valid TOML"):
        load_sensor(_write(tmp_path, "[sensor\npitch = 1\n"))


def test_file_unreadable(tmp_path):
    with pytest.raises(ValueError, match=r"sensor file .*nope\.toml' cannot be read"):
        load_sensor(tmp_path / "nope.toml")
    with pytest.raises(ValueError, match=r"sensor file .* cannot be read"):
        load_sensor(tmp_path)  # a directory


def test_file_not_utf8(tmp_path):
    p = tmp_path / "latin.toml"
    p.write_bytes(b"# \xe9\xff\npitch = 1.0\n")
    with pytest.raises(ValueError, match=r"sensor file .*latin\.toml' is not UTF-8 text"):
        load_sensor(p)


def test_file_invalid_value_names_file_and_field(tmp_path):
    text = Sensor(1, 1, 1, 1, 1, 1).to_toml().replace("pitch = 1.0", 'pitch = "1.0"')
    with pytest.raises(ValueError, match=r"^sensor file .*s\.toml': pitch must be a positive finite number, got '1.0'$"):
        load_sensor(_write(tmp_path, text))
    text = Sensor(1, 1, 1, 1, 1, 1).to_toml().replace("integration_time = 1.0", "integration_time = 2.0")
    with pytest.raises(ValueError, match=r"^sensor file .*: integration_time must not exceed line_period"):
        load_sensor(_write(tmp_path, text))


def test_to_toml_round_trips_image_chain_factors():
    import tomllib

    from pushbroom import presets

    for name in presets.names():
        s = presets.load(name)
        back = Sensor.from_dict(tomllib.loads(s.to_toml()))
        assert back == s, name
