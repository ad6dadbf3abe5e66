"""Multispectral bands: one sensor per band, registration offsets (docs/sensors.md sec. 6)."""

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from pushbroom import Sensor, reconstruct, simulate, theory
from pushbroom.bands import band_sensors, band_transfer, check_bands
from pushbroom.chain import DiffractionOptics, GaussianBlur

#: Exactness against the direct DFT sums (as tests/test_simulate.py).
TOL64 = 1e-9
#: Flat fields: rounding of FFTs of size < 1e4.
ROUND64 = 1e-11


def _fftfreq_index(n):
    return np.r_[0 : (n + 1) // 2, -(n // 2) : 0].astype(float)


def _modes(img, s, guard):
    H, W = img.shape
    Fk = np.fft.fft2(img)
    wy = np.broadcast_to(_fftfreq_index(H)[:, None] / H, Fk.shape).ravel()
    wx = np.broadcast_to(_fftfreq_index(W)[None, :] / W, Fk.shape).ravel()
    return theory.transfer(s, wx, wy, guard=guard) * Fk.ravel() / (H * W), wx, wy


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


def _bands(theta, alpha, pitch, spacing):
    """Three bands on one generic lattice: their own diffraction, photosites, smear and blur."""
    vT = spacing / abs(math.sin(math.radians(theta)))
    base = Sensor(pitch, 0.8 * pitch, 0.7 * pitch, 1.0, 0.75 * vT, vT, scan_angle=theta, array_angle=alpha,
                  factors=(DiffractionOptics(wavelength=0.5, f_number=2.0), GaussianBlur(0.3)))
    return band_sensors(base, wavelengths=(0.45, 0.6, 0.85), aperture_lengths=(0.8 * pitch, 0.95 * pitch, 0.6 * pitch),
                        aperture_widths=(0.7 * pitch, 0.5 * pitch, 0.9 * pitch),
                        integration_times=(0.75 * vT, 0.5 * vT, vT))


#: Registration errors, length unit: sub-pixel and a whole pixel and more.
OFFSETS = np.array([[0.0, 0.0], [0.37, -0.21], [-1.3, 0.85]])
_GENERIC = [(60, 20, 2.7, 3.3), (75, 90, 2.7, 3.3), (120, 137, 3.3, 2.7), (90, 0, 3.1, 2.3)]


@pytest.mark.parametrize("guard", [True, False])
@pytest.mark.parametrize("boundary", ["periodic", "reflect"])
@pytest.mark.parametrize("theta,alpha,pitch,spacing", _GENERIC)
def test_each_band_is_the_direct_sum_of_its_own_sensor_at_its_offset(theta, alpha, pitch, spacing, boundary, guard):
    rng = np.random.default_rng(int(theta + alpha))
    H, W = 21, 24
    img = rng.normal(size=(H, W, 3))
    sensors = _bands(theta, alpha, pitch, spacing)
    r = simulate(img, sensors, guard=guard, boundary=boundary, band_offsets=OFFSETS)
    assert r.band_sensors == sensors and r.sensor == sensors[0]
    assert_allclose(r.band_offsets, OFFSETS, rtol=0, atol=0)
    for k, s in enumerate(sensors):
        ext = _ext(img[:, :, k], boundary)
        c, wx, wy = _modes(ext, s, guard)
        q = _series(c, wx, wy, r.positions + OFFSETS[k]).reshape(r.lines, r.detectors)
        assert _rel_rms(r.charge[:, :, k], q) < TOL64
        r0 = r.origin + OFFSETS[k]
        if not guard:
            fx, fy = theory.fold(s, wx, wy)
            c = c * np.exp(2j * np.pi * ((wx - fx) * r0[0] + (wy - fy) * r0[1]))
            wx, wy = fx, fy
        ref = _series(c, wx, wy, _grid(H, W)).reshape(H, W)
        assert _rel_rms(r.restored[:, :, k], ref) < TOL64


def test_one_sensor_for_every_band_is_the_old_result_bit_for_bit():
    s = _bands(60, 20, 2.7, 3.3)[0]
    img = np.random.default_rng(2).normal(size=(30, 31, 3))
    a = simulate(img, s)
    b = simulate(img, [s, s, s])
    c = simulate(img, s, band_offsets=np.zeros((3, 2)))
    for other in (b, c):
        assert np.array_equal(a.charge, other.charge) and np.array_equal(a.restored, other.restored)
        assert np.array_equal(a.positions, other.positions)
    assert a.band_sensors is None and a.band_offsets is None and b.band_sensors == (s, s, s)


@pytest.mark.parametrize("guard", [True, False])
def test_flat_field_stays_flat_in_every_band(guard):
    sensors = _bands(60, 20, 2.7, 3.3)
    r = simulate(np.full((32, 33, 3), 2.5), sensors, guard=guard, band_offsets=OFFSETS)
    assert_allclose(r.charge, 2.5, rtol=ROUND64)
    assert_allclose(r.restored, 2.5, rtol=ROUND64)


def test_an_offset_of_one_lattice_vector_moves_the_band_by_one_sample():
    """Band 1 offset by r1 (one detector) and band 2 by r2 (one line): periodic, same scene."""
    s = _bands(75, 90, 2.7, 3.3)[0]
    r1, r2 = s.lattice_vectors
    scene = np.random.default_rng(3).normal(size=(28, 30))
    img = np.stack([scene] * 3, axis=-1)
    r = simulate(img, s, boundary="periodic", origin=(1.0, 2.0), lines=4, detectors=5,
                 band_offsets=[(0, 0), r1, r2])
    full = simulate(scene, s, boundary="periodic", origin=(1.0, 2.0), lines=5, detectors=6).charge
    assert_allclose(r.charge[:, :, 0], full[:4, :5], atol=1e-12)
    assert_allclose(r.charge[:, :, 1], full[:4, 1:6], atol=1e-12)
    assert_allclose(r.charge[:, :, 2], full[1:5, :5], atol=1e-12)


def test_default_block_holds_every_band_inside_the_frame():
    s = _bands(90, 0, 3.1, 2.3)[0]
    r = simulate(np.zeros((40, 41, 3)), s, band_offsets=OFFSETS)
    lo = (r.positions.reshape(-1, 2)[:, None, :] + OFFSETS[None]).min(axis=(0, 1))
    hi = (r.positions.reshape(-1, 2)[:, None, :] + OFFSETS[None]).max(axis=(0, 1))
    assert np.all(lo >= -1e-9) and np.all(hi <= np.array([40.0, 39.0]) + 1e-9)
    # centred: equal margins
    assert_allclose(lo, np.array([40.0, 39.0]) - hi, atol=1e-9)
    with pytest.raises(ValueError, match="does not fit"):
        simulate(np.zeros((40, 41, 3)), s, origin=(0.0, 0.0), lines=3, detectors=3, band_offsets=OFFSETS)


def test_band_transfer_is_the_mtf_with_the_offset_phase():
    s = _bands(60, 20, 2.7, 3.3)[2]
    wx, wy = np.meshgrid(np.linspace(-0.2, 0.2, 9), np.linspace(-0.15, 0.15, 7))
    d = (0.37, -0.21)
    h = band_transfer(s, wx, wy, offset=d)
    assert_allclose(np.abs(h), theory.mtf(s, wx, wy), atol=1e-15)
    assert_allclose(h, theory.transfer(s, wx, wy) * np.exp(2j * np.pi * (wx * d[0] + wy * d[1])), atol=1e-15)


def test_band_sensors_keeps_the_lattice_and_sets_the_wavelength():
    sensors = _bands(60, 20, 2.7, 3.3)
    for s, lam in zip(sensors, (0.45, 0.6, 0.85)):
        assert s.lattice_matrix.tolist() == sensors[0].lattice_matrix.tolist()
        optics = [f for f in s.factors if isinstance(f, DiffractionOptics)]
        assert [o.wavelength for o in optics] == [lam]
        # diffraction cutoff 1 / (lambda N): the band's MTF is zero beyond it
        assert float(theory.mtf(s, 1.0 / (lam * 2.0) * 1.0001, 0.0, guard=False)) == 0.0
    with pytest.raises(ValueError, match="wavelengths needs a sensor with a DiffractionOptics factor"):
        band_sensors(Sensor(1, 1, 1, 1, 1, 1), wavelengths=(0.5,))
    with pytest.raises(ValueError, match="one common length"):
        band_sensors(sensors[0], wavelengths=(0.5, 0.6), aperture_lengths=(1.0,))
    with pytest.raises(ValueError, match="needs at least one of"):
        band_sensors(sensors[0])


def test_reconstruct_with_band_offsets_matches_restored():
    s = Sensor(4.0, 4.0, 3.0, 1.0, 3.0, 4.0)
    img = np.random.default_rng(11).normal(size=(64, 64, 2))
    off = [(0.0, 0.0), (0.7, -0.3)]
    r = simulate(img, s, boundary="periodic", origin=(0.0, 0.0), lines=16, detectors=16, band_offsets=off)
    f = reconstruct(r.charge, r.positions, (64, 64), periodic=True, band_offsets=r.band_offsets)
    assert float(np.abs(f - r.restored).max()) <= 1e-8 * float(np.abs(r.restored).max())
    g = reconstruct(r.charge, r.positions, (64, 64), periodic=True)
    assert float(np.abs(g[:, :, 1] - r.restored[:, :, 1]).max()) > 1e-3     # misregistered without them


class TestValidation:
    s = Sensor(4.0, 4.0, 4.0, 1.0, 4.0, 4.0)

    @pytest.mark.parametrize("sensor,offsets,shape,match", [
        ("s2", None, (32, 32, 3), r"one per band: the image has 3 band\(s\), got 2 sensors"),
        ("s2", None, (32, 32), "one sensor per band needs an \\(H, W, bands\\) image"),
        ("bad", None, (32, 32, 2), "sensor\\[1\\] must be a pushbroom.Sensor, got str"),
        ("other", None, (32, 32, 2), "sensor\\[1\\] must share the sampling lattice of sensor\\[0\\]"),
        ("s", [(0, 0)], (32, 32, 2), r"band_offsets must be a \(2, 2\) array of finite lengths, got shape \(1, 2\)"),
        ("s", [(0, 0), (np.nan, 0)], (32, 32, 2), "with NaN/Inf"),
        ("s", [(0, 0)], (32, 32), "band_offsets needs an \\(H, W, bands\\) image"),
    ])
    def test_bad_bands(self, sensor, offsets, shape, match):
        s = self.s
        sens = {"s": s, "s2": [s, s], "bad": [s, "x"], "other": [s, s.replace(pitch=3.0, aperture_length=3.0)]}[sensor]
        with pytest.raises(ValueError, match=match):
            simulate(np.zeros(shape), sens, band_offsets=offsets)

    def test_check_bands_returns_one_sensor_per_band(self):
        sensors, off = check_bands(self.s, None, 3)
        assert sensors == (self.s,) * 3 and off is None

    def test_out_of_core_takes_one_sensor(self):
        da = pytest.importorskip("dask.array")
        with pytest.raises(ValueError, match="one sensor per band and band_offsets are for in-memory input"):
            simulate(da.zeros((32, 32, 2), chunks=16), [self.s, self.s])
