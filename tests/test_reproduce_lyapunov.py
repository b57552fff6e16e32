"""The Lyapunov monitor of Theorem 4.22 (formationkit.analysis.lyapunov): the function (4.45), the monitor's
summary on constructed signals, and the theorem's claim along ``ch4-ex1``: V_3 does not rise once tracking runs."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from formationkit.analysis.lyapunov import monitor, monitor_lyapunov, theorem_2_6, theorem_4_22


def test_v3_is_the_formula_of_4_45():
    rng = np.random.default_rng(4)
    T, N, n = 5, 3, 2
    q, c = rng.normal(size=(T, N, n)), rng.uniform(0.5, 2.0, size=(T, N))
    A = rng.normal(size=(n, n))
    Q = A @ A.T + np.eye(n)
    g, lambda0 = np.array([1.0, 2.0, 3.0]), 0.5
    delta = 5 * 3.0 / (2 * 0.5)
    V = theorem_4_22(q, c, Q, g, lambda0)
    for k in range(T):
        mu = [q[k, i] @ Q @ q[k, i] for i in range(N)]
        expected = sum(
            0.5 * g[i] * (2 * c[k, i] + mu[i]) * mu[i] + 0.5 * g[i] * (c[k, i] - delta) ** 2 for i in range(N)
        )
        assert V[k] == pytest.approx(expected, rel=1e-12)


def test_with_q_zero_only_the_coupling_term_is_left():
    c = np.full((2, 2), 1.0)
    V = theorem_4_22(np.zeros((2, 2, 3)), c, np.eye(3), np.array([2.0, 2.0]), 1.0)  # delta = 5
    assert V.tolist() == [0.5 * 2 * 16 * 2] * 2


def test_q_of_2_34():
    e = np.array([[[0.0, 0.0, 0.0], [3.0, 4.0, np.pi]]])  # (1 time, 2 robots, 3)
    Q = theorem_2_6(e, Ky=2.0)
    assert Q[0, 0] == 0.0
    assert Q[0, 1] == pytest.approx(12.5 + 2.0 / 2.0)


def test_chapter_2_runs_get_q_per_robot_over_task_2():
    import xarray as xr

    t = np.linspace(0.0, 10.0, 11)
    err = np.zeros((11, 3, 3))
    err[:, 1:, 0] = np.exp(-t)[:, None]  # both robots' e_x decays ...
    err[7, 2, 0] = 1.0  # ... but robot 2's jumps at t = 7 s
    err[:, 0, :] = np.nan  # the leader has none
    ds = xr.Dataset({"tracking_error": (("time", "agent", "error"), err)}, coords={"time": t})
    ds.attrs["mission"] = "uav-ugv"

    class Plan:
        def to_dict(self):
            return {"gains": {"Ky": 1.2, "switch_time": 2.0}}

    class Trajectory:
        dataset = ds

    metrics = {"summary": {}}
    monitor_lyapunov(Plan(), Trajectory(), metrics)
    s = metrics["summary"]
    assert s["lyapunov_2_34_start"] == 2.0
    assert s["lyapunov_2_34_increase_intervals"] == [
        {"robot": 2, "start": 6.0, "end": 7.0, "rise": pytest.approx(0.5 - 0.5 * np.exp(-12.0))}
    ]
    assert s["lyapunov_2_34_nonincreasing_fraction"] == pytest.approx(1 - 1 / 8)
    assert np.isnan(ds["lyapunov_2_34"].values[:, 0]).all()


def test_monitor_finds_the_interval_of_increase():
    t = np.linspace(0.0, 10.0, 101)
    V = np.exp(-t)
    V[50:56] += np.linspace(0.0, 0.5, 6)  # rises from t = 5.0 to 5.5
    m = monitor(t, V)
    assert len(m.increase_intervals) == 1
    iv = m.increase_intervals[0]
    assert iv["start"] == pytest.approx(5.0) and iv["end"] == pytest.approx(5.5)
    assert iv["rise"] > 0 and m.largest_rise > 0
    assert m.nonincreasing_fraction == pytest.approx(1 - 5 / 100)
    late = monitor(t, V, start=6.0)  # the bump is before the check starts
    assert late.increase_intervals == [] and late.nonincreasing_fraction == 1.0 and late.start == 6.0


@given(st.lists(st.floats(0.0, 1e3), min_size=2, max_size=40))
def test_a_non_increasing_signal_passes_and_any_rise_beyond_tolerance_is_reported(values):
    V = np.sort(np.asarray(values))[::-1]
    t = np.arange(V.size, dtype=float)
    assert monitor(t, V).nonincreasing_fraction == 1.0
    bumped = V.copy()
    bumped[-1] = bumped[-2] + 1.0  # a rise of 1 at the end, far beyond 1e-6 max|V| (|V| <= 1001)
    m = monitor(t, bumped)
    assert m.increase_intervals[-1]["end"] == t[-1] and m.nonincreasing_fraction < 1.0


def test_theorem_4_22_holds_along_example_1():
    """V_3 (4.45) along ch4-ex1 with the printed gains falls at every saved step (tracking starts at 0 s)."""
    from formationkit.analysis.metrics import evaluate
    from formationkit.scenarios.load import load_scenario
    from formationkit.sim.simulate import simulate
    from formationkit.synthesis.plan import design

    scenario = load_scenario("ch4-ex1", ['simulation.engine="numpy"'])
    plan = design(scenario)
    trajectory = simulate(plan)
    metrics = evaluate(trajectory, scenario.metrics).to_dict()
    monitor_lyapunov(plan, trajectory, metrics)
    s = metrics["summary"]
    assert s["lyapunov_4_22_nonincreasing_fraction"] == 1.0
    assert s["lyapunov_4_22_increase_intervals"] == []
    assert s["lyapunov_4_22_largest_rise"] <= s["lyapunov_4_22_tolerance"]
    V = trajectory.dataset["lyapunov_4_22"].values
    assert V.shape == trajectory.dataset["time"].shape and np.all(np.isfinite(V)) and V[0] > V[-1] > 0


@pytest.mark.parametrize("protocol", ["(4.9)", "(4.56)"])
def test_other_protocols_and_runs_without_the_terms_are_left_alone(protocol):
    class Plan:
        def to_dict(self):
            raise AssertionError("not read")

    class Trajectory:
        dataset = __import__("xarray").Dataset(attrs={"protocol": protocol})  # no w, c: nothing to evaluate

    metrics = {"summary": {}}
    monitor_lyapunov(Plan(), Trajectory(), metrics)
    assert metrics == {"summary": {}}
