"""Simulation: agreement with the model rollout, batches, noise, clamping, divergence, files."""

import casadi as ca
import numpy as np
import pytest

from octoolbox import CartPole, Plant, Quadcopter
from octoolbox.controllers.base import BatchController
from octoolbox.simulation import Trajectory, TrajectoryBatch, simulate, simulate_batch


class OpenLoop:
    """Replays a fixed input sequence, indexed by time."""

    def __init__(self, U, dt, t0=0.0):
        self.U, self.dt, self.t0 = np.asarray(U), dt, t0

    def reset(self, seed=None):
        pass

    def __call__(self, x, t):
        return self.U[int(round((t - self.t0) / self.dt))]


def test_simulate_matches_model_rollout():
    plant = CartPole()
    U = np.random.default_rng(0).uniform(-10, 10, size=(40, 1))
    x0 = np.array([0.5, 3.0, 0.0, 0.1])
    traj = simulate(plant, OpenLoop(U, 0.05), x0, 40, 0.05)
    np.testing.assert_allclose(traj.states, plant.discretize(0.05).rollout(x0, U), atol=1e-12)
    np.testing.assert_allclose(traj.times, 0.05 * np.arange(41))
    assert not traj.diverged and traj.solve_time.shape == (40,)


def test_inputs_are_clamped_to_bounds():
    plant = Quadcopter()
    traj = simulate(plant, lambda x, t: np.array([10.0, -1.0, 2.0, 4.905]), np.zeros(12), 5, 0.02)
    np.testing.assert_allclose(traj.inputs, np.tile([4.905, 0.0, 2.0, 4.905], (5, 1)))


def test_batch_equals_single_runs_with_params_seeds_and_noise():
    plant = CartPole()
    rng = np.random.default_rng(2)
    B = 5
    X0 = rng.uniform(-1, 1, size=(B, 4))
    lengths = np.linspace(0.3, 0.8, B)
    P = np.stack([plant.with_params(pole_length=l).p for l in lengths])
    seeds = [11, 12, 13, 14, 15]
    U = rng.uniform(-5, 5, size=(30, 1))
    batch = simulate_batch(plant, [OpenLoop(U, 0.05) for _ in range(B)], X0, 30, 0.05,
                           params=P, noise_std=0.7, seeds=seeds)
    assert isinstance(batch, TrajectoryBatch) and len(batch) == B
    for i in range(B):
        single = simulate(plant.with_params(pole_length=lengths[i]), OpenLoop(U, 0.05), X0[i], 30,
                          0.05, noise_std=0.7, rng=seeds[i])
        np.testing.assert_allclose(batch.states[i], single.states, atol=1e-10)
        np.testing.assert_allclose(batch.inputs[i], single.inputs, atol=1e-12)


def test_batch_controller_interface():
    plant = CartPole()

    class Damp(BatchController):
        def reset(self, seeds=None):
            pass

        def __call__(self, X, t):
            assert X.shape == (3, 4) and t.shape == (3,)
            return -2.0 * X[:, 2:3]

    out = simulate_batch(plant, Damp(), np.tile([0, 0, 1.0, 0], (3, 1)), 20, 0.05, t0=[0, 1, 2])
    assert np.all(np.abs(out.states[:, -1, 2]) < 1.0)
    np.testing.assert_allclose(out.times[:, 0], [0, 1, 2])


def test_control_noise_has_requested_std():
    plant = CartPole()
    traj = simulate(plant, lambda x, t: np.zeros(1), np.zeros(4), 4000, 0.001, noise_std=0.9, rng=5)
    assert traj.inputs.std() == pytest.approx(0.9, rel=0.05)
    assert abs(traj.inputs.mean()) < 0.05


def test_divergence_is_flagged_and_does_not_stop_the_batch():
    x = ca.SX.sym("x", 1)
    u = ca.SX.sym("u", 1)
    plant = Plant.from_expressions(x=x, u=u, xdot=x**2 + u)  # finite escape time 1/x0
    X0 = np.array([[5.0], [0.0], [-0.5]])
    out = simulate_batch(plant, [lambda x, t: np.zeros(1)] * 3, X0, 100, 0.05)
    np.testing.assert_array_equal(out.diverged, [True, False, False])
    assert np.isnan(out.states[0, -1, 0]) and np.all(np.isfinite(out.states[1:]))
    single = simulate(plant, lambda x, t: np.zeros(1), [5.0], 100, 0.05)
    assert single.diverged and np.isnan(single.states[-1, 0])


def test_nan_control_ends_trial_as_diverged():
    traj = simulate(CartPole(), lambda x, t: np.array([np.nan]), np.zeros(4), 10, 0.05)
    assert traj.diverged


def test_trajectory_npz_round_trip(tmp_path):
    traj = simulate(CartPole(), lambda x, t: np.ones(1), np.zeros(4), 12, 0.05)
    path = traj.save(tmp_path / "run" / "traj.npz")
    back = Trajectory.load(path)
    for name in ("times", "states", "inputs", "solve_time"):
        np.testing.assert_array_equal(getattr(back, name), getattr(traj, name))
    assert back.diverged is False
    assert not list((tmp_path / "run").glob("*.tmp*"))  # written atomically
    with pytest.raises(FileNotFoundError, match="missing.npz"):
        Trajectory.load(tmp_path / "missing.npz")


@pytest.mark.parametrize(
    "kwargs, words",
    [
        ({"x0": [0, 0, np.nan, 0]}, ["x0", "finite"]),
        ({"x0": [0, 0]}, ["x0", "(4,)", "(2,)"]),
        ({"steps": 0}, ["steps", "positive"]),
        ({"dt": 0.0}, ["dt", "> 0"]),
        ({"noise_std": -1.0}, ["noise_std", ">= 0"]),
    ],
)
def test_simulate_bad_input(kwargs, words):
    args = {"x0": np.zeros(4), "steps": 5, "dt": 0.05}
    args.update(kwargs)
    with pytest.raises(ValueError) as info:
        simulate(CartPole(), lambda x, t: np.zeros(1), args.pop("x0"), args.pop("steps"),
                 args.pop("dt"), **args)
    for w in words:
        assert w in str(info.value)


# ------------------------------------------------------------- domain and dt (issue 13)
class _Hold:
    """Constant input; stateless."""

    def __init__(self, u, dt=None):
        self.u = np.asarray(u, float)
        self.dt = dt

    def reset(self, seed=None):
        pass

    def __call__(self, x, t):
        return self.u


def test_a_fall_out_of_the_domain_is_flagged_with_its_reason():
    q = Quadcopter()
    # Free fall with the rotors off: z(t) = 1 - g t^2 / 2 leaves |z| <= 100 m when
    # t > sqrt(2 * 101 / g) = 4.538 s (by hand); the state bound stops the run there.
    traj = simulate(q, _Hold(np.zeros(4)), np.r_[0, 0, 1.0, np.zeros(9)], 750, 0.02)
    assert traj.diverged
    t_exit = np.sqrt(2 * 101 / 9.81)
    assert "state z" in traj.diverged_reason and "|z| <= 100 m" in traj.diverged_reason
    stopped = float(traj.diverged_reason.split("t = ")[1].split(" s")[0])
    assert abs(stopped - t_exit) <= 0.02 + 1e-9
    finite = traj.states[np.all(np.isfinite(traj.states), axis=1)]
    assert np.all(np.abs(finite[:, 2]) <= 100)
    batch = simulate_batch(q, [_Hold(np.zeros(4)), _Hold(np.full(4, q.params.hover_thrust))],
                           np.tile(np.r_[0, 0, 1.0, np.zeros(9)], (2, 1)), 750, 0.02)
    np.testing.assert_array_equal(batch.diverged, [True, False])
    assert batch.diverged_reason[0] == traj.diverged_reason and batch.diverged_reason[1] == ""
    assert batch[0].diverged_reason == traj.diverged_reason


def test_divergence_reasons_for_nan_input_and_user_bound(tmp_path):
    traj = simulate(CartPole(), lambda x, t: np.array([np.nan]), np.zeros(4), 10, 0.05)
    assert "non-finite input" in traj.diverged_reason
    x, u = ca.SX.sym("x", 1), ca.SX.sym("u", 1)
    plant = Plant.from_expressions(x=x, u=u, xdot=u, state_names=["s"], state_bound=[1.0])
    traj = simulate(plant, _Hold([1.0]), [0.0], 30, 0.1)  # s = t leaves |s| <= 1 after 1 s
    assert traj.diverged and "s = 1.1 left the plant's domain |s| <= 1" in traj.diverged_reason
    assert Trajectory.load(traj.save(tmp_path / "t.npz")).diverged_reason == traj.diverged_reason


def test_controller_built_for_another_dt_is_refused():
    plant = CartPole()
    with pytest.raises(ValueError, match=r"built for dt = 0.1 s but is simulated at dt = 0.02 s"):
        simulate(plant, _Hold([0.0], dt=0.1), np.zeros(4), 5, 0.02)
    with pytest.raises(ValueError, match=r"built for dt = 0.1 s"):
        simulate_batch(plant, [_Hold([0.0], dt=0.1)], np.zeros((1, 4)), 5, 0.02)
    assert simulate(plant, _Hold([0.0], dt=0.02), np.zeros(4), 5, 0.02).steps == 5


# ------------------------------------------- the clamped control drives the plant (issue 14)
U_MIN, U_MAX = np.array([-1.0, 0.0]), np.array([2.0, 0.5])


def _bounded_plant():
    """``q' = v``, ``v' = u0 - 0.5 v + 0.3 u1 q`` with ``u0 in [-1, 2]``, ``u1 in [0, 0.5]``."""
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u", 2)
    return Plant.from_expressions(x=x, u=u, xdot=ca.vertcat(x[1], u[0] - 0.5 * x[1]
                                                            + 0.3 * u[1] * x[0]),
                                  u_min=U_MIN, u_max=U_MAX, name="bounded")


def _replay(x0, U, dt):
    """States ``(T+1, 2)`` of the same model written in numpy, driven by ``U (T, 2)``, by a
    classical RK4 written here (independent of the toolbox's integrators)."""
    def f(x, u):
        return np.array([x[1], u[0] - 0.5 * x[1] + 0.3 * u[1] * x[0]])

    X = [np.asarray(x0, float)]
    for u in U:
        x = X[-1]
        k1 = f(x, u)
        k2 = f(x + dt / 2 * k1, u)
        k3 = f(x + dt / 2 * k2, u)
        k4 = f(x + dt * k3, u)
        X.append(x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4))
    return np.array(X)


class _Wild:
    """Asks for inputs well outside ``[U_MIN, U_MAX]`` and records every request."""

    def __init__(self, amplitude=4.0):
        self.amplitude, self.requests = amplitude, []

    def reset(self, seed=None):
        pass

    def __call__(self, x, t):
        u = self.amplitude * np.array([np.sin(3 * t), np.cos(2 * t)]) - 0.5 * x
        self.requests.append(u)
        return u


def _assert_clamped_and_integrated(inputs, states, requests, x0, dt):
    if requests is not None:  # without noise the applied input is the clamped request
        np.testing.assert_array_equal(inputs, np.clip(requests, U_MIN, U_MAX))
    assert np.all(inputs >= U_MIN) and np.all(inputs <= U_MAX)
    assert np.any(inputs == U_MIN) and np.any(inputs == U_MAX)  # clamping did happen
    np.testing.assert_allclose(states, _replay(x0, inputs, dt), rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("noise_std", [0.0, [1.5, 0.4]])
def test_simulate_drives_the_plant_with_the_clamped_control_it_records(noise_std):
    x0, dt = np.array([0.4, -0.3]), 0.05
    wild = _Wild()
    traj = simulate(_bounded_plant(), wild, x0, 60, dt, noise_std=noise_std, rng=3)
    assert not traj.diverged
    _assert_clamped_and_integrated(traj.inputs, traj.states,
                                   None if np.any(noise_std) else np.array(wild.requests), x0, dt)


def test_simulate_batch_clamps_per_trial_and_batch_controls():
    plant, dt, steps = _bounded_plant(), 0.05, 40
    X0 = np.array([[0.4, -0.3], [-1.0, 0.5], [0.0, 2.0]])
    wild = [_Wild(a) for a in (4.0, 2.5, 6.0)]
    batch = simulate_batch(plant, wild, X0, steps, dt)
    wild_again = [_Wild(a) for a in (4.0, 2.5, 6.0)]

    class WildBatch(BatchController):
        def reset(self, seed=None):
            pass

        def __call__(self, X, t):
            return np.stack([c(x, s) for c, x, s in zip(wild_again, X, t, strict=True)])

    batched = simulate_batch(plant, WildBatch(), X0, steps, dt)
    for out, controllers in ((batch, wild), (batched, wild_again)):
        assert not out.diverged.any()
        for i in range(len(X0)):
            _assert_clamped_and_integrated(out.inputs[i], out.states[i],
                                           np.array(controllers[i].requests), X0[i], dt)
    noisy = simulate_batch(plant, [_Wild(a) for a in (4.0, 2.5, 6.0)], X0, steps, dt,
                           noise_std=[1.5, 0.4], seeds=[1, 2, 3])
    for i in range(len(X0)):
        _assert_clamped_and_integrated(noisy.inputs[i], noisy.states[i], None, X0[i], dt)


# ------------------------------------------------------- argument errors name the argument
@pytest.mark.parametrize("batch", [False, True])
def test_noise_std_of_the_wrong_length_names_nu(batch):
    with pytest.raises(ValueError) as info:
        if batch:
            simulate_batch(CartPole(), [_Hold([0.0])], np.zeros((1, 4)), 5, 0.05,
                           noise_std=[1, 1, 1])
        else:
            simulate(CartPole(), _Hold([0.0]), np.zeros(4), 5, 0.05, noise_std=[1, 1, 1])
    for w in ("noise_std", "scalar or have 1 entries", "nu = 1: force", "shape (3,)"):
        assert w in str(info.value), (w, str(info.value))


def test_a_controller_without_the_time_argument_is_told_the_call():
    plant = CartPole()
    with pytest.raises(TypeError, match=r"called as controller\(x, t\), x the state and t the "
                                        r"time \[s\], but <lambda>\(x\)"):
        simulate(plant, lambda x: np.zeros(1), np.zeros(4), 5, 0.05)
    with pytest.raises(TypeError, match=r"controller\[1\] is called as controller\[1\]\(x, t\)"):
        simulate_batch(plant, [_Hold([0.0]), lambda x: np.zeros(1)], np.zeros((2, 4)), 5, 0.05)
    with pytest.raises(TypeError, match="must be callable as controller"):
        simulate(plant, np.zeros(1), np.zeros(4), 5, 0.05)
    with pytest.raises(TypeError, match=r"sequence of 2 controllers, one per trial; got one _Hold"):
        simulate_batch(plant, _Hold([0.0]), np.zeros((2, 4)), 5, 0.05)
    with pytest.raises(ValueError, match=r"controller\[0\] returned shape \(2,\); expected \(1,\)"):
        simulate_batch(plant, [_Hold([0.0, 1.0])], np.zeros((1, 4)), 5, 0.05)


def test_a_list_of_plants_is_refused_with_the_way_to_give_parameter_sets():
    a, b = CartPole(), CartPole(pole_length=0.8)
    with pytest.raises(TypeError) as info:
        simulate_batch([a, b], [_Hold([0.0])] * 2, np.zeros((2, 4)), 5, 0.05)
    for w in ("plant must be one Plant", "list of 2 plants",
              "params=np.stack([q.p for q in plants])", "(B, np)"):
        assert w in str(info.value), (w, str(info.value))
    with pytest.raises(TypeError, match="must be a Plant; got DiscreteModel; pass its .plant"):
        simulate(a.discretize(0.05), _Hold([0.0]), np.zeros(4), 5, 0.05)
