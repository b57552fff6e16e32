"""The state of every link at every saved time, for the record (what the viewer colours the graph by).

The channel keeps the topologies it put in force (:attr:`NetworkChannel.topology_log`); this module turns
them, the faults and the channel's effects into one flag set per candidate link and saved time.  The
candidate links are the scenario's graph and every link that was in force at some step of the run, so a
link cut by a fault or by the schedule is still listed (with why it is down).
"""

from __future__ import annotations

import enum
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..graphs import Topology

__all__ = ["LinkRecord", "LinkState", "link_states"]


class LinkState(enum.IntFlag):
    """Flags of one directed link ``j -> i`` at one time (CF ``flag_masks``).

    A link in force is ``UP``, possibly with ``LOSSY`` and ``DELAYED``; a link not in force has exactly one
    reason, ``CUT_BY_FAULT`` taking precedence (a link whose source failed is cut by the fault even where
    the schedule drops it too), then ``OUT_OF_RANGE`` for distance-based links, else ``CUT_BY_SCHEDULE``.
    """

    UP = 1  # in force: i hears j
    LOSSY = 2  # in force, subject to packet loss (network.loss)
    DELAYED = 4  # in force, messages arrive tau > 0 late (network.output_delay)
    CUT_BY_SCHEDULE = 8  # not in the graph of network.schedule in force
    CUT_BY_FAULT = 16  # removed by a network.faults entry (the link, or its source agent, failed)
    OUT_OF_RANGE = 32  # network.range: the agents are too far apart


@dataclass(frozen=True)
class LinkRecord:
    """Link states of a run at its saved times.

    Attributes
    ----------
    sources, targets : (L,) int arrays
        Link ``sources[k] -> targets[k]`` (node ids, 0 the leader).
    states : (T, L) uint8 array
        :class:`LinkState` flags at each saved time.
    delay : (T,) float array or None
        The message delay in force [s], where the network delays messages.
    """

    sources: np.ndarray
    targets: np.ndarray
    states: np.ndarray
    delay: np.ndarray | None

    def to_variables(self) -> tuple[dict, dict]:
        """``(data, coords)`` entries for a run's Dataset (``link_state``, ``message_delay``)."""
        flags = list(LinkState)
        data = {
            "link_state": (
                ("time", "link"),
                self.states,
                {
                    "long_name": "state of link link_source -> link_target (the target hears the source)",
                    "flag_masks": np.array([int(f) for f in flags], dtype=np.uint8),
                    "flag_meanings": " ".join(f.name.lower() for f in flags),
                    "units": "1",
                },
            )
        }
        if self.delay is not None:
            data["message_delay"] = (
                ("time",),
                self.delay,
                {"long_name": "message delay in force (output delay)", "units": "s"},
            )
        coords = {
            "link": np.arange(self.sources.size),
            "link_source": ("link", self.sources),
            "link_target": ("link", self.targets),
        }
        return data, coords


def _keys(topology: Topology, n_nodes: int) -> np.ndarray:
    return np.asarray(topology.sources, np.int64) * n_nodes + np.asarray(topology.targets, np.int64)


def link_states(
    times: np.ndarray,
    pieces: Sequence[tuple[float, float, Topology]],
    base: Topology,
    *,
    faults: Sequence = (),
    ranged: bool = False,
    loss=None,
    delay=None,
) -> LinkRecord:
    """Flag every candidate link at every saved time.

    Parameters
    ----------
    times : (T,) array
        Saved times [s].
    pieces : sequence of (start, end, Topology)
        The topologies in force, as :meth:`NetworkChannel.topology_pieces` gives them (a single
        piece with ``base`` on a perfect network).
    base : Topology
        The scenario's graph (its links are candidates even when never in force).
    faults : sequence of scenario ``Fault`` (``time``, ``link``, ``agent``)
    ranged : bool
        Links follow inter-agent distances (a link not in force is out of range).
    loss : scenario ``Loss`` or None
        The loss the channel applies (None: lossless); ``loss.links`` says which links.
    delay : callable ``t -> tau`` [s] or None
        The message delay the channel applies.
    """
    times = np.asarray(times, float)
    n_nodes = base.n_nodes
    per_piece = [_keys(g, n_nodes) for _, _, g in pieces]
    keys = np.unique(np.concatenate([_keys(base, n_nodes), *per_piece]))
    src, dst = keys // n_nodes, keys % n_nodes
    starts = np.array([s for s, _, _ in pieces], float)
    piece = np.clip(np.searchsorted(starts, times, side="right") - 1, 0, len(pieces) - 1)
    in_force = np.stack([np.isin(keys, k) for k in per_piece])[piece]  # (T, L)
    faulted = np.zeros(in_force.shape, dtype=bool)
    for f in faults:
        hit = (src == f.link[0]) & (dst == f.link[1]) if f.link is not None else src == f.agent
        faulted |= (times[:, None] >= f.time) & hit[None, :]
    down = LinkState.OUT_OF_RANGE if ranged else LinkState.CUT_BY_SCHEDULE
    states = np.where(
        in_force, np.uint8(LinkState.UP), np.where(faulted, np.uint8(LinkState.CUT_BY_FAULT), np.uint8(down))
    ).astype(np.uint8)
    if loss is not None:
        lossy = np.ones(keys.size, bool) if loss.links == "all" else src == 0
        states |= (in_force & lossy[None, :]).astype(np.uint8) * np.uint8(LinkState.LOSSY)
    tau = None
    if delay is not None:
        tau = np.array([float(delay(t)) for t in times])
        states |= (in_force & (tau > 0)[:, None]).astype(np.uint8) * np.uint8(LinkState.DELAYED)
        if not (tau > 0).any():
            tau = None  # a zero delay changes nothing, in the record as in the run
    return LinkRecord(src, dst, states, tau)
