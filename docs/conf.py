"""Sphinx configuration of the HypeRL documentation: ``sphinx-build -W --keep-going -b html docs docs/_build/html``."""

from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path

DOCS = Path(__file__).resolve().parent
# The package of this checkout, not whichever one is installed, is the one documented.
sys.path.insert(0, str(DOCS.parent))


def copy_notebooks(source: Path = DOCS.parent / "notebooks", target: Path = DOCS / "notebooks") -> None:
    """Bring the committed notebooks, with their stored outputs, into the docs as pages ``notebooks/<name>``.

    They live in notebooks/, where Jupyter users and the code host look for them, and Sphinx reads pages only from
    docs/. A copy into the gitignored docs/notebooks/ at each build keeps notebooks/ the one source without
    symlinks (which a checkout without symlink support turns into text files) or an extra extension; a notebook
    is rewritten only when it changed, so incremental builds stay incremental, and through a scratch file, so two
    builds at once never read half a notebook.
    """
    target.mkdir(exist_ok=True)
    notebooks = {path.name: path for path in source.glob("*.ipynb")}
    for stale in target.glob("*.ipynb"):
        if stale.name not in notebooks:
            stale.unlink()
    for name, path in notebooks.items():
        data = path.read_bytes()
        if not (target / name).is_file() or (target / name).read_bytes() != data:
            handle, scratch = tempfile.mkstemp(dir=target, suffix=".tmp")
            with os.fdopen(handle, "wb") as fh:
                fh.write(data)
            os.replace(scratch, target / name)


copy_notebooks()

project = "HypeRL"
author = "HypeRL contributors"
copyright = "2026, HypeRL contributors"
release = "0.1.0"

# myst_nb is myst_parser plus notebooks: it parses the .md pages as before (the myst_* settings below carry over)
# and the .ipynb pages.
extensions = ["myst_nb", "sphinx.ext.autodoc", "sphinx.ext.napoleon", "sphinxcontrib.mermaid"]
# A ```mermaid block is a diagram both here and on the code host (docs/architecture.md).
myst_fence_as_directive = ["mermaid"]
source_suffix = {".md": "myst-nb", ".ipynb": "myst-nb"}
# The notebooks' pages show their committed outputs (python notebooks/execute.py makes them); a docs build never
# runs them, so it needs no kernel and takes no minutes of training or rollouts.
nb_execution_mode = "off"
# Markdown outputs (the results notebook's tables) parse as the pages do; the default, CommonMark, has no tables.
nb_render_markdown_format = "myst"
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
