"""``view`` and ``report``: a run (or a sweep) as one self-contained HTML page."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from ..errors import FormationError
from ..io.run_directory import RunDirectory
from .common import fail, not_an_input, out

__all__ = ["parse_agents", "report", "view"]

RunArg = Annotated[Path, typer.Argument(help="a run directory written by 'formationkit run'")]
Overwrite = Annotated[bool, typer.Option("--overwrite", help="replace the output file if it exists")]
MaxFrames = Annotated[int, typer.Option("--max-frames", help="most saved times the page keeps (decimation)")]
MaxSize = Annotated[float, typer.Option("--max-size-mb", help="budget of the page's data [MB]")]
Agents = Annotated[
    str | None,
    typer.Option("--agents", help="nodes to show, e.g. '0-99,250' (the leader is always shown); default: all"),
]


def parse_agents(text: str | None) -> tuple[int, ...] | None:
    """``"0-3,7"`` -> ``(0, 1, 2, 3, 7)``; None stays None."""
    if text is None:
        return None
    ids: list[int] = []
    try:
        for part in text.split(","):
            part = part.strip()
            if "-" in part:
                a, b = (int(v) for v in part.split("-", 1))
                if b < a:
                    raise ValueError
                ids.extend(range(a, b + 1))
            elif part:
                ids.append(int(part))
    except ValueError:
        raise FormationError(f"--agents {text!r}: expected node ids and ranges such as '0-99,250'") from None
    if not ids:
        raise FormationError(f"--agents {text!r}: expected at least one node id")
    return tuple(ids)


def _decimation(max_frames: int, max_size_mb: float, agents: str | None):
    """The page's budget, refused unless finite (``--max-size-mb inf`` would crash while decimating)."""
    import math

    from ..viz.viewer import Decimation

    if not math.isfinite(max_size_mb):
        raise FormationError(f"--max-size-mb = {max_size_mb}: expected a positive, finite size [MB]")
    return Decimation(max_frames, max_size_mb, parse_agents(agents))


def _target(output: Path | None, directory: Path, name: str, overwrite: bool) -> Path:
    """The page to write; one of the directory's own files (what the page is made of) is refused."""
    from ..io.atomic import check_output

    if output is not None and directory.is_dir():
        kept = set(RunDirectory.DERIVED)
        not_an_input(output, [p for p in directory.rglob("*") if p.is_file() and p.name not in kept])
    return check_output(
        output if output is not None else directory / name, overwrite=overwrite, directory=False, file_name=name
    )


def view(
    run_dir: RunArg,
    output: Annotated[
        Path | None, typer.Option("-o", "--output", help="HTML file (default RUN_DIR/viewer.html)")
    ] = None,
    overwrite: Overwrite = False,
    max_frames: MaxFrames = 5000,
    max_size_mb: MaxSize = 45.0,
    agents: Agents = None,
) -> None:
    """Write an interactive viewer of a saved run: one HTML file that opens offline from disk."""
    from ..io.atomic import write_text
    from ..viz.viewer import is_sweep_directory, read_run, viewer_html

    try:
        if is_sweep_directory(run_dir) and not RunDirectory(run_dir).trajectory.exists():
            raise FormationError(
                f"{run_dir} is a sweep directory, not a run: 'formationkit report {run_dir}' shows "
                "its results; 'formationkit view' one of its runs"
            )
        decimation = _decimation(max_frames, max_size_mb, agents)
        if RunDirectory(run_dir).looks_like_a_run():
            RunDirectory(run_dir).validate(complete=False)
        run = read_run(run_dir)
        target = _target(output, run_dir, "viewer.html", overwrite)
        html = viewer_html(run, decimation)
        write_text(target, html, overwrite=overwrite)
    except FormationError as exc:
        fail(exc)
    out.print(f"wrote {target} ({len(html.encode()) / 1e6:.1f} MB)", highlight=False)


def report(
    run_dir: Annotated[Path, typer.Argument(help="a run directory ('formationkit run') or a sweep directory")],
    output: Annotated[Path | None, typer.Option("-o", "--output", help="HTML file (default DIR/report.html)")] = None,
    overwrite: Overwrite = False,
    max_frames: MaxFrames = 5000,
    max_size_mb: MaxSize = 45.0,
    agents: Agents = None,
) -> None:
    """Write the report of a run (summary, checks, gains, metrics, figures, the viewer) or of a sweep."""
    from ..io.atomic import write_text
    from ..viz.report import directory_kind, report_html

    try:
        decimation = _decimation(max_frames, max_size_mb, agents)
        if directory_kind(run_dir) == "run":  # a run or a sweep, before anything else
            RunDirectory(run_dir).validate()
        target = _target(output, run_dir, "report.html", overwrite)
        html = report_html(run_dir, decimation)
        write_text(target, html, overwrite=overwrite)
    except FormationError as exc:
        fail(exc)
    out.print(f"wrote {target} ({len(html.encode()) / 1e6:.1f} MB)", highlight=False)
