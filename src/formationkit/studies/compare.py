"""Protocols against traffic on one scenario: the reduced-exchange claim of Remark 4.24, measured."""

from __future__ import annotations

import json

from ..analysis.metrics import Metrics, evaluate
from ..errors import FormationError
from ..scenarios.load import parse_scenario
from ..sim.simulate import simulate
from ..synthesis.plan import Plan, design

__all__ = ["PROTOCOLS", "protocol_variant", "run_variant", "compare_protocols"]

PROTOCOLS = (("full-access", "(4.25)"), ("observer", "(4.34)"), ("observer-leader-input", "(4.56)"))


def run_variant(data: dict) -> tuple[Plan, Metrics]:
    """Design and simulate a scenario dictionary; return (plan, metrics)."""
    plan = design(parse_scenario(data, source=f"variant of {data['name']}"))
    return plan, evaluate(simulate(plan), plan.scenario.metrics)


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


def compare_protocols(data: dict, progress=None) -> list[dict]:
    """One row per protocol of :data:`PROTOCOLS`: floats and bytes sent per agent, final error, status, notes.

    A protocol whose assumptions fail even on its nearest variant is reported as ``refused``
    with the reason.
    """
    rows = []
    for kind, eq in PROTOCOLS:
        if progress is not None:
            progress(eq)
        try:
            variant, notes = protocol_variant(data, kind)
            plan, metrics = run_variant(variant)
        except FormationError as exc:
            rows.append({"protocol": eq, "kind": kind, "bytes_per_agent_per_s": None,
                         "output_error_final_max": None, "status": "refused", "note": str(exc)})
            continue
        floats = metrics.summary["floats_sent_per_agent_step"]
        rows.append({
            "protocol": eq, "kind": kind,
            "bytes_per_agent_per_s": floats * 8 / plan.settings.dt,
            "floats_per_agent_step": floats,
            "output_error_final_max": metrics.summary["output_error_final_max"],
            "status": metrics.status["status"],
            "note": "; ".join(notes),
        })
    return rows
