"""PI-Net's choice of rollout (:mod:`octoolbox_learn.policies.pinet`): where the compiled
kernels run, the planner's plans and a training step's loss and gradients equal the torch
rollout's (float32 rounding; bfloat16 within its precision) from the same seeds, the paths
taken are recorded, and where the kernels do not run the torch rollout runs, bit for bit.
The kernels themselves are checked in ``test_pinet_kernel.py``.
"""

from __future__ import annotations

import pytest
import torch

from octoolbox_learn.experiments.sources import machine_description
from octoolbox_learn.policies import (
    PlannerConfig,
    PolicyConfig,
    PolicySpec,
    build_policy,
    pinet,
    pinet_kernel,
)

needs_kernel = pytest.mark.skipif(pinet_kernel.kernel() is None,
                                  reason="the rollout kernel does not build here")
needs_train_kernel = pytest.mark.skipif(pinet_kernel.train_kernel() is None,
                                        reason="the training kernel does not build here")
QUAD = PolicySpec(nx=12, nu=4, horizon=6, u_min=(0.0,) * 4, u_max=(4.905,) * 4)


def _relative(new, ref):
    return ((new - ref).abs().max() / ref.abs().max()).item()


def _plan(policy, seed=3):
    x = torch.randn(3, QUAD.nx, generator=torch.Generator().manual_seed(1))
    U = torch.full((3, QUAD.horizon, QUAD.nu), 2.45)
    gen = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        plan = policy(x, U, generator=gen)
    return plan, torch.randn(4, generator=gen)  # the next draws: the same noise was drawn


@needs_kernel
@pytest.mark.parametrize("cost_inputs", ["control", "paper"])
@pytest.mark.parametrize("dtype", ["float32", "bfloat16"])
def test_plans_equal_the_torch_path_from_the_same_seed(monkeypatch, cost_inputs, dtype):
    planner = PlannerConfig(samples=40, iterations=2, noise_std=0.25, dtype=dtype,
                            cost_inputs=cost_inputs)
    policy = build_policy(QUAD, PolicyConfig("pinet", hidden=16, planner=planner), seed=0)
    policy.eval()
    pinet.pop_rollout_paths()
    monkeypatch.setenv(pinet.ROLLOUT_ENV, "torch")
    ref, ref_next = _plan(policy)
    assert pinet.pop_rollout_paths() == {"pinet_rollout": "torch"}
    monkeypatch.setenv(pinet.ROLLOUT_ENV, "auto")
    new, new_next = _plan(policy)
    expected = "torch" if dtype == "bfloat16" and pinet.bfloat16_is_native() else "c"
    assert pinet.pop_rollout_paths() == {"pinet_rollout": expected}
    torch.testing.assert_close(new_next, ref_next, rtol=0, atol=0)
    if dtype == "float32":
        torch.testing.assert_close(new, ref, rtol=1e-5, atol=1e-5)
    else:  # the MPPI step moves by a softmin average of sigma = 0.25 draws
        assert (new - ref).abs().max() < 0.02


@needs_kernel
@pytest.mark.parametrize("cost_inputs", ["control", "paper"])
@pytest.mark.parametrize("hidden", [16, 70])
def test_path_costs_equal_the_torch_path(monkeypatch, cost_inputs, hidden):
    """:meth:`PINet.path_costs` of ``V`` and of ``V = U + eps`` (what ``sample_costs`` passes:
    the kernel reads ``U`` and ``eps``, the torch path forms ``V`` exactly as ``path_costs``)."""
    policy = build_policy(QUAD, PolicyConfig("pinet", hidden=hidden, planner=PlannerConfig(
        noise_std=0.25, cost_inputs=cost_inputs)), seed=0)
    g = torch.Generator().manual_seed(2)
    h0, Un = torch.randn(3, hidden, generator=g), torch.randn(3, QUAD.horizon, QUAD.nu, generator=g)
    eps = 0.3 * torch.randn(3, 31, QUAD.horizon, QUAD.nu, generator=g)
    with torch.no_grad():
        monkeypatch.setenv(pinet.ROLLOUT_ENV, "torch")
        ref = policy.path_costs(h0, Un[:, None] + eps, eps)
        torch.testing.assert_close(policy._path_costs(h0, Un, eps, eps), ref, rtol=0, atol=0)
        monkeypatch.setenv(pinet.ROLLOUT_ENV, "auto")
        pinet.pop_rollout_paths()
        for new in (policy.path_costs(h0, Un[:, None] + eps, eps),
                    policy._path_costs(h0, Un, eps, eps)):
            torch.testing.assert_close(new, ref, rtol=1e-5, atol=1e-5)
    assert pinet.pop_rollout_paths() == {"pinet_rollout": "c"}


def test_rollout_path_selection(monkeypatch):
    f32, f64 = torch.zeros(1), torch.zeros(1, dtype=torch.float64)
    monkeypatch.setattr(pinet_kernel, "kernel", lambda: object())
    monkeypatch.setattr(pinet, "bfloat16_is_native", lambda: False)
    assert pinet.rollout_path(torch.float32, f32, f32) == "c"
    assert pinet.rollout_path(torch.bfloat16, f32) == "c"
    assert pinet.rollout_path(torch.float64, f64) == "torch"  # unsupported dtypes
    assert pinet.rollout_path(torch.float32, f32, f64) == "torch"
    assert pinet.rollout_path(torch.float16, f32) == "torch"
    monkeypatch.setattr(pinet, "bfloat16_is_native", lambda: True)  # AMX: oneDNN's products
    assert pinet.rollout_path(torch.bfloat16, f32) == "torch"
    assert pinet.rollout_path(torch.float32, f32) == "c"
    monkeypatch.setenv(pinet.ROLLOUT_ENV, "torch")
    assert pinet.rollout_path(torch.float32, f32) == "torch"
    monkeypatch.setenv(pinet.ROLLOUT_ENV, "fast")
    with pytest.raises(ValueError, match="OCTOOLBOX_PINET_ROLLOUT must be 'auto' or 'torch'"):
        pinet.rollout_path(torch.float32, f32)
    monkeypatch.delenv(pinet.ROLLOUT_ENV)
    monkeypatch.setattr(pinet_kernel, "train_kernel", lambda: None)  # each kernel on its own
    assert pinet.rollout_path(torch.float32, f32) == "c"
    assert pinet.rollout_path(torch.float32, f32, gradient=True) == "torch"
    monkeypatch.setattr(pinet_kernel, "kernel", lambda: None)  # no compiler, a failed build
    monkeypatch.setattr(pinet_kernel, "train_kernel", lambda: object())
    assert pinet.rollout_path(torch.float32, f32) == "torch"
    assert pinet.rollout_path(torch.float32, f32, gradient=True) == "c"
    monkeypatch.setattr(pinet, "bfloat16_is_native", lambda: True)
    assert pinet.rollout_path(torch.bfloat16, f32, gradient=True) == "torch"


@pytest.mark.parametrize("dtype", ["float32", "bfloat16"])
def test_without_the_kernel_the_planner_runs_the_torch_rollout_exactly(monkeypatch, dtype):
    policy = build_policy(QUAD, PolicyConfig("pinet", hidden=16, planner=PlannerConfig(
        samples=40, iterations=2, noise_std=0.25, dtype=dtype)), seed=0)
    monkeypatch.setenv(pinet.ROLLOUT_ENV, "torch")
    ref, _ = _plan(policy)
    monkeypatch.setenv(pinet.ROLLOUT_ENV, "auto")
    monkeypatch.setattr(pinet_kernel, "kernel", lambda: None)
    pinet.pop_rollout_paths()
    new, _ = _plan(policy)
    assert pinet.pop_rollout_paths() == {"pinet_rollout": "torch"}
    torch.testing.assert_close(new, ref, rtol=0, atol=0)


def test_the_path_taken_is_recorded_in_the_machine_description(monkeypatch):
    monkeypatch.setenv(pinet.ROLLOUT_ENV, "torch")
    pinet.pop_rollout_paths()
    assert "pinet_rollout" not in machine_description()  # no PI-Net planned: nothing recorded
    policy = build_policy(QUAD, PolicyConfig("pinet", hidden=16, planner=PlannerConfig(
        samples=4, iterations=1, noise_std=0.25)), seed=0)
    _plan(policy)
    assert machine_description()["pinet_rollout"] == "torch"
    assert "pinet_rollout" not in machine_description()  # each cell records its own


@needs_train_kernel
@pytest.mark.parametrize("cost_inputs", ["control", "paper"])
@pytest.mark.parametrize("dtype", ["float32", "bfloat16"])
def test_a_training_step_on_the_kernel_equals_the_torch_path(monkeypatch, cost_inputs, dtype):
    """The loss and every parameter's gradient of a two-iteration planner (the second
    iteration's inputs carry a gradient: ``gVc``), on the kernel and on the torch path."""
    planner = PlannerConfig(samples=12, iterations=2, noise_std=0.25, dtype=dtype,
                            cost_inputs=cost_inputs)
    x = torch.randn(5, QUAD.nx, generator=torch.Generator().manual_seed(3))
    U = torch.full((5, QUAD.horizon, QUAD.nu), 2.45)
    grads, losses = {}, {}
    for path in ("torch", "auto"):
        monkeypatch.setenv(pinet.ROLLOUT_ENV, path)
        policy = build_policy(QUAD, PolicyConfig("pinet", hidden=16, planner=planner), seed=0)
        pinet.pop_rollout_paths()
        loss = (policy(x, U, generator=torch.Generator().manual_seed(4)) - 1.0).square().mean()
        loss.backward()
        losses[path] = loss.detach()
        grads[path] = {k: p.grad for k, p in policy.named_parameters()}
        taken = pinet.pop_rollout_paths()["pinet_train"]
        assert taken == ("c" if path == "auto" and not (
            dtype == "bfloat16" and pinet.bfloat16_is_native()) else "torch")
    if dtype == "float32":
        torch.testing.assert_close(losses["auto"], losses["torch"], rtol=1e-5, atol=1e-6)
    # one vector: cost_c's gradient is 0 up to rounding (the softmin ignores a constant cost)
    ref, got = (torch.cat([g.flatten() for g in grads[p].values()]) for p in ("torch", "auto"))
    if dtype == "float32":
        assert _relative(got, ref) < 1e-5
    else:  # the bound test_policies.py sets bfloat16 against float32
        assert torch.nn.functional.cosine_similarity(got, ref, 0) > 0.99


@pytest.mark.parametrize("dtype", ["float32", "bfloat16"])
def test_without_the_training_kernel_training_runs_the_torch_rollout_exactly(monkeypatch, dtype):
    planner = PlannerConfig(samples=4, iterations=1, noise_std=0.25, dtype=dtype)
    x, U = torch.randn(2, QUAD.nx), torch.full((2, QUAD.horizon, QUAD.nu), 2.45)
    grads = []
    for env, built in (("torch", None), ("auto", lambda: None)):
        monkeypatch.setenv(pinet.ROLLOUT_ENV, env)
        if built is not None:
            monkeypatch.setattr(pinet_kernel, "train_kernel", built)
        policy = build_policy(QUAD, PolicyConfig("pinet", hidden=16, planner=planner), seed=0)
        pinet.pop_rollout_paths()
        policy(x, U, generator=torch.Generator().manual_seed(0)).sum().backward()
        assert pinet.pop_rollout_paths()["pinet_train"] == "torch"
        grads.append([p.grad for p in policy.parameters()])
    for a, b in zip(*grads, strict=True):
        torch.testing.assert_close(a, b, rtol=0, atol=0)
