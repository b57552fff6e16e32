"""The report of a run or a sweep: one self-contained HTML page (``formationkit report``).

A run's report holds the scenario summary, the assumption checks and the gains (``plan.json``),
the metrics with their warnings (``metrics.json``), every figure (``figures/*.png``, inlined as
base64) and the viewer (:mod:`formationkit.viz.viewer`).  A sweep's report (the layout of
:mod:`formationkit.studies.sweep`: ``sweep.toml``, ``results.parquet``, ``figures/``) holds its
spec, its results table (sortable in the page) and its figures.
"""

from __future__ import annotations

import base64
import math
from html import escape
from pathlib import Path

from ..errors import InputFileError
from ..io.run_directory import RunDirectory, safe_figures
from .viewer import (
    RUN_FILES,
    SWEEP_FILES,
    Decimation,
    RunFiles,
    asset,
    is_run_directory,
    is_sweep_directory,
    page_data,
    page_head,
    read_run,
    viewer_fragment,
)

__all__ = ["directory_kind", "report_html", "run_checks"]


def directory_kind(directory: str | Path) -> str:
    """``"run"`` or ``"sweep"``.

    Raises
    ------
    InputFileError
        If ``directory`` is neither.
    """
    d = Path(directory)
    if not d.is_dir():
        raise InputFileError(f"{d}: no such directory (expected a run directory or a sweep directory)")
    if RunDirectory(d).trajectory.exists() or (is_run_directory(d) and not is_sweep_directory(d)):
        return "run"
    if is_sweep_directory(d):
        return "sweep"
    raise InputFileError(
        f"{d}: not a run directory (expected {', '.join(RUN_FILES)}, written by 'formationkit run') "
        f"nor a sweep directory ({', '.join(SWEEP_FILES)}, written by 'formationkit sweep')"
    )


# ---------------------------------------------------------------------------------------------- rendering
def _num(v) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            return "-"
        return f"{v:.4g}"
    return escape(str(v))


def _is_number(v) -> bool:
    return (isinstance(v, (int, float)) and not isinstance(v, bool)) or v is None


def _matrix(rows: list) -> str:
    body = "".join("<tr>" + "".join(f"<td>{_num(v)}</td>" for v in row) + "</tr>" for row in rows)
    return f'<table class="fk-matrix">{body}</table>'


def _table(rows: list[dict], sortable: bool = False, limit: int | None = None) -> str:
    columns: list[str] = []
    for r in rows:
        columns.extend(k for k in r if k not in columns)
    cls = ' class="fk-sortable"' if sortable else ""
    head = "".join(f"<th{cls}{'' if _column_numeric(rows, c) else ' data-text=1'}>{escape(c)}</th>" for c in columns)
    shown = rows if limit is None else rows[:limit]
    body = []
    for r in shown:
        cells = []
        for c in columns:
            v = r.get(c)
            text = _num(v) if _is_number(v) or isinstance(v, bool) else _value(v)
            raw = "" if not _is_number(v) or v is None else f' data-v="{v!r}"'
            cells.append(f"<td{raw}{'' if _is_number(v) else ' class=fk-text'}>{text}</td>")
        body.append("<tr>" + "".join(cells) + "</tr>")
    more = f"<p>{len(rows) - len(shown)} more rows not shown</p>" if len(shown) < len(rows) else ""
    table_cls = "fk-data fk-sort" if sortable else "fk-data"
    return (
        f'<div class="fk-scroll"><table class="{table_cls}"><thead><tr>{head}</tr></thead>'
        f"<tbody>{''.join(body)}</tbody></table></div>{more}"
    )


def _column_numeric(rows: list[dict], c: str) -> bool:
    return all(_is_number(r.get(c)) for r in rows)


def _value(v) -> str:
    """Any JSON value as HTML: dicts as definition lists, number grids as matrices, records as tables."""
    if isinstance(v, dict):
        if not v:
            return "-"
        return "<dl>" + "".join(f"<dt>{escape(str(k))}</dt><dd>{_value(x)}</dd>" for k, x in v.items()) + "</dl>"
    if isinstance(v, list):
        if not v:
            return "none"
        if all(isinstance(r, list) and all(_is_number(x) for x in r) for r in v):
            return _matrix(v)
        if all(isinstance(r, dict) for r in v):
            return _table([_flat(r) for r in v])
        if all(_is_number(x) for x in v):
            return ", ".join(_num(x) for x in v)
        return "<br>".join(_value(x) for x in v)
    return _num(v)


def _flat(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def run_checks(plan: dict) -> list[tuple[str, bool, str]]:
    """``(check, holds, detail)`` for the assumptions ``design`` verified (read from ``plan.json``)."""
    out = []
    topo, diag, gains = plan.get("topology") or {}, plan.get("diagnostics") or {}, plan.get("gains") or {}
    if "spanning_tree" in topo:
        out.append(
            (
                "Assumption 4.17: directed spanning tree rooted at the leader",
                bool(topo["spanning_tree"]),
                f"leader heard by {topo.get('leader_neighbours')}; unreachable {topo.get('unreachable') or 'none'}",
            )
        )
    if topo.get("lambda0") is not None:
        out.append(("Lemma 4.2: lambda_0 > 0", topo["lambda0"] > 0, f"lambda_0 = {topo['lambda0']:.6g}"))
    lmi = diag.get("lmi_4_41")
    if lmi:
        out.append(
            (
                "LMI (4.41): W < 0, Q > 0",
                lmi["max_eig_W"] < 0 and lmi["min_eig_Q"] > 0,
                f"max eig W = {lmi['max_eig_W']:.4g}, min eig Q = {lmi['min_eig_Q']:.4g}",
            )
        )
    lmi = diag.get("lmi_4_59")
    if lmi:
        out.append(
            (
                "LMI (4.59): S > 0",
                lmi["max_eig"] < 0 and lmi["min_eig_S"] > 0,
                f"max eig = {lmi['max_eig']:.4g}, min eig S = {lmi['min_eig_S']:.4g}",
            )
        )
    if diag.get("leader_input_bound") is not None and gains.get("alpha") is not None:
        out.append(
            (
                "Assumption 4.25: sup ||u_0|| <= alpha",
                diag["leader_input_bound"] <= gains["alpha"],
                f"sup ||u_0|| = {diag['leader_input_bound']:.6g}, alpha = {gains['alpha']:.6g}",
            )
        )
    for k, c in enumerate(diag.get("compatibility") or []):
        rel = c.get("relative_residual", c.get("residual", 0.0)) or 0.0
        out.append((f"(4.5) formation compatibility, phase {k}", rel < 1e-6, f"residual {c.get('residual', 0):.2e}"))
    for name in ("closed_loop_eigenvalues", "observer_eigenvalues"):
        if diag.get(name):
            worst = max(re for re, _ in diag[name])
            out.append((f"{name.replace('_', ' ')} in the open left half-plane", worst < 0, f"max Re = {worst:.4g}"))
    return out


def _warnings(run: RunFiles) -> list[str]:
    out = [str(w) for w in (run.plan.get("diagnostics") or {}).get("warnings", [])]
    m = run.metrics
    detail = m.get("status_detail") or {}
    if m.get("status") and m["status"] != "finished":
        out.append(f"run {m['status']}: {detail.get('message', '')}")
    net = m.get("network") or {}
    for iv in net.get("no_spanning_tree_intervals", []):
        end = "the end" if iv.get("end") is None else f"{iv['end']:g} s"
        out.append(f"no spanning tree from {iv['start']:g} s to {end}: followers {iv.get('cut_off')} cut off")
    if net.get("cut_off_by_loss"):
        out.append(f"followers {net['cut_off_by_loss']} never heard the leader through links that delivered")
    out.extend(str(w) for w in m.get("warnings", []) or [])
    return out


def _figures(paths) -> str:
    items = []
    for p in paths:
        data = base64.b64encode(Path(p).read_bytes()).decode("ascii")
        items.append(
            f'<figure><img alt="{escape(p.stem)}" src="data:image/png;base64,{data}">'
            f"<figcaption>{escape(p.name)}</figcaption></figure>"
        )
    return "".join(items) or "<p>no figures (the run was written with --figures none)</p>"


def _run_report(run: RunFiles, decimation: Decimation) -> str:
    plan, metrics, sc = run.plan, run.metrics, run.scenario
    data = page_data(run, decimation)
    name = data["meta"]["scenario"]
    parts = [f"<h1>{escape(name)}</h1>"]
    if sc.get("description"):
        parts.append(f"<p>{escape(sc['description'])}</p>")
    status = metrics.get("status", data["meta"]["status"])
    parts.append(
        f'<p>status: <b class="{"fk-ok" if status == "finished" else "fk-bad"}">{escape(str(status))}</b>'
        f"; plan key <code>{escape(str(plan.get('key', '')))[:16]}</code></p>"
    )
    summary = {
        "team": plan.get("team"),
        "protocol": plan.get("protocol"),
        "simulation": sc.get("simulation"),
        "network": sc.get("network"),
        "mission": plan.get("mission"),
    }
    parts.append("<h2>Scenario</h2>" + _value({k: v for k, v in summary.items() if v is not None}))
    checks = run_checks(plan)
    parts.append("<h2>Assumption checks and gains</h2>")
    if checks:
        rows = "".join(
            f'<tr><td class="fk-text">{escape(c)}</td><td class="{"fk-ok" if ok else "fk-bad"}">'
            f'{"ok" if ok else "fails"}</td><td class="fk-text">{escape(d)}</td></tr>'
            for c, ok, d in checks
        )
        parts.append(
            f'<table class="fk-checks"><tr><th class=fk-text>check</th><th>result</th>'
            f"<th class=fk-text>detail</th></tr>{rows}</table>"
        )
    for key in ("gains", "topology", "diagnostics", "curve", "shape", "implicit"):
        if plan.get(key):
            parts.append(f"<h3>{escape(key)}</h3>" + _value(plan[key]))
    parts.append("<h2>Metrics</h2>")
    warnings = _warnings(run)
    parts.extend(f'<div class="fk-warn">warning: {escape(w)}</div>' for w in warnings)
    if metrics.get("summary"):
        parts.append(_table([{"metric": k, "value": v} for k, v in _flat(metrics["summary"]).items()]))
    if metrics.get("followers"):
        parts.append(
            "<h3>per follower</h3>" + _table([_flat(f) for f in metrics["followers"]], sortable=True, limit=500)
        )
    if metrics.get("network"):
        parts.append("<h3>network</h3>" + _value(metrics["network"]))
    parts.append("<h2>Figures</h2>" + _figures(run.figures))
    parts.append("<h2>Viewer</h2>" + viewer_fragment(data))
    return "".join(parts)


def _sweep_report(d: Path) -> str:
    parts = [f"<h1>sweep {escape(d.name)}</h1>"]
    results = d / "results.parquet"
    parts.append("<h2>Results</h2>")
    if results.is_file():
        import pyarrow as pa
        import pyarrow.parquet as pq

        try:
            rows = pq.read_table(results).to_pylist()
        except (OSError, ValueError, pa.ArrowException) as exc:
            raise InputFileError(f"{results}: not a readable Parquet file ({exc})") from None
        parts.append(f"<p>{len(rows)} runs; click a column to sort</p>" + _table(rows, sortable=True))
    else:
        parts.append("<p>no results.parquet yet</p>")
    figures = safe_figures(d / "figures", d)  # regular PNG files inside the directory only
    parts.append("<h2>Figures</h2>" + _figures(figures))
    spec = d / "sweep.toml"
    if spec.is_file():
        parts.append(
            "<h2>Spec</h2><details><summary>sweep.toml (resolved: every default filled in)</summary><pre>"
            + escape(spec.read_text())
            + "</pre></details>"
        )
    return "".join(parts)


def report_html(directory: str | Path, decimation: Decimation | None = None) -> str:
    """The report page of a run directory or a sweep directory.

    Raises
    ------
    InputFileError
        If ``directory`` is neither, or a file it needs is missing or unreadable.
    FormationError
        If the run is too large for ``decimation``.
    """
    d = Path(directory)
    decimation = Decimation() if decimation is None else decimation
    if directory_kind(d) == "run":
        run = read_run(d)
        title, body = f"{run.dataset.attrs.get('scenario', d.name)}: formationkit report", _run_report(run, decimation)
    else:
        title, body = f"sweep {d.name}: formationkit report", _sweep_report(d)
    return (
        page_head(title) + '<body class="fk-page"><div class="fk-report">' + body + "</div>"
        f"<script>{asset('report.js')}</script></body></html>\n"
    )
