"""``octool report DIR... --out OUT``: Table 1 and the sweep figures from evaluations.

Each DIR holds an ``evaluation.json`` written by ``octool evaluate`` (a trained
run or ``--expert``). Writes ``OUT/report.md`` (the paper's layout, ours beside
the paper's numbers) and ``OUT/sweep_*.png``; with ``--page FILE``, also replaces each
table of the prose page FILE whose header row is one of the report's with the report's
table (:func:`octoolbox_learn.experiments.report.quote_tables`).
"""

from __future__ import annotations

from pathlib import Path

import click


@click.command("report")
@click.argument("dirs", nargs=-1, required=True, type=click.Path(path_type=Path))
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), required=True)
@click.option("--page", type=click.Path(exists=True, dir_okay=False, path_type=Path),
              help="A markdown page that quotes the report's tables (e.g. "
                   "docs/reproduction.md): its tables with a header row of the report's are "
                   "replaced by the report's; the rest of the page is kept.")
def report(dirs: tuple[Path, ...], out: Path, page: Path | None) -> None:
    """Lay out the evaluations in DIRS like the paper's Table 1, with its numbers beside."""
    from octoolbox.files import atomic_write
    from octoolbox_learn.experiments.report import load_evaluation, quote_tables, write_report

    try:
        evaluations = [load_evaluation(d) for d in dirs]
    except (FileNotFoundError, ValueError) as exc:
        raise click.BadParameter(str(exc), param_hint="DIRS") from None
    path = write_report(evaluations, out)
    click.echo(f"wrote {path}")
    if page is not None:
        text, changed = quote_tables(page.read_text(), path.read_text())
        atomic_write(page, lambda tmp: Path(tmp).write_text(text))
        click.echo(f"{page}: {changed} quoted table(s) updated")
