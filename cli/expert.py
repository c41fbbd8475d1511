"""``octool expert``: fly / swing up one episode with an expert controller.

Runs the expert (MPC-iLQG or MPC-MPPI on the nominal model) from the task's
nominal initial state on the simulated plant, optionally perturbed with
``--param`` and control noise, and reports the protocol cost and solve
times. ``--out`` writes ``config.json``, ``metrics.json`` and
``trajectory.npz``; ``--json`` prints the metrics as one JSON object.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import click
import numpy as np

from octoolbox.lowering.compile import MODES


def _parse_params(values: tuple[str, ...], plant) -> dict[str, Any]:
    """``NAME=VALUE`` strings -> parameter changes (tuple fields take comma lists)."""
    allowed = plant.params.field_names()
    allowed_text = ", ".join(allowed)
    changes: dict[str, Any] = {}
    for item in values:
        name, sep, text = item.partition("=")
        name = name.strip()
        if not sep or name not in allowed:
            raise click.BadParameter(
                f"{item!r} must be NAME=VALUE with NAME one of: {allowed_text}",
                param_hint="'--param'",
            )
        try:
            numbers = tuple(float(v) for v in text.split(","))
        except ValueError:
            raise click.BadParameter(
                f"{item!r}: VALUE must be a number (comma-separated for {name!r} if it is a "
                f"tuple); allowed names: {allowed_text}",
                param_hint="'--param'",
            ) from None
        if isinstance(getattr(plant.params, name), tuple):
            changes[name] = numbers
        elif len(numbers) == 1:
            changes[name] = numbers[0]
        else:
            raise click.BadParameter(f"{item!r}: {name!r} takes one number", param_hint="'--param'")
    try:
        plant.with_params(**changes)
    except ValueError as exc:
        raise click.BadParameter(
            f"{exc}; allowed names: {allowed_text}", param_hint="'--param'"
        ) from None
    return changes


def _summary(task, traj, mpc, options: dict[str, Any]) -> dict[str, Any]:
    """The metrics of one episode (JSON-ready)."""
    cost = task.metric(traj.states)
    solve_ms = np.asarray(traj.solve_time, float)
    solve_ms = solve_ms[np.isfinite(solve_ms)] * 1e3
    spent = float(np.sum(solve_ms)) / 1e3
    planner = mpc.planner
    summary = {
        "plant": task.plant.name,
        "task": task.name,
        "controller": options["controller"],
        "reference": options["reference"],
        "horizon": int(mpc.horizon),
        "iterations": options["iterations"],
        "steps": int(traj.steps),
        "duration": float(traj.steps * task.dt),
        "dt": task.dt,
        "seed": options["seed"],
        "noise": options["noise"],
        "params": options["params"],
        "cost": float(cost) if math.isfinite(cost) else None,
        "success": task.success(cost),
        "success_threshold": float(task.failure_threshold),
        "diverged": bool(traj.diverged),
        "solve_ms_median": float(np.median(solve_ms)),
        "solve_ms_p95": float(np.percentile(solve_ms, 95)),
        "solve_ms_max": float(np.max(solve_ms)),
        "realtime_factor": float(traj.steps * task.dt / spent) if spent > 0 else None,
    }
    # Only what applies: a reason when diverged, tracking error for a tracking task,
    # compile time for a planner that compiles (iLQG).
    if traj.diverged:
        summary["diverged_reason"] = traj.diverged_reason
    if task.curve is not None and task.position_indices:
        summary["tracking_rms"] = task.tracking_rms(traj.states, float(traj.times[0]))
    if hasattr(planner, "compile_seconds"):
        summary["compile_seconds"] = float(planner.compile_seconds)
        summary["native"] = bool(getattr(planner, "native", False))
    return summary


def success_rule(threshold: float) -> str:
    """The protocol's success test in words."""
    return f"cost <= {threshold:g} and not diverged"


def _table(summary: dict[str, Any]) -> str:
    def fmt(v: Any, spec: str = ".3f") -> str:
        return "-" if v is None else format(v, spec)

    s = summary
    success = "yes" if s["success"] else "no"
    rows = [
        ("episode", f"{s['plant']} {s['task']}, {s['steps']} steps ({s['duration']:.2f} s)"),
        ("expert", f"{s['controller']}, H={s['horizon']}, {s['iterations']} iteration(s)/step, "
                   f"reference timed by the {s['reference']}"),
        ("protocol cost", f"{fmt(s['cost'])}  (success: {success}; success means "
                          f"{success_rule(s['success_threshold'])})"),
    ]
    if s["diverged"]:
        rows.append(("diverged", s["diverged_reason"]))
    if "tracking_rms" in s:
        rows.append(("tracking RMS [m]", fmt(s["tracking_rms"], ".4f")))
    rows += [
        ("solve time [ms]", f"median {s['solve_ms_median']:.3f}, p95 {s['solve_ms_p95']:.3f}, "
                            f"max {s['solve_ms_max']:.3f}"),
        ("real-time factor", fmt(s["realtime_factor"], ".1f")),
    ]
    if "compile_seconds" in s:
        rows.append(("compile [s]", f"{s['compile_seconds']:.2f} (native code: {s['native']})"))
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:<{width}}  {v}" for k, v in rows)


def _plot(path: str, traj, plant, task) -> list[str]:
    """States/inputs (and, for the quadcopter, the 3-D path) as PNG files."""
    reference = task.reference(float(traj.times[0]), traj.steps)[:, : plant.nx]
    reference = reference if task.curve is not None else None
    from octoolbox.plotting import plot_path_3d, plot_trajectory

    written = [path]
    plot_trajectory(traj, plant, path, reference_states=reference,
                    title=f"{plant.name} {task.name}")
    if task.curve is not None:
        p = Path(path)
        path_3d = str(p.with_name(f"{p.stem}_3d{p.suffix or '.png'}"))
        plot_path_3d(traj, task.curve, path_3d)
        written.append(path_3d)
    return written


def _animate(path: str, traj, plant, task) -> None:
    from octoolbox.plotting import animate

    try:
        animate(traj, plant, path, curve=task.curve)
    except ValueError as exc:
        raise click.BadParameter(str(exc), param_hint="'--animate'") from exc


@click.command("expert")
@click.option("--plant", "plant_name", default="quad", show_default=True,
              help="Plant to control: quad, quadcopter, cartpole, or a plant registered with a "
                   "task (octoolbox.protocol.tasks.register_task) by a module given to octool "
                   "--module.")
@click.option("--task", "task_name", default=None,
              help="circle|fig8 (quadcopter), swingup (cart-pole) or a registered task; "
                   "default per plant.")
@click.option("--controller", type=click.Choice(["ilqg", "mppi"]), default=None,
              help="Expert; default ilqg for the quadcopter, mppi for the cart-pole.")
@click.option("--horizon", type=click.IntRange(min=1), default=None,
              help="Planning horizon [steps]; default per expert (quad 20).")
@click.option("--duration", type=click.FloatRange(min=0, min_open=True), default=None,
              help="Episode length [s]; default the task's test episode.")
@click.option("--solver-iterations", "iterations", type=click.IntRange(min=1), default=None,
              help="Solver iterations per MPC step; default per expert.")
@click.option("--seed", type=int, default=0, show_default=True,
              help="Seed of the control noise and the planner.")
@click.option("--noise", type=click.FloatRange(min=0), default=0.0, show_default=True,
              help="Std of Gaussian noise added to every applied control [input units].")
@click.option("--param", "params", multiple=True, metavar="NAME=VALUE",
              help="Change a parameter of the SIMULATED plant (repeatable).")
@click.option("--compile", "compile_mode", type=click.Choice(MODES), default="auto",
              show_default=True, help="Native code for iLQG.")
@click.option("--plot", type=click.Path(dir_okay=False), default=None,
              help="Write a PNG of states and inputs (quad: also PATH_3d.png).")
@click.option("--animate", "animation_path", type=click.Path(dir_okay=False), default=None,
              help="Write an animation (.gif, or .mp4 with ffmpeg).")
@click.option("--out", type=click.Path(file_okay=False), default=None,
              help="Directory for config.json, metrics.json and trajectory.npz (with --trials: "
                   "evaluation.json, as octool evaluate --expert writes it, and trials.npz).")
@click.option("--trials", type=click.IntRange(min=1), default=None,
              help="Evaluate N seeded protocol initial states (one batch) instead of one episode.")
@click.option("--reference", "reference_timing", type=click.Choice(["clock", "path"]),
              default="clock", show_default=True,
              help="Track the task's reference at the trial's time (clock, the protocol's), or "
                   "from the curve point nearest the state in position and velocity (path: "
                   "the expert follows the path from wherever it is). Tracking tasks only.")
@click.option("--json", "as_json", is_flag=True, help="Print the metrics as one JSON object.")
def expert(plant_name, task_name, controller, horizon, duration, iterations, seed, noise,
           params, compile_mode, plot, animation_path, out, trials, reference_timing,
           as_json) -> None:
    """Run one episode of an expert controller and report protocol cost and solve times."""
    from octoolbox.protocol.experts import build_expert, default_controller, expert_defaults
    from octoolbox.protocol.tasks import make_task, task_names, task_plant_names
    from octoolbox.simulation import simulate

    if plant_name not in task_plant_names():
        raise click.BadParameter(
            f"{plant_name!r} is not a plant with a task; allowed: "
            + ", ".join(task_plant_names())
            + " (a plant registered by a module needs octool --module MODULE and a task, "
            "octoolbox.protocol.tasks.register_task)",
            param_hint="'--plant'",
        )
    allowed = task_names(plant_name)
    if task_name is not None and task_name not in allowed:
        raise click.BadParameter(
            f"{task_name!r} is not a task of plant {plant_name!r}; allowed: "
            + ", ".join(allowed),
            param_hint="'--task'",
        )
    task = make_task(plant_name, task_name)
    changes = _parse_params(params, task.plant)
    simulated = task.plant.with_params(**changes) if changes else task.plant
    controller = controller or default_controller(task)
    iterations = iterations or expert_defaults(task, controller).iterations
    steps = task.steps if duration is None else max(1, int(round(duration / task.dt)))
    if reference_timing == "path" and task.path_time_fn is None:
        raise click.BadParameter(f"'path': task {task.name!r} of {plant_name!r} has no path to "
                                 f"follow; allowed: 'clock'", param_hint="'--reference'")
    if trials is not None:
        _evaluate_trials(task, controller, horizon, iterations, seed, compile_mode, changes,
                         noise, trials, steps, out, as_json, reference_timing)
        return
    try:
        mpc = build_expert(task, controller, horizon, iterations, seed, compile_mode,
                           reference_timing)
    except ValueError as exc:
        raise click.BadParameter(str(exc), param_hint="'--controller'") from exc
    traj = simulate(simulated, mpc, task.nominal_x0, steps, task.dt, noise_std=noise, rng=seed)
    options = {"controller": controller, "iterations": iterations, "seed": seed,
               "noise": noise, "params": changes, "reference": reference_timing}
    summary = _summary(task, traj, mpc, options)
    if out is not None:
        directory = Path(out)
        directory.mkdir(parents=True, exist_ok=True)
        config = dict(summary_keys(summary, ("plant", "task", "controller", "reference", "horizon",
                                             "iterations", "steps", "dt", "seed", "noise",
                                             "params")),
                      compile=compile_mode, x0=task.nominal_x0.tolist())
        (directory / "config.json").write_text(json.dumps(config, indent=2) + "\n")
        (directory / "metrics.json").write_text(json.dumps(summary, indent=2) + "\n")
        traj.save(directory / "trajectory.npz")
    if plot is not None:
        summary["plots"] = _plot(plot, traj, simulated, task)
    if animation_path is not None:
        _animate(animation_path, traj, simulated, task)
        summary["animation"] = animation_path
    if as_json:
        click.echo(json.dumps(summary))
    else:
        click.echo(_table(summary))


def _evaluate_trials(task, controller, horizon, iterations, seed, compile_mode, changes, noise,
                     trials, steps, out, as_json, reference_timing="clock") -> None:
    """``--trials N``: N seeded protocol trials as one batch; success rate and cost."""
    import time

    from octoolbox.protocol.evaluation import evaluation_header, run_trials, score
    from octoolbox.protocol.experts import build_trial_controllers, expert_defaults
    from octoolbox.protocol.perturbations import Perturbation

    label = ",".join(f"{k}={v}" for k, v in changes.items()) or "baseline"
    if noise:
        label += f",sigma+{noise}"
    perturbation = Perturbation(label, params=changes, noise_std=noise)
    start = time.perf_counter()
    ctrl = build_trial_controllers(task, controller, trials, horizon, iterations, seed,
                                   compile_mode, reference_timing)
    from tqdm import tqdm

    with tqdm(total=steps, desc=f"{trials} trials", disable=as_json, leave=False) as bar:
        batch = run_trials(task, ctrl, perturbation, trials, seed, steps, bar.update)
    seconds = time.perf_counter() - start
    cell = score(task, batch, label)
    solve_ms = batch.solve_time[np.isfinite(batch.solve_time)] * 1e3
    summary = {
        "plant": task.plant.name, "task": task.name, "controller": controller,
        "reference": reference_timing,
        "horizon": horizon or expert_defaults(task, controller).horizon, "steps": steps,
        "trials": trials, "seed": seed, "perturbation": label,
        "success_rate": cell.success_rate,
        "success_threshold": float(task.failure_threshold), "cost_mean": cell.cost_mean,
        "cost_std": cell.cost_std, "solve_ms_median": float(np.median(solve_ms)),
        "solve_ms_p95": float(np.percentile(solve_ms, 95)), "seconds": seconds,
    }
    summary = {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
               for k, v in summary.items()}
    if out is not None:  # the file octool evaluate --expert writes, with this run's settings
        directory = Path(out)
        directory.mkdir(parents=True, exist_ok=True)
        source = {"kind": "expert", "policy": "expert", "controller": controller,
                  **summary_keys(summary, ("reference", "horizon", "steps"))}
        record = {**evaluation_header(task.plant.name, task.name, source, trials, seed),
                  "cells": [cell.as_dict()], "seconds": seconds,
                  **summary_keys(summary, ("solve_ms_median", "solve_ms_p95"))}
        (directory / "evaluation.json").write_text(json.dumps(record, indent=2) + "\n")
        batch.save(directory / "trials.npz")
    if as_json:
        click.echo(json.dumps(summary))
        return
    mean = "-" if summary["cost_mean"] is None else f"{cell.cost_mean:.2f} +- {cell.cost_std:.2f}"
    click.echo(f"{task.plant.name} {task.name}, {controller}, {trials} trials ({label}), "
               f"{seconds:.1f} s")
    click.echo(f"success rate  {cell.success_percent:.1f} %  ({cell.successes}/{trials}; success "
               f"means {success_rule(task.failure_threshold)})")
    click.echo(f"cost          {mean}  (over successful trials)")


def summary_keys(summary: dict[str, Any], keys: tuple[str, ...]) -> dict[str, Any]:
    """The entries of ``summary`` named in ``keys``."""
    return {k: summary[k] for k in keys}
