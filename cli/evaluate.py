"""``octool evaluate``: protocol trials of a trained run or an expert, as table cells.

``octool evaluate RUN_DIR`` rebuilds the run's chosen policy (``policy.pt``)
and evaluates it on the run's task; ``octool evaluate --expert --plant P
--task T`` evaluates the expert. Each perturbation (``--perturb``, default
the protocol's list for the plant) is one cell of ``--trials`` seeded trials
run as one batch; ``--sweep NAME=START:STOP:STEP`` adds a success-rate curve.
Results go to ``evaluation.json`` in ``--out`` (default: the run directory,
or ``out/evaluations/expert-PLANT-TASK``) and a table is printed.
"""

from __future__ import annotations

import json
import os
import tempfile
import time
from pathlib import Path
from typing import Any

import click


def _write_json(path: Path, data: Any) -> None:
    """Atomic JSON write (temporary file, then rename)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp")
    with os.fdopen(fd, "w") as fh:
        json.dump(data, fh, indent=2)
        fh.write("\n")
    os.replace(tmp, path)


def _policy_source(run_dir: Path, samples: int | None, iterations: int | None):
    """Task, controller factory and a description of a trained run."""
    from learn.controllers import PolicyController
    from learn.policies import load_policy
    from octoolbox.tasks import make_task

    config_path, policy_path = run_dir / "config.json", run_dir / "policy.pt"
    for path in (config_path, policy_path):
        if not path.exists():
            raise click.BadParameter(
                f"{str(path)!r} does not exist; RUN_DIR must be an `octool imitate --out` "
                "directory with config.json and policy.pt",
                param_hint="RUN_DIR",
            )
    config = json.loads(config_path.read_text())
    task = make_task(config["plant"], config["task"])
    policy = load_policy(policy_path)
    if (samples or iterations) and policy.config.name != "pinet":
        raise click.UsageError(
            f"--K/--U apply to PI-Net runs only; this run is {policy.config.name!r}"
        )

    def make(trials: int):
        return PolicyController(policy, samples=samples, iterations=iterations)

    name = policy.config.name
    return task, make, {"kind": "policy", "policy": name, "run_dir": str(run_dir),
                        "algo": config.get("dagger", {}).get("algo"), "K": samples, "U": iterations}


def _expert_source(plant: str, task_name: str | None, controller: str | None, seed: int):
    from octoolbox.experts import build_trial_controllers, default_controller
    from octoolbox.tasks import make_task, task_names

    allowed = task_names(plant)
    if task_name is not None and task_name not in allowed:
        raise click.BadParameter(
            f"{task_name!r} is not a task of plant {plant!r}; allowed: {', '.join(allowed)}",
            param_hint="'--task'",
        )
    task = make_task(plant, task_name)
    controller = controller or default_controller(task)

    def make(trials: int):
        return build_trial_controllers(task, controller, trials, seed=seed)

    return task, make, {"kind": "expert", "policy": "expert", "controller": controller}


def evaluate_cells(task, make, perturbations, trials: int, seed: int, progress: bool) -> list:
    """One :class:`~octoolbox.evaluation.CellResult` per perturbation."""
    from octoolbox.evaluation import evaluate

    cells = []
    for pert in perturbations:
        start = time.perf_counter()
        cell = evaluate(task, make(trials), pert, trials=trials, seed=seed)
        if progress:
            click.echo(f"  {pert.label:<14} {cell.success_rate:6.1f} %  "
                       f"({time.perf_counter() - start:.1f} s)", err=True)
        cells.append(cell)
    return cells


def _fmt_cell(d: dict[str, Any]) -> str:
    mean, std = d["cost_mean"], d["cost_std"]
    cost = "-" if mean is None else f"{mean:.1f} +- {std:.1f}"
    return f"{d['success_rate']:6.1f} %   {cost}"


@click.command("evaluate")
@click.argument("run_dirs", nargs=-1, type=click.Path(file_okay=False, path_type=Path))
@click.option("--expert", is_flag=True, help="Evaluate the expert instead of a trained run.")
@click.option("--plant", type=click.Choice(["quad", "quadcopter", "cartpole"]), default=None,
              help="With --expert.")
@click.option("--task", "task_name", default=None, help="With --expert (default per plant).")
@click.option("--controller", type=click.Choice(["ilqg", "mppi"]), default=None,
              help="With --expert (default: ilqg for quad, mppi for cartpole).")
@click.option("--perturb", default=None,
              help="Comma-separated perturbations (default: the protocol's list for the plant).")
@click.option("--trials", type=click.IntRange(min=1), default=128, show_default=True)
@click.option("--sweep", default=None, metavar="NAME=START:STOP:STEP",
              help="Success rate over a parameter range, e.g. mass=1.0:1.5:0.05.")
@click.option("--K", "samples", type=click.IntRange(min=1), default=None,
              help="PI-Net rollouts at test time.")
@click.option("--U", "iterations", type=click.IntRange(min=1), default=None,
              help="PI-Net iterations at test time.")
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), default=None)
@click.option("--json", "as_json", is_flag=True, help="Print evaluation.json's content.")
@click.option("--quiet", is_flag=True, help="No per-cell progress lines.")
def evaluate_command(run_dirs, expert, plant, task_name, controller, perturb, trials, sweep,
                     samples, iterations, seed, out, as_json, quiet) -> None:
    """Evaluate RUN_DIR (a trained policy) or --expert over the protocol's perturbations."""
    from octoolbox.perturbations import (
        PROTOCOL_PERTURBATIONS,
        Perturbation,
        parse_perturbations,
        parse_sweep,
    )

    if expert == bool(run_dirs) or len(run_dirs) > 1:
        raise click.UsageError("give exactly one RUN_DIR, or --expert with --plant")
    if expert:
        if plant is None:
            raise click.UsageError("--expert needs --plant (quad or cartpole)")
        task, make, source = _expert_source(plant, task_name, controller, seed)
        out = out or Path("out/evaluations") / f"expert-{task.plant.name}-{task.name}"
    else:
        task, make, source = _policy_source(run_dirs[0], samples, iterations)
        out = out or run_dirs[0]
    try:
        specs = perturb or ",".join(PROTOCOL_PERTURBATIONS[task.plant.name])
        perturbations = parse_perturbations(specs, task.plant)
        sweep_spec = parse_sweep(sweep, task.plant) if sweep else None
    except ValueError as exc:
        raise click.BadParameter(str(exc), param_hint="'--perturb' / '--sweep'") from None
    start = time.perf_counter()
    cells = evaluate_cells(task, make, perturbations, trials, seed, not quiet)
    result: dict[str, Any] = {
        "plant": task.plant.name, "task": task.name, "source": source, "trials": trials,
        "seed": seed, "cells": [c.as_dict() for c in cells],
    }
    if sweep_spec is not None:
        name, values = sweep_spec
        sweep_perts = [Perturbation(f"{name}={v:g}", params={name: float(v)}) for v in values]
        sweep_cells = evaluate_cells(task, make, sweep_perts, trials, seed, not quiet)
        result["sweep"] = {"name": name, "values": [float(v) for v in values],
                           "cells": [c.as_dict() for c in sweep_cells]}
    result["seconds"] = time.perf_counter() - start
    _write_json(out / "evaluation.json", result)
    if as_json:
        click.echo(json.dumps(result))
        return
    title = f"{task.plant.name} {task.name}: {source['policy']}, {trials} trials, seed {seed}"
    click.echo(title)
    rows = result["cells"] + (result["sweep"]["cells"] if "sweep" in result else [])
    for d in rows:
        click.echo(f"  {d['label']:<16} {_fmt_cell(d)}")
    click.echo(f"wrote {out / 'evaluation.json'} ({result['seconds']:.1f} s)")
