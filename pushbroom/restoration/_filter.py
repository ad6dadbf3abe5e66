"""The linear chain of `pushbroom.restore`: its filter and the product's predicted transfer and noise gain.

The filter ``D = T S* / (|S|^2 + R)``, ``S = H K`` (``H`` of eqs.
(18)-(19) of docs/theory.md, guard off), with the regulariser ``R = N / P``
(Wiener) or ``R = gamma |L|^2`` (constrained least squares, ``L`` the
5-point Laplacian's transfer on the product grid); the product's transfer
``H K_c D_X`` and its noise gain ``sqrt(A int |K_c|^2 |D_X|^2)``, the same
for either regulariser: the module docstring of `pushbroom.restore` derives
them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pushbroom import theory
from pushbroom.restoration._kernels import _SPLINE_REACH, _kernel_value, kernel_transfer
from pushbroom.restoration._lattice import (
    _cell_area,
    _frequencies,
    _integer_basis,
    _reciprocal,
)
from pushbroom.sensor import Sensor
from pushbroom.theory import _cells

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
#: Deconvolution methods: the Wiener filter (a power-law scene spectrum) and
#: constrained least squares (a Laplacian smoothness prior; Hunt 1973).
METHODS: tuple[str, ...] = ("wiener", "cls")


def _laplacian(wx, wy, spacing):
    """``|L(w)|``: the transfer of the 5-point Laplacian ``[[0, 1, 0], [1, -4, 1], [0, 1, 0]]`` on the grid.

    ``4 sin^2(pi wx X) + 4 sin^2(pi wy X)`` (the stencil's DFT is its
    negative), in product pixels, so the CLS parameter ``gamma`` has no unit;
    periodic on the grid like ``D_X``.
    """
    return 4.0 * (np.sin(math.pi * spacing * np.asarray(wx, float)) ** 2
                  + np.sin(math.pi * spacing * np.asarray(wy, float)) ** 2)


@dataclass(frozen=True)
class _Chain:
    """The linear chain: sensor, resampling kernel, grid, filter (Wiener or CLS, `METHODS`)."""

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
    #: the regulariser (`METHODS`) and the CLS parameter (nan for Wiener)
    method: str = "wiener"
    gamma: float = math.nan

    @property
    def cell_area(self) -> float:
        """``A``: the cell of the samples' lattice."""
        return _cell_area(self.vectors)

    def lattice_coordinates(self, wx, wy):
        """``(w.r1', w.r2')``: image-frame frequencies in cycles per sample along each lattice vector."""
        r1, r2 = self.vectors
        return wx * r1[0] + wy * r1[1], wx * r2[0] + wy * r2[1]

    def kernel_response(self, wx, wy):
        """``K(w) = k(w.r1') k(w.r2')``: the resampling kernel's transfer (`kernel_transfer`)."""
        u1, u2 = self.lattice_coordinates(wx, wy)
        return kernel_transfer(self.kernel, u1) * kernel_transfer(self.kernel, u2)

    def system(self, wx, wy):
        """``S = H K``: the interpolant's transfer (complex)."""
        return theory.transfer(self.sensor, wx, wy, guard=False) * self.kernel_response(wx, wy)

    def fold(self, wx, wy):
        """`w` folded into the product grid's Nyquist square."""
        X = self.spacing
        return wx - np.floor(wx * X + 0.5) / X, wy - np.floor(wy * X + 0.5) / X

    def periodic_filter(self, wx, wy):
        """``D_X(w)``: the filter's response on the grid, `filter` at `w` folded into the Nyquist square."""
        fx, fy = self.fold(wx, wy)
        return self.filter(fx, fy)

    def regulariser(self, wx, wy):
        """``R`` of the filter's denominator (0 at w = 0): ``N / P`` (Wiener) or ``gamma |L|^2`` (CLS)."""
        if self.method == "cls":
            return self.gamma * _laplacian(wx, wy, self.spacing) ** 2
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
        """The open cell ``|w.r1'|, |w.r2'| < 1/2`` of the samples' lattice.

        A frequency within `theory._cells.EDGE_TOL` of an edge is outside, as
        in the guard filter (docs/theory.md sec. 3): rounding of ``w.r'`` does
        not decide whether a frequency on the edge (a periodogram's Nyquist
        bin, a commensurate grid's) passes.
        """
        return _cells.in_parallelogram(*self.lattice_coordinates(wx, wy))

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
        W = _reciprocal(self.vectors)      # rows w1', w2'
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

    def coincident_basis(self):
        """Columns ``b1, b2``: a basis, in the samples' reciprocal lattice coordinates, of the lattice ``C``
        that 0 and the `coincident` vectors generate."""
        W = _reciprocal(self.vectors)
        gens = [tuple(int(v) for v in np.rint(np.linalg.solve(W.T, g))) for g, _ in self.coincident()]
        return np.column_stack(_integer_basis(gens))

    def transfer(self, wx, wy):
        """The product's transfer at image-frame frequencies, as the grid samples see it.

        ``H(w) D_X(w) [K(w) + sum_g K(w + g) exp(2 pi i g.offset)]``, the sum
        over `coincident` replicas (none for the exact resampling or a grid
        that is not commensurate with the lattice: then ``H K D_X``).
        """
        wx = np.asarray(wx, float)
        wy = np.asarray(wy, float)
        h = theory.transfer(self.sensor, wx, wy, guard=False)
        return h * self.coincident_kernel(wx, wy) * self.periodic_filter(wx, wy)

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
        if not self.coincident():
            return self.kernel_response(wx, wy).astype(complex)
        Wr = _reciprocal(self.vectors)      # rows w1', w2'
        Cb = Wr.T @ self.coincident_basis()                         # columns: a basis of C (frequencies)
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
        W = _reciprocal(self.vectors)     # rows w1, w2
        acc = 0.0
        for i0 in range(0, n, _GAIN_ROWS):
            wx, wy = _frequencies(u[None, :], u[i0:i0 + _GAIN_ROWS, None], W)
            d2 = np.abs(self.periodic_filter(wx, wy)) ** 2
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
        W = _reciprocal(self.vectors)      # rows w1', w2'
        B = self.coincident_basis()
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
            wx, wy = _frequencies(uu1 + t1, uu2 + t2, W)
            k = self.coincident_kernel(wx, wy)
            acc += float(np.sum(np.abs(k) ** 2 * np.abs(self.periodic_filter(wx, wy)) ** 2))
        return math.sqrt(acc / (n * n))

