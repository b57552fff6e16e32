"""One follower's observation, a flat vector built from what that follower holds and nothing else.

An agent's observation has three parts, in this order (:class:`AgentObservation` names every entry's
slice in :attr:`~AgentObservation.layout`):

1. **its own measurement** at the current time ``t`` (the state after the last step): ``t`` itself, then,
   in chapter 4, what the protocol measures of itself (:class:`~formationkit.protocols.base.Measurements`):
   its output ``y_i = C x_i`` (4.4), its formation offset ``h_i(t)``, its reference input
   ``u_{i,r} = B^+ (h_i' - A h_i)`` (4.5) and, for protocols that read full states, ``x_i``; in chapter 3
   its point ``p_i`` (the position the law (3.5) steers).  The values are the true ones: the noise of
   ``network.noise`` is drawn at a step's start and is in the messages below, not here;
2. **its protocol's state**: its column of the law's fields (``v_i``, ``w_i``, ``c_i``, ... in storage
   order) and the per-edge states of its in-edges (``c_ij`` of (4.25)), in the graph's edge order;
3. **the messages it received** at the last step's start, as the channel delivered them
   (:meth:`formationkit.Simulator.observation`: delays, losses and noise included): the relative sums
   ``sum_j a_ij (m_i - m_j)`` of each message (laws that read sums), then, for every other node ``j``
   (``0..N`` but ``i``, in order), the message as ``i`` holds it (laws that read their neighbours' messages one by
   one: chapter 3's positions), whether the link ``j -> i`` was in force and whether it delivered.  A node
   that is not an in-neighbour at that step leaves its slot zero; before the first step every message entry is zero.

Only the simulator's state columns of node ``i`` (its plant, its fields, its in-edges) and the channel's
delivery to ``i`` are read: locality by construction (tests perturb a non-neighbour and check it).

Not yet observed: the per-edge views of (4.11) (``m_i - m_j`` per in-edge) and (4.25) (``m_i - m_0``), which
the channel keeps apart from ``heard`` only for laws that read their neighbours one by one; those laws' agents
observe the relative sums (and, under loss, ``delivered`` reads True for every link in force).
"""

from __future__ import annotations

import numpy as np

from ..enums import MissionKind

__all__ = ["AgentObservation"]


class AgentObservation:
    """The flat observation of follower ``agent`` (see the module docstring), its layout and its size.

    Parameters
    ----------
    plan : Plan
        The designed scenario (the layout depends on it only, not on a run).
    agent : int
        The follower, ``1..N``.

    Attributes
    ----------
    layout : dict of str to slice
        Every entry's slice of the vector: ``"t"``, ``"y"``, ``"h"``, ``"u_r"``, ``"x"`` (chapter 4) or ``"p"``
        (chapter 3); ``"field.NAME"``; ``"edge.NAME.J"`` (in-edge ``J -> i``); ``"relative.MESSAGE"``;
        ``"heard.MESSAGE.J"``, ``"linked.J"`` and ``"delivered.J"`` for every other node ``J``.
    size : int
        The vector's length.
    """

    def __init__(self, plan, agent: int) -> None:
        self.plan = plan
        self.agent = i = int(agent)
        self.kind = plan.scenario.mission_kind
        law = plan.protocol
        topology = plan.topology
        self.sources = [j for j in range(topology.n_nodes) if j != i]
        self.in_edges = np.flatnonzero(topology.targets == i)
        entries: list[tuple[str, int]] = [("t", 1)]
        if self.kind == MissionKind.TVF:
            a = plan.design.agent
            entries += [("y", a.q), ("h", a.n), ("u_r", a.p)]
            if law.uses_state:
                entries.append(("x", a.n))
        elif self.kind == MissionKind.SPACE_CURVE:
            entries.append(("p", 3))
        else:
            raise ValueError(f"AgentObservation: the {self.kind.value} mission has no agent observation")
        entries += [(f"field.{f.name}", f.size) for f in law.fields]
        sources = topology.sources[self.in_edges]
        entries += [(f"edge.{f.name}.{int(j)}", f.size) for f in law.edge_fields for j in sources]
        self.relative = bool(law.needs_relative)
        self.heard = bool(law.needs_heard)
        if self.relative:
            entries += [(f"relative.{m.name}", m.size) for m in law.messages]
        for j in self.sources:
            if self.heard:
                entries += [(f"heard.{m.name}.{j}", m.size) for m in law.messages]
            entries += [(f"linked.{j}", 1), (f"delivered.{j}", 1)]
        self.layout: dict[str, slice] = {}
        start = 0
        for name, size in entries:
            self.layout[name] = slice(start, start + size)
            start += size
        self.size = start

    def own(self, sim) -> dict[str, np.ndarray]:
        """Part 1, the agent's own measurement at ``sim.t`` (name -> values).

        Parameters
        ----------
        sim : Simulator
            The run (NumPy engine).
        """
        i, mission, t = self.agent, sim.runtime.mission, sim.t
        out = {"t": np.array([t])}
        if self.kind == MissionKind.TVF:
            x = np.array(mission.formation_states(sim.state)[:, i])
            h, u_r = mission.references(t)
            out |= {"y": mission.agent.C @ x, "h": h[:, i], "u_r": u_r[:, i - 1]}
            if "x" in self.layout:
                out["x"] = x
        else:
            out["p"] = mission.views(sim.state)[1][:, i - 1]
        return out

    def protocol_state(self, sim) -> dict[str, np.ndarray]:
        """Part 2, the agent's column of the law's fields and its in-edges' states (name -> values).

        Parameters
        ----------
        sim : Simulator
            The run (NumPy engine).
        """
        i, layout = self.agent, sim.runtime.layout
        z = layout.law_states(sim.state)
        out = {f"field.{name}": z[rows, i] for name, rows in layout.field_rows().items()}
        if layout.width_e:
            ze = layout.edge_states(sim.state)
            start = 0
            for f in layout.edge_fields:
                for e in self.in_edges:
                    out[f"edge.{f.name}.{int(self.plan.topology.sources[e])}"] = ze[start : start + f.size, e]
                start += f.size
        return out

    def messages(self, sim) -> dict[str, np.ndarray]:
        """Part 3, what the agent received at the last step's start (name -> values; none before a step).

        Parameters
        ----------
        sim : Simulator
            The run (NumPy engine).
        """
        if sim.k == 0:
            return {}
        got = sim.observation(self.agent)
        out = {}
        if self.relative:
            out |= {f"relative.{name}": v for name, v in got.relative.items()}
        for j, delivered in got.delivered.items():
            out[f"linked.{j}"] = np.ones(1)
            out[f"delivered.{j}"] = np.array([float(delivered)])
        if self.heard:
            for name, per_source in got.heard.items():
                out |= {f"heard.{name}.{j}": v for j, v in per_source.items()}
        return out

    def __call__(self, sim) -> np.ndarray:
        """The agent's observation vector of the run ``sim`` (a :class:`~formationkit.Simulator`).

        Parameters
        ----------
        sim : Simulator
            The run (NumPy engine).
        """
        vector = np.zeros(self.size)
        for part in (self.own(sim), self.protocol_state(sim), self.messages(sim)):
            for name, values in part.items():
                vector[self.layout[name]] = values
        return vector
