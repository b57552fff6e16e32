"""``formationkit bench``: the engine against the naive per-agent loop, measured in one run."""

from __future__ import annotations

import json
import sys
from typing import Annotated

import typer
from rich.table import Table

from ..errors import FormationError
from .common import err, fail, load, out

__all__ = ["bench"]

_TITLES = {
    "observer-4.34": "protocol (4.34), RK4, 2-D double integrators, mean in-degree ~4",
    "unicycles-deployment": "deployment (2.22)-(2.24), RK4, kinematic unicycles, dt = 0.02 s (task 1)",
    "space-deployment": "deployment in space (3.5)-(3.13), explicit Euler, holonomic robots, springs to the 2 "
    "nearest neighbours (KD-tree; naive: brute-force scan), dt = 0.01 s",
}


def _progress(row: dict) -> None:
    size = f", N = {row['n']}" if "n" in row else ""
    if row.get("kind") == "ensemble":
        size = f", {row['runs']} runs"
    err.print(f"{row['case']}{size}: done")


def _seconds(s: float) -> str:
    return f"{s:.3g}"


def _print_examples(rows: list[dict]) -> None:
    table = Table(
        title="the thesis's examples as users run them: `formationkit run NAME` (a subprocess, figures "
        "included) and simulate alone, each against --set 'simulation.engine=\"numpy\"' (ratio: NumPy's "
        "time over the default's)"
    )
    table.add_column("example", no_wrap=True)
    for col in (
        "engine",
        "run (s), default / NumPy",
        "ratio",
        "simulate (s), default / NumPy",
        "ratio",
        "vehicle-steps/s, default / NumPy",
    ):
        table.add_column(col, justify="right")
    for r in rows:
        table.add_row(
            r["case"],
            r["engine"],
            f"{_seconds(r['run_s'])} / {_seconds(r['numpy_run_s'])}",
            f"{r['run_ratio_to_numpy']:.2f}",
            f"{_seconds(r['simulate_s'])} / {_seconds(r['numpy_simulate_s'])}",
            f"{r['ratio_to_numpy']:.2f}",
            f"{r['vehicle_steps_per_s']:.3g} / {r['numpy_vehicle_steps_per_s']:.3g}",
        )
    out.print(table)


def _print_cold(r: dict) -> None:
    table = Table(
        title=f"cold start: the first simulate of {r['scenario']} in a fresh process, numba's cache empty "
        "(a temporary NUMBA_CACHE_DIR) and then warm"
    )
    for col in (
        "first simulate, cold (s)",
        "warm (s)",
        "difference (s)",
        "process, cold (s)",
        "process, warm (s)",
    ):
        table.add_column(col, justify="right")
    table.add_row(
        _seconds(r["cold_simulate_s"]),
        _seconds(r["warm_simulate_s"]),
        _seconds(r["compile_s"]),
        _seconds(r["cold_process_s"]),
        _seconds(r["warm_process_s"]),
    )
    out.print(table)


def _row_label(r: dict) -> str:
    if r.get("kind") == "ensemble":
        return f"ensemble, {r['runs']} runs"
    if r.get("kind") == "example":
        return f"{r['case']} (simulate)"
    return f"{r['case']}, N = {r['n']}"


def _print_contended(rows: list[dict]) -> None:
    from ..studies.bench import THREAD_RATIO_TARGET

    compiled = [r for r in rows if "thread_ratio" in r]
    if not compiled:
        return
    table = Table(
        title="contended (one busy process beside the bench): the compiled engine on numba's default threads "
        f"against one thread (NUMBA_NUM_THREADS=1), fresh processes, in agent- or vehicle-steps/s (`formationkit "
        f"run`: seconds); ratio: default threads' speed over one thread's, target >= {THREAD_RATIO_TARGET}"
    )
    table.add_column("row", no_wrap=True)
    for col in ("threads", "default threads", "one thread", "ratio", "target"):
        table.add_column(col, justify="right")

    def add(label, threads, default, one, ratio):
        met = "[green]met[/]" if ratio >= THREAD_RATIO_TARGET else "[red]missed[/]"
        table.add_row(label, str(threads), default, one, f"{ratio:.2f}", met)

    for r in compiled:
        add(
            _row_label(r),
            r["default_threads"],
            f"{r['default_threads_rate']:.3g}",
            f"{r['one_thread_rate']:.3g}",
            r["thread_ratio"],
        )
        if "run_thread_ratio" in r:
            add(
                f"{r['case']} (formationkit run)",
                r["default_threads"],
                f"{r['run_s']:.3g} s",
                f"{r['one_thread_run_s']:.3g} s",
                r["run_thread_ratio"],
            )
    out.print(table)


MAX_MIN_SECONDS = 60.0
"""Longest ``--min-seconds``: a bench repeats every measurement at least this long."""
MAX_SIZE = 1_000_000
"""Largest fleet a bench entry builds (a million agents already take gigabytes)."""


def _sizes(option: str, text: str, minimum: int = 1) -> list[int]:
    try:
        ns = [int(s) for s in text.split(",") if s.strip()]
        if ns and min(ns) < minimum:
            raise ValueError
        if ns and max(ns) > MAX_SIZE:
            fail(FormationError(f"{option} = {text!r}: at most {MAX_SIZE:,} agents per fleet"))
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
    examples: Annotated[
        bool,
        typer.Option(
            "--examples",
            help="measure the thesis's examples (ch2-uav-ugv, ch3-ex1, ch3-ex2, ch4-ex1, ch4-ex2) as users run "
            "them: `formationkit run NAME` end to end (a subprocess, figures included) and simulate alone, "
            "each against the NumPy engine; slow: minutes (about 8 on the project's 2-core machine, half of it "
            "ch4-ex2)",
        ),
    ] = False,
    example: Annotated[
        list[str] | None,
        typer.Option(
            "--example",
            help="one scenario (a built-in name or a .toml file) to measure as --examples does, instead of all "
            "five; repeat it for several",
            show_default=False,
        ),
    ] = None,
    cold: Annotated[
        bool,
        typer.Option(
            "--cold",
            help="SLOW (minutes): the first simulate of ch4-ex1 in a fresh process with an empty numba cache "
            "(a temporary NUMBA_CACHE_DIR, so the kernel compiles) against the same process with that cache warm",
        ),
    ] = False,
    contended: Annotated[
        bool,
        typer.Option(
            "--contended",
            help="measure with one CPU-bound busy process beside the bench, and each compiled row also on one "
            "numba thread (NUMBA_NUM_THREADS=1, fresh processes): the ratio default threads / one thread, "
            "issue 21's target >= 0.8",
        ),
    ] = False,
    min_seconds: Annotated[float, typer.Option(help="minimum timing per measurement [s]")] = 0.5,
) -> None:
    """Agent-steps per second of the batched engine against a naive per-agent loop, same run.

    Three entries: protocol (4.34) on double integrators, chapter 2's deployment of kinematic unicycles,
    and chapter 3's deployment of holonomic robots in space (with the seconds ``design`` took and the
    neighbour search's share of the engine's run).

    Naming the sizes of some entries (or --examples, --cold) only measures those entries; --contended
    measures whichever entries run with one busy process beside them.
    """
    from ..studies.bench import (
        COLD_SCENARIO,
        ENSEMBLE_RUNS,
        EXAMPLES,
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
        and not examples
        and not example
        and not cold
    ):
        sizes, unicycle_sizes, space_sizes, quadrotor_sizes = (
            ",".join(map(str, d)) for d in (OBSERVER_SIZES, UNICYCLE_SIZES, SPACE_SIZES, QUADROTOR_SIZES)
        )
        ensemble_runs = ENSEMBLE_RUNS
    if ensemble_runs is not None and ensemble_runs < 0:
        fail(FormationError(f"--ensemble-runs = {ensemble_runs}: expected 0 (skip) or a positive number of runs"))
    if not 0 < min_seconds <= MAX_MIN_SECONDS:
        fail(
            FormationError(
                f"--min-seconds = {min_seconds}: expected seconds in (0, {MAX_MIN_SECONDS:g}] (each measurement "
                "repeats until it has run this long, so a bench takes many times it)"
            )
        )
    ns = _sizes("--sizes", sizes or "")
    us = _sizes("--unicycle-sizes", unicycle_sizes or "")
    ss = _sizes("--space-sizes", space_sizes or "", minimum=2)
    qs = _sizes("--quadrotor-sizes", quadrotor_sizes or "")
    names = list(EXAMPLES) if examples else []
    names += [e for e in example or [] if e not in names]
    for name in names:
        load(name, None)  # a scenario that does not load is refused before anything is measured
    if not ns and not us and not ss and not qs and not ensemble_runs and not names and not cold:
        fail(
            FormationError(
                "nothing to measure: --sizes, --unicycle-sizes, --space-sizes and --quadrotor-sizes are all empty, "
                "--ensemble-runs is 0 and none of --examples, --example and --cold is given"
            )
        )
    rows = run_bench(
        ns,
        unicycle_sizes=us,
        space_sizes=ss,
        ensemble_runs=ensemble_runs or 0,
        quadrotor_sizes=qs,
        examples=names,
        cold=COLD_SCENARIO if cold else None,
        contended=contended,
        min_seconds=min_seconds,
        progress=None if json_output else _progress,
    )
    if json_output:
        sys.stdout.write(json.dumps(rows, indent=2) + "\n")
        return
    if contended:
        out.print("contended: every figure below was measured with one CPU-bound busy process beside the bench")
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
    examples_rows = [r for r in rows if r.get("kind") == "example"]
    if examples_rows:
        _print_examples(examples_rows)
    for r in rows:
        if r.get("kind") == "cold-start":
            _print_cold(r)
    if contended:
        _print_contended(rows)
