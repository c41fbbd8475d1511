"""The documentation sources cover the public API and cite only files of this repository.

The site itself is built by ``make docs`` (warnings are errors), which CI runs after the tests.
"""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).parent.parent
API_INDEX = ROOT / "docs" / "api" / "index.rst"
REQUIRED = ("Plant", "DiscreteModel", "Cost", "QuadraticCost", "LQR", "ILQG", "MPPI", "MPC",
            "simulate", "simulate_batch")


def _autosummary_entries() -> list[tuple[str, str]]:
    """``(currentmodule, entry)`` for every autosummary line of the API index."""
    module, entries = "", []
    for line in API_INDEX.read_text().splitlines():
        if m := re.match(r"\.\. currentmodule:: (\S+)", line):
            module = m.group(1)
        elif re.match(r"   [A-Za-z_][\w.]*$", line):
            entries.append((module, line.strip()))
    return entries


def test_api_reference_lists_the_public_api_and_every_entry_exists():
    import importlib

    entries = _autosummary_entries()
    names = {entry.split(".")[-1] for _, entry in entries}
    assert set(REQUIRED) <= names, sorted(set(REQUIRED) - names)
    for module, entry in entries:
        obj = importlib.import_module(module)
        for part in entry.split("."):
            try:
                obj = getattr(obj, part)
            except AttributeError:  # a submodule not imported by its package
                obj = importlib.import_module(f"{obj.__name__}.{part}")
        assert obj.__doc__, f"{module}.{entry} has no docstring"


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
