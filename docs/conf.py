"""Sphinx configuration of the tabular_sb3 documentation."""

from __future__ import annotations

import pathlib
import sys
from collections.abc import Iterator

from docutils import nodes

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
    # MathJax from the docs extra, copied into the build: the math renders without internet (a lab
    # machine offline, a downloaded copy of the docs). The module's name has hyphens.
    "sphinx-mathjax-offline",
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
# Table cells that wrap, and options that do not break at their hyphens.
html_css_files = ["tables.css"]

# An inline literal up to this long never breaks (a browser breaks `--n-eval-episodes` after any
# hyphen); it fits on one line of any page, so keeping it whole cannot overflow.
UNBROKEN_LITERAL = 40
# In a table, a column of a many-column table is narrower: only literals up to this long (an option,
# an env id) stay whole, longer ones wrap at their spaces, so that the table fits the page.
UNBROKEN_LITERAL_IN_TABLE = 20


def keep_short_literals_whole(app: object, doctree: nodes.document) -> None:
    """Mark short inline literals with the class ``nowrap``, which ``_static/tables.css`` styles."""
    for literal in doctree.findall(nodes.literal):
        in_table = any(isinstance(parent, nodes.table) for parent in _parents(literal))
        if len(literal.astext()) <= (UNBROKEN_LITERAL_IN_TABLE if in_table else UNBROKEN_LITERAL):
            literal["classes"].append("nowrap")


def _parents(node: nodes.Node) -> Iterator[nodes.Node]:
    while node.parent is not None:
        node = node.parent
        yield node


def setup(app: object) -> None:
    app.connect("doctree-read", keep_short_literals_whole)  # type: ignore[attr-defined]
