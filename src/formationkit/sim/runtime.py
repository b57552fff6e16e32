"""The runtime of one run: a plan's team, protocol and network closed into one right-hand side.

:func:`formationkit.simulate` builds a fresh :class:`Runtime` from a
:class:`~formationkit.synthesis.plan.Plan` for every run; the run state
(network buffers and counters, input history, per-step caches) lives here
and dies with the run, so one plan can be simulated from many threads and
processes at once.

State layout (one contiguous float64 vector, so that Runge-Kutta updates are
single NumPy operations and SciPy's ``solve_ivp`` can take it as is),
component-major (see :mod:`formationkit.protocols.base` for why)::

    X = [ group_0.ravel() | group_1.ravel() | ... | z.ravel() | edges.ravel() ]
    group_g : (n_states_g, m_g)   the plant states of the group's nodes, in node order
    z       : (width_z, N+1)      protocol fields, column = node (0 the leader, whose rows stay zero)
    edges   : (width_e, E)        per-in-edge protocol states (edge-based protocols)

With one group over all nodes this is exactly ``[plant | z]`` as one
``(n_states + width_z, N+1)`` array.  The protocol sees only the
formation-level state ``x (n, N+1)`` each plant exposes; the leader's
protocol rows stay zero, and with ``h_0 = 0`` the protocols' messages then
give exactly the leader terms ``a_i0 (...)`` of the thesis.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from ..network.channel import open_channel
from ..network.history import History
from ..plants.base import Signal
from ..plants.linear import LinearPlant
from ..protocols.base import Measurements
from ..synthesis.plan import Plan
from ..synthesis.specs import GroupSpec

__all__ = ["Runtime", "Evaluation"]


class Evaluation(NamedTuple):
    """One evaluation of the closed loop: the derivative and the inputs applied."""

    dX: np.ndarray
    u: np.ndarray  # (p, N) follower inputs, as commanded by the protocol
    u0: np.ndarray  # (p,) leader input
    held: object
    applied: np.ndarray  # (p, N) follower inputs as the plants receive them (input delay)
    heard: np.ndarray | None = None  # flat: what the law used of the network at this evaluation, to record


@dataclass(frozen=True, eq=False)
class _Block:
    """Where one group lives in the flat state."""

    group: GroupSpec
    start: int
    stop: int

    @property
    def plant(self):
        return self.group.plant

    @property
    def nodes(self) -> np.ndarray:
        return self.group.nodes

    def view(self, X: np.ndarray) -> np.ndarray:
        return X[self.start : self.stop].reshape(self.plant.n_states, self.nodes.size)


class Runtime:
    """A plan ready to integrate, with fresh run state.

    Parameters
    ----------
    plan : Plan
    rng : numpy.random.Generator
        Drives the network's randomness (loss, noise); independent of the initial-state draw.
    """

    def __init__(self, plan: Plan, rng: np.random.Generator) -> None:
        self.plan = plan
        self.agent = a = plan.agent
        self.topology = plan.topology
        self.formation = plan.formation
        self.protocol = proto = plan.protocol
        self.leader_input = plan.leader_input
        self.n_nodes = n_nodes = plan.topology.n_nodes
        blocks, start = [], 0
        for group in plan.team:
            stop = start + group.plant.n_states * group.nodes.size
            blocks.append(_Block(group, start, stop))
            start = stop
        self.blocks = tuple(blocks)
        only = blocks[0] if len(blocks) == 1 else None
        # one group over every node: no gather or scatter, and linear agents are their own state
        self._single = only
        self._model_state = only is not None and isinstance(only.plant, LinearPlant)
        self.width_z = sum(f.size for f in proto.fields)
        self.width_e = sum(f.size for f in proto.edge_fields)
        self.n_edge_states = plan.topology.n_edges if self.width_e else 0
        self.z_offset = start
        self.node_size = start + self.width_z * n_nodes
        self.size = self.node_size + self.width_e * self.n_edge_states
        self._Bpinv = np.linalg.pinv(a.B)
        self._zero_u0 = np.zeros(a.p)
        self._ref_cache: list = [None, None]
        self._u0_cache: list = [None, None]
        dt = plan.settings.dt
        spec = plan.network
        self.channel = open_channel(plan.topology, proto, spec, dt=dt, rng=rng)
        self.input_delay = spec.input_delay if spec is not None else None
        self._input_history = None
        self._commit_input_at: float | None = None
        if self.input_delay is not None:
            self._input_history = History((a.p, plan.topology.n_followers), spec.input_horizon, dt)
        self.stepped = self.channel.stepped or self._input_history is not None
        self.start = float(plan.scenario.protocol.start)
        self.smooth = proto.smooth
        self.discontinuity = f"protocol {proto.equation} with the switching function (4.58)"

    # ------------------------------------------------------------------ layout
    def formation_states(self, X: np.ndarray) -> np.ndarray:
        """The model states ``x (n, N+1)`` every plant exposes to the protocol."""
        only = self._single
        if only is not None:
            block = only.view(X)
            return block if self._model_state else only.plant.formation_state(block)
        x = np.empty((self.agent.n, self.n_nodes))
        for b in self.blocks:
            x[:, b.nodes] = b.plant.formation_state(b.view(X))
        return x

    def protocol_states(self, X: np.ndarray) -> np.ndarray:
        """Protocol fields ``z (width_z, N+1)`` (a view)."""
        return X[self.z_offset : self.node_size].reshape(self.width_z, self.n_nodes)

    def edge_states(self, X: np.ndarray) -> np.ndarray:
        """Per-in-edge protocol states ``(width_e, E)`` (a view)."""
        return X[self.node_size :].reshape(self.width_e, self.n_edge_states)

    def field_rows(self) -> dict[str, slice]:
        """Rows of each protocol field within :meth:`protocol_states`."""
        out, start = {}, 0
        for f in self.protocol.fields:
            out[f.name] = slice(start, start + f.size)
            start += f.size
        return out

    def node_kinds(self) -> tuple[np.ndarray, np.ndarray]:
        """``(kind, group name)`` of every node, as string arrays."""
        kinds = np.empty(self.n_nodes, dtype=object)
        names = np.empty(self.n_nodes, dtype=object)
        for b in self.blocks:
            kinds[b.nodes] = b.group.kind
            names[b.nodes] = b.group.name
        return kinds.astype(str), names.astype(str)

    def initial_state(self, rng: np.random.Generator) -> np.ndarray:
        """Flat initial state; ``eta`` (one U[0, 1) sample per follower) is drawn from ``rng``."""
        init = self.plan.initial
        N = self.topology.n_followers
        eta = rng.random(N)
        X = np.zeros(self.size)
        for b, states in zip(self.blocks, init.followers):
            plant = b.plant
            vehicles = np.empty((plant.n_vehicle_states, b.nodes.size))
            node_eta = np.full(b.nodes.size, np.nan)
            followers = b.nodes > 0
            if b.group.has_leader:
                vehicles[:, 0] = init.leader
            if followers.any():
                ids = b.nodes[followers]
                node_eta[followers] = eta[ids - 1]
                vehicles[:, followers] = states.stacked(ids.astype(float), node_eta[followers])
            b.view(X)[:] = plant.initial_state(vehicles, node_eta)
        c0 = init.coupling.stacked(np.arange(1, N + 1, dtype=float), eta)[0]
        rows = self.field_rows()
        if "c" in rows:
            self.protocol_states(X)[rows["c"].start, 1:] = c0
        if self.width_e:
            self.edge_states(X)[:] = float(c0[0])
        return X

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

    def topology_at(self, t: float):
        """The graph in force at ``t`` during this run (the scenario's graph on a perfect network)."""
        current = self.topology
        for start, _, topo in self.channel.topology_pieces(np.inf):
            if start > t:
                break
            current = topo
        return current

    # ------------------------------------------------------------------ run state
    def begin_step(self, t: float, X: np.ndarray) -> None:
        """Start an integration step at ``t``: the network updates links, losses and noise."""
        if self.channel.stepped:
            self.channel.begin_step(t, self.agent.output(self.formation_states(X)))
        self._commit_input_at = t

    def _applied_input(self, t: float, u: np.ndarray) -> np.ndarray:
        hist = self._input_history
        if self._commit_input_at == t:
            hist.commit(t, u)
            self._commit_input_at = None
        tau = self.input_delay(t)
        return u if tau <= 0 else hist.at(t - tau, t, u)

    def _node_inputs(self, u0: np.ndarray, applied: np.ndarray) -> np.ndarray:
        """``(p, N+1)``: the leader's input in column 0 (zero when it has none), then the followers'."""
        u = np.empty((self.agent.p, self.n_nodes))
        u[:, 0] = u0
        u[:, 1:] = applied
        return u

    # ------------------------------------------------------------------ dynamics
    def derivative(self, t: float, X: np.ndarray, held: object = None) -> Evaluation:
        """The closed-loop derivative at ``(t, X)``.

        ``held`` carries the discontinuous terms evaluated at the start of
        the current step (computed here when None and the protocol is not smooth).
        """
        a = self.agent
        proto = self.protocol
        x = self.formation_states(X)
        z = self.protocol_states(X)
        ze = self.edge_states(X)
        h, u_r = self.references(t)
        y = a.output(x)
        noise = self.channel.noise
        if noise is not None:
            y = y + noise  # measured outputs
        uses_state = proto.uses_state
        own = Measurements(y, h, u_r, x if uses_state else None)
        received = self.channel.receive(t, proto.transmit(own, z))
        own_f = Measurements(y[:, 1:], h[:, 1:], u_r, x[:, 1:] if uses_state else None)
        zf = z[:, 1:]
        if t < self.start:  # before protocol.start: no input, the protocol at rest
            u, dz, dze = np.zeros((a.p, zf.shape[1])), np.zeros_like(zf), np.zeros_like(ze)
        else:
            if held is None and not proto.smooth:
                held = proto.hold(own_f, zf, ze, received)
            u, dz, dze = proto.derivative(own_f, zf, ze, received, held)
        u0 = self.leader_u(t)
        dX = np.zeros(X.shape)  # the leader's protocol rows stay zero
        applied = u if self._input_history is None else self._applied_input(t, u)
        inputs = self._node_inputs(u0, applied)
        only = self._single
        if only is not None:
            only.plant.derivative_into(t, only.view(dX), only.view(X), inputs)
        else:
            for b in self.blocks:
                b.plant.derivative_into(t, b.view(dX), b.view(X), inputs[:, b.nodes])
        self.protocol_states(dX)[:, 1:] = dz
        if self.width_e:
            dX[self.node_size :] = dze.ravel()
        return Evaluation(dX, u, u0, held, applied)

    # ------------------------------------------------------------------ recording
    def signals(self) -> list[Signal]:
        """The signals the team's plants declare (each name once, in group order)."""
        seen: dict[str, Signal] = {}
        for b in self.blocks:
            for s in b.plant.signals:
                seen.setdefault(s.name, s)
        return list(seen.values())

    def records(self, t: float, X: np.ndarray, inputs: np.ndarray) -> dict[str, np.ndarray]:
        """Declared signals at one saved time, each ``(size, N+1)``; NaN for nodes of plants without it.

        ``inputs (p, N+1)`` are the model inputs the plants received (leader in column 0).
        """
        out: dict[str, np.ndarray] = {}
        sizes = {s.name: s.size for s in self.signals()}
        for b in self.blocks:
            if not b.plant.signals:
                continue
            values = b.plant.records(t, b.view(X), inputs[:, b.nodes])
            for name, v in values.items():
                full = out.get(name)
                if full is None:
                    full = out[name] = np.full((sizes[name], self.n_nodes), np.nan)
                full[:, b.nodes] = v
        return out

    def first_bad_node(self, X: np.ndarray, limit: float) -> int:
        """The lowest node whose state (plant, protocol or an in-edge's) is non-finite or beyond ``limit``."""

        def bad(a: np.ndarray) -> np.ndarray:
            return ~np.isfinite(a) | (np.abs(np.nan_to_num(a, nan=np.inf)) > limit)

        nodes = bad(self.protocol_states(X)).any(axis=0)
        for b in self.blocks:
            nodes[b.nodes] |= bad(b.view(X)).any(axis=0)
        cols = np.flatnonzero(nodes)
        if cols.size:
            return int(cols[0])
        edges = bad(self.edge_states(X)).any(axis=0)
        return int(self.topology.targets[np.flatnonzero(edges)[0]])
