"""What a protocol is: declared messages, declared states, and a local update.

A protocol never sees the graph.  Each step the engine hands it

* ``own``: the agents' own measurements (:class:`Measurements`);
* ``z``: their protocol states (observer ``v_i``, coupling ``c_i``, ...);
* ``received``: what their in-neighbours transmitted, already combined by
  the network as ``sum_j a_ij (m_i - m_j)`` (:class:`Received`).

and gets back the control inputs ``u_i`` and the state derivatives.

**Layout: component-major.**  Every batched array has the component as its
first axis and the agent as its last: ``y`` is ``(q, N+1)``, ``v`` is
``(n, N)``.  Column ``i`` is agent ``i`` (in :meth:`transmit`, column 0 is the
leader, whose protocol states are zero and whose offset is ``h_0 = 0``).  An
agent's handful of components then become a handful of contiguous rows, and
the products with ``A``, ``B``, ``K``, ``F`` are ``(n x n) @ (n x N)`` matrix
products: measured on this project's 2-core machine, operations on ``(N, 4)``
slices of an agent-major state ran about ten times slower per element than
on contiguous rows (see ``benchmarks/``).

Every operation acts column by column, so agent i's update depends only on
column i of ``own`` and ``z`` and on column i of ``received``: locality by
construction, checked by the tests that perturb non-neighbours.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import NamedTuple
from typing import Protocol as TypingProtocol

import numpy as np

from .common import column_dot

__all__ = ["Message", "Field", "Measurements", "Received", "Protocol", "switching_unit"]


@dataclass(frozen=True)
class Message:
    """One signal an agent transmits to its out-neighbours every step.

    Attributes
    ----------
    name : str
    size : int
        Number of floats per agent per step.
    description : str
        What it is, in the thesis's symbols (``"C(v_j + h_j) - y_j"``).
    """

    name: str
    size: int
    description: str


@dataclass(frozen=True)
class Field:
    """A protocol state held by each agent (or each in-edge): name and size."""

    name: str
    size: int
    description: str


class Measurements(NamedTuple):
    """What an agent measures of itself, batched over nodes ``0..N``.

    In :meth:`Protocol.transmit` the arrays cover nodes ``0..N`` (column 0 the
    leader); in :meth:`Protocol.derivative` the followers ``1..N`` only.

    Attributes
    ----------
    y : (q, N+1) or (q, N) array
        Outputs ``y_i = C x_i``.
    h : (n, N+1) or (n, N) array
        Formation offsets ``h_i(t)`` (leader column: zero).
    u_r : (p, N) array
        Reference inputs of (4.5), ``u_{i,r} = B^+ (h_i' - A h_i)``, followers only.
    x : (n, N+1) or (n, N) array, or None
        Full states; ``None`` unless the protocol declares ``uses_state``.
    """

    y: np.ndarray
    h: np.ndarray
    u_r: np.ndarray
    x: np.ndarray | None = None


class Received:
    """Messages of in-neighbours, as the network delivers them to each follower.

    Attributes
    ----------
    relative : mapping of name to (size, N) arrays
        ``sum_{j in N_i, leader included} a_ij (m_i - m_j)`` for each message (laws that read it).
    edge_difference : mapping of name to (size, E) arrays
        ``m_i - m_j`` for every in-edge ``j -> i`` (edge-based protocols only).
    edge_weights : (E,) array or None
        ``a_ij`` of those edges, as each receiver knows its own in-links.
    from_leader : mapping of name to (size, N) arrays
        ``m_i - m_0`` for followers that hear the leader (NaN for the others).
    heard : mapping of name to (size, E) arrays
        ``m_j`` as receiver i holds it, for every in-edge ``j -> i`` in force (delayed, or the last one
        received where the link lost this step's); laws that declare ``needs_heard``.
    delivered : (E,) bool array or None
        Which in-edges delivered this step's message (None: all of them).
    sent : mapping of name to (size, N+1) arrays, or None
        The messages as sent, where the network delivers them as they are (no delay, no loss): ``heard``
        then follows from them, built on first use.
    """

    __slots__ = (
        "_heard",
        "_links",
        "_sent",
        "delivered",
        "edge_difference",
        "edge_weights",
        "from_leader",
        "relative",
    )

    def __init__(
        self,
        relative: Mapping,
        *,
        edge_difference: Mapping | None = None,
        edge_weights: np.ndarray | None = None,
        from_leader: Mapping | None = None,
        heard: Mapping | None = None,
        delivered: np.ndarray | None = None,
        links=None,
        sent: Mapping | None = None,
    ) -> None:
        self.relative = relative
        self.edge_difference = edge_difference or {}
        self.edge_weights = edge_weights
        self.from_leader = from_leader or {}
        self._heard = heard
        self._sent = sent
        self.delivered = delivered
        self._links = links

    @property
    def heard(self) -> Mapping:
        """Each message as every in-edge delivered it, ``(size, E)`` (see the class docstring)."""
        if self._heard is None:
            src = self._links.src if self._links is not None else None
            self._heard = {} if self._sent is None else {name: m[:, src] for name, m in self._sent.items()}
        return self._heard

    def sum_into_followers(self, per_edge: np.ndarray) -> np.ndarray:
        """Sum ``(k, E)`` per-in-edge values into their receiving followers, ``(k, N)``."""
        gather = self._links.gather
        return np.vstack([gather @ row for row in per_edge])

    def heard_at(self, name: str, edges: np.ndarray) -> np.ndarray:
        """``(size, *edges.shape)``: message ``name`` as the receivers of the in-edges ``edges`` (indices into
        the topology in force, e.g. a link rule's slots) hold it."""
        if self._sent is not None:  # delivered as sent: one gather from the senders' columns
            return self._sent[name][:, self._links.src[edges]]
        return self.heard[name][:, edges]

    def from_leader_heard(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """``(m_0 as each follower holds it (size, N), delivered this step (N,) bool)``; NaN and False for
        followers that do not hear the leader."""
        edge = self._links.leader_edge
        has = edge >= 0
        if self._sent is not None and has.all():  # every follower holds the leader's message as sent: a view
            m0 = self._sent[name][:, :1]
            return np.broadcast_to(m0, (m0.shape[0], edge.size)), has
        values = self.heard[name]
        out = np.full((values.shape[0], edge.size), np.nan)
        out[:, has] = values[:, edge[has]]
        fresh = has.copy()
        if self.delivered is not None:
            fresh[has] = self.delivered[edge[has]]
        return out, fresh


class Protocol(TypingProtocol):
    """Interface every protocol implements (see module docstring).

    Attributes
    ----------
    equation : str
        Thesis equation number, e.g. ``"(4.34)"``.
    messages : tuple of Message
    fields : tuple of Field
        Per-agent protocol states, in storage order.
    edge_fields : tuple of Field
        Per-in-edge protocol states (edge-based protocols only).
    uses_state : bool
        True if the protocol reads full states (not output-only).
    needs_relative, needs_edges, needs_leader_difference, needs_heard : bool
        Which views of :class:`Received` the protocol reads (``relative``, ``edge_difference``,
        ``from_leader``, ``heard``).
    smooth : bool
        False if the right-hand side has discontinuous terms (held over a step).
    """

    equation: str
    messages: tuple[Message, ...]
    fields: tuple[Field, ...]
    edge_fields: tuple[Field, ...]
    uses_state: bool
    needs_relative: bool
    needs_edges: bool
    needs_leader_difference: bool
    needs_heard: bool
    smooth: bool

    def transmit(self, own: Measurements, z: np.ndarray) -> dict[str, np.ndarray]:
        """What every node (leader column 0 included) sends: name -> (size, N+1)."""

    def hold(self, own: Measurements, z: np.ndarray, ze: np.ndarray, received: Received) -> object:
        """Terms evaluated once at the start of a step and held constant within it."""

    def derivative(
        self, own: Measurements, z: np.ndarray, ze: np.ndarray, received: Received, held: object
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return ``(u (p, N), dz (width, N), dze (edge_width, E))`` for the followers."""


def switching_unit(z: np.ndarray, epsilon: float) -> np.ndarray:
    """Per-agent unit vector of (4.58): ``X(z) = z / ||z||`` (0 at 0).

    With ``epsilon > 0`` the boundary-layer version ``z / (||z|| + epsilon)``,
    which is continuous and removes chattering at the price of a residual
    error of order ``epsilon``.

    Parameters
    ----------
    z : (p, N) array, one column per agent
    epsilon : float
        0 for the discontinuous function of (4.58).
    """
    norm = np.sqrt(column_dot(z, z))
    if epsilon > 0:
        return z / (norm + epsilon)
    out = np.zeros_like(z)
    np.divide(z, norm, out=out, where=norm > 0)
    return out
