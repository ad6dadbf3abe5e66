"""The worked example of docs/real-data.md: a 0.5 m orthophoto seen by Sentinel-2 B4 and Pleiades PAN.

    python docs/make_real_data_example.py [OUTDIR]      # default: a temporary folder, removed at the end
    python docs/make_real_data_example.py OUTDIR --figure docs/figures/real_data_mtf.png

Every number of the worked example in docs/real-data.md comes from this
script (35 s and 1 GB on the project's 2-core machine). It

1. writes ``ortho.tif``: a 2048 x 2048, 0.5 m, EPSG:32633 GeoTIFF of uint16
   digital numbers (LZW, 256 x 256 tiles, scale 1e-4 to reflectance, nodata
   0), holding a band-limited texture with a 1/f amplitude spectrum, fields,
   roads, a nodata collar on the west side, and square tarps of known
   reflectance on uniform aprons, rotated 7 to 11 deg from the axes and drawn
   with exact pixel-area coverage (so the scene's own edge MTF is the 0.5 m
   pixel's, ``|sinc(p f cos psi) sinc(p f sin psi)|``, psi the normal's angle);
2. images it with ``pushbroom simulate ortho.tif -o OUT --preset sentinel2_b4
   --no-guard`` and ``--preset pleiades_pan --no-guard`` (the pixel size
   comes from the file; a real sensor has no guard filter);
3. makes what users do today: ``rasterio.warp.reproject(...,
   resampling=Resampling.average)`` to 10 m and 0.7 m grids, which is GDAL's
   ``gdalwarp -r average`` (the same GDAL warper; fractional-area weights);
4. measures, for each product: (a) the slanted-edge MTF of the tarp sides
   (`pushbroom.edge.measure_edges` on the band of samples each side's known
   geometry gives, the same in every product), MTF50 and MTF at Nyquist,
   against eq. (21) times the scene's edge MTF for the pushbroom product
   (and again with the presets' optics left out, whose long line-spread
   tails the bands cut) and against the averaging cell's transfer for the
   resampled one; what the edge search (``edge-mtf --auto``) finds; (b) the aliased
   fraction of the product's power on the texture alone (its spectrum is
   known: the part beyond the product's Nyquist band is imaged on its own);
   (c) the runtime of each;
5. writes the MTF figure (``--figure``) and ``results.json`` into OUTDIR, and
   prints the tables.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import math
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
FIGURE = HERE / "figures" / "real_data_mtf.png"

#: The orthophoto: size (pixels), pixel size (m), CRS, top-left corner (m).
SIZE = 2048
PIXEL = 0.5
CRS = "EPSG:32633"
CORNER = (400000.0, 5000000.0)
#: Digital numbers: reflectance x 10000 (scale 1e-4), 0 is nodata.
DN_SCALE = 1e-4
#: The texture: amplitude ~ 1/f, rolled off as exp(-(f / F_ROLL)^2) (cycles per metre).
F_ROLL = 1.0
#: The two sensors: preset, product spacing on the ground (m), label.
SENSORS = (("sentinel2_b4", 10.0, "Sentinel-2 B4, 10 m"), ("pleiades_pan", 0.7, "Pleiades PAN, 0.7 m"))
#: Margin (m) left out of the aliasing statistics on every side (the frame's border).
MARGIN_M = 32.0
#: Timed commands run this many times; the shortest is kept (the first run also imports what it needs).
REPEAT = 2


# ---------------------------------------------------------------------------- the scene
def texture(n: int, p: float, seed: int) -> np.ndarray:
    """Zero-mean, unit-variance random field, amplitude spectrum 1/f rolled off by exp(-(f/F_ROLL)^2)."""
    rng = np.random.default_rng(seed)
    fy = np.fft.fftfreq(n, d=p)[:, None]
    fx = np.fft.rfftfreq(n, d=p)[None, :]
    f = np.hypot(fx, fy)
    amp = np.exp(-(f / F_ROLL) ** 2) / np.maximum(f, 1.0 / (n * p / 4))
    amp[0, 0] = 0.0
    t = np.fft.irfft2(amp * (rng.standard_normal(f.shape) + 1j * rng.standard_normal(f.shape)), s=(n, n))
    return (t - t.mean()) / t.std()


def halfplane_coverage(d, psi_deg: float):
    """Fraction of a unit pixel inside the half-plane whose border passes at signed distance `d` (pixels,
    positive inside) from the pixel's centre, the border's normal at `psi_deg`: the CDF of the sum of two
    uniform variables of widths |cos psi| and |sin psi| (exact)."""
    A, B = abs(math.cos(math.radians(psi_deg))), abs(math.sin(math.radians(psi_deg)))
    A, B = max(A, B), min(A, B)
    d = np.asarray(d, dtype=np.float64)
    if B < 1e-12:
        return np.clip(0.5 + d / A, 0.0, 1.0)
    lo, hi = (A - B) / 2, (A + B) / 2
    a = np.abs(d)
    cdf_neg = np.where(a >= hi, 0.0, np.where(a > lo, (hi - a) ** 2 / (2 * A * B), 0.5 - a / A))
    return np.where(d >= 0, 1.0 - cdf_neg, cdf_neg)


def rectangle(cx, cy, hx, hy, beta):
    """A rectangle (pixels): centre, half sides along its own axes, rotation beta (deg)."""
    return {"kind": "rect", "c": (cx, cy), "h": (hx, hy), "beta": beta}


def coverage(shape_, n: int):
    """(rows slice, cols slice, coverage) of a rectangle or road: exact away from corners (one border per pixel)."""
    if shape_["kind"] == "rect":
        (cx, cy), (hx, hy), beta = shape_["c"], shape_["h"], shape_["beta"]
        r = (abs(hx * math.cos(math.radians(beta))) + abs(hy * math.sin(math.radians(beta))) + 2,
             abs(hx * math.sin(math.radians(beta))) + abs(hy * math.cos(math.radians(beta))) + 2)
        cols = slice(max(0, int(cx - r[0])), min(n, int(cx + r[0]) + 2))
        rows = slice(max(0, int(cy - r[1])), min(n, int(cy + r[1]) + 2))
    else:
        (cx, cy), hy, beta = shape_["c"], shape_["half_width"], shape_["beta"]
        cols, rows = slice(0, n), slice(0, n)
        hx = None
    y, x = np.mgrid[rows, cols].astype(np.float64)
    cb, sb = math.cos(math.radians(beta)), math.sin(math.radians(beta))
    u = (x - cx) * cb + (y - cy) * sb
    v = -(x - cx) * sb + (y - cy) * cb
    cov = halfplane_coverage(hy - v, beta + 90) * halfplane_coverage(hy + v, beta + 90)
    if hx is not None:
        cov = cov * halfplane_coverage(hx - u, beta) * halfplane_coverage(hx + u, beta)
    return rows, cols, cov


def paint(img, shape_, value):
    """Composite `value` (a number or an image-sized array) over `img` with the shape's area coverage."""
    rows, cols, cov = coverage(shape_, img.shape[0])
    val = value[rows, cols] if isinstance(value, np.ndarray) else value
    img[rows, cols] = img[rows, cols] * (1 - cov) + val * cov


#: Calibration sites, in metres in the image frame (x east from the first pixel's centre, y south): a uniform
#: apron and a tarp on it, both squares turned by beta (deg); reflectances. The large one serves both sensors
#: (a 360 m tarp: 36 Sentinel-2 samples a side, 120 m of apron around it), the three small ones Pleiades
#: (64 m tarps, 28 m of apron around them; one of 4:1 contrast).
SITES = (
    dict(name="large tarp", c=(600.0, 512.0), apron=600.0, tarp=360.0, beta=8.0, apron_r=0.05, tarp_r=0.45),
    dict(name="tarp A", c=(150.0, 210.0), apron=120.0, tarp=64.0, beta=7.0, apron_r=0.05, tarp_r=0.45),
    dict(name="tarp B", c=(150.0, 512.0), apron=120.0, tarp=64.0, beta=9.0, apron_r=0.05, tarp_r=0.20),
    dict(name="tarp C", c=(150.0, 814.0), apron=120.0, tarp=64.0, beta=11.0, apron_r=0.05, tarp_r=0.45),
)
#: Fields (metres): centre, half sides, rotation, mean reflectance; their texture is half the ground's.
FIELDS = (((125, 60), (150, 55), 17.0, 0.22), ((550, 75), (210, 60), -4.0, 0.08),
          ((900, 150), (80, 150), 33.0, 0.18), ((350, 950), (190, 70), 21.0, 0.10),
          ((825, 950), (150, 60), -13.0, 0.24), ((975, 600), (45, 200), 2.0, 0.07))
#: Roads (metres): a point, the direction (deg), half width, reflectance.
ROADS = (((0.0, 135.0), 23.0, 4.0, 0.30), ((750.0, 0.0), 112.0, 4.0, 0.32), ((0.0, 895.0), -6.0, 3.0, 0.28))
#: Shortest edge stretch the search accepts, in product samples: the default (32) for Pleiades; the large
#: tarp's sides are 36 Sentinel-2 samples long, of which about 28 lie clear of its corners.
MIN_LENGTH = {"sentinel2_b4": 16, "pleiades_pan": 32}


def collar(n: int) -> np.ndarray:
    """The nodata collar: the west side of the frame, 18 m wide at the top, 59 m at the bottom."""
    rows, cols = np.mgrid[0:n, 0:n]
    return cols < 36 + 0.04 * rows


def make_scene(outdir: Path) -> dict:
    """Write ortho.tif and texture.tif; return the tarps' edges (world coordinates) and the texture."""
    import rasterio
    from affine import Affine

    n, p = SIZE, PIXEL
    t = texture(n, p, seed=20261224)
    ground = 0.14 + 0.035 * t
    img = ground.copy()
    for (cx, cy), (hx, hy), beta, r in FIELDS:
        paint(img, rectangle(cx / p, cy / p, hx / p, hy / p, beta), r + 0.0175 * t)
    for (x0, y0), beta, half, r in ROADS:
        paint(img, {"kind": "road", "c": (x0 / p, y0 / p), "half_width": half / p, "beta": beta}, r + 0.01 * t)
    edges = []
    for s in SITES:
        cx, cy = s["c"]
        paint(img, rectangle(cx / p, cy / p, s["apron"] / p / 2, s["apron"] / p / 2, s["beta"]), s["apron_r"])
        paint(img, rectangle(cx / p, cy / p, s["tarp"] / p / 2, s["tarp"] / p / 2, s["beta"]), s["tarp_r"])
        for k in range(4):   # the tarp's four sides: midpoint, normal from the dark apron into the bright tarp
            ang = s["beta"] + 90.0 * k
            nx, ny = math.cos(math.radians(ang)), math.sin(math.radians(ang))
            mx, my = cx + nx * s["tarp"] / 2, cy + ny * s["tarp"] / 2
            edges.append(dict(site=s["name"], normal_deg=(ang + 180.0) % 360.0, length_m=s["tarp"],
                              world=(CORNER[0] + mx + 0.5 * p, CORNER[1] - my - 0.5 * p),
                              contrast=s["tarp_r"] - s["apron_r"], margin_m=(s["apron"] - s["tarp"]) / 2))
    dn = np.clip(np.round(img / DN_SCALE), 1, 65535).astype(np.uint16)
    dn[collar(n)] = 0
    transform = Affine(p, 0.0, CORNER[0], 0.0, -p, CORNER[1])
    profile = dict(driver="GTiff", width=n, height=n, count=1, crs=CRS, transform=transform, tiled=True,
                   blockxsize=256, blockysize=256)
    with rasterio.open(outdir / "ortho.tif", "w", dtype="uint16", nodata=0, compress="lzw", predictor=2,
                       **profile) as ds:
        ds.write(dn, 1)
        ds.set_band_description(1, "red")
        ds.scales, ds.offsets, ds.units = (DN_SCALE,), (0.0,), ("reflectance",)
    with rasterio.open(outdir / "texture.tif", "w", dtype="float32", compress="deflate", predictor=3,
                       **profile) as ds:
        ds.write(ground.astype(np.float32), 1)
    return {"edges": edges, "ground": ground, "transform": transform, "collar_pixels": int(collar(n).sum())}


# ---------------------------------------------------------------------------- the products
def run_simulate(path: Path, preset, out: Path, *extra, repeat: int = 1) -> float:
    """``pushbroom simulate PATH -o OUT --preset PRESET --no-guard [EXTRA]``, in process; the shortest wall
    time (s) of `repeat` runs."""
    from pushbroom_cli.main import main

    argv = ["simulate", str(path), "-o", str(out), *(["--preset", preset] if preset else []), "--no-guard",
            "--overwrite", *extra]
    elapsed = math.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        with contextlib.redirect_stdout(io.StringIO()) as said:
            code = main(argv)
        elapsed = min(elapsed, time.perf_counter() - t0)
        if code != 0:
            raise SystemExit(f"pushbroom {' '.join(argv)} failed with exit code {code}")
    print("  pushbroom " + " ".join(argv) + "\n    " + "\n    ".join(said.getvalue().strip().splitlines()[:2]))
    return elapsed


def average_grid(spacing: float):
    """The north-up grid of `spacing` metres on the orthophoto's top-left corner, whole cells only."""
    from affine import Affine

    cells = int(math.floor(SIZE * PIXEL / spacing + 1e-9))
    return Affine(spacing, 0.0, CORNER[0], 0.0, -spacing, CORNER[1]), cells


def run_average(src_path: Path, spacing: float, out: Path, repeat: int = 1) -> float:
    """``gdalwarp -r average -tr S S`` through rasterio (the same GDAL warper): read, warp, write; the
    shortest wall time of `repeat` runs."""
    return min(_average(src_path, spacing, out) for _ in range(repeat))


def _average(src_path: Path, spacing: float, out: Path) -> float:
    import rasterio
    from rasterio.warp import Resampling, reproject

    t0 = time.perf_counter()
    with rasterio.open(src_path) as src:
        data, profile = src.read(1), src.profile
        scales, offsets, units, desc = src.scales, src.offsets, src.units, src.descriptions
        transform, crs, nodata = src.transform, src.crs, src.nodata
    dst_t, cells = average_grid(spacing)
    dst = np.zeros((cells, cells), data.dtype)
    reproject(data, dst, src_transform=transform, src_crs=crs, src_nodata=nodata, dst_transform=dst_t,
              dst_crs=crs, dst_nodata=nodata, resampling=Resampling.average)
    profile.update(width=cells, height=cells, transform=dst_t, blockxsize=256, blockysize=256,
                   tiled=cells >= 256)
    with rasterio.open(out, "w", **profile) as ds:
        ds.write(dst, 1)
        ds.scales, ds.offsets, ds.units = scales, offsets, units
        ds.set_band_description(1, desc[0] or "band1")
    return time.perf_counter() - t0


# ---------------------------------------------------------------------------- (a) edge MTF
def sinc(x):
    return np.sinc(x)


def pixel_mtf(f, psi_deg, width):
    """Transfer of a square box of side `width` along a normal at psi_deg: |sinc(w f cos psi) sinc(w f sin psi)|."""
    c, s = math.cos(math.radians(psi_deg)), math.sin(math.radians(psi_deg))
    return np.abs(sinc(width * f * c) * sinc(width * f * s))


def dirichlet(f, n: int, p: float):
    """|sin(n pi f p) / (n sin(pi f p))|: the mean of n samples at spacing p."""
    x = np.pi * np.asarray(f, float) * p
    with np.errstate(invalid="ignore", divide="ignore"):
        out = np.sin(n * x) / (n * np.sin(x))
    return np.abs(np.where(np.abs(np.sin(x)) < 1e-15, 1.0, out))


def average_mtf(f, psi_deg, spacing):
    """The average's edge MTF: area coverage of the cell (integer ratio: exactly the cell's box, since pixel
    areas add up); fractional weights: the pixels held constant (a second 0.5 m box) times the cell's box,
    times the scene's own 0.5 m pixel."""
    ratio = spacing / PIXEL
    if abs(ratio - round(ratio)) < 1e-9:
        return pixel_mtf(f, psi_deg, spacing)
    return pixel_mtf(f, psi_deg, spacing) * pixel_mtf(f, psi_deg, PIXEL) ** 2


def pushbroom_mtf(sensor, m_per_unit, f, psi_deg):
    """Eq. (21) without the guard filter (theory.mtf_polar, the preset's optics and TDI included) times the
    scene's own edge MTF (its 0.5 m pixel, up to the input's Nyquist square), at `f` cycles per metre along
    the normal psi (the array lies along +x)."""
    from pushbroom import theory

    f = np.asarray(f, dtype=float)
    c, s = abs(math.cos(math.radians(psi_deg))), abs(math.sin(math.radians(psi_deg)))
    in_band = (f * c < 0.5 / PIXEL) & (f * s < 0.5 / PIXEL)     # the input holds nothing beyond its Nyquist
    return np.abs(theory.mtf_polar(sensor, f * m_per_unit, psi_deg, guard=False)) * pixel_mtf(f, psi_deg, PIXEL) \
        * in_band


def first_half(f, mtf):
    """First frequency where `mtf` falls to 0.5 (linear interpolation), nan if it does not."""
    below = np.nonzero(mtf <= 0.5)[0]
    if len(below) == 0 or below[0] == 0:
        return float("nan")
    k = below[0]
    return float(f[k - 1] + (0.5 - mtf[k - 1]) * (f[k] - f[k - 1]) / (mtf[k] - mtf[k - 1]))


def auto_found(path: Path, truth: list, spacing: float, min_length: int) -> tuple:
    """What ``pushbroom edge-mtf PATH --auto`` finds: (edges found, how many of them are tarp sides)."""
    import rasterio

    from pushbroom.edge import find_edges

    with rasterio.open(path) as ds:
        T = ds.transform
    found = find_edges(str(path), min_length=min_length * spacing)
    hits = set()
    for e in found.edges:
        wx, wy = T * (e.center[0] / spacing + 0.5, e.center[1] / spacing + 0.5)
        for k, t in enumerate(truth):
            if not measurable(t, spacing):
                continue
            dx, dy = wx - t["world"][0], -(wy - t["world"][1])     # world offset in the image frame (y south)
            nx, ny = math.cos(math.radians(t["normal_deg"])), math.sin(math.radians(t["normal_deg"]))
            same = abs(((e.normal_angle - t["normal_deg"] + 90.0) % 180.0) - 90.0) < 3.0
            if same and abs(dx * nx + dy * ny) < 3 * spacing and abs(-dx * ny + dy * nx) < t["length_m"] / 2:
                hits.add(k)
    return len(found.edges), len(hits)


#: The band measured on each tarp side: its central part (clear of the corners), and across it the apron's
#: margin less two samples (wide: the diffraction's line spread has long tails). Sides shorter than
#: `MIN_SIDE` samples or with fewer than `MIN_HALF` samples of apron are not measured.
SIDE_FRACTION = 0.7
MIN_SIDE, MIN_HALF = 16, 7


def measurable(t: dict, spacing: float) -> bool:
    """Whether a tarp side is long enough and has apron enough around it in samples of `spacing`."""
    return SIDE_FRACTION * t["length_m"] >= MIN_SIDE * spacing and t["margin_m"] - 2 * spacing >= MIN_HALF * spacing


def tarp_edges(path: Path, truth: list, spacing: float):
    """Measure every tarp side of `path` on the band its known geometry gives (`measure_edges` with the
    sides as found edges): [(truth edge, EdgeMTF)]. The same bands in every product."""
    import rasterio

    from pushbroom.edge import EdgeSearch, FoundEdge, measure_edges

    with rasterio.open(path) as ds:
        inv = ~ds.transform
    sides = []
    for k, t in enumerate(truth):
        if not measurable(t, spacing):
            continue
        half = t["margin_m"] - 2 * spacing
        nx, ny = math.cos(math.radians(t["normal_deg"])), math.sin(math.radians(t["normal_deg"]))
        ends = []
        for sgn in (-1.0, 1.0):   # along the side, in the image frame (y south), then to world
            ex = t["world"][0] + sgn * (-ny) * SIDE_FRACTION * t["length_m"] / 2
            ey = t["world"][1] - sgn * nx * SIDE_FRACTION * t["length_m"] / 2
            col, row = inv * (ex, ey)
            ends.append(np.array([(col - 0.5) * spacing, (row - 0.5) * spacing]))
        sides.append(FoundEdge(id=k + 1, center=(ends[0] + ends[1]) / 2, p0=ends[0], p1=ends[1],
                               normal_angle=t["normal_deg"], length=SIDE_FRACTION * t["length_m"],
                               half_width=half, contrast=t["contrast"], cnr=math.nan, bend=math.nan,
                               edge_angle=math.nan, reason=None))
    f = np.linspace(0.0, 1.0 / spacing, 129)
    survey = measure_edges(str(path), EdgeSearch(edges=tuple(sides), rejected=()), frequencies=f)
    for e in survey.rejected:
        print(f"    {path.name}: {truth[e.id - 1]['site']} side at {truth[e.id - 1]['normal_deg']:.0f} deg not "
              f"measured: {e.reason}")
    return [(truth[m.edge.id - 1], m.result) for m in survey.edges]


def direction(normal_deg: float) -> str:
    """"across-track" for a normal near the array (x, phi ~ 0), "along-track" near the scan (y, phi ~ 90)."""
    c = abs(math.cos(math.radians(normal_deg)))
    return "across-track" if c > math.sqrt(0.5) else "along-track"


def edge_table(measured, model, spacing):
    """Per direction: edges, MTF50 and MTF at Nyquist measured (median) and modelled (median over the edges'
    normals), the largest |measured - model| up to Nyquist, the mean curves for the figure."""
    nyq = 0.5 / spacing
    rows = {}
    for t, r in measured:
        d = direction(t["normal_deg"])
        theory_curve = model(r.frequency, t["normal_deg"])
        fine = np.linspace(0.0, 2 * nyq, 4001)
        band = r.frequency <= nyq + 1e-12
        rows.setdefault(d, []).append(dict(
            mtf50=float(r.mtf50), mtf50_model=first_half(fine, model(fine, t["normal_deg"])),
            nyquist=float(r.at(nyq)), nyquist_model=float(model(np.array([nyq]), t["normal_deg"])[0]),
            max_diff=float(np.max(np.abs(r.mtf[band] - theory_curve[band]))), normal=t["normal_deg"],
            large=t["site"] == SITES[0]["name"],
            site=t["site"], curve=r.mtf, model_curve=theory_curve, frequency=r.frequency))
    out = {}
    for d, es in sorted(rows.items()):
        out[d] = dict(
            edges=len(es), normals=sorted(round(e["normal"], 1) for e in es),
            mtf50=float(np.median([e["mtf50"] for e in es])),
            mtf50_range=[float(min(e["mtf50"] for e in es)), float(max(e["mtf50"] for e in es))],
            mtf50_model=float(np.median([e["mtf50_model"] for e in es])),
            nyquist=float(np.median([e["nyquist"] for e in es])),
            nyquist_range=[float(min(e["nyquist"] for e in es)), float(max(e["nyquist"] for e in es))],
            nyquist_model=float(np.median([e["nyquist_model"] for e in es])),
            max_diff=float(max(e["max_diff"] for e in es)),
            max_diff_large=float(max((e["max_diff"] for e in es if e["large"]), default=math.nan)),
            frequency=es[0]["frequency"], curve=np.mean([e["curve"] for e in es], axis=0),
            model_curve=np.mean([e["model_curve"] for e in es], axis=0))
    return out


# ---------------------------------------------------------------------------- (b) aliasing
def dct_split(ground: np.ndarray, spacing: float):
    """(DCT-II coefficients of the mean-removed texture, the in-band mask |f_x|, |f_y| < 1/(2 spacing), the
    frequencies): the half-sample-symmetric extension is the simulator's reflect boundary (theory sec. 6)."""
    from scipy.fft import dctn

    n = ground.shape[0]
    C = dctn(ground - ground.mean(), type=2, norm="ortho", workers=-1)
    f = np.arange(n) / (2 * n * PIXEL)
    inband = (f[:, None] < 0.5 / spacing) & (f[None, :] < 0.5 / spacing)
    return C, inband, f


def dct_basis(x_px: np.ndarray, n: int) -> np.ndarray:
    """(len(x), n) orthonormal DCT-II synthesis functions at positions `x_px` (pixels, 0 = first centre)."""
    k = np.arange(n)
    B = np.cos(np.pi * k[None, :] * (2 * np.asarray(x_px, float)[:, None] + 1) / (2 * n)) * math.sqrt(2.0 / n)
    B[:, 0] = math.sqrt(1.0 / n)
    return B


def interior(a: np.ndarray, spacing: float) -> np.ndarray:
    m = int(math.ceil(MARGIN_M / spacing))
    return a[m:-m, m:-m]


def aliasing(outdir: Path, scene: dict, preset: str, spacing: float, sensor, m_per_unit: float) -> dict:
    """Aliased fraction of each product's power on the texture alone (docs/real-data.md explains the method)."""
    import rasterio
    from scipy.fft import idctn

    import pushbroom
    from pushbroom import theory

    ground = scene["ground"]
    C, inband, f = dct_split(ground, spacing)
    out_part = idctn(np.where(inband, 0.0, C), type=2, norm="ortho", workers=-1)
    with rasterio.open(outdir / "texture.tif") as ds:
        profile = ds.profile
    out_path = outdir / f"texture_beyond_nyquist_{preset}.tif"
    with rasterio.open(out_path, "w", **profile) as ds:
        ds.write(out_part.astype(np.float32), 1)
    # the pushbroom product: P(texture) and P(its part beyond Nyquist); P(in-band part) = the difference
    # is exactly the alias-free sampling of the in-band scene (the simulator is exact, the lattice's cell is
    # the Nyquist square)
    from pushbroom.scene import open_scene

    t0 = time.perf_counter()   # in memory (a path alone is read out of core, as dask arrays)
    full = pushbroom.simulate(open_scene(outdir / "texture.tif", lazy=False), sensor, guard=False,
                              restored=False).charge
    t_charge = time.perf_counter() - t0
    beyond = pushbroom.simulate(open_scene(out_path, lazy=False), sensor, guard=False, restored=False).charge
    qi, qo = interior(full, spacing), interior(beyond, spacing)
    power = float(np.mean((qi - qi.mean()) ** 2))
    pb = float(np.mean(qo ** 2)) / power
    # the same from the spectrum: sum |C|^2 |H|^2 beyond Nyquist over the total (random phases)
    fx, fy = np.meshgrid(f * m_per_unit, f * m_per_unit)
    H2 = np.abs(theory.transfer(sensor, fx, fy, guard=False)) ** 2
    P = np.abs(C) ** 2 * H2
    pb_predicted = float(P[~inband].sum() / (P.sum() - P[0, 0]))
    # the average: P(texture), P(beyond Nyquist), and L: the in-band texture through the average's own
    # transfer, sampled at the cell centres (DCT synthesis at those points): P - L is every aliased part,
    # the scene's content beyond Nyquist and, on a grid of fractional ratio, the resampling's own images
    from rasterio.warp import Resampling, reproject

    dst_t, cells = average_grid(spacing)

    def warp(a):
        dst = np.zeros((cells, cells), np.float32)
        reproject(a.astype(np.float32), dst, src_transform=scene["transform"], src_crs=CRS, dst_transform=dst_t,
                  dst_crs=CRS, resampling=Resampling.average)
        return dst.astype(np.float64)

    a_full, a_beyond = warp(ground), warp(out_part)
    ratio = spacing / PIXEL
    if abs(ratio - round(ratio)) < 1e-9:
        G = dirichlet(f, int(round(ratio)), PIXEL)
    else:
        G = np.abs(sinc(spacing * f) * sinc(PIXEL * f))
    centres = ((np.arange(cells) + 0.5) * spacing) / PIXEL - 0.5
    B = dct_basis(centres, ground.shape[0]) * G[None, :]
    L = B @ np.where(inband, C, 0.0) @ B.T + ground.mean()
    ai, ao, li = interior(a_full, spacing), interior(a_beyond, spacing), interior(L, spacing)
    apower = float(np.mean((ai - ai.mean()) ** 2))
    return dict(pushbroom=pb, pushbroom_predicted=pb_predicted, average=float(np.mean((ai - li) ** 2)) / apower,
                average_beyond=float(np.mean(ao ** 2)) / apower, charge_only_s=t_charge,
                texture_beyond_fraction=float((np.abs(C[~inband]) ** 2).sum() / (np.abs(C) ** 2).sum()))


# ---------------------------------------------------------------------------- figure
def figure(results: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(9.0, 3.6), dpi=90)
    for ax, (preset, spacing, label) in zip(axes, SENSORS):
        r = results[preset]
        nyq = 0.5 / spacing
        for d, colour in (("across-track", "tab:blue"), ("along-track", "tab:red")):
            e = r["edges_pushbroom"].get(d)
            if e is None:
                continue
            ax.plot(e["frequency"] / nyq, e["curve"], color=colour, lw=1.6, label=f"pushbroom {d}, measured")
            ax.plot(e["frequency"] / nyq, e["model_curve"], color=colour, lw=1.0, ls="--",
                    label=f"eq. (21) x scene, {d}")
        e = r["edges_average"].get("across-track") or next(iter(r["edges_average"].values()))
        ax.plot(e["frequency"] / nyq, e["curve"], color="0.35", lw=1.6, label="gdalwarp -r average, measured")
        ax.plot(e["frequency"] / nyq, e["model_curve"], color="0.35", lw=1.0, ls=":",
                label="average: cell's box x scene")
        ax.axvline(1.0, color="0.6", lw=0.8)
        ax.set_xlim(0, 2)
        ax.set_ylim(0, 1.02)
        ax.set_title(label, fontsize=10)
        ax.set_xlabel("frequency / Nyquist of the product", fontsize=9)
        ax.tick_params(labelsize=8)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("MTF (tarp edges)", fontsize=9)
    axes[1].legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)


# ---------------------------------------------------------------------------- main
def _f(x, digits=3):
    return "n/a" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{digits}g}"


def run(outdir: Path, figure_path: Path) -> dict:
    from pushbroom import presets

    start = time.perf_counter()
    t0 = time.perf_counter()
    scene = make_scene(outdir)
    t_scene = time.perf_counter() - t0
    print(f"wrote {outdir / 'ortho.tif'} ({SIZE} x {SIZE}, {PIXEL} m, uint16 DN, LZW, nodata 0: "
          f"{scene['collar_pixels']} collar pixels) in {t_scene:.1f} s")
    results = {}
    for preset, spacing, label in SENSORS:
        sensor = presets.load(preset)
        m_per_unit = sensor.length_unit.ground_metres(sensor.pitch)
        sim_dir = outdir / preset
        t_sim = run_simulate(outdir / "ortho.tif", preset, sim_dir, repeat=REPEAT)
        avg_path = outdir / f"average_{preset}.tif"
        t_avg = run_average(outdir / "ortho.tif", spacing, avg_path, repeat=REPEAT)
        t_charge = run_simulate(outdir / "ortho.tif", preset, outdir / f"{preset}_charge_only", "--charge-only",
                                repeat=REPEAT)
        # the same sensor without its optics factor: the slanted-edge window holds the whole line spread
        plain = sensor.replace(factors=tuple(f for f in sensor.factors if type(f).__name__ != "DiffractionOptics"))
        (outdir / f"{preset}_no_optics.toml").write_text(plain.to_toml())
        run_simulate(outdir / "ortho.tif", None, outdir / f"{preset}_no_optics", "--charge-only", "--sensor",
                     str(outdir / f"{preset}_no_optics.toml"))
        no_optics = edge_table(tarp_edges(outdir / f"{preset}_no_optics" / "charge.tif", scene["edges"], spacing),
                               lambda f, psi: pushbroom_mtf(plain, m_per_unit, f, psi), spacing)
        meta = json.loads((sim_dir / "metadata.json").read_text())
        pb = tarp_edges(sim_dir / "charge.tif", scene["edges"], spacing)
        av = tarp_edges(avg_path, scene["edges"], spacing)
        found = {"pushbroom": auto_found(sim_dir / "charge.tif", scene["edges"], spacing, MIN_LENGTH[preset]),
                 "average": auto_found(avg_path, scene["edges"], spacing, MIN_LENGTH[preset])}
        results[preset] = dict(
            label=label, spacing=spacing, simulate_s=t_sim, charge_only_cli_s=t_charge, average_s=t_avg,
            no_optics_max_diff={d: e["max_diff"] for d, e in no_optics.items()},
            pixel_size=meta["pixel_size"], pixel_size_source=meta["pixel_size_source"],
            nodata=meta.get("nodata"), shapes=meta["shapes"], auto_found=found, tarp_sides=sum(measurable(t, spacing) for t in scene["edges"]),
            edges_pushbroom=edge_table(pb, lambda f, psi: pushbroom_mtf(sensor, m_per_unit, f, psi), spacing),
            edges_average=edge_table(av, lambda f, psi: average_mtf(f, psi, spacing), spacing),
            aliasing=aliasing(outdir, scene, preset, spacing, sensor, m_per_unit))
    figure(results, figure_path)
    total = time.perf_counter() - start
    print_tables(results, total)
    print(f"figure: {figure_path} ({figure_path.stat().st_size / 1024:.0f} KiB)")
    clean = {k: {kk: vv for kk, vv in v.items()} for k, v in results.items()}
    for v in clean.values():
        for key in ("edges_pushbroom", "edges_average"):
            v[key] = {d: {kk: vv for kk, vv in e.items() if kk not in ("frequency", "curve", "model_curve")}
                      for d, e in v[key].items()}
    clean["total_s"] = total
    (outdir / "results.json").write_text(json.dumps(clean, indent=2, default=float))
    return results


def print_tables(results: dict, total: float) -> None:
    print("\n(a) slanted-edge MTF of the tarp edges (frequencies in cycles/m; median over the edges, "
          "[range]; model: eq. (21) x scene pixel for pushbroom, the cell's box x scene for the average)")
    print("| sensor | product | direction | edges | MTF50 measured | MTF50 model | MTF at Nyquist measured |"
          " MTF at Nyquist model | max abs(measured - model) up to Nyquist: all edges; large tarp |")
    print("|---|---|---|---|---|---|---|---|---|")
    for preset, r in results.items():
        for prod, key in (("pushbroom simulate", "edges_pushbroom"), ("gdalwarp -r average", "edges_average")):
            for d, e in r[key].items():
                print(f"| {r['label']} | {prod} | {d} | {e['edges']} | {e['mtf50']:.4g} "
                      f"[{e['mtf50_range'][0]:.4g}-{e['mtf50_range'][1]:.4g}] | {_f(e['mtf50_model'], 4)} | "
                      f"{e['nyquist']:.3f} [{e['nyquist_range'][0]:.3f}-{e['nyquist_range'][1]:.3f}] | "
                      f"{e['nyquist_model']:.3f} | {e['max_diff']:.3f}; {e['max_diff_large']:.4f} |")
    for preset, r in results.items():
        print(f"  {r['label']}, the preset without its optics factor (pushbroom simulate --sensor): max "
              "abs(measured - model) up to Nyquist " + ", ".join(
                  f"{d} {v:.2g}" for d, v in r["no_optics_max_diff"].items()))
    for preset, r in results.items():
        (npb, hpb), (nav, hav) = r["auto_found"]["pushbroom"], r["auto_found"]["average"]
        print(f"  the edge search (edge-mtf --auto, stretches of {MIN_LENGTH[preset]} samples or more) on "
              f"{r['label']}: pushbroom {npb} edges, {hpb} of the {r['tarp_sides']} tarp sides; average {nav} "
              f"edges, {hav} tarp sides")
    print("\n(b) aliased fraction of the product's power, texture alone (interior, "
          f"{MARGIN_M:g} m margin)")
    print("| sensor | texture's power beyond Nyquist | pushbroom measured | pushbroom from the spectrum |"
          " average: all aliasing | average: from beyond Nyquist |")
    print("|---|---|---|---|---|---|")
    for preset, r in results.items():
        a = r["aliasing"]
        print(f"| {r['label']} | {a['texture_beyond_fraction']:.3f} | {a['pushbroom']:.4f} | "
              f"{a['pushbroom_predicted']:.4f} | {a['average']:.4f} | {a['average_beyond']:.4f} |")
    print(f"\n(c) runtime (wall clock, s, best of {REPEAT}; simulate: the whole command, charge and restored image "
          "written; average: read, warp, write)")
    print("| sensor | pushbroom simulate --no-guard | the same, --charge-only | simulate() in memory, charge "
          "only, no nodata | gdalwarp -r average |")
    print("|---|---|---|---|---|")
    for preset, r in results.items():
        print(f"| {r['label']} | {r['simulate_s']:.1f} | {r['charge_only_cli_s']:.1f} | "
              f"{r['aliasing']['charge_only_s']:.1f} | {r['average_s']:.2f} |")
    print("\nnodata (the collar): input pixels masked, charge samples and restored pixels marked NaN")
    for preset, r in results.items():
        nd = r["nodata"] or {}
        shape = r["shapes"]
        nq, nr = shape["charge"][0] * shape["charge"][1], shape["restored"][0] * shape["restored"][1]
        print(f"  {r['label']}: {nd.get('input_pixels')} input pixels ({100 * nd.get('input_pixels', 0) / nr:.1f} %); "
              f"charge {nd.get('charge_samples')} of {nq} ({100 * nd.get('charge_samples', 0) / nq:.1f} %); "
              f"restored {nd.get('restored_pixels')} of {nr} ({100 * nd.get('restored_pixels', 0) / nr:.1f} %)")
    print(f"\nwhole script: {total:.0f} s")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("outdir", nargs="?", help="folder for the files (default: a temporary one, removed)")
    parser.add_argument("--figure", default=str(FIGURE), help=f"the MTF figure (default {FIGURE})")
    args = parser.parse_args(argv)
    if args.outdir is None:
        tmp = Path(tempfile.mkdtemp(prefix="pushbroom-real-data-"))
        try:
            run(tmp, Path(args.figure))
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
    else:
        out = Path(args.outdir)
        out.mkdir(parents=True, exist_ok=True)
        run(out, Path(args.figure))
    return 0


if __name__ == "__main__":
    sys.exit(main())
