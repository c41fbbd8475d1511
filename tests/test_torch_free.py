"""The core works without PyTorch, and what needs it says `pip install 'octoolbox[learn]'`.

A fresh interpreter whose meta-path finders find no torch (``import torch`` raises
"No module named 'torch'" and ``importlib.util.find_spec("torch")`` is ``None``, as on a
machine without it; ``sys.modules["torch"] = None`` would not do: scipy inspects that
entry) runs plants, LQR, iLQG-MPC, simulation, plots and
the environments, and checks the messages of MPPI, the torch lowering, ``learn`` and
the CLI. (``.ci/run`` also installs the core into a fresh venv without torch.)
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
INSTALL = "pip install 'octoolbox[learn]'"

PROBE = r'''
import json, sys
import importlib.util
assert importlib.util.find_spec("torch") is None
import numpy as np
out = {}

from octoolbox import CartPole, Quadcopter
from octoolbox.controllers import ILQG, LQR, MPC
from octoolbox.controllers.ilqg import ILQGConfig
from octoolbox.model.costs import QuadraticCost
from octoolbox.plants.quadcopter import hover_state
from octoolbox.plotting import plot_trajectory
from octoolbox.simulation import simulate

quad = Quadcopter()
hover = np.full(4, quad.params.hover_thrust)
lqr = LQR(quad, np.ones(12), 0.1 * np.ones(4), hover_state(), hover, 0.02)
x0 = hover_state() + np.r_[0.3, -0.2, 0.1, np.zeros(9)]
traj = simulate(quad, lqr, x0, 300, 0.02)
out["lqr_error"] = float(np.abs(traj.states[-1] - hover_state()).max())

cart = CartPole()
model = cart.discretize(0.05)
cost = QuadraticCost([1.0, 10.0, 0.1, 0.1], [0.01])
mpc = MPC(ILQG(model, cost, 20, ILQGConfig(compile="none")))
traj = simulate(cart, mpc, [0.5, 0.2, 0.0, 0.0], 60, 0.05)
out["ilqg_error"] = float(np.abs(traj.states[-1]).max())
plot_trajectory(traj, cart)

import gymnasium as gym
import octoolbox.envs
env = gym.make("octoolbox/CartPoleSwingUp-v0")
env.reset(seed=0)
out["env_reward"] = env.step(np.zeros(1))[1]
envs = gym.make_vec("octoolbox/QuadcopterCircle-v0", 4)
envs.reset(seed=0)
out["vector_obs"] = list(envs.step(np.tile(hover, (4, 1)))[0].shape)

def message(code):
    try:
        exec(code, {})
    except ImportError as exc:
        return str(exc)
    return None

out["mppi"] = message("from octoolbox.protocol.experts import swingup_config\nswingup_config()")
out["mppi_module"] = message("import octoolbox.controllers.mppi")
out["lowering"] = message(
    "from octoolbox.lowering import lower\nfrom octoolbox import CartPole\n"
    "lower(CartPole().discretize(0.05).F, 'torch')")
out["learn"] = message("import octoolbox_learn.policies.pinet")
import octoolbox_learn.names  # torch-free: the CLI's choices

from click.testing import CliRunner
from octoolbox_cli.main import main
for args in (["expert", "--plant", "cartpole", "--duration", "0.1"],
             ["imitate", "--plant", "cartpole", "--policy", "pinet", "--out", "/nonexistent/run"]):
    result = CliRunner().invoke(main, args)
    out[args[0]] = [result.exit_code, result.output]
out["torch_loaded"] = "torch" in sys.modules
print(json.dumps(out))
'''


@pytest.fixture(scope="module")
def probe(without_module) -> dict:
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg"}
    code = without_module("torch", PROBE)
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                            env=env, cwd=ROOT, timeout=600)
    assert result.returncode == 0, result.stderr[-3000:]
    return json.loads(result.stdout.strip().splitlines()[-1])


def test_core_runs_without_torch(probe):
    assert not probe["torch_loaded"]
    assert probe["lqr_error"] < 0.01  # LQR brings the quadcopter from 0.3 m back to hover
    assert probe["ilqg_error"] < 0.1  # iLQG-MPC takes the cart-pole from 0.5 m to the centre
    assert probe["env_reward"] == 0.0  # swing-up: the first half of the episode is unscored
    assert probe["vector_obs"] == [4, 172]


@pytest.mark.parametrize("key", ["mppi", "mppi_module", "lowering", "learn"])
def test_torch_features_name_the_extra(probe, key):
    assert probe[key] is not None and INSTALL in probe[key] and "PyTorch" in probe[key]


@pytest.mark.parametrize("command", ["expert", "imitate"])
def test_cli_says_it_in_one_line(probe, command):
    code, output = probe[command]
    errors = [line for line in output.splitlines() if line.startswith("Error:")]
    assert code != 0 and "Traceback" not in output
    assert len(errors) == 1 and INSTALL in errors[0], output
