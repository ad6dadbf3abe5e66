"""Memory guards: estimate what a run needs before allocating it, refuse if it cannot fit.

Every large allocation of the package (the in-memory simulator, a rendered
target, the slanted-edge fit, an image file's declared shape) is estimated
from its shape first and checked here, so that a run too large for the
machine stops at once with one line that gives the estimate, the memory
available and what to do instead, never with a ``MemoryError`` traceback
after minutes, an out-of-memory kill or swapping to a halt.

The memory available is ``MemAvailable`` of ``/proc/meminfo`` (what the
kernel can give without swapping), lowered to the room left under the
process's cgroup limit when there is one (containers, batch schedulers),
and to the room left in its address space when ``RLIMIT_AS`` limits it
(``ulimit -v``, a batch scheduler's memory limit): the limit less the
process's current virtual size. Where none can be read (not Linux) nothing
is refused.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from pushbroom._shared.checks import working_dtype

__all__ = ["NotEnoughMemory", "available_bytes", "check", "check_simulate", "check_simulate_bytes", "format_bytes",
           "simulate_bytes"]


class NotEnoughMemory(MemoryError, ValueError):
    """A run's estimated memory exceeds what is available.

    A `MemoryError` (what it is) and a `ValueError` (what the package's
    callers already catch as "this input cannot be done"): the message is one
    line with the estimate, the memory available and what to do instead.
    """


#: cgroup limits at or above this are "no limit" (v1 reports 2^63 rounded to a page).
_NO_LIMIT = 1 << 60

#: Peak memory of one band of the in-memory simulator, in units of that band's
#: bytes (the input band itself included), by (guard, rotated, boundary,
#: restored): the larger of the peak resident memory measured by
#: benchmarks/bench_simulate.py at 4096^2 and 8192^2 (docs/simulator.md,
#: "Speed and memory") and the peak of numpy's allocations (tracemalloc) at
#: 2048^2 (1024^2 rotated), plus about 10 %. Guard on, the guard box is small
#: whatever the lattice. A rotated array's float64 guard-off run (the type-1
#: NUFFT over every coefficient, double precision): the peak resident memory
#: at 2048^2, 14.1x, 33.1x, 4.4x and 6.9x, plus about 10 %.
_SIMULATE_PEAK = {
    (True, False, "periodic", True): 3.9, (True, False, "reflect", True): 5.5,
    (True, False, "periodic", False): 2.5, (True, False, "reflect", False): 4.5,
    (False, False, "periodic", True): 8.5, (False, False, "reflect", True): 8.5,
    (False, False, "periodic", False): 4.0, (False, False, "reflect", False): 4.2,
    (False, True, "periodic", True): 16.0, (False, True, "reflect", True): 37.0,
    (False, True, "periodic", False): 5.0, (False, True, "reflect", False): 7.6,
}
for _b in ("periodic", "reflect"):
    for _r in (True, False):
        _SIMULATE_PEAK[(True, True, _b, _r)] = _SIMULATE_PEAK[(True, False, _b, _r)]

#: float32 guard-off runs of a rotated array go through the spread fold
#: (docs/simulator.md), or for the charge alone through NUFFTs straight from
#: the half spectrum, not a type-1 NUFFT over every coefficient: their own
#: multiples, by (boundary, restored), the larger of the peak resident memory
#: at 4096^2 (5.8x, 4.5x, 6.6x, 7.4x) and numpy's peak at 2048^2 (7.25x,
#: 5.3x, 5.6x, 5.6x), plus about 10 %.  The periodic charge alone goes
#: through two NUFFTs of half the box each.  The reflect charge alone goes
#: through two quarter-plane NUFFTs (5.7x at 4096^2) or, for a kernel that is
#: not point-symmetric (TDI), the spread fold's cell grid (4.2-4.9x); its
#: figure still covers the box's NUFFT that the latter falls back to
#: (sensors of several arrays, blocks past the frame).  float64 keeps the
#: figures above (its reflect charge alone: 4.9x at 2048^2 by quarter planes).
_SIMULATE_PEAK_ROTATED_FLOAT32 = {
    ("periodic", True): 8.0, ("periodic", False): 5.9, ("reflect", True): 7.3, ("reflect", False): 8.2,
}

#: Buffers of the simulator whose size is capped, not proportional to the
#: image (blocks of 2^20 complex coefficients, chirp-z and fold scratch), bytes.
_SIMULATE_FIXED = 64e6


def _read_int(path: Path) -> int | None:
    try:
        text = path.read_text().strip()
    except OSError:
        return None
    try:
        return int(text)
    except ValueError:
        return None  # "max": no limit


def _cgroup_room(root: Path = Path("/sys/fs/cgroup")) -> int | None:
    """Bytes left under this process's cgroup memory limit (v2 or v1 layout under `root`), None without one."""
    for limit_file, usage_file in (
        ("memory.max", "memory.current"),                                 # cgroup v2
        ("memory/memory.limit_in_bytes", "memory/memory.usage_in_bytes"),  # cgroup v1
    ):
        limit = _read_int(root / limit_file)
        if limit is None or limit >= _NO_LIMIT:
            continue
        usage = _read_int(root / usage_file) or 0
        return max(0, limit - usage)
    return None


#: Where the process's current virtual size is read (its first field, in pages).
_STATM = Path("/proc/self/statm")


def _address_space_room(statm: Path | None = None) -> int | None:
    """Bytes the process can still map under its ``RLIMIT_AS`` soft limit, None without one.

    Parameters
    ----------
    statm : Path, optional
        Where the process's virtual size is read (default `_STATM`).

    Returns
    -------
    int or None
        The limit less the process's current virtual size (the first field
        of `statm`, in pages; the limit itself if that cannot be read), at
        least 0; None when the address space is not limited.
    """
    statm = _STATM if statm is None else statm
    try:
        import resource
    except ImportError:  # pragma: no cover - not POSIX
        return None
    try:
        limit = resource.getrlimit(resource.RLIMIT_AS)[0]
    except (OSError, ValueError):
        return None
    if limit == resource.RLIM_INFINITY or limit < 0:
        return None
    try:
        size = int(statm.read_text(encoding="ascii").split()[0]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError):
        return int(limit)
    return max(0, int(limit) - size)


def available_bytes() -> int | None:
    """Memory the process can still allocate without swapping, bytes; None if unknown.

    ``MemAvailable`` from ``/proc/meminfo``, or less when a cgroup limit
    (`_cgroup_room`) or the address-space limit ``RLIMIT_AS``
    (`_address_space_room`) leaves less room.
    """
    avail = None
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    avail = int(line.split()[1]) * 1024
                    break
    except (OSError, ValueError, IndexError):
        avail = None
    for room in (_cgroup_room(), _address_space_room()):
        if room is not None:
            avail = room if avail is None else min(avail, room)
    return avail


def format_bytes(n: float) -> str:
    """`n` bytes as a short figure: ``'1.5 GB'`` (powers of 1000).

    Examples
    --------
    >>> format_bytes(1.5e9), format_bytes(80e12), format_bytes(512)
    ('1.5 GB', '80 TB', '512 B')
    """
    n = float(n)
    for unit, size in (("EB", 1e18), ("PB", 1e15), ("TB", 1e12), ("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if n >= size:
            return f"{n / size:.3g} {unit}"
    return f"{n:.0f} B"


def check(needed: float, *, what: str, advice: str) -> None:
    """Refuse a run that needs more than the memory available.

    Parameters
    ----------
    needed : float
        Estimated peak bytes of the run (may be inf: an overflowing estimate).
    what : str
        The run, for the message: ``"simulating a 100000 x 100000 float32 image"``.
    advice : str
        What to do instead: ``"use --chunks N"``.

    Raises
    ------
    NotEnoughMemory
        If `needed` exceeds `available_bytes` (never when that is unknown,
        except for an estimate beyond any machine's address space, 2^63 bytes).

    Examples
    --------
    >>> check(1e3, what="a tiny run", advice="none")
    >>> check(1e30, what="a huge run", advice="make it smaller")
    Traceback (most recent call last):
    ...
    pushbroom._shared.memory.NotEnoughMemory: a huge run needs about 1e+12 EB of memory, ...
    """
    needed = float(needed)
    avail = available_bytes()
    beyond_any = not math.isfinite(needed) or needed >= 2.0 ** 63
    if beyond_any or (avail is not None and needed > avail):
        have = "an unknown amount" if avail is None else format_bytes(avail)
        raise NotEnoughMemory(
            f"{what} needs about {format_bytes(needed) if math.isfinite(needed) else 'unbounded'} of memory, "
            f"{have} is available: {advice}"
        )


def peak_multiple(dtype, *, guard: bool, boundary: str, restored: bool, rotated: bool) -> float:
    """The peak of one band's run in units of that band's bytes (float32 or float64 `dtype`).

    Examples
    --------
    >>> peak_multiple(np.float32, guard=False, boundary="reflect", restored=True, rotated=True)
    7.3
    >>> peak_multiple(np.float64, guard=False, boundary="reflect", restored=True, rotated=True)
    37.0
    """
    if rotated and not guard and np.dtype(dtype) == np.float32:
        return _SIMULATE_PEAK_ROTATED_FLOAT32[(boundary, bool(restored))]
    return _SIMULATE_PEAK[(bool(guard), bool(rotated), boundary, bool(restored))]


def simulate_bytes(shape, dtype, *, guard: bool, boundary: str, restored: bool, rotated: bool) -> float:
    """Estimated peak bytes of `pushbroom.simulate` on an image of `shape` and `dtype`.

    Parameters
    ----------
    shape : (H, W) or (H, W, bands)
    dtype : the image's dtype (integers and booleans are converted to float64,
        float16 to float32, as `pushbroom.simulate` does)
    guard, boundary, restored : as for `pushbroom.simulate`
    rotated : bool
        Neither lattice vector lies along an image axis (the guard-off run then
        goes through the spread fold in float32, a type-1 NUFFT in float64).

    Returns
    -------
    float
        Bytes: the peak of one band's run (measured multiples of its bytes,
        `peak_multiple`, and the capped buffers, `_SIMULATE_FIXED`), plus the other bands, their restored images (each
        the size of an input band, and again when stacked; the charge is small)
        and the caller's array beside its converted copy for a non-float input.

    Examples
    --------
    >>> simulate_bytes((1000, 1000), np.float32, guard=True, boundary="periodic", restored=True, rotated=False)
    79600000.0
    """
    dt = np.dtype(dtype)
    work = working_dtype(dt)
    H, W = int(shape[0]), int(shape[1])
    bands = int(shape[2]) if len(shape) == 3 else 1
    band = float(H) * float(W) * work.itemsize
    peak = peak_multiple(work, guard=guard, boundary=boundary, restored=restored, rotated=rotated)
    rest = float(bool(restored))
    total = band * peak + _SIMULATE_FIXED
    if bands > 1:  # the other input bands, the finished restored bands and their stack
        total += band * ((bands - 1) * (1.0 + rest) + bands * rest)
    if work != dt:  # the caller's array stays alive beside the converted copy
        total += float(H) * float(W) * bands * dt.itemsize
    return total


def check_simulate(shape, dtype, sensor, *, guard: bool, boundary: str, restored: bool) -> None:
    """Refuse an in-memory `pushbroom.simulate` run that cannot fit (`simulate_bytes`, `check`)."""
    from pushbroom.simulation._engine.spectrum import _axis_aligned

    r1, r2 = sensor.lattice_vectors
    rotated = _axis_aligned(r1) is None and _axis_aligned(r2) is None
    need = simulate_bytes(shape, dtype, guard=guard, boundary=boundary, restored=restored, rotated=rotated)
    check_simulate_bytes(need, shape, dtype, guard=guard, boundary=boundary, restored=restored)


def check_simulate_bytes(need: float, shape, dtype, *, guard: bool, boundary: str, restored: bool) -> None:
    """Refuse an in-memory simulation of `shape` and `dtype` that needs `need` bytes, in `simulate`'s words."""
    dims = " x ".join(str(int(n)) for n in shape)
    check(
        need, what=f"simulating a {dims} {np.dtype(dtype).name} image (guard {'on' if guard else 'off'}, "
        f"{boundary}{'' if restored else ', charge only'})",
        advice="simulate it out of core (pushbroom.scale.simulate_chunked; the CLI's --chunks N)"
        + (", without the restored image (restored=False, --charge-only)" if restored else "")
        + " or on a smaller crop",
    )
