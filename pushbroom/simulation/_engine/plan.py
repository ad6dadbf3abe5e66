"""The plan of one simulation: which route computes the charge and the restored image, at what cost.

`make_plan` chooses, once, from the sensor, the frame, the boundary, the
guard filter and its cell, the working dtype, the sensor's arrays and the
band or line offsets, how `pushbroom.simulate` (``engine="memory"``) or
`pushbroom.simulate_chunked` (``engine="chunked"``) will run, and estimates
its peak memory and its time in units of one ``scipy.fft`` ``rfft2`` +
``irfft2`` pair of the same image (the floor every benchmark of the project
is measured against, benchmarks/bench_simulate.py). Both engines execute
the `Plan` they are given; neither chooses a route of its own.

Routes (`ROUTES`) say how the restored image is made, charges (`CHARGES`)
how the lattice samples are; docs/simulator.md explains each.

>>> from pushbroom import Sensor
>>> s = Sensor(4.0, 4.0, 4.0, 1.0, 3.46, 3.46, scan_angle=60)
>>> p = make_plan(s, (512, 512), guard=False, boundary="periodic", dtype=np.float32)
>>> p.route, p.charge
('off-fold', 'fold-buffers')
>>> make_plan(s, (512, 512), guard=False, restored=False).charge
'chirp-z-alone'
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from pushbroom._shared import memory as _memory
from pushbroom._shared.checks import working_dtype
from pushbroom.sensor import Sensor
from pushbroom.simulation._engine.folding import AliasFold, _Layout, fold_axis
from pushbroom.simulation._engine.lattice import LatticeBlock, _extent, default_block
from pushbroom.simulation._engine.resources import Resources, current
from pushbroom.simulation._engine.sampling import aligned_vector
from pushbroom.simulation._engine.spectrum import _complex_dtype, full_box, period_shape_for, real_kernel
from pushbroom.simulation._engine.spread_fold import SpreadFold

__all__ = ["Plan", "make_plan", "working_dtype", "ROUTES", "CHARGES", "ENGINES"]

#: How the restored image is made (and, for the charge alone, that no image is).
ROUTES = {
    "guard-box": "guard on: the spectrum inside the guard cell's bounding box, H(w) applied, "
                 "evaluated at the lattice and on the grid (eqs. (13)-(14))",
    "off-fold": "guard off: the spectrum streamed line by line into the zone fold, every alias moved into "
                "the cell by an exact per-class pass (eq. (13) without the guard)",
    "off-spread": "guard off: the zones spread onto an oversampled grid of the cell (float32, many classes)",
    "off-nufft": "guard off: a type-1 NUFFT of the whole folded spectrum (float64, many classes)",
    "off-voronoi": "guard off, Voronoi cell: a type-1 NUFFT with the hexagonal cell's fold",
    "off-charge": "guard off, the charge alone: no restored image",
    "focal": "several arrays on one focal plane or moved lines: each array's lattice from one spectrum",
    "chunked-box": "out of core, guard on: the guard box's exact DFT summed over row blocks",
    "chunked-fold": "out of core, guard off: the zone fold's stages as dask tasks, with transposes",
    "chunked-charge": "out of core, guard off, the charge alone",
}

#: How the lattice samples (the charge) are computed.
CHARGES = {
    "lattice-series": "the guard box's series at the lattice points (chirp-z along an aligned vector, "
                      "else a type-2 NUFFT)",
    "chirp-z": "two chirp-z passes along the lattice vector that lies along an image axis, streamed",
    "chirp-z-alone": "two chirp-z passes straight from the image's transform (charge only)",
    "nufft-alone": "type-2 NUFFTs from the image's transform (charge only, rotated array)",
    "mirrored": "two NUFFTs from a quarter plane each (charge only, reflect, rotated, real kernel)",
    "cell-grid": "read from the spread fold's cell grid, deconvolved (reflect, one block in the frame)",
    "fold-buffers": "interpolated from the zone fold's pass-2 buffers (float32, aligned vector)",
    "streamed-nufft": "type-2 NUFFTs of the spectrum's column blocks, streamed",
    "whole-nufft": "a type-2 NUFFT of the whole spectrum",
    "focal": "each array's and each moved line's samples (pushbroom.simulation._engine.focal)",
    "slab-nufft": "out of core: a type-2 NUFFT per slab of the spectrum, summed",
}

ENGINES = ("memory", "chunked")

#: float32 restored images of an array along an axis go through the spread
#: fold (`SpreadFold`) rather than the zone fold (`AliasFold`) when the zone
#: fold would make more than this many inverse FFTs per line
#: (`AliasFold.transforms_per_line`), or when its zones carry more than one
#: sub-bin modulation along A (a pitch that does not divide the period: each
#: class adds two transforms per output line in its second pass).  Measured
#: at scan 60 deg, periodic, best of 4: 4096^2 at pitch 4, 6 and 8 px (4.5,
#: 6.2 and 7.9 transforms per line, one class) 0.76 / 1.03-1.25 / 1.03-1.17 s
#: by zones against 0.91 / 0.82 / 0.82 s spread; at pitch 5 (5 classes)
#: 1.33-1.59 s against 0.82-0.86 s; 4093^2 at pitch 4 (4 classes) 2.0-2.5 s
#: against 1.1-1.2 s.  Reflect at 4096^2, pitch 4 and 16 px: 2.51 -> 1.76 s
#: and 5.33 -> 2.62 s.  On a commensurate lattice (one transform per line,
#: one class) the zone fold stays faster: 1.1 s against 2.2 s periodic, 1.9 s
#: against 2.1 s reflect.
_SPREAD_ABOVE_TRANSFORMS = {"periodic": 5.0, "reflect": 1.5}


#: Expected time of one band in rfft2+irfft2 pairs of the same image, (periodic, reflect), by the
#: classes benchmarks/bench_simulate.py measures (medians, 4096^2, 2 cores, generic lattices): guard on;
#: guard off with a lattice vector along an axis or rotated, with the restored image or the charge alone.
#: The Voronoi cell's NUFFT is costed as the rotated array's fold.
_COST = {
    "guard": (1.6, 3.3),
    ("aligned", True): (3.5, 6.0),
    ("rotated", True): (10.3, 7.4),
    ("aligned", False): (0.4, 0.4),
    ("rotated", False): (3.1, 3.1),
    "chunked-box": (6.4, 6.4),
}

#: The chunked guard-off graph against the in-memory run (16384^2 float32, threads, the sample sensor:
#: 1.10-1.41 periodic, 1.26-1.35 reflect in pairs of runs of benchmarks/bench_scale.py --in-memory).
_CHUNKED_OFF_FACTOR = 1.3

#: Peak memory of the chunked engine on the threaded scheduler, in multiples of the input's bytes
#: (benchmarks/bench_scale.py, 16384^2 float32): guard on; guard off (periodic, reflect).
_CHUNKED_PEAK = {True: (2.2, 2.2), False: (2.0, 2.7)}


@dataclass(frozen=True)
class Plan:
    """How one simulation runs: chosen once by `make_plan`, executed by either engine.

    Parameters
    ----------
    engine : {"memory", "chunked"}
        The in-memory engine (`pushbroom.simulate`) or the dask one (`pushbroom.simulate_chunked`).
    route : str
        A key of `ROUTES`: how the restored image is made.
    charge : str
        A key of `CHARGES`: how the lattice samples are computed.
    guard : bool
        The guard low-pass filter G(w) (eq. (13)).
    boundary : {"reflect", "periodic"}
        The frame's extension (`pushbroom.simulator.BOUNDARIES`).
    restored : bool
        Whether the restored image is computed.
    guard_cell : {"parallelogram", "voronoi"}
        The cell G(w) passes and the restored image folds into.
    frame : tuple of int
        ``(H, W)`` of one band, input pixels.
    bands : int
        Bands of the input.
    dtype : numpy.dtype
        The working real dtype (float32 or float64).
    input_dtype : numpy.dtype
        The input's dtype (an integer input is converted, and its copy counts in `memory_bytes`).
    block : LatticeBlock
        The lattice points ``r0 + m r1 + n r2`` sampled (origin, lines, detectors).
    arrays : int
        Line arrays on the focal plane (`Sensor.arrays`).
    moved_lines : bool
        Line offsets or a line smear move the lines off the lattice.
    aligned : bool
        A lattice vector lies along an image axis (the chirp-z routes apply).
    fold_axis : int or None
        Axis A along which the guard-off fold streams its lines (None with the guard).
    memory_bytes : float
        Estimated peak memory of the run, bytes.
    cost_pairs : float
        Expected time, in rfft2+irfft2 pairs of one band.
    resources : Resources
        The thread count and block sizes the run uses.
    """

    engine: str
    route: str
    charge: str
    guard: bool
    boundary: str
    restored: bool
    guard_cell: str
    frame: tuple[int, int]
    bands: int
    dtype: np.dtype
    input_dtype: np.dtype
    block: LatticeBlock = field(compare=False)
    arrays: int
    moved_lines: bool
    aligned: bool
    fold_axis: int | None
    memory_bytes: float
    cost_pairs: float
    resources: Resources

    def describe(self) -> str:
        """One line for a user: the route, the charge, the memory and the expected cost."""
        H, W = self.frame
        where = "in memory" if self.engine == "memory" else "out of core"
        route = ROUTES[self.route]
        guard = "" if "guard o" in route else f"guard {'on' if self.guard else 'off'}, "   # the route may say it
        return (f"{H} x {W} {self.dtype.name} {where}, {guard}{self.boundary}: "
                f"{route}; charge: {CHARGES[self.charge]}; about "
                f"{_memory.format_bytes(self.memory_bytes)} and {self.cost_pairs:.1f}x an FFT pair per band")


def block_in_frame(block: LatticeBlock, r1: npt.ArrayLike, r2: npt.ArrayLike, frame: tuple[float, float]) -> bool:
    """Whether every point ``r0 + m r1 + n r2`` of `block` lies in ``[0, frame_x] x [0, frame_y]``
    (frame = (Ly, Lx), length unit)."""
    Ly, Lx = frame
    lo, hi = _extent(r1, r2, max(1, block.detectors), max(1, block.lines))
    r0 = np.asarray(block.origin, dtype=float)
    slack = 1e-9 * max(Lx, Ly)
    return bool(np.all(r0 + lo >= -slack) and np.all(r0 + hi <= np.array([Lx, Ly]) + slack))


def spread_takes_over(fold: AliasFold, boundary: str) -> bool:
    """Whether the spread fold replaces the zone fold `fold` (float32; `_SPREAD_ABOVE_TRANSFORMS`)."""
    return fold.lowrank or len(fold.keys) > 1 or fold.transforms_per_line > _SPREAD_ABOVE_TRANSFORMS[boundary]


def _fold_geometry(sensor: Sensor, frame, boundary: str, pixel_size: float, origin, cdt, spread: bool):
    """The guard-off fold's geometry for the route choice (cheap: no buffers are allocated)."""
    box = full_box(frame, boundary)
    layout = _Layout(box.ky0, box.ny, box.kx0, box.nx, period_shape_for(frame, boundary), pixel_size)
    cls = SpreadFold if spread else AliasFold
    return cls(layout, sensor, origin=np.asarray(origin, float), out_shape=frame, dtype=cdt, axis=fold_axis(sensor))


def _off_routes(sensor: Sensor, frame, *, boundary, pixel_size, block, restored, guard_cell, dtype):
    """``(route, charge)`` of the in-memory guard-off run (`pushbroom.simulation._engine.guard_off.run`)."""
    r1, r2 = sensor.lattice_vectors
    aligned = aligned_vector(r1, r2) is not None
    cdt = _complex_dtype(dtype)
    H, W = frame
    one_block = len(sensor.arrays) == 1 and block_in_frame(block, r1, r2, (H * pixel_size, W * pixel_size))
    streamed = "chirp-z" if aligned else "streamed-nufft"

    def spread_cell():
        # the spread fold applies (float32) and its cell grid holds the charge (reflect, every point in the
        # frame, a cell grid that does not wrap)
        fold = _fold_geometry(sensor, frame, boundary, pixel_size, block.origin, cdt, spread=False)
        if cdt != np.complex64 or not spread_takes_over(fold, boundary):
            return fold, False, False
        cell = boundary == "reflect" and one_block and \
            not _fold_geometry(sensor, frame, boundary, pixel_size, block.origin, cdt, spread=True).wraps
        return fold, True, cell

    if not restored:
        if boundary == "reflect" and not aligned and real_kernel(sensor):
            return "off-charge", "mirrored"
        if boundary == "reflect" and not aligned and cdt == np.complex64 and one_block:
            _, spread, cell = spread_cell()
            if spread and cell:
                return "off-spread", "cell-grid"
        return "off-charge", "chirp-z-alone" if aligned else "nufft-alone"
    if guard_cell == "voronoi":
        return "off-voronoi", "chirp-z" if aligned else "whole-nufft"
    fold, spread, cell = spread_cell()
    if spread:
        return "off-spread", "cell-grid" if cell else streamed
    if fold.lowrank:
        return "off-nufft", "chirp-z" if aligned else "whole-nufft"
    lines_detectors = dict(lines=block.lines, detectors=block.detectors)
    if fold.prepare_sample(r1=r1, r2=r2, **lines_detectors):
        return "off-fold", "fold-buffers"
    return "off-fold", streamed


def _chunked_off_charge(sensor: Sensor, frame, *, boundary, pixel_size, block, restored, dtype) -> str:
    """The charge's method of the chunked guard-off run: read from the zone fold's buffers where the
    in-memory run reads it there (`AliasFold.prepare_sample`), else a chirp-z (aligned) or a NUFFT per slab."""
    r1, r2 = sensor.lattice_vectors
    if aligned_vector(r1, r2) is None:
        return "slab-nufft"
    if restored:
        fold = _fold_geometry(sensor, frame, boundary, pixel_size, block.origin, _complex_dtype(dtype), spread=False)
        if not fold.lowrank and fold.prepare_sample(r1=r1, r2=r2, lines=block.lines, detectors=block.detectors):
            return "fold-buffers"
    return "chirp-z"


def _cost(engine: str, route: str, boundary: str, guard: bool, aligned: bool, restored: bool,
          arrays: int) -> float:
    """Expected time of one band in FFT pairs (`_COST`)."""
    col = 0 if boundary == "periodic" else 1
    if route == "chunked-box":
        return _COST["chunked-box"][col]
    kind = "aligned" if aligned and route != "off-voronoi" else "rotated"
    base = _COST["guard"][col] if guard else _COST[(kind, bool(restored))][col]
    if route == "focal":
        return base * max(1, arrays)
    return base * (_CHUNKED_OFF_FACTOR if engine == "chunked" else 1.0)


def make_plan(
    sensor: Sensor,
    frame: tuple[int, int],
    *,
    pixel_size: float = 1.0,
    dtype: npt.DTypeLike = np.float64,
    guard: bool = True,
    boundary: str = "reflect",
    restored: bool = True,
    guard_cell: str = "parallelogram",
    bands: int = 1,
    lines: int | None = None,
    detectors: int | None = None,
    origin: npt.ArrayLike | None = None,
    offsets: npt.ArrayLike | None = None,
    moved_lines: bool = False,
    moved_bytes: float = 0.0,
    block: LatticeBlock | None = None,
    engine: str = "memory",
    resources: Resources | None = None,
    one_lattice: bool = False,
) -> Plan:
    """Choose how a simulation runs (the route, the charge's method) and estimate its memory and time.

    Parameters
    ----------
    sensor : Sensor
        The sensor (its lattice, transfer function and arrays).
    frame : tuple of int
        ``(H, W)`` of one band of the input, pixels.
    pixel_size : float, default 1.0
        Input pixel size, the sensor's length unit.
    dtype : dtype, default float64
        The input's dtype; float32 (and float16) run in float32, everything else in float64.
    guard : bool, default True
        The guard low-pass filter G(w).
    boundary : {"reflect", "periodic"}, default "reflect"
        The frame's extension.
    restored : bool, default True
        Whether the restored image is computed.
    guard_cell : {"parallelogram", "voronoi"}, default "parallelogram"
        The cell G(w) passes and the restored image folds into.
    bands : int, default 1
        Bands of the input (the memory estimate counts them).
    lines, detectors : int, optional
        Size of the block of lattice points (default: as many as fit, `default_block`).
    origin : (2,) array_like, optional
        ``r0`` (default: the block centred in the frame).
    offsets : (K, 2) array_like, optional
        The bands' registration offsets (`pushbroom.bands`).
    moved_lines : bool, default False
        Line offsets or a line smear are given (the focal-plane route).
    moved_bytes : float, default 0.0
        The moved lines' sampling beyond the spectrum, bytes (its largest NUFFT call,
        `pushbroom.simulation._engine.focal.moved_points_bytes`); counted in `memory_bytes`.
    block : LatticeBlock, optional
        The block itself, when the caller has fixed it (then `lines`, `detectors`, `origin` and
        `offsets` are not used).
    engine : {"memory", "chunked"}, default "memory"
        The in-memory engine or the out-of-core one.
    resources : Resources, optional
        Thread count and block sizes (default: the current ones, `Resources()` outside a run).
    one_lattice : bool, default False
        Plan the run of the sensor's lattice alone, whatever its arrays (the focal-plane route's
        run of each array).

    Returns
    -------
    Plan
    """
    if engine not in ENGINES:
        raise ValueError(f"engine must be one of {', '.join(map(repr, ENGINES))}, got {engine!r}")
    H, W = (int(n) for n in frame)
    dt = working_dtype(dtype)
    if block is None:
        block = default_block(sensor, (H, W), pixel_size=pixel_size, lines=lines, detectors=detectors,
                              origin=origin, offsets=offsets)
    r1, r2 = sensor.lattice_vectors
    aligned = aligned_vector(r1, r2) is not None
    arrays = len(sensor.arrays)
    if (arrays > 1 or moved_lines) and not one_lattice:
        route, charge = "focal", "focal"
    elif engine == "chunked":
        route = "chunked-box" if guard else ("chunked-fold" if restored else "chunked-charge")
        charge = "lattice-series" if guard else _chunked_off_charge(sensor, (H, W), boundary=boundary,
                                                                    pixel_size=float(pixel_size), block=block,
                                                                    restored=restored, dtype=dt)
    elif guard:
        route, charge = "guard-box", "lattice-series"
    else:
        route, charge = _off_routes(sensor, (H, W), boundary=boundary, pixel_size=float(pixel_size), block=block,
                                    restored=restored, guard_cell=guard_cell, dtype=dt)
    rotated = not aligned
    if engine == "memory":
        mem = _memory.simulate_bytes((H, W, bands) if bands > 1 else (H, W), dtype, guard=guard,
                                     boundary=boundary, restored=restored and not moved_lines, rotated=rotated)
    else:
        mem = float(H) * W * bands * dt.itemsize * _CHUNKED_PEAK[bool(guard)][0 if boundary == "periodic" else 1]
    mem += float(moved_bytes) if moved_lines else 0.0
    return Plan(engine=engine, route=route, charge=charge, guard=bool(guard), boundary=boundary,
                restored=bool(restored), guard_cell=guard_cell, frame=(H, W), bands=int(bands), dtype=dt,
                input_dtype=np.dtype(dtype), block=block, arrays=arrays, moved_lines=bool(moved_lines), aligned=aligned,
                fold_axis=None if guard else fold_axis(sensor), memory_bytes=float(mem),
                cost_pairs=_cost(engine, route, boundary, guard, aligned, restored, arrays),
                resources=current() if resources is None else resources)
