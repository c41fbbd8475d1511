"""The receding-horizon shell: warm starts, offset-free MPC, refused arguments."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from test_lqr import pushed_cartpole

from octoolbox import Plant
from octoolbox.controllers.base import (
    MPC,
    BatchMPC,
    BatchPlanner,
    Plan,
    Planner,
    PlannerLoop,
    shift_and_pad,
)
from octoolbox.controllers.ilqg import ILQG, ILQGConfig
from octoolbox.model.costs import QuadraticCost
from octoolbox.plants import CartPole, Quadcopter
from octoolbox.plants.quadcopter import hover_state
from octoolbox.simulation import simulate

FAST = ILQGConfig(max_iterations=1, compile="none")


class RecordingPlanner(Planner):
    """A planner that returns the given plans in turn and keeps every
    ``U_init`` it was handed."""

    def __init__(self, plans, model=None):
        self.plans = [np.asarray(p, float) for p in plans]
        self.horizon, self.nu = self.plans[0].shape
        self.model = model
        self.received = []

    def plan(self, x, U_init=None, reference=None):
        self.received.append(np.array(U_init, float))
        inputs = self.plans[min(len(self.received), len(self.plans)) - 1]
        return Plan(inputs, np.zeros((self.horizon + 1, np.size(x))), 0.0, "max_iterations", 1,
                    0.0)


def test_shift_and_pad_moves_ahead_and_repeats_the_last_control():
    U = np.array([[1.0, 10.0], [2.0, 20.0], [3.0, 30.0]])
    np.testing.assert_array_equal(shift_and_pad(U), [[2, 20], [3, 30], [3, 30]])
    np.testing.assert_array_equal(shift_and_pad(U, 2), [[3, 30], [3, 30], [3, 30]])
    np.testing.assert_array_equal(shift_and_pad(U, 5), [[3, 30], [3, 30], [3, 30]])
    np.testing.assert_array_equal(shift_and_pad(U, 0), U)
    batch = np.array([[[1.0], [2.0], [3.0]], [[-1.0], [-2.0], [-3.0]]])
    np.testing.assert_array_equal(shift_and_pad(batch), [[[2], [3], [3]], [[-2], [-3], [-3]]])


def test_mpc_warm_starts_with_the_plan_shifted_by_one_step():
    planner = RecordingPlanner([[[1.0], [2.0], [3.0]], [[4.0], [5.0], [6.0]]])
    mpc = MPC(planner, U_init=np.array([[0.5], [0.6], [0.7]]))
    controls = [mpc(np.zeros(2), 0.1 * k)[0] for k in range(3)]
    assert controls == [1.0, 4.0, 4.0]
    np.testing.assert_array_equal(planner.received[0], [[0.5], [0.6], [0.7]])
    np.testing.assert_array_equal(planner.received[1], [[2.0], [3.0], [3.0]])
    np.testing.assert_array_equal(planner.received[2], [[5.0], [6.0], [6.0]])
    mpc.reset()  # back to the first warm start
    mpc(np.zeros(2), 0.0)
    np.testing.assert_array_equal(planner.received[3], [[0.5], [0.6], [0.7]])


def test_mpc_refuses_what_is_not_a_planner():
    with pytest.raises(TypeError, match="planner must be a Planner.*got Plant"
                                        ".*MPC\\(ILQG\\(plant.discretize\\(dt\\)"):
        MPC(CartPole())
    with pytest.raises(TypeError, match="offset_free=True needs a planner with a model"):
        MPC(RecordingPlanner([np.zeros((3, 1))]), offset_free=True)
    with pytest.raises(ValueError, match=r"disturbance_gain must be in \(0, 1\]; got 1.5"):
        MPC(RecordingPlanner([np.zeros((3, 1))]), disturbance_gain=1.5)
    with pytest.raises(ValueError, match="disturbance_gain must be in .* got 'high'"):
        MPC(RecordingPlanner([np.zeros((3, 1))]), disturbance_gain="high")


def test_disturbance_estimate_follows_the_documented_update():
    """``xdot = u`` sampled at 0.1 s (``x+ = x + 0.1 u``, exact for RK4) as the model, the
    plant pushed by 0.5: by hand, ``e_1 = 0.05``, ``B = 0.1``, ``d_1 = 0.5 * 0.05 / 0.1``."""
    x, u = ca.SX.sym("x", 1), ca.SX.sym("u", 1)
    model = Plant.from_expressions(x=x, u=u, xdot=u).discretize(0.1)
    planner = RecordingPlanner([np.zeros((3, 1))], model=model)
    mpc = MPC(planner, offset_free=True, disturbance_gain=0.5)
    np.testing.assert_array_equal(mpc(np.array([0.0]), 0.0), [0.0])
    np.testing.assert_allclose(mpc(np.array([0.05]), 0.1), [-0.25], atol=1e-12)  # v - d
    np.testing.assert_allclose(mpc.disturbance, [0.25], atol=1e-12)
    # x_2 = 0.05 + 0.1 (-0.25 + 0.5); predicted 0.05 + 0.1 (-0.25 + 0.25): e_2 = 0.025
    mpc(np.array([0.075]), 0.2)
    np.testing.assert_allclose(mpc.disturbance, [0.375], atol=1e-12)
    np.testing.assert_allclose(mpc.disturbances, [[0.0], [0.25], [0.375]], atol=1e-12)
    mpc.reset()
    np.testing.assert_array_equal(mpc.disturbance, [0.0])
    assert mpc.disturbances == []


def _final_offsets(plant, planner, x0, x_eq, seconds, axes):
    """``({False: plain, True: offset-free}, the offset-free MPC)``: each MPC's
    ``|x_T[axes] - x_eq[axes]|`` after ``seconds`` from ``x0``."""
    steps = int(round(seconds / planner.dt))
    mpcs = {free: MPC(planner, offset_free=free) for free in (False, True)}
    finals = {free: simulate(plant, mpc, x0, steps, planner.dt).states[-1]
              for free, mpc in mpcs.items()}
    offsets = {free: float(np.linalg.norm(x[axes] - x_eq[axes])) for free, x in finals.items()}
    return offsets, mpcs[True]


def test_offset_free_mpc_holds_the_heavier_quadrotor_at_its_set_point():
    """iLQG on the nominal 1 kg model flying a 1.3 kg quadrotor: the plain MPC sags below
    the set point, the offset-free one estimates d = -0.3 m g / 4 per rotor and holds it."""
    quad = Quadcopter()
    x_eq = hover_state((0.5, -0.3, 1.5))
    cost = QuadraticCost([10, 10, 10, 1, 1, 1, 1, 1, 1, 0.1, 0.1, 0.1], 0.1 * np.ones(4),
                         x_ref=x_eq, u_ref=np.full(4, quad.params.hover_thrust))
    planner = ILQG(quad.discretize(0.02), cost, 20, FAST)
    heavy = quad.with_params(mass=1.3)
    offsets, mpc = _final_offsets(heavy, planner, x_eq, x_eq, 10.0, slice(0, 3))
    assert offsets[False] > 0.1  # measured 0.234 m
    assert offsets[True] < 0.01  # measured 8e-6 m
    np.testing.assert_allclose(mpc.disturbance, -0.3 * 9.81 / 4, rtol=1e-3)


def test_offset_free_mpc_holds_the_pushed_cart_at_its_set_point():
    """The cart-pole with 20 % extra cart mass and a constant 1 N push (mass alone leaves
    no offset; see tests/octoolbox/test_lqr.py), iLQG on the nominal model regulating x = 1 m."""
    x_eq = np.array([1.0, 0.0, 0.0, 0.0])
    cost = QuadraticCost([1.0, 10.0, 0.1, 0.1], [0.01], x_ref=x_eq)
    planner = ILQG(CartPole().discretize(0.05), cost, 30,
                   ILQGConfig(max_iterations=3, compile="none"))  # one is poorly damped
    offsets, mpc = _final_offsets(pushed_cartpole(1.0), planner,
                                  np.array([0.7, 0.1, 0.0, 0.0]), x_eq, 10.0, [0])
    assert offsets[False] > 0.05, offsets  # measured 0.157 m
    assert offsets[True] < 1e-3, offsets  # measured 2e-6 m
    np.testing.assert_allclose(mpc.disturbance, [1.0], rtol=1e-3)  # the push, as an input


class RecordingBatchPlanner(BatchPlanner):
    """A batch planner whose plan for row ``b`` at call ``k`` is ``10 k + b`` everywhere;
    keeps every warm start and every reset's seeds."""

    def __init__(self, horizon=3, nu=1):
        self.horizon, self.nu = horizon, nu
        self.received, self.seeds = [], []

    def reset(self, seeds=None):
        self.seeds.append(seeds)

    def plan_batch(self, X, U_init=None, reference=None):
        self.received.append(np.array(U_init, float))
        k, B = len(self.received), np.shape(X)[0]
        return np.tile((10.0 * k + np.arange(B))[:, None, None], (1, self.horizon, self.nu))


def test_batch_mpc_warm_starts_each_row_with_its_own_plan_shifted():
    planner = RecordingBatchPlanner()
    mpc = BatchMPC(planner)
    X = np.zeros((2, 2))
    first = mpc(X, np.zeros(2))
    np.testing.assert_array_equal(first, [[10.0], [11.0]])
    np.testing.assert_array_equal(planner.received[0], np.zeros((2, 3, 1)))  # default inputs
    mpc(X, np.zeros(2))
    np.testing.assert_array_equal(planner.received[1][:, :, 0], [[10, 10, 10], [11, 11, 11]])
    mpc.reset([7, 8])
    assert planner.seeds[-1] == [7, 8] and mpc.U is None
    mpc(np.zeros((3, 2)), np.zeros(3))  # a new batch size starts from the default again
    np.testing.assert_array_equal(planner.received[2], np.zeros((3, 3, 1)))


def test_planner_loop_plans_each_row_as_the_planner_alone_does():
    cart = CartPole()
    cost = QuadraticCost([1.0, 10.0, 0.1, 0.1], [0.01])
    X = np.array([[0.3, 0.1, 0.0, 0.0], [-0.2, -0.15, 0.1, 0.0], [0.0, 0.2, 0.0, 0.3]])
    alone = ILQG(cart.discretize(0.05), cost, 10, FAST)
    expected = [alone.plan(x).inputs for x in X]
    loop = PlannerLoop(ILQG(cart.discretize(0.05), cost, 10, FAST))
    assert (loop.horizon, loop.nu, loop.dt) == (10, 1, 0.05)
    np.testing.assert_array_equal(loop.plan_batch(X), np.stack(expected))


def test_batch_mpc_of_a_planner_loop_simulates_as_one_mpc_per_trial():
    from octoolbox.simulation import simulate_batch

    cart = CartPole()
    cost = QuadraticCost([1.0, 10.0, 0.1, 0.1], [0.01])
    X0 = np.array([[0.3, 0.1, 0.0, 0.0], [-0.2, -0.15, 0.1, 0.0]])
    batch = simulate_batch(cart, BatchMPC(PlannerLoop(ILQG(cart.discretize(0.05), cost, 10,
                                                                FAST))), X0, 8, 0.05)
    for b, x0 in enumerate(X0):
        single = simulate(cart, MPC(ILQG(cart.discretize(0.05), cost, 10, FAST)), x0, 8, 0.05)
        np.testing.assert_allclose(batch.states[b], single.states, rtol=0, atol=1e-12)


def test_shells_refuse_what_is_not_a_planner_by_name():
    with pytest.raises(TypeError, match="planner must be a Planner.*got function"):
        MPC(lambda x, U, r=None: U)
    with pytest.raises(TypeError, match="build a planner on it"):
        MPC(CartPole())
    with pytest.raises(TypeError, match="BatchPlanner.*PlannerLoop.*got ILQG"):
        BatchMPC(ILQG(CartPole().discretize(0.05), QuadraticCost([1.0] * 4, [0.1]), 5, FAST))
