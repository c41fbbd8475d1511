"""LQR: stabilizing poles and convergence of closed-loop simulations."""

from __future__ import annotations

import casadi as ca
import control
import numpy as np
import pytest

from octoolbox import Plant
from octoolbox.controllers.lqr import LQR
from octoolbox.plants import CartPole, Quadcopter
from octoolbox.plants.quadcopter import hover_state
from octoolbox.simulation import simulate

QUAD_DT, CART_DT = 0.02, 0.05


def quad_lqr(dt=QUAD_DT):
    quad = Quadcopter()
    Q = np.array([10, 10, 10, 1, 1, 1, 1, 1, 1, 0.1, 0.1, 0.1])
    return LQR(quad, Q, 0.1 * np.ones(4), hover_state(), np.full(4, quad.params.hover_thrust), dt)


def cart_lqr(dt=CART_DT):
    return LQR(CartPole(), [1.0, 10.0, 0.1, 0.1], [0.01], np.zeros(4), [0.0], dt, angle_states=[1])


@pytest.mark.parametrize("build", [quad_lqr, cart_lqr])
def test_discrete_poles_inside_unit_circle(build):
    lqr = build()
    assert lqr.stable and np.all(np.abs(lqr.closed_loop_poles) < 1)
    A, B = lqr.system.A, lqr.system.B
    np.testing.assert_allclose(
        np.sort_complex(np.linalg.eigvals(A - B @ lqr.K)), np.sort_complex(lqr.closed_loop_poles)
    )


def test_continuous_design_matches_control_lqr():
    lqr = cart_lqr(dt=None)
    A, B = lqr.system.A, lqr.system.B
    K, _, _ = control.lqr(A, B, np.diag([1.0, 10.0, 0.1, 0.1]), np.array([[0.01]]))
    np.testing.assert_allclose(lqr.K, K)
    assert lqr.stable and np.all(lqr.closed_loop_poles.real < 0)


def test_quad_converges_from_perturbed_hover():
    lqr = quad_lqr()
    x0 = hover_state((0.3, -0.2, 1.4))
    x0[3:6] = [0.1, -0.1, 0.2]
    traj = simulate(lqr.plant, lqr, x0, int(10 / QUAD_DT), QUAD_DT)
    assert not traj.diverged
    np.testing.assert_allclose(traj.states[-1], hover_state(), atol=1e-3)
    assert np.all(traj.inputs >= 0) and np.all(traj.inputs <= lqr.plant.u_max)


def test_cartpole_converges_from_perturbed_upright():
    lqr = cart_lqr()
    x0 = np.array([0.5, 0.25, 0.0, -0.3])
    traj = simulate(lqr.plant, lqr, x0, int(10 / CART_DT), CART_DT)
    assert not traj.diverged
    np.testing.assert_allclose(traj.states[-1], np.zeros(4), atol=1e-3)
    # the angle error is wrapped: 2 pi away is the same upright equilibrium
    assert np.allclose(lqr(x0 + [0, 2 * np.pi, 0, 0]), lqr(x0))


def test_control_is_clipped_and_inputs_validated():
    lqr = cart_lqr()
    u = lqr(np.array([50.0, 0.0, 0.0, 0.0]))
    assert u.shape == (1,) and abs(u[0]) == 20.0
    with pytest.raises(ValueError, match=r"x must have shape \(4,\)"):
        lqr(np.zeros(3))
    with pytest.raises(ValueError, match=r"Q must be \(4, 4\)"):
        LQR(CartPole(), np.eye(3), [1.0], np.zeros(4), [0.0], 0.05)


# ------------------------------------------------------------- checked problems (issue 13)
def test_non_equilibrium_names_xdot_and_the_hover_thrust():
    plant = Quadcopter(mass=1.2)
    with pytest.raises(ValueError, match="is not an equilibrium") as info:
        LQR(plant, np.ones(12), np.ones(4), hover_state(), np.zeros(4), dt=QUAD_DT)
    message = str(info.value)
    assert "-9.81" in message and "vzdot" in message
    hover = 1.2 * 9.81 / 4  # m g / 4, by hand
    suggested = message.split("; u_eq = [")[1].split("]")[0]
    np.testing.assert_allclose(np.array(suggested.split(), float), hover, rtol=1e-6)
    # the suggested input is accepted
    assert LQR(plant, np.ones(12), np.ones(4), hover_state(), np.full(4, hover), dt=QUAD_DT).stable


def test_unstabilizable_pair_is_refused_by_pbh_test():
    x = ca.SX.sym("x", 2)
    u = ca.SX.sym("u", 1)
    # x0' = x0 is unstable and no input reaches it; x1' = u is controllable
    plant = Plant.from_expressions(x=x, u=u, xdot=ca.vertcat(x[0], u[0]),
                                   state_names=("drift", "speed"))
    for dt in (None, 0.1):
        with pytest.raises(ValueError, match="not stabilizable.*'drift'"):
            LQR(plant, np.ones(2), np.ones(1), np.zeros(2), np.zeros(1), dt=dt)
    stable = Plant.from_expressions(x=x, u=u, xdot=ca.vertcat(-x[0], u[0]))  # stabilizable
    assert LQR(stable, np.ones(2), np.ones(1), np.zeros(2), np.zeros(1), dt=0.1).stable


@pytest.mark.parametrize(
    "Q, R, words",
    [
        (np.ones(12), np.zeros(4), "R must be positive definite; its smallest eigenvalue is 0"),
        (np.ones(12), [1, 1, 1, -1], "R must be positive definite; its smallest eigenvalue is -1"),
        (-np.ones(12), np.ones(4), "Q must be positive semidefinite; its smallest eigenvalue"),
        (np.ones(12), [[1, 2, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]],
         "R must be symmetric"),
    ],
)
def test_weights_are_checked(Q, R, words):
    plant = Quadcopter()
    u = np.full(4, plant.params.hover_thrust)
    with pytest.raises(ValueError, match=words):
        LQR(plant, Q, R, hover_state(), u, dt=QUAD_DT)
