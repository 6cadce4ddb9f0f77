"""Sphinx configuration: `make docs` builds the user guide (docs/*.md, MyST), the API
reference (autodoc + napoleon, from the docstrings) and the tutorial (sphinx-gallery runs
docs/tutorial/*.py during the build). Warnings are errors (``sphinx -W``)."""

from __future__ import annotations

import os
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # the worktree's package, also without an install
os.environ.setdefault("MPLBACKEND", "Agg")
os.environ.setdefault("TF_USE_LEGACY_KERAS", "1")

import moderl_ocp  # noqa: E402

project = "moderl_ocp"
author = "the moderl_ocp authors"
copyright = "the moderl_ocp authors"  # noqa: A001 (Sphinx's name)
release = version = moderl_ocp.__version__

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",
    "sphinx.ext.mathjax",
    "myst_parser",
    "sphinx_gallery.gen_gallery",
]
source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
root_doc = "index"
# docs/tutorial holds the gallery's sources (sphinx-gallery reads them, not Sphinx)
exclude_patterns = ["_build", "tutorial", "tutorial/**"]

# ---------------------------------------------------------------- MyST (the guide pages)
myst_enable_extensions = ["dollarmath", "colon_fence"]
myst_heading_anchors = 3  # links like ocp.md#some-heading

# ---------------------------------------------------------------- autodoc + napoleon
autodoc_default_options = {"members": True, "show-inheritance": True}
autodoc_member_order = "bysource"
autodoc_typehints = "signature"
napoleon_google_docstring = True
napoleon_numpy_docstring = False
napoleon_use_ivar = True  # dataclass "Attributes:" as fields: no duplicate descriptions

# ---------------------------------------------------------------- the executed tutorial
sphinx_gallery_conf = {
    "examples_dirs": "tutorial",
    "gallery_dirs": "tutorial_gallery",
    "filename_pattern": r"\.py$",  # run every script of docs/tutorial
    "abort_on_example_error": True,
    "download_all_examples": False,
    "write_computation_times": False,
    "show_memory": False,
    "remove_config_comments": True,
    "within_subsection_order": "FileNameSortKey",
}


def _drop_empty_globs(app, docname: str, source: list[str]) -> None:
    """index.md's glob toctrees pick up new pages by themselves (docs/*.md, docs/results/*.md);
    a toctree whose folder has no page yet is dropped instead of failing the build (-W)."""
    if docname != "index":
        return
    srcdir = Path(app.srcdir)

    def keep(match: re.Match) -> str:
        folder = match.group(1)
        return match.group(0) if any((srcdir / folder).glob("*.md")) else ""

    source[0] = re.sub(r"```\{toctree\}\n(?:[^`]*\n)?([\w-]+)/\*\n```\n?", keep, source[0])


def setup(app) -> None:
    app.connect("source-read", _drop_empty_globs)


html_theme = "alabaster"
html_title = f"moderl_ocp {release}"
html_static_path: list[str] = []
