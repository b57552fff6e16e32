"""Protocols against traffic on one scenario: the reduced-exchange claim of Remark 4.24, measured.

Besides chapter 4's protocols, the two background protocols that section 4.2 argues against run as
baselines: (4.3) (static state consensus: needs full states and the whole graph's eigenvalues for its
coupling gain) and (4.9) (relative states with adaptive weights: needs full states).  Each row says what
its protocol needs (``needs``): full states or outputs only, every follower hearing the leader, global
information."""

from __future__ import annotations

import json
from collections.abc import Callable

import numpy as np

from ..errors import FormationError
from ..scenarios.load import parse_scenario
from ..synthesis.specs import scenario_key
from .runs import InProcessPool, Pool, RowStore, RunTask, SweepProgress, execute

__all__ = ["PROTOCOLS", "protocol_variant", "protocol_tasks", "compare_protocols"]

PROTOCOLS = (
    ("static-consensus", "(4.3)"),
    ("adaptive-state", "(4.9)"),
    ("full-access", "(4.25)"),
    ("observer", "(4.34)"),
    ("observer-leader-input", "(4.56)"),
)


def _graph_topology(d: dict):
    """The scenario's graph (``graph.edges`` or ``graph.adjacency``) as a Topology."""
    from ..graphs import Topology

    g = d["graph"]
    if g.get("edges") is not None:
        return Topology.from_edges(int(g["followers"]), g["edges"])
    return Topology.from_adjacency(np.asarray(g["adjacency"], float))


def _number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def protocol_variant(data: dict, kind: str) -> tuple[dict, list[str]]:
    """The scenario with ``protocol.kind = kind``, adapted to that protocol's assumptions.

    (4.25) needs every follower to hear the leader: missing leader links are
    added.  (4.56) needs ``c_i(0) >= 1`` and ``alpha > 0``.  (4.3) gets the
    coupling gain ``c = 1 / min Re lambda(L1)`` of [20], computed from the whole
    graph (the global information it needs).  (4.9) needs an undirected follower
    graph (the reverse follower links are added) and one number ``c_ij(0)``.
    Returns the new dictionary and notes saying what was changed.
    """
    d = json.loads(json.dumps(data))
    notes = []
    proto = d.setdefault("protocol", {})
    proto["kind"] = kind
    if kind == "full-access":
        edges = d["graph"].get("edges")
        if edges is None:
            raise FormationError("compare-protocols needs graph.edges (not an adjacency matrix) to add leader links")
        heard = {int(e[1]) for e in edges if int(e[0]) == 0}
        missing = [i for i in range(1, d["graph"]["followers"] + 1) if i not in heard]
        if missing:
            edges += [[0, i, 1.0] for i in missing]
            notes.append(f"leader links added to {missing} ((4.25) needs every follower to hear the leader)")
    if kind == "static-consensus":
        from ..protocols.state_consensus import coupling_bound

        try:
            bound = coupling_bound(_graph_topology(d).L1)
        except (FormationError, ValueError, np.linalg.LinAlgError) as exc:
            raise FormationError(f"(4.3) needs the graph's Laplacian eigenvalues: {exc}") from None
        proto["c0"] = bound
        notes.append(
            f"c = 1 / min Re lambda(L1) = {bound:.4g}, computed from the whole graph's Laplacian (global information)"
        )
    if kind == "adaptive-state":
        edges = d["graph"].get("edges")
        if edges is None:
            raise FormationError("compare-protocols needs graph.edges (not an adjacency matrix) to add reverse links")
        have = {(int(e[0]), int(e[1])) for e in edges}
        added = []
        for e in list(edges):
            src, dst = int(e[0]), int(e[1])
            if src != 0 and (dst, src) not in have:
                edges.append([dst, src, float(e[2]) if len(e) > 2 else 1.0])
                have.add((dst, src))
                added.append((dst, src))
        if added:
            notes.append(
                f"reverse follower links added to make the follower graph undirected: {len(added)} ((4.9) adapts one weight per undirected link)"
            )
        if not _number(proto.get("c0", 1.0)):
            proto["c0"] = 1.0
            notes.append("c_ij(0) = 1 (one number on every link)")
    if kind == "observer-leader-input":
        c0 = proto.get("c0", 1.0)
        if isinstance(c0, (int, float)) and c0 < 1:
            proto["c0"] = 1.0
            notes.append("c_i(0) raised to 1 (Theorem 4.27)")
        if not d.get("leader", {}).get("input") and proto.get("alpha", "auto") == "auto":
            proto["alpha"] = 0.05
            notes.append("alpha = 0.05 (zero leader input)")
    else:
        for key in ("alpha", "alpha_margin", "switching", "epsilon"):
            proto.pop(key, None)
    if kind not in ("edge-adaptive", "adaptive-state"):
        proto.pop("k", None)
    return d, notes


def protocol_tasks(data: dict) -> tuple[list[RunTask], dict[str, dict]]:
    """One run per protocol of :data:`PROTOCOLS`, and the rows of the protocols refused before running.

    A variant that cannot be built or validated is refused at once (``{kind: row}``); the others
    are :class:`~formationkit.studies.runs.RunTask` labelled ``protocol``, ``kind`` and ``note``.
    """
    tasks, refused = [], {}
    for kind, eq in PROTOCOLS:
        try:
            variant, notes = protocol_variant(data, kind)
            scenario = parse_scenario(variant, source=f"{kind} variant of {data['name']}")
        except FormationError as exc:
            refused[kind] = _refused(eq, kind, str(exc))
            continue
        tasks.append(
            RunTask(
                key=scenario_key(scenario),
                label=f"{eq} {kind}",
                scenario=scenario,
                values={"protocol": eq, "kind": kind, "note": "; ".join(notes)},
                measures=(information_needs,),
            )
        )
    return tasks, refused


def information_needs(plan, trajectory) -> dict:
    """What the run's protocol needs, as it declares it: ``needs`` (text) and, for (4.3), the rightmost
    eigenvalue of its closed loop on this graph (``closed_loop_rightmost``, analytic).

    Parameters
    ----------
    plan : Plan
        The run's design.
    trajectory : Trajectory
        The run (unused: the needs are the protocol's declarations).

    Returns
    -------
    dict
    """
    p = plan.protocol
    needs = ["full states (its own and what it sends)" if p.uses_state else "outputs only"]
    if p.needs_leader_difference:
        needs.append("every follower hears the leader")
    needs += list(getattr(p, "global_information", ()))
    out = {"needs": "; ".join(needs), "global_information": bool(getattr(p, "global_information", ()))}
    if p.equation == "(4.3)" and plan.topology.n_followers * p.n <= 2000:
        from ..protocols.state_consensus import closed_loop_matrix

        a = plan.design.agent
        M = closed_loop_matrix(a.A, a.B @ p.K, p.c * plan.topology.L1)
        out["closed_loop_rightmost"] = float(np.linalg.eigvals(M).real.max())
    return out


def _refused(eq: str, kind: str, note: str) -> dict:
    return {
        "protocol": eq,
        "kind": kind,
        "bytes_per_agent_per_s": None,
        "output_error_final_max": None,
        "status": "refused",
        "note": note,
    }


def compare_protocols(
    data: dict,
    progress: Callable[[SweepProgress], None] | None = None,
    pool: Pool | None = None,
    store: RowStore | None = None,
) -> list[dict]:
    """One row per protocol of :data:`PROTOCOLS`: floats and bytes sent per agent, final error, status, notes.

    A protocol whose assumptions fail even on its nearest variant is reported as ``refused``
    with the reason.  The runs go through :func:`~formationkit.studies.runs.execute` (``pool``:
    in this process by default; ``store``: resumption from a directory).
    """
    tasks, refused = protocol_tasks(data)
    done = {row["kind"]: row for row in execute(tasks, pool or InProcessPool(), store, progress)}
    dt = {t.values["kind"]: t.scenario.simulation.dt for t in tasks}
    rows = []
    for kind, eq in PROTOCOLS:
        if kind in refused:
            rows.append(refused[kind])
            continue
        r = done[kind]
        if r["status"] in ("refused", "failed"):
            rows.append(_refused(eq, kind, r["message"]) | {"status": r["status"]})
            continue
        floats = r["floats_sent_per_agent_step"]
        rows.append(
            {
                "protocol": eq,
                "kind": kind,
                "bytes_per_agent_per_s": floats * 8 / dt[kind],
                "floats_per_agent_step": floats,
                "output_error_final_max": r["output_error_final_max"],
                "status": r["status"],
                "needs": r.get("needs", ""),
                "global_information": r.get("global_information"),
                "closed_loop_rightmost": r.get("closed_loop_rightmost"),
                "note": r["note"],
            }
        )
    return rows
