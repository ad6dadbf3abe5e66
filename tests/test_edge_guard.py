"""edge.measure on guard-on lattice samples: accuracy with the default window, MTF just inside the cutoff."""

import re

import numpy as np
import pytest

from pushbroom import Sensor, edge, targets, theory
from pushbroom.simulator import simulate

#: Guard-on charge of random oblique sensors, default window: max |error| on
#: [0, 0.85 w_cut] against the target's Gaussian times eq. (21) with the rect.
GUARD_TOL = 0.003
#: "MTF at Nyquist" of lattice samples, read just inside the cutoff, against
#: eq. (21) there (the window's resolution of the drop: a few 1e-3).
INSIDE_TOL = 0.02


def _oblique(seed):
    rng = np.random.default_rng(seed)
    pitch = rng.uniform(2.5, 4.5)
    return Sensor(pitch=pitch, aperture_length=pitch * rng.uniform(0.7, 1.0),
                  aperture_width=pitch * rng.uniform(0.7, 1.0), scan_speed=1.0,
                  integration_time=pitch * rng.uniform(0.5, 0.9), line_period=pitch * rng.uniform(0.8, 1.2),
                  scan_angle=rng.uniform(50, 130), array_angle=rng.uniform(-30, 30)), rng.uniform(0, 180)


@pytest.fixture(scope="module", params=[101, 202, 303])
def guarded(request):
    s, normal = _oblique(request.param)
    r = simulate(targets.edge(320, normal=normal, sigma=1.0), s, guard=True)
    m = edge.measure(np.asarray(r.charge), positions=np.asarray(r.positions))
    return s, m


def test_guard_on_lattice_default_window_accuracy(guarded):
    s, m = guarded
    assert not any("phase coverage" in w for w in m.warnings)  # generic directions
    f = m.frequency
    phi = m.normal_angle - s.array_angle
    truth = targets.edge_mtf(f, sigma=1.0) * theory.mtf_polar(s, f, phi, guard=True)
    cut = float(theory.cutoff(s, phi))
    assert m.cutoff == pytest.approx(cut, rel=1e-6)
    assert float(np.max(np.abs(m.mtf - truth)[f <= 0.85 * cut])) <= GUARD_TOL


def test_mtf_at_nyquist_is_read_just_inside_the_cutoff(guarded):
    s, m = guarded
    got = re.search(r"read at ([0-9.eE+-]+)", m.nyquist_label)
    assert "just inside the sampling cutoff" in m.nyquist_label and got
    f_read = float(got.group(1))
    assert 0.8 * m.cutoff <= f_read < m.cutoff
    phi = m.normal_angle - s.array_angle
    theo = float(targets.edge_mtf(f_read, sigma=1.0) * theory.mtf_polar(s, f_read, phi, guard=True))
    assert m.mtf_at_nyquist == pytest.approx(theo, abs=INSIDE_TOL)
    # at the cutoff itself the guard's drop is half-way: well below the value inside
    assert m.mtf_at_cutoff < m.mtf_at_nyquist - 0.1


def test_pixel_grid_nyquist_label():
    m = edge.measure(targets.edge(96, normal=8.0, sigma=1.0))
    assert m.nyquist == 0.5 and "1/(2p)" in m.nyquist_label


def test_degenerate_warning_says_the_values_below_the_fold_are_contaminated():
    m = edge.measure(targets.edge(96, normal=45.0, sigma=0.6))
    w = [x for x in m.warnings if "phase coverage" in x]
    assert len(w) == 1
    assert "below the fold is contaminated too" in w[0] and "0.707" in w[0]
