"""Topologies that change over time: a schedule of graphs, link cuts and agent failures.

The schedule is piecewise constant: :meth:`TopologySchedule.at` gives the graph
in force at ``t`` (intervals are ``[start, end)``).  Faults are folded in: from
its time on, a cut link is removed from every later graph, and a failed agent's
out-links are removed (it stops transmitting).  :meth:`no_spanning_tree` lists
the intervals in which Assumption 4.17 fails and the followers cut off.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..errors import ScenarioError, TopologyError
from ..graphs import Topology

__all__ = ["TopologySchedule", "CutOffInterval", "cut_off_intervals"]


@dataclass(frozen=True)
class CutOffInterval:
    """An interval without a directed spanning tree rooted at the leader."""

    start: float
    end: float | None
    cut_off: tuple[int, ...]

    def to_dict(self) -> dict:
        return {"start": self.start, "end": self.end, "cut_off": list(self.cut_off)}


def cut_off_intervals(pieces: Sequence[tuple[float, float, Topology]]) -> list[CutOffInterval]:
    """Merge ``(start, end, topology)`` pieces into intervals where some followers are unreachable."""
    out: list[CutOffInterval] = []
    for start, end, topo in pieces:
        cut = topo.unreachable
        if not cut:
            continue
        end_v = None if not np.isfinite(end) else float(end)
        if out and out[-1].cut_off == cut and out[-1].end == start:
            out[-1] = CutOffInterval(out[-1].start, end_v, cut)
        else:
            out.append(CutOffInterval(float(start), end_v, cut))
    return out


@dataclass(frozen=True, eq=False)
class TopologySchedule:
    """Graphs in force on consecutive intervals ``[starts[k], starts[k+1])``.

    Parameters
    ----------
    starts : tuple of float
        Increasing, ``starts[0] == 0``.
    topologies : tuple of Topology
        Same number of followers in every one.
    """

    starts: tuple[float, ...]
    topologies: tuple[Topology, ...]

    def __post_init__(self) -> None:
        if len(self.starts) != len(self.topologies) or not self.starts or self.starts[0] != 0:
            raise ScenarioError("a topology schedule needs one start time per graph, the first at t = 0")
        object.__setattr__(self, "_starts", np.asarray(self.starts[1:], float))

    @classmethod
    def build(
        cls,
        n_followers: int,
        intervals: Sequence[tuple[float, Sequence]],
        faults: Sequence = (),
        *,
        where: str = "network.schedule",
    ) -> TopologySchedule:
        """From ``(start, edges)`` intervals and faults ``(time, link | None, agent | None)``.

        Raises
        ------
        ScenarioError
            If an edge or a fault names an agent that does not exist.
        """
        n = n_followers
        every_edge = {(int(e[0]), int(e[1])) for _, edges in intervals for e in edges}
        for k, (_time, link, agent) in enumerate(faults):
            ids = list(link) if link is not None else [agent]
            bad = [v for v in ids if not (0 <= v <= n)]
            if bad:
                raise ScenarioError(f"network.faults[{k}] names agent(s) {bad}: expected ids in 0..{n}")
            if link is not None and (int(link[0]), int(link[1])) not in every_edge:
                raise ScenarioError(f"network.faults[{k}].link = {list(link)}: no such link in the graph or schedule")
        breaks = sorted({float(s) for s, _ in intervals} | {float(f[0]) for f in faults})
        starts, topos = [], []
        for t in breaks:
            k = max(i for i, (s, _) in enumerate(intervals) if s <= t)
            edges = [tuple(e) for e in intervals[k][1]]
            for time, link, agent in faults:
                if time <= t:
                    if link is not None:
                        edges = [e for e in edges if (int(e[0]), int(e[1])) != (link[0], link[1])]
                    else:
                        edges = [e for e in edges if int(e[0]) != agent]
            try:
                topo = Topology.from_edges(n, edges)
            except TopologyError as exc:
                raise ScenarioError(f"{where}[{k}].edges: {exc}") from None
            if topos and _same_edges(topos[-1], topo):
                continue
            starts.append(t)
            topos.append(topo)
        return cls(tuple(starts), tuple(topos))

    def index(self, t: float) -> int:
        return int(np.searchsorted(self._starts, t, side="right"))

    def index_many(self, times: np.ndarray) -> np.ndarray:
        """:meth:`index` at every time of ``times``, ``(T,)`` ints."""
        return np.searchsorted(self._starts, np.asarray(times, dtype=float), side="right")

    def at(self, t: float) -> Topology:
        return self.topologies[self.index(t)]

    def pieces(self, t_end: float = np.inf) -> list[tuple[float, float, Topology]]:
        ends = list(self.starts[1:]) + [np.inf]
        return [(s, e, g) for s, e, g in zip(self.starts, ends, self.topologies) if s < t_end]

    def no_spanning_tree(self, t_end: float = np.inf) -> list[CutOffInterval]:
        """Intervals (up to ``t_end``) in which Assumption 4.17 fails, with the followers cut off."""
        out = cut_off_intervals(self.pieces(t_end))
        return [
            CutOffInterval(
                c.start,
                c.end if c.end is not None and c.end < t_end else (None if not np.isfinite(t_end) else float(t_end)),
                c.cut_off,
            )
            for c in out
        ]


def _same_edges(a: Topology, b: Topology) -> bool:
    return (
        a.n_edges == b.n_edges
        and np.array_equal(a.sources, b.sources)
        and np.array_equal(a.targets, b.targets)
        and np.array_equal(a.weights, b.weights)
    )
