"""The ``--jobs`` / ``--ray`` options that ``octool reproduce`` and ``octool evaluate`` share.

They choose the backend of :mod:`octoolbox_learn.execution.executor`; :func:`run_pieces` runs the
pieces and
turns failed pieces into one error listing each by name (a missing ``cluster`` extra, an
unusable address or a relative ``--out`` are ``octoolbox_learn.execution.cluster.ClusterError``,
which the
``octool`` group prints as one line with exit 2).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import click

OUT_HELP = ("With --ray (other than local) it must be an absolute path that every node "
            "reaches (a shared filesystem, like Ray Tune's storage_path): workers write "
            "their run directories there.")


def executor_options(command: Callable[..., Any]) -> Callable[..., Any]:
    """Add ``--jobs`` and ``--ray`` to a click command."""
    command = click.option(
        "--ray", "ray_address", default=None, metavar="ADDRESS",
        help="Run every piece as a Ray task: 'local' (a one-machine cluster started here), "
             "'auto' (the cluster `ray start` joined this node to), ray://HOST:10001 (Ray "
             "client). Needs pip install 'octoolbox[cluster]'.")(command)
    return click.option(
        "--jobs", type=click.IntRange(min=1), default=1, show_default=True,
        help="Local worker processes (one torch thread each); 1 runs every piece in this "
             "process. Results do not depend on it.")(command)


def check_out(out: Path, ray_address: str | None, jobs: int = 1) -> Path:
    """``out``, absolute with ``--ray``, which refuses a relative one but for ``local``
    (:func:`octoolbox_learn.execution.cluster.check_out_dir`) and ``--jobs`` above 1 (usage errors,
    exit
    2)."""
    if ray_address is None:
        return out
    if jobs != 1:
        raise click.BadParameter(
            f"{jobs} local workers with --ray {ray_address}: the pieces run as Ray tasks, as "
            "many at once as the cluster has CPUs (or GPUs); drop --jobs", param_hint="'--jobs'")
    from octoolbox_learn.execution.cluster import check_out_dir

    return check_out_dir(ray_address, out)


def run_pieces(run: Callable[[], Any]) -> Any:
    """Call ``run()`` (which executes pieces); failed pieces become a click error (exit 1)."""
    from octoolbox_learn.execution.executor import PieceFailures

    try:
        return run()
    except PieceFailures as exc:
        raise click.ClickException(str(exc)) from None
