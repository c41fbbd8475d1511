"""``octool expert``: JSON summary, output files and usage errors."""

from __future__ import annotations

import json

import numpy as np
from click.testing import CliRunner

from cli.main import main

KEYS = {
    "plant", "task", "controller", "horizon", "steps", "cost", "success", "solve_ms_median",
    "solve_ms_p95", "solve_ms_max", "realtime_factor", "tracking_rms", "compile_seconds",
}


def run(*args: str):
    return CliRunner().invoke(main, ["expert", *args])


def test_quad_json_summary():
    result = run("--plant", "quad", "--duration", "1", "--json", "--compile", "none")
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)
    assert KEYS <= set(summary)
    assert summary["plant"] == "quadcopter" and summary["task"] == "circle"
    assert summary["controller"] == "ilqg" and summary["horizon"] == 20
    assert summary["steps"] == 50 and summary["success"] is True
    assert summary["cost"] < 1.0 and summary["tracking_rms"] < 0.05
    assert summary["solve_ms_median"] <= summary["solve_ms_p95"] <= summary["solve_ms_max"]


def test_out_directory_and_param(tmp_path):
    result = run(
        "--plant", "cartpole", "--controller", "ilqg", "--duration", "0.5", "--compile", "none",
        "--param", "pole_length=0.6", "--noise", "0.1", "--out", str(tmp_path),
    )
    assert result.exit_code == 0, result.output
    assert "protocol cost" in result.stdout and "solve time [ms]" in result.stdout
    config = json.loads((tmp_path / "config.json").read_text())
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert config["params"] == {"pole_length": 0.6} and config["horizon"] == 40
    assert KEYS <= set(metrics)
    with np.load(tmp_path / "trajectory.npz") as data:
        assert data["states"].shape == (11, 4) and data["inputs"].shape == (10, 1)


def test_bad_param_is_a_usage_error():
    result = run("--plant", "quad", "--param", "weight=2")
    assert result.exit_code == 2
    assert "mass, arm_length, inertia, yaw_coefficient, gravity" in result.output
    result = run("--plant", "quad", "--param", "mass=-1")
    assert result.exit_code == 2 and "mass" in result.output


def test_task_of_another_plant_is_a_usage_error():
    result = run("--plant", "quad", "--task", "swingup")
    assert result.exit_code == 2
    assert "circle, fig8" in result.output and "--task" in result.output
    result = run("--plant", "cartpole", "--task", "circle")
    assert result.exit_code == 2 and "swingup" in result.output


def test_trials_batch_reports_success_rate_and_is_reproducible(tmp_path):
    args = ("--plant", "cartpole", "--trials", "4", "--duration", "1", "--json",
            "--param", "cart_mass=1.2", "--out", str(tmp_path))
    first = run(*args)
    assert first.exit_code == 0, first.output
    summary = json.loads(first.stdout)
    assert summary["controller"] == "mppi" and summary["trials"] == 4
    assert 0.0 <= summary["success_rate"] <= 100.0
    assert summary["perturbation"] == "cart_mass=1.2"
    record = json.loads((tmp_path / "trials.json").read_text())
    assert len(record["costs"]) == 4 and (tmp_path / "trials.npz").exists()
    again = json.loads(run(*args).stdout)
    assert again["success_rate"] == summary["success_rate"]
    assert again["cost_mean"] == summary["cost_mean"]
