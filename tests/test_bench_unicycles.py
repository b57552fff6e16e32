"""``formationkit bench``'s unicycle entry (issue 9): kinematic unicycles deploying onto the task-1 curve."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from formationkit.cli import app
from formationkit.errors import SimulationError
from formationkit.plants.unicycle import InnerLoop
from formationkit.scenarios.load import load_scenario, parse_scenario
from formationkit.sim.engine import integrate
from formationkit.sim.simulate import build_runtime
from formationkit.studies.bench import (
    OBSERVER_CASE,
    UNICYCLE_CASE,
    UNICYCLE_DT,
    bench_unicycle_scenario,
    run_bench,
)
from formationkit.studies.naive_unicycles import simulate_naive_unicycles
from formationkit.synthesis.plan import design
from formationkit.synthesis.specs import SimulationSettings


def _runtime(n: int, seed: int = 0):
    plan = design(parse_scenario(bench_unicycle_scenario(n, seed), source="bench-unicycles"))
    runtime, X0 = build_runtime(plan, np.random.default_rng(1))
    return plan, runtime, X0


def test_batched_mission_runtime_matches_naive_per_robot_loop():
    _, runtime, X0 = _runtime(10, seed=5)
    steps, dt = 30, UNICYCLE_DT
    rec = integrate(runtime, X0, SimulationSettings(t_end=steps * dt, dt=dt, save_every=10 * dt))
    assert rec.status.status.value == "finished"
    batched = rec.states[-1]
    naive = simulate_naive_unicycles(runtime, X0, dt, steps)
    _, R0, z0 = runtime.mission.views(X0)
    _, R, z = runtime.mission.views(batched)
    assert np.min(np.hypot(*(R[:2] - R0[:2]))) > 1e-2, "every robot must actually move"
    assert np.max(np.abs(z - z0)) > 1e-2 and np.max(np.abs(R[3:5] - R0[3:5])) > 1e-2
    assert np.max(np.abs(batched - naive)) < 1e-10


def test_the_scenario_is_task_1_of_kinematic_robots_a_few_metres_from_the_curve():
    plan, runtime, X0 = _runtime(40)
    assert plan.settings.dt == UNICYCLE_DT and plan.settings.save_stride == 10
    robots = plan.team[1].plant
    assert robots.loop is InnerLoop.KINEMATIC and not robots.disturbed
    assert plan.law.switch_time > 100 * plan.settings.t_end
    np.testing.assert_allclose(plan.design.efd.center, [10.0, 20.0])
    _, R0, _ = runtime.mission.views(X0)
    curve = plan.design.efd.points(np.linspace(0, 2 * np.pi, 4096, endpoint=False))
    dist = np.sqrt(((R0[:2].T[:, None, :] - curve[None]) ** 2).sum(axis=2)).min(axis=1)
    assert np.all(dist < 3.0 + 1e-9) and np.all(dist > 0.2)
    assert np.any(plan.law.H.value(R0[0], R0[1]) > 0) and np.any(plan.law.H.value(R0[0], R0[1]) < 0)  # both sides
    # the leader hovers at (10, 20, 5) and the robots approach the curve
    rec = integrate(runtime, X0, SimulationSettings(t_end=2.0, dt=UNICYCLE_DT, save_every=10 * UNICYCLE_DT))
    L, R, _ = runtime.mission.views(rec.states[-1])
    np.testing.assert_allclose(L[[0, 1, 2], 0], [10.0, 20.0, 5.0], atol=1e-9)
    H0, H1 = np.abs(plan.law.H.value(R0[0], R0[1])), np.abs(plan.law.H.value(R[0], R[1]))
    assert np.median(H1 / H0) < 0.8


def test_the_naive_loop_refuses_what_it_does_not_implement():
    plan = design(load_scenario("ch2-uav-ugv"))  # robust torque loop
    runtime, X0 = build_runtime(plan)
    with pytest.raises(SimulationError, match="kinematic"):
        simulate_naive_unicycles(runtime, X0, 0.02, 1)
    _, runtime, X0 = _runtime(2)
    with pytest.raises(SimulationError, match="task 1 only"):
        simulate_naive_unicycles(runtime, X0, 100.0, 20)


def test_run_bench_gives_a_unicycle_row():
    (row,) = run_bench([], unicycle_sizes=[3], min_seconds=0.01)
    assert row["case"] == UNICYCLE_CASE and row["n"] == 3
    assert row["agent_steps_per_s"] > 0 and row["naive_agent_steps_per_s"] > 0
    assert row["ratio"] == pytest.approx(row["agent_steps_per_s"] / row["naive_agent_steps_per_s"])


def test_bench_cli_entries_and_sizes():
    runner = CliRunner()
    res = runner.invoke(app, ["bench", "--sizes", "2", "--unicycle-sizes", "3", "--min-seconds", "0.01", "--json"])
    assert res.exit_code == 0, res.output
    rows = json.loads(res.stdout)
    assert [(r["case"], r["n"]) for r in rows] == [(OBSERVER_CASE, 2), (UNICYCLE_CASE, 3)]
    # naming one entry's sizes measures that entry only (``bench --sizes 4 --json`` keeps its single row)
    res = runner.invoke(app, ["bench", "--sizes", "2", "--min-seconds", "0.01", "--json"])
    assert res.exit_code == 0, res.output
    assert [r["case"] for r in json.loads(res.stdout)] == [OBSERVER_CASE]
    res = runner.invoke(app, ["bench", "--unicycle-sizes", "2", "--min-seconds", "0.01"])
    assert res.exit_code == 0, res.output
    assert "kinematic unicycles" in res.stdout and "(4.34)" not in res.stdout
    for bad in (["--sizes", "", "--unicycle-sizes", ""], ["--unicycle-sizes", "0"], ["--unicycle-sizes", "x"]):
        res = runner.invoke(app, ["bench", *bad])
        assert res.exit_code == 2, (bad, res.output)
