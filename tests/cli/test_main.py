"""``octool --module``: a working directory's files never shadow the toolbox's packages.

``octool`` runs as the installed console script in a subprocess whose working directory holds
a ``learn.py``, a ``cli/`` package (the folder names of the toolbox's ``octoolbox_learn`` and
``octoolbox_cli``) and a ``control.py`` of the user's (each leaves a marker
file when imported; python-control is a dependency that ``octool`` imports only when needed)
and the user's own ``mymod.py``.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent.parent
OCTOOL = Path(sys.executable).parent / "octool"

SHADOW = '''
from pathlib import Path

Path({marker!r}).write_text("")
'''

# the user's module: imports the toolbox's packages (as a plant module does) and a sibling
# module of its own directory, then says where each came from
MYMOD = '''
import json
import sys

import octoolbox_cli
import octoolbox_cli.main
import control
import octoolbox_learn
import octoolbox_learn.config
import octoolbox
import octoolbox.plants
import helper

print(json.dumps({name: sys.modules[name].__file__
                  for name in ("octoolbox_cli", "octoolbox_cli.main", "control", "octoolbox_learn",
                               "octoolbox_learn.config", "octoolbox", "octoolbox.plants",
                               "helper")}))
'''


@pytest.fixture
def workdir(tmp_path):
    for name, file in (("learn", "learn.py"), ("cli", "cli/__init__.py"),
                       ("cli.main", "cli/main.py"), ("control", "control.py")):
        (tmp_path / file).parent.mkdir(exist_ok=True)
        (tmp_path / file).write_text(SHADOW.format(marker=str(tmp_path / f"{name}.imported")))
    (tmp_path / "mymod.py").write_text(MYMOD)
    (tmp_path / "helper.py").write_text("VALUE = 1\n")
    return tmp_path


def octool(cwd: Path, *args: str) -> subprocess.CompletedProcess:
    assert OCTOOL.is_file(), f"no octool console script next to {sys.executable}"
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "OCTOOL_MODULES")}
    return subprocess.run([str(OCTOOL), *args], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=300)


def markers(directory: Path) -> list[str]:
    return sorted(p.name for p in directory.glob("*.imported"))


def test_module_of_the_working_directory_imports_without_shadowing_the_toolbox(workdir):
    result = octool(workdir, "--module", "mymod", "expert", "--help")
    assert result.returncode == 0, result.stderr
    files = json.loads(result.stdout.splitlines()[0])
    import control

    expected = {name: ROOT for name in ("octoolbox_cli", "octoolbox_cli.main", "octoolbox_learn",
                                        "octoolbox_learn.config", "octoolbox", "octoolbox.plants")}
    expected["control"] = Path(control.__file__).resolve().parent
    for name, where in expected.items():
        path = Path(files[name]).resolve()
        assert path.is_relative_to(where), (name, path)
        assert not path.is_relative_to(workdir.resolve()), (name, path)
    # the user's module and its sibling came from the working directory
    assert Path(files["helper"]).resolve() == (workdir / "helper.py").resolve()
    assert markers(workdir) == []
    assert "--plant" in result.stdout  # the toolbox's expert command answered


def test_a_missing_module_is_a_usage_error(workdir):
    result = octool(workdir, "--module", "no_such_module_here", "expert", "--help")
    assert result.returncode == 2
    assert "cannot import 'no_such_module_here'" in result.stderr


def test_a_submodule_of_a_package_in_the_working_directory_imports(workdir):
    (workdir / "mypkg").mkdir()
    (workdir / "mypkg" / "__init__.py").write_text("")
    (workdir / "mypkg" / "plants.py").write_text("print('mypkg.plants', __file__)\n")
    result = octool(workdir, "--module", "mypkg.plants", "expert", "--help")
    assert result.returncode == 0, result.stderr
    word, path = result.stdout.splitlines()[0].split(" ", 1)
    assert word == "mypkg.plants"
    assert Path(path).resolve() == (workdir / "mypkg" / "plants.py").resolve()
    assert markers(workdir) == []
