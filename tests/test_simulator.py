"""The step API: a run held between steps is ``simulate``'s run, bit for bit, however it is stepped; what an
agent observes is what the channel delivered to it; a command set from outside replaces the law's."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import builtin_dict
from formationkit import Simulator, design, simulate
from formationkit.errors import SimulationError
from formationkit.scenarios.load import parse_scenario


def _plan(name: str, t_end: float, **simulation):
    d = builtin_dict(name)
    d["simulation"].update(t_end=t_end, **simulation)
    return design(parse_scenario(d, source=f"{name} (test)"))


def _same_dataset(a, b) -> None:
    assert list(a.data_vars) == list(b.data_vars)
    for name in a.data_vars:
        x, y = a[name].values, b[name].values
        assert np.array_equal(x, y, equal_nan=x.dtype.kind == "f"), name
    assert a.attrs == b.attrs


# chapter 4 on the kernel (its histories carried across the cuts with delays) and on NumPy (a delayed network),
# chapters 3 and 2 on NumPy
CASES = [
    ("ch4-ex1", 3.0, {}),
    ("double-integrator-delays", 2.0, {}),
    ("double-integrator-delays", 2.0, {"engine": "numpy"}),
    ("ch3-ex1", 2.0, {}),
    ("ch2-uav-ugv", 1.0, {}),
]


@pytest.mark.parametrize(
    ("name", "t_end", "simulation"), CASES, ids=[c[0] + "".join(f"-{v}" for v in c[2].values()) for c in CASES]
)
def test_stepping_in_uneven_chunks_gives_simulate_bit_for_bit(name, t_end, simulation):
    plan = _plan(name, t_end, **simulation)
    reference = simulate(plan)
    sim = Simulator(plan)
    sizes = np.random.default_rng(7).integers(1, 60, size=10_000)
    taken = [sim.step(int(n)) for n in sizes[:1]]
    for n in sizes[1:]:
        if sim.done:
            break
        taken.append(sim.step(int(n)))
    assert sim.done and sum(taken) == plan.settings.n_steps == sim.k
    assert sim.t == pytest.approx(plan.settings.t_end)
    assert sim.status == reference.status
    _same_dataset(sim.trajectory().dataset, reference.dataset)


def test_the_engine_is_the_one_simulate_uses():
    assert Simulator(_plan("ch4-ex1", 0.1)).engine.value == "compiled"
    assert Simulator(_plan("ch4-ex1", 0.1), engine="numpy").engine.value == "numpy"
    assert Simulator(_plan("ch3-ex1", 0.1)).engine.value == "numpy"


def test_a_partial_trajectory_holds_the_saved_times_up_to_the_last_step():
    plan = _plan("ch4-ex1", 2.0)  # save_every 0.05 s (10 steps of 5 ms)
    sim = Simulator(plan, engine="numpy")
    with pytest.raises(SimulationError, match="take a step first"):
        sim.trajectory()
    sim.step(25)  # steps 0..24 began: saves at steps 0, 10, 20
    ds = sim.trajectory().dataset
    np.testing.assert_array_equal(ds.time.values, plan.settings.save_times[:3])
    full = simulate(plan).dataset
    np.testing.assert_array_equal(ds.x.values, full.x.values[:3])


def test_the_state_is_read_only_and_is_the_run_state():
    sim = Simulator(_plan("ch4-ex1", 1.0), engine="numpy")
    sim.step(3)
    with pytest.raises(ValueError):
        sim.state[0] = 1.0
    assert sim.state.shape == (sim.runtime.size,)


def test_an_observation_is_what_the_in_neighbours_sent():
    """Chapter 3 on a perfect network: robot i hears exactly its k nearest others, at their positions at the
    step's start, and nothing from anyone else."""
    plan = _plan("ch3-ex1", 1.0)
    sim2 = Simulator(plan)
    sim2.step(4)
    positions = sim2.state.reshape(3, -1).copy()  # holonomic robots: the state is their positions (3, N)
    sim2.step(1)
    for i in (1, 2, 3):
        obs = sim2.observation(i)
        assert obs.agent == i and obs.t == pytest.approx(4 * plan.settings.dt)
        (heard,) = obs.heard.values()
        robots = sorted(j for j in heard if j > 0)
        others = [j for j in (1, 2, 3) if j != i]
        distance = {j: np.linalg.norm(positions[:, j - 1] - positions[:, i - 1]) for j in others}
        nearest = sorted(sorted(others, key=distance.get)[: plan.law.neighbours])
        assert robots == nearest
        for j in robots:
            np.testing.assert_array_equal(heard[j], positions[:, j - 1])
        assert all(obs.delivered.values())


def test_a_command_set_from_outside_replaces_the_law():
    """Follower 1 of ch4-ex1 commanded u = 0 moves as x' = A x: one RK4 step of it, to rounding."""
    plan = _plan("ch4-ex1", 1.0)
    sim = Simulator(plan, engine="numpy")
    sim.step(40)
    x = sim.state[: 3 * 9].reshape(3, 9)[:, 1].copy()
    sim.set_command(1, [0.0, 0.0])
    sim.step(1)
    A, dt = plan.design.agent.A, plan.settings.dt
    k1 = A @ x
    k2 = A @ (x + dt / 2 * k1)
    k3 = A @ (x + dt / 2 * k2)
    k4 = A @ (x + dt * k3)
    expected = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    np.testing.assert_allclose(sim.state[: 3 * 9].reshape(3, 9)[:, 1], expected, rtol=0, atol=1e-13)
    sim.set_command(1, None)  # the law again: the recorded input of the next step is the protocol's
    sim.step(30)
    u = sim.trajectory().dataset.u.values
    assert np.any(u[-1, 1] != 0.0)


def test_bad_requests_are_refused_clearly():
    sim = Simulator(_plan("ch4-ex1", 0.2))
    with pytest.raises(SimulationError, match="engine='numpy'"):
        sim.observation(1)
    with pytest.raises(SimulationError, match="engine='numpy'"):
        sim.set_command(1, [0, 0])
    sim = Simulator(_plan("ch4-ex1", 0.2), engine="numpy")
    with pytest.raises(SimulationError, match="no step"):
        sim.observation(1)
    sim.step()
    with pytest.raises(ValueError, match=r"agent = 9: expected a follower, an integer in 1\.\.8"):
        sim.observation(9)
    with pytest.raises(ValueError, match="expected 2 finite numbers"):
        sim.set_command(2, [1.0, np.nan])
    with pytest.raises(ValueError, match="n = -1"):
        sim.step(-1)
    with pytest.raises(SimulationError, match="cannot be set"):
        Simulator(_plan("ch2-uav-ugv", 0.1)).set_command(1, [0.0, 0.0])
    with pytest.raises(SimulationError, match="adaptive"):
        Simulator(_plan("ch4-ex1", 0.2, integrator="adaptive"))


def test_an_observation_says_which_links_lost_their_message():
    """Under loss, the links that delivered this step are the channel's draw, for a law that reads only sums."""
    d = builtin_dict("ch4-ex1")
    d["simulation"]["t_end"] = 0.5
    d["network"] = {"loss": {"probability": 0.5}}
    plan = design(parse_scenario(d, source="lossy ch4-ex1 (test)"))
    sim = Simulator(plan)
    lost = 0
    for _ in range(20):
        sim.step()
        mask = sim.runtime.channel.loss.mask
        links = sim.runtime.channel.links
        for i in range(1, 9):
            into = np.flatnonzero(links.dst == i)
            obs = sim.observation(i)
            assert obs.delivered == {int(links.src[e]): bool(mask[e]) for e in into}
            lost += sum(not v for v in obs.delivered.values())
    assert lost > 0
