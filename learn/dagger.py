"""The imitation loop: vanilla DAgger (Alg. 1), MPC-DAgger (Alg. 2) and the supervised baseline.

:func:`run` trains one policy as a :class:`RunConfig` says, resumably;
:func:`collect` rolls out one iteration's episodes. One loop serves every
algorithm, expert and policy. Iteration ``i`` with mixing probability
``beta_i``:

1. Roll out ``episodes`` training episodes as one batch: at each step and
   in each episode, query the expert (warm-started with its own previous
   plan, shifted and padded) and the learner (warm-started with its own
   previous output, Alg. 2; or its carried hidden state), and apply the
   expert's first control with probability ``beta_i`` (a seeded draw per
   episode and step), else the learner's. Every visited state is labelled
   with the expert's sequence. Learner and expert start every episode from
   the expert's initial guess.
2. Aggregate the episodes into the dataset. The first collection also fits
   the policy's normalization; a sequence learner's records of that
   collection are then taken again with the fitted normalization (at
   ``beta = 1`` the learner never acts, so the same seeds replay the same
   episodes).
3. Train the policy on the whole aggregated dataset (minibatch Adam,
   continuing from the previous iteration's weights and optimizer state).
4. Score the policy alone on fixed held-out validation episodes; the
   returned policy is the best iteration by (success rate, then mean cost).

The algorithms differ only in the beta schedule and in which policies they
accept: ``mpc-dagger`` trains sequence policies, ``dagger`` reactive and
recurrent ones, ``supervised`` any policy with ``beta = 1`` throughout
(expert-visited states only).

The run directory (``config.json``, ``dataset.npz``, ``state.pt``,
``policies/``, ``policy.pt``, ``metrics.jsonl``) is :class:`octoolbox_learn.rundir.RunDir`:
:func:`run` opens it, resumes from its last commit, and commits each iteration
atomically, so a run killed at any moment resumes from its last completed
iteration: data of a half-finished iteration is dropped (by its tag) and
recollected identically, because every random draw of iteration ``i`` comes
from a seed derived from ``(seed, i)``.
"""

from __future__ import annotations

import dataclasses
import json
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm.auto import tqdm

from octoolbox.controllers import BatchController, RecedingHorizon
from octoolbox.protocol.evaluation import CellResult, evaluate, position_offsets, score
from octoolbox.protocol.perturbations import OFFSET_AXES
from octoolbox.protocol.tasks import make_task
from octoolbox.simulation import simulate_batch
from octoolbox_learn.controllers import PolicyController, policy_inputs
from octoolbox_learn.datasets import Dataset
from octoolbox_learn.experts import ExpertConfig, SequenceExpert, make_expert
from octoolbox_learn.names import ALGORITHMS
from octoolbox_learn.policies import Policy, PolicyConfig, PolicySpec, build_policy, policy_kind
from octoolbox_learn.policies.pinet import pop_rollout_paths
from octoolbox_learn.rundir import RunDir, RunDirError  # noqa: F401 - run raises RunDirError
from octoolbox_learn.training import TrainConfig, make_optimizer, train

PROTOCOL_BETAS = (
    1.0, 0.8, 0.7, 0.6, 0.5, 0.45, 0.4, 0.35, 0.30, 0.25, 0.2, 0.18, 0.16, 0.14, 0.12, 0.10,
    0.08, 0.06, 0.04, 0.02, 0.0, 0.0, 0.0,
)
_VALIDATION_STREAM = 10**6  # seed-sequence key of the validation episodes
_NORMALIZER_STREAM = 10**6 + 1  # ... of the initial states the normalizer is fitted on


# ============================================================================ configuration
def default_algorithm(policy: str) -> str:
    """``mpc-dagger`` for sequence policies, ``dagger`` for reactive and recurrent ones."""
    return "mpc-dagger" if policy_kind(policy) == "sequence" else "dagger"


def check_combination(policy: str, algo: str) -> None:
    """Raise ``ValueError`` if ``algo`` cannot train ``policy``."""
    if algo not in ALGORITHMS:
        raise ValueError(f"unknown algo {algo!r}; allowed: {', '.join(map(repr, ALGORITHMS))}")
    kind = policy_kind(policy)
    if algo == "mpc-dagger" and kind != "sequence":
        raise ValueError(
            f"algo 'mpc-dagger' trains sequence policies (pinet, mpc-rnn, mpc-fnn); "
            f"{policy!r} is {kind}: use 'dagger' or 'supervised'"
        )
    if algo == "dagger" and kind == "sequence":
        raise ValueError(
            f"algo 'dagger' trains reactive policies (rnn, fnn); {policy!r} is a sequence "
            f"policy: use 'mpc-dagger' or 'supervised'"
        )


def beta_schedule(iterations: int, algo: str = "mpc-dagger") -> tuple[float, ...]:
    """One beta per iteration.

    ``supervised``: all 1. Otherwise the protocol's 23 values for 23 iterations,
    and for any other count the protocol schedule resampled at evenly spaced
    positions (first 1.0, last 0.0 when ``iterations >= 2``).
    """
    if not isinstance(iterations, (int, np.integer)) or iterations < 1:
        raise ValueError(f"iterations must be a positive integer; got {iterations!r}")
    if algo == "supervised":
        return (1.0,) * iterations
    if iterations == 1:
        return (PROTOCOL_BETAS[0],)
    last = len(PROTOCOL_BETAS) - 1
    idx = np.rint(np.linspace(0, last, iterations)).astype(int)
    return tuple(float(PROTOCOL_BETAS[i]) for i in idx)


@dataclasses.dataclass(frozen=True)
class DaggerConfig:
    """The imitation algorithm.

    Attributes
    ----------
    algo : str
        ``"mpc-dagger"``, ``"dagger"`` or ``"supervised"``.
    iterations : int
        DAgger iterations (protocol: 23).
    episodes : int
        Training episodes per iteration, run as one batch (protocol: 64).
    val_episodes : int
        Held-out validation episodes (test length), the same every iteration.
    normalizer_initial_states : int
        Draws from the task's initial-state distribution added to the first
        dataset's states when the normalizer is fitted (0: the first dataset
        only). The normalizer stays fixed after the first iteration.
    normalizer_relative_floor : float
        Each normalizer scale is at least this fraction of the largest one
        (:meth:`octoolbox_learn.policies.base.Normalizer.fit`; 0: only the absolute floor).
    state_bound : float or None
        Episodes collected after the normalizer is fitted end (the rest of the
        episode is dropped from the data) at the first state with a normalized
        feature beyond this many scales: a learner that has flown off has left
        the region where the expert's labels teach anything, and such states
        dominate the loss. None keeps every finite state.
    collect_noise_std : float
        Standard deviation of Gaussian noise added to every applied control
        while collecting (noise injection as in DART, Laskey et al. 2017), in
        the plant's input units; the expert labels the visited states as
        usual. 0 is the paper's protocol.
    collect_x0_offset : float
        Radius [m] of a random initial-position offset of every collected
        episode, uniform inside the ball (plants whose first three states are a
        position; the quadcopter), so that the data show recoveries onto the
        reference; 0 is the paper's protocol (episodes start on the curve).
    collect_x0_axes : str
        The position axes those offsets move along
        (``octoolbox.protocol.perturbations.OFFSET_AXES``): ``"xyz"`` the ball, ``"xy"`` the
        horizontal disc, ``"z"`` the vertical segment.
    """

    algo: str
    iterations: int = 23
    episodes: int = 64
    val_episodes: int = 32
    normalizer_initial_states: int = 0
    normalizer_relative_floor: float = 0.0
    state_bound: float | None = None
    collect_noise_std: float = 0.0
    collect_x0_offset: float = 0.0
    collect_x0_axes: str = "xyz"

    def __post_init__(self) -> None:
        if self.algo not in ALGORITHMS:
            allowed = ", ".join(map(repr, ALGORITHMS))
            raise ValueError(f"unknown algo {self.algo!r}; allowed: {allowed}")
        for name in ("iterations", "episodes", "val_episodes"):
            v = getattr(self, name)
            if not isinstance(v, (int, np.integer)) or v < 1:
                raise ValueError(f"DaggerConfig.{name} must be a positive integer; got {v!r}")
        v = self.normalizer_initial_states
        if not isinstance(v, (int, np.integer)) or v < 0:
            raise ValueError(
                f"DaggerConfig.normalizer_initial_states must be an integer >= 0; got {v!r}"
            )
        v = self.normalizer_relative_floor
        if not isinstance(v, (int, float)) or not 0.0 <= v <= 1.0:
            raise ValueError(f"DaggerConfig.normalizer_relative_floor must be in [0, 1]; got {v!r}")
        for name in ("collect_noise_std", "collect_x0_offset"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not 0.0 <= v < np.inf:
                raise ValueError(f"DaggerConfig.{name} must be a number >= 0; got {v!r}")
        if self.collect_x0_axes not in OFFSET_AXES:
            allowed = ", ".join(map(repr, OFFSET_AXES))
            raise ValueError(f"DaggerConfig.collect_x0_axes must be one of {allowed}; got "
                             f"{self.collect_x0_axes!r}")
        if not self.collect_x0_offset:  # no offsets: the axes move nothing
            object.__setattr__(self, "collect_x0_axes", "xyz")
        v = self.state_bound
        if v is not None and (not isinstance(v, (int, float)) or not v > 0 or not np.isfinite(v)):
            raise ValueError(f"DaggerConfig.state_bound must be None or a number > 0; got {v!r}")

    @property
    def betas(self) -> tuple[float, ...]:
        return beta_schedule(self.iterations, self.algo)


CONFIG_FORMAT = 2
"""``config.json``'s format: 2 nests the planner as ``policy.planner`` (1, no key: flat)."""


@dataclasses.dataclass(frozen=True)
class RunConfig:
    """Everything that defines an imitation run (``config.json``): the plant and task as
    registered (:func:`octoolbox.protocol.tasks.make_task`), the preset it was resolved from
    (:func:`octoolbox_learn.config.resolve`), the seed, the device and one record per concern."""

    plant: str
    task: str
    preset: str
    seed: int
    device: str
    policy: PolicyConfig
    expert: ExpertConfig
    dagger: DaggerConfig
    train: TrainConfig

    def __post_init__(self) -> None:
        check_combination(self.policy.name, self.dagger.algo)
        if policy_kind(self.policy.name) != "sequence":
            for name, default in (("sequence_noise_std", 0.0), ("first_control_weight", 1.0)):
                if getattr(self.train, name) != default:
                    raise ValueError(f"train.{name} applies to the MPC-type policies (pinet, "
                                     f"mpc-rnn, mpc-fnn) only; got policy "
                                     f"{self.policy.name!r}")

    def to_dict(self) -> dict[str, Any]:
        """The configuration as ``config.json`` holds it (plain JSON types: tuples are lists),
        with ``"format"``: :data:`CONFIG_FORMAT`."""
        return {"format": CONFIG_FORMAT, **json.loads(json.dumps(dataclasses.asdict(self)))}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> RunConfig:
        """The configuration of a ``config.json`` of any format (no ``"format"`` key: 1,
        the planner's settings flat in ``policy``; :meth:`PolicyConfig.from_dict`)."""
        return cls(
            **{k: d[k] for k in ("plant", "task", "preset", "seed", "device")},
            policy=PolicyConfig.from_dict(d["policy"]),
            expert=ExpertConfig(**d["expert"]),
            dagger=DaggerConfig(**d["dagger"]),
            train=TrainConfig(**d["train"]),
        )


# ============================================================================ collection
class MixingController(RecedingHorizon, BatchController):
    """Batch controller that mixes expert and learner and records the labels (Alg. 1/2).

    The expert runs receding-horizon (:class:`~octoolbox.controllers.base.RecedingHorizon`,
    warm-started with its own previous plan); the learner keeps its own warm start.

    Parameters
    ----------
    expert : SequenceExpert
    learner : PolicyController
    beta : float
        Probability of applying the expert's control, per episode and step.
    rng : numpy.random.Generator
        Source of the mixing draws.
    progress : callable, optional
        Called with 1 after every step.
    """

    def __init__(
        self,
        expert: SequenceExpert,
        learner: PolicyController,
        beta: float,
        rng: np.random.Generator,
        progress: Callable[[int], None] | None = None,
    ) -> None:
        self.expert = expert
        self.learner = learner
        self.beta = float(beta)
        self.rng = rng
        self.progress = progress
        self.records: list[tuple[np.ndarray, np.ndarray, np.ndarray | None]] = []
        self.U = None
        self._plan: np.ndarray | None = None

    def reset(self, seeds: Any = None) -> None:
        self.records = []
        self.U = None
        self.learner.reset(seeds)

    def first_warm_start(self, X: np.ndarray) -> np.ndarray:
        U = self.expert.initial_sequence(X.shape[0])
        if self.learner.kind == "sequence":
            # Alg. 2: learner and expert start from the same initial guess. (The
            # learner's own default, the fitted mean control, is 0 before the
            # normalizer is fitted: 0 N of thrust on the quadcopter, 23 control scales
            # from hover, which a PI-Net update, a reweighting of small perturbations
            # of its input, cannot leave.)
            self.learner.warm_start(U)
        return U

    def solve(self, X: np.ndarray, U: np.ndarray, t: Any) -> np.ndarray:
        self._plan = self.expert.plan_batch(X, U, t)
        return self._plan

    def __call__(self, X: np.ndarray, t: np.ndarray) -> np.ndarray:
        u_expert = self.step(X, t)
        u_learner = self.learner(X, t)
        self.records.append((X.copy(), self._plan, self.learner.last_input,
                             np.broadcast_to(np.asarray(t, float), X.shape[:1]).copy()))
        use_expert = self.rng.random(X.shape[0]) < self.beta
        if self.progress is not None:
            self.progress(1)
        return np.where(use_expert[:, None], u_expert, u_learner)


def collect(
    task: Any,
    expert: SequenceExpert,
    learner: PolicyController,
    beta: float,
    episodes: int,
    iteration: int,
    seed: int,
    progress: Callable[[int], None] | None = None,
    noise_std: float = 0.0,
    x0_offset: float = 0.0,
    x0_axes: str = "xyz",
) -> tuple[Dataset, CellResult]:
    """Roll out ``episodes`` training episodes of iteration ``iteration`` as one batch.

    Returns the new episodes (tagged ``iteration``) and their protocol score
    (:func:`octoolbox.protocol.evaluation.score`; ``success_rate`` a fraction).
    ``noise_std`` is added to every applied control (input units); ``x0_offset``
    [m] moves every initial position by a random offset inside that ball (disc, segment:
    ``x0_axes``, a key of ``octoolbox.protocol.perturbations.OFFSET_AXES``).
    """
    s_x0, s_mix, s_expert, s_learner, s_noise, s_offset = _iteration_seeds(
        seed, iteration).spawn(6)
    X0, t0 = task.sample_initial_states(episodes, np.random.default_rng(s_x0))
    if x0_offset > 0:
        if not task.position_indices:
            raise ValueError(f"x0_offset={x0_offset} m needs a task with position states "
                             f"(Task.position_indices); task {task.name!r} has none")
        X0 = X0.copy()
        X0[:, list(task.position_indices)] += position_offsets(
            episodes, x0_offset, np.random.default_rng(s_offset), OFFSET_AXES[x0_axes],
            inside=True)
    expert.reset(int(s_expert.generate_state(1)[0] % 2**31))
    mixer = MixingController(expert, learner, beta, np.random.default_rng(s_mix), progress)
    mixer.reset([int(s) for s in s_learner.generate_state(episodes)])
    batch = simulate_batch(task.plant, mixer, X0, task.train_steps, task.dt, t0=t0,
                           noise_std=noise_std,
                           seeds=[int(s) for s in s_noise.generate_state(episodes)])
    # the learner's inputs: the states, then (reference_preview) the previewed reference
    states = policy_inputs(learner.policy, task, np.stack([r[0] for r in mixer.records], 1),
                           np.stack([r[3] for r in mixer.records], 1))
    plans = np.stack([r[1] for r in mixer.records], 1)
    if mixer.records[0][2] is None:
        learner_in = np.zeros_like(plans)
    else:
        learner_in = np.stack([r[2] for r in mixer.records], 1)
    T = states.shape[1]
    # a record teaches only with a finite state and a finite expert plan
    valid = np.all(np.isfinite(batch.states[:, :T]), axis=2) & np.isfinite(plans).all((2, 3))
    # a batch whose every episode diverged stops early: pad to the episode length, invalid
    pad = task.train_steps - T
    data = Dataset(
        _pad_steps(np.where(valid[..., None], states, np.nan), pad, np.nan).astype(np.float32),
        _pad_steps(plans, pad, 0.0).astype(np.float32),
        _pad_steps(learner_in, pad, 0.0).astype(np.float32),
        _pad_steps(valid, pad, False),
        np.full(episodes, iteration, np.int32),
    )
    return data, score(task, batch, "collect")


def _pad_steps(a: np.ndarray, pad: int, value: Any) -> np.ndarray:
    """``a (E, T, ...)`` with ``pad`` more steps of ``value`` on axis 1."""
    if pad <= 0:
        return a
    return np.concatenate([a, np.full((a.shape[0], pad, *a.shape[2:]), value, a.dtype)], 1)


def in_bounds(normalizer: Any, states: np.ndarray, bound: float) -> np.ndarray:
    """``(E, T)``: whether every normalized feature of ``states (E, T, nx)`` is within ``bound``.

    Non-finite states are out of bounds.
    """
    finite = np.isfinite(states).all(-1)
    with torch.no_grad():
        z = normalizer.state(torch.as_tensor(np.where(finite[..., None], states, 0.0))
                             .to(normalizer.x_mean))
    return finite & (z.abs() <= bound).all(-1).cpu().numpy()


def _iteration_seeds(seed: int, iteration: int) -> np.random.SeedSequence:
    return np.random.SeedSequence([int(seed), int(iteration)])


def _int_seed(ss: np.random.SeedSequence) -> int:
    return int(ss.generate_state(1)[0] % 2**31)


def validation_seed(seed: int) -> int:
    """The evaluation seed of a run's validation episodes (one per run, every iteration).

    ``octoolbox.protocol.evaluation.evaluate(task, PolicyController(policy, task=task), None,
    config.dagger.val_episodes, validation_seed(config.seed))`` reproduces the
    ``val_success`` / ``val_cost`` that a run recorded for ``policy``.
    """
    return _int_seed(np.random.SeedSequence([int(seed), _VALIDATION_STREAM]))


# ============================================================================ the run
@dataclasses.dataclass(frozen=True)
class RunResult:
    """What :func:`run` returns: the best policy and the per-iteration metrics."""

    policy: Policy
    best_iteration: int
    metrics: list[dict[str, Any]]
    out: Path


def spec_for(config: RunConfig, task: Any) -> PolicySpec:
    """The policy's signature for ``task`` at the expert's horizon (with the reference
    rows of ``config.policy.reference_preview`` in its inputs)."""
    return PolicySpec.from_task(task, config.expert.horizon, config.policy.reference_preview)


def run(
    config: RunConfig,
    out: str | os.PathLike,
    resume: bool = False,
    *,
    task: Any = None,
    expert: SequenceExpert | None = None,
    progress: bool = True,
    hook: Callable[[str, int], None] | None = None,
    log: Callable[[str], None] | None = None,
) -> RunResult:
    """Run (or resume) imitation learning as configured; files under ``out``.

    Parameters
    ----------
    config : RunConfig
    out : path
        Run directory (:mod:`octoolbox_learn.rundir`). A directory holding a run needs
        ``resume=True``, and then the same configuration (``device`` aside);
        :class:`RunDirError` otherwise.
    resume : bool
        Continue from the last completed iteration.
    task, expert : optional
        Overrides of ``make_task(config.plant, config.task)`` and of the
        configured expert (tests use a stand-in).
    progress : bool
        tqdm bars for collection and training.
    hook : callable, optional
        ``hook(stage, iteration)`` after each stage (``"collected"``,
        ``"trained"``, ``"validated"``, ``"dataset-saved"``, ``"committed"``);
        tests raise from it to simulate a kill.
    log : callable, optional
        Receives one human-readable line per event (default: ``tqdm.write``).
    """
    log = log or tqdm.write
    hook = hook or (lambda stage, i: None)
    task = task or make_task(config.plant, config.task)
    run_dir = RunDir(out)
    run_dir.open(config, resume)
    loop = _Loop(config, task, progress)
    log(f"policy {config.policy.name}: {loop.policy.parameter_count} parameters")
    start = _resume(run_dir, loop, log) if resume else 0
    if expert is None:
        expert = make_expert(task, config.expert, config.dagger.episodes, config.device)

    for i in range(start, config.dagger.iterations):
        clock = _Clock()
        collected = loop.collect(i, expert)
        hook("collected", i)
        clock.lap("collect")
        losses = loop.train(i)
        hook("trained", i)
        clock.lap("train")
        val = loop.validate()
        hook("validated", i)
        row = loop.record(i, losses, val, collected, clock)
        run_dir.save_dataset(loop.data)
        hook("dataset-saved", i)
        run_dir.commit(i, loop.policy.checkpoint(), loop.optimizer.state_dict(), loop.metrics,
                       loop.best)
        hook("committed", i)
        log(_summary(row, val))
    return loop.result(run_dir)


def _resume(run_dir: RunDir, loop: _Loop, log: Callable[[str], None]) -> int:
    """Restore ``loop`` from the run's last commit; the first iteration still to run."""
    state = run_dir.load_state(loop.device)
    if state is None:  # killed before its first commit: start afresh
        return 0
    last = int(state["iteration"])
    loop.restore(state, run_dir.load_dataset(last))
    run_dir.write_outputs(loop.metrics, loop.best)
    log(f"resuming {str(run_dir.path)!r} after iteration {last}: {loop.data.size} samples")
    return last + 1


class _Clock:
    """Seconds since an iteration started, and of its collection and training laps."""

    def __init__(self) -> None:
        self.start = time.perf_counter()
        self.laps: dict[str, float] = {}

    def lap(self, name: str) -> None:
        self.laps[name] = self.elapsed() - sum(self.laps.values())

    def elapsed(self) -> float:
        return time.perf_counter() - self.start


class _Loop:
    """What the DAgger loop carries across iterations (policy, optimizer, dataset, metrics,
    best iteration) and its steps: collect, train, validate, record.

    Every random draw of iteration ``i`` comes from a seed derived from ``(seed, i)``, so an
    iteration recollected after a resume is the same.
    """

    def __init__(self, config: RunConfig, task: Any, progress: bool) -> None:
        self.config, self.task, self.progress = config, task, progress
        self.device = torch.device(config.device)
        self.spec = spec_for(config, task)
        self.policy = build_policy(self.spec, config.policy, seed=config.seed).to(self.device)
        self.optimizer = make_optimizer(self.policy, config.train)
        self.data = Dataset.empty(task.train_steps, self.spec.n_inputs, self.spec.horizon,
                                  self.spec.nu)
        self.metrics: list[dict[str, Any]] = []
        self.best: dict[str, Any] | None = None
        self.betas = config.dagger.betas
        self.val_seed = validation_seed(config.seed)

    def restore(self, state: dict[str, Any], data: Dataset) -> None:
        """Continue from a commit (``state.pt``) and its dataset."""
        self.policy.load_state_dict(state["policy"]["state_dict"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.metrics, self.best = list(state["metrics"]), state["best"]
        self.data = data

    def collect(self, i: int, expert: SequenceExpert) -> CellResult:
        """Add iteration ``i``'s episodes to the dataset; the score of their closed loop.

        The first collection fits the normalizer; later ones are cut at
        ``DaggerConfig.state_bound``.
        """
        fitted = bool(self.policy.normalizer.fitted)
        new, collected = self._collect(i, expert)
        if not fitted:
            _fit_normalizer(self.policy, new, self.config, self.task)
            if self.policy.kind == "sequence" and self.betas[i] == 1.0:
                # The learner's sequences were recorded with an unfitted normalizer (PI-Net:
                # perturbations of 0.5 input units instead of 0.5 control scales, 0.5 N
                # against the quadcopter expert's 0.1 N). At beta = 1 the learner never
                # acts, so the same seeds give the same episodes: record them again.
                new, collected = self._collect(i, expert)
        bound = self.config.dagger.state_bound
        if bound is not None and fitted:
            new = new.truncated(in_bounds(self.policy.normalizer, new.states, bound))
        self.data = self.data.concat(new)
        return collected

    def _collect(self, i: int, expert: SequenceExpert) -> tuple[Dataset, CellResult]:
        d = self.config.dagger
        with tqdm(total=self.task.train_steps, desc=f"iter {i} collect (beta={self.betas[i]:.2f})",
                  disable=not self.progress, leave=False) as bar:
            return collect(self.task, expert, PolicyController(self.policy, device=self.device,
                                                                  task=self.task),
                           self.betas[i], d.episodes, i, self.config.seed, bar.update,
                           d.collect_noise_std, d.collect_x0_offset, d.collect_x0_axes)

    def train(self, i: int) -> list[float]:
        """Train on the whole dataset (iteration ``i``'s seeds); each epoch's mean loss."""
        examples = {k: v.to(self.device) for k, v in self.policy.examples(self.data).items()}
        seed = self.config.seed
        shuffle = torch.Generator().manual_seed(_int_seed(_iteration_seeds(seed, i)))
        n_epochs = self.config.train.epochs_for(len(next(iter(examples.values()))))
        with torch.random.fork_rng(devices=[]), tqdm(
            total=n_epochs, desc=f"iter {i} train", disable=not self.progress, leave=False
        ) as bar:
            torch.manual_seed(_int_seed(_iteration_seeds(seed, i + 7919)))
            return train(self.policy, examples, self.optimizer, self.config.train, shuffle,
                         bar.update)

    def validate(self) -> CellResult:
        """The policy alone on the fixed validation episodes."""
        learner = PolicyController(self.policy, device=self.device, task=self.task)
        return evaluate(self.task, learner, None, self.config.dagger.val_episodes, self.val_seed)

    def record(
        self, i: int, losses: list[float], val: CellResult, collected: CellResult, clock: _Clock
    ) -> dict[str, Any]:
        """Append iteration ``i``'s metrics row (returned) and update the best iteration."""
        val_success = val.success_rate
        row = {
            "iteration": i,
            "beta": self.betas[i],
            "loss": losses[-1],
            "samples": self.data.size,
            "val_success": val_success,
            "val_cost": _finite_or_none(val.cost_mean),
            "collect_success": collected.success_rate,
            "seconds": clock.elapsed(),
            "collect_seconds": clock.laps["collect"],
            "train_seconds": clock.laps["train"],
            **pop_rollout_paths(),
        }
        if _better(row, self.best):
            self.best = {"iteration": i, "val_success": val_success, "val_cost": row["val_cost"]}
        self.metrics.append(row)
        return row

    def result(self, run_dir: RunDir) -> RunResult:
        """The best iteration's policy, reloaded from ``policy.pt``."""
        final = run_dir.load_best(self.device)
        best_policy = build_policy(self.spec, self.config.policy).to(self.device)
        best_policy.load_state_dict(final["state_dict"])
        return RunResult(best_policy.eval(), int(final["iteration"]), self.metrics, run_dir.path)


def _fit_normalizer(policy: Policy, data: Dataset, config: RunConfig, task: Any) -> None:
    """Fit the policy's normalizer on the first collected data (and initial states)."""
    steps = data.steps()
    states = steps["states"].numpy()
    n_init = config.dagger.normalizer_initial_states
    if n_init:
        rng = np.random.default_rng(np.random.SeedSequence([config.seed, _NORMALIZER_STREAM]))
        X0, t0 = task.sample_initial_states(n_init, rng)
        inputs = policy_inputs(policy, task, X0, t0)
        states = np.concatenate([states, np.asarray(inputs, states.dtype)])
    policy.normalizer.fit(states, steps["expert"].reshape(-1, policy.spec.nu).numpy(),
                          relative_floor=config.dagger.normalizer_relative_floor)


def _better(row: dict[str, Any], best: dict[str, Any] | None) -> bool:
    """Whether ``row`` beats ``best``: higher validation success, then lower cost."""
    if best is None:
        return True
    cost = row["val_cost"] if row["val_cost"] is not None else np.inf
    return (row["val_success"], -cost) > (best["val_success"], -(best["val_cost"] or np.inf))


def _summary(row: dict[str, Any], val: CellResult) -> str:
    """The log line of a committed iteration."""
    return (
        f"iteration {row['iteration']}: beta {row['beta']:.2f}  loss {row['loss']:.4g}  val "
        f"success {row['val_success']:.0%}  cost {val.cost_mean:.1f}  samples {row['samples']}  "
        f"{row['seconds']:.0f}s (collect {row['collect_seconds']:.0f}s, train "
        f"{row['train_seconds']:.0f}s)"
    )


def _finite_or_none(v: float) -> float | None:
    return float(v) if np.isfinite(v) else None
