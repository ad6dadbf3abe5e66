"""The fast helpers of the slanted-edge code against numpy's own (brute-force) answers."""

import numpy as np
import pytest

from pushbroom.measure.edge import _detect, _numeric, _spline, _survey


@pytest.mark.parametrize("n", [1, 2, 3, 4, 1000, 1001, 14000])
def test_median_and_percentiles_equal_numpys(n):
    rng = np.random.default_rng(n)
    for a in (rng.normal(size=n), np.round(rng.normal(0, 0.7, n))):  # floats, and many equal values
        assert _numeric._median(a.copy()) == np.median(a)
        b = a.copy()
        assert _numeric._median(b, overwrite=True) == np.median(a)
        np.testing.assert_allclose(_numeric._percentiles(a, (2.0, 50.0, 98.0)), np.percentile(a, [2.0, 50.0, 98.0]),
                                   rtol=0, atol=1e-15)


@pytest.mark.parametrize("n", [1, 2, 7, 14000])
def test_order_sorts_and_keeps_ties_in_index_order(n):
    rng = np.random.default_rng(n)
    a = rng.normal(0.0, 50.0, n)
    np.testing.assert_array_equal(a[_numeric._order(a)], np.sort(a))
    t = np.round(rng.normal(0.0, 3.0, n))          # many exact ties
    np.testing.assert_array_equal(_numeric._order(t), np.argsort(t, kind="stable"))
    c = np.full(n, 0.25)                           # all equal: the identity
    np.testing.assert_array_equal(_numeric._order(c), np.argsort(c, kind="stable"))


def test_ldl_forward_in_place_equals_the_copy():
    rng = np.random.default_rng(3)
    n = 40
    u = rng.uniform(0, n - 3 - 1e-9, 40 * n)
    _, counts, factor = _spline._spline_fit(u, rng.normal(size=u.size), n, _spline._PENALTY)
    g = rng.normal(size=(n, 6))
    expect = _spline._ldl_forward(factor, g)
    work = g.copy()
    out = _spline._ldl_forward(factor, work, overwrite=True)
    assert out is work
    np.testing.assert_array_equal(out, expect)


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16, np.int8, np.int16, np.int32, np.float32, np.float64])
def test_detector_copy_equals_the_float_formula(dtype):
    rng = np.random.default_rng(5)
    if np.dtype(dtype).kind == "f":
        V = rng.normal(0.0, 1000.0, (300, 700)).astype(dtype)
        lo, hi = -400.0, 900.0
    else:
        info = np.iinfo(dtype)
        V = rng.integers(max(info.min, -10 ** 6), min(info.max, 10 ** 6), (300, 700), endpoint=True).astype(dtype)
        lo, hi = float(V.min()) * 0.5 + 3.0, float(V.max()) * 0.8
    expect = np.clip((V.astype(float) - lo) * (255.0 / (hi - lo)) + 0.5, 0, 255).astype(np.uint8)
    np.testing.assert_array_equal(_detect._to_uint8(V, lo, hi), expect)


def test_busy_tasks_from_the_running_count(tmp_path):
    # /proc/loadavg's 4th field counts the running tasks, the reader included
    f = tmp_path / "loadavg"
    f.write_text("1.93 1.53 1.26 4/132 535\n")
    assert _survey._busy_tasks(f) == 3
    f.write_text("0.10 0.20 0.30 1/99 7\n")
    assert _survey._busy_tasks(f) == 0
    import os

    assert _survey._busy_tasks(tmp_path / "missing") == os.getloadavg()[0]   # no such file: the load average
    assert _survey._workers(3, 100) == 3 and _survey._workers(None, 15) == 1          # asked for; fewer than 16 edges
