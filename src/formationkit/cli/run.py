"""The pipeline on the command line: ``list``, ``check``, ``run`` and ``animate``."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Annotated

import typer

from ..enums import FigureSet, MissionKind
from ..errors import FormationError, OutputError
from ..io.run_directory import RunDirectory
from .common import (
    EXIT_DEGRADED,
    LazyProgress,
    OverwriteOption,
    ScenarioArg,
    SetOption,
    err,
    escape,
    fail,
    load,
    out,
    output_directory,
    output_file,
    warn,
)

__all__ = ["list_command", "check", "run", "animate"]


def list_command() -> None:
    """List the built-in scenarios, one line each."""
    from ..scenarios.load import list_scenarios

    for name, desc in list_scenarios():
        out.print(f"[bold]{escape(name)}[/]  {escape(desc)}", highlight=False)


def _matrix(name: str, M) -> str:
    import numpy as np

    M = np.atleast_2d(np.asarray(M, float))
    rows = ["  ".join(f"{v:10.4f}" for v in row) for row in M]
    return f"{name} =\n" + "\n".join("    " + r for r in rows)


def _ranges(nodes: list[int]) -> str:
    """``[0, 1, 2, 3, 5]`` as ``0-3, 5``."""
    parts, start = [], None
    for k, i in enumerate(nodes):
        if start is None:
            start = i
        if k + 1 == len(nodes) or nodes[k + 1] != i + 1:
            parts.append(str(start) if start == i else f"{start}-{i}")
            start = None
    return ", ".join(parts)


def _print_uav_ugv(plan) -> None:
    d = plan.to_dict()
    team = ", ".join(f"{g['name']} ({g['kind']}, nodes {_ranges(g['nodes'])})" for g in d["team"])
    out.print(
        f"[bold]{escape(plan.scenario.name)}[/]: chapter-2 mission {d['mission']}, laws {d['protocol']['equation']}"
    )
    out.print(f"  team: {escape(team)}", highlight=False)
    out.print("  Assumption 1 every robot hears the leader ... [green]ok[/]")
    out.print("  Assumption 5 gamma > disturbance bound ..... [green]ok[/]")
    out.print(
        f"  shape: {plan.design.efd.n_harmonics} harmonics, implicit degree {d['implicit']['degree']}, "
        f"max |H| on the curve {d['implicit']['curve_residual']:.2e}"
    )
    g = d["gains"]
    out.print(
        f"  gains: Kx {g['Kx']:g}, Ky {g['Ky']:g}, Ktheta {g['Ktheta']:g}, Kv {g['Kv']:g}, lambda1 "
        f"{g['lambda1']:g} 1/s, filter {g['filter_time']:g} s; task 2 from {g['switch_time']:g} s",
        highlight=False,
    )
    msgs = ", ".join(f"{m['name']} ({m['floats']} floats)" for m in d["protocol"]["messages"])
    out.print(f"  the leader broadcasts per step: {msgs}; the robots send nothing", highlight=False)
    for w in d["diagnostics"]["warnings"]:
        out.print(f"  [yellow]warning:[/] {escape(w)}")


def _print_space(plan) -> None:
    import numpy as np

    d = plan.to_dict()
    team = ", ".join(f"{g['name']} ({g['kind']}, nodes {_ranges(g['nodes'])})" for g in d["team"])
    c, g = d["curve"], d["gains"]
    out.print(
        f"[bold]{escape(plan.scenario.name)}[/]: chapter-3 deployment onto a planar curve in space, {d['protocol']['equation']}"
    )
    out.print(f"  team: {escape(team)}; node 0 is the curve's centre (virtual)", highlight=False)
    out.print(
        f"  plane: normal {np.round(c['normal'], 4).tolist()}, through {np.round(c['origin'], 4).tolist()}, "
        f"planarity residual {c['planarity_residual']:.2e}",
        highlight=False,
    )
    out.print(
        f"  gains: lambda1 {g['lambda1']:g}, lambda2 {g['lambda2']:g} 1/s; springs to {g['neighbours']} nearest "
        f"neighbours ({g['spring']}), D_s {g['secure_distance']:g} m, K_rr {g['Krr_near']:g} / {g['Krr_far']:g} "
        f"(|H| < / >= {g['H0']:g})",
        highlight=False,
    )
    msgs = ", ".join(f"{m['name']} ({m['floats']} floats)" for m in d["protocol"]["messages"])
    out.print(f"  each robot transmits per step: {msgs}", highlight=False)
    for w in d["diagnostics"]["warnings"]:
        out.print(f"  [yellow]warning:[/] {escape(w)}")


def _print_plan(plan) -> None:
    """What ``check`` prints: the mission's own report of its design."""
    printers = {MissionKind.TVF: _print_tvf, MissionKind.UAV_UGV: _print_uav_ugv, MissionKind.SPACE_CURVE: _print_space}
    printers[plan.scenario.mission_kind](plan)


def _print_tvf(plan) -> None:
    import numpy as np

    d = plan.to_dict()
    topo, diag, gains, proto = d["topology"], d["diagnostics"], d["gains"], d["protocol"]
    ok = "[green]ok[/]"
    out.print(
        f"[bold]{escape(plan.scenario.name)}[/]: protocol {proto['equation']} ({proto['kind']}), "
        f"{topo['followers']} followers, {topo['edges']} edges"
    )
    team = ", ".join(f"{g['name']} ({g['kind']}, nodes {_ranges(g['nodes'])})" for g in d["team"])
    out.print(f"  team: {escape(team)}", highlight=False)
    out.print(f"  Assumption 4.12 (A, B) stabilizable ........ {ok}")
    out.print(f"  Assumption 4.13 (A, C) detectable .......... {ok}")
    out.print(f"  Assumption 4.17 spanning tree from leader .. {ok}")
    out.print(
        f"  follower graph strongly connected: {topo['strongly_connected_followers']}, "
        f"undirected: {topo['undirected_followers']}; leader heard by {topo['leader_neighbours']}"
    )
    if topo["lambda0"] is not None:
        out.print(f"  Lemma 4.2: lambda_0 = {topo['lambda0']:.6g}, G = diag({np.round(topo['G'], 4).tolist()})")
    for k, c in enumerate(diag["compatibility"]):
        end = "inf" if c["end"] is None else f"{c['end']:g}"
        out.print(
            f"  (4.5) phase {k} [{c['start']:g}, {end}) residual {c['residual']:.2e}; "
            f"(4.6) constant K_h residual {c['K_h_residual']:.2e}"
        )
    out.print(
        f"  LMI (4.41): max eig W = {diag['lmi_4_41']['max_eig_W']:.4g} < 0, "
        f"min eig Q = {diag['lmi_4_41']['min_eig_Q']:.4g} > 0"
    )
    if diag["lmi_4_59"]:
        out.print(
            f"  LMI (4.59): max eig = {diag['lmi_4_59']['max_eig']:.4g} < 0, "
            f"min eig S = {diag['lmi_4_59']['min_eig_S']:.4g} > 0"
        )
        out.print(f"  Assumption 4.25: sup ||u_0|| = {diag['leader_input_bound']:.6g} <= alpha = {gains['alpha']:.6g}")
    eig = ", ".join(
        f"{re:.4g}{im:+.4g}j" if abs(im) > 1e-12 else f"{re:.4g}" for re, im in diag["closed_loop_eigenvalues"]
    )
    out.print(f"  eig(A + BK) = [{eig}]")
    eig = ", ".join(
        f"{re:.4g}{im:+.4g}j" if abs(im) > 1e-12 else f"{re:.4g}" for re, im in diag["observer_eigenvalues"]
    )
    out.print(f"  eig(A + FC) = [{eig}]")
    for name in ("K", "F", "Q", "S"):
        if gains[name] is not None:
            out.print(_matrix(name, gains[name]), highlight=False)
    if gains["given"]:
        out.print(
            f"  gains given by the scenario (each verified): {', '.join(gains['given'])}; designed: "
            f"{', '.join(gains['designed']) or 'none'}",
            highlight=False,
        )
    msgs = ", ".join(f"{m['name']} ({m['floats']} floats: {m['content']})" for m in proto["messages"])
    out.print(f"  transmits per agent and step: {msgs}; output-only: {proto['output_only']}", highlight=False)
    for w in diag["warnings"]:
        out.print(f"  [yellow]warning:[/] {escape(w)}")


def check(
    scenario: ScenarioArg,
    json_output: Annotated[bool, typer.Option("--json", help="print JSON")] = False,
    sets: SetOption = None,
) -> None:
    """Check the theorem's assumptions, design the gains and print them."""
    sc = load(scenario, sets)
    from ..synthesis.plan import design

    try:
        plan = design(sc)
    except FormationError as exc:
        fail(f"{scenario}: {exc}")
    if json_output:
        sys.stdout.write(json.dumps(plan.to_dict(), indent=2) + "\n")
    else:
        _print_plan(plan)


def num(v, fmt: str = ".3g") -> str:
    """A number for a table cell, ``-`` for none."""
    return "-" if v is None else format(v, fmt)


def _table(title: str, columns: tuple[str, ...]):
    """A right-justified table that fits 80 columns (headers wrap on their spaces)."""
    from rich.table import Table

    table = Table(title=escape(title), title_justify="left", pad_edge=False)
    for col in columns:
        table.add_column(escape(col), justify="right", overflow="fold")  # "[m]" is not markup
    return table


#: Followers shown in the tables (all of them are in metrics.json).
MAX_ROWS = 30


def _uav_ugv_table(metrics):
    table = _table(
        "UGV deployment (task 1) and TVF tracking (task 2), robot-frame errors (2.23), cf. Table 2.2",
        (
            "robot",
            "ln|H| slope [1/s]",
            "error before switch [m]",
            "off curve at switch [m]",
            "time to curve [s]",
            "mean |e_x| [m]",
            "mean |e_y| [m]",
            "e_x peak [m]",
            "e_y peak [m]",
        ),
    )
    for r in metrics.followers[:MAX_ROWS]:
        table.add_row(
            str(r.id),
            num(r.deployment["ipf_log_slope"]),
            num(r.deployment["error_before_switch"]),
            num(r.deployment["curve_distance_at_switch"]),
            num(r.deployment["time_to_curve"]),
            num(r.tvf["mean_abs_ex"]),
            num(r.tvf["mean_abs_ey"]),
            num(r.tvf["ex_overshoot"]),
            num(r.tvf["ey_overshoot"]),
        )
    return table


def _space_table(metrics):
    table = _table(
        "Deployment onto the space curve (3.5)-(3.13)",
        (
            "robot",
            "distance to curve [m]",
            "plane distance [m]",
            "time to curve [s]",
            "position error [m]",
            "attitude error [rad]",
        ),
    )
    for a in metrics.followers[:MAX_ROWS]:
        table.add_row(
            str(a.id),
            num(a.distance_to_curve_final),
            num(a.plane_distance_final),
            num(a.time_to_curve),
            num(a.position_error_final),
            num(a.attitude_error_final),
        )
    return table


def _metrics_table(metrics):
    table = _table(
        "TVF tracking (errors are norms, Definition 4.10)",
        ("follower", "||e_y|| final", "||e_y|| max", "RMS", "settling [s]", "c_i final"),
    )
    for f in metrics.followers[:MAX_ROWS]:
        table.add_row(
            str(f.id),
            f"{f.output_error_final:.3e}",
            f"{f.output_error_max:.3g}",
            f"{f.output_error_rms:.3g}",
            "-" if f.settling_time is None else f"{f.settling_time:.2f}",
            "-" if f.coupling_final is None else f"{f.coupling_final:.4g}",
        )
    if len(metrics.followers) > MAX_ROWS:
        table.add_row("...", "", "", "", "", "")
    return table


def _print_metrics(metrics, mission) -> None:
    """What ``run`` prints of a run's metrics: the mission's own table and notes."""
    printers = {
        MissionKind.TVF: _print_tvf_metrics,
        MissionKind.UAV_UGV: _print_uav_ugv_metrics,
        MissionKind.SPACE_CURVE: _print_space_metrics,
    }
    printers[mission](metrics)
    more = len(metrics.followers) - MAX_ROWS
    if more > 0:
        out.print(f"({more} more followers in metrics.json)", highlight=False)


def _print_space_metrics(metrics) -> None:
    s = metrics.summary
    out.print(_space_table(metrics))
    out.print(
        f"max final distance to the curve {s['distance_to_curve_final_max']:.3e} m; min separation "
        f"{s['min_separation']:.3g} m (final {s['min_separation_final']:.3g} m); coordination active "
        f"{100 * s['coordination_active_fraction']:.1f} % of the time",
        highlight=False,
    )
    if any(a.time_to_curve is None for a in metrics.followers):
        out.print(
            "time to curve '-': the robot was not within 0.05 m of the curve for good by the end of the run",
            highlight=False,
        )


def _print_uav_ugv_metrics(metrics) -> None:
    s = metrics.summary
    out.print(_uav_ugv_table(metrics))
    out.print(
        f"max final tracking error {s['tvf_final_error_max']:.3e} m; floats broadcast by the leader "
        f"per step: {s['floats_sent_by_leader_step']}",
        highlight=False,
    )
    if any(r.tvf["mean_abs_ex"] is None for r in metrics.followers):
        out.print(
            f"'-': task 2 (TVF tracking) had not begun by the end of the run (it begins at "
            f"{s['switch_time']:g} s, mission.switch_time)",
            highlight=False,
        )


def _print_tvf_metrics(metrics) -> None:
    s = metrics.summary
    out.print(_metrics_table(metrics))
    out.print(
        f"max final output error {s['output_error_final_max']:.3e}; coupling settled: "
        f"{s['coupling_settled']}; floats sent per agent per step: {s['floats_sent_per_agent_step']}",
        highlight=False,
    )
    unsettled = [f.id for f in metrics.followers if f.settling_time is None]
    if unsettled:
        out.print(
            f"settling '-': ||e_y|| had not stayed within the settling band "
            f"({s['settling_band']:g}, metrics.settling_band) for good by the end of the run "
            f"(followers {', '.join(map(str, unsettled[:12]))}{', ...' if len(unsettled) > 12 else ''}); "
            "a longer simulation.t_end or a wider band would show when",
            highlight=False,
        )


def _print_degraded(metrics_dict: dict) -> None:
    """The warning block of a run that finished but was degraded (network, saturation)."""
    reasons = metrics_dict.get("degraded_reasons") or []
    err.print("[bold yellow]run degraded:[/] it finished, but", highlight=False)
    for r in reasons:
        err.print(f"  - {escape(r)}", highlight=False, soft_wrap=True)
    err.print('  (status = "degraded" in metrics.json; exit code 1)', highlight=False)


_REMAKE = {
    "viewer.html": "'formationkit view {}'",
    "report.html": "'formationkit report {}'",
    "animation.gif": "'formationkit animate {}'",
    "animation.mp4": "'formationkit animate {}'",
}


def run(
    scenario: ScenarioArg,
    output: Annotated[str, typer.Option("-o", "--output", help="run directory to write")] = "out/run",
    figures: Annotated[
        FigureSet,
        typer.Option(
            "--figures",
            case_sensitive=False,
            help="figures/*.png to write: summary (the mission's first two, e.g. trajectories and tracking "
            "errors), all (every figure, about half a second each) or none",
        ),
    ] = FigureSet.SUMMARY,
    no_figures: Annotated[
        bool, typer.Option("--no-figures", help="write no figures (the same as --figures none)")
    ] = False,
    overwrite: OverwriteOption = False,
    sets: SetOption = None,
) -> None:
    """Simulate a scenario, print its metrics and write a run directory.

    The directory holds scenario.resolved.toml, plan.json, trajectory.nc,
    metrics.json and figures/*.png: the mission's summary figures, every figure
    with --figures all, none with --figures none (or --no-figures).  An
    existing non-empty directory (or file) is refused unless --overwrite; the
    output is checked before simulating, built under a temporary name and
    renamed into place at the end.  Exit code 1 when the run diverged or was
    degraded, 2 on bad input.
    """
    which = FigureSet.NONE if no_figures else figures
    sc = load(scenario, sets)
    from ..analysis.lyapunov import evaluate_run
    from ..io.atomic import atomic_directory, write_json
    from ..io.netcdf import write_dataset
    from ..scenarios.load import scenario_to_toml
    from ..sim.simulate import simulate
    from ..synthesis.plan import design

    try:
        plan = design(sc)
    except FormationError as exc:
        fail(f"{scenario}: {exc}")
    target = Path(output)
    source = Path(scenario)
    if overwrite and source.is_file() and source.resolve() == target.resolve():
        fail(
            OutputError(
                f"{target} is the scenario being run; --overwrite would replace it with the run "
                "directory: write the run elsewhere, e.g. -o out/run"
            )
        )
    if overwrite and source.is_file() and target.is_dir() and source.resolve().is_relative_to(target.resolve()):
        fail(
            OutputError(
                f"{target} holds the scenario being run ({scenario}); --overwrite would delete it with "
                "the directory: write the run elsewhere"
            )
        )
    target = output_directory(output, overwrite)  # before the simulation, after the input's errors
    derived = RunDirectory(target).derived_files() if overwrite and target.is_dir() else ()
    with atomic_directory(target, overwrite=overwrite) as tmp:
        with LazyProgress(
            plan.settings.t_end,
            f"simulating {sc.name}",
            starting="a first run on this machine compiles its kernel; 'formationkit warmup' does it ahead",
        ) as bar:
            trajectory = simulate(plan, progress=bar)
        metrics = evaluate_run(plan, trajectory)  # with the theorems' Lyapunov monitors
        doc = metrics.to_dict()
        files = RunDirectory(tmp)
        files.scenario.write_text(scenario_to_toml(sc))
        write_json(files.plan, plan.to_dict())
        write_dataset(trajectory.dataset, files.trajectory)
        write_json(files.metrics, doc)
        if which is not FigureSet.NONE:
            from ..viz.figures import plot_run  # matplotlib only when figures are written

            plot_run(trajectory.dataset, files.figures, which)
    _print_metrics(metrics, plan.scenario.mission_kind)
    out.print(f"wrote {escape(str(target))}/", highlight=False)
    if derived:
        warn(
            f"{', '.join(p.name for p in derived)} of the previous run in {target} went with it; remake "
            + " and ".join(sorted({_REMAKE[p.name].format(target) for p in derived}))
        )
    if trajectory.status.status.value != "finished":
        err.print(
            f"[bold red]run {trajectory.status.status.value}:[/] {escape(trajectory.status.message)}",
            highlight=False,
            soft_wrap=True,
        )
        raise typer.Exit(EXIT_DEGRADED)
    if doc.get("status") == "degraded":
        _print_degraded(doc)
        raise typer.Exit(EXIT_DEGRADED)


def animate(
    run_dir: Annotated[Path, typer.Argument(help="a run directory written by 'formationkit run'")],
    frames: Annotated[int, typer.Option(help="number of frames")] = 150,
    fps: Annotated[int, typer.Option(help="frames per second")] = 15,
    mp4: Annotated[bool, typer.Option(help="also write animation.mp4 (ffmpeg from imageio-ffmpeg)")] = True,
    overwrite: OverwriteOption = False,
) -> None:
    """Animate a saved run: the fleet, the leader, the desired formation and trails.

    Writes RUN_DIR/animation.gif and RUN_DIR/animation.mp4 (the ffmpeg shipped
    with imageio-ffmpeg); existing ones are refused unless --overwrite.
    """
    if frames < 2 or fps < 1:
        fail(FormationError(f"--frames = {frames}, --fps = {fps}: expected frames >= 2 and fps >= 1"))
    if not RunDirectory(run_dir).trajectory.is_file():
        what = "is not a directory" if run_dir.exists() and not run_dir.is_dir() else "holds no trajectory.nc"
        fail(FormationError(f"{run_dir} {what}; make a run directory first: formationkit run SCENARIO -o {run_dir}"))
    names = ("animation.gif", "animation.mp4") if mp4 else ("animation.gif",)
    for name in names:
        output_file(run_dir / name, overwrite)
    from rich.progress import BarColumn, Progress, TextColumn

    from ..viz.animation import animate_run

    if err.is_terminal:
        with Progress(
            TextColumn("{task.description}"),
            BarColumn(),
            TextColumn("{task.completed}/{task.total}"),
            console=err,
            transient=True,
        ) as bar:
            task = bar.add_task("rendering", total=None)
            paths = animate_run(
                run_dir,
                frames=frames,
                fps=fps,
                mp4=mp4,
                overwrite=overwrite,
                progress=lambda i, n: bar.update(task, completed=i, total=n),
            )
    else:
        with LazyProgress(frames, f"rendering {run_dir}", unit="frame {done:.0f} of {total:.0f}") as bar:
            paths = animate_run(run_dir, frames=frames, fps=fps, mp4=mp4, overwrite=overwrite, progress=bar)
    for p in paths:
        out.print(f"wrote {escape(str(p))}", highlight=False)
