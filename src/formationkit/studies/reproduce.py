"""``formationkit reproduce``: every thesis example run, every claim of ``claims.toml`` judged, one report.

The runs go through the study machinery of :mod:`formationkit.studies.runs` (a :class:`RunTask` per
built-in, :func:`~formationkit.studies.runs.execute` on an in-process pool or a Dask cluster, each row
kept in ``DIR/rows/<key>.json`` with its trajectory ``DIR/runs/<key>.nc`` the moment it arrives), so an
interrupted reproduction resumes where it stopped and a finished one recomputes nothing.  A row carries
the run's whole ``metrics.json`` and ``plan.json`` (:func:`run_documents`), which is what the claims'
metric paths read (:mod:`formationkit.studies.verdicts`).

The directory::

    DIR/reproduce.toml        what was reproduced (the overrides applied to every built-in)
    DIR/rows/, DIR/runs/      one row and one trajectory per run (content keys, as in a sweep)
    DIR/figures/<scenario>/   every figure of the runs that draw a thesis figure (plot_run)
    DIR/claims.json           the verdict of every claim (machine-readable)
    DIR/report.md, report.html

The report is rewritten from the rows each time (the claims may have changed since), the figures only
where they are missing or older than their run.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from ..errors import FormationError
from ..io.atomic import atomic_directory, write_json, write_text
from ..scenarios.key import scenario_key
from ..scenarios.load import builtin_names, load_scenario
from .claims import Claim, ClaimsFile, FigureRef
from .runs import FAILED_STATUSES, Pool, RunTask, SweepProgress, execute, missing
from .sweep import SweepDirectory
from .verdicts import VERDICTS, Verdict, judge

__all__ = [
    "CHAPTERS",
    "SPEC_FILE",
    "Selection",
    "ClaimRow",
    "select",
    "prepare",
    "run_documents",
    "reproduce_directory",
    "run_reproduction",
    "documents_of",
    "judge_all",
    "counts",
    "draw_figures",
    "write_outputs",
    "pending",
]

CHAPTERS = ("ch2", "ch3", "ch4")
SPEC_FILE = "reproduce.toml"
_STAMP = ".run-key"  # in DIR/figures/<scenario>/: the key of the run the figures were drawn from


@dataclass(frozen=True)
class Selection:
    """What ``--only`` keeps: the claims, the figures and the built-ins they need (file order)."""

    claims: tuple[Claim, ...]
    figures: tuple[FigureRef, ...]
    scenarios: tuple[str, ...]


def _figure_chapter(figure: FigureRef) -> str:
    return f"ch{figure.number.split('.')[0]}"


def select(claims: ClaimsFile, only: Sequence[str] = ()) -> Selection:
    """The claims and figures of the chapters (``ch2``, ``ch3``, ``ch4``) or built-ins named in ``only``.

    Parameters
    ----------
    claims : ClaimsFile
    only : sequence of str
        Chapters and built-in names (each may be a comma-separated list); empty: everything.

    Raises
    ------
    FormationError
        If a name is neither a chapter nor a built-in that a claim or figure uses.
    """
    tokens = [t.strip() for item in only for t in item.split(",") if t.strip()]
    used = claims.scenarios()
    chapters, scenarios = set(), set()
    for t in tokens:
        if t in CHAPTERS:
            chapters.add(t)
        elif t in used:
            scenarios.add(t)
        else:
            raise FormationError(
                f"--only {t!r}: expected a chapter ({', '.join(CHAPTERS)}) or a built-in the claims use "
                f"({', '.join(used)})"
            )
    everything = not tokens

    def keep(chapter: str, names: tuple[str, ...]) -> bool:
        return everything or chapter in chapters or (bool(names) and set(names) <= scenarios)

    kept = tuple(c for c in claims.claims if keep(c.chapter, c.scenarios))
    figures = tuple(f for f in claims.figures if keep(_figure_chapter(f), (f.scenario,)))
    names: dict[str, None] = {}
    for c in kept:
        names.update(dict.fromkeys(c.scenarios))
    names.update(dict.fromkeys(f.scenario for f in figures))
    return Selection(kept, figures, tuple(names))


def run_documents(plan, trajectory) -> dict:
    """The run's ``metrics.json`` and ``plan.json`` as a row's cells (a :attr:`RunTask.measures` function).

    Parameters
    ----------
    plan : Plan
    trajectory : Trajectory

    Returns
    -------
    dict
        ``{"metrics": dict, "plan": dict}`` (stored as JSON text in the row); the metrics include the
        Lyapunov monitor of :func:`formationkit.analysis.lyapunov.monitor_lyapunov`, whose signal is
        added to the trajectory.
    """
    from ..analysis.lyapunov import evaluate_run

    return {"metrics": evaluate_run(plan, trajectory).to_dict(), "plan": plan.to_dict()}


def prepare(names: Sequence[str], overrides: Sequence[str] = ()) -> list[RunTask]:
    """One task per built-in, each with ``overrides`` (``--set KEY=VALUE``) applied; every scenario is
    validated before any run starts.

    Raises
    ------
    ScenarioError
        If a name is not a built-in or an override does not apply (naming the built-in and the key).
    """
    known = set(builtin_names())
    tasks = []
    for name in names:
        if name not in known:
            raise FormationError(f"claims.toml names scenario {name!r}, which is not a built-in")
        scenario = load_scenario(name, overrides=tuple(overrides))
        tasks.append(
            RunTask(
                key=scenario_key(scenario),
                label=name,
                values={"scenario": name},
                scenario=scenario,
                measures=(run_documents,),
            )
        )
    return tasks


def reproduce_directory(path: Path, overrides: Sequence[str] = ()) -> SweepDirectory:
    """The reproduction's directory (a study directory whose spec is ``reproduce.toml``).

    Two reproductions with different ``--set`` overrides are different studies: the second is refused
    (another ``-o``).  ``--only`` is not part of the spec: chapters run one after the other share it.
    """
    import tomli_w

    text = "# formationkit reproduce: the overrides applied to every built-in\n" + tomli_w.dumps(
        {"set": list(overrides)}
    )
    return SweepDirectory(path, text, hashlib.sha256(text.encode()).hexdigest(), SPEC_FILE)


def run_reproduction(
    directory: SweepDirectory,
    pool: Pool,
    tasks: list[RunTask],
    progress: Callable[[SweepProgress], None] | None = None,
) -> list[dict]:
    """The rows of ``tasks``: stored ones reused, the missing ones computed on ``pool`` and stored with
    their trajectories (:func:`~formationkit.studies.runs.execute`).

    In this process (``--workers 1``) the runs are executed one at a time, so each is kept the moment it
    ends (``execute`` would compute them as one chunk: the thesis's examples share no structure to batch).
    """
    directory.create()
    store = directory.store(trajectories=True)
    if pool.workers > 1 or len(tasks) < 2:
        return execute(tasks, pool, store, progress, keep_trajectories=True)
    total = SweepProgress(total=len({t.key for t in tasks}))
    if progress is not None:
        progress(total)
    rows = []
    for task in tasks:
        seen = store.get(task.key) is not None
        (row,) = execute([task], pool, store, None, keep_trajectories=True)
        total.done += 1
        total.reused += seen
        total.failed += row.get("status") in FAILED_STATUSES
        if progress is not None:
            progress(total)
        rows.append(row)
    return rows


def documents_of(tasks: Sequence[RunTask], rows: Sequence[dict | None]) -> dict[str, dict]:
    """``{scenario: {"metrics", "plan", "row"}}`` from the study rows (a failed run has no metrics)."""
    out = {}
    for task, row in zip(tasks, rows):
        if row is None:
            continue
        doc = {"row": {k: v for k, v in row.items() if k not in ("metrics", "plan")}, "metrics": None, "plan": None}
        for part in ("metrics", "plan"):
            text = row.get(part)
            if isinstance(text, str):
                doc[part] = json.loads(text)
        out[task.label] = doc
    return out


@dataclass(frozen=True)
class ClaimRow:
    """One line of the report: the claim, its verdict and the figure beside it."""

    claim: Claim
    verdict: Verdict
    figure: FigureRef | None

    def to_dict(self) -> dict:
        """The row as ``claims.json`` holds it."""
        c = self.claim
        return {
            "id": c.id,
            "chapter": c.chapter,
            "line": c.line,
            "where": c.where,
            "quote": c.quote,
            "thesis": c.thesis,
            "scenario": c.scenario,
            "versus": c.versus,
            "metric": c.metric,
            "check": c.check.value,
            "value": c.value,
            "measured": self.verdict.measured,
            "verdict": self.verdict.status,
            "detail": self.verdict.detail,
            "erratum": c.erratum,
            "note": c.note,
            "figure": None if self.figure is None else self.figure.number,
        }


def judge_all(selection: Selection, claims: ClaimsFile, documents: dict[str, dict]) -> list[ClaimRow]:
    """Every selected claim judged against the runs' documents (:func:`~formationkit.studies.verdicts.judge`)."""
    return [ClaimRow(c, judge(c, documents), claims.figure(c.figure)) for c in selection.claims]


def counts(rows: Sequence[ClaimRow]) -> dict[str, int]:
    """How many claims are reproduced, deviate and cannot be checked (every verdict, zeros included)."""
    out = dict.fromkeys(VERDICTS, 0)
    for r in rows:
        out[r.verdict.status] += 1
    return out


def draw_figures(directory: SweepDirectory, tasks: Sequence[RunTask], selection: Selection) -> dict[str, Path]:
    """Every figure of the runs that draw a selected thesis figure, in ``DIR/figures/<scenario>/``.

    A scenario's figures are drawn again only when they are missing or were drawn from another run
    (its key changed); each scenario's folder is replaced atomically.

    Returns
    -------
    dict
        ``{figure number: path of our figure}`` for the figures that exist.
    """
    from ..io.netcdf import read_dataset
    from ..viz.figures import plot_run

    wanted = {f.scenario for f in selection.figures}
    keys = {t.label: t.key for t in tasks}
    for name in wanted:
        key = keys.get(name)
        nc = directory.runs / f"{key}.nc"
        target = directory.figures / name
        stamp = target / _STAMP
        if key is None or not nc.is_file():
            continue  # the run failed or was refused: nothing to draw
        if stamp.is_file() and stamp.read_text().strip() == key:
            continue
        ds = read_dataset(nc)
        directory.figures.mkdir(parents=True, exist_ok=True)
        with atomic_directory(target) as tmp:
            plot_run(ds, tmp, "all")
            (tmp / _STAMP).write_text(key + "\n")
    out = {}
    for f in selection.figures:
        path = directory.figures / f.scenario / f.file
        if path.is_file():
            out[f.number] = path
    return out


def write_outputs(
    directory: SweepDirectory, selection: Selection, rows: Sequence[ClaimRow], figures: dict[str, Path], title: str
) -> dict[str, Path]:
    """``claims.json``, ``report.md`` and ``report.html`` (each written atomically).

    Returns
    -------
    dict
        ``{"json": path, "markdown": path, "html": path}``.
    """
    from .reproduce_report import report_html, report_markdown

    tally = counts(rows)
    data = {"counts": tally, "claims": [r.to_dict() for r in rows]}
    paths = {
        "json": directory.path / "claims.json",
        "markdown": directory.path / "report.md",
        "html": directory.path / "report.html",
    }
    write_json(paths["json"], _json_safe(data))
    write_text(paths["markdown"], report_markdown(title, selection, rows, figures, directory.path, tally))
    write_text(paths["html"], report_html(title, selection, rows, figures, tally))
    return paths


def _json_safe(value):
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    return value


def pending(tasks: Sequence[RunTask], directory: SweepDirectory) -> int:
    """How many runs are left to compute (nothing is imported or started to tell)."""
    return len(missing(tasks, directory.store(trajectories=True)))
