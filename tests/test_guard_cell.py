"""The guard cell's shape (docs/theory.md sec. 9): parallelogram or Voronoi, theory and simulation."""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from pushbroom import Sensor, reconstruct, simulate, theory
from pushbroom.theory import _cells

#: Exactness against the direct DFT sums (as tests/test_simulate.py).
TOL64 = 1e-9
#: Float64 rounding of frequencies and squared distances of order 1 cell.
ROUND = 1e-12
#: Midpoint rule on a 601^2 grid over the cell: the boundary's pixels give an
#: error of at most about (cell perimeter x grid step) / area, ~1e-2.
GRID_QUAD = 1e-2
#: The guard-off Voronoi restored image goes through the NUFFT (eps 1e-12).
NUFFT_ROUND = 1e-10


def _lattice_sensor(w1, w2, **kw):
    """A sensor whose reciprocal vectors are `w1`, `w2` (image frame, cycles per unit)."""
    R = np.linalg.inv(np.array([w1, w2], dtype=float))       # columns r1, r2
    r1, r2 = R[:, 0], R[:, 1]
    alpha = math.degrees(math.atan2(r1[1], r1[0]))
    theta = math.degrees(math.atan2(r2[1], r2[0])) - alpha
    c = float(np.hypot(*r1))
    v = float(np.hypot(*r2))
    return Sensor(c, 0.9 * c, 0.7 * c, v, 0.8, 1.0, scan_angle=theta, array_angle=alpha, **kw)


def _sensor(theta, alpha, pitch=3.0, spacing=3.0):
    vT = spacing / abs(math.sin(math.radians(theta)))
    return Sensor(pitch, 0.8 * pitch, 0.7 * pitch, 1.0, 0.75 * vT, vT, scan_angle=theta, array_angle=alpha)


def _brute_nearest(s, wx, wy, reach=6, exclude_origin=False):
    """Squared distance from each w to the nearest w_pq, |p|, |q| <= reach around the rounded coordinates
    (with `exclude_origin`, the nearest other than w_00)."""
    w1, w2 = s.reciprocal_vectors
    r1, r2 = s.lattice_vectors
    p0 = np.rint(wx * r1[0] + wy * r1[1])
    q0 = np.rint(wx * r2[0] + wy * r2[1])
    best = np.full(np.shape(wx), np.inf)
    for dp in range(-reach, reach + 1):
        for dq in range(-reach, reach + 1):
            p, q = p0 + dp, q0 + dq
            d = (wx - p * w1[0] - q * w2[0]) ** 2 + (wy - p * w1[1] - q * w2[1]) ** 2
            if exclude_origin:
                d = np.where((p == 0) & (q == 0), np.inf, d)
            best = np.minimum(best, d)
    return best


# ---------------------------------------------------------------------------- tiling

@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(theta=st.floats(20, 160), alpha=st.floats(-180, 180), pitch=st.floats(0.5, 3.0),
       spacing=st.floats(0.5, 3.0), cell=st.sampled_from(["parallelogram", "voronoi"]))
def test_translates_of_the_cell_tile_the_plane_exactly(theta, alpha, pitch, spacing, cell):
    """Every point of a grid lands in exactly one translate of the half-open cell.

    The half-open cell is the set ``fold(w) = w`` (the open cell plus the
    part of its boundary that the tie rule of `theory.fold` keeps).  For each
    grid point, of all its translates ``w - w_pq`` that can reach the cell
    (``|w_pq - (w - fold(w))| <= 2 R``, R the cell's circumradius) exactly
    one is in it, the fold; the open cell (`in_guard_cell`) holds it unless it
    lies on the boundary.
    """
    s = _sensor(theta, alpha, pitch, spacing)
    w1, w2 = s.reciprocal_vectors
    r1, r2 = s.lattice_vectors
    R = float(np.hypot(*theory.guard_cell_vertices(s, guard_cell=cell).T).max())
    ext = 2.0 * max(np.abs(w1).max(), np.abs(w2).max())
    g = np.linspace(-ext, ext, 31)
    wx, wy = (a.ravel() for a in np.meshgrid(g, g))
    fx, fy = theory.fold(s, wx, wy, guard_cell=cell)
    P = np.rint((wx - fx) * r1[0] + (wy - fy) * r1[1])
    Q = np.rint((wx - fx) * r2[0] + (wy - fy) * r2[1])
    # the fold is a translate by the reciprocal lattice
    assert_allclose(P * w1[0] + Q * w2[0], wx - fx, atol=1e-9 * ext)
    assert_allclose(P * w1[1] + Q * w2[1], wy - fy, atol=1e-9 * ext)
    reach = int(math.ceil(2 * R * max(np.hypot(*r1), np.hypot(*r2)))) + 1
    near = [(a, b) for a in range(-reach, reach + 1) for b in range(-reach, reach + 1)
            if np.hypot(*(a * w1 + b * w2)) <= 2 * R * (1 + 1e-9)]
    hits = np.zeros(wx.shape, int)
    for a, b in near:
        tx = wx - (P + a) * w1[0] - (Q + b) * w2[0]
        ty = wy - (P + a) * w1[1] - (Q + b) * w2[1]
        ax, ay = theory.fold(s, tx, ty, guard_cell=cell)
        home = (np.abs(ax - tx) <= 1e-9 * ext) & (np.abs(ay - ty) <= 1e-9 * ext)
        assert not home.any() or (a, b) == (0, 0)
        hits += home
    assert np.all(hits == 1)
    inside = theory.in_guard_cell(s, fx, fy, guard_cell=cell)
    if cell == "voronoi":
        assert np.all(fx ** 2 + fy ** 2 <= _brute_nearest(s, wx, wy) * (1 + 1e-9) + ROUND)
    assert inside.mean() > 0.95      # only grid points on a boundary are outside the open cell


def test_commensurate_grid_has_one_point_per_class_with_ties():
    """Reciprocal lattice on a grid of step 1/N: many grid points lie exactly on the boundary.

    The grid modulo the lattice has |det| classes; the half-open Voronoi cell
    holds exactly one point of each, the ties going by the stated rule
    (smallest w'.r1, then w'.r2).
    """
    N = 12
    B = np.array([[5, 2], [-1, 4]])               # w1 = (5, 2)/N, w2 = (-1, 4)/N, det 22
    s = _lattice_sensor(B[0] / N, B[1] / N)
    k = np.arange(-12, 13)
    kx, ky = (a.ravel() for a in np.meshgrid(k, k))
    wx, wy = kx / N, ky / N
    fx, fy = theory.fold(s, wx, wy, guard_cell="voronoi")
    home = (np.abs(fx - wx) < 1e-9) & (np.abs(fy - wy) < 1e-9)
    # class of (kx, ky) modulo the rows of B: the Smith-free way, solve and reduce
    frac = np.linalg.solve(B.T.astype(float), np.stack([kx, ky]).astype(float))
    frac -= np.floor(frac + 1e-9)
    det = int(round(abs(np.linalg.det(B))))
    key = np.rint(frac * det).astype(int) % det
    classes = key[0] * det + key[1]
    assert np.unique(classes).size == det
    counts = np.bincount(np.unique(classes, return_inverse=True)[1][home], minlength=det)
    assert np.all(counts == 1)
    # some of the points at home are on the boundary (ties), and the rule chose them
    tied = _cells.nearest(_cells.voronoi(*s.reciprocal_vectors), wx[home], wy[home])[2]
    assert tied.any()
    assert not theory.in_guard_cell(s, wx[home][tied], wy[home][tied], guard_cell="voronoi").any()


@pytest.mark.parametrize("theta,alpha,pitch,spacing", [(45, 0, 1.0, 1.0 / math.sqrt(2)), (60, 20, 2.7, 3.3),
                                                       (25, 290, 3.3, 2.7), (120, 137, 3.3, 2.7)])
def test_voronoi_cell_is_the_nearest_point_region(theta, alpha, pitch, spacing):
    s = _sensor(theta, alpha, pitch, spacing)
    rng = np.random.default_rng(0)
    w1, w2 = s.reciprocal_vectors
    scale = 3 * max(np.hypot(*w1), np.hypot(*w2))
    wx, wy = rng.uniform(-scale, scale, (2, 20000))
    fx, fy = theory.fold(s, wx, wy, guard_cell="voronoi")
    assert_allclose(fx ** 2 + fy ** 2, _brute_nearest(s, wx, wy), rtol=1e-12, atol=ROUND)
    inside = theory.in_guard_cell(s, wx, wy, guard_cell="voronoi")
    other = _brute_nearest(s, wx, wy, exclude_origin=True)
    assert_allclose(inside, (wx ** 2 + wy ** 2) < other * (1 - 1e-9) - ROUND)
    # the cell's area is 1/A: the shoelace of its corners, and its corners lie on its boundary
    v = theory.guard_cell_vertices(s, guard_cell="voronoi")
    area = 0.5 * abs(np.dot(v[:, 0], np.roll(v[:, 1], -1)) - np.dot(v[:, 1], np.roll(v[:, 0], -1)))
    assert_allclose(area, 1.0 / s.cell_area, rtol=1e-12)
    assert_allclose(np.hypot(*v.T) ** 2, _brute_nearest(s, v[:, 0], v[:, 1]), rtol=1e-9)


def test_square_lattice_cells_agree():
    s = Sensor(1.0, 1.0, 1.0, 1.0, 1.0, 1.0)
    phi = np.linspace(0, 180, 37)
    assert_allclose(theory.cutoff(s, phi, guard_cell="voronoi"), theory.cutoff(s, phi), rtol=1e-12)
    rng = np.random.default_rng(1)
    wx, wy = rng.uniform(-2, 2, (2, 5000))
    assert_allclose(theory.fold(s, wx, wy, guard_cell="voronoi"), theory.fold(s, wx, wy), atol=ROUND)


@pytest.mark.parametrize("theta,alpha", [(45, 0), (60, 20), (30, 137), (150, 90)])
def test_cutoff_is_where_the_ray_leaves_the_cell(theta, alpha):
    s = _sensor(theta, alpha)
    phi = np.linspace(0, 360, 73)
    wc = theory.cutoff(s, phi, guard_cell="voronoi")
    ang = np.radians(phi + s.array_angle)
    for k, inside in ((1 - 1e-7, True), (1 + 1e-7, False)):
        got = theory.in_guard_cell(s, k * wc * np.cos(ang), k * wc * np.sin(ang), guard_cell="voronoi")
        assert np.all(got == inside)
    # the Voronoi cell is inside the circumscribed circle of its corners and
    # contains the inscribed circle of radius |shortest w_pq| / 2
    shortest = math.sqrt(min(float(np.sum(g * g)) for g in _cells.voronoi(*s.reciprocal_vectors).relevant))
    assert_allclose(wc.min(), shortest / 2, rtol=1e-12)
    rmax = np.hypot(*theory.guard_cell_vertices(s, guard_cell="voronoi").T).max()
    assert wc.max() <= rmax * (1 + 1e-12)


def test_mtf_polar_with_the_voronoi_cell_is_the_2d_mtf_along_the_direction():
    s = _sensor(50, 15, pitch=2.7, spacing=3.3)
    phi = np.linspace(0, 180, 19)[:, None]
    w = np.linspace(0, 0.4, 81)[None, :]
    ang = np.radians(phi + s.array_angle)
    m2 = theory.mtf(s, w * np.cos(ang), w * np.sin(ang), guard_cell="voronoi")
    assert_allclose(theory.mtf_polar(s, w, phi, guard_cell="voronoi"), m2, atol=1e-14)
    # the cutoff figures follow the cell
    wc = theory.cutoff(s, phi[:, 0], guard_cell="voronoi")
    assert_allclose(theory.nyquist_mtf(s, phi[:, 0], guard_cell="voronoi"),
                    theory.mtf_polar(s, wc, phi[:, 0], guard=False), rtol=1e-14)
    ne_v = theory.equivalent_bandwidth(s, 30.0, guard_cell="voronoi")
    ne_p = theory.equivalent_bandwidth(s, 30.0)
    wcv, wcp = float(theory.cutoff(s, 30.0, guard_cell="voronoi")), float(theory.cutoff(s, 30.0))
    assert (ne_v > ne_p) == (wcv > wcp)


def test_bad_guard_cell_is_refused():
    s = Sensor(1, 1, 1, 1, 1, 1)
    for call in (lambda: theory.cutoff(s, 0.0, guard_cell="hexagon"),
                 lambda: theory.fold(s, 0.1, 0.1, guard_cell="hexagon"),
                 lambda: theory.mtf(s, 0.1, 0.1, guard_cell="hexagon"),
                 lambda: theory.mtf50(s, 0.0, guard_cell="hexagon"),
                 lambda: simulate(np.ones((16, 16)), s.scaled(4), guard_cell="hexagon"),
                 lambda: reconstruct(np.ones((3, 3)), np.stack(np.meshgrid(range(3), range(3)), -1) * 1.0,
                                     (4, 4), guard_cell="hexagon")):
        with pytest.raises(ValueError, match="guard_cell must be one of 'parallelogram', 'voronoi', got 'hexagon'"):
            call()


def test_voronoi_is_for_in_memory_input():
    da = pytest.importorskip("dask.array")
    s = Sensor(4.0, 4.0, 4.0, 1.0, 4.0, 4.0)
    with pytest.raises(ValueError, match="guard_cell='voronoi' is for in-memory input"):
        simulate(da.ones((32, 32), chunks=16), s, guard_cell="voronoi")


# ---------------------------------------------------------------------------- the kernel

@pytest.mark.parametrize("theta,alpha", [(45, 0), (60, 20), (90, 0), (120, 137)])
def test_kernel_is_the_cell_transform_and_interpolates(theta, alpha):
    s = _sensor(theta, alpha, pitch=1.0, spacing=0.8)
    cell = _cells.voronoi(*s.reciprocal_vectors)
    r1, r2 = s.lattice_vectors
    m, n = np.meshgrid(np.arange(-3, 4), np.arange(-3, 4))
    pts = m.ravel()[:, None] * r1 + n.ravel()[:, None] * r2
    K = _cells.kernel(cell, pts[:, 0], pts[:, 1])
    assert_allclose(K, (m.ravel() == 0) & (n.ravel() == 0), atol=1e-12)   # delta on the lattice
    # against the integral over the cell, midpoint rule
    ext = max(_cells.extent(cell))
    g = (np.arange(601) + 0.5) / 601 * 2 * ext - ext
    WX, WY = np.meshgrid(g, g)
    inside = theory.in_guard_cell(s, WX, WY, guard_cell="voronoi")
    dA = (g[1] - g[0]) ** 2
    for x in [(0.3, 0.7), (1.3, -0.4), (-2.1, 0.2)]:
        num = np.cos(2 * np.pi * (WX[inside] * x[0] + WY[inside] * x[1])).sum() * dA * s.cell_area
        assert abs(num - float(_cells.kernel(cell, *x))) < GRID_QUAD


# ---------------------------------------------------------------------------- simulation

def _fftfreq_index(n):
    return np.r_[0 : (n + 1) // 2, -(n // 2) : 0].astype(float)


def _modes(img, s, guard):
    H, W = img.shape
    Fk = np.fft.fft2(img)
    wy = np.broadcast_to(_fftfreq_index(H)[:, None] / H, Fk.shape).ravel()
    wx = np.broadcast_to(_fftfreq_index(W)[None, :] / W, Fk.shape).ravel()
    return theory.transfer(s, wx, wy, guard=guard, guard_cell="voronoi") * Fk.ravel() / (H * W), wx, wy


def _series(c, wx, wy, pts):
    pts = np.asarray(pts).reshape(-1, 2)
    return (np.exp(2j * np.pi * (np.outer(pts[:, 0], wx) + np.outer(pts[:, 1], wy))) @ c).real


def _grid(H, W):
    X, Y = np.meshgrid(np.arange(W) * 1.0, np.arange(H) * 1.0)
    return np.stack([X.ravel(), Y.ravel()], -1)


def _rel_rms(a, b):
    return float(np.sqrt(np.mean((np.asarray(a) - b) ** 2) / np.mean(np.asarray(b) ** 2)))


def _ext(img, boundary):
    return img if boundary == "periodic" else np.block([[img, img[:, ::-1]], [img[::-1], img[::-1, ::-1]]])


#: Generic lattices: pitch and spacing divide nothing; arrays along x, y and rotated.
_GENERIC = [(45, 0, 2.7, 3.3), (60, 20, 2.7, 3.3), (75, 90, 2.7, 3.3), (120, 137, 3.3, 2.7), (25, 290, 3.3, 2.7)]


@pytest.mark.parametrize("boundary", ["periodic", "reflect"])
@pytest.mark.parametrize("theta,alpha,pitch,spacing", _GENERIC)
def test_guard_on_is_the_direct_sum_over_the_voronoi_cell(theta, alpha, pitch, spacing, boundary):
    img = np.random.default_rng(int(theta)).normal(size=(23, 26))
    s = _sensor(theta, alpha, pitch, spacing)
    r = simulate(img, s, boundary=boundary, guard_cell="voronoi")
    assert r.guard_cell == "voronoi"
    ext = _ext(img, boundary)
    c, wx, wy = _modes(ext, s, True)
    assert _rel_rms(r.charge, _series(c, wx, wy, r.positions).reshape(r.charge.shape)) < TOL64
    ref = _series(c, wx, wy, _grid(*ext.shape)).reshape(ext.shape)[:23, :26]
    assert _rel_rms(r.restored, ref) < TOL64
    # and it differs from the parallelogram's (the cells differ on these lattices)
    assert _rel_rms(simulate(img, s, boundary=boundary).restored, ref) > 1e-3


@pytest.mark.parametrize("boundary", ["periodic", "reflect"])
@pytest.mark.parametrize("theta,alpha,pitch,spacing", _GENERIC)
def test_guard_off_folds_every_alias_into_the_voronoi_cell(theta, alpha, pitch, spacing, boundary):
    img = np.random.default_rng(int(alpha) + 7).normal(size=(22, 25))
    s = _sensor(theta, alpha, pitch, spacing)
    r = simulate(img, s, guard=False, boundary=boundary, guard_cell="voronoi")
    ext = _ext(img, boundary)
    c, wx, wy = _modes(ext, s, False)
    # the charge does not depend on the cell
    assert_allclose(r.charge, simulate(img, s, guard=False, boundary=boundary).charge, rtol=0, atol=0)
    fx, fy = theory.fold(s, wx, wy, guard_cell="voronoi")
    r0 = r.origin
    cf = c * np.exp(2j * np.pi * ((wx - fx) * r0[0] + (wy - fy) * r0[1]))
    ref = _series(cf, fx, fy, _grid(*ext.shape)).reshape(ext.shape)[:22, :25]
    assert _rel_rms(r.restored, ref) < TOL64
    # read at the lattice points it is the charge
    assert _rel_rms(_series(cf, fx, fy, r.positions).reshape(r.charge.shape), r.charge) < TOL64
    r32 = simulate(img.astype(np.float32), s, guard=False, boundary=boundary, guard_cell="voronoi")
    assert r32.restored.dtype == np.float32 and _rel_rms(r32.restored, r.restored) < 2e-6


@pytest.mark.parametrize("guard", [True, False])
def test_flat_field_in_flat_field_out(guard):
    s = _sensor(45, 0, 2.7, 3.3)
    r = simulate(np.full((32, 30), 3.0), s, guard=guard, guard_cell="voronoi")
    assert_allclose(r.charge, 3.0, rtol=1e-12)
    assert_allclose(r.restored, 3.0, rtol=NUFFT_ROUND)


# ---------------------------------------------------------------------------- reconstruct

def test_reconstruct_periodic_matches_restored():
    """theta = 45 deg, r2 = (4, 4) px: the 15 x 15 block tiles the 60 x 60 frame."""
    s = Sensor(4.0, 4.0, 3.0, 1.0, 3.0 * math.sqrt(2), 4.0 * math.sqrt(2), scan_angle=45)
    img = np.random.default_rng(12).normal(size=(60, 60))
    r = simulate(img, s, boundary="periodic", origin=(0.0, 0.0), lines=15, detectors=15, guard_cell="voronoi")
    f = reconstruct(r.charge, r.positions, (60, 60), periodic=True, guard_cell="voronoi")
    assert float(np.abs(f - r.restored).max()) <= 1e-8 * float(np.abs(r.restored).max())
    g = reconstruct(r.charge, r.positions, (60, 60), periodic=True)
    assert float(np.abs(g - r.restored).max()) > 1e-3


@pytest.mark.parametrize("theta,alpha", [(45, 0), (60, 20)])
def test_reconstruct_finite_block_is_the_direct_kernel_sum(theta, alpha):
    s = _sensor(theta, alpha, pitch=3.0, spacing=3.0)
    r = simulate(np.random.default_rng(14).normal(size=(20, 22)), s, boundary="periodic", guard_cell="voronoi")
    f = reconstruct(r.charge, r.positions, (20, 22), periodic=False, guard_cell="voronoi")
    cell = _cells.voronoi(*s.reciprocal_vectors)
    g = _grid(20, 22)
    pts = r.positions.reshape(-1, 2)
    # the kernel from the cell integral by the edge form of the divergence theorem
    d = g[:, None, :] - pts[None, :, :]
    v = cell.vertices
    K = np.zeros(d.shape[:2], complex)
    kx, ky = d[..., 0], d[..., 1]
    k2 = kx ** 2 + ky ** 2
    for a, b in zip(v, np.roll(v, -1, axis=0)):
        e = b - a
        if np.hypot(*e) == 0:
            continue
        nrm = np.array([e[1], -e[0]])                    # outward for counter-clockwise corners
        mid = 0.5 * (a + b)
        K += (kx * nrm[0] + ky * nrm[1]) * np.exp(2j * np.pi * (kx * mid[0] + ky * mid[1])) \
            * np.sinc(kx * e[0] + ky * e[1])
    with np.errstate(invalid="ignore", divide="ignore"):
        K = np.where(k2 > 0, K / (2j * np.pi * k2) * s.cell_area, 1.0).real
    ref = (K @ r.charge.ravel()).reshape(20, 22)
    assert_allclose(f, ref, atol=1e-9)


# ---------------------------------------------------------------------------- command line

@pytest.mark.parametrize("guard", [True, False])
def test_cli_guard_cell_matches_the_library(tmp_path, guard):
    import json

    from pushbroom_cli.main import main

    s = _sensor(45, 0, 2.7, 3.3)
    sensor_file = tmp_path / "s.toml"
    sensor_file.write_text(s.to_toml())
    x = np.random.default_rng(5).normal(size=(40, 44))
    np.save(tmp_path / "in.npy", x)
    out = tmp_path / "out"
    argv = ["simulate", str(tmp_path / "in.npy"), "-o", str(out), "--quiet", "--format", "npy", "--sensor",
            str(sensor_file), "--guard-cell", "voronoi"] + ([] if guard else ["--no-guard"])
    assert main(argv) == 0
    r = simulate(x, s, guard=guard, guard_cell="voronoi")
    assert np.array_equal(np.load(out / "charge.npy"), r.charge)
    assert np.array_equal(np.load(out / "restored.npy"), r.restored)
    meta = json.loads((out / "metadata.json").read_text())
    assert meta["guard_cell"] == "voronoi" and "--guard-cell voronoi" in meta["command"]


def test_cli_guard_cell_errors(tmp_path, capsys):
    from pushbroom_cli.main import main

    np.save(tmp_path / "in.npy", np.zeros((32, 32)))
    base = ["simulate", str(tmp_path / "in.npy"), "-o", str(tmp_path / "out"), "--quiet"]
    assert main(base + ["--guard-cell", "hexagon"]) == 2
    assert "--guard-cell must be parallelogram or voronoi, got 'hexagon'" in capsys.readouterr().err
    assert main(base + ["--guard-cell", "voronoi", "--chunks", "16"]) == 2
    assert "--guard-cell voronoi is for in-memory runs" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_verify_passes_with_the_voronoi_cell():
    """The slanted edge measures the Voronoi cell's transfer and cutoff (guard on and off, charge and restored)."""
    from pushbroom import verify

    s = Sensor.from_fill_factors(4.0, fill_factor=0.9, duty_cycle=0.8, line_spacing=3.3, scan_angle=50,
                                 array_angle=15)
    rep = verify.run(s, directions=[30.0, 110.0], size=256, guard_cell="voronoi")
    assert rep.passed
    for r in rep.results:
        assert_allclose(r.cutoff, theory.cutoff(s, r.direction, guard_cell="voronoi"), rtol=1e-15)
    assert any(abs(r.cutoff - float(theory.cutoff(s, r.direction))) > 1e-3 for r in rep.results)
    with pytest.raises(ValueError, match="guard_cell must be one of"):
        verify.run(s, directions=[30.0], size=128, guard_cell="square")


def test_cli_mtf_guard_cell(capsys):
    import json

    from pushbroom_cli.main import main

    assert main(["mtf", "--preset", "fig7", "--guard-cell", "voronoi", "--json", "--directions", "0,90"]) == 0
    out = json.loads(capsys.readouterr().out)
    s = Sensor(1, 1, 1, 1, 1, 1, scan_angle=45.0)
    assert out["guard_cell"] == "voronoi"
    assert_allclose([r["cutoff"] for r in out["directions"]], theory.cutoff(s, [0.0, 90.0], guard_cell="voronoi"),
                    rtol=1e-15)
    # along-track is the scan direction theta = 45 deg; across the array phi = 90
    assert_allclose(out["mtf_at_nyquist"]["along_track"], theory.nyquist_mtf(s, 45.0, guard_cell="voronoi"))
    assert_allclose(out["mtf_at_nyquist"]["across_array"], theory.nyquist_mtf(s, 90.0, guard_cell="voronoi"))
    assert main(["mtf", "--preset", "fig7", "--guard-cell", "voronoi"]) == 0
    assert "guard filter: on, voronoi cell" in capsys.readouterr().out
    assert main(["mtf", "--preset", "fig7", "--guard-cell", "round"]) == 2
    assert "--guard-cell must be parallelogram or voronoi, got 'round'" in capsys.readouterr().err


@pytest.mark.parametrize("call,match", [
    (lambda: reconstruct(np.ones((3, 3, 2)), np.stack(np.meshgrid(range(3), range(3)), -1) * 1.0, (4, 4),
                         band_offsets=[(0, 0)]), r"band_offsets must be a \(2, 2\) array"),
    (lambda: reconstruct(np.ones((3, 3)), np.stack(np.meshgrid(range(3), range(3)), -1) * 1.0, (4, 4),
                         band_offsets=[(0, 0)]), "band_offsets needs an \\(H, W, bands\\) image"),
])
def test_reconstruct_band_offsets_errors(call, match):
    with pytest.raises(ValueError, match=match):
        call()


def test_fold_of_nan_and_inf_is_nan_and_outside():
    s = _sensor(60, 20)
    fx, fy = theory.fold(s, np.array([np.nan, np.inf, 0.01]), np.array([0.0, 0.0, 0.02]), guard_cell="voronoi")
    assert np.isnan(fx[:2]).all() and np.isnan(fy[:2]).all()
    assert_allclose([fx[2], fy[2]], [0.01, 0.02], rtol=1e-15)
    assert not theory.in_guard_cell(s, np.nan, 0.0, guard_cell="voronoi")


@pytest.mark.parametrize("theta,alpha,pitch,spacing", [(45, 0, 1.0, 1.0 / math.sqrt(2)), (60, 20, 2.7, 3.3),
                                                       (25, 290, 3.3, 2.7), (90, 0, 3.1, 2.3)])
def test_open_cell_test_agrees_with_the_nearest_point(theta, alpha, pitch, spacing):
    """`in_guard_cell` (three half-plane pairs) holds exactly the points whose only nearest point is w_00."""
    s = _sensor(theta, alpha, pitch, spacing)
    cell = _cells.voronoi(*s.reciprocal_vectors)
    rng = np.random.default_rng(2)
    ext = max(_cells.extent(cell))
    wx, wy = rng.uniform(-2 * ext, 2 * ext, (2, 50000))
    # and points on the corners and edge midpoints, exactly on the boundary
    v = cell.vertices
    wx = np.r_[wx, v[:, 0], 0.5 * (v[:, 0] + np.roll(v[:, 0], -1))]
    wy = np.r_[wy, v[:, 1], 0.5 * (v[:, 1] + np.roll(v[:, 1], -1))]
    p, q, tied = _cells.nearest(cell, wx, wy)
    assert np.array_equal(theory.in_guard_cell(s, wx, wy, guard_cell="voronoi"), (p == 0) & (q == 0) & ~tied)
    assert not theory.in_guard_cell(s, wx[-12:], wy[-12:], guard_cell="voronoi").any()
