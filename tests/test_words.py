"""Words that mean what users think: along-track is the scan direction,
``verify`` checks the track directions, the defaults and sizes ``simulate``
chooses are said, presets and image paths work where the docs promise,
errors name the option to give."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose

from pushbroom import Sensor, load_sensor, theory, verify
from pushbroom_cli.main import main

ROOT = Path(__file__).resolve().parent.parent
SAMPLE = load_sensor(ROOT / "samples" / "sensor.toml")   # theta = 60 deg
#: Printed figures carry 4 decimals.
PRINT_ATOL = 5e-5
#: Angles computed through trigonometry and back.
ANGLE_ATOL_DEG = 1e-9


# ------------------------------------------------------------------ along-track is the scan direction
@pytest.mark.parametrize("scan_angle, array_angle", [(60.0, 0.0), (120.0, 20.0), (75.0, -35.0), (90.0, 10.0)])
def test_track_directions_follow_the_velocity(scan_angle, array_angle):
    s = Sensor(4.0, 3.6, 3.6, 1.0, 3.2, 4.0, scan_angle=scan_angle, array_angle=array_angle)
    vx, vy = s.velocity
    along_image = math.degrees(math.atan2(vy, vx))              # direction of v in the image frame
    assert abs((along_image - array_angle - s.along_track_direction + 90) % 180 - 90) < ANGLE_ATOL_DEG
    across = math.radians(s.across_track_direction + array_angle)
    assert abs(vx * math.cos(across) + vy * math.sin(across)) < 1e-12 * s.scan_speed   # perpendicular to v
    assert 0 <= s.along_track_direction < 180 and 0 <= s.across_track_direction < 180


def test_mtf_prints_track_and_array_directions_where_they_differ(capsys):
    assert main(["mtf", "--sensor", str(ROOT / "samples" / "sensor.toml"), "--directions", "0"]) == 0
    line = next(x for x in capsys.readouterr().out.splitlines() if x.startswith("MTF at Nyquist:"))
    values = {k: float(theory.nyquist_mtf(SAMPLE, phi)) for k, phi in
              (("across", 150.0), ("along", 60.0), ("array", 0.0), ("across_array", 90.0))}
    assert f"across-track {values['across']:.4f}, along-track {values['along']:.4f}" in line
    assert "phi = 150 and 60 deg from the array, the scan at theta = 60" in line
    assert f"along the array (phi = 0) {values['array']:.4f}, across it (phi = 90) {values['across_array']:.4f}" in line
    # the distinction matters on this sensor: along-track is not phi = 90
    assert abs(values["along"] - values["across_array"]) > 0.05


def test_mtf_json_track_values(capsys):
    assert main(["mtf", "--sensor", str(ROOT / "samples" / "sensor.toml"), "--json"]) == 0
    nyq = json.loads(capsys.readouterr().out)["mtf_at_nyquist"]
    assert (nyq["along_track_direction_deg"], nyq["across_track_direction_deg"]) == (60.0, 150.0)
    assert_allclose(nyq["along_track"], theory.nyquist_mtf(SAMPLE, 60.0), rtol=1e-15)
    assert_allclose(nyq["across_track"], theory.nyquist_mtf(SAMPLE, 150.0), rtol=1e-15)
    assert_allclose(nyq["across_array"], theory.nyquist_mtf(SAMPLE, 90.0), rtol=1e-15)


def test_mtf_scan_perpendicular_to_the_array_says_so(capsys):
    assert main(["mtf", "--preset", "fig5", "--directions", "0"]) == 0
    line = next(x for x in capsys.readouterr().out.splitlines() if x.startswith("MTF at Nyquist:"))
    s = Sensor(1, 1, 1, 1, 1, 1)   # fig5: a = b = v tau = c, theta = 90
    assert f"across-track {float(theory.nyquist_mtf(s, 0.0)):.4f}" in line
    assert f"along-track {float(theory.nyquist_mtf(s, 90.0)):.4f}" in line
    assert "(phi = 0 and 90 deg from the array: the scan is perpendicular to it)" in line


def test_presets_table_is_across_and_along_the_track(capsys):
    assert main(["presets", "--json"]) == 0
    rows = {r["name"]: r for r in json.loads(capsys.readouterr().out)}
    fig7 = Sensor(1, 1, 1, 1, 1, 1, scan_angle=45.0)
    assert_allclose(rows["fig7"]["mtf_nyquist_along"], theory.nyquist_mtf(fig7, 45.0), rtol=1e-12)
    assert_allclose(rows["fig7"]["mtf_nyquist_across"], theory.nyquist_mtf(fig7, 135.0), rtol=1e-12)


# ------------------------------------------------------------------ verify checks the track directions
def test_track_checks_of_an_oblique_scan():
    across, along = verify.track_checks(SAMPLE)
    # across-track: the edge runs along v, i.e. along the lattice row r2 -- never measurable there
    assert (across.name, across.direction, across.measured_at) == ("across-track", 150.0, 155.0)
    assert "lattice row" in across.reason and "ISO 12233" in across.reason
    # along-track on this lattice: the edge runs along 2 r1 - r2 (150 deg)
    assert (along.name, along.direction, along.measured_at) == ("along-track", 60.0, 65.0)


def test_track_direction_measured_where_it_is_measurable():
    s = Sensor(4.0, 3.6, 3.6, 1.0, 3.2, 4.0, scan_angle=70.0, array_angle=12.0)
    along = verify.track_checks(s)[1]
    assert (along.direction, along.measured_at, along.reason) == (70.0, 70.0, "")


def test_default_sweep_includes_the_track_directions():
    s = Sensor(4.0, 3.6, 3.6, 1.0, 3.2, 4.0, scan_angle=70.0, array_angle=12.0)
    rep = verify.run(s, size=128, guards=(False,), sources=("charge",))
    across, along = rep.track
    assert 70.0 in rep.directions and across.measured_at in rep.directions
    assert 70.0 not in verify.default_directions(s)[0]    # not a multiple of the 15 deg step: added
    for t in rep.track:
        assert [r.direction for r in rep.results if r.checked and r.direction == t.measured_at]
    text = verify.track_summary(rep)
    assert text.startswith("across-track (phi = 160, perpendicular to the scan): ")
    assert "along-track (phi = 70, the scan direction theta): " in text


def test_verify_with_directions_says_which_track_directions_it_left_out(capsys):
    rc = main(["verify", "--sensor", str(ROOT / "samples" / "sensor.toml"), "--directions", "45", "--size", "128"])
    out = capsys.readouterr().out
    assert rc in (0, 1)
    assert "across-track (phi = 150, perpendicular to the scan): not checked: not among the directions given" in out
    assert "along-track (phi = 60, the scan direction theta): not checked: not among the directions given" in out
