"""The background protocols of section 4.2 that chapter 4 argues against: (4.3) and (4.9), as baselines.

Both read full states, their own and their neighbours' (the thesis, after (4.9): "the state information
x_i(t) and x_j(t) in (4.9) may not be always available"), and (4.3) needs global information: its
constant coupling gain must exceed a bound set by the eigenvalues of the whole graph's Laplacian (the
thesis, after (4.3): "the condition for reaching consensus depends on ... the nonzero eigenvalues of the
Laplacian matrix"; Remark 4.15: the fully distributed protocols do not depend on "the minimal positive
eigenvalue of the Laplacian matrix").  Written for the leader-follower TVF problem of chapter 4 with the
offsets ``h_i`` and the reference input ``u_{i,r}`` of (4.5), so that they run on the same scenarios as
(4.11)-(4.56) and ``compare-protocols`` can put them side by side.

Each declares what it needs: ``uses_state`` (full states), its messages (``x_j - h_j``, ``n`` floats, what
:mod:`formationkit.network.accounting` counts) and :attr:`global_information` (what an agent must know of
the whole graph to be given its gains; empty for a fully distributed protocol).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .base import Field, Measurements, Message, Received
from .common import column_dot

__all__ = ["StaticConsensusProtocol", "AdaptiveStateProtocol", "closed_loop_matrix", "coupling_bound"]


def coupling_bound(L1: np.ndarray) -> float:
    """``1 / min Re lambda(L1)``: the smallest constant coupling gain ``c`` of (4.3) that the design of [20]
    guarantees (``K = -B^T P^-1`` with ``A P + P A^T - 2 B B^T < 0``: ``A + sigma B K`` is Hurwitz for every
    complex ``sigma`` with ``Re sigma >= 1``).

    Parameters
    ----------
    L1 : (N, N) array
        The follower block of the Laplacian (4.8), the leader links ``a_i0`` on its diagonal.

    Returns
    -------
    float
        The bound; it needs every eigenvalue of ``L1``, i.e. the whole graph: global information.
    """
    return 1.0 / float(np.min(np.linalg.eigvals(np.asarray(L1, float)).real))


def closed_loop_matrix(A: np.ndarray, BK: np.ndarray, L: np.ndarray) -> np.ndarray:
    """``I_N (x) A + L (x) B K``: the TVF error dynamics ``x~' = (I (x) A + L (x) BK) x~`` of (4.3) (``L = c L1``)
    or of (4.9) with its coupling weights frozen (``L`` the Laplacian block weighted by ``c_ij a_ij``).

    The stacking is agent-major: ``x~ = [x~_1; ...; x~_N]``.

    Parameters
    ----------
    A : (n, n) array
        The agents' model (4.4).
    BK : (n, n) array
        ``B K`` of the protocol.
    L : (N, N) array
        The (weighted) follower block of the Laplacian.

    Returns
    -------
    (N n, N n) array
    """
    N = L.shape[0]
    return np.kron(np.eye(N), A) + np.kron(L, BK)


@dataclass(frozen=True, eq=False)
class StaticConsensusProtocol:
    """Protocol (4.3) of [20] for leader-follower TVF tracking, with a constant coupling gain ``c``.

    For follower ``i``::

        u_i = u_{i,r} + c K [ sum_j a_ij ((x_i - h_i) - (x_j - h_j)) + a_i0 (x_i - h_i - x_0) ]

    (4.3) with the neighbours' states shifted by their offsets (the TVF form of (4.9) without adaptation) and
    the reference input of (4.5) that (4.11)-(4.56) add as ``K_h h_i``.  The TVF error obeys
    ``x~' = (I (x) A + c L1 (x) B K) x~`` (:func:`closed_loop_matrix`): it converges iff every
    ``A + c lambda_k B K`` is Hurwitz, ``lambda_k`` the eigenvalues of ``L1``.  With [20]'s ``K`` this holds
    for ``c >= 1 / min Re lambda_k`` (:func:`coupling_bound`), a bound no agent can compute from its own
    links.

    Parameters
    ----------
    K : (p, n) array
        The consensus gain ``K = -B^T P^-1`` (``A P + P A^T - 2 B B^T < 0``).
    c : float
        The constant coupling gain ``c > 0``.
    n : int
        State dimension (the size of the message ``x_j - h_j``).
    """

    K: np.ndarray
    c: float
    n: int

    equation = "(4.3)"
    uses_state = True
    needs_relative = True
    needs_heard = False
    needs_edges = False
    needs_leader_difference = False
    smooth = True
    edge_fields = ()
    fields = ()
    global_information = (
        "min Re lambda(L1) of the whole graph's Laplacian: the coupling gain must satisfy c >= 1 / min Re lambda",
    )

    @property
    def messages(self) -> tuple[Message, ...]:
        return (Message("xh", self.n, "x_j - h_j, the full state less the offset (leader: x_0)"),)

    def transmit(self, own: Measurements, z: np.ndarray) -> dict[str, np.ndarray]:
        """What every node sends: ``x_j - h_j`` (the leader's ``x_0``).

        Parameters
        ----------
        own : Measurements
            Measurements of nodes ``0..N``, full states included (``uses_state``).
        z : (0, N+1) array
            No protocol states.

        Returns
        -------
        dict of str to array
            ``"xh"``: ``(n, N+1)``.
        """
        return {"xh": own.x - own.h}

    def hold(self, own, z, ze, received):
        """Nothing to hold: (4.3) is smooth.

        Parameters
        ----------
        own : Measurements
            The followers' measurements.
        z : (0, N) array
            No protocol states.
        ze : empty array
            No per-edge states.
        received : Received
            The in-neighbours' messages.

        Returns
        -------
        None
        """
        return None

    def derivative(self, own: Measurements, z: np.ndarray, ze: np.ndarray, received: Received, held):
        """The inputs of (4.3) (class docstring); no state rates.

        Parameters
        ----------
        own : Measurements
            The followers' measurements (``u_r`` the reference inputs of (4.5)).
        z : (0, N) array
            No protocol states; returned as their (empty) rate.
        ze : empty array
            No per-edge states; returned as their rate.
        received : Received
            ``relative["xh"]``: ``sum_j a_ij ((x_i - h_i) - (x_j - h_j))``, the leader included.
        held : None
            Unused.

        Returns
        -------
        u : (p, N) array
        dz : (0, N) array
        dze : empty array
        """
        return own.u_r + self.c * (self.K @ received.relative["xh"]), z, ze


@dataclass(frozen=True, eq=False)
class AdaptiveStateProtocol:
    """Protocol (4.9) of [36] for leader-follower TVF tracking: relative states, one adaptive weight per link.

    For follower ``i`` and each in-edge ``j -> i`` (the leader edge ``0 -> i`` included, ``h_0 = 0``)::

        u_i    = u_{i,r} + K_2 sum_j c_ij a_ij [(x_i - x_j) - (h_i - h_j)]
        c_ij'  = k a_ij xi_ij^T Gamma xi_ij,    xi_ij = (x_i - h_i) - (x_j - h_j),  Gamma = P^-1 B B^T P^-1

    The thesis prints (4.9) without its adaptation law; this is the edge law of (4.11) on states, with
    ``K_2 = -B^T P^-1`` and ``Gamma`` of [78]'s state-feedback edge-based protocol (``A P + P A^T - 2 B B^T <
    0``; converges on an undirected follower graph with ``c_ij(0) = c_ji(0)``, as (4.11)).  ``K_1 x_i`` of
    (4.9) assigns the formation reference's motion; here the leader's ``x_0' = A x_0`` does (``K_1 = 0``), and
    the offsets' compatibility is the reference input ``u_{i,r}`` of (4.5), as in (4.11)-(4.56).  No global
    information is needed (the weights adapt), but every agent needs its own full state and sends it.

    Parameters
    ----------
    K : (p, n) array
        ``K_2 = -B^T P^-1``.
    Gamma : (n, n) array
        ``P^-1 B B^T P^-1``.
    k : float
        Adaptation gain ``k_ij = k > 0``.
    """

    K: np.ndarray
    Gamma: np.ndarray
    k: float = 1.0

    equation = "(4.9)"
    uses_state = True
    needs_relative = False
    needs_heard = False
    needs_edges = True
    needs_leader_difference = False
    smooth = True
    fields = ()
    global_information = ()

    @property
    def messages(self) -> tuple[Message, ...]:
        return (Message("xh", self.K.shape[1], "x_j - h_j, the full state less the offset (leader: x_0)"),)

    @property
    def edge_fields(self) -> tuple[Field, ...]:
        return (Field("c_edge", 1, "adaptive coupling weight c_ij of in-edge j -> i"),)

    def transmit(self, own: Measurements, z: np.ndarray) -> dict[str, np.ndarray]:
        """What every node sends: ``x_j - h_j`` (the leader's ``x_0``).

        Parameters
        ----------
        own : Measurements
            Measurements of nodes ``0..N``, full states included (``uses_state``).
        z : (0, N+1) array
            No per-agent protocol states.

        Returns
        -------
        dict of str to array
            ``"xh"``: ``(n, N+1)``.
        """
        return {"xh": own.x - own.h}

    def hold(self, own, z, ze, received):
        """Nothing to hold: (4.9) is smooth.

        Parameters
        ----------
        own : Measurements
            The followers' measurements.
        z : (0, N) array
            No per-agent protocol states.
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
        """Inputs and weight rates of (4.9) (class docstring).

        Parameters
        ----------
        own : Measurements
            The followers' measurements (``u_r`` the reference inputs of (4.5)).
        z : (0, N) array
            No per-agent protocol states; returned as their (empty) rate.
        ze : (1, E) array
            The coupling weights ``c_ij`` of the in-edges ``j -> i`` (the leader edge's included).
        received : Received
            ``edge_difference["xh"]`` (``xi_ij`` per in-edge) and ``edge_weights`` (``a_ij``).
        held : None
            Unused.

        Returns
        -------
        u : (p, N) array
        dz : (0, N) array
        dze : (1, E) array
            ``c_ij' = k a_ij xi_ij^T Gamma xi_ij``.
        """
        d = received.edge_difference["xh"]  # (n, E)
        a = received.edge_weights
        drive = received.sum_into_followers(d * (a * ze[0]))
        dce = (self.k * a * column_dot(self.Gamma @ d, d))[None, :]
        return own.u_r + self.K @ drive, z, dce
