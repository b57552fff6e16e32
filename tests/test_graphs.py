"""Tests of :mod:`formationkit.graphs` (thesis section 4.1.2, Lemma 4.2, Assumptions 4.14 and 4.17)."""

from __future__ import annotations

import re

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from formationkit.errors import AssumptionError, TopologyError
from formationkit.graphs import Topology
from formationkit.scenarios.load import load_scenario


def _plain(msg: str) -> str:
    """Undo NumPy 2 scalar reprs (``np.int64(2)`` -> ``2``) so that content, not formatting, is checked."""
    return re.sub(r"np\.\w+\(([^()]*)\)", r"\1", msg)


HYP = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _reweighted(topo: Topology, rng: np.random.Generator) -> Topology:
    """The same edge set as ``topo`` with random weights in [0.05, 5)."""
    w = rng.uniform(0.05, 5.0, size=topo.n_edges)
    return Topology.from_edges(topo.n_followers, zip(topo.sources.tolist(), topo.targets.tolist(), w.tolist()))


graph_cases = st.tuples(
    st.integers(min_value=1, max_value=25),  # followers
    st.floats(min_value=1.0, max_value=4.0),  # mean in-degree
    st.integers(min_value=0, max_value=2**32 - 1),  # seed
)


def _random_graph(case) -> Topology:
    n, deg, seed = case
    rng = np.random.default_rng(seed)
    return _reweighted(Topology.random_spanning(n, deg, rng), rng)


def _ch4_ex1() -> Topology:
    sc = load_scenario("ch4-ex1")
    return Topology.from_edges(sc.graph.followers, sc.graph.edges)


# ---------------------------------------------------------------------- Laplacian
@HYP
@given(graph_cases)
def test_laplacian_rows_sum_to_zero_and_structure(case):
    topo = _random_graph(case)
    L = topo.laplacian.toarray()
    n = topo.n_nodes
    assert L.shape == (n, n)
    np.testing.assert_allclose(L.sum(axis=1), 0.0, atol=1e-12)
    # leader row is zero: the leader hears nobody
    assert not np.any(L[0])
    # off-diagonal entries are -a_ij <= 0, diagonal is the weighted in-degree
    A = np.zeros((n, n))
    A[topo.targets, topo.sources] = topo.weights
    np.testing.assert_allclose(L, np.diag(A.sum(axis=1)) - A, atol=1e-12)
    off = L - np.diag(np.diag(L))
    assert np.all(off <= 0)


@HYP
@given(graph_cases)
def test_L1_diagonal_includes_leader_weight(case):
    topo = _random_graph(case)
    A = topo.adjacency.toarray()
    L1 = topo.L1
    N = topo.n_followers
    assert L1.shape == (N, N)
    # diag(L1)_i = sum_{j=1..N} a_ij + a_i0
    np.testing.assert_allclose(np.diag(L1), A[1:, 1:].sum(axis=1) + A[1:, 0], rtol=1e-12)
    np.testing.assert_allclose(topo.leader_weights, A[1:, 0])
    np.testing.assert_allclose(topo.L2, -A[1:, 0])
    # rows of L1 sum to a_i0 (the leader column was cut off)
    np.testing.assert_allclose(L1.sum(axis=1), A[1:, 0], atol=1e-12)


def test_laplacian_tiny_graph_by_hand():
    g = Topology.from_edges(2, [(0, 1), (1, 2, 0.5)])
    np.testing.assert_array_equal(g.laplacian.toarray(), [[0, 0, 0], [-1, 1, 0], [0, -0.5, 0.5]])
    np.testing.assert_array_equal(g.L1, [[1, 0], [-0.5, 0.5]])
    np.testing.assert_array_equal(g.L2, [-1, 0])


def test_follower_rows_is_the_explicit_neighbour_sum():
    edges = [(0, 1, 2.0), (1, 2, 0.5), (3, 2, 1.5), (2, 3, 3.0), (0, 3, 0.25), (1, 3, 0.75)]
    topo = Topology.from_edges(3, edges)
    rng = np.random.default_rng(7)
    m = rng.normal(size=(4, 2))  # one 2-vector per node, node 0 is the leader
    expected = np.zeros((3, 2))
    for j, i, a in edges:
        expected[i - 1] += a * (m[i] - m[j])
    # written out, for follower 2: 0.5 (m2 - m1) + 1.5 (m2 - m3)
    np.testing.assert_allclose(expected[1], 0.5 * (m[2] - m[1]) + 1.5 * (m[2] - m[3]))
    R = topo.follower_rows
    assert R.shape == (3, 4)
    np.testing.assert_allclose(R @ m, expected, atol=1e-14)
    np.testing.assert_allclose(R @ m[:, 0], expected[:, 0], atol=1e-14)
    assert topo.in_neighbours(2) == (1, 3)
    assert topo.in_neighbours(3) == (0, 1, 2)


def test_from_adjacency_and_from_edges_agree():
    rng = np.random.default_rng(3)
    for _ in range(20):
        n = int(rng.integers(1, 12))
        base = Topology.random_spanning(n, 2.5, rng)
        topo = _reweighted(base, rng)
        adj = np.zeros((n + 1, n + 1))
        adj[topo.targets, topo.sources] = topo.weights
        other = Topology.from_adjacency(adj)
        assert other.n_followers == n
        np.testing.assert_array_equal(other.sources, topo.sources)
        np.testing.assert_array_equal(other.targets, topo.targets)
        np.testing.assert_array_equal(other.weights, topo.weights)
        np.testing.assert_array_equal(other.laplacian.toarray(), topo.laplacian.toarray())
        np.testing.assert_array_equal(topo.adjacency.toarray(), adj)


def test_from_edges_order_does_not_matter_and_default_weight_is_one():
    a = Topology.from_edges(3, [(0, 1), (1, 2), (2, 3, 2.0)])
    b = Topology.from_edges(3, [(2, 3, 2.0), (1, 2, 1.0), (0, 1)])
    np.testing.assert_array_equal(a.laplacian.toarray(), b.laplacian.toarray())
    assert a.n_edges == 3
    assert a.adjacency[2, 1] == 1.0


# ---------------------------------------------------------------------- reachability
def test_unreachable_followers_named_exactly():
    # 3 and 5 only hear each other: nothing from the leader reaches them
    topo = Topology.from_edges(5, [(0, 1), (1, 2), (2, 4), (3, 5), (5, 3), (3, 4)])
    assert topo.unreachable == (3, 5)
    assert not topo.has_spanning_tree
    with pytest.raises(AssumptionError) as exc:
        topo.require_spanning_tree()
    msg = str(exc.value)
    assert "[3, 5]" in msg
    assert "4.17" in msg
    # follower 4 is reached (through 2) even though it also hears 3
    assert "followers [3, 5] are not reachable" in msg
    with pytest.raises(AssumptionError):
        topo.lemma_4_2()
    rep = topo.report()
    assert rep.spanning_tree is False and rep.unreachable == (3, 5)
    assert rep.G is None and rep.lambda0 is None


def test_reachability_follows_edge_direction():
    # 1 -> 2 is an edge, 2 -> 1 is not; the leader only reaches 2
    topo = Topology.from_edges(2, [(0, 2), (1, 2)])
    assert topo.unreachable == (1,)
    topo = Topology.from_edges(2, [(0, 1), (1, 2)])
    assert topo.unreachable == () and topo.has_spanning_tree
    topo.require_spanning_tree()  # does not raise


@HYP
@given(graph_cases)
def test_random_spanning_has_spanning_tree(case):
    topo = _random_graph(case)
    assert topo.has_spanning_tree
    assert topo.unreachable == ()
    assert np.all(topo.targets != 0)
    assert np.all(topo.sources != topo.targets)


# ---------------------------------------------------------------------- connectivity flags
@pytest.mark.parametrize(
    ("n", "edges", "strong", "undirected"),
    [
        (3, [(0, 1), (1, 2), (2, 3), (3, 1)], True, False),  # directed ring
        (3, [(0, 1), (1, 2), (2, 3)], False, False),  # directed chain
        (3, [(0, 1), (1, 2), (2, 1), (2, 3), (3, 2)], True, True),  # undirected path
        (3, [(0, 1), (0, 2), (0, 3)], False, True),  # no follower edges
        (4, [(0, 1), (1, 2), (2, 1), (3, 4), (4, 3), (0, 3)], False, True),  # two undirected parts
        (3, [(0, 1), (1, 2, 1.0), (2, 1, 2.0), (2, 3), (3, 2)], True, False),  # asymmetric weights
        (1, [(0, 1)], True, True),  # single follower
    ],
)
def test_connectivity_flags(n, edges, strong, undirected):
    topo = Topology.from_edges(n, edges)
    assert topo.followers_strongly_connected is strong
    assert topo.followers_undirected is undirected
    rep = topo.report()
    assert rep.strongly_connected_followers is strong
    assert rep.undirected_followers is undirected


def test_ch4_ex1_graph_facts():
    topo = _ch4_ex1()
    assert topo.n_followers == 8
    assert topo.has_spanning_tree
    assert not topo.followers_strongly_connected
    assert not topo.followers_undirected
    assert topo.report().leader_neighbours == (1,)
    np.testing.assert_array_equal(topo.leader_weights, [1, 0, 0, 0, 0, 0, 0, 0])


def test_require_undirected_followers_refuses_directed_graph():
    topo = Topology.from_edges(3, [(0, 1), (1, 2), (2, 1), (2, 3)])
    with pytest.raises(AssumptionError) as exc:
        topo.require_undirected_followers()
    msg = str(exc.value)
    assert "2 -> 3 has weight 1" in msg
    assert "3 -> 2 has weight 0" in msg
    assert "4.14" in msg


def test_require_undirected_followers_refuses_asymmetric_weights():
    topo = Topology.from_edges(2, [(0, 1), (1, 2, 1.0), (2, 1, 2.0)])
    with pytest.raises(AssumptionError, match="directed"):
        topo.require_undirected_followers()


def test_require_undirected_followers_accepts_undirected_graph():
    topo = Topology.from_edges(3, [(0, 2), (1, 2, 0.5), (2, 1, 0.5), (2, 3, 2.0), (3, 2, 2.0)])
    topo.require_undirected_followers()  # does not raise


def test_require_full_leader_access_names_followers():
    topo = Topology.from_edges(4, [(0, 1), (0, 3), (1, 2), (3, 4)])
    with pytest.raises(AssumptionError) as exc:
        topo.require_full_leader_access()
    assert "followers [2, 4] do not hear the leader" in _plain(str(exc.value))
    assert "4.25" in str(exc.value)
    Topology.from_edges(2, [(0, 1), (0, 2, 0.1), (1, 2)]).require_full_leader_access()  # does not raise


# ---------------------------------------------------------------------- Lemma 4.2
@HYP
@given(graph_cases)
def test_lemma_4_2_corrected_G_is_positive_definite(case):
    topo = _random_graph(case)
    g, lam0 = topo.lemma_4_2()
    L1 = topo.L1
    np.testing.assert_allclose(L1.T @ g, np.ones(topo.n_followers), atol=1e-9)  # g = L1^-T 1
    assert np.all(g > 0)
    G = np.diag(g)
    M = G @ L1 + L1.T @ G
    eig = np.linalg.eigvalsh(M)
    assert eig.min() > 0
    assert lam0 > 0
    assert lam0 == pytest.approx(eig.min(), rel=1e-9, abs=1e-12)
    rep = topo.report()
    np.testing.assert_allclose(rep.G, g)
    assert rep.lambda0 == pytest.approx(lam0)


def test_printed_lemma_4_2_fails_on_ch4_ex1():
    """The printed ``G = diag(L1^-1 1)`` is not positive definite on the directed graph of Example-1."""
    topo = _ch4_ex1()
    L1 = topo.L1
    q = np.linalg.solve(L1, np.ones(topo.n_followers))
    assert np.all(q > 0)  # it is a positive diagonal, as the lemma promises ...
    Gp = np.diag(q)
    assert np.linalg.eigvalsh(Gp @ L1 + L1.T @ Gp).min() < -0.1  # ... but not a certificate
    # the corrected G is
    g, lam0 = topo.lemma_4_2()
    assert lam0 > 0
    assert not np.allclose(g, q)


def test_lemma_4_2_both_forms_agree_on_undirected_graph():
    topo = Topology.from_edges(3, [(0, 1, 2.0), (1, 2, 0.5), (2, 1, 0.5), (2, 3, 1.5), (3, 2, 1.5)])
    g, lam0 = topo.lemma_4_2()
    L1 = topo.L1
    np.testing.assert_allclose(L1, L1.T)
    np.testing.assert_allclose(g, np.linalg.solve(L1, np.ones(3)))
    assert lam0 > 0


def test_lemma_4_2_chain_by_hand():
    # 0 -> 1 -> 2 with unit weights: L1 = [[1, 0], [-1, 1]], L1^-T 1 = [2, 1]
    topo = Topology.from_edges(2, [(0, 1), (1, 2)])
    g, lam0 = topo.lemma_4_2()
    np.testing.assert_allclose(g, [2.0, 1.0])
    # G L1 + L1^T G = [[4, -1], [-1, 2]]: lambda_min = 3 - sqrt(2)
    assert lam0 == pytest.approx(3 - np.sqrt(2), rel=1e-12)


# ---------------------------------------------------------------------- malformed edges
@pytest.mark.parametrize(
    ("edges", "fragment"),
    [
        ([(0, 1), (1, 4)], "edge 1 (1 -> 4) names a node outside 0..3"),
        ([(0, 1), (-1, 2)], "edge 1 (-1 -> 2) names a node outside 0..3"),
        ([(0, 1), (2, 0)], "edge 1 (2 -> 0) points into the leader"),
        ([(0, 1), (2, 2)], "edge 1 is a self loop on node 2"),
        ([(0, 1), (1, 2, 0.0)], "edge 1 (1 -> 2) has weight 0.0"),
        ([(0, 1), (1, 3, -2.0)], "edge 1 (1 -> 3) has weight -2.0"),
        ([(0, 1), (1, 3, float("nan"))], "edge 1 (1 -> 3) has weight nan"),
        ([(0, 1), (1, 3), (1, 3, 2.0)], "edge 1 -> 3 is listed more than once"),
        ([(0, 1), (1,)], "edge 1 = [1]"),
    ],
)
def test_bad_edges_raise_topology_error(edges, fragment):
    with pytest.raises(TopologyError) as exc:
        Topology.from_edges(3, edges)
    assert fragment in _plain(str(exc.value))


def test_bad_adjacency_raises_topology_error():
    with pytest.raises(TopologyError, match="square"):
        Topology.from_adjacency(np.zeros((3, 2)))
    adj = np.zeros((3, 3))
    adj[1, 0] = 1.0
    adj[2, 1] = -1.0  # 2 hears 1 with a negative weight
    with pytest.raises(TopologyError) as exc:
        Topology.from_adjacency(adj)
    assert "(1 -> 2) has weight -1.0" in _plain(str(exc.value))
    adj[2, 1] = 0.0
    adj[2, 2] = 1.0
    with pytest.raises(TopologyError, match="self loop on node 2"):
        Topology.from_adjacency(adj)
    adj[2, 2] = 0.0
    adj[0, 1] = 1.0
    with pytest.raises(TopologyError, match="points into the leader"):
        Topology.from_adjacency(adj)


def test_n_followers_must_be_positive():
    with pytest.raises(TopologyError, match="n_followers"):
        Topology.from_edges(0, [])


def test_fractional_node_id_is_refused():
    with pytest.raises(TopologyError):
        Topology.from_edges(2, [(0, 1), (1.5, 2)])


def test_full_leader_access_message_lists_plain_follower_ids():
    # no NumPy scalar reprs ('np.int64(2)') in the message
    topo = Topology.from_edges(4, [(0, 1), (0, 3), (1, 2), (3, 4)])
    with pytest.raises(AssumptionError, match=r"followers \[2, 4\] do not hear the leader"):
        topo.require_full_leader_access()


def test_bad_weight_message_shows_plain_number():
    with pytest.raises(TopologyError, match=r"edge 1 \(1 -> 3\) has weight -2\.0:"):
        Topology.from_edges(3, [(0, 1), (1, 3, -2.0)])


def test_a_nearest_links_topology_equals_the_checked_constructor():
    """NearestLinks builds its graph in the stored order without the constructor's checks: it must be the
    graph the constructor would build (same edges, same order)."""
    from formationkit.network.rules import NearestLinks

    rng = np.random.default_rng(7)
    rule = NearestLinks(12, 3)
    points = np.column_stack([np.zeros(3), rng.normal(size=(3, 12))])
    fast = rule.at(0.0, points)
    edges = [(0, i) for i in range(1, 13)] + [(int(j) + 1, i + 1) for i, row in enumerate(rule.neighbours) for j in row]
    checked = Topology.from_edges(12, edges)
    for name in ("sources", "targets", "weights"):
        np.testing.assert_array_equal(getattr(fast, name), getattr(checked, name))
    assert fast.n_followers == checked.n_followers and fast.report().spanning_tree
    # the slots name the edges of each robot's neighbours, nearest first
    np.testing.assert_array_equal(fast.sources[rule.slots], rule.neighbours + 1)
    np.testing.assert_array_equal(fast.targets[rule.slots], np.repeat(np.arange(1, 13)[:, None], 3, axis=1))
