"""Write a small orthophoto-like GeoTIFF, as agencies ship them: ``python samples/make_ortho.py -o OUT.tif``.

512 x 512 pixels of 0.5 m (EPSG:32633, UTM 33N), uint16 digital numbers,
LZW-compressed in 256 x 256 tiles, a nodata collar (value 0, declared) on the
west side: ground texture with a 1/f spectrum (reflectance 0.18, 0.01 RMS) and two slanted tarps (9 and 31
degrees from the axes) of known reflectance, whose edges are sharp at the
file's pixel (an area-averaged step). Needs the ``geo`` extra (rasterio).
"""

from __future__ import annotations

import sys

import numpy as np

#: The file's pixel size (metres) and size (pixels).
PIXEL = 0.5
SIZE = 512
#: Columns of the nodata collar on the west side.
COLLAR = 24


def ortho(seed: int = 7) -> np.ndarray:
    """The scene's digital numbers (uint16), nodata 0 in the collar."""
    rng = np.random.default_rng(seed)
    fy, fx = np.meshgrid(np.fft.fftfreq(SIZE), np.fft.rfftfreq(SIZE), indexing="ij")
    f = np.hypot(fx, fy)
    f[0, 0] = 1.0
    spectrum = (rng.normal(size=f.shape) + 1j * rng.normal(size=f.shape)) / f
    spectrum[0, 0] = 0.0
    ground = np.fft.irfft2(spectrum, s=(SIZE, SIZE))
    ground = 0.18 + 0.01 * ground / ground.std()           # reflectance 0.18 +- 0.01
    # two tarps, area-averaged on a 4x finer grid: sharp edges at the file's pixel
    k = 4
    yy, xx = (np.mgrid[0:SIZE * k, 0:SIZE * k] + 0.5) / k
    scene = np.kron(ground, np.ones((k, k)))
    for (cx, cy), half, angle, reflectance in (((190.0, 170.0), (70.0, 50.0), 9.0, 0.55),
                                               ((360.0, 350.0), (60.0, 80.0), 31.0, 0.05)):
        a = np.radians(angle)
        u = (xx - cx) * np.cos(a) + (yy - cy) * np.sin(a)
        v = -(xx - cx) * np.sin(a) + (yy - cy) * np.cos(a)
        scene[(np.abs(u) <= half[0]) & (np.abs(v) <= half[1])] = reflectance
    scene = scene.reshape(SIZE, k, SIZE, k).mean(axis=(1, 3))
    dn = np.clip(np.rint(scene * 10000.0), 1, 65535).astype(np.uint16)   # DN = 10000 x reflectance
    dn[:, :COLLAR] = 0
    return dn


def write(path) -> None:
    """Write the GeoTIFF to `path` (an existing file is replaced)."""
    import rasterio
    from affine import Affine

    dn = ortho()
    transform = Affine(PIXEL, 0.0, 500000.0, 0.0, -PIXEL, 4000000.0)
    with rasterio.open(path, "w", driver="GTiff", width=SIZE, height=SIZE, count=1, dtype="uint16",
                       crs="EPSG:32633", transform=transform, nodata=0, compress="lzw", tiled=True,
                       blockxsize=256, blockysize=256) as ds:
        ds.write(dn[None])
        ds.set_band_description(1, "pan")
        ds.scales, ds.offsets, ds.units = (1e-4,), (0.0,), ("reflectance",)


if __name__ == "__main__":
    if len(sys.argv) != 3 or sys.argv[1] != "-o":
        sys.exit("usage: python samples/make_ortho.py -o OUT.tif")
    write(sys.argv[2])
