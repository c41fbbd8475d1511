"""``octool tune``: hyperparameter search over a run configuration with Ray Tune.

Resolves the run configuration as ``octool imitate`` does (the same options), parses the
``--space`` entries (:func:`octoolbox_learn.experiments.tune.parse_space`), connects to ``--ray``
and runs
:func:`octoolbox_learn.experiments.tune.search`: every trial an ordinary run directory under
``--out/trials/``, ASHA early stopping on the validation success after each DAgger iteration, the
summary printed and written to ``--out/tune.json``. Rerunning the same command resumes the search.
"""

from __future__ import annotations

from pathlib import Path

import click

from octoolbox_cli.imitate import resolve_run, run_options


@click.command("tune", context_settings={"help_option_names": ["-h", "--help"]})
@run_options
@click.option("--space", "space", multiple=True, required=True,
              metavar="SECTION.FIELD=DIST:ARGS",
              help="A searched field of config.json (repeatable): sections policy "
                   "(policy.planner.* for PI-Net's planner), expert, dagger, train; "
                   "distributions uniform:LOW:HIGH, loguniform:LOW:HIGH, randint:LOW:HIGH (both "
                   "ends included), choice:A,B,... E.g. --space train.lr=loguniform:1e-4:3e-3.")
@click.option("--trials", type=click.IntRange(min=1), default=8, show_default=True,
              help="Trials (Ray Tune's num_samples; PI-Net's K is --space "
                   "policy.planner.samples=...).")
@click.option("--grace-period", "grace_period", type=click.IntRange(min=1), default=2,
              show_default=True,
              help="DAgger iterations every trial runs before ASHA may stop it.")
@click.option("--ray", "address", default="local", show_default=True, metavar="ADDRESS",
              help="local: a one-machine Ray cluster in this process (127.0.0.1, every CPU); "
                   "auto: the running cluster (`ray start`); ray://HOST:10001: the Ray client.")
@click.option("--device", type=click.Choice(["cpu", "cuda"]), default="cpu", show_default=True,
              help="Per trial: 1 CPU, and 1 GPU with cuda.")
@click.option("--seed", type=int, default=0, show_default=True,
              help="Every trial's run seed, and the seed of the sampling.")
@click.option("--out", type=click.Path(file_okay=False), required=True,
              help="Search directory (trials/, tune.json). With --ray other than local: an "
                   "absolute path on a filesystem every node shares.")
def tune(plant, task, policy, algo, preset, iterations, settings, space, trials,
         grace_period, address, device, seed, out) -> None:
    """Search hyperparameters of POLICY's imitation run with Ray Tune (resumable)."""
    from octoolbox_learn.experiments.tune import SpaceError, parse_space, search, summary_table

    _, config = resolve_run(plant, task, policy, algo, preset, iterations, settings, seed=seed,
                            device=device)
    try:
        dims = parse_space(space, config)
    except SpaceError as exc:
        raise click.UsageError(str(exc)) from None
    modules = click.get_current_context().find_root().params.get("modules", ())
    try:
        summary = search(config, dims, out, address=address, samples=trials, seed=seed,
                         grace_period=grace_period, modules=modules, log=click.echo)
    except SpaceError as exc:
        raise click.UsageError(str(exc)) from None
    click.echo(summary_table(summary))
    click.echo(f"wrote {Path(out).absolute() / 'tune.json'}")
    failed = [r["trial"] for r in summary["trials"] if r["status"] == "error"]
    if failed:
        raise click.ClickException(f"{len(failed)} trial(s) failed: {', '.join(failed)} (their "
                                   f"errors are in tune.json; rerun the command to retry them)")
