"""The report of ``formationkit reproduce``: one table of claims (thesis line, measured value, verdict,
erratum, figure) and the thesis's figures beside ours, as Markdown and as one self-contained HTML page.

The HTML page is built from the run report's pieces (:mod:`formationkit.viz.report`'s sortable table,
:mod:`formationkit.viz.viewer`'s page head and script), so it looks and sorts like ``formationkit report``.
"""

from __future__ import annotations

import base64
import math
import os
from collections.abc import Sequence
from html import escape
from pathlib import Path

__all__ = ["format_value", "report_markdown", "report_html"]


def format_value(value) -> str:
    """A measured value as the report prints it: numbers to 4 significant digits, lists joined by `` / ``."""
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.4g}" if math.isfinite(value) else str(value)
    if isinstance(value, list):
        return " / ".join(format_value(v) for v in value) if value else "none"
    return str(value)


def _summary(tally: dict[str, int]) -> str:
    total = sum(tally.values())
    return (
        f"{total} claims: {tally['reproduced']} reproduced, {tally['deviates']} deviate, "
        f"{tally['not checkable']} not checkable"
    )


def _cell(text: str) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def _detail(row) -> str:
    parts = [row.verdict.detail] if row.verdict.detail else []
    if row.claim.note:
        parts.append(row.claim.note)
    return "; ".join(parts)


def _run(row) -> str:
    c = row.claim
    if c.scenario is None:
        return "-"
    return c.scenario if c.versus is None else f"{c.scenario} / {c.versus}"


def report_markdown(title: str, selection, rows: Sequence, figures: dict[str, Path], root: Path, tally) -> str:
    """The Markdown report (figures linked relative to ``root``, the reproduction's directory).

    Parameters
    ----------
    title : str
    selection : Selection
        The claims and figures reproduced (:func:`formationkit.studies.reproduce.select`).
    rows : sequence of ClaimRow
    figures : dict
        ``{figure number: our figure's path}``.
    root : Path
        The directory the report is written to.
    tally : dict
        :func:`formationkit.studies.reproduce.counts`.
    """
    lines = [f"# {title}", "", f"**{_summary(tally)}.**", ""]
    lines += [
        "Each claim cites the line of the thesis's text that states it; *measured* is this run's value, "
        "*erratum* the correction of the README's errata list it depends on.",
        "",
        "| claim | thesis line | where | the thesis | run | measured | verdict | why | erratum | figure |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in rows:
        c = r.claim
        fig = "-" if r.figure is None else f"[{r.figure.label}](#fig-{r.figure.number.replace('.', '-')})"
        lines.append(
            "| "
            + " | ".join(
                _cell(x)
                for x in (
                    c.id,
                    f"L{c.line}",
                    c.where or "-",
                    f"“{c.quote}” — {c.thesis}",
                    _run(r),
                    format_value(r.verdict.measured),
                    f"**{r.verdict.status}**",
                    _detail(r),
                    c.erratum or "-",
                    fig,
                )
            )
            + " |"
        )
    lines += ["", "## Figures", "", "The thesis's numbered figures that a simulation draws, beside ours.", ""]
    for f in selection.figures:
        lines.append(f'<a id="fig-{f.number.replace(".", "-")}"></a>')
        lines.append(f"### {f.label} (thesis line {f.line}): {f.caption}")
        path = figures.get(f.number)
        if path is None:
            lines.append(f"\nnot drawn (figures off, {f.scenario} did not run, or its run has no {f.file})\n")
        else:
            rel = os.path.relpath(path, root)
            lines.append(f"\n![{f.label}: {f.scenario} {f.file}]({rel})\n")
    return "\n".join(lines) + "\n"


def _figure_html(f, path: Path | None) -> str:
    anchor = f"fig-{f.number.replace('.', '-')}"
    caption = f"thesis {f.label} (line {f.line}): {f.caption} — ours: {f.scenario}, {f.file}"
    if path is None:
        return f'<p id="{anchor}">{escape(caption)}: not drawn (figures off, or the run did not draw it)</p>'
    data = base64.b64encode(Path(path).read_bytes()).decode("ascii")
    return (
        f'<figure id="{anchor}"><img alt="{escape(f.label)}" src="data:image/png;base64,{data}">'
        f"<figcaption>{escape(caption)}</figcaption></figure>"
    )


def report_html(title: str, selection, rows: Sequence, figures: dict[str, Path], tally) -> str:
    """The report as one self-contained HTML page (figures inlined; sortable table).

    Parameters
    ----------
    title : str
    selection : Selection
    rows : sequence of ClaimRow
    figures : dict
        ``{figure number: our figure's path}``.
    tally : dict
    """
    from ..viz.report import _table
    from ..viz.viewer import asset, page_head

    table = [
        {
            "claim": r.claim.id,
            "line": r.claim.line,
            "where": r.claim.where or "-",
            "the thesis": f"“{r.claim.quote}” — {r.claim.thesis}",
            "run": _run(r),
            "measured": format_value(r.verdict.measured),
            "verdict": r.verdict.status,
            "why": _detail(r),
            "erratum": r.claim.erratum or "-",
            "figure": "-" if r.figure is None else r.figure.label,
        }
        for r in rows
    ]
    body = [
        f"<h1>{escape(title)}</h1>",
        f"<p><b>{escape(_summary(tally))}.</b> Each claim cites the line of the thesis's text that states it; "
        "click a column to sort.</p>",
        "<h2>Claims</h2>",
        _table(table, sortable=True),
        "<h2>Figures</h2><p>The thesis's numbered figures that a simulation draws, beside ours.</p>",
        *(_figure_html(f, figures.get(f.number)) for f in selection.figures),
    ]
    return (
        page_head(title) + '<body class="fk-page"><div class="fk-report">' + "".join(body) + "</div>"
        f"<script>{asset('report.js')}</script></body></html>\n"
    )
