"""``formationkit bench``: agent-steps per second of the batched engine against the naive loop.

Protocol (4.34) with RK4 on 2-D double integrators, a random directed graph
with a spanning tree (mean in-degree about 4), a rotating polygon formation,
recording every 10 steps: the engine exactly as users run it.  Both
implementations are timed in the same process, so the ratio is meaningful
on any machine.
"""

from __future__ import annotations

import time

import numpy as np

from ..graphs import Topology
from ..scenarios.load import parse_scenario
from ..sim.engine import integrate
from ..sim.simulate import build_runtime
from ..synthesis.plan import design
from ..synthesis.specs import SimulationSettings
from .naive_observer import simulate_naive


def bench_scenario(n_followers: int, *, seed: int = 0, mean_in_degree: float = 4.0) -> dict:
    """A scenario dictionary for the benchmark fleet of ``n_followers`` double integrators."""
    topo = Topology.random_spanning(n_followers, mean_in_degree, np.random.default_rng(seed))
    edges = [[int(j), int(i)] for j, i in zip(topo.sources, topo.targets)]
    return {
        "name": f"bench-{n_followers}",
        "seed": seed,
        "agents": {"A": [[0, 0, 1, 0], [0, 0, 0, 1], [0, 0, 0, 0], [0, 0, 0, 0]],
                   "B": [[0, 0], [0, 0], [1, 0], [0, 1]], "C": [[1, 0, 0, 0], [0, 1, 0, 0]]},
        "graph": {"followers": n_followers, "edges": edges},
        "leader": {"x0": [0.0, 0.0, 0.0, 0.0]},
        "formation": {"omega": 0.1, "phases": [{"groups": "polygon", "scale": 10.0}]},
        "protocol": {"kind": "observer", "c0": 1.0},
        # start near the formation (a poor start makes the adaptive gains stiff, see the engine's status)
        "initial": {"x": [f"10*cos(2*pi*(i-1)/{n_followers}) + 0.2*eta - 0.1",
                          f"10*sin(2*pi*(i-1)/{n_followers}) + 0.1 - 0.2*eta", "0", "0"]},
        "simulation": {"t_end": 1.0, "dt": 0.01, "save_every": 0.1},
    }


def _time(fn, min_seconds: float) -> tuple[float, int]:
    """Run ``fn`` repeatedly until ``min_seconds`` have passed; return (seconds per call, calls)."""
    calls, start = 0, time.perf_counter()
    while True:
        fn()
        calls += 1
        elapsed = time.perf_counter() - start
        if elapsed >= min_seconds:
            return elapsed / calls, calls


def run_bench(sizes=(10, 100, 1000, 10000), *, min_seconds: float = 0.5, progress=None) -> list[dict]:
    """Measure the engine and the naive loop for each fleet size; see the module docstring."""
    rows = []
    for n in sizes:
        plan = design(parse_scenario(bench_scenario(n), source=f"bench-{n}"))
        loop, X0 = build_runtime(plan, np.random.default_rng(0))
        steps = int(np.clip(2e5 / n, 20, 2000)) // 10 * 10
        settings = SimulationSettings(t_end=steps * 0.01, dt=0.01, save_every=0.1)
        status = integrate(loop, X0, settings).status
        if status.status.value != "finished":
            raise RuntimeError(f"benchmark run for N = {n} did not finish: {status.message}")
        t_engine, _ = _time(lambda: integrate(loop, X0, settings), min_seconds)
        naive_steps = max(1, int(2e3 / n))
        t_naive, _ = _time(lambda: simulate_naive(loop, X0, 0.01, naive_steps), min_seconds)
        engine_rate = n * steps / t_engine
        naive_rate = n * naive_steps / t_naive
        rows.append({"n": n, "agent_steps_per_s": engine_rate, "naive_agent_steps_per_s": naive_rate,
                     "ratio": engine_rate / naive_rate})
        if progress is not None:
            progress(rows[-1])
    return rows
