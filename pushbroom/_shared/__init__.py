"""Helpers every layer uses (private): argument checks, memory estimates,
optional dependencies and atomic, exclusive output commits."""
