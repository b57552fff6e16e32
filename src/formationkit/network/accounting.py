"""Counting the information agents exchange (what Remarks 4.19, 4.20 and 4.24 claim)."""

from __future__ import annotations

from dataclasses import dataclass

from ..graphs import Topology
from ..protocols.base import Protocol

__all__ = ["Exchange", "exchange_per_step"]

FLOAT_BYTES = 8


@dataclass(frozen=True)
class Exchange:
    """Floats exchanged in one integration step.

    Attributes
    ----------
    floats_sent_per_agent : int
        Floats one agent broadcasts per step (the sum of its declared messages).
    floats_per_link : int
        Floats crossing one directed link per step.
    links : int
        Directed links (leader links included).
    floats_received_per_agent : float
        Mean over followers of the floats received per step.
    """

    floats_sent_per_agent: int
    floats_per_link: int
    links: int
    floats_received_per_agent: float

    @property
    def bytes_sent_per_agent(self) -> int:
        return self.floats_sent_per_agent * FLOAT_BYTES


def exchange_per_step(protocol: Protocol, topology: Topology) -> Exchange:
    """Count the floats of ``protocol``'s declared messages on ``topology``."""
    per_msg = sum(m.size for m in protocol.messages)
    return Exchange(
        floats_sent_per_agent=per_msg,
        floats_per_link=per_msg,
        links=topology.n_edges,
        floats_received_per_agent=per_msg * topology.n_edges / topology.n_followers,
    )
