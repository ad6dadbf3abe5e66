"""Non-uniform FFTs of the exact simulator (ducc0), one precision policy.

Every non-uniform transform of pushbroom goes through this module: the
charge of a rotated array (type 2, the spectrum at the lattice points), the
series at arbitrary points, and the restored image from folded frequencies
(type 1).  Coordinates are given in cycles of the period (``t`` in
``exp(i 2 pi k t)``), reduced to ``[-1/2, 1/2)`` here, and always in float64;
modes are centred (index ``j`` is mode ``j - n // 2`` along an axis of ``n``),
and the exponent's sign is ``+1``.

Precision follows the coefficients' dtype:

- complex128: double precision at ``eps = 1e-12`` (the 1e-10 target of
  float64 runs with margin);
- complex64: a single-precision grid with float64 coordinates at
  ``eps = 2e-6``: measured 2.5e-7 relative RMS at 4096^2 on an
  aperture-weighted spectrum of white noise, and at most 7.8e-7 on the
  small zero-mean charges of the test suite (a float32 run must stay within
  2e-6 of the float64 one; 3e-6 and 5e-6 saved 9% and 19% of the CPU but
  reached 1.2e-6 and 4.2e-6 there).  Coordinates in
  float32 would not do: their rounding multiplies the mode index (8e-5 at
  4096^2).

ducc0 replaced finufft here: at 4096^2, one type 2 from the half spectrum
onto ``N^2 / 14`` points took 2.3-2.7x an rfft2+irfft2 pair in single
precision (finufft in double at 1e-7, the precision it needed for float32
data: 4.5x).
"""

from __future__ import annotations

import numpy as np

from pushbroom.simulation._engine.fft import threads

__all__ = ["EPS", "type1", "type2", "type2_at", "mirrored_coords", "Type2Plan", "centred"]

#: Requested accuracy per coefficient dtype (see the module docstring).
EPS = {np.dtype(np.complex128): 1e-12, np.dtype(np.complex64): 2e-6}

#: Below this many modes plus points one thread is faster (thread start-up
#: dominates small transforms).
_ONE_THREAD = 1 << 18


def _threads(work: int) -> int:
    return 1 if work < _ONE_THREAD else threads(work)


def centred(t) -> np.ndarray:
    """``t`` reduced modulo one to ``[-1/2, 1/2)``, float64 (ducc0 is most accurate near zero)."""
    t = np.asarray(t, dtype=np.float64)
    return t - np.floor(t + 0.5)


def _coords(ty, tx) -> np.ndarray:
    ty = centred(ty).ravel()
    tx = centred(tx).ravel()
    c = np.empty((ty.size, 2), np.float64)
    c[:, 0] = ty
    c[:, 1] = tx
    return c


def _grid(modes, dtype=None) -> np.ndarray:
    cdt = np.dtype(dtype if dtype is not None else np.asarray(modes).dtype)
    if cdt not in EPS:
        raise TypeError(f"NUFFT coefficients must be complex64 or complex128, got {cdt}")
    return np.ascontiguousarray(modes, dtype=cdt)


def type2(modes, ty, tx) -> np.ndarray:
    """``sum_{j, l} modes[j, l] exp(i 2 pi ((j - ny//2) ty + (l - nx//2) tx))`` at every point.

    Parameters
    ----------
    modes : (ny, nx) ndarray of complex64 or complex128
        Centred modes; the dtype sets the precision.
    ty, tx : ndarray
        Point coordinates in cycles (any shape, same size).

    Returns
    -------
    (npoints,) ndarray, dtype of `modes`
    """
    return type2_at(modes, _coords(ty, tx))


def mirrored_coords(t0, t1) -> np.ndarray:
    """`type2_at`'s coordinates of the points ``(t0, t1)`` (cycles along the grid's first and second
    axes) followed by their negatives ``(-t0, -t1)``: ``(2 n, 2)``."""
    t0 = centred(t0).ravel()
    t1 = centred(t1).ravel()
    n = t0.size
    c = np.empty((2 * n, 2), np.float64)
    c[:n, 0] = t0
    c[:n, 1] = t1
    np.negative(t0, out=c[n:, 0])
    np.negative(t1, out=c[n:, 1])
    return c


def type2_at(modes, coord) -> np.ndarray:
    """`type2` at the points of a ready ``(n, 2)`` float64 array of coordinates in cycles (first the
    one along the grid's first axis), each within a cycle of zero (`centred`, or its negative)."""
    import ducc0

    g = _grid(modes)
    if coord.shape[0] == 0:
        return np.zeros(0, g.dtype)
    return ducc0.nufft.u2nu(grid=g, coord=coord, forward=False, epsilon=EPS[g.dtype], periodicity=1.0,
                            nthreads=_threads(g.size + coord.shape[0]))


class Type2Plan:
    """`type2` at fixed points for several grids of one shape.

    In double precision the points' set-up is done once (a ducc0 plan); a
    ducc0 plan takes the precision of its coordinates, so a single-precision
    grid (float64 coordinates) sets the points at each execution.
    """

    def __init__(self, ty, tx, shape, dtype):
        import ducc0

        self.cdt = np.dtype(dtype)
        if self.cdt not in EPS:
            raise TypeError(f"NUFFT coefficients must be complex64 or complex128, got {self.cdt}")
        self._coord = _coords(ty, tx)
        self.shape = tuple(int(s) for s in shape)
        self._plan = None
        if self._coord.shape[0] and self.cdt == np.complex128:
            self._plan = ducc0.nufft.plan(nu2u=False, coord=self._coord, grid_shape=self.shape,
                                          epsilon=EPS[self.cdt], periodicity=1.0,
                                          nthreads=_threads(int(np.prod(self.shape)) + self._coord.shape[0]))

    @property
    def ty(self) -> np.ndarray:
        """The points' first coordinates, centred (`centred`), a view of the plan's own array."""
        return self._coord[:, 0]

    @property
    def tx(self) -> np.ndarray:
        """The points' second coordinates, centred."""
        return self._coord[:, 1]

    def execute(self, modes) -> np.ndarray:
        g = _grid(modes, self.cdt)
        if g.shape != self.shape:
            raise ValueError(f"grid of shape {g.shape}, the plan's is {self.shape}")
        if self._plan is not None:
            return self._plan.u2nu(grid=g, forward=False)
        return type2_at(g, self._coord)


def type1(values, ty, tx, shape) -> np.ndarray:
    """``f[j, l] = sum_p values[p] exp(i 2 pi ((j - H//2) ty_p + (l - W//2) tx_p))`` on centred modes.

    Parameters
    ----------
    values : (npoints,) ndarray of complex64 or complex128
        The dtype sets the precision.
    ty, tx : ndarray
        Point coordinates in cycles.
    shape : (H, W)

    Returns
    -------
    (H, W) ndarray, dtype of `values`
    """
    import ducc0

    v = _grid(np.ravel(values))
    out = np.zeros(tuple(int(s) for s in shape), v.dtype)
    c = _coords(ty, tx)
    if c.shape[0] == 0:
        return out
    ducc0.nufft.nu2u(points=v, coord=c, forward=False, epsilon=EPS[v.dtype], periodicity=1.0, out=out,
                     nthreads=_threads(out.size + c.shape[0]))
    return out
