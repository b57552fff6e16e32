"""``[network]`` in chapters 2 and 3: the leader's broadcast and the neighbours' positions on the one channel.

Facts: a channel whose effects are all idle changes nothing, bit for bit; a delay of ``tau`` delivers exactly what
was sent ``tau`` earlier (``tau`` a whole number of saved times, so both sides are recorded); a link that loses
every message leaves its receiver with the first one; what a chapter does not support is refused by name.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from formationkit import design, load_scenario, simulate
from formationkit.cli import app
from formationkit.errors import ScenarioError
from formationkit.network.links import LinkState
from formationkit.sim.engine import integrate
from formationkit.sim.simulate import build_runtime

# chapter 2 past its switch (4.9 s), chapter 3 for a few seconds of deployment
CH2 = ("ch2-uav-ugv", ["simulation.t_end=6.0"])
CH3 = ("ch3-ex1", ["simulation.t_end=3.0"])
IDLE = ["network.output_delay=[{start = 0.0, delay = 0.0}]", "network.loss={probability = 0.0}"]
NOTHING_DELIVERED = (
    'network.loss={model = "gilbert-elliott", p_good_to_bad = 1.0, p_bad_to_good = 0.0, loss_good = 0.0, '
    "loss_bad = 1.0}"
)


def _run(name: str, overrides: list[str]):
    plan = design(load_scenario(name, overrides))
    runtime, X0 = build_runtime(plan)
    return plan, runtime, integrate(runtime, X0, plan.settings)  # runtime.mission: the chapter's closed loop


@pytest.mark.parametrize(("name", "overrides"), [CH2, CH3], ids=["chapter-2", "chapter-3"])
def test_an_idle_network_changes_nothing_bit_for_bit(name, overrides):
    perfect = simulate(design(load_scenario(name, overrides))).dataset
    idle = simulate(design(load_scenario(name, [*overrides, *IDLE]))).dataset
    assert set(perfect.data_vars) == set(idle.data_vars)
    for var in perfect.data_vars:
        assert np.array_equal(perfect[var].values, idle[var].values, equal_nan=True), var


@pytest.mark.parametrize(("name", "overrides"), [CH2, CH3], ids=["chapter-2", "chapter-3"])
def test_a_delay_or_a_loss_changes_the_run(name, overrides):
    perfect = simulate(design(load_scenario(name, overrides))).dataset
    for network in (["network.output_delay=[{start = 0.0, delay = 0.1}]"], ["network.loss={probability = 0.3}"]):
        ds = simulate(design(load_scenario(name, [*overrides, *network]))).dataset
        assert not np.array_equal(perfect["position"].values, ds["position"].values), network
        flag = LinkState.DELAYED if "delay" in network[0] else LinkState.LOSSY
        assert (ds["link_state"].values & flag).all(), "every link in force carries the effect in the record"


def test_chapter_2_robots_hear_the_leaders_broadcast_tau_late():
    """The message a robot acts on at a saved time is the leader's broadcast ``tau`` earlier, stamp included."""
    tau = 0.2  # four saved times (save_every = 0.05 s)
    plan, runtime, rec = _run(CH2[0], [*CH2[1], f"network.output_delay=[{{start = 0.0, delay = {tau}}}]"])
    N, lag = runtime.mission.N, round(tau / plan.settings.save_every)
    for k in range(lag, rec.times.size, 7):
        t, heard = rec.times[k], rec.heard[k]
        messages, stamps = heard[: 9 * N].reshape(9, N), heard[9 * N : 10 * N]
        sent = runtime.mission.broadcast(float(rec.times[k - lag]), rec.states[k - lag], runtime.step)
        np.testing.assert_allclose(stamps, t - tau, rtol=0, atol=1e-12)
        for j in range(N):  # interpolated at a committed step start: exact to the weight's rounding
            np.testing.assert_allclose(messages[:, j], sent, rtol=1e-9, atol=1e-9)


def test_chapter_3_robots_hear_their_neighbours_positions_tau_late():
    """Robot i's neighbours at a saved time are its nearest then; what it holds of them is where they were
    ``tau`` earlier."""
    from formationkit.graphs import nearest_neighbours

    tau = 0.1  # two saved times
    plan, runtime, rec = _run(CH3[0], [*CH3[1], f"network.output_delay=[{{start = 0.0, delay = {tau}}}]"])
    N, k_nb, lag = runtime.mission.N, plan.law.neighbours, round(tau / plan.settings.save_every)
    for k in range(lag, rec.times.size, 5):
        heard = rec.heard[k][3 * N :].reshape(3, N, k_nb)
        earlier, now = runtime.mission.views(rec.states[k - lag])[1], runtime.mission.views(rec.states[k])[1]
        np.testing.assert_allclose(heard, earlier[:, nearest_neighbours(now, k_nb)], rtol=1e-9, atol=1e-9)
        assert not np.allclose(earlier, now, rtol=0, atol=1e-3), "the robots move, so the delay is visible"


def test_a_link_that_loses_everything_leaves_the_first_message():
    plan, runtime, rec = _run(CH2[0], [*CH2[1], NOTHING_DELIVERED])
    N = runtime.mission.N
    stamps = rec.heard[:, 9 * N : 10 * N]
    assert np.array_equal(stamps, np.zeros_like(stamps)), "every robot acts on the message of t = 0"
    plan, runtime, rec = _run(CH3[0], [*CH3[1], NOTHING_DELIVERED])
    N, k_nb = runtime.mission.N, plan.law.neighbours
    first = runtime.mission.views(rec.states[0])[1]
    for heard in rec.heard[1:]:
        positions = heard[3 * N :].reshape(3, N, k_nb)
        for i in range(N):
            for slot in range(k_nb):
                assert np.linalg.norm(first - positions[:, i, slot : slot + 1], axis=0).min() == 0.0


@pytest.mark.parametrize(
    ("name", "override", "fragment"),
    [
        ("ch2-uav-ugv", "network.range={radius = 5.0}", "network.range: chapter 2's robots hear the leader"),
        ("ch2-uav-ugv", "network.noise={std = 0.1}", "network.noise: network.noise is noise on measured outputs"),
        ("ch2-uav-ugv", "network.input_delay=[{start = 0.0, delay = 0.1}]", "network.input_delay:"),
        ("ch3-ex1", "network.range={radius = 5.0}", "network.range: chapter 3's links follow the k nearest"),
        ("ch3-ex1", "network.faults=[{time = 1.0, agent = 2}]", "network.faults: faults are not supported"),
        ("ch3-ex1", 'network.loss={probability = 0.1, links = "leader"}', "network.loss.links = 'leader'"),
    ],
)
def test_what_a_chapter_does_not_support_is_refused_by_name(name, override, fragment):
    with pytest.raises(ScenarioError, match="^" + fragment.replace("(", r"\(").replace(")", r"\)")):
        design(load_scenario(name, [override]))


@pytest.mark.parametrize("name", ["ch2-lossy-broadcast", "ch3-lossy-neighbours"])
def test_the_lossy_builtins_run_through_the_cli(name, tmp_path):
    out = tmp_path / "run"
    result = CliRunner().invoke(app, ["run", name, "-o", str(out), "--no-figures", "--set", "simulation.t_end=3.0"])
    assert result.exit_code == 0, result.output
    metrics = json.loads((out / "metrics.json").read_text())
    network = metrics["network"]
    assert 0.5 < network["delivered_fraction"] < 1.0, network
    assert metrics["mission"] in ("uav-ugv", "space-curve")
