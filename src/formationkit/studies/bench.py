"""``formationkit bench``: agent-steps per second of the batched engine against the naive loop.

Two entries (the ``case`` of each row), both timed against their naive
reference in the same process, so every ratio is meaningful on any machine:

* ``observer-4.34``: protocol (4.34) with RK4 on 2-D double integrators, a
  random directed graph with a spanning tree (mean in-degree about 4), a
  rotating polygon formation, recording every 10 steps
  (:func:`bench_scenario`, naive loop :mod:`.naive_observer`);
* ``unicycles-deployment``: chapter 2's task 1 with RK4, a fleet of kinematic
  unicycles deploying onto the thesis's curve around a hovering quadrotor,
  ``dt = 0.02`` s, recording every 10 steps (:func:`bench_unicycle_scenario`,
  naive loop :mod:`.naive_unicycles`).

Either way the engine runs exactly as users run it (``design``, the runtime,
``integrate``).
"""

from __future__ import annotations

import time

import numpy as np

from ..graphs import Topology
from ..scenarios.load import parse_scenario
from ..shapes.efd import EFD
from ..sim.engine import integrate
from ..sim.mission import MissionRuntime
from ..sim.simulate import build_runtime
from ..synthesis.plan import design
from ..synthesis.specs import SimulationSettings
from .naive_observer import simulate_naive
from .naive_unicycles import simulate_naive_unicycles

__all__ = ["OBSERVER_CASE", "UNICYCLE_CASE", "OBSERVER_SIZES", "UNICYCLE_SIZES", "bench_scenario",
           "bench_unicycle_scenario", "run_bench"]

OBSERVER_CASE = "observer-4.34"
UNICYCLE_CASE = "unicycles-deployment"
OBSERVER_SIZES = (10, 100, 1000, 10000)
UNICYCLE_SIZES = (10000,)

#: The thesis's task-1 curve (L757), centred on the leader's hover point.
UNICYCLE_SHAPE = {"center": [10.0, 20.0], "A": [7.0, 0.5], "B": [3.0, 0.0], "C": [1.0, 0.2], "D": [7.0, 1.0]}
UNICYCLE_DT = 0.02
#: ``switch_time`` of the unicycle benchmark [s]: far beyond any of its runs, which are all task 1.
UNICYCLE_SWITCH_TIME = 1000.0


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


def bench_unicycle_scenario(n_robots: int, seed: int = 0, *, distance: tuple[float, float] = (1.0, 3.0)) -> dict:
    """A scenario dictionary for the benchmark fleet of ``n_robots`` kinematic unicycles in task 1.

    Robot j starts at a random point of the thesis's task-1 curve (centre (10, 20), L757), moved
    along the curve's normal by a random distance in ``distance`` [m], inside or outside, with a
    random heading (all from ``numpy.random.default_rng(seed)``).  The robots track their velocity
    commands perfectly (``loop = "kinematic"``, no disturbance); the leader, a quadrotor, hovers at
    (10, 20, 5): its path (Table 2.1's first leg) only starts at ``switch_time``, far beyond the
    benchmark, so the whole run is the deployment (2.22)-(2.24).  ``dt = 0.02`` s, recording every
    10 steps.
    """
    rng = np.random.default_rng(seed)
    efd = EFD(UNICYCLE_SHAPE["center"], UNICYCLE_SHAPE["A"], UNICYCLE_SHAPE["B"], UNICYCLE_SHAPE["C"],
              UNICYCLE_SHAPE["D"])
    s = rng.uniform(0.0, 2 * np.pi, n_robots)
    point, tangent = efd.points(s), efd.derivative(s)
    outward = np.column_stack([tangent[:, 1], -tangent[:, 0]]) / np.hypot(tangent[:, 0], tangent[:, 1])[:, None]
    if not efd.is_counter_clockwise:
        outward = -outward
    offset = rng.uniform(*distance, n_robots) * rng.choice([-1.0, 1.0], n_robots)
    xy = point + offset[:, None] * outward
    heading = rng.uniform(-np.pi, np.pi, n_robots)
    return {
        "name": f"bench-unicycles-{n_robots}",
        "seed": seed,
        "groups": [
            {"name": "uav", "kind": "quadrotor", "nodes": [0]},
            {"name": "ugv", "kind": "unicycle", "nodes": list(range(1, n_robots + 1)),
             "initial": np.column_stack([xy, heading]).tolist(),
             "params": {"loop": "kinematic", "disturbed": False}},
        ],
        "graph": {"followers": n_robots, "edges": [[0, i] for i in range(1, n_robots + 1)]},
        "leader": {"x0": [10.0, 20.0, 5.0] + [0.0] * 9},
        "mission": {"switch_time": UNICYCLE_SWITCH_TIME, "shape": UNICYCLE_SHAPE,
                    "path": [{"x": "10 + 5*t", "y": "20", "z": "5", "psi": "0"}]},
        "simulation": {"t_end": 1.0, "dt": UNICYCLE_DT, "save_every": 10 * UNICYCLE_DT},
    }


def _row(case: str, n: int, engine_rate: float, naive_rate: float) -> dict:
    return {"case": case, "n": n, "agent_steps_per_s": engine_rate, "naive_agent_steps_per_s": naive_rate,
            "ratio": engine_rate / naive_rate}


def _observer_row(n: int, min_seconds: float) -> dict:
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
    return _row(OBSERVER_CASE, n, n * steps / t_engine, n * naive_steps / t_naive)


def _unicycle_row(n: int, min_seconds: float) -> dict:
    plan = design(parse_scenario(bench_unicycle_scenario(n), source=f"bench-unicycles-{n}"))
    runtime = MissionRuntime(plan)
    X0 = runtime.initial_state(np.random.default_rng(0))
    dt = UNICYCLE_DT
    steps = int(np.clip(5e5 / n, 20, 200)) // 10 * 10
    settings = SimulationSettings(t_end=steps * dt, dt=dt, save_every=10 * dt)
    status = integrate(runtime, X0, settings).status
    if status.status.value != "finished":
        raise RuntimeError(f"unicycle benchmark run for N = {n} did not finish: {status.message}")
    t_engine, _ = _time(lambda: integrate(runtime, X0, settings), min_seconds)
    naive_steps = max(1, int(200 / n))
    t_naive, _ = _time(lambda: simulate_naive_unicycles(runtime, X0, dt, naive_steps), min_seconds)
    return _row(UNICYCLE_CASE, n, n * steps / t_engine, n * naive_steps / t_naive)


def run_bench(sizes=OBSERVER_SIZES, *, unicycle_sizes=UNICYCLE_SIZES, min_seconds: float = 0.5,
              progress=None) -> list[dict]:
    """Measure the engine and the naive loop for each fleet size; see the module docstring.

    Parameters
    ----------
    sizes : iterable of int
        Fleet sizes of the ``observer-4.34`` entry (empty: skip it).
    unicycle_sizes : iterable of int
        Fleet sizes of the ``unicycles-deployment`` entry (empty: skip it).
    min_seconds : float
        Minimum timing of each measurement [s] (repeated calls until then).
    progress : callable, optional
        Called with each row when it is done.

    Returns
    -------
    list of dict
        One row per case and size: ``case``, ``n``, ``agent_steps_per_s`` (engine),
        ``naive_agent_steps_per_s`` and their ``ratio``; the observer rows first.
    """
    rows = []
    for ns, measure in ((sizes, _observer_row), (unicycle_sizes, _unicycle_row)):
        for n in ns:
            rows.append(measure(int(n), min_seconds))
            if progress is not None:
                progress(rows[-1])
    return rows
