"""Reference curves, tasks and the protocol metrics against hand-computed cases."""

import numpy as np
import pytest

from octoolbox.plants import Quadcopter
from octoolbox.protocol.curves import Curve
from octoolbox.protocol.metrics import is_success, swingup_cost, tracking_cost, wrap_angle
from octoolbox.protocol.tasks import make_task, task_names


@pytest.mark.parametrize("kind", ["circle", "fig8"])
def test_curve_derivatives_match_finite_differences(kind):
    c = Curve(kind)
    t = np.linspace(0, 15, 17)
    h = 1e-5
    np.testing.assert_allclose(c.velocity(t), (c.position(t + h) - c.position(t - h)) / (2 * h),
                               atol=1e-8)
    np.testing.assert_allclose(c.acceleration(t), (c.velocity(t + h) - c.velocity(t - h)) / (2 * h),
                               atol=1e-8)
    np.testing.assert_allclose(c.position(0.0), c.position(15.0), atol=1e-12)  # one lap in 15 s


def test_circle_and_fig8_shapes():
    t = np.linspace(0, 15, 200)
    P = Curve("circle").position(t)
    np.testing.assert_allclose(np.hypot(P[:, 0], P[:, 1]), 1.0)
    np.testing.assert_allclose(P[:, 2], 1.0)
    F = Curve("fig8").position(t)
    np.testing.assert_allclose(F[:, 1], F[:, 0] * np.cos(2 * np.pi / 15 * t), atol=1e-12)


def test_track_on_circle_costs_zero_and_radial_offset_costs_75():
    curve = Curve("circle")
    t = np.linspace(0, 15, 751)
    X = np.zeros((751, 12))
    X[:, :3] = curve.position(t)
    assert tracking_cost(X, curve) == pytest.approx(0.0, abs=1e-12)
    X[:, 0:2] *= 1.1  # 0.1 m outwards at radius 1 for the 750 steps after x0
    assert tracking_cost(X, curve) == pytest.approx(75.0, rel=1e-12)


def test_fig8_distance_against_brute_force():
    curve = Curve("fig8")
    rng = np.random.default_rng(1)
    P = rng.uniform([-1.3, -0.7, 0.5], [1.3, 0.7, 1.5], size=(40, 3))
    dense = curve.position(np.linspace(0, 15, 400001))
    brute = np.array([np.min(np.linalg.norm(dense - p, axis=1)) for p in P])
    np.testing.assert_allclose(curve.distance(P), brute, atol=2e-6)
    on = curve.position(rng.uniform(0, 15, 50))
    assert np.max(curve.distance(on)) < 1e-6


def test_cartpole_metric_upright_centred_second_half_is_zero():
    X = np.zeros((101, 4))
    X[:51, 0] = 3.0  # the first half does not count
    X[:51, 1] = np.pi
    assert swingup_cost(X) == 0.0
    X[51:, 1] = 2 * np.pi  # upright modulo 2 pi
    assert swingup_cost(X) == pytest.approx(0.0, abs=1e-12)
    X[51:, 0] = 0.3
    X[51:, 1] = 0.4  # distance 0.5 on each of the 50 counted steps
    assert swingup_cost(X) == pytest.approx(25.0)
    X[60, 2] = np.nan
    assert swingup_cost(X) == np.inf


def test_success_threshold_at_100():
    assert is_success(100.0) and not is_success(100.0001) and not is_success(np.inf)
    assert not is_success(np.nan)


def test_wrap_angle():
    np.testing.assert_allclose(wrap_angle([0, np.pi / 2, 3 * np.pi / 2, -3 * np.pi / 2, 4 * np.pi]),
                               [0, np.pi / 2, -np.pi / 2, np.pi / 2, 0], atol=1e-12)


def test_quad_feedforward_produces_reference_acceleration():
    plant = Quadcopter(mass=1.3)
    curve = Curve("fig8")
    t = np.linspace(0, 15, 9)
    att, thrust = curve.feedforward(t, 1.3, 9.81)
    for k in range(t.size):
        x = np.zeros(12)
        x[3:6] = att[k]
        acc = plant.dynamics(x, np.full(4, thrust[k]))[6:9]
        np.testing.assert_allclose(acc, curve.acceleration(t[k])[0], atol=1e-12)


def test_quad_task_initial_states_lie_on_curve_with_reference_velocity():
    task = make_task("quad", "fig8")
    X0, t0 = task.sample_initial_states(64, rng=3)
    assert X0.shape == (64, 12) and t0.shape == (64,)
    np.testing.assert_allclose(X0[:, :3], task.curve.position(t0))
    np.testing.assert_allclose(X0[:, 6:9], task.curve.velocity(t0))
    np.testing.assert_allclose(X0[:, 3:6], 0)
    again, _ = task.sample_initial_states(64, rng=3)
    np.testing.assert_array_equal(X0, again)
    ref = task.reference(t0[0], 20)
    assert ref.shape == (21, task.cost.nr)
    np.testing.assert_allclose(ref[0, :3], X0[0, :3])
    assert task.steps == 750 and task.dt == 0.02 and task.train_steps == 150


def test_cartpole_task_initial_distribution():
    task = make_task("cartpole")
    X0, _ = task.sample_initial_states(2000, rng=0)
    assert X0[:, 0].min() >= -5 and X0[:, 0].max() <= 5
    assert X0[:, 1].min() >= 0 and X0[:, 1].max() <= 2 * np.pi
    np.testing.assert_allclose(X0[:, 2:], 0)
    assert task.steps == 100 and task.dt == 0.05 and task.duration == pytest.approx(5.0)


def test_task_registry_errors():
    assert task_names("quad") == ("circle", "fig8")
    with pytest.raises(ValueError, match="swingup.*circle.*fig8|circle.*fig8"):
        make_task("quad", "swingup")
    with pytest.raises(ValueError, match="rocket"):
        make_task("rocket")


def test_tracking_errors_are_distances_to_the_reference_at_the_same_time():
    """States on the reference have zero error; moved by a vector d, every error is |d|."""
    task = make_task("quad", "fig8")
    t0, steps = 1.3, 40
    ref = task.reference(t0, steps)
    states = np.zeros((steps + 1, 12))
    states[:, :3] = ref[:, :3]
    np.testing.assert_allclose(task.tracking_errors(states, t0), 0.0, atol=1e-12)
    d = np.array([0.3, -0.4, 1.2])  # |d| = 1.3
    states[:, :3] += d
    np.testing.assert_allclose(task.tracking_errors(states, t0), 1.3, rtol=1e-12)
    assert task.tracking_rms(states, t0) == pytest.approx(1.3, rel=1e-12)
    states[5, 0] = np.nan
    assert task.tracking_rms(states, t0) is None
    with pytest.raises(ValueError, match="no position_indices"):
        make_task("cartpole").tracking_errors(np.zeros((3, 4)))


def test_circle_nearest_time_is_the_polar_angle():
    curve = Curve("circle")
    rng = np.random.default_rng(0)
    P = np.c_[rng.uniform(-2, 2, (200, 2)), rng.uniform(0, 2, 200)]
    P = P[np.hypot(P[:, 0], P[:, 1]) > 0.2]
    truth = np.mod(np.arctan2(P[:, 1], P[:, 0]), 2 * np.pi) / curve.omega
    gap = np.mod(curve.nearest_time(P) - truth + curve.period / 2, curve.period) - curve.period / 2
    assert np.abs(gap).max() <= curve.period / 4096  # the grid's spacing


def test_fig8_nearest_time_against_brute_force_and_at_the_crossing():
    curve = Curve("fig8")
    rng = np.random.default_rng(1)
    t_true = rng.uniform(0, curve.period, 100)
    P = curve.position(t_true) + rng.normal(0, 0.2, (100, 3))
    V = curve.velocity(t_true) + rng.normal(0, 0.1, (100, 3))
    fine = np.linspace(0, curve.period, 200_001)
    Pf, Vf = curve.position(fine), curve.velocity(fine)

    def objective(p, v, t):
        i = np.rint(t / curve.period * (fine.size - 1)).astype(int)
        return ((p - Pf[i]) ** 2).sum(-1) + 0.25 * ((v - Vf[i]) ** 2).sum(-1)

    found = curve.nearest_time(P, V, 0.5)
    for p, v, t in zip(P, V, found, strict=True):
        best = (((p - Pf) ** 2).sum(-1) + 0.25 * ((v - Vf) ** 2).sum(-1)).min()
        assert objective(p, v, t) <= best + 1e-5
    # the branches cross at the origin at t = 0 and at half a lap: the velocity decides
    origin = np.array([[0.0, 0.0, 1.0]] * 2)
    times = np.array([0.0, curve.period / 2])
    got = curve.nearest_time(origin, curve.velocity(times), 0.5)
    assert np.allclose(got, times, atol=curve.period / 4096)


def test_nearest_time_errors_name_the_bad_value():
    curve = Curve("circle")
    with pytest.raises(ValueError, match="velocity_scale must be >= 0"):
        curve.nearest_time(np.zeros((1, 3)), np.zeros((1, 3)), -1.0)
    with pytest.raises(ValueError, match="needs the velocities"):
        curve.nearest_time(np.zeros((1, 3)), None, 0.5)
    with pytest.raises(ValueError, match=r"positions must have shape \(N, 3\)"):
        curve.nearest_time(np.zeros((1, 2)))
    with pytest.raises(ValueError, match="velocities must have the positions' shape"):
        curve.nearest_time(np.zeros((2, 3)), np.zeros((1, 3)), 0.5)


def test_path_time_of_the_quad_tasks_and_none_for_the_cartpole():
    task = make_task("quad", "fig8")
    X0, t0 = task.sample_initial_states(64, 3)
    gap = np.mod(task.path_time(X0) - t0 + 7.5, 15.0) - 7.5
    assert np.abs(gap).max() <= 15.0 / 4096  # states on the curve: their own time
    with pytest.raises(ValueError, match="no path to re-time"):
        make_task("cartpole").path_time(np.zeros((1, 4)))
    with pytest.raises(ValueError, match=r"states must have shape \(B, 12\)"):
        task.path_time(np.zeros(12))
