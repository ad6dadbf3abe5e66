"""What nodata costs a simulation: the fill and the footprint masks, against the run without a mask.

A generic sensor (pitch 4.3 px, photosite 3.9 x 3.7, scan 63 deg, array 11
deg: no lattice vector along an image axis) images a smooth float32 scene of
side N with a nodata collar (5 % of the width) and a hole, guard on and off.
Each figure is printed as a ratio against a floor measured in the same run:
one ``scipy.fft`` rfft2 + irfft2 pair on the same image. Per configuration:

* ``plain``: ``simulate`` of the scene without a mask;
* ``nodata``: ``simulate`` of the masked scene (fill, engine, masks);
* ``fill`` and ``masks``: the two added stages alone
  (`pushbroom.nodata.fill`, `pushbroom.nodata.output_masks`).

Best of three runs each. Usage::

    python benchmarks/bench_nodata.py               # 2048 x 2048
    python benchmarks/bench_nodata.py --size 1024
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from pushbroom import Sensor, simulate

SENSOR = Sensor(pitch=4.3, aperture_length=3.9, aperture_width=3.7, scan_speed=1.1, integration_time=3.1,
                line_period=3.9, scan_angle=63.0, array_angle=11.0)


def best(f, repeat=3) -> float:
    out = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        f()
        out.append(time.perf_counter() - t0)
    return min(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=2048)
    n = ap.parse_args().size
    from scipy import fft
    from scipy.ndimage import gaussian_filter

    from pushbroom import nodata

    rng = np.random.default_rng(0)
    scene = gaussian_filter(rng.random((n, n)), 3.0).astype(np.float32)
    mask = np.zeros((n, n), bool)
    mask[:, : n // 20] = True
    mask[n // 2: n // 2 + n // 40, n // 2: n // 2 + n // 30] = True
    masked = np.where(mask, np.nan, scene).astype(np.float32)
    floor = best(lambda: fft.irfft2(fft.rfft2(scene), s=scene.shape))
    print(f"{n} x {n} float32, generic sensor; floor (one rfft2 + irfft2 pair) {floor:.3f} s")
    print(f"{'guard':>6} {'plain':>8} {'nodata':>8} {'fill':>8} {'masks':>8}   (x floor)")
    for guard in (False, True):
        plain = best(lambda: simulate(scene, SENSOR, guard=guard))
        r = simulate(masked, SENSOR, guard=guard)
        withmask = best(lambda: simulate(masked, SENSOR, guard=guard))
        fill = best(lambda: nodata.fill(scene, mask))
        masks = best(lambda: nodata.output_masks(mask, SENSOR, 1.0, guard=guard, boundary="reflect",
                                                 positions=r.positions, restored_shape=(n, n)))
        print(f"{'on' if guard else 'off':>6} {plain / floor:8.2f} {withmask / floor:8.2f} {fill / floor:8.2f} "
              f"{masks / floor:8.2f}")


if __name__ == "__main__":
    main()
