"""The compiled engine equals the NumPy reference, kernel by kernel and run by run.

Stated tolerance: the two engines do the same arithmetic in another order (a dense Laplacian row
against CSR in-edges, BLAS against plain loops, numba's libm against NumPy's), so they differ by
rounding, amplified by the run.  :func:`rounding_tolerance` bounds that difference from the number of
operations and the run's own condition, measured on the reference (derivation in its docstring); the
kernels' building blocks agree with their NumPy counterparts to a few ulps of the sums they form.
Bit-for-bit equality is expected between an ensemble member and its run alone
(``tests/test_ensemble.py``), not here.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from conftest import builtin_dict
from formationkit.enums import Engine
from formationkit.errors import SimulationError
from formationkit.graphs import Topology
from formationkit.network.channel import Links
from formationkit.protocols.base import switching_unit
from formationkit.scenarios.load import load_scenario, parse_scenario
from formationkit.sim.compiled import (
    AUTO_MAX_NODES,
    _csr,
    _triplets,
    plan_support,
    uses_compiled,
)
from formationkit.sim.engine import integrate
from formationkit.sim.simulate import build_runtime, simulate
from formationkit.studies.bench import bench_scenario
from formationkit.synthesis.plan import design
from test_protocols import _full_access, _undirected_followers

kernels = pytest.importorskip("formationkit.sim.kernels")

U = np.finfo(float).eps / 2
"""The unit roundoff of float64."""
PERTURBATION = np.sqrt(U)
"""Relative size of the initial-state perturbation that measures a run's condition: far above rounding (the
difference is the dynamics', not noise) and far below the states (the response stays linear)."""


def _plan(d: dict):
    return design(parse_scenario(d, source="test"))


def _both(plan):
    """(compiled, reference) recordings of ``plan``."""
    out = []
    for engine in (Engine.COMPILED, Engine.NUMPY):
        loop, X0 = build_runtime(plan)
        out.append(integrate(loop, X0, dataclasses.replace(plan.settings, engine=engine)))
    return out


def rounding_tolerance(plan, reference) -> tuple[float, float]:
    """How far two runs of ``plan`` may differ, on the states and on the inputs, when they differ only in rounding.

    Each step, each component of the right-hand side is a sum of at most ``m`` terms (a node's relative sums
    over the other nodes and the products with its own state: ``m = n_nodes + n_x``), evaluated by each
    engine in its own order; the two results differ by at most ``gamma_m |terms| ~ m u scale`` (the bound of
    recursive summation; an elementary function of libm adds at most an ulp), for each of RK4's 4 stages.
    The run carries a difference made at one step to every later saved time multiplied by at most
    ``kappa``, measured here on the reference engine as the response to an initial state perturbed by
    ``PERTURBATION`` (relative to the largest state), and taken as at least 1 (the rounding of the last
    steps is not damped yet).  Summed over the run's ``n_steps`` steps::

        tolerance = n_steps * 4 m u * kappa * scale

    with ``kappa`` measured apart for the states and for the inputs (what (4.34) or the cascade does with
    a state difference).
    """
    loop, X0 = build_runtime(plan)
    scale = float(np.abs(reference.states).max())
    nudge = np.random.default_rng(0).uniform(-1.0, 1.0, X0.shape) * PERTURBATION * scale
    settings = dataclasses.replace(plan.settings, engine=Engine.NUMPY)
    perturbed = integrate(loop, X0 + nudge, settings)
    assert perturbed.status == reference.status
    kappa_x = max(1.0, np.abs(perturbed.states - reference.states).max() / (PERTURBATION * scale))
    kappa_u = max(1.0, np.abs(perturbed.inputs - reference.inputs).max() / (PERTURBATION * scale))
    n_nodes = plan.topology.n_nodes
    m = n_nodes + X0.size // n_nodes
    n_steps = round(plan.settings.t_end / plan.settings.dt)
    per_run = n_steps * 4 * m * U * scale
    return per_run * kappa_x, per_run * kappa_u


def summation_tolerance(abs_terms: np.ndarray, m: int) -> np.ndarray:
    """How far two evaluations of sums of ``m`` products may differ when only their order differs.

    Each evaluation is within ``gamma_m sum |terms|`` of the exact sum (``gamma_m = m u / (1 - m u)``, the
    bound of summation in any order, Higham, *Accuracy and Stability of Numerical Algorithms*, 3.1), so the two
    are within twice that; ``abs_terms`` is ``sum |terms|`` per element.
    """
    return 2 * m * U / (1 - m * U) * abs_terms


def assert_within(actual: np.ndarray, desired: np.ndarray, tolerance: np.ndarray) -> None:
    """``|actual - desired| <= tolerance`` element by element (an array of tolerances), naming the worst element."""
    gap = np.abs(actual - desired)
    worst = np.unravel_index(np.argmax(gap - tolerance), gap.shape)
    assert np.all(gap <= tolerance), f"at {worst}: |difference| {gap[worst]:.3g} > tolerance {tolerance[worst]:.3g}"


def assert_close(plan, compiled, reference) -> None:
    """Same status and times; states and inputs within :func:`rounding_tolerance` of the reference."""
    assert compiled.status == reference.status
    np.testing.assert_array_equal(compiled.times, reference.times)
    x_tol, u_tol = rounding_tolerance(plan, reference)
    np.testing.assert_allclose(compiled.states, reference.states, rtol=0, atol=x_tol)
    np.testing.assert_allclose(compiled.inputs, reference.inputs, rtol=0, atol=u_tol)


def _short(d: dict, t_end: float = 2.0) -> dict:
    d["simulation"]["t_end"] = t_end
    return d


def _leader_input(epsilon: float) -> dict:
    d = _short(builtin_dict("double-integrator-leader-input"), 1.0)
    if epsilon > 0:
        d["protocol"]["switching"] = "boundary-layer"
        d["protocol"]["epsilon"] = epsilon
    return d


def _scheduled(t_end: float = 1.0) -> dict:
    """``double-integrator-switching`` with the boundary layer (smooth), its schedule compressed into ``t_end``:
    a new graph every ``t_end / 5`` s, one without a spanning tree among them."""
    d = _leader_input(0.05)
    sched = builtin_dict("double-integrator-switching")["network"]["schedule"]
    d["graph"] = builtin_dict("double-integrator-switching")["graph"]
    d["initial"] = builtin_dict("double-integrator-switching")["initial"]
    scale = t_end / 50.0  # the built-in's 50 s into t_end
    d["network"] = {
        "schedule": [{**piece, **{k: piece[k] * scale for k in ("start", "end") if k in piece}} for piece in sched]
    }
    d["simulation"]["t_end"] = t_end
    return d


def _delayed(name: str, t_end: float = 2.0) -> dict:
    """Built-in ``name`` for ``t_end`` with an output delay over its first half and an input delay over its
    second (as ``double-integrator-delays`` has them), each a few steps long and varying in time, so that the
    histories interpolate between and towards their samples."""
    d = _short(builtin_dict(name), t_end)
    d["protocol"]["start"] = 0.0
    half = t_end / 2
    d["network"] = {
        "output_delay": [{"start": 0.0, "end": half, "delay": "0.03 + 0.01*sin(7*t)"}],
        "input_delay": [{"start": half, "end": t_end, "delay": "0.02 + 0.004*t"}],
    }
    return d


CASES = {
    "observer (4.34), polygon": lambda: _short(bench_scenario(12), 1.0),
    "observer (4.34), ch4-ex1 with a late start": lambda: {
        **_short(builtin_dict("ch4-ex1")),
        "protocol": {**builtin_dict("ch4-ex1")["protocol"], "start": 0.3},
    },
    "leader input (4.56), boundary layer": lambda: _short(builtin_dict("fleet-20")),
    "full access (4.25)": lambda: _short(_full_access(builtin_dict("ch4-ex1"))),
    "edge-adaptive (4.11)": lambda: _short(_undirected_followers(builtin_dict("ch4-ex1"))),
    "leader input (4.56), boundary layer, topology schedule": _scheduled,
    "observer (4.34), output then input delay": lambda: _delayed("ch4-ex1"),
    "leader input (4.56), boundary layer, output then input delay": lambda: _delayed("fleet-20"),
    "quadrotors, output then input delay": lambda: _delayed("ch4-ex2-designed", t_end=1.0),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_compiled_run_equals_reference(case):
    plan = _plan(CASES[case]())
    assert plan_support(plan) is None
    assert_close(plan, *_both(plan))


def test_discontinuous_switching_matches_before_chattering_and_is_compiled_by_default():
    """(4.56) with (4.58): equal while the switching terms keep their direction; ``auto`` compiles it
    (the compiled engine is the reference there: ``tests/test_compiled_chattering.py``)."""
    d = _leader_input(0.0)
    d["simulation"]["t_end"] = 0.05
    plan = _plan(d)
    assert plan_support(plan) is None and uses_compiled(plan)
    assert not uses_compiled(
        design(parse_scenario({**d, "simulation": {**d["simulation"], "engine": "numpy"}}, source="test"))
    )
    assert_close(plan, *_both(plan))


def test_auto_uses_the_kernel_for_smooth_runs_of_one_group():
    assert uses_compiled(design(load_scenario("ch4-ex1")))
    large = _plan(_short(bench_scenario(AUTO_MAX_NODES), 0.1))  # N + 1 nodes: NumPy is as fast there
    assert plan_support(large) is None and not uses_compiled(large)
    assert uses_compiled(large, dataclasses.replace(large.settings, engine=Engine.COMPILED))
    assert uses_compiled(design(load_scenario("double-integrator-delays")))  # output and input delays
    lossy = _short(builtin_dict("ch4-ex1"), 0.1)
    lossy["network"] = {"loss": {"probability": 0.2}}
    assert not uses_compiled(_plan(lossy))  # loss: NumPy
    assert "several groups" in plan_support(design(load_scenario("mixed-fleet")))  # vehicle groups
    d = _short(builtin_dict("ch4-ex1"))
    d["simulation"]["engine"] = "numpy"
    assert not uses_compiled(_plan(d))


def test_compiled_engine_refuses_what_it_does_not_cover():
    d = _short(builtin_dict("ch4-ex1"), 0.1)
    d["network"] = {"loss": {"probability": 0.2}}
    d["simulation"]["engine"] = "compiled"
    with pytest.raises(SimulationError, match=r"simulation.engine = 'compiled'.*\[network\].*loss"):
        simulate(_plan(d))
    d = _short(builtin_dict("ch4-ex1"), 0.1)
    d["simulation"].update(engine="compiled", integrator="euler")
    with pytest.raises(SimulationError, match="integrator = 'euler'"):
        simulate(_plan(d))


def test_a_topology_schedule_is_compiled_and_its_traffic_counted_as_on_numpy():
    """The kernel integrates each step on the graph in force at its start (chunks are cut at the switches), and
    the channel counts the same traffic, topologies in force and cut-off intervals as on the NumPy engine."""
    plan = _plan(_scheduled())
    assert plan.network.schedule is not None and len(plan.network.schedule.topologies) == 5
    assert uses_compiled(plan)
    channels = []
    for engine in (Engine.COMPILED, Engine.NUMPY):
        loop, X0 = build_runtime(plan)
        integrate(loop, X0, dataclasses.replace(plan.settings, engine=engine))
        channels.append(loop.channel)
    compiled, reference = channels
    for counter in ("floats_sent", "floats_delivered", "link_steps", "link_steps_delivered"):
        assert getattr(compiled, counter) == getattr(reference, counter) > 0, counter
    assert [(t, g.n_edges) for t, g in compiled.topology_log] == [(t, g.n_edges) for t, g in reference.topology_log]
    assert len(compiled.topology_log) == 5
    assert compiled.links_ever_delivered() == reference.links_ever_delivered()


def test_delays_are_compiled_and_their_traffic_counted_as_on_numpy():
    """Messages delayed then commands delayed: the kernel keeps both histories as the NumPy engine does (what the
    plants receive differs from what the law commands), and the channel counts the same traffic."""
    plan = _plan(_delayed("ch4-ex1"))
    assert uses_compiled(plan)
    runs = []
    for engine in (Engine.COMPILED, Engine.NUMPY):
        loop, X0 = build_runtime(plan)
        runs.append((integrate(loop, X0, dataclasses.replace(plan.settings, engine=engine)), loop.channel))
    (compiled, c_channel), (reference, r_channel) = runs
    assert np.abs(reference.applied - reference.inputs).max() > 1e-3  # the input delay acts
    _, u_tol = rounding_tolerance(plan, reference)
    np.testing.assert_allclose(compiled.applied, reference.applied, rtol=0, atol=u_tol)
    for counter in ("floats_sent", "floats_delivered", "link_steps", "link_steps_delivered"):
        assert getattr(c_channel, counter) == getattr(r_channel, counter) > 0, counter


def test_divergence_status_equals_reference():
    """A run that blows up stops at the same step, on the same agent, with the same message."""
    d = _short(bench_scenario(10), 2.0)
    d["initial"]["x"][0] = "1e4*eta"
    compiled, reference = _both(_plan(d))
    assert reference.status.status.value == "diverged"
    assert compiled.status == reference.status
    np.testing.assert_array_equal(compiled.times, reference.times)


# ------------------------------------------------------------------------------------- building blocks
def test_relative_sums_kernel_equals_the_channel():
    rng = np.random.default_rng(3)
    """One CSR pass for all messages equals the Laplacian products (dense and sparse) of the channel."""
    for n_followers in (7, 300):
        topo = Topology.random_spanning(n_followers, 3.0, rng)
        s = rng.normal(size=(5, n_followers + 1))
        indptr, src, w, _ = _csr(topo)
        out = np.empty((5, n_followers + 1))
        kernels.relative_sums(indptr, src, w, s, out, 0, n_followers + 1)
        np.testing.assert_array_equal(out[:, 0], 0.0)  # the leader hears no one
        # sum_j a_ij (s_i - s_j): two products per in-edge, summed
        rows = abs(topo.follower_rows)
        m = 2 * int((rows != 0).sum(axis=1).max())
        tol = summation_tolerance((rows @ np.abs(s).T).T + np.abs(s[:, 1:]) * np.asarray(rows.sum(axis=1)).T, m)
        assert_within(out[:, 1:], Links(topo).relative(s), tol)


def test_matvec_and_unit_columns_equal_numpy():
    rng = np.random.default_rng(4)
    mats = [rng.normal(size=(4, 6)) * (rng.random((4, 6)) < 0.6) for _ in range(3)]
    trip = _triplets([mats, [M.T @ M for M in mats]])  # two kinds of matrix, three blocks each
    x = rng.normal(size=(6, 9))
    for m, M in enumerate(mats):
        out = np.full((4, 9), np.nan)
        kernels.matvec(trip, 0, m, x, out, 0, 9)
        assert_within(out, M @ x, summation_tolerance(np.abs(M) @ np.abs(x), 6))
        square = np.empty((6, 9))
        kernels.matvec(trip, 1, m, x, square, 0, 9)
        MtM = M.T @ M  # the kernel's matrix is this product, formed once
        assert_within(square, MtM @ x, summation_tolerance(np.abs(MtM) @ np.abs(x), 6))
        part = np.full((4, 9), 7.0)
        kernels.matvec(trip, 0, m, x, part, 2, 5)  # only the columns asked for
        np.testing.assert_array_equal(part[:, :2], 7.0)
        assert_within(part[:, 2:5], (M @ x)[:, 2:5], summation_tolerance(np.abs(M) @ np.abs(x), 6)[:, 2:5])
    z = rng.normal(size=(3, 8))
    z[:, 2] = 0.0
    for eps in (0.0, 0.01):
        out = np.empty_like(z)
        kernels.unit_columns(z, eps, out, 0, 8, np.empty(8))
        # z / (||z|| + eps): three squares, two sums, a root, a sum and a division, each rounded once per side
        np.testing.assert_allclose(out, switching_unit(z, eps), rtol=2 * 8 * U, atol=0)


def test_formation_references_evaluated_in_chunks_equal_time_by_time():
    """``evaluate_many`` (the kernel's references) equals ``evaluate`` and does not depend on the chunk."""
    for name in ("ch4-ex1", "fleet-20", "double-integrator-leader-input"):
        formation = design(load_scenario(name)).design.formation
        times = np.linspace(0.0, 30.0, 41)
        h, hd = formation.evaluate_many(times)
        for k in (0, 17, 40):
            ref_h, ref_hd = formation.evaluate(float(times[k]))
            # the same expressions (a few sines and cosines of t, under 20 operations), vectorized over time
            # against one time: NumPy's array and scalar elementary functions may differ by an ulp each, so the
            # two agree to 2 x 20 ulps of the largest value
            ulps = 2 * 20 * U
            np.testing.assert_allclose(h[k], ref_h, rtol=0, atol=ulps * max(1, np.abs(ref_h).max()))
            np.testing.assert_allclose(hd[k], ref_hd, rtol=0, atol=ulps * max(1, np.abs(ref_hd).max()))
        part_h, part_hd = formation.evaluate_many(times[15:22])
        np.testing.assert_array_equal(part_h, h[15:22])
        np.testing.assert_array_equal(part_hd, hd[15:22])
        # written into strided views of a larger array (the kernel's leader column left alone)
        big = np.full((2, times.size, formation.n, formation.n_followers + 1), 7.0)
        got = formation.evaluate_many(times, out=(big[0, :, :, 1:], big[1, :, :, 1:]))
        assert got[0].base is big or np.shares_memory(got[0], big)
        np.testing.assert_array_equal(big[0, :, :, 1:], h)
        np.testing.assert_array_equal(big[1, :, :, 1:], hd)
        assert (big[:, :, :, 0] == 7.0).all()
    switching = design(load_scenario("ch4-ex3-switching")).design.formation  # several phases
    times = np.linspace(0.0, 45.0, 31)
    out = (np.empty((31, switching.n, switching.n_followers)), np.empty((31, switching.n, switching.n_followers)))
    h, hd = switching.evaluate_many(times, out=out)
    assert h is out[0] and hd is out[1]
    np.testing.assert_array_equal(h, switching.evaluate_many(times)[0])
