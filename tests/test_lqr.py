"""LQR: stabilizing poles and convergence of closed-loop simulations."""

from __future__ import annotations

import control
import numpy as np
import pytest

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
