"""Delay margins: the largest uniform delay under which the formation still settles (bisection).

The gains of chapter 4 do not depend on the network, so the scenario is
designed once and every trial delay only swaps the network
(:func:`formationkit.synthesis.plan.with_network`).
"""

from __future__ import annotations

from ..analysis.metrics import Metrics, evaluate
from ..errors import FormationError
from ..scenarios.schema import Network
from ..sim.simulate import simulate
from ..synthesis.plan import Plan, with_network

__all__ = ["delay_network", "delay_margin_search"]


def delay_network(base: Network | None, which: str, delay: float) -> Network | None:
    """``base`` (or no network) with a uniform ``which`` delay (``output_delay`` or ``input_delay``) over the run.

    Both delays of ``base`` are replaced; everything else of it is kept.
    """
    data = {} if base is None else base.model_dump(mode="json", exclude_none=True)
    data.pop("output_delay", None)
    data.pop("input_delay", None)
    if delay > 0:
        data[which] = [{"start": 0.0, "delay": float(delay)}]
    return Network.model_validate(data) if data or base is not None else None


def _settles(metrics: Metrics, band: float) -> bool:
    return metrics.status["status"] == "finished" and metrics.summary["output_error_final_max"] <= band


def delay_margin_search(plan: Plan, which: str, band: float, upper: float, iterations: int,
                        progress=None) -> tuple[float, list[tuple[float, float, str]]]:
    """Bisection for the largest uniform delay under which the run finishes within ``band``.

    Returns the margin [s] and the evaluated ``(delay, final error, status)`` points.

    Raises
    ------
    FormationError
        If the scenario does not settle even without delay.
    """
    points = []
    base = plan.scenario.network

    def trial(delay: float) -> bool:
        variant = with_network(plan, delay_network(base, which, delay))
        m = evaluate(simulate(variant), variant.scenario.metrics)
        points.append((delay, m.summary["output_error_final_max"], m.status["status"]))
        if progress is not None:
            progress(which, delay, points[-1][1])
        return _settles(m, band)

    if not trial(0.0):
        raise FormationError(
            f"the scenario does not settle within the band ({band:g}) even without delay: "
            "lengthen simulation.t_end or widen --band"
        )
    if trial(upper):
        return upper, points
    lo, hi = 0.0, upper
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        if trial(mid):
            lo = mid
        else:
            hi = mid
    return lo, points
