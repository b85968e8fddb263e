"""Sphinx configuration of the tabular_sb3 documentation."""

from __future__ import annotations

import pathlib
import sys

# Document the source tree next to this folder, not some other installed copy of the package.
ROOT = pathlib.Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import tabular_sb3  # noqa: E402

project = "tabular_sb3"
author = "tabular_sb3 developers"
copyright = "tabular_sb3 developers"
version = tabular_sb3.__version__
release = tabular_sb3.__version__

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.viewcode",
]

source_suffix = {".md": "markdown"}
root_doc = "index"
exclude_patterns = ["_build", "_scripts"]

myst_heading_anchors = 3
myst_enable_extensions = ["dollarmath"]

# Docstrings use Sphinx's :param: fields; show members in source order, as SB3's docs do.
autodoc_member_order = "bysource"
autodoc_typehints_format = "short"

html_theme = "sphinx_rtd_theme"
html_title = f"tabular_sb3 {release}"
html_static_path = ["_static"]
