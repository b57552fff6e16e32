"""Delay margins: the largest uniform delay under which the formation still settles (bisection).

The gains of chapter 4 do not depend on the network, so the scenario is
designed once and every trial delay only swaps the network
(:func:`formationkit.synthesis.plan.with_network`).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

from ..errors import FormationError
from ..scenarios.schema import NetworkTable
from ..synthesis.plan import Plan, with_network
from .runs import InProcessPool, Pool, RowStore, RunTask, SweepProgress, execute

__all__ = ["DELAY_KINDS", "delay_network", "delay_margins", "MarginSearch"]

DELAY_KINDS = ("output_delay", "input_delay")


def delay_network(base: NetworkTable | None, which: str, delay: float) -> NetworkTable | None:
    """``base`` (or no network) with a uniform ``which`` delay (``output_delay`` or ``input_delay``) over the run.

    Both delays of ``base`` are replaced; everything else of it is kept.
    """
    data = {} if base is None else base.model_dump(mode="json", exclude_none=True)
    data.pop("output_delay", None)
    data.pop("input_delay", None)
    if delay > 0:
        data[which] = [{"start": 0.0, "delay": float(delay)}]
    return NetworkTable.model_validate(data) if data or base is not None else None


@dataclass
class MarginSearch:
    """The bisection of one (plan, delay kind): the bracket ``[lo, hi]`` [s] and the evaluated points."""

    label: str
    plan: Plan
    which: str
    lo: float = 0.0
    hi: float = 0.0
    margin: float | None = None
    points: list[tuple[float, float | None, str]] = field(default_factory=list)

    def task(self, delay: float) -> RunTask:
        variant = with_network(self.plan, delay_network(self.plan.scenario.network, self.which, delay))
        return RunTask(
            key=variant.key,
            label=f"{self.label}: {self.which} = {delay * 1e3:.1f} ms",
            plan=variant,
            values={"graph": self.label, "which": self.which, "delay": float(delay)},
        )


def _settles(row: dict, band: float) -> bool:
    e = row.get("output_error_final_max")
    # a degraded run (issue 13: finished, but e.g. without a spanning tree for a while) settles if its error does
    return row["status"] in ("finished", "degraded") and e is not None and e <= band


class _Rounds:
    """One progress report over several :func:`execute` calls (the bisection's rounds)."""

    def __init__(self, progress, total: int) -> None:
        self.progress, self.state, self.base = progress, SweepProgress(total=total), (0, 0, 0)

    def __call__(self, s: SweepProgress) -> None:
        self.state.done, self.state.failed, self.state.reused = (
            self.base[0] + s.done,
            self.base[1] + s.failed,
            self.base[2] + s.reused,
        )
        if self.progress is not None:
            self.progress(self.state)

    def next_round(self) -> None:
        self.base = (self.state.done, self.state.failed, self.state.reused)


def delay_margins(
    plans: Mapping[str, Plan],
    band: float,
    upper: float,
    iterations: int,
    kinds: Sequence[str] = DELAY_KINDS,
    pool: Pool | None = None,
    store: RowStore | None = None,
    progress: Callable[[SweepProgress], None] | None = None,
    require_settled: bool = True,
) -> list[MarginSearch]:
    """Bisection for the largest uniform delay of each kind under which each plan's run finishes within ``band``.

    All searches advance in lock step: each round is one batch of runs on ``pool`` (delay 0, then
    ``upper``, then ``iterations`` bisection steps), so the graphs and delay kinds of a study run in
    parallel and a stored row (``store``) is never recomputed.  The gains of chapter 4 do not depend on
    the network, so every trial only swaps the plan's network (:func:`~formationkit.synthesis.plan.with_network`).

    With ``require_settled`` off, a plan that does not settle even without delay gets
    ``margin = None`` and is not searched further (a study over a family goes on).

    Returns
    -------
    list of MarginSearch
        One per (plan, kind), with ``margin`` [s] and the evaluated ``(delay, final error, status)`` points.

    Raises
    ------
    FormationError
        If ``require_settled`` and a plan does not settle within ``band`` even without delay (naming it).
    """
    pool = pool or InProcessPool()
    searches = [MarginSearch(label, plan, which, hi=upper) for label, plan in plans.items() for which in kinds]
    report = _Rounds(progress, total=len(plans) + len(searches) * (1 + iterations))

    def round_(delays: dict[int, float]) -> dict[int, dict]:
        tasks = {k: searches[k].task(d) for k, d in delays.items()}
        rows = execute(tasks.values(), pool, store, report)
        report.next_round()
        out = dict(zip(tasks, rows))
        for k, row in out.items():
            searches[k].points.append((delays[k], row.get("output_error_final_max"), row["status"]))
        return out

    unsettled = set()
    for k, row in round_(dict.fromkeys(range(len(searches)), 0.0)).items():
        if not _settles(row, band):
            if require_settled:
                raise FormationError(
                    f"{searches[k].label}: the scenario does not settle within the band ({band:g}) even without "
                    "delay: lengthen simulation.t_end or widen --band"
                )
            unsettled.add(k)
    for k, row in round_({k: upper for k in range(len(searches)) if k not in unsettled}).items():
        if _settles(row, band):
            searches[k].margin = upper
    for _ in range(iterations):
        open_ = {k: 0.5 * (s.lo + s.hi) for k, s in enumerate(searches) if s.margin is None and k not in unsettled}
        if not open_:
            break
        for k, row in round_(open_).items():
            if _settles(row, band):
                searches[k].lo = open_[k]
            else:
                searches[k].hi = open_[k]
    for k, s in enumerate(searches):
        if s.margin is None and k not in unsettled:
            s.margin = s.lo
    return searches
