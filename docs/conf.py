"""Sphinx configuration of the HypeRL documentation: ``sphinx-build -W --keep-going -b html docs docs/_build/html``."""

from __future__ import annotations

import sys
from pathlib import Path

# The package of this checkout, not whichever one is installed, is the one documented.
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

project = "HypeRL"
author = "HypeRL contributors"
copyright = "2026, HypeRL contributors"
release = "0.1.0"

extensions = ["myst_parser", "sphinx.ext.autodoc", "sphinx.ext.napoleon"]
source_suffix = {".md": "markdown"}
root_doc = "index"
# The study folders (results/) hold run records, their README files and the report's markdown: evidence next to
# the files it describes, read on GitHub; the pages include or link them, they are not pages themselves.
exclude_patterns = ["_build", "results/**", "**/.ipynb_checkpoints"]

# ":::" fences for admonitions; no dollarmath, as the pages quote shell lines with "$".
myst_enable_extensions = ["colon_fence"]
myst_heading_anchors = 3

autodoc_default_options = {"members": True, "undoc-members": True, "show-inheritance": True}
autodoc_member_order = "bysource"
autodoc_typehints = "description"
napoleon_google_docstring = True
napoleon_numpy_docstring = False
# No network at build time, and cross-references into torch/TorchRL would need it.
intersphinx_mapping: dict[str, tuple[str, str | None]] = {}
nitpicky = False

html_theme = "furo"
html_title = "HypeRL"
