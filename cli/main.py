"""The ``octool`` command-line interface (a click group).

Commands only parse options and call library functions.
"""

from __future__ import annotations

import click


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="octoolbox")
def main() -> None:
    """octoolbox: optimal control on symbolic CasADi plants."""


def _register() -> None:
    from cli.evaluate import evaluate_command
    from cli.expert import expert
    from cli.imitate import imitate
    from cli.report import report
    from cli.reproduce import reproduce

    main.add_command(expert)
    main.add_command(imitate)
    main.add_command(evaluate_command, "evaluate")
    main.add_command(report)
    main.add_command(reproduce)


_register()

if __name__ == "__main__":
    main()
