"""PI-Net's compiled kernels (:mod:`octoolbox_learn.policies.pinet_kernel`) against the torch
rollout.

The torch rollout (:func:`octoolbox_learn.policies.pinet.rollout_costs`, and
:class:`~octoolbox_learn.policies.pinet._Rollout` with its hand-written backward) is the
reference, itself checked against autograd of the tanh network in ``test_policies.py``. The
planner kernel, which reads the sequences (``V``, or ``U`` and ``eps``) and forms the rollout's
inputs itself, must give the same costs (each summed cost column, and the path costs) to
float32 rounding, bfloat16 costs within bfloat16 precision, NaN and inf where the torch
rollout gives them. The training kernel (``rollout_sums``, ``rollout_grads``) must give
``_Rollout``'s sums and gradients to float32 rounding (bfloat16 within its precision), on one
thread and two. Both refuse inputs that do not fit and say so where they are not built.
"""

from __future__ import annotations

import pytest
import torch

from octoolbox_learn.policies import pinet, pinet_kernel

needs_kernel = pytest.mark.skipif(pinet_kernel.kernel() is None,
                                  reason="the rollout kernel does not build here")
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


def test_the_kernels_say_so_where_they_are_not_built(monkeypatch):
    monkeypatch.setattr(pinet_kernel, "kernel", lambda: None)
    monkeypatch.setattr(pinet_kernel, "train_kernel", lambda: None)
    a0, Wu, D, Waug, U, eps, steps = _inputs(*SHAPES[0])
    with pytest.raises(RuntimeError, match="rollout kernel is not available"):
        pinet_kernel.path_costs(a0, Wu, D, Waug, torch.ones(16), False, U)
    with pytest.raises(RuntimeError, match="training kernel is not available"):
        pinet_kernel.rollout_sums(*_train_inputs(*TRAIN_SHAPES[2])[:3], False)
    with pytest.raises(RuntimeError, match="training kernel is not available"):
        pinet_kernel.rollout_grads(*_train_inputs(*TRAIN_SHAPES[2]), False)
