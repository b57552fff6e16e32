"""Batched engine against the naive per-agent loop of benchmarks/naive_observer.py."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from formationkit.synthesis.plan import design
from formationkit.scenarios.load import parse_scenario
from formationkit.sim.engine import SimulationSettings, integrate

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from bench_engine import bench_scenario  # noqa: E402
from naive_observer import simulate_naive  # noqa: E402


def test_batched_engine_matches_naive_per_agent_loop():
    plan = design(parse_scenario(bench_scenario(12, seed=5), source="bench"))
    X0 = plan.initial_state(np.random.default_rng(1))
    steps, dt = 30, 0.01
    rec = integrate(plan.loop, X0, SimulationSettings(t_end=steps * dt, dt=dt, save_every=steps * dt))
    batched = rec.states[-1]
    naive = simulate_naive(plan.loop, X0, dt, steps)
    assert np.max(np.abs(batched - X0)) > 1e-3, "the states must actually move"
    assert np.max(np.abs(batched - naive)) < 1e-11
