"""Command-line interface: ``formationkit list | check | run | bench``."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Annotated

import numpy as np
import typer
from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn
from rich.table import Table

from .errors import FormationError

app = typer.Typer(add_completion=False, no_args_is_help=True,
                  help="Design, check and simulate distributed formation control (Allam 2021).")
out = Console()
err = Console(stderr=True)

ScenarioArg = Annotated[str, typer.Argument(help="built-in scenario name (see 'formationkit list') or a .toml path")]


def _fail(exc: Exception | str, code: int = 2) -> None:
    err.print(f"[bold red]error:[/] {exc}", highlight=False, markup=True, soft_wrap=True)
    raise typer.Exit(code)


class _LazyProgress:
    """A Rich progress bar that appears only once a run has taken more than a second."""

    def __init__(self, total: float, label: str) -> None:
        self.total, self.label = total, label
        self.start = time.perf_counter()
        self.bar: Progress | None = None
        self.task = None

    def __call__(self, t: float) -> None:
        if self.bar is None:
            if time.perf_counter() - self.start < 1.0:
                return
            self.bar = Progress(TextColumn("{task.description}"), BarColumn(), TextColumn("t = {task.completed:.2f} s"),
                                TimeRemainingColumn(), console=err, transient=True)
            self.bar.start()
            self.task = self.bar.add_task(self.label, total=self.total)
        self.bar.update(self.task, completed=min(t, self.total))

    def close(self) -> None:
        if self.bar is not None:
            self.bar.stop()


@app.command("list")
def list_command() -> None:
    """List the built-in scenarios, one line each."""
    from .scenarios.load import list_scenarios

    for name, desc in list_scenarios():
        out.print(f"[bold]{name}[/]  {desc}", highlight=False)


def _matrix(name: str, M) -> str:
    M = np.atleast_2d(np.asarray(M, float))
    rows = ["  ".join(f"{v:10.4f}" for v in row) for row in M]
    return f"{name} =\n" + "\n".join("    " + r for r in rows)


def _print_plan(plan) -> None:
    d = plan.to_dict()
    topo, diag, gains, proto = d["topology"], d["diagnostics"], d["gains"], d["protocol"]
    ok = "[green]ok[/]"
    out.print(f"[bold]{plan.scenario.name}[/]: protocol {proto['equation']} ({proto['kind']}), "
              f"{topo['followers']} followers, {topo['edges']} edges")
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
    msgs = ", ".join(f"{m['name']} ({m['floats']} floats: {m['content']})" for m in proto["messages"])
    out.print(f"  transmits per agent and step: {msgs}; output-only: {proto['output_only']}", highlight=False)
    for w in diag["warnings"]:
        out.print(f"  [yellow]warning:[/] {w}")


@app.command()
def check(scenario: ScenarioArg, json_output: Annotated[bool, typer.Option("--json", help="print JSON")] = False) -> None:
    """Check the theorem's assumptions, design the gains and print them."""
    from .synthesis.plan import design
    from .scenarios.load import load_scenario

    try:
        sc = load_scenario(scenario)
    except FormationError as exc:
        _fail(exc)
    try:
        plan = design(sc)
    except FormationError as exc:
        _fail(f"{scenario}: {exc}")
    if json_output:
        sys.stdout.write(json.dumps(plan.to_dict(), indent=2) + "\n")
    else:
        _print_plan(plan)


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


@app.command()
def run(
    scenario: ScenarioArg,
    output: Annotated[Path, typer.Option("-o", "--output", help="run directory to write")] = Path("out/run"),
    figures: Annotated[bool, typer.Option(help="write figures/*.png")] = True,
) -> None:
    """Simulate a scenario, print its metrics and write a run directory.

    The directory holds scenario.resolved.toml, plan.json, trajectory.nc,
    metrics.json and figures/*.png; it is built under a temporary name and
    renamed into place at the end.
    """
    from .synthesis.plan import design
    from .metrics import evaluate
    from .rundir import atomic_directory, write_json
    from .scenarios.load import load_scenario, scenario_to_toml
    from .sim.simulate import simulate

    try:
        sc = load_scenario(scenario)
    except FormationError as exc:
        _fail(exc)
    try:
        plan = design(sc)
    except FormationError as exc:
        _fail(f"{scenario}: {exc}")
    bar = _LazyProgress(plan.settings.t_end, f"simulating {sc.name}")
    try:
        trajectory = simulate(plan, progress=bar)
    except FormationError as exc:
        bar.close()
        _fail(exc)
    finally:
        bar.close()
    metrics = evaluate(trajectory, sc.metrics)
    with atomic_directory(output) as tmp:
        (tmp / "scenario.resolved.toml").write_text(scenario_to_toml(sc))
        write_json(tmp / "plan.json", plan.to_dict())
        trajectory.to_netcdf(tmp / "trajectory.nc")
        write_json(tmp / "metrics.json", metrics.to_dict())
        if figures:
            from .plotting import plot_run

            plot_run(trajectory.dataset, tmp / "figures")
    out.print(_metrics_table(metrics))
    s = metrics.summary
    out.print(f"max final output error {s['output_error_final_max']:.3e}; coupling settled: {s['coupling_settled']}; "
              f"floats sent per agent per step: {s['floats_sent_per_agent_step']}")
    out.print(f"wrote {output}/")
    if trajectory.status.status.value != "finished":
        err.print(f"[bold red]run {trajectory.status.status.value}:[/] {trajectory.status.message}")
        raise typer.Exit(1)


def main() -> None:  # pragma: no cover
    app()


def _load_benchmarks():
    """Import ``benchmarks/bench_engine.py`` of the source checkout this package was installed from."""
    import importlib

    root = Path(__file__).resolve().parents[2] / "benchmarks"
    if not (root / "bench_engine.py").is_file():
        raise FormationError(
            f"formationkit bench needs the source checkout's benchmarks/ directory (looked in {root}); "
            "run it from an editable install (make install)"
        )
    if str(root) not in sys.path:
        sys.path.insert(0, str(root))
    return importlib.import_module("bench_engine")


@app.command()
def bench(
    json_output: Annotated[bool, typer.Option("--json", help="print JSON")] = False,
    sizes: Annotated[str, typer.Option(help="comma-separated fleet sizes")] = "10,100,1000,10000",
    min_seconds: Annotated[float, typer.Option(help="minimum timing per measurement [s]")] = 0.5,
) -> None:
    """Agent-steps per second of protocol (4.34) (RK4) against a naive per-agent loop, same run."""
    try:
        ns = [int(s) for s in sizes.split(",") if s.strip()]
        if not ns or min(ns) < 1:
            raise ValueError
    except ValueError:
        _fail(FormationError(f"--sizes = {sizes!r}: expected comma-separated positive integers, e.g. 10,100"))
    try:
        module = _load_benchmarks()
    except FormationError as exc:
        _fail(exc)
    table = Table(title="protocol (4.34), RK4, 2-D double integrators, mean in-degree ~4")
    for col in ("N", "agent-steps/s", "naive agent-steps/s", "ratio"):
        table.add_column(col, justify="right")
    rows = module.run_bench(ns, min_seconds=min_seconds,
                            progress=None if json_output else (lambda r: err.print(f"N = {r['n']}: done")))
    if json_output:
        sys.stdout.write(json.dumps(rows, indent=2) + "\n")
        return
    for r in rows:
        table.add_row(str(r["n"]), f"{r['agent_steps_per_s']:.3g}", f"{r['naive_agent_steps_per_s']:.3g}",
                      f"{r['ratio']:.1f}")
    out.print(table)

from .shape_cli import shape_app  # noqa: E402

app.add_typer(shape_app, name="shape")
from . import cli_network  # noqa: E402,F401  (registers compare-protocols and delay-margin)


@app.command()
def animate(
    run_dir: Annotated[Path, typer.Argument(help="a run directory written by 'formationkit run'")],
    frames: Annotated[int, typer.Option(help="number of frames")] = 150,
    fps: Annotated[int, typer.Option(help="frames per second")] = 15,
) -> None:
    """Animate a saved run: the fleet, the leader, the desired formation and trails (GIF; MP4 with ffmpeg)."""
    from .animate import animate_run

    if frames < 2 or fps < 1:
        _fail(FormationError(f"--frames = {frames}, --fps = {fps}: expected frames >= 2 and fps >= 1"))
    with Progress(TextColumn("{task.description}"), BarColumn(), TextColumn("{task.completed}/{task.total}"),
                  console=err, transient=True) as bar:
        task = bar.add_task("rendering", total=None)
        try:
            paths = animate_run(run_dir, frames=frames, fps=fps,
                                progress=lambda i, n: bar.update(task, completed=i, total=n))
        except FormationError as exc:
            _fail(exc)
    for p in paths:
        out.print(f"wrote {p}")
