"""DAgger / MPC-DAgger against independent truths: an LQR gain, Alg. 2's pairing, beta.

Also the run-directory and dimension errors of the issue's bad-input list.
"""

from __future__ import annotations

import dataclasses

import casadi as ca
import control
import numpy as np
import pytest
import torch

from octoolbox import Plant
from octoolbox.protocol.tasks import Task, make_task
from octoolbox_learn.config import resolve
from octoolbox_learn.controllers import PolicyController
from octoolbox_learn.dagger import MixingController, RunDirError, collect, run, spec_for
from octoolbox_learn.experts import FeedbackExpert
from octoolbox_learn.policies import build_policy

CARTPOLE = make_task("cartpole")
LINEAR_DT = 0.05


def _linear_task() -> Task:
    """A damped oscillator ``x1' = x2, x2' = -x1 - 0.5 x2 + u`` with a quadratic metric."""
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u", 1)
    plant = Plant.from_expressions(x=x, u=u, xdot=ca.vertcat(x[1], -x[0] - 0.5 * x[1] + u[0]),
                                   u_min=[-50.0], u_max=[50.0], name="oscillator")

    def sampler(rng, n):
        return rng.uniform(-1.0, 1.0, size=(n, 2)), np.zeros(n)

    return Task(name="regulate", plant=plant, cost=None, dt=LINEAR_DT, steps=40, train_steps=40,
                reference_fn=lambda times: np.zeros((np.atleast_1d(times).size, 0)),
                sampler=sampler, metric_fn=lambda X: float(np.sum(np.asarray(X) ** 2) * LINEAR_DT),
                nominal_x0=np.array([1.0, 0.0]))


def test_dagger_fnn_learns_the_lqr_gain(tmp_path):
    task = _linear_task()
    plant = task.plant
    sys = plant.linearize(np.zeros(2), np.zeros(1), dt=LINEAR_DT)
    K, _, _ = control.dlqr(sys.A, sys.B, np.eye(2), 0.1 * np.eye(1))  # the truth
    expert = FeedbackExpert(task, 20, gain=K)
    cfg = resolve("cartpole", "swingup", "fnn", algo="dagger", overrides={"dagger.iterations": 4,
                                                                          "train.epochs": 150,
                                                                          "dagger.episodes": 32,
                                                                          "expert.name": "lqr"})
    cfg = dataclasses.replace(cfg, dagger=dataclasses.replace(cfg.dagger, val_episodes=4),
                              train=dataclasses.replace(cfg.train, batch_size=128, lr=3e-3))
    torch.set_num_threads(1)
    result = run(cfg, tmp_path / "r", task=task, expert=expert, progress=False,
                 log=lambda s: None)
    policy = result.policy
    x = torch.zeros(1, 2, requires_grad=True)
    (jac,) = torch.autograd.grad(policy(x).sum(), x)
    learned = -jac.numpy()  # u = -K x
    assert np.linalg.norm(learned - K) / np.linalg.norm(K) < 0.05, (learned, K)


def assert_shifted_and_padded(warm: np.ndarray, plan: np.ndarray) -> None:
    """``warm (B, H, nu)`` is ``plan (B, H, nu)`` one step ahead, its last control repeated."""
    H = plan.shape[1]
    np.testing.assert_allclose(warm[:, :H - 1], plan[:, 1:], rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(warm[:, H - 1], plan[:, H - 1], rtol=1e-5, atol=1e-5)


def _mpc_fnn_learner(seed: int = 0) -> PolicyController:
    cfg = resolve("cartpole", "swingup", "mpc-fnn", overrides={"dagger.episodes": 6,
                                                               "expert.name": "lqr"})
    policy = build_policy(spec_for(cfg, CARTPOLE), cfg.policy, seed=seed)
    rng = np.random.default_rng(seed)
    policy.normalizer.fit(rng.normal(size=(50, 4)), rng.normal(size=(50, 1)) * 3 + 1.0)
    return PolicyController(policy)


def test_mpc_dagger_pairs_the_learners_own_sequence_with_the_experts_plan():
    learner = _mpc_fnn_learner()
    expert = FeedbackExpert(CARTPOLE, 20)
    data, _ = collect(CARTPOLE, expert, learner, beta=0.5, episodes=6, iteration=0, seed=3)
    # both start from the expert's initial guess (Alg. 2), not the learner's fitted mean
    np.testing.assert_array_equal(data.learner[:, 0], expert.initial_sequence(6))
    policy = learner.policy
    for k in range(5):
        x = torch.as_tensor(data.states[:, k])
        with torch.no_grad():
            out = learner._clamp(policy(x, torch.as_tensor(data.learner[:, k])))
        # the next input is the learner's own output, shifted and padded
        assert_shifted_and_padded(data.learner[:, k + 1], out.numpy())
        # the label is the expert's plan from the visited state
        plan = expert.plan_batch(data.states[:, k].astype(float), data.learner[:, k],
                                 np.zeros(6))
        np.testing.assert_allclose(data.expert[:, k], plan, rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("beta", [0.0, 0.3, 1.0])
def test_empirical_mixing_rate_follows_beta(beta):
    expert = FeedbackExpert(CARTPOLE, 20)
    learner = _mpc_fnn_learner()
    mixer = MixingController(expert, learner, beta, np.random.default_rng(1))
    mixer.reset(list(range(64)))
    rng = np.random.default_rng(2)
    used_expert = []
    for _ in range(60):
        X = rng.normal(size=(64, 4))
        u = mixer(X, np.zeros(64))
        plan, learned = mixer.records[-1][1][:, 0], learner.last_output[:, 0]
        assert np.all(np.isclose(u, plan) | np.isclose(u, learned))
        distinct = ~np.isclose(plan, learned).ravel()
        used_expert.append(np.isclose(u, plan).ravel()[distinct])
    rate = np.concatenate(used_expert).mean()
    assert abs(rate - beta) < 0.03, rate  # 3840 draws: 4.5 standard deviations at beta=0.3


def test_resume_of_a_missing_run_directory_is_refused(tmp_path):
    cfg = resolve("cartpole", "swingup", "fnn", overrides={"dagger.iterations": 1,
                                                           "train.epochs": 1, "dagger.episodes": 2,
                                                           "expert.name": "lqr"})
    with pytest.raises(RunDirError, match="nothing to resume: .* holds no run"):
        run(cfg, tmp_path / "none", resume=True, task=CARTPOLE, progress=False,
            log=lambda s: None)
    assert not (tmp_path / "none").exists()


@pytest.mark.parametrize("resume", [False, True])
def test_a_foreign_directory_is_refused_and_left_untouched(tmp_path, resume):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("not a run")
    cfg = resolve("cartpole", "swingup", "fnn", overrides={"dagger.iterations": 1,
                                                           "train.epochs": 1, "dagger.episodes": 2,
                                                           "expert.name": "lqr"})
    with pytest.raises(RunDirError, match="notes.txt|holds no run"):
        run(cfg, out, resume=resume, task=CARTPOLE, progress=False, log=lambda s: None)
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt"]


def test_a_policy_for_another_plant_names_the_dimensions():
    learner = _mpc_fnn_learner()
    with pytest.raises(ValueError, match=r"built for a plant with 4 states: .* got \(3, 12\)"):
        learner(np.zeros((3, 12)))


def test_first_iteration_records_the_learner_with_its_fitted_normalizer(tmp_path):
    cfg = resolve("cartpole", "swingup", "mpc-fnn", overrides={"dagger.iterations": 1,
                                                               "train.epochs": 1,
                                                               "dagger.episodes": 4,
                                                               "expert.name": "lqr"})
    torch.set_num_threads(1)
    expert = FeedbackExpert(CARTPOLE, 20)
    result = run(cfg, tmp_path / "r", task=CARTPOLE, expert=expert, progress=False,
                 log=lambda s: None)
    from octoolbox_learn.datasets import Dataset

    data = Dataset.load(tmp_path / "r" / "dataset.npz")
    # the initial network (same seed) with the normalizer the run fitted (buffers, not trained)
    initial = build_policy(spec_for(cfg, CARTPOLE), cfg.policy, seed=cfg.seed)
    initial.normalizer.load_state_dict(result.policy.normalizer.state_dict())
    controller = PolicyController(initial)
    controller.warm_start(data.learner[:, 0])
    controller(data.states[:, 0].astype(float))
    assert_shifted_and_padded(data.learner[:, 1], controller.last_output)
