"""The background protocols (4.3) and (4.9) of section 4.2 as baselines: what they need, and that their
closed loops are what the analysis says."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import expm

from conftest import builtin_dict
from formationkit.protocols.base import Measurements, Received
from formationkit.protocols.state_consensus import closed_loop_matrix, coupling_bound
from formationkit.scenarios.load import load_scenario, parse_scenario
from formationkit.sim.simulate import simulate
from formationkit.studies.compare import information_needs, protocol_variant
from formationkit.synthesis.plan import design


def _plan(*sets):
    return design(load_scenario("ch4-ex1", ["simulation.engine=numpy", *sets]))


def _log_slope(ds, t0: float) -> float:
    """Least-squares slope of ln ||x~(t)|| over the followers, from ``t0`` on."""
    t = ds["time"].values
    e = ds["state_error"].values[:, 1:, :]
    k = t >= t0
    return float(np.polyfit(t[k], np.log(np.sqrt((e[k] ** 2).sum(axis=(1, 2)))), 1)[0])


def _stacked_error(ds, k: int) -> np.ndarray:
    return ds["state_error"].values[k, 1:, :].ravel()  # agent-major, as closed_loop_matrix stacks it


def test_static_consensus_needs_the_graphs_eigenvalues():
    """On ch4-ex1 (A unstable: eigenvalue 0.313) a coupling gain chosen without the graph's eigenvalues
    (c = 0.5 < 1 / min Re lambda(L1) = 4.08) diverges at the analytic rate; (4.34) with the same c_i(0) = 0.5
    converges on the same graph, knowing nothing of it."""
    plan = _plan("protocol.kind=static-consensus", "protocol.c0=0.5", "simulation.t_end=40")
    assert coupling_bound(plan.topology.L1) == pytest.approx(4.0796, abs=1e-3)
    assert any("global information" in w for w in plan.design.warnings)
    assert any("unstable on this graph" in w for w in plan.design.warnings)
    a, p = plan.design.agent, plan.protocol
    rightmost = np.linalg.eigvals(closed_loop_matrix(a.A, a.B @ p.K, p.c * plan.topology.L1)).real.max()
    assert rightmost == pytest.approx(0.1388, abs=1e-3)
    ds = simulate(plan).dataset
    assert _log_slope(ds, 20.0) == pytest.approx(rightmost, rel=0.02)

    observer = simulate(_plan("protocol.c0=0.5", "simulation.t_end=20")).dataset
    e = observer["output_error"].values[:, 1:, :]
    assert np.abs(e[-1]).max() < 0.05 * np.abs(e[0]).max()


def test_static_consensus_at_the_bound_is_its_linear_closed_loop():
    """With c = 1 / min Re lambda(L1) the TVF error is exactly x~(t) = exp(M t) x~(0), M = I (x) A + c L1 (x) BK."""
    bound = coupling_bound(_plan("protocol.kind=static-consensus").topology.L1)
    plan = _plan("protocol.kind=static-consensus", f"protocol.c0={bound!r}", "simulation.t_end=10")
    assert not plan.design.warnings
    a, p = plan.design.agent, plan.protocol
    M = closed_loop_matrix(a.A, a.B @ p.K, p.c * plan.topology.L1)
    assert np.linalg.eigvals(M).real.max() < 0
    ds = simulate(plan).dataset
    t = ds["time"].values
    x0 = _stacked_error(ds, 0)
    for k in (len(t) // 4, len(t) // 2, len(t) - 1):
        exact = expm(M * t[k]) @ x0
        assert np.abs(_stacked_error(ds, k) - exact).max() < 1e-6 * np.abs(x0).max()


def test_adaptive_state_converges_at_its_frozen_closed_loop_rate():
    """(4.9) on ch4-ex1 made undirected: the weights grow monotonically and settle, and the error's decay
    rate is the rightmost eigenvalue of the closed loop with the final weights."""
    v, notes = protocol_variant(builtin_dict("ch4-ex1"), "adaptive-state")
    assert any("undirected" in n for n in notes)
    v["simulation"] |= {"t_end": 30.0, "engine": "numpy"}
    plan = design(parse_scenario(v, source="(4.9) variant of ch4-ex1"))
    ds = simulate(plan).dataset
    c = ds["c_edge"].values
    assert np.all(np.diff(c, axis=0) >= 0) and np.all(c[-1] > c[0])
    top, a = plan.topology, plan.design.agent
    N = top.n_followers
    L = np.zeros((N, N))
    for src, dst, w, ce in zip(top.sources, top.targets, top.weights, c[-1]):
        L[dst - 1, dst - 1] += w * ce
        if src > 0:
            L[dst - 1, src - 1] -= w * ce
    rightmost = np.linalg.eigvals(closed_loop_matrix(a.A, a.B @ plan.protocol.K, L)).real.max()
    assert rightmost < 0
    assert _log_slope(ds, 15.0) == pytest.approx(rightmost, rel=0.02)


def test_baselines_read_the_full_states_they_declare():
    """Two states with the same outputs but a different unmeasured component give different inputs: the
    baselines read what no output-feedback protocol (4.34) is given (``Measurements.x`` is None for it)."""
    for kind in ("static-consensus", "adaptive-state"):
        d = builtin_dict("ch4-ex1")
        v, _ = protocol_variant(d, kind)
        v["simulation"] |= {"engine": "numpy"}
        plan = design(parse_scenario(v, source=kind))
        p = plan.protocol
        assert p.uses_state and sum(m.size for m in p.messages) == 3  # n floats: x_j - h_j
        needs = information_needs(plan, None)
        assert needs["needs"].startswith("full states")
        assert needs["global_information"] is (kind == "static-consensus")
        rng = np.random.default_rng(3)
        x = rng.normal(size=(3, plan.topology.n_followers + 1))
        bumped = x.copy()
        bumped[2, 0] += 1.0  # the leader's third state: not in y = C x (C reads the first two)
        outs = [_inputs(plan, xs) for xs in (x, bumped)]
        assert not np.allclose(outs[0], outs[1]), kind
    assert not _plan().protocol.uses_state  # (4.34): outputs only


def _inputs(plan, x: np.ndarray) -> np.ndarray:
    """The protocol's inputs ``u (p, N)`` for node states ``x (n, N+1)`` (zero offsets, unit weights
    ``c_ij``), its messages combined over the plan's graph as the network does."""
    import scipy.sparse as sp

    p, top = plan.protocol, plan.topology
    N, E = top.n_followers, top.n_edges
    h = np.zeros_like(x)
    u_r = np.zeros((plan.design.agent.p, N))
    msg = p.transmit(Measurements(x[:2], h, u_r, x), np.zeros((0, N + 1)))
    gather = sp.csr_matrix((np.ones(E), (top.targets - 1, np.arange(E))), shape=(N, E))
    diff = {k: m[:, top.targets] - m[:, top.sources] for k, m in msg.items()}
    rel = {k: np.vstack([gather @ (row * top.weights) for row in d]) for k, d in diff.items()}
    received = Received(rel, edge_difference=diff, edge_weights=top.weights, links=_Links(gather))
    own = Measurements(x[:2, 1:], h[:, 1:], u_r, x[:, 1:])
    return p.derivative(own, np.zeros((0, N)), np.ones((1, E)), received, None)[0]


class _Links:
    """What ``Received.sum_into_followers`` reads: the sum of in-edges into their receivers."""

    def __init__(self, gather):
        self.gather = gather


def test_adaptive_state_refuses_a_directed_follower_graph_naming_4_9():
    from formationkit.errors import AssumptionError

    with pytest.raises(AssumptionError, match=r"protocol \(4\.9\) needs an undirected follower graph"):
        _plan("protocol.kind=adaptive-state")
