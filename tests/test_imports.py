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
