"""Fractional-delay filters: a band-limited series read between its samples (private).

`pushbroom.simulation._engine.folding.AliasFold.sample` reads the charge
from the zone fold's pass-2 buffers: each lattice line lies a fraction of a
sample away from a buffer column, and a short least-squares filter of a
band ``|f| <= band`` (cycles per sample) moves the series by that fraction
to within `INTERPOLATION_TOL`; a band whose filter would need more than
`INTERPOLATION_MAX_TAPS` taps takes the chirp-z from the spectrum instead.
"""

from __future__ import annotations

import functools

import numpy as np
import numpy.typing as npt

__all__ = ["INTERPOLATION_TOL", "INTERPOLATION_MAX_TAPS", "interpolation_weights", "interpolation_taps",
           "interpolate_columns"]

#: The interpolation filters of `AliasFold.sample`: the largest error of a filter on any component of
#: the band, relative to it (float32 rounds at 6e-8), and the longest filter tried; a wider band (a
#: cell reaching near the pixels' Nyquist frequency along B) takes the chirp-z from the spectrum.
INTERPOLATION_TOL = 1.5e-7
INTERPOLATION_MAX_TAPS = 24


@functools.lru_cache(maxsize=32)
def _filter_matrix(band: float, taps: int):
    """``(n, f, P)``: taps ``n = -(taps/2 - 1) .. taps/2``, design frequencies and the least-squares solver.

    The weights ``h`` of a delay ``t`` minimise ``sum_f |sum_n h_n exp(i 2 pi f
    n) - exp(i 2 pi f t)|^2`` over ``8 taps + 1`` frequencies spread over
    ``[-band, band]``: ``h = P exp(i 2 pi f t)`` with ``P`` the pseudo-inverse
    of ``A_fn = exp(i 2 pi f n)`` (by SVD; the normal equations would square
    its condition, which grows quickly with the taps).
    """
    n = np.arange(taps) - (taps // 2 - 1)
    f = np.linspace(-band, band, 8 * taps + 1)
    P = np.linalg.pinv(np.exp(2j * np.pi * np.outer(f, n)), rcond=1e-13)
    P.setflags(write=False)
    return n, f, P


def interpolation_weights(t: npt.ArrayLike, band: float, taps: int) -> npt.NDArray[np.float64]:
    """``(len(t), taps)`` float64: the filter that moves a series of band ``|f| <= band`` (cycles per
    sample) by ``t`` in ``[0, 1)`` samples: ``x(j + t) ~ sum_n h_n x(j + n)``."""
    n, f, P = _filter_matrix(float(band), int(taps))
    return (P @ np.exp(2j * np.pi * np.outer(f, np.asarray(t, np.float64)))).T.real


@functools.lru_cache(maxsize=32)
def interpolation_taps(band: float) -> int | None:
    """The fewest taps (even) whose filters hold `INTERPOLATION_TOL` over the band, or None."""
    if not 0.0 < band < 0.5:
        return None
    f = np.linspace(-band, band, 1601)
    t = np.linspace(0.0, 1.0, 33)
    for taps in range(8, INTERPOLATION_MAX_TAPS + 1, 2):
        n = _filter_matrix(float(band), taps)[0]
        h = interpolation_weights(t, band, taps)
        err = np.exp(2j * np.pi * np.outer(f, n)) @ h.T - np.exp(2j * np.pi * np.outer(f, t))
        if np.abs(err).max() <= INTERPOLATION_TOL:
            return taps
    return None


def interpolate_columns(buf: np.ndarray, first: np.ndarray, weights: np.ndarray,
                        block: int = 32) -> np.ndarray:
    """``G[l, :] = sum_t weights[l, t] buf[:, first[l] + t]``: ``(len(first), rows)`` of `buf`'s dtype.

    Blocks of `block` lines, each one real matrix product on the columns it reaches (copied
    transposed, so that the product runs on contiguous rows of real and imaginary parts).
    """
    nl, taps = weights.shape
    rdt = weights.dtype
    G = np.empty((nl, buf.shape[0]), buf.dtype)
    Gf = G.view(rdt)
    for l0 in range(0, nl, block):
        l1 = min(nl, l0 + block)
        c0 = int(first[l0:l1].min())
        c1 = int(first[l0:l1].max()) + taps
        Hb = np.zeros((l1 - l0, c1 - c0), rdt)
        cols = (first[l0:l1] - c0)[:, None] + np.arange(taps)[None, :]
        np.put_along_axis(Hb, cols, weights[l0:l1], axis=1)
        cb = np.ascontiguousarray(buf[:, c0:c1].T).view(rdt)          # (columns, 2 rows) real
        np.matmul(Hb, cb, out=Gf[l0:l1])
    return G
