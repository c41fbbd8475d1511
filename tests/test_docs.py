"""The documentation sources cover the public API and cite only files of this repository.

The site itself is built by ``make docs`` (warnings are errors), which CI runs after the tests;
the tests of the built site (``docs/_build/html``) skip where it was not built.
"""

from __future__ import annotations

import dataclasses
import importlib
import inspect
import pkgutil
import posixpath
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).parent.parent
API_PAGES = (ROOT / "docs" / "api" / "index.rst", ROOT / "docs" / "api" / "modules.rst")
HTML = ROOT / "docs" / "_build" / "html"
REQUIRED = ("Plant", "DiscreteModel", "Cost", "QuadraticCost", "LQR", "ILQG", "MPPI", "MPC",
            "simulate", "simulate_batch", "register_task", "regulation_task",
            "default_perturbations", "register_plant", "build_expert", "train", "load",
            "config.resolve", "config.PRESET_ENTRIES", "config.parse_overrides",
            "dagger.RunConfig", "policies.PolicyConfig", "policies.PlannerConfig")
REQUIRED_MODULES = ("octoolbox.model.integrators", "octoolbox.plotting", "octoolbox_learn",
                    "octoolbox_learn.config")


def _autosummary_entries() -> list[tuple[str, str]]:
    """``(currentmodule, entry)`` for every autosummary line of the API pages."""
    entries = []
    for page in API_PAGES:
        module, directive = "", ""
        for line in page.read_text().splitlines():
            if m := re.match(r"\.\. ([\w:-]+)::\s*(\S*)", line):
                directive = m.group(1)
                if directive == "currentmodule":
                    module = m.group(2)
            elif directive == "autosummary" and re.match(r"   [A-Za-z_][\w.]*$", line):
                entries.append((module, line.strip()))
    return entries


def _resolve(dotted: str):
    """The object a dotted name names: the longest importable module, then attributes."""
    parts = dotted.split(".")
    for i in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:i]))
        except ImportError:
            continue
        for part in parts[i:]:
            obj = getattr(obj, part)
        return obj
    raise ImportError(dotted)


def public_modules() -> list[str]:
    """Every public module of ``octoolbox`` and ``learn`` (no part starting with ``_``)."""
    names = []
    for package in ("octoolbox", "octoolbox_learn"):
        module = importlib.import_module(package)
        names.append(package)
        names += [m.name for m in pkgutil.walk_packages(module.__path__, package + ".")
                  if not any(part.startswith("_") for part in m.name.split("."))]
    return names


def public_names(name: str) -> list[str]:
    """A module's ``__all__``, or without one the public functions and classes it defines."""
    module = importlib.import_module(name)
    if hasattr(module, "__all__"):
        return list(module.__all__)
    return [k for k, v in vars(module).items() if not k.startswith("_")
            and (inspect.isfunction(v) or inspect.isclass(v)) and v.__module__ == name]


def test_api_reference_lists_the_public_api_and_every_entry_exists():
    entries = _autosummary_entries()
    named = {f"{module}.{entry}" if module else entry for module, entry in entries}
    for required in REQUIRED:
        assert any(n == required or n.endswith("." + required) for n in named), required
    assert set(REQUIRED_MODULES) <= named, sorted(set(REQUIRED_MODULES) - named)
    # every public module has a page of its own (which lists its members)
    assert set(public_modules()) <= named, sorted(set(public_modules()) - named)
    for module, entry in entries:
        try:
            obj = _resolve(f"{module}.{entry}") if module else _resolve(entry)
        except (ImportError, AttributeError):
            obj = _resolve(entry)  # a full name under a currentmodule
        assert obj.__doc__, f"{module}.{entry} has no docstring"


def _inventory() -> dict[str, str]:
    """``{full name: page}`` of the built site's Python objects, from its ``objects.inv``."""
    path = HTML / "objects.inv"
    if not path.is_file():
        pytest.skip("docs/_build/html was not built (make docs)")
    from sphinx.util.inventory import InventoryFile

    with path.open("rb") as stream:
        data = InventoryFile.load(stream, "", posixpath.join)
    objects = {}
    for kind, items in data.items():
        if kind.startswith("py:"):
            for name, item in items.items():
                uri = item.uri if hasattr(item, "uri") else item[2]  # Sphinx < 8.2: a tuple
                objects[name] = uri.partition("#")[0]
    return objects


def test_built_site_documents_every_public_name_of_every_public_module():
    objects = _inventory()
    missing = [name for name in public_modules() if name not in objects]
    for module in public_modules():
        missing += [f"{module}.{n}" for n in public_names(module) if f"{module}.{n}" not in objects]
    assert not missing, f"not in the built API reference: {missing}"
    # and each entry is a page of the site
    for name in public_modules() + ["octoolbox.CartPole", "octoolbox_learn.config.PRESET_ENTRIES"]:
        assert (HTML / objects[name]).is_file(), (name, objects[name])


def _page_text(page: str) -> str:
    html = (HTML / page).read_text()
    return re.sub(r"\s+", " ", re.sub(r"<[^>]+>", " ", html))


@pytest.mark.parametrize("factory, params", [("CartPole", "CartPoleParams"),
                                             ("Quadcopter", "QuadcopterParams")])
def test_plant_docstrings_give_every_parameter_its_unit_and_true_default(factory, params):
    docscrape = pytest.importorskip("numpydoc.docscrape")
    import octoolbox

    fields = dataclasses.fields(getattr(octoolbox, params))
    for obj in (getattr(octoolbox, factory), getattr(octoolbox, params)):
        documented = {p.name: p for p in docscrape.FunctionDoc(obj)["Parameters"]
                      if p.name != "params"}
        assert list(documented) == [f.name for f in fields], obj
        for f in fields:
            entry = documented[f.name]
            default = re.search(r"default (\S.*)$", entry.type)
            assert default, (obj, f.name, entry.type)
            assert eval(default.group(1)) == f.default, (obj, f.name)  # noqa: S307
            assert re.search(r"\[[^\]]+\]", " ".join(entry.desc)), (obj, f.name, "no unit")


def test_built_plant_pages_list_their_parameters():
    objects = _inventory()
    for name, fields in (("octoolbox.CartPole", ("cart_mass", "pole_mass", "pole_length",
                                                 "friction", "gravity")),
                         ("octoolbox.Quadcopter", ("mass", "arm_length", "inertia",
                                                   "yaw_coefficient", "gravity"))):
        text = _page_text(objects[name])
        for field in fields:
            assert re.search(rf"\b{field} :? ?(float|tuple[\w ]*), default", text), (name, field)
        assert "[kg]" in text and "[m/s^2]" in text, name


def test_no_file_cites_the_protocol_outside_the_repository():
    cited = []
    for path in ROOT.rglob("*"):
        if path.suffix not in {".py", ".md", ".rst", ".toml"} or any(
            part.startswith(".") or part in {"_build", "auto_examples", "generated", "runs"}
            for part in path.relative_to(ROOT).parts
        ):
            continue
        if "shared/spec" in path.read_text(errors="ignore"):
            cited.append(str(path.relative_to(ROOT)))
    cited = [c for c in cited if c != "tests/test_docs.py"]
    assert not cited, f"cite docs/protocol.md instead of shared/spec in: {cited}"
    assert (ROOT / "docs" / "protocol.md").is_file()


# what docs/ may hold: prose and the site's sources (the build's outputs are ignored folders)
DOCS_SOURCE_SUFFIXES = {".md", ".rst", ".py", ".txt", ".css", ".html", ".js"}
DOCS_BUILD_FOLDERS = ("_build", "auto_examples", "api/generated")


def test_no_results_live_under_docs():
    docs = ROOT / "docs"
    built = [docs / folder for folder in DOCS_BUILD_FOLDERS]
    results = sorted(str(p.relative_to(ROOT)) for p in docs.rglob("*")
                     if p.is_file() and p.suffix not in DOCS_SOURCE_SUFFIXES
                     and not any(p.is_relative_to(b) for b in built))
    assert not results, f"results belong under results/, not docs/: {results[:5]}"
