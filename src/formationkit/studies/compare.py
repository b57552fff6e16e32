"""Protocols against traffic on one scenario: the reduced-exchange claim of Remark 4.24, measured."""

from __future__ import annotations

import json
from collections.abc import Callable

from ..errors import FormationError
from ..scenarios.load import parse_scenario
from ..synthesis.specs import scenario_key
from .runs import InProcessPool, Pool, RowStore, RunTask, SweepProgress, execute

__all__ = ["PROTOCOLS", "protocol_variant", "protocol_tasks", "compare_protocols"]

PROTOCOLS = (("full-access", "(4.25)"), ("observer", "(4.34)"), ("observer-leader-input", "(4.56)"))


def protocol_variant(data: dict, kind: str) -> tuple[dict, list[str]]:
    """The scenario with ``protocol.kind = kind``, adapted to that protocol's assumptions.

    (4.25) needs every follower to hear the leader: missing leader links are
    added.  (4.56) needs ``c_i(0) >= 1`` and ``alpha > 0``.  Returns the new
    dictionary and notes saying what was changed.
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
    if kind != "edge-adaptive":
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
            )
        )
    return tasks, refused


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
                "note": r["note"],
            }
        )
    return rows
