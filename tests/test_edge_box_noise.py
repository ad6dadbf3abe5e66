"""A box-shaped line spread at low contrast-to-noise: the default window must not bias it.

A box LSF of width w (a linear ESF ramp) has the MTF |sinc(f w)| exactly. At
5 % noise (contrast-to-noise 20) the default window shrinks towards 2.5 erf
widths; were it shorter than the box's half-width w/2, the MTF's main lobe
would be biased (low, then high: the truncated box is a wider transform).
Averaged over seeds, the measurement must follow |sinc(f w)| in the main lobe.
"""

import math

import numpy as np
import pytest

from pushbroom import edge

#: Noise of 5 % of the contrast (contrast-to-noise ratio 20).
NOISE = 0.05
SEEDS = 16
#: Mean error over the seeds allowed in the main lobe (f < 0.8 / w): twice
#: the largest standard error of the 16-seed mean there (0.0045, at w = 2;
#: the means found are 0.0007-0.0042); a flat part cut inside the box biases
#: it by 0.3.
BIAS_TOL = 0.01


def _box_edge(n, normal, width, offset, rng):
    yy, xx = np.mgrid[0:n, 0:n].astype(float)
    a = math.radians(normal)
    d = (xx - (n - 1) / 2) * math.cos(a) + (yy - (n - 1) / 2) * math.sin(a) - offset
    img = 0.1 + 0.8 * np.clip((d + width / 2) / width, 0.0, 1.0)
    return img if rng is None else img + rng.normal(0.0, NOISE * 0.8, img.shape)


@pytest.mark.parametrize("width", [2.0, 3.0, 4.5, 6.0])
def test_box_lsf_at_low_cnr_follows_the_sinc(width):
    f = np.linspace(0.0, 0.5, 51)
    main = f < 0.8 / width
    errs = []
    for seed in range(SEEDS):
        rng = np.random.default_rng(int(1000 * width) + seed)
        img = _box_edge(128, (5.0, 8.0, 12.0, 17.0)[seed % 4], width, 0.27 + 0.1 * seed, rng)
        m = edge.measure(img, frequencies=f)
        # the window's flat part holds the whole box (no truncation by construction of the test)
        assert m.window > 0.5 * width
        errs.append(m.mtf - np.abs(np.sinc(f * width)))
    bias = np.mean(errs, axis=0)
    assert np.max(np.abs(bias[main])) < BIAS_TOL


def test_a_window_shorter_than_the_box_is_what_biases():
    # the bias the test above guards against: the flat part cut inside the box (noise-free here)
    width = 4.5
    f = np.linspace(0.0, 0.5, 51)
    main = f < 0.8 / width
    img = _box_edge(128, 8.0, width, 0.27, None)
    m = edge.measure(img, frequencies=f, window=0.3 * width, taper=0.1 * width)
    assert np.max(np.abs(m.mtf - np.abs(np.sinc(f * width)))[main]) > 5 * BIAS_TOL
