"""Quadrotor fleets on the compiled engine equal the NumPy reference; their ensembles equal their runs.

The kernel flies Example-2's quadrotors (cascade in acceleration mode, map (4.76)) on the thesis
model (2.9) and on the rigid body (2.6)-(2.7), operation for operation as
:meth:`CascadeController.closed_loop_derivative`; only the elementary functions (numba's libm
against NumPy's own ``sin``, ``atan2`` ...) and the protocol's summation order differ.  Stated
tolerance: :func:`test_compiled.rounding_tolerance`, rounding bounded by the number of operations
and amplified by the run's measured condition (measured differences: 5e-16 relative on the thesis
model, 2e-12 on the rigid body, whose quaternion-to-Euler view goes through ``atan2`` and ``asin``).
"""

from __future__ import annotations

import numpy as np
import pytest

from conftest import builtin_dict
from formationkit.dynamics.quadrotor import QuadrotorParams
from formationkit.scenarios.load import load_scenario, parse_scenario
from formationkit.sim.compiled import (
    CompiledBatch,
    plan_support,
    plant_support,
    uses_compiled,
)
from formationkit.sim.engine import integrate
from formationkit.sim.ensemble import batch_key, simulate_ensemble
from formationkit.sim.simulate import build_runtime, simulate
from formationkit.synthesis.plan import design
from test_compiled import _both, assert_close
from test_ensemble import _assert_identical

pytest.importorskip("numba")


def _plan(d: dict):
    return design(parse_scenario(d, source="test"))


def _fleet(model: str = "thesis", t_end: float = 2.0, **quadrotor) -> dict:
    """``ch4-ex2-designed`` with the boundary layer (a smooth right-hand side: ``auto`` compiles it)."""
    d = builtin_dict("ch4-ex2-designed")
    d["protocol"].update(switching="boundary-layer", epsilon=0.01)
    d["simulation"]["t_end"] = t_end
    d["agents"].setdefault("quadrotor", {}).update(model=model, **quadrotor)
    return d


def _yawed(d: dict) -> dict:
    """Followers start yawed by up to 0.4 rad: the yaw loop, its wrap and the yaw-frame map (4.76) act."""
    d["initial"]["x"][8] = "0.4*eta - 0.2"
    return d


CASES = {
    "thesis model": lambda: _fleet("thesis"),
    "rigid body": lambda: _fleet("rigid-body"),
    "thesis model, yawed starts": lambda: _yawed(_fleet("thesis")),
    "rigid body, yawed starts": lambda: _yawed(_fleet("rigid-body")),
    # another vehicle: every parameter the kernel reads (mass, inertia, rotor inertia, drag, rotor limits)
    "thesis model, other vehicle": lambda: _fleet(
        "thesis",
        mass=0.6,
        Ix=4.5e-3,
        Iy=4.1e-3,
        Iz=8.2e-3,
        Jr=6e-5,
        Kf=[1e-3, 2e-3, 3e-3],
        omega_min=20.0,
        omega_max=330.0,
    ),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_compiled_quadrotor_fleet_equals_reference(case):
    plan = _plan(CASES[case]())
    assert plan_support(plan) is None and uses_compiled(plan)
    assert_close(plan, *_both(plan))


@pytest.mark.parametrize("model", ["thesis", "rigid-body"])
def test_saturated_rotors_take_the_back_calculation_branch_alike(model):
    """Rotors barely able to lift the vehicles saturate during the climb: the mixer's clipping, the
    anti-windup on what the rotors achieved and the saturation clock agree with the reference."""
    hover = QuadrotorParams().hover_speed
    plan = _plan(_fleet(model, t_end=0.5, omega_max=1.04 * hover))
    compiled, reference = _both(plan)
    assert_close(plan, compiled, reference)
    clock = plan.team[0].plant.quadrotor.n + 12  # the controller's saturation clock row
    states = compiled.states[-1][: plan.team[0].plant.n_states * plan.topology.n_nodes]
    saturated_time = states.reshape(plan.team[0].plant.n_states, -1)[clock]
    assert saturated_time[1:].min() > 0.25  # every follower saturated for half the run or more


def test_quadrotor_ensemble_members_equal_their_runs_alone_bit_for_bit():
    """Seeds and a heavier vehicle: two blocks of one kernel call, each member equal to its run alone."""
    dicts = []
    for seed in range(4):
        d = _fleet("thesis", t_end=0.5)
        d["seed"] = seed
        dicts.append(d)
    dicts[2]["agents"]["quadrotor"]["mass"] = 0.55  # other vehicle parameters: a block of its own
    plans = [_plan(d) for d in dicts]
    assert len({batch_key(p) for p in plans}) == 1
    assert sorted(map(len, CompiledBatch([build_runtime(p) for p in plans], plans[0].settings).blocks)) == [1, 3]
    for a, b in zip(simulate_ensemble(plans), [simulate(p) for p in plans]):
        _assert_identical(a, b)


def test_the_other_models_keep_their_own_batches():
    thesis, rigid = _plan(_fleet("thesis", t_end=0.5)), _plan(_fleet("rigid-body", t_end=0.5))
    assert batch_key(thesis) != batch_key(rigid)


def test_auto_compiles_quadrotor_fleets_on_perfect_scheduled_and_delayed_networks():
    assert uses_compiled(design(load_scenario("demo")))  # boundary layer
    assert uses_compiled(design(load_scenario("ch4-ex2")))  # the switching function (4.58)
    assert uses_compiled(design(load_scenario("ch4-ex3-delays")))  # output and input delays
    assert uses_compiled(design(load_scenario("ch4-ex3-switching")))  # a topology schedule
    reason = plan_support(design(load_scenario("mixed-fleet")))
    assert reason is not None and "several groups" in reason


def test_rotorpy_plants_are_not_compiled():
    pytest.importorskip("rotorpy")
    plan = _plan(_fleet("thesis", t_end=0.1, plant="rotorpy"))
    reason = plant_support(plan.team[0].plant)
    assert reason is not None and "RotorPyQuadrotorPlant has no kernel" in reason
    assert not uses_compiled(plan)


# ------------------------------------------------------------------- large fleets: threads, static formations
def _bench_fleet(n: int, t_end: float = 0.1) -> dict:
    """The quadrotor benchmark's fleet (a fixed circle: a time-invariant formation)."""
    from formationkit.studies.bench import bench_quadrotor_scenario

    d = bench_quadrotor_scenario(n)
    d["simulation"].update(t_end=t_end, save_every=0.01)
    return d


def test_time_invariant_formation_is_evaluated_once_and_equals_reference():
    plan = _plan(_bench_fleet(12, t_end=1.0))
    assert (
        plan.design.formation.time_invariant
        and not design(load_scenario("ch4-ex2-designed")).design.formation.time_invariant
    )
    batch = CompiledBatch([build_runtime(plan)], plan.settings)
    H, Hd = batch._references(np.linspace(0.0, 0.1, 21))[:2]
    assert H.shape[1] == 1 and not Hd.any()  # one time slot, h' = 0 exactly
    assert_close(plan, *_both(plan))
    dicts = [_bench_fleet(12, t_end=0.3) for _ in range(3)]
    for seed, d in enumerate(dicts):
        d["seed"] = seed
    plans = [_plan(d) for d in dicts]
    for a, b in zip(simulate_ensemble(plans), [simulate(p) for p in plans]):
        _assert_identical(a, b)


def test_thread_count_changes_nothing_bit_for_bit():
    """A fleet past ``kernels.PARALLEL_NODES`` runs its tiles on numba's threads: one thread and two give
    the same states, bit for bit (a tile writes only its own columns)."""
    import numba

    from formationkit.sim import kernels

    plan = _plan(_bench_fleet(kernels.PARALLEL_NODES + 100, t_end=0.02))
    runs = []
    before = numba.get_num_threads()
    try:
        for threads in (1, min(2, numba.config.NUMBA_NUM_THREADS)):
            numba.set_num_threads(threads)
            loop, X0 = build_runtime(plan)
            runs.append(integrate(loop, X0, plan.settings))
    finally:
        numba.set_num_threads(before)
    np.testing.assert_array_equal(runs[0].states, runs[1].states)
    np.testing.assert_array_equal(runs[0].inputs, runs[1].inputs)


def test_timing_the_threads_changes_nothing_bit_for_bit(monkeypatch):
    """A large fleet's run times its tiles on threads and on one thread in two short chunks first
    (:class:`TileThreads`); cut that way and mixing both modes, it equals the run cut into whole chunks
    on the calling thread alone."""
    from formationkit.sim import compiled, kernels

    plan = _plan(_bench_fleet(kernels.PARALLEL_NODES + 100, t_end=0.1))  # 20 steps: 1 + 1 + 1 + 1 + 16
    monkeypatch.setattr(compiled, "THREADED_MIN_SECONDS", 0.0)  # a short run: time the threads all the same
    calls = []
    choose = compiled.TileThreads.choose
    monkeypatch.setattr(compiled.TileThreads, "choose", lambda self: calls.append(choose(self)) or calls[-1])
    loop, X0 = build_runtime(plan)
    probed = integrate(loop, X0, plan.settings)
    probe_calls = list(calls)
    monkeypatch.setattr(compiled, "parallel_tiles", lambda: False)
    loop, X0 = build_runtime(plan)
    serial = integrate(loop, X0, plan.settings)
    if compiled._thread_count() > 1:
        assert probe_calls[:4] == [False, False, True, True] and len(probe_calls) == 5
    np.testing.assert_array_equal(probed.states, serial.states)
    np.testing.assert_array_equal(probed.inputs, serial.inputs)


def test_the_faster_tile_mode_is_kept_and_the_other_timed_again_at_a_bounded_cost(monkeypatch):
    from formationkit.sim import compiled
    from formationkit.sim.compiled import TileThreads

    monkeypatch.setattr(compiled, "_launch_threads", lambda: None)
    choice = TileThreads(True, steps=1000, overhead=0.1)
    for mode, seconds in ((False, 9.0), (False, 1.0), (True, 9.0), (True, 3.0)):  # each mode's first call untimed
        assert choice.choose() is mode
        choice.record(mode, 10, seconds)
    assert choice.per_step == {False: 0.1, True: 0.3}  # 0.1 s per step on one thread, 0.3 s on threads
    modes = []
    for _ in range(40):
        mode = choice.choose()
        modes.append(mode)
        choice.record(mode, 10, 3.0 if mode else 1.0)
    # timing threads again costs 3 s: once every 30 s spent on one thread (10 % of the run)
    assert [i for i, m in enumerate(modes) if m] == [30]
    assert TileThreads(False, steps=1000).choose() is False


def test_a_short_run_never_starts_threads(monkeypatch):
    from formationkit.sim import compiled
    from formationkit.sim.compiled import TileThreads

    monkeypatch.setattr(compiled, "_launch_threads", lambda: pytest.fail("threads started for a short run"))
    choice = TileThreads(True, steps=100)
    for _ in range(2):
        assert choice.choose() is False
        choice.record(False, 1, 0.001)  # 98 steps left at 1 ms: 0.1 s, under THREADED_MIN_SECONDS
    assert [choice.choose() for _ in range(5)] == [False] * 5


def test_layouts_agree_with_the_kernel():
    """The constants the kernel spells for itself: plant kinds, the formation rows, the saturation clock."""
    from formationkit.controllers.quadrotor_cascade import SATURATION_CLOCK_ROW
    from formationkit.plants.quadrotor import FORMATION_ROWS
    from formationkit.sim import compiled, kernels

    assert (compiled.LINEAR, compiled.QUAD_THESIS, compiled.QUAD_RIGID) == (
        kernels.LINEAR,
        kernels.QUAD_THESIS,
        kernels.QUAD_RIGID,
    )
    assert tuple(FORMATION_ROWS) == kernels.FORMATION_ROWS
    assert SATURATION_CLOCK_ROW == 12  # dP[c + 12] in kernels._cascade_column


def test_bench_reports_compiled_quadrotor_fleets_with_the_numpy_baseline():
    import json

    from typer.testing import CliRunner

    from formationkit.cli import app

    res = CliRunner().invoke(app, ["bench", "--quadrotor-sizes", "6", "--min-seconds", "0.01", "--json"])
    assert res.exit_code == 0, res.output
    (row,) = json.loads(res.stdout)
    assert (row["kind"], row["n"], row["engine"]) == ("quadrotor-fleet", 6, "compiled")
    assert row["vehicle_steps_per_s"] > 0 and row["numpy_vehicle_steps_per_s"] > 0
    assert row["ratio_to_numpy"] == row["vehicle_steps_per_s"] / row["numpy_vehicle_steps_per_s"]
    table = CliRunner().invoke(app, ["bench", "--quadrotor-sizes", "6", "--min-seconds", "0.01"])
    assert table.exit_code == 0 and "NumPy engine" in table.stdout
