"""Run configurations: the ``paper`` protocol and a CPU-sized ``quick`` version.

``paper`` is ``docs/protocol.md`` exactly: 23 MPC-DAgger / DAgger
iterations with the paper's beta schedule, 64 episodes per iteration, 500
epochs per iteration (PI-Net: 100, with ``K = 100``, ``U = 1``), ``H = 20``,
Adam at a constant ``lr = 1e-3``. It is meant for a GPU.

``quick`` is the same algorithm, smaller: 10 iterations on the protocol
schedule resampled to 10 values (``1.0 0.7 0.45 0.35 0.2 0.16 0.1 0.06 0.0 0.0``),
64 episodes per iteration and fewer epochs, set per policy:

- ``mpc-fnn``: 300 epochs per iteration, Adam ``lr`` annealed by a cosine from
  ``3e-3`` to ``1e-5`` within every iteration (restarting on the grown
  dataset). Cart-pole, seed 0, 128 protocol trials: 100 % / cost 1.0 +- 1.2
  (expert 1.1), 8 min on a 2-core CPU. (Also fitting the normalizer on 6400
  initial-state draws, ``DaggerConfig.normalizer_initial_states``, gave
  1.2 +- 0.8: not adopted, default 0.)
- ``mpc-rnn``: 100 epochs at ``lr = 1e-3``, capped at 5000 minibatch updates
  per iteration (the RNN over ``H`` steps costs ~25 ms an update on one CPU
  core; uncapped, the late iterations alone exceed 30 min). Quadcopter circle:
  100 % / cost 32.6 +- 10.9 (paper 9 +- 1) in 23 min on a 2-core CPU.
- ``pinet``: 3 epochs; on the quadcopter at most 1500 minibatch updates per
  iteration (uncapped, ~1.7 h per task on one core); the others (``fnn``,
  ``rnn``): 100 epochs at ``1e-3``.

PI-Net's planner noise (``PolicyConfig.noise_std``, input units, both presets,
``_PINET_NOISE``): 1.25 N on the cart-pole (what its committed run used, 0.5
of its fitted control scale of 2.47 N), 0.25 N per rotor on the quadcopter
(5 % of the rotor's range; the former 0.5 control scales were 0.05 N there, and
the reach diagnostic, ``bench/pinet_reach.py``, showed the planner then moving
its input by 0.02-0.05 N where the expert's plans asked for 0.13-2 N).

Quadcopter tasks (``circle``, ``fig8``), data collection, all policies: the
expert tracks its curve so exactly that the protocol's data hardly vary in
altitude, yaw or attitude; the normalizer then scaled those features by its
1e-3 floor, and every learned policy flipped over within a second under any
perturbation (circle FNN, 128 trials: baseline 100 %, sigma+0.9 / x0+0.5 /
m+0.3 0 %). So for these tasks ``quick`` (1) injects Gaussian noise of
0.5 N per rotor into the applied controls while collecting (DART, Laskey et
al. 2017; the expert labels the visited states as usual), (2) floors every
normalizer scale at 0.1 times the largest, and (3) ends a collected episode
at the first state more than 20 scales out (a learner that has flown off;
those labels made the loss explode at beta = 0). Circle FNN with all three:
100 % in every cell (cost 3.4 baseline, 36 at x0+0.5, 53 at m+0.3); with (2)
and (3) only: baseline 100 % / 0.9, the perturbations still 0 %. The
cart-pole data (random initial states over the whole state space, a
stochastic expert) need none of it, and ``quick`` leaves them as in the paper.

Everything else (policy sizes, horizon, experts, validation) is unchanged.
Every policy sees periodic states (the cart-pole's angle) as ``(sin, cos)``
(:mod:`learn.policies.base`), in both presets.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from learn.dagger import DaggerConfig, RunConfig, default_algorithm
from learn.experts import ExpertConfig
from learn.names import ALGORITHMS, POLICY_NAMES, PRESETS
from learn.policies import PolicyConfig, policy_kind
from learn.training import TrainConfig

EXPERT_FOR_TASK = {"swingup": "mppi", "circle": "ilqg", "fig8": "ilqg"}

_EPOCHS = {  # (preset, is_pinet) -> epochs per iteration
    ("paper", False): 500, ("paper", True): 100,
    ("quick", False): 100, ("quick", True): 3,
}
_ITERATIONS = {"paper": 23, "quick": 10}
_BATCH = {False: 512, True: 64}  # minibatch size: others, PI-Net (its rollouts are B x K)
# quick: cap on minibatch updates per iteration, by policy (the RNN over H steps costs
# ~25 ms per update on one CPU core; uncapped, its late iterations dominate the run)
# (preset, policy, plant or None for every plant) -> cap. PI-Net on the quadcopter: 3 epochs
# over its 9,600 new samples per iteration would be 24,750 updates (~0.25 s each on one core:
# ~1.7 h a task); capped at 400 per iteration
_MAX_STEPS = {("quick", "mpc-rnn", None): 5000, ("quick", "pinet", "quad"): 1500}
# PI-Net's planner noise [input units] by task (see the module docstring)
_PINET_NOISE = {"swingup": 1.25, "circle": 0.25, "fig8": 0.25}
# quick: optimizer overrides by policy, measured on cart-pole (seed 0, 128 trials):
# 300 epochs, Adam lr 3e-3 annealed by a cosine to 1e-5 within every iteration
# (restarting at 3e-3 on the grown dataset) gave cost 1.0 +- 1.2 against 1.9 +- 2.3 for
# 100 epochs at a constant 1e-3
_QUICK_TRAIN = {"mpc-fnn": {"epochs": 300, "lr": 3e-3, "lr_min": 1e-5}}
# quick: data-collection settings by task (see the module docstring for the measurements)
_QUAD_COLLECTION = {"collect_noise_std": 0.5, "normalizer_relative_floor": 0.1,
                    "state_bound": 20.0}
_QUICK_DAGGER = {"circle": _QUAD_COLLECTION, "fig8": _QUAD_COLLECTION}
# quick, figure-of-8, MPC-RNN: collected episodes start up to 0.5 m off the curve (uniform in
# the ball, DaggerConfig.collect_x0_offset): x0+0.5 8.6 -> 87.5 %, m+0.3 0 -> 100 %, baseline
# 100 -> 97.7 %. Not on the circle (MPC-RNN sigma+0.9 100 -> 37 %, x0+0.5 25 -> 27 %) nor for
# the fig-8 MPC-FNN (validation 0 % through iteration 4); docs/reproduction.md
_QUICK_X0_OFFSET = {("mpc-rnn", "fig8"): 0.5}


def resolve(
    plant: str,
    task: str,
    policy: str,
    algo: str | None = None,
    preset: str = "quick",
    *,
    iterations: int | None = None,
    epochs: int | None = None,
    episodes: int | None = None,
    samples: int | None = None,
    collect_noise_std: float | None = None,
    rollout_dtype: str | None = None,
    planner_noise_std: float | None = None,
    planner_temperature: float | None = None,
    collect_x0_offset: float | None = None,
    seed: int = 0,
    device: str = "cpu",
    expert: str | None = None,
) -> RunConfig:
    """The full configuration of one imitation run (validated).

    ``samples`` is PI-Net's training ``K`` (protocol: 100); ``collect_noise_std``
    overrides the preset's control noise while collecting (input units; 0 is the
    protocol's noise-free collection); ``rollout_dtype`` is PI-Net's planner
    precision (``"float32"``, the default, or ``"bfloat16"``, see
    :class:`learn.policies.PolicyConfig`); ``planner_noise_std`` PI-Net's
    sampling noise [input units] (default: the task's, ``_PINET_NOISE``);
    ``planner_temperature`` PI-Net's MPPI temperature ``lambda`` (default 1);
    ``collect_x0_offset`` the radius [m] of the collected episodes' initial-position offsets.
    """
    if preset not in PRESETS:
        raise ValueError(f"unknown preset {preset!r}; allowed: {', '.join(map(repr, PRESETS))}")
    if policy not in POLICY_NAMES:
        allowed = ", ".join(map(repr, POLICY_NAMES))
        raise ValueError(f"unknown policy {policy!r}; allowed: {allowed}")
    algo = algo or default_algorithm(policy)
    if algo not in ALGORITHMS:
        raise ValueError(f"unknown algo {algo!r}; allowed: {', '.join(map(repr, ALGORITHMS))}")
    pinet = policy == "pinet"
    if samples is not None and not pinet:
        raise ValueError(f"samples (PI-Net's K) applies to policy 'pinet' only; got {policy!r}")
    for name, value in (("rollout_dtype", rollout_dtype),
                        ("planner_noise_std", planner_noise_std),
                        ("planner_temperature", planner_temperature)):
        if value is not None and not pinet:
            raise ValueError(f"{name} applies to policy 'pinet' only; got {policy!r}")
    noise = planner_noise_std if planner_noise_std is not None else _PINET_NOISE.get(task)
    pconf = PolicyConfig(policy, samples=samples or 100, noise_std=noise if pinet else None,
                         temperature=planner_temperature or 1.0,
                         rollout_dtype=rollout_dtype or "float32")
    if policy_kind(policy) == "recurrent":
        batch = 16  # episodes per minibatch
    else:
        batch = _BATCH[pinet]
    n_iter = iterations or _ITERATIONS[preset]
    tuned = _QUICK_TRAIN.get(policy, {}) if preset == "quick" else {}
    collection = dict(_QUICK_DAGGER.get(task, {})) if preset == "quick" else {}
    if preset == "quick" and (policy, task) in _QUICK_X0_OFFSET:
        collection["collect_x0_offset"] = _QUICK_X0_OFFSET[(policy, task)]
    if collect_x0_offset is not None:
        collection["collect_x0_offset"] = float(collect_x0_offset)
    if collect_noise_std is not None:
        collection["collect_noise_std"] = float(collect_noise_std)
    return RunConfig(
        plant=plant,
        task=task,
        preset=preset,
        seed=seed,
        device=device,
        policy=pconf,
        expert=ExpertConfig(name=expert or EXPERT_FOR_TASK.get(task, "lqr"), horizon=20),
        dagger=DaggerConfig(algo=algo, iterations=n_iter, episodes=episodes or 64, **collection),
        train=TrainConfig(epochs=epochs or tuned.get("epochs", _EPOCHS[(preset, pinet)]),
                          batch_size=batch, lr=tuned.get("lr", 1e-3),
                          lr_min=tuned.get("lr_min"), max_steps=_MAX_STEPS.get(
                              (preset, policy, plant), _MAX_STEPS.get((preset, policy, None)))),
    )


def describe(config: RunConfig) -> dict[str, Any]:
    """The configuration as plain types (``config.json``)."""
    return dataclasses.asdict(config)
