"""The networked closed loop as one right-hand side over a flat state vector.

State layout (one contiguous float64 vector, so that Runge-Kutta updates are
single NumPy operations and SciPy's ``solve_ivp`` can take it as is),
component-major (see :mod:`formationkit.protocols.base` for why)::

    X = [ nodes.ravel() | edges.ravel() ]
    nodes : (n_plant + width_z, N+1)   column 0 the leader; rows [plant states | protocol fields]
    edges : (width_e, E)               per-in-edge protocol states (edge-based protocols)

For linear agents the plant states are the model state ``x`` itself; other
plants (:mod:`formationkit.dynamics.plant`) expose ``x`` as a function of theirs.

The leader's protocol rows stay zero: with ``h_0 = 0`` the protocols'
messages then give exactly the leader terms ``a_i0 (...)`` of the thesis.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from ..dynamics.linear import LinearAgent
from ..dynamics.plant import LinearPlant, Plant
from ..expressions import ExpressionVector
from ..graphs import Topology
from ..network.channel import NetworkChannel, PerfectChannel
from ..network.history import History, PiecewiseDelay
from ..protocols.base import Measurements, Protocol
from ..shapes.offsets import Formation

__all__ = ["ClosedLoop", "Evaluation"]


class Evaluation(NamedTuple):
    """One evaluation of the closed loop: the derivative and the inputs applied."""

    dX: np.ndarray
    u: np.ndarray        # (p, N) follower inputs, as commanded by the protocol
    u0: np.ndarray       # (p,) leader input
    held: object
    applied: np.ndarray  # (p, N) follower inputs as the plant receives them (input delay)


@dataclass(frozen=True, eq=False)
class ClosedLoop:
    """Agents (4.4), formation (4.5), protocol and network, closed.

    Parameters
    ----------
    agent : LinearAgent
    topology : Topology
    formation : Formation
    protocol : Protocol
    leader_input : ExpressionVector or None
        ``u_0(t)`` (``p`` expressions in ``t``); None for ``u_0 = 0``.
    channel : PerfectChannel, optional
        Built from ``topology`` when omitted.
    plant : Plant, optional
        What is integrated; the linear agents themselves when omitted.
    input_delay : PiecewiseDelay, optional
        Delay between a follower's control law and its actuators [s]:
        the plant receives ``u_i(t - tau_c)``.

    Notes
    -----
    With a :class:`~formationkit.network.channel.NetworkChannel` or an input
    delay the loop has run state (history buffers, held messages): the engine
    calls :meth:`reset` before a run and :meth:`begin_step` at every step.
    """

    agent: LinearAgent
    topology: Topology
    formation: Formation
    protocol: Protocol
    leader_input: ExpressionVector | None = None
    channel: PerfectChannel | None = None
    plant: Plant | None = None
    input_delay: PiecewiseDelay | None = None
    n_nodes: int = field(init=False)

    def __post_init__(self) -> None:
        a = self.agent
        if self.channel is None:
            object.__setattr__(self, "channel", PerfectChannel(self.topology, self.protocol))
        if self.plant is None:
            object.__setattr__(self, "plant", LinearPlant(a))
        n_plant = self.plant.n_states
        object.__setattr__(self, "n_plant", n_plant)
        object.__setattr__(self, "_plant_is_model", isinstance(self.plant, LinearPlant))
        n_nodes = self.topology.n_nodes
        width_z = sum(f.size for f in self.protocol.fields)
        width_e = sum(f.size for f in self.protocol.edge_fields)
        n_edges = self.topology.n_edges if width_e else 0
        object.__setattr__(self, "n_nodes", n_nodes)
        object.__setattr__(self, "width", n_plant + width_z)
        object.__setattr__(self, "width_z", width_z)
        object.__setattr__(self, "width_e", width_e)
        object.__setattr__(self, "n_edge_states", n_edges)
        object.__setattr__(self, "node_size", n_nodes * (n_plant + width_z))
        object.__setattr__(self, "size", n_nodes * (n_plant + width_z) + n_edges * width_e)
        object.__setattr__(self, "_Bpinv", np.linalg.pinv(a.B))
        object.__setattr__(self, "_ref_cache", [None, None])
        object.__setattr__(self, "_zero_u0", np.zeros(a.p))
        object.__setattr__(self, "_u0_cache", [None, None])
        object.__setattr__(self, "_input_history", [None, None])      # [History, commit time]
        delayed = self.input_delay is not None and self.input_delay.active
        object.__setattr__(self, "stepped", isinstance(self.channel, NetworkChannel) or delayed)

    # ------------------------------------------------------------------ layout
    def views(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(nodes (width, N+1), edges (width_e, E))`` views into the flat state."""
        nodes = X[: self.node_size].reshape(self.width, self.n_nodes)
        edges = X[self.node_size:].reshape(self.width_e, self.n_edge_states)
        return nodes, edges

    def pack(self, x: np.ndarray, z: np.ndarray, ze: np.ndarray | None = None) -> np.ndarray:
        """Flat state from plant states ``x (n_plant, N+1)``, follower protocol states ``z (width_z, N)`` and ``ze (width_e, E)``."""
        X = np.zeros(self.size)
        nodes, edges = self.views(X)
        nodes[: self.n_plant] = x
        nodes[self.n_plant:, 1:] = z
        if self.width_e:
            edges[:] = ze
        return X

    def field_slices(self) -> dict[str, slice]:
        """Row slices of each protocol field within the node block."""
        out, start = {}, self.n_plant
        for f in self.protocol.fields:
            out[f.name] = slice(start, start + f.size)
            start += f.size
        return out

    # ------------------------------------------------------------------ references
    def references(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """``(h (n, N+1) with h_0 = 0, u_r (p, N))`` at ``t``; ``u_r = B^+ (h' - A h)`` (4.5)."""
        cache = self._ref_cache
        if cache[0] != t:
            h, hdot = self.formation.evaluate(t)
            h_full = np.zeros((self.agent.n, self.n_nodes))
            h_full[:, 1:] = h
            cache[0], cache[1] = t, (h_full, self._Bpinv @ (hdot - self.agent.A @ h))
        return cache[1]

    def leader_u(self, t: float) -> np.ndarray:
        """``u_0(t)``, ``(p,)`` (cached for the repeated stage time of RK4)."""
        if self.leader_input is None:
            return self._zero_u0
        cache = self._u0_cache
        if cache[0] != t:
            cache[0], cache[1] = t, self.leader_input(t)
        return cache[1]

    def topology_at(self, t: float) -> Topology:
        """The graph in force at ``t`` during the last run (the scenario's graph on a perfect network)."""
        log = getattr(self.channel, "topology_log", None)
        if not log:
            return self.topology
        current = log[0][1]
        for start, topo in log:
            if start > t:
                break
            current = topo
        return current

    # ------------------------------------------------------------------ run state
    def reset(self, rng: np.random.Generator, settings) -> None:
        """Forget the run state of a previous run (network buffers, input history)."""
        if isinstance(self.channel, NetworkChannel):
            self.channel.reset(rng)
        if self.input_delay is not None and self.input_delay.active:
            horizon = self.input_delay.maximum(settings.t_end)[0]
            self._input_history[0] = History((self.agent.p, self.topology.n_followers), horizon, settings.dt)
        self._input_history[1] = None

    def begin_step(self, t: float, X: np.ndarray) -> None:
        """Start an integration step at ``t``: the network updates links, losses and noise."""
        if isinstance(self.channel, NetworkChannel):
            nodes = X[: self.node_size].reshape(self.width, self.n_nodes)
            self.channel.begin_step(t, self.agent.output(self.plant.formation_state(nodes[: self.n_plant])))
        self._input_history[1] = t

    def _applied_input(self, t: float, u: np.ndarray) -> np.ndarray:
        hist, commit_at = self._input_history
        if hist is None:
            return u
        if commit_at == t:
            hist.commit(t, u)
            self._input_history[1] = None
        tau = self.input_delay(t)
        return u if tau <= 0 else hist.at(t - tau, t, u)

    # ------------------------------------------------------------------ dynamics
    def evaluate(self, t: float, X: np.ndarray, held: object = None) -> Evaluation:
        """The closed-loop derivative at ``(t, X)``.

        ``held`` carries the discontinuous terms evaluated at the start of
        the current step (computed here when None and the protocol is not smooth).
        """
        a = self.agent
        n_plant = self.n_plant
        proto = self.protocol
        node_size = self.node_size
        nodes = X[:node_size].reshape(self.width, self.n_nodes)
        ze = X[node_size:].reshape(self.width_e, self.n_edge_states)
        x = nodes[:n_plant] if self._plant_is_model else self.plant.formation_state(nodes[:n_plant])
        z = nodes[n_plant:]
        h, u_r = self.references(t)
        y = a.output(x)
        noise = self.channel.noise
        if noise is not None:
            y = y + noise                           # measured outputs
        uses_state = proto.uses_state
        own = Measurements(y, h, u_r, x if uses_state else None)
        received = self.channel.receive(t, proto.transmit(own, z))
        own_f = Measurements(y[:, 1:], h[:, 1:], u_r, x[:, 1:] if uses_state else None)
        zf = z[:, 1:]
        if held is None and not proto.smooth:
            held = proto.hold(own_f, zf, ze, received)
        u, dz, dze = proto.derivative(own_f, zf, ze, received, held)
        u0 = self.leader_u(t)
        dX = np.zeros(X.shape)                      # the leader's protocol rows stay zero
        dnodes = dX[:node_size].reshape(self.width, self.n_nodes)
        applied = u if self._input_history[0] is None else self._applied_input(t, u)
        self.plant.derivative_into(t, dnodes[:n_plant], nodes[:n_plant], applied,
                                   None if self.leader_input is None else u0)
        dnodes[n_plant:, 1:] = dz
        if self.width_e:
            dX[node_size:] = dze.ravel()
        return Evaluation(dX, u, u0, held, applied)
