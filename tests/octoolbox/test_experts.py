"""The experts' settings come from one source, the task, for both of their users."""

import dataclasses

import numpy as np
import pytest

from octoolbox import QuadraticCost
from octoolbox.plants import CartPole
from octoolbox.protocol.experts import build_expert, expert_defaults
from octoolbox.protocol.tasks import ExpertSettings, Task, make_task, regulation_task
from octoolbox_learn.config import resolve
from octoolbox_learn.experts import ExpertConfig, make_expert


def test_the_committed_runs_iteration_counts_are_kept():
    """The committed runs labelled with iLQG's 10-iteration default and flew the quadcopter
    expert with one iteration per MPC step (results/reproduction/runs/*/config.json)."""
    quad = make_task("quad", "circle")
    label = make_expert(quad, ExpertConfig("ilqg"), 1)
    assert label.planner.planner.config.max_iterations == 10
    mpc = build_expert(quad, compile="none")
    assert mpc.planner.config.max_iterations == 1 and mpc.horizon == 20


def test_cartpole_ilqg_starts_pushed_off_the_hanging_equilibrium():
    task = make_task("cartpole")
    assert task.expert == "mppi"
    mpc = build_expert(task, "ilqg", compile="none")
    settings = expert_defaults(task, "ilqg")
    assert (mpc.horizon, mpc.planner.config.max_iterations) == (40, 2)
    # the first warm start is the planner's default inputs plus the push, within the bounds
    expected = np.clip(mpc.planner.default_inputs() + settings.warm_start_offset,
                       task.plant.u_min, task.plant.u_max)
    np.testing.assert_array_equal(mpc.U, expected)
    assert np.all(mpc.U > mpc.planner.default_inputs())


def test_presets_take_the_tasks_expert():
    assert resolve("quad", "fig8", "fnn").expert.name == "ilqg"
    assert resolve("cartpole", "swingup", "fnn").expert.name == "mppi"


def test_user_tasks_get_the_generic_settings_and_may_name_their_own():
    plant = CartPole()
    cost = QuadraticCost(np.ones(4), [0.1], x_ref=np.zeros(4))
    task = regulation_task(plant, cost, dt=0.05, steps=20, x0=[0.1, 0.0, 0.0, 0.0],
                           x_goal=np.zeros(4))
    assert task.expert == "ilqg" and task.position_indices == ()
    assert expert_defaults(task, "ilqg") == ExpertSettings()
    custom = dataclasses.replace(task, expert_settings={"ilqg": ExpertSettings(horizon=7)})
    assert build_expert(custom, compile="none").horizon == 7
    with pytest.raises(ValueError, match="expert"):
        dataclasses.replace(task, expert="lqr")
    with pytest.raises(ValueError, match="position_indices"):
        dataclasses.replace(task, position_indices=(0, 9, 1))
    with pytest.raises(ValueError, match="not a parameter"):
        dataclasses.replace(task, perturbation_symbols={"q": "charge"})
    assert isinstance(custom, Task)


def test_path_timed_labels_follow_the_state_not_the_clock():
    """A state on the circle at phase time tau: the path-timed expert's plan equals the
    clock-timed plan at tau, whatever the trial's clock says, and a clock-timed plan at
    another time differs (the ambiguity the state-only policies cannot resolve)."""
    task = make_task("quad", "circle")
    X0, tau = task.sample_initial_states(2, 5)
    clock = make_expert(task, ExpertConfig("ilqg", horizon=10), 2)
    path = make_expert(task, ExpertConfig("ilqg", horizon=10, reference_timing="path"), 2)
    U0 = clock.initial_sequence(2)
    wrong_clock = tau + np.array([2.0, -3.0])
    at_tau = clock.plan_batch(X0, U0, tau)
    followed = path.plan_batch(X0, U0, wrong_clock)
    assert np.abs(followed - at_tau).max() < 1e-2  # path times on a 3.7 ms grid
    assert np.abs(clock.plan_batch(X0, U0, wrong_clock) - at_tau).max() > 0.1


def test_path_timing_is_refused_where_there_is_no_path():
    with pytest.raises(ValueError, match="reference_timing must be one of 'clock', 'path'"):
        ExpertConfig("ilqg", reference_timing="nearest")
    with pytest.raises(ValueError, match="no path to re-time"):
        make_expert(make_task("cartpole"), ExpertConfig("mppi", reference_timing="path"), 1)
    with pytest.raises(ValueError, match="the 'lqr' stand-in tracks no reference"):
        make_expert(make_task("quad", "circle"), ExpertConfig("lqr", reference_timing="path"), 1)
    with pytest.raises(ValueError, match="has no path"):
        resolve("cartpole", "swingup", "mpc-rnn", overrides={"expert.reference_timing": "path"})
    path = resolve("quad", "circle", "mpc-rnn", overrides={"expert.reference_timing": "path"})
    assert path.expert.reference_timing == "path"
