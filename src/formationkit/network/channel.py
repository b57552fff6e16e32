"""What each agent receives from its in-neighbours.

The channel is the only place where the graph meets the protocols: it turns
what every node transmitted (``(N+1, size)`` arrays, row 0 the leader) into
what each follower receives (:class:`~formationkit.protocols.base.Received`).
The combination ``sum_j a_ij (m_i - m_j)`` is one product with the follower
rows ``[L2 L1]`` of the Laplacian (4.8), for all messages at once, so no
Python loop runs over agents or edges.  Small fleets use a dense copy of those
rows (a sparse product costs tens of microseconds of fixed overhead, which
dominates a 10-agent step); large fleets use CSR.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from ..graphs import Topology
from ..protocols.base import Protocol, Received

__all__ = ["PerfectChannel"]


class PerfectChannel:
    """A fixed topology without delay or loss (the network assumed in chapter 4).

    Parameters
    ----------
    topology : Topology
    protocol : Protocol
        Decides which views of the messages are built.
    """

    #: Fleets up to this many nodes use dense Laplacian rows.
    DENSE_LIMIT = 256

    def __init__(self, topology: Topology, protocol: Protocol) -> None:
        self.topology = topology
        rows = topology.follower_rows
        # messages are (size, N+1): the result is m @ [L2 L1]^T, one row per message component
        small = topology.n_nodes <= self.DENSE_LIMIT
        self._dense_T = rows.T.toarray() if small else None
        self._sparse = None if small else rows
        sizes = [m.size for m in protocol.messages]
        self._names = [m.name for m in protocol.messages]
        self._splits = np.cumsum(sizes)[:-1]
        self._needs_edges = protocol.needs_edges
        self._needs_leader = protocol.needs_leader_difference
        if self._needs_edges:
            self._src = topology.sources
            self._dst = topology.targets
            self._weights = topology.weights
            n, e = topology.n_followers, topology.n_edges
            self._gather = sp.csr_matrix((np.ones(e), (self._dst - 1, np.arange(e))), shape=(n, e))
        if self._needs_leader:
            hears = topology.leader_weights > 0
            self._leader_mask = np.where(hears, 1.0, np.nan)

    def _relative(self, m: np.ndarray) -> np.ndarray:
        """``sum_j a_ij (m_i - m_j)`` for ``m (k, N+1)``; returns ``(k, N)``."""
        if self._dense_T is not None:
            return m @ self._dense_T
        return np.vstack([self._sparse @ row for row in m])

    def receive(self, t: float, sent: dict[str, np.ndarray]) -> Received:
        """Deliver ``sent`` (name -> ``(size, N+1)``) to every follower."""
        if len(self._names) == 1:
            name = self._names[0]
            relative = {name: self._relative(sent[name])}
        else:
            stacked = self._relative(np.vstack([sent[name] for name in self._names]))
            relative = dict(zip(self._names, np.vsplit(stacked, self._splits)))
        if not (self._needs_edges or self._needs_leader):
            return Received(relative)
        kwargs = {}
        if self._needs_edges:
            kwargs["edge_difference"] = {name: m[:, self._dst] - m[:, self._src] for name, m in sent.items()}
            kwargs["edge_weights"] = self._weights
            kwargs["gather"] = self._gather
        if self._needs_leader:
            kwargs["from_leader"] = {name: (m[:, 1:] - m[:, :1]) * self._leader_mask for name, m in sent.items()}
        return Received(relative, **kwargs)
