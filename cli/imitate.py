"""``octool imitate``: train a policy by (MPC-)DAgger from an MPC expert.

Resolves a preset (``quick`` for a CPU, ``paper`` = the protocol) plus
overrides into a run configuration (``--print-config`` prints it and stops),
writes it to ``--out/config.json`` and runs :func:`learn.dagger.run`: per-iteration metrics go to
``--out/metrics.jsonl`` and the chosen policy to ``--out/policy.pt``. A run
killed at any point continues with ``--resume``.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import click

from learn.names import ALGORITHMS as ALGOS
from learn.names import PLANTS, PRESETS
from learn.names import POLICY_NAMES as POLICIES

# The options that name a run; `octool tune` uses the same ones (with `run_options`).
RUN_OPTIONS = (
    click.option("--plant", "plant", type=click.Choice(PLANTS), default="cartpole",
                 show_default=True),
    click.option("--task", "task", default=None,
                 help="swingup (cartpole); circle or fig8 (quad). Default: the plant's first."),
    click.option("--policy", type=click.Choice(POLICIES), required=True, help="Policy to train."),
    click.option("--algo", type=click.Choice(ALGOS), default=None,
                 help="Default: mpc-dagger for sequence policies, dagger for rnn/fnn."),
    click.option("--preset", type=click.Choice(PRESETS), default="quick",
                 show_default=True, help="quick: CPU-sized; paper: the protocol (GPU)."),
    click.option("--iterations", type=click.IntRange(min=1), default=None,
                 help="DAgger iterations (beta schedule resampled)."),
    click.option("--epochs", type=click.IntRange(min=1), default=None,
                 help="Training epochs per iteration."),
    click.option("--episodes", type=click.IntRange(min=1), default=None,
                 help="Training episodes per iteration (one batch)."),
)


def run_options(command):
    """Decorate ``command`` with :data:`RUN_OPTIONS`."""
    for option in reversed(RUN_OPTIONS):
        command = option(command)
    return command


def resolve_run(plant: str, task: str | None, policy: str, algo: str | None, preset: str,
                **overrides):
    """The :class:`learn.dagger.RunConfig` of the options, or a click usage error.

    ``overrides`` are :func:`learn.presets.resolve`'s keywords (``None``: the preset's).
    """
    from learn.dagger import check_combination, default_algorithm
    from learn.policies import policy_kind
    from learn.presets import resolve
    from octoolbox.tasks import task_names

    names = task_names(plant)
    task = task or names[0]
    if task not in names:
        raise click.BadParameter(
            f"{task!r} is not a task of {plant!r}; allowed: {', '.join(names)}",
            param_hint="'--task'",
        )
    algo = algo or default_algorithm(policy)
    try:
        check_combination(policy, algo)
    except ValueError as exc:
        raise click.UsageError(str(exc)) from None
    for flag, key in (("--samples (PI-Net's K)", "samples"), ("--rollout-dtype", "rollout_dtype"),
                      ("--planner-noise", "planner_noise_std"),
                      ("--planner-temperature", "planner_temperature"),
                      ("--planner-iterations", "planner_iterations"),
                      ("--planner-antithetic", "planner_antithetic"),
                      ("--planner-cost-init", "planner_cost_init"),
                      ("--planner-noise-knots", "planner_noise_knots"),
                      ("--planner-cost-inputs", "planner_cost_inputs")):
        if overrides.get(key) is not None and policy != "pinet":
            raise click.UsageError(f"{flag} applies to --policy pinet only; got {policy!r}")
    for flag, key, default in (("--sequence-noise", "sequence_noise_std", 0.0),
                               ("--first-control-weight", "first_control_weight", 1.0)):
        if overrides.get(key) not in (None, default) and policy_kind(policy) != "sequence":
            raise click.UsageError(f"{flag} applies to the MPC-type policies (pinet, mpc-rnn, "
                                   f"mpc-fnn) only; got {policy!r}")
    try:
        return resolve(plant, task, policy, algo, preset, **overrides)
    except ValueError as exc:
        raise click.UsageError(str(exc)) from None


def _knots(ctx, param, value: str | None) -> tuple[int, ...] | None:
    """``--planner-noise-knots 0,1,3,7,19`` as a tuple of ints (or a usage error)."""
    if value is None:
        return None
    try:
        return tuple(int(k) for k in value.split(","))
    except ValueError:
        raise click.BadParameter(f"{value!r} is not a comma-separated list of steps, e.g. "
                                 f"0,1,3,7,19") from None


@click.command("imitate", context_settings={"help_option_names": ["-h", "--help"]})
@run_options
@click.option("--samples", type=click.IntRange(min=1), default=None,
              help="PI-Net's training rollouts K (pinet only).")
@click.option("--rollout-dtype", "rollout_dtype", type=click.Choice(["float32", "bfloat16"]),
              default=None, help="PI-Net's planner precision (pinet only; default float32). "
                                 "bfloat16: mixed precision, for CPUs with AMX or AVX512-BF16 "
                                 "(measurements: docs/benchmarks.md).")
@click.option("--planner-noise", "planner_noise", type=click.FloatRange(min=0.0, min_open=True),
              default=None, help="PI-Net's planner sampling noise std [input units] (pinet "
                                 "only; default: the task's, 1.25 cart-pole, 1.0 "
                                 "quadcopter).")
@click.option("--planner-temperature", "planner_temperature",
              type=click.FloatRange(min=0.0, min_open=True), default=None,
              help="PI-Net's MPPI temperature lambda (pinet only; default 1).")
@click.option("--planner-iterations", "planner_iterations", type=click.IntRange(min=1),
              default=None, help="PI-Net's planning iterations U per call while training, "
                                 "and so its default at test time (pinet only; default: the "
                                 "preset's, 2 on the quadcopter, else 1, the protocol's "
                                 "training U; the protocol tests at U = 2).")
@click.option("--planner-antithetic/--no-planner-antithetic", "planner_antithetic",
              default=None, help="PI-Net's planner perturbations in antithetic pairs (eps, "
                                 "-eps) (pinet only; needs an even --samples; default: the "
                                 "preset's, on for the quadcopter).")
@click.option("--planner-cost-init", "planner_cost_init", type=click.Choice(["uniform", "zero"]),
              default=None, help="PI-Net's cost output weights at the start (pinet only; "
                                 "default: the preset's, zero on the quadcopter): zero starts "
                                 "from a planner that does nothing.")
@click.option("--planner-noise-knots", "planner_noise_knots", callback=_knots, default=None,
              metavar="K0,K1,...", help="PI-Net's perturbations drawn at these steps (from 0 "
                                        "to H-1) and interpolated linearly in between "
                                        "(pinet only; default: the preset's, 0,1,3,7,19 on the "
                                        "quadcopter, every step (white) elsewhere).")
@click.option("--planner-cost-inputs", "planner_cost_inputs",
              type=click.Choice(["control", "paper"]), default=None,
              help="What PI-Net's cost reads besides the abstract state (pinet only): the "
                   "perturbed control, or also the perturbation and the step, as the paper's "
                   "q(x_j, u_j, eps_j, j) (default: the preset's, paper on the quadcopter).")
@click.option("--collect-noise", "collect_noise", type=click.FloatRange(min=0.0), default=None,
              help="Std of the control noise injected while collecting [input units] "
                   "(quick preset: 0.5 on the quadcopter, 0 on the cart-pole; 0 = protocol).")
@click.option("--collect-x0-offset", "collect_x0_offset", type=click.FloatRange(min=0.0),
              default=None, help="Radius [m] of random initial-position offsets of the collected "
                                 "episodes, uniform in the ball (quick preset: 0.5 for the "
                                 "fig-8 MPC-RNN and MPC-FNN, 0.25 for the quadcopter "
                                 "PI-Nets, else 0 = protocol).")
@click.option("--collect-x0-axes", "collect_x0_axes", type=click.Choice(["xyz", "xy", "z"]),
              default=None, help="The axes those offsets move along: the ball (default), the "
                                 "horizontal disc or the vertical segment.")
@click.option("--sequence-noise", "sequence_noise", type=click.FloatRange(min=0.0), default=None,
              help="MPC-type policies: std [input units] of the perturbation added to the "
                   "input sequences while training, half constant, half white (default 0 = "
                   "protocol).")
@click.option("--first-control-weight", "first_control_weight",
              type=click.FloatRange(min=0.0, min_open=True), default=None,
              help="MPC-type policies: loss weight of the first (applied) control against each "
                   "later step of the sequence, weights scaled to mean 1 (default 1 = protocol).")
@click.option("--max-steps", "max_steps", type=click.IntRange(min=1), default=None,
              help="Cap on the minibatch updates per DAgger iteration (default: the preset's; "
                   "quick: 1500 for the quadcopter PI-Net, 5000 for MPC-RNN).")
@click.option("--reference-preview", "reference_preview", type=click.IntRange(min=0),
              default=None,
              help="Rows of the task's reference the policy reads after the state: at the "
                   "current time and the next steps, relative to the state (default 0 = "
                   "protocol, the state alone; an extension, not the paper's setting). "
                   "Tracking tasks only.")
@click.option("--expert-reference", "expert_reference", type=click.Choice(["clock", "path"]),
              default=None,
              help="How the expert times the task's reference: at each episode's time "
                   "(clock, the protocol's default), or re-timed at every step to the "
                   "reference point nearest the state in position and velocity (path: the "
                   "expert follows the path from wherever it is, so its plans depend on the "
                   "state alone). Tracking tasks only.")
@click.option("--control-scaling", "control_scaling",
              type=click.Choice(["diagonal", "whitened"]), default=None,
              help="How the policy scales controls for its network and loss: "
                   "each input by its own std (diagonal, the default), or by the square root "
                   "of the controls' covariance (whitened: inputs that move together, like "
                   "the quadcopter's rotors, no longer drown out their differences).")
@click.option("--device", type=click.Choice(["cpu", "cuda"]), default="cpu", show_default=True)
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--out", type=click.Path(file_okay=False), default=None,
              help="Run directory (required unless --print-config).")
@click.option("--resume", is_flag=True, help="Continue the run in --out.")
@click.option("--quiet", is_flag=True, help="No progress bars.")
@click.option("--print-config", "print_config", is_flag=True,
              help="Print the resolved run configuration (preset plus options, as config.json "
                   "would hold it) and exit: nothing is trained or written.")
def imitate(
    plant: str, task: str | None, policy: str, algo: str | None, preset: str,
    iterations: int | None, epochs: int | None, episodes: int | None, samples: int | None,
    rollout_dtype: str | None, planner_noise: float | None, planner_temperature: float | None,
    planner_iterations: int | None,
    planner_antithetic: bool | None, planner_cost_init: str | None,
    planner_noise_knots: tuple[int, ...] | None, planner_cost_inputs: str | None,
    collect_noise: float | None, collect_x0_offset: float | None,
    collect_x0_axes: str | None, sequence_noise: float | None,
    first_control_weight: float | None, max_steps: int | None, reference_preview: int | None,
    expert_reference: str | None, control_scaling: str | None, device: str, seed: int,
    out: str | None, resume: bool, quiet: bool, print_config: bool,
) -> None:
    """Train POLICY by imitation of the task's MPC expert."""
    from learn.dagger import RunDirError, run
    from learn.policies.pinet import emulated_bfloat16_warning

    if device == "cuda":
        import torch

        if not torch.cuda.is_available():
            raise click.UsageError("--device cuda: no CUDA device is available to torch")
    config = resolve_run(plant, task, policy, algo, preset, iterations=iterations,
                         epochs=epochs, episodes=episodes, samples=samples,
                         collect_noise_std=collect_noise, collect_x0_offset=collect_x0_offset,
                         collect_x0_axes=collect_x0_axes, rollout_dtype=rollout_dtype,
                         planner_noise_std=planner_noise,
                         planner_temperature=planner_temperature,
                         planner_iterations=planner_iterations,
                         planner_antithetic=planner_antithetic,
                         planner_cost_init=planner_cost_init,
                         planner_noise_knots=planner_noise_knots,
                         planner_cost_inputs=planner_cost_inputs,
                         sequence_noise_std=sequence_noise,
                         first_control_weight=first_control_weight, max_steps=max_steps,
                         reference_preview=reference_preview,
                         expert_reference_timing=expert_reference,
                         control_scaling=control_scaling, seed=seed, device=device)
    if print_config:
        click.echo(json.dumps(config.to_dict(), indent=2))
        return
    if out is None:
        raise click.MissingParameter(param_hint="'--out'", param_type="option")
    if device == "cpu" and (warning := emulated_bfloat16_warning(config.policy.rollout_dtype)):
        click.echo(warning, err=True)
    start = time.perf_counter()
    try:
        result = run(config, out, resume=resume, progress=not quiet)
    except RunDirError as exc:
        raise click.UsageError(str(exc)) from None
    best = next(m for m in result.metrics if m["iteration"] == result.best_iteration) \
        if result.metrics else {}
    summary = {
        "out": str(Path(out)), "best_iteration": result.best_iteration,
        "val_success": best.get("val_success"), "val_cost": best.get("val_cost"),
        "seconds": time.perf_counter() - start,
    }
    click.echo(json.dumps(summary))


if __name__ == "__main__":
    imitate()
