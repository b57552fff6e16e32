"""The imperfect network: schedules, delays, loss, faults, noise and the exchange accounting."""

from __future__ import annotations

import numpy as np
import pytest
import xarray as xr

from conftest import builtin_dict
from formationkit.analysis.metrics import evaluate
from formationkit.errors import AssumptionError, ScenarioError
from formationkit.network.history import History
from formationkit.network.spec import NetworkSpec
from formationkit.scenarios.load import parse_scenario
from formationkit.sim.engine import integrate
from formationkit.sim.simulate import build_runtime, simulate
from formationkit.synthesis.plan import design


def _plan(d):
    return design(parse_scenario(d, source="test"))


def _short_ex1(t_end=2.0):
    d = builtin_dict("ch4-ex1")
    # the NumPy engine for every run here: a plain ch4-ex1 would otherwise run on the compiled kernel, which
    # agrees with the reference to rounding (tests/test_compiled.py), and these tests compare runs bit for bit
    d["simulation"] |= {"t_end": t_end, "engine": "numpy"}
    return d


def _edges(d):
    return d["graph"]["edges"]


# ---------------------------------------------------------------------- exactness
def _without_key(ds):
    """The dataset without its plan key (the scenarios differ in their [network] table, the runs must not)."""
    out = ds.copy()
    out.attrs.pop("plan_key")
    return out


@pytest.mark.parametrize(
    "network",
    [
        {},
        {"output_delay": [{"start": 0.0, "delay": 0.0}], "input_delay": [{"start": 0.0, "delay": 0}]},
        {"loss": {"probability": 0.0}, "noise": {"std": 0.0}},
    ],
)
def test_a_perfect_network_table_changes_nothing_bit_for_bit(network):
    plain = simulate(_plan(_short_ex1())).dataset
    d = _short_ex1()
    d["network"] = network
    with_table = simulate(_plan(d)).dataset
    xr.testing.assert_identical(_without_key(plain), _without_key(with_table))


def test_a_schedule_of_the_same_graph_changes_nothing_bit_for_bit():
    plain = simulate(_plan(_short_ex1())).dataset
    d = _short_ex1()
    d["network"] = {"schedule": [{"start": 0.0, "end": 1.0, "edges": _edges(d)}, {"start": 1.0, "edges": _edges(d)}]}
    xr.testing.assert_identical(_without_key(plain), _without_key(simulate(_plan(d)).dataset))


# ---------------------------------------------------------------------- switching
def test_switching_among_spanning_trees_still_converges():
    d = builtin_dict("ch4-ex1")
    alt = [[0, 1], [1, 3], [3, 2], [2, 4], [4, 5], [5, 6], [6, 7], [7, 8], [8, 6], [1, 5]]
    d["network"] = {
        "schedule": [
            {"start": 0.0, "end": 5.0, "edges": _edges(d)},
            {"start": 5.0, "end": 10.0, "edges": alt},
            {"start": 10.0, "edges": _edges(d)},
        ]
    }
    d["simulation"]["t_end"] = 25.0
    tr = simulate(_plan(d))
    m = evaluate(tr)
    assert m.network["topology_switches"] == 2
    assert m.network["no_spanning_tree_intervals"] == []
    assert m.summary["output_error_final_max"] < 1e-3


def test_interval_without_spanning_tree_is_reported_exactly():
    d = _short_ex1(6.0)
    cut = [e for e in _edges(d) if e[1] not in (3, 5)]
    d["network"] = {
        "schedule": [
            {"start": 0.0, "end": 2.0, "edges": _edges(d)},
            {"start": 2.0, "end": 4.0, "edges": cut},
            {"start": 4.0, "edges": _edges(d)},
        ]
    }
    plan = _plan(d)
    # 3 and 5 hear nobody; the cycle 6 -> 7 -> 8 -> 6 is fed only by 5, so it is cut off too
    expected = [{"start": 2.0, "end": 4.0, "cut_off": [3, 5, 6, 7, 8]}]
    # before the run (check) ...
    assert [c.to_dict() for c in plan.design.diagnostics.no_spanning_tree] == expected
    assert any("followers [3, 5, 6, 7, 8] are cut off" in w for w in plan.design.diagnostics.warnings)
    # ... and after it (metrics.json)
    m = evaluate(simulate(plan))
    assert m.to_dict()["network"]["no_spanning_tree_intervals"] == expected


def test_agent_failure_and_link_cut_are_reported():
    d = _short_ex1(3.0)
    d["network"] = {"faults": [{"time": 1.0, "agent": 4}, {"time": 2.0, "link": [0, 1]}]}
    plan = _plan(d)
    got = [c.to_dict() for c in plan.design.diagnostics.no_spanning_tree]
    # agent 4 feeds 5 (and 5 feeds 6, 7, 8 only through the ring): from 1 s, 5..8 are cut off;
    # 3 -> 5 keeps 5 reachable in the ch4-ex1 graph, so compute the expectation from the graph itself
    from formationkit.graphs import Topology

    after_fail = Topology.from_edges(8, [e for e in _edges(d) if e[0] != 4])
    after_cut = Topology.from_edges(8, [e for e in _edges(d) if e[0] != 4 and (e[0], e[1]) != (0, 1)])
    expected = []
    if after_fail.unreachable:
        expected.append({"start": 1.0, "end": 2.0, "cut_off": list(after_fail.unreachable)})
    expected.append({"start": 2.0, "end": 3.0, "cut_off": list(after_cut.unreachable)})
    assert after_cut.unreachable == tuple(range(1, 9))
    assert got == expected


def test_distance_links_form_and_break_with_hysteresis():
    d = _short_ex1(1.0)
    d["network"] = {"range": {"radius": 12.0, "hysteresis": 1.0}}
    channel = build_runtime(_plan(d))[0].channel
    y = np.zeros((2, 9))
    y[0] = np.arange(9) * 100.0  # everyone far apart ...
    y[0, 2] = y[0, 1] + 12.5  # ... but 1 and 2 within radius + hysteresis, outside radius
    assert (1, 2) not in set(zip(channel.rule.at(0.0, y).sources, channel.rule.at(0.0, y).targets))
    y[0, 2] = y[0, 1] + 11.0  # within radius: the link forms (both ways)
    links = set(zip(*(a.tolist() for a in (channel.rule.at(0.0, y).sources, channel.rule.at(0.0, y).targets))))
    assert {(1, 2), (2, 1)} <= links
    y[0, 2] = y[0, 1] + 12.5  # back in the hysteresis band: the link stays
    topo = channel.rule.at(0.0, y)
    assert (1, 2) in set(zip(topo.sources.tolist(), topo.targets.tolist()))
    y[0, 2] = y[0, 1] + 13.5  # beyond radius + hysteresis: it breaks
    topo = channel.rule.at(0.0, y)
    assert (1, 2) not in set(zip(topo.sources.tolist(), topo.targets.tolist()))


def test_distance_links_run_and_report():
    d = builtin_dict("ch4-ex1")
    d["simulation"] |= {"t_end": 2.0}
    d["network"] = {"range": {"radius": 3.0, "hysteresis": 0.3}}
    tr = simulate(_plan(d))
    assert tr.status.status.value == "finished"
    assert tr.network["topology_switches"] >= 1
    for c in tr.network["no_spanning_tree_intervals"]:
        assert c["cut_off"] and 0 <= c["start"] < (c["end"] or 2.0) <= 2.0


# ---------------------------------------------------------------------- delays
def test_history_interpolates_the_past():
    h = History((2,), horizon=1.0, dt=0.1)
    for k in range(30):
        t = 0.1 * k
        h.commit(t, np.array([np.sin(t), 2 * t]))
    now = 2.9
    for tau in (0.05, 0.25, 0.73):
        got = h.at(now - tau, now, np.array([np.sin(now), 2 * now]))
        assert got[1] == pytest.approx(2 * (now - tau), abs=1e-12)  # linear: exact
        assert got[0] == pytest.approx(np.sin(now - tau), abs=2e-3)  # to interpolation accuracy


def test_a_delayed_message_is_the_senders_output_tau_earlier():
    """With a delay, what agent 2 receives from agent 1 equals agent 1's message tau seconds earlier."""
    d = _short_ex1(2.0)
    tau = 0.23  # not a multiple of dt = 0.005
    d["network"] = {"output_delay": [{"start": 0.0, "delay": tau}]}
    plan = _plan(d)
    loop, X = build_runtime(plan, np.random.default_rng(0))
    dt = plan.settings.dt
    sent_log = []
    from formationkit.sim.integrators import rk4_step

    for k in range(200):
        t = k * dt
        loop.begin_step(t, X)
        first = loop.derivative(t, X)
        h, _ = loop.mission.references(t)
        x, z = loop.mission.formation_states(X), loop.law_states(X)
        from formationkit.protocols.base import Measurements

        own = Measurements(loop.mission.agent.output(x), h, None, None)
        sent_log.append((t, loop.protocol.transmit(own, z)["s"].copy()))
        X = rk4_step(loop.derivative, t, X, (k + 1) * dt, first)
    # the channel's delayed copy at the last step, against the log
    t_now, s_now = sent_log[-1]
    delayed = loop.channel.output_delay._histories["s"].at(t_now - tau, t_now, s_now)
    times = np.array([t for t, _ in sent_log])
    values = np.stack([s for _, s in sent_log])
    expected = np.array(
        [
            [np.interp(t_now - tau, times, values[:, r, c]) for c in range(values.shape[2])]
            for r in range(values.shape[1])
        ]
    )
    np.testing.assert_allclose(delayed, expected, atol=1e-12)
    assert not np.allclose(delayed, s_now)


def test_input_delay_degrades_and_large_delays_destabilise():
    def final_error(delay):
        d = builtin_dict("ch4-ex1")
        d["simulation"]["t_end"] = 15.0
        if delay:
            d["network"] = {"input_delay": [{"start": 0.0, "delay": delay}]}
        tr = simulate(_plan(d))
        return tr.status.status.value, evaluate(tr).summary["output_error_final_max"]

    status0, e0 = final_error(0.0)
    status1, e1 = final_error(0.02)
    status2, e2 = final_error(0.6)
    assert status0 == status1 == "finished"
    assert e1 > e0
    assert status2 == "diverged" or e2 > 1.0


# ---------------------------------------------------------------------- loss
def test_losing_every_leader_packet_cuts_followers_off_without_crashing():
    d = _short_ex1(2.0)
    d["network"] = {"loss": {"probability": 1.0, "links": "leader"}}
    tr = simulate(_plan(d))
    assert tr.status.status.value == "finished"
    assert tr.network["delivered_fraction"] < 1.0
    # only follower 1 hears the leader in ch4-ex1: with its leader link dead, everybody is cut off
    assert tr.network["cut_off_by_loss"] == list(range(1, 9))
    assert np.all(np.isfinite(tr.dataset["x"].values))


def test_no_loss_cuts_nobody_off():
    d = _short_ex1(1.0)
    d["network"] = {"loss": {"probability": 0.2}}
    assert simulate(_plan(d)).network["cut_off_by_loss"] == []


def test_loss_is_seeded_and_counted():
    d = _short_ex1(1.0)
    d["network"] = {"loss": {"probability": 0.3}}
    plan = _plan(d)
    a, b = simulate(plan), simulate(plan)
    xr.testing.assert_identical(a.dataset, b.dataset)
    frac = a.network["delivered_fraction"]
    assert 0.6 < frac < 0.8  # ~0.7 over 200 steps x 11 links


def test_gilbert_elliott_bursts_lose_packets():
    d = _short_ex1(1.0)
    d["network"] = {
        "loss": {
            "model": "gilbert-elliott",
            "p_good_to_bad": 0.2,
            "p_bad_to_good": 0.3,
            "loss_good": 0.0,
            "loss_bad": 1.0,
        }
    }
    tr = simulate(_plan(d))
    # stationary probability of the bad state: 0.2 / (0.2 + 0.3) = 0.4
    assert 0.45 < tr.network["delivered_fraction"] < 0.75


# ---------------------------------------------------------------------- accounting
@pytest.mark.parametrize("kind, floats", [("observer", 2), ("observer-leader-input", 2 + 3)])
def test_byte_counts_match_the_declared_messages(kind, floats):
    d = _short_ex1(1.0)
    d["protocol"] = {"kind": kind, "c0": 1.0} | ({"alpha": 0.1} if kind != "observer" else {})
    d["network"] = {"loss": {"probability": 0.0}}
    plan = _plan(d)
    tr = simulate(plan)
    steps = plan.settings.n_steps
    assert tr.network["floats_sent_per_agent_step"] == floats
    assert tr.network["bytes_sent_per_agent_per_s"] == pytest.approx(floats * 8 / plan.settings.dt)
    d["network"] = {"loss": {"probability": 0.5}}
    plan = _plan(d)
    loop, X0 = build_runtime(plan)
    integrate(loop, X0, plan.settings)
    channel = loop.channel
    assert channel.floats_sent == floats * plan.topology.n_nodes * (steps + 0)
    assert channel.link_steps == plan.topology.n_edges * steps


# ---------------------------------------------------------------------- bad input
@pytest.mark.parametrize(
    "network, error, fragment",
    [
        ({"output_delay": [{"start": 0.0, "delay": -0.1}]}, ScenarioError, "negative"),
        ({"loss": {"probability": 1.5}}, ScenarioError, "network.loss.probability"),
        ({"loss": {"probability": -0.1}}, ScenarioError, "network.loss.probability"),
        (
            {"schedule": [{"start": 0.0, "end": 5.0, "edges": [[0, 1]]}, {"start": 3.0, "edges": [[0, 1]]}]},
            ScenarioError,
            "overlap",
        ),
        ({"schedule": [{"start": 1.0, "edges": [[0, 1]]}]}, ScenarioError, "must start at 0"),
        (
            {"schedule": [{"start": 0.0, "end": 5.0, "edges": [[0, 1]]}, {"start": 6.0, "edges": [[0, 1]]}]},
            ScenarioError,
            "gap",
        ),
        ({"schedule": [{"start": 0.0, "edges": [[0, 1], [1, 12]]}]}, ScenarioError, "outside 0..8"),
        ({"faults": [{"time": 1.0, "agent": 42}]}, ScenarioError, "network.faults[0]"),
        ({"faults": [{"time": 1.0}]}, ScenarioError, "exactly one of link"),
    ],
)
def test_bad_network_input_is_refused_before_simulating(network, error, fragment):
    d = _short_ex1(1.0)
    d["network"] = network
    with pytest.raises(error) as info:
        _plan(d)
    assert fragment in str(info.value)


def test_edge_adaptive_protocol_refuses_a_switching_topology():
    d = _short_ex1(1.0)
    edges = (
        [[0, 1, 1.0]]
        + [[i, j, 1.0] for i in range(1, 9) for j in (i % 8 + 1,)]
        + [[j, i, 1.0] for i in range(1, 9) for j in (i % 8 + 1,)]
    )
    d["graph"]["edges"] = edges
    d["protocol"] = {"kind": "edge-adaptive", "c0": 0.5}
    d["network"] = {"schedule": [{"start": 0.0, "end": 0.5, "edges": edges}, {"start": 0.5, "edges": edges[:-1]}]}
    with pytest.raises(AssumptionError, match="time-varying topology"):
        _plan(d)


def test_full_access_refuses_a_time_varying_network():
    d = _short_ex1(1.0)
    d["graph"]["edges"] += [[0, i, 1.0] for i in range(2, 9)]
    d["protocol"] = {"kind": "full-access", "c0": 0.5}
    d["network"] = {"faults": [{"time": 0.5, "link": [0, 6]}]}
    with pytest.raises(AssumptionError, match="hear the leader at all times"):
        _plan(d)


def test_a_fault_on_a_missing_link_is_refused():
    d = _short_ex1(1.0)
    d["network"] = {"faults": [{"time": 0.5, "link": [8, 1]}]}
    with pytest.raises(ScenarioError, match=r"network.faults\[0\].link = \[8, 1\]"):
        _plan(d)


def test_a_schedule_that_ends_before_t_end_is_refused():
    d = _short_ex1(2.0)
    d["network"] = {"schedule": [{"start": 0.0, "end": 1.0, "edges": _edges(d)}]}
    with pytest.raises(ScenarioError, match="before simulation.t_end"):
        _plan(d)


def test_gilbert_elliott_state_survives_topology_switches():
    from formationkit.graphs import Topology
    from formationkit.network.channel import NetworkChannel
    from formationkit.network.rules import ScheduledLinks

    d = _short_ex1(1.0)
    d["network"] = {
        "loss": {
            "model": "gilbert-elliott",
            "p_good_to_bad": 1.0,
            "p_bad_to_good": 0.0,
            "loss_good": 0.0,
            "loss_bad": 1.0,
        }
    }
    plan = _plan(d)
    g1 = plan.topology
    g2 = Topology.from_edges(8, _edges(d)[:-1])
    from formationkit.network.schedule import TopologySchedule

    spec = NetworkSpec(schedule=TopologySchedule((0.0, 0.05), (g1, g2)), loss=plan.scenario.network.loss)
    ch = NetworkChannel(ScheduledLinks(spec.schedule), plan.protocol, spec, dt=0.01, rng=np.random.default_rng(0))
    y = np.zeros((2, 9))
    for k in range(10):
        ch.begin_step(0.01 * k, y)
    assert not ch.loss.mask.any(), "bad is absorbing: no link may deliver after the switch either"
