"""Sphinx configuration of the octoolbox documentation (``make docs``).

numpydoc reads the docstrings, autosummary writes one page per public object
(``docs/api/generated``), sphinx-gallery runs ``examples/`` at build time and
keeps their figures (``docs/auto_examples``), myst-parser reads the markdown
pages as they are. Both generated folders and ``docs/_build`` are gitignored.
"""

from __future__ import annotations

import os
import re
import sys
from pathlib import Path

DOCS = Path(__file__).resolve().parent
ROOT = DOCS.parent
sys.path.insert(0, str(ROOT))
# The examples write their PNGs here instead of out/examples; one BLAS/torch thread each.
os.environ["OCTOOLBOX_OUT"] = str(DOCS / "_build" / "example_out")
os.environ.setdefault("MPLBACKEND", "Agg")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import octoolbox  # noqa: E402

project = "octoolbox"
author = "the octoolbox developers"
copyright = "the octoolbox developers, MIT licence"
version = release = octoolbox.__version__

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.mathjax",
    "numpydoc",
    "sphinx_gallery.gen_gallery",
    "myst_parser",
]
source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
templates_path = ["_templates"]
exclude_patterns = ["_build", "reproduction/*/**", "reproduction/report.md",
                    "sg_execution_times.rst"]

autosummary_generate = True
autodoc_default_options = {"member-order": "bysource"}
autodoc_typehints = "none"  # the numpydoc Parameters sections state the types
numpydoc_show_class_members = False  # the class template lists members once, via autodoc
numpydoc_class_members_toctree = False

myst_heading_anchors = 3

sphinx_gallery_conf = {
    "examples_dirs": str(ROOT / "examples"),
    "gallery_dirs": "auto_examples",
    "filename_pattern": r"/\d\d_",  # execute every numbered example
    "within_subsection_order": "FileNameSortKey",
    "abort_on_example_error": True,
    "download_all_examples": False,
    "reset_modules": ("matplotlib",),
    "remove_config_comments": True,
    "show_memory": False,
}

html_theme = "pydata_sphinx_theme"
html_title = f"octoolbox {release}"
html_theme_options = {
    "navbar_align": "left",
    "header_links_before_dropdown": 4,
    "show_toc_level": 2,
    "navigation_with_keys": False,
    "secondary_sidebar_items": ["page-toc"],
    "footer_start": ["copyright"],
    "footer_end": ["sphinx-version"],
}
html_sidebars = {"index": [], "install": [], "protocol": []}
html_show_sourcelink = False


def _hide_private_parameters(app, what, name, obj, options, signature, return_annotation):
    """Drop ``_name=...`` parameters (internal plumbing such as ``Plant(_cache=...)``)."""
    if signature and "_" in signature:
        signature = re.sub(r",\s*_\w+=[^,)]*", "", signature)
    return signature, return_annotation


def setup(app):
    app.connect("autodoc-process-signature", _hide_private_parameters)
