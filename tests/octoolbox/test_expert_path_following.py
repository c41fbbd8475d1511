"""The expert shells timed by the path (``build_expert(..., reference_timing="path")``,
``octool expert --reference path``): the reference they preview is the one of the curve point
the state is at, whatever the trial's clock says."""

import numpy as np
import pytest
from click.testing import CliRunner

from octoolbox.controllers.base import reference_times
from octoolbox.protocol.experts import build_expert, build_trial_controllers
from octoolbox.protocol.tasks import make_task
from octoolbox.simulation import simulate
from octoolbox_cli.main import main


def test_path_timed_expert_plans_as_the_clock_at_the_states_phase():
    """On the circle at phase time tau with the clock 2 s off: the path-timed MPC's plan is the
    clock MPC's plan at tau (to the 3.7 ms grid of the path times), the clock MPC's is not."""
    task = make_task("quad", "circle")
    X0, tau = task.sample_initial_states(1, 3)
    x, t_wrong = X0[0], float(tau[0]) + 2.0
    at_tau = build_expert(task, "ilqg", horizon=10).solve(x, _warm(task), float(tau[0]))
    followed = build_expert(task, "ilqg", horizon=10, reference_timing="path")
    assert np.abs(followed.solve(x, _warm(task), t_wrong) - at_tau).max() < 1e-2
    hurried = build_expert(task, "ilqg", horizon=10).solve(x, _warm(task), t_wrong)
    assert np.abs(hurried - at_tau).max() > 0.1


def _warm(task):
    return build_expert(task, "ilqg", horizon=10).first_warm_start(None)


def test_a_path_follower_started_behind_its_clock_stays_on_the_curve():
    """An outcome: on the curve with the clock 2 s ahead, the clock's expert leaves the curve to
    catch its reference point and the path follower does not (the metric scores the distance
    to the curve's nearest point)."""
    task = make_task("quad", "circle")
    X0, tau = task.sample_initial_states(1, 4)
    costs = {}
    for timing in ("clock", "path"):
        mpc = build_expert(task, "ilqg", horizon=10, reference_timing=timing)
        traj = simulate(task.plant, mpc, X0[0], 50, task.dt, t0=float(tau[0]) + 2.0)
        costs[timing] = task.metric(traj.states)
    assert costs["path"] < 0.2 * costs["clock"]


def test_batch_mppi_controller_previews_the_reference_of_each_states_phase():
    pytest.importorskip("torch")
    task = make_task("quad", "circle")
    X0, tau = task.sample_initial_states(3, 5)
    ctrl = build_trial_controllers(task, "mppi", trials=3, horizon=5, reference_timing="path")
    seen = {}

    def capture(X, U, reference):  # records what the controller hands the planner
        seen["ref"] = reference
        return U

    ctrl.planner.plan_batch = capture
    ctrl.solve(X0, ctrl.first_warm_start(X0), tau + np.array([1.0, -2.0, 3.0]))
    want = np.stack([task.reference(float(t), 5) for t in tau])
    np.testing.assert_allclose(seen["ref"], want, atol=2e-2)


def test_reference_times_are_the_clock_unless_a_path_time_is_given():
    X = np.zeros((3, 2))
    np.testing.assert_array_equal(reference_times(None, X, 1.5), [1.5, 1.5, 1.5])
    np.testing.assert_array_equal(reference_times(lambda X: X[:, 0] + 7.0, X, 1.5), [7.0] * 3)


def test_path_timing_is_refused_by_name_where_there_is_no_path():
    with pytest.raises(ValueError, match="no path to re-time its reference to; allowed: 'clock'"):
        build_expert(make_task("cartpole"), "ilqg", reference_timing="path")
    with pytest.raises(ValueError, match="unknown reference_timing 'nearest'"):
        build_trial_controllers(make_task("quad", "circle"), "ilqg", reference_timing="nearest")
    result = CliRunner().invoke(main, ["expert", "--plant", "cartpole", "--reference", "path"])
    assert result.exit_code == 2 and "has no path to follow; allowed: 'clock'" in result.output
