"""Lyapunov monitors of Theorems 4.16 ((4.11), V_1 (4.18)), 4.18 ((4.25), V_2 (4.27)) and 2.9 ((2.45),
Q~_j (2.49)): the functions as printed, and the theorems' claims along runs."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import builtin_dict
from formationkit.analysis.lyapunov import monitor_lyapunov, theorem_2_6, theorem_2_9, theorem_4_16, theorem_4_18
from formationkit.analysis.metrics import evaluate
from formationkit.scenarios.load import parse_scenario
from formationkit.sim.simulate import simulate
from formationkit.studies.compare import protocol_variant
from formationkit.synthesis.plan import design


def test_v1_is_the_formula_of_4_18():
    rng = np.random.default_rng(5)
    T, N, n = 4, 2, 3
    e = rng.normal(size=(T, N, n))
    Q = np.diag([1.0, 2.0, 3.0])
    sources = np.array([0, 2, 1])  # leader -> 1, 2 -> 1, 1 -> 2
    c = rng.uniform(0.5, 3.0, size=(T, 3))
    k, alpha = 2.0, 1.5
    V = theorem_4_16(e, c, sources, Q, k, alpha)
    for t in range(T):
        quad = sum(e[t, i] @ Q @ e[t, i] for i in range(N))
        links = ((c[t, 1] - alpha) ** 2 + (c[t, 2] - alpha) ** 2) / (2 * k)
        leader = (c[t, 0] - alpha) ** 2 / k
        assert V[t] == pytest.approx(quad + links + leader, rel=1e-12)


def test_v2_with_e_zero_leaves_the_coupling_term_with_alpha_5gs_over_2lambda0():
    c = np.array([[1.0, 3.0]])
    V = theorem_4_18(np.zeros((1, 2, 2)), c, np.eye(2), np.array([1.0, 2.0]), 2.0)  # alpha = 5 * 2 / 4
    assert V[0] == pytest.approx(0.5 * (1.0 * (1.0 - 2.5) ** 2 + 2.0 * (3.0 - 2.5) ** 2))


def test_q_tilde_adds_the_kinetic_energy_of_the_velocity_error():
    err = np.array([[[0.3, -0.4, 0.2]]])
    ev = np.array([[[0.5, -2.0]]])
    M = np.diag([15.0, 0.71])
    assert theorem_2_9(err, ev, 1.2, M)[0, 0] == pytest.approx(
        theorem_2_6(err, 1.2)[0, 0] + 0.5 * (15.0 * 0.25 + 0.71 * 4.0)
    )


def _monitored(v: dict, name: str):
    plan = design(parse_scenario(v, source=name))
    trajectory = simulate(plan)
    metrics = evaluate(trajectory, plan.scenario.metrics).to_dict()
    monitor_lyapunov(plan, trajectory, metrics)
    return plan, trajectory.dataset, metrics["summary"]


def test_theorem_4_16_v1_does_not_rise_along_an_edge_adaptive_run():
    v, _ = protocol_variant(builtin_dict("ch4-ex1"), "adaptive-state")  # the follower graph made undirected
    v["protocol"] = {"kind": "edge-adaptive", "c0": 0.5}
    v["simulation"] |= {"t_end": 10.0, "engine": "numpy"}
    _, ds, s = _monitored(v, "(4.11) on ch4-ex1 made undirected")
    assert s["lyapunov_4_16_nonincreasing_fraction"] == 1.0 and s["lyapunov_4_16_increase_intervals"] == []
    V = ds["lyapunov_4_16"].values
    assert V[-1] < V[0] and "1 / lambda_min" in ds["lyapunov_4_16"].attrs["long_name"]


def test_theorem_4_18_v2_does_not_rise_along_a_full_access_run():
    v, _ = protocol_variant(builtin_dict("ch4-ex1"), "full-access")
    v["simulation"] |= {"t_end": 10.0, "engine": "numpy"}
    _, ds, s = _monitored(v, "(4.25) on ch4-ex1 with every leader link")
    assert s["lyapunov_4_18_nonincreasing_fraction"] == 1.0 and s["lyapunov_4_18_largest_rise"] < 0
    assert "sqrt(2 lambda_0)" in ds["lyapunov_4_18"].attrs["long_name"]


def test_theorem_2_9_q_tilde_rises_first_where_the_command_jumps_at_the_switch():
    v = builtin_dict("ch2-uav-ugv")
    v["simulation"] |= {"t_end": 7.0}
    _, ds, s = _monitored(v, "ch2-uav-ugv, 7 s")
    switch = s["lyapunov_2_49_start"]
    assert switch == pytest.approx(4.9)
    Qt, Q = ds["lyapunov_2_49"].values[:, 1:], ds["lyapunov_2_34"].values[:, 1:]
    assert np.all(Qt >= Q) and np.isnan(ds["lyapunov_2_49"].values[:, 0]).all()
    intervals = s["lyapunov_2_49_increase_intervals"]
    largest = max(intervals, key=lambda iv: iv["rise"])
    assert switch <= largest["start"] <= switch + 0.2, largest
    assert s["lyapunov_2_49_nonincreasing_fraction"] < 1.0
