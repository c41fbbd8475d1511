"""Damaged run files give one line naming the file, no traceback, and never run code.

Each file of a run directory is damaged the ways a disk, a kill or a stranger can damage it
(truncated, corrupt, replaced by a pickle that would run code) and read by the commands that
read it: ``octool evaluate``, ``octool report`` and ``octool imitate --resume``.
"""

from __future__ import annotations

import os
import pickle
import shutil
from pathlib import Path

import pytest
from click.testing import CliRunner

from octoolbox_cli.main import main

COMMITTED = (Path(__file__).parent.parent.parent / "results" / "reproduction" / "runs"
             / "swingup-fnn")
MARKER = "octoolbox-test-code-ran"


class _RunsCode:
    """Unpickling this calls ``os.system``: what a tampered checkpoint would do."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def _tampered(path: Path, marker: Path) -> None:
    path.write_bytes(pickle.dumps({"state_dict": _RunsCode(marker)}))


def _truncated(path: Path) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


def _corrupt_json(path: Path) -> None:
    path.write_text('{\n  "plant": "cartpole",\n')


def _one_line_error(result, name: str) -> str:
    assert result.exit_code in (1, 2), result.output
    assert "Traceback" not in result.output
    assert not isinstance(result.exception, Exception) or isinstance(result.exception, SystemExit)
    lines = [line for line in result.output.splitlines() if line.strip()]
    error = [line for line in lines if line.startswith("Error")]
    assert len(error) == 1 and name in error[0], result.output
    return error[0]


@pytest.fixture()
def run_dir(tmp_path) -> Path:
    out = tmp_path / "run"
    shutil.copytree(COMMITTED, out)
    return out


@pytest.mark.parametrize("damage", ["tampered", "truncated"])
def test_evaluate_a_damaged_policy_names_it_and_runs_no_code(run_dir, tmp_path, damage):
    marker = tmp_path / MARKER
    if damage == "tampered":
        _tampered(run_dir / "policy.pt", marker)
    else:
        _truncated(run_dir / "policy.pt")
    result = CliRunner().invoke(main, ["evaluate", str(run_dir), "--trials", "1", "--quiet"])
    line = _one_line_error(result, "policy.pt")
    assert "damaged" in line
    assert not marker.exists()


def test_evaluate_a_corrupt_config_names_it(run_dir):
    _corrupt_json(run_dir / "config.json")
    result = CliRunner().invoke(main, ["evaluate", str(run_dir), "--trials", "1", "--quiet"])
    assert "not a JSON file" in _one_line_error(result, "config.json")


@pytest.mark.parametrize("name", ["evaluation.json", "metrics.jsonl"])
def test_report_on_damaged_files_names_them(run_dir, tmp_path, name):
    if name == "evaluation.json":
        _corrupt_json(run_dir / name)
    else:
        with open(run_dir / name, "a") as fh:
            fh.write('{"iteration": 10, "seco\n')
    result = CliRunner().invoke(main, ["report", str(run_dir), "--out", str(tmp_path / "rep")])
    line = _one_line_error(result, name)
    if name == "metrics.jsonl":
        assert "line 11" in line


@pytest.fixture(scope="module")
def trained(tmp_path_factory) -> Path:
    """A one-iteration cart-pole FNN run (MPPI expert, two episodes): all run files."""
    out = tmp_path_factory.mktemp("trained") / "run"
    result = CliRunner().invoke(main, ["imitate", "--policy", "fnn", "--iterations", "1",
                                       "--set", "train.epochs=1", "--set", "dagger.episodes=2",
                                       "--out", str(out), "--quiet"])
    assert result.exit_code == 0, result.output
    return out


@pytest.mark.parametrize("name, damage", [
    ("state.pt", "tampered"), ("state.pt", "truncated"), ("dataset.npz", "truncated"),
    ("config.json", "corrupt"),
])
def test_resume_on_damaged_files_names_them(trained, tmp_path, name, damage):
    out = tmp_path / "run"
    shutil.copytree(trained, out)
    marker = tmp_path / MARKER
    path = out / name
    if damage == "tampered":
        _tampered(path, marker)
    elif damage == "truncated":
        _truncated(path)
    else:
        _corrupt_json(path)
    # the finished run resumed as it was: resume reads config, state and dataset first
    result = CliRunner().invoke(main, ["imitate", "--policy", "fnn", "--iterations", "1",
                                       "--set", "train.epochs=1", "--set", "dagger.episodes=2",
                                       "--out", str(out), "--resume", "--quiet"])
    _one_line_error(result, name)
    assert not marker.exists()
