"""Special cases found by checking the library against closed forms on random configurations.

Commensurate lattices (a pitch and line step that divide the frame) put many input frequencies exactly on an
edge of the open guard cell, ``w.r = +-1/2`` (docs/theory.md sec. 3). Rounding of ``w.r`` must not decide
whether such a frequency passes the guard filter.
"""

import math
from fractions import Fraction

import numpy as np
import pytest
from numpy.testing import assert_allclose

from pushbroom import Sensor, reconstruct, simulate, theory

#: float64 against a brute-force sum over the input's spectrum (docs/simulator.md).
TOL64 = 1e-10
#: Two runs of one physical sensor whose angles are written differently: the same arithmetic up to the
#: rounding of the FFTs.
SAME_SENSOR = 1e-12


def _fftfreq_index(n):
    return np.r_[0 : (n + 1) // 2, -(n // 2) : 0]


def _rel_rms(a, b):
    return float(np.sqrt(np.mean((np.asarray(a) - b) ** 2) / np.mean(np.asarray(b) ** 2)))


def _sorted_by_position(r, period):
    """Charge ordered by the sample positions modulo the period (to compare two lattices' samples)."""
    pos = np.mod(np.round(r.positions.reshape(-1, 2), 9), period)
    order = np.lexsort(pos.T)
    return pos[order], r.charge.ravel()[order]


@pytest.mark.parametrize("array_angle,scan_angle", [(360.0, 90.0), (180.0, 270.0), (0.0, -270.0), (-180.0, 270.0)])
def test_one_axis_aligned_sensor_written_with_other_angles_gives_the_same_charge(array_angle, scan_angle):
    """r1 = (4, 0), r2 = (0, 2) on a 40 x 32 period: the guard cell's edges hold many input frequencies."""
    img = np.random.default_rng(6).normal(size=(32, 40))
    ref = Sensor(4, 3, 3, 1.0, 1.5, 2.0, scan_angle=90.0, array_angle=0.0)
    other = Sensor(4, 3, 3, 1.0, 1.5, 2.0, scan_angle=scan_angle, array_angle=array_angle)
    kw = dict(boundary="periodic", origin=(0.0, 0.0), lines=16, detectors=10)
    a, b = simulate(img, ref, **kw), simulate(img, other, **kw)
    pa, qa = _sorted_by_position(a, (40, 32))
    pb, qb = _sorted_by_position(b, (40, 32))
    assert_allclose(pa, pb, atol=1e-9)
    assert_allclose(qb, qa, atol=SAME_SENSOR * np.abs(qa).max())
    assert_allclose(b.restored, a.restored, atol=SAME_SENSOR * np.abs(a.restored).max())


def test_an_axis_aligned_lattice_has_exact_zero_components():
    s = Sensor(2, 2, 2, 1, 4, 4)                          # theta = 90: cos(90 deg) is 6e-17 in floating point
    r1, r2 = s.lattice_vectors
    assert (r1 == [2.0, 0.0]).all() and (r2 == [0.0, 4.0]).all()
    t = Sensor(2, 2, 2, 1, 4, 4, scan_angle=60.0, array_angle=30.0)   # the scan along +y
    assert (t.velocity == [0.0, 1.0]).all()
    assert_allclose(t.array_direction, [math.sqrt(3) / 2, 0.5], rtol=1e-15)


def test_edge_frequencies_are_outside_the_open_cell():
    """|w.r2| = 4/8 = 1/2 exactly on the rows wy = +-1/8: none of them is inside, whatever wx."""
    s = Sensor(2, 2, 2, 1, 4, 4)
    wx = np.arange(-8, 9) / 32
    for sign in (1, -1):
        assert not theory.in_guard_cell(s, wx, np.full_like(wx, sign / 8)).any()
        assert not theory.transfer(s, wx, np.full_like(wx, sign / 8)).any()
    assert theory.in_guard_cell(s, wx[1:-1] / 2, np.full(15, 0.12)).all()


def _oblique_commensurate():
    """r1 = (2, 0), r2 = (1, 5) (rounded), a 6 x 4 block that tiles the 8 x 30 (W x H) frame."""
    theta = math.degrees(math.atan2(5.0, 1.0))
    vT = math.hypot(1.0, 5.0)
    return Sensor(2.0, 1.6, 1.4, 1.0, 0.7 * vT, vT, scan_angle=theta), (30, 8)


def test_guard_on_oblique_commensurate_lattice_keeps_edge_frequencies_out():
    """The charge and restored image against the direct sum whose cell test is exact rational arithmetic."""
    s, (H, W) = _oblique_commensurate()
    img = np.random.default_rng(14).normal(size=(H, W))
    r = simulate(img, s, boundary="periodic", origin=(0.0, 0.0), lines=6, detectors=4)
    ky, kx = np.meshgrid(_fftfreq_index(H), _fftfreq_index(W), indexing="ij")
    # w.r1 = 2 kx / W, w.r2 = kx / W + 5 ky / H, exactly
    inside = np.array([[abs(Fraction(2 * int(x), W)) < Fraction(1, 2)
                        and abs(Fraction(int(x), W) + Fraction(5 * int(y), H)) < Fraction(1, 2)
                        for x, y in zip(rx, ry)] for rx, ry in zip(kx, ky)])
    on_edge = np.array([[abs(Fraction(int(x), W) + Fraction(5 * int(y), H)) == Fraction(1, 2)
                         and abs(Fraction(2 * int(x), W)) < Fraction(1, 2)
                         for x, y in zip(rx, ry)] for rx, ry in zip(kx, ky)])
    assert on_edge.sum() == 2                            # on the r2 edges: the case this test is about
    wx, wy = kx.ravel() / W, ky.ravel() / H
    c = theory.transfer(s, wx, wy, guard=False) * inside.ravel() * np.fft.fft2(img).ravel() / (H * W)

    def series(pts):
        pts = np.asarray(pts).reshape(-1, 2)
        return (np.exp(2j * np.pi * (np.outer(pts[:, 0], wx) + np.outer(pts[:, 1], wy))) @ c).real

    assert _rel_rms(r.charge, series(r.positions).reshape(r.charge.shape)) < TOL64
    X, Y = np.meshgrid(np.arange(W, dtype=float), np.arange(H, dtype=float))
    assert _rel_rms(r.restored, series(np.stack([X.ravel(), Y.ravel()], -1)).reshape(H, W)) < TOL64
    # and the periodic recovery filter of the samples gives the same image (eq. (14))
    f = reconstruct(r.charge, r.positions, (H, W), periodic=True)
    assert _rel_rms(f, r.restored) < TOL64


def test_guard_off_oblique_commensurate_lattice_folds_edge_frequencies_to_minus_one_half():
    """The aliased restored image against the fold of docs/theory.md sec. 6 in exact rational arithmetic:
    ``p, q = floor(w.r + 1/2)``, so a frequency on an edge goes to the edge at -1/2."""
    s, (H, W) = _oblique_commensurate()
    img = np.random.default_rng(15).normal(size=(H, W))
    r = simulate(img, s, boundary="periodic", guard=False, origin=(0.0, 0.0), lines=6, detectors=4)
    ky, kx = np.meshgrid(_fftfreq_index(H), _fftfreq_index(W), indexing="ij")
    kx, ky = kx.ravel(), ky.ravel()
    # r1 = (2, 0), r2 = (1, 5), A = 10: w1 = (5, -1) / 10, w2 = (0, 2) / 10
    p = np.array([math.floor(Fraction(2 * int(x), W) + Fraction(1, 2)) for x in kx])
    q = np.array([math.floor(Fraction(int(x), W) + Fraction(5 * int(y), H) + Fraction(1, 2))
                  for x, y in zip(kx, ky)])
    wx, wy = kx / W, ky / H
    fx, fy = wx - p * 0.5, wy + p * 0.1 - q * 0.2
    assert_allclose(np.column_stack(theory.fold(s, wx, wy)), np.column_stack([fx, fy]), atol=1e-12)
    c = theory.transfer(s, wx, wy, guard=False) * np.fft.fft2(img).ravel() / (H * W)
    X, Y = np.meshgrid(np.arange(W, dtype=float), np.arange(H, dtype=float))
    grid = np.stack([X.ravel(), Y.ravel()], -1)
    ref = (np.exp(2j * np.pi * (np.outer(grid[:, 0], fx) + np.outer(grid[:, 1], fy))) @ c).real
    assert _rel_rms(r.restored, ref.reshape(H, W)) < TOL64
