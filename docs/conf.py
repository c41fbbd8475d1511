"""Sphinx configuration of the octoolbox documentation (``make docs``).

numpydoc reads the docstrings, autosummary writes one page per public object
(``docs/api/generated``; a module's page lists its members, ``_templates/autosummary``),
sphinx-gallery runs ``examples/`` at build time and keeps their figures
(``docs/auto_examples``), myst-parser reads the markdown pages as they are. Both
generated folders and ``docs/_build`` are gitignored.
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


def public_modules() -> list[str]:
    """Every public module of ``octoolbox`` and ``learn`` (no part starting with ``_``)."""
    import pkgutil

    import octoolbox_learn

    names = []
    for package in (octoolbox, octoolbox_learn):
        names.append(package.__name__)
        names += [m.name for m in pkgutil.walk_packages(package.__path__, package.__name__ + ".")
                  if not any(part.startswith("_") for part in m.name.split("."))]
    return names


def module_all() -> dict[str, list[str]]:
    """``__all__`` of each public module that has one (the module template lists its data)."""
    import importlib

    exported = {}
    for name in public_modules():
        names = getattr(importlib.import_module(name), "__all__", None)
        if names is not None:
            exported[name] = list(names)
    return exported


def class_aliases() -> dict[str, str]:
    """``{name: full page}`` for a class re-exported by more than one package.

    ``octoolbox.CartPoleParams`` and ``octoolbox.plants.CartPoleParams`` are one class: the
    shortest name gets the full page, the others a page pointing to it (two full pages of one
    class would both claim its canonical name, a duplicate object description).
    """
    import importlib
    import inspect

    names: dict[str, list[str]] = {}
    for module, exported in module_all().items():
        for name in exported:
            obj = getattr(importlib.import_module(module), name, None)
            if inspect.isclass(obj) and obj.__module__ != module:
                names.setdefault(f"{obj.__module__}.{obj.__qualname__}", []).append(
                    f"{module}.{name}")
    aliases = {}
    for full in names.values():
        first, *others = sorted(full, key=lambda n: (n.count("."), n))
        aliases.update(dict.fromkeys(others, first))
    return aliases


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
exclude_patterns = ["_build", "sg_execution_times.rst"]

autosummary_generate = True
# module pages list __all__ where a module has one (re-exports included), else its own members
autosummary_ignore_module_all = False
autosummary_context = {"module_all": module_all(), "class_aliases": class_aliases()}
# `name` in a docstring links to the object where one has that name (else it is emphasis)
default_role = "autolink"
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
