"""Batched engine against the naive per-agent loop of formationkit.studies.naive_observer."""

from __future__ import annotations

import numpy as np

from formationkit.scenarios.load import parse_scenario
from formationkit.sim.engine import integrate
from formationkit.sim.simulate import build_runtime
from formationkit.studies.bench import bench_scenario
from formationkit.studies.naive_observer import simulate_naive
from formationkit.synthesis.plan import design
from formationkit.synthesis.specs import SimulationSettings


def test_batched_engine_matches_naive_per_agent_loop():
    plan = design(parse_scenario(bench_scenario(12, seed=5), source="bench"))
    loop, X0 = build_runtime(plan, np.random.default_rng(1))
    steps, dt = 30, 0.01
    rec = integrate(loop, X0, SimulationSettings(t_end=steps * dt, dt=dt, save_every=steps * dt))
    batched = rec.states[-1]
    naive = simulate_naive(loop, X0, dt, steps)
    assert np.max(np.abs(batched - X0)) > 1e-3, "the states must actually move"
    assert np.max(np.abs(batched - naive)) < 1e-11
