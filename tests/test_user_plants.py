"""Learning on plants nobody tuned for: two user plants (``tests/user_module/user_plants.py``: a
torque-limited pendulum and a two-link arm) registered by a module, through every command
and the Python route (``octoolbox_learn.train``, ``octoolbox_learn.load``)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from octoolbox_cli.main import main

HERE = Path(__file__).resolve().parent / "user_module"  # no octoolbox/ beside it
PLANTS = [("pendulum", "upright"), ("arm", "reach")]


@pytest.fixture(autouse=True)
def user_module(monkeypatch):
    """The module imported afresh (it registers its plants and tasks), the registries put back
    afterwards, so no other test sees a pendulum or an arm."""
    import importlib
    import sys

    from octoolbox import plants
    from octoolbox.protocol import tasks

    monkeypatch.syspath_prepend(str(HERE))
    monkeypatch.setattr(plants, "REGISTRY", dict(plants.REGISTRY))
    monkeypatch.setattr(tasks, "USER_TASKS", dict(tasks.USER_TASKS))
    monkeypatch.setattr(tasks, "DEFAULT_TASK", dict(tasks.DEFAULT_TASK))
    monkeypatch.delitem(sys.modules, "user_plants", raising=False)
    yield importlib.import_module("user_plants")
    sys.modules.pop("user_plants", None)


def octool(*args: str) -> str:
    result = CliRunner().invoke(main, ["--module", "user_plants", *args])
    assert result.exit_code == 0, result.output
    return result.output


def test_the_arm_model_matches_its_kinematics_and_holds_where_gravity_is_balanced(user_module):
    """Independent checks of the test plant itself: the inverse kinematics put the tip at the
    point, and the holding torques of the reach task make the goal an equilibrium."""
    from octoolbox.protocol.tasks import make_task

    q = user_module.reach_angles(user_module.REACH_POINT)
    np.testing.assert_allclose(user_module.tip(q), user_module.REACH_POINT, atol=1e-12)
    task = make_task("arm", "reach")
    goal, hold = task.cost.default_reference[:4], task.cost.default_reference[4:]
    np.testing.assert_allclose(task.plant.dynamics(goal, hold), 0.0, atol=1e-12)


@pytest.mark.parametrize("plant, task", PLANTS)
def test_every_command_takes_a_registered_plant(plant, task, tmp_path):
    run = tmp_path / "run"
    octool("imitate", "--plant", plant, "--task", task, "--policy", "mpc-fnn", "--preset", "smoke",
           "--out", str(run), "--quiet")
    config = json.loads((run / "config.json").read_text())
    assert (config["plant"], config["task"]) == (plant, task)
    octool("evaluate", str(run), "--trials", "4", "--quiet")
    runs = json.loads((run / "evaluation.json").read_text())
    labels = [c["label"] for c in runs["cells"]]
    assert labels[:2] == ["baseline", labels[1]] and labels[1].startswith("sigma+")
    expert = tmp_path / "expert"
    octool("evaluate", "--expert", "--plant", plant, "--trials", "4", "--perturb", "baseline",
           "--out", str(expert), "--quiet")
    assert json.loads((expert / "evaluation.json").read_text())["cells"][0]["success_rate"] == 1.0
    report = tmp_path / "report"
    octool("report", str(run), str(expert), "--out", str(report))
    assert task in (report / "report.md").read_text()


def test_an_unknown_plant_lists_the_registered_ones_and_how_to_register(tmp_path):
    result = CliRunner().invoke(main, ["--module", "user_plants", "imitate", "--plant", "quad2d",
                                       "--policy", "fnn", "--out", str(tmp_path / "r")])
    assert result.exit_code == 2
    for words in ("unknown plant 'quad2d'", "pendulum", "arm", "register_plant",
                  "octool --module MODULE"):
        assert words in result.output
    bad = CliRunner().invoke(main, ["--module", "user_plants", "evaluate", "--expert", "--plant",
                                    "quad2d"])
    assert bad.exit_code == 2 and "plants with tasks" in bad.output


def test_the_python_route_trains_and_loads_a_controller_simulate_takes(tmp_path):
    import octoolbox_learn
    from octoolbox.simulation import simulate

    result = octoolbox_learn.train("pendulum/upright", "fnn", tmp_path / "run", preset="smoke",
                         progress=False)
    assert result.metrics and (tmp_path / "run" / "policy.pt").exists()
    controller = octoolbox_learn.load(tmp_path / "run")
    task = controller.task
    traj = simulate(task.plant, controller, task.nominal_x0 + [0.3, 0.0], task.steps, task.dt)
    assert traj.inputs.shape == (task.steps, 1)
    assert np.all(np.abs(traj.inputs) <= 4.0)  # clamped to the plant's torque limit


@pytest.mark.slow
def test_tune_and_reproduce_take_a_registered_task(tmp_path, monkeypatch):
    monkeypatch.chdir(HERE)  # where a user's module is: Ray's workers import it from there
    octool("tune", "--plant", "arm", "--policy", "fnn", "--preset", "smoke", "--iterations", "1",
           "--trials", "1", "--space", "train.lr=loguniform:1e-4:1e-2", "--out",
           str(tmp_path / "tune"))
    assert json.loads((tmp_path / "tune" / "tune.json").read_text())["trials"]
    octool("reproduce", "--preset", "smoke", "--tasks", "arm/reach", "--policies", "fnn",
           "--trials", "2", "--quiet", "--out", str(tmp_path / "repro"))
    assert (tmp_path / "repro" / "runs" / "arm-reach-fnn" / "evaluation.json").exists()


RESULTS = Path(__file__).resolve().parents[1] / "results" / "user-plants"


@pytest.mark.parametrize("run", sorted(p.name for p in RESULTS.iterdir() if p.name != "variants")
                         if RESULTS.exists() else [])
def test_the_committed_user_plant_runs_are_what_the_defaults_resolve_to(run):
    """docs/own-plant.md's table is of runs with no plant-specific option: `--print-config`
    for each one's (plant, task, policy, quick) gives its config.json, field for field."""
    saved = json.loads((RESULTS / run / "config.json").read_text())
    printed = json.loads(octool("imitate", "--plant", saved["plant"], "--task", saved["task"],
                                "--policy", saved["policy"]["name"], "--preset", saved["preset"],
                                "--seed", str(saved["seed"]), "--print-config"))
    assert printed == saved
