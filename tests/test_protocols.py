"""Convergence, monotone coupling, locality and reproducibility of the chapter-4 protocols."""

from __future__ import annotations

import numpy as np
import pytest
import xarray as xr

from conftest import builtin_dict
from formationkit.analysis.metrics import evaluate
from formationkit.protocols.observer_tvf import LeaderInputProtocol
from formationkit.scenarios.load import parse_scenario
from formationkit.sim.simulate import build_runtime, simulate
from formationkit.synthesis.plan import design


def _plan(d: dict):
    return design(parse_scenario(d, source="test"))


def _undirected_followers(d: dict) -> dict:
    """ch4-ex1 with an undirected follower ring 1-2-...-8-1, the leader heard by 1 and 5 (Assumption 4.14).

    (With a path and one leader link, (4.11) -- which lacks the mu_i term of (4.25)/(4.34) --
    is still at an error of 0.35 after 20 s: it converges, but slowly.)
    """
    edges = [[0, 1, 1.0], [0, 5, 1.0]]
    for i in range(1, 9):
        j = i % 8 + 1
        edges += [[i, j, 1.0], [j, i, 1.0]]
    d["graph"]["edges"] = edges
    d["protocol"] = {"kind": "edge-adaptive", "c0": 0.5}
    return d


def _full_access(d: dict) -> dict:
    d["graph"]["edges"] += [[0, i, 1.0] for i in range(2, 9)]
    d["protocol"] = {"kind": "full-access", "c0": 0.5}
    return d


CASES = {
    "observer (4.34)": lambda d: d,
    "full-access (4.25)": _full_access,
    "edge-adaptive (4.11)": _undirected_followers,
}


@pytest.fixture(scope="module", params=sorted(CASES))
def converged(request):
    d = CASES[request.param](builtin_dict("ch4-ex1"))
    d["simulation"]["t_end"] = 25.0
    plan = _plan(d)
    tr = simulate(plan)
    return request.param, plan, tr, evaluate(tr)


def test_zero_leader_input_protocols_converge(converged):
    """Theorems 4.16, 4.18, 4.22: y_i - y_0 - C h_i -> 0 (below 1e-3 after 25 s, from errors of ~7)."""
    name, _, tr, m = converged
    assert tr.status.status.value == "finished"
    assert m.summary["output_error_max"] > 1.0, "the test must start far from the formation"
    assert m.summary["output_error_final_max"] < 1e-3, name
    assert m.summary["state_error_final_max"] < 1e-2, name


def test_coupling_weights_are_non_decreasing_and_settle(converged):
    """c_i' = pi^T pi >= 0 (and c_ij' >= 0): monotone, converging to finite values."""
    name, _, tr, m = converged
    ds = tr.dataset
    c = ds["c"].values[:, 1:] if "c" in ds else ds["c_edge"].values
    assert np.all(np.diff(c, axis=0) >= -1e-12), name
    assert m.summary["coupling_settled"] is True, name
    assert np.all(np.isfinite(c[-1])) and np.all(c[-1] > c[0]), name


def test_edge_weights_stay_symmetric_on_undirected_graph():
    """Proof of Theorem 4.16: c_ij(t) = c_ji(t) when k_ij = k_ji and c_ij(0) = c_ji(0)."""
    d = _undirected_followers(builtin_dict("ch4-ex1"))
    d["simulation"]["t_end"] = 5.0
    plan = _plan(d)
    tr = simulate(plan)
    src, dst = plan.topology.sources, plan.topology.targets
    c = tr.dataset["c_edge"].values[-1]
    index = {(int(j), int(i)): k for k, (j, i) in enumerate(zip(src, dst))}
    pairs = [(k, index[(i, j)]) for (j, i), k in index.items() if j != 0 and (i, j) in index]
    assert pairs
    assert np.max(c - tr.dataset["c_edge"].values[0]) > 0.1, "the weights must have adapted"
    for a, b in pairs:
        assert c[a] == pytest.approx(c[b], rel=1e-12)


def _leader_input_case(t_end: float = 20.0) -> dict:
    """Double integrators, constant leader input (0.04, 0.06), a rotating triangle, start near the shape."""
    d = builtin_dict("double-integrator-leader-input")
    d["leader"]["input"] = ["0.04", "0.06"]
    d["formation"]["phases"] = [{"groups": "triangle", "scale": 3}]
    d["initial"]["x"] = ["3*cos(i) + 0.5*eta", "3*sin(i) - 0.5*eta", "0", "0"]
    d["simulation"] = {"t_end": t_end, "dt": 0.005, "save_every": 0.05}
    return d


class _PrintedSign(LeaderInputProtocol):
    """(4.56) exactly as printed: v' gets -alpha B [X(B^T S zeta) - X(B^T P q)]."""

    def derivative(self, own, z, ze, received, held):
        u, rates, dze = super().derivative(own, z, ze, received, held)
        _x_zeta, x_w = held if held is not None else self._switching(z, received)
        rates[: self.gains.agent.n] += self.gains.agent.B @ (2 * self.alpha * x_w)
        return u, rates, dze


def test_leader_input_protocol_tracks_and_the_printed_sign_does_not():
    """Theorem 4.27 with the sign of its proof (4.62): the error settles near zero despite u_0 != 0;
    with the sign as printed in (4.56) it stalls at a large steady value."""
    plan = _plan(_leader_input_case())
    good = evaluate(simulate(plan)).summary["output_error_final_max"]
    from dataclasses import replace

    printed = replace(plan, law=_PrintedSign(plan.protocol.gains, S=plan.design.gains.S, alpha=plan.design.gains.alpha))
    bad = evaluate(simulate(printed)).summary["output_error_final_max"]
    assert good < 0.05
    assert bad > 0.2
    assert good < bad / 5


def test_leader_input_without_compensation_leaves_an_error():
    """The switching term is what rejects u_0: protocol (4.34) alone keeps a residual error."""
    d = _leader_input_case()
    d["protocol"] = {"kind": "observer", "c0": "1 + 1.5*eta"}
    plan = _plan(d)
    assert plan.design.diagnostics.warnings, "a non-zero leader input with (4.34) must be warned about"
    assert evaluate(simulate(plan)).summary["output_error_final_max"] > 0.05


def test_boundary_layer_is_smooth_and_bounded():
    d = _leader_input_case()
    d["protocol"] |= {"switching": "boundary-layer", "epsilon": 0.01}
    plan = _plan(d)
    assert plan.protocol.smooth
    m = evaluate(simulate(plan))
    assert m.summary["output_error_final_max"] < 0.1


# ---------------------------------------------------------------------- locality
LOCALITY_CASES = {
    "observer": lambda d: d,
    "full-access": _full_access,
    "edge-adaptive": _undirected_followers,
    "leader-input": lambda d: d | {"protocol": {"kind": "observer-leader-input", "alpha": 0.1, "c0": 1.0}},
}


def _views(loop, X):
    """``(nodes (width, N+1), edges)``: with one group of linear agents, plant and protocol rows of each node."""
    return X[: loop.layout.node_size].reshape(-1, loop.n_nodes), loop.edge_states(X)


@pytest.mark.parametrize("case", sorted(LOCALITY_CASES))
def test_perturbing_a_non_neighbour_changes_nothing(case):
    """Agent i's derivative depends only on itself and its in-neighbours (and their links)."""
    plan = _plan(LOCALITY_CASES[case](builtin_dict("ch4-ex1")))
    loop, _ = build_runtime(plan)
    rng = np.random.default_rng(3)
    X = rng.normal(size=loop.size)
    nodes, edges = _views(loop, X)  # (width, N+1): one column per agent
    n = loop.mission.agent.n
    nodes[n:, 0] = 0.0
    if loop.layout.width_e:
        edges[:] = np.abs(edges) + 0.5
    base = loop.derivative(0.7, X).dX
    topo = plan.topology
    checked_changed = False
    for i in range(1, topo.n_nodes):
        hears = set(topo.in_neighbours(i))
        for k in range(topo.n_nodes):
            Y = X.copy()
            ny, ey = _views(loop, Y)
            ny[:, k] += rng.normal(size=ny.shape[0])
            if k == 0:
                ny[n:, 0] = 0.0
            if loop.layout.width_e:  # also perturb every link weight not into i
                ey[:, topo.targets != i] += 1.0
            d_col = _views(loop, loop.derivative(0.7, Y).dX)[0][:, i]
            b_col = _views(loop, base)[0][:, i]
            if k != i and k not in hears:
                assert np.array_equal(d_col, b_col), f"agent {i} reacts to non-neighbour {k}"
            elif k in hears:
                checked_changed |= not np.array_equal(d_col, b_col)
    assert checked_changed, "perturbing a neighbour must change the derivative (the test can fail)"


# ---------------------------------------------------------------------- reproducibility
def test_same_seed_gives_identical_datasets(ex1_dict):
    ex1_dict["simulation"] |= {"t_end": 2.0}
    plan = _plan(ex1_dict)
    a, b = simulate(plan).dataset, simulate(plan).dataset
    xr.testing.assert_identical(a, b)
    c = simulate(plan, rng=np.random.default_rng(plan.scenario.seed + 1)).dataset
    assert not np.array_equal(a["x"].values, c["x"].values)
