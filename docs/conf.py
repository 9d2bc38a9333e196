"""Sphinx configuration of sb3-robokoop's documentation: the Markdown guides under docs/ (MyST) and an API reference
built from the docstrings (autodoc, with napoleon for the SB3-style ``:param name:`` field lists)."""

import os
import sys

sys.path.insert(0, os.path.abspath(".."))
os.environ.setdefault("MUJOCO_GL", "egl")

import sb3_robokoop

project = "sb3-robokoop"
author = "the sb3-robokoop developers"
release = sb3_robokoop.__version__
version = release

extensions = ["sphinx.ext.autodoc", "sphinx.ext.napoleon", "myst_parser"]
source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
root_doc = "index"
exclude_patterns = ["_build"]
# the guides link to the repository's files (README, BENCHMARKS, sources) by relative path: those leave the doc tree
myst_heading_anchors = 3
suppress_warnings = ["myst.xref_missing"]

autodoc_default_options = {"members": True, "show-inheritance": True}
autodoc_member_order = "bysource"
autodoc_typehints = "description"
autodoc_inherit_docstrings = False
napoleon_google_docstring = False
napoleon_numpy_docstring = False

html_theme = "alabaster"
html_title = f"sb3-robokoop {release}"
