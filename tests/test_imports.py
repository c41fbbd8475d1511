"""Import hygiene: the toolbox stays light (no torch) and never depends on ``learn``/``cli``."""

from __future__ import annotations

import json
import subprocess
import sys

LIGHT_MODULES = (
    "octoolbox",
    "octoolbox.tasks",
    "octoolbox.simulation",
    "octoolbox.controllers",
    "octoolbox.evaluation",
    "octoolbox.experts",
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
    for banned in ("torch", "learn", "cli"):
        assert banned not in loaded, f"{banned!r} imported by: {', '.join(LIGHT_MODULES)}"


def test_torch_modules_of_the_toolbox_do_not_load_learn_or_cli():
    loaded = _loaded_after(
        "import octoolbox.controllers.mppi, octoolbox.lowering\n"
        "import octoolbox.controllers as c\nc.MPPI, c.mppi_expert"
    )
    assert "torch" in loaded  # sanity: this probe does see torch
    assert "learn" not in loaded and "cli" not in loaded


def test_controllers_are_discoverable_without_importing_them():
    """``dir()``, tab completion and ``help()`` list the lazily imported controllers."""
    code = (
        "import importlib.util, json, pydoc, sys\n"
        "import octoolbox, octoolbox.controllers as c\n"
        "names = dir(c)\n"
        "before = sorted(m for m in sys.modules if m.startswith('octoolbox.controllers.'))\n"
        "text = pydoc.render_doc(c, renderer=pydoc.plaintext)\n"
        "print(json.dumps({'dir': names, 'all': c.__all__, 'before': before, 'help': text,\n"
        "    'top': dir(octoolbox), 'torch': importlib.util.find_spec('torch') is not None}))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    seen = json.loads(out.stdout.strip().splitlines()[-1])
    expected = {"LQR", "ILQG", "MPC"} | ({"MPPI"} if seen["torch"] else set())
    assert expected <= set(seen["dir"]) and expected <= set(seen["all"])
    # dir() alone imported no controller module beyond the always-loaded base
    assert seen["before"] == ["octoolbox.controllers.base"]
    for name in expected:
        assert f"class {name}" in seen["help"], name
    assert {"QuadraticCost", "Cost"} <= set(seen["top"])
