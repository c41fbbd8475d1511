"""``octool imitate``: train a policy by (MPC-)DAgger from an MPC expert.

Resolves a preset (``quick`` for a CPU, ``paper`` = the protocol) for the plant and task
(any registered with ``octool --module M``) plus ``--set SECTION.FIELD=VALUE`` overrides into
a run configuration (:func:`octoolbox_learn.config.resolve`; ``--print-config`` prints it and
stops),
writes it to ``--out/config.json`` and runs :func:`octoolbox_learn.dagger.run`: per-iteration
metrics
go to ``--out/metrics.jsonl`` and the chosen policy to ``--out/policy.pt``. A run killed at
any point continues with ``--resume``.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import click

from octoolbox_learn.names import ALGORITHMS as ALGOS
from octoolbox_learn.names import POLICY_NAMES as POLICIES
from octoolbox_learn.names import PRESETS

# The options that name a run; `octool tune` uses the same ones (with `run_options`).
RUN_OPTIONS = (
    click.option("--plant", "plant", default="cartpole", show_default=True,
                 help="A plant with tasks: cartpole, quad, or one a --module registers."),
    click.option("--task", "task", default=None,
                 help="swingup (cartpole); circle or fig8 (quad); a registered plant's own. "
                      "Default: the plant's first."),
    click.option("--policy", type=click.Choice(POLICIES), required=True, help="Policy to train."),
    click.option("--algo", type=click.Choice(ALGOS), default=None,
                 help="Default: mpc-dagger for sequence policies, dagger for rnn/fnn."),
    click.option("--preset", type=click.Choice(PRESETS), default="quick",
                 show_default=True, help="quick: CPU-sized; paper: the protocol (GPU)."),
    click.option("--iterations", type=click.IntRange(min=1), default=None,
                 help="DAgger iterations (beta schedule resampled); = --set "
                      "dagger.iterations=N."),
    click.option("--set", "settings", multiple=True, metavar="SECTION.FIELD=VALUE",
                 help="Set a field of config.json (repeatable), e.g. --set train.lr=0.003 "
                      "--set policy.planner.samples=200 --set dagger.collect_noise_std=0; "
                      "--print-config shows every field. Sections: policy (policy.planner.* "
                      "for PI-Net's planner), expert, dagger, train."),
)


def run_options(command):
    """Decorate ``command`` with :data:`RUN_OPTIONS`."""
    for option in reversed(RUN_OPTIONS):
        command = option(command)
    return command


def overrides_of(settings: tuple[str, ...], iterations: int | None) -> dict:
    """``{"SECTION.FIELD": value}`` of the ``--set`` entries and ``--iterations``, or a click
    usage error naming the bad entry."""
    from octoolbox_learn.config import parse_overrides

    try:
        overrides = parse_overrides(settings)
    except ValueError as exc:
        raise click.BadParameter(str(exc), param_hint="'--set'") from None
    if iterations is not None:
        overrides["dagger.iterations"] = iterations
    return overrides


def resolve_run(plant: str, task: str | None, policy: str, algo: str | None, preset: str,
                iterations: int | None, settings: tuple[str, ...], **head):
    """``(task, config)``: the registered task, built once, and the
    :class:`octoolbox_learn.dagger.RunConfig` of the options (``head``: seed, device), or a click
    usage error naming the option."""
    from octoolbox.protocol.tasks import make_task, task_names
    from octoolbox_learn.config import resolve

    try:
        names = task_names(plant)
    except ValueError as exc:
        raise click.BadParameter(str(exc), param_hint="'--plant'") from None
    if task is not None and task not in names:
        raise click.BadParameter(f"{task!r} is not a task of {plant!r}; allowed: "
                                 f"{', '.join(names)}", param_hint="'--task'")
    overrides = overrides_of(settings, iterations)
    built = make_task(plant, task)
    try:
        return built, resolve(plant, built, policy, preset, algo=algo, overrides=overrides,
                              **head)
    except (TypeError, ValueError) as exc:
        raise click.UsageError(str(exc)) from None


@click.command("imitate", context_settings={"help_option_names": ["-h", "--help"]})
@run_options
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
    iterations: int | None, settings: tuple[str, ...], device: str, seed: int,
    out: str | None, resume: bool, quiet: bool, print_config: bool,
) -> None:
    """Train POLICY by imitation of the task's MPC expert."""
    from octoolbox_learn.dagger import RunDirError, run
    from octoolbox_learn.policies.pinet import emulated_bfloat16_warning

    if device == "cuda":
        import torch

        if not torch.cuda.is_available():
            raise click.UsageError("--device cuda: no CUDA device is available to torch")
    task_obj, config = resolve_run(plant, task, policy, algo, preset, iterations, settings,
                                   seed=seed, device=device)
    if print_config:
        click.echo(json.dumps(config.to_dict(), indent=2))
        return
    if out is None:
        raise click.MissingParameter(param_hint="'--out'", param_type="option")
    planner = config.policy.planner
    if device == "cpu" and planner and (warning := emulated_bfloat16_warning(planner.dtype)):
        click.echo(warning, err=True)
    start = time.perf_counter()
    try:
        result = run(config, out, resume=resume, progress=not quiet, task=task_obj)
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
