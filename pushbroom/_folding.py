"""The guard-off (aliased) restored image and the streamed guard-off run.

Part of the spectral machinery of the exact simulator (the stable contract
is stated in `pushbroom._fourier`).  Without the guard filter a real sensor
aliases: every component of the scene moves to its alias inside the guard
cell (``theory.fold``, eq. (13), docs/theory.md).  This module holds:

- :func:`folded_grid_series`: on the input grid, the series with each
  component moved to its alias, phases referred to the lattice origin; the
  exact shift path (whole-bin folds and two FFT passes, for a lattice
  commensurate with the period along the axes) or finufft type 1;
- :func:`guard_off_streamed`: the guard-off charge and restored image from
  block-wise coefficients (no full copy of the H-multiplied spectrum) where
  the shift fold applies.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.fft as sfft

from . import theory
from ._sampling import NUFFT_OPTS, czt
from ._spectrum import (
    _BLOCK_ELEMENTS,
    WORKERS,
    HalfSpectrum,
    _apply_periodic_weights,
    _axis_aligned,
    _cis,
    _complex_dtype,
    _frac,
    _real_dtype,
    _real_pass_rows,
    _transfer_factors,
    full_box,
    period_shape_for,
)
from .sensor import Sensor

__all__ = ["folded_grid_series", "guard_off_streamed"]


def _commensurate_geometry(spec: HalfSpectrum, sensor: Sensor):
    """Axes and integer bin shifts of the shift path, or None when it does not apply."""
    Py, Px = spec.period_shape
    p = spec.pixel_size
    P = (Px, Py)
    r1, r2 = sensor.lattice_vectors
    w1, w2 = sensor.reciprocal_vectors
    for ra, rb, wa, a_is_r1 in ((r1, r2, w1, True), (r2, r1, w2, False)):
        A = _axis_aligned(ra)
        if A is None:
            continue
        B = 1 - A
        DA = P[A] * p / ra[A]
        DB = P[B] * p / rb[B]
        if abs(DA - round(DA)) <= 1e-9 * abs(DA) and abs(DB - round(DB)) <= 1e-9 * abs(DB):
            return dict(ra=ra, rb=rb, wa=wa, A=A, B=B, DA=int(round(DA)), DB=int(round(DB)))
    return None


def _folded_by_shifts(spec, sensor, g, r0, out_shape, *, get_block=None, on_block=None, dtype=None):
    """The shift path of `folded_grid_series`.

    `spec` gives the index ranges, period and pixel size; the coefficients
    come from ``spec.coeffs`` or, if `get_block` is given, from
    ``get_block(a0, a1)``: the block ``C[:, a0:a1]`` of the (B, A)-ordered
    coefficients (H applied), so that a caller can stream the spectrum.
    ``on_block(a0, a1, block)`` sees each block once (the charge is computed
    from the same blocks).
    """
    cdt = np.dtype(dtype) if dtype is not None else spec.coeffs.dtype
    rdtype = _real_dtype(cdt)
    H, W = out_shape
    Py, Px = spec.period_shape
    p = spec.pixel_size
    A, B, DA, DB, ra, rb, wa = g["A"], g["B"], g["DA"], g["DB"], g["ra"], g["rb"], g["wa"]
    wy, wx = spec.frequencies()
    ky = spec.ky0 + np.arange(wy.size)
    kx = spec.kx0 + np.arange(wx.size)
    # C[b, a]: axis 0 along B, axis 1 along A
    if B == 1:
        kB, kA, wB, wA = ky, kx, wy, wx
    else:
        kB, kA, wB, wA = kx, ky, wx, wy
    if get_block is None:
        C = spec.coeffs if B == 1 else spec.coeffs.T
        get_block = lambda a0, a1: C[:, a0:a1]  # noqa: E731
    PB = Py if B == 1 else Px
    PA = Px if A == 0 else Py
    nB_out = H if B == 1 else W
    nA_out = W if A == 0 else H
    nb, na = kB.size, kA.size
    # Fold indices with the arithmetic of theory.fold (u = wx r[0] + wy r[1],
    # p = floor(u + 1/2)); the mirror -k folds to -ceil(u - 1/2).  Own and
    # mirror differ only on a cell edge.  A column whose u_a sits on a
    # half-integer (a commensurate lattice has many) may see either of two
    # p_a values (rounding of the other component decides), so it gets two
    # virtual columns, one per value.
    ua1 = wA * ra[A]
    tie = np.abs(_frac(ua1) - 0.5) < 1e-6
    p0 = np.floor(ua1 + 0.5).astype(np.int64)
    plo = np.floor(ua1).astype(np.int64)
    main_p = np.where(tie, plo + 1, p0)
    extra_cols = np.nonzero(tie)[0]
    ncols = na + extra_cols.size
    col_pa = np.concatenate([main_p, plo[extra_cols]])
    col_kA = np.concatenate([kA, kA[extra_cols]])
    extra_pos = np.full(na, -1, np.int64)
    extra_pos[extra_cols] = na + np.arange(extra_cols.size)
    n_extra = extra_cols.size
    Z_extra = np.zeros((PB, n_extra), cdt)
    G = np.empty((nB_out, ncols), cdt)

    # phases exp(i 2 pi (p_a r0_A / r_aA + p_b r0_B / r_bB)) from 1-D tables
    col_phase = np.exp(2j * np.pi * _frac(col_pa * (r0[A] / ra[A]))).astype(cdt)
    ub_lim = np.abs(wB).max() * abs(rb[B]) + np.abs(wA).max() * abs(rb[A]) + 2
    pb_min = -int(ub_lim)
    pb_table = np.exp(2j * np.pi * _frac(np.arange(pb_min, -pb_min + 1) * (r0[B] / rb[B]))).astype(cdt)
    plain = np.ones(na, bool)
    plain[extra_cols] = False

    # Column blocks along A: each block's fold along B is complete once all
    # its rows are scattered, so its inverse FFT along B follows at once
    # (memory: the block, not a second copy of the spectrum).
    width = max(1, min(na, _BLOCK_ELEMENTS // max(PB, nb)))
    for a0 in range(0, na, width):
        a1 = min(na, a0 + width)
        Zloc = np.zeros((PB, a1 - a0), cdt)
        Cb = get_block(a0, a1)
        if on_block is not None:
            on_block(a0, a1, Cb)

        def scatter(vals, pbv, colv, kbv):
            """Z[(k_B - p_b D_B) mod P_B, col] += vals * phase, repeats allowed (few entries)."""
            vals = vals * pb_table[pbv - pb_min] * col_phase[colv]
            rows = np.mod(kbv - pbv * DB, PB)
            inb = colv < na
            np.add.at(Zloc, (rows[inb], colv[inb] - a0), vals[inb])
            if not inb.all():
                ex = ~inb
                np.add.at(Z_extra, (rows[ex], colv[ex] - na), vals[ex])

        tie_cols = a0 + np.nonzero(~plain[a0:a1])[0]
        plain_blk = plain[a0:a1]
        step = max(1, (_BLOCK_ELEMENTS // 4) // (a1 - a0))   # several full-size temporaries per row block
        for b0 in range(0, nb, step):
            b1 = min(nb, b0 + step)
            wb = wB[b0:b1, None]
            wa_blk = wA[None, a0:a1]
            if B == 1:   # u = wx r[0] + wy r[1], as theory.fold
                ub = wa_blk * rb[0] + wb * rb[1]
            else:
                ub = wb * rb[0] + wa_blk * rb[1]
            pb_o = np.floor(ub + 0.5)
            # the mirror -w folds with -floor(-u + 1/2) (theory.fold on -w);
            # the two differ only where u is (within rounding) a half-integer
            near = ub - pb_o
            near = np.abs(near, out=near) > 0.5 - 1e-9
            pb_o = pb_o.astype(np.int64)
            nb_i, na_i = np.nonzero(near)
            pm = -np.floor(-ub[nb_i, na_i] + 0.5).astype(np.int64)
            edge_b = pm != pb_o[nb_i, na_i]
            eb_r, eb_c, eb_pm = nb_i[edge_b], na_i[edge_b] + a0, pm[edge_b]
            del ub, near
            c = Cb[b0:b1]
            kb = kB[b0:b1]
            if tie_cols.size:
                # entries of tie columns, one by one (their p_a varies by rounding)
                lt = tie_cols - a0
                wa_t = wA[tie_cols][None, :]
                ua = (wa_t * ra[0] + wb * ra[1]) if B == 1 else (wb * ra[0] + wa_t * ra[1])
                pa_o = np.floor(ua + 0.5).astype(np.int64)
                pa_m = -np.floor(-ua + 0.5).astype(np.int64)
                col_o = _column_of(pa_o, tie_cols, main_p, extra_pos, col_pa)
                col_m = _column_of(pa_m, tie_cols, main_p, extra_pos, col_pa)
                pbt_m = pb_o[:, lt].copy()
                sel = np.isin(eb_c, tie_cols)
                pos = np.searchsorted(tie_cols, eb_c[sel])
                pbt_m[eb_r[sel], pos] = eb_pm[sel]
                edge_t = (pa_o != pa_m) | (pbt_m != pb_o[:, lt])
                sh = _index_share(ky[b0:b1] if B == 1 else ky[tie_cols], kx[tie_cols] if B == 1 else kx[b0:b1], Py, Px)
                sh = sh if B == 1 else sh.T
                ct = c[:, lt]
                rows = np.broadcast_to(kb[:, None], ct.shape)
                scatter((ct * np.where(edge_t, sh, 1.0)).ravel(), pb_o[:, lt].ravel(), col_o.ravel(), rows.ravel())
                er, ec = np.nonzero(edge_t)
                scatter(ct[er, ec] * (1.0 - sh[er, ec]), pbt_m[er, ec], col_m[er, ec], kb[er])
                del ua, pa_o, pa_m, col_o, col_m
            # edge entries of plain columns: own share in the bulk, mirror share scattered
            keep = plain[eb_c]
            eb_r, eb_c, eb_pm = eb_r[keep], eb_c[keep], eb_pm[keep]
            if eb_r.size:
                sh = _share_at(ky, kx, Py, Px, B, b0 + eb_r, eb_c)
                ce = c[eb_r, eb_c - a0]
                scatter(ce * (1.0 - sh), eb_pm, eb_c, kb[eb_r])
                c = c.copy()
                c[eb_r, eb_c - a0] = ce * sh
            # the bulk: for each zone p_b = q a band of rows moves by -q D_B bins
            rmin = pb_o.min(axis=1)
            rmax = pb_o.max(axis=1)
            for q in range(int(rmin.min()), int(rmax.max()) + 1):
                rows = np.nonzero((rmin <= q) & (rmax >= q))[0]
                if rows.size == 0:
                    continue
                r_lo, r_hi = rows[0], rows[-1] + 1
                band = np.where(pb_o[r_lo:r_hi] == q, c[r_lo:r_hi], 0)
                if tie_cols.size:
                    band[:, ~plain_blk] = 0
                band *= col_phase[None, a0:a1] * pb_table[q - pb_min]
                _add_wrapped(Zloc, band, int(kb[r_lo]) - q * DB, PB, a1 - a0)
        G[:, a0:a1] = sfft.ifft(Zloc, axis=0, norm="forward", overwrite_x=True, workers=WORKERS)[:nB_out]
        del Zloc
    if n_extra:
        G[:, na:] = sfft.ifft(Z_extra, axis=0, norm="forward", overwrite_x=True, workers=WORKERS)[:nB_out]
    del Z_extra
    tB = np.arange(nB_out) * p - r0[B]
    groups = [(int(col_pa[a]), a, b) for a, b in _runs(col_pa)]     # columns of one fold order
    # fold along A and take Re with a real inverse FFT: a bin k' < 0 is
    # stored as the conjugate at -k'
    kAp = col_kA - col_pa * DA
    neg = kAp < 0
    tgt = np.abs(kAp)
    if np.any(tgt > PA // 2):
        raise AssertionError("folded index outside the Nyquist range")  # the cell lies inside it
    scale = np.where((tgt == 0) | ((PA % 2 == 0) & (tgt == PA // 2)), 1.0, 0.5).astype(rdtype)
    neg_runs = [(a, b) for a, b in _runs(neg) if neg[a]]

    def prepare(Gb, b0, b1):
        """Per row block, in place: the modulation of each fold order, conjugates, irfft scaling."""
        mods = {}
        for pa_val, a, b in groups:
            if pa_val not in mods:
                mods[pa_val] = _cis(-tB[b0:b1] * (pa_val * wa[B]), cdt)[:, None]
            Gb[:, a:b] *= mods[pa_val]
        for a, b in neg_runs:
            np.conjugate(Gb[:, a:b], out=Gb[:, a:b])
        Gb *= scale

    out = _real_pass_rows(G, tgt, PA, nA_out, rdtype, prepare=prepare)
    return out if B == 1 else np.ascontiguousarray(out.T)


def _runs(v):
    """(start, stop) of the runs of equal consecutive values of a 1-D array."""
    v = np.asarray(v)
    if v.size == 0:
        return []
    cut = np.r_[0, np.nonzero(v[1:] != v[:-1])[0] + 1, v.size]
    return list(zip(cut[:-1].tolist(), cut[1:].tolist()))


def _share_at(ky, kx, Py, Px, B, rows, cols):
    """`_index_share` at entries (rows, cols) of the (B, A)-ordered block."""
    if B == 1:
        kyv, kxv = ky[rows], kx[cols]
    else:
        kyv, kxv = ky[cols], kx[rows]

    def in_k(k, n):
        return (k >= -(n // 2)) & (k <= (n - 1) // 2)

    own = (in_k(kyv, Py) & in_k(kxv, Px)).astype(float)
    mirror = (in_k(-kyv, Py) & in_k(-kxv, Px)).astype(float)
    tot = own + mirror
    return np.divide(own, tot, out=np.full(tot.shape, 0.5), where=tot > 0)


def _add_wrapped(Z, band, start, P, ncol):
    """Z[(start + i) mod P, :ncol] += band[i] for consecutive i."""
    n = band.shape[0]
    i = 0
    while i < n:
        r = (start + i) % P
        L = min(n - i, P - r)
        Z[r : r + L, :ncol] += band[i : i + L]
        i += L


def _column_of(pa, tie_cols, main_p, extra_pos, col_pa):
    """Virtual column of each entry of the tie columns, from its fold index p_a."""
    col = np.where(pa == main_p[tie_cols], tie_cols, extra_pos[tie_cols])
    if np.any(col < 0) or np.any(col_pa[col] != pa):
        raise AssertionError("fold index off its column")  # |u - u_1d| is rounding only
    return col


def _index_share(ky, kx, Py, Px):
    """``1_K(k) / (1_K(k) + 1_K(-k))`` on a block: the part of a half-plane weight
    that comes from the index ``k`` itself (K the numpy ``fftfreq`` set of the
    period) rather than from its mirror ``-k``.  1/2 except on Nyquist rows and
    columns of even periods."""
    ky = np.asarray(ky)[:, None]
    kx = np.asarray(kx)[None, :]

    def in_k(k, n):
        return (k >= -(n // 2)) & (k <= (n - 1) // 2)

    own = (in_k(ky, Py) & in_k(kx, Px)).astype(float)
    mirror = (in_k(-ky, Py) & in_k(-kx, Px)).astype(float)
    tot = own + mirror
    return np.divide(own, tot, out=np.full(tot.shape, 0.5), where=tot > 0)


def folded_grid_series(spec: HalfSpectrum, sensor: Sensor, *, origin, out_shape, method: str = "auto") -> np.ndarray:
    """On the pixel grid, the series with each component moved to its alias in the cell.

    ``sum_k S_k exp(i 2 pi w_k . r0) exp(i 2 pi w'_k . (r - r0))``, real part,
    with ``w'_k = theory.fold(sensor, w_k)`` (eq. (13), docs/theory.md): the output of
    the augmented system without the guard filter, phases referred to the
    lattice origin ``r0``.

    Parameters
    ----------
    spec : HalfSpectrum
    sensor : Sensor
        Gives the lattice (its reciprocal vectors fold the frequencies).
    origin : array_like, shape (2,)
        ``r0``, length unit.
    out_shape : (int, int)
        ``(H, W)``: pixel centres ``(col p, row p)``, ``0 <= row < H``,
        ``0 <= col < W``.
    method : {"auto", "shift", "nufft"}
        ``"shift"``: the exact fast path for a lattice vector along an image
        axis with the period a whole number of lattice spacings along the
        axes (see below); ``"nufft"``: finufft type 1, any lattice;
        ``"auto"``: "shift" where it applies.

    Returns
    -------
    (H, W) ndarray of float32 or float64

    Raises
    ------
    ValueError
        If `method` is unknown, or ``"shift"`` where it does not apply.

    Notes
    -----
    Shift path.  Let ``r_a`` lie along axis A and ``r_b`` be the other
    vector; the fold indices are ``p_a = round(w_A r_aA)`` (a function of
    ``k_A`` alone) and ``p_b = round(w . r_b)``; the reciprocal vectors give
    ``w'_A = w_A - p_a / r_aA`` and ``w'_B = w_B - p_a w_aB - p_b / r_bB``.
    When ``D_A = P_A p / r_aA`` and ``D_B = P_B p / r_bB`` are integers the
    fold along B moves whole bins (``k_B -> k_B - p_b D_B``, scattered with
    accumulation), one inverse FFT along B follows, the term ``p_a w_aB`` is
    a modulation of each column, and the fold along A moves bins again
    (``k_A -> k_A - p_a D_A``) before one real inverse FFT along A: two FFT
    passes, exact.

    NUFFT path.  finufft type 1 (``nufft2d1``, ``isign=+1``) from the folded frequencies
    (radians per pixel ``2 pi w' p``, inside ``(-pi, pi)`` because the cell
    lies in the input's Nyquist square) to the ``H x W`` output "modes"; the
    centred mode range is shifted to ``0 .. H-1`` by a phase on each
    coefficient.  Read at the lattice points this image equals the charge.

    A component on a cell edge (``w.r_l = k + 1/2`` exactly) and its mirror
    fold onto the same edge (`theory.fold` sends both to ``-1/2``), so the
    real series is not conjugate-symmetric there: the half-plane coefficient
    is split into the part of index ``k`` (at ``fold(w)``) and the part of
    ``-k`` (at ``-fold(-w)``).  The result is ``Re`` of the full-plane sum over
    numpy ``fftfreq`` indices, to rounding.
    """
    S = spec.coeffs
    H, W = out_shape
    rdtype = _real_dtype(S.dtype)
    if S.size == 0:
        return np.zeros((H, W), rdtype)
    if method not in ("auto", "shift", "nufft"):
        raise ValueError(f"method must be 'auto', 'shift' or 'nufft', got {method!r}")
    if method != "nufft":
        geometry = _commensurate_geometry(spec, sensor)
        if geometry is not None:
            return _folded_by_shifts(spec, sensor, geometry, np.asarray(origin, dtype=float), out_shape)
        if method == "shift":
            raise ValueError("method='shift' needs r1 or r2 along an image axis, with the period a whole number of lattice spacings")
    return _folded_nufft(spec, sensor, np.asarray(origin, dtype=float), out_shape)


def _folded_nufft(spec, sensor, r0, out_shape):
    import finufft

    S = spec.coeffs
    H, W = out_shape
    rdtype = _real_dtype(S.dtype)
    p = spec.pixel_size
    Py, Px = spec.period_shape
    wy, wx = spec.frequencies()
    ky = spec.ky0 + np.arange(S.shape[0])
    kx = spec.kx0 + np.arange(S.shape[1])
    ny, nx = S.shape
    M = ny * nx
    X = np.empty(M, np.float64)
    Y = np.empty(M, np.float64)
    c = np.empty(M, np.complex128)
    extra = []
    step = max(1, _BLOCK_ELEMENTS // nx)
    for a0 in range(0, ny, step):
        a1 = min(ny, a0 + step)
        gx, gy = np.broadcast_arrays(wx[None, :], wy[a0:a1, None])
        fx, fy = theory.fold(sensor, gx, gy)
        # the mirror -w folds to -(w's alias) except on a cell edge, where
        # both go to the same edge: there the two halves of the real
        # component (from k and from -k) land on different aliases
        mx, my = theory.fold(sensor, -gx, -gy)
        edge = (fx != -mx) | (fy != -my)
        coef = S[a0:a1]
        if edge.any():
            share = _index_share(ky[a0:a1], kx, Py, Px)
            coef = np.where(edge, coef * share.astype(rdtype), coef)
            ia, ib = np.nonzero(edge)
            ex, ey = -mx[ia, ib], -my[ia, ib]
            bx, by = gx[ia, ib], gy[ia, ib]
            ce = S[a0:a1][ia, ib] * (1.0 - share[ia, ib]).astype(rdtype)
            phe = (bx - ex) * r0[0] + (by - ey) * r0[1] + (W // 2) * ex * p + (H // 2) * ey * p
            extra.append((ex, ey, ce * _cis(phe, np.complex128)))
        ph = (gx - fx) * r0[0] + (gy - fy) * r0[1] + (W // 2) * fx * p + (H // 2) * fy * p
        sl = slice(a0 * nx, a1 * nx)
        c[sl] = (coef * _cis(ph, np.complex128)).ravel()
        X[sl] = (2 * np.pi * p * fx).ravel()
        Y[sl] = (2 * np.pi * p * fy).ravel()
    if extra:
        X = np.concatenate([X] + [2 * np.pi * p * e[0] for e in extra])
        Y = np.concatenate([Y] + [2 * np.pi * p * e[1] for e in extra])
        c = np.concatenate([c] + [e[2] for e in extra])
    eps, up = NUFFT_OPTS[np.dtype(S.dtype)]
    f = finufft.nufft2d1(Y, X, c, (H, W), eps=eps, isign=1, modeord=0, upsampfac=up)
    del X, Y, c
    return np.ascontiguousarray(f.real, dtype=rdtype)


# ---------------------------------------------------------------------------- streamed guard-off run

@dataclass(frozen=True)
class _Layout:
    """Index ranges of a half spectrum without its coefficients (see `HalfSpectrum`)."""

    ky0: int
    ny: int
    kx0: int
    nx: int
    period_shape: tuple
    pixel_size: float

    def frequencies(self):
        Py, Px = self.period_shape
        p = self.pixel_size
        return (self.ky0 + np.arange(self.ny)) / (Py * p), (self.kx0 + np.arange(self.nx)) / (Px * p)


def guard_off_streamed(image, sensor: Sensor, *, boundary: str, pixel_size: float, origin, lines: int, detectors: int):
    """Charge and restored image without the guard filter, streaming the spectrum.

    The same results as `half_spectrum` + `apply_transfer` + `sample_series`
    + `folded_grid_series`, but the weighted, H-multiplied coefficients are
    made block by block (from the image's rfft2 or DCT-II, which is all that
    is kept) and each block feeds both the first chirp-z pass of the charge
    and the shift fold of the restored image.  Applies when the shift path
    does and the chirp-z path uses the same axis-aligned vector; returns
    None otherwise.

    Returns
    -------
    (charge, restored) : tuple of ndarray, or None
    """
    img = np.asarray(image)
    H, W = img.shape
    cdt = _complex_dtype(img.dtype)
    rdtype = _real_dtype(cdt)
    fb = full_box(img.shape, boundary)
    period = period_shape_for(img.shape, boundary)
    lay = _Layout(fb.ky0, fb.ny, fb.kx0, fb.nx, period, float(pixel_size))
    g = _commensurate_geometry(lay, sensor)
    r1, r2 = sensor.lattice_vectors
    if g is None:
        return None
    a_is_r1 = _axis_aligned(r1) is not None
    if a_is_r1 != (g["ra"] is r1 or np.array_equal(g["ra"], r1)):
        return None
    r0 = np.asarray(origin, dtype=float)
    A, B = g["A"], g["B"]
    vec_a, vec_b = (r1, r2) if a_is_r1 else (r2, r1)
    na_pts, nb_pts = (detectors, lines) if a_is_r1 else (lines, detectors)
    Py, Px = period
    p = float(pixel_size)
    periods = (Px * p, Py * p)
    k0s = (fb.kx0, fb.ky0)
    wy, wx = lay.frequencies()
    ky = fb.ky0 + np.arange(fb.ny)
    kx = fb.kx0 + np.arange(fb.nx)
    src = {}      # the image's transform, released once the last block is made
    if boundary == "periodic":
        src["F"] = sfft.rfft2(img, workers=WORKERS)
        rows_of = np.mod(ky, H)

        def s_block(rsel, csel):
            blk = src["F"][rows_of[rsel], csel]
            _apply_periodic_weights(blk, ky[rsel], kx[csel], H, W)
            return blk
    else:
        src["F"] = sfft.dctn(img, type=2, workers=WORKERS)
        py = np.exp(1j * np.pi * ky / (2 * H))
        px = np.exp(1j * np.pi * kx / (2 * W)) * np.where(kx > 0, 2.0, 1.0) / (4 * H * W)

        py = py.astype(cdt)
        px = px.astype(cdt)

        def s_block(rsel, csel):
            blk = src["F"][np.abs(ky[rsel]), csel].astype(cdt)
            blk *= py[rsel][:, None]
            blk *= px[csel][None, :]
            return blk

    def get_block(a0, a1):
        sl = slice(a0, a1)
        if B == 1:   # columns of S (kx)
            blk = s_block(slice(None), sl).astype(cdt, copy=False)
            for f in _transfer_factors(sensor, wy, wx[sl], guard=False, dtype=cdt):
                blk *= f
            return blk
        blk = s_block(sl, slice(None)).astype(cdt, copy=False)   # rows of S (ky)
        for f in _transfer_factors(sensor, wy[sl], wx, guard=False, dtype=cdt):
            blk *= f
        return np.ascontiguousarray(blk.T)

    na = fb.nx if B == 1 else fb.ny
    G1 = np.empty((nb_pts, na), cdt)

    def on_block(a0, a1, blk):
        G1[:, a0:a1] = czt(blk, axis=0, k0=k0s[B], t0=r0[B], step=vec_b[B], period=periods[B], n_out=nb_pts)
        if a1 == na:
            src.clear()

    rest = _folded_by_shifts(lay, sensor, g, r0, (H, W), get_block=get_block, on_block=on_block, dtype=cdt)
    kA = k0s[A] + np.arange(na)
    G1 *= _cis(np.outer(np.arange(nb_pts) * vec_b[A] / periods[A], kA), cdt)
    Q = czt(G1, axis=1, k0=k0s[A], t0=r0[A], step=vec_a[A], period=periods[A], n_out=na_pts).real
    Q = Q if a_is_r1 else Q.T
    return np.ascontiguousarray(Q, dtype=rdtype), rest
