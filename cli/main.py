"""The ``octool`` command-line interface (a click group).

Commands only parse options and call library functions.
"""

from __future__ import annotations

import os
import sys

import click

# numpy's BLAS serves small matrices here; its worker threads only compete with the
# work. Set before any command module imports numpy.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")


def set_threads(threads: int) -> None:
    """Use ``threads`` intra-op threads in torch (and OpenMP/MKL) from now on."""
    for name in ("OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[name] = str(threads)
    if "torch" in sys.modules:  # already imported: the variables above came too late
        sys.modules["torch"].set_num_threads(threads)


class _Group(click.Group):
    """Turns a damaged run file, or a command that needs PyTorch where it is missing, into a
    one-line error (exit 1), and a cluster that cannot be used (``learn.cluster.ClusterError``:
    Ray missing, a bad or unreachable ``--ray`` address, a relative ``--out``) into a one-line
    error with exit 2; no traceback."""

    def invoke(self, ctx: click.Context):
        from octoolbox.errors import LEARN_INSTALL, is_missing_torch

        try:
            return super().invoke(ctx)
        except Exception as exc:
            # a RunFileError comes from learn.runfiles, so it is imported when one is raised
            # (importing it here would need torch for every command)
            runfiles = sys.modules.get("learn.runfiles")
            if runfiles is not None and isinstance(exc, runfiles.RunFileError):
                raise click.ClickException(str(exc)) from None
            cluster = sys.modules.get("learn.cluster")
            if cluster is not None and isinstance(exc, cluster.ClusterError):
                raise click.UsageError(str(exc)) from None  # no context: one line
            if is_missing_torch(exc):
                name = ctx.invoked_subcommand or "this command"
                raise click.ClickException(
                    f"octool {name} needs PyTorch here, which is not installed: {LEARN_INSTALL}"
                ) from None
            raise


@click.group(cls=_Group, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="octoolbox")
@click.option("--threads", type=click.IntRange(min=1), default=None, envvar="OCTOOL_THREADS",
              help="torch intra-op threads per process (default 1, or $OMP_NUM_THREADS when "
                   "set). More than one pays only on an otherwise idle machine with cores "
                   "to spare; measurements in docs/benchmarks.md.")
@click.option("--module", "modules", multiple=True, metavar="MODULE", envvar="OCTOOL_MODULES",
              help="Import MODULE first (repeatable; the current directory is searched last, so "
                   "its files never replace installed packages): a "
                   "module that registers plants and tasks (octoolbox.plants.register_plant, "
                   "octoolbox.tasks.register_task) makes them usable by --plant.")
def main(threads: int | None, modules: tuple[str, ...]) -> None:
    """octoolbox: optimal control on symbolic CasADi plants."""
    if threads is not None or "OMP_NUM_THREADS" not in os.environ:
        set_threads(threads or 1)
    import_modules(modules)


def import_modules(modules: tuple[str, ...]) -> None:
    """Import user modules by name; the current directory is searched after everything else.

    A module (or package) of the current directory is found only when no installed module
    has its name: a ``learn.py`` or ``cli/`` there never replaces the toolbox's own packages,
    now or when a command imports them later. A finder at the end of ``sys.meta_path`` does
    this (appending the directory to ``sys.path`` would not: the finder of an editable
    install runs after every ``sys.path`` entry).
    """
    import importlib

    if modules:
        _search_last(os.getcwd())
    for name in modules:
        try:
            importlib.import_module(name)
        except ImportError as exc:
            raise click.BadParameter(f"cannot import {name!r}: {exc}",
                                     param_hint="'--module'") from None


class _LastFinder:
    """A meta path finder for the top-level modules of one directory, consulted last."""

    def __init__(self, directory: str):
        self.directory = directory

    def find_spec(self, fullname, path=None, target=None):
        if path is not None:  # a submodule: its package's __path__ finds it
            return None
        from importlib.machinery import PathFinder

        return PathFinder.find_spec(fullname, [self.directory])


def _search_last(directory: str) -> None:
    """Let ``import`` find the modules of ``directory`` when nothing else has their name."""
    directory = os.path.abspath(directory)
    if directory in map(os.path.abspath, sys.path):
        return  # python -m cli.main from there, or PYTHONPATH: already searched, as before
    if not any(isinstance(f, _LastFinder) and f.directory == directory for f in sys.meta_path):
        sys.meta_path.append(_LastFinder(directory))


def _register() -> None:
    from cli.evaluate import evaluate_command
    from cli.expert import expert
    from cli.imitate import imitate
    from cli.report import report
    from cli.reproduce import reproduce
    from cli.tune import tune

    main.add_command(expert)
    main.add_command(imitate)
    main.add_command(evaluate_command, "evaluate")
    main.add_command(report)
    main.add_command(reproduce)
    main.add_command(tune)


_register()

if __name__ == "__main__":
    main()
