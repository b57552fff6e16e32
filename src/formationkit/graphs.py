"""Leader-follower interaction topologies (thesis section 4.1.2).

Node 0 is the leader, nodes ``1..N`` are the followers.  An edge ``(j, i, a)``
means *agent i receives information from agent j* with weight ``a_ij > 0``,
the convention of the thesis: ``a_ij > 0`` iff ``(j, i)`` is an edge.

The Laplacian (4.1) is partitioned as in (4.8)::

    L = [[0,   0  ],
         [L2,  L1 ]]      L1 = follower block (its diagonal includes a_i0)

``L1`` is a non-singular M-matrix exactly when every follower is reachable
from the leader (Assumption 4.17); then Lemma 4.2 gives a positive diagonal
``G`` with ``lambda_0 = lambda_min(G L1 + L1^T G) > 0``.

Correction to Lemma 4.2 as printed: ``G = diag(L1^-1 1)`` does *not* make
``G L1 + L1^T G`` positive definite for directed graphs (Example-1's graph
gives ``lambda_0 < 0``).  The lemma of the cited sources (Zhang, Lewis & Das
2011; Li, Ren, Liu & Fu 2013) uses the *transpose*: ``g = L1^-T 1``.  That is
what :meth:`Topology.lemma_4_2` computes; for undirected graphs both agree.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import breadth_first_order, connected_components

from .errors import AssumptionError, TopologyError

__all__ = ["Topology", "TopologyReport", "nearest_neighbours"]


@dataclass(frozen=True)
class TopologyReport:
    """Facts about a topology that the theorems of chapter 4 rely on.

    Attributes
    ----------
    spanning_tree : bool
        The graph contains a directed spanning tree rooted at the leader (Assumption 4.17).
    unreachable : tuple of int
        Followers with no directed path from the leader.
    strongly_connected_followers : bool
        The subgraph among followers is strongly connected.
    undirected_followers : bool
        The follower subgraph is undirected with symmetric weights (Assumption 4.14).
    leader_neighbours : tuple of int
        Followers that hear the leader directly (``a_i0 > 0``).
    G : ndarray or None
        Diagonal of ``G`` of Lemma 4.2, ``L1^-T 1`` (see the module note), when ``L1`` is non-singular.
    lambda0 : float or None
        Smallest eigenvalue of ``G L1 + L1^T G`` (Lemma 4.2).
    """

    spanning_tree: bool
    unreachable: tuple[int, ...]
    strongly_connected_followers: bool
    undirected_followers: bool
    leader_neighbours: tuple[int, ...]
    G: np.ndarray | None = field(repr=False)
    lambda0: float | None

    def to_dict(self) -> dict:
        return {
            "spanning_tree": self.spanning_tree,
            "unreachable": list(self.unreachable),
            "strongly_connected_followers": self.strongly_connected_followers,
            "undirected_followers": self.undirected_followers,
            "leader_neighbours": list(self.leader_neighbours),
            "G": None if self.G is None else self.G.tolist(),
            "lambda0": self.lambda0,
        }


@dataclass(frozen=True, eq=False)
class Topology:
    """A weighted directed leader-follower graph over ``N + 1`` nodes.

    Use :meth:`from_edges` or :meth:`from_adjacency` rather than the constructor.

    Parameters
    ----------
    n_followers : int
        Number of followers ``N``; nodes are ``0`` (leader) to ``N``.
    sources, targets : ndarray of int, shape (E,)
        Edge ``k`` goes from ``sources[k]`` to ``targets[k]`` (the target hears the source).
        Stored sorted by target, then source, and read-only.
    weights : ndarray of float, shape (E,)
        Edge weights ``a_ij > 0``.

    Raises
    ------
    TopologyError
        Fewer than one follower, arrays of unequal length, a node outside ``0..N``, an edge
        into the leader, a self loop, a weight that is not finite and positive, or a repeated edge.
    """

    n_followers: int
    sources: np.ndarray
    targets: np.ndarray
    weights: np.ndarray

    def __post_init__(self) -> None:
        n = self.n_followers
        if not isinstance(n, (int, np.integer)) or n < 1:
            raise TopologyError(f"n_followers={n!r}: expected an integer >= 1")
        src = np.asarray(self.sources, dtype=np.int64)
        dst = np.asarray(self.targets, dtype=np.int64)
        w = np.asarray(self.weights, dtype=float)
        if not (src.shape == dst.shape == w.shape and src.ndim == 1):
            raise TopologyError("sources, targets and weights must be 1-D arrays of equal length")
        bad = np.flatnonzero((src < 0) | (src > n) | (dst < 0) | (dst > n))
        if bad.size:
            k = int(bad[0])
            raise TopologyError(
                f"edge {k} ({int(src[k])} -> {int(dst[k])}) names a node outside 0..{n} "
                f"(0 is the leader, 1..{n} the followers)"
            )
        bad = np.flatnonzero(dst == 0)
        if bad.size:
            k = int(bad[0])
            raise TopologyError(
                f"edge {k} ({int(src[k])} -> 0) points into the leader; the leader hears nobody "
                "(section 4.3): remove it"
            )
        bad = np.flatnonzero(src == dst)
        if bad.size:
            raise TopologyError(f"edge {int(bad[0])} is a self loop on node {int(src[bad[0]])}: remove it")
        bad = np.flatnonzero(~np.isfinite(w) | (w <= 0))
        if bad.size:
            k = int(bad[0])
            raise TopologyError(
                f"edge {k} ({int(src[k])} -> {int(dst[k])}) has weight {float(w[k])!r}: expected a finite weight > 0"
            )
        pairs = dst * (n + 1) + src
        uniq, counts = np.unique(pairs, return_counts=True)
        if np.any(counts > 1):
            p = int(uniq[np.argmax(counts > 1)])
            raise TopologyError(f"edge {p % (n + 1)} -> {p // (n + 1)} is listed more than once")
        order = np.lexsort((src, dst))
        for name, arr in (("sources", src[order]), ("targets", dst[order]), ("weights", w[order])):
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    # ------------------------------------------------------------------ constructors
    @classmethod
    def from_sorted(cls, n_followers: int, sources: np.ndarray, targets: np.ndarray, weights: np.ndarray) -> Topology:
        """A topology from edges its builder knows to be valid and already in the stored order (by target,
        then source): none of the constructor's checks or sorting, for link rules that rebuild the graph at
        every step (:class:`~formationkit.network.rules.NearestLinks`).  Anything else uses the constructor.

        Parameters
        ----------
        n_followers : int
        sources, targets : (E,) int arrays
            Edge ``k`` goes from ``sources[k]`` to ``targets[k]``, sorted by target, then source.
        weights : (E,) float array
            ``a_ij > 0``.

        Returns
        -------
        Topology
        """
        obj = object.__new__(cls)
        object.__setattr__(obj, "n_followers", int(n_followers))
        for name, arr in (("sources", sources), ("targets", targets), ("weights", weights)):
            arr = np.asarray(arr, dtype=float if name == "weights" else np.int64)
            arr.setflags(write=False)
            object.__setattr__(obj, name, arr)
        return obj

    @classmethod
    def from_edges(cls, n_followers: int, edges: Iterable[Sequence[float]]) -> Topology:
        """Build from ``(source, target)`` or ``(source, target, weight)`` triples.

        Parameters
        ----------
        n_followers : int
            Number of followers ``N``; nodes are ``0`` (leader) to ``N``.
        edges : iterable of sequences
            ``(source, target)`` or ``(source, target, weight)``: ``target`` hears ``source``
            with weight ``a_ij`` (1 when omitted).  Node ids must be integers.

        Returns
        -------
        Topology

        Raises
        ------
        TopologyError
            An edge with other than 2 or 3 entries, a non-integer node id, or any error of
            the constructor.

        Examples
        --------
        >>> g = Topology.from_edges(2, [(0, 1), (1, 2, 0.5)])
        >>> g.laplacian.toarray()
        array([[ 0. ,  0. ,  0. ],
               [-1. ,  1. ,  0. ],
               [ 0. , -0.5,  0.5]])
        """
        rows = [tuple(e) for e in edges]
        for k, e in enumerate(rows):
            if len(e) not in (2, 3):
                raise TopologyError(f"edge {k} = {list(e)!r}: expected [source, target] or [source, target, weight]")
        for k, e in enumerate(rows):
            if any(isinstance(v, bool) or float(v) != int(float(v)) for v in e[:2]):
                raise TopologyError(f"edge {k} = {list(e)!r}: node ids must be integers (0 is the leader)")
        src = np.array([int(float(e[0])) for e in rows], dtype=np.int64)
        dst = np.array([int(float(e[1])) for e in rows], dtype=np.int64)
        w = np.array([float(e[2]) if len(e) == 3 else 1.0 for e in rows], dtype=float)
        return cls(int(n_followers), src, dst, w)

    @classmethod
    def from_adjacency(cls, adjacency: np.ndarray | sp.spmatrix) -> Topology:
        """Build from the ``(N+1) x (N+1)`` adjacency matrix with ``a_ij > 0`` iff i hears j.

        Parameters
        ----------
        adjacency : (N+1, N+1) array or sparse matrix
            Weighted adjacency, row ``i`` listing whom node ``i`` hears; row and column 0 are the
            leader.  Zero entries are not edges.

        Returns
        -------
        Topology

        Raises
        ------
        TopologyError
            A matrix that is not square or has fewer than two rows, or any error of the constructor.
        """
        a = sp.coo_matrix(adjacency)
        if a.shape[0] != a.shape[1] or a.shape[0] < 2:
            raise TopologyError(f"adjacency has shape {a.shape}: expected a square (N+1) x (N+1) matrix, N >= 1")
        keep = a.data != 0
        return cls(a.shape[0] - 1, a.col[keep].astype(np.int64), a.row[keep].astype(np.int64), a.data[keep])

    # ------------------------------------------------------------------ matrices
    @property
    def n_nodes(self) -> int:
        return self.n_followers + 1

    @property
    def n_edges(self) -> int:
        return int(self.sources.size)

    @cached_property
    def adjacency(self) -> sp.csr_matrix:
        """Weighted adjacency ``A = [a_ij]`` (row i lists whom i hears), ``(N+1, N+1)`` CSR."""
        n = self.n_nodes
        return sp.csr_matrix((self.weights, (self.targets, self.sources)), shape=(n, n))

    @cached_property
    def laplacian(self) -> sp.csr_matrix:
        """Laplacian (4.1), ``L = D - A``, ``(N+1, N+1)`` CSR; row 0 (leader) is zero."""
        a = self.adjacency
        return (sp.diags(np.asarray(a.sum(axis=1)).ravel()) - a).tocsr()

    @cached_property
    def follower_rows(self) -> sp.csr_matrix:
        """Rows ``1..N`` of the Laplacian, ``[L2 L1]`` of (4.8), shape ``(N, N+1)``.

        ``follower_rows @ m`` gives, for each follower i, ``sum_j a_ij (m_i - m_j)``
        over its in-neighbours, the leader included: the only way information
        from other agents enters a protocol.
        """
        return self.laplacian[1:, :].tocsr()

    @cached_property
    def L1(self) -> np.ndarray:
        """Follower block ``L1`` of (4.8) (dense, ``N x N``; diagonal includes ``a_i0``)."""
        return self.laplacian[1:, 1:].toarray()

    @cached_property
    def L2(self) -> np.ndarray:
        """Leader column ``L2 = -A2`` of (4.8), shape ``(N,)``."""
        return self.laplacian[1:, 0].toarray().ravel()

    @cached_property
    def leader_weights(self) -> np.ndarray:
        """``a_i0`` for followers ``i = 1..N``, shape ``(N,)``."""
        return -self.L2

    def in_neighbours(self, i: int) -> tuple[int, ...]:
        """Nodes that agent ``i`` hears (the leader included), sorted.

        Parameters
        ----------
        i : int
            Node id, ``0`` (leader) to ``N``.

        Returns
        -------
        tuple of int
        """
        return tuple(int(j) for j in self.sources[self.targets == i])

    # ------------------------------------------------------------------ checks
    @cached_property
    def unreachable(self) -> tuple[int, ...]:
        """Followers with no directed path from the leader."""
        reached = breadth_first_order(self.adjacency.T.tocsr(), 0, directed=True, return_predecessors=False)
        mask = np.ones(self.n_nodes, dtype=bool)
        mask[reached] = False
        return tuple(int(i) for i in np.flatnonzero(mask))

    @property
    def has_spanning_tree(self) -> bool:
        """Assumption 4.17: a directed spanning tree rooted at the leader exists."""
        return not self.unreachable

    @cached_property
    def followers_strongly_connected(self) -> bool:
        sub = self.adjacency[1:, 1:]
        n_comp, _ = connected_components(sub, directed=True, connection="strong")
        return bool(n_comp == 1)

    @cached_property
    def followers_undirected(self) -> bool:
        """Assumption 4.14: the follower subgraph has symmetric weights."""
        sub = self.adjacency[1:, 1:]
        return bool(abs(sub - sub.T).max() <= 1e-12 * max(1.0, abs(sub).max())) if sub.nnz else True

    def require_spanning_tree(self) -> None:
        """Raise :class:`AssumptionError` naming the followers the leader cannot reach."""
        if self.unreachable:
            cut = set(self.unreachable)
            # Followers that are reached but could feed a cut-off one: a suggestion for the user.
            feeders = sorted({int(j) for j in range(self.n_nodes) if j not in cut})
            raise AssumptionError(
                f"followers {sorted(cut)} are not reachable from the leader (no directed spanning tree "
                f"rooted at node 0, Assumption 4.17); add an edge from one of {feeders[:8]}"
                f"{' ...' if len(feeders) > 8 else ''} into one of {sorted(cut)}"
            )

    def require_undirected_followers(self) -> None:
        """Raise :class:`AssumptionError` unless the follower subgraph is undirected (Assumption 4.14).

        Protocol (4.11) needs it; the message names the first edge whose reverse has another weight.
        """
        if not self.followers_undirected:
            sub = self.adjacency[1:, 1:].tocoo()
            sym = self.adjacency[1:, 1:].T.tocsr()
            for i, j, a in zip(sub.row, sub.col, sub.data):
                if abs(sym[i, j] - a) > 1e-12:
                    raise AssumptionError(
                        f"the follower graph is directed: {j + 1} -> {i + 1} has weight {a:g} but "
                        f"{i + 1} -> {j + 1} has weight {sym[i, j]:g}; protocol (4.11) needs an undirected "
                        "follower graph (Assumption 4.14): use protocol 'observer' (4.34) for directed graphs"
                    )

    def require_full_leader_access(self) -> None:
        """Raise :class:`AssumptionError` unless every follower hears the leader (``a_i0 > 0``).

        Protocol (4.25) needs it (section 4.4.2); the message names the followers that do not.
        """
        missing = [int(i) + 1 for i in np.flatnonzero(self.leader_weights <= 0)]
        if missing:
            raise AssumptionError(
                f"followers {missing} do not hear the leader; protocol (4.25) needs a_i0 > 0 for every "
                "follower (section 4.4.2): add leader edges or use protocol 'observer' (4.34)"
            )

    def lemma_4_2(self) -> tuple[np.ndarray, float]:
        """``(g, lambda0)`` of Lemma 4.2: ``g = L1^-T 1`` and ``lambda_min(G L1 + L1^T G)``.

        See the module docstring for why the transpose (the printed ``L1^-1 1``
        fails on directed graphs).

        Raises
        ------
        AssumptionError
            If ``L1`` is singular (some follower is unreachable).
        """
        self.require_spanning_tree()
        L1 = self.L1
        g = np.linalg.solve(L1.T, np.ones(self.n_followers))
        G = np.diag(g)
        lam0 = float(np.linalg.eigvalsh(G @ L1 + L1.T @ G).min())
        return g, lam0

    def report(self, *, dense_limit: int = 2000) -> TopologyReport:
        """Collect the checks of chapter 4 (Lemma 4.2 only for up to ``dense_limit`` followers).

        Parameters
        ----------
        dense_limit : int, optional
            Largest number of followers for which Lemma 4.2 (a dense ``N x N`` solve and
            eigenvalue problem) is computed; above it ``G`` and ``lambda0`` are None.

        Returns
        -------
        TopologyReport
        """
        g = lam0 = None
        if self.has_spanning_tree and self.n_followers <= dense_limit:
            g, lam0 = self.lemma_4_2()
        return TopologyReport(
            spanning_tree=self.has_spanning_tree,
            unreachable=self.unreachable,
            strongly_connected_followers=self.followers_strongly_connected,
            undirected_followers=self.followers_undirected,
            leader_neighbours=tuple(int(i) + 1 for i in np.flatnonzero(self.leader_weights > 0)),
            G=g,
            lambda0=lam0,
        )

    # ------------------------------------------------------------------ generators
    @classmethod
    def random_spanning(cls, n_followers: int, mean_in_degree: float, rng: np.random.Generator) -> Topology:
        """A random directed graph with a spanning tree rooted at the leader.

        Every follower ``i`` hears one earlier node (a random tree guaranteeing
        Assumption 4.17); further random in-edges bring the mean in-degree to
        about ``mean_in_degree``.  Weights are 1.

        Parameters
        ----------
        n_followers : int
            Number of followers ``N``.
        mean_in_degree : float
            Target mean in-degree of the followers (the leader's edges included); values up to 1
            give the tree alone.  Self loops and repeated edges are dropped, so it is approximate.
        rng : numpy.random.Generator
            Source of randomness.

        Returns
        -------
        Topology
        """
        n = int(n_followers)
        targets = np.arange(1, n + 1)
        parents = np.floor(rng.random(n) * targets).astype(np.int64)  # parent in 0..i-1
        extra = max(0, round((mean_in_degree - 1.0) * n))
        es = rng.integers(1, n + 1, size=extra)
        ed = rng.integers(1, n + 1, size=extra)
        src = np.concatenate([parents, es])
        dst = np.concatenate([targets, ed])
        keep = src != dst
        pairs = np.unique(dst[keep] * (n + 1) + src[keep])
        return cls(n, pairs % (n + 1), pairs // (n + 1), np.ones(pairs.size))


#: Points from which :func:`nearest_neighbours` queries its KD-tree on every core.
PARALLEL_KNN_POINTS = 16384


def nearest_neighbours(positions: np.ndarray, k: int) -> np.ndarray:
    """Each point's ``k`` nearest other points, ``(m, k)`` indices, of ``positions (d, m)`` (KD-tree, O(m log m)).

    The neighbour rule of (3.13), nearest first; the viewer applies it to the recorded positions of runs
    written before the links were recorded.
    """
    from scipy.spatial import cKDTree

    m = positions.shape[1]
    # an unbalanced, non-compacted tree builds faster and queries as fast for points that move a little
    tree = cKDTree(positions.T, balanced_tree=False, compact_nodes=False)
    # threads pay only for large teams: each query with workers=-1 starts them afresh (measured: 1.5 ms per
    # query of 4 robots, 8x the search itself); the neighbours are the same whatever the number of workers
    _, idx = tree.query(positions.T, k=k + 1, workers=-1 if m >= PARALLEL_KNN_POINTS else 1)
    idx = np.atleast_2d(idx)
    own = np.arange(m)[:, None]
    # drop each robot itself (the first hit, or wherever a tie put it)
    keep = idx != own
    first = np.argsort(~keep, axis=1, kind="stable")[:, :k]
    return np.take_along_axis(idx, first, axis=1)
