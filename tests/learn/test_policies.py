"""Learned policies: shapes, sizes, PI-Net against the toolbox MPPI, warm start, checkpoints."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from octoolbox.controllers.path_integral import mppi_iteration, mppi_update
from octoolbox_learn.controllers import PolicyController
from octoolbox_learn.policies import (
    PLANNING_POLICIES,
    POLICY_NAMES,
    PlannerConfig,
    PolicyConfig,
    PolicySpec,
    build_policy,
    load_policy,
)
from octoolbox_learn.policies.base import Normalizer
from octoolbox_learn.policies.pinet import PINet, _Rollout

SPEC = PolicySpec(nx=4, nu=1, horizon=20, u_min=(-20.0,), u_max=(20.0,))
QUAD_SPEC = PolicySpec(nx=12, nu=4, horizon=20, u_min=(0.0,) * 4, u_max=(4.905,) * 4)
COUNTS = {"pinet": 8513, "mpc-rnn": 4609, "mpc-fnn": 2900, "rnn": 4545, "fnn": 385}


def config_of(name: str, **planner) -> PolicyConfig:
    """Policy ``name`` with ``planner`` settings where it plans."""
    return PolicyConfig(name, planner=PlannerConfig(**planner) if name in PLANNING_POLICIES
                        else None)


@pytest.mark.parametrize("name", POLICY_NAMES)
@pytest.mark.parametrize("spec", [SPEC, QUAD_SPEC], ids=["cartpole", "quad"])
def test_shapes(name, spec):
    policy = build_policy(spec, config_of(name, samples=8), seed=0)
    B, H, nx, nu = 3, spec.horizon, spec.nx, spec.nu
    x = torch.randn(B, nx)
    with torch.no_grad():
        if policy.kind == "sequence":
            assert policy(x, torch.randn(B, H, nu)).shape == (B, H, nu)
        elif policy.kind == "recurrent":
            U, h = policy(torch.randn(B, 7, nx))
            assert U.shape == (B, 7, nu) and h.shape == (1, B, 64)
        else:
            assert policy(x).shape == (B, nu)


@pytest.mark.parametrize("name", POLICY_NAMES)
def test_parameter_counts(name):
    assert build_policy(SPEC, PolicyConfig(name)).parameter_count == COUNTS[name]


def test_bad_config_names_the_value():
    with pytest.raises(ValueError, match="unknown policy 'cnn'"):
        PolicyConfig("cnn")
    with pytest.raises(ValueError, match="hidden=2 must be >= 4 state features"):
        build_policy(SPEC, PolicyConfig("pinet", hidden=2))
    with pytest.raises(ValueError, match="periodic_states must be distinct indices"):
        PolicySpec(nx=4, nu=1, horizon=2, u_min=(0.0,), u_max=(1.0,), periodic_states=(4,))


@pytest.mark.parametrize("name", POLICY_NAMES)
def test_periodic_states_enter_as_sin_cos(name, tmp_path):
    """An angle and the angle + 2 pi give the same controls; checkpoints keep the spec."""
    spec = PolicySpec(nx=4, nu=1, horizon=20, u_min=(-20.0,), u_max=(20.0,),
                      periodic_states=(1,))
    assert spec.n_features == 5
    policy = build_policy(spec, config_of(name, samples=16), seed=0)
    rng = np.random.default_rng(0)
    policy.normalizer.fit(rng.normal(size=(50, 4)) * 3, rng.normal(size=(50, 1)))
    assert policy.normalizer.x_mean.shape == (5,)
    X = rng.normal(size=(6, 4))
    X2 = X + np.array([0.0, 2 * np.pi, 0.0, 0.0])
    torch.save(policy.checkpoint(), tmp_path / "p.pt")
    again = load_policy(tmp_path / "p.pt")
    assert again.spec.periodic_states == (1,)
    a, b = PolicyController(policy, seed=5), PolicyController(again, seed=5)
    for _ in range(2):
        np.testing.assert_allclose(a(X, np.zeros(6)), b(X2, np.zeros(6)), rtol=1e-4, atol=1e-4)


def _hand_set_pinet() -> PINet:
    """Weights set by hand: a damped shift dynamics and a near-quadratic cost."""
    net = build_policy(SPEC, PolicyConfig("pinet", hidden=8,
                                          planner=PlannerConfig(samples=16, temperature=0.5)))
    with torch.no_grad():
        n = 8
        net.dyn_W.copy_(0.9 * torch.eye(n) + 0.1 * torch.diag(torch.ones(n - 1), -1))
        net.dyn_U.copy_(torch.linspace(0.2, -0.2, n)[None])
        net.dyn_b.zero_()
        net.cost_W.copy_(0.3 * torch.eye(n))
        net.cost_U.fill_(0.1)
        net.cost_b.zero_()
        net.cost_w.fill_(1.0)
        net.cost_c.fill_(0.25)
    return net


def test_fused_path_costs_equal_toolbox_rollout():
    net = _hand_set_pinet()
    h0 = net.abstract_state(torch.randn(3, 4))
    V = torch.randn(3, 16, 20, 1)
    with torch.no_grad():
        fused = net.path_costs(h0, V)
        ref = net.reference_path_costs(h0, V)
    torch.testing.assert_close(fused, ref, rtol=1e-5, atol=1e-4)


def test_pinet_update_is_the_toolbox_mppi_update():
    torch.manual_seed(0)  # fixed draws: the tolerance below is for float32 round-off
    net = _hand_set_pinet()
    xn, Un = torch.randn(2, 4), torch.randn(2, 20, 1)
    eps = [torch.randn(2, 16, 20, 1) * 0.5, torch.randn(2, 16, 20, 1) * 0.5]
    with torch.no_grad():
        ours = net.plan_normalized(xn, Un, noise=eps, iterations=2)
        ref = Un
        for e in eps:
            ref = mppi_iteration(
                net.dynamics, lambda h, v: net.stage_cost(net.dynamics(h, v), v),
                net.abstract_state(xn), ref, e, temperature=0.5,
            )
        S = net.path_costs(net.abstract_state(xn), Un[:, None] + eps[0])
        one = mppi_update(Un, eps[0], S, 0.5)
    torch.testing.assert_close(ours, ref, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(net.plan_normalized(xn, Un, noise=eps[:1], iterations=1), one)


def test_rollout_backward_matches_autograd():
    torch.manual_seed(0)
    H, N, n, m, c = 5, 6, 4, 4, 3
    args = (torch.randn(N, n), torch.randn(H, N, c), torch.randn(n + c, n + m) * 0.5)
    args = tuple(a.double().requires_grad_() for a in args)
    assert torch.autograd.gradcheck(lambda *a: _Rollout.apply(*a, torch.float64), args)


def _path_cost_gradients(net: PINet, h0: torch.Tensor, V: torch.Tensor, fused: bool):
    S = net.path_costs(h0, V) if fused else net.reference_path_costs(h0, V)
    weights = torch.linspace(-1.0, 1.0, S.numel()).view_as(S)
    grads = torch.autograd.grad((S * weights).sum(), [V, *net.parameters()])
    return S.detach(), grads


@pytest.mark.parametrize("spec", [SPEC, QUAD_SPEC], ids=["cartpole", "quad"])
def test_fused_path_cost_gradients_equal_autograd_of_the_tanh_network(spec):
    net = build_policy(spec, PolicyConfig("pinet", hidden=16,
                                          planner=PlannerConfig(samples=5)), seed=3)
    net = net.double()
    h0 = net.abstract_state(torch.randn(2, spec.n_features, dtype=torch.float64))
    V = torch.randn(2, 5, spec.horizon, spec.nu, dtype=torch.float64, requires_grad=True)
    S, fused = _path_cost_gradients(net, h0, V, fused=True)
    S_ref, ref = _path_cost_gradients(net, h0, V, fused=False)
    torch.testing.assert_close(S, S_ref, rtol=1e-10, atol=1e-10)
    for g, g_ref in zip(fused, ref, strict=True):
        torch.testing.assert_close(g, g_ref, rtol=1e-9, atol=1e-10)


def test_bfloat16_rollout_stays_close_to_float32():
    torch.manual_seed(1)
    net32 = build_policy(SPEC, config_of("pinet", samples=50), seed=0)
    net16 = build_policy(SPEC, config_of("pinet", samples=50, dtype="bfloat16"), seed=0)
    h0 = net32.abstract_state(torch.randn(4, SPEC.n_features))
    V = torch.randn(4, 50, 20, 1, requires_grad=True)
    S32, g32 = _path_cost_gradients(net32, h0, V, fused=True)
    S16, g16 = _path_cost_gradients(net16, h0, V, fused=True)
    # what the planner uses: the softmin weights (lambda = 1), where a common offset cancels
    w32, w16 = torch.softmax(-S32, 1), torch.softmax(-S16, 1)
    assert ((w16 - w32).abs() / w32).max() < 0.05
    for a, b in zip(g16, g32, strict=True):
        cosine = (a * b).sum() / (a.norm() * b.norm())
        assert cosine > 0.99, cosine


def test_rollout_dtype_is_validated():
    with pytest.raises(ValueError, match="planner.dtype must be one of 'float32', 'bfloat16'"):
        PolicyConfig("pinet", planner=PlannerConfig(dtype="float16"))


def test_gradients_reach_every_pinet_parameter():
    net = build_policy(SPEC, PolicyConfig("pinet",
                                          planner=PlannerConfig(samples=10, iterations=2)), seed=0)
    with torch.no_grad():
        net.normalizer.u_scale.fill_(5.0)
    loss = net.loss({"x": torch.randn(4, 4), "U": torch.randn(4, 20, 1),
                     "target": torch.randn(4, 20, 1)})
    loss.backward()
    for name, p in net.named_parameters():
        if name == "cost_c":  # a constant cost offset cancels in the softmax weights
            continue
        assert p.grad is not None and p.grad.abs().sum() > 0, name


def test_controller_warm_starts_by_shift_and_pad():
    policy = build_policy(SPEC, PolicyConfig("mpc-fnn"), seed=1)
    ctrl = PolicyController(policy)
    X = np.random.default_rng(0).normal(size=(5, 4))
    u0 = ctrl(X, np.zeros(5))
    first_out = ctrl.last_output
    np.testing.assert_allclose(u0, first_out[:, 0])
    ctrl(X, np.zeros(5))
    # written out: steps 1..H-1 moved one ahead, the last step repeated at the end
    H = first_out.shape[1]
    np.testing.assert_allclose(ctrl.last_input[:, :H - 1], first_out[:, 1:], rtol=1e-6)
    np.testing.assert_allclose(ctrl.last_input[:, H - 1], first_out[:, H - 1], rtol=1e-6)
    ctrl.reset()
    ctrl(X, np.zeros(5))
    np.testing.assert_allclose(ctrl.last_input, policy.initial_sequence(5).numpy())


def test_normalizer_scales_by_the_standard_deviation():
    # columns of known (population) mean and std, worked out by hand: each entry is its
    # column's mean +- one std; a std of 2, 3 or 0.5 is not its own variance (4, 9, 0.25)
    states = np.array([[-1.0, 5.0, 0.5], [-1.0, -1.0, -0.5], [3.0, 5.0, 0.5], [3.0, -1.0, -0.5]])
    controls = np.array([[10.0, 0.0], [10.0, 1.0], [14.0, 0.0], [14.0, 1.0]])
    norm = Normalizer(3, 2)
    norm.fit(states, controls)
    np.testing.assert_allclose(norm.x_mean.numpy(), [1.0, 2.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(norm.x_scale.numpy(), [2.0, 3.0, 0.5], rtol=1e-12)
    np.testing.assert_allclose(norm.u_mean.numpy(), [12.0, 0.5], rtol=1e-12)
    np.testing.assert_allclose(norm.u_scale.numpy(), [2.0, 0.5], rtol=1e-12)
    # every fitted entry is one scale from its mean
    z = norm.state(torch.as_tensor(states, dtype=norm.x_mean.dtype)).numpy()
    np.testing.assert_allclose(np.abs(z), 1.0, rtol=1e-12)


def test_controller_clamps_and_accepts_a_single_state():
    policy = build_policy(SPEC, PolicyConfig("fnn"), seed=0)
    with torch.no_grad():
        policy.normalizer.u_scale.fill_(1e3)
    u = PolicyController(policy)(np.ones(4), 0.0)
    assert u.shape == (1,) and -20 <= u[0] <= 20


@pytest.mark.parametrize("name", POLICY_NAMES)
def test_checkpoint_reload_gives_identical_controls(name, tmp_path):
    policy = build_policy(SPEC, config_of(name, samples=16), seed=3)
    policy.normalizer.fit(np.random.default_rng(0).normal(size=(50, 4)),
                          np.random.default_rng(1).normal(size=(50, 1)) * 5)
    torch.save(policy.checkpoint(), tmp_path / "p.pt")
    again = load_policy(tmp_path / "p.pt")  # weights_only=True inside
    X = np.random.default_rng(2).normal(size=(6, 4))
    a, b = PolicyController(policy, seed=5), PolicyController(again, seed=5)
    for _ in range(3):
        np.testing.assert_array_equal(a(X, np.zeros(6)), b(X, np.zeros(6)))


@pytest.mark.parametrize("dtype", [torch.float32, torch.bfloat16])
def test_gradient_free_rollout_in_blocks_equals_the_saving_rollout(dtype):
    """Test-time planning (no gradient) runs the rollout in blocks of rows with reused buffers;
    each row sees the same operations, so the costs equal the training path's, block sizes
    that do not divide the rows included."""
    from octoolbox_learn.policies.pinet import rollout_costs

    torch.manual_seed(0)
    n, m, c, H, N = 16, 16, 5, 7, 1000
    a1, Vc, W = torch.randn(N, n), torch.randn(H, N, c), 0.3 * torch.randn(n + c, n + m)
    saving = _Rollout.apply(a1, Vc, W.clone().requires_grad_(True), dtype).detach()
    for block in (1, 64, 300, N, 5000):
        torch.testing.assert_close(rollout_costs(a1, Vc, W, dtype, block), saving, rtol=1e-6,
                                   atol=1e-6)
    with torch.no_grad():  # what the policy controllers run
        torch.testing.assert_close(_Rollout.apply(a1, Vc, W, dtype), saving, rtol=1e-6, atol=1e-6)


def _policy_name_tests(source: str) -> list[int]:
    """Lines of ``source`` that compare something with a policy's name (``x == "pinet"``,
    ``x in ("pinet", ...)``)."""
    import ast

    lines = []
    for node in ast.walk(ast.parse(source)):
        if not isinstance(node, ast.Compare):
            continue
        for operand in (node.left, *node.comparators):
            items = operand.elts if isinstance(operand, (ast.Tuple, ast.List, ast.Set)) else [
                operand]
            if any(isinstance(i, ast.Constant) and i.value in POLICY_NAMES for i in items):
                lines.append(node.lineno)
    return lines


def test_no_code_outside_the_policies_package_tests_for_a_policy_name():
    """What differs between policies is said by the policy classes (``kind``,
    ``batch_size``, ``task_defaults``) or by names' sets (``PLANNING_POLICIES``), so a new
    policy needs no edit elsewhere; data naming policies (preset entries) is fine."""
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    assert _policy_name_tests('if name == "pinet" or p in ("fnn",):\n    pass\n') == [1, 1]
    found = {}
    for folder in ("octoolbox", "learn", "cli"):
        for path in sorted((root / folder).rglob("*.py")):
            if (root / "learn" / "policies") in path.parents:
                continue
            if lines := _policy_name_tests(path.read_text()):
                found[str(path.relative_to(root))] = lines
    assert not found, f"policy names tested outside learn/policies/: {found}"
