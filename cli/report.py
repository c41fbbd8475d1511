"""``octool report DIR... --out OUT``: Table 1 and the sweep figures from evaluations.

Each DIR holds an ``evaluation.json`` written by ``octool evaluate`` (a trained
run or ``--expert``). Writes ``OUT/report.md`` (the paper's layout, ours beside
the paper's numbers) and ``OUT/sweep_*.png``.
"""

from __future__ import annotations

from pathlib import Path

import click


@click.command("report")
@click.argument("dirs", nargs=-1, required=True, type=click.Path(path_type=Path))
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), required=True)
def report(dirs: tuple[Path, ...], out: Path) -> None:
    """Lay out the evaluations in DIRS like the paper's Table 1, with its numbers beside."""
    from octoolbox_learn.experiments.report import load_evaluation, write_report

    try:
        evaluations = [load_evaluation(d) for d in dirs]
    except (FileNotFoundError, ValueError) as exc:
        raise click.BadParameter(str(exc), param_hint="DIRS") from None
    path = write_report(evaluations, out)
    click.echo(f"wrote {path}")
