"""Built-in studies over graph families, run as sweeps: convergence against ``lambda_0``, and delay margins.

* :func:`convergence_study` (Remark 4.28, Lemma 4.2): the same scenario over random directed
  graphs with a spanning tree rooted at the leader (:meth:`~formationkit.graphs.Topology.random_spanning`,
  mean in-degree from 1 to ``max_degree``), one named variant per graph; each row adds the graph's
  ``lambda_0`` and ``G`` of Lemma 4.2 and the fitted decay rate of the tracking error
  (:func:`~formationkit.analysis.convergence.convergence_rate`).
* :func:`delay_margin_study`: the output- and input-delay margins of each graph of such a family
  (:func:`~formationkit.studies.delay_margin.delay_margins`, all graphs bisected in lock step).
"""

from __future__ import annotations

import numpy as np

from ..analysis.convergence import convergence_rate
from ..errors import FormationError
from ..graphs import Topology
from ..scenarios.load import parse_scenario
from ..synthesis.plan import design
from .delay_margin import delay_margins
from .runs import Pool, RowStore
from .sweep import SweepSpec, Variant

__all__ = ["random_graphs", "topology_measures", "convergence_study", "delay_margin_study", "rank_correlation"]


def random_graphs(n_followers: int, count: int, seed: int = 0, max_degree: float = 3.5) -> list[tuple[str, list]]:
    """``count`` random leader-rooted graphs, ``(name, edges)``, mean in-degree spread over ``[1, max_degree]``.

    Edges are ``[source, target, 1.0]`` (the scenario's ``graph.edges``); ``numpy.random.default_rng(seed)``
    draws them all, so a family is reproducible.
    """
    if count < 1 or n_followers < 1 or max_degree < 1:
        raise FormationError(
            f"graphs = {count}, followers = {n_followers}, max degree = {max_degree}: "
            "expected at least 1 graph, 1 follower and a mean in-degree >= 1"
        )
    rng = np.random.default_rng(seed)
    out = []
    for k, degree in enumerate(np.linspace(1.0, max_degree, count)):
        T = Topology.random_spanning(n_followers, float(degree), rng)
        edges = [[int(s), int(t), 1.0] for s, t in zip(T.sources, T.targets)]
        out.append((f"g{k:02d}-d{degree:.2f}", edges))
    return out


def topology_measures(plan, trajectory) -> dict:
    """Row columns of the topology studies: mean in-degree, leader links, ``G`` of Lemma 4.2, convergence rate."""
    report, topo = plan.design.topology_report, plan.topology
    g = np.asarray(report.G, float) if report.G is not None else None
    return {
        "mean_in_degree": topo.n_edges / topo.n_followers,
        "leader_links": len(report.leader_neighbours),
        "g_min": None if g is None else float(g.min()),
        "g_max": None if g is None else float(g.max()),
        "convergence_rate": convergence_rate(trajectory),
    }


def convergence_study(
    base: str = "ch4-ex1",
    graphs: int = 12,
    seed: int = 0,
    t_end: float = 20.0,
    max_degree: float = 3.5,
    n_followers: int = 8,
) -> SweepSpec:
    """The sweep of :func:`convergence_study`'s docstring: one variant per random graph of ``n_followers``."""
    variants = [
        Variant(name=name, set={"graph.followers": n_followers, "graph.edges": edges})
        for name, edges in random_graphs(n_followers, graphs, seed, max_degree)
    ]
    return SweepSpec(scenario=base, set={"simulation.t_end": float(t_end)}, variants=variants)


def rank_correlation(x, y) -> float | None:
    """Spearman's rank correlation of two sequences (None below three pairs)."""
    pairs = [(a, b) for a, b in zip(x, y) if a is not None and b is not None]
    if len(pairs) < 3:
        return None
    from scipy.stats import spearmanr

    return float(spearmanr([a for a, _ in pairs], [b for _, b in pairs]).statistic)


def delay_margin_study(
    base_document: dict,
    graphs: int = 5,
    seed: int = 0,
    max_degree: float = 3.5,
    band: float | None = None,
    upper: float = 1.0,
    iterations: int = 6,
    pool: Pool | None = None,
    store: RowStore | None = None,
    progress=None,
) -> list[dict]:
    """Output- and input-delay margins of each graph of a random leader-rooted family, one row per graph.

    The base document's follower count and the rest of its scenario are kept; each graph is designed
    once and only its network changes between trials.  ``band`` defaults to the scenario's
    ``metrics.settling_band``.

    A graph whose run does not settle even without delay has ``settles = False`` and no margins.

    Raises
    ------
    FormationError
        If a graph's scenario is refused (naming the graph).
    """
    n = int(base_document["graph"]["followers"])
    plans = {}
    for name, edges in random_graphs(n, graphs, seed, max_degree):
        doc = {**base_document, "graph": {"followers": n, "edges": edges}}
        try:
            plans[name] = design(parse_scenario(doc, source=f"graph {name}"))
        except FormationError as exc:
            raise FormationError(f"graph {name}: {exc}") from None
    band_v = band if band is not None else next(iter(plans.values())).scenario.metrics.settling_band
    searches = delay_margins(
        plans, band_v, upper, iterations, pool=pool, store=store, progress=progress, require_settled=False
    )
    rows = []
    for name, plan in plans.items():
        found = {s.which: s.margin for s in searches if s.label == name}
        rows.append(
            {
                "graph": name,
                "lambda0": plan.design.topology_report.lambda0,
                "mean_in_degree": plan.topology.n_edges / n,
                "settles": found["output_delay"] is not None,
                "output_delay_margin": found["output_delay"],
                "input_delay_margin": found["input_delay"],
                "band": band_v,
                "upper": upper,
            }
        )
    return rows
