"""The command line: one Typer app assembled from one module per command family.

Commands print; they never compute beyond calling the pipeline
(``load_scenario -> design -> simulate -> evaluate``), the studies and the viewers.
"""

from __future__ import annotations

import typer

from .bench import bench
from .compare import compare_runs_command
from .run import animate, check, list_command, run
from .shape import shape_app
from .studies import compare_protocols, delay_margin

__all__ = ["app", "main"]

app = typer.Typer(add_completion=False, no_args_is_help=True,
                  help="Design, check and simulate distributed formation control (Allam 2021).")
app.command("list")(list_command)
app.command()(check)
app.command()(run)
app.command()(bench)
app.command("compare-protocols")(compare_protocols)
app.command("delay-margin")(delay_margin)
app.command("compare")(compare_runs_command)
app.command()(animate)
app.add_typer(shape_app, name="shape")


def main() -> None:  # pragma: no cover
    app()
