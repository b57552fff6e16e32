"""Two saved runs side by side on the command line: ``compare`` (printing only)."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from ..errors import FormationError
from .common import escape, fail, out

__all__ = ["compare_runs_command"]

#: Followers shown in the table (all of them are in --json).
MAX_FOLLOWERS = 30

RunArg = Annotated[Path, typer.Argument(help="a run directory written by 'formationkit run'")]


def _num(v, fmt: str = ".4g") -> str:
    return "-" if v is None else format(v, fmt)


def _rows(table: Table, rows: list[dict], first: str | None = None) -> None:
    """One row per metric; ``first`` (the follower) heads the first row of its group, if given."""
    for k, r in enumerate(rows):
        cells = [r["metric"], _num(r["a"]), _num(r["b"]), _num(r["ratio"], ".3g")]
        table.add_row(*([] if first is None else [first if k == 0 else ""]), *cells)


def _table(title: str, key: str | None = None) -> Table:
    table = Table(title=title)
    if key is not None:
        table.add_column(key, justify="right")
    table.add_column("metric", justify="left")
    for col in ("A", "B", "|B|/|A|"):
        table.add_column(col, justify="right")
    return table


def compare_runs_command(
    run_a: RunArg,
    run_b: RunArg,
    json_output: Annotated[bool, typer.Option("--json", help="print JSON")] = False,
) -> None:
    """Per-follower and summary metrics of two runs side by side, with the ratios |B| / |A|.

    The analogue of the thesis's Table 2.2 (case 1 against case 2) for any two
    run directories of the same mission (chapter 2, 3 or 4).
    Followers are matched by id; nested fields are named with dots
    (tvf.mean_abs_ex).  The ratio is of magnitudes, as signed peaks may be
    negative; it is '-' where A is 0 or either value is missing.
    """
    from ..studies.compare_runs import compare_runs, load_run_metrics

    try:
        cmp = compare_runs(load_run_metrics(run_a), load_run_metrics(run_b), labels=(str(run_a), str(run_b)))
    except FormationError as exc:
        fail(exc)
    cmp = {"run_a": str(run_a), "run_b": str(run_b), **cmp}
    if json_output:
        sys.stdout.write(json.dumps(cmp, indent=2, allow_nan=False) + "\n")
        return

    family = {"tvf": "chapter-4 runs", "uav-ugv": "chapter-2 missions", "space-curve": "chapter-3 deployments"}.get(
        cmp["family"], "runs"
    )
    for tag in ("a", "b"):
        s = cmp[tag]
        origin = f", imported from the flight log {escape(str(s['log']))}" if s.get("source") == "flight log" else ""
        out.print(
            f"[bold]{tag.upper()}[/]: {escape(cmp['run_' + tag])} (status {s['status']}, {s['followers']} "
            f"followers{origin})",
            highlight=False,
        )
    followers = cmp["followers"]
    table = _table(f"{family}: per-follower metrics, B against A (ratio of magnitudes |B| / |A|)", "follower")
    for f in followers[:MAX_FOLLOWERS]:
        kind = f["kind_a"] if f["kind_a"] == f["kind_b"] else f"{f['kind_a']}/{f['kind_b']}"
        _rows(table, f["metrics"], f"{f['id']} ({kind})" if kind else str(f["id"]))
        table.add_section()
    if len(followers) > MAX_FOLLOWERS:
        table.add_row("...", f"{len(followers) - MAX_FOLLOWERS} more followers (see --json)", "", "", "")
    if followers:
        out.print(table)
    else:
        out.print("no follower is in both runs")
    if cmp["summary"]:
        summary = _table("summary metrics, B against A")
        _rows(summary, cmp["summary"])
        out.print(summary)

    def ids(v: list[int]) -> str:
        return ", ".join(map(str, v))

    if cmp["follower_counts_differ"]:
        out.print(f"[yellow]note:[/] A has {cmp['a']['followers']} followers, B has {cmp['b']['followers']}")
    if cmp["followers_only_in_a"]:
        out.print(f"[yellow]note:[/] followers only in A: {ids(cmp['followers_only_in_a'])}", highlight=False)
    if cmp["followers_only_in_b"]:
        out.print(f"[yellow]note:[/] followers only in B: {ids(cmp['followers_only_in_b'])}", highlight=False)
    only_a = sorted({m for f in followers for m in f["only_in_a"]} | set(cmp["summary_only_in_a"]))
    only_b = sorted({m for f in followers for m in f["only_in_b"]} | set(cmp["summary_only_in_b"]))
    for tag in ("a", "b"):
        if cmp[tag].get("not_in_log"):
            out.print(
                f"[yellow]note:[/] {tag.upper()} is a flight log: {escape(', '.join(cmp[tag]['not_in_log']))} "
                "are not in it ('-')",
                highlight=False,
            )
    if only_a:
        out.print(f"[yellow]note:[/] metrics only in A (not compared): {escape(', '.join(only_a))}", highlight=False)
    if only_b:
        out.print(f"[yellow]note:[/] metrics only in B (not compared): {escape(', '.join(only_b))}", highlight=False)
