"""Ground-segment restoration: from lattice samples to a product image with a known MTF and noise.

A real sensor delivers samples on its oblique lattice (docs/theory.md sec. 1,
eq. (1)); users receive a *product*: an image on a regular grid, resampled,
deconvolved towards a target MTF and often denoised. `restore` runs that
chain and predicts what the product's MTF and noise are:

1. **Resampling** onto a square grid of spacing ``X`` (`spacing`), either
   exactly (the band-limited recovery filter of eq. (13), the finite sum of
   `pushbroom.reconstruct`) or with a cheaper interpolation kernel in the
   lattice's own coordinates (``"keys"``: Keys' cubic convolution,
   ``a = -1/2``; ``"spline"``: cubic B-spline interpolation; ``"linear"``).
   The interpolant through the samples has the pre-sampling transfer
   ``H(w) K(w)``, ``H`` of eqs. (18)-(19) (`theory.transfer`, guard off) and
   ``K(w) = k(w.r1) k(w.r2)`` the kernel's transfer in lattice coordinates
   (the open cell's rect for the exact resampling; `kernel_transfer`).
2. **Deconvolution** to a target MTF ``T`` (a Gaussian, e.g. the one with a
   given value at the product's Nyquist frequency) by the Wiener filter::

       D(w) = T(w) S*(w) / (|S(w)|^2 + N(w) / P(w)),   S = H K,

   inside the samples' open cell (eq. (13)) and 0 outside it (where a
   kernel's interpolant holds only replicas of the cell's content), with the
   noise spectrum ``N = sigma^2 A |K|^2`` of white noise of standard
   deviation ``sigma`` per sample (cell area ``A``, from the noise model of
   `pushbroom.radiometry`) and a power-law scene spectrum
   ``P(w) = P_ref (|w| / w_ref)^(-beta)`` (``beta = 2`` for natural scenes,
   ``w_ref = 1/(2X)``), so that ``D(0) = 1``: a flat field stays flat. The
   ``S*`` also undoes the half-smear shift of docs/theory.md sec. 2: a
   product pixel at ``x`` sees the scene centred at ``x``.
3. **Denoising** (optional): scikit-image's wavelet shrinkage
   (``skimage.restoration.denoise_wavelet``, BayesShrink, soft thresholds),
   with the predicted product noise as its sigma. It is not linear, so the
   predicted MTF and noise gain below describe steps 1-2 only.

The prediction (`Product.mtf`): the product is the samples, on the grid, of
a field with transfer ``H(w) K(w) D_X(w)``, ``D_X`` the filter's periodic
response on the grid (``D`` at ``w`` folded into the grid's Nyquist square);
a slanted edge measures it along its normal (docs/theory.md sec. 7). Its
noise (`Product.noise_gain`): the white sample noise becomes a product noise
of standard deviation ``gain sigma`` with::

    gain^2 = A integral |K(w)|^2 |D_X(w)|^2 dw   (over the whole plane).

On a grid commensurate with the lattice (reciprocal vectors ``g`` common to
both, e.g. ``X = c``, or SPOT 5's quincunx on a grid of half the pitch) a
kernel's replica at ``w + g`` lands on ``w`` itself, with the phase
``exp(2 pi i g.d)`` (``d``: grid origin minus a sample): the edge measures
``H K_c D_X`` with ``K_c(w) = sum_g K(w + g) exp(2 pi i g.d)``, and the
replicas' noise adds coherently (`_Chain.coincident_kernel`; nothing changes
for the exact resampling, whose rect has no replica in the cell).

Staggered focal planes (several arrays, each a lattice with the same ``r1,
r2``, offset by rational fractions of a cell, e.g. SPOT 5's quincunx) are
accepted as a leading axis of `charge` and `positions`: their union is
itself a lattice, of a smaller cell, which both resampling methods use.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from pushbroom import theory
from pushbroom._shared.checks import non_negative, positive
from pushbroom.sensor import Sensor
from pushbroom.sensor._arrays import _reduce

__all__ = [
    "KERNELS",
    "Target",
    "target_gaussian",
    "target_nyquist",
    "kernel_transfer",
    "noise_sigma",
    "charge_from_dn",
    "union_lattice",
    "default_spacing",
    "Product",
    "restore",
    "verify",
    "RestoreReport",
    "EdgeCheck",
    "NoiseCheck",
]

#: Resampling methods: the exact band-limited sum and the cheaper kernels.
KERNELS = ("exact", "keys", "spline", "linear")

#: Parameter ``a`` of Keys' cubic convolution kernel (the value that makes it
#: third-order accurate, Keys 1981).
KEYS_A = -0.5

#: Largest denominator of the offsets between staggered arrays, in cell
#: fractions, that `union_lattice` looks for.
_MAX_DENOMINATOR = 64
#: Tolerance on positions lying on a lattice, relative to the cell size.
_LATTICE_TOL = 1e-6
#: Midpoint grid (per axis) of the noise-gain integral over the cell
#: (exact resampling): the rule's error falls as 1/_GAIN_GRID^2 for a
#: smooth filter (measured: 1e-6 relative against twice the grid).
_GAIN_GRID = 512
#: The kernels' |K|^2 is integrated up to this many cycles per sample (the
#: part beyond is below 1e-5 of the total for linear interpolation, the
#: slowest to decay, sinc^4), on _GAIN_PER_UNIT points per cycle.
_KERNEL_REACH = 4.0
_GAIN_PER_UNIT = 64
#: Rows of the gain grid evaluated at once (bounds the memory of Keys' quadrature).
_GAIN_ROWS = 16
#: Below this frequency (cycles per sample) the transfer of Keys' kernel is
#: integrated rather than taken from its closed form (which loses ~1e-13 at
#: 0.01 cycles per sample and more below).
_KEYS_SMALL = 0.05
#: Gauss-Legendre nodes per unit interval for the transfer of Keys' kernel
#: (exact for the cubic pieces times cos up to ~20 cycles per sample).
_GL_NODES = 48
#: Smallest scene power relative to the noise power (a flat field gives no
#: scene power; the filter then keeps only the mean).
_MIN_SCENE_RATIO = 1e-12


# ---------------------------------------------------------------------------- targets
@dataclass(frozen=True)
class Target:
    """A Gaussian target MTF ``exp(-2 pi^2 sigma^2 |w|^2)`` of the product.

    Attributes
    ----------
    sigma : float
        Standard deviation of the Gaussian PSF, length units.
    """

    sigma: float

    def transfer(self, wx, wy):
        """The target MTF at image-frame frequencies (cycles per length unit)."""
        wx = np.asarray(wx, dtype=float)
        wy = np.asarray(wy, dtype=float)
        return np.exp(-2.0 * math.pi ** 2 * self.sigma ** 2 * (wx * wx + wy * wy))

    def to_dict(self) -> dict:
        return {"kind": "gaussian", "sigma": self.sigma}


def target_gaussian(sigma) -> Target:
    """The Gaussian target of PSF standard deviation `sigma` (length units, >= 0).

    Examples
    --------
    >>> float(target_gaussian(0.0).transfer(0.3, 0.1))
    1.0
    """
    return Target(non_negative("sigma", sigma))


def target_nyquist(value, spacing) -> Target:
    """The Gaussian target whose MTF is `value` at the Nyquist frequency ``1/(2 spacing)``.

    Parameters
    ----------
    value : float
        MTF at Nyquist, in (0, 1).
    spacing : float
        Product pixel size ``X``, length units.

    Returns
    -------
    Target
        ``sigma = X sqrt(-2 ln value) / pi``.

    Raises
    ------
    ValueError
        If `value` is not in (0, 1) or `spacing` is not positive.

    Examples
    --------
    >>> t = target_nyquist(0.2, 0.7)
    >>> round(float(t.transfer(1 / 1.4, 0.0)), 12)
    0.2
    """
    v = positive("value", value)
    if not v < 1.0:
        raise ValueError(f"value must be in (0, 1) (the target MTF at Nyquist), got {value!r}")
    x = positive("spacing", spacing)
    return Target(x * math.sqrt(-2.0 * math.log(v)) / math.pi)


# ---------------------------------------------------------------------------- kernels
def _keys(x):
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


def kernel_transfer(kernel: str, f):
    """Transfer of a resampling kernel at `f` cycles per sample (1-D, real, 1 at 0).

    Parameters
    ----------
    kernel : {"exact", "keys", "spline", "linear"}
    f : array_like
        Frequency in cycles per sample (along one lattice coordinate).

    Returns
    -------
    ndarray of float
        ``"exact"``: 1 for ``|f| < 1/2``, else 0 (the open cell of eq. (13));
        ``"linear"``: ``sinc(f)^2``; ``"spline"`` (cubic B-spline
        interpolation): ``sinc(f)^4 / ((2 + cos 2 pi f) / 3)``; ``"keys"``:
        the Fourier transform of Keys' cubic convolution kernel (``a = -1/2``),
        by Gauss-Legendre quadrature of its two cubic pieces.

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
    raise ValueError(f"kernel must be one of {', '.join(map(repr, KERNELS))}, got {kernel!r}")


# ---------------------------------------------------------------------------- noise
def noise_sigma(mean_signal, radiometry, *, tdi_stages: int = 1, integration_time: float = 0.0) -> float:
    """Temporal noise of one sample, in charge units, from the radiometric model.

    Parameters
    ----------
    mean_signal : float
        Charge (input radiance units) at which the noise is evaluated, e.g.
        the scene's mean.
    radiometry : pushbroom.radiometry.Radiometry
    tdi_stages : int, default 1
    integration_time : float, default 0
        Seconds per stage (for the dark current).

    Returns
    -------
    float
        ``sqrt(var_DN) G / (K N)``: the standard deviation of
        `pushbroom.radiometry.noise_variance` (shot, dark, read and
        quantisation noise, DN) converted back to charge units.

    Examples
    --------
    >>> from pushbroom.radiometry import Radiometry
    >>> r = Radiometry(electrons_per_unit=100.0, read_noise=10.0, adc_gain=4.0)
    >>> round(noise_sigma(50.0, r), 6)     # sqrt(5100 / 16 + 1/12) * 4 / 100
    0.714236
    """
    from pushbroom.sensor.radiometry import Radiometry, noise_variance

    if not isinstance(radiometry, Radiometry):
        raise ValueError(f"radiometry must be a Radiometry, got {type(radiometry).__name__}")
    q = non_negative("mean_signal", mean_signal)
    var = float(noise_variance(q, radiometry, tdi_stages=tdi_stages, integration_time=integration_time, unit="dn"))
    return math.sqrt(var) * radiometry.adc_gain / (radiometry.electrons_per_unit * tdi_stages)


def charge_from_dn(dn, radiometry, *, tdi_stages: int = 1, integration_time: float = 0.0) -> np.ndarray:
    """Digital numbers back to charge units: ``((DN - offset) G - i_d t N) / (K N)``.

    The inverse of the mean path of `pushbroom.radiometry.apply` (PRNU and
    DSNU, fixed per detector, are not removed: their maps are not in the DN).

    Examples
    --------
    >>> from pushbroom.radiometry import Radiometry
    >>> r = Radiometry(electrons_per_unit=10.0, adc_gain=2.0, offset=5.0)
    >>> charge_from_dn(np.array([30.0]), r).tolist()
    [5.0]
    """
    from pushbroom.sensor.radiometry import Radiometry

    if not isinstance(radiometry, Radiometry):
        raise ValueError(f"radiometry must be a Radiometry, got {type(radiometry).__name__}")
    e = (np.asarray(dn, dtype=float) - radiometry.offset) * radiometry.adc_gain
    e = e - radiometry.dark_current * float(integration_time) * tdi_stages
    return e / (radiometry.electrons_per_unit * tdi_stages)


# ---------------------------------------------------------------------------- the lattice
@dataclass(frozen=True)
class UnionLattice:
    """The lattice holding every sample of one or more arrays (`union_lattice`).

    Attributes
    ----------
    origin : (2,) ndarray
        A lattice point (the first sample of the first array), length units.
    vectors : (2, 2) ndarray
        Rows ``r1', r2'``: a reduced basis, length units.
    block : (rows, cols) ndarray of float64
        The samples at ``origin + (start[0] + j) r1' + (start[1] + i) r2'``
        (row ``i``, column ``j``), zero where there is none.
    filled : (rows, cols) ndarray of bool
        Where `block` holds a sample.
    start : (2,) ndarray of int
        Lattice coordinates of ``block[0, 0]``.
    arrays : int
        Number of arrays merged.
    """

    origin: np.ndarray
    vectors: np.ndarray
    block: np.ndarray
    filled: np.ndarray
    start: np.ndarray
    arrays: int

    @property
    def cell_area(self) -> float:
        r1, r2 = self.vectors
        return float(abs(r1[0] * r2[1] - r1[1] * r2[0]))

    @property
    def reciprocal_vectors(self) -> np.ndarray:
        """Rows ``w1', w2'`` with ``w_l . r_k = delta_lk`` (eq. (11))."""
        return np.linalg.inv(np.asarray(self.vectors).T)

    def positions(self) -> np.ndarray:
        """``(rows, cols, 2)`` positions of the block's entries."""
        r1, r2 = self.vectors
        i = np.arange(self.block.shape[0])[:, None, None] + self.start[1]
        j = np.arange(self.block.shape[1])[None, :, None] + self.start[0]
        return self.origin + j * r1 + i * r2


def _integer_basis(gens):
    """A basis of the integer lattice spanned by integer 2-vectors `gens` (Euclid on the first coordinate)."""
    b1 = None
    rest = []
    for v in gens:
        v = (int(v[0]), int(v[1]))
        if b1 is None:
            b1 = v
            continue
        a, b = b1, v
        while b[0] != 0:
            k = a[0] // b[0]
            a, b = b, (a[0] - k * b[0], a[1] - k * b[1])
        b1 = a
        rest.append(b)
    g = 0
    for v in rest:
        g = math.gcd(g, v[1])
    return np.array(b1, float), np.array((0, g), float)


def _split(charge, positions):
    """`charge` and `positions` as ``(arrays, lines, detectors[, bands])`` and ``(arrays, lines, detectors, 2)``."""
    pos = np.asarray(positions, dtype=float)
    q = np.asarray(charge)
    if q.dtype.kind not in "biuf":
        raise ValueError(f"charge must be real numbers, got dtype {q.dtype}")
    q = q.astype(np.float64)
    if pos.ndim not in (3, 4) or pos.shape[-1] != 2:
        raise ValueError(f"positions must be ([arrays,] lines, detectors, 2), got shape {pos.shape}")
    if pos.ndim == 3:
        pos = pos[None]
        q = q[None]
    if q.shape[:3] != pos.shape[:3] or q.ndim not in (3, 4):
        raise ValueError(
            f"charge must be ([arrays,] lines, detectors[, bands]) matching positions ([arrays,] lines, detectors, 2), "
            f"got charge shape {np.shape(charge)} and positions shape {np.shape(positions)}"
        )
    if pos.shape[1] < 2 or pos.shape[2] < 2:
        raise ValueError(f"positions must hold at least 2 x 2 samples per array, got shape {pos.shape}")
    if not np.all(np.isfinite(pos)):
        raise ValueError("positions must be finite, got NaN/Inf")
    if np.isinf(q).any():
        raise ValueError("charge must be finite where it has data, got Inf (NaN marks nodata samples)")
    if q.ndim == 3:
        q = q[..., None]
    return q, pos


def _fill_nodata(q):
    """`q` ``(arrays, lines, detectors, bands)`` with its NaN samples (nodata) set to the nearest valid sample
    of the same array (index space), and the ``(arrays, lines, detectors)`` nodata mask; (q, None) if none."""
    bad = np.isnan(q).any(axis=-1)
    if not bad.any():
        return q, None
    if bad.all():
        raise ValueError("charge is nodata (NaN) everywhere: nothing to restore")
    from scipy.ndimage import distance_transform_edt

    q = q.copy()
    for k in range(q.shape[0]):
        if bad[k].all():
            q[k] = np.nanmean(q[~bad], axis=0)
        elif bad[k].any():
            _, (iy, ix) = distance_transform_edt(bad[k], return_distances=True, return_indices=True)
            q[k][bad[k]] = q[k][iy[bad[k]], ix[bad[k]]]
    return q, bad


#: Product pixels within this many product pixels of a kernel's support (keys, spline: 2; linear: 1) around a
#: nodata sample are nodata; the exact kernel and the deconvolution use the recovery filter's footprint.
_NODATA_REACH = {"keys": 2, "spline": 2, "linear": 1}


def _product_mask(bad, pos, sensor, kernel, target, xs, ys, X, vectors):
    """The product pixels a nodata sample reaches (`pushbroom.nodata`'s footprint rule, on the product grid)."""
    from scipy.ndimage import binary_dilation

    from pushbroom.io.nodata import Footprint, recovery_footprint

    rows, cols = len(ys), len(xs)
    hit = np.zeros((rows, cols), bool)
    p = pos[bad]
    c = np.rint((p[:, 0] - xs[0]) / X).astype(np.int64)
    r = np.rint((p[:, 1] - ys[0]) / X).astype(np.int64)
    cell = max(float(np.hypot(*v)) for v in vectors) / X   # a sample stands for its cell
    reach = int(math.ceil(cell)) + _NODATA_REACH.get(kernel, 2)
    inside = (r >= -reach) & (r < rows + reach) & (c >= -reach) & (c < cols + reach)
    hit[np.clip(r[inside], 0, rows - 1), np.clip(c[inside], 0, cols - 1)] = True
    yy, xx = np.mgrid[-reach:reach + 1, -reach:reach + 1]
    grown = binary_dilation(hit, structure=(xx ** 2 + yy ** 2) <= reach ** 2)
    if kernel == "exact" or target is not None:
        grown = recovery_footprint(sensor, X).spread(grown, "reflect") if len(sensor.arrays) == 1 else \
            Footprint(np.ones((1, 1), bool)).spread(grown, "reflect")
    return grown


def union_lattice(charge, positions, *, band: int = 0) -> UnionLattice:
    """The lattice of all samples of one or more arrays, with the samples on a block of it.

    Parameters
    ----------
    charge : ([arrays,] lines, detectors[, bands]) array_like
    positions : ([arrays,] lines, detectors, 2) array_like
        Each array's positions must be a lattice ``r0_k + m r1 + n r2`` with
        the same ``r1, r2`` for every array.
    band : int, default 0
        The band whose samples fill the block.

    Returns
    -------
    UnionLattice

    Raises
    ------
    ValueError
        If the shapes disagree, an array is not a lattice, the arrays have
        different lattice vectors, their offsets are not fractions of a cell
        with a denominator up to 64, or two arrays share lattice points.

    Notes
    -----
    With the offsets ``d_k`` (lattice coordinates) rational, the union is the
    lattice generated by ``r1, r2`` and the ``d_k``; it holds every sample
    exactly when its cell is ``1/K`` of the original one (``K`` arrays).

    Examples
    --------
    >>> pos = np.stack(np.meshgrid(np.arange(3.0), np.arange(2.0)), -1)   # 2 lines x 3 detectors
    >>> two = np.stack([pos, pos + 0.5])                                   # a quincunx
    >>> u = union_lattice(np.ones((2, 2, 3)), two)
    >>> u.cell_area, u.arrays
    (0.5, 2)
    """
    from pushbroom.simulation.simulator import _infer_lattice

    q, pos = _split(charge, positions)
    K = pos.shape[0]
    lats = [_infer_lattice(p) for p in pos]
    r0, r1, r2 = lats[0]
    size = max(float(np.hypot(*r1)), float(np.hypot(*r2)))
    for k, (_, s1, s2) in enumerate(lats[1:], start=1):
        if max(np.abs(s1 - r1).max(), np.abs(s2 - r2).max()) > _LATTICE_TOL * size:
            raise ValueError(
                f"positions: array {k} has lattice vectors {s1.tolist()}, {s2.tolist()}, array 0 has "
                f"{r1.tolist()}, {r2.tolist()}; staggered arrays must share r1 and r2"
            )
    R = np.column_stack([r1, r2])
    Rinv = np.linalg.inv(R)
    if K == 1:
        B = np.eye(2)
    else:
        d = np.array([Rinv @ (lat[0] - r0) for lat in lats])
        den = None
        for D in range(1, _MAX_DENOMINATOR + 1):
            if np.abs(d * D - np.rint(d * D)).max() < 1e-6:
                den = D
                break
        if den is None:
            raise ValueError(
                f"positions: the arrays' offsets {d.round(6).tolist()} (lattice units) are not fractions with a "
                f"denominator up to {_MAX_DENOMINATOR}: their union is not a lattice"
            )
        gens = [(den, 0), (0, den)] + [tuple(np.rint(x * den).astype(int)) for x in d[1:]]
        a, b = _integer_basis(gens)
        if abs(a[0] * b[1] - a[1] * b[0]) * K != den * den:
            raise ValueError("positions: two of the arrays share lattice points (their offsets are not distinct "
                             "fractions of a cell)")
        B = np.column_stack([a, b]) / den
    # a reduced basis in image coordinates
    v1, v2 = _reduce(R @ B[:, 0], R @ B[:, 1])
    if v1[0] * v2[1] - v1[1] * v2[0] < 0:
        v2 = -v2
    Ru = np.column_stack([v1, v2])
    coords = np.linalg.solve(Ru, (pos.reshape(-1, 2) - r0).T).T
    ic = np.rint(coords)
    if np.abs(coords - ic).max() > 1e-6:
        raise ValueError("positions: the samples do not lie on one lattice")
    ic = ic.astype(np.int64)
    lo = ic.min(0)
    shape = tuple(int(x) for x in (ic.max(0) - lo + 1)[::-1])
    if shape[0] * shape[1] > 64 * ic.shape[0] + 1024:
        raise ValueError(f"positions: the union lattice's block of {shape} points is too sparse for the samples")
    block = np.zeros(shape)
    filled = np.zeros(shape, bool)
    rows, cols = ic[:, 1] - lo[1], ic[:, 0] - lo[0]
    if np.any(filled[rows, cols]) or np.unique(rows * shape[1] + cols).size != rows.size:
        raise ValueError("positions: two samples share a lattice point")
    b = int(band)
    if not 0 <= b < q.shape[-1]:
        raise ValueError(f"band must be in 0..{q.shape[-1] - 1}, got {band!r}")
    block[rows, cols] = q[..., b].reshape(-1)
    filled[rows, cols] = True
    return UnionLattice(origin=np.array(r0, float), vectors=np.array([v1, v2]), block=block, filled=filled,
                        start=lo, arrays=K)


def default_spacing(vectors) -> float:
    """Coarsest product spacing whose Nyquist square holds the open cell of the lattice `vectors`.

    Parameters
    ----------
    vectors : (2, 2) array_like
        Rows ``r1, r2`` (length units), e.g. ``Sensor.lattice_vectors`` or
        `UnionLattice.vectors`.

    Returns
    -------
    float
        ``0.5 / max |w_x|, |w_y|`` over the cell's corners
        ``(+-w1 +- w2) / 2``: no frequency the samples hold aliases on the
        product grid (as `pushbroom.simulator.max_pixel_size`).

    Examples
    --------
    >>> default_spacing([[0.7, 0.0], [0.0, 0.7]])
    0.7
    """
    W = np.linalg.inv(np.asarray(vectors, float).T)
    corners = 0.5 * np.array([W[0] + W[1], W[0] - W[1]])
    return float(0.5 / np.abs(corners).max())


# ---------------------------------------------------------------------------- the filter
@dataclass(frozen=True)
class _Chain:
    """The linear chain: sensor, resampling kernel, grid, Wiener filter."""

    sensor: Sensor
    vectors: np.ndarray          # rows r1', r2' of the union lattice
    kernel: str
    spacing: float
    target: object | None
    noise: float
    scene_power: float
    scene_exponent: float
    #: grid origin minus a lattice point (length units): the phase of the
    #: replicas that the grid folds onto their own frequency (`coincident`)
    offset: tuple | None = None

    @property
    def cell_area(self) -> float:
        r1, r2 = self.vectors
        return float(abs(r1[0] * r2[1] - r1[1] * r2[0]))

    def kernel_response(self, wx, wy):
        r1, r2 = self.vectors
        return (kernel_transfer(self.kernel, wx * r1[0] + wy * r1[1])
                * kernel_transfer(self.kernel, wx * r2[0] + wy * r2[1]))

    def system(self, wx, wy):
        """``S = H K``: the interpolant's transfer (complex)."""
        return theory.transfer(self.sensor, wx, wy, guard=False) * self.kernel_response(wx, wy)

    def fold(self, wx, wy):
        """`w` folded into the product grid's Nyquist square."""
        X = self.spacing
        return wx - np.floor(wx * X + 0.5) / X, wy - np.floor(wy * X + 0.5) / X

    def regulariser(self, wx, wy):
        """``N / P`` of the Wiener filter (0 at w = 0)."""
        r = np.hypot(wx, wy) * (2.0 * self.spacing)           # |w| / w_ref, w_ref = 1/(2X)
        kr = self.kernel_response(wx, wy)
        npow = self.noise ** 2 * self.cell_area * kr * kr
        with np.errstate(divide="ignore", invalid="ignore"):
            reg = npow * r ** self.scene_exponent / self.scene_power
        return np.where(r == 0, 0.0, reg)

    def filter(self, wx, wy):
        """``D(w)`` for `w` in the product's Nyquist square (1 without a target)."""
        wx = np.asarray(wx, float)
        wy = np.asarray(wy, float)
        if self.target is None:
            return np.ones(np.broadcast(wx, wy).shape, complex)
        s = self.system(wx, wy)
        den = np.abs(s) ** 2 + self.regulariser(wx, wy)
        t = self.target.transfer(wx, wy)
        with np.errstate(divide="ignore", invalid="ignore"):
            d = t * np.conj(s) / den
        # outside the samples' cell a kernel's interpolant holds only replicas
        # of the cell's content (imaging errors), which the filter removes
        return np.where((den > 0) & self.in_cell(wx, wy), d, 0.0)

    def in_cell(self, wx, wy):
        """The open cell ``|w.r1'|, |w.r2'| < 1/2`` of the samples' lattice."""
        r1, r2 = self.vectors
        return (np.abs(wx * r1[0] + wy * r1[1]) < 0.5) & (np.abs(wx * r2[0] + wy * r2[1]) < 0.5)

    def coincident(self):
        """Reciprocal vectors ``g != 0`` of the samples' lattice that are also the grid's, with their phases.

        When the grid is commensurate with the lattice (e.g. SPOT 5's quincunx
        on a grid of half the pitch, or ``X = c``), the kernel's replica of a
        scene frequency ``w`` at ``w + g`` lands, on the grid, on ``w`` itself:
        it adds to the direct term with the phase ``exp(2 pi i g.offset)``
        instead of aliasing elsewhere. Only ``|g.r'| <= _KERNEL_REACH`` (the
        kernels' reach; the exact kernel's rect has no replica in the cell).
        """
        if self.kernel == "exact" or self.offset is None:
            return ()
        W = np.linalg.inv(np.asarray(self.vectors, float).T)      # rows w1', w2'
        X = self.spacing
        n = int(math.ceil(_KERNEL_REACH)) + 1
        out = []
        for a in range(-n, n + 1):
            for b in range(-n, n + 1):
                if a == 0 and b == 0:
                    continue
                g = a * W[0] + b * W[1]
                if np.abs(g * X - np.rint(g * X)).max() < 1e-9:
                    out.append((g, complex(np.exp(2j * math.pi * float(g @ np.asarray(self.offset, float))))))
        return tuple(out)

    def transfer(self, wx, wy):
        """The product's transfer at image-frame frequencies, as the grid samples see it.

        ``H(w) D_X(w) [K(w) + sum_g K(w + g) exp(2 pi i g.offset)]``, the sum
        over `coincident` replicas (none for the exact resampling or a grid
        that is not commensurate with the lattice: then ``H K D_X``).
        """
        wx = np.asarray(wx, float)
        wy = np.asarray(wy, float)
        fx, fy = self.fold(wx, wy)
        h = theory.transfer(self.sensor, wx, wy, guard=False)
        return h * self.coincident_kernel(wx, wy) * self.filter(fx, fy)

    def coincident_kernel(self, wx, wy):
        """``K_c(w) = sum_c K(w + c) exp(2 pi i c.offset)`` over ``c`` in ``C`` (0 and `coincident`).

        By Poisson summation a finite sum in real space (the kernels have
        compact support; the cubic spline's cardinal kernel decays as
        ``0.268^|x|`` and is cut at _SPLINE_REACH samples):
        ``K_c(w) = sum_z kappa(z + d) exp(-2 pi i w.(z + d)) / (A vol(C))``
        over ``z`` in the dual lattice of ``C``, ``d`` the offset and
        ``kappa(x) = k(x.w1') k(x.w2')`` the kernel in lattice coordinates
        (1 at the sample, 0 at the others). Without coincident replicas, ``K``.
        """
        wx = np.asarray(wx, float)
        wy = np.asarray(wy, float)
        co = self.coincident()
        if not co:
            return self.kernel_response(wx, wy).astype(complex)
        Wr = np.linalg.inv(np.asarray(self.vectors, float).T)      # rows w1', w2'
        Bc = np.column_stack(_integer_basis(
            [tuple(int(v) for v in np.rint(np.linalg.solve(Wr.T, g))) for g, _ in co]))
        Cb = Wr.T @ Bc                                              # columns: a basis of C (frequencies)
        vol = abs(float(np.linalg.det(Cb)))
        Z = np.linalg.inv(Cb).T                                     # columns: the dual basis
        reach = {"linear": 1.0, "keys": 2.0, "spline": float(_SPLINE_REACH)}[self.kernel]
        d = np.asarray(self.offset, float)
        R = np.asarray(self.vectors, float)
        # lattice coordinates of z + d: a = (z + d).w1', b = (z + d).w2'; bound i, j by the support box
        corners = np.array([[sa * reach, sb * reach] for sa in (-1, 1) for sb in (-1, 1)]) @ R   # positions
        ij = np.linalg.solve(Z, (corners - d).T).T
        lo, hi = np.floor(ij.min(0)) - 1, np.ceil(ij.max(0)) + 1
        out = np.zeros(np.broadcast(wx, wy).shape, complex)
        for i in range(int(lo[0]), int(hi[0]) + 1):
            for j in range(int(lo[1]), int(hi[1]) + 1):
                x = Z[:, 0] * i + Z[:, 1] * j + d
                a, b = float(x @ Wr[0]), float(x @ Wr[1])
                if abs(a) >= reach or abs(b) >= reach:
                    continue
                kap = float(_kernel_value(self.kernel, a) * _kernel_value(self.kernel, b))
                if kap != 0.0:
                    out = out + kap * np.exp(-2j * math.pi * (wx * x[0] + wy * x[1]))
        return out / (self.cell_area * vol)

    def noise_gain(self) -> float:
        """``sqrt(A int |K|^2 |D_X|^2 dw)``, integrated in lattice coordinates ``u = (w.r1, w.r2)``.

        ``dw = du / A``, so the gain^2 is ``int k(u1)^2 k(u2)^2 |D_X(w(u))|^2 du``
        over ``|u| < 1/2`` (exact) or ``|u| <= _KERNEL_REACH`` (kernels), by
        the midpoint rule.
        """
        if self.coincident() and self.target is not None:
            return self._noise_gain_coincident()
        reach = 0.5 if self.kernel == "exact" else _KERNEL_REACH
        n = _GAIN_GRID if self.kernel == "exact" else int(2 * reach * _GAIN_PER_UNIT)
        u = ((np.arange(n) + 0.5) / n - 0.5) * 2 * reach
        k2 = kernel_transfer(self.kernel, u) ** 2
        if self.target is None:       # D = 1: the integral separates, gain = int k^2 du
            return float(np.sum(k2) * (2 * reach / n))
        W = np.linalg.inv(np.asarray(self.vectors, float).T)     # rows w1, w2
        acc = 0.0
        for i0 in range(0, n, _GAIN_ROWS):
            u2 = u[i0:i0 + _GAIN_ROWS, None]
            wx = u[None, :] * W[0, 0] + u2 * W[1, 0]
            wy = u[None, :] * W[0, 1] + u2 * W[1, 1]
            fx, fy = self.fold(wx, wy)
            d2 = np.abs(self.filter(fx, fy)) ** 2
            acc += float(k2[i0:i0 + _GAIN_ROWS] @ (d2 @ k2))
        return math.sqrt(acc * (2 * reach / n) ** 2)


    def _noise_gain_coincident(self) -> float:
        """The gain on a grid commensurate with the lattice (`coincident` replicas).

        The sample noise at ``w`` and ``w + g`` (``g`` in the samples'
        reciprocal lattice) is one random variable, so the replicas that the
        grid folds onto ``w`` add coherently: ``gain^2 = A int_F |K_c|^2
        |D_X|^2 dw`` with ``K_c(w) = K(w) + sum_g K(w + g) exp(2 pi i
        g.offset)`` over the coincident ``g``, ``F`` a fundamental domain of
        their lattice ``C``: the cell ``|u| < 1/2`` (lattice coordinates)
        translated by one representative of each class of ``Z^2 / C``.
        """
        W = np.linalg.inv(np.asarray(self.vectors, float).T)      # rows w1', w2'
        co = self.coincident()
        gens = [tuple(int(v) for v in np.rint(np.linalg.solve(W.T, g))) for g, _ in co]
        b1, b2 = _integer_basis(gens)
        B = np.column_stack([b1, b2])
        index = int(round(abs(np.linalg.det(B))))
        reps, keys = [], set()
        for r in range(0, index + 1):
            for i in range(-r, r + 1):
                for j in range(-r, r + 1):
                    frac = np.linalg.solve(B, [i, j])
                    key = tuple(int(v) for v in np.rint((frac - np.floor(frac + 1e-9)) * index) % index)
                    if key not in keys:
                        keys.add(key)
                        reps.append((i, j))
            if len(reps) == index:
                break
        n = _GAIN_PER_UNIT
        u = (np.arange(n) + 0.5) / n - 0.5
        uu1, uu2 = np.meshgrid(u, u)
        acc = 0.0
        for t1, t2 in reps:
            wx = (uu1 + t1) * W[0, 0] + (uu2 + t2) * W[1, 0]
            wy = (uu1 + t1) * W[0, 1] + (uu2 + t2) * W[1, 1]
            k = self.coincident_kernel(wx, wy)
            fx, fy = self.fold(wx, wy)
            acc += float(np.sum(np.abs(k) ** 2 * np.abs(self.filter(fx, fy)) ** 2))
        return math.sqrt(acc / (n * n))


# ---------------------------------------------------------------------------- the product
@dataclass(frozen=True)
class Product:
    """What `restore` returns: the product image and its predicted MTF and noise.

    Attributes
    ----------
    image : (rows, cols[, bands]) ndarray of float64
        The product; pixel ``(row, col)`` is centred at
        ``origin + (col X, row X)``.
    pixel_size : float
        ``X``, length units (the unit of the positions).
    origin : (2,) ndarray
        Position (x, y) of pixel (0, 0), in the positions' frame.
    kernel : str
        The resampling method (one of `KERNELS`).
    target : Target or None
        The target MTF of the deconvolution (None: resampling only).
    noise : float
        Noise standard deviation per sample assumed by the filter, charge units.
    scene_power, scene_exponent : float
        The scene spectrum model ``P_ref (|w| / w_ref)^(-beta)`` of the Wiener
        filter, ``w_ref = 1/(2X)``; `scene_power` in charge units^2 times
        length units^2 (nan without a target: no filter).
    noise_gain : float
        Product noise standard deviation per sample noise standard deviation,
        for the linear chain (resampling and deconvolution).
    denoise : str or None
        The denoiser applied after the linear chain (None: none).
    lattice_vectors : (2, 2) ndarray
        Rows ``r1', r2'`` of the lattice of all samples (`union_lattice`).
    arrays : int
        Number of arrays merged.
    sensor : Sensor
    mask : (rows, cols) ndarray of bool or None
        True where a nodata (NaN) sample reaches the product pixel (within
        the resampling kernel's reach, or the recovery filter's footprint for
        the exact kernel and a deconvolution, `pushbroom.nodata`); those
        pixels of `image` are NaN. None when every sample had data.
    """

    image: np.ndarray
    pixel_size: float
    origin: np.ndarray
    kernel: str
    target: object | None
    noise: float
    scene_power: float
    scene_exponent: float
    noise_gain: float
    denoise: str | None
    lattice_vectors: np.ndarray
    arrays: int
    sensor: Sensor
    _chain: _Chain = field(repr=False, compare=False)
    mask: np.ndarray | None = None

    @property
    def nyquist(self) -> float:
        """``1/(2X)``, cycles per length unit."""
        return 0.5 / self.pixel_size

    def transfer(self, wx, wy):
        """Predicted complex transfer ``H K D_X`` of the product at image-frame frequencies."""
        return self._chain.transfer(wx, wy)

    def mtf(self, wx, wy):
        """Predicted product MTF at image-frame frequencies (cycles per length unit); broadcast."""
        return np.abs(self._chain.transfer(wx, wy))

    def mtf_polar(self, w, phi):
        """Predicted product MTF at frequency `w` along `phi` (degrees from the array direction **i**)."""
        w = np.asarray(w, float)
        ang = np.radians(np.asarray(phi, float) + self.sensor.array_angle)
        return self.mtf(w * np.cos(ang), w * np.sin(ang))

    def cutoff(self, phi):
        """Distance to the edge of the samples' cell along `phi` (deg from **i**), cycles per length unit."""
        ang = np.radians(np.asarray(phi, float) + self.sensor.array_angle)
        u = np.stack([np.cos(ang), np.sin(ang)], -1)
        r = np.abs(u @ np.asarray(self.lattice_vectors, float).T)
        with np.errstate(divide="ignore"):
            return np.min(0.5 / r, axis=-1)

    def metadata(self) -> dict:
        """The product's parameters as plain values (JSON-ready)."""
        return {
            "pixel_size": self.pixel_size,
            "origin": [float(v) for v in self.origin],
            "shape": list(self.image.shape),
            "kernel": self.kernel,
            "target": None if self.target is None else (
                self.target.to_dict() if hasattr(self.target, "to_dict") else repr(self.target)),
            "noise_sigma": self.noise,
            "scene_power": None if math.isnan(self.scene_power) else self.scene_power,
            "scene_exponent": self.scene_exponent,
            "noise_gain": self.noise_gain,
            "denoise": self.denoise,
            "lattice_vectors": np.asarray(self.lattice_vectors, float).tolist(),
            "arrays": self.arrays,
        }


# ---------------------------------------------------------------------------- steps
def _inner_rectangle(points, margin):
    """Largest axis-aligned rectangle centred at the centroid inside the hull of `points`, shrunk by `margin`.

    Returns ``(x0, y0, x1, y1)``.
    """
    from scipy.spatial import ConvexHull

    hull = ConvexHull(points)
    eq = hull.equations                    # n . x + c <= 0 inside, |n| = 1
    c = points[hull.vertices].mean(0)
    slack = -(eq[:, :2] @ c + eq[:, 2]) - margin
    if np.any(slack <= 0):
        raise ValueError("the samples cover too small an area for the margin: no product pixel fits")
    t = np.linspace(1e-3, math.pi / 2 - 1e-3, 2000)
    ax, ay = np.abs(eq[:, 0])[:, None], np.abs(eq[:, 1])[:, None]
    s = np.min(slack[:, None] / (ax * np.cos(t) + ay * np.sin(t)), axis=0)
    k = int(np.argmax(s * s * np.cos(t) * np.sin(t)))
    hx, hy = s[k] * math.cos(t[k]), s[k] * math.sin(t[k])
    return c[0] - hx, c[1] - hy, c[0] + hx, c[1] + hy


def _resample(u: UnionLattice, kernel, xs, ys):
    """The samples' interpolant at the grid ``x = xs[col], y = ys[row]`` (one band)."""
    # the samples as deviations from their mean: outside the block (and at the
    # unfilled points of a staggered block) the sum then assumes the mean, not
    # zero, so a flat field stays flat and the truncation error falls with the
    # local contrast
    mean = float(u.block[u.filled].mean())
    block = np.where(u.filled, u.block - mean, 0.0)
    if kernel == "exact":
        from pushbroom.simulation.simulator import reconstruct

        pos = u.positions()
        g0 = np.array([xs[0], ys[0]])
        X = xs[1] - xs[0] if xs.size > 1 else 1.0
        return mean + reconstruct(block, pos - g0, (ys.size, xs.size), pixel_size=X, periodic=False)
    r1, r2 = u.vectors
    Ru_inv = np.linalg.inv(np.column_stack([r1, r2]))
    gx, gy = np.meshgrid(xs - u.origin[0], ys - u.origin[1])
    a = Ru_inv[0, 0] * gx + Ru_inv[0, 1] * gy - u.start[0]   # column coordinate in the block
    b = Ru_inv[1, 0] * gx + Ru_inv[1, 1] * gy - u.start[1]   # row coordinate
    if kernel in ("linear", "spline"):
        from scipy.ndimage import map_coordinates

        order = 1 if kernel == "linear" else 3
        return mean + map_coordinates(block, [b, a], order=order, mode="constant", cval=0.0, prefilter=order > 1)
    # Keys' cubic convolution, 4 x 4 taps
    i0 = np.floor(b).astype(np.int64)
    j0 = np.floor(a).astype(np.int64)
    tb, ta = b - i0, a - j0
    R, C = block.shape
    out = np.full(a.shape, mean)
    for di in range(-1, 3):
        wi = _keys(tb - di)
        ii = i0 + di
        for dj in range(-1, 3):
            jj = j0 + dj
            ok = (ii >= 0) & (ii < R) & (jj >= 0) & (jj < C)
            out += np.where(ok, wi * _keys(ta - dj) * block[np.clip(ii, 0, R - 1), np.clip(jj, 0, C - 1)], 0.0)
    return out


def _pad_width(n: int) -> int:
    return int(min(max(16, n // 4), 256))


def _deconvolve(img, chain: _Chain):
    """Apply ``D`` on the grid: symmetric padding, FFT, crop."""
    from scipy import fft

    if chain.target is None:
        return img
    H, W = img.shape
    ph, pw = _pad_width(H), _pad_width(W)
    Hp = fft.next_fast_len(H + 2 * ph, real=True)
    Wp = fft.next_fast_len(W + 2 * pw, real=True)
    padded = np.pad(img, ((ph, Hp - H - ph), (pw, Wp - W - pw)), mode="symmetric")
    X = chain.spacing
    wy = np.fft.fftfreq(Hp, d=X)[:, None]
    wx = np.fft.rfftfreq(Wp, d=X)[None, :]
    d = chain.filter(wx, wy)
    # the shift of the grid's origin is a phase: D is referred to the grid points themselves
    out = fft.irfft2(fft.rfft2(padded) * d, s=(Hp, Wp))
    return out[ph:ph + H, pw:pw + W]


def _scene_power(u: UnionLattice, chain_args, noise):
    """The scene spectrum at ``w_ref`` from the samples' periodogram (charge^2 length^2).

    ``P(w) ~ (S_obs(w) - sigma^2 A) / |H(w)|^2`` on the ring ``[0.25, 0.5] w_cut`` of the
    cell's inscribed circle, scaled by ``(|w| / w_ref)^beta`` to ``w_ref``; the mean over the ring.
    """
    sensor, beta, X = chain_args
    q = u.block
    rows = np.nonzero(u.filled.all(1))[0]
    cols = np.nonzero(u.filled.all(0))[0]
    if rows.size >= 8 and cols.size >= 8:
        q = q[rows[0]:rows[-1] + 1, cols[0]:cols[-1] + 1]
    else:  # a staggered block: the largest full rectangle is not simply found; use the filled rows' centre
        R, C = q.shape
        q = q[R // 4:R - R // 4, C // 4:C - C // 4]
    N, M = q.shape
    win = np.outer(np.hanning(N), np.hanning(M))
    z = (q - q.mean()) * win
    A = float(abs(np.linalg.det(np.asarray(u.vectors))))
    per = np.abs(np.fft.fft2(z)) ** 2 / np.sum(win ** 2) * A    # PSD per unit frequency area
    fm = np.fft.fftfreq(M)[None, :]
    fn = np.fft.fftfreq(N)[:, None]
    W = u.reciprocal_vectors
    wx = fm * W[0, 0] + fn * W[1, 0]
    wy = fm * W[0, 1] + fn * W[1, 1]
    r_in = float(0.5 / max(np.hypot(*u.vectors[0]), np.hypot(*u.vectors[1])))
    rad = np.hypot(wx, wy)
    ring = (rad >= 0.25 * r_in) & (rad <= 0.5 * r_in)
    if not np.any(ring):
        return _MIN_SCENE_RATIO * noise ** 2 * A
    h2 = np.abs(theory.transfer(sensor, wx[ring], wy[ring], guard=False)) ** 2
    p = (per[ring] - noise ** 2 * A) / np.maximum(h2, 1e-12)
    p = p * (rad[ring] * 2.0 * X) ** beta
    return float(max(np.mean(p), _MIN_SCENE_RATIO * max(noise, 1e-300) ** 2 * A))


def _denoise(img, sigma, method):
    if method != "wavelet":
        raise ValueError(f"denoise must be None or 'wavelet', got {method!r}")
    from pushbroom._shared.extras import install_command

    try:
        from skimage.restoration import denoise_wavelet
    except ImportError as exc:  # PyWavelets missing
        raise ValueError(
            f"denoise='wavelet' needs PyWavelets ({install_command('restore')})"
        ) from exc
    return denoise_wavelet(img, sigma=sigma, wavelet="db2", mode="soft", method="BayesShrink",
                           rescale_sigma=False)


# ---------------------------------------------------------------------------- restore
def restore(charge, positions, sensor: Sensor, *, spacing=None, kernel: str = "exact", target=None,
            noise: float = 0.0, scene_power=None, scene_exponent: float = 2.0, denoise=None,
            margin: float = 4.0) -> Product:
    """Turn lattice samples into a product image: resample, deconvolve, denoise.

    Parameters
    ----------
    charge : ([arrays,] lines, detectors[, bands]) array_like
        The samples ``q(r_mn)`` (charge units), e.g. ``SimulationResult.charge``
        or `charge_from_dn` of the DN.
    positions : ([arrays,] lines, detectors, 2) array_like
        ``(x, y)`` of each sample, length units (``SimulationResult.positions``).
        A leading axis holds staggered arrays (see `union_lattice`).
    sensor : Sensor
        The sensor that took the samples (its lengths in the positions' unit).
    spacing : float, optional
        Product pixel size ``X``, length units. Default: `default_spacing` of
        the samples' lattice (the coarsest grid that holds their cell).
    kernel : {"exact", "keys", "spline", "linear"}, default "exact"
        Resampling method (`kernel_transfer`; docs/restore.md gives the error
        of each against the exact).
    target : Target, optional
        Target MTF of the deconvolution (`target_nyquist`, `target_gaussian`,
        or any object with ``transfer(wx, wy)``). None: resampling only.
    noise : float, default 0
        Standard deviation of the samples' temporal noise, charge units
        (`noise_sigma` from the radiometric model). Must be positive with a
        target.
    scene_power : float, optional
        Scene spectrum at ``w_ref = 1/(2X)``, charge units^2 length units^2.
        Default: estimated from the samples' periodogram (see Notes).
    scene_exponent : float, default 2
        ``beta`` of the power-law scene spectrum (2: natural scenes).
    denoise : {None, "wavelet"}, default None
        ``"wavelet"``: ``skimage.restoration.denoise_wavelet`` (BayesShrink,
        soft thresholds, Daubechies-2) with the predicted product noise.
    margin : float, default 4
        Distance kept from the samples' hull, in cell sizes ``sqrt(A)``: the
        product is the largest centred rectangle inside the rest.

    Returns
    -------
    Product

    Raises
    ------
    ValueError
        If the shapes disagree or the positions are not a lattice (or
        staggered lattices; `union_lattice`), values are not finite,
        `sensor` is not a `Sensor`, `spacing`, `noise`, `scene_power`,
        `scene_exponent` or `margin` is invalid, `kernel` or `denoise` is
        unknown, `noise` is 0 with a target, or no product pixel fits.

    Notes
    -----
    The filter and the predictions are those of the module docstring:
    ``D = T S* / (|S|^2 + N / P)``, product transfer ``H K D_X``, noise gain
    ``sqrt(A int |K|^2 |D_X|^2)``. The scene power, when not given, is the
    mean over the ring ``[0.25, 0.5]`` of the cell's inscribed radius of
    ``(|Q(w)|^2 A - sigma^2 A) / |H(w)|^2 (|w| / w_ref)^beta``, ``Q`` the
    Hann-windowed DFT of the samples (power per unit frequency area). The
    deconvolution is done on the product grid by FFT after a symmetric
    extension of a quarter of the image (at most 256 pixels) on every side.

    Examples
    --------
    >>> from pushbroom import simulate
    >>> s = Sensor.from_fill_factors(4.0, scan_angle=80.0, array_angle=10.0)
    >>> r = simulate(np.full((96, 96), 0.5), s, guard=False, restored=False)
    >>> p = restore(r.charge, r.positions, s, target=target_nyquist(0.3, 4.0), noise=0.01, spacing=4.0)
    >>> bool(np.allclose(p.image, 0.5)), round(float(p.mtf(0.0, 0.0)), 12)
    (True, 1.0)
    """
    if not isinstance(sensor, Sensor):
        raise ValueError(f"sensor must be a pushbroom.Sensor, got {type(sensor).__name__}")
    if kernel not in KERNELS:
        raise ValueError(f"kernel must be one of {', '.join(map(repr, KERNELS))}, got {kernel!r}")
    if denoise not in (None, "wavelet"):
        raise ValueError(f"denoise must be None or 'wavelet', got {denoise!r}")
    if target is not None and not callable(getattr(target, "transfer", None)):
        raise ValueError(f"target must have a transfer(wx, wy) method (e.g. target_nyquist), got {target!r}")
    sigma_n = non_negative("noise", noise)
    if target is not None and sigma_n == 0.0:
        raise ValueError("noise must be positive with a target: the inverse filter of noise-free samples is "
                         "unbounded where the MTF vanishes; give the samples' noise (restore.noise_sigma)")
    beta = non_negative("scene_exponent", scene_exponent)
    mg = non_negative("margin", margin)
    q, pos = _split(charge, positions)
    q, bad = _fill_nodata(q)
    bands = q.shape[-1]
    lat0 = union_lattice(q, pos, band=0)
    X = default_spacing(lat0.vectors) if spacing is None else positive("spacing", spacing)
    A = lat0.cell_area
    if scene_power is None:
        P = _scene_power(lat0, (sensor, beta, X), sigma_n) if target is not None else math.nan
    else:
        P = positive("scene_power", scene_power)
    chain = _Chain(sensor=sensor, vectors=lat0.vectors, kernel=kernel, spacing=X, target=target,
                   noise=sigma_n, scene_power=P, scene_exponent=beta)
    x0, y0, x1, y1 = _inner_rectangle(pos.reshape(-1, 2), mg * math.sqrt(A))
    cols = int(math.floor((x1 - x0) / X + 1e-9)) + 1
    rows = int(math.floor((y1 - y0) / X + 1e-9)) + 1
    if rows < 2 or cols < 2:
        raise ValueError(f"spacing {spacing!r} is too coarse: fewer than 2 x 2 product pixels fit in the samples' area")
    if rows * cols > 1 << 27:
        raise ValueError(f"spacing {X!r} gives a {rows} x {cols} product, too large; use a coarser spacing")
    # centre the grid in the rectangle
    gx0 = 0.5 * (x0 + x1) - 0.5 * (cols - 1) * X
    gy0 = 0.5 * (y0 + y1) - 0.5 * (rows - 1) * X
    xs = gx0 + np.arange(cols) * X
    ys = gy0 + np.arange(rows) * X
    from dataclasses import replace as _replace

    chain = _replace(chain, offset=(float(gx0 - lat0.origin[0]), float(gy0 - lat0.origin[1])))
    gain = chain.noise_gain()
    outs = []
    for b in range(bands):
        lat = lat0 if b == 0 else union_lattice(q, pos, band=b)
        img = _deconvolve(_resample(lat, kernel, xs, ys), chain)
        if denoise is not None:
            img = _denoise(img, gain * sigma_n, denoise)
        outs.append(img)
    image = np.stack(outs, -1) if np.ndim(charge) == np.ndim(positions) else outs[0]
    mask = None
    if bad is not None:   # nodata samples: every product pixel they reach is nodata (NaN)
        mask = _product_mask(bad, pos, sensor, kernel, target, xs, ys, X, lat0.vectors)
        image[mask] = np.nan
    return Product(image=image, pixel_size=X, mask=mask, origin=np.array([gx0, gy0]), kernel=kernel, target=target,
                   noise=sigma_n, scene_power=P, scene_exponent=beta, noise_gain=gain, denoise=denoise,
                   lattice_vectors=np.array(lat0.vectors), arrays=lat0.arrays, sensor=sensor, _chain=chain)


# ---------------------------------------------------------------------------- verification
#: Floors of `verify`: measured against predicted product MTF on [0, Nyquist],
#: and measured against predicted product noise (relative).
MAX_ERROR = 0.01
MAX_NOISE_ERROR = 0.05
#: With the exact resampling the product's transfer steps to zero at the
#: samples' cell edge w_cut(phi); a finite, windowed LSF smears the step, so
#: (as in `pushbroom.verify` for the guard filter) frequencies in
#: [0.85, 1.15] w_cut are left out of the check when the edge lies in range.
STEP_BAND = (0.85, 1.15)
#: Default directions: edge normals at 10 + 22.5 k deg in the image frame,
#: 6 deg or more from the product grid's rows (0, 45, 90, 135 deg and the
#: (1, 2), (1, 3) rows), moved by _NUDGE deg steps off any short lattice row.
_BASE_NORMAL = 10.0
_NUDGE = 2.5
_GRID_ROWS = (0.0, 45.0, 90.0, 135.0, 26.565, 63.435, 116.565, 153.435, 18.435, 71.565, 108.435, 161.565)
_GRID_CLEARANCE = 3.0
#: A default direction is also moved when a reciprocal lattice vector
#: p w1 + q w2 with |p|, |q| <= _ROW_ORDER lies within _ROW_DEG of the edge
#: normal (the edge then runs along the lattice row m r1 + k r2 with
#: |m|, |k| <= _ROW_ORDER): the alias of the edge's spectrum by that vector
#: lands near the normal and the averaging along the edge does not cancel it
#: (measured: 0.02 above the prediction beyond w_cut, normal 0.8 deg from a
#: (2, 3) row; `pushbroom.verify` skips the rows up to order 2).
_ROW_ORDER = 3
_ROW_DEG = 1.0
_FREQS = 151


@dataclass(frozen=True)
class EdgeCheck:
    """One slanted edge measured on the product (`verify`).

    Attributes
    ----------
    direction : float
        phi, the edge normal in degrees from the array direction **i**.
    normal_angle : float
        The normal in the image frame, degrees from +x.
    frequency, measured, predicted : ndarray
        Cycles per length unit on [0, Nyquist]; the measured MTF; the
        predicted product MTF times the target edge's own MTF.
    checked : ndarray of bool
        The frequencies that take part in the check.
    cutoff : float
        ``w_cut(phi)`` of the samples' cell.
    max_error : float
        ``max |measured - predicted|`` over the checked frequencies.
    predicted_nyquist : float
        The predicted product MTF at Nyquist (without the edge's own MTF).
    predicted_edge : float
        The same just inside ``min(w_cut, Nyquist)``: where the cell edge
        comes first, the value before the step.
    passed : bool
    warnings : tuple of str
    """

    direction: float
    normal_angle: float
    frequency: np.ndarray
    measured: np.ndarray
    predicted: np.ndarray
    checked: np.ndarray
    cutoff: float
    max_error: float
    predicted_nyquist: float
    predicted_edge: float
    passed: bool
    warnings: tuple


@dataclass(frozen=True)
class NoiseCheck:
    """A noisy flat field restored (`verify`).

    Attributes
    ----------
    level : float
        The flat field's charge.
    sample_noise : float
        Predicted noise of one sample (`noise_sigma`), charge units.
    input_noise : float
        Measured standard deviation of the samples (after the ADC, in charge units).
    measured, predicted : float
        Standard deviation of the product (central 80 %) and ``noise_gain * sample_noise``.
    relative_error : float
        ``measured / predicted - 1``.
    passed : bool
    """

    level: float
    sample_noise: float
    input_noise: float
    measured: float
    predicted: float
    relative_error: float
    passed: bool


@dataclass(frozen=True)
class RestoreReport:
    """What `verify` returns.

    Attributes
    ----------
    sensor : Sensor
    kernel : str
    spacing : float
        Product pixel size, length units.
    target : Target
    noise_gain : float
    size : int
        Side of the input edge images, pixels.
    sigma : float
        Gaussian blur of the edges, length units.
    skipped : tuple of float
        Default directions moved because their edge ran along a lattice row.
    edges : tuple of EdgeCheck
    noise : NoiseCheck
    """

    sensor: Sensor
    kernel: str
    spacing: float
    target: object
    noise_gain: float
    size: int
    sigma: float
    skipped: tuple
    edges: tuple
    noise: NoiseCheck

    @property
    def passed(self) -> bool:
        return all(e.passed for e in self.edges) and self.noise.passed

    def rows(self) -> list[dict]:
        """One dict per edge direction, then one for the flat field."""
        out = [{"check": "edge", "direction_deg": e.direction, "normal_deg": e.normal_angle,
                "cutoff": e.cutoff, "nyquist": 0.5 / self.spacing, "max_error": e.max_error,
                "floor": MAX_ERROR, "predicted_mtf_nyquist": e.predicted_nyquist,
                "predicted_mtf_inside_edge": e.predicted_edge,
                "result": "pass" if e.passed else "FAIL"} for e in self.edges]
        n = self.noise
        out.append({"check": "flat field", "level": n.level, "sample_noise": n.sample_noise,
                    "input_noise": n.input_noise, "measured": n.measured, "predicted": n.predicted,
                    "relative_error": n.relative_error, "floor": MAX_NOISE_ERROR,
                    "result": "pass" if n.passed else "FAIL"})
        return out

    def table_markdown(self) -> str:
        """The edge rows and the flat-field row as two GitHub markdown tables."""
        lines = ["| direction (deg from i) | normal (deg from x) | w_cut | Nyquist | max error | predicted MTF at "
                 "Nyquist | just inside min(w_cut, Nyquist) | result |",
                 "|---|---|---|---|---|---|---|---|"]
        for e in self.edges:
            lines.append(f"| {e.direction:g} | {e.normal_angle:g} | {e.cutoff:.4g} | {0.5 / self.spacing:.4g} | "
                         f"{e.max_error:.4f} | {e.predicted_nyquist:.4f} | {e.predicted_edge:.4f} | "
                         f"{'pass' if e.passed else 'FAIL'} |")
        n = self.noise
        lines += ["", "| flat field | sample noise | measured input noise | product noise measured | predicted | "
                  "relative error | result |", "|---|---|---|---|---|---|---|",
                  f"| {n.level:g} | {n.sample_noise:.5g} | {n.input_noise:.5g} | {n.measured:.5g} | "
                  f"{n.predicted:.5g} | {n.relative_error:+.4f} | {'pass' if n.passed else 'FAIL'} |"]
        return "\n".join(lines) + "\n"


def _square_block(sensor: Sensor, n: int, p: float):
    """Detectors and lines whose parallelogram has equal sides and fits the n x n frame."""
    r1, r2 = sensor.lattice_vectors
    e1, e2 = r1 / np.hypot(*r1), r2 / np.hypot(*r2)
    L = (n - 1) * p * (1 - 1e-6) / max(abs(e1[0]) + abs(e2[0]), abs(e1[1]) + abs(e2[1]))
    return int(L / np.hypot(*r1)) + 1, int(L / np.hypot(*r2)) + 1


def _along_a_row(sensor: Sensor, normal_deg: float) -> bool:
    """True when a reciprocal vector of order <= _ROW_ORDER lies within _ROW_DEG of the normal."""
    n = np.array([math.cos(math.radians(normal_deg)), math.sin(math.radians(normal_deg))])
    w1, w2 = sensor.sampling_reciprocal_vectors
    for p in range(0, _ROW_ORDER + 1):
        for q in range(-_ROW_ORDER, _ROW_ORDER + 1):
            if p == 0 and q <= 0:
                continue
            w = p * w1 + q * w2
            c = min(1.0, abs(float(w @ n)) / float(np.hypot(*w)))
            if math.degrees(math.acos(c)) < _ROW_DEG:
                return True
    return False


def _default_directions(sensor: Sensor):
    from pushbroom.measure.verify import _row_aligned

    used, skipped = [], []
    for k in range(8):
        nang = _BASE_NORMAL + 22.5 * k
        first = True
        for _ in range(8):
            phi = nang - sensor.array_angle
            grid_ok = min(abs((nang - g + 90.0) % 180.0 - 90.0) for g in _GRID_ROWS) >= _GRID_CLEARANCE
            if grid_ok and not _row_aligned(sensor, phi) and not _along_a_row(sensor, nang):
                break
            if first:
                skipped.append(float((phi + 180.0) % 360.0 - 180.0))
                first = False
            nang += _NUDGE
        used.append(float((phi + 180.0) % 360.0 - 180.0))
    return tuple(used), tuple(skipped)


def verify(sensor: Sensor, *, directions=None, size: int = 1024, sigma: float = 1.0, pixel_size: float = 1.0,
           spacing=None, kernel: str = "exact", target_nyquist_mtf: float = 0.2, snr: float = 30.0,
           radiometry=None, level: float = 0.5, seed: int = 0, scene_power=None,
           tdi_stages: int = 1) -> RestoreReport:
    """Check the predicted product MTF and noise against measurements (guard off).

    Parameters
    ----------
    sensor : Sensor
        Lengths in the unit of `pixel_size`.
    directions : sequence of float, optional
        Edge normals, degrees from the array direction **i**. Default: eight,
        at image-frame normals ``10 + 22.5 k`` deg, moved off short lattice
        rows (listed in ``skipped``) and off the product grid's rows.
    size : int, default 1024
        Side of the input edge images, pixels (>= 128).
    sigma : float, default 1
        Gaussian blur of the edges, input pixels.
    pixel_size : float, default 1
        Input pixel size, length units.
    spacing : float, optional
        Product pixel size (default: `default_spacing`).
    kernel : str, default "exact"
        Resampling method (`KERNELS`).
    target_nyquist_mtf : float, default 0.2
        Target MTF at the product's Nyquist frequency (`target_nyquist`).
    snr : float, default 30
        Ratio of the scene to the noise amplitude spectrum at Nyquist that
        the Wiener filter assumes: ``scene_power = snr^2 sigma^2 A``.
    radiometry : Radiometry, optional
        Noise model of the flat field. Default: 10^4 e- per unit charge,
        30 e- read noise, 4 e-/DN, 14 bits.
    level : float, default 0.5
        Charge of the flat field.
    seed : int, default 0
        Seed of the flat field's noise.
    scene_power : float, optional
        The Wiener filter's scene power (`restore`), instead of the one
        `snr` gives: e.g. the one estimated from a real scene.
    tdi_stages : int, default 1
        TDI stages of the flat field's radiometry (`pushbroom.radiometry.apply`).

    Returns
    -------
    RestoreReport

    Raises
    ------
    ValueError
        If an argument is invalid or the simulator or `restore` refuses it.

    Notes
    -----
    Each edge (`pushbroom.targets.edge`) is simulated without the guard
    filter (a real sensor), on a block of lattice points with sides of
    equal length, restored, and measured with `pushbroom.edge.measure` on
    the product's central 80 % with a long explicit window (as
    `pushbroom.verify`). The prediction is ``Product.mtf_polar`` times the
    edge's own MTF; the check is ``max |measured - predicted| <= 0.01`` on
    ``[0, 1/(2X)]``, leaving out ``[0.85, 1.15] w_cut`` where the cell's
    step (the exact resampling's rect, and the filter's) lies in the range. The flat field is the same lattice
    block at `level`, through `pushbroom.radiometry.apply`, back to charge
    units (`charge_from_dn`; every array of a staggered focal plane, at
    its offset) and restored with the same filter; its
    standard deviation must be within 5 % of ``noise_gain * noise_sigma``.

    Examples
    --------
    >>> s = Sensor.from_fill_factors(4.3, fill_factor=0.9, duty_cycle=0.8, line_spacing=3.7,
    ...                              scan_angle=75.0, array_angle=20.0)
    >>> rep = verify(s, directions=[12.5], size=384)
    >>> rep.noise.passed, len(rep.edges)
    (True, 1)
    """
    from pushbroom.measure import edge as _edge
    from pushbroom.measure import targets
    from pushbroom.measure import verify as _verify
    from pushbroom.sensor.radiometry import Radiometry, apply
    from pushbroom.simulation._engine.lattice import lattice_positions
    from pushbroom.simulation.simulator import simulate

    if not isinstance(sensor, Sensor):
        raise ValueError(f"sensor must be a pushbroom.Sensor, got {type(sensor).__name__}")
    if isinstance(size, bool) or not isinstance(size, (int, np.integer)) or size < 128:
        raise ValueError(f"size must be an integer of at least 128 pixels, got {size!r}")
    sg = positive("sigma", sigma)
    p = positive("pixel_size", pixel_size)
    snr = positive("snr", snr)
    lvl = positive("level", level)
    if radiometry is None:
        radiometry = Radiometry(electrons_per_unit=1e4, read_noise=30.0, adc_gain=4.0, adc_bits=14)
    if directions is None:
        used, skipped = _default_directions(sensor)
    else:
        used = tuple(float(d) for d in directions)
        if not used or not all(math.isfinite(d) for d in used):
            raise ValueError(f"directions must be finite degrees, got {directions!r}")
        skipped = ()
    n = int(size)
    M, N = _square_block(sensor, n, p)
    if M < 16 or N < 16:
        raise ValueError(f"size {size!r} holds only {N} lines x {M} detectors of this sensor; use a larger size")
    X = default_spacing(sensor.sampling_vectors) if spacing is None else positive("spacing", spacing)
    target = target_nyquist(target_nyquist_mtf, X)
    sigma_n = noise_sigma(lvl, radiometry, tdi_stages=tdi_stages)
    power = snr ** 2 * sigma_n ** 2 * sensor.sampling_cell_area if scene_power is None else positive("scene_power", scene_power)
    options = dict(spacing=X, kernel=kernel, target=target, noise=sigma_n, scene_power=power)
    edges = []
    gain = math.nan
    for phi in used:
        nang = phi + sensor.array_angle
        img = targets.edge(n, normal=nang, sigma=sg * p, offset=0.37 * p, pixel_size=p)
        sim = simulate(img, sensor, pixel_size=p, guard=False, restored=False, detectors=M, lines=N)
        prod = restore(sim.charge, sim.positions, sensor, **options)
        gain = prod.noise_gain
        H, W = prod.image.shape
        roi = _verify._roi(prod.image.shape)
        nvec = np.array([math.cos(math.radians(nang)), math.sin(math.radians(nang))])
        rows, cols = np.mgrid[0:H, 0:W]
        half = _verify._half_extent(np.stack([cols * X, rows * X], -1), roi, nvec)
        window, taper = _verify._window(_verify.lsf_half_width(sensor, phi, sigma=sg * p), half)
        f = np.linspace(0.0, 0.5 / X, _FREQS)
        m = _edge.measure(prod.image, pixel_size=X, roi=roi, frequencies=f, window=window, taper=taper)
        pred = targets.edge_mtf(f, sigma=sg * p) * prod.mtf_polar(f, phi)
        wc = float(prod.cutoff(phi))
        checked = np.ones(f.shape, bool)
        if kernel == "exact" or target is not None:   # the cell's rect (in D for every kernel)
            checked &= ~((f > STEP_BAND[0] * wc) & (f < STEP_BAND[1] * wc))
        err = float(np.abs(m.mtf - pred)[checked].max())
        edges.append(EdgeCheck(direction=float(phi), normal_angle=float(nang), frequency=f, measured=m.mtf,
                               predicted=pred, checked=checked, cutoff=wc, max_error=err,
                               predicted_nyquist=float(prod.mtf_polar(0.5 / X, phi)),
                               predicted_edge=float(prod.mtf_polar(min(wc, 0.5 / X) * (1 - 1e-9), phi)),
                               passed=err <= MAX_ERROR, warnings=m.warnings))
    # the flat field: the same block (every array of a staggered focal plane), noisy, back in charge units
    r1, r2 = sensor.lattice_vectors
    pos = np.stack([lattice_positions(np.asarray(r1) * s_ + np.asarray(r2) * t_, r1, r2, N, M)
                    for s_, t_ in sensor.arrays])
    K = pos.shape[0]
    dn = apply(np.full((K * N, M), lvl), radiometry, tdi_stages=tdi_stages, seed=seed).dn.reshape(K, N, M)
    q = charge_from_dn(dn, radiometry, tdi_stages=tdi_stages)
    if K == 1:
        pos, q = pos[0], q[0]
    prod = restore(q, pos, sensor, **options)
    x0, y0, w, h = _verify._roi(prod.image.shape)
    measured = float(np.std(prod.image[y0:y0 + h, x0:x0 + w]))
    predicted = prod.noise_gain * sigma_n
    rel = measured / predicted - 1.0
    noise = NoiseCheck(level=lvl, sample_noise=sigma_n, input_noise=float(np.std(q)), measured=measured,
                       predicted=predicted, relative_error=rel, passed=abs(rel) <= MAX_NOISE_ERROR)
    return RestoreReport(sensor=sensor, kernel=kernel, spacing=X, target=target,
                         noise_gain=prod.noise_gain if math.isnan(gain) else gain, size=n, sigma=sg * p,
                         skipped=skipped, edges=tuple(edges), noise=noise)
