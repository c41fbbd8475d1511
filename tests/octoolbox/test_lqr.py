"""LQR: stabilizing poles and convergence of closed-loop simulations."""

from __future__ import annotations

import casadi as ca
import control
import numpy as np
import pytest
import scipy.linalg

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


def _fd_jacobians(fun, x, u, eps=1e-6):
    """Central differences of ``fun(x, u)`` in ``x`` and in ``u``."""
    def jac(g, z):
        return np.stack([(g(z + eps * e) - g(z - eps * e)) / (2 * eps) for e in np.eye(z.size)],
                        axis=1)
    return jac(lambda z: fun(z, u), x), jac(lambda z: fun(x, z), u)


@pytest.mark.parametrize("build", [quad_lqr, cart_lqr])
def test_discrete_gain_solves_the_riccati_equation_of_the_sampled_plant(build):
    """K from scipy's DARE on finite differences of the RK4 step, computed here."""
    lqr = build()
    dt = lqr.dt
    model = lqr.plant.discretize(dt)
    A, B = _fd_jacobians(model.step, lqr.x_eq, lqr.u_eq)
    Q, R = _weights(lqr)
    P = scipy.linalg.solve_discrete_are(A, B, Q, R)
    K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
    np.testing.assert_allclose(lqr.K, K, rtol=1e-5, atol=1e-6 * np.abs(K).max())
    poles = np.linalg.eigvals(A - B @ K)
    assert np.abs(poles).max() < 1  # the closed loop is stable
    np.testing.assert_allclose(np.sort(np.abs(lqr.closed_loop_poles)), np.sort(np.abs(poles)),
                               atol=1e-6)
    assert lqr.stable


def test_continuous_gain_of_a_double_integrator_is_the_closed_form():
    """``x'' = u`` with ``Q = diag(q1, q2)``, ``R = r``: the Riccati equation solved by hand
    gives ``K = [sqrt(q1 / r), sqrt(q2 / r + 2 sqrt(q1 / r))]``."""
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u", 1)
    plant = Plant.from_expressions(x=x, u=u, xdot=ca.vertcat(x[1], u[0]))
    q1, q2, r = 4.0, 0.5, 0.25
    lqr = LQR(plant, [q1, q2], [r], np.zeros(2), np.zeros(1), dt=None)
    K = np.array([[np.sqrt(q1 / r), np.sqrt(q2 / r + 2 * np.sqrt(q1 / r))]])
    np.testing.assert_allclose(lqr.K, K, rtol=1e-10)
    p2, p3 = np.sqrt(q1 * r), np.sqrt(r * (q2 + 2 * np.sqrt(q1 * r)))
    np.testing.assert_allclose(lqr.P, [[p2 * p3 / r, p2], [p2, p3]], rtol=1e-10)
    # closed loop s^2 + K2 s + K1: both roots in the left half-plane
    np.testing.assert_allclose(np.sort_complex(lqr.closed_loop_poles),
                               np.sort_complex(np.roots([1.0, K[0, 1], K[0, 0]])), rtol=1e-10)
    assert np.all(lqr.closed_loop_poles.real < 0)


def test_continuous_cartpole_gain_solves_the_riccati_equation():
    """K from scipy's CARE on finite differences of the upright cart-pole's dynamics."""
    lqr = cart_lqr(dt=None)
    A, B = _fd_jacobians(lqr.plant.dynamics, lqr.x_eq, lqr.u_eq)
    Q, R = _weights(lqr)
    P = scipy.linalg.solve_continuous_are(A, B, Q, R)
    K = np.linalg.solve(R, B.T @ P)
    np.testing.assert_allclose(lqr.K, K, rtol=1e-5)
    assert np.linalg.eigvals(A).real.max() > 0  # upright is unstable open loop ...
    assert np.linalg.eigvals(A - B @ K).real.max() < 0  # ... and stable closed loop
    assert lqr.stable


def _weights(lqr):
    """The diagonal weights that quad_lqr / cart_lqr pass, as matrices."""
    if lqr.plant.nx == 12:
        return np.diag([10, 10, 10, 1, 1, 1, 1, 1, 1, 0.1, 0.1, 0.1]), 0.1 * np.eye(4)
    return np.diag([1.0, 10.0, 0.1, 0.1]), np.array([[0.01]])


def test_quad_converges_from_perturbed_hover(recorded):
    lqr = quad_lqr()
    x0 = hover_state((0.3, -0.2, 1.4))
    x0[3:6] = [0.1, -0.1, 0.2]
    controller = recorded(lqr)
    traj = simulate(lqr.plant, controller, x0, int(10 / QUAD_DT), QUAD_DT)
    assert not traj.diverged
    np.testing.assert_allclose(traj.states[-1], hover_state(), atol=1e-3)
    outputs = np.array(controller.outputs)  # LQR's own, before simulate's clamp
    assert np.all(outputs >= 0) and np.all(outputs <= lqr.plant.u_max)
    # the bound is active: the linear law u_eq - K (x - x_eq) asks rotors for negative thrust
    linear = lqr.u_eq - (traj.states[:-1] - lqr.x_eq) @ lqr.K.T
    assert (linear < 0).any()
    np.testing.assert_allclose(outputs, np.clip(linear, 0, lqr.plant.u_max), atol=1e-12)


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


def test_equilibrium_hint_is_the_plants_own():
    """The hint is derived from the plant: the cart-pole has no input that holds a tilted
    pole at rest (``thetadd = (g sin - cos xdd) / l`` needs ``xdd != 0``), and a 3 kg
    quadrotor's hover thrust ``3 g / 4 = 7.36 N`` is beyond the 4.905 N rotor limit."""
    tilted = np.array([0.0, 0.3, 0.0, 0.0])
    with pytest.raises(ValueError, match="u_eq=.*x_eq.*no input holds x_eq still") as info:
        LQR(CartPole(), np.ones(4), [1.0], tilted, [0.0], dt=CART_DT)
    assert "quadrotor" not in str(info.value) and "thetadot" in str(info.value)
    with pytest.raises(ValueError, match="outside the bounds") as info:
        LQR(Quadcopter(mass=3.0), np.ones(12), np.ones(4), hover_state(), np.zeros(4), QUAD_DT)
    held = str(info.value).split("still, u = [")[1].split("]")[0]
    np.testing.assert_allclose(np.array(held.split(), float), 3.0 * 9.81 / 4, rtol=1e-6)


# ------------------------------------------------------------------------ integral action
SET_POINT = (0.5, -0.3, 1.5)
QUAD_Q = [10, 10, 10, 1, 1, 1, 1, 1, 1, 0.1, 0.1, 0.1]
POSITION = np.eye(3, 12)  # C of the integrated position error


def quad_at(x_eq, integral_action=None, integral_weight=1.0):
    """LQR of the nominal (1 kg) quadrotor hovering at ``x_eq``, optionally with integrators."""
    quad = Quadcopter()
    Q = QUAD_Q if integral_action is None else [*QUAD_Q, *[integral_weight] * 3]
    return LQR(quad, Q, 0.1 * np.ones(4), x_eq, np.full(4, quad.params.hover_thrust), QUAD_DT,
               integral_action=integral_action)


def pushed_cartpole(push, cart_mass=1.2):
    """The cart-pole with ``cart_mass`` and a constant force ``push`` [N] on the cart."""
    from octoolbox.plants.cartpole import CartPoleParams, cartpole_dynamics

    x, u, p = ca.SX.sym("x", 4), ca.SX.sym("u", 1), ca.SX.sym("p", 5)
    return Plant.from_expressions(x=x, u=u, p=p, xdot=cartpole_dynamics(x, u + push, p),
                                  params=CartPoleParams(cart_mass=cart_mass), u_min=[-20.0],
                                  u_max=[20.0], periodic_states=(1,))


def test_integral_gain_is_dlqr_of_the_augmented_system():
    """python-control's integral_action: ``z_{k+1} = z_k + C x_k``; the augmented pair is
    built here from finite differences of the RK4 step."""
    x_eq = hover_state(SET_POINT)
    lqr = quad_at(x_eq, POSITION, integral_weight=0.5)
    A, B = _fd_jacobians(lqr.plant.discretize(QUAD_DT).step, lqr.x_eq, lqr.u_eq)
    A_aug = np.zeros((15, 15))
    A_aug[:12, :12], A_aug[12:, :12], A_aug[12:, 12:] = A, POSITION, np.eye(3)
    B_aug = np.vstack([B, np.zeros((3, 4))])
    Q, R = np.diag([*QUAD_Q, 0.5, 0.5, 0.5]), 0.1 * np.eye(4)
    K, P, poles = control.dlqr(A_aug, B_aug, Q, R)
    np.testing.assert_allclose(lqr.K, K, rtol=1e-5, atol=1e-6 * np.abs(K).max())
    np.testing.assert_allclose(lqr.P, P, rtol=1e-5, atol=1e-6 * np.abs(P).max())
    assert lqr.K.shape == (4, 15) and lqr.stable and np.abs(poles).max() < 1
    # and python-control's own augmentation agrees
    K_pc, _, _ = control.dlqr(A, B, Q, R, integral_action=POSITION)
    np.testing.assert_allclose(lqr.K, K_pc, rtol=1e-5, atol=1e-6 * np.abs(K).max())


def test_integrator_state_is_the_sum_of_errors_and_reset_clears_it():
    x_eq = hover_state(SET_POINT)
    lqr = quad_at(x_eq, POSITION)
    x = x_eq + np.r_[0.1, -0.2, 0.05, np.zeros(9)]
    first = lqr(x)
    lqr(x)
    np.testing.assert_allclose(lqr.integral, [0.2, -0.4, 0.1], atol=1e-15)
    # u = u_eq - K_x e - K_z z: the second call used z = [0.1, -0.2, 0.05]
    u = lqr.u_eq - lqr.K[:, :12] @ (x - x_eq) - lqr.K[:, 12:] @ np.array([0.2, -0.4, 0.1])
    np.testing.assert_allclose(lqr(x), np.clip(u, 0, lqr.plant.u_max), atol=1e-12)
    lqr.reset()
    np.testing.assert_array_equal(lqr.integral, np.zeros(3))
    np.testing.assert_array_equal(lqr(x), first)


def test_integral_action_is_checked():
    quad = Quadcopter()
    u = np.full(4, quad.params.hover_thrust)
    with pytest.raises(ValueError, match="integral_action needs a sampled design: give dt"):
        LQR(quad, np.ones(15), np.ones(4), hover_state(), u, dt=None, integral_action=POSITION)
    with pytest.raises(ValueError, match=r"integral_action must be a finite \(ni, 12\) array"):
        LQR(quad, np.ones(15), np.ones(4), hover_state(), u, QUAD_DT, integral_action=np.eye(3))
    with pytest.raises(ValueError, match=r"integral_action must be a numeric \(ni, 12\) array"):
        LQR(quad, np.ones(15), np.ones(4), hover_state(), u, QUAD_DT, integral_action="x")
    with pytest.raises(ValueError, match=r"Q must be \(15, 15\) \(nx \+ rows of integral_action"):
        LQR(quad, np.ones(12), np.ones(4), hover_state(), u, QUAD_DT, integral_action=POSITION)


def test_integral_action_holds_the_heavier_quadrotor_at_its_set_point():
    """30 % heavier than the design: the plain LQR sags (its steady state needs a thrust
    error, so a height error); with integrated position errors it holds the set point."""
    x_eq = hover_state(SET_POINT)
    heavy = Quadcopter().with_params(mass=1.3)
    offsets = {}
    for name, C in (("plain", None), ("integral", POSITION)):
        traj = simulate(heavy, quad_at(x_eq, C), x_eq, int(10 / QUAD_DT), QUAD_DT)
        offsets[name] = np.linalg.norm(traj.states[-1, :3] - x_eq[:3])
    assert offsets["plain"] > 0.1  # measured 0.161 m
    assert offsets["integral"] < 0.01  # measured < 1e-12 m


def test_integral_action_holds_the_pushed_cart_at_its_set_point():
    """20 % extra cart mass alone leaves no offset (upright at rest needs no force for any
    mass), so the cart is also pushed by a constant 1 N: the plain LQR then settles off its
    set point x = 1 m, the one integrating the cart position does not."""
    x_eq = np.array([1.0, 0.0, 0.0, 0.0])
    x0 = np.array([0.7, 0.1, 0.0, 0.0])
    steps = int(10 / CART_DT)

    def final_offset(plant, integral_action):
        Q = [1.0, 10.0, 0.1, 0.1] + ([] if integral_action is None else [1.0])
        lqr = LQR(CartPole(), Q, [0.01], x_eq, [0.0], CART_DT, angle_states=[1],
                  integral_action=integral_action)
        return abs(simulate(plant, lqr, x0, steps, CART_DT).states[-1, 0] - x_eq[0])

    assert final_offset(pushed_cartpole(0.0), None) < 1e-5  # mass alone: no offset
    plain = final_offset(pushed_cartpole(1.0), None)
    integral = final_offset(pushed_cartpole(1.0), [[1.0, 0.0, 0.0, 0.0]])
    assert plain > 0.05 and integral < 1e-3, (plain, integral)
