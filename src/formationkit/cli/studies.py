"""Network studies on the command line: ``compare-protocols`` and ``delay-margin`` (printing only)."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from ..errors import FormationError
from .common import ScenarioArg, SetOption, err, fail, load, out

__all__ = ["compare_protocols", "delay_margin"]


def compare_protocols(
    scenario: ScenarioArg,
    json_output: Annotated[bool, typer.Option("--json", help="print JSON")] = False,
    sets: SetOption = None,
) -> None:
    """Bytes each agent sends per second against the final tracking error, for (4.25), (4.34), (4.56).

    Measures the reduced-exchange claim of Remark 4.24 on one scenario.  Where
    a protocol's assumption fails on it, the nearest variant that satisfies it
    is run, and the table says what was changed.
    """
    from ..studies.compare import compare_protocols as compare

    base = load(scenario, sets).model_dump(mode="json", exclude_none=True)
    rows = compare(base, progress=None if json_output else (lambda eq: err.print(f"running {eq} ...")))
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


def delay_margin(
    scenario: ScenarioArg,
    json_output: Annotated[bool, typer.Option("--json", help="print JSON")] = False,
    band: Annotated[float | None, typer.Option(help="final output error that counts as settled [m]; "
                                                     "default: the scenario's metrics.settling_band")] = None,
    upper: Annotated[float, typer.Option(help="largest delay tried [s]")] = 1.0,
    iterations: Annotated[int, typer.Option(help="bisection steps per delay kind")] = 7,
    plot: Annotated[Path | None, typer.Option(help="write a PNG of final error against delay")] = None,
    sets: SetOption = None,
) -> None:
    """Largest uniform output delay and input delay under which the formation error still settles."""
    if upper <= 0 or iterations < 1:
        fail(FormationError(f"--upper = {upper} and --iterations = {iterations}: expected > 0 and >= 1"))
    from ..studies.delay_margin import delay_margin_search
    from ..synthesis.plan import design

    sc = load(scenario, sets)
    band_v = band if band is not None else sc.metrics.settling_band
    report = (None if json_output else
              (lambda w, d, e: err.print(f"{w} = {d * 1e3:7.1f} ms: final error {e:.3e}")))
    margins, curves = {}, {}
    try:
        plan = design(sc)                   # once: the delays change only the network
        for which in ("output_delay", "input_delay"):
            margins[which], curves[which] = delay_margin_search(plan, which, band_v, upper, iterations, report)
    except FormationError as exc:
        fail(f"{scenario}: {exc}")
    result = {"output_delay_margin": margins["output_delay"], "input_delay_margin": margins["input_delay"],
              "band": band_v, "upper": upper,
              "points": {w: [{"delay": d, "output_error_final_max": e, "status": s} for d, e, s in sorted(c)]
                         for w, c in curves.items()}}
    if plot is not None:
        from ..viz.plots import plot_delay_margin

        plot_delay_margin(curves, band_v, plot)
    if json_output:
        sys.stdout.write(json.dumps(result, indent=2) + "\n")
        return
    out.print(f"output-delay margin: {margins['output_delay'] * 1e3:.1f} ms; "
              f"input-delay margin: {margins['input_delay'] * 1e3:.1f} ms (settled: final error <= {band_v:g})")
