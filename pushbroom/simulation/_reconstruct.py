"""`reconstruct`: an image on the grid rebuilt from lattice samples by the recovery filter.

The recovery filter is the ideal low-pass of the guard cell, ``G(w) = A
rect(w.r1) rect(w.r2)`` (eq. (13)); rebuilding with it is eq. (14) summed
over the samples given: a finite block, or with ``periodic=True`` the
periodic images of a block that tiles the frame (docs/theory.md sec. 6, the
Voronoi cell of sec. 9).  `pushbroom.reconstruct` is `reconstruct`.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from pushbroom.sensor.bands import check_band_offsets
from pushbroom.simulation._engine.lattice import _check_pixel_size, lattice_positions
from pushbroom.theory import _cells

__all__ = ["reconstruct"]

#: Relative slack when checking that positions form a lattice in `reconstruct`.
_LATTICE_TOL = 1e-7
#: Points per chunk of `_sinc_sum` (bounds its memory to a few of these times the block's side).
_SINC_CHUNK = 1 << 12


def _infer_lattice(positions):
    pos = np.asarray(positions, dtype=float)
    if pos.ndim != 3 or pos.shape[2] != 2 or pos.shape[0] < 2 or pos.shape[1] < 2:
        raise ValueError(f"positions must be (lines, detectors, 2) with at least 2 x 2 points, got shape {pos.shape}")
    if not np.all(np.isfinite(pos)):
        raise ValueError("positions must be finite, got NaN/Inf")
    N, M = pos.shape[:2]
    r0 = pos[0, 0]
    r1 = (pos[0, -1] - pos[0, 0]) / (M - 1)
    r2 = (pos[-1, 0] - pos[0, 0]) / (N - 1)
    det = r1[0] * r2[1] - r1[1] * r2[0]
    scale = max(np.abs(r1).max(), np.abs(r2).max())
    if abs(det) <= 1e-12 * scale * scale:
        raise ValueError("positions must form a lattice: the first row and column are parallel (collapsed lattice)")
    model = lattice_positions(r0, r1, r2, N, M)
    err = float(np.abs(model - pos).max())
    if err > _LATTICE_TOL * max(scale, float(np.abs(pos).max())):
        raise ValueError(
            f"positions must form a lattice r0 + m r1 + n r2, got a deviation of {err:.3g} "
            f"(length unit) from the lattice through the corners"
        )
    return r0, r1, r2


def reconstruct(charge: npt.ArrayLike, positions: npt.ArrayLike, shape: tuple[int, int], *, pixel_size: float = 1.0,
                periodic: bool | None = None, guard_cell: str = "parallelogram",
                band_offsets: npt.ArrayLike | None = None) -> npt.NDArray[np.floating]:
    """Rebuild an image on the grid from lattice samples with the recovery filter.

    Parameters
    ----------
    charge : (lines, detectors[, bands]) or (arrays, lines, detectors[, bands]) array_like
        Samples ``q(r_mn)``; of each array for a focal plane of several.
    positions : (lines, detectors, 2) or (arrays, lines, detectors, 2) array_like
        ``(x, y)`` of each sample, length unit; must be a lattice
        ``r0 + m r1 + n r2`` (inferred from the corners, then checked).
        Several arrays: each a lattice with the same ``r1, r2``, their union
        a lattice (``Sensor.sampling_vectors``), whose recovery filter is used.
    shape : (int, int)
        ``(H, W)`` of the output grid; pixel ``(row, col)`` at ``(col p, row p)``.
    pixel_size : float, default 1
        ``p``, length unit per output pixel.
    periodic : bool or None, default None
        True: sum the periodic images of the block as well; the frame
        ``W p x H p`` must be commensurate with the lattice and the block must
        tile it (one sample per lattice point of the period).  This is the
        exact inverse of sampling a periodic scene band-limited to the cell
        (it matches `simulate`'s ``restored`` with ``boundary="periodic"``).
        False: the finite block only.  None: True exactly when the block
        tiles the frame, False otherwise.
    guard_cell : {"parallelogram", "voronoi"}, default "parallelogram"
        The recovery filter's cell (docs/theory.md sec. 9), as in `simulate`.
    band_offsets : (bands, 2) array_like, optional
        Band k's samples sit at ``positions + band_offsets[k]`` (as
        `simulate` records them); default: every band at `positions`.

    Returns
    -------
    (H, W[, bands]) ndarray
        float32 for float32 charge, float64 otherwise.

    Raises
    ------
    ValueError
        If the shapes disagree, positions are not a lattice, charge is not
        finite, `pixel_size`, `shape`, `periodic` or `guard_cell` is invalid,
        or ``periodic=True`` and the block does not tile the frame.

    Notes
    -----
    The recovery filter is ``G(w) = A rect(w.r1) rect(w.r2)`` (eq. (13));
    its impulse response, in lattice coordinates ``(u, v) = R^{-1} (r - r0)``,
    is ``sinc(u) sinc(v)``, so
    ``f(r) = sum_{n, m} q_mn sinc(u - m) sinc(v - n)``, an exact finite sum
    done as matrix products per block of output rows (two matrix products in
    all when the lattice is rectangular along the image axes).  A finite block truncates
    the infinite sum of eq. (14): the error falls with the distance from the
    block's edge (docs/simulator.md).  With ``periodic=True`` the sum over
    the periodic images is done in the frequency domain: the block's DFT at
    the frame frequencies inside the open cell, times ``A / (H W p^2)``.

    With ``guard_cell="voronoi"`` the impulse response is the transform of
    the hexagon, ``A int_cell exp(i 2 pi w.x) dw``, the sum over the three
    parallelograms that tile it of ``area exp(i 2 pi m.x) sinc(e_a.x)
    sinc(e_b.x)`` (docs/theory.md sec. 9).  It is not separable in lattice
    coordinates, so the finite-block sum costs ``H W M N`` kernel values
    (done in blocks of output rows); the periodic sum is the same frequency
    -domain product over the Voronoi cell's frame frequencies.

    Examples
    --------
    >>> from pushbroom import Sensor, simulate
    >>> s = Sensor(4.0, 4.0, 4.0, 1.0, 4.0, 4.0)
    >>> r = simulate(np.full((32, 32), 1.0), s, boundary="periodic", origin=(0.0, 0.0))
    >>> f = reconstruct(r.charge, r.positions, (32, 32), periodic=True)
    >>> bool(np.allclose(f, 1.0))
    True

    Several arrays (a quincunx) reconstruct on their union's lattice:

    >>> q = Sensor(4.0, 4.0, 4.0, 1.0, 4.0, 4.0, arrays=((0, 0), (0.5, 0.5)))
    >>> r = simulate(np.full((32, 32), 1.0), q, boundary="periodic", origin=(0.0, 0.0))
    >>> bool(np.allclose(reconstruct(r.charge, r.positions, (32, 32)), 1.0))
    True
    """
    p = _check_pixel_size(pixel_size)
    try:
        H, W = (int(shape[0]), int(shape[1]))
        ok = len(shape) == 2 and H >= 1 and W >= 1
    except (TypeError, ValueError, IndexError):
        ok = False
    if not ok:
        raise ValueError(f"shape must be (H, W) with positive integers, got {shape!r}")
    q = np.asarray(charge)
    if q.dtype.kind not in "biuf":
        raise ValueError(f"charge must be real numbers, got dtype {q.dtype}")
    rdtype = np.float32 if q.dtype == np.float32 else np.float64
    q = q.astype(rdtype, copy=False)
    pos = np.asarray(positions, dtype=float)
    if pos.ndim == 4:
        return _reconstruct_union(q, pos, H, W, p, periodic, rdtype)
    if q.ndim not in (2, 3) or pos.ndim != 3 or q.shape[:2] != pos.shape[:2]:
        raise ValueError(
            f"charge must be (lines, detectors[, bands]) matching positions (lines, detectors, 2), "
            f"got charge shape {q.shape} and positions shape {pos.shape}"
        )
    if not np.all(np.isfinite(q)):
        raise ValueError("charge must be finite, got NaN/Inf")
    guard_cell = _cells.check_guard_cell(guard_cell)
    r0, r1, r2 = _infer_lattice(pos)
    if periodic is None:
        periodic = _tiling_problem(q.shape[0], q.shape[1], r1, r2, H, W, p) is None
    elif not isinstance(periodic, (bool, np.bool_)):
        raise ValueError(f"periodic must be True, False or None, got {periodic!r}")
    bands = [q] if q.ndim == 2 else [q[:, :, k] for k in range(q.shape[2])]
    if band_offsets is None:
        origins = [r0] * len(bands)
    else:
        origins = [r0 + d for d in check_band_offsets(band_offsets, q.shape[2] if q.ndim == 3 else None)]
    if guard_cell == "voronoi":
        fn = _reconstruct_periodic if periodic else _reconstruct_block_voronoi
        outs = [fn(b.astype(np.float64), o, r1, r2, H, W, p, guard_cell="voronoi").astype(rdtype)
                for b, o in zip(bands, origins)]
    else:
        fn = _reconstruct_periodic if periodic else _reconstruct_block
        outs = [fn(b.astype(np.float64), o, r1, r2, H, W, p).astype(rdtype) for b, o in zip(bands, origins)]
    return outs[0] if q.ndim == 2 else np.stack(outs, axis=-1)


def _reconstruct_union(q, pos, H, W, p, periodic, rdtype):
    """`reconstruct` for ``(arrays, lines, detectors[, bands])`` samples: the union's recovery filter."""
    from pushbroom.sensor._arrays import union_basis

    if q.ndim not in (3, 4) or pos.shape[-1] != 2 or q.shape[:3] != pos.shape[:3]:
        raise ValueError(
            f"charge must be (arrays, lines, detectors[, bands]) matching positions (arrays, lines, detectors, 2), "
            f"got charge shape {q.shape} and positions shape {pos.shape}"
        )
    if not np.all(np.isfinite(q)):
        raise ValueError("charge must be finite, got NaN/Inf")
    lat = [_infer_lattice(pk) for pk in pos]
    r1, r2 = lat[0][1], lat[0][2]
    scale = max(np.abs(r1).max(), np.abs(r2).max())
    for _, a1, a2 in lat[1:]:
        if max(np.abs(a1 - r1).max(), np.abs(a2 - r2).max()) > _LATTICE_TOL * scale:
            raise ValueError("positions of every array must form lattices with the same r1 and r2")
    R = np.column_stack([r1, r2])
    st = np.linalg.solve(R, np.array([lk[0] - lat[0][0] for lk in lat]).T).T
    u = union_basis(R, st)
    if u is None:
        raise ValueError(
            f"positions of the {len(lat)} arrays together are not a lattice (offsets {st.round(6).tolist()} in "
            f"lattice units): a lattice with a basis has no single recovery filter; reconstruct one array at a time"
        )
    u1, u2 = u
    N, M = q.shape[1:3]
    if periodic is None:
        periodic = _tiling_problem(N, M, r1, r2, H, W, p) is None
    elif not isinstance(periodic, (bool, np.bool_)):
        raise ValueError(f"periodic must be True, False or None, got {periodic!r}")
    if periodic:
        problem = _tiling_problem(N, M, r1, r2, H, W, p)
        if problem:
            raise ValueError(problem)
    bands = [q] if q.ndim == 3 else [q[..., k] for k in range(q.shape[3])]
    outs = []
    for b in bands:
        b = b.astype(np.float64)
        if periodic:
            # each array's block tiles the frame on (r1, r2); their sum is the union's DFT
            f = sum(_reconstruct_periodic(b[k], lat[k][0], r1, r2, H, W, p, cell=(u1, u2)) for k in range(len(lat)))
        else:
            f = _reconstruct_scattered(b.ravel(), pos.reshape(-1, 2), u1, u2, H, W, p)
        outs.append(f.astype(rdtype))
    return outs[0] if q.ndim == 3 else np.stack(outs, axis=-1)


def _reconstruct_scattered(qv, pts, u1, u2, H, W, p):
    """``sum_j q_j sinc(u_j) sinc(v_j)``, ``(u_j, v_j) = U^{-1} (r - p_j)``: the recovery filter of the
    lattice ``(u1, u2)`` from samples at points of it (a finite block: eq. (14) truncated)."""
    Uinv = np.linalg.inv(np.column_stack([u1, u2]))
    a = pts @ Uinv.T                                   # (J, 2) sample points in union coordinates
    cols = np.arange(W) * p
    out = np.empty((H, W))
    rows_per = max(1, (1 << 21) // max(1, W * qv.size))
    for y0 in range(0, H, rows_per):
        y1 = min(H, y0 + rows_per)
        X, Y = np.meshgrid(cols, np.arange(y0, y1) * p)
        uu = Uinv[0, 0] * X + Uinv[0, 1] * Y
        vv = Uinv[1, 0] * X + Uinv[1, 1] * Y
        K = np.sinc(uu[..., None] - a[:, 0]) * np.sinc(vv[..., None] - a[:, 1])
        out[y0:y1] = K @ qv
    return out


def _reconstruct_block(q, r0, r1, r2, H, W, p):
    Rinv = np.linalg.inv(np.column_stack([r1, r2]))
    dx = (np.arange(W) * p - r0[0])[None, :]
    dy = (np.arange(H) * p - r0[1])[:, None]
    return _sinc_on_grid(q, Rinv, Rinv[0, 0] * dx + Rinv[0, 1] * dy, Rinv[1, 0] * dx + Rinv[1, 1] * dy)


def _sinc_on_grid(q, Rinv, a, b):
    """``sum_ij q[i, j] sinc(a - j) sinc(b - i)`` at every pixel of a grid: the exact sum of eq. (14).

    `a`, `b` (H, W): the pixels' column and row coordinates in the block,
    ``Rinv`` times their offset from the block's first sample (`Rinv` the
    inverse of the lattice's basis, columns r1, r2). On a lattice along the
    image axes a depends on the column only and b on the row only: two
    matrix products; else `_sinc_sum` pixel by pixel.
    """
    scale = float(np.abs(Rinv).max())
    if abs(Rinv[0, 1]) <= 1e-14 * scale and abs(Rinv[1, 0]) <= 1e-14 * scale:
        return (_sinc_factors(b[:, 0], q.shape[0]) @ q) @ _sinc_factors(a[0, :], q.shape[1]).T
    return _sinc_sum(q, a, b)


def _sinc_factors(t, n):
    """``sinc(t - k)`` for ``k = 0 .. n-1`` (rows: the points `t`) without a sine per entry.

    ``sinc(t - k) = (-1)^k sin(pi t) / (pi (t - k))``; ``sin(pi t)`` is taken
    from the fraction ``t - rint(t)`` (exact), and the entry at the integer
    nearest to `t` is ``sinc`` of that fraction, so a point on a lattice line
    gets exactly 1 and 0.
    """
    k0 = np.rint(t)
    frac = t - k0
    sign = np.where(np.remainder(k0, 2.0) == 0.0, 1.0, -1.0)
    s = sign * np.sin(math.pi * frac) / math.pi               # sin(pi t) / pi
    alt = np.where(np.arange(n) % 2 == 0, 1.0, -1.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        out = (s[:, None] * alt) / (t[:, None] - np.arange(n))
    rows = np.nonzero((k0 >= 0) & (k0 < n))[0]
    out[rows, k0[rows].astype(np.int64)] = np.sinc(frac[rows])
    return out


def _sinc_sum(block, a, b):
    """``sum_ij block[i, j] sinc(a - j) sinc(b - i)`` at every point: the exact resampling (eq. (14), finite block).

    `a`, `b`: the points' column and row coordinates in the block (lattice
    units of the reduced basis). Per chunk of points, two tables of sincs and
    one matrix product: ``H W (R + C)`` sincs and ``H W R C`` products.
    """
    R, C = block.shape
    av, bv = a.reshape(-1), b.reshape(-1)
    out = np.empty(av.shape)
    for i in range(0, av.size, _SINC_CHUNK):
        sa = _sinc_factors(av[i:i + _SINC_CHUNK], C)               # (P, C)
        sb = _sinc_factors(bv[i:i + _SINC_CHUNK], R)               # (P, R)
        out[i:i + _SINC_CHUNK] = np.einsum("pi,pi->p", sa @ block.T, sb)
    return out.reshape(a.shape)


def _reconstruct_block_voronoi(q, r0, r1, r2, H, W, p, guard_cell="voronoi"):
    """``sum_{n, m} q_mn K(r - r_mn)`` with K the Voronoi cell's impulse response (`_cells.kernel`)."""
    N, M = q.shape
    cell = _cells.voronoi(*np.linalg.inv(np.column_stack([r1, r2])))
    pts = lattice_positions(r0, r1, r2, N, M).reshape(-1, 2)
    qf = q.ravel()
    cols = np.arange(W) * p
    out = np.empty((H, W))
    rows_per = max(1, (1 << 21) // max(1, W * N * M))
    for y0 in range(0, H, rows_per):
        y1 = min(H, y0 + rows_per)
        X = np.broadcast_to(cols[None, :], (y1 - y0, W)).reshape(-1)
        Y = np.broadcast_to((np.arange(y0, y1) * p)[:, None], (y1 - y0, W)).reshape(-1)
        K = _cells.kernel(cell, X[:, None] - pts[None, :, 0], Y[:, None] - pts[None, :, 1])
        out[y0:y1] = (K @ qf).reshape(y1 - y0, W)
    return out


def _tiling_problem(N, M, r1, r2, H, W, p):
    """None when the N x M block tiles the H x W frame (commensurate lattice), else why not."""
    R = np.column_stack([r1, r2])
    Rinv = np.linalg.inv(R)
    # the frame's periods in lattice coordinates must be integers
    P = Rinv @ np.array([[W * p, 0.0], [0.0, H * p]])
    Pi = np.rint(P)
    if np.abs(P - Pi).max() > 1e-6 or abs(round(np.linalg.det(Pi))) != M * N:
        return (
            f"periodic=True needs a lattice commensurate with the {H} x {W} frame whose "
            f"{N} x {M} block tiles it; the frame periods in lattice units are {P.round(6).tolist()}"
        )
    # every block point must be a distinct class modulo the period lattice
    mm, nn = np.meshgrid(np.arange(M), np.arange(N))
    frac = np.linalg.solve(Pi, np.stack([mm.ravel(), nn.ravel()]).astype(float))
    frac -= np.floor(frac + 1e-9)
    d = int(abs(round(np.linalg.det(Pi))))
    keys = np.rint(frac * d).astype(np.int64) % d
    if np.unique(keys[0] * d + keys[1]).size != M * N:
        return f"periodic=True needs the {N} x {M} block to tile the {H} x {W} frame; it repeats lattice points"
    return None


def _reconstruct_periodic(q, r0, r1, r2, H, W, p, guard_cell="parallelogram", cell=None):
    """`cell`: the basis of the lattice whose recovery filter is used (default ``(r1, r2)``;
    one array of a union, whose arrays' results add); `guard_cell` its shape."""
    N, M = q.shape
    problem = _tiling_problem(N, M, r1, r2, H, W, p)
    if problem:
        raise ValueError(problem)
    g1, g2 = (r1, r2) if cell is None else cell
    ky = np.fft.fftfreq(H) * H
    kx = np.fft.fftfreq(W) * W
    wy = ky[:, None] / (H * p)
    wx = kx[None, :] / (W * p)
    u1 = wx * g1[0] + wy * g1[1]
    u2 = wx * g2[0] + wy * g2[1]
    if guard_cell == "voronoi":
        w1, w2 = np.linalg.inv(np.column_stack([g1, g2]))
        inside = np.broadcast_to(_cells.inside(_cells.voronoi(w1, w2), wx, wy), u1.shape)
    else:
        inside = _cells.in_parallelogram(u1, u2)
    iy, ix = np.nonzero(inside)
    w1 = (wx * r1[0] + wy * r1[1])[iy, ix]
    w2 = (wx * r2[0] + wy * r2[1])[iy, ix]
    e1 = np.exp(-2j * np.pi * np.outer(w1, np.arange(M)))   # (K, M)
    e2 = np.exp(-2j * np.pi * np.outer(w2, np.arange(N)))   # (K, N)
    ck = np.einsum("kn,nm,km->k", e2, q, e1, optimize=True)
    ck *= np.exp(-2j * np.pi * (wx[0, ix] * r0[0] + wy[iy, 0] * r0[1]))
    A = abs(g1[0] * g2[1] - g1[1] * g2[0])
    Z = np.zeros((H, W), complex)
    Z[iy, ix] = ck * (A / (H * W * p * p))
    return np.fft.ifft2(Z, norm="forward").real
