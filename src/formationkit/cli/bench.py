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
    "space-deployment": "deployment in space (3.5)-(3.13), explicit Euler, holonomic robots, springs to the 2 "
    "nearest neighbours (KD-tree; naive: brute-force scan), dt = 0.01 s",
}


def _sizes(option: str, text: str, minimum: int = 1) -> list[int]:
    try:
        ns = [int(s) for s in text.split(",") if s.strip()]
        if ns and min(ns) < minimum:
            raise ValueError
    except ValueError:
        what = "positive integers" if minimum == 1 else f"integers >= {minimum}"
        fail(
            FormationError(
                f"{option} = {text!r}: expected comma-separated {what}, e.g. 10,100 (or '' to skip the entry)"
            )
        )
    return ns


def bench(
    json_output: Annotated[bool, typer.Option("--json", help="print JSON (a list of rows)")] = False,
    sizes: Annotated[
        str | None,
        typer.Option(
            help="comma-separated fleet sizes of protocol (4.34), '' to skip it (default: 10,100,1000,10000; "
            "none when only other entries' sizes are given)",
            show_default=False,
        ),
    ] = None,
    unicycle_sizes: Annotated[
        str | None,
        typer.Option(
            help="comma-separated fleet sizes of the unicycles' deployment, '' to skip it (default: 10000; "
            "none when only other entries' sizes are given)",
            show_default=False,
        ),
    ] = None,
    space_sizes: Annotated[
        str | None,
        typer.Option(
            help="comma-separated fleet sizes (>= 2) of chapter 3's deployment in space, '' to skip it (default: "
            "10000; none when only other entries' sizes are given)",
            show_default=False,
        ),
    ] = None,
    quadrotor_sizes: Annotated[
        str | None,
        typer.Option(
            help="comma-separated fleet sizes of the quadrotor fleets (protocol (4.56), boundary layer), '' to skip "
            "it (default: 6,6000; none when only other entries' sizes are given)",
            show_default=False,
        ),
    ] = None,
    ensemble_runs: Annotated[
        int | None,
        typer.Option(
            help="runs of the ensemble entry (10-agent copies batched in one compiled run), 0 to skip it (default: "
            "1000; none when only other entries' sizes are given)",
            show_default=False,
        ),
    ] = None,
    min_seconds: Annotated[float, typer.Option(help="minimum timing per measurement [s]")] = 0.5,
) -> None:
    """Agent-steps per second of the batched engine against a naive per-agent loop, same run.

    Three entries: protocol (4.34) on double integrators, chapter 2's deployment of kinematic unicycles,
    and chapter 3's deployment of holonomic robots in space (with the seconds ``design`` took and the
    neighbour search's share of the engine's run).

    Naming the sizes of some entries only measures those entries.
    """
    from ..studies.bench import (
        ENSEMBLE_RUNS,
        OBSERVER_SIZES,
        QUADROTOR_SIZES,
        SPACE_SIZES,
        UNICYCLE_SIZES,
        run_bench,
    )

    if (
        sizes is None
        and unicycle_sizes is None
        and space_sizes is None
        and ensemble_runs is None
        and quadrotor_sizes is None
    ):
        sizes, unicycle_sizes, space_sizes, quadrotor_sizes = (
            ",".join(map(str, d)) for d in (OBSERVER_SIZES, UNICYCLE_SIZES, SPACE_SIZES, QUADROTOR_SIZES)
        )
        ensemble_runs = ENSEMBLE_RUNS
    if ensemble_runs is not None and ensemble_runs < 0:
        fail(FormationError(f"--ensemble-runs = {ensemble_runs}: expected 0 (skip) or a positive number of runs"))
    if not min_seconds > 0 or min_seconds == float("inf"):
        fail(FormationError(f"--min-seconds = {min_seconds}: expected a positive, finite number of seconds"))
    ns = _sizes("--sizes", sizes or "")
    us = _sizes("--unicycle-sizes", unicycle_sizes or "")
    ss = _sizes("--space-sizes", space_sizes or "", minimum=2)
    qs = _sizes("--quadrotor-sizes", quadrotor_sizes or "")
    if not ns and not us and not ss and not qs and not ensemble_runs:
        fail(
            FormationError(
                "nothing to measure: --sizes, --unicycle-sizes and --space-sizes are all empty and --ensemble-runs is 0"
            )
        )
    rows = run_bench(
        ns,
        unicycle_sizes=us,
        space_sizes=ss,
        ensemble_runs=ensemble_runs or 0,
        quadrotor_sizes=qs,
        min_seconds=min_seconds,
        progress=None if json_output else (lambda r: err.print(f"{r['case']}, N = {r['n']}: done")),
    )
    if json_output:
        sys.stdout.write(json.dumps(rows, indent=2) + "\n")
        return
    for case, title in _TITLES.items():
        case_rows = [r for r in rows if r["case"] == case]
        if not case_rows:
            continue
        table = Table(title=title)
        extra = "design_s" in case_rows[0]
        for col in ("N", "agent-steps/s", "naive agent-steps/s", "ratio") + (
            ("design (s)", "neighbour search") if extra else ()
        ):
            table.add_column(col, justify="right")
        for r in case_rows:
            cells = [
                str(r["n"]),
                f"{r['agent_steps_per_s']:.3g}",
                f"{r['naive_agent_steps_per_s']:.3g}",
                f"{r['ratio']:.1f}",
            ]
            if extra:
                cells += [f"{r['design_s']:.2g}", f"{r['neighbour_share']:.0%}"]
            table.add_row(*cells)
        out.print(table)
    quad = [r for r in rows if r.get("kind") == "quadrotor-fleet"]
    if quad:
        table = Table(
            title="quadrotor fleets: protocol (4.56), boundary layer, nonlinear vehicles and cascade, RK4 at 5 ms"
        )
        for col in ("N", "vehicle-steps/s (compiled)", "NumPy engine", "ratio"):
            table.add_column(col, justify="right")
        for r in quad:
            table.add_row(
                str(r["n"]),
                f"{r['vehicle_steps_per_s']:.3g}",
                f"{r['numpy_vehicle_steps_per_s']:.3g}",
                f"{r['ratio_to_numpy']:.1f}",
            )
        out.print(table)
    for r in rows:
        if r.get("kind") != "ensemble":
            continue
        table = Table(
            title=f"ensemble: {r['runs']} runs of protocol (4.34), N = {r['n']}, {r['steps']} RK4 steps "
            "each, batched in one compiled run"
        )
        for col in (
            "agent-steps/s",
            "sequential (NumPy)",
            "speedup",
            "sequential (compiled)",
            "speedup",
            "end to end speedup",
        ):
            table.add_column(col, justify="right")
        table.add_row(
            f"{r['agent_steps_per_s']:.3g}",
            f"{r['sequential_agent_steps_per_s']:.3g}",
            f"{r['speedup']:.1f}",
            f"{r['sequential_compiled_agent_steps_per_s']:.3g}",
            f"{r['speedup_over_compiled']:.1f}",
            f"{r['end_to_end_speedup']:.1f}",
        )
        out.print(table)
