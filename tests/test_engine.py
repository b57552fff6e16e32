"""The integration engine: convergence order, recording, divergence status, adaptive scheme."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import expm

from formationkit.analysis.metrics import evaluate
from formationkit.errors import ScenarioError, SimulationError
from formationkit.scenarios.load import parse_scenario
from formationkit.sim.integrators import euler_step, rk4_step
from formationkit.sim.runtime import Evaluation
from formationkit.sim.simulate import simulate
from formationkit.synthesis.plan import design
from formationkit.synthesis.specs import SimulationSettings


class _Linear:
    """A linear test ODE X' = M X in the engine's evaluation interface."""

    def __init__(self, M):
        self.M = M

    def __call__(self, t, X, held=None):
        return Evaluation(self.M @ X, None, None, held, None)


@pytest.mark.parametrize("step, order", [(rk4_step, 4), (euler_step, 1)])
def test_integrators_converge_at_their_order_against_expm(step, order):
    M = np.array([[0.0, 1.0, 0.0], [-2.0, -0.3, 1.0], [0.0, -1.0, -0.5]])
    f = _Linear(M)
    X0 = np.array([1.0, -0.5, 0.25])
    exact = expm(M * 2.0) @ X0
    errors = []
    for n in (40, 80, 160):
        dt, X = 2.0 / n, X0.copy()
        for k in range(n):
            X = step(f, k * dt, X, (k + 1) * dt, f(k * dt, X))
        errors.append(np.linalg.norm(X - exact))
    rates = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all(np.abs(rates - order) < 0.15), rates


def _ex1(ex1_dict, **simulation):
    ex1_dict["simulation"] |= simulation
    return design(parse_scenario(ex1_dict, source="test"))


def test_leader_follows_the_matrix_exponential_through_the_engine(ex1_dict):
    """x_0(t) = expm(A t) x_0(0) (u_0 = 0): the recorded leader state, to RK4 accuracy."""
    plan = _ex1(ex1_dict, t_end=4.0, dt=0.01, save_every=0.5)
    ds = simulate(plan).dataset
    A = plan.design.agent.A
    x00 = np.asarray(plan.scenario.leader.x0)
    for t, x0 in zip(ds.time.values, ds.x.values[:, 0, :]):
        assert np.allclose(x0, expm(A * t) @ x00, rtol=0, atol=1e-9)


def test_recording_happens_at_the_save_interval(ex1_dict):
    plan = _ex1(ex1_dict, t_end=2.0, dt=0.01, save_every=0.25)
    ds = simulate(plan).dataset
    assert np.allclose(ds.time.values, np.arange(9) * 0.25)
    links = len(ex1_dict["graph"]["edges"])  # link_state (time, link): one column per edge of the graph
    assert ds.sizes == {"time": 9, "agent": 9, "component": 3, "output": 2, "input": 2, "link": links}


def test_divergence_is_reported_with_time_agent_and_hint(ex1_dict):
    plan = _ex1(ex1_dict, t_end=20.0, dt=0.5, save_every=0.5)
    tr = simulate(plan)
    st = tr.status
    assert st.status.value == "diverged"
    assert 0 < st.time <= 20.0 and 1 <= st.agent <= 8
    assert "dt" in st.message and "adaptive" in st.message
    ds = tr.dataset
    assert ds.time.values[-1] < st.time
    assert np.all(np.isfinite(ds.x.values))
    assert ds.attrs["status"] == "diverged"
    assert evaluate(tr).summary["coupling_settled"] is False


def test_adaptive_integrator_agrees_with_fine_rk4(ex1_dict):
    fixed = simulate(_ex1(dict(ex1_dict), t_end=6.0, dt=0.002, save_every=0.5)).dataset
    ex1_dict["simulation"] |= {"integrator": "adaptive", "rtol": 1e-9, "atol": 1e-11}
    adaptive = simulate(_ex1(ex1_dict, t_end=6.0, dt=0.01, save_every=0.5)).dataset
    assert np.allclose(adaptive.time.values, fixed.time.values)
    assert np.max(np.abs(adaptive.x.values - fixed.x.values)) < 1e-6


def test_adaptive_integrator_refuses_discontinuous_protocol():
    from conftest import builtin_dict

    d = builtin_dict("double-integrator-leader-input")
    d["simulation"] |= {"integrator": "adaptive", "t_end": 1.0}
    plan = design(parse_scenario(d, source="test"))
    with pytest.raises(SimulationError, match="boundary-layer"):
        simulate(plan)


@pytest.mark.parametrize(
    "kwargs, fragment",
    [
        ({"t_end": 1.0, "dt": 0.3, "save_every": 0.3}, "not a multiple of dt"),
        ({"t_end": 1.0, "dt": 0.1, "save_every": 0.15}, "save_every"),
        ({"t_end": 1.0, "dt": 2.0, "save_every": 2.0}, "dt <= t_end"),
    ],
)
def test_settings_refuse_inconsistent_times(kwargs, fragment):
    with pytest.raises(SimulationError, match=fragment):
        SimulationSettings(**kwargs)


def test_scenario_time_errors_are_scenario_errors(ex1_dict):
    ex1_dict["simulation"] |= {"dt": 0.3}
    with pytest.raises(ScenarioError, match="not a multiple of dt"):
        design(parse_scenario(ex1_dict, source="test"))


def test_explicit_initial_states(ex1_dict):
    states = [[float(i), -float(i), 0.5] for i in range(1, 9)]
    ex1_dict["initial"]["x"] = states
    plan = _ex1(ex1_dict, t_end=0.1, dt=0.01, save_every=0.1)
    ds = simulate(plan).dataset
    assert np.array_equal(ds.x.values[0, 1:, :], np.array(states))
    ex1_dict["initial"]["x"] = states[:-1]
    with pytest.raises(ScenarioError, match="initial.x"):
        design(parse_scenario(ex1_dict, source="test"))


def test_moving_average_is_scipy_uniform_filter_bit_for_bit():
    """``chattering_index`` smooths without importing scipy.ndimage, with its arithmetic (the goldens' metrics)."""
    from scipy.ndimage import uniform_filter1d

    from formationkit.analysis.metrics import moving_average

    rng = np.random.default_rng(7)
    for trial in range(200):
        T = int(rng.integers(3, 3000 if trial % 10 == 0 else 300))
        width = max(3, int(rng.integers(1, 2 * T if trial % 5 == 0 else 60)) | 1)  # wider than the run too
        u = rng.normal(size=(T, int(rng.integers(1, 9)), int(rng.integers(1, 4)))) * 10 ** rng.uniform(-8, 8)
        if trial % 3 == 0:
            u = np.cumsum(u, axis=0)
        if trial % 7 == 0:
            u[rng.integers(T)] = np.nan
        expected = uniform_filter1d(u, size=width, axis=0, mode="nearest")
        assert np.array_equal(moving_average(u, width), expected, equal_nan=True), (T, width)


def test_chattering_index_separates_switching_from_smooth_inputs():
    from formationkit.analysis.metrics import chattering_index

    t = np.arange(0, 10, 0.01)
    smooth = np.stack([np.sin(t), 5 * np.exp(-t)], axis=-1)[:, None, :]  # (T, 1, 2)
    chatter = smooth + 0.05 * np.sign(np.sin(np.pi * t / 0.01 + 0.5))[:, None, None]
    assert chattering_index(t, smooth) < 0.05
    assert chattering_index(t, chatter) > 5.0


def test_t_end_is_recorded_even_off_the_save_grid(ex1_dict):
    plan = _ex1(ex1_dict, t_end=1.0, dt=0.01, save_every=0.3)
    ds = simulate(plan).dataset
    assert np.allclose(ds.time.values, [0.0, 0.3, 0.6, 0.9, 1.0])
