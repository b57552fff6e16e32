"""What every command shares: consoles, failing cleanly, progress bars, scenario arguments and ``--set``."""

from __future__ import annotations

import time
from typing import Annotated

import typer
from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

from ..errors import FormationError

__all__ = ["out", "err", "ScenarioArg", "SetOption", "fail", "LazyProgress", "load"]

out = Console()
err = Console(stderr=True)

ScenarioArg = Annotated[str, typer.Argument(help="built-in scenario name (see 'formationkit list') or a .toml path")]
SetOption = Annotated[list[str] | None, typer.Option(
    "--set", metavar="KEY=VALUE",
    help="override a scenario key, e.g. --set simulation.t_end=40 (repeatable; the value is TOML, "
         "a bare word is a string)")]


def fail(exc: Exception | str, code: int = 2) -> None:
    """Print ``error: <message>`` on stderr and exit with ``code`` (2: bad input)."""
    err.print(f"[bold red]error:[/] {exc}", highlight=False, markup=True, soft_wrap=True)
    raise typer.Exit(code)


def load(scenario: str, sets: list[str] | None):
    """The scenario with its ``--set`` overrides, or a clean exit with the loader's message."""
    from ..scenarios.load import load_scenario

    try:
        return load_scenario(scenario, overrides=tuple(sets or ()))
    except FormationError as exc:
        fail(exc)


class LazyProgress:
    """A Rich progress bar that appears only once a run has taken more than a second."""

    def __init__(self, total: float, label: str) -> None:
        self.total, self.label = total, label
        self.start = time.perf_counter()
        self.bar: Progress | None = None
        self.task = None

    def __call__(self, t: float) -> None:
        if self.bar is None:
            if time.perf_counter() - self.start < 1.0:
                return
            self.bar = Progress(TextColumn("{task.description}"), BarColumn(), TextColumn("t = {task.completed:.2f} s"),
                                TimeRemainingColumn(), console=err, transient=True)
            self.bar.start()
            self.task = self.bar.add_task(self.label, total=self.total)
        self.bar.update(self.task, completed=min(t, self.total))

    def close(self) -> None:
        if self.bar is not None:
            self.bar.stop()
