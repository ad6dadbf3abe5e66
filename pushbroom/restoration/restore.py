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
   given value at the product's Nyquist frequency) by the Wiener filter
   (``method="wiener"``)::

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
   Or by constrained least squares (``method="cls"``; Hunt 1973, Gonzalez
   and Woods): ``N / P`` becomes ``gamma |L(w)|^2``, ``L`` the transfer of
   the 5-point Laplacian on the product grid (in product pixels), which
   needs no scene spectrum; ``gamma`` is set from the noise model, the
   residual ``||q - H f||^2`` that the scene estimate leaves at the samples
   being ``sigma^2`` per sample.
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
replicas' noise adds coherently (`Product.transfer`, `Product.noise_gain`;
nothing changes for the exact resampling, whose rect has no replica in the
cell).

Staggered focal planes (several arrays, each a lattice with the same ``r1,
r2``, offset by rational fractions of a cell, e.g. SPOT 5's quincunx) are
accepted as a leading axis of `charge` and `positions`: their union is
itself a lattice, of a smaller cell, which both resampling methods use.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from pushbroom._shared.checks import non_negative, positive
from pushbroom.restoration import _filter, _kernels, _verification
from pushbroom.restoration._filter import _Chain, _laplacian
from pushbroom.restoration._grid import (
    _deconvolve,
    _denoise,
    _product_grid,
    _product_mask,
    _resample,
    _scene_power,
)
from pushbroom.restoration._kernels import _kernel_error, kernel_transfer
from pushbroom.restoration._lattice import (
    NYQUIST_MARGIN,
    UnionLattice,
    _fill_nodata,
    _split,
    default_spacing,
    union_lattice,
)
from pushbroom.restoration._noise import _cls_gamma, charge_from_dn, noise_sigma
from pushbroom.restoration._product import Georeference, Product
from pushbroom.restoration._verification import (
    EdgeCheck,
    NoiseCheck,
    RestoreReport,
    _alias_error,
    _check_edge,
    _check_noise,
    _default_directions,
    _edge_samples,
    _flat_field,
    _square_block,
)
from pushbroom.sensor import Sensor

if TYPE_CHECKING:
    from pushbroom.sensor.radiometry import Radiometry

__all__ = [
    "KERNELS",
    "KEYS_A",
    "METHODS",
    "Target",
    "NyquistTarget",
    "target_gaussian",
    "target_nyquist",
    "DEFAULT_RELATIVE_NOISE",
    "default_noise",
    "kernel_transfer",
    "noise_sigma",
    "charge_from_dn",
    "UnionLattice",
    "union_lattice",
    "default_spacing",
    "NYQUIST_MARGIN",
    "Product",
    "Georeference",
    "restore",
    "cls_gamma",
    "verify",
    "MAX_ERROR",
    "MAX_NOISE_ERROR",
    "STEP_BAND",
    "RestoreReport",
    "EdgeCheck",
    "NoiseCheck",
]

#: Resampling methods: the exact band-limited sum and the cheaper kernels
#: (`kernel_transfer`).
KERNELS: tuple[str, ...] = _kernels.KERNELS
#: Parameter ``a`` of Keys' cubic convolution kernel (the value that makes it
#: third-order accurate, Keys 1981).
KEYS_A: float = _kernels.KEYS_A
#: Deconvolution methods of `restore`: ``"wiener"`` (a power-law scene
#: spectrum) and ``"cls"`` (constrained least squares, a Laplacian smoothness
#: prior with its parameter from the noise).
METHODS: tuple[str, ...] = _filter.METHODS
#: Floor of `verify` on each edge: the largest ``|measured - predicted|``
#: product MTF on [0, Nyquist].
MAX_ERROR: float = _verification.MAX_ERROR
#: Floor of `verify` on the flat field: the largest ``|measured / predicted - 1|``
#: of the product noise.
MAX_NOISE_ERROR: float = _verification.MAX_NOISE_ERROR
#: With the exact resampling the product's transfer steps to zero at the
#: samples' cell edge w_cut(phi); a finite, windowed LSF smears the step, so
#: (as in `pushbroom.verify` for the guard filter) `verify` leaves the
#: frequencies in [0.85, 1.15] w_cut out of its check.
STEP_BAND: tuple[float, float] = _verification.STEP_BAND


# ---------------------------------------------------------------------------- targets
@dataclass(frozen=True)
class Target:
    """A Gaussian target MTF ``exp(-2 pi^2 sigma^2 |w|^2)`` of the product.

    Parameters
    ----------
    sigma : float
        Standard deviation of the Gaussian PSF, length units.
    """

    sigma: float

    def transfer(self, wx: npt.ArrayLike, wy: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """The target MTF ``T(w) = exp(-2 pi^2 sigma^2 (wx^2 + wy^2))``.

        Parameters
        ----------
        wx, wy : array_like
            Frequencies along x and y of the image frame (cycles per length
            unit), broadcast together.

        Returns
        -------
        ndarray of float
        """
        wx = np.asarray(wx, dtype=float)
        wy = np.asarray(wy, dtype=float)
        return np.exp(-2.0 * math.pi ** 2 * self.sigma ** 2 * (wx * wx + wy * wy))

    def to_dict(self) -> dict:
        """The target as plain values (JSON-ready), as `Product.metadata` writes it."""
        return {"kind": "gaussian", "sigma": self.sigma}


def target_gaussian(sigma: float) -> Target:
    """The Gaussian target of PSF standard deviation `sigma`.

    Parameters
    ----------
    sigma : float
        Standard deviation of the target's Gaussian PSF, length units, >= 0
        (0: the target MTF is 1).

    Returns
    -------
    Target

    Raises
    ------
    ValueError
        If `sigma` is negative or not a finite number.

    Examples
    --------
    >>> float(target_gaussian(0.0).transfer(0.3, 0.1))
    1.0
    """
    return Target(non_negative("sigma", sigma))


@dataclass(frozen=True)
class NyquistTarget:
    """The Gaussian target whose MTF is `value` at the product's Nyquist frequency, whatever its spacing.

    `restore` binds it to the spacing it uses (`at`); `target_nyquist` without
    a spacing returns one, so the spacing is given once (or not at all).

    Parameters
    ----------
    value : float
        MTF at Nyquist, in (0, 1).
    """

    value: float

    def at(self, spacing: float) -> Target:
        """The `Target` of this MTF at the Nyquist frequency ``1/(2 spacing)``.

        Parameters
        ----------
        spacing : float
            Product pixel size ``X``, length units.

        Returns
        -------
        Target
        """
        return target_nyquist(self.value, spacing)

    def transfer(self, wx: npt.ArrayLike, wy: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """Not defined before a spacing is chosen: `restore` calls `at` first.

        Parameters
        ----------
        wx, wy : array_like
            Frequencies along x and y, cycles per length unit.

        Returns
        -------
        ndarray of float

        Raises
        ------
        ValueError
            Always: the target's frequency scale is the product's spacing.
        """
        raise ValueError(f"the target MTF {self.value!r} at Nyquist needs the product's spacing: pass it to "
                         f"restore (which binds it), or use target_nyquist(value, spacing)")


def target_nyquist(value: float, spacing: float | None = None) -> Target | NyquistTarget:
    """The Gaussian target whose MTF is `value` at the Nyquist frequency ``1/(2 spacing)``.

    Parameters
    ----------
    value : float
        MTF at Nyquist, in (0, 1).
    spacing : float, optional
        Product pixel size ``X``, length units. None: the spacing `restore`
        will use (a `NyquistTarget`, bound there).

    Returns
    -------
    Target or NyquistTarget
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
    if spacing is None:
        return NyquistTarget(v)
    x = positive("spacing", spacing)
    return Target(x * math.sqrt(-2.0 * math.log(v)) / math.pi)


# ---------------------------------------------------------------------------- restore
#: Without a given noise, the filter assumes this fraction of the samples' mean charge as their noise
#: (a 60 dB signal-to-noise ratio): the command line's default for a noise-free simulation too.
DEFAULT_RELATIVE_NOISE = 1e-3


def default_noise(charge: npt.ArrayLike) -> float:
    """The noise `restore` assumes when none is given: `DEFAULT_RELATIVE_NOISE` of the mean charge.

    Parameters
    ----------
    charge : array_like
        The samples (NaN marks nodata and is left out of the mean).

    Returns
    -------
    float
        ``DEFAULT_RELATIVE_NOISE * |mean|``, or `DEFAULT_RELATIVE_NOISE` itself
        for samples of mean 0 (or no valid sample).

    Examples
    --------
    >>> default_noise([[2.0, 4.0], [np.nan, 3.0]])
    0.003
    """
    q = np.asarray(charge, dtype=float)
    mean = float(np.nanmean(q)) if np.isfinite(q).any() else 0.0
    return DEFAULT_RELATIVE_NOISE * abs(mean) if mean != 0 else DEFAULT_RELATIVE_NOISE


def restore(charge: npt.ArrayLike, positions: npt.ArrayLike, sensor: Sensor, *, spacing: float | None = None,
            kernel: str = "exact", target: Target | NyquistTarget | None = None, noise: float | None = None,
            scene_power: float | None = None, scene_exponent: float = 2.0, denoise: str | None = None,
            margin: float = 4.0, method: str = "wiener", cls_gamma: float | None = None) -> Product:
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
        the samples' lattice (the grid that holds their cell, its corners
        `NYQUIST_MARGIN` inside the Nyquist square: docs/restore.md).
    kernel : {"exact", "keys", "spline", "linear"}, default "exact"
        Resampling method (`kernel_transfer`; docs/restore.md gives the error
        of each against the exact).
    target : Target, optional
        Target MTF of the deconvolution (`target_nyquist`, `target_gaussian`,
        or any object with ``transfer(wx, wy)``). None: resampling only.
    noise : float, optional
        Standard deviation of the samples' temporal noise, charge units
        (`noise_sigma` from the radiometric model). Default, as the command
        line's: `DEFAULT_RELATIVE_NOISE` of the samples' mean charge (a 60 dB
        signal-to-noise ratio). An explicit 0 is refused with a target.
    scene_power : float, optional
        Scene spectrum at ``w_ref = 1/(2X)``, charge units^2 length units^2
        (Wiener only). Default: estimated from the samples' periodogram (see
        Notes).
    scene_exponent : float, default 2
        ``beta`` of the power-law scene spectrum (2: natural scenes; Wiener
        only).
    denoise : {None, "wavelet"}, default None
        ``"wavelet"``: ``skimage.restoration.denoise_wavelet`` (BayesShrink,
        soft thresholds, Daubechies-2) with the predicted product noise.
    margin : float, default 4
        Distance kept from the samples' hull, in cell sizes ``sqrt(A)``: the
        product is the largest centred rectangle inside the rest.
    method : {"wiener", "cls"}, default "wiener"
        The deconvolution's regulariser (`METHODS`): ``"wiener"`` models the
        scene's spectrum (`scene_power`, `scene_exponent`); ``"cls"``
        (constrained least squares) needs only the noise and a smoothness
        prior, the 5-point Laplacian (see Notes). Choose CLS when no scene
        spectrum is known or a power law fits the scene badly.
    cls_gamma : float, optional
        The CLS parameter ``gamma`` (> 0, no unit), instead of the one the
        noise sets (Notes). Only with ``method="cls"``.

    Returns
    -------
    Product

    Raises
    ------
    ValueError
        If the shapes disagree or the positions are not a lattice (or
        staggered lattices; `union_lattice`), values are not finite,
        `sensor` is not a `Sensor`, `spacing`, `noise`, `scene_power`,
        `scene_exponent`, `margin` or `cls_gamma` is invalid, `kernel`,
        `method` or `denoise` is unknown, `noise` is 0 with a target (and no
        `cls_gamma`), `cls_gamma` is given with Wiener or `scene_power` with
        CLS, or no product pixel fits.

    Notes
    -----
    The filter and the predictions are those of the module docstring:
    ``D = T S* / (|S|^2 + R)`` with ``R = N / P`` (Wiener) or
    ``R = gamma |L|^2`` (CLS, ``L = 4 sin^2(pi wx X) + 4 sin^2(pi wy X)``),
    product transfer ``H K D_X``, noise gain ``sqrt(A int |K|^2 |D_X|^2)``.
    The CLS parameter, when not given, solves ``mean |q - H f|^2 = sigma^2``
    per sample: the residual that the scene estimate ``f`` (the filter
    without the target) leaves at the samples, from their Hann-windowed
    periodogram, equals the noise the model predicts (monotone in gamma; a
    root search on ``ln gamma``; `cls_gamma` returns it). Both it and the
    scene power come from the first band of a multi-band image. The scene
    power, when not given, is the mean over the ring ``[0.25, 0.5]`` of the
    cell's inscribed radius of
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
        raise _kernel_error(kernel)
    if denoise not in (None, "wavelet"):
        raise ValueError(f"denoise must be None or 'wavelet', got {denoise!r}")
    if target is not None and not callable(getattr(target, "transfer", None)):
        raise ValueError(f"target must have a transfer(wx, wy) method (e.g. target_nyquist), got {target!r}")
    gamma = _check_method(method, cls_gamma, scene_power)
    q, pos = _split(charge, positions)
    sigma_n = default_noise(q) if noise is None else non_negative("noise", noise)
    if target is not None and sigma_n == 0.0 and cls_gamma is None:
        raise ValueError("noise must be positive with a target: the inverse filter of noise-free samples is "
                         "unbounded where the MTF vanishes; give the samples' noise (restore.noise_sigma)")
    beta = non_negative("scene_exponent", scene_exponent)
    mg = non_negative("margin", margin)
    q, bad = _fill_nodata(q)
    bands = q.shape[-1]
    lat0 = union_lattice(q, pos, band=0)
    X = default_spacing(lat0.vectors) if spacing is None else positive("spacing", spacing)
    if isinstance(target, NyquistTarget):
        target = target.at(X)
    A = lat0.cell_area
    if scene_power is None:
        P = _scene_power(lat0, sensor, beta, X, sigma_n) if target is not None and method == "wiener" else math.nan
    else:
        P = positive("scene_power", scene_power)
    xs, ys = _product_grid(pos.reshape(-1, 2), mg * math.sqrt(A), X, spacing, bands=bands)
    gx0, gy0 = xs[0], ys[0]
    chain = _Chain(sensor=sensor, vectors=lat0.vectors, kernel=kernel, spacing=X, target=target,
                   noise=sigma_n, scene_power=P, scene_exponent=beta,
                   offset=(float(gx0 - lat0.origin[0]), float(gy0 - lat0.origin[1])), method=method, gamma=gamma)
    if method == "cls" and target is not None and cls_gamma is None:
        chain = replace(chain, gamma=_cls_gamma(chain, lat0))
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


def cls_gamma(charge: npt.ArrayLike, positions: npt.ArrayLike, sensor: Sensor, *, noise: float | None = None,
              spacing: float | None = None, kernel: str = "exact") -> float:
    """The CLS parameter that the noise sets for these samples: the one `restore` uses with ``method="cls"``.

    Parameters
    ----------
    charge, positions, sensor
        The samples, their positions and the sensor, as for `restore`.
    noise : float, optional
        Standard deviation of the samples' noise, charge units (default as
        for `restore`: `default_noise`).
    spacing : float, optional
        Product pixel size ``X`` (default: `default_spacing`): the Laplacian
        is taken on the product grid.
    kernel : {"exact", "keys", "spline", "linear"}, default "exact"
        Resampling method (the filter's ``S = H K``).

    Returns
    -------
    float
        gamma (no unit) with ``mean |q - H f|^2 = noise^2`` per sample
        (`restore`'s Notes): e.g. to pass to `verify` as `cls_gamma`, or to
        scale for more or less smoothing.

    Raises
    ------
    ValueError
        As `restore` for these arguments, or if `noise` is not positive.

    Examples
    --------
    >>> from pushbroom import simulate
    >>> s = Sensor.from_fill_factors(4.0, scan_angle=80.0, array_angle=10.0)
    >>> rng = np.random.default_rng(0)
    >>> r = simulate(0.5 + 0.1 * rng.random((96, 96)), s, guard=False, restored=False)
    >>> g = cls_gamma(r.charge, r.positions, s, noise=0.001, spacing=4.0)
    >>> p = restore(r.charge, r.positions, s, target=target_nyquist(0.3), noise=0.001, spacing=4.0, method="cls",
    ...             cls_gamma=2 * g)        # twice the smoothing the noise asks for
    >>> bool(0 < g < 1), p.noise_gain < restore(r.charge, r.positions, s, target=target_nyquist(0.3),
    ...                                         noise=0.001, spacing=4.0, method="cls").noise_gain
    (True, True)
    """
    if not isinstance(sensor, Sensor):
        raise ValueError(f"sensor must be a pushbroom.Sensor, got {type(sensor).__name__}")
    if kernel not in KERNELS:
        raise _kernel_error(kernel)
    q, pos = _split(charge, positions)
    sigma_n = default_noise(q) if noise is None else positive("noise", noise)
    lat = union_lattice(_fill_nodata(q)[0], pos, band=0)
    X = default_spacing(lat.vectors) if spacing is None else positive("spacing", spacing)
    return _cls_gamma(_Chain(sensor=sensor, vectors=lat.vectors, kernel=kernel, spacing=X, target=None, noise=sigma_n,
                             scene_power=math.nan, scene_exponent=2.0, method="cls"), lat)


def _check_method(method: str, cls_gamma: float | None, scene_power: float | None) -> float:
    """The CLS parameter given (nan: none) after checking `method` and the parameters that belong to it."""
    if method not in METHODS:
        raise ValueError(f"method must be one of {', '.join(map(repr, METHODS))}, got {method!r}")
    if cls_gamma is not None and method != "cls":
        raise ValueError(f"cls_gamma is used only with method='cls', got cls_gamma={cls_gamma!r} with "
                         f"method={method!r}")
    if scene_power is not None and method != "wiener":
        raise ValueError(f"scene_power is used only with method='wiener', got scene_power={scene_power!r} with "
                         f"method={method!r}")
    return math.nan if cls_gamma is None else positive("cls_gamma", cls_gamma)


def verify(sensor: Sensor, *, directions: Sequence[float] | None = None, size: int = 1024, sigma: float = 1.0,
           pixel_size: float = 1.0, spacing: float | None = None, kernel: str = "exact",
           target_nyquist_mtf: float = 0.2, snr: float = 30.0, radiometry: Radiometry | None = None,
           level: float = 0.5, seed: int = 0, scene_power: float | None = None,
           tdi_stages: int = 1, method: str = "wiener", cls_gamma: float | None = None) -> RestoreReport:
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
        the Wiener filter assumes: ``scene_power = snr^2 sigma^2 A``. For
        CLS, the gamma whose regulariser equals that Wiener filter's at the
        product's Nyquist frequency along the grid's axes:
        ``gamma = 1 / (16 snr^2)`` (``|L| = 4`` there).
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
    method : {"wiener", "cls"}, default "wiener"
        The deconvolution's regulariser (`restore`, `METHODS`).
    cls_gamma : float, optional
        The CLS parameter (`restore`), instead of the one `snr` gives; one
        value for every edge and the flat field, so that all test one filter.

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
    from pushbroom.sensor.radiometry import Radiometry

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
    if directions is not None:
        used = tuple(float(d) for d in directions)
        if not used or not all(math.isfinite(d) for d in used):
            raise ValueError(f"directions must be finite degrees, got {directions!r}")
        skipped = ()
    n = int(size)
    from pushbroom.measure._chart_grid import _shape

    _shape(n)   # the edges' rendering, the run's largest arrays: refused before the flat field is made
    M, N = _square_block(sensor, n, p)
    if M < 16 or N < 16:
        raise ValueError(f"size {size!r} holds only {N} lines x {M} detectors of this sensor; use a larger size")
    X = default_spacing(sensor.sampling_vectors) if spacing is None else positive("spacing", spacing)
    target = target_nyquist(target_nyquist_mtf, X)
    sigma_n = noise_sigma(lvl, radiometry, tdi_stages=tdi_stages)
    options = dict(spacing=X, kernel=kernel, target=target, noise=sigma_n, method=method)
    gamma = _check_method(method, cls_gamma, scene_power)
    if method == "cls":
        options["cls_gamma"] = 1.0 / (snr * _laplacian(0.5 / X, 0.0, X)) ** 2 if math.isnan(gamma) else gamma
    else:
        options["scene_power"] = (snr ** 2 * sigma_n ** 2 * sensor.sampling_cell_area if scene_power is None
                                  else positive("scene_power", scene_power))
    # the flat field: the same block (every array of a staggered focal plane), noisy, back in charge units
    q, pos = _flat_field(sensor, lvl, radiometry, lines=N, detectors=M, tdi_stages=tdi_stages, seed=seed)
    flat = restore(q, pos, sensor, **options)
    noise = _check_noise(flat, q, level=lvl, sample_noise=sigma_n)
    if directions is None:   # off rows; with the exact kernel also off the aliases the edge's mean leaves
        from pushbroom.measure.verify import _ROI_FRACTION

        length = _ROI_FRACTION * n * p   # the ROI's extent along an edge: at least its side
        alias = None if kernel != "exact" else (
            lambda nang: _alias_error(flat._chain, nang, length, sigma=sg * p))
        used, skipped = _default_directions(sensor, alias=alias)
    edges = []
    for phi in used:
        charge, positions = _edge_samples(sensor, phi, size=n, sigma=sg * p, pixel_size=p, lines=N, detectors=M)
        edges.append(_check_edge(restore(charge, positions, sensor, **options), phi, sigma=sg * p))
    prod = flat
    return RestoreReport(sensor=sensor, kernel=kernel, spacing=X, target=target,
                         noise_gain=prod.noise_gain, size=n, sigma=sg * p,
                         skipped=skipped, edges=tuple(edges), noise=noise, method=method,
                         cls_gamma=options.get("cls_gamma", math.nan))
