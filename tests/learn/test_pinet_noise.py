"""PI-Net's planner noise is physical (input units), and the reach diagnostic measures truly.

Independent truths: exponential tilting of a Gaussian (a linear path cost ``S = g . eps``
shifts the softmin-weighted mean of ``eps ~ N(0, s^2)`` to ``-s^2 g / lambda``), uniform
weights (effective sample size ``K``, mean of ``K`` draws with std ``s / sqrt(K)``), and the
exact conversion of first-format checkpoints.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from octoolbox_learn.datasets import Dataset
from octoolbox_learn.experiments.reach import reach
from octoolbox_learn.policies import (
    PlannerConfig,
    PolicyConfig,
    PolicySpec,
    build_policy,
    load_policy,
)
from octoolbox_learn.policies.pinet import PINet

SPEC = PolicySpec(nx=3, nu=2, horizon=5, u_min=(0.0, 0.0), u_max=(4.0, 4.0))
U_SCALE = torch.tensor([0.1, 0.2])  # fitted control scales [input units]
U_MEAN = torch.tensor([2.0, 2.0])


def _pinet(noise_std: float | None, *, linear_cost=None, samples=8, temperature=1.0) -> PINet:
    """A PI-Net whose normalizer is set by hand; with ``linear_cost = g (nu,)`` its learned cost
    is ``sum_j g . v_j`` in normalized controls (one tanh unit in its linear range)."""
    config = PolicyConfig("pinet", hidden=8, planner=PlannerConfig(
        samples=samples, temperature=temperature, noise_std=noise_std))
    policy = build_policy(SPEC, config, seed=0)
    nz = policy.normalizer
    nz.u_scale.copy_(U_SCALE)
    nz.u_mean.copy_(U_MEAN)
    nz.fitted.fill_(True)
    if linear_cost is not None:
        delta = 1e-3
        with torch.no_grad():
            for p in (policy.cost_W, policy.cost_U, policy.cost_b, policy.cost_w, policy.cost_c):
                p.zero_()
            policy.cost_U[:, 0] = delta * torch.as_tensor(linear_cost)
            policy.cost_w[0] = 1.0 / delta
    return policy


def test_linear_cost_moves_the_sequence_by_the_tilted_gaussian_mean_in_input_units():
    """One MPPI update on S = g . v moves every control by -sigma_n^2 g / lambda (normalized),
    i.e. by -sigma^2 g / (lambda u_scale) [input units], with sigma = noise_std in input units."""
    g = torch.tensor([0.2, 0.4])
    sigma, lam = 0.25, 1.0
    policy = _pinet(sigma, linear_cost=g, samples=100_000, temperature=lam).double()
    x = torch.zeros(1, SPEC.nx, dtype=torch.float64)
    U = torch.full((1, SPEC.horizon, SPEC.nu), 2.5, dtype=torch.float64)
    gen = torch.Generator().manual_seed(0)
    with torch.no_grad():
        move = (policy(x, U, generator=gen) - U)[0]  # (H, nu) [input units]
    expected = -(sigma**2) * g.double() / (lam * U_SCALE.double())  # [-0.125, -0.125] N
    assert torch.allclose(move.mean(0), expected, atol=0.01), (move.mean(0), expected)
    # the former convention (noise in control scales) would have moved by s^2 g u_scale
    old = -(sigma**2) * g.double() * U_SCALE.double() / lam
    assert (move.mean(0) - old).abs().min() > 0.05


def test_noise_is_drawn_in_input_units_and_default_is_five_percent_of_the_range():
    for noise, expected in ((0.3, [0.3, 0.3]), (None, [0.2, 0.2])):
        policy = _pinet(noise)
        assert torch.allclose(policy.noise_std(), torch.tensor(expected))
        assert torch.allclose(policy.noise_scale() * U_SCALE, torch.tensor(expected))
    unbounded = PolicySpec(nx=3, nu=1, horizon=5, u_min=(-np.inf,), u_max=(np.inf,))
    with pytest.raises(ValueError, match="not finite.*set policy.planner.noise_std"):
        build_policy(unbounded, PolicyConfig("pinet", hidden=8))
    with pytest.raises(ValueError, match="noise_std must be a finite number > 0"):
        PolicyConfig("pinet", planner=PlannerConfig(noise_std=0.0))


def test_first_format_checkpoint_noise_in_scales_is_converted_exactly(tmp_path):
    """A checkpoint without "format" held noise_std in control scales: 0.5 scales of a one-input
    plant whose scale is 2.47 N is 1.235 N, and the planner draws the same normalized noise."""
    spec = PolicySpec(nx=4, nu=1, horizon=5, u_min=(-20.0,), u_max=(20.0,))
    config = PolicyConfig("pinet", planner=PlannerConfig(samples=4, noise_std=1.0))
    policy = build_policy(spec, config, seed=0)
    policy.normalizer.u_scale.fill_(2.47)
    ckpt = policy.checkpoint()
    del ckpt["format"]
    ckpt["config"] = {**ckpt["config"], "noise_std": 0.5}
    torch.save(ckpt, tmp_path / "old.pt")
    old = load_policy(tmp_path / "old.pt")
    assert old.config.planner.noise_std == pytest.approx(0.5 * 2.47, rel=1e-7)
    assert old.noise_scale().item() == 0.5  # exactly the normalized noise it was trained with
    assert load_policy(policy.checkpoint()).config.planner.noise_std == 1.0  # current format


def _records(n: int, shift: float) -> Dataset:
    """``n`` one-step episodes: random states, learner input U, expert plan U + shift."""
    rng = np.random.default_rng(1)
    U = rng.uniform(1.0, 3.0, size=(n, 1, SPEC.horizon, SPEC.nu)).astype(np.float32)
    X = rng.normal(size=(n, 1, SPEC.nx)).astype(np.float32)
    return Dataset(X, U + shift, U, np.ones((n, 1), bool), np.zeros(n, np.int32))


def test_reach_with_uniform_weights_has_ess_k_and_moves_by_the_mean_of_k_draws():
    """A constant learned cost weights every sample 1/K: ESS = K, the move is the mean of K
    Gaussian draws of std sigma (RMS sigma / sqrt(K)); expert = input + 0.3 gives the gap."""
    policy = _pinet(0.4, linear_cost=torch.zeros(2), samples=16)
    r = reach(policy, _records(400, 0.3), seed=0)
    assert r.records == 400 and r.samples == 16
    assert r.ess == pytest.approx(16.0, rel=1e-5)
    assert r.move == pytest.approx(0.4 / np.sqrt(16), rel=0.05)
    assert r.gap == pytest.approx(0.3, rel=1e-5) and r.first_gap == pytest.approx(0.3, rel=1e-5)
    assert r.first_move == pytest.approx(0.4 / np.sqrt(16), rel=0.1)
    expected_do_nothing = float(((0.3 / U_SCALE) ** 2).mean())
    assert r.do_nothing == pytest.approx(expected_do_nothing, rel=1e-5)
    # the policy's loss: E[((shift - move) / s)^2] = (shift / s)^2 + (sigma^2 / K) / s^2
    expected_loss = float((((0.3**2) + 0.4**2 / 16) / U_SCALE**2).mean())
    assert r.loss == pytest.approx(expected_loss, rel=0.05)


def test_reach_refuses_reactive_policies_and_empty_data():
    fnn = build_policy(SPEC, PolicyConfig("fnn"))
    with pytest.raises(ValueError, match="sequence policies"):
        reach(fnn, _records(2, 0.0))
    empty = dataclasses.replace(_records(2, 0.0), valid=np.zeros((2, 1), bool))
    with pytest.raises(ValueError, match="no valid record"):
        reach(_pinet(0.1), empty)


def _plan_rows(policy: PINet, rows: int, seed: int = 0) -> torch.Tensor:
    """``rows`` independent planner calls from the same state and sequence: moves ``(rows, H,
    nu)`` [input units]."""
    x = torch.zeros(rows, SPEC.nx, dtype=torch.float64)
    U = torch.full((rows, SPEC.horizon, SPEC.nu), 2.5, dtype=torch.float64)
    with torch.no_grad():
        return policy(x, U, generator=torch.Generator().manual_seed(seed)) - U


def _antithetic(policy: PINet) -> PINet:
    policy.config = dataclasses.replace(
        policy.config, planner=dataclasses.replace(policy.config.planner, antithetic=True))
    return policy


def test_antithetic_pairs_cancel_on_a_flat_cost_where_plain_sampling_random_walks():
    """Uniform weights: plain sampling moves by the mean of K draws (RMS sigma / sqrt(K)),
    antithetic pairs (eps, -eps) by exactly 0."""
    plain = _pinet(0.4, linear_cost=torch.zeros(2), samples=16).double()
    rms = _plan_rows(plain, 4000).square().mean().sqrt().item()
    assert rms == pytest.approx(0.4 / 4, rel=0.05)
    anti = _antithetic(_pinet(0.4, linear_cost=torch.zeros(2), samples=16).double())
    assert _plan_rows(anti, 64).abs().max().item() < 1e-12


def test_antithetic_pairs_estimate_the_tilted_mean_with_less_error():
    """Linear cost S = g . v with a mild tilt (self-normalized weights at K = 16 are biased
    by a few % there): both estimators centre on the exact tilt -sigma^2 g / (lambda s)
    [input units]; the antithetic one's RMS error around it is smaller at the same K."""
    g, sigma, K = torch.tensor([0.05, 0.1]), 0.25, 16
    exact = -(sigma**2) * g.double() / U_SCALE.double()
    errors = {}
    for name, make in (("plain", lambda p: p), ("antithetic", _antithetic)):
        policy = make(_pinet(sigma, linear_cost=g, samples=K).double())
        move = _plan_rows(policy, 20_000, seed=3)
        assert torch.allclose(move.mean((0, 1)), exact, atol=0.004), (name, move.mean((0, 1)))
        errors[name] = (move - exact).square().mean().sqrt().item()
    assert errors["antithetic"] < 0.7 * errors["plain"], errors


def test_antithetic_needs_even_samples_and_old_checkpoints_load_without_it():
    with pytest.raises(ValueError, match="even number of samples"):
        PolicyConfig("pinet", planner=PlannerConfig(samples=7, antithetic=True))
    policy = _antithetic(_pinet(0.3, samples=8))
    with pytest.raises(ValueError, match="even number of samples; got 5"):
        policy(torch.zeros(1, SPEC.nx), torch.full((1, SPEC.horizon, SPEC.nu), 2.0), samples=5)
    ckpt = _pinet(0.3).checkpoint()  # format 2 (flat planner fields), written before antithetic
    flat = {k: v for k, v in ckpt["config"].items() if k != "planner"}
    flat.update({"rollout_dtype" if k == "dtype" else k: v
                 for k, v in ckpt["config"]["planner"].items()
                 if k not in ("antithetic", "noise_fraction")})  # fields format 2 did not have
    ckpt["config"], ckpt["format"] = flat, 2
    assert load_policy(ckpt).config.planner.antithetic is False


def test_zero_cost_init_starts_from_doing_nothing():
    """cost_init="zero": an untrained PI-Net weighs its samples uniformly, so with antithetic
    pairs it returns its input sequence exactly (uniform init: it moves it)."""
    moves = {}
    for init in ("uniform", "zero"):
        config = PolicyConfig("pinet", hidden=8, planner=PlannerConfig(
            samples=16, noise_std=0.5, antithetic=True, cost_init=init))
        policy = build_policy(SPEC, config, seed=0).double()
        policy.normalizer.u_scale.copy_(U_SCALE)
        policy.normalizer.u_mean.copy_(U_MEAN)
        moves[init] = _plan_rows(policy, 64).abs().max().item()
    assert moves["zero"] < 1e-12 and moves["uniform"] > 0.01, moves
    with pytest.raises(ValueError, match="cost_init must be one of 'uniform', 'zero'"):
        PolicyConfig("pinet", planner=PlannerConfig(cost_init="small"))


def _knotted(knots: tuple[int, ...], samples: int = 8) -> PINet:
    config = PolicyConfig("pinet", hidden=8,
                          planner=PlannerConfig(samples=samples, noise_std=0.3, noise_knots=knots))
    policy = build_policy(SPEC, config, seed=0)
    policy.normalizer.u_scale.copy_(U_SCALE)
    policy.normalizer.u_mean.copy_(U_MEAN)
    return policy


def test_knotted_perturbations_are_piecewise_linear_and_every_step_knots_are_white():
    """Knots (0, 2, 4) over H = 5: the perturbation at steps 1 and 3 is the mean of its
    neighbours'; knots at every step draw exactly the white perturbations."""
    h0 = torch.zeros(3, 8)
    Un = torch.zeros(3, SPEC.horizon, SPEC.nu)
    eps, _ = _knotted((0, 2, 4)).sample_costs(h0, Un, 50, torch.Generator().manual_seed(0))
    assert torch.allclose(eps[:, :, 1], (eps[:, :, 0] + eps[:, :, 2]) / 2, atol=1e-6)
    assert torch.allclose(eps[:, :, 3], (eps[:, :, 2] + eps[:, :, 4]) / 2, atol=1e-6)
    knot_std = eps[:, :, 0].std((0, 1))  # 0.3 N at a knot, in normalized units
    assert torch.allclose(knot_std, 0.3 / U_SCALE, rtol=0.1), knot_std
    white, _ = _knotted(()).sample_costs(h0, Un, 50, torch.Generator().manual_seed(0))
    every, _ = _knotted(tuple(range(SPEC.horizon))).sample_costs(
        h0, Un, 50, torch.Generator().manual_seed(0))
    assert torch.allclose(white, every)


def test_noise_knots_are_checked_against_the_horizon():
    with pytest.raises(ValueError, match="must end at the last step H - 1 = 4"):
        _knotted((0, 2))
    with pytest.raises(ValueError, match="increasing steps starting at 0"):
        PolicyConfig("pinet", planner=PlannerConfig(noise_knots=(1, 4)))
    from_json = PolicyConfig("pinet", planner=PlannerConfig(noise_knots=[0, 4]))  # JSON lists
    assert from_json.planner.noise_knots == (0, 4)


def test_paper_cost_inputs_fused_rollout_equals_the_readable_loop_and_its_gradient():
    """cost_inputs="paper": the fused path costs (eps_j and j / (H - 1) as extra columns of
    the step's product) equal a plain loop over the steps, and so do their gradients."""
    config = PolicyConfig("pinet", hidden=8,
                          planner=PlannerConfig(samples=6, noise_std=0.3, cost_inputs="paper"))
    net = build_policy(SPEC, config, seed=1).double()
    gen = torch.Generator().manual_seed(0)
    h0 = net.abstract_state(torch.randn(2, SPEC.nx, generator=gen).double())
    eps = torch.randn(2, 6, SPEC.horizon, SPEC.nu, generator=gen).double()
    V = torch.randn(2, 1, SPEC.horizon, SPEC.nu, generator=gen).double() + eps
    fused = net.path_costs(h0, V, eps)
    ref = net.reference_path_costs(h0, V, eps)
    torch.testing.assert_close(fused, ref, rtol=1e-10, atol=1e-10)
    grads = [torch.autograd.grad(S.square().sum(), [net.cost_E, net.cost_T, net.dyn_W])
             for S in (net.path_costs(h0, V, eps), net.reference_path_costs(h0, V, eps))]
    for a, b in zip(*grads, strict=True):
        torch.testing.assert_close(a, b, rtol=1e-8, atol=1e-10)
    # the step input matters: costs change when only the step weights do
    with torch.no_grad():
        net.cost_T.add_(0.5)
    assert (net.path_costs(h0, V, eps) - fused).abs().min() > 1e-3
    with pytest.raises(ValueError, match="pass eps"):
        net.path_costs(h0, V)
    with pytest.raises(ValueError, match="cost_inputs must be one of 'control', 'paper'"):
        PolicyConfig("pinet", planner=PlannerConfig(cost_inputs="all"))


def test_the_circle_presets_untrained_pinet_returns_its_warm_start():
    """The quick preset's circle PI-Net (antithetic knotted perturbations, zero-initialized
    cost output, the paper's cost inputs) builds on the task's spec and, before training,
    leaves a hover sequence exactly where it is, for any state."""
    task_name = "circle"
    from octoolbox.protocol.tasks import make_task
    from octoolbox_learn.config import resolve
    from octoolbox_learn.dagger import spec_for

    config = resolve("quad", task_name, "pinet", "quick")
    task = make_task("quad", task_name)
    policy = build_policy(spec_for(config, task), config.policy, seed=0)
    policy.normalizer.u_scale.fill_(0.107)
    policy.normalizer.u_mean.fill_(2.45)
    x = torch.randn(5, 12)
    U = torch.full((5, 20, 4), 2.45)
    with torch.no_grad():
        out = policy(x, U, generator=torch.Generator().manual_seed(0))
    torch.testing.assert_close(out, U, rtol=0, atol=1e-5)
