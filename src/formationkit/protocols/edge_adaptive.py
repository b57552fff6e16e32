"""Protocol (4.11): edge-based adaptive TVF tracking on an undirected follower graph (Theorem 4.16)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .base import Field, Measurements, Message, Received
from .common import ObserverGains, column_dot

__all__ = ["EdgeAdaptiveProtocol"]


@dataclass(frozen=True, eq=False)
class EdgeAdaptiveProtocol:
    """Protocol (4.11): one adaptive coupling weight per communication link.

    For follower ``i`` and each in-edge ``j -> i`` (the leader edge ``0 -> i``
    carries the weight ``c_i``)::

        u_i    = u_{i,r} + K v_i
        v_i'   = (A + BK) v_i + F sum_j a_ij c_ij (cbar_ij - y_ij)
        c_ij'  = k a_ij (cbar_ij - y_ij)^T Gamma (cbar_ij - y_ij)      (Gamma = I)

    with ``cbar_i = C(v_i + h_i)`` (4.12).  Each agent transmits
    ``s_j = C(v_j + h_j) - y_j`` (``q`` floats), so ``cbar_ij - y_ij = s_i - s_j``.
    On an undirected follower graph with ``c_ij(0) = c_ji(0)`` the two copies
    of a link's weight stay equal (proof of Theorem 4.16); the graph check in
    :func:`formationkit.design` refuses a directed follower graph.

    Parameters
    ----------
    gains : ObserverGains
        ``F = -P C^T`` with ``P^-1`` from LMI (4.15).
    k : float
        Adaptation gain ``k_ij = k_i = k > 0``.
    """

    gains: ObserverGains
    k: float = 1.0

    equation = "(4.11)"
    uses_state = False
    needs_relative = True
    needs_heard = False
    needs_edges = True
    needs_leader_difference = False
    smooth = True

    @property
    def messages(self) -> tuple[Message, ...]:
        return (Message("s", self.gains.agent.q, "C(v_j + h_j) - y_j (leader: -y_0)"),)

    @property
    def fields(self) -> tuple[Field, ...]:
        return (Field("v", self.gains.agent.n, "distributed observer of the TVF error"),)

    @property
    def edge_fields(self) -> tuple[Field, ...]:
        return (Field("c_edge", 1, "adaptive coupling weight c_ij of in-edge j -> i"),)

    def transmit(self, own: Measurements, z: np.ndarray) -> dict[str, np.ndarray]:
        """What every node sends: ``s_j = C(v_j + h_j) - y_j`` (the leader's ``-y_0``).

        Parameters
        ----------
        own : Measurements
            Measurements of nodes ``0..N`` (column 0 the leader, ``h_0 = 0``).
        z : (n, N+1) array
            Observer states ``v`` of nodes ``0..N`` (the leader's are zero).

        Returns
        -------
        dict of str to array
            ``"s"``: ``(q, N+1)``.
        """
        v = z[: self.gains.agent.n]
        return {"s": self.gains.agent.output(v + own.h) - own.y}

    def hold(self, own, z, ze, received):
        """Nothing to hold: (4.11) is smooth.

        Parameters
        ----------
        own : Measurements
            The followers' measurements.
        z : (n, N) array
            The followers' observer states ``v``.
        ze : (1, E) array
            The coupling weights ``c_ij`` of the in-edges.
        received : Received
            The in-neighbours' messages.

        Returns
        -------
        None
        """
        return None

    def derivative(self, own: Measurements, z: np.ndarray, ze: np.ndarray, received: Received, held):
        """Inputs and state rates of (4.11).

        Parameters
        ----------
        own : Measurements
            The followers' measurements (``u_r`` the reference inputs of (4.5)).
        z : (n, N) array
            The followers' observer states ``v``.
        ze : (1, E) array
            The coupling weights ``c_ij`` of the in-edges ``j -> i`` (the leader edge's is ``c_i``).
        received : Received
            ``edge_difference["s"]`` (``s_i - s_j = cbar_ij - y_ij`` per in-edge) and ``edge_weights``
            (``a_ij``).
        held : None
            Unused (the protocol is smooth).

        Returns
        -------
        u : (p, N) array
            ``u_i = u_{i,r} + K v_i``.
        dz : (n, N) array
            ``v_i'``.
        dze : (1, E) array
            ``c_ij' = k a_ij (cbar_ij - y_ij)^T (cbar_ij - y_ij)``.
        """
        g = self.gains
        v = z
        d = received.edge_difference["s"]  # (q, E): s_i - s_j on edge j -> i
        a = received.edge_weights  # (E,)
        c = ze[0]
        drive = received.sum_into_followers(d * (a * c))
        dv = g.observer_rate(v, None, drive)
        dce = (self.k * a * column_dot(d, d))[None, :]
        return own.u_r + g.K @ v, dv, dce
