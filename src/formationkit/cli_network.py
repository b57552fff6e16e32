"""Network studies on the command line: ``compare-protocols`` and ``delay-margin``.

Both run a scenario several times with one thing changed, through the same
``design -> simulate -> evaluate`` pipeline as ``formationkit run``.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Annotated

import numpy as np
import typer
from rich.table import Table

from .cli import ScenarioArg, _fail, app, err, out
from .errors import FormationError

PROTOCOLS = (("full-access", "(4.25)"), ("observer", "(4.34)"), ("observer-leader-input", "(4.56)"))


def _scenario_dict(name: str) -> dict:
    from .scenarios.load import load_scenario

    return load_scenario(name).model_dump(mode="json", exclude_none=True)


def _run(data: dict) -> tuple[object, object]:
    """Design and simulate a scenario dictionary; return (plan, metrics)."""
    from .metrics import evaluate
    from .scenarios.load import parse_scenario
    from .sim.simulate import simulate
    from .synthesis.plan import design

    plan = design(parse_scenario(data, source=f"variant of {data['name']}"))
    trajectory = simulate(plan)
    return plan, evaluate(trajectory, plan.scenario.metrics)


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


@app.command("compare-protocols")
def compare_protocols(
    scenario: ScenarioArg,
    json_output: Annotated[bool, typer.Option("--json", help="print JSON")] = False,
) -> None:
    """Bytes each agent sends per second against the final tracking error, for (4.25), (4.34), (4.56).

    Measures the reduced-exchange claim of Remark 4.24 on one scenario.  Where
    a protocol's assumption fails on it, the nearest variant that satisfies it
    is run, and the table says what was changed.
    """
    try:
        base = _scenario_dict(scenario)
    except FormationError as exc:
        _fail(exc)
    rows = []
    for kind, eq in PROTOCOLS:
        if not json_output:
            err.print(f"running {eq} ...")
        try:
            data, notes = protocol_variant(base, kind)
            plan, metrics = _run(data)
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
    if json_output:
        sys.stdout.write(json.dumps(rows, indent=2) + "\n")
        return
    table = Table(title=f"information exchange against tracking ({base['name']})")
    for col in ("protocol", "floats/agent/step", "bytes/agent/s", "final ||e_y|| max", "status", "note"):
        table.add_column(col, justify="right" if col not in ("note", "protocol") else "left")
    for r in rows:
        table.add_row(r["protocol"], str(r.get("floats_per_agent_step", "-")),
                      "-" if r["bytes_per_agent_per_s"] is None else f"{r['bytes_per_agent_per_s']:.4g}",
                      "-" if r["output_error_final_max"] is None else f"{r['output_error_final_max']:.3e}",
                      r["status"], r["note"])
    out.print(table)


def _settles(metrics, band: float) -> bool:
    return metrics.status["status"] == "finished" and metrics.summary["output_error_final_max"] <= band


def delay_variant(data: dict, which: str, delay: float) -> dict:
    """The scenario with a uniform ``which`` (``output_delay`` or ``input_delay``) over the whole run."""
    d = json.loads(json.dumps(data))
    net = d.setdefault("network", {})
    net.pop("output_delay", None)
    net.pop("input_delay", None)
    if delay > 0:
        net[which] = [{"start": 0.0, "delay": float(delay)}]
    return d


def delay_margin_search(data: dict, which: str, band: float, upper: float, iterations: int,
                        progress=None) -> tuple[float, list[tuple[float, float, str]]]:
    """Bisection for the largest uniform delay under which the run finishes within ``band``.

    Returns the margin [s] and the evaluated ``(delay, final error, status)`` points.
    """
    points = []

    def trial(delay: float) -> bool:
        _, m = _run(delay_variant(data, which, delay))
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


@app.command("delay-margin")
def delay_margin(
    scenario: ScenarioArg,
    json_output: Annotated[bool, typer.Option("--json", help="print JSON")] = False,
    band: Annotated[float | None, typer.Option(help="final output error that counts as settled [m]; "
                                                     "default: the scenario's metrics.settling_band")] = None,
    upper: Annotated[float, typer.Option(help="largest delay tried [s]")] = 1.0,
    iterations: Annotated[int, typer.Option(help="bisection steps per delay kind")] = 7,
    plot: Annotated[Path | None, typer.Option(help="write a PNG of final error against delay")] = None,
) -> None:
    """Largest uniform output delay and input delay under which the formation error still settles."""
    if upper <= 0 or iterations < 1:
        _fail(FormationError(f"--upper = {upper} and --iterations = {iterations}: expected > 0 and >= 1"))
    try:
        data = _scenario_dict(scenario)
        band_v = band if band is not None else data.get("metrics", {}).get("settling_band", 0.05)
        report = (None if json_output else
                  (lambda w, d, e: err.print(f"{w} = {d * 1e3:7.1f} ms: final error {e:.3e}")))
        margins, curves = {}, {}
        for which in ("output_delay", "input_delay"):
            margins[which], curves[which] = delay_margin_search(data, which, band_v, upper, iterations, report)
    except FormationError as exc:
        _fail(exc)
    result = {"output_delay_margin": margins["output_delay"], "input_delay_margin": margins["input_delay"],
              "band": band_v, "upper": upper,
              "points": {w: [{"delay": d, "output_error_final_max": e, "status": s} for d, e, s in sorted(c)]
                         for w, c in curves.items()}}
    if plot is not None:
        from .plotting import plot_delay_margin

        plot_delay_margin(curves, band_v, plot)
    if json_output:
        sys.stdout.write(json.dumps(result, indent=2) + "\n")
        return
    out.print(f"output-delay margin: {margins['output_delay'] * 1e3:.1f} ms; "
              f"input-delay margin: {margins['input_delay'] * 1e3:.1f} ms (settled: final error <= {band_v:g})")
