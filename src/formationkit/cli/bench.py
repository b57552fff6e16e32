"""``formationkit bench``: the engine against the naive per-agent loop, measured in one run."""

from __future__ import annotations

import json
import sys
from typing import Annotated

import typer
from rich.table import Table

from ..errors import FormationError
from .common import err, fail, out

__all__ = ["bench"]


def bench(
    json_output: Annotated[bool, typer.Option("--json", help="print JSON")] = False,
    sizes: Annotated[str, typer.Option(help="comma-separated fleet sizes")] = "10,100,1000,10000",
    min_seconds: Annotated[float, typer.Option(help="minimum timing per measurement [s]")] = 0.5,
) -> None:
    """Agent-steps per second of protocol (4.34) (RK4) against a naive per-agent loop, same run."""
    from ..studies.bench import run_bench

    try:
        ns = [int(s) for s in sizes.split(",") if s.strip()]
        if not ns or min(ns) < 1:
            raise ValueError
    except ValueError:
        fail(FormationError(f"--sizes = {sizes!r}: expected comma-separated positive integers, e.g. 10,100"))
    table = Table(title="protocol (4.34), RK4, 2-D double integrators, mean in-degree ~4")
    for col in ("N", "agent-steps/s", "naive agent-steps/s", "ratio"):
        table.add_column(col, justify="right")
    rows = run_bench(ns, min_seconds=min_seconds,
                     progress=None if json_output else (lambda r: err.print(f"N = {r['n']}: done")))
    if json_output:
        sys.stdout.write(json.dumps(rows, indent=2) + "\n")
        return
    for r in rows:
        table.add_row(str(r["n"]), f"{r['agent_steps_per_s']:.3g}", f"{r['naive_agent_steps_per_s']:.3g}",
                      f"{r['ratio']:.1f}")
    out.print(table)
