"""Straight segments of an image for `pushbroom.edge.find_edges`: detected and joined.

EDLines (`cv2.ximgproc`'s edge drawing) runs on an 8-bit copy of the band
normalised to its range (`_segments`); lattice samples are first resampled
onto a square grid of their spacing, so that the detector sees the scene
undistorted by the lattice's shear (`_lattice_segments`). Collinear pieces
with a short gap are joined into one edge (`_join`).
"""

from __future__ import annotations

import math

import numpy as np

from pushbroom.measure.edge._numeric import _percentiles

#: Segments at least this long (sample spacings) are kept from the detector;
#: shorter ones (texture) are not candidates at all.
_MIN_SEGMENT = 16.0
#: Two segments are one edge when their directions differ by less than this
#: (degrees), their lines are this close (spacings) and their gap is short.
_JOIN_ANGLE = 2.0
_JOIN_OFFSET = 1.5
_JOIN_GAP = 6.0


def _segments(V):
    """Straight segments (col0, row0, col1, row1) in index space: EDLines on an 8-bit copy."""
    import cv2

    sub = V[::4, ::4] if V.size > 65536 else V
    lo, hi = _percentiles(sub.ravel(), (0.5, 99.5))  # a sort: see _numeric._percentiles
    if not hi > lo:
        lo, hi = float(V.min()), float(V.max())
    if not hi > lo:
        return np.zeros((0, 4))
    img8 = _to_uint8(V, lo, hi)
    ed = cv2.ximgproc.createEdgeDrawing()
    params = cv2.ximgproc_EdgeDrawing_Params()
    params.GradientThresholdValue = 8
    params.MinLineLength = int(_MIN_SEGMENT)
    ed.setParams(params)
    ed.detectEdges(img8)
    lines = ed.detectLines()
    if lines is None or len(lines) == 0:
        return np.zeros((0, 4))
    return np.asarray(lines, dtype=float).reshape(-1, 4)


def _to_uint8(V, lo, hi):
    """``clip((V - lo) 255 / (hi - lo) + 1/2, 0, 255)`` as uint8, without an image-sized float temporary.

    Integers of up to 16 bits go through a lookup table of every code; other
    data is converted in blocks of rows.
    """
    scale = 255.0 / (hi - lo)
    if V.dtype.kind in "ui" and V.dtype.itemsize <= 2:
        info = np.iinfo(V.dtype)
        codes = np.arange(int(info.min), int(info.max) + 1, dtype=float)
        lut = np.clip((codes - lo) * scale + 0.5, 0, 255).astype(np.uint8)
        if info.min:  # signed: the offset code as the unsigned view with its top bit flipped
            unsigned = np.dtype(f"u{V.dtype.itemsize}")
            return lut[V.view(unsigned) ^ unsigned.type(-int(info.min))]
        return lut[V]
    out = np.empty(V.shape, np.uint8)
    step = max(1, 65536 // max(V.shape[1], 1))
    for r in range(0, V.shape[0], step):
        out[r:r + step] = np.clip((V[r:r + step] - lo) * scale + 0.5, 0, 255)
    return out


def _lattice_segments(fr):
    """Segments of lattice samples (physical end points): detected on a square grid.

    The samples are resampled (bilinear, `cv2.warpAffine`) onto a square
    grid of the lattice's spacing covering their positions, so that the
    detector sees the scene undistorted by the lattice's shear.
    """
    import cv2

    rows, cols = fr.V.shape
    corners = fr.to_xy(np.array([0, cols - 1, 0, cols - 1], float), np.array([0, 0, rows - 1, rows - 1], float))
    lo = corners.min(axis=0)
    size = np.ceil((corners.max(axis=0) - lo) / fr.spacing).astype(int) + 1
    if np.any(size > 8192):
        raise ValueError(f"the lattice spans {size[0]} x {size[1]} samples: too large for find_edges")
    # grid pixel (u, v) sits at lo + (u, v) spacing; its index (col, row) = M^-1 (pos - origin)
    Minv = np.linalg.inv(np.column_stack([fr.r1, fr.r2]))
    A = Minv * fr.spacing
    b = Minv @ (lo - fr.origin)
    warp = np.array([[A[0, 0], A[0, 1], b[0]], [A[1, 0], A[1, 1], b[1]]], dtype=np.float64)
    grid = cv2.warpAffine(fr.V.astype(np.float32), warp, (int(size[0]), int(size[1])),
                          flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP, borderMode=cv2.BORDER_REPLICATE)
    seg = _segments(np.asarray(grid, dtype=float))
    xy = np.column_stack([lo[0] + seg[:, 0] * fr.spacing, lo[1] + seg[:, 1] * fr.spacing,
                          lo[0] + seg[:, 2] * fr.spacing, lo[1] + seg[:, 3] * fr.spacing])
    # the grid's corners beyond the lattice hold its border samples replicated, whose streaks are no edges
    return _within_lattice(xy, Minv, fr.origin, (cols - 1, rows - 1), _MIN_SEGMENT * fr.spacing)


def _within_lattice(xy, Minv, origin, top, shortest):
    """Segments (physical end points, (N, 4)) cut to the lattice's samples; those left under `shortest` dropped.

    The samples span the box ``0 <= col <= top[0], 0 <= row <= top[1]`` in
    index space (``(col, row) = Minv (x - origin)``): each segment is cut to
    its stretch inside that box.
    """
    a, b = xy[:, :2], xy[:, 2:]
    ia, ib = (a - origin) @ Minv.T, (b - origin) @ Minv.T
    d = ib - ia
    t0, t1 = np.zeros(len(xy)), np.ones(len(xy))
    for k in range(2):
        moving = d[:, k] != 0.0
        with np.errstate(divide="ignore", invalid="ignore"):
            ta, tb = -ia[:, k] / d[:, k], (top[k] - ia[:, k]) / d[:, k]
        inside = (ia[:, k] >= 0.0) & (ia[:, k] <= top[k])
        t0 = np.maximum(t0, np.where(moving, np.minimum(ta, tb), np.where(inside, 0.0, np.inf)))
        t1 = np.minimum(t1, np.where(moving, np.maximum(ta, tb), np.where(inside, 1.0, -np.inf)))
    out = np.concatenate([a + t0[:, None] * (b - a), a + t1[:, None] * (b - a)], axis=1)
    keep = (t1 > t0) & (np.hypot(*(out[:, 2:] - out[:, :2]).T) >= shortest)
    return out[keep]


def _join(seg, spacing):
    """Join collinear, nearly touching segments (physical end points, (N, 4)).

    Candidate pairs are screened at once (direction, offset of the lines,
    gap along them); joined pairs are merged until none is left.
    """
    seg = np.asarray(seg, dtype=float).reshape(-1, 4)
    cos_tol = math.cos(math.radians(_JOIN_ANGLE))
    while len(seg) > 1:
        a, b = seg[:, :2], seg[:, 2:]
        dv = b - a
        L = np.hypot(dv[:, 0], dv[:, 1])
        t = dv / L[:, None]
        n = np.column_stack([-t[:, 1], t[:, 0]])
        cosang = np.abs(t @ t.T)
        # offsets of j's end points from i's line, and j's extent along i
        off0 = np.abs(np.einsum("ik,ijk->ij", n, a[None, :, :] - a[:, None, :]))
        off1 = np.abs(np.einsum("ik,ijk->ij", n, b[None, :, :] - a[:, None, :]))
        s0 = np.einsum("ik,ijk->ij", t, a[None, :, :] - a[:, None, :])
        s1 = np.einsum("ik,ijk->ij", t, b[None, :, :] - a[:, None, :])
        lo, hi = np.minimum(s0, s1), np.maximum(s0, s1)
        gap = np.maximum(lo - L[:, None], -hi)
        ok = (cosang >= cos_tol) & (np.maximum(off0, off1) <= _JOIN_OFFSET * spacing) & (gap <= _JOIN_GAP * spacing)
        np.fill_diagonal(ok, False)
        ii, jj = np.nonzero(np.triu(ok))
        if ii.size == 0:
            break
        merged = np.zeros(len(seg), bool)
        out = []
        for i, j in zip(ii.tolist(), jj.tolist()):
            if merged[i] or merged[j]:
                continue
            lo_t, hi_t = min(0.0, lo[i, j]), max(L[i], hi[i, j])
            out.append(np.concatenate([a[i] + lo_t * t[i], a[i] + hi_t * t[i]]))
            merged[i] = merged[j] = True
        seg = np.concatenate([np.array(out).reshape(-1, 4), seg[~merged]])
    return seg
