"""Sphinx configuration: the user docs (markdown, through myst-parser) and the
API reference built from the numpydoc docstrings.

Build: ``python -m sphinx -W -b html docs docs/_build/html`` (needs the
``docs`` extra; ``tests/test_docs.py`` runs the same build with warnings as
errors).
"""

import pushbroom

project = "pushbroom-mtf"
author = "the pushbroom developers"
copyright = "the pushbroom developers"
version = release = pushbroom.__version__

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.mathjax",
    "numpydoc",
    "myst_parser",
]
source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
root_doc = "index"
exclude_patterns = ["_build", "**/__pycache__"]

# markdown: headings get anchors so that links like theory.md#3-... resolve
myst_heading_anchors = 3

# API reference: members in source order, type hints in the signature only
autodoc_member_order = "bysource"
autodoc_typehints = "signature"
# numpy.typing's aliases by name, not as the unions they expand to
autodoc_type_aliases = {
    "npt.ArrayLike": "numpy.typing.ArrayLike",
    "ArrayLike": "numpy.typing.ArrayLike",
    "npt.DTypeLike": "numpy.typing.DTypeLike",
    "DTypeLike": "numpy.typing.DTypeLike",
    "SensorLike": "pushbroom.Sensor",
}
# numpydoc: the classes' attributes and methods are listed by autodoc itself
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
numpydoc_attributes_as_param_list = False

html_theme = "alabaster"
html_title = f"pushbroom-mtf {release}"
# checks that fail the build (it runs with -W): a public object without a
# docstring, a parameter of the signature that the docstring does not document,
# a documented parameter the signature does not have
numpydoc_validation_checks = {"GL08", "PR01", "PR02"}
