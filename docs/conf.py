"""Sphinx configuration of the ncbf-gym documentation.

Build: ``sphinx-build -W --keep-going -b html docs docs/_build/html`` (the ``docs`` extra);
``.ci/run`` does so with warnings as errors.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE / "_ext"))
os.environ.setdefault("MPLBACKEND", "Agg")
os.environ.setdefault("SDL_VIDEODRIVER", "dummy")

import ncbf_gym  # noqa: E402

project = "ncbf-gym"
author = "the ncbf-gym developers"
copyright = "2026, the ncbf-gym developers"
release = version = ncbf_gym.__version__

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",
    "sphinx.ext.mathjax",
    "sphinx.ext.viewcode",
    "sphinx-mathjax-offline",  # MathJax shipped with the site: equations render offline
    "ncbf_docs",
]
source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
exclude_patterns = ["_build", "Thumbs.db", ".DS_Store"]
myst_enable_extensions = ["dollarmath", "amsmath", "colon_fence", "deflist"]
myst_heading_anchors = 3
suppress_warnings = ["myst.xref_missing"]  # design.md links into the source tree

autodoc_member_order = "bysource"
autodoc_typehints = "description"
napoleon_google_docstring = True
napoleon_numpy_docstring = False

html_theme = "furo"
html_title = f"ncbf-gym {release}"
html_static_path = ["_static"]
html_css_files = ["ncbf.css"]
napoleon_use_ivar = True
autodoc_inherit_docstrings = False  # Gymnasium's own docstrings are not ours to check
