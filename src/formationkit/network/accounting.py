"""Counting the information agents exchange (what Remarks 4.19, 4.20 and 4.24 claim)."""

from __future__ import annotations

from dataclasses import dataclass

from ..graphs import Topology
from ..protocols.base import Protocol

__all__ = ["Exchange", "exchange_per_step", "network_report"]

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


def network_report(channel, protocol: Protocol, topology: Topology, dt: float, t_end: float) -> dict:
    """What the network did during a run: cut-off intervals and the traffic, measured by the channel.

    Parameters
    ----------
    channel : PerfectChannel or NetworkChannel
        The run's channel, after the run.
    protocol, topology, dt
        The run's protocol, the scenario's graph and the step [s].
    t_end : float
        The last recorded time [s].

    Returns
    -------
    dict
        For ``metrics.json["network"]``: ``no_spanning_tree_intervals`` (a list of
        ``{start, end, cut_off}``), ``bytes_sent_per_agent_per_s``, ``bytes_per_link_per_s``,
        ``delivered_fraction`` and ``cut_off_by_loss`` (followers that no message from the
        leader reached through links that delivered at least once).
    """
    from .schedule import cut_off_intervals

    ex = exchange_per_step(protocol, topology)
    report = {
        "floats_sent_per_agent_step": ex.floats_sent_per_agent,
        "bytes_sent_per_agent_per_s": ex.bytes_sent_per_agent / dt,
        "bytes_per_link_per_s": ex.floats_per_link * FLOAT_BYTES / dt,
        "no_spanning_tree_intervals": [],
        "delivered_fraction": 1.0,
    }
    measured = channel.measured(t_end)
    if measured:
        pieces = measured["pieces"]
        report["no_spanning_tree_intervals"] = [c.to_dict() for c in cut_off_intervals(pieces)]
        if measured["delivered_fraction"] is not None:
            report["delivered_fraction"] = measured["delivered_fraction"]
        report["topology_switches"] = max(0, len(pieces) - 1)
        # followers that no message could reach: links that never delivered anything are absent
        reached = Topology.from_edges(topology.n_followers, measured["ever_delivered"])
        report["cut_off_by_loss"] = [
            i for i in reached.unreachable if all(i not in c.cut_off for c in cut_off_intervals(pieces))
        ]
    return report
