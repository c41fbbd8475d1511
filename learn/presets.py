"""Run configurations: the ``paper`` protocol, a CPU-sized ``quick`` version, a ``smoke`` test.

:func:`resolve` builds the :class:`learn.dagger.RunConfig` of one (plant, task, policy,
preset) with the user's overrides. What each preset sets, and why:

``paper``: ``docs/protocol.md`` exactly, meant for a GPU.

- ``DaggerConfig``: 23 iterations on the protocol's beta schedule, 64 episodes each.
- ``TrainConfig``: 500 epochs per iteration (PI-Net 100), Adam at a constant ``lr = 1e-3``.

``quick``: the same algorithm, sized for a CPU.

- ``DaggerConfig.iterations = 10``: the protocol schedule resampled to 10 values
  (``1.0 0.7 0.45 0.35 0.2 0.16 0.1 0.06 0.0 0.0``), 64 episodes each.
- ``TrainConfig.epochs``: 100 at ``lr = 1e-3`` (``fnn``, ``rnn``, ``mpc-rnn``), 3 for
  ``pinet``; ``mpc-fnn`` 300 with ``lr`` annealed by a cosine from 3e-3 to 1e-5 within every
  iteration (``_QUICK_TRAIN``: tuned on the cart-pole).
- ``TrainConfig.max_steps``: 5000 minibatch updates per iteration for ``mpc-rnn``, 1500 for
  ``pinet`` on the quadcopter (``_MAX_STEPS``): an iteration's training time stays bounded as
  the dataset grows.
- Quadcopter tasks (``_QUICK_DAGGER``): ``collect_noise_std = 0.5`` N per rotor (DART),
  ``normalizer_relative_floor = 0.1`` and ``state_bound = 20``: the expert's noise-free data
  hardly vary in altitude, yaw or attitude, and policies trained on them flip over under any
  perturbation. The cart-pole's collection stays the protocol's.
- Figure-of-8 ``mpc-rnn`` (``_QUICK_RUN_COLLECTION``): ``collect_x0_offset = 0.5`` m, so that
  its data show recoveries from starts off the curve; quadcopter ``mpc-fnn``: the same offsets
  (in the ball; without them it flipped from starts above or below the curve, and offsets
  along ``z`` alone cost the circle's horizontal recoveries); figure-of-8 ``pinet``: the same;
  circle ``pinet``: offsets of up to 0.25 m along ``z``, so that its learned cost sees altitude
  errors (without them it flew 8 cm low under ``m+0.3``; in the ball, with whitened controls,
  it trained worse).
- Quadcopter ``mpc-fnn`` and figure-of-8 ``pinet`` (``_QUICK_EXPERT_TIMING``): the label
  expert follows the path
  (``ExpertConfig.reference_timing = "path"``): it tracks the reference from the curve point
  nearest the state instead of the episode's clock, so its plans are a function of the state
  the policy reads; the clock's labels left the circle MPC-FNN failing 87 % of the starts off
  the curve and a third of the heavier-mass trials, and the figure-of-8 PI-Net with the
  circle's planner short of the nominal flight in four trainings.
- Quadcopter ``mpc-fnn`` and figure-of-8 ``pinet`` (``_QUICK_CONTROL_SCALING``): whitened controls
  (``PolicyConfig.control_scaling = "whitened"``): the loss is the Mahalanobis distance under
  the controls' covariance, so the differential thrusts count as much as the collective thrust
  that the offsets' altitude recoveries move (with per-rotor scales the figure-of-8's offsets
  in the ball cost it 3 % of its offset trials and four times its nominal cost).

Both presets:

- ``PolicyConfig.noise_std`` (PI-Net's planner noise, input units, ``_PINET_NOISE``): 1.25 N on
  the cart-pole, 1 N per rotor on the quadcopter, so that one planner call can reach the
  expert's corrections; PI-Net trains with ``K = 100`` samples and one planning iteration,
  except on the quadcopter.
- PI-Net's planner on the quadcopter (``_PINET_PLANNER``): antithetic perturbations drawn at the
  steps 0, 1, 3, 7, 19 and interpolated linearly, the cost FNN's output weights starting at 0,
  and the paper's cost inputs (perturbation and step): the planner starts from doing nothing
  and spends its ``K`` samples where the expert's plans depart from the warm start; and two
  planning iterations while training (``iterations = 2``, the protocol's test-time ``U``, so
  also the run's test default): one call reached half the expert's first-control
  correction. On the figure-of-8 the same planner flew worse than white perturbations of
  0.25 N in four trainings with the clock's expert, and better with the expert timed by the
  path (the quick preset's; the paper preset's figure-of-8 PI-Net, with the clock's expert,
  was never trained).
- ``TrainConfig.batch_size``: 512 samples (PI-Net 64, its rollouts being ``B K`` rows;
  recurrent policies 16 episodes).
- ``ExpertConfig``: the task's expert (``Task.expert``, :mod:`octoolbox.experts`) with ``H = 20``.

Everything else (policy sizes, validation) is the protocol's. The measurements behind the
``quick`` settings are in ``docs/reproduction.md`` (*What differs from the protocol*).

``smoke`` checks that the whole pipeline runs, not what it learns: ``quick``'s settings
with 2 iterations of 8 episodes, 8 validation episodes, 2 epochs (PI-Net: 1) and at most
20 minibatch updates per iteration, so that ``octool reproduce --preset smoke --trials 8``
trains and evaluates all fifteen pieces in minutes (docs/cluster.md).
"""

from __future__ import annotations

import dataclasses
from typing import Any

from learn.dagger import DaggerConfig, RunConfig, default_algorithm
from learn.experts import ExpertConfig
from learn.names import ALGORITHMS, POLICY_NAMES, PRESETS
from learn.policies import PolicyConfig, PolicySpec, policy_kind
from learn.policies.base import check_noise_knots
from learn.training import TrainConfig

_EPOCHS = {  # (preset, is_pinet) -> epochs per iteration
    ("paper", False): 500, ("paper", True): 100,
    ("quick", False): 100, ("quick", True): 3,
    ("smoke", False): 2, ("smoke", True): 1,
}
_ITERATIONS = {"paper": 23, "quick": 10, "smoke": 2}
# smoke: episodes per iteration and validation episodes (the others: 64 and 32)
_EPISODES = {"smoke": 8}
_VAL_EPISODES = {"smoke": 8}
_BATCH = {False: 512, True: 64}  # minibatch size: others, PI-Net (its rollouts are B x K)
# quick: cap on minibatch updates per iteration, (preset, policy, plant or None for every
# plant) -> cap; uncapped, the growing dataset makes the late iterations dominate the run
_MAX_STEPS = {("quick", "mpc-rnn", None): 5000, ("quick", "pinet", "quad"): 1500,
              **{("smoke", p, None): 20 for p in POLICY_NAMES}}
# PI-Net's planner noise [input units] by task (see the module docstring)
_PINET_NOISE = {"swingup": 1.25, "circle": 1.0, "fig8": 1.0}
# PI-Net's planner options by task (see the module docstring; docs/reproduction.md, "PI-Net's
# planner": better on the circle; on the figure-of-8 only with the expert timed by the path)
_QUAD_PINET_PLANNER = {"antithetic": True, "cost_init": "zero", "noise_knots": (0, 1, 3, 7, 19),
                       "cost_inputs": "paper", "iterations": 2}
_PINET_PLANNER = {"circle": _QUAD_PINET_PLANNER, "fig8": _QUAD_PINET_PLANNER}
# quick: optimizer overrides by policy (tuned on the cart-pole; docs/reproduction.md)
_QUICK_TRAIN = {"mpc-fnn": {"epochs": 300, "lr": 3e-3, "lr_min": 1e-5}}
# quick: data-collection settings by task (see the module docstring)
_QUAD_COLLECTION = {"collect_noise_std": 0.5, "normalizer_relative_floor": 0.1,
                    "state_bound": 20.0}
_QUICK_DAGGER = {"circle": _QUAD_COLLECTION, "fig8": _QUAD_COLLECTION}
# quick: (policy, task) -> collection settings of that run only: initial-position offsets
# (helped the fig-8 MPC-RNN, in the ball the quadcopter MPC-FNN and the fig-8 PI-Net with
# whitened controls and the path-timed expert, along z the circle PI-Net under m+0.3;
# docs/reproduction.md, "Failed variants", "Altitude in the data" and "Whitened controls")
_QUICK_RUN_COLLECTION = {("mpc-rnn", "fig8"): {"collect_x0_offset": 0.5},
                         ("mpc-fnn", "circle"): {"collect_x0_offset": 0.5},
                         ("mpc-fnn", "fig8"): {"collect_x0_offset": 0.5},
                         ("pinet", "circle"): {"collect_x0_offset": 0.25,
                                               "collect_x0_axes": "z"},
                         ("pinet", "fig8"): {"collect_x0_offset": 0.5}}
# quick: (policy, task) -> the label expert's reference timing of that run ("clock" elsewhere):
# re-timed to the path, the labels are a function of the state the policy reads (see the
# module docstring; docs/reproduction.md, "The expert timed by the path")
_QUICK_EXPERT_TIMING = {("mpc-fnn", "circle"): "path", ("mpc-fnn", "fig8"): "path",
                        ("pinet", "fig8"): "path"}
# quick: (policy, task) -> the control scaling of that run ("diagonal" elsewhere): whitened, the
# loss weighs the differential thrusts that tilt the quadcopter as much as the collective one
# its offsets in the ball need (docs/reproduction.md, "Whitened controls")
_QUICK_CONTROL_SCALING = {("mpc-fnn", "circle"): "whitened", ("mpc-fnn", "fig8"): "whitened",
                          ("pinet", "fig8"): "whitened"}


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
    planner_iterations: int | None = None,
    planner_antithetic: bool | None = None,
    planner_cost_init: str | None = None,
    planner_noise_knots: tuple[int, ...] | None = None,
    planner_cost_inputs: str | None = None,
    collect_x0_offset: float | None = None,
    collect_x0_axes: str | None = None,
    sequence_noise_std: float | None = None,
    first_control_weight: float | None = None,
    max_steps: int | None = None,
    reference_preview: int | None = None,
    expert_reference_timing: str | None = None,
    control_scaling: str | None = None,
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
    ``planner_iterations`` PI-Net's planning iterations ``U`` per call in training, and so
    the test-time default (protocol: 1 in training, 2 at test);
    ``planner_antithetic`` PI-Net's perturbations in antithetic pairs (default False);
    ``planner_cost_init`` PI-Net's cost initialization (``"uniform"``, default, or ``"zero"``);
    ``planner_noise_knots`` the steps PI-Net's perturbations are drawn at (default: every step);
    ``planner_cost_inputs`` what PI-Net's cost reads (``"control"``, default, or ``"paper"``);
    ``collect_x0_offset`` the radius [m] of the collected episodes' initial-position offsets;
    ``collect_x0_axes`` the axes they move along (``"xyz"``, default, ``"xy"`` or ``"z"``);
    ``sequence_noise_std`` the training perturbation of MPC-type policies' input sequences
    [input units] (:class:`learn.training.TrainConfig`; default 0); ``first_control_weight``
    the MPC-type policies' loss weight of the first control (default 1); ``max_steps`` the cap on
    minibatch updates per iteration (default: the preset's, ``_MAX_STEPS``);
    ``reference_preview`` the rows of the task's reference every policy reads after the state
    (default 0, the protocol's state alone; an extension, :class:`learn.policies.PolicyConfig`);
    ``expert_reference_timing`` how the expert times its reference, ``"clock"`` (default,
    protocol) or ``"path"`` (:class:`learn.experts.ExpertConfig`); ``control_scaling`` how
    the policy scales its controls, ``"diagonal"`` (default, protocol) or
    ``"whitened"`` (:class:`learn.policies.PolicyConfig`).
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
    for name, value, default in (("sequence_noise_std", sequence_noise_std, 0.0),
                                 ("first_control_weight", first_control_weight, 1.0)):
        if value not in (None, default) and policy_kind(policy) != "sequence":
            raise ValueError(f"{name} applies to the MPC-type policies (pinet, mpc-rnn, "
                             f"mpc-fnn) only; got {policy!r}")
    if samples is not None and not pinet:
        raise ValueError(f"samples (PI-Net's K) applies to policy 'pinet' only; got {policy!r}")
    for name, value in (("rollout_dtype", rollout_dtype),
                        ("planner_noise_std", planner_noise_std),
                        ("planner_temperature", planner_temperature),
                        ("planner_iterations", planner_iterations),
                        ("planner_antithetic", planner_antithetic),
                        ("planner_cost_init", planner_cost_init),
                        ("planner_noise_knots", planner_noise_knots),
                        ("planner_cost_inputs", planner_cost_inputs)):
        if value is not None and not pinet:
            raise ValueError(f"{name} applies to policy 'pinet' only; got {policy!r}")
    noise = planner_noise_std if planner_noise_std is not None else _PINET_NOISE.get(task)
    horizon = 20
    check_noise_knots(tuple(planner_noise_knots or ()), horizon)
    planner = dict(_PINET_PLANNER.get(task, {})) if pinet else {}
    for key, value in (("antithetic", planner_antithetic), ("cost_init", planner_cost_init),
                       ("iterations", planner_iterations),
                       ("noise_knots", planner_noise_knots),
                       ("cost_inputs", planner_cost_inputs)):
        if value is not None:
            planner[key] = value  # PolicyConfig makes the knots a tuple
    quick = preset in ("quick", "smoke")  # smoke: quick's settings, sized down
    pconf = PolicyConfig(policy, samples=samples or 100, noise_std=noise if pinet else None,
                         temperature=planner_temperature or 1.0,
                         rollout_dtype=rollout_dtype or "float32",
                         reference_preview=reference_preview or 0,
                         control_scaling=control_scaling or (
                             _QUICK_CONTROL_SCALING.get((policy, task), "diagonal") if quick
                             else "diagonal"), **planner)
    if policy_kind(policy) == "recurrent":
        batch = 16  # episodes per minibatch
    else:
        batch = _BATCH[pinet]
    n_iter = iterations or _ITERATIONS[preset]
    tuned = _QUICK_TRAIN.get(policy, {}) if quick else {}
    if preset == "smoke":
        tuned = {k: v for k, v in tuned.items() if k != "epochs"}
    collection = dict(_QUICK_DAGGER.get(task, {})) if quick else {}
    if quick:
        collection.update(_QUICK_RUN_COLLECTION.get((policy, task), {}))
    if collect_x0_offset is not None:
        collection["collect_x0_offset"] = float(collect_x0_offset)
        if not collect_x0_offset:  # no offsets: the preset's axes would move nothing
            collection.pop("collect_x0_axes", None)
    if collect_x0_axes is not None:
        if not collection.get("collect_x0_offset"):
            raise ValueError(f"collect_x0_axes={collect_x0_axes!r} moves nothing without a "
                             f"collect_x0_offset > 0 (--collect-x0-offset)")
        collection["collect_x0_axes"] = collect_x0_axes
    known = _registered_task(plant, task)
    if collection.get("collect_x0_offset") and known is not None and not known.position_indices:
        raise ValueError(f"collect_x0_offset={collection['collect_x0_offset']} m needs a task "
                         f"whose state has a position; {plant!r} task {task!r} has none")
    if reference_preview and known is not None:
        PolicySpec.from_task(known, horizon, reference_preview)  # a task without a reference
    if expert_reference_timing == "path" and known is not None and known.path_time_fn is None:
        raise ValueError(f"expert_reference_timing='path' (--expert-reference path): {plant!r} "
                         f"task {task!r} has no path to re-time its reference to; allowed: "
                         f"'clock'")
    if collect_noise_std is not None:
        collection["collect_noise_std"] = float(collect_noise_std)
    return RunConfig(
        plant=plant,
        task=task,
        preset=preset,
        seed=seed,
        device=device,
        policy=pconf,
        expert=ExpertConfig(name=expert or ("lqr" if known is None else known.expert),
                            horizon=horizon,
                            reference_timing=expert_reference_timing or (
                                _QUICK_EXPERT_TIMING.get((policy, task), "clock") if quick
                                else "clock")),
        dagger=DaggerConfig(algo=algo, iterations=n_iter,
                            episodes=episodes or _EPISODES.get(preset, 64),
                            val_episodes=_VAL_EPISODES.get(preset, 32), **collection),
        train=TrainConfig(epochs=epochs or tuned.get("epochs", _EPOCHS[(preset, pinet)]),
                          batch_size=batch, lr=tuned.get("lr", 1e-3),
                          lr_min=tuned.get("lr_min"), max_steps=max_steps or _MAX_STEPS.get(
                              (preset, policy, plant), _MAX_STEPS.get((preset, policy, None))),
                          sequence_noise_std=float(sequence_noise_std or 0.0),
                          first_control_weight=float(first_control_weight or 1.0)),
    )


def _registered_task(plant: str, task: str):
    """The registered :class:`octoolbox.tasks.Task`, or None for a name no task has (its
    expert is then the ``"lqr"`` stand-in, and a missing position is the run's to report)."""
    from octoolbox.tasks import make_task, task_names, task_plant_names

    if plant not in task_plant_names() or task not in task_names(plant):
        return None
    return make_task(plant, task)


def describe(config: RunConfig) -> dict[str, Any]:
    """The configuration as plain types (``config.json``)."""
    return dataclasses.asdict(config)
