"""The runtime of one run, in every chapter: a plan's team, law and network closed into one right-hand side.

:func:`formationkit.simulate` builds a fresh :class:`Runtime` from a plan for every run; the run state
(network buffers and counters, input history, the law's step state) lives here and dies with the run,
so one plan can be simulated from many threads and processes at once.

State layout (one contiguous float64 vector, so that Runge-Kutta updates are single NumPy operations
and SciPy's ``solve_ivp`` can take it as is), component-major (see :mod:`formationkit.protocols.base`
for why), described by one :class:`StateLayout`::

    X = [ group_0.ravel() | group_1.ravel() | ... | z.ravel() | edges.ravel() ]
    group_g : (n_states_g, m_g)   the plant states of the group's nodes, in node order
    z       : (width_z, N+1)      the law's fields, column = node (rows of nodes that run no law stay zero)
    edges   : (width_e, E)        per-in-edge law states (edge-based protocols)

What differs between the chapters is how the law closes the loop, a mission's :class:`ClosedLoop`
(:mod:`.tvf` for chapter 4's protocols, :mod:`.uav_ugv` and :mod:`.space` for chapters 2 and 3),
chosen once, when the runtime is built.  The runtime owns the layout, the channel (with the loop's
link rule, if it has one), the initial state, the step state and the divergence report.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple
from typing import Protocol as TypingProtocol

import numpy as np

from ..network.channel import open_channel
from ..plants.base import Signal
from ..synthesis.specs import GroupSpec

__all__ = ["Runtime", "Evaluation", "StateLayout", "ClosedLoop"]


class Evaluation(NamedTuple):
    """One evaluation of the closed loop: the derivative and the inputs applied."""

    dX: np.ndarray
    u: np.ndarray  # (p, N) follower inputs, as commanded by the law
    u0: np.ndarray  # (p,) leader input
    held: object
    applied: np.ndarray  # (p, N) follower inputs as the plants receive them (input delay)
    # arrays: what the law used of the network at this evaluation, recorded flat; they may be views of the
    # run's message buffers, valid until the next evaluation (the engine records an evaluation at once)
    heard: tuple | None = None
    # arrays: what the law computed at this evaluation that the recording keeps (its terms), recorded flat,
    # so that a saved time's signals are not computed a second time when the Dataset is built
    signals: tuple | None = None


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


class StateLayout:
    """Where every group's plant states, the law's fields and its per-edge states sit in the flat state.

    Parameters
    ----------
    team : tuple of GroupSpec
    law
        Declares ``fields`` (per node) and ``edge_fields`` (per in-edge).
    n_nodes : int
    n_edges : int
        Edges of the scenario's graph (per-edge states, when the law has edge fields).
    """

    def __init__(self, team: tuple[GroupSpec, ...], law, n_nodes: int, n_edges: int) -> None:
        blocks, start = [], 0
        for group in team:
            stop = start + group.plant.n_states * group.nodes.size
            blocks.append(_Block(group, start, stop))
            start = stop
        self.blocks = tuple(blocks)
        self.n_nodes = n_nodes
        self.fields = tuple(law.fields)
        self.edge_fields = tuple(law.edge_fields)
        self.width_z = sum(f.size for f in self.fields)
        self.width_e = sum(f.size for f in self.edge_fields)
        self.n_edge_states = n_edges if self.width_e else 0
        self.z_offset = start
        self.node_size = start + self.width_z * n_nodes
        self.size = self.node_size + self.width_e * self.n_edge_states

    @property
    def single(self) -> _Block | None:
        """The one group over every node, if the team is one group (no gather or scatter needed)."""
        only = self.blocks[0] if len(self.blocks) == 1 else None
        return only if only is not None and only.nodes.size == self.n_nodes else None

    def law_states(self, X: np.ndarray) -> np.ndarray:
        """The law's fields ``z (width_z, N+1)`` (a view)."""
        return X[self.z_offset : self.node_size].reshape(self.width_z, self.n_nodes)

    def edge_states(self, X: np.ndarray) -> np.ndarray:
        """Per-in-edge law states ``(width_e, E)`` (a view)."""
        return X[self.node_size :].reshape(self.width_e, self.n_edge_states)

    def field_rows(self) -> dict[str, slice]:
        """Rows of each law field within :meth:`law_states`."""
        out, start = {}, 0
        for f in self.fields:
            out[f.name] = slice(start, start + f.size)
            start += f.size
        return out


class ClosedLoop(TypingProtocol):
    """What a mission supplies to the one :class:`Runtime`: how its law closes the loop.

    Attributes
    ----------
    link_rule : LinkRule or None
        The law's own link rule (chapter 3's nearest neighbours); None: the network's.
    stepped : bool
        The loop has per-step state (:meth:`begin_step` must run at every step's start).
    smooth : bool
        False where the right-hand side has discontinuous terms (held over a step).
    discontinuity : str
        What is discontinuous, for the adaptive integrator's refusal.
    ungrouped : tuple of (str, str)
        ``(kind, group)`` labels of the nodes no group holds (chapter 3's curve centre).
    """

    link_rule: object
    stepped: bool
    smooth: bool
    discontinuity: str
    ungrouped: tuple[str, str]

    def bind(self, runtime: Runtime) -> None:
        """Called once the runtime's layout and channel exist."""

    def initial_fields(self, X: np.ndarray, eta: np.ndarray) -> None:
        """Set the law's initial fields in ``X`` (the plants' states are set)."""

    def begin_step(self, t: float, X: np.ndarray, step: object) -> object:
        """The step state for the step that starts at ``t`` (the channel has begun it), from the previous one."""

    def derivative(self, t: float, X: np.ndarray, held: object, step: object) -> Evaluation:
        """The closed-loop derivative at ``(t, X)`` within the step of state ``step``."""

    def outputs(self, t: float, X: np.ndarray) -> np.ndarray:
        """``(q, N+1)``: the true outputs the channel's link rule reads at a step's start."""

    def record(self, rec) -> tuple[dict, dict, list[dict]]:
        """The mission's Dataset variables and coordinates from a recording, and the plants' signals
        ``{name: (size, N+1)}`` at every saved time (see :func:`~formationkit.sim.trajectory.build_dataset`)."""


class Runtime:
    """A plan ready to integrate, with fresh run state (any chapter).

    Parameters
    ----------
    plan
        From :func:`formationkit.design`.
    rng : numpy.random.Generator
        Drives the network's randomness (loss, noise); independent of the initial-state draw.
    loop : ClosedLoop
        The mission's closed loop, fresh for this run (kept as :attr:`mission`).
    """

    def __init__(self, plan, rng: np.random.Generator, loop: ClosedLoop) -> None:
        self.plan = plan
        self.law = self.protocol = plan.protocol
        self.topology = plan.topology
        self.n_nodes = plan.topology.n_nodes
        self.layout = layout = StateLayout(plan.team, self.law, self.n_nodes, plan.topology.n_edges)
        self.blocks = layout.blocks
        self.size = layout.size
        self.mission = loop
        self.channel = open_channel(
            plan.topology, self.law, plan.network, dt=plan.settings.dt, rng=rng, rule=loop.link_rule
        )
        self.step: object = None
        self.commands: dict[int, np.ndarray] = {}  # node -> a command that replaces its law's (Simulator.set_command)
        loop.bind(self)
        self.stepped = self.channel.stepped or loop.stepped
        self.smooth = loop.smooth
        self.discontinuity = loop.discontinuity

    # ------------------------------------------------------------------ layout
    def law_states(self, X: np.ndarray) -> np.ndarray:
        """The law's fields ``z (width_z, N+1)`` (a view)."""
        return self.layout.law_states(X)

    def edge_states(self, X: np.ndarray) -> np.ndarray:
        """Per-in-edge law states ``(width_e, E)`` (a view)."""
        return self.layout.edge_states(X)

    def node_kinds(self) -> tuple[np.ndarray, np.ndarray]:
        """``(kind, group name)`` of every node, as string arrays."""
        kind, group = self.mission.ungrouped
        kinds = np.full(self.n_nodes, kind, dtype=object)
        names = np.full(self.n_nodes, group, dtype=object)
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
        self.mission.initial_fields(X, eta)
        return X

    def topology_at(self, t: float):
        """The graph in force at ``t`` during this run (the scenario's graph on a perfect network)."""
        current = self.topology
        for start, _, topo in self.channel.topology_pieces(np.inf):
            if start > t:
                break
            current = topo
        return current

    # ------------------------------------------------------------------ dynamics
    def begin_step(self, t: float, X: np.ndarray) -> None:
        """Start an integration step at ``t``: the network updates links, losses and noise, then the law's
        step state (held terms, parameters fixed at a switch)."""
        if self.channel.stepped:
            self.channel.begin_step(t, self.mission.outputs(t, X))
        self.step = self.mission.begin_step(t, X, self.step)

    def derivative(self, t: float, X: np.ndarray, held: object = None) -> Evaluation:
        """The closed-loop derivative at ``(t, X)``.

        ``held`` carries the discontinuous terms evaluated at the start of the current step (computed
        here when None and the law is not smooth).
        """
        return self.mission.derivative(t, X, held, self.step)

    def commanded(self, u: np.ndarray) -> np.ndarray:
        """The followers' commands ``u (p, N)`` with those set in :attr:`commands` in their columns (``u`` itself
        when none is set)."""
        if not self.commands:
            return u
        u = u.copy()
        for node, value in self.commands.items():
            u[:, node - 1] = value
        return u

    # ------------------------------------------------------------------ recording
    def signals(self) -> list[Signal]:
        """The signals the team's plants declare (each name once, in group order)."""
        seen: dict[str, Signal] = {}
        for b in self.blocks:
            for s in b.plant.signals:
                seen.setdefault(s.name, s)
        return list(seen.values())

    def first_bad_node(self, X: np.ndarray, limit: float) -> int:
        """The lowest node whose state (plant, law or an in-edge's) is non-finite or beyond ``limit``."""

        def bad(a: np.ndarray) -> np.ndarray:
            return ~np.isfinite(a) | (np.abs(np.nan_to_num(a, nan=np.inf)) > limit)

        nodes = bad(self.law_states(X)).any(axis=0)
        for b in self.blocks:
            nodes[b.nodes] |= bad(b.view(X)).any(axis=0)
        cols = np.flatnonzero(nodes)
        if cols.size:
            return int(cols[0])
        edges = bad(self.edge_states(X)).any(axis=0)
        return int(self.topology.targets[np.flatnonzero(edges)[0]])
