"""``formationkit reproduce``: every thesis example, every claim judged, one report; printing only."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from ..errors import FormationError
from .common import SetOption, err, fail, out
from .sweep import SchedulerOption, SweepBar, WorkersOption, open_pool_or_fail

__all__ = ["reproduce"]


def reproduce(
    output: Annotated[Path, typer.Option("-o", "--output", help="reproduction directory (rerun to resume)")] = Path(
        "out/reproduce"
    ),
    only: Annotated[
        list[str] | None,
        typer.Option(
            "--only", help="chapters (ch2, ch3, ch4) or built-ins to reproduce; repeatable or comma-separated"
        ),
    ] = None,
    sets: SetOption = None,
    workers: WorkersOption = 0,
    scheduler: SchedulerOption = None,
    figures: Annotated[bool, typer.Option(help="draw the runs' figures beside the thesis's figure numbers")] = True,
) -> None:
    """Run every thesis example and judge every claim of the thesis against it: one report.

    Each claim of formationkit's claims file (thesis line, quoted words, the value printed, the
    scenario and metric that measure it, the erratum it depends on) gets a verdict: reproduced,
    deviates, or not checkable (with why).  Writes DIR/report.md, DIR/report.html, DIR/claims.json and
    DIR/figures/<scenario>/; the runs are kept as in a sweep (DIR/rows/, DIR/runs/), so rerunning
    computes only what is missing, and a rerun with nothing missing starts no cluster.  --set applies
    to every built-in (e.g. simulation.t_end=2 for a quick look: a different study, its own -o).
    """
    from ..studies.claims import load_claims
    from ..studies.reproduce import (
        counts,
        documents_of,
        draw_figures,
        judge_all,
        pending,
        prepare,
        reproduce_directory,
        run_reproduction,
        select,
        write_outputs,
    )

    overrides = list(sets or ())
    try:
        claims = load_claims()
        selection = select(claims, only or ())
        tasks = prepare(selection.scenarios, overrides)
        directory = reproduce_directory(output, overrides)
    except FormationError as exc:
        fail(exc)
    pool = open_pool_or_fail(workers, scheduler, runs=pending(tasks, directory))
    bar = SweepBar("reproduce")
    try:
        rows = run_reproduction(directory, pool, tasks, progress=bar)
    except KeyboardInterrupt:
        bar.close()
        err.print(f"interrupted: the finished runs are kept in {output}/; rerun the same command to resume")
        raise typer.Exit(130) from None
    finally:
        bar.close()
        pool.close()
    try:
        drawn = draw_figures(directory, tasks, selection) if figures else {}
        judged = judge_all(selection, claims, documents_of(tasks, rows))
        scope = "the whole thesis" if not only else ", ".join(only)
        if overrides:  # shortened or changed runs: their verdicts are not the thesis's examples'
            scope += " (runs changed by " + " ".join(f"--set {o}" for o in overrides) + ")"
        paths = write_outputs(directory, selection, judged, drawn, f"formationkit reproduce: {scope}")
    except FormationError as exc:
        fail(exc)
    tally = counts(judged)
    runs = ", ".join(f"{t.label} {r['status']}" for t, r in zip(tasks, rows))
    out.print(f"runs: {runs}", highlight=False)
    out.print(
        f"{len(judged)} claims: {tally['reproduced']} reproduced, {tally['deviates']} deviate, "
        f"{tally['not checkable']} not checkable; wrote {paths['markdown']} and {paths['html']}",
        highlight=False,
    )
