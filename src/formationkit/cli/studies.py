"""Studies on the command line: ``compare-protocols``, ``delay-margin`` and ``study`` (printing only).

All of them run on the sweep machinery (:mod:`formationkit.studies.runs`): the same progress
report, parallelism (``--workers``, ``--scheduler``) and, given ``-o DIR``, resumption.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from ..errors import FormationError
from .common import (
    OverwriteOption,
    ScenarioArg,
    SetOption,
    escape,
    fail,
    interrupted_exit,
    load,
    not_an_input,
    out,
    output_file,
)
from .sweep import SchedulerOption, SweepBar, open_pool_or_fail

__all__ = ["compare_protocols", "delay_margin", "study_app"]

study_app = typer.Typer(no_args_is_help=True, help="Built-in studies, run as sweeps (table and figure).")

StudyDirOption = Annotated[
    Path | None, typer.Option("-o", "--output", help="study directory: keeps every finished run, so a rerun resumes")
]
SmallWorkersOption = Annotated[
    int,
    typer.Option(help="worker processes: 1 = in this process (default), 0 = one per core, n = a local Dask cluster"),
]


def _study_directory(path: Path | None, study: str, parameters: dict, reads: tuple = ()):
    """The study's directory (refusing one that holds another study, or a file in ``reads``), or None
    without ``-o``."""
    if path is None:
        return None
    try:
        not_an_input(path, reads)
    except FormationError as exc:
        fail(exc)
    import hashlib

    import tomli_w

    from ..studies.sweep import SweepDirectory

    text = tomli_w.dumps({"study": study, **parameters})
    try:
        return SweepDirectory(path, text, hashlib.sha256(text.encode()).hexdigest(), "study.toml")
    except FormationError as exc:
        fail(exc)


_CHAPTER = {"tvf": "a chapter-4 scenario", "uav-ugv": "a chapter-2 mission", "space-curve": "a chapter-3 deployment"}


def _chapter_4_only(sc, command: str, scenario: str) -> None:
    """Refuse a scenario that is not chapter 4's (a ``[formation]``): the study's protocols and delays are (4.x)."""
    kind = sc.mission_kind.value
    if kind != "tvf":
        fail(
            FormationError(
                f"{command} {scenario}: {scenario} is {_CHAPTER.get(kind, kind)} ([mission] kind = {kind!r}); "
                f"{command} takes chapter-4 scenarios (a [formation] table), e.g. ch4-ex1, ch4-ex2, "
                "ch4-ex3-delays (see 'formationkit list')"
            )
        )


MAX_ITERATIONS = 30
"""Most bisection steps: 30 bracket a margin to ``upper / 1e9``, below what a simulated error resolves."""

LimitOption = Annotated[int, typer.Option(help="largest study run without --yes")]
YesOption = Annotated[bool, typer.Option("--yes", help="run a study larger than --limit")]


def _bounded(*, iterations: int | None = None, seed: int | None = None, graphs: int | None = None) -> None:
    """Refuse a study's sizes that would crash later or never end (exit 2, naming the option and its bound)."""
    if iterations is not None and iterations > MAX_ITERATIONS:
        fail(
            FormationError(
                f"--iterations = {iterations}: at most {MAX_ITERATIONS} (they bracket a margin to --upper / 2^30, "
                "finer than a simulated error can tell)"
            )
        )
    if seed is not None and seed < 0:
        fail(FormationError(f"--seed = {seed}: expected a seed >= 0"))
    if graphs is not None and graphs < 1:
        fail(FormationError(f"--graphs = {graphs}: expected at least 1 graph"))


def _within_limit(runs: int, limit: int, yes: bool, what: str) -> None:
    """Refuse a study of more than ``limit`` runs unless ``--yes`` (as ``sweep`` does)."""
    if runs > limit and not yes:
        fail(
            FormationError(
                f"{what}: the study plans up to {runs} runs, more than the limit of {limit}: pass --yes to run "
                "it (or --limit N), or make it smaller"
            )
        )


def _run_study(directory, workers: int, scheduler: str | None, label: str, work):
    """Run ``work(pool, store, progress)`` with a progress bar, in ``directory`` when given."""
    pool = open_pool_or_fail(workers, scheduler)
    bar = SweepBar(label)
    store = None
    if directory is not None:
        directory.create()
        store = directory.store()
    try:
        return work(pool, store, bar)
    except KeyboardInterrupt as exc:
        bar.close()
        pool.close()  # the cluster's worker processes stop before this one does
        where = f"; the finished runs are kept in {directory.path}/, rerun to resume" if directory else ""
        interrupted_exit(exc, where)
    finally:
        bar.close()
        pool.close()


def compare_protocols(
    scenario: ScenarioArg,
    json_output: Annotated[bool, typer.Option("--json", help="print JSON")] = False,
    sets: SetOption = None,
    output: StudyDirOption = None,
    workers: SmallWorkersOption = 1,
    scheduler: SchedulerOption = None,
) -> None:
    """Bytes each agent sends per second against the final tracking error, for (4.3), (4.9), (4.25), (4.34), (4.56).

    Measures the reduced-exchange claim of Remark 4.24 on one scenario, with the background protocols
    (4.3) and (4.9) of section 4.2 as baselines; each row says what its protocol needs.  Where
    a protocol's assumption fails on it, the nearest variant that satisfies it
    is run, and the table says what was changed.  With -o DIR the rows are kept
    (DIR/results.parquet) and a rerun reuses them.
    """
    from ..studies.compare import compare_protocols as compare

    sc = load(scenario, sets)
    _chapter_4_only(sc, "compare-protocols", scenario)
    base = sc.model_dump(mode="json", exclude_none=True)
    directory = _study_directory(output, "compare-protocols", {"scenario": base}, reads=(scenario,))
    rows = _run_study(
        directory,
        workers,
        scheduler,
        f"compare-protocols {base['name']}",
        lambda pool, store, bar: compare(base, progress=bar, pool=pool, store=store),
    )
    if directory is not None:
        from ..studies.sweep import write_table

        write_table(rows, directory.table)
    nothing_ran = bool(rows) and all(r["status"] in ("refused", "failed") for r in rows)  # issue 13: exit 2
    if json_output:
        sys.stdout.write(json.dumps(rows, indent=2) + "\n")
        if nothing_ran:
            raise typer.Exit(2)
        return
    table = Table(title=f"information exchange against tracking ({base['name']})")
    for col in (
        "protocol",
        "floats per agent and step",
        "bytes per agent and s",
        "final max ||e_y||",
        "status",
    ):  # the notes follow the table, so that it fits 80 columns
        table.add_column(col, justify="right" if col != "protocol" else "left")
    for r in rows:
        table.add_row(
            r["protocol"],
            str(r.get("floats_per_agent_step", "-")),
            "-" if r["bytes_per_agent_per_s"] is None else f"{r['bytes_per_agent_per_s']:.4g}",
            "-" if r["output_error_final_max"] is None else f"{r['output_error_final_max']:.3e}",
            r["status"],
        )
    out.print(table)
    for r in rows:
        if r.get("needs"):
            out.print(f"{r['protocol']} needs: {escape(r['needs'])}", highlight=False)
    for r in rows:
        if r["note"]:
            out.print(f"{r['protocol']} {r['kind']}: {escape(r['note'])}", highlight=False)
    if nothing_ran:
        fail(f"{scenario}: no protocol ran: every variant was refused or failed (the notes above say why)")


def delay_margin(
    scenario: ScenarioArg,
    json_output: Annotated[bool, typer.Option("--json", help="print JSON")] = False,
    band: Annotated[
        float | None,
        typer.Option(
            help="final output error that counts as settled [m]; default: the scenario's metrics.settling_band"
        ),
    ] = None,
    upper: Annotated[float, typer.Option(help="largest delay tried [s]")] = 1.0,
    iterations: Annotated[int, typer.Option(help="bisection steps per delay kind")] = 7,
    plot: Annotated[str | None, typer.Option(help="write a PNG of final error against delay")] = None,
    overwrite: OverwriteOption = False,
    sets: SetOption = None,
    output: StudyDirOption = None,
    workers: SmallWorkersOption = 1,
    scheduler: SchedulerOption = None,
) -> None:
    """Largest uniform output delay and input delay under which the formation error still settles.

    Both delay kinds are bisected together, each step one batch of runs (parallel with --workers).
    With -o DIR every trial is kept (DIR/results.parquet, DIR/figures/delay_margin.png) and reused
    by a rerun.
    """
    if upper <= 0 or iterations < 1:
        fail(FormationError(f"--upper = {upper} and --iterations = {iterations}: expected > 0 and >= 1"))
    _bounded(iterations=iterations)
    if band is not None and not band > 0:
        fail(FormationError(f"--band = {band}: expected a positive final error [m]"))
    if plot is not None:
        not_an_input(plot, [scenario], option="--plot")
    plot_path = None if plot is None else output_file(plot, overwrite, option="--plot", default="delay_margin.png")
    from ..studies.delay_margin import delay_margins
    from ..synthesis.plan import design

    sc = load(scenario, sets)
    _chapter_4_only(sc, "delay-margin", scenario)
    band_v = band if band is not None else sc.metrics.settling_band
    try:
        plan = design(sc)  # once: the delays change only the network
    except FormationError as exc:
        fail(f"{scenario}: {exc}")
    directory = _study_directory(
        output,
        "delay-margin",
        {
            "band": band_v,
            "upper": upper,
            "iterations": iterations,
            "scenario": sc.model_dump(mode="json", exclude_none=True),
        },
        reads=(scenario,),
    )

    def work(pool, store, bar):
        return delay_margins({sc.name: plan}, band_v, upper, iterations, pool=pool, store=store, progress=bar)

    try:
        searches = _run_study(directory, workers, scheduler, f"delay-margin {sc.name}", work)
    except FormationError as exc:
        fail(f"{scenario}: {exc}")
    margins = {s.which: s.margin for s in searches}
    curves = {s.which: s.points for s in searches}
    result = {
        "output_delay_margin": margins["output_delay"],
        "input_delay_margin": margins["input_delay"],
        "band": band_v,
        "upper": upper,
        "points": {
            w: [{"delay": d, "output_error_final_max": e, "status": s} for d, e, s in sorted(c)]
            for w, c in curves.items()
        },
    }
    from ..viz.plots import plot_delay_margin

    if directory is not None:
        from ..studies.sweep import write_table

        write_table([{"which": w, **p} for w, pts in result["points"].items() for p in pts], directory.table)
        plot_delay_margin(curves, band_v, directory.figures / "delay_margin.png")
    if plot_path is not None:
        plot_delay_margin(curves, band_v, plot_path, overwrite=overwrite)
    if json_output:
        sys.stdout.write(json.dumps(result, indent=2) + "\n")
        return
    resolution = upper / 2**iterations  # the bisection brackets each margin to this
    diverged = sorted(d * 1e3 for c in curves.values() for d, _, st in c if st == "diverged")
    out.print(
        f"output-delay margin: {margins['output_delay'] * 1e3:.1f} ms; "
        f"input-delay margin: {margins['input_delay'] * 1e3:.1f} ms (settled: final error <= {band_v:g}; "
        f"resolution {resolution * 1e3:.3g} ms: {iterations} bisection steps over [0, {upper:g}] s)",
        highlight=False,
    )
    if any(m == 0 for m in margins.values()):
        out.print(
            f"a margin of 0 ms means that the smallest delay tried, {resolution * 1e3:.3g} ms, did not "
            "settle; more --iterations or a smaller --upper resolve it",
            highlight=False,
        )
    if diverged:
        out.print(
            f"diverged at {', '.join(f'{d:.1f}' for d in diverged)} ms; every other unsettled run finished "
            "with a final error above the band",
            highlight=False,
        )


@study_app.command("convergence")
def convergence(
    output: Annotated[Path, typer.Option("-o", "--output", help="sweep directory (rerun to resume)")] = Path(
        "out/study-convergence"
    ),
    scenario: Annotated[str, typer.Option(help="base scenario (its graph is replaced)")] = "ch4-ex1",
    graphs: Annotated[int, typer.Option(help="number of random leader-rooted graphs")] = 12,
    seed: Annotated[int, typer.Option(help="seed of the graph family")] = 0,
    t_end: Annotated[float, typer.Option(help="simulated time per run [s]")] = 20.0,
    max_degree: Annotated[float, typer.Option(help="largest mean in-degree of the family")] = 3.5,
    workers: Annotated[int, typer.Option(help="worker processes: 0 = one per core, 1 = in this process")] = 0,
    scheduler: SchedulerOption = None,
    limit: LimitOption = 1000,
    yes: YesOption = False,
) -> None:
    """Convergence rate of the tracking error against lambda_0 of Lemma 4.2 over random graphs (Remark 4.28).

    A sweep with one variant per graph: DIR/sweep.toml, DIR/results.parquet (lambda0, g_min, g_max,
    mean_in_degree, convergence_rate, ...) and DIR/figures/convergence.png.
    """
    _bounded(seed=seed, graphs=graphs)
    if not t_end > 0 or t_end == float("inf"):
        fail(FormationError(f"--t-end = {t_end}: expected a positive, finite simulated time [s]"))
    from ..studies.sweep import base_document, prepare, run_sweep, sweep_directory
    from ..studies.topology import convergence_study, rank_correlation, topology_measures
    from ..viz.studies import plot_convergence

    try:
        base = load(scenario, None)
        spec = convergence_study(scenario, graphs, seed, t_end, max_degree, base.graph.followers)
        resolved = spec.resolved(base_document(spec))
        tasks = prepare(
            resolved, source=f"study convergence ({scenario})", limit=limit, yes=yes, measures=(topology_measures,)
        )
        directory = sweep_directory(output, resolved)
    except FormationError as exc:
        fail(exc)
    rows = _run_study(
        None,
        workers,
        scheduler,
        "study convergence",
        lambda pool, store, bar: run_sweep(resolved, directory, pool, tasks, progress=bar, figures=False),
    )
    figure = plot_convergence(rows, directory.figures / "convergence.png")
    table = Table(title=f"convergence against lambda_0 ({scenario}, {graphs} random leader-rooted graphs)")
    for col in ("graph", "edges/follower", "lambda_0", "min g", "rate [1/s]", "final ||e_y|| max", "status"):
        table.add_column(col, justify="right")
    for r in rows:
        rate = r.get("convergence_rate")
        table.add_row(
            r["variant"],
            f"{r.get('mean_in_degree', 0):.2f}",
            f"{r.get('lambda0', float('nan')):.4g}",
            f"{r.get('g_min') or float('nan'):.4g}",
            "-" if rate is None else f"{rate:.4f}",
            f"{r.get('output_error_final_max') or float('nan'):.3e}",
            r["status"],
        )
    out.print(table)
    rho = rank_correlation([r.get("lambda0") for r in rows], [r.get("convergence_rate") for r in rows])
    out.print(
        f"rank correlation (Spearman) of rate and lambda_0: {'-' if rho is None else f'{rho:+.2f}'}; "
        f"wrote {directory.table} and {figure}"
    )


@study_app.command("delay-margins")
def delay_margins_study(
    output: Annotated[Path, typer.Option("-o", "--output", help="study directory (rerun to resume)")] = Path(
        "out/study-delay-margins"
    ),
    scenario: Annotated[str, typer.Option(help="base scenario (its graph is replaced)")] = "ch4-ex1",
    graphs: Annotated[int, typer.Option(help="number of random leader-rooted graphs")] = 5,
    seed: Annotated[int, typer.Option(help="seed of the graph family")] = 0,
    max_degree: Annotated[float, typer.Option(help="largest mean in-degree of the family")] = 3.5,
    band: Annotated[
        float | None,
        typer.Option(help="final output error that counts as settled; default: the scenario's metrics.settling_band"),
    ] = None,
    upper: Annotated[float, typer.Option(help="largest delay tried [s]")] = 1.0,
    iterations: Annotated[int, typer.Option(help="bisection steps per delay kind")] = 6,
    sets: SetOption = None,
    workers: Annotated[int, typer.Option(help="worker processes: 0 = one per core, 1 = in this process")] = 0,
    scheduler: SchedulerOption = None,
    limit: LimitOption = 1000,
    yes: YesOption = False,
) -> None:
    """Output- and input-delay margins over a family of random leader-rooted graphs.

    Writes DIR/study.toml, DIR/results.parquet (one row per graph: lambda0, mean_in_degree, both
    margins), DIR/rows/ (every trial, reused by a rerun) and DIR/figures/delay_margins.png.
    """
    if upper <= 0 or iterations < 1:
        fail(FormationError(f"--upper = {upper} and --iterations = {iterations}: expected > 0 and >= 1"))
    _bounded(iterations=iterations, seed=seed, graphs=graphs)
    _within_limit(graphs * (2 * iterations + 1), limit, yes, "study delay-margins")
    from ..studies.sweep import write_table
    from ..studies.topology import delay_margin_study
    from ..viz.studies import plot_delay_margins

    sc = load(scenario, sets)
    _chapter_4_only(sc, "study delay-margins", scenario)
    base = sc.model_dump(mode="json", exclude_none=True)
    params = {
        "graphs": graphs,
        "seed": seed,
        "max_degree": max_degree,
        "band": band,
        "upper": upper,
        "iterations": iterations,
        "scenario": base,
    }
    directory = _study_directory(output, "delay-margins", {k: v for k, v in params.items() if v is not None})

    def work(pool, store, bar):
        return delay_margin_study(base, graphs, seed, max_degree, band, upper, iterations, pool, store, bar)

    try:
        rows = _run_study(directory, workers, scheduler, "study delay-margins", work)
    except FormationError as exc:
        fail(exc)
    write_table(rows, directory.table)
    figure = plot_delay_margins(rows, directory.figures / "delay_margins.png")
    table = Table(title=f"delay margins over {graphs} random leader-rooted graphs ({base['name']})")
    for col in ("graph", "edges/follower", "lambda_0", "output delay [ms]", "input delay [ms]"):
        table.add_column(col, justify="right")
    for r in rows:
        margins = (
            [f"{r['output_delay_margin'] * 1e3:.1f}", f"{r['input_delay_margin'] * 1e3:.1f}"]
            if r["settles"]
            else ["does not settle", "without delay"]
        )
        table.add_row(r["graph"], f"{r['mean_in_degree']:.2f}", f"{r['lambda0']:.4g}", *margins)
    out.print(table)
    out.print(f"settled: final error <= {rows[0]['band']:g}; wrote {directory.table} and {figure}")
