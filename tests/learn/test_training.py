"""Training schedule (cosine warm restarts, update cap), normalizer fitting, periodic features."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from octoolbox.protocol.tasks import make_task
from octoolbox_learn.config import resolve
from octoolbox_learn.dagger import run, spec_for
from octoolbox_learn.experts import FeedbackExpert
from octoolbox_learn.policies import PolicyConfig, PolicySpec, build_policy, load_policy
from octoolbox_learn.training import TrainConfig, make_optimizer, train

TASK = make_task("cartpole")


def test_cosine_schedule_restarts_each_iteration():
    cfg = TrainConfig(epochs=11, lr=3e-3, lr_min=1e-5)
    assert cfg.learning_rate(0) == pytest.approx(3e-3)
    assert cfg.learning_rate(10) == pytest.approx(1e-5)
    assert cfg.learning_rate(5) == pytest.approx((3e-3 + 1e-5) / 2)
    assert TrainConfig(epochs=5, lr=2e-3).learning_rate(4) == 2e-3  # constant without lr_min
    with pytest.raises(ValueError, match="lr_min must be None or a number in"):
        TrainConfig(lr=1e-3, lr_min=1e-2)


def test_max_steps_caps_the_epochs_of_large_datasets():
    cfg = TrainConfig(epochs=100, batch_size=10, max_steps=50)
    assert cfg.epochs_for(5) == 50  # one batch per epoch
    assert cfg.epochs_for(100) == 5  # ten batches per epoch
    assert cfg.epochs_for(10**6) == 1
    assert TrainConfig(epochs=7).epochs_for(10**6) == 7
    with pytest.raises(ValueError, match="max_steps must be None or a positive integer"):
        TrainConfig(max_steps=0)
    spec = PolicySpec(nx=4, nu=1, horizon=1, u_min=(-1.0,), u_max=(1.0,))
    policy = build_policy(spec, PolicyConfig("fnn"), seed=0)
    examples = {"x": torch.randn(100, 4), "target": torch.randn(100, 1)}
    losses = train(policy, examples, make_optimizer(policy, cfg), cfg, torch.Generator())
    assert len(losses) == 5


def test_spec_takes_the_plants_periodic_states():
    cfg = resolve("cartpole", "swingup", "mpc-fnn")
    spec = spec_for(cfg, TASK)
    assert spec.periodic_states == (1,) and spec.n_features == 5
    assert spec_for(resolve("quad", "circle", "mpc-rnn"), make_task("quad", "circle")
                    ).periodic_states == ()


def test_normalizer_fit_on_initial_states_too_then_fixed(tmp_path):
    def go(n_init, out):
        cfg = resolve("cartpole", "swingup", "mpc-fnn", overrides={"dagger.iterations": 2,
                                                                   "train.epochs": 1,
                                                                   "dagger.episodes": 4,
                                                                   "expert.name": "lqr"})
        cfg = dataclasses.replace(cfg, dagger=dataclasses.replace(
            cfg.dagger, val_episodes=2, normalizer_initial_states=n_init))
        run(cfg, out, task=TASK, expert=FeedbackExpert(TASK, 20), progress=False,
            log=lambda s: None)
        return [load_policy(out / "policies" / f"iter_{i:03d}.pt").normalizer for i in (0, 1)]

    plain, broad = go(0, tmp_path / "a"), go(500, tmp_path / "b")
    for a, b in (plain, broad):  # fitted once, in the first iteration
        torch.testing.assert_close(a.x_scale, b.x_scale)
    # the initial states change the state statistics only
    assert not torch.allclose(broad[0].x_scale, plain[0].x_scale)
    torch.testing.assert_close(broad[0].u_scale, plain[0].u_scale)


def _sensitivity_to_the_input_sequence(noise: float) -> tuple[float, float]:
    """An MPC-FNN trained where the recorded input sequence equals the label (``E = U = a x``,
    so either input explains the label): its output change per unit shift of ``U`` and its
    error on the records, after training with ``sequence_noise_std = noise``."""
    spec = PolicySpec(nx=2, nu=1, horizon=4, u_min=(-10.0,), u_max=(10.0,))
    policy = build_policy(spec, PolicyConfig("mpc-fnn", hidden=32), seed=0)
    gen = torch.Generator().manual_seed(0)
    x = torch.randn(2048, 2, generator=gen)
    E = (x @ torch.tensor([[0.8], [-0.5]])).unsqueeze(1).expand(-1, 4, 1).contiguous()
    policy.normalizer.fit(x.numpy(), E.reshape(-1, 1).numpy())
    examples = {"x": x, "U": E.clone(), "target": E}
    config = TrainConfig(epochs=60, batch_size=128, lr=3e-3, sequence_noise_std=noise)
    train(policy, examples, make_optimizer(policy, config), config, gen)
    with torch.no_grad():
        shift = 0.5
        moved = (policy(x, E + shift) - policy(x, E)).mean().item() / shift
        error = (policy(x, E) - E).square().mean().sqrt().item()
    return moved, error


def test_sequence_noise_teaches_the_policy_to_return_to_the_plan_from_a_drifted_sequence():
    """Outcome: trained on the recorded sequences, the policy follows a shifted input sequence
    (it copies U); trained with the perturbation, it returns to the plan (reads x), at a
    similar error on the records."""
    plain, plain_error = _sensitivity_to_the_input_sequence(0.0)
    noisy, noisy_error = _sensitivity_to_the_input_sequence(1.0)
    assert plain > 0.5, plain
    assert abs(noisy) < 0.25 * plain, (noisy, plain)
    assert noisy_error < 0.1, noisy_error  # the label's std is about 0.94


def test_perturbed_sequences_split_the_variance_between_a_constant_and_white_noise():
    from octoolbox_learn.training import perturbed_sequences

    U = torch.zeros(20_000, 10, 2)
    d = perturbed_sequences(U, 0.6, torch.Generator().manual_seed(0))
    assert d.std().item() == pytest.approx(0.6, rel=0.02)
    constant = d.mean(1)  # the white part averages out over H: var = s^2/2 + s^2/(2 H)
    assert constant.var().item() == pytest.approx(0.18 + 0.018, rel=0.05)
    with pytest.raises(ValueError, match="sequence_noise_std must be a finite number >= 0"):
        TrainConfig(sequence_noise_std=-0.1)


def _step_errors(first_control_weight: float) -> tuple[float, float]:
    """A small MPC-FNN whose labels copy the input sequence except the first control, a
    linear feedback of the state: its RMS error on the first control and on the rest,
    after a short training with ``first_control_weight``."""
    spec = PolicySpec(nx=3, nu=1, horizon=10, u_min=(-10.0,), u_max=(10.0,))
    policy = build_policy(spec, PolicyConfig("mpc-fnn", hidden=8), seed=0)
    gen = torch.Generator().manual_seed(0)
    x = torch.randn(4096, 3, generator=gen)
    U = torch.randn(4096, 10, 1, generator=gen)
    E = U.clone()
    E[:, 0, 0] = x @ torch.tensor([1.0, -0.7, 0.4])
    policy.normalizer.fit(x.numpy(), E.reshape(-1, 1).numpy())
    config = TrainConfig(epochs=6, batch_size=128, lr=3e-3,
                         first_control_weight=first_control_weight)
    train(policy, {"x": x, "U": U, "target": E}, make_optimizer(policy, config), config, gen)
    with torch.no_grad():
        err = (policy(x, U) - E).square()
    return err[:, 0].mean().sqrt().item(), err[:, 1:].mean().sqrt().item()


def test_first_control_weight_trades_the_later_steps_for_the_applied_control():
    """Outcome: with too few updates for both, the uniform loss spends them on the 9 copied
    steps and leaves the first control's feedback poorly fitted (measured: RMS 0.45 against
    0.54 on the rest); weighting the first control turns that around (0.16 against 0.71)."""
    first_plain, rest_plain = _step_errors(1.0)
    first_weighted, rest_weighted = _step_errors(30.0)
    assert first_weighted < 0.6 * first_plain, (first_weighted, first_plain)
    assert rest_weighted > rest_plain, (rest_weighted, rest_plain)


def test_step_weights_have_mean_one_and_the_reactive_policies_refuse_them():
    w = TrainConfig(first_control_weight=10.0).step_weights(20)
    assert w.mean().item() == pytest.approx(1.0) and w[0].item() == pytest.approx(10 * w[1])
    assert TrainConfig().step_weights(20) is None  # the protocol's plain mean
    # the weighted sequence loss, computed by hand
    spec = PolicySpec(nx=2, nu=1, horizon=4, u_min=(-1.0,), u_max=(1.0,))
    policy = build_policy(spec, PolicyConfig("mpc-fnn", hidden=4), seed=0)
    gen = torch.Generator().manual_seed(1)
    batch = {"x": torch.randn(5, 2, generator=gen), "U": torch.randn(5, 4, 1, generator=gen),
             "target": torch.randn(5, 4, 1, generator=gen)}
    w4 = TrainConfig(first_control_weight=3.0).step_weights(4)
    with torch.no_grad():
        err = ((policy(batch["x"], batch["U"]) - batch["target"]) / policy.normalizer.u_scale)
        by_hand = sum(w4[j] * err[:, j].square().mean() for j in range(4)) / 4
        assert policy.loss(batch, w4).item() == pytest.approx(by_hand.item(), rel=1e-6)
    fnn = build_policy(spec, PolicyConfig("fnn", hidden=4), seed=0)
    with pytest.raises(ValueError, match="step weights apply to sequence policies; 'fnn'"):
        fnn.loss({"x": batch["x"], "target": batch["target"][:, 0]}, w4)
    with pytest.raises(ValueError, match="first_control_weight must be a finite number > 0"):
        TrainConfig(first_control_weight=0.0)
