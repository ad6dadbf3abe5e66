"""Weighted half-plane spectra, the transfer function, and the series on the grid.

Part of the spectral machinery of the exact simulator (the stable contract
is stated in `pushbroom.simulation._engine.fourier`).  This module holds:

- :class:`IndexBox`, :class:`HalfSpectrum`: a block of frequency indices and
  the weighted half-plane coefficients of a real periodic scene;
- :func:`half_spectrum`, :func:`full_box`, :func:`period_shape_for`: the
  coefficients of an image (periodic or half-sample-symmetric period);
- :func:`guard_extent`, :func:`guard_box`: the block that holds the open
  guard cell (eq. (13));
- :func:`apply_transfer`, :func:`transfer_grid`: H(w) of eqs. (18)-(19) as
  separable factors;
- :func:`grid_series`: the series at the pixel centres of the input grid
  (eq. (14) with the guard);
- the phase helpers (``_frac``, ``_cis``, ``_axis_aligned``) and the
  tolerance ``_AXIS_TOL`` shared by the other modules of the engine; the
  thread count and block sizes come with the run
  (`pushbroom.simulation._engine.resources`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.fft as sfft

from pushbroom.sensor import Sensor
from pushbroom.simulation._engine import fft as _fft
from pushbroom.theory import _cells
from pushbroom.simulation._engine.resources import block_elements, workers

__all__ = [
    "HalfSpectrum",
    "IndexBox",
    "full_box",
    "period_shape_for",
    "half_spectrum",
    "guard_box",
    "guard_extent",
    "apply_transfer",
    "transfer_grid",
    "grid_series",
]


#: A lattice-vector component below this fraction of the vector's length is
#: taken as zero when choosing the separable chirp-z path (cos 90 deg in
#: floating point is 6e-17; the resulting phase error is ~1e-13 of a cycle).
_AXIS_TOL = 1e-13

#: Coefficients per block of `apply_transfer`, the blocks shared among the
#: cores (the sincs' sines are bound by the CPU; a block of 2^17 stays in the
#: cache): guard on, reflect, 4096^2 float32, best of 7 in one process, the
#: whole run 0.49 -> 0.43 s along x and 0.58 -> 0.46 s rotated.
_APPLY_BLOCK = 1 << 17


@dataclass(frozen=True)
class IndexBox:
    """A block of integer frequency indices: rows ``ky0 .. ky0+ny-1``, columns ``kx0 .. kx0+nx-1``."""

    ky0: int
    ny: int
    kx0: int
    nx: int

    def intersect(self, other: "IndexBox") -> "IndexBox":
        """The common part of two boxes (may be empty: ``ny`` or ``nx`` 0)."""
        y0 = max(self.ky0, other.ky0)
        y1 = min(self.ky0 + self.ny, other.ky0 + other.ny)
        x0 = max(self.kx0, other.kx0)
        x1 = min(self.kx0 + self.nx, other.kx0 + other.nx)
        return IndexBox(y0, max(0, y1 - y0), x0, max(0, x1 - x0))


@dataclass(frozen=True)
class HalfSpectrum:
    """Weighted half-plane coefficients of a real periodic scene (see module docstring).

    Attributes
    ----------
    coeffs : (ny, nx) ndarray of complex64 or complex128
        ``S[a, b]`` for ``ky = ky0 + a``, ``kx = kx0 + b``.
    ky0, kx0 : int
        Index of the first row / column.
    period_shape : (int, int)
        ``(Py, Px)``: the period in input pixels.
    pixel_size : float
        ``p``, length unit per input pixel.
    """

    coeffs: np.ndarray
    ky0: int
    kx0: int
    period_shape: tuple
    pixel_size: float

    @property
    def box(self) -> IndexBox:
        ny, nx = self.coeffs.shape
        return IndexBox(self.ky0, ny, self.kx0, nx)

    def frequencies(self):
        """``(wy, wx)``: 1-D frequencies of the rows and columns, cycles per length unit."""
        ny, nx = self.coeffs.shape
        Py, Px = self.period_shape
        p = self.pixel_size
        wy = (self.ky0 + np.arange(ny)) / (Py * p)
        wx = (self.kx0 + np.arange(nx)) / (Px * p)
        return wy, wx


def _complex_dtype(dtype) -> np.dtype:
    return np.dtype(np.complex64) if np.dtype(dtype) == np.float32 else np.dtype(np.complex128)


def _real_dtype(cdtype) -> np.dtype:
    return np.dtype(np.float32) if np.dtype(cdtype) == np.complex64 else np.dtype(np.float64)


def period_shape_for(shape, boundary: str) -> tuple:
    """The period ``(Py, Px)`` of the scene an ``(H, W)`` image stands for."""
    H, W = shape[:2]
    return (H, W) if boundary == "periodic" else (2 * H, 2 * W)


def full_box(shape, boundary: str) -> IndexBox:
    """Every index of the half plane that can carry a coefficient.

    Periodic ``(H, W)``: rows ``-(H//2) .. H//2`` (for even ``H`` both Nyquist
    rows ``-H/2`` and ``+H/2``), columns ``0 .. W//2``.  Reflect (period
    ``2H x 2W``, whose Nyquist row and column vanish): rows ``-(H-1) .. H-1``,
    columns ``0 .. W-1``.
    """
    H, W = shape[:2]
    if boundary == "periodic":
        return IndexBox(-(H // 2), 2 * (H // 2) + 1, 0, W // 2 + 1)
    return IndexBox(-(H - 1), 2 * H - 1, 0, W)


def reflect_weights(kx, H, W) -> np.ndarray:
    """The reflect half plane's weights along ``kx`` (float64): the DCT-II's normalisation
    ``1 / (4 H W)``, twice for ``kx > 0`` (the column ``-kx`` folded onto ``kx``)."""
    return np.where(np.asarray(kx) > 0, 2.0, 1.0) / (4 * H * W)


def _periodic_weights(ky, kx, H, W):
    """Half-plane weights that make ``Re sum S e(.)`` equal ``Re`` of the fftfreq sum.

    The full DFT sum over numpy ``fftfreq`` indices K is real only after
    ``Re``; ``Re sum_K t(k) = sum_k t(k) (1_K(k) + 1_{-K}(k)) / 2`` because
    ``t(-k) = conj t(k)`` (real image, ``H(-w) = conj H(w)``).  Folding onto
    ``kx >= 0`` doubles ``kx > 0``.
    """
    ky = np.asarray(ky)[:, None]
    kx = np.asarray(kx)[None, :]

    def in_k(k, n):  # fftfreq index set: -(n//2) .. (n-1)//2
        return (k >= -(n // 2)) & (k <= (n - 1) // 2)

    w = 0.5 * ((in_k(ky, H) & in_k(kx, W)).astype(float) + (in_k(-ky, H) & in_k(-kx, W)))
    return np.where(kx > 0, 2.0 * w, w)


def _apply_periodic_weights(S, ky, kx, H, W, *, interior: bool = True):
    """S *= _periodic_weights / (H W), touching the special rows and columns only.

    With ``interior=False`` the common factor of the interior is left out
    and returned, for a caller that folds it into a 1-D factor of its own
    (then ``S`` is right once multiplied by it); otherwise returns 1.
    """
    rdt = S.real.dtype
    inner = _periodic_weights(ky[1:2] if ky.size > 2 else ky[:1], kx[1:2] if kx.size > 2 else kx[:1], H, W)
    base = float(inner[0, 0]) if ky.size > 2 and kx.size > 2 else None
    if base is None:
        S *= (_periodic_weights(ky, kx, H, W) / (H * W)).astype(rdt)
        return 1.0
    if interior:
        S *= rdt.type(base / (H * W))
    for rows in (slice(0, 1), slice(-1, None)):
        S[rows] *= (_periodic_weights(ky[rows], kx, H, W) / base).astype(rdt)
    for cols in (slice(0, 1), slice(-1, None)):
        S[1:-1, cols] *= (_periodic_weights(ky[1:-1], kx[cols], H, W) / base).astype(rdt)
    return 1.0 if interior else base / (H * W)


def half_spectrum(image, *, boundary: str = "periodic", pixel_size: float = 1.0, box: IndexBox | None = None) -> HalfSpectrum:
    """Weighted half-plane series of the scene that a 2-D image stands for.

    Parameters
    ----------
    image : (H, W) ndarray of float32 or float64
        One band; float32 gives complex64 coefficients, float64 complex128.
    boundary : {"periodic", "reflect"}
        ``"periodic"``: the image is one period.  ``"reflect"``: the
        half-sample-symmetric extension (period ``2H x 2W``, continuous at the
        borders) is the period; its spectrum comes from a DCT-II of the image.
    pixel_size : float
        ``p``, length unit per pixel (only recorded).
    box : IndexBox, optional
        Return only this block (clipped to :func:`full_box`).

    Returns
    -------
    HalfSpectrum

    Notes
    -----
    Periodic: with ``F = rfft2(image)``, ``S[ky, kx] = w(ky, kx) F[ky mod H, kx] / (H W)``
    with the weights of ``_periodic_weights`` (1/2 on the Nyquist rows of an
    even ``H``, 2 inside the half plane, and for even ``W`` the Nyquist column
    ``kx = W/2`` carrying the rows ``-H/2+1 .. H/2``), so that the series equals
    ``Re (1/HW) sum_k F_k exp(i 2 pi w_k . r)`` over numpy ``fftfreq`` indices.

    A box narrower than the half plane is computed as a pruned transform:
    along x for every row, then along y only for the box's columns.

    Reflect: the symmetric extension of length ``2N`` has DFT
    ``Y_k = exp(i pi k / 2N) X_k`` with ``X`` the (unnormalised) DCT-II, so
    ``S[ky, kx] = w exp(i pi (ky/2H + kx/2W)) X[|ky|, kx] / (4 H W)``, ``w = 1``
    at ``kx = 0`` and 2 elsewhere.

    Examples
    --------
    >>> img = np.arange(12.0).reshape(3, 4)
    >>> s = half_spectrum(img)
    >>> round(float(s.coeffs[s.coeffs.shape[0] // 2, 0].real), 12)   # the mean
    5.5
    """
    img = np.asarray(image)
    H, W = img.shape
    cdtype = _complex_dtype(img.dtype)
    fb = full_box(img.shape, boundary)
    box = fb if box is None else box.intersect(fb)
    ky = box.ky0 + np.arange(box.ny)
    kx = box.kx0 + np.arange(box.nx)
    if box.ny == 0 or box.nx == 0:
        return HalfSpectrum(np.zeros((box.ny, box.nx), cdtype), box.ky0, box.kx0, period_shape_for(img.shape, boundary), pixel_size)
    cols = slice(box.kx0, box.kx0 + box.nx)
    pruned = box.nx < fb.nx      # transform along y only the columns kept
    if boundary == "periodic":
        if pruned:
            F = sfft.fft(sfft.rfft(img, axis=1, workers=workers())[:, cols], axis=0, overwrite_x=True, workers=workers())
            cols = slice(0, box.nx)
        else:
            F = sfft.rfft2(img, workers=workers())
        rows = np.mod(ky, H)
        if box == fb:
            # ky = -(H//2) .. H//2: rows H - H//2 .. H-1 then 0 .. H//2
            S = np.concatenate([F[H - H // 2 :], F[: H // 2 + 1]], axis=0) if H > 1 else F.copy()
        else:
            S = F[rows, cols]
        del F
        _apply_periodic_weights(S, ky, kx, H, W)
    else:
        if pruned:
            X = sfft.dct(sfft.dct(img, type=2, axis=1, workers=workers())[:, cols], type=2, axis=0,
                         overwrite_x=True, workers=workers())
            cols = slice(0, box.nx)
        else:
            X = sfft.dctn(img, type=2, workers=workers())
        S = np.empty((box.ny, box.nx), cdtype)
        px = np.exp(1j * np.pi * kx / (2 * W)) * reflect_weights(kx, H, W)
        step = max(1, block_elements() // max(1, box.nx))
        for a0 in range(0, box.ny, step):
            a1 = min(box.ny, a0 + step)
            kyb = ky[a0:a1]
            py = np.exp(1j * np.pi * kyb / (2 * H))
            blk = X[np.abs(kyb), cols]
            S[a0:a1] = blk * (py[:, None] * px[None, :]).astype(cdtype)
        del X
    return HalfSpectrum(np.ascontiguousarray(S, dtype=cdtype), box.ky0, box.kx0, period_shape_for(img.shape, boundary), float(pixel_size))


def guard_extent(sensor: Sensor, guard_cell: str = "parallelogram") -> tuple:
    """``(|wx|max, |wy|max)``: half-widths of the guard cell's bounding box, cycles per length.

    The open cell ``|w.r1| < 1/2, |w.r2| < 1/2`` is the parallelogram with
    corners ``(+-w1 +- w2) / 2``; ``guard_cell="voronoi"``: the Voronoi
    cell's corners (docs/theory.md sec. 9).

    Examples
    --------
    >>> s = Sensor(2.0, 2.0, 2.0, 1.0, 4.0, 4.0)
    >>> [round(e, 12) for e in guard_extent(s)]
    [0.25, 0.125]
    """
    if guard_cell == "voronoi":
        return _cells.extent(_cells.voronoi(*sensor.sampling_reciprocal_vectors))
    w1, w2 = sensor.sampling_reciprocal_vectors
    ex = 0.5 * (abs(w1[0]) + abs(w2[0]))
    ey = 0.5 * (abs(w1[1]) + abs(w2[1]))
    return float(ex), float(ey)


def guard_box(sensor: Sensor, period_shape, pixel_size: float, guard_cell: str = "parallelogram") -> IndexBox:
    """Half-plane index block that contains the open guard cell (eq. (13)).

    Parameters
    ----------
    sensor : Sensor
    period_shape : (int, int)
        ``(Py, Px)``, the period in pixels.
    pixel_size : float
        ``p``, in the sensor's length unit.
    guard_cell : {"parallelogram", "voronoi"}, default "parallelogram"

    Returns
    -------
    IndexBox
        Rows ``-Ky .. Ky`` and columns ``0 .. Kx`` with ``K = floor(extent * P p)``:
        every frequency ``k / (P p)`` of the open cell lies inside (the box may
        hold a few indices outside the cell, where H(w) with the guard is 0).

    Examples
    --------
    >>> s = Sensor(4.0, 4.0, 4.0, 1.0, 4.0, 4.0)
    >>> guard_box(s, (64, 64), 1.0)
    IndexBox(ky0=-8, ny=17, kx0=0, nx=9)
    """
    ex, ey = guard_extent(sensor, guard_cell)
    Py, Px = period_shape
    kx = int(math.floor(ex * Px * pixel_size * (1 + 1e-12)))
    ky = int(math.floor(ey * Py * pixel_size * (1 + 1e-12)))
    return IndexBox(-ky, 2 * ky + 1, 0, kx + 1)


def apply_transfer(spec: HalfSpectrum, sensor: Sensor, *, guard: bool,
                   guard_cell: str = "parallelogram") -> HalfSpectrum:
    """Multiply the coefficients in place by ``theory.transfer(sensor, w, guard=guard, guard_cell=guard_cell)``.

    Returns `spec` itself.  H is applied in row blocks (bounded memory) as
    the factors of :func:`transfer_grid`, in the coefficients' precision.
    """
    S = spec.coeffs
    if S.size == 0:
        return spec
    wy, wx = spec.frequencies()
    step = max(1, _APPLY_BLOCK // S.shape[1])

    def weigh(a0):
        blk = S[a0:a0 + step]
        for f in _transfer_factors(sensor, wy[a0:a0 + step], wx, guard=guard, dtype=S.dtype, guard_cell=guard_cell):
            blk *= f

    _fft.on_cores(weigh, range(0, S.shape[0], step))
    return spec


def _sinc(u):
    """sin(pi u) / (pi u), computed in place on a fresh array `u` (1 at u = 0).

    ``pi u`` is shifted by 1e-30 (below the rounding of any nonzero ``pi u``
    here, which is at least ``pi / P`` for a period of P pixels), so that
    ``u = 0`` gives ``sin(1e-30) / 1e-30 = 1`` with no test.
    """
    u *= np.pi
    u += 1e-30
    out = np.sin(u)
    out /= u
    return out


def _sinc_axis(d):
    """The axis a factor ``sinc(length (wx d[0] + wy d[1]))`` varies along: "x", "y" or "2d"."""
    L = math.hypot(d[0], d[1])
    if abs(d[1]) <= _AXIS_TOL * L:
        return "x"
    if abs(d[0]) <= _AXIS_TOL * L:
        return "y"
    return "2d"


def _sinc_1d_or_2d(length, d, wy, wx, rdt, transposed: bool = False):
    """sinc(length * (wx d[0] + wy d[1])) as (ny, 1), (1, nx) or (ny, nx); `transposed`: (x, y) layout."""
    ycol, xrow = _layout(transposed)
    axis = _sinc_axis(d)
    if axis == "x":
        return xrow(_sinc(((length * d[0]) * wx).astype(rdt)))
    if axis == "y":
        return ycol(_sinc(((length * d[1]) * wy).astype(rdt)))
    # pi rides on the 1-D terms; the shift of `_sinc` goes on the sum (the terms may cancel exactly)
    u = np.add(xrow((np.pi * (length * d[0]) * wx).astype(rdt)), ycol((np.pi * (length * d[1]) * wy).astype(rdt)))
    u += 1e-30
    out = np.sin(u)
    out /= u
    return out


def _layout(transposed: bool):
    """Two functions that place a y vector and an x vector on the axes of a (y, x) or (x, y) array."""
    if transposed:
        return (lambda a: a[None, :]), (lambda a: a[:, None])
    return (lambda a: a[:, None]), (lambda a: a[None, :])


def _transfer_factors(sensor: Sensor, wy, wx, *, guard: bool, dtype, guard_cell: str = "parallelogram",
                      transposed: bool = False, skip_y: bool = False, phases: bool = True):
    """Factors whose product (broadcast to ``(ny, nx)``) is H: phases, sincs, guard, extras.

    With `transposed` they are laid out ``(x, y)``: broadcast to ``(nx, ny)``
    (the 2-D ones made in that layout, so that a product with a block of
    that layout runs along memory).  With `skip_y` the factors that depend
    on ``wy`` alone are left out (`y_factor` gives their product, for a caller
    that keeps it from block to block).  With ``phases=False`` the smear's
    phase ``exp(-i pi w.v tau)`` is left out, a factor with a centre gives
    its ``even_transfer`` and the others come real: for a sensor with
    `real_kernel`, H without the phase of `kernel_centre`, all real.
    """
    cdt = np.dtype(dtype)
    rdt = _real_dtype(cdt)
    wy = np.asarray(wy, dtype=np.float64)
    wx = np.asarray(wx, dtype=np.float64)
    vt = sensor.smear_vector
    i, j = sensor.array_direction, sensor.cross_direction
    ycol, xrow = _layout(transposed)
    out = []
    if phases:
        if not skip_y:
            out.append(ycol(_cis(-0.5 * vt[1] * wy, cdt)))     # exp(-i pi w.v tau), one phase per axis
        out.append(xrow(_cis(-0.5 * vt[0] * wx, cdt)))         # (float32 sincos for complex64)
    # the smear's sinc times the apertures' 2-D ones; the apertures' 1-D sincs apart (cheap on their own)
    apertures = ((sensor.aperture_length, i), (sensor.aperture_width, j))
    amp = None if (skip_y and _sinc_axis(vt) == "y") else _sinc_1d_or_2d(1.0, vt, wy, wx, rdt, transposed)
    for length, d in apertures:
        axis = _sinc_axis(d)
        if axis == "y" and skip_y:
            continue
        f = _sinc_1d_or_2d(length, d, wy, wx, rdt, transposed)
        if axis != "2d":
            out.append(f)
        else:
            amp = f if amp is None else amp * f
    if amp is not None:
        out.append(amp)
    gx, gy = xrow(wx), ycol(wy)
    if guard and guard_cell == "voronoi":
        cell = _cells.voronoi(*sensor.sampling_reciprocal_vectors)
        out.append(_cells.inside(cell, gx, gy).astype(rdt))
    elif guard:
        r1, r2 = sensor.sampling_vectors
        inside = _cells.in_parallelogram(gx * r1[0] + gy * r1[1], gx * r2[0] + gy * r2[1])   # as theory's
        out.append(inside.astype(rdt))
    for f in sensor.factors:
        g = np.broadcast_arrays(gx, gy)
        if phases:
            out.append(np.asarray(f.transfer(*g)).astype(cdt, copy=False))
        else:   # without its phase: a factor with a centre gives its even part
            t = f.even_transfer(*g) if _centred(f) else f.transfer(*g)
            out.append(np.asarray(t).astype(rdt, copy=False))
    return out


def _centred(factor) -> bool:
    """Whether an extra factor gives its kernel's centre and its real transfer about it."""
    return hasattr(factor, "centre") and hasattr(factor, "even_transfer")


def real_kernel(sensor: Sensor) -> bool:
    """Whether the guard-off H is real once the phase ``exp(-i 2 pi w.c)`` of `kernel_centre` is taken out.

    The apertures' and the smear's sincs are real; so is an extra factor
    whose transfer is real-valued (optics, blur: an even kernel) or that
    gives its own centre and real part (``centre`` and ``even_transfer``:
    TDI).  A real H is the transform of a kernel that is point-symmetric
    about `kernel_centre`.
    """
    w = np.array([0.0, 0.1, -0.23])
    return all(_centred(f) or not np.iscomplexobj(np.asarray(f.transfer(w, w[::-1]))) for f in sensor.factors)


def kernel_centre(sensor: Sensor) -> np.ndarray:
    """The point (image frame, length unit) a guard-off sample's kernel is symmetric about, for a
    sensor with `real_kernel`: the smear's middle ``v tau / 2`` plus each factor's ``centre``."""
    c = 0.5 * np.asarray(sensor.smear_vector, dtype=float)
    for f in sensor.factors:
        if _centred(f):
            c = c + np.asarray(f.centre, dtype=float)
    return c


def y_factor(sensor: Sensor, wy, *, dtype, transposed: bool = False):
    """The product of H's factors that depend on ``wy`` alone (`_transfer_factors` with ``skip_y``
    leaves them out): ``(ny, 1)``, or ``(1, ny)`` with `transposed`."""
    cdt = np.dtype(dtype)
    rdt = _real_dtype(cdt)
    wy = np.asarray(wy, dtype=np.float64)
    vt = sensor.smear_vector
    ycol, _ = _layout(transposed)
    f = _cis(-0.5 * vt[1] * wy, cdt)
    none = np.zeros(0)
    for length, d in ((1.0, vt), (sensor.aperture_length, sensor.array_direction),
                      (sensor.aperture_width, sensor.cross_direction)):
        if _sinc_axis(d) == "y":
            f *= _sinc_1d_or_2d(length, d, wy, none, rdt).ravel()
    return ycol(f)


def transfer_grid(sensor: Sensor, wy, wx, *, guard: bool, dtype=np.complex128):
    """``theory.transfer`` on the grid ``wy[:, None] x wx[None, :]``, fast.

    Parameters
    ----------
    sensor : Sensor
    wy, wx : 1-D array_like
        Frequencies of the rows and columns, cycles per length unit.
    guard : bool
        Include the open guard cell.
    dtype : complex64 or complex128
        Precision of the result (and of the sinc factors).

    Returns
    -------
    (ny, nx) ndarray of `dtype`

    Notes
    -----
    Same eqs. (18)-(19) as `theory.transfer`, with the separable parts done
    in 1-D: the phase ``exp(-i pi w.v tau)`` is an outer product; the
    aperture sincs are 1-D when **i** lies along an axis.  The guard test
    uses the same float64 arithmetic as `theory.in_guard_cell`, so the two
    agree on which frequencies are inside the cell.

    Examples
    --------
    >>> from pushbroom import theory
    >>> s = Sensor(2.0, 2.0, 1.5, 1.0, 1.0, 2.0, scan_angle=60, array_angle=20)
    >>> wy, wx = np.linspace(-0.3, 0.3, 5), np.linspace(0, 0.3, 4)
    >>> h = transfer_grid(s, wy, wx, guard=True)
    >>> bool(np.allclose(h, theory.transfer(s, wx[None, :], wy[:, None])))
    True
    """
    cdt = np.dtype(dtype)
    h = np.ones((np.size(wy), np.size(wx)), cdt)
    for f in _transfer_factors(sensor, wy, wx, guard=guard, dtype=cdt):
        h *= f
    return h


# ---------------------------------------------------------------------------- phases and axes

def _frac(x):
    """x mod 1 in float64 (phases in cycles, reduced before exp for precision)."""
    x = np.asarray(x, dtype=np.float64)
    return x - np.floor(x)


def _cis(cycles, cdtype):
    """exp(i 2 pi cycles) from cycles reduced modulo 1 in float64.

    complex128: the exponential in float64.  complex64: the reduced angle in
    [0, 2 pi) rounded to float32 (an error below 4e-7 rad, within the
    float32 result's own rounding budget) and cos, sin in float32.
    """
    t = _frac(cycles)
    if np.dtype(cdtype) != np.complex64:
        return np.exp(2j * np.pi * t).astype(cdtype, copy=False)
    t = (2 * np.pi * t).astype(np.float32)
    out = np.empty(t.shape, np.complex64)
    np.cos(t, out=out.real)
    np.sin(t, out=out.imag)
    return out


def _axis_aligned(r):
    """0 if r lies along x, 1 if along y, None otherwise."""
    L = math.hypot(r[0], r[1])
    if abs(r[1]) <= _AXIS_TOL * L:
        return 0
    if abs(r[0]) <= _AXIS_TOL * L:
        return 1
    return None


# ---------------------------------------------------------------------------- on the grid

def _wrap_rows(S, k0, P):
    """Sum rows of ``S`` (indices ``k0 + a``) into ``P`` bins at ``(k0 + a) mod P``."""
    out = np.zeros((P,) + S.shape[1:], S.dtype)
    n = S.shape[0]
    a = 0
    while a < n:
        start = (k0 + a) % P
        length = min(n - a, P - start)
        out[start : start + length] += S[a : a + length]
        a += length
    return out


def grid_series(spec: HalfSpectrum, out_shape) -> np.ndarray:
    """The real series of `spec` at the pixel centres ``(col p, row p)`` of an image.

    Parameters
    ----------
    spec : HalfSpectrum
        Columns must satisfy ``0 <= kx <= Px // 2`` (a half-plane block).
    out_shape : (int, int)
        ``(H, W)`` with ``H <= Py`` and ``W <= Px``: rows ``0 .. H-1``, columns
        ``0 .. W-1`` of the period.

    Returns
    -------
    (H, W) ndarray of float32 or float64

    Raises
    ------
    ValueError
        If the block has columns outside ``0 <= kx <= Px // 2``.

    Notes
    -----
    A pruned inverse DFT: an inverse FFT of length ``Py`` along y for the
    block's columns only, then an ``irfft`` of length ``Px`` along x.  At
    pixel centres the Nyquist terms are exact (``exp(i pi row)`` is real), so
    this is eq. (14) with no approximation.

    Examples
    --------
    >>> img = np.random.default_rng(0).normal(size=(5, 6))
    >>> np.allclose(grid_series(half_spectrum(img), (5, 6)), img)
    True
    """
    S = spec.coeffs
    H, W = out_shape
    Py, Px = spec.period_shape
    rdtype = _real_dtype(S.dtype)
    if S.size == 0:
        return np.zeros((H, W), rdtype)
    if spec.kx0 < 0 or spec.kx0 + S.shape[1] - 1 > Px // 2:
        raise ValueError(f"grid_series needs 0 <= kx <= Px//2, got kx0={spec.kx0}, nx={S.shape[1]}")
    Z = _wrap_rows(S, spec.ky0, Py)
    G = sfft.ifft(Z, axis=0, norm="forward", overwrite_x=True, workers=workers())[:H]
    del Z
    kx = spec.kx0 + np.arange(S.shape[1])
    scale = np.where((kx == 0) | ((Px % 2 == 0) & (kx == Px // 2)), 1.0, 0.5).astype(rdtype)
    G *= scale
    return _real_pass_rows(G, kx, Px, W, rdtype)


def _real_pass_rows(G, kx, Px, W, rdtype, prepare=None):
    """``out[r, c] = sum_j G[r, j] e^{i 2 pi kx_j c / Px}`` (Re via irfft), rows in blocks.

    `G` already carries the irfft scaling (1 at bins 0 and Px/2, 1/2 elsewhere);
    bins ``0 <= kx <= Px//2``, repeated bins are added.  Row blocks bound the memory to
    the output plus one block of the length-``Px`` transform.
    """
    H = G.shape[0]
    kx = np.asarray(kx)
    # split the columns into runs whose bins are consecutive (+1 or -1 steps
    # of both column and bin): each run is one slice add, and repeated bins
    # (columns folded onto one frequency) fall in different runs
    runs = []
    n = kx.size
    j = 0
    while j < n:
        k = j + 1
        if k < n:
            d = kx[k] - kx[j]
            if d in (1, -1):
                while k + 1 < n and kx[k + 1] - kx[k] == d:
                    k += 1
                k += 1
        runs.append((j, k, int(kx[j]), int(kx[k - 1])))
        j = k
    out = np.empty((H, W), rdtype)
    step = max(1, block_elements() // (Px // 2 + 1))
    for r0 in range(0, H, step):
        r1 = min(H, r0 + step)
        Zx = np.zeros((r1 - r0, Px // 2 + 1), G.dtype)
        Gb = G[r0:r1]
        if prepare is not None:
            prepare(Gb, r0, r1)
        for j, k, t0, t1 in runs:
            if t1 >= t0:
                Zx[:, t0 : t1 + 1] += Gb[:, j:k]
            else:
                Zx[:, t1 : t0 + 1] += Gb[:, j:k][:, ::-1]
        out[r0:r1] = sfft.irfft(Zx, n=Px, axis=1, norm="forward", overwrite_x=True, workers=workers())[:, :W]
    return out
