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
    one-line error (exit 1), and a cluster that cannot be used
    (``octoolbox_learn.execution.cluster.ClusterError``: Ray missing, a bad or unreachable
    ``--ray`` address,
    a relative ``--out``) into a one-line error with exit 2; no traceback."""

    def invoke(self, ctx: click.Context):
        from octoolbox.checks import LEARN_INSTALL, is_missing_torch

        try:
            return super().invoke(ctx)
        except Exception as exc:
            # a RunFileError comes from octoolbox_learn.runfiles, so it is imported when one is
            # raised
            # (importing it here would need torch for every command)
            runfiles = sys.modules.get("octoolbox_learn.runfiles")
            if runfiles is not None and isinstance(exc, runfiles.RunFileError):
                raise click.ClickException(str(exc)) from None
            cluster = sys.modules.get("octoolbox_learn.execution.cluster")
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
                   "octoolbox.protocol.tasks.register_task) makes them usable by --plant.")
def main(threads: int | None, modules: tuple[str, ...]) -> None:
    """octoolbox: optimal control on symbolic CasADi plants."""
    if threads is not None or "OMP_NUM_THREADS" not in os.environ:
        set_threads(threads or 1)
    import_modules(modules)


def import_modules(modules: tuple[str, ...]) -> None:
    """Import user modules by name, the current directory searched after everything else
    (:func:`octoolbox.plants.import_user_modules`); a usage error names one that fails."""
    from octoolbox.plants import import_user_modules

    try:
        import_user_modules(modules, os.getcwd())
    except ImportError as exc:
        raise click.BadParameter(str(exc), param_hint="'--module'") from None


def _register() -> None:
    from octoolbox_cli.evaluate import evaluate_command
    from octoolbox_cli.expert import expert
    from octoolbox_cli.imitate import imitate
    from octoolbox_cli.report import report
    from octoolbox_cli.reproduce import reproduce
    from octoolbox_cli.tune import tune

    main.add_command(expert)
    main.add_command(imitate)
    main.add_command(evaluate_command, "evaluate")
    main.add_command(report)
    main.add_command(reproduce)
    main.add_command(tune)


_register()

if __name__ == "__main__":
    main()
