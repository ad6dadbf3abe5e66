"""Resampling kernels of `pushbroom.restore`: real-space values and 1-D transfers.

The kernels interpolate the samples in the lattice's own coordinates; their
2-D transfer in image-frame frequencies is ``K(w) = k(w.r1) k(w.r2)``
(docs/restore.md; the exact resampling's ``k`` is the open cell's rect of
eq. (13) in docs/theory.md).
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

#: Resampling methods: the exact band-limited sum and the cheaper kernels.
KERNELS: tuple[str, ...] = ("exact", "keys", "spline", "linear")

#: Parameter ``a`` of Keys' cubic convolution kernel (the value that makes it
#: third-order accurate, Keys 1981).
KEYS_A: float = -0.5

#: Below this frequency (cycles per sample) the transfer of Keys' kernel is
#: integrated rather than taken from its closed form (which loses ~1e-13 at
#: 0.01 cycles per sample and more below).
_KEYS_SMALL = 0.05
#: Gauss-Legendre nodes per unit interval for the transfer of Keys' kernel
#: (exact for the cubic pieces times cos up to ~20 cycles per sample).
_GL_NODES = 48


def _kernel_error(kernel: object) -> ValueError:
    """The error for a `kernel` that is not one of `KERNELS`, naming them."""
    return ValueError(f"kernel must be one of {', '.join(map(repr, KERNELS))}, got {kernel!r}")


def _keys(x):
    """Keys' cubic convolution kernel (``a = KEYS_A``), support [-2, 2]."""
    a = KEYS_A
    x = np.abs(x)
    x2, x3 = x * x, x * x * x
    return np.where(x <= 1.0, (a + 2) * x3 - (a + 3) * x2 + 1.0,
                    np.where(x < 2.0, a * x3 - 5 * a * x2 + 8 * a * x - 4 * a, 0.0))


def _keys_transfer(f):
    """Transfer of Keys' kernel: Park and Schowengerdt's closed form, quadrature near 0.

    ``3 (sinc^2 f - sinc 2f) / (pi f)^2 + 2a (3 sinc^2 2f - 2 sinc 2f - sinc 4f) / (pi f)^2``
    (Park and Schowengerdt 1983) cancels catastrophically for small ``f``;
    there (``|f| < _KEYS_SMALL``) ``2 int_0^2 k(x) cos(2 pi f x) dx`` is taken
    by Gauss-Legendre on [0, 1] and [1, 2] (exact for the cubic pieces).
    """
    f = np.asarray(f, dtype=float)
    small = np.abs(f) < _KEYS_SMALL
    fs = np.where(small, 1.0, f)
    pf = (math.pi * fs) ** 2
    s1, s2, s4 = np.sinc(fs), np.sinc(2 * fs), np.sinc(4 * fs)
    out = 3.0 * (s1 * s1 - s2) / pf + 2.0 * KEYS_A * (3.0 * s2 * s2 - 2.0 * s2 - s4) / pf
    if np.any(small):
        out = np.array(out, dtype=float)
        out[small] = _keys_quadrature(f[small])
    return out


def _keys_quadrature(f):
    """``2 int_0^2 k(x) cos(2 pi f x) dx`` by Gauss-Legendre on [0, 1] and [1, 2]."""
    t, wt = np.polynomial.legendre.leggauss(_GL_NODES)
    x = np.concatenate([0.5 * (t + 1.0), 1.5 + 0.5 * t])
    w = np.concatenate([0.5 * wt, 0.5 * wt])
    k = _keys(x) * w
    f = np.asarray(f, dtype=float)
    flat = f.reshape(-1)
    out = np.empty(flat.shape)
    step = 1 << 15
    for i in range(0, flat.size, step):
        out[i:i + step] = 2.0 * (np.cos(2.0 * math.pi * flat[i:i + step, None] * x) @ k)
    return out.reshape(f.shape)


#: The cubic spline's cardinal (interpolating) kernel is cut beyond this many
#: samples: it decays as (2 - sqrt 3)^|x|, below 2e-7 there.
_SPLINE_REACH = 12


def _bspline3(x):
    x = np.abs(np.asarray(x, float))
    return np.where(x < 1, 2 / 3 - x * x + x ** 3 / 2, np.where(x < 2, (2 - x) ** 3 / 6, 0.0))


def _kernel_value(kernel: str, x):
    """The interpolation kernel in real space, 1-D (1 at 0, 0 at the other integers)."""
    x = np.asarray(x, float)
    if kernel == "linear":
        return np.maximum(0.0, 1.0 - np.abs(x))
    if kernel == "keys":
        return _keys(x)
    if kernel == "spline":     # cardinal cubic spline: sum_k sqrt(3) (sqrt(3) - 2)^|k| beta3(x - k)
        z = math.sqrt(3.0) - 2.0
        ks = np.arange(-_SPLINE_REACH - 2, _SPLINE_REACH + 3)
        return np.sum(math.sqrt(3.0) * z ** np.abs(ks) * _bspline3(x[..., None] - ks), axis=-1)
    raise ValueError(f"no real-space kernel for {kernel!r}")


def kernel_transfer(kernel: str, f: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """Transfer of a resampling kernel at `f` cycles per sample (1-D, real, 1 at 0).

    Parameters
    ----------
    kernel : {"exact", "keys", "spline", "linear"}
        Resampling method (one of `KERNELS`).
    f : array_like
        Frequency in cycles per sample (along one lattice coordinate).

    Returns
    -------
    ndarray of float
        ``"exact"``: 1 for ``|f| < 1/2``, else 0 (the open cell of eq. (13));
        ``"linear"``: ``sinc(f)^2``; ``"spline"`` (cubic B-spline
        interpolation): ``sinc(f)^4 / ((2 + cos 2 pi f) / 3)``; ``"keys"``:
        the Fourier transform of Keys' cubic convolution kernel (``a = -1/2``):
        Park and Schowengerdt's closed form, and below 0.05 cycles per sample
        (where it cancels) Gauss-Legendre quadrature of its two cubic pieces.

    Raises
    ------
    ValueError
        If `kernel` is not one of `KERNELS`.

    Notes
    -----
    The 2-D transfer in image-frame frequencies is
    ``K(w) = k(w.r1) k(w.r2)``: the kernels are separable in lattice
    coordinates.

    Examples
    --------
    >>> [round(float(kernel_transfer(k, 0.0)), 12) for k in KERNELS]
    [1.0, 1.0, 1.0, 1.0]
    >>> round(float(kernel_transfer("linear", 0.5)), 6)   # sinc(1/2)^2
    0.405285
    """
    f = np.asarray(f, dtype=float)
    if kernel == "exact":
        return (np.abs(f) < 0.5).astype(float)
    if kernel == "linear":
        return np.sinc(f) ** 2
    if kernel == "spline":
        return np.sinc(f) ** 4 * 3.0 / (2.0 + np.cos(2.0 * math.pi * f))
    if kernel == "keys":
        return _keys_transfer(f)
    raise _kernel_error(kernel)

