"""The pipeline on the command line: ``list``, ``check``, ``run`` and ``animate``."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Annotated

import numpy as np
import typer
from rich.progress import BarColumn, Progress, TextColumn
from rich.table import Table

from ..errors import FormationError
from .common import LazyProgress, ScenarioArg, SetOption, err, fail, load, out

__all__ = ["list_command", "check", "run", "animate"]


def list_command() -> None:
    """List the built-in scenarios, one line each."""
    from ..scenarios.load import list_scenarios

    for name, desc in list_scenarios():
        out.print(f"[bold]{name}[/]  {desc}", highlight=False)


def _matrix(name: str, M) -> str:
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


def _print_mission(plan) -> None:
    d = plan.to_dict()
    team = ", ".join(f"{g['name']} ({g['kind']}, nodes {_ranges(g['nodes'])})" for g in d["team"])
    out.print(f"[bold]{plan.scenario.name}[/]: chapter-2 mission {d['mission']}, laws {d['protocol']['equation']}")
    out.print(f"  team: {team}", highlight=False)
    out.print("  Assumption 1 every robot hears the leader ... [green]ok[/]")
    out.print("  Assumption 5 gamma > disturbance bound ..... [green]ok[/]")
    out.print(f"  shape: {plan.efd.n_harmonics} harmonics, implicit degree {d['implicit']['degree']}, "
              f"max |H| on the curve {d['implicit']['curve_residual']:.2e}")
    g = d["gains"]
    out.print(f"  gains: Kx {g['Kx']:g}, Ky {g['Ky']:g}, Ktheta {g['Ktheta']:g}, Kv {g['Kv']:g}, lambda1 "
              f"{g['lambda1']:g} 1/s, filter {g['filter_time']:g} s; task 2 from {g['switch_time']:g} s", highlight=False)
    msgs = ", ".join(f"{m['name']} ({m['floats']} floats)" for m in d["protocol"]["messages"])
    out.print(f"  the leader broadcasts per step: {msgs}; the robots send nothing", highlight=False)
    for w in d["diagnostics"]["warnings"]:
        out.print(f"  [yellow]warning:[/] {w}")


def _print_space(plan) -> None:
    d = plan.to_dict()
    team = ", ".join(f"{g['name']} ({g['kind']}, nodes {_ranges(g['nodes'])})" for g in d["team"])
    c, g = d["curve"], d["gains"]
    out.print(f"[bold]{plan.scenario.name}[/]: chapter-3 deployment onto a planar curve in space, {d['protocol']['equation']}")
    out.print(f"  team: {team}; node 0 is the curve's centre (virtual)", highlight=False)
    out.print(f"  plane: normal {np.round(c['normal'], 4).tolist()}, through {np.round(c['origin'], 4).tolist()}, "
              f"planarity residual {c['planarity_residual']:.2e}", highlight=False)
    out.print(f"  gains: lambda1 {g['lambda1']:g}, lambda2 {g['lambda2']:g} 1/s; springs to {g['neighbours']} nearest "
              f"neighbours ({g['spring']}), D_s {g['secure_distance']:g} m, K_rr {g['Krr_near']:g} / {g['Krr_far']:g} "
              f"(|H| < / >= {g['H0']:g})", highlight=False)
    msgs = ", ".join(f"{m['name']} ({m['floats']} floats)" for m in d["protocol"]["messages"])
    out.print(f"  each robot transmits per step: {msgs}", highlight=False)
    for w in d["diagnostics"]["warnings"]:
        out.print(f"  [yellow]warning:[/] {w}")


def _print_plan(plan) -> None:
    from ..synthesis.mission import MissionPlan
    from ..synthesis.space import SpacePlan

    if isinstance(plan, MissionPlan):
        _print_mission(plan)
        return
    if isinstance(plan, SpacePlan):
        _print_space(plan)
        return
    d = plan.to_dict()
    topo, diag, gains, proto = d["topology"], d["diagnostics"], d["gains"], d["protocol"]
    ok = "[green]ok[/]"
    out.print(f"[bold]{plan.scenario.name}[/]: protocol {proto['equation']} ({proto['kind']}), "
              f"{topo['followers']} followers, {topo['edges']} edges")
    team = ", ".join(f"{g['name']} ({g['kind']}, nodes {_ranges(g['nodes'])})" for g in d["team"])
    out.print(f"  team: {team}", highlight=False)
    out.print(f"  Assumption 4.12 (A, B) stabilizable ........ {ok}")
    out.print(f"  Assumption 4.13 (A, C) detectable .......... {ok}")
    out.print(f"  Assumption 4.17 spanning tree from leader .. {ok}")
    out.print(f"  follower graph strongly connected: {topo['strongly_connected_followers']}, "
              f"undirected: {topo['undirected_followers']}; leader heard by {topo['leader_neighbours']}")
    if topo["lambda0"] is not None:
        out.print(f"  Lemma 4.2: lambda_0 = {topo['lambda0']:.6g}, G = diag({np.round(topo['G'], 4).tolist()})")
    for k, c in enumerate(diag["compatibility"]):
        end = "inf" if c["end"] is None else f"{c['end']:g}"
        out.print(f"  (4.5) phase {k} [{c['start']:g}, {end}) residual {c['residual']:.2e}; "
                  f"(4.6) constant K_h residual {c['K_h_residual']:.2e}")
    out.print(f"  LMI (4.41): max eig W = {diag['lmi_4_41']['max_eig_W']:.4g} < 0, "
              f"min eig Q = {diag['lmi_4_41']['min_eig_Q']:.4g} > 0")
    if diag["lmi_4_59"]:
        out.print(f"  LMI (4.59): max eig = {diag['lmi_4_59']['max_eig']:.4g} < 0, "
                  f"min eig S = {diag['lmi_4_59']['min_eig_S']:.4g} > 0")
        out.print(f"  Assumption 4.25: sup ||u_0|| = {diag['leader_input_bound']:.6g} <= alpha = {gains['alpha']:.6g}")
    eig = ", ".join(f"{re:.4g}{im:+.4g}j" if abs(im) > 1e-12 else f"{re:.4g}" for re, im in diag["closed_loop_eigenvalues"])
    out.print(f"  eig(A + BK) = [{eig}]")
    eig = ", ".join(f"{re:.4g}{im:+.4g}j" if abs(im) > 1e-12 else f"{re:.4g}" for re, im in diag["observer_eigenvalues"])
    out.print(f"  eig(A + FC) = [{eig}]")
    for name in ("K", "F", "Q", "S"):
        if gains[name] is not None:
            out.print(_matrix(name, gains[name]), highlight=False)
    if gains["given"]:
        out.print(f"  gains given by the scenario (each verified): {', '.join(gains['given'])}; designed: "
                  f"{', '.join(gains['designed']) or 'none'}", highlight=False)
    msgs = ", ".join(f"{m['name']} ({m['floats']} floats: {m['content']})" for m in proto["messages"])
    out.print(f"  transmits per agent and step: {msgs}; output-only: {proto['output_only']}", highlight=False)
    for w in diag["warnings"]:
        out.print(f"  [yellow]warning:[/] {w}")


def check(scenario: ScenarioArg, json_output: Annotated[bool, typer.Option("--json", help="print JSON")] = False,
          sets: SetOption = None) -> None:
    """Check the theorem's assumptions, design the gains and print them."""
    from ..synthesis.plan import design

    sc = load(scenario, sets)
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


def _mission_table(metrics) -> Table:
    table = Table(title="UGV deployment (task 1) and TVF tracking (task 2), robot-frame errors (2.23) (cf. Table 2.2)")
    for col in ("robot", "ln|H| slope [1/s]", "error at switch [m]", "mean |e_x| [m]", "mean |e_y| [m]",
                "e_x overshoot [m]", "e_y overshoot [m]"):
        table.add_column(col, justify="right")
    for r in metrics.followers[:30]:
        table.add_row(str(r.id), num(r.deployment["ipf_log_slope"]), num(r.deployment["error_at_switch"]),
                      num(r.tvf["mean_abs_ex"]), num(r.tvf["mean_abs_ey"]), num(r.tvf["ex_overshoot"]),
                      num(r.tvf["ey_overshoot"]))
    return table


def _space_table(metrics) -> Table:
    table = Table(title="Deployment onto the space curve (3.5)-(3.13)")
    for col in ("robot", "distance to curve [m]", "plane distance [m]", "time to curve [s]", "position error [m]",
                "attitude error [rad]"):
        table.add_column(col, justify="right")
    for a in metrics.followers[:30]:
        table.add_row(str(a.id), num(a.distance_to_curve_final), num(a.plane_distance_final), num(a.time_to_curve),
                      num(a.position_error_final), num(a.attitude_error_final))
    return table


def _print_metrics(metrics) -> None:
    s = metrics.summary
    if "min_separation" in s:
        out.print(_space_table(metrics))
        out.print(f"max final distance to the curve {s['distance_to_curve_final_max']:.3e} m; min separation "
                  f"{s['min_separation']:.3g} m (final {s['min_separation_final']:.3g} m); coordination active "
                  f"{100 * s['coordination_active_fraction']:.1f} % of the time")
        return
    if "switch_time" in s:
        out.print(_mission_table(metrics))
        out.print(f"max final tracking error {s['tvf_final_error_max']:.3e} m; floats broadcast by the leader "
                  f"per step: {s['floats_sent_by_leader_step']}")
        return
    out.print(_metrics_table(metrics))
    out.print(f"max final output error {s['output_error_final_max']:.3e}; coupling settled: {s['coupling_settled']}; "
              f"floats sent per agent per step: {s['floats_sent_per_agent_step']}")


def _metrics_table(metrics) -> Table:
    table = Table(title="TVF tracking (errors are norms, Definition 4.10)")
    for col in ("follower", "||e_y|| final", "||e_y|| max", "RMS", "settling [s]", "c_i final"):
        table.add_column(col, justify="right")
    for f in metrics.followers[:30]:
        table.add_row(str(f.id), f"{f.output_error_final:.3e}", f"{f.output_error_max:.3g}",
                      f"{f.output_error_rms:.3g}", "-" if f.settling_time is None else f"{f.settling_time:.2f}",
                      "-" if f.coupling_final is None else f"{f.coupling_final:.4g}")
    if len(metrics.followers) > 30:
        table.add_row("...", "", "", "", "", "")
    return table


def run(
    scenario: ScenarioArg,
    output: Annotated[Path, typer.Option("-o", "--output", help="run directory to write")] = Path("out/run"),
    figures: Annotated[bool, typer.Option(help="write figures/*.png")] = True,
    sets: SetOption = None,
) -> None:
    """Simulate a scenario, print its metrics and write a run directory.

    The directory holds scenario.resolved.toml, plan.json, trajectory.nc,
    metrics.json and figures/*.png; it is built under a temporary name and
    renamed into place at the end.
    """
    from ..analysis.metrics import evaluate
    from ..io.atomic import atomic_directory, write_json
    from ..io.netcdf import write_dataset
    from ..scenarios.load import scenario_to_toml
    from ..sim.simulate import simulate
    from ..synthesis.plan import design

    sc = load(scenario, sets)
    try:
        plan = design(sc)
    except FormationError as exc:
        fail(f"{scenario}: {exc}")
    bar = LazyProgress(plan.settings.t_end, f"simulating {sc.name}")
    try:
        trajectory = simulate(plan, progress=bar)
    except FormationError as exc:
        bar.close()
        fail(exc)
    finally:
        bar.close()
    metrics = evaluate(trajectory, sc.metrics)
    with atomic_directory(output) as tmp:
        (tmp / "scenario.resolved.toml").write_text(scenario_to_toml(sc))
        write_json(tmp / "plan.json", plan.to_dict())
        write_dataset(trajectory.dataset, tmp / "trajectory.nc")
        write_json(tmp / "metrics.json", metrics.to_dict())
        if figures:
            from ..viz.figures import plot_run

            plot_run(trajectory.dataset, tmp / "figures")
    _print_metrics(metrics)
    out.print(f"wrote {output}/")
    if trajectory.status.status.value != "finished":
        err.print(f"[bold red]run {trajectory.status.status.value}:[/] {trajectory.status.message}")
        raise typer.Exit(1)


def animate(
    run_dir: Annotated[Path, typer.Argument(help="a run directory written by 'formationkit run'")],
    frames: Annotated[int, typer.Option(help="number of frames")] = 150,
    fps: Annotated[int, typer.Option(help="frames per second")] = 15,
) -> None:
    """Animate a saved run: the fleet, the leader, the desired formation and trails (GIF; MP4 with ffmpeg)."""
    from ..viz.animation import animate_run

    if frames < 2 or fps < 1:
        fail(FormationError(f"--frames = {frames}, --fps = {fps}: expected frames >= 2 and fps >= 1"))
    with Progress(TextColumn("{task.description}"), BarColumn(), TextColumn("{task.completed}/{task.total}"),
                  console=err, transient=True) as bar:
        task = bar.add_task("rendering", total=None)
        try:
            paths = animate_run(run_dir, frames=frames, fps=fps,
                                progress=lambda i, n: bar.update(task, completed=i, total=n))
        except FormationError as exc:
            fail(exc)
    for p in paths:
        out.print(f"wrote {p}")
