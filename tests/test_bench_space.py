"""``formationkit bench``'s chapter-3 entry (issue 10): holonomic robots deploying in space, springs to neighbours."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from formationkit.cli import app
from formationkit.enums import Integrator
from formationkit.errors import SimulationError
from formationkit.scenarios.load import load_scenario, parse_scenario
from formationkit.shapes.geometry import distance_to_closed_curve
from formationkit.sim.engine import integrate
from formationkit.sim.simulate import build_runtime
from formationkit.studies.bench import (
    OBSERVER_CASE,
    SPACE_CASE,
    SPACE_DT,
    SPACE_GAINS,
    SPACE_SECURE_DISTANCE,
    SPACE_SHAPE,
    UNICYCLE_CASE,
    bench_space_scenario,
    run_bench,
)
from formationkit.studies.naive_space import nearest_naive, simulate_naive_space
from formationkit.synthesis.plan import design
from formationkit.synthesis.specs import SimulationSettings


def _runtime(n: int, seed: int = 0, integrator: str = "euler"):
    plan = design(parse_scenario(bench_space_scenario(n, seed, integrator=integrator), source="bench-space"))
    runtime, X0 = build_runtime(plan, np.random.default_rng(1))
    return plan, runtime, X0


def _coordination(runtime, X):
    runtime.begin_step(0.0, X)
    return runtime.mission.rates(0.0, X)[1][2]


@pytest.mark.parametrize("integrator", ["euler", "rk4"])
def test_batched_space_runtime_matches_naive_per_robot_loop(integrator):
    plan, runtime, X0 = _runtime(12, seed=3, integrator=integrator)
    assert plan.settings.integrator is Integrator(integrator)
    steps, dt = 20, SPACE_DT
    rec = integrate(
        runtime,
        X0,
        SimulationSettings(t_end=steps * dt, dt=dt, save_every=10 * dt, integrator=plan.settings.integrator),
    )
    assert rec.status.status.value == "finished"
    batched = rec.states[-1]
    naive = simulate_naive_space(runtime, X0, dt, steps)
    moved = np.linalg.norm((batched - X0).reshape(3, 12), axis=0)
    assert np.min(moved) > 1e-2, "every robot must actually move"
    # the springs act, on most robots, at the start and at the end (the coordination term is exercised)
    assert np.mean(np.linalg.norm(_coordination(runtime, X0), axis=0) > 0) > 0.5
    assert np.mean(np.linalg.norm(_coordination(runtime, batched), axis=0) > 0) > 0.5
    assert np.max(np.abs(batched - naive)) < 1e-10  # in fact bit for bit, same operations in the same order


def test_brute_force_neighbours_match_the_kd_tree():
    rng = np.random.default_rng(4)
    P = rng.normal(0.0, 10.0, (3, 300))
    plan, _, _ = _runtime(12)
    tree = plan.law.nearest(P)
    assert tree.shape == (300, 2)
    for i in range(300):
        assert nearest_naive(P, i, 2) == tree[i].tolist()
    assert nearest_naive(P[:, :3], 0, 2) == sorted([1, 2], key=lambda j: np.linalg.norm(P[:, j] - P[:, 0]))


def test_the_scenario_is_example_1_grown_to_the_fleet():
    ex1 = load_scenario("ch3-ex1").mission
    for k in "ABCDEF":
        assert getattr(ex1.shape, k) == SPACE_SHAPE[k]
    for k, v in SPACE_GAINS.items():
        assert getattr(ex1, k) == v
    plan, runtime, X0 = _runtime(60)
    law = plan.law
    assert law.secure_distance == SPACE_SECURE_DISTANCE and law.neighbours == 2 and not law.frame.moving
    assert plan.settings.dt == SPACE_DT and plan.settings.save_stride == 10
    assert plan.settings.integrator is Integrator.EULER
    # as much curve per robot, in units of D_s, as Example 1's three robots have (91.2 m for 3 x 25 m)
    curve = plan.design.curve.points(np.linspace(0, 2 * np.pi, 8192, endpoint=False))
    length = np.linalg.norm(np.diff(np.vstack([curve, curve[:1]]), axis=0), axis=1).sum()
    assert length / (60 * SPACE_SECURE_DISTANCE) == pytest.approx(91.18 / 75.0, rel=1e-3)
    # starts a few metres from the curve, and crowded enough along it that most springs act
    P0 = runtime.mission.views(X0)[1]
    dist = distance_to_closed_curve(P0.T, curve)
    assert np.all(dist < 8.0) and np.median(dist) > 1.0
    assert 0.5 < np.mean(np.linalg.norm(_coordination(runtime, X0), axis=0) > 0) < 1.0
    # 3 s of the deployment: the springs spread the robots to about D_s apart, the flow brings them nearer the curve
    rec = integrate(
        runtime,
        X0,
        SimulationSettings(t_end=3.0, dt=SPACE_DT, save_every=10 * SPACE_DT, integrator=plan.settings.integrator),
    )
    assert rec.status.status.value == "finished"
    P = runtime.mission.views(rec.states[-1])[1]
    assert np.median(distance_to_closed_curve(P.T, curve)) < 0.5 * np.median(dist)
    assert np.mean(np.linalg.norm(_coordination(runtime, rec.states[-1]), axis=0) > 0) > 0.5
    nearest = np.linalg.norm(P - P[:, plan.law.nearest(P)[:, 0]], axis=0)
    assert np.median(nearest) == pytest.approx(SPACE_SECURE_DISTANCE, rel=0.1)
    with pytest.raises(ValueError, match="at least 2"):
        bench_space_scenario(1)
    assert design(parse_scenario(bench_space_scenario(2), source="x")).law.neighbours == 1


def test_the_naive_loop_refuses_what_it_does_not_implement():
    for name, match in (("ch3-ex2", "holonomic"), ("ch3-moving-curve", "fixed curve")):
        runtime, X0 = build_runtime(design(load_scenario(name)))
        with pytest.raises(SimulationError, match=match):
            simulate_naive_space(runtime, X0, 0.01, 1)
    _, runtime, X0 = _runtime(4)
    with pytest.raises(SimulationError, match="'euler' or 'rk4'"):
        simulate_naive_space(runtime, X0, 0.01, 1, integrator="adaptive")


def test_run_bench_gives_a_space_row():
    (row,) = run_bench([], unicycle_sizes=[], space_sizes=[5], min_seconds=0.01)
    assert row["case"] == SPACE_CASE and row["n"] == 5
    assert row["agent_steps_per_s"] > 0 and row["naive_agent_steps_per_s"] > 0
    assert row["ratio"] == pytest.approx(row["agent_steps_per_s"] / row["naive_agent_steps_per_s"])
    assert row["design_s"] > 0 and 0 < row["neighbour_share"] < 1


def test_bench_cli_space_sizes():
    runner = CliRunner()
    res = runner.invoke(
        app, ["bench", "--sizes", "2", "--unicycle-sizes", "3", "--space-sizes", "4", "--min-seconds", "0.01", "--json"]
    )
    assert res.exit_code == 0, res.output
    assert [(r["case"], r["n"]) for r in json.loads(res.stdout)] == [
        (OBSERVER_CASE, 2),
        (UNICYCLE_CASE, 3),
        (SPACE_CASE, 4),
    ]
    # naming other entries' sizes leaves this one out (``bench --sizes 4 --json`` keeps its single row)
    res = runner.invoke(app, ["bench", "--sizes", "4", "--min-seconds", "0.01", "--json"])
    assert res.exit_code == 0, res.output
    assert [(r["case"], r["n"]) for r in json.loads(res.stdout)] == [(OBSERVER_CASE, 4)]
    res = runner.invoke(app, ["bench", "--space-sizes", "3", "--min-seconds", "0.01"])
    assert res.exit_code == 0, res.output
    assert "in space" in res.stdout and "(4.34)" not in res.stdout and "unicycles" not in res.stdout
    assert "neighbour" in res.stdout
    for bad in (
        ["--sizes", "", "--unicycle-sizes", "", "--space-sizes", ""],
        ["--space-sizes", "1"],
        ["--space-sizes", "x"],
    ):
        res = runner.invoke(app, ["bench", *bad])
        assert res.exit_code == 2, (bad, res.output)
