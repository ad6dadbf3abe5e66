"""The exact engine behind `pushbroom.simulate` and `pushbroom.simulate_chunked` (private).

spectrum
    The transfer function on the FFT grid (eq. 14 / 21) and its guard cell.
sampling, fft, nufft
    Exact evaluation of a band-limited image on the oblique lattice:
    chirp-z transforms, FFT helpers, the NUFFT fallback.
folding, spread_fold, guard_off, interpolation
    Guard off: the aliased spectrum folded onto the lattice's cell, and the
    fractional-delay filters that read the charge from the fold's buffers.
focal
    Several arrays on one focal plane (staggered arrays).
fourier, lattice
    Guard on, index boxes, the lattice block and the checks both simulators make.
plan, resources
    The route of a run, chosen once (`plan.make_plan`), and its threads and block sizes.
result
    The fields every result has (`result.ResultBase`) and `result.SimulationResult`.
"""
