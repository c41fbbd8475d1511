"""``octool evaluate``: protocol trials of a trained run or an expert, as table cells.

``octool evaluate RUN_DIR`` rebuilds the run's chosen policy (``policy.pt``)
and evaluates it on the run's task; ``octool evaluate --expert --plant P
--task T`` evaluates the expert. Each perturbation (``--perturb``, default
the protocol's list for the plant) is one cell of ``--trials`` seeded trials
run as one batch; ``--sweep NAME=START:STOP:STEP`` adds a success-rate curve.
Results go to ``evaluation.json`` in ``--out`` (default: the run directory,
``RUN_DIR/test-K2000-U2`` and the like for PI-Net at a test setting of its own, or
``out/evaluations/expert-PLANT-TASK``) and a table is printed. ``--jobs N``
evaluates the cells in N local worker processes, ``--ray ADDRESS`` as Ray tasks
(docs/cluster.md); the numbers are the same.
"""

from __future__ import annotations

import json
from pathlib import Path

import click

from octoolbox_cli.executor import OUT_HELP, check_out, executor_options, run_pieces


def setting_dirname(samples: int | None, iterations: int | None,
                         rollout_dtype: str | None, device: str | None = None) -> str:
    """Where in a run directory an evaluation at a test setting of its own goes by default
    (``""``, the run directory itself, for the run's own setting), so that it never
    overwrites the run's own ``evaluation.json``."""
    parts = [f"{name}{value}" for name, value in (("K", samples), ("U", iterations),
                                                 ("", rollout_dtype), ("", device)) if value]
    return "test-" + "-".join(parts) if parts else ""


@click.command("evaluate")
@click.argument("run_dirs", nargs=-1, type=click.Path(file_okay=False, path_type=Path))
@click.option("--expert", is_flag=True, help="Evaluate the expert instead of a trained run.")
@click.option("--plant", default=None,
              help="With --expert: quad, cartpole, or a plant a --module registers.")
@click.option("--task", "task_name", default=None, help="With --expert (default per plant).")
@click.option("--controller", type=click.Choice(["ilqg", "mppi"]), default=None,
              help="With --expert (default: ilqg for quad, mppi for cartpole).")
@click.option("--perturb", default=None,
              help="Comma-separated perturbations (default: the protocol's list for the plant).")
@click.option("--trials", type=click.IntRange(min=1), default=128, show_default=True)
@click.option("--sweep", default=None, metavar="NAME=START:STOP:STEP",
              help="Success rate over a parameter range, e.g. mass=1.0:1.5:0.05.")
@click.option("--planner-samples", "--K", "samples", type=click.IntRange(min=1), default=None,
              help="PI-Net's sampled rollouts per planning iteration at test time (the "
                   "paper's K).")
@click.option("--planner-iterations", "--U", "iterations", type=click.IntRange(min=1),
              default=None,
              help="PI-Net's planning iterations per control step at test time (the paper's "
                   "U).")
@click.option("--planner-dtype", "rollout_dtype", type=click.Choice(["float32", "bfloat16"]),
              default=None,
              help="PI-Net's planner precision at test time (default: the run's own). "
                   "bfloat16 runs natively on CPUs with AMX or AVX512-BF16; elsewhere the "
                   "compiled planner emulates it at about float32's speed (without a C "
                   "compiler: torch's emulation, about 15x slower; docs/benchmarks.md).")
@click.option("--device", type=click.Choice(["cpu", "cuda"]), default="cpu", show_default=True,
              help="Where a trained policy runs (PI-Net's planner at K = 2000 is a GPU job); "
                   "the plant is simulated on the CPU.")
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Where evaluation.json goes (default: RUN_DIR, or RUN_DIR/test-K2000-U2 and the "
                   "like with --K/--U/--planner-dtype/--device). " + OUT_HELP + " So must RUN_DIR.")
@click.option("--json", "as_json", is_flag=True, help="Print evaluation.json's content.")
@click.option("--quiet", is_flag=True, help="No per-cell progress lines.")
@executor_options
def evaluate_command(run_dirs, expert, plant, task_name, controller, perturb, trials, sweep,
                     samples, iterations, rollout_dtype, device, seed, out, as_json, quiet,
                     jobs, ray_address) -> None:
    """Evaluate RUN_DIR (a trained policy) or --expert over the protocol's perturbations."""
    from octoolbox.protocol.perturbations import parse_perturbations, parse_sweep
    from octoolbox.protocol.tasks import check_task_plant, task_names
    from octoolbox_learn.dagger import RunConfig
    from octoolbox_learn.execution.executor import execute, make_backend
    from octoolbox_learn.experiments.sources import SourceSpec, evaluation_pieces
    from octoolbox_learn.policies.pinet import emulated_bfloat16_warning
    from octoolbox_learn.runfiles import read_json

    if expert == bool(run_dirs) or len(run_dirs) > 1:
        raise click.UsageError("give exactly one RUN_DIR, or --expert with --plant")
    if expert and device != "cpu":
        raise click.UsageError("--device applies to a trained run; the experts run on the CPU")
    if expert:
        if plant is None:
            raise click.UsageError("--expert needs --plant (quad, cartpole or a registered "
                                   "plant)")
        try:
            plant = check_task_plant(plant)
        except ValueError as exc:
            raise click.BadParameter(str(exc), param_hint="'--plant'") from None
        if task_name is not None and task_name not in task_names(plant):
            raise click.BadParameter(
                f"{task_name!r} is not a task of plant {plant!r}; allowed: "
                + ", ".join(task_names(plant)), param_hint="'--task'")
        spec = SourceSpec("expert", plant=plant, task=task_name, controller=controller,
                          seed=seed)
        task, _, source = spec.build()
        out = out or Path("out/evaluations") / f"expert-{task.plant.name}-{task.name}"
    else:
        run_dir = run_dirs[0].absolute() if ray_address else run_dirs[0]
        spec = SourceSpec("run", run_dir=str(run_dir), samples=samples, iterations=iterations,
                          rollout_dtype=rollout_dtype, device=None if device == "cpu" else device)
        try:
            task, _, source = spec.build()
        except FileNotFoundError as exc:
            raise click.BadParameter(str(exc), param_hint="RUN_DIR") from None
        except ValueError as exc:
            raise click.UsageError(str(exc)) from None
        planner = RunConfig.from_dict(read_json(run_dir / "config.json")).policy.planner
        dtype = rollout_dtype or (planner.dtype if planner else "float32")
        if spec.device is None and (warning := emulated_bfloat16_warning(dtype)):
            click.echo(warning, err=True)
        out = out or run_dirs[0] / setting_dirname(samples, iterations, rollout_dtype,
                                                        spec.device)
    out = check_out(out, ray_address, jobs)
    try:
        specs = perturb or ",".join(task.protocol_perturbations)
        perturbations = parse_perturbations(specs, task)
        sweep_spec = parse_sweep(sweep, task) if sweep else None
    except ValueError as exc:
        raise click.BadParameter(str(exc), param_hint="'--perturb' / '--sweep'") from None

    def log(line: str) -> None:
        if not quiet:
            click.echo(line, err=True)

    pieces = evaluation_pieces(f"{source['policy']}", spec, out / "evaluation.json",
                               perturbations, trials, seed, sweep_spec, keep_existing=False)
    run_pieces(lambda: execute(pieces, make_backend(jobs, ray_address, log, not quiet), log))
    result = read_json(out / "evaluation.json")
    if as_json:
        click.echo(json.dumps(result))
        return
    click.echo(f"{task.plant.name} {task.name}: {source['policy']}, {trials} trials, seed {seed}")
    rows = result["cells"] + (result["sweep"]["cells"] if "sweep" in result else [])
    for d in rows:
        cost = "-" if d["cost_mean"] is None else f"{d['cost_mean']:.1f} +- {d['cost_std']:.1f}"
        click.echo(f"  {d['label']:<18} {100 * d['success_rate']:6.1f} %   {cost}")
    click.echo(f"wrote {out / 'evaluation.json'} ({result['seconds']:.1f} s)")
