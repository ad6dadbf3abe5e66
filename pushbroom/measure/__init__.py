"""Measurement: slanted-edge MTF (ISO 12233 e-SFR), its targets, and theory checks.

edge
    `edge.measure` on one edge, `edge.find_edges` / `edge.measure_edges` on a chart.
targets
    Synthetic edges and charts of exactly known MTF.
verify
    Measured against theory in every direction (docs/edge.md).
"""
