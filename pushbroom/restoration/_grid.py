"""The product grid of `pushbroom.restore`: its placement, the resampling onto it, the deconvolution, the nodata mask."""

from __future__ import annotations

import math

import numpy as np

from pushbroom import theory
from pushbroom._shared import memory as _memory
from pushbroom.restoration._filter import _Chain
from pushbroom.restoration._kernels import _keys
from pushbroom.restoration._lattice import UnionLattice
from pushbroom.restoration._noise import _periodogram
from pushbroom.simulation._reconstruct import _sinc_on_grid

#: Smallest scene power relative to the noise power (a flat field gives no
#: scene power; the filter then keeps only the mean).
_MIN_SCENE_RATIO = 1e-12
#: Most pixels of a product grid: 2^27 (1 GB a float64 band), whatever the memory.
_MAX_PRODUCT_PIXELS = 1 << 27
#: Peak bytes per product pixel of `restore`: (the first band, each further band). The first band's is
#: the largest peak of numpy's allocations (tracemalloc) measured over every kernel, with and without a
#: target, Wiener and CLS, with and without denoising, at 0.5 and 2 M pixels: 56-169 B, plus about 15 %;
#: each further band adds its finished image and its slice of the stacked product (two float64).
_PRODUCT_BYTES = (192.0, 16.0)
#: Product pixels within this many product pixels of a kernel's support (keys, spline: 2; linear: 1) around a
#: nodata sample are nodata; the exact kernel and the deconvolution use the recovery filter's footprint.
_NODATA_REACH = {"keys": 2, "spline": 2, "linear": 1}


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


def _product_grid(points, margin, X, spacing, bands: int = 1):
    """``(xs, ys)``: the product pixels' x and y, spacing `X`, centred in `_inner_rectangle` of `points`.

    `spacing` is the user's value (None for the default), for the messages.
    A grid beyond `_MAX_PRODUCT_PIXELS`, or whose `bands` bands the memory
    cannot hold while they are computed (`_PRODUCT_BYTES`), is refused
    before anything is allocated.
    """
    x0, y0, x1, y1 = _inner_rectangle(points, margin)
    # in float first: a tiny spacing gives more pixels than an int of the message should spell (or inf)
    across, down = float(x1 - x0) / float(X), float(y1 - y0) / float(X)   # Python floats: inf, no warning
    cols_f = math.floor(across + 1e-9) + 1.0 if across < 2.0 ** 62 else math.inf
    rows_f = math.floor(down + 1e-9) + 1.0 if down < 2.0 ** 62 else math.inf
    if rows_f < 2 or cols_f < 2:
        raise ValueError(f"spacing {spacing!r} is too coarse: fewer than 2 x 2 product pixels fit in the samples' area")
    if rows_f * cols_f > _MAX_PRODUCT_PIXELS:
        dims = f" ({rows_f:.4g} x {cols_f:.4g})" if math.isfinite(rows_f * cols_f) else ""
        raise ValueError(f"spacing {X!r} gives a product of more than {_MAX_PRODUCT_PIXELS} pixels{dims}, too "
                         "large; use a coarser spacing")
    rows, cols = int(rows_f), int(cols_f)
    per_pixel = _PRODUCT_BYTES[0] + _PRODUCT_BYTES[1] * max(int(bands) - 1, 0)
    _memory.check(float(rows) * float(cols) * per_pixel,
                  what=f"a {rows} x {cols} product of {int(bands)} band(s) at spacing {X!r}",
                  advice="use a coarser spacing")
    gx0 = 0.5 * (x0 + x1) - 0.5 * (cols - 1) * X
    gy0 = 0.5 * (y0 + y1) - 0.5 * (rows - 1) * X
    return gx0 + np.arange(cols) * X, gy0 + np.arange(rows) * X


def _continued(block, filled, cells: int):
    """`block` (deviations from the mean, 0 where not `filled`) grown by `cells` on every side and continued.

    Every lattice point without a sample takes the deviation of the nearest
    sample (index space), times a raised cosine of its distance that falls
    from 1 to 0 over `cells`: beyond that, the mean.
    """
    from scipy.ndimage import distance_transform_edt

    dev = np.pad(block, cells)
    dist, (iy, ix) = distance_transform_edt(~np.pad(filled, cells), return_distances=True, return_indices=True)
    fade = 0.5 + 0.5 * np.cos(math.pi * np.minimum(dist / cells, 1.0))
    return dev[iy, ix] * fade


def _resample(u: UnionLattice, kernel, xs, ys):
    """The samples' interpolant at the grid ``x = xs[col], y = ys[row]`` (one band)."""
    # the samples as deviations from their mean: outside the block (and at the
    # unfilled points of a staggered block) a kernel then assumes the mean, not
    # zero, so a flat field stays flat; the exact sum first continues them
    # (`_continued`)
    mean = float(u.block[u.filled].mean())
    block = np.where(u.filled, u.block - mean, 0.0)
    r1, r2 = u.vectors
    Ru_inv = np.linalg.inv(np.column_stack([r1, r2]))
    gx, gy = np.meshgrid(xs - u.origin[0], ys - u.origin[1])
    a = Ru_inv[0, 0] * gx + Ru_inv[0, 1] * gy - u.start[0]   # column coordinate in the block
    b = Ru_inv[1, 0] * gx + Ru_inv[1, 1] * gy - u.start[1]   # row coordinate
    if kernel == "exact":
        # the exact sum over the block continued by _CONTINUATION cells (`_continued`): a sum cut at the
        # block's edge leaves sin(pi a) sin(pi b) sum (-1)^(i+j) q_ij / (pi^2 (a - j)(b - i)) over the
        # samples beyond it, the cell's corners carrying the samples' step there (docs/restore.md)
        block = _continued(block, u.filled, _CONTINUATION)
        return mean + _sinc_on_grid(block, Ru_inv, a + _CONTINUATION, b + _CONTINUATION)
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


#: The exact resampling's sum runs over the block continued by this many cells (`_continued`): the samples'
#: deviations from their mean at the block's edge fade to 0 over them instead of stopping there. Measured
#: (`pushbroom verify --restore`, edges whose normal lies along the fold of a cell corner): 0.0024-0.011
#: without, 0.0005-0.0028 with 4 cells, no better with 8 or 16.
_CONTINUATION = 4


def _pad_width(n: int) -> int:
    """The extension of `_deconvolve` on each side of an axis of `n` pixels (`_seamless_extension`)."""
    return int(min(max(16, n // 4), 256))


def _seamless_extension(img, before: int, total: int, axis: int):
    """`img` extended along `axis` to `total` samples, `before` of them ahead of it, with no seam at the wrap.

    The FFT's period joins the extension's end to its start. After the last
    sample the extension is the mirror image of the last ones, before the
    first the mirror image of the first ones; across the extension a raised
    cosine fades from the one to the other, so the periodic image is
    continuous everywhere. (Two mirror images meeting at a seam would put a
    step there, which the filter's sharp cell edge turns into ringing that
    reaches the image as ``1/distance``.)
    """
    a = np.moveaxis(img, axis, 0)
    n = a.shape[0]
    k = np.arange(total - n)
    after = a[np.clip(n - 1 - k, 0, n - 1)]               # a[n-1], a[n-2], ...: the mirror of the end
    ahead = a[np.clip(total - n - 1 - k, 0, n - 1)]       # ..., a[1], a[0]: the mirror of the start, at the wrap
    s = 0.5 - 0.5 * np.cos(math.pi * (k + 0.5) / (total - n))
    s = s.reshape((-1,) + (1,) * (a.ndim - 1))
    out = np.roll(np.concatenate([a, (1.0 - s) * after + s * ahead]), before, axis=0)
    return np.moveaxis(out, 0, axis)


def _deconvolve(img, chain: _Chain):
    """Apply ``D`` on the grid: seamless extension (`_seamless_extension`), FFT, crop."""
    from scipy import fft

    if chain.target is None:
        return img
    H, W = img.shape
    ph, pw = _pad_width(H), _pad_width(W)
    Hp = fft.next_fast_len(H + 2 * ph, real=True)
    Wp = fft.next_fast_len(W + 2 * pw, real=True)
    padded = _seamless_extension(_seamless_extension(img, ph, Hp, 0), pw, Wp, 1)
    X = chain.spacing
    wy = np.fft.fftfreq(Hp, d=X)[:, None]
    wx = np.fft.rfftfreq(Wp, d=X)[None, :]
    d = chain.filter(wx, wy)
    # the shift of the grid's origin is a phase: D is referred to the grid points themselves
    out = fft.irfft2(fft.rfft2(padded) * d, s=(Hp, Wp))
    return out[ph:ph + H, pw:pw + W]


def _scene_power(u: UnionLattice, sensor, beta, X, noise):
    """The scene spectrum at ``w_ref`` from the samples' periodogram (charge^2 length^2).

    ``P(w) ~ (S_obs(w) - sigma^2 A) / |H(w)|^2`` on the ring ``[0.25, 0.5] w_cut`` of the
    cell's inscribed circle, scaled by ``(|w| / w_ref)^beta`` to ``w_ref``; the mean over the ring.
    """
    A = float(abs(np.linalg.det(np.asarray(u.vectors))))
    per, wx, wy = _periodogram(u)
    per = per * A    # PSD per unit frequency area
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
    """Wavelet shrinkage of `img` (scikit-image's BayesShrink, soft thresholds, Daubechies-2) at noise `sigma`."""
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

