"""PI-Net's planner rollout: the compiled kernel (the fast path) against the torch rollout.

The torch rollout (:func:`octoolbox_learn.policies.pinet.rollout_costs`) is the reference,
itself checked against autograd of the tanh network in ``test_policies.py``. The kernel, which
reads the sequences (``V``, or ``U`` and ``eps``) and forms the rollout's inputs itself, must
give the same costs (each summed cost column, and the path costs) to float32 rounding,
bfloat16 costs within bfloat16 precision, NaN and inf where the torch rollout gives them, the
same plans from the same seeds, and must not run where it does not apply. The training kernel
(``rollout_sums``, ``rollout_grads``) must give :class:`pinet._Rollout`'s sums and gradients
to float32 rounding (bfloat16 within its precision), the same training step, and leave
training to the torch rollout where it does not build.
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
# (n, m, nu, paper, H, B, K, with U): rows not a multiple of the kernel's 6-row groups,
# columns not of its 64-column tiles, a state wider than one tile (the last step then starts
# at tile 1), H = 1, the paper's cost inputs, one trial, one sample per trial, V without U
SHAPES = [(16, 16, 2, False, 7, 4, 250, True), (64, 64, 4, True, 4, 7, 43, True),
          (12, 20, 1, False, 3, 1, 7, True), (70, 9, 4, False, 2, 13, 1, False),
          (8, 8, 1, True, 1, 5, 1, False)]


def _inputs(n, m, nu, paper, H, B, K, with_U, seed=0):
    """The kernel's inputs of one shape: ``(a0, Wu, D, Waug, U, eps, steps)``."""
    g = torch.Generator().manual_seed(seed)
    c = 3 * nu + 2 if paper else 2 * nu + 1
    a0, Wu = torch.randn(B, n, generator=g), torch.randn(nu, n, generator=g)
    D, Waug = torch.randn(B, K, H, nu, generator=g), 0.3 * torch.randn(n + c, n + m, generator=g)
    U = torch.randn(B, H, nu, generator=g) if with_U else None
    eps = torch.randn(B, K, H, nu, generator=g) if paper else None
    steps = torch.arange(H) / max(H - 1, 1) if paper else None
    return a0, Wu, D, Waug, U, eps, steps


def _torch_costs(inputs, dtype):
    """``(N, m)``: the torch rollout of the inputs (the reference)."""
    a0, Wu, D, Waug, U, eps, steps = inputs
    a1, Vc = pinet.rollout_inputs(a0, Wu, D if U is None else U[:, None] + D, eps, steps)
    return pinet.rollout_costs(a1, Vc, Waug, dtype)


def _kernel_costs(inputs, bf16):
    """``(N, m)``: the kernel's costs ``acc``, column by column (``acc @ e_i`` is exact)."""
    a0, Wu, D, Waug, U, eps, steps = inputs
    columns = torch.eye(Waug.shape[1] - a0.shape[1])
    return torch.stack([pinet_kernel.path_costs(a0, Wu, D, Waug, w, bf16, U, eps, steps)
                        for w in columns], 1)


@needs_kernel
@pytest.mark.parametrize("shape", SHAPES, ids=str)
def test_kernel_costs_equal_the_torch_rollout_in_float32(shape):
    inputs = _inputs(*shape)
    ref = _torch_costs(inputs, torch.float32)
    torch.testing.assert_close(_kernel_costs(inputs, False), ref, rtol=1e-5, atol=1e-6)
    a0, Wu, D, Waug, U, eps, steps = inputs
    w = torch.randn(ref.shape[1], generator=torch.Generator().manual_seed(1))
    S = pinet_kernel.path_costs(a0, Wu, D, Waug, w, False, U, eps, steps)
    assert ((S - ref @ w).abs() <= 1e-5 * (ref @ w.abs()) + 1e-6).all()  # relative to |w|


@needs_kernel
@pytest.mark.parametrize("shape", SHAPES[:2], ids=str)
def test_kernel_costs_emulate_the_bfloat16_rollout(shape):
    """Within bfloat16 precision of the torch bfloat16 rollout (a pre-activation near a
    bfloat16 tie may round the other way), and as far from float32 as it is."""
    inputs = _inputs(*shape)
    ref = _torch_costs(inputs, torch.bfloat16)
    new = _kernel_costs(inputs, True)
    exact = _torch_costs(inputs, torch.float32)
    assert (new - ref).abs().max() < 0.03
    assert (new - ref).abs().mean() < min(1e-3, 0.2 * (ref - exact).abs().mean())  # emulated
    assert (new - exact).abs().max() < 2 * (ref - exact).abs().max() + 1e-3
    # what the planner uses: the softmin weights (the bound of test_policies.py)
    S_ref, S_new = ref.sum(1)[None, :50], new.sum(1)[None, :50]
    w_ref, w_new = torch.softmax(-S_ref, 1), torch.softmax(-S_new, 1)
    assert ((w_new - w_ref).abs() / w_ref).max() < 0.05


@needs_kernel
def test_kernel_passes_nan_and_inf_as_the_torch_rollout_does():
    a0, Wu, D, Waug, U, eps, steps = inputs = _inputs(*SHAPES[0])
    a0[1, 3], D[2, 5, 4, 1], D[2, 6, 4, 0] = float("nan"), float("inf"), float("inf")
    Waug[16, :16] = 0  # v_j's weights in the state columns, as in PI-Net's: 0 inf is NaN
    a0[3] *= 1e30  # sigmoids saturated at 0 and 1
    ref, new = _torch_costs(inputs, torch.float32), _kernel_costs(inputs, False)
    assert ref[250:500].isnan().all() and ref[505].isfinite().all() and ref[506].isnan().all()
    torch.testing.assert_close(new, ref, rtol=1e-5, atol=1e-6, equal_nan=True)


def test_kernel_rejects_inputs_of_the_wrong_shape(monkeypatch):
    monkeypatch.setattr(pinet_kernel, "kernel", lambda: object())  # checked before the call
    a0, Wu, D, Waug, U, eps, steps = _inputs(*SHAPES[1])
    with pytest.raises(ValueError, match="eps and steps go together"):
        pinet_kernel.path_costs(a0, Wu, D, Waug, Waug[0], False, U, eps)
    with pytest.raises(ValueError, match="Waug must have n \\+ c = 73 rows; got 78"):
        pinet_kernel.path_costs(a0, Wu, D, Waug, Waug[0], False, U)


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
    a0, Wu, D, Waug, U, eps, steps = _inputs(*SHAPES[0])
    with pytest.raises(RuntimeError, match="not available"):
        pinet_kernel.path_costs(a0, Wu, D, Waug, torch.ones(16), False, U)


def test_the_path_taken_is_recorded_in_the_machine_description(monkeypatch):
    monkeypatch.setenv(pinet.ROLLOUT_ENV, "torch")
    pinet.pop_rollout_paths()
    assert "pinet_rollout" not in machine_description()  # no PI-Net planned: nothing recorded
    policy = build_policy(QUAD, PolicyConfig("pinet", hidden=16, planner=PlannerConfig(
        samples=4, iterations=1, noise_std=0.25)), seed=0)
    _plan(policy)
    assert machine_description()["pinet_rollout"] == "torch"
    assert "pinet_rollout" not in machine_description()  # each cell records its own


# -- the training kernel: the rollout of (a1, Vc) and its gradient ---------------------------
needs_train_kernel = pytest.mark.skipif(pinet_kernel.train_kernel() is None,
                                        reason="the training kernel does not build here")
# (n, m, c, H, N): the cart-pole's step (c = 3) at a small N, the quadcopter's paper inputs
# (c = 14), rows and columns that fill no group or tile, a state wider than one tile, H = 1,
# n + c below the kernel's six-row blocks
TRAIN_SHAPES = [(64, 64, 3, 20, 640), (64, 64, 14, 6, 301), (12, 20, 3, 3, 7), (70, 9, 9, 2, 13),
                (8, 8, 5, 1, 5), (2, 3, 3, 4, 11)]


def _train_inputs(n, m, c, H, N, seed=0):
    g = torch.Generator().manual_seed(seed)
    return (torch.randn(N, n, generator=g), torch.randn(H, N, c, generator=g),
            0.3 * torch.randn(n + c, n + m, generator=g), torch.randn(N, m, generator=g))


def _torch_grads(a1, Vc, Waug, grad, dtype):
    """``(acc, ga1, gVc, gW)`` of :class:`pinet._Rollout` (the reference: its backward is
    checked against autograd of the network by ``gradcheck`` in ``test_policies.py``)."""
    a1, Vc, Waug = (t.clone().requires_grad_(True) for t in (a1, Vc, Waug))
    acc = pinet._Rollout.apply(a1, Vc, Waug, dtype)
    acc.backward(grad)
    return acc.detach(), a1.grad, Vc.grad, Waug.grad


def _relative(new, ref):
    return ((new - ref).abs().max() / ref.abs().max()).item()


@needs_train_kernel
@pytest.mark.parametrize("shape", TRAIN_SHAPES, ids=str)
def test_training_kernel_equals_the_torch_backward_in_float32(shape):
    a1, Vc, Waug, grad = _train_inputs(*shape)
    acc, ga1, gVc, gW = _torch_grads(a1, Vc, Waug, grad, torch.float32)
    torch.testing.assert_close(pinet_kernel.rollout_sums(a1, Vc, Waug, False), acc,
                               rtol=1e-5, atol=1e-6)
    new = pinet_kernel.rollout_grads(a1, Vc, Waug, grad, False)
    for got, ref in zip(new, (ga1, gVc, gW), strict=True):
        assert _relative(got, ref) < 1e-5
    assert pinet_kernel.rollout_grads(a1, Vc, Waug, grad, False, input_grad=False)[1] is None


@needs_train_kernel
@pytest.mark.parametrize("shape", TRAIN_SHAPES[:2], ids=str)
def test_training_kernel_emulates_the_bfloat16_backward(shape):
    """Within bfloat16 precision of the torch bfloat16 backward (which rounds each step's
    weight gradient to bfloat16; the kernel sums it in float32), and as far from float32."""
    a1, Vc, Waug, grad = _train_inputs(*shape)
    ref = _torch_grads(a1, Vc, Waug, grad, torch.bfloat16)
    f32 = _torch_grads(a1, Vc, Waug, grad, torch.float32)
    new = (pinet_kernel.rollout_sums(a1, Vc, Waug, True),
           *pinet_kernel.rollout_grads(a1, Vc, Waug, grad, True))
    for got, want, full in zip(new, ref, f32, strict=True):
        assert _relative(got, want) < 2e-2
        assert abs(_relative(got, full) - _relative(want, full)) < 2e-2
        assert torch.nn.functional.cosine_similarity(got.flatten(), full.flatten(), 0) > 0.999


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
    with pytest.raises(RuntimeError, match="not available"):
        pinet_kernel.rollout_sums(*_train_inputs(*TRAIN_SHAPES[2])[:3], False)


@needs_train_kernel
def test_training_kernel_refuses_inputs_that_do_not_fit():
    a1, Vc, Waug, _ = _train_inputs(*TRAIN_SHAPES[2])
    with pytest.raises(ValueError, match=r"do not fit \(N, n\), \(H, N, c\)"):
        pinet_kernel.rollout_sums(a1[1:], Vc, Waug, False)
    with pytest.raises(ValueError, match="do not fit"):
        pinet_kernel.rollout_sums(a1, Vc, Waug[1:], False)


@needs_train_kernel
def test_training_kernel_on_two_threads_gives_the_same_gradients():
    """Rows split between threads (each summing its own weight gradient) give one thread's
    results; the weight gradient's sum order differs, so to float32 rounding."""
    a1, Vc, Waug, grad = _train_inputs(*TRAIN_SHAPES[1])
    threads = torch.get_num_threads()
    try:
        torch.set_num_threads(1)
        one = pinet_kernel.rollout_grads(a1, Vc, Waug, grad, False)
        torch.set_num_threads(2)
        two = pinet_kernel.rollout_grads(a1, Vc, Waug, grad, False)
    finally:
        torch.set_num_threads(threads)
    torch.testing.assert_close(two[0], one[0], rtol=0, atol=0)
    torch.testing.assert_close(two[1], one[1], rtol=0, atol=0)
    assert _relative(two[2], one[2]) < 1e-6
