"""``formationkit sweep``: a parameter sweep on Dask, with a progress bar; printing only."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Annotated

import typer
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn
from rich.table import Table

from ..errors import FormationError
from .common import err, fail, interrupted_exit, not_an_input, out

__all__ = ["sweep", "SweepBar", "WorkersOption", "SchedulerOption", "open_pool_or_fail"]

WorkersOption = Annotated[
    int,
    typer.Option(help="worker processes: 0 = one per core (a local Dask cluster), 1 = in this process without Dask"),
]
SchedulerOption = Annotated[
    str | None,
    typer.Option(metavar="tcp://HOST:PORT", help="run on an existing Dask cluster (its scheduler's address)"),
]


class SweepBar:
    """Progress of a study: a Rich bar (done, failed, time left) on a terminal, else a line every ``every`` s.

    Called with a :class:`~formationkit.studies.runs.SweepProgress`; :meth:`close` ends it.
    """

    def __init__(self, label: str, every: float = 10.0) -> None:
        self.label, self.every = label, every
        self.bar: Progress | None = None
        self.task = None
        self.last = -float("inf")
        self.state = None

    def __call__(self, state) -> None:
        self.state = state
        if err.is_terminal:
            if self.bar is None:
                self.bar = Progress(
                    TextColumn("{task.description}"),
                    BarColumn(),
                    MofNCompleteColumn(),
                    TextColumn("failed {task.fields[failed]}"),
                    TimeRemainingColumn(),
                    console=err,
                    transient=True,
                )
                self.bar.start()
                self.task = self.bar.add_task(self.label, total=state.total, failed=0)
            self.bar.update(self.task, completed=state.done, failed=state.failed)
            return
        now = time.perf_counter()
        if now - self.last >= self.every or state.done == state.total:
            self.last = now
            eta = state.eta()
            left = "" if eta is None or state.done == state.total else f", about {eta:.0f} s left"
            reused = f" ({state.reused} from earlier)" if state.reused else ""
            err.print(
                f"{self.label}: {state.done}/{state.total} done{reused}, {state.failed} failed{left}", highlight=False
            )

    def close(self) -> None:
        if self.bar is not None:
            self.bar.stop()
            self.bar = None


def open_pool_or_fail(workers: int, scheduler: str | None, runs: int | None = None):
    """The study's pool (see :func:`formationkit.studies.runs.open_pool`; ``runs``: how many are left to
    compute, when known), or a clean exit."""
    from ..studies.runs import open_pool

    try:
        return open_pool(workers, scheduler, runs=runs)
    except FormationError as exc:
        fail(exc)


def _summary_table(rows: list[dict], keys: list[str]) -> Table:
    table = Table(title=f"sweep: {len(rows)} runs")
    for col in ("run", *keys, "seed", "status", "final ||e_y|| max"):
        table.add_column(col, justify="right")
    for r in rows[:40]:
        e = r.get("output_error_final_max")
        table.add_row(
            str(r["run"]),
            *(str(r.get(k)) for k in keys),
            str(r.get("seed")),
            r["status"],
            "-" if e is None else f"{e:.3e}",
        )
    if len(rows) > 40:
        table.add_row("...", *([""] * (len(keys) + 3)))
    return table


def sweep(
    sweep_file: Annotated[
        Path, typer.Argument(help="a sweep file (TOML): scenario, seeds, [set], [grid], [random], [[variants]]")
    ],
    output: Annotated[Path, typer.Option("-o", "--output", help="sweep directory (rerun to resume)")] = Path(
        "out/sweep"
    ),
    workers: WorkersOption = 0,
    scheduler: SchedulerOption = None,
    trajectories: Annotated[bool, typer.Option(help="also write every run's trajectory, DIR/runs/<key>.nc")] = False,
    limit: Annotated[int, typer.Option(help="largest sweep run without --yes")] = 1000,
    yes: Annotated[bool, typer.Option("--yes", help="run a sweep larger than --limit")] = False,
    figures: Annotated[bool, typer.Option(help="write figures/*.png")] = True,
) -> None:
    """Run every point of a sweep file through design, simulate and evaluate; one table row per run.

    Writes DIR/sweep.toml (the resolved spec), DIR/results.parquet and DIR/figures/*.png.  Each
    finished run is kept at once (DIR/rows/); rerunning the same sweep computes only what is
    missing, and a directory holding another sweep is refused.  Every run's scenario is checked
    before the first one starts.  A rerun with nothing missing prints the table at once: it starts
    no cluster and simulates nothing.
    """
    from ..studies.runs import missing
    from ..studies.sweep import base_document, load_sweep, prepare, run_sweep, summarize, sweep_directory

    try:
        spec = load_sweep(sweep_file)
        tasks = prepare(spec, source=str(sweep_file), limit=limit, yes=yes)
        resolved = spec.resolved(base_document(spec))
        not_an_input(output, [sweep_file], option="-o")
        directory = sweep_directory(output, resolved)
    except FormationError as exc:
        fail(exc)
    # what is left decides the pool: none when nothing is (the rows on disk are read, nothing is started)
    pool = open_pool_or_fail(workers, scheduler, runs=len(missing(tasks, directory.store(trajectories))))
    bar = SweepBar(f"sweep {sweep_file.name}")
    try:
        rows = run_sweep(resolved, directory, pool, tasks, progress=bar, trajectories=trajectories, figures=figures)
    except KeyboardInterrupt as exc:
        bar.close()
        pool.close()  # the cluster's worker processes stop before this one does
        interrupted_exit(exc, f": the finished runs are kept in {output}/; rerun the same command to resume")
    finally:
        bar.close()
        pool.close()
    statuses = summarize(rows)
    if rows and set(statuses) <= {"refused"}:
        first = next((r.get("message") for r in rows if r.get("message")), "")
        fail(
            FormationError(
                f"{sweep_file}: every one of the {len(rows)} runs was refused; nothing was simulated "
                f"(the first: {first}); the rows are in {output}/rows/"
            )
        )
    keys = [k for k in ("variant", *spec.grid, *(spec.random.keys if spec.random else ())) if k in rows[0]]
    out.print(_summary_table(rows, keys))
    counts = ", ".join(f"{n} {s}" for s, n in sorted(summarize(rows).items()))
    reused = f" ({bar.state.reused} from earlier)" if bar.state is not None and bar.state.reused else ""
    out.print(f"{len(rows)} runs{reused}: {counts}; wrote {output}/results.parquet")
