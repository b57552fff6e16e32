"""``formationkit bench``: agent-steps per second of the batched engine against the naive loop.

Three entries (the ``case`` of each row), each timed against its naive
reference in the same process, so every ratio is meaningful on any machine:

* ``observer-4.34``: protocol (4.34) with RK4 on 2-D double integrators, a
  random directed graph with a spanning tree (mean in-degree about 4), a
  rotating polygon formation, recording every 10 steps
  (:func:`bench_scenario`, naive loop :mod:`.naive_observer`);
* ``unicycles-deployment``: chapter 2's task 1 with RK4, a fleet of kinematic
  unicycles deploying onto the thesis's curve around a hovering quadrotor,
  ``dt = 0.02`` s, recording every 10 steps (:func:`bench_unicycle_scenario`,
  naive loop :mod:`.naive_unicycles`);
* ``space-deployment``: chapter 3's deployment (3.5)-(3.13) with explicit Euler, a fleet of
  holonomic robots flowing onto Example 1's planar curve in space, scaled to the fleet, with the
  coordination springs (3.13) to each robot's 2 nearest neighbours, found through a KD-tree every
  step (O(N log N), not an N^2 loop), ``dt = 0.01`` s, recording every 10 steps
  (:func:`bench_space_scenario`, naive loop :mod:`.naive_space`, whose neighbours come from a
  brute-force O(N) scan per robot).  Its rows also give ``design_s``, the seconds ``design`` took
  (its start check integrates every robot's flow), and ``neighbour_share``, the fraction of the
  engine's run spent finding the neighbours.

In each the engine runs exactly as users run it (``design``, the runtime,
``integrate``).  The ``observer-4.34`` rows run on the compiled kernel (``simulation.engine =
"compiled"``) and also give ``numpy_agent_steps_per_s``, the NumPy reference engine on the same runs
(``engine = "auto"`` takes the faster of the two: the kernel up to
:data:`~formationkit.sim.compiled.AUTO_MAX_NODES` nodes).

The ``quadrotor-fleet`` entry (``kind = "quadrotor-fleet"``, :func:`bench_quadrotor_scenario`) gives
``vehicle_steps_per_s`` of Example-2's nonlinear quadrotors with their cascade on the compiled engine and
``numpy_vehicle_steps_per_s``, the NumPy reference engine on the same fleet (``ratio_to_numpy``).

One more entry, ``kind = "ensemble"`` (:func:`bench_ensemble`): ``runs`` copies of the 10-agent
observer scenario, each with its own seed (initial states), integrated as one batch by the compiled
engine, against the same runs integrated one after the other by the NumPy reference
(``sequential_agent_steps_per_s``, timed on a sample of the runs) and by the compiled engine
(``sequential_compiled_agent_steps_per_s``); ``end_to_end_speedup`` compares
:func:`~formationkit.sim.ensemble.simulate_ensemble` with one :func:`~formationkit.simulate` per run
(NumPy engine), trajectories (xarray Datasets) included.

What users run (issue 21), three more entries measured only when asked for:

* ``kind = "example"`` (:func:`bench_example`, ``formationkit bench --examples``): each of the thesis's
  examples (:data:`EXAMPLES`) as a user runs it, ``formationkit run NAME -o DIR`` end to end in a
  subprocess (numba's cache warm), and ``simulate`` of its plan in this process, each against the same
  with ``--set 'simulation.engine="numpy"'``;
* ``kind = "cold-start"`` (:func:`bench_cold_start`, ``--cold``, minutes): the first ``simulate`` of
  ``ch4-ex1`` in a fresh process whose ``NUMBA_CACHE_DIR`` is an empty temporary directory, against the
  same process once that cache is written;
* the ``contended`` mode (``--contended``): everything measured with one CPU-bound busy process beside
  the bench (:func:`busy_process`), and each compiled row's compiled engine also timed in fresh processes
  on numba's default threads and on one thread (``NUMBA_NUM_THREADS=1``): ``thread_ratio``, default over
  one, which issue 21 asks to be at least :data:`THREAD_RATIO_TARGET`.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from ..enums import Engine
from ..graphs import Topology
from ..scenarios.load import parse_scenario
from ..shapes.efd import EFD, EFD3D
from ..sim.compiled import CompiledBatch
from ..sim.engine import integrate
from ..sim.ensemble import simulate_ensemble
from ..sim.simulate import build_runtime, simulate
from ..synthesis.plan import design
from ..synthesis.specs import SimulationSettings, scenario_key
from .naive_observer import simulate_naive
from .naive_space import simulate_naive_space
from .naive_unicycles import simulate_naive_unicycles

__all__ = [
    "BUSY_CODE",
    "COLD_CASE",
    "COLD_SCENARIO",
    "COMPILED_RATES",
    "ENSEMBLE_CASE",
    "ENSEMBLE_RUNS",
    "EXAMPLES",
    "EXAMPLE_CASE",
    "NUMPY_OVERRIDE",
    "OBSERVER_CASE",
    "OBSERVER_SIZES",
    "QUADROTOR_CASE",
    "QUADROTOR_SIZES",
    "SPACE_CASE",
    "SPACE_SIZES",
    "THREAD_RATIO_TARGET",
    "UNICYCLE_CASE",
    "UNICYCLE_SIZES",
    "bench_cold_start",
    "bench_ensemble",
    "bench_example",
    "bench_quadrotor_scenario",
    "bench_scenario",
    "bench_space_scenario",
    "bench_unicycle_scenario",
    "busy_process",
    "run_bench",
    "seed_variants",
    "start_busy_process",
    "stop_busy_process",
]

OBSERVER_CASE = "observer-4.34"
UNICYCLE_CASE = "unicycles-deployment"
OBSERVER_SIZES = (10, 100, 1000, 10000)
SPACE_CASE = "space-deployment"
UNICYCLE_SIZES = (10000,)
SPACE_SIZES = (10000,)

#: The thesis's task-1 curve (L757), centred on the leader's hover point.
UNICYCLE_SHAPE = {"center": [10.0, 20.0], "A": [7.0, 0.5], "B": [3.0, 0.0], "C": [1.0, 0.2], "D": [7.0, 1.0]}
UNICYCLE_DT = 0.02
#: ``switch_time`` of the unicycle benchmark [s]: far beyond any of its runs, which are all task 1.
UNICYCLE_SWITCH_TIME = 1000.0

#: Chapter 3's Example-1 curve (``ch3-ex1``: the 3-D EFD vectors of L1105-1107, centred at the origin).
SPACE_SHAPE = {
    "center": [0.0, 0.0, 0.0],
    "A": [16.21, -0.89],
    "B": [4.22, 0.54],
    "C": [-2.39, -2.85],
    "D": [8.56, -1.74],
    "E": [1.38, 1.65],
    "F": [-4.94, 1.0],
}
#: Example 1's gains (``ch3-ex1``, L1111-1115), but for the secure distance.
SPACE_GAINS = {"lambda1": 1.4, "lambda2": 1.1, "spring": "one-sided", "Krr_near": 2.0, "Krr_far": 6.0, "H0": 15.0}
#: D_s of the benchmark [m]; Example 1's 25 m makes the one-sided spring push at up to K D_s^2 / 4 = 312 m/s.
SPACE_SECURE_DISTANCE = 5.0
#: Example 1's robots and secure distance [m]: the benchmark's curve is Example 1's scaled by N D_s / (3 x 25 m).
SPACE_EXAMPLE_ROBOTS, SPACE_EXAMPLE_SECURE_DISTANCE = 3, 25.0
SPACE_DT = 0.01
QUADROTOR_CASE = "quadrotor-fleet"
QUADROTOR_SIZES = (6, 6000)
QUADROTOR_DT = 0.005
#: Runs of the ``ensemble`` entry (copies of the 10-agent observer scenario, one seed each).
ENSEMBLE_RUNS = 1000
ENSEMBLE_CASE = "ensemble-observer-4.34"
#: The thesis's examples of the ``example`` entry, one built-in scenario each (chapters 2, 3 and 4).
EXAMPLES = ("ch2-uav-ugv", "ch3-ex1", "ch3-ex2", "ch4-ex1", "ch4-ex2")
EXAMPLE_CASE = "example"
#: What ``formationkit run`` is given to run an example on the NumPy reference engine.
NUMPY_OVERRIDE = 'simulation.engine="numpy"'
COLD_CASE = "cold-start"
#: The scenario of the ``cold-start`` entry: a compiled chapter-4 example.
COLD_SCENARIO = "ch4-ex1"
#: Issue 21's target for ``thread_ratio`` in the ``contended`` mode: numba's default threads at least
#: 0.8 times as fast as one thread when one busy process shares the machine.
THREAD_RATIO_TARGET = 0.8
#: ``formationkit`` as its console script runs it (``formationkit.cli:app``), for a ``python -c``.
_CLI = "import sys; from formationkit.cli import app; sys.argv[0] = 'formationkit'; sys.exit(app())"


def bench_scenario(n_followers: int, *, seed: int = 0, mean_in_degree: float = 4.0) -> dict:
    """A scenario dictionary for the benchmark fleet of ``n_followers`` double integrators."""
    topo = Topology.random_spanning(n_followers, mean_in_degree, np.random.default_rng(seed))
    edges = [[int(j), int(i)] for j, i in zip(topo.sources, topo.targets)]
    return {
        "name": f"bench-{n_followers}",
        "seed": seed,
        "agents": {
            "A": [[0, 0, 1, 0], [0, 0, 0, 1], [0, 0, 0, 0], [0, 0, 0, 0]],
            "B": [[0, 0], [0, 0], [1, 0], [0, 1]],
            "C": [[1, 0, 0, 0], [0, 1, 0, 0]],
        },
        "graph": {"followers": n_followers, "edges": edges},
        "leader": {"x0": [0.0, 0.0, 0.0, 0.0]},
        "formation": {"omega": 0.1, "phases": [{"groups": "polygon", "scale": 10.0}]},
        "protocol": {"kind": "observer", "c0": 1.0},
        # start near the formation (a poor start makes the adaptive gains stiff, see the engine's status)
        "initial": {
            "x": [
                f"10*cos(2*pi*(i-1)/{n_followers}) + 0.2*eta - 0.1",
                f"10*sin(2*pi*(i-1)/{n_followers}) + 0.1 - 0.2*eta",
                "0",
                "0",
            ]
        },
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
    efd = EFD(
        UNICYCLE_SHAPE["center"], UNICYCLE_SHAPE["A"], UNICYCLE_SHAPE["B"], UNICYCLE_SHAPE["C"], UNICYCLE_SHAPE["D"]
    )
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
            {
                "name": "ugv",
                "kind": "unicycle",
                "nodes": list(range(1, n_robots + 1)),
                "initial": np.column_stack([xy, heading]).tolist(),
                "params": {"loop": "kinematic", "disturbed": False},
            },
        ],
        "graph": {"followers": n_robots, "edges": [[0, i] for i in range(1, n_robots + 1)]},
        "leader": {"x0": [10.0, 20.0, 5.0] + [0.0] * 9},
        "mission": {
            "switch_time": UNICYCLE_SWITCH_TIME,
            "shape": UNICYCLE_SHAPE,
            "path": [{"x": "10 + 5*t", "y": "20", "z": "5", "psi": "0"}],
        },
        "simulation": {"t_end": 1.0, "dt": UNICYCLE_DT, "save_every": 10 * UNICYCLE_DT},
    }


def bench_space_scenario(n_robots: int, seed: int = 0, *, noise: float = 1.5, integrator: str = "euler") -> dict:
    """A scenario dictionary for the benchmark fleet of ``n_robots`` holonomic robots deploying in space.

    Example 1 of chapter 3 (``ch3-ex1``) grown to ``n_robots``: its EFD vectors scaled by
    ``n_robots D_s / (3 x 25 m)``, so that every robot has as much curve, in units of the secure
    distance, as Example 1's three robots have (30.4 m each for D_s = 25 m: the curve is 1.2 N D_s
    long); D_s = 5 m (:data:`SPACE_SECURE_DISTANCE`), Example 1's other gains, the springs to the 2
    nearest neighbours (1 for two robots).  Robot j starts at a random point of the curve (uniform
    in its parameter) plus Gaussian noise of ``noise`` [m] on each axis: near the curve, so no start
    is in an acnode's basin, and crowded enough along it that the one-sided springs act on about
    70 % of the robots at the start (and on most of them after 1 s).  All from
    ``numpy.random.default_rng(seed)``.  Explicit Euler (Example 1's integrator, spec A10; or
    ``integrator = "rk4"``) at ``dt = 0.01`` s, recording every 10 steps.
    """
    if n_robots < 2:
        raise ValueError(f"n_robots = {n_robots}: the coordination term needs at least 2 robots")
    rng = np.random.default_rng(seed)
    scale = (n_robots * SPACE_SECURE_DISTANCE) / (SPACE_EXAMPLE_ROBOTS * SPACE_EXAMPLE_SECURE_DISTANCE)
    shape = {"center": list(SPACE_SHAPE["center"]), **{k: [scale * a for a in SPACE_SHAPE[k]] for k in "ABCDEF"}}
    efd = EFD3D(shape["center"], *(shape[k] for k in "ABCDEF"))
    starts = efd.points(rng.uniform(0.0, 2 * np.pi, n_robots)) + rng.normal(0.0, noise, (n_robots, 3))
    return {
        "name": f"bench-space-{n_robots}",
        "seed": seed,
        "groups": [
            {"name": "robots", "kind": "holonomic", "nodes": list(range(1, n_robots + 1)), "initial": starts.tolist()}
        ],
        "graph": {"followers": n_robots, "edges": [[0, i] for i in range(1, n_robots + 1)]},
        "leader": {"x0": [0.0, 0.0, 0.0]},
        "mission": {
            "kind": "space-curve",
            **SPACE_GAINS,
            "secure_distance": SPACE_SECURE_DISTANCE,
            "neighbours": min(2, n_robots - 1),
            "shape": shape,
        },
        "simulation": {"t_end": 1.0, "dt": SPACE_DT, "save_every": 10 * SPACE_DT, "integrator": integrator},
    }


def _row(case: str, n: int, engine_rate: float, naive_rate: float) -> dict:
    return {
        "case": case,
        "n": n,
        "agent_steps_per_s": engine_rate,
        "naive_agent_steps_per_s": naive_rate,
        "ratio": engine_rate / naive_rate,
    }


def _observer_compiled(n: int):
    """The compiled part of an ``observer-4.34`` row: (runtime, X0, settings, agent-steps of one call)."""
    plan = design(parse_scenario(bench_scenario(n), source=f"bench-{n}"))
    loop, X0 = build_runtime(plan, np.random.default_rng(0))
    steps = int(np.clip(2e6 / n, 20, 2000)) // 10 * 10  # 200 steps at N = 1e4: long enough to pipeline
    settings = SimulationSettings(t_end=steps * 0.01, dt=0.01, save_every=0.1, engine=Engine.COMPILED)
    status = integrate(loop, X0, settings).status
    if status.status.value != "finished":
        raise RuntimeError(f"benchmark run for N = {n} did not finish: {status.message}")
    return loop, X0, settings, n * steps


def _observer_rate(n: int, min_seconds: float) -> float:
    """Agent-steps per second of the compiled engine on the ``observer-4.34`` fleet of ``n`` followers."""
    loop, X0, settings, work = _observer_compiled(n)
    t_engine, _ = _time(lambda: integrate(loop, X0, settings), min_seconds)
    return work / t_engine


def _observer_row(n: int, min_seconds: float) -> dict:
    loop, X0, settings, work = _observer_compiled(n)
    t_engine, _ = _time(lambda: integrate(loop, X0, settings), min_seconds)
    naive_steps = max(1, int(2e3 / n))
    t_naive, _ = _time(lambda: simulate_naive(loop, X0, 0.01, naive_steps), min_seconds)
    numpy_steps = max(10, int(np.clip(2e4 / n, 10, 200)) // 10 * 10)
    reference = SimulationSettings(t_end=numpy_steps * 0.01, dt=0.01, save_every=0.1, engine=Engine.NUMPY)
    t_numpy, _ = _time(lambda: integrate(loop, X0, reference), min_seconds)
    numpy_rate = n * numpy_steps / t_numpy
    row = _row(OBSERVER_CASE, n, work / t_engine, n * naive_steps / t_naive)
    return {**row, "numpy_agent_steps_per_s": numpy_rate, "ratio_to_numpy": row["agent_steps_per_s"] / numpy_rate}


def bench_quadrotor_scenario(n_followers: int, seed: int = 0) -> dict:
    """A scenario dictionary for the quadrotor-fleet benchmark: ``ch4-ex2-designed`` grown to ``n_followers``.

    Example-2's vehicles, cascade, target input and designed gains, protocol (4.56) with the boundary
    layer ``epsilon = 0.01``, RK4 at 5 ms; for ``n_followers != 6`` a random graph with a spanning tree
    (mean in-degree about 4) and a fixed circle of radius ``n / 2`` m around the target, the vehicles
    starting on it within 0.5 m.
    """
    from ..scenarios.load import load_scenario

    d = load_scenario("ch4-ex2-designed").model_dump(mode="json", exclude_none=True)
    d["name"] = f"bench-quadrotors-{n_followers}"
    d["seed"] = seed
    if n_followers != 6:
        topo = Topology.random_spanning(n_followers, 4.0, np.random.default_rng(seed))
        d["graph"] = {"followers": n_followers, "edges": [[int(j), int(i)] for j, i in zip(topo.sources, topo.targets)]}
        r = 0.5 * n_followers
        d["formation"] = {
            "anchor": ["cos(theta)", "sin(theta)"],
            "omega": 0.0,
            "phases": [{"groups": "polygon", "scale": r}],
        }
        d["initial"]["x"][0] = f"3 + {r}*cos(2*pi*(i-1)/{n_followers}) + 0.5 - eta"
        d["initial"]["x"][1] = f"4 + {r}*sin(2*pi*(i-1)/{n_followers}) + 0.5 - eta"
    d["protocol"].update(switching="boundary-layer", epsilon=0.01)
    d["simulation"].update(t_end=1.0, dt=QUADROTOR_DT, save_every=10 * QUADROTOR_DT)
    return d


def _quadrotor_runtime(n: int):
    plan = design(parse_scenario(bench_quadrotor_scenario(n), source=f"bench-quadrotors-{n}"))
    return build_runtime(plan, np.random.default_rng(0))


def _quadrotor_rate(n: int, min_seconds: float, engine: Engine = Engine.COMPILED, runtime=None) -> float:
    """Vehicle-steps per second of the ``quadrotor-fleet`` of ``n`` on ``engine`` (the compiled one by default)."""
    loop, X0 = _quadrotor_runtime(n) if runtime is None else runtime
    budget = 1e6 if engine == Engine.COMPILED else 2e4
    steps = int(np.clip(budget / n, 20, 2000)) // 10 * 10
    settings = SimulationSettings(
        t_end=steps * QUADROTOR_DT, dt=QUADROTOR_DT, save_every=10 * QUADROTOR_DT, engine=engine
    )
    status = integrate(loop, X0, settings).status
    if status.status.value != "finished":
        raise RuntimeError(f"quadrotor benchmark run for N = {n} did not finish: {status.message}")
    t_engine, _ = _time(lambda: integrate(loop, X0, settings), min_seconds)
    return n * steps / t_engine


def _quadrotor_row(n: int, min_seconds: float) -> dict:
    """Vehicle-steps per second of a quadrotor fleet: the compiled engine against the NumPy reference, same runs."""
    runtime = _quadrotor_runtime(n)
    compiled = _quadrotor_rate(n, min_seconds, Engine.COMPILED, runtime)
    numpy_rate = _quadrotor_rate(n, min_seconds, Engine.NUMPY, runtime)
    return {
        "kind": "quadrotor-fleet",
        "case": QUADROTOR_CASE,
        "n": n,
        "vehicle_steps_per_s": compiled,
        "engine": "compiled",
        "numpy_vehicle_steps_per_s": numpy_rate,
        "ratio_to_numpy": compiled / numpy_rate,
    }


def seed_variants(plan, seeds):
    """Copies of ``plan`` that differ only in the scenario's top-level seed (the initial-state draws).

    A plan's gains do not depend on the seed, so the design is reused; each copy has its own content key.
    """
    out = []
    for seed in seeds:
        scenario = plan.scenario.model_copy(update={"seed": int(seed)})
        out.append(dataclasses.replace(plan, scenario=scenario, key=scenario_key(scenario)))
    return out


def _ensemble_members(runs: int, n: int):
    """The ensemble entry's plan, its ``runs`` seed variants and their runtimes."""
    plan = design(parse_scenario(bench_scenario(n), source=f"bench-{n}"))
    plans = seed_variants(plan, range(runs))
    return plan, plans, [build_runtime(p) for p in plans]


def _ensemble_batch_rate(plan, members, n: int) -> float:
    """Agent-steps per second of ``members`` integrated as one compiled batch (timed once, the kernel loaded)."""
    CompiledBatch(members[:2], plan.settings).run()  # load the kernel
    start = time.perf_counter()
    recordings = CompiledBatch(members, plan.settings).run()
    t_batch = time.perf_counter() - start
    bad = [r.status.message for r in recordings if r.status.status.value != "finished"]
    if bad:
        raise RuntimeError(f"ensemble benchmark: {len(bad)} runs did not finish: {bad[0]}")
    return len(members) * n * plan.settings.n_steps / t_batch


def _ensemble_rate(runs: int, min_seconds: float, n: int = 10) -> float:
    """The ensemble entry's batched agent-steps per second alone (``min_seconds`` unused: the batch is timed once)."""
    plan, _, members = _ensemble_members(runs, n)
    return _ensemble_batch_rate(plan, members, n)


def bench_ensemble(runs: int = ENSEMBLE_RUNS, n: int = 10, *, min_seconds: float = 0.5, sample: int = 20) -> dict:
    """The ``ensemble`` entry: ``runs`` seeds of the ``n``-agent observer scenario, batched and one by one.

    Each run is 100 RK4 steps (``t_end = 1 s``, ``dt = 0.01 s``, recording every 0.1 s).  The batch is
    timed once (runtimes built beforehand, as for the other entries); the sequential baselines on
    ``sample`` of the runs (the NumPy reference) and ``5 * sample`` (the compiled engine alone).
    """
    plan, plans, members = _ensemble_members(runs, n)
    steps = plan.settings.n_steps
    rate = _ensemble_batch_rate(plan, members, n)
    numpy_settings = dataclasses.replace(plan.settings, engine=Engine.NUMPY)

    def sequential(settings, count):
        for loop, X0 in members[:count]:
            integrate(loop, X0, settings)

    k = min(sample, runs)
    t_numpy, _ = _time(lambda: sequential(numpy_settings, k), min_seconds)
    kc = min(5 * sample, runs)
    t_compiled, _ = _time(lambda: sequential(plan.settings, kc), min_seconds)
    numpy_rate = k * n * steps / t_numpy
    # end to end: trajectories included, on a tenth of the runs (each one's Dataset dominates a short run)
    m = max(1, runs // 10)
    start = time.perf_counter()
    simulate_ensemble(plans[:m])
    t_ens = (time.perf_counter() - start) / m
    numpy_plans = [dataclasses.replace(p, settings=numpy_settings) for p in plans[:k]]
    start = time.perf_counter()
    for p in numpy_plans:
        simulate(p)
    t_seq = (time.perf_counter() - start) / k
    return {
        "kind": "ensemble",
        "case": ENSEMBLE_CASE,
        "runs": runs,
        "n": n,
        "steps": steps,
        "agent_steps_per_s": rate,
        "sequential_agent_steps_per_s": numpy_rate,
        "speedup": rate / numpy_rate,
        "sequential_compiled_agent_steps_per_s": kc * n * steps / t_compiled,
        "speedup_over_compiled": rate / (kc * n * steps / t_compiled),
        "end_to_end_s_per_run": t_ens,
        "sequential_end_to_end_s_per_run": t_seq,
        "end_to_end_speedup": t_seq / t_ens,
    }


def _unicycle_row(n: int, min_seconds: float) -> dict:
    plan = design(parse_scenario(bench_unicycle_scenario(n), source=f"bench-unicycles-{n}"))
    runtime, X0 = build_runtime(plan, np.random.default_rng(0))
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


def _space_row(n: int, min_seconds: float) -> dict:
    start = time.perf_counter()
    plan = design(parse_scenario(bench_space_scenario(n), source=f"bench-space-{n}"))
    design_s = time.perf_counter() - start
    runtime, X0 = build_runtime(plan, np.random.default_rng(0))
    dt = SPACE_DT
    steps = int(np.clip(5e5 / n, 20, 200)) // 10 * 10
    settings = SimulationSettings(t_end=steps * dt, dt=dt, save_every=10 * dt, integrator=plan.settings.integrator)
    # one run with the neighbour search timed (apart from the timed runs: the wrapper's clock calls stay out of them)
    searching, begin_step = [0.0], runtime.begin_step

    def timed_begin_step(t, X):
        t0 = time.perf_counter()
        begin_step(t, X)
        searching[0] += time.perf_counter() - t0

    runtime.begin_step = timed_begin_step
    try:
        t0 = time.perf_counter()
        status = integrate(runtime, X0, settings).status
        share = searching[0] / (time.perf_counter() - t0)
    finally:
        del runtime.begin_step  # back to the class's method
    if status.status.value != "finished":
        raise RuntimeError(f"space benchmark run for N = {n} did not finish: {status.message}")
    t_engine, _ = _time(lambda: integrate(runtime, X0, settings), min_seconds)
    naive_steps = max(1, int(200 / n))
    t_naive, _ = _time(lambda: simulate_naive_space(runtime, X0, dt, naive_steps), min_seconds)
    return {
        **_row(SPACE_CASE, n, n * steps / t_engine, n * naive_steps / t_naive),
        "design_s": design_s,
        "neighbour_share": share,
    }


# ------------------------------------------------------------------------ what users run: the thesis examples
def _child_env(**extra: str) -> dict:
    """The environment of a measuring subprocess: this process's, with this ``formationkit`` first on the path."""
    import formationkit

    env = dict(os.environ)
    root = str(Path(formationkit.__file__).resolve().parents[1])
    env["PYTHONPATH"] = os.pathsep.join([root, *filter(None, [env.get("PYTHONPATH")])])
    env.update(extra)
    return env


def _check_child(proc: subprocess.CompletedProcess, what: str, ok=(0,)) -> None:
    if proc.returncode not in ok:
        tail = "\n".join((proc.stderr or "").strip().splitlines()[-15:])
        raise RuntimeError(f"{what} exited with code {proc.returncode}:\n{tail}")


def _child_json(code: str, args, what: str, env: dict) -> dict:
    """Run ``python -c code *args`` and return the JSON document its last line of output holds."""
    proc = subprocess.run(
        [sys.executable, "-c", code, *map(str, args)],
        env=env,
        stdin=subprocess.DEVNULL,
        capture_output=True,
        text=True,
    )
    _check_child(proc, what)
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _vehicles(plan) -> int:
    """The vehicles a plan integrates: the nodes its team's groups hold (a virtual leader is none)."""
    return int(sum(len(group.nodes) for group in plan.team))


def _example_plan(name: str, overrides=()):
    from ..scenarios.load import load_scenario

    return design(load_scenario(name, list(overrides)))


def _warm_up(name: str, overrides, plan) -> None:
    """One short run of the example: numba's cache loaded (or compiled), the first calls of every path made.

    The plan shortened to two saved intervals, so that a warm-up costs no more than a fraction of a
    second, however long the example (``ch4-ex2`` simulates 45 s in about a minute on NumPy).
    """
    short = 2 * plan.settings.save_every
    if short < plan.settings.t_end:
        plan = _example_plan(name, (*overrides, f"simulation.t_end={short!r}"))
    status = simulate(plan).status
    if status.status.value != "finished":
        raise RuntimeError(f"{name}: the warm-up run did not finish ({status.message})")


def _simulate_seconds(name: str, overrides, min_seconds: float) -> tuple[object, float]:
    """The plan of the example and the seconds of one ``simulate(plan)``, after one (short) warm-up run."""
    plan = _example_plan(name, overrides)
    _warm_up(name, overrides, plan)
    seconds, _ = _time(lambda: simulate(plan), min_seconds)
    return plan, seconds


def _example_rate(name: str, min_seconds: float, overrides=()) -> float:
    """Vehicle-steps per second of ``simulate`` on the built-in example ``name`` (its own engine)."""
    plan, seconds = _simulate_seconds(name, overrides, min_seconds)
    return _vehicles(plan) * plan.settings.n_steps / seconds


def _run_seconds(name: str, directory: Path, overrides=(), repeats: int = 1, **env: str) -> tuple[float, int]:
    """Wall seconds of ``formationkit run NAME -o DIR`` in a subprocess, as a user runs it (best of ``repeats``).

    Returns the seconds and the exit code (0, or 1 for a run that diverged or was degraded: it was still
    written).  Figures are written, as ``run`` does by default.
    """
    best, code = math.inf, 0
    for _ in range(repeats):
        target = Path(tempfile.mkdtemp(prefix=f"{name}-", dir=directory)) / "run"
        sets = [a for o in overrides for a in ("--set", o)]
        start = time.perf_counter()
        proc = subprocess.run(
            [sys.executable, "-c", _CLI, "run", name, "-o", str(target), *sets],
            env=_child_env(**env),
            stdin=subprocess.DEVNULL,
            capture_output=True,
            text=True,
        )
        seconds = time.perf_counter() - start
        _check_child(proc, f"formationkit run {name}", ok=(0, 1))
        best, code = min(best, seconds), proc.returncode
        shutil.rmtree(target.parent, ignore_errors=True)
    return best, code


def bench_example(name: str, *, min_seconds: float = 0.5, overrides=(), run_repeats: int = 1) -> dict:
    """One ``example`` row: the built-in ``name`` as users run it, on its own engine and on the NumPy engine.

    ``run_s`` is the wall time of ``formationkit run NAME -o DIR`` in a subprocess (best of
    ``run_repeats``; numba's cache warm: the in-process runs before it loaded or compiled the kernel),
    ``simulate_s`` that of ``simulate(design(load_scenario(NAME)))`` in this process (the plan designed
    once, repeated calls for at least ``min_seconds``) after one warm-up run (the same example, two
    saved intervals long); ``numpy_*`` the same with ``--set 'simulation.engine="numpy"'``.  The ratios
    are NumPy's seconds over the default's (above 1: the default is faster); the rates are
    vehicle-steps per second (steps x the vehicles the team's groups hold) of ``simulate``.
    ``overrides`` are ``--set`` values for both (the tests shorten the runs with them).
    """
    from ..sim.compiled import uses_compiled

    numpy_overrides = (*overrides, NUMPY_OVERRIDE)
    plan, simulate_s = _simulate_seconds(name, overrides, min_seconds)
    _, numpy_simulate_s = _simulate_seconds(name, numpy_overrides, min_seconds)
    vehicles, steps = _vehicles(plan), plan.settings.n_steps
    with tempfile.TemporaryDirectory(prefix="formationkit-bench-") as tmp:
        run_s, code = _run_seconds(name, Path(tmp), overrides, run_repeats)
        numpy_run_s, numpy_code = _run_seconds(name, Path(tmp), numpy_overrides, run_repeats)
    return {
        "kind": "example",
        "case": name,
        "engine": "compiled" if uses_compiled(plan) else "numpy",
        "vehicles": vehicles,
        "steps": steps,
        "run_s": run_s,
        "numpy_run_s": numpy_run_s,
        "run_ratio_to_numpy": numpy_run_s / run_s,
        "run_exit_codes": [code, numpy_code],
        "simulate_s": simulate_s,
        "numpy_simulate_s": numpy_simulate_s,
        "ratio_to_numpy": numpy_simulate_s / simulate_s,
        "vehicle_steps_per_s": vehicles * steps / simulate_s,
        "numpy_vehicle_steps_per_s": vehicles * steps / numpy_simulate_s,
    }


# ------------------------------------------------------------------------------------------ cold start
_COLD_SCRIPT = """\
import json, sys, time
start = time.perf_counter()
from formationkit import design, load_scenario, simulate
plan = design(load_scenario(sys.argv[1], json.loads(sys.argv[2])))
designed = time.perf_counter()
status = simulate(plan).status
done = time.perf_counter()
print(json.dumps({"setup_s": designed - start, "simulate_s": done - designed, "status": status.status.value}))
"""


def bench_cold_start(name: str = COLD_SCENARIO, *, overrides=()) -> dict:
    """The ``cold-start`` row: the first ``simulate`` of ``name`` in a fresh process, numba's cache empty and warm.

    The same subprocess runs twice with one temporary ``NUMBA_CACHE_DIR``: the first finds it empty
    and compiles every kernel it calls (minutes on the project's machine), the second loads what the
    first wrote.  Each reports the seconds of its first ``simulate`` (``*_simulate_s``) and of its
    imports and ``design`` (``*_setup_s``); ``*_process_s`` is the whole process's wall time.
    ``compile_s`` is the cold first simulate's seconds less the warm one's; ``cache_files`` the files
    numba wrote (none for a scenario that runs on NumPy).
    """
    with tempfile.TemporaryDirectory(prefix="formationkit-numba-cache-") as cache:
        env = _child_env(NUMBA_CACHE_DIR=cache)
        runs = []
        for _ in range(2):
            start = time.perf_counter()
            doc = _child_json(_COLD_SCRIPT, [name, json.dumps(list(overrides))], f"the cold-start run of {name}", env)
            runs.append({**doc, "process_s": time.perf_counter() - start})
        cache_files = sum(len(files) for _, _, files in os.walk(cache))
    cold, warm = runs
    if cold["status"] != "finished" or warm["status"] != "finished":
        raise RuntimeError(f"the cold-start run of {name} did not finish: {cold['status']}, {warm['status']}")
    return {
        "kind": "cold-start",
        "case": COLD_CASE,
        "scenario": name,
        "cold_simulate_s": cold["simulate_s"],
        "warm_simulate_s": warm["simulate_s"],
        "compile_s": cold["simulate_s"] - warm["simulate_s"],
        "cold_setup_s": cold["setup_s"],
        "warm_setup_s": warm["setup_s"],
        "cold_process_s": cold["process_s"],
        "warm_process_s": warm["process_s"],
        "cache_files": cache_files,
    }


# ------------------------------------------------------------------------------------------- contended
#: The busy process of ``--contended``: a pure-Python loop, one core's worth of work, that ends itself
#: within milliseconds once the process that started it (its first argument: a pid) is no longer its
#: parent, so a bench killed without stopping it leaves nothing spinning.  The pid is passed rather
#: than read at start: a bench that died before the loop started would leave it a parent to wait for.
BUSY_CODE = """\
import os, sys
parent = int(sys.argv[1])
while os.getppid() == parent:
    for _ in range(200_000):
        pass
"""


def start_busy_process() -> subprocess.Popen:
    """Start the CPU-bound busy process of the ``contended`` mode (stop it with :func:`stop_busy_process`)."""
    return subprocess.Popen(
        [sys.executable, "-c", BUSY_CODE, str(os.getpid())],
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )


def stop_busy_process(proc: subprocess.Popen) -> None:
    """Kill and reap the busy process (nothing if it is gone already)."""
    if proc.poll() is None:
        proc.kill()
    proc.wait()


@contextlib.contextmanager
def busy_process():
    """One CPU-bound busy process for the duration of the block, killed however the block ends."""
    proc = start_busy_process()
    try:
        yield proc
    finally:
        stop_busy_process(proc)


#: The compiled measurement of each compiled row, by ``case``, that ``--contended`` repeats in fresh
#: processes on numba's default threads and on one thread; each returns the row's rate.
COMPILED_RATES = {
    OBSERVER_CASE: lambda n, s, _o: _observer_rate(int(n), s),
    QUADROTOR_CASE: lambda n, s, _o: _quadrotor_rate(int(n), s),
    ENSEMBLE_CASE: lambda n, s, _o: _ensemble_rate(int(n), s),
    EXAMPLE_CASE: lambda name, s, o: _example_rate(str(name), s, o),
}

_RATE_SCRIPT = """\
import json, sys
import numba
from formationkit.studies.bench import COMPILED_RATES
case, key, seconds, overrides = json.loads(sys.argv[1])
rate = COMPILED_RATES[case](key, seconds, overrides)
print(json.dumps({"rate": rate, "threads": numba.get_num_threads()}))
"""


def _rate_in_child(case: str, key, min_seconds: float, overrides=(), **env: str) -> dict:
    request = json.dumps([case, key, min_seconds, list(overrides)])
    return _child_json(_RATE_SCRIPT, [request], f"the {case} measurement ({key})", _child_env(**env))


def _thread_columns(case: str, key, min_seconds: float, overrides=()) -> dict:
    """A compiled row's rate in fresh processes on numba's default threads and on one (``NUMBA_NUM_THREADS=1``).

    ``thread_ratio`` is the first over the second; issue 21 asks that it be at least
    :data:`THREAD_RATIO_TARGET` with one busy process beside the bench (the ``contended`` mode).
    """
    default = _rate_in_child(case, key, min_seconds, overrides)
    one = _rate_in_child(case, key, min_seconds, overrides, NUMBA_NUM_THREADS="1")
    return {
        "default_threads": default["threads"],
        "default_threads_rate": default["rate"],
        "one_thread_rate": one["rate"],
        "thread_ratio": default["rate"] / one["rate"],
    }


def _one_thread_run(row: dict, overrides=()) -> dict:
    """An example row's end-to-end run with ``NUMBA_NUM_THREADS=1`` (``run_thread_ratio``: its seconds over the default's)."""
    with tempfile.TemporaryDirectory(prefix="formationkit-bench-") as tmp:
        seconds, _ = _run_seconds(row["case"], Path(tmp), overrides, 1, NUMBA_NUM_THREADS="1")
    return {"one_thread_run_s": seconds, "run_thread_ratio": seconds / row["run_s"]}


def _contended_columns(row: dict, min_seconds: float, example_overrides=()) -> dict:
    """The ``contended`` mode's columns of ``row``: the thread comparison of a compiled row, nothing for the others."""
    case, kind = row["case"], row.get("kind")
    if kind == "example":
        if row["engine"] != "compiled":
            return {}
        return {
            **_thread_columns(EXAMPLE_CASE, case, min_seconds, example_overrides),
            **_one_thread_run(row, example_overrides),
        }
    if kind == "ensemble":
        return _thread_columns(ENSEMBLE_CASE, row["runs"], min_seconds)
    if case in (OBSERVER_CASE, QUADROTOR_CASE):
        return _thread_columns(case, row["n"], min_seconds)
    return {}


def run_bench(
    sizes=OBSERVER_SIZES,
    *,
    unicycle_sizes=UNICYCLE_SIZES,
    space_sizes=(),
    ensemble_runs: int = 0,
    quadrotor_sizes=(),
    examples=(),
    example_overrides=(),
    cold: str | None = None,
    cold_overrides=(),
    contended: bool = False,
    min_seconds: float = 0.5,
    progress=None,
) -> list[dict]:
    """Measure the engine and the naive loop for each fleet size; see the module docstring.

    Parameters
    ----------
    sizes : iterable of int
        Fleet sizes of the ``observer-4.34`` entry (empty: skip it).
    unicycle_sizes : iterable of int
        Fleet sizes of the ``unicycles-deployment`` entry (empty: skip it).
    space_sizes : iterable of int
        Fleet sizes of the ``space-deployment`` entry, at least 2 robots each.  Empty by default, so
        that calls written before the entry existed get the rows they did; ``formationkit bench``
        passes :data:`SPACE_SIZES` unless other entries' sizes are named.
    ensemble_runs : int
        Runs of the ``ensemble`` entry (:func:`bench_ensemble`); 0 (the default) skips it.
    quadrotor_sizes : iterable of int
        Fleet sizes of the ``quadrotor-fleet`` entry (:func:`bench_quadrotor_scenario`); empty by default.
    examples : iterable of str
        Built-in scenarios of the ``example`` entry (:func:`bench_example`, e.g. :data:`EXAMPLES`); empty
        by default.
    example_overrides : iterable of str
        ``--set`` values applied to every example (shorter runs, say); none by default.
    cold : str, optional
        The scenario of the ``cold-start`` entry (:func:`bench_cold_start`, e.g. :data:`COLD_SCENARIO`);
        None (the default) skips it: it compiles the kernel from nothing, minutes.
    cold_overrides : iterable of str
        ``--set`` values of the cold-start runs.
    contended : bool
        Measure everything with one CPU-bound busy process beside the bench (:func:`busy_process`,
        killed when the bench returns or raises), and give each compiled row the rate of its compiled
        engine on numba's default threads and on one thread, each in a fresh process, and their
        ``thread_ratio`` (issue 21's target: at least :data:`THREAD_RATIO_TARGET`).  Every row then
        has ``contended: true``.
    min_seconds : float
        Minimum timing of each measurement [s] (repeated calls until then).
    progress : callable, optional
        Called with each row when it is done.

    Returns
    -------
    list of dict
        One row per case and size: ``case``, ``n``, ``agent_steps_per_s`` (engine),
        ``naive_agent_steps_per_s`` and their ``ratio`` (the ``space-deployment`` rows also
        ``design_s`` and ``neighbour_share``); the observer rows first, then the unicycles, space,
        the quadrotor fleets, the ensemble, the examples (``kind = "example"``, no ``n``) and the cold
        start (``kind = "cold-start"``).
    """
    measures = [
        *((_observer_row, int(n)) for n in sizes),
        *((_unicycle_row, int(n)) for n in unicycle_sizes),
        *((_space_row, int(n)) for n in space_sizes),
        *((_quadrotor_row, int(n)) for n in quadrotor_sizes),
    ]
    if ensemble_runs:
        measures.append((lambda runs, s: bench_ensemble(runs, min_seconds=s), int(ensemble_runs)))
    measures += [
        (lambda name, s: bench_example(name, min_seconds=s, overrides=tuple(example_overrides)), str(name))
        for name in examples
    ]
    if cold is not None:
        measures.append((lambda name, _s: bench_cold_start(name, overrides=tuple(cold_overrides)), str(cold)))
    rows = []
    with busy_process() if contended else contextlib.nullcontext():
        for measure, key in measures:
            row = measure(key, min_seconds)
            if contended:
                row = {**row, "contended": True, **_contended_columns(row, min_seconds, tuple(example_overrides))}
            rows.append(row)
            if progress is not None:
                progress(row)
    return rows
