"""The NUFFT layer (`pushbroom.simulation._engine.nufft`) against brute-force sums.

Convention: centred modes (index ``j`` is mode ``j - n // 2``), exponent
``+i 2 pi``, coordinates in cycles; precision follows the dtype.
"""

import numpy as np
import pytest

from pushbroom.simulation._engine import nufft as _nufft

#: complex128 runs at eps 1e-12: the sums below stay within 1e-11 relative RMS.
TOL64 = 1e-11
#: complex64 runs at eps 2e-6 on a float32 grid with float64 coordinates;
#: its error is measured at a few 1e-7 relative RMS, the float32 budget is 2e-6.
TOL32 = 2e-6


def _rel_rms(a, b):
    return float(np.sqrt(np.mean(np.abs(np.asarray(a) - b) ** 2) / np.mean(np.abs(b) ** 2)))


def _modes(shape):
    return [np.arange(n) - n // 2 for n in shape]


def _direct_type2(grid, ty, tx):
    my, mx = _modes(grid.shape)
    ph = np.exp(2j * np.pi * (np.multiply.outer(ty, my)[:, :, None] + np.multiply.outer(tx, mx)[:, None, :]))
    return np.einsum("pjl,jl->p", ph, grid.astype(np.complex128))


def _direct_type1(values, ty, tx, shape):
    my, mx = _modes(shape)
    ph = np.exp(2j * np.pi * (np.multiply.outer(my, ty)[:, None, :] + np.multiply.outer(mx, tx)[None, :, :]))
    return np.einsum("jlp,p->jl", ph, values.astype(np.complex128))


@pytest.mark.parametrize("dtype,tol", [(np.complex128, TOL64), (np.complex64, TOL32)])
@pytest.mark.parametrize("shape", [(9, 6), (16, 11), (1, 7)])
def test_type2_is_the_direct_sum(dtype, tol, shape):
    rng = np.random.default_rng(3)
    grid = (rng.normal(size=shape) + 1j * rng.normal(size=shape)).astype(dtype)
    # coordinates far outside one period: the sum is periodic in each
    ty, tx = rng.uniform(-3.0, 5.0, 40), rng.uniform(-7.0, 2.0, 40)
    out = _nufft.type2(grid, ty, tx)
    assert out.dtype == dtype and out.shape == (40,)
    assert _rel_rms(out, _direct_type2(grid, ty, tx)) < tol


@pytest.mark.parametrize("dtype,tol", [(np.complex128, TOL64), (np.complex64, TOL32)])
def test_type1_is_the_direct_sum(dtype, tol):
    rng = np.random.default_rng(4)
    v = (rng.normal(size=57) + 1j * rng.normal(size=57)).astype(dtype)
    ty, tx = rng.uniform(-0.5, 0.5, 57), rng.uniform(0.0, 3.0, 57)
    out = _nufft.type1(v, ty, tx, (10, 13))
    assert out.dtype == dtype and out.shape == (10, 13)
    assert _rel_rms(out, _direct_type1(v, ty, tx, (10, 13))) < tol


def test_type1_is_the_adjoint_of_type2():
    """<type2(g), v> = <g, type1(v)>: the same points, modes and sign convention."""
    rng = np.random.default_rng(5)
    g = rng.normal(size=(8, 12)) + 1j * rng.normal(size=(8, 12))
    v = rng.normal(size=30) + 1j * rng.normal(size=30)
    ty, tx = rng.random(30), rng.random(30)
    lhs = np.vdot(v, _nufft.type2(g, ty, tx))
    # type1 sums exp(+i...), so the adjoint of type2 is conj(type1(conj v))
    rhs = np.vdot(np.conj(_nufft.type1(np.conj(v), ty, tx, g.shape)), g)
    assert abs(lhs - rhs) <= TOL64 * abs(lhs)


@pytest.mark.parametrize("dtype", [np.complex128, np.complex64])
def test_plan_equals_the_one_call_transform(dtype):
    rng = np.random.default_rng(6)
    ty, tx = rng.random(25), rng.random(25)
    plan = _nufft.Type2Plan(ty, tx, (7, 5), dtype)
    for seed in (1, 2):
        g = np.random.default_rng(seed).normal(size=(7, 5)).astype(dtype)
        np.testing.assert_allclose(plan.execute(g), _nufft.type2(g, ty, tx), rtol=0,
                                   atol=10 * (TOL64 if dtype == np.complex128 else TOL32) * np.abs(g).sum())
    with pytest.raises(ValueError, match=r"grid of shape \(7, 6\), the plan's is \(7, 5\)"):
        plan.execute(np.zeros((7, 6), dtype))


def test_no_points_and_bad_dtypes():
    assert _nufft.type2(np.ones((3, 3), np.complex64), [], []).shape == (0,)
    assert not _nufft.type1(np.zeros(0, np.complex128), [], [], (4, 4)).any()
    assert _nufft.Type2Plan([], [], (3, 3), np.complex128).execute(np.ones((3, 3))).shape == (0,)
    with pytest.raises(TypeError, match="complex64 or complex128, got float64"):
        _nufft.type2(np.ones((3, 3)), [0.1], [0.2])


def test_centred_reduces_to_half_open_unit_interval():
    t = _nufft.centred([-1.5, -0.5, 0.0, 0.49, 0.5, 2.75])
    np.testing.assert_allclose(t, [-0.5, -0.5, 0.0, 0.49, -0.5, -0.25])
    assert np.all((t >= -0.5) & (t < 0.5))
