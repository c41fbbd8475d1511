"""MPPI: LQR limit, batched experts, seeds, bounds, failure handling, numerics."""

from __future__ import annotations

import subprocess
import sys

import casadi as ca
import control
import numpy as np
import pytest
import torch

from octoolbox import Plant
from octoolbox.controllers import MPC, PlanStatus
from octoolbox.controllers.base import BatchController
from octoolbox.controllers.mppi import (
    MPPI,
    MPPIConfig,
    horizon_cost_function,
)
from octoolbox.controllers.path_integral import (
    mppi_iteration,
    mppi_update,
    path_cost_adjustment,
    rollout_path_costs,
    sample_noise,
)
from octoolbox.lowering import lower
from octoolbox.model.costs import Cost, QuadraticCost
from octoolbox.protocol.evaluation import evaluate_mppi, run_trials, score
from octoolbox.protocol.experts import mppi_expert
from octoolbox.protocol.perturbations import Perturbation
from octoolbox.protocol.tasks import make_task
from octoolbox.simulation import simulate

DT = 0.1
H = 10
Q = np.diag([1.0, 0.1])
R_COST = 0.5


def linear_model(bounds=None):
    """Double integrator (position, velocity), force input."""
    x = ca.SX.sym("x", 2)
    u = ca.SX.sym("u", 1)
    lo, hi = (None, None) if bounds is None else ([-bounds], [bounds])
    plant = Plant.from_expressions(x=x, u=u, xdot=ca.vertcat(x[1], u[0]), u_min=lo, u_max=hi)
    return plant.discretize(DT)


def lqr_problem(lambda_, sigma):
    """MPPI's target with noise Sigma = sigma^2 is LQR with R = R_COST + lambda / sigma^2."""
    model = linear_model()
    A, B = model.jacobians(np.zeros(2), np.zeros(1))
    R_total = np.array([[R_COST + lambda_ / sigma**2]])
    K, P, _ = control.dlqr(A, B, Q, R_total)
    cost = QuadraticCost(Q, [R_COST], Qf=P)
    return model, cost, K


@pytest.mark.parametrize("nu_scale", [1.0, 2.0])
def test_first_control_approaches_lqr_as_samples_grow(nu_scale):
    lambda_, sigma = 1.0, 1.0
    model, cost, K = lqr_problem(lambda_, sigma)
    x0 = np.array([1.0, 0.0])
    u_lqr = float(-(K @ x0)[0])
    errors = []
    for samples in (30, 300, 3000, 30000):
        config = MPPIConfig(
            samples=samples, temperature=lambda_, noise_std=sigma, nu_scale=nu_scale,
            dtype="float64",
        )
        mppi = MPPI(model, cost, H, config, batch=8, seed=0)
        U = mppi.plan_batch(np.tile(x0, (8, 1)))
        errors.append(float(np.sqrt(np.mean((U[:, 0, 0] - u_lqr) ** 2))))
    assert all(a > b for a, b in zip(errors, errors[1:], strict=False)), errors
    # the estimator's error falls like 1 / sqrt(K): 1000x the samples, ~30x smaller
    assert errors[-1] < errors[0] / 10 and errors[-1] < 0.05 * max(1.0, abs(u_lqr)), errors


def test_batched_experts_equal_single_controllers():
    task = make_task("cartpole")
    config = MPPIConfig(samples=200, noise_std=5.0, dtype="float64", iterations=2)
    seeds = [5, 7, 11]
    X = np.array([[0.0, np.pi, 0, 0], [1.0, 0.3, 0.1, 0], [-2.0, 2.0, 0, 0.5]])
    U0 = np.random.default_rng(0).normal(size=(3, 20, 1))
    batch = MPPI(task.model(), task.cost, 20, config, batch=3, seed=seeds).plan_batch(X, U0)
    for e, s in enumerate(seeds):
        single = MPPI(task.model(), task.cost, 20, config, seed=s).plan(X[e], U0[e])
        np.testing.assert_allclose(batch[e], single.inputs, rtol=0, atol=1e-9)


def test_same_seed_same_controls_and_backends_agree():
    task = make_task("cartpole")
    x = task.nominal_x0
    plans = []
    for rollout in ("numpy", "numpy", "torch"):
        config = MPPIConfig(samples=300, noise_std=5.0, dtype="float64", rollout=rollout)
        plans.append(MPPI(task.model(), task.cost, 20, config, seed=3).plan(x).inputs)
    np.testing.assert_array_equal(plans[0], plans[1])
    np.testing.assert_allclose(plans[0], plans[2], atol=1e-9)
    mppi = MPPI(task.model(), task.cost, 20, MPPIConfig(samples=300, noise_std=5.0), seed=3)
    first = mppi.plan(x).inputs
    assert not np.allclose(mppi.plan(x).inputs, first)  # the generator moved on
    mppi.reset(3)
    np.testing.assert_array_equal(mppi.plan(x).inputs, first)
    mppi.reset(4)
    assert not np.allclose(mppi.plan(x).inputs, first)


def test_bounds_respected():
    model = linear_model(bounds=0.5)
    cost = QuadraticCost(np.eye(2) * 10, [0.0])
    config = MPPIConfig(samples=500, noise_std=5.0, iterations=3)
    plan = MPPI(model, cost, H, config).plan(np.array([5.0, 0.0]), np.full((H, 1), 3.0))
    assert np.all(np.abs(plan.inputs) <= 0.5 + 1e-6)
    assert plan.inputs[0, 0] < -0.4  # pushes back as hard as allowed
    task = make_task("cartpole")
    big = MPPI(task.model(), task.cost, 20, MPPIConfig(samples=200, noise_std=100.0), batch=4)
    U = big.plan_batch(np.tile(task.nominal_x0, (4, 1)))
    assert np.all(np.abs(U) <= 20.0 + 1e-4)


def test_rollout_kernel_matches_generic_torch_rollout():
    task = make_task("cartpole")
    model = task.model()
    kernel = lower(horizon_cost_function(model, task.cost, 20), "torch")
    step, running = model.batch("torch"), lower(task.cost.running, "torch")
    terminal = lower(task.cost.terminal, "torch")
    p = torch.as_tensor(model.p)
    V = 5 * torch.randn(2, 16, 20, 1, generator=torch.Generator().manual_seed(0), dtype=float)
    x0 = torch.tensor([[0.0, np.pi, 0, 0], [1.0, 0.5, -0.2, 0.1]], dtype=float)
    S = rollout_path_costs(
        lambda x, u: step(x, u, p)[0],
        lambda x, u: running(x, u, None)[0],
        x0,
        V,
        lambda x: terminal(x, None)[0],
    )
    X0 = x0.repeat_interleave(16, 0)
    (S_kernel,) = kernel(X0, V.reshape(32, 20), None)
    torch.testing.assert_close(S.reshape(-1), S_kernel.reshape(-1), rtol=1e-10, atol=1e-8)


def test_all_infinite_costs_keep_the_plan_and_say_so():
    model = linear_model()
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u", 1)
    nan_cost = Cost.from_expressions(x=x, u=u, running=ca.log(-1 - x[0] ** 2), terminal=x[0])
    mppi = MPPI(model, nan_cost, H, MPPIConfig(samples=50))
    U0 = np.full((H, 1), 0.25)
    plan = mppi.plan(np.array([1.0, 0.0]), U0)
    assert plan.status is PlanStatus.ALL_SAMPLES_NON_FINITE and not plan.success
    np.testing.assert_allclose(plan.inputs, U0)
    assert mppi.failures == 1


def test_nan_states_raise():
    task = make_task("cartpole")
    mppi = MPPI(task.model(), task.cost, 20, MPPIConfig(samples=20), batch=2)
    X = np.tile(task.nominal_x0, (2, 1))
    X[1, 2] = np.nan
    with pytest.raises(ValueError, match="X must be finite"):
        mppi.plan_batch(X)
    with pytest.raises(ValueError, match="plan_batch"):
        mppi.plan(task.nominal_x0)
    single = MPPI(task.model(), task.cost, 20, MPPIConfig(samples=20))
    with pytest.raises(ValueError, match="x must be finite"):
        single.plan(np.array([0.0, np.nan, 0.0, 0.0]))


# Exploding dynamics: x_{j+1} = x_j exp(50 u_j) overflows float64 once u_j > 14.2.
EXPLODING_EPS = [[0.0, 0.0, 0.0], [0.1, -0.2, 0.05], [20.0, 0.0, 0.0], [-0.3, 0.2, 0.1],
                 [0.0, 0.0, 30.0], [0.5, 0.5, -0.5]]
EXPLODING_COSTS = {  # running l(x, u), terminal lf(x); what an exploded sample costs
    "inf": (lambda x, u: x**2 + u**2, lambda x: x**2),
    "nan": (lambda x, u: x**2 + u**2, lambda x: x**2 + np.sin(x)),  # sin(inf) = nan
    "-inf": (lambda x, u: -(x**2) - u**2, lambda x: -(x**2)),
}


@pytest.mark.parametrize("kind", list(EXPLODING_COSTS))
def test_exploding_samples_are_ignored_by_the_update(kind):
    """The update of one pass over six samples, two of which overflow, against the same
    update done by hand over the four finite ones."""
    running, terminal = EXPLODING_COSTS[kind]
    U = np.array([0.1, -0.1, 0.0])
    eps = np.array(EXPLODING_EPS)
    temperature = 0.5
    with np.errstate(over="ignore", invalid="ignore"):
        S = []
        for e in eps:
            x, total = 1.0, 0.0
            for u in U + e:
                total += running(x, u)
                x = x * np.exp(50 * u)
            S.append(total + terminal(x))
    S = np.array(S)
    finite = np.isfinite(S)
    assert finite.tolist() == [True, True, False, True, False, True]
    w = np.exp(-(S[finite] - S[finite].min()) / temperature)
    expected = U + (w / w.sum()) @ eps[finite]

    def cost(fn):
        return lambda *a: fn(*a).reshape(-1)

    t = torch.tensor
    got = mppi_iteration(
        lambda x, u: x * torch.exp(50 * u),
        cost(lambda x, u: running(x, u) if kind != "nan" else x**2 + u**2),
        t([1.0], dtype=torch.float64), t(U, dtype=torch.float64)[:, None],
        t(eps, dtype=torch.float64)[:, :, None], temperature=temperature,
        terminal_cost=cost(lambda x: terminal(x) if kind != "nan" else x**2 + torch.sin(x)),
    )
    assert torch.isfinite(got).all()
    np.testing.assert_allclose(got[:, 0].numpy(), expected, rtol=1e-12, atol=1e-15)


def test_mppi_plans_through_dynamics_that_blow_up_for_some_samples():
    """``x' = x^2 + u`` escapes to infinity in finite time unless pushed back; from x = 1
    with the zero warm start it overflows within the horizon, and so do many samples."""
    x, u = ca.SX.sym("x", 1), ca.SX.sym("u", 1)
    plant = Plant.from_expressions(x=x, u=u, xdot=x**2 + u, u_min=[-5.0], u_max=[5.0])
    model = plant.discretize(0.1)
    cost = QuadraticCost([1.0], [0.01])
    H = 40
    with np.errstate(over="ignore", invalid="ignore"):
        assert not np.isfinite(model.rollout([1.0], np.zeros((H, 1)))).all()
        draws = np.clip(np.random.default_rng(0).normal(0, 3, (200, H, 1)), -5, 5)
        exploded = [not np.isfinite(model.rollout([1.0], V)).all() for V in draws]
    assert 0.5 < np.mean(exploded) < 1  # most samples blow up, not all
    plans = []
    for rollout in ("auto", "numpy", "torch"):  # compiled C, numpy, torch rollouts
        mppi = MPPI(model, cost, H, MPPIConfig(samples=200, noise_std=3.0, iterations=3,
                                               dtype="float64", rollout=rollout), seed=0)
        plan = mppi.plan(np.array([1.0]))
        assert np.all(np.isfinite(plan.inputs)) and mppi.failures == 0
        X = model.rollout([1.0], plan.inputs)
        assert np.isfinite(cost.total(X, plan.inputs)) and abs(X[-1, 0]) < 1.0  # held back
        plans.append(plan.inputs)
    np.testing.assert_allclose(plans[1], plans[0], atol=1e-9)  # a one-state plant: same
    np.testing.assert_allclose(plans[2], plans[0], atol=1e-9)  # samples, same plan


def test_update_stable_with_huge_costs():
    gen = torch.Generator().manual_seed(1)
    U = torch.randn(3, 5, 2, generator=gen, dtype=torch.float64)
    eps = torch.randn(3, 100, 5, 2, generator=gen, dtype=torch.float64)
    S = 10 * torch.rand(3, 100, generator=gen, dtype=torch.float64)
    ref = mppi_update(U, eps, S, 0.7)
    torch.testing.assert_close(mppi_update(U, eps, S + 1e6, 0.7), ref, rtol=0, atol=1e-8)
    assert torch.isfinite(mppi_update(U, eps, S * 1e300, 0.7)).all()
    S_bad = S.clone()
    S_bad[0, :50] = float("inf")
    S_bad[1, 3] = float("nan")
    S_bad[2] = float("inf")
    out = mppi_update(U, eps, S_bad, 0.7)
    assert torch.isfinite(out).all()
    torch.testing.assert_close(out[2], U[2])
    f32 = mppi_update(U.float(), eps.float(), S.float() + 1e6, 0.7)
    assert torch.isfinite(f32).all()
    # all weight on the single best sample as lambda -> 0
    best = S.argmin(-1)
    sharp = mppi_update(U, eps, S, 1e-9)
    torch.testing.assert_close(sharp, U + eps[torch.arange(3), best])


def test_path_cost_adjustment_matches_formula():
    gen = torch.Generator().manual_seed(2)
    U = torch.randn(4, 2, generator=gen, dtype=torch.float64)
    eps = torch.randn(6, 4, 2, generator=gen, dtype=torch.float64)
    Sigma = torch.tensor([[2.0, 0.3], [0.3, 0.5]], dtype=torch.float64)
    Si = torch.linalg.inv(Sigma)
    lam, nu = 0.8, 3.0
    expected = torch.stack(
        [
            sum(
                lam * (U[j] @ Si @ eps[k, j] + 0.5 * (1 - 1 / nu) * eps[k, j] @ Si @ eps[k, j])
                for j in range(4)
            )
            for k in range(6)
        ]
    )
    torch.testing.assert_close(path_cost_adjustment(U, eps, lam, nu, Si), expected)


def test_noise_covariance_and_pure_iteration_is_differentiable():
    Sigma = np.array([[4.0, 1.0], [1.0, 1.0]])
    chol = torch.as_tensor(np.linalg.cholesky(Sigma))
    draws = sample_noise((20000, 3, 2), chol, generator=torch.Generator().manual_seed(0))
    np.testing.assert_allclose(np.cov(draws[:, 1].numpy().T), Sigma, rtol=0.05, atol=0.05)
    smooth = sample_noise(
        (20000, 3, 1), chol[:1, :1], smoothing=0.9, generator=torch.Generator().manual_seed(0)
    )
    assert float(smooth[:, 2].std()) == pytest.approx(2.0, rel=0.05)
    # PI-Net style: learned linear dynamics, gradient through the MPPI update
    A = torch.tensor([[1.0, 0.1], [0.0, 1.0]], dtype=torch.float64, requires_grad=True)
    B = torch.tensor([[0.0], [0.1]], dtype=torch.float64)
    eps = torch.randn(4, 64, 10, 1, generator=torch.Generator().manual_seed(3), dtype=A.dtype)
    U = torch.zeros(4, 10, 1, dtype=A.dtype, requires_grad=True)
    U_new = mppi_iteration(
        lambda x, u: x @ A.T + u @ B.T,
        lambda x, u: (x**2).sum(-1) + 0.1 * (u**2).sum(-1),
        torch.ones(4, 2, dtype=A.dtype),
        U,
        eps,
        temperature=1.0,
        sigma_inv=torch.eye(1, dtype=A.dtype),
        u_min=torch.tensor([-1.0], dtype=A.dtype),
        u_max=torch.tensor([1.0], dtype=A.dtype),
    )
    U_new.sum().backward()
    assert A.grad is not None and torch.isfinite(A.grad).all() and A.grad.abs().sum() > 0
    assert U.grad is not None and torch.isfinite(U.grad).all()
    assert U_new.abs().max() <= 1.0


@pytest.mark.parametrize(
    "changes, match",
    [
        ({"samples": 0}, "samples"),
        ({"temperature": -1.0}, "temperature"),
        ({"nu_scale": 0.5}, "nu_scale"),
        ({"noise_std": -1.0}, "noise_std"),
        ({"noise_std": [[1.0, 2.0], [0.0, 1.0]]}, "symmetric"),
        ({"smoothing": 1.0}, "smoothing"),
        ({"dtype": "float16"}, "dtype"),
        ({"rollout": "jax"}, "rollout"),
        ({"iterations": 0}, "iterations"),
        ({"zero_noise_samples": 5, "samples": 5}, "zero_noise_samples"),
    ],
)
def test_config_validation(changes, match):
    with pytest.raises(ValueError, match=match):
        MPPIConfig(**changes)


def test_paper_units_and_covariance():
    config = MPPIConfig(noise_std=[1.0, 2.0], dt=0.05)
    np.testing.assert_allclose(config.covariance(2), np.diag([1.0, 4.0]) / 0.05)
    with pytest.raises(ValueError, match="noise_std"):
        MPPIConfig(noise_std=[1.0, 2.0]).covariance(3)


class _NoForce(BatchController):
    """A batch controller that never pushes the cart."""
    def reset(self, seeds=None):
        pass

    def __call__(self, X, t):
        return np.zeros((len(X), 1))


def test_mpc_shell_and_batch_controller_run_the_swingup(recorded):
    task = make_task("cartpole")
    single = recorded(MPC(mppi_expert(task, samples=200)))
    traj = simulate(task.plant, single, task.nominal_x0, 10, task.dt)
    assert not traj.diverged and np.all(np.abs(np.array(single.outputs)) <= 20)
    result = evaluate_mppi(task, trials=3, seed=1, samples=100, params={"cart_mass": 1.2})
    batch = result["batch"]
    assert batch.states.shape == (3, task.steps + 1, 4)
    # the costs are the task's metric of the flown trajectories, on the heavier cart
    costs = [task.metric(states) for states in batch.states]
    np.testing.assert_allclose(result["costs"], costs, rtol=1e-12)
    heavy = task.plant.with_params(cart_mass=1.2).discretize(task.dt)
    np.testing.assert_allclose(heavy.step(batch.states[0, 0], batch.inputs[0, 0]),
                               batch.states[0, 1], rtol=1e-6, atol=1e-9)
    # K = 100 swings all three up (costs 6-11 with seed 1, threshold 100) ...
    assert result["success_rate"] == 1.0 and max(costs) <= task.failure_threshold
    assert result["cost_mean"] == pytest.approx(np.mean(costs))
    # ... while pushing nothing, from the same initial states, costs more in every trial
    # and fails the two that start hanging down
    heavier = Perturbation("cart_mass=1.2", params={"cart_mass": 1.2})
    null = score(task, run_trials(task, _NoForce(), heavier, 3, 1))
    assert np.all(np.array(null.costs) > np.array(costs)) and null.successes == 1


def test_importing_controllers_does_not_import_torch():
    code = "import sys, octoolbox, octoolbox.controllers; print('torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


@pytest.mark.slow
def test_swingup_expert_succeeds():
    result = evaluate_mppi(make_task("cartpole"), trials=32, seed=0)
    assert result["success_rate"] >= 0.97
    assert result["cost_mean"] <= 3.0


def test_control_cost_and_warm_start_are_centred_on_the_reference_input():
    # Old behaviour: the warm start was zero thrust and the noise's control cost
    # lambda Sigma^-1 pulled towards it; with lambda = 10 the quadcopter fell 6.6 m in 2 s.
    task = make_task("quad")
    config = MPPIConfig(samples=200, temperature=10.0, noise_std=1.0)
    mppi = MPPI(task.model(), task.cost, 20, config, seed=0)
    hover = task.plant.params.hover_thrust
    np.testing.assert_allclose(mppi.default_inputs(), np.full((20, 4), hover))
    traj = simulate(task.plant, MPC(mppi, reference=task.reference), task.nominal_x0, 100, task.dt)
    height_error = traj.states[:, 2] - task.reference(0.0, 100)[:, 2]
    assert not traj.diverged and np.max(np.abs(height_error)) < 1.0
    # a cost without a reference input (the cart-pole) keeps the zero warm start
    cart = make_task("cartpole")
    assert cart.cost.reference_input is None
    np.testing.assert_array_equal(MPPI(cart.model(), cart.cost, 20).default_inputs(), 0.0)


def test_centred_adjustment_equals_the_formula():
    g = torch.Generator().manual_seed(0)
    U, u_ref = torch.randn(3, 5, 2, generator=g), torch.randn(3, 5, 2, generator=g)
    eps = torch.randn(3, 7, 5, 2, generator=g)
    sigma_inv = torch.tensor([[2.0, 0.3], [0.3, 1.0]])
    got = path_cost_adjustment(U, eps, 0.7, 2.0, sigma_inv, u_ref)
    d = (U - u_ref).unsqueeze(1)  # (3, 1, 5, 2)
    expected = 0.7 * (
        ((d @ sigma_inv) * eps).sum((-1, -2)) + 0.25 * ((eps @ sigma_inv) * eps).sum((-1, -2))
    )
    torch.testing.assert_close(got, expected)


@pytest.mark.parametrize("nu_scale", [1.0, 2.5])
def test_one_update_equals_the_formula_in_numpy(nu_scale):
    """One MPPI pass recomputed in numpy from the same draws (expert 0's generator seeded
    3, ``N(0, nu Sigma)`` in the ``(H, nu, K)`` layout): ``V = clip(U + z)``, ``du = V - U``,
    ``S_k`` the path cost plus ``lambda sum_j [u_j du_j + (1 - 1/nu)/2 du_j^2] / sigma^2``
    and ``U + sum_k w_k du_k``; the bounds clamp some samples."""
    samples, sigma, lam, bound = 6, 0.8, 0.7, 1.0
    model = linear_model(bounds=bound)
    A, B = np.array([[1.0, DT], [0.0, 1.0]]), np.array([DT**2 / 2, DT])  # RK4 is exact here
    cost = QuadraticCost(Q, [R_COST])
    config = MPPIConfig(samples=samples, temperature=lam, noise_std=sigma, nu_scale=nu_scale,
                        dtype="float64", rollout="numpy")
    x0, U = np.array([1.0, -0.5]), np.array([[0.3], [-0.6], [0.9]])
    got = MPPI(model, cost, 3, config, seed=3).plan(x0, U).inputs
    z = torch.empty((3, 1, samples), dtype=torch.float64).normal_(
        0.0, np.sqrt(nu_scale) * sigma, generator=torch.Generator().manual_seed(3)).numpy()
    V = np.clip(U[:, :, None] + z, -bound, bound)[:, 0, :].T  # (K, H)
    assert np.any(np.abs(U[:, 0] + z[:, 0].T) > bound)  # clamping matters
    du = V - U[:, 0]
    S = np.zeros(samples)
    for k in range(samples):
        x = x0
        for j in range(3):
            S[k] += 0.5 * x @ Q @ x + 0.5 * R_COST * V[k, j] ** 2
            S[k] += lam * (U[j, 0] * du[k, j] + 0.5 * (1 - 1 / nu_scale) * du[k, j] ** 2) / sigma**2
            x = A @ x + B * V[k, j]
        S[k] += 0.5 * x @ Q @ x
    w = np.exp(-(S - S.min()) / lam)
    w /= w.sum()
    np.testing.assert_allclose(got[:, 0], U[:, 0] + w @ du, rtol=0, atol=1e-10)
