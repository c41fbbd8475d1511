"""PI-Net's planner rollout: the compiled kernel (the fast path) against the torch rollout.

The torch rollout (:func:`octoolbox_learn.policies.pinet.rollout_costs`) is the reference,
itself checked against autograd of the tanh network in ``test_policies.py``. The kernel must
give the same costs to float32 rounding, bfloat16 costs within bfloat16 precision, the same
plans from the same seeds, and must not run where it does not apply.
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
QUAD = PolicySpec(nx=12, nu=4, horizon=6, u_min=(0.0,) * 4, u_max=(4.905,) * 4)
# (n, m, c, H, N): rows not a multiple of the kernel's 6-row groups, columns not of its
# 64-column tiles, a state wider than one tile (the last step then starts at tile 1), H = 1
SHAPES = [(16, 16, 5, 7, 1000), (64, 64, 14, 4, 301), (12, 20, 3, 3, 7), (70, 9, 9, 2, 13),
          (8, 8, 3, 1, 5)]


def _inputs(n, m, c, H, N, seed=0):
    g = torch.Generator().manual_seed(seed)
    return (torch.randn(N, n, generator=g), torch.randn(H, N, c, generator=g),
            0.3 * torch.randn(n + c, n + m, generator=g))


@needs_kernel
@pytest.mark.parametrize("shape", SHAPES, ids=str)
def test_kernel_costs_equal_the_torch_rollout_in_float32(shape):
    a1, Vc, W = _inputs(*shape)
    ref = pinet.rollout_costs(a1, Vc, W, torch.float32)
    torch.testing.assert_close(pinet_kernel.rollout_costs(a1, Vc, W, False), ref,
                               rtol=1e-5, atol=1e-6)


@needs_kernel
@pytest.mark.parametrize("shape", SHAPES[:2], ids=str)
def test_kernel_costs_emulate_the_bfloat16_rollout(shape):
    """Within bfloat16 precision of the torch bfloat16 rollout (a pre-activation near a
    bfloat16 tie may round the other way), and as far from float32 as it is."""
    a1, Vc, W = _inputs(*shape)
    ref = pinet.rollout_costs(a1, Vc, W, torch.bfloat16)
    new = pinet_kernel.rollout_costs(a1, Vc, W, True)
    exact = pinet.rollout_costs(a1, Vc, W, torch.float32)
    assert (new - ref).abs().max() < 0.03
    assert (new - ref).abs().mean() < min(1e-3, 0.2 * (ref - exact).abs().mean())  # emulated
    assert (new - exact).abs().max() < 2 * (ref - exact).abs().max() + 1e-3
    # what the planner uses: the softmin weights (the bound of test_policies.py)
    S_ref, S_new = ref.sum(1).view(-1, shape[-1])[:, :50], new.sum(1).view(-1, shape[-1])[:, :50]
    w_ref, w_new = torch.softmax(-S_ref, 1), torch.softmax(-S_new, 1)
    assert ((w_new - w_ref).abs() / w_ref).max() < 0.05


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
    assert pinet.pop_rollout_paths() == ["torch"]
    monkeypatch.setenv(pinet.ROLLOUT_ENV, "auto")
    new, new_next = _plan(policy)
    expected = "torch" if dtype == "bfloat16" and pinet.bfloat16_is_native() else "c"
    assert pinet.pop_rollout_paths() == [expected]
    torch.testing.assert_close(new_next, ref_next, rtol=0, atol=0)
    if dtype == "float32":
        torch.testing.assert_close(new, ref, rtol=1e-5, atol=1e-5)
    else:  # the MPPI step moves by a softmin average of sigma = 0.25 draws
        assert (new - ref).abs().max() < 0.02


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
    monkeypatch.setattr(pinet_kernel, "kernel", lambda: None)  # no compiler, a failed build
    assert pinet.rollout_path(torch.float32, f32) == "torch"


def test_without_the_kernel_the_planner_runs_the_torch_rollout_exactly(monkeypatch):
    monkeypatch.setattr(pinet_kernel, "kernel", lambda: None)
    a1, Vc, W = _inputs(*SHAPES[0])
    pinet.pop_rollout_paths()
    for dtype in (torch.float32, torch.bfloat16):
        torch.testing.assert_close(pinet.planner_rollout(a1, Vc, W, dtype),
                                   pinet.rollout_costs(a1, Vc, W, dtype), rtol=0, atol=0)
    assert pinet.pop_rollout_paths() == ["torch"]
    with pytest.raises(RuntimeError, match="not available"):
        pinet_kernel.rollout_costs(a1, Vc, W, False)


def test_the_path_taken_is_recorded_in_the_machine_description(monkeypatch):
    monkeypatch.setenv(pinet.ROLLOUT_ENV, "torch")
    pinet.pop_rollout_paths()
    assert "pinet_rollout" not in machine_description()  # no PI-Net planned: nothing recorded
    policy = build_policy(QUAD, PolicyConfig("pinet", hidden=16, planner=PlannerConfig(
        samples=4, iterations=1, noise_std=0.25)), seed=0)
    _plan(policy)
    assert machine_description()["pinet_rollout"] == "torch"
    assert "pinet_rollout" not in machine_description()  # each cell records its own


def test_training_keeps_the_autograd_rollout(monkeypatch):
    """With a gradient the planner runs :class:`pinet._Rollout` (the kernel has no backward)."""
    policy = build_policy(QUAD, PolicyConfig("pinet", hidden=16, planner=PlannerConfig(
        samples=4, iterations=1, noise_std=0.25)), seed=0)
    pinet.pop_rollout_paths()
    x, U = torch.randn(2, QUAD.nx), torch.full((2, QUAD.horizon, QUAD.nu), 2.45)
    policy(x, U).sum().backward()
    assert pinet.pop_rollout_paths() == []
    assert policy.cost_W.grad is not None
