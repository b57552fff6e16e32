"""Link rules: which links are in force at a step (who hears whom), apart from what the links do to messages.

A rule turns the time and what the nodes transmit (their outputs, ``(q, N+1)``, column 0 the leader)
into the :class:`~formationkit.graphs.Topology` in force for the step.  The channel applies its effects
(delay, loss, noise: :mod:`formationkit.network.effects`) to whatever links the rule puts in force.

* :class:`FixedLinks`: the scenario's graph, for the whole run (chapter 4's network; chapter 2's leader
  broadcast, every robot hearing node 0, Assumption 1).
* :class:`ScheduledLinks`: graphs in force over time, faults folded in (``network.schedule``).
* :class:`RangeLinks`: ``j -> i`` while the two are closer than a radius, with hysteresis (``network.range``).
* :class:`NearestLinks`: each follower hears its ``k`` nearest other followers and the leader (chapter 3's
  coordination (3.13), and the shape broadcast ``0 -> i``).

A rule holds the run state it needs (the range links in force, the last neighbour sets), so it is built for
one run, as the channel is.
"""

from __future__ import annotations

from typing import Protocol as TypingProtocol

import numpy as np

from ..graphs import Topology, nearest_neighbours
from .schedule import TopologySchedule

__all__ = ["LinkRule", "FixedLinks", "ScheduledLinks", "RangeLinks", "NearestLinks"]


class LinkRule(TypingProtocol):
    """What every link rule offers the channel.

    Attributes
    ----------
    fixed : bool
        The same topology at every step (the channel then never switches).
    ranged : bool
        A link not in force is out of range (rather than cut by a schedule), for the run's link record.
    """

    fixed: bool
    ranged: bool

    def at(self, t: float, outputs: np.ndarray) -> Topology:
        """The topology in force for the step that starts at ``t``, from the nodes' outputs ``(q, N+1)``."""


class FixedLinks:
    """The same graph at every step.

    Parameters
    ----------
    topology : Topology
    """

    fixed = True
    ranged = False

    def __init__(self, topology: Topology) -> None:
        self.topology = topology

    def at(self, t: float, outputs: np.ndarray) -> Topology:
        return self.topology


class ScheduledLinks:
    """The graph of ``network.schedule`` in force at ``t`` (faults folded in).

    Parameters
    ----------
    schedule : TopologySchedule
    """

    fixed = False
    ranged = False

    def __init__(self, schedule: TopologySchedule) -> None:
        self.schedule = schedule

    def at(self, t: float, outputs: np.ndarray) -> Topology:
        return self.schedule.at(t)


class RangeLinks:
    """``j -> i`` (both ways, the leader only as a source) while ``||y_i - y_j|| < radius``; a link in force
    stays until the distance exceeds ``radius + hysteresis``.  Distances are planar (the first two outputs).

    Parameters
    ----------
    n_followers : int
    radius, hysteresis : float
        [output units, m for positions]
    """

    fixed = False
    ranged = True

    def __init__(self, n_followers: int, radius: float, hysteresis: float) -> None:
        self.n_followers = n_followers
        self.radius = radius
        self.hysteresis = hysteresis
        self._active: set[tuple[int, int]] | None = None

    def at(self, t: float, outputs: np.ndarray) -> Topology:
        y = outputs
        radius, hysteresis = self.radius, self.hysteresis
        from scipy.spatial import cKDTree  # only where range links are flown (0.2 s to import)

        pts = y[:2].T if y.shape[0] >= 2 else np.column_stack([y[0], np.zeros(y.shape[1])])
        pairs = cKDTree(pts).query_pairs(radius + hysteresis, output_type="ndarray")
        d = np.linalg.norm(pts[pairs[:, 0]] - pts[pairs[:, 1]], axis=1)
        prev = self._active
        keep = d < radius
        if prev is not None:
            keep |= np.array([(int(a), int(b)) in prev for a, b in pairs], dtype=bool) & (d <= radius + hysteresis)
        chosen = pairs[keep]
        self._active = {(int(a), int(b)) for a, b in chosen}
        edges = [(int(a), int(b)) for a, b in chosen if b != 0] + [(int(b), int(a)) for a, b in chosen if a != 0]
        return Topology.from_edges(self.n_followers, edges)


class NearestLinks:
    """Each follower hears the leader and its ``k`` nearest other followers (by the distance between their
    outputs, all rows; ties broken by the KD-tree).  The neighbour rule of (3.13).

    Parameters
    ----------
    n_followers : int
    k : int
        Neighbours per follower, ``1 <= k <= N - 1``.

    Attributes
    ----------
    neighbours : (N, k) int array or None
        Each follower's neighbours in force (followers' columns ``0..N-1`` of the outputs without the
        leader's), nearest first; None before the first step.
    slots : (N, k) int array or None
        The index of edge ``neighbours[i, s] + 1 -> i + 1`` in the topology in force, for
        :meth:`~formationkit.protocols.base.Received.heard_at`.
    """

    fixed = False
    ranged = True

    def __init__(self, n_followers: int, k: int) -> None:
        self.n_followers = n_followers
        self.k = k
        self.neighbours: np.ndarray | None = None
        self.slots: np.ndarray | None = None
        self._topology: Topology | None = None
        self._targets = np.repeat(np.arange(1, n_followers + 1), k + 1)  # each receiver: the leader, its k
        self._weights = np.ones(n_followers * (k + 1))

    def at(self, t: float, outputs: np.ndarray) -> Topology:
        nb = nearest_neighbours(outputs[:, 1:], self.k)
        if self._topology is None or not np.array_equal(nb, self.neighbours):
            # in the stored order (by target, then source) at once: 0 first, then the sorted neighbours
            order = np.argsort(nb, axis=1, kind="stable")
            sources = np.column_stack(
                [np.zeros(self.n_followers, dtype=np.int64), np.take_along_axis(nb, order, axis=1) + 1]
            ).ravel()
            self._topology = Topology.from_sorted(self.n_followers, sources, self._targets, self._weights)
            rank = np.empty_like(order)
            np.put_along_axis(rank, order, np.arange(self.k)[None, :], axis=1)
            self.slots = np.arange(self.n_followers)[:, None] * (self.k + 1) + 1 + rank
        self.neighbours = nb
        return self._topology
