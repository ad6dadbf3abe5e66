"""Benchmark of the out-of-core simulator (pushbroom.scale).

For each size, a float32 scene is written to a zarr store on disk chunk by
chunk (never held whole in memory), then `simulate_chunked(store).to_zarr()`
runs in a fresh child process (so its peak RSS is its own) and writes the
charge, restored image and positions to another zarr store. Printed per case:
wall time, the floor (one in-memory scipy.fft rfft2 + irfft2 pair of the
8192^2 image, measured in this run, scaled to the case's size by N log N),
their ratio, the child's peak RSS and its ratio to the input's bytes.

Usage::

    python benchmarks/bench_scale.py                       # 2k, 4k, 8k, 16k, guard on
    python benchmarks/bench_scale.py --sizes 2048 4096 --guard off
    python benchmarks/bench_scale.py --sizes 32768x16384   # a larger one (H x W)
    python benchmarks/bench_scale.py --memory-limit 4GB    # on a LocalCluster, 2 worker processes
    python benchmarks/bench_scale.py --in-memory 8192      # also pushbroom.simulate in memory, up to 8192^2

The scene: white noise plus a 1/f-like field (float32). Sensor: the sample
sensor (samples/sensor.toml: pitch 4 px, scan angle 60 deg), pixel size 1.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent


def _parse_size(text):
    if "x" in text:
        h, w = text.lower().split("x")
        return int(h), int(w)
    n = int(text)
    return n, n


def fft_pair_seconds(n=8192, repeats=3):
    """Median time of one scipy.fft rfft2 + irfft2 pair of an n x n float32 image."""
    import scipy.fft as sfft

    img = np.random.default_rng(0).random((n, n), dtype=np.float32)
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        F = sfft.rfft2(img, workers=-1)
        out = sfft.irfft2(F, s=img.shape, workers=-1)
        times.append(time.perf_counter() - t)
        del F, out
    return float(np.median(times))


def write_scene(path, shape, chunk_rows=1024):
    """A float32 scene in a zarr store, written block by block."""
    import zarr

    H, W = shape
    z = zarr.create_array(str(path), shape=shape, chunks=(min(chunk_rows, H), W), dtype="f4", compressors=None)
    rng = np.random.default_rng(1)
    x = np.arange(W, dtype=np.float32)
    for r0 in range(0, H, chunk_rows):
        r1 = min(H, r0 + chunk_rows)
        y = np.arange(r0, r1, dtype=np.float32)[:, None]
        smooth = np.sin(2 * np.pi * x / 997.0) * np.cos(2 * np.pi * y / 613.0) + 0.5 * np.sin(2 * np.pi * (x + y) / 61.0)
        z[r0:r1] = (smooth + 0.2 * rng.standard_normal((r1 - r0, W), dtype=np.float32)).astype(np.float32)
    return path


def peak_rss_bytes():
    """This process's peak resident set (VmHWM: reset at exec, unlike ru_maxrss)."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


def child_in_memory(args):
    """The in-memory simulator on the same scene (for comparison), one JSON line."""
    import zarr

    from pushbroom import load_sensor
    from pushbroom.simulator import simulate

    sensor = load_sensor(ROOT / "samples" / "sensor.toml")
    img = zarr.open_array(args.store, mode="r")[...]
    t = time.perf_counter()
    r = simulate(img, sensor, guard=args.guard == "on", boundary=args.boundary)
    wall = time.perf_counter() - t
    print(json.dumps({"wall": wall, "rss": peak_rss_bytes(), "worker_peak": None,
                      "lines": r.lines, "detectors": r.detectors}))


def child(args):
    """Run one case (in its own process) and print a JSON line of figures."""
    import dask
    import dask.array  # noqa: F401 - imported before the timer, as the in-memory child imports zarr
    import zarr  # noqa: F401

    from pushbroom import load_sensor
    from pushbroom.scale import simulate_chunked

    if args.in_memory_child:
        return child_in_memory(args)
    sensor = load_sensor(ROOT / "samples" / "sensor.toml")
    guard = args.guard == "on"
    client = cluster = None
    if args.memory_limit:
        from distributed import Client, LocalCluster

        cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                               memory_limit=args.memory_limit, dashboard_address=None)
        client = Client(cluster)
    else:
        dask.config.set(scheduler="threads", num_workers=2)
    t = time.perf_counter()
    r = simulate_chunked(args.store, sensor, guard=guard, boundary=args.boundary,
                         chunks=args.chunks)
    r.to_zarr(args.out, overwrite=True, scheduler=client)
    wall = time.perf_counter() - t
    worker_peak = None
    if client is not None:
        info = client.run(peak_rss_bytes)
        worker_peak = sum(info.values())
        client.close()
        cluster.close()
    rss = peak_rss_bytes()
    print(json.dumps({"wall": wall, "rss": rss, "worker_peak": worker_peak,
                      "lines": r.lines, "detectors": r.detectors}))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", nargs="+", default=["2048", "4096", "8192", "16384"])
    ap.add_argument("--guard", choices=("on", "off"), default="on")
    ap.add_argument("--boundary", choices=("reflect", "periodic"), default="reflect")
    ap.add_argument("--chunks", type=int, default=None, help="row-block height (guard on) / first-stage block height and slab width (guard off)")
    ap.add_argument("--memory-limit", default=None, help="run on a LocalCluster of 2 processes with this limit each")
    ap.add_argument("--workdir", default=None, help="folder for the zarr stores (default: a temporary one)")
    ap.add_argument("--in-memory", type=int, default=0, metavar="N",
                    help="also time pushbroom.simulate in memory on the same scene, for sizes up to N x N")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--in-memory-child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--store", help=argparse.SUPPRESS)
    ap.add_argument("--out", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        child(args)
        return 0
    load = os.getloadavg()
    print(f"pushbroom.scale benchmark: guard {args.guard}, boundary {args.boundary}, "
          f"{os.cpu_count()} cores, load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")
    t8 = fft_pair_seconds(8192)
    print(f"floor: scipy.fft rfft2+irfft2 pair of 8192^2 float32 (workers=-1): {t8:.2f} s (in memory)")
    work = Path(args.workdir) if args.workdir else Path(tempfile.mkdtemp(prefix="pb-bench-scale-"))
    work.mkdir(parents=True, exist_ok=True)
    ref = 8192 * 8192 * math.log(8192 * 8192)
    print(f"{'size':>12} {'time s':>8} {'floor s':>8} {'ratio':>6} {'peak RSS':>9} {'/input':>7} {'samples':>12}")
    try:
        for text in args.sizes:
            H, W = _parse_size(text)
            store = write_scene(work / f"scene-{H}x{W}.zarr", (H, W))
            out = work / f"out-{H}x{W}.zarr"
            cmd = [sys.executable, __file__, "--child", "--store", str(store), "--out", str(out),
                   "--guard", args.guard, "--boundary", args.boundary]
            if args.chunks:
                cmd += ["--chunks", str(args.chunks)]
            if args.memory_limit:
                cmd += ["--memory-limit", args.memory_limit]
            res = subprocess.run(cmd, capture_output=True, text=True)
            if res.returncode != 0:
                print(f"{H}x{W}: failed\n{res.stderr[-2000:]}")
                continue
            fig = json.loads(res.stdout.strip().splitlines()[-1])
            floor = t8 * (H * W * math.log(H * W)) / ref
            # on a cluster: the sum of the workers' peaks (an upper bound of
            # the simultaneous peak) plus the client process
            peak = fig["rss"] + (fig["worker_peak"] or 0)
            inp = H * W * 4
            print(f"{H:>5}x{W:<6} {fig['wall']:8.2f} {floor:8.2f} {fig['wall'] / floor:6.2f} "
                  f"{peak / 2**30:7.2f}GB {peak / inp:7.2f} {fig['lines']}x{fig['detectors']:<6}", flush=True)
            if H * W <= args.in_memory ** 2:
                mem = subprocess.run(cmd + ["--in-memory-child"], capture_output=True, text=True)
                if mem.returncode == 0:
                    m = json.loads(mem.stdout.strip().splitlines()[-1])
                    print(f"{'  in memory':<12} {m['wall']:8.2f} {floor:8.2f} {m['wall'] / floor:6.2f} "
                          f"{m['rss'] / 2**30:7.2f}GB {m['rss'] / inp:7.2f}   (pushbroom.simulate, same scene)", flush=True)
                else:
                    print(f"  in memory: failed\n{mem.stderr[-1000:]}")
            shutil.rmtree(store, ignore_errors=True)
            shutil.rmtree(out, ignore_errors=True)
    finally:
        if not args.workdir:
            shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
