"""Import hygiene: the toolbox stays light (no torch) and never depends on ``learn``/``cli``."""

from __future__ import annotations

import json
import subprocess
import sys

LIGHT_MODULES = (
    "octoolbox",
    "octoolbox.protocol.tasks",
    "octoolbox.simulation",
    "octoolbox.controllers",
    "octoolbox.protocol.evaluation",
    "octoolbox.protocol.experts",
    "octoolbox.plotting",
)


def _loaded_after(code: str) -> list[str]:
    """Top-level packages in ``sys.modules`` of a fresh interpreter after running ``code``."""
    probe = code + (
        "\nimport json, sys\nprint(json.dumps(sorted({m.split('.')[0] for m in sys.modules})))"
    )
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_toolbox_imports_do_not_load_torch_learn_or_cli():
    code = "\n".join(f"import {m}" for m in LIGHT_MODULES)
    code += "\nimport octoolbox.controllers as c\nc.ILQG, c.ILQGConfig, c.LQR"
    loaded = _loaded_after(code)
    for banned in ("torch", "octoolbox_learn", "octoolbox_cli"):
        assert banned not in loaded, f"{banned!r} imported by: {', '.join(LIGHT_MODULES)}"


def test_torch_modules_of_the_toolbox_do_not_load_learn_or_cli():
    loaded = _loaded_after(
        "import octoolbox.lowering, octoolbox.protocol.evaluation, octoolbox.protocol.experts as "
        "x\n"
        "from octoolbox.controllers.mppi import MPPI\n"
        "from octoolbox.controllers.path_integral import mppi_update\n"
        "x.mppi_expert, x.swingup_config()"
    )
    assert "torch" in loaded  # sanity: this probe does see torch
    assert "octoolbox_learn" not in loaded and "octoolbox_cli" not in loaded


# import name -> repository folder (pyproject.toml's [tool.setuptools] package-dir)
PACKAGE_FOLDERS = {"octoolbox": "octoolbox", "octoolbox_learn": "learn", "octoolbox_cli": "cli"}


def _import_graph() -> dict[str, set[str]]:
    """Module -> project modules it imports, from every import statement (lazy ones too)."""
    import ast
    from pathlib import Path

    root = Path(__file__).resolve().parent.parent
    files = {}
    for package, folder in PACKAGE_FOLDERS.items():
        for path in (root / folder).rglob("*.py"):
            parts = (package, *path.relative_to(root / folder).with_suffix("").parts)
            name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
            files[name] = path
    graph: dict[str, set[str]] = {name: set() for name in files}
    for name, path in files.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        for node in ast.walk(ast.parse(path.read_text())):
            targets = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    base = ".".join(package.split(".")[: len(package.split(".")) - node.level + 1]
                                    + ([base] if base else []))
                targets = [base] + [f"{base}.{a.name}" for a in node.names]
            for target in targets:
                if target in files and target != name:
                    graph[name].add(target)
    return graph


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        stack.append(node)
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 1:
                return stack[stack.index(nxt):] + [nxt]
            if nxt not in state and (found := visit(nxt)):
                return found
        stack.pop()
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state and (found := visit(node)):
            return found
    return None


def test_no_import_circles_in_a_static_read_of_all_imports():
    graph = _import_graph()
    # every edge counts, a package's __init__ importing its own submodules included: a
    # submodule that imports its package (``from octoolbox import compile``) closes a circle
    assert _cycle(graph) is None, " -> ".join(_cycle(graph))
    for name, targets in graph.items():
        if name.split(".")[0] == "octoolbox":
            assert not any(t.split(".")[0] in ("octoolbox_learn", "octoolbox_cli")
                           for t in targets), name


def test_the_cycle_finder_finds_a_planted_cycle():
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert _cycle({"a": {"b"}, "b": set()}) is None


# The layers, lowest first (docs/design.md), as the code imports them, lazy imports included:
# a module imports only from its own layer or the layers below it. The package front doors
# (``octoolbox``, ``octoolbox_learn``: re-exports and the lazy
# ``octoolbox_learn.train``/``octoolbox_learn.load``) are not
# placed. Lowering sits below model (``Plant.batch`` lowers its step; the lowering imports no
# model module) and simulation below protocol (``protocol.evaluation`` simulates trials).
LAYERS = (
    ("checks", ("octoolbox.checks", "octoolbox.files")),
    ("lowering", ("octoolbox.lowering",)),
    ("model", ("octoolbox.model", "octoolbox.plants")),
    ("controllers", ("octoolbox.controllers",)),
    ("simulation", ("octoolbox.simulation",)),
    ("protocol", ("octoolbox.protocol",)),
    ("plotting", ("octoolbox.plotting",)),
    ("envs", ("octoolbox.envs",)),
    ("learn", ("octoolbox_learn",)),
    ("execution", ("octoolbox_learn.execution",)),
    ("experiments", ("octoolbox_learn.experiments",)),
    ("cli", ("octoolbox_cli",)),
)
# Imports against the layers, each one known: (importer, imported).
UPWARD_IMPORTS: set[tuple[str, str]] = set()


def _layer(module: str) -> int | None:
    """Index in ``LAYERS`` of ``module`` (its longest matching prefix), None if unplaced."""
    if module in ("octoolbox", "octoolbox_learn"):
        return None
    best = None
    for rank, (_, prefixes) in enumerate(LAYERS):
        for prefix in prefixes:
            if (module == prefix or module.startswith(prefix + ".")) and (
                    best is None or len(prefix) > best[1]):
                best = (rank, len(prefix))
    return None if best is None else best[0]


def test_layers_import_only_downwards():
    graph = _import_graph()
    unplaced = sorted(n for n in graph
                      if _layer(n) is None and n not in ("octoolbox", "octoolbox_learn"))
    assert not unplaced, f"modules in no layer of LAYERS: {unplaced}"
    upward = []
    for name, targets in sorted(graph.items()):
        for target in sorted(targets):
            low, high = _layer(name), _layer(target)
            if low is not None and high is not None and high > low and (
                    (name, target) not in UPWARD_IMPORTS):
                upward.append(f"{name} ({LAYERS[low][0]}) -> {target} ({LAYERS[high][0]})")
    assert not upward, "imports against the layers:\n" + "\n".join(upward)
    stale = [edge for edge in UPWARD_IMPORTS if edge[1] not in graph.get(edge[0], ())]
    assert not stale, f"UPWARD_IMPORTS lists imports that are gone: {stale}"


def test_pyproject_installs_every_package_folder_under_its_import_name():
    from pathlib import Path

    import pytest

    tomllib = pytest.importorskip("tomllib")  # Python 3.11+

    root = Path(__file__).resolve().parent.parent
    setuptools = tomllib.loads((root / "pyproject.toml").read_text())["tool"]["setuptools"]
    assert setuptools["package-dir"] == {k: v for k, v in PACKAGE_FOLDERS.items() if k != v}
    folders = set()
    for package, folder in PACKAGE_FOLDERS.items():
        for init in (root / folder).rglob("__init__.py"):
            parts = init.parent.relative_to(root / folder).parts
            folders.add(".".join((package, *parts)))
    assert set(setuptools["packages"]) == folders
