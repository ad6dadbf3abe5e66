"""The plan of a simulation (`pushbroom.simulation._engine.plan`): chosen once, from a table, and executed.

- `make_plan` gives the route and the charge's method that the rules of
  docs/simulator.md give each configuration (the table below: guard on and
  off, an array along an axis and rotated, float32 and float64, periodic and
  reflect, the restored image or the charge alone, the Voronoi cell, several
  arrays, moved lines, the chunked engine);
- the guard-off engine runs exactly the machinery its plan names (spies on
  the folds, the streamed sampler and the charge-only paths), and a plan
  forced onto another route gives the same charge and restored image;
- the memory estimate is the one `simulate` refuses by, the cost is the
  benchmarks' class, and the plan is frozen.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from pushbroom import Sensor
from pushbroom._shared import memory as _memory
from pushbroom.simulation._engine import folding, guard_off, plan, sampling, spread_fold
from pushbroom.simulation._engine.lattice import LatticeBlock
from pushbroom.simulation._engine.resources import Resources

#: float32 runs by different routes agree to float32 rounding of the largest value (relative).
ROUTE_AGREE_F32 = 2e-5

#: A generic lattice: pitch 4 px, line spacing 3.46 px (neither divides the frames below), scan 60 deg.
PITCH, SPACING, SCAN = 4.0, 3.46, 60.0

#: frames that do not divide by the pitch or the line spacing; the larger one holds the spread fold's
#: cell grid without wrapping
SMALL, LARGE = (60, 68), (256, 240)


def _sensor(array_angle=0.0, arrays=None):
    kw = {} if arrays is None else {"arrays": arrays}
    return Sensor(PITCH, PITCH, PITCH, 1.0, SPACING, SPACING, scan_angle=SCAN, array_angle=array_angle, **kw)


# (array angle, dtype, boundary, restored, guard cell) -> (route, charge), guard off, in memory
OFF_TABLE = [
    (0.0, np.float32, "periodic", True, "parallelogram", "off-fold", "fold-buffers"),
    (0.0, np.float64, "periodic", True, "parallelogram", "off-fold", "chirp-z"),
    (0.0, np.float64, "reflect", True, "parallelogram", "off-fold", "chirp-z"),
    (0.0, np.float32, "reflect", True, "parallelogram", "off-spread", "cell-grid"),
    (20.0, np.float32, "periodic", True, "parallelogram", "off-spread", "streamed-nufft"),
    (20.0, np.float32, "reflect", True, "parallelogram", "off-spread", "cell-grid"),
    (20.0, np.float64, "periodic", True, "parallelogram", "off-nufft", "whole-nufft"),
    (20.0, np.float64, "reflect", True, "parallelogram", "off-nufft", "whole-nufft"),
    (0.0, np.float64, "periodic", True, "voronoi", "off-voronoi", "chirp-z"),
    (20.0, np.float32, "reflect", True, "voronoi", "off-voronoi", "whole-nufft"),
    (0.0, np.float32, "periodic", False, "parallelogram", "off-charge", "chirp-z-alone"),
    (0.0, np.float64, "reflect", False, "parallelogram", "off-charge", "chirp-z-alone"),
    (20.0, np.float32, "periodic", False, "parallelogram", "off-charge", "nufft-alone"),
    (20.0, np.float64, "reflect", False, "parallelogram", "off-charge", "mirrored"),
]


@pytest.mark.parametrize("frame", [SMALL, LARGE])
@pytest.mark.parametrize("angle,dtype,boundary,restored,cell,route,charge", OFF_TABLE)
def test_guard_off_routes_from_the_table(angle, dtype, boundary, restored, cell, route, charge, frame):
    p = plan.make_plan(_sensor(angle), frame, dtype=dtype, guard=False, boundary=boundary, restored=restored,
                       guard_cell=cell)
    assert (p.route, p.charge) == (route, charge)
    assert p.route in plan.ROUTES and p.charge in plan.CHARGES
    assert p.aligned == (angle == 0.0) and p.fold_axis in (0, 1)
    assert p.dtype == np.dtype(dtype) and p.frame == frame and p.engine == "memory"


@pytest.mark.parametrize("kw,route,charge", [
    (dict(guard=True), "guard-box", "lattice-series"),
    (dict(guard=True, boundary="periodic", restored=False), "guard-box", "lattice-series"),
    (dict(guard=True, engine="chunked"), "chunked-box", "lattice-series"),
    (dict(guard=False, engine="chunked"), "chunked-fold", "chirp-z"),
    (dict(guard=False, engine="chunked", dtype=np.float32), "chunked-fold", "fold-buffers"),
    (dict(guard=False, engine="chunked", dtype=np.float32, restored=False), "chunked-charge", "chirp-z"),
    (dict(guard=False, engine="chunked", restored=False), "chunked-charge", "chirp-z"),
    (dict(guard=False, moved_lines=True), "focal", "focal"),
])
def test_guard_on_chunked_and_focal_routes(kw, route, charge):
    p = plan.make_plan(_sensor(), LARGE, **kw)
    assert (p.route, p.charge) == (route, charge)


def test_rotated_chunked_charge_is_a_nufft_per_slab_and_arrays_take_the_focal_route():
    assert plan.make_plan(_sensor(20.0), LARGE, guard=False, engine="chunked").charge == "slab-nufft"
    two = _sensor(arrays=((0.0, 0.0), (2.0, 1.73)))
    assert plan.make_plan(two, LARGE, guard=False).route == "focal"
    # each array's own run plans the lattice alone (the focal engine's inner runs)
    assert plan.make_plan(two, LARGE, guard=False, one_lattice=True).route != "focal"


def test_memory_estimate_is_the_one_simulate_refuses_by():
    s = _sensor(20.0)
    for kw in (dict(guard=True, boundary="periodic", restored=True),
               dict(guard=False, boundary="reflect", restored=False)):
        p = plan.make_plan(s, (1000, 900), dtype=np.uint16, bands=3, **kw)
        assert p.memory_bytes == _memory.simulate_bytes((1000, 900, 3), np.uint16, rotated=True, **kw)
        assert p.dtype == np.float64 and p.input_dtype == np.uint16


def test_cost_is_the_benchmarks_class_and_scales_with_arrays_and_the_chunked_graph():
    s = _sensor()
    on = plan.make_plan(s, LARGE, guard=True, boundary="periodic")
    off = plan.make_plan(s, LARGE, guard=False, boundary="reflect")
    alone = plan.make_plan(s, LARGE, guard=False, boundary="periodic", restored=False)
    chunked = plan.make_plan(s, LARGE, guard=False, boundary="reflect", engine="chunked")
    assert (on.cost_pairs, off.cost_pairs, alone.cost_pairs) == (1.6, 6.0, 0.4)
    assert chunked.cost_pairs == pytest.approx(1.3 * off.cost_pairs)
    two = _sensor(arrays=((0.0, 0.0), (2.0, 1.73)))
    assert plan.make_plan(two, LARGE, guard=True, boundary="periodic").cost_pairs == 2 * on.cost_pairs


def test_plan_is_frozen_and_describes_itself():
    p = plan.make_plan(_sensor(20.0), LARGE, guard=False, boundary="reflect", dtype=np.float32,
                       resources=Resources(workers=1))
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.route = "off-fold"
    text = p.describe()
    assert text.startswith("256 x 240 float32 in memory, reflect: guard off: ")
    assert plan.ROUTES["off-spread"] in text and plan.CHARGES["cell-grid"] in text
    assert p.resources.workers == 1
    with pytest.raises(ValueError, match="engine must be one of 'memory', 'chunked', got 'gpu'"):
        plan.make_plan(_sensor(), LARGE, engine="gpu")


# ------------------------------------------------------------------ the engine runs what the plan names

#: the machinery each (route, charge) must use, and no other
SPIES = {
    "AliasFold.add": (folding.AliasFold, "add"),
    "SpreadFold.add": (spread_fold.SpreadFold, "add"),
    "StreamedSampler.add": (sampling.StreamedSampler, "add"),
    "whole NUFFT fold": (guard_off, "_folded_nufft"),
    "charge_aligned": (guard_off, "charge_aligned"),
    "charge_nufft": (guard_off, "charge_nufft"),
    "charge_mirrored": (guard_off, "charge_mirrored"),
}
USES = {
    ("off-fold", "fold-buffers"): {"AliasFold.add"},
    ("off-fold", "chirp-z"): {"AliasFold.add"},
    ("off-spread", "cell-grid"): {"SpreadFold.add"},
    ("off-spread", "streamed-nufft"): {"SpreadFold.add", "StreamedSampler.add"},
    ("off-nufft", "whole-nufft"): {"whole NUFFT fold"},
    ("off-voronoi", "chirp-z"): {"whole NUFFT fold"},
    ("off-voronoi", "whole-nufft"): {"whole NUFFT fold"},
    ("off-charge", "chirp-z-alone"): {"charge_aligned"},
    ("off-charge", "nufft-alone"): {"charge_nufft"},
    ("off-charge", "mirrored"): {"charge_mirrored"},
}


def _spy(monkeypatch):
    called = set()
    for name, (owner, attr) in SPIES.items():
        real = getattr(owner, attr)

        def wrapper(*a, _real=real, _name=name, **k):
            called.add(_name)
            return _real(*a, **k)

        monkeypatch.setattr(owner, attr, wrapper)
    return called


def _run(img, s, p):
    blk = p.block
    return guard_off.run(img, s, boundary=p.boundary, pixel_size=1.0, origin=blk.origin, lines=blk.lines,
                         detectors=blk.detectors, restored=p.restored, guard_cell=p.guard_cell, plan=p)


@pytest.mark.parametrize("angle,dtype,boundary,restored,cell,route,charge", OFF_TABLE)
def test_the_engine_runs_the_machinery_its_plan_names(angle, dtype, boundary, restored, cell, route, charge,
                                                      monkeypatch):
    s = _sensor(angle)
    img = np.random.default_rng(7).normal(size=LARGE).astype(dtype)
    p = plan.make_plan(s, LARGE, dtype=dtype, guard=False, boundary=boundary, restored=restored, guard_cell=cell)
    called = _spy(monkeypatch)
    q, rest = _run(img, s, p)
    assert called == USES[(route, charge)]
    assert q.shape == (p.block.lines, p.block.detectors) and q.dtype == np.dtype(dtype)
    assert (rest is not None) == restored


@pytest.mark.parametrize("boundary", ["periodic", "reflect"])
def test_a_plan_forced_onto_another_route_gives_the_same_outputs(boundary):
    """The routes are interchangeable: the zone fold with a streamed chirp-z charge, and the spread fold
    with a streamed NUFFT (or its cell grid), compute one charge and one restored image."""
    s = _sensor()
    img = np.random.default_rng(8).normal(size=LARGE).astype(np.float32)
    chosen = plan.make_plan(s, LARGE, dtype=np.float32, guard=False, boundary=boundary)
    forced = [dataclasses.replace(chosen, route="off-fold", charge="chirp-z"),
              dataclasses.replace(chosen, route="off-spread", charge="streamed-nufft")]
    q0, r0 = _run(img, s, chosen)
    for p in forced:
        q, r = _run(img, s, p)
        scale = max(np.abs(q0).max(), np.abs(r0).max())
        assert np.abs(q - q0).max() < ROUTE_AGREE_F32 * scale, p.route
        assert np.abs(r - r0).max() < ROUTE_AGREE_F32 * scale, p.route


def test_a_given_block_is_kept():
    blk = LatticeBlock(np.array([3.0, 4.0]), 5, 6)
    p = plan.make_plan(_sensor(), LARGE, guard=False, block=blk)
    assert p.block is blk
