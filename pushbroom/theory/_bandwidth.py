"""The equivalent square bandwidth N_e of eq. (25) along one direction.

``N_e = int_0^inf MTF_phi(w)^2 dw`` (docs/theory.md sec. 5), from the
projected lengths ``a cos phi``, ``b sin phi`` and ``v tau cos(phi - theta)``
of eq. (21):

- `up_to_cutoff`: with the guard filter, composite Gauss-Legendre
  quadrature up to the cutoff;
- `parseval`: without it, the closed form from the line-spread function;
- `with_factors`: without it and with extra factors (optics, TDI), a
  quadrature whose tail comes from the closed form.

Depends on numpy only; `pushbroom.theory.equivalent_bandwidth` calls it.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

#: N_e with the guard filter on is integrated by composite Gauss-Legendre:
#: GL_NODES nodes per panel, at least GL_MIN_PANELS panels and one panel per
#: zero of the sinc product on [0, w_cut] (there are at most w_cut times the
#: sum of the projected lengths).  The integrand is analytic, so 32 nodes per
#: zero interval reach machine precision; the panel count follows the zeros
#: because b is not bounded by c and w_cut grows without bound on sheared
#: lattices (small sin(theta)).
GL_NODES = 32
GL_MIN_PANELS = 8

#: Width ratio below which the alternating sum of
#: `sum_of_uniforms_density_at_zero` is evaluated in exact rational
#: arithmetic: in floating point it cancels catastrophically when widths
#: differ by orders of magnitude (measured: relative error 3e-14 at ratio 0.1,
#: 1e-9 at 1e-4, and a wrong sign at 1e-5 with two small widths).
EXACT_RATIO = 0.1

#: Widths below this fraction of the largest are treated as deltas in the
#: Parseval form of N_e (relative change of N_e at most of the same order).
DELTA_RATIO = 1e-12

#: Without the guard filter and with extra factors, N_e is integrated
#: numerically over [0, NE_SPAN / L] (L the longest projected box), a
#: Gauss-Legendre panel per half-period of that box's sinc.  The remainder of
#: the three-box integral beyond that point is known in closed form (total
#: minus the part integrated); it is added weighted by the factors' |H|^2 at
#: the end point.  The remainder is about 1/(pi^2 NE_SPAN) of N_e, so even
#: where the factors do not decay the result is good to ~1e-6 relative.
NE_SPAN = 4000.0


def sum_of_uniforms_density_at_zero(widths: Sequence[float]) -> float:
    """Density at 0 of a sum of independent centred uniforms of the given widths.

    Exact alternating-sum formula for a sum of n uniforms on [-w_k/2, w_k/2]:
    f(0) = sum_eps (prod eps) (sum eps w / 2)_+^{n-1} / ((n-1)! prod w).
    Evaluated with `fractions.Fraction` (exactly, from the binary values of
    the widths) when the widths span more than a factor 1/EXACT_RATIO.
    """
    widths = [float(w) for w in widths if w > 0]
    n = len(widths)
    if n == 0:
        return math.inf
    if min(widths) < EXACT_RATIO * max(widths):
        from fractions import Fraction

        widths = [Fraction(w) for w in widths]
        zero, half = Fraction(0), Fraction(1, 2)
    else:
        zero, half = 0.0, 0.5
    total = zero
    for mask in range(1 << n):
        sign = 1
        shift = zero
        for k, wk in enumerate(widths):
            if mask >> k & 1:
                sign = -sign
                shift -= wk * half
            else:
                shift += wk * half
        if shift > 0:
            total += sign * shift ** (n - 1)
    return float(total / (math.factorial(n - 1) * math.prod(widths)))


def _widths(lengths: Sequence[float]) -> list[float]:
    """The absolute projected lengths ``|a cos phi|, |b sin phi|, |v tau cos(phi - theta)|``."""
    return [abs(float(x)) for x in lengths]


def up_to_cutoff(mtf_phi: Callable[[npt.NDArray[np.float64]], npt.NDArray[np.float64]], w_cut: float,
                 lengths: Sequence[float]) -> float:
    """``int_0^w_cut mtf_phi(w)^2 dw`` by composite Gauss-Legendre, a panel per zero of the sincs.

    `mtf_phi` is the response along the direction without the guard filter;
    `lengths` are the three projected lengths of eq. (21).
    """
    zeros = w_cut * sum(_widths(lengths))
    panels = max(GL_MIN_PANELS, int(math.ceil(zeros)))
    x, wt = np.polynomial.legendre.leggauss(GL_NODES)
    h = w_cut / panels
    w = (np.arange(panels)[:, None] + 0.5 * (x + 1.0)) * h
    return float(0.5 * h * np.sum(wt * mtf_phi(w) ** 2))


def parseval(lengths: Sequence[float]) -> float:
    """``int_0^inf |sinc(w la) sinc(w lb) sinc(w lvt)|^2 dw`` in closed form.

    Parseval: ``int_0^inf |H|^2 dw = (1/2) int lsf^2 dx``, lsf the
    convolution of three boxes; ``int lsf^2`` is the density at 0 of the sum
    of the six boxes (each box and its mirror).  Widths far below the largest
    act as deltas.
    """
    widths = _widths(lengths)
    big = max(widths)
    widths = [w for w in widths if w > DELTA_RATIO * big]
    return 0.5 * sum_of_uniforms_density_at_zero(widths + widths)


def with_factors(factors: Sequence[Any], direction: float, lengths: Sequence[float]) -> float:
    """N_e of the sinc product of eq. (21) times the extra `factors`, without the guard filter.

    `direction` is the image-frame direction of the frequency, degrees from
    +x (``phi + alpha``); see `NE_SPAN` for the quadrature and its tail.
    """
    la, lb, lvt = (float(x) for x in lengths)
    big = max(_widths(lengths))
    w_end = NE_SPAN / big
    panels = int(2 * NE_SPAN)
    x, wt = np.polynomial.legendre.leggauss(GL_NODES)
    h = w_end / panels
    total0 = parseval(lengths)
    ang = math.radians(direction)
    acc = acc0 = 0.0
    for start in range(0, panels, 1000):  # blocks keep memory small
        stop = min(panels, start + 1000)
        w = (np.arange(start, stop)[:, None] + 0.5 * (x + 1.0)) * h
        m0 = np.abs(np.sinc(w * lvt) * np.sinc(w * la) * np.sinc(w * lb)) ** 2
        f2 = np.ones_like(w)
        for f in factors:
            f2 = f2 * np.abs(f.transfer(w * math.cos(ang), w * math.sin(ang))) ** 2
        acc += 0.5 * h * float(np.sum(wt * m0 * f2))
        acc0 += 0.5 * h * float(np.sum(wt * m0))
    f_end = 1.0
    for f in factors:
        f_end *= float(np.abs(f.transfer(w_end * math.cos(ang), w_end * math.sin(ang)))) ** 2
    return acc + max(total0 - acc0, 0.0) * f_end
