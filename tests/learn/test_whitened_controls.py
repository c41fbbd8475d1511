"""Whitened control scaling (``PolicyConfig.control_scaling = "whitened"``), against the
covariance it is fitted on: scipy's matrix square root, numpy's Mahalanobis distance."""

import numpy as np
import pytest
import scipy.linalg
import torch

from octoolbox_learn.policies import (
    PlannerConfig,
    PolicyConfig,
    PolicySpec,
    build_policy,
    load_policy,
)
from octoolbox_learn.policies.base import Normalizer

# four "rotors" moving mostly together: a large collective mode, small differential ones
_MODES = 0.5 * np.array([[1, 1, 1, 1], [1, -1, -1, 1], [1, 1, -1, -1], [1, -1, 1, -1]])
_MIX = _MODES.T * np.array([1.0, 0.2, 0.15, 0.1])  # rotors (rows) from unit-variance modes


def _controls(rng, n=20000):
    return rng.normal(0, 1, (n, 4)) @ _MIX.T + np.array([2.5, 2.4, 2.5, 2.6])


def _fitted(controls, **kwargs):
    norm = Normalizer(3, 4, whiten=True)
    norm.fit(np.random.default_rng(1).normal(0, 1, (100, 3)), controls, **kwargs)
    return norm


def test_whitened_scaling_is_the_inverse_square_root_of_the_covariance():
    controls = _controls(np.random.default_rng(0))
    norm = _fitted(controls)
    C = np.cov(controls.T, bias=True)
    np.testing.assert_allclose(norm.u_color.double().numpy(), scipy.linalg.sqrtm(C).real,
                               rtol=1e-4, atol=1e-7)
    z = norm.control(torch.as_tensor(controls, dtype=torch.float32)).double().numpy()
    np.testing.assert_allclose(np.cov(z.T, bias=True), np.eye(4), atol=1e-3)
    u = torch.as_tensor(controls[:50], dtype=torch.float32)
    np.testing.assert_allclose(norm.uncontrol(norm.control(u)).numpy(), u.numpy(), atol=1e-4)


def test_whitened_loss_is_the_mahalanobis_distance():
    controls = _controls(np.random.default_rng(2))
    norm = _fitted(controls)
    C = np.cov(controls.T, bias=True)
    d = np.random.default_rng(3).normal(0, 0.05, (7, 4))
    got = norm.scaled(torch.as_tensor(d, dtype=torch.float32)).square().sum(-1).numpy()
    want = np.einsum("ni,ni->n", d, np.linalg.solve(C, d.T).T)
    np.testing.assert_allclose(got, want, rtol=1e-3)
    # equal collective and differential errors: the diagonal scaling (equal rotor stds) weighs
    # them alike, the whitened one by the inverse variances of their modes, 1 and 0.1 ** 2
    diag = Normalizer(3, 4)
    diag.fit(np.zeros((2, 3)), controls)
    collective, differential = np.full(4, 0.01), np.array([0.01, -0.01, 0.01, -0.01])
    ratios = []
    for scaling in (diag, norm):
        loss = [scaling.scaled(torch.tensor(v, dtype=torch.float32)).square().sum().item()
                for v in (collective, differential)]
        ratios.append(loss[1] / loss[0])
    assert ratios == pytest.approx([1.0, 100.0], rel=0.05)


def test_whitened_scaling_floors_a_direction_the_data_never_move_in():
    controls = _controls(np.random.default_rng(4))
    controls[:, 3] = controls[:, 2]  # rank 3: inputs 2 and 3 always equal
    norm = _fitted(controls, relative_floor=0.1)
    root = np.linalg.eigvalsh(norm.u_color.double().numpy())
    top = np.sqrt(np.linalg.eigvalsh(np.cov(controls.T, bias=True)).max())
    assert root.min() == pytest.approx(0.1 * top, rel=1e-4)
    assert torch.isfinite(norm.u_whiten).all()


def test_whitened_policy_checkpoint_round_trip():
    spec = PolicySpec(nx=3, nu=4, horizon=5, u_min=(0.0,) * 4, u_max=(5.0,) * 4)
    policy = build_policy(spec, PolicyConfig("mpc-fnn", hidden=8, control_scaling="whitened"))
    policy.normalizer.fit(np.random.default_rng(5).normal(0, 1, (100, 3)),
                          _controls(np.random.default_rng(6), 500))
    x, U = torch.zeros(2, 3), torch.full((2, 5, 4), 2.5)
    again = load_policy(policy.checkpoint())
    assert again.config.control_scaling == "whitened"
    torch.testing.assert_close(again(x, U), policy(x, U))


@pytest.mark.parametrize("kwargs,match", [
    ({"name": "mpc-fnn", "control_scaling": "pca"}, "control_scaling must be one of"),
])
def test_bad_control_scaling_names_the_value(kwargs, match):
    with pytest.raises(ValueError, match=match):
        PolicyConfig(**kwargs)


def test_whitened_pinet_draws_its_noise_independently_per_input_in_input_units():
    spec = PolicySpec(nx=3, nu=4, horizon=5, u_min=(0.0,) * 4, u_max=(5.0,) * 4)
    policy = build_policy(spec, PolicyConfig("pinet", hidden=8, control_scaling="whitened",
                                             planner=PlannerConfig(noise_std=0.7)))
    policy.normalizer.fit(np.random.default_rng(7).normal(0, 1, (100, 3)),
                          _controls(np.random.default_rng(8), 5000))
    h0 = policy.abstract_state(torch.zeros(1, 3))
    eps, _ = policy.sample_costs(h0, torch.zeros(1, 5, 4), 20000,
                                 torch.Generator().manual_seed(0))
    physical = (eps @ policy.normalizer.u_color).reshape(-1, 4).double().numpy()
    np.testing.assert_allclose(np.cov(physical.T), 0.49 * np.eye(4), atol=0.01)
