"""The exact engine behind `pushbroom.simulate` and `pushbroom.simulate_chunked` (private).

spectrum
    The transfer function on the FFT grid (eq. 14 / 21) and its guard cell.
sampling, fft, nufft
    Exact evaluation of a band-limited image on the oblique lattice:
    chirp-z transforms, FFT helpers, the NUFFT fallback.
folding, spread_fold, guard_off
    Guard off: the aliased spectrum folded onto the lattice's cell.
focal
    Several arrays on one focal plane (staggered arrays).
fourier, lattice
    Guard on, index boxes, the lattice block and the result type.
"""
