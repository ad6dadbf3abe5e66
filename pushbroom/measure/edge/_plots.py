"""Figures of a whole-image edge survey (`pushbroom.edge.measure_edges`).

* `survey_overview`: the image with every measured edge's band outlined,
  numbered and coloured by its MTF50, and the rejected edges marked.
* `survey_directions`: MTF50 against the direction of each edge's normal,
  with the pre-sampling theory beside it when a sensor is given.

matplotlib is imported when a figure is made (the Agg backend: no display).
"""

from __future__ import annotations

import math

import numpy as np

from pushbroom.measure._crossing import first_below

__all__ = ["survey_overview", "survey_directions"]


def _figure(width, height):
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    return Figure(figsize=(width, height), dpi=100)


def _band_polygon(e):
    a, b = np.asarray(e.p0, float), np.asarray(e.p1, float)
    t = (b - a) / max(float(np.hypot(*(b - a))), 1e-300)
    n = np.array([-t[1], t[0]])
    h = e.half_width
    return np.array([a + h * n, b + h * n, b - h * n, a - h * n, a + h * n])


def survey_overview(image, survey, *, positions=None, pixel_size=1.0, title=None):
    """The image with the survey's edges outlined, numbered, coloured by MTF50.

    Parameters
    ----------
    image : (M, N) array_like
        The image the survey measured.
    survey : EdgeSurvey
        From `pushbroom.edge.measure_edges`.
    positions, pixel_size
        As given to the survey; the image is drawn in sample indices and the
        edges (in length units) are mapped back to them.
    title : str, optional

    Returns
    -------
    matplotlib.figure.Figure
    """
    from matplotlib import cm, colors

    V = np.asarray(image, dtype=float)
    rows, cols = V.shape
    if positions is None:
        o, r1, r2 = np.zeros(2), np.array([pixel_size, 0.0]), np.array([0.0, pixel_size])
    else:
        from pushbroom.measure.edge._numeric import _affine_fit

        o, r1, r2, _ = _affine_fit(np.asarray(positions, dtype=float))
    M = np.linalg.inv(np.column_stack([r1, r2]))

    def to_ij(xy):
        return (np.atleast_2d(xy) - o) @ M.T  # (col, row)

    aspect = rows / cols
    fig = _figure(7.0, max(3.0, 6.2 * aspect + 0.8))
    ax = fig.add_axes([0.06, 0.06, 0.78, 0.86])
    cax = fig.add_axes([0.87, 0.15, 0.025, 0.7])
    step = max(1, int(math.ceil(max(rows, cols) / 1024)))
    lo, hi = np.percentile(V[::step, ::step], [0.5, 99.5])
    ax.imshow(V[::step, ::step], cmap="gray", vmin=lo, vmax=hi if hi > lo else lo + 1,
              extent=(-0.5, cols - 0.5, rows - 0.5, -0.5), interpolation="nearest")
    m50 = np.array([e.result.mtf50 for e in survey.edges], dtype=float)
    finite = m50[np.isfinite(m50)]
    vmin, vmax = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
    if vmax - vmin < 0.02 * max(abs(vmax), 1e-300):  # equal MTF50s: a range of +-5 % about them
        mid = 0.5 * (vmin + vmax)
        vmin, vmax = 0.95 * mid, 1.05 * mid
    norm = colors.Normalize(vmin=vmin, vmax=vmax)
    cmap = cm.get_cmap("viridis") if hasattr(cm, "get_cmap") else __import__("matplotlib").colormaps["viridis"]
    for e, v in zip(survey.edges, m50):
        poly = to_ij(_band_polygon(e.edge))
        col = cmap(norm(v)) if math.isfinite(v) else (1.0, 0.2, 0.2, 1.0)
        ax.plot(poly[:, 0], poly[:, 1], "-", color=col, lw=1.4)
        c = to_ij(e.edge.center)[0]
        ax.text(c[0], c[1], str(e.id), color="k", fontsize=7, ha="center", va="center",
                bbox=dict(boxstyle="round,pad=0.15", fc=col, ec="none", alpha=0.85))
    for e in survey.rejected:
        seg = to_ij(np.array([e.p0, e.p1]))
        ax.plot(seg[:, 0], seg[:, 1], ":", color="tab:red", lw=1.0)
    ax.set_xlim(-0.5, cols - 0.5)
    ax.set_ylim(rows - 0.5, -0.5)
    ax.set_xlabel("column")
    ax.set_ylabel("row")
    unit = "cycles/px" if survey.unit == "px" else "cycles per length unit"
    cb = fig.colorbar(cm.ScalarMappable(norm=norm, cmap=cmap), cax=cax, label=f"MTF50 ({unit})")
    cb.formatter.set_useOffset(False)
    cb.update_ticks()
    ax.set_title(title or f"{len(survey.edges)} edges measured, {len(survey.rejected)} rejected (dotted red)",
                 fontsize=9)
    return fig


def survey_directions(survey, *, sensor=None, guard=True, title=None):
    """MTF50 of every measured edge against the direction of its normal.

    Parameters
    ----------
    survey : EdgeSurvey
    sensor : pushbroom.Sensor, optional
        Lattice samples of this sensor: its MTF50 along each direction
        (`pushbroom.theory.mtf_polar`, with or without the guard's rect) is
        drawn beside the measured points. The angle of the normal is then
        also read from the array direction (``normal - array_angle``).
    guard : bool, default True

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig = _figure(6.4, 3.8)
    ax = fig.add_axes([0.11, 0.14, 0.85, 0.76])
    ang = np.array([e.result.normal_angle % 180.0 for e in survey.edges], dtype=float)
    m50 = np.array([e.result.mtf50 for e in survey.edges], dtype=float)
    ax.plot(ang, m50, "o", ms=4, color="tab:blue", label="measured")
    for a, v, e in zip(ang, m50, survey.edges):
        if math.isfinite(v):
            ax.annotate(str(e.id), (a, v), textcoords="offset points", xytext=(3, 3), fontsize=6)
    if sensor is not None:
        from pushbroom import theory

        phis = np.linspace(0.0, 180.0, 181)
        f = np.linspace(0.0, 1.0, 2001) * float(np.max(theory.cutoff(sensor, phis))) * 2.0
        t50 = []
        for ph in phis:
            m = theory.mtf_polar(sensor, f, ph - sensor.array_angle, guard=guard)
            k = first_below(m)
            t50.append(f[k] if k else math.nan)
        ax.plot(phis, t50, "-", color="0.4", lw=1, label="theory (eq. (21)" + (", guard)" if guard else ")"))
    ax.set_xlim(0, 180)
    ax.set_xlabel("direction of the edge normal (deg, mod 180)")
    unit = "cycles/px" if survey.unit == "px" else "cycles per length unit"
    ax.set_ylabel(f"MTF50 ({unit})")
    ax.grid(True, lw=0.3)
    ax.legend(fontsize=7)
    ax.set_title(title or "MTF50 against edge direction", fontsize=9)
    return fig
