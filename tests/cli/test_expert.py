"""``octool expert``: JSON summary, output files and usage errors."""

from __future__ import annotations

import json
import sys

import numpy as np
import pytest
from click.testing import CliRunner

from octoolbox.protocol.evaluation import read_evaluation
from octoolbox.protocol.tasks import make_task
from octoolbox_cli.main import main

KEYS = {
    "plant", "task", "controller", "horizon", "steps", "cost", "success", "success_threshold",
    "solve_ms_median", "solve_ms_p95", "solve_ms_max", "realtime_factor",
}


def run(*args: str):
    return CliRunner().invoke(main, ["expert", *args])


def test_quad_json_summary():
    result = run("--plant", "quad", "--duration", "1", "--json", "--compile", "none")
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)
    assert KEYS | {"tracking_rms", "compile_seconds"} <= set(summary)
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
    assert summary["perturbation"] == "cart_mass=1.2"
    # the file octool evaluate --expert writes: one cell, its costs, the fraction of successes
    record = read_evaluation(json.loads((tmp_path / "evaluation.json").read_text()))
    assert record["source"]["controller"] == "mppi" and record["trials"] == 4
    cell = record["cells"][0]
    assert cell["label"] == "cart_mass=1.2" and cell["success_rate"] == summary["success_rate"]
    # the recorded costs are the task's metric of the saved trajectories, flown on the
    # heavier cart, and the MPPI expert keeps all four below the threshold
    task = make_task("cartpole")
    with np.load(tmp_path / "trials.npz") as data:
        states, inputs = data["states"], data["inputs"]
    costs = [task.metric(x) for x in states]
    np.testing.assert_allclose(cell["costs"], costs, rtol=1e-12)
    heavy = task.plant.with_params(cart_mass=1.2).discretize(task.dt)
    np.testing.assert_allclose(heavy.step(states[1, 0], inputs[1, 0]), states[1, 1], atol=1e-9)
    assert summary["success_rate"] == 1.0 and max(costs) <= summary["success_threshold"]
    assert summary["cost_mean"] == pytest.approx(np.mean(costs))
    again = json.loads(run(*args).stdout)
    assert again["success_rate"] == summary["success_rate"]
    assert again["cost_mean"] == summary["cost_mean"]


def test_output_names_the_threshold_and_omits_what_does_not_apply():
    # the swing-up is no tracking task and MPPI compiles nothing
    result = run("--plant", "cartpole", "--duration", "0.5", "--param", "pole_length=0.6")
    assert result.exit_code == 0, result.output
    assert "success means cost <= 100 and not diverged" in result.stdout
    assert "tracking RMS" not in result.stdout and "compile" not in result.stdout
    summary = json.loads(run("--plant", "cartpole", "--duration", "0.5", "--json").stdout)
    assert summary["success_threshold"] == 100.0
    assert "tracking_rms" not in summary and "compile_seconds" not in summary
    quad = run("--plant", "quad", "--duration", "0.2", "--compile", "none")
    assert "tracking RMS [m]" in quad.stdout and "compile [s]" in quad.stdout


USER_MODULE = '''
import casadi as ca
import numpy as np
import pytest

from octoolbox import Plant
from octoolbox.model.costs import QuadraticCost
from octoolbox.plants import register_plant
from octoolbox.protocol.tasks import register_task, regulation_task


def Pendulum(**changes):
    x, u, p = ca.SX.sym("x", 2), ca.SX.sym("u", 1), ca.SX.sym("p", 2)
    xdot = ca.vertcat(x[1], -p[1] / p[0] * ca.sin(x[0]) + u[0] / p[0] ** 2)
    params = dict({"length": 1.0, "gravity": 9.81}, **changes)
    return Plant.from_expressions(x=x, u=u, p=p, xdot=xdot, params=params,
                                  param_names=["length", "gravity"],
                                  positive=["length", "gravity"], name="pendulum",
                                  state_names=("theta", "omega"), u_min=[-5.0], u_max=[5.0])


def upright(plant):
    cost = QuadraticCost([10.0, 1.0], [0.1], x_ref=[np.pi, 0.0])
    return regulation_task(plant, cost, dt=0.05, steps=60, x0=[np.pi - 0.3, 0.0],
                           x_goal=[np.pi, 0.0], x0_spread=[0.2, 0.0], threshold=0.1)


register_plant("pendulum", Pendulum)
register_task("pendulum", "upright", upright)
'''


@pytest.fixture
def user_module(tmp_path, monkeypatch):
    import octoolbox.plants as plants
    import octoolbox.protocol.tasks as tasks

    (tmp_path / "my_pendulum.py").write_text(USER_MODULE)
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setattr(plants, "REGISTRY", dict(plants.REGISTRY))
    monkeypatch.setattr(tasks, "USER_TASKS", {})
    monkeypatch.setattr(tasks, "DEFAULT_TASK", dict(tasks.DEFAULT_TASK))
    monkeypatch.delitem(sys.modules, "my_pendulum", raising=False)
    yield "my_pendulum"
    sys.modules.pop("my_pendulum", None)


def test_registered_plant_with_a_task_runs_in_the_cli_and_make_task(user_module):
    result = CliRunner().invoke(main, ["--module", user_module, "expert", "--plant", "pendulum",
                                       "--json", "--compile", "none"])
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)
    assert summary["plant"] == "pendulum" and summary["task"] == "upright"
    assert summary["success"] is True and summary["success_threshold"] == 0.1
    from octoolbox.protocol.tasks import make_task

    task = make_task("pendulum")
    # the metric: mean squared distance to the goal (hand-checked on a constant run)
    states = np.tile([np.pi + 0.1, 0.2], (5, 1))
    assert abs(task.metric(states) - 0.05) < 1e-12
    assert task.plant.with_params(length=2.0).params.length == 2.0
    with pytest.raises(ValueError, match="'length' must be a finite number > 0"):
        task.plant.with_params(length=0.0)


def test_unknown_plant_says_how_to_register_one():
    result = run("--plant", "pendulum")
    assert result.exit_code != 0
    assert "not a plant with a task" in result.output and "--module" in result.output
