"""Restoration: products on a rectilinear grid from the lattice samples (docs/restore.md)."""
