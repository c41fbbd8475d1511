"""Costs: exact CasADi derivatives against finite differences and hand-written formulas."""

import casadi as ca
import numpy as np
import pytest

from octoolbox.model.costs import Cost, QuadraticCost
from octoolbox.protocol.tasks import make_task

RNG = np.random.default_rng(7)


def _fd_grad(f, z, eps=1e-6):
    return np.array([(f(z + eps * e) - f(z - eps * e)) / (2 * eps) for e in np.eye(z.size)])


@pytest.mark.parametrize("task_name", [("quad", "circle"), ("cartpole", "swingup")])
def test_running_cost_gradients_and_hessians_match_finite_differences(task_name):
    task = make_task(*task_name)
    cost = task.cost
    x = RNG.normal(size=cost.nx) * 0.5
    u = RNG.uniform(0, 4, size=cost.nu)
    r = task.reference(1.3, 0)[0]
    d = cost.running_derivatives()
    l, lx, lu, lxx, lux, luu = (np.asarray(v) for v in d(x, u, r))

    def running(xx, uu):
        return float(cost.running(xx, uu, r))

    np.testing.assert_allclose(lx.ravel(), _fd_grad(lambda z: running(z, u), x), atol=1e-6)
    np.testing.assert_allclose(lu.ravel(), _fd_grad(lambda z: running(x, z), u), atol=1e-6)
    grad_x = lambda xx, uu: np.asarray(d(xx, uu, r)[1]).ravel()  # noqa: E731
    grad_u = lambda xx, uu: np.asarray(d(xx, uu, r)[2]).ravel()  # noqa: E731
    np.testing.assert_allclose(lxx, _fd_grad(lambda z: grad_x(z, u), x).T, atol=1e-5)
    np.testing.assert_allclose(luu, _fd_grad(lambda z: grad_u(x, z), u).T, atol=1e-5)
    np.testing.assert_allclose(lux, _fd_grad(lambda z: grad_u(z, u), x).T, atol=1e-5)



def _nonquadratic_cost():
    """A cost whose terminal Hessian is not constant (the tasks' may be quadratic)."""
    x, u = ca.SX.sym("x", 3), ca.SX.sym("u", 1)
    return Cost.from_expressions(
        x=x, u=u, running=ca.sin(x[0]) * u[0] ** 2 + x[1] * x[2],
        terminal=ca.exp(0.3 * x[0]) * x[1] ** 2 + ca.cos(x[2]) * x[0] ** 3,
    )


@pytest.mark.parametrize("case", ["quad", "cartpole", "nonquadratic"])
def test_terminal_cost_gradient_and_hessian_match_finite_differences(case):
    if case == "nonquadratic":
        cost = _nonquadratic_cost()
        r = cost.default_reference
    else:
        task = make_task(case)
        cost, r = task.cost, task.reference(1.3, 0)[0]
    x = RNG.normal(size=cost.nx) * 0.5
    d = cost.terminal_derivatives()
    lf, lfx, lfxx = (np.asarray(v) for v in d(x, r))

    def terminal(z):
        return float(cost.terminal(z, r))

    def gradient(z):
        return np.asarray(d(z, r)[1]).ravel()

    assert lf.item() == pytest.approx(terminal(x), rel=1e-12)
    np.testing.assert_allclose(lfx.ravel(), _fd_grad(terminal, x), rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(lfxx, _fd_grad(gradient, x).T, rtol=1e-6, atol=1e-5)
    # the Hessian of a scalar is symmetric, and the non-quadratic one is not constant
    np.testing.assert_allclose(lfxx, lfxx.T, atol=1e-12)

def test_quadratic_cost_total_equals_formula_with_time_varying_reference():
    Q, R, Qf = np.diag([1.0, 2.0]), np.array([[0.5]]), np.diag([3.0, 4.0])
    cost = QuadraticCost(Q, R, Qf)
    H = 5
    X = RNG.normal(size=(H + 1, 2))
    U = RNG.normal(size=(H, 1))
    ref = RNG.normal(size=(H + 1, 3))
    expected = sum(
        0.5 * (X[k] - ref[k, :2]) @ Q @ (X[k] - ref[k, :2])
        + 0.5 * (U[k] - ref[k, 2:]) @ R @ (U[k] - ref[k, 2:]) for k in range(H)
    ) + 0.5 * (X[H] - ref[H, :2]) @ Qf @ (X[H] - ref[H, :2])
    assert cost.total(X, U, ref) == pytest.approx(expected, rel=1e-12)


def test_horizon_derivatives_equal_per_step_calls():
    task = make_task("quad", "fig8")
    cost = task.cost
    H = 7
    X = RNG.normal(size=(H + 1, 12)) * 0.3
    U = RNG.uniform(0, 4, size=(H, 4))
    ref = task.reference(2.0, H)
    out = cost.horizon_derivatives(X, U, ref)
    d = cost.running_derivatives()
    for k in range(H):
        l, lx, lu, lxx, lux, luu = (np.asarray(v) for v in d(X[k], U[k], ref[k]))
        assert out["l"][k] == pytest.approx(l.item())
        np.testing.assert_allclose(out["lx"][k], lx.ravel(), atol=1e-12)
        np.testing.assert_allclose(out["lu"][k], lu.ravel(), atol=1e-12)
        np.testing.assert_allclose(out["lxx"][k], lxx, atol=1e-12)
        np.testing.assert_allclose(out["lux"][k], lux, atol=1e-12)
        np.testing.assert_allclose(out["luu"][k], luu, atol=1e-12)
    assert out["lfx"].shape == (12,) and out["lfxx"].shape == (12, 12)


def test_cost_bad_input():
    with pytest.raises(ValueError, match="Q must be square"):
        QuadraticCost(np.ones((2, 3)), [1.0])
    with pytest.raises(ValueError, match="x_ref"):
        QuadraticCost([1.0, 1.0], [1.0], x_ref=[1.0])
    with pytest.raises(ValueError, match="reference"):
        QuadraticCost([1.0], [1.0]).total(np.zeros((3, 1)), np.zeros((2, 1)), np.zeros((2, 2)))


def test_quadratic_cost_weights_are_checked():
    with pytest.raises(ValueError, match="R must be positive semidefinite; its smallest "
                                         "eigenvalue is -2"):
        QuadraticCost([1.0, 1.0], [-2.0])
    with pytest.raises(ValueError, match="Qf must be positive semidefinite; its smallest "
                                         "eigenvalue is -1"):
        QuadraticCost([1.0, 1.0], [1.0], Qf=[1.0, -1.0])
    with pytest.raises(ValueError, match="Q must be symmetric"):
        QuadraticCost([[1.0, 1.0], [0.0, 1.0]], [1.0])
    QuadraticCost([1.0, 0.0], [0.0])  # semidefinite weights are allowed (MPPI, iLQG)
