"""Simulation: what the sensor records of a scene (docs/simulator.md).

`simulator` runs a scene in memory and `scale` out of core on dask; both
execute one `Plan` (`pushbroom.simulator.Plan`, made by `make_plan`) of the private
`_engine`, which holds the transfer function, the exact lattice sampling and
the guard-off fold.
"""
