"""The command line: one Typer app assembled from one module per command family.

Commands print; they never compute beyond calling the pipeline
(``load_scenario -> design -> simulate -> evaluate``), the studies and the viewers.

Starting fast
-------------
``formationkit --help``, ``--version``, ``list`` and every input error must answer in
well under a second, so importing this package imports only Typer, Rich's console and
the command modules, and **a command module imports nothing heavy at module level**
(no NumPy, SciPy, SymPy, pydantic, xarray, matplotlib, dask): it imports what it needs
inside the command function.  ``tests/test_bad_inputs_cli.py`` checks this for every
module registered here.  Registering a command is one import and one line below.

Errors
------
The root group (:class:`~formationkit.cli.common.FormationGroup`) turns every failure
into one message and an exit code (0 ok, 1 diverged or degraded run, 2 bad input,
3 internal error, 130 interrupted); ``--debug`` also prints the traceback.
"""

from __future__ import annotations

from typing import Annotated

import typer

from .bench import bench
from .common import FormationGroup, set_debug
from .compare import compare_runs_command
from .lab import export, import_command
from .reproduce import reproduce
from .run import animate, check, list_command, run
from .shape import shape_app
from .studies import compare_protocols, delay_margin, study_app
from .sweep import sweep
from .view import report, view
from .warmup import warmup

__all__ = ["app", "main"]

app = typer.Typer(cls=FormationGroup, add_completion=False, no_args_is_help=True, pretty_exceptions_enable=False)


def _version(value: bool) -> None:
    if value:
        from .. import __version__

        typer.echo(f"formationkit {__version__}")
        raise typer.Exit()


@app.callback()
def _options(
    version: Annotated[
        bool, typer.Option("--version", callback=_version, is_eager=True, help="print the version and exit")
    ] = False,
    debug: Annotated[
        bool, typer.Option("--debug", help="print the traceback of an error too (also FORMATIONKIT_DEBUG=1)")
    ] = False,
) -> None:
    """Design, check and simulate distributed formation control (Allam 2021).

    Exit codes: 0 ok, 1 a run diverged or was degraded, 2 bad input, 3 internal error, 130 interrupted.
    """
    set_debug(debug)


# ---- commands: one line each (keep the modules' top-level imports light, see above)
app.command("list")(list_command)
app.command()(check)
app.command()(run)
app.command()(bench)
app.command("compare-protocols")(compare_protocols)
app.command("delay-margin")(delay_margin)
app.command("compare")(compare_runs_command)
app.command()(animate)
app.add_typer(shape_app, name="shape")
app.command()(sweep)
app.command()(reproduce)
app.add_typer(study_app, name="study")
app.command()(view)
app.command()(report)
app.command()(warmup)
app.command()(export)
app.command("import")(import_command)


def main() -> None:  # pragma: no cover
    app()
