"""The ESF and the MTF of `pushbroom.edge.measure`: stages 3 and 5.

* **Stage 3, ESF** (`_fit_esf`): the edge-spread function of the samples
  within the window, from their signed distances to the fitted edge: a
  penalised cubic B-spline whose knots follow the phase coverage reached,
  or, when the projected positions fall on a uniform grid (the edge along a
  short lattice vector), the mean of the samples at each node. The edge
  line is then refined against that ESF (`_refine_line`, stage 3b).
* **Stage 5, MTF** (`_transfer`): the windowed LSF and the modulus of its
  Fourier transform, exact for the spline's derivative (no
  finite-difference or bin-width response to correct), with the
  estimator's noise power subtracted; MTF50 (`_mtf50`), the guard-cell
  cutoff along the normal (`_cell_cutoff`, docs/theory.md sec. 5) and the
  edge's angle to the lattice (`_edge_angle`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pushbroom.measure._crossing import first_below, level_crossing
from pushbroom.measure.edge._numeric import _RECORD, _dtft, _exp_tables, _phases, _tukey
from pushbroom.measure.edge._spline import (
    _PENALTY,
    _ldl_quadratic,
    _spline_eval,
    _spline_fit,
)
from pushbroom.measure.edge._stages import _within

#: Positions closer than this (times the sample spacing) are one phase.
_CLUSTER_TOL = 1e-5

#: Finest and coarsest B-spline knot spacing, in units of the sample spacing.
_KNOT_MIN = 1.0 / 8.0
_KNOT_MAX = 1.0 / 2.5

#: Frequencies of the MTF50 scan (`_mtf50`): ``linspace(0, fmax, 129)``.
_MTF50_SCAN = 129


@dataclass(frozen=True, **_RECORD)
class _ESF:
    """An ESF fitted to the projected samples (`_fit_esf`)."""

    method: str                 # "spline" or "degenerate"
    knot: float                 # knot spacing, or the degenerate grid spacing h
    position: np.ndarray        # knots (or grid nodes), length units
    value: np.ndarray           # the ESF there
    empty: int                  # empty knot intervals (grid nodes) inside the flat window
    step: float                 # smallest distinct gap between projected positions
    max_gap: float              # largest gap inside the flat window
    selected: np.ndarray        # (n,) bool: the samples used (inside the window)
    coef: np.ndarray | None = None      # spline coefficients (coefficient k centred at knot k - 1)
    factor: tuple | None = None         # LDL^T of the spline's normal matrix
    counts: np.ndarray | None = None    # samples per grid node (degenerate)

    def __call__(self, dd, *, derivative=False):
        """The ESF (or its slope, per length unit) at signed distances `dd`."""
        if self.method == "degenerate":
            if not derivative:
                return np.interp(dd, self.position, self.value)
            return np.interp(dd, self.position, np.gradient(self.value, self.position))
        out = _spline_eval(self.coef, self._knot_units(dd), derivative=derivative)
        return out / self.knot if derivative else out

    def _knot_units(self, dd):
        n_int = self.position.size - 1
        return np.clip((dd - self.position[0]) / self.knot, 0.0, n_int - 1e-9)

    def value_and_slope(self, dd):
        """``(self(dd), self(dd, derivative=True))``, the spline's knot positions found once."""
        if self.method == "degenerate":
            return self(dd), self(dd, derivative=True)
        u = self._knot_units(dd)
        return _spline_eval(self.coef, u), _spline_eval(self.coef, u, derivative=True) / self.knot


def _phase_regime(dd, flat, total, spacing, knot_min, inside=None):
    """Are the projected positions within the window on a uniform 1-D grid?

    `inside` may give ``_within(dd, total)``. Returns (degenerate, h,
    max_gap): h the smallest distinct gap, max_gap the largest gap inside
    the flat part.
    """
    inw = np.sort(dd[_within(dd, total) if inside is None else inside])
    gaps = np.diff(inw)
    tol = _CLUSTER_TOL * spacing
    distinct = gaps[gaps > tol]
    if distinct.size == 0:
        raise ValueError("edge too short: all samples project to one distance from the edge")
    hh = float(distinct.min())
    ratio = distinct / hh
    degenerate = hh > knot_min and bool(np.all(np.abs(ratio - np.round(ratio)) < 1e-3))
    central = inw[np.abs(inw) < flat]
    cg = np.diff(central)
    maxgap = float(cg.max()) if cg.size else float(distinct.max())
    return degenerate, hh, maxgap


def _fit_esf(S, d, win, knot_min):
    """Stage 3, ESF: the edge-spread function of the samples within the window.

    Degenerate phases (all projected positions on a uniform grid of spacing
    ``h``): the mean of the samples at each node (empty nodes interpolated).
    Otherwise a penalised least-squares cubic B-spline whose knot spacing is
    1.5 times the largest gap of the positions, within [`knot_min`,
    `_KNOT_MAX` p].
    """
    sel = _within(d, win.total)
    degenerate, hh, maxgap = _phase_regime(d, win.flat, win.total, S.spacing, knot_min, sel)
    ds, vs = d[sel], S.v[sel]
    if degenerate:
        ref = ds[np.argmin(np.abs(ds))]
        kk = np.round((ds - ref) / hh).astype(np.intp)
        kmin = kk.min()
        kk -= kmin
        cnt = np.bincount(kk)
        sums = np.bincount(kk, weights=vs)
        nodes = ref + (np.arange(cnt.size) + kmin) * hh
        have = cnt > 0
        e = np.interp(nodes, nodes[have], sums[have] / cnt[have])
        empty = int(np.sum(~have & (np.abs(nodes) < win.flat)))
        return _ESF(method="degenerate", knot=hh, position=nodes, value=e, empty=empty, step=hh,
                    max_gap=maxgap, selected=sel, counts=np.maximum(cnt, 1))
    knot = float(np.clip(1.5 * maxgap, knot_min, _KNOT_MAX * S.spacing))
    n_int = int(math.ceil(2.0 * win.total / knot))
    d0 = -0.5 * n_int * knot
    u = np.clip((ds - d0) / knot, 0.0, n_int - 1e-9)
    coef, counts, factor = _spline_fit(u, vs, n_int + 3, _PENALTY)
    centers = d0 + (np.arange(n_int) + 0.5) * knot
    empty = int(np.sum((counts[:n_int] == 0) & (np.abs(centers) < win.flat)))
    return _ESF(method="spline", knot=knot, position=d0 + np.arange(n_int + 1) * knot,
                value=_spline_eval(coef, np.arange(n_int + 1, dtype=float)), empty=empty, step=hh,
                max_gap=maxgap, selected=sel, coef=coef, factor=factor)


def _refine_line(S, phi, rho, d, esf, flat):
    """Stage 3b: one Gauss-Newton step of the edge line against the measured ESF.

    Minimises ``sum (v - ESF(d))^2`` over the samples within `flat` of the
    edge in the angle and the offset; the step is skipped when its 2 x 2
    system is ill-conditioned. Returns the new (phi, rho).
    """
    inner = _within(d, flat)
    e, g = esf.value_and_slope(d[inner])
    r = S.v[inner] - e
    tt = -math.sin(phi) * S.X[inner] + math.cos(phi) * S.Y[inner]
    j0, j1 = g * tt, -g
    a, b, c = float(j0 @ j0), float(j0 @ j1), float(j1 @ j1)
    # condition number of the symmetric 2 x 2 system from its eigenvalues
    mean, half = 0.5 * (a + c), math.hypot(0.5 * (a - c), b)
    lo_eig, hi_eig = mean - half, mean + half
    if lo_eig > 0 and hi_eig / lo_eig < 1e12:
        det = a * c - b * b
        g0, g1 = float(j0 @ r), float(j1 @ r)
        phi += (c * g0 - b * g1) / det
        rho += (a * g1 - b * g0) / det
    return phi, rho


@dataclass(frozen=True, **_RECORD)
class _Transfer:
    """The windowed LSF and its transform (`_transfer`)."""

    lsf_position: np.ndarray
    lsf: np.ndarray
    fold: float          # highest measurable frequency (inf unless degenerate)
    _mids: np.ndarray
    _diffs: np.ndarray   # windowed first differences of the ESF (coefficients)
    _wmid: np.ndarray
    _esf: _ESF
    _noise: float

    def __call__(self, f, *, debias=False, plain=None):
        """The MTF at frequencies `f`; `debias` subtracts the noise power.

        With `debias`, a list `plain` receives the MTF without the
        subtraction as well (the same transform: no second evaluation).
        """
        f = np.asarray(f, dtype=float)
        esf, diffs, mids, knot, noise = self._esf, self._diffs, self._mids, self._esf.knot, self._noise
        if esf.method == "degenerate":
            fold = self.fold
            if not debias:
                z2 = np.abs(_dtft(diffs, knot, f)) ** 2
            else:
                # z = sum_j c_j e_j with c_j = w_{j-1} ph_{j-1} - w_j ph_j (independent means)
                ph = _phases(mids.size, knot, f).T
                z2 = np.abs((ph * diffs).sum(axis=1)) ** 2
                ph *= self._wmid
                c = np.zeros((f.size, mids.size + 1), complex)
                c[:, 1:] += ph
                c[:, :-1] -= ph
                z2 = np.maximum(z2 - noise ** 2 * np.sum((c.real ** 2 + c.imag ** 2) / esf.counts, axis=1), 0.0)
            m = np.sqrt(z2) / abs(diffs.sum()) / np.abs(np.sinc(np.minimum(f, fold) * knot))
            return np.where(f <= fold * (1 + 1e-12), m, np.nan)
        s3 = np.sinc(f * knot) ** 3
        if not debias:
            z2 = np.abs(_dtft(diffs, knot, f) * s3) ** 2
        else:
            # var z = noise^2 g^H M^-1 g, g the map from coefficients to z(f):
            # g = s3 (w ph shifted down one row - w ph), s3 applied to the quadratic
            n = mids.size
            tables = _exp_tables(n, knot, f)   # one pair of tables for the transform and its noise
            z2 = np.abs(_dtft(diffs, knot, f, tables=tables) * s3) ** 2
            if plain is not None:
                plain.append(np.sqrt(z2) / abs(diffs.sum()))
            ph = _phases(n, knot, f, tables=tables)
            ph *= self._wmid[:, None]
            g = np.empty((n + 1, f.size), complex)
            np.negative(ph[0], out=g[0])
            np.subtract(ph[:-1], ph[1:], out=g[1:n])
            g[n] = ph[n - 1]
            del ph
            z2 = np.maximum(z2 - noise ** 2 * (s3 * s3) * _ldl_quadratic(esf.factor, g, overwrite=True), 0.0)
        return np.sqrt(z2) / abs(diffs.sum())


def _transfer(esf, win, contrast, noise):
    """Stage 5, MTF: window the LSF and transform it.

    Spline: the derivative of the ESF is a quadratic B-spline with
    coefficients ``c[k+1] - c[k]``; its transform is the DTFT of the windowed
    differences times ``sinc^3(f knot)``. Degenerate: the differences of the
    node means, divided by the difference filter's ``sinc(f h)``; frequencies
    above the fold ``1/(2h)`` are nan.
    """
    knot = esf.knot
    if esf.method == "degenerate":
        mids = 0.5 * (esf.position[1:] + esf.position[:-1])
        wmid = _tukey(mids, win.flat, win.taper)
        diffs = np.diff(esf.value) * wmid
        return _Transfer(lsf_position=mids, lsf=np.diff(esf.value) / (knot * contrast), fold=0.5 / knot,
                         _mids=mids, _diffs=diffs, _wmid=wmid, _esf=esf, _noise=noise)
    # coefficient k is the B-spline centred at knot k-1: the derivative's
    # quadratic B-spline of dc[k] = c[k+1] - c[k] is centred at d0 + (k - 1/2) knot
    dc = np.diff(esf.coef)
    mids = esf.position[0] + (np.arange(dc.size) - 0.5) * knot
    wmid = _tukey(mids, win.flat, win.taper)
    return _Transfer(lsf_position=esf.position, lsf=esf(esf.position, derivative=True) / contrast, fold=math.inf,
                     _mids=mids, _diffs=dc * wmid, _wmid=wmid, _esf=esf, _noise=noise)


def _mtf50(mtf_at, fmax, *, scan=None):
    """Lowest frequency in [0, fmax] where ``mtf_at`` falls to 0.5 (nan if none).

    A `_MTF50_SCAN`-point scan, then 33 points within the bracketing interval
    and linear interpolation (error ~ (df/32)^2). `scan` may give ``mtf_at``
    on the scan's grid ``linspace(0, fmax, _MTF50_SCAN)`` (computed otherwise).
    """
    coarse = np.linspace(0.0, fmax, _MTF50_SCAN)
    k = first_below(mtf_at(coarse) if scan is None else scan)
    if not k:  # none, or the first sample already: nothing brackets a fall to 0.5
        return math.nan
    fine = np.linspace(coarse[k - 1], coarse[k], 33)
    return level_crossing(fine, mtf_at(fine), at_start=float(fine[0]))


def _cell_cutoff(nvec, r1, r2):
    """Distance from the origin to the guard-cell edge ``|w.r1|, |w.r2| = 1/2`` along `nvec`."""
    return min(0.5 / max(abs(nvec @ r1), 1e-300), 0.5 / max(abs(nvec @ r2), 1e-300))


def _edge_angle(tdir, r1, r2):
    """Angle between the edge direction `tdir` and the nearer of r1 and r2, degrees."""
    ang = []
    for r in (r1, r2):
        c = abs(tdir @ r) / np.hypot(*r)
        ang.append(math.degrees(math.acos(min(1.0, c))))
    return float(min(ang))
