"""DAgger loop: beta schedule, aggregation, atomic save and resume, determinism, learning."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import torch

from octoolbox.protocol.evaluation import evaluate
from octoolbox.protocol.tasks import make_task
from octoolbox_learn.config import resolve
from octoolbox_learn.controllers import PolicyController
from octoolbox_learn.dagger import (
    PROTOCOL_BETAS,
    MixingController,
    RunDirError,
    beta_schedule,
    check_combination,
    run,
    validation_seed,
)
from octoolbox_learn.datasets import Dataset
from octoolbox_learn.experts import FeedbackExpert
from octoolbox_learn.policies import load_policy

TASK = make_task("cartpole")


class Killed(RuntimeError):
    pass


def tiny(policy="mpc-fnn", iterations=3, epochs=3, seed=0, **fields):
    """A small run; ``fields`` are ``SECTION__FIELD=value`` overrides (``__`` for ``.``)."""
    overrides = {"dagger.iterations": iterations, "train.epochs": epochs, "dagger.episodes": 4,
                 "expert.name": "lqr", **{k.replace("__", "."): v for k, v in fields.items()}}
    cfg = resolve("cartpole", "swingup", policy, overrides=overrides, seed=seed)
    return dataclasses.replace(cfg, dagger=dataclasses.replace(cfg.dagger, val_episodes=2))


def go(cfg, out, task=TASK, **kw):
    torch.set_num_threads(1)
    return run(cfg, out, task=task, expert=FeedbackExpert(task, 20), progress=False,
               log=lambda s: None, **kw)


def test_beta_schedule():
    assert beta_schedule(23) == PROTOCOL_BETAS
    assert len(PROTOCOL_BETAS) == 23
    quick = beta_schedule(8)
    assert quick[0] == 1.0 and quick[-1] == 0.0 and list(quick) == sorted(quick, reverse=True)
    assert set(quick) <= set(PROTOCOL_BETAS)
    assert beta_schedule(5, "supervised") == (1.0,) * 5
    with pytest.raises(ValueError, match="positive integer; got 0"):
        beta_schedule(0)


def test_algorithm_policy_combinations():
    check_combination("pinet", "mpc-dagger")
    check_combination("fnn", "dagger")
    check_combination("rnn", "supervised")
    with pytest.raises(ValueError, match="'mpc-dagger' trains sequence policies"):
        check_combination("fnn", "mpc-dagger")
    with pytest.raises(ValueError, match="'dagger' trains reactive"):
        check_combination("mpc-rnn", "dagger")


def test_dataset_aggregation_and_atomic_save(tmp_path):
    d = Dataset.empty(5, 4, 3, 1)
    rng = np.random.default_rng(0)
    for it in range(3):
        new = Dataset(rng.normal(size=(2, 5, 4)).astype(np.float32),
                      rng.normal(size=(2, 5, 3, 1)).astype(np.float32),
                      np.zeros((2, 5, 3, 1), np.float32), np.ones((2, 5), bool),
                      np.full(2, it, np.int32))
        d = d.concat(new)
    assert len(d) == 6 and d.size == 30
    d.save(tmp_path / "d.npz")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.npz"]  # no temporary left
    back = Dataset.load(tmp_path / "d.npz")
    np.testing.assert_array_equal(back.states, d.states)
    assert len(back.upto(1)) == 4
    with pytest.raises(ValueError, match="must start with shape"):
        Dataset(d.states[:1], d.expert, d.learner, d.valid, d.iteration)


def test_mixing_labels_every_state_and_respects_beta(tmp_path):
    res = go(tiny(iterations=2, epochs=1), tmp_path / "r")
    data = Dataset.load(tmp_path / "r" / "dataset.npz")
    assert len(data) == 8 and set(data.iteration) == {0, 1}
    assert data.valid.all()
    # iteration 1 has beta = 0: the learner alone drives, the expert still labels
    assert np.isfinite(data.expert).all()
    assert res.metrics[1]["beta"] == 0.0


class _RecordedDraws:
    """A generator that keeps every batch of uniform draws it hands out."""

    def __init__(self, seed: int) -> None:
        self.rng = np.random.default_rng(seed)
        self.draws: list[np.ndarray] = []

    def random(self, n: int) -> np.ndarray:
        self.draws.append(self.rng.random(n))
        return self.draws[-1]


class _PlusExpert:
    """Plans ``1 + x_0`` at every step: never what :class:`_MinusLearner` applies."""

    def initial_sequence(self, n: int) -> np.ndarray:
        return np.zeros((n, 3, 1))

    def plan_batch(self, X: np.ndarray, U: np.ndarray, t: np.ndarray) -> np.ndarray:
        return np.repeat(1.0 + X[:, None, :1], 3, axis=1)


class _MinusLearner:
    """A reactive learner applying ``-1 - x_0``."""

    kind = "reactive"
    last_input = None

    def reset(self, seeds=None) -> None:
        pass

    def __call__(self, X: np.ndarray, t: np.ndarray) -> np.ndarray:
        return -1.0 - X[:, :1]


@pytest.mark.parametrize("beta", [0.0, 0.4, 1.0])
def test_mixing_applies_whom_the_draws_choose_and_labels_every_state(beta):
    draws = _RecordedDraws(0)
    mixer = MixingController(_PlusExpert(), _MinusLearner(), beta, draws)
    mixer.reset()
    rng = np.random.default_rng(1)
    chose_expert = []
    for step in range(10):
        X = rng.normal(size=(16, 4))
        u = mixer(X, np.full(16, 0.05 * step))
        assert len(draws.draws) == step + 1  # one draw per episode and step
        expert = draws.draws[-1] < beta  # drawn below beta: the expert applies (Alg. 1)
        np.testing.assert_array_equal(u[:, 0], np.where(expert, 1.0 + X[:, 0], -1.0 - X[:, 0]))
        # the expert labels every state, whoever applied the control
        np.testing.assert_array_equal(mixer.records[-1][0], X)
        np.testing.assert_array_equal(mixer.records[-1][1][:, :, 0],
                                      np.repeat(1.0 + X[:, :1], 3, axis=1))
        chose_expert.append(expert)
    chose_expert = np.concatenate(chose_expert)
    if beta in (0.0, 1.0):
        assert (chose_expert == (beta == 1.0)).all()
    else:  # both were applied
        assert chose_expert.any() and not chose_expert.all()


@pytest.mark.parametrize("stage", ["collected", "trained", "dataset-saved"])
def test_kill_and_resume_equals_uninterrupted_run(tmp_path, stage):
    cfg = tiny()
    ref = go(cfg, tmp_path / "ref")

    def kill(s, i):
        if (s, i) == (stage, 1):
            raise Killed

    with pytest.raises(Killed):
        go(cfg, tmp_path / "run", hook=kill)
    lines = (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()
    assert [json.loads(line)["iteration"] for line in lines] == [0]
    res = go(cfg, tmp_path / "run", resume=True)
    a = Dataset.load(tmp_path / "ref" / "dataset.npz")
    b = Dataset.load(tmp_path / "run" / "dataset.npz")
    assert list(b.iteration) == list(a.iteration) == [0] * 4 + [1] * 4 + [2] * 4
    np.testing.assert_array_equal(np.nan_to_num(a.states), np.nan_to_num(b.states))
    np.testing.assert_array_equal(a.expert, b.expert)
    assert [m["loss"] for m in res.metrics] == [m["loss"] for m in ref.metrics]
    lines = (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()
    assert [json.loads(line)["iteration"] for line in lines] == [0, 1, 2]


def test_a_kill_inside_the_commit_resumes_from_the_previous_iteration(tmp_path, monkeypatch):
    """Killed after iteration 1's checkpoint, before its state.pt: iteration 1 is redone."""
    import octoolbox_learn.rundir

    cfg = tiny()
    ref = go(cfg, tmp_path / "ref")
    write_torch = octoolbox_learn.rundir.write_torch

    def dying(path, obj):
        if path.name == "state.pt" and obj["iteration"] == 1:
            raise Killed
        write_torch(path, obj)

    monkeypatch.setattr(octoolbox_learn.rundir, "write_torch", dying)
    with pytest.raises(Killed):
        go(cfg, tmp_path / "run")
    monkeypatch.undo()
    assert (tmp_path / "run" / "policies" / "iter_001.pt").exists()
    assert torch.load(tmp_path / "run" / "state.pt", weights_only=True)["iteration"] == 0
    res = go(cfg, tmp_path / "run", resume=True)
    assert [m["loss"] for m in res.metrics] == [m["loss"] for m in ref.metrics]
    assert res.best_iteration == ref.best_iteration
    for name in ("iter_000.pt", "iter_001.pt", "iter_002.pt"):
        a, b = (torch.load(d / "policies" / name, weights_only=True)["state_dict"]
                for d in (tmp_path / "ref", tmp_path / "run"))
        assert all(torch.equal(a[k], b[k]) for k in a)


def test_resume_refuses_a_different_config(tmp_path):
    go(tiny(iterations=1), tmp_path / "r")
    with pytest.raises(RunDirError, match="dagger.iterations: run dir has 1, requested 2"):
        go(tiny(iterations=2), tmp_path / "r", resume=True)
    with pytest.raises(RunDirError, match="pass --resume"):
        go(tiny(iterations=1), tmp_path / "r")


TIMES = ("seconds", "collect_seconds", "train_seconds")


@pytest.mark.parametrize("policy, extra", [("mpc-rnn", {}),
                                           ("pinet", {"policy__planner__samples": 8})])
def test_seeded_runs_are_identical(tmp_path, policy, extra):
    """(MPC-FNN's are: resuming a killed run reproduces the uninterrupted one bit for bit.)"""
    short = dataclasses.replace(TASK, steps=60, train_steps=60)  # 3 s episodes

    def weights_and_metrics(seed, name):
        res = go(tiny(policy, iterations=2, epochs=2, seed=seed, **extra), tmp_path / name,
                 task=short)
        rows = [{k: v for k, v in m.items() if k not in TIMES} for m in res.metrics]
        return res.policy.state_dict(), rows, Dataset.load(tmp_path / name / "dataset.npz")

    a, b, c = (weights_and_metrics(seed, name) for seed, name in ((0, "a"), (0, "b"), (1, "c")))
    assert a[0].keys() == b[0].keys() == c[0].keys()
    for name in a[0]:
        assert torch.equal(a[0][name], b[0][name]), name  # bit for bit
    assert a[1] == b[1]
    np.testing.assert_array_equal(a[2].expert, b[2].expert)
    learned = [n for n in a[0] if not n.startswith("normalizer.")]
    assert all(not torch.equal(a[0][n], c[0][n]) for n in learned)
    assert [m["loss"] for m in a[1]] != [m["loss"] for m in c[1]]


@pytest.mark.parametrize("policy", ["mpc-fnn", "fnn", "rnn"])
def test_tiny_dagger_run_improves_the_loss(tmp_path, policy):
    from octoolbox_learn.dagger import spec_for
    from octoolbox_learn.policies import build_policy
    from octoolbox_learn.training import evaluate_loss

    cfg = tiny(policy, iterations=1, epochs=40)
    res = go(cfg, tmp_path / "r")
    examples = res.policy.examples(Dataset.load(tmp_path / "r" / "dataset.npz"))
    trained = evaluate_loss(res.policy, examples, 4096)
    # the same network before training: its initial weights, the fitted normalizer
    before = build_policy(spec_for(cfg, TASK), cfg.policy, seed=cfg.seed)
    before.normalizer.load_state_dict(res.policy.normalizer.state_dict())
    untrained = evaluate_loss(before, examples, 4096)
    # the best constant prediction (the labels' mean), in the same units
    target, mask = examples["target"], examples.get("mask")
    mask = torch.ones(target.shape[:-1]) if mask is None else mask
    w = mask.unsqueeze(-1).expand_as(target)
    mean = (target * w).sum(tuple(range(target.dim() - 1))) / w.sum(tuple(range(w.dim() - 1)))
    err = ((target - mean) / res.policy.normalizer.u_scale).square().mean(-1)
    constant = float((err * mask).sum() / mask.sum())
    assert trained < 0.5 * min(untrained, constant), (trained, untrained, constant)


def _check_saved_policies_reproduce_their_validation(run_dir, cfg, task):
    """Every saved iteration's policy, reloaded and flown on the run's validation episodes,
    scores what metrics.jsonl recorded for it, and policy.pt is the best one's."""
    rows = [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]
    for row in rows:
        path = run_dir / "policies" / f"iter_{row['iteration']:03d}.pt"
        cell = evaluate(task, PolicyController(load_policy(path)), None,
                        cfg.dagger.val_episodes, validation_seed(cfg.seed))
        assert cell.success_rate == row["val_success"]  # a fraction
        if row["val_cost"] is None:
            assert cell.successes == 0
        else:
            assert cell.cost_mean == pytest.approx(row["val_cost"], rel=1e-12)
    best = max(rows, key=lambda r: (r["val_success"], -(r["val_cost"] or np.inf)))  # first best
    ckpt = torch.load(run_dir / "policy.pt", weights_only=True)
    assert (ckpt["iteration"], ckpt["val_success"], ckpt["val_cost"]) == (
        best["iteration"], best["val_success"], best["val_cost"])
    saved = torch.load(run_dir / "policies" / f"iter_{best['iteration']:03d}.pt", weights_only=True)
    for name, tensor in saved["state_dict"].items():
        assert torch.equal(ckpt["state_dict"][name], tensor), name


def test_policy_file_reloads_with_weights_only(tmp_path):
    cfg = tiny(iterations=2)
    res = go(cfg, tmp_path / "r")
    ckpt = torch.load(tmp_path / "r" / "policy.pt", weights_only=True)
    assert ckpt["iteration"] == res.best_iteration
    again = load_policy(tmp_path / "r" / "policy.pt")
    assert bool(again.normalizer.fitted)
    X = TASK.sample_initial_states(3, 0)[0]
    np.testing.assert_array_equal(PolicyController(res.policy)(X, np.zeros(3)),
                                  PolicyController(again)(X, np.zeros(3)))
    _check_saved_policies_reproduce_their_validation(tmp_path / "r", cfg, TASK)


@pytest.mark.slow
def test_end_to_end_with_the_mppi_expert(tmp_path):
    cfg = resolve("cartpole", "swingup", "mpc-fnn", overrides={"dagger.iterations": 2,
                                                               "train.epochs": 5,
                                                               "dagger.episodes": 8})
    cfg = dataclasses.replace(cfg, dagger=dataclasses.replace(cfg.dagger, val_episodes=4),
                              expert=dataclasses.replace(cfg.expert, samples=100))
    res = run(cfg, tmp_path / "r", progress=False, log=lambda s: None)
    assert len(res.metrics) == 2
    # the MPPI expert labelled every collected step with a whole feasible sequence (a convex
    # combination of clamped float32 samples: within rounding of the bound)
    data = Dataset.load(tmp_path / "r" / "dataset.npz")
    labels = data.expert[data.valid]
    assert labels.shape == (data.size, 20, 1) and np.isfinite(labels).all()
    assert np.abs(labels).max() <= TASK.plant.u_max[0] * (1 + 1e-6)
    assert res.metrics[0]["collect_success"] == 1.0  # beta = 1: the expert swings all 8 up
    _check_saved_policies_reproduce_their_validation(tmp_path / "r", cfg, TASK)


def _implied_noise(data: Dataset) -> np.ndarray:
    """The control noise that explains each recorded step: x_{t+1} = F(x_t, plan_0 + eps)."""
    model = TASK.plant.discretize(TASK.dt)
    x, u = data.states[:, :-1].reshape(-1, 4), data.expert[:, :-1, 0].reshape(-1, 1)
    x_next = data.states[:, 1:].reshape(-1, 4)
    eps = []
    for xi, ui, xn in zip(x.astype(float), u.astype(float), x_next.astype(float), strict=True):
        if abs(ui[0]) > TASK.plant.u_max[0] - 3.0:  # keep clear of the force bound (clipping)
            continue
        r = xn - np.asarray(model.F(xi, ui, TASK.plant.p)).ravel()
        J = np.asarray(model.F.jacobian()(xi, ui, TASK.plant.p, 0)[1]).reshape(4, 1)
        eps.append(float(J[:, 0] @ r / (J[:, 0] @ J[:, 0])))
    return np.array(eps)


def test_collect_noise_is_added_to_the_applied_controls():
    from octoolbox_learn.dagger import collect, spec_for
    from octoolbox_learn.policies import build_policy

    cfg = tiny(iterations=1, epochs=1)
    learner = PolicyController(build_policy(spec_for(cfg, TASK), cfg.policy, seed=0))
    expert = FeedbackExpert(TASK, 20)
    clean, _ = collect(TASK, expert, learner, 1.0, 8, 0, 0)
    noisy, _ = collect(TASK, expert, learner, 1.0, 8, 0, 0, noise_std=0.5)
    again, _ = collect(TASK, expert, learner, 1.0, 8, 0, 0, noise_std=0.5)
    np.testing.assert_array_equal(noisy.states, again.states)  # seeded
    np.testing.assert_array_equal(clean.states[:, 0], noisy.states[:, 0])  # same initial states
    assert np.abs(_implied_noise(clean)).max() < 1e-3
    eps = _implied_noise(noisy)
    assert eps.size > 150 and abs(eps.mean()) < 0.1 and abs(eps.std() - 0.5) < 0.075


def test_resume_accepts_a_run_started_before_an_option_existed(tmp_path):
    go(tiny(iterations=1), tmp_path / "r")
    path = tmp_path / "r" / "config.json"
    saved = json.loads(path.read_text())
    for key in ("collect_noise_std", "state_bound", "normalizer_relative_floor",
                "collect_x0_axes"):
        del saved["dagger"][key]  # as written before these options were added
    path.write_text(json.dumps(saved))
    go(tiny(iterations=1), tmp_path / "r", resume=True)  # same config: accepted, nothing redone
    saved["dagger"]["collect_noise_std"] = 0.5  # a recorded non-default value is a difference
    path.write_text(json.dumps(saved))
    with pytest.raises(RunDirError, match="collect_noise_std: run dir has 0.5, requested 0.0"):
        go(tiny(iterations=1), tmp_path / "r", resume=True)


def test_collect_x0_offset_moves_initial_positions_inside_the_ball():
    from octoolbox_learn.dagger import collect, spec_for
    from octoolbox_learn.policies import build_policy

    task = make_task("quad", "circle")
    from octoolbox_learn.experts import make_expert

    cfg = resolve("quad", "fig8", "mpc-rnn", overrides={"dagger.iterations": 1, "train.epochs": 1,
                                                        "dagger.episodes": 4})
    learner = PolicyController(build_policy(spec_for(cfg, task), cfg.policy, seed=0))
    short = dataclasses.replace(task, train_steps=2)
    expert = make_expert(short, cfg.expert, 16)
    plain, _ = collect(short, expert, learner, 1.0, 16, 0, 0)
    moved, _ = collect(short, expert, learner, 1.0, 16, 0, 0, x0_offset=0.5)
    offsets = moved.states[:, 0, :3] - plain.states[:, 0, :3]
    r = np.linalg.norm(offsets, axis=1)
    assert r.max() <= 0.5 + 1e-6 and r.min() > 0
    np.testing.assert_array_equal(moved.states[:, 0, 3:], plain.states[:, 0, 3:])
    # along z only: the horizontal positions stay, the heights spread over [-0.5, 0.5] m
    vertical, _ = collect(short, expert, learner, 1.0, 16, 0, 0, x0_offset=0.5, x0_axes="z")
    dz = vertical.states[:, 0, :3] - plain.states[:, 0, :3]
    np.testing.assert_array_equal(dz[:, :2], 0.0)
    assert np.abs(dz[:, 2]).max() <= 0.5 and (dz[:, 2] > 0).any() and (dz[:, 2] < 0).any()
    np.testing.assert_array_equal(vertical.states[:, 0, 3:], plain.states[:, 0, 3:])
    assert cfg.dagger.collect_x0_offset == 0.5  # the quick preset's, fig-8 MPC-RNN only
    assert resolve("quad", "circle", "mpc-rnn").dagger.collect_x0_offset == 0.0
    with pytest.raises(ValueError, match="collect_x0_offset must be a number >= 0"):
        dataclasses.replace(cfg.dagger, collect_x0_offset=-1.0)
    with pytest.raises(ValueError, match="collect_x0_axes must be one of 'xyz', 'xy', 'z'; "
                                         "got 'x'"):
        dataclasses.replace(cfg.dagger, collect_x0_axes="x")
    along_z = resolve("quad", "circle", "pinet", overrides={"dagger.collect_x0_offset": 0.25,
                                                            "dagger.collect_x0_axes": "z"})
    assert along_z.dagger.collect_x0_axes == "z"
    # the quick preset's quadcopter PI-Nets: two planning iterations; the circle's offsets along
    # z, per-rotor scales and the clock's expert; the figure-of-8's offsets in the ball, whitened
    # controls and the expert timed by the path; the cart-pole's none of these
    circle, fig8 = resolve("quad", "circle", "pinet"), resolve("quad", "fig8", "pinet")
    assert (circle.dagger.collect_x0_offset, circle.dagger.collect_x0_axes) == (0.25, "z")
    assert (fig8.dagger.collect_x0_offset, fig8.dagger.collect_x0_axes) == (0.5, "xyz")
    assert circle.policy.planner.iterations == fig8.policy.planner.iterations == 2
    assert (circle.policy.control_scaling, fig8.policy.control_scaling) == ("diagonal", "whitened")
    assert (circle.expert.reference_timing, fig8.expert.reference_timing) == ("clock", "path")
    swingup = resolve("cartpole", "swingup", "pinet")
    assert swingup.policy.planner.iterations == 1 and swingup.dagger.collect_x0_offset == 0.0
    assert resolve("quad", "fig8", "pinet", "paper", algo="mpc-dagger").expert.reference_timing \
        == "clock"
    # turning the preset's offsets off leaves the default axes, the config of a run without
    offsets_off = resolve("quad", "circle", "pinet",
                          overrides={"dagger.collect_x0_offset": 0}).dagger
    assert (offsets_off.collect_x0_offset, offsets_off.collect_x0_axes) == (0.0, "xyz")
    paper = resolve("quad", "circle", "pinet", "paper", algo="mpc-dagger")
    assert paper.dagger.collect_x0_offset == 0
    # a task without position states (Task.position_indices = ()) refuses an offset by name
    no_positions = dataclasses.replace(short, position_indices=())
    with pytest.raises(ValueError, match="x0_offset=0.5 m needs a task with position states"):
        collect(no_positions, expert, learner, 1.0, 16, 0, 0, x0_offset=0.5)


def test_collect_pads_a_batch_whose_every_episode_diverged():
    """Every episode stopped at its first step (non-finite expert input): the records still span
    the episode length, all invalid (a NaN label is no label), and aggregate with other
    iterations' data."""
    from octoolbox_learn.dagger import collect, spec_for
    from octoolbox_learn.policies import build_policy

    class Broken(FeedbackExpert):
        def plan_batch(self, X, U_init, t):
            return np.full_like(super().plan_batch(X, U_init, t), np.nan)

    cfg = tiny(iterations=1, epochs=1)
    learner = PolicyController(build_policy(spec_for(cfg, TASK), cfg.policy, seed=0))
    data, result = collect(TASK, Broken(TASK, 20), learner, 1.0, 4, 0, 0)
    assert data.valid.shape == (4, TASK.train_steps) and not data.valid.any()
    assert result.successes == 0
    empty = Dataset.empty(TASK.train_steps, 4, 20, 1)
    assert empty.concat(data).size == 0


def test_pinet_trained_with_two_planning_iterations_keeps_them_as_its_default(tmp_path):
    """``policy.planner.iterations`` is PI-Net's U in training, stored in
    the checkpoint, and so the U a loaded policy plans with unless told otherwise."""
    from octoolbox_learn.policies import load_policy

    cfg = tiny("pinet", iterations=1, epochs=1, policy__planner__samples=8,
               policy__planner__iterations=2)
    assert cfg.policy.planner.iterations == 2
    go(cfg, tmp_path / "r", task=dataclasses.replace(TASK, steps=20, train_steps=20))
    policy = load_policy(tmp_path / "r" / "policy.pt")
    assert policy.config.planner.iterations == 2
    xn = policy.normalizer.state(torch.zeros(1, policy.spec.nx))
    Un = torch.zeros(1, policy.spec.horizon, policy.spec.nu)
    eps = torch.zeros(1, 8, policy.spec.horizon, policy.spec.nu)
    with pytest.raises(ValueError, match="noise must hold 2 tensors"):
        policy.plan_normalized(xn, Un, noise=[eps])
    # two calls of one iteration each, with the same draws, are the default's two iterations
    gen = [torch.randn(1, 8, policy.spec.horizon, policy.spec.nu) for _ in range(2)]
    once = policy.plan_normalized(xn, policy.plan_normalized(xn, Un, noise=gen[:1],
                                                             iterations=1),
                                  noise=gen[1:], iterations=1)
    torch.testing.assert_close(policy.plan_normalized(xn, Un, noise=gen), once)
