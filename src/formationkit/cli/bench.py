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

_TITLES = {
    "observer-4.34": "protocol (4.34), RK4, 2-D double integrators, mean in-degree ~4",
    "unicycles-deployment": "deployment (2.22)-(2.24), RK4, kinematic unicycles, dt = 0.02 s (task 1)",
}


def _sizes(option: str, text: str) -> list[int]:
    try:
        ns = [int(s) for s in text.split(",") if s.strip()]
        if ns and min(ns) < 1:
            raise ValueError
    except ValueError:
        fail(FormationError(f"{option} = {text!r}: expected comma-separated positive integers, e.g. 10,100 "
                            "(or '' to skip the entry)"))
    return ns


def bench(
    json_output: Annotated[bool, typer.Option("--json", help="print JSON (a list of rows)")] = False,
    sizes: Annotated[str | None, typer.Option(
        help="comma-separated fleet sizes of protocol (4.34), '' to skip it (default: 10,100,1000,10000; "
             "none when only --unicycle-sizes is given)", show_default=False)] = None,
    unicycle_sizes: Annotated[str | None, typer.Option(
        help="comma-separated fleet sizes of the unicycles' deployment, '' to skip it (default: 10000; "
             "none when only --sizes is given)", show_default=False)] = None,
    min_seconds: Annotated[float, typer.Option(help="minimum timing per measurement [s]")] = 0.5,
) -> None:
    """Agent-steps per second of the batched engine against a naive per-agent loop, same run.

    Two entries: protocol (4.34) on double integrators, and chapter 2's deployment of kinematic unicycles.

    Naming the sizes of one entry only measures that entry.
    """
    from ..studies.bench import OBSERVER_SIZES, UNICYCLE_SIZES, run_bench

    if sizes is None and unicycle_sizes is None:
        sizes, unicycle_sizes = ",".join(map(str, OBSERVER_SIZES)), ",".join(map(str, UNICYCLE_SIZES))
    ns = _sizes("--sizes", sizes or "")
    us = _sizes("--unicycle-sizes", unicycle_sizes or "")
    if not ns and not us:
        fail(FormationError("nothing to measure: --sizes and --unicycle-sizes are both empty"))
    rows = run_bench(ns, unicycle_sizes=us, min_seconds=min_seconds,
                     progress=None if json_output else (lambda r: err.print(f"{r['case']}, N = {r['n']}: done")))
    if json_output:
        sys.stdout.write(json.dumps(rows, indent=2) + "\n")
        return
    for case, title in _TITLES.items():
        case_rows = [r for r in rows if r["case"] == case]
        if not case_rows:
            continue
        table = Table(title=title)
        for col in ("N", "agent-steps/s", "naive agent-steps/s", "ratio"):
            table.add_column(col, justify="right")
        for r in case_rows:
            table.add_row(str(r["n"]), f"{r['agent_steps_per_s']:.3g}", f"{r['naive_agent_steps_per_s']:.3g}",
                          f"{r['ratio']:.1f}")
        out.print(table)
