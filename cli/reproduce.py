"""``octool reproduce``: the whole Table 1 reproduction in one resumable command.

Trains every (task, policy) pair (``octool imitate``), evaluates each and the
experts over the protocol's perturbations and sweeps (``octool evaluate``),
and writes the report (``octool report``) under ``--out``. Interrupt it at
any time: rerunning the same command skips finished pieces and resumes the
unfinished training from its last completed iteration. ``--jobs N`` runs the
pieces (each training, each evaluation cell) in N local worker processes,
``--ray ADDRESS`` on a Ray cluster (docs/cluster.md); the results are the same.
"""

from __future__ import annotations

from pathlib import Path

import click

from octoolbox_cli.executor import OUT_HELP, check_out, executor_options, run_pieces
from octoolbox_learn.names import POLICY_NAMES as POLICIES
from octoolbox_learn.names import PRESETS, TASKS


def _names(value: str, allowed: tuple[str, ...], option: str) -> tuple[str, ...]:
    names = tuple(v.strip() for v in value.split(",") if v.strip())
    bad = [n for n in names if n not in allowed]
    if bad or not names:
        raise click.BadParameter(f"{bad or value!r}; allowed: {', '.join(allowed)}",
                                 param_hint=option)
    return names


@click.command("reproduce")
@click.option("--preset", type=click.Choice(PRESETS), default="quick",
              show_default=True)
@click.option("--out", type=click.Path(file_okay=False, path_type=Path),
              default="out/reproduction", show_default=True, help=OUT_HELP)
@click.option("--tasks", default=",".join(TASKS), show_default=True,
              help="Comma-separated tasks: the paper's by name, a registered one as "
                   "PLANT/TASK (octool --module M).")
@click.option("--policies", default=",".join(POLICIES), show_default=True)
@click.option("--trials", type=click.IntRange(min=1), default=128, show_default=True)
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--device", type=click.Choice(["cpu", "cuda"]), default="cpu", show_default=True)
@click.option("--iterations", type=click.IntRange(min=1), default=None,
              help="Override the preset's DAgger iterations (smoke runs).")
@click.option("--set", "settings", multiple=True, metavar="SECTION.FIELD=VALUE",
              help="Set a field of every run's config.json (repeatable), as octool imitate "
                   "--set; policy.planner.* reaches the planning policies only, e.g. --set "
                   "policy.planner.dtype=bfloat16 (for CPUs with AMX or AVX512-BF16).")
@click.option("--quiet", is_flag=True, help="No progress bars.")
@executor_options
def reproduce(preset, out, tasks, policies, trials, seed, device, iterations, settings, quiet,
              jobs, ray_address) -> None:
    """Train, evaluate and report all policies on all tasks (resumable)."""
    from octoolbox_learn.experiments.reproduce import reproduce as run_reproduction

    out = check_out(out, ray_address, jobs)
    from octoolbox.protocol.tasks import find_task
    from octoolbox_cli.imitate import overrides_of

    overrides = overrides_of(settings, iterations)
    tasks = tuple(t.strip() for t in tasks.split(",") if t.strip())
    for name in tasks:
        try:
            find_task(name)
        except ValueError as exc:
            raise click.BadParameter(str(exc), param_hint="'--tasks'") from None
    policies = _names(policies, POLICIES, "'--policies'")
    path = run_pieces(lambda: run_reproduction(
        out, preset, tasks, policies, trials, seed, device, overrides, progress=not quiet,
        log=click.echo, jobs=jobs, ray=ray_address,
    ))
    click.echo(f"wrote {path}")
