"""Plans are data (issue 8): picklable, shareable between threads and processes, with a content key.

``simulate`` builds a fresh runtime on every call, so runs of one plan from
several threads, or of its pickled copy in other processes, equal the
serial run bit for bit, imperfect networks (delays, packet loss) included.
"""

from __future__ import annotations

import multiprocessing
import pickle
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor

import numpy as np
import pytest
import xarray as xr

from conftest import builtin_dict
from formationkit.enums import MissionKind
from formationkit.scenarios.load import builtin_names, load_scenario, parse_scenario
from formationkit.scenarios.schema import NetworkTable
from formationkit.sim.simulate import simulate
from formationkit.synthesis.plan import design, scenario_key, with_network


def _short(name: str, t_end: float, **network) -> object:
    d = builtin_dict(name)
    d["simulation"] |= {"t_end": t_end}
    if network:
        d["network"] = d.get("network", {}) | network
    return design(parse_scenario(d, source=name))


@pytest.fixture(scope="module")
def stateful_plans():
    """A delayed network (output and input delays) and a switching lossy one, 3 s each."""
    return {
        "delays": _short("double-integrator-delays", 3.0),
        "lossy-switching": _short("double-integrator-switching", 3.0, loss={"probability": 0.2}),
    }


@pytest.mark.parametrize("name", builtin_names())
def test_every_builtin_plan_pickles(name):
    plan = design(load_scenario(name))
    copy = pickle.loads(pickle.dumps(plan))
    assert copy.key == plan.key
    assert [(g.name, g.kind, g.nodes.tolist()) for g in copy.team] == [
        (g.name, g.kind, g.nodes.tolist()) for g in plan.team
    ]
    assert type(copy) is type(plan)
    if plan.mission is MissionKind.SPACE_CURVE:
        np.testing.assert_array_equal(copy.law.H.planar.chebyshev, plan.law.H.planar.chebyshev)
        delta = np.linspace(0, 6, 7)
        for t in (0.0, 3.3, 12.0):  # the moving curve is rebuilt alike
            np.testing.assert_array_equal(
                copy.law.curve_points(t, delta, copy.design.curve), plan.law.curve_points(t, delta, plan.design.curve)
            )
        return
    if plan.mission is MissionKind.UAV_UGV:
        np.testing.assert_array_equal(copy.law.H.chebyshev, plan.law.H.chebyshev)
        for t in (0.0, 3.3, 12.0, 19.5):  # the path and the moving shape are rebuilt alike
            np.testing.assert_array_equal(copy.design.path.references(t), plan.design.path.references(t))
            np.testing.assert_array_equal(
                copy.law.shape.offsets_dt2(np.linspace(0, 6, 7), t), plan.law.shape.offsets_dt2(np.linspace(0, 6, 7), t)
            )
        return
    for field in ("K", "F", "Q"):
        np.testing.assert_array_equal(getattr(copy.design.gains, field), getattr(plan.design.gains, field))
    # the compiled expressions are rebuilt and give the same values
    for t in (0.0, 7.3, 31.0):
        for a, b in zip(copy.design.formation.evaluate(t), plan.design.formation.evaluate(t)):
            np.testing.assert_array_equal(a, b)
        if plan.design.leader_input is not None:
            np.testing.assert_array_equal(copy.design.leader_input(t), plan.design.leader_input(t))


def test_a_pickled_plan_simulates_like_the_original(stateful_plans):
    plan = stateful_plans["lossy-switching"]
    xr.testing.assert_identical(simulate(pickle.loads(pickle.dumps(plan))).dataset, simulate(plan).dataset)


@pytest.mark.parametrize("case", ["delays", "lossy-switching"])
def test_threads_sharing_one_plan_equal_the_serial_run(stateful_plans, case):
    plan = stateful_plans[case]
    serial = simulate(plan).dataset
    with ThreadPoolExecutor(max_workers=4) as pool:
        results = list(pool.map(lambda _: simulate(plan).dataset, range(4)))
    for ds in results:
        xr.testing.assert_identical(ds, serial)
    # and the plan kept nothing of those runs: one more serial run is still the same
    xr.testing.assert_identical(simulate(plan).dataset, serial)


def _run_in_worker(plan):
    return simulate(plan).dataset


def test_a_process_pool_run_equals_the_serial_run(stateful_plans):
    plan = stateful_plans["lossy-switching"]
    serial = simulate(plan).dataset
    # spawn: the worker imports formationkit afresh and rebuilds the plan from its pickle
    with ProcessPoolExecutor(max_workers=2, mp_context=multiprocessing.get_context("spawn")) as pool:
        results = list(pool.map(_run_in_worker, [plan, plan]))
    for ds in results:
        xr.testing.assert_identical(ds, serial)


def test_the_loss_actually_acts(stateful_plans):
    """The lossy case is not secretly perfect: without loss the run differs."""
    lossy = stateful_plans["lossy-switching"]
    clean = with_network(lossy, lossy.scenario.network.model_copy(update={"loss": None}))
    assert not np.array_equal(simulate(lossy).dataset["x"].values, simulate(clean).dataset["x"].values)


def test_the_content_key_follows_the_resolved_scenario():
    a, b = load_scenario("ch4-ex1"), load_scenario("ch4-ex1")
    assert scenario_key(a) == scenario_key(b) == design(a).key
    assert len(scenario_key(a)) == 64
    c = load_scenario("ch4-ex1", overrides=["simulation.t_end=10"])
    assert scenario_key(c) != scenario_key(a)
    # a default written out is the same resolved scenario
    d = builtin_dict("ch4-ex1")
    d["protocol"]["k"] = 1.0
    assert scenario_key(parse_scenario(d, source="t")) == scenario_key(a)


def test_with_network_swaps_the_network_and_keeps_the_gains():
    plan = design(load_scenario("ch4-ex1"))
    delayed = with_network(plan, NetworkTable.model_validate({"output_delay": [{"start": 0.0, "delay": 0.1}]}))
    assert delayed.design.gains is plan.design.gains and delayed.network.output_delay is not None
    assert delayed.key != plan.key and plan.network is None
    assert with_network(delayed, None).key == plan.key
