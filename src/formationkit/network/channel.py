"""What each agent receives from its in-neighbours, in every chapter.

The channel is the only place where the graph meets the laws: it turns what every node transmitted
(``(size, N+1)`` arrays, column 0 the leader) into what each follower receives
(:class:`~formationkit.protocols.base.Received`).  It is two things kept apart:

* a **link rule** (:mod:`formationkit.network.rules`) says which links are in force at a step: the
  scenario's fixed graph (chapter 4, and chapter 2's leader broadcast), a schedule, distances, or
  chapter 3's ``k`` nearest neighbours;
* **effects** (:mod:`formationkit.network.effects`) say what those links do to the messages: delay,
  loss (the receiver holds the last message), noise.

:func:`open_channel` builds one for a run.  :class:`PerfectChannel` is the fixed, instantaneous,
lossless network: ``sum_j a_ij (m_i - m_j)`` is one product with the follower rows ``[L2 L1]`` of the
Laplacian (4.8) for all messages at once (dense up to 256 nodes, where a sparse product's fixed cost
would dominate; CSR beyond), so no Python loop runs over agents or edges.  :class:`NetworkChannel` is
any other: where no effect is active at a step it computes exactly what :class:`PerfectChannel`
computes, bit for bit.  Both offer the same interface (``stepped``, ``begin_step``, ``receive``,
``noise``, ``topology_pieces``, ``link_record``, ``measured``), so nothing above asks which it has.
"""

from __future__ import annotations

from functools import cached_property

import numpy as np
import scipy.sparse as sp

from ..graphs import Topology
from ..protocols.base import Protocol, Received
from .effects import OutputDelay, OutputNoise, PacketLoss, is_lossy
from .links import LinkRecord, link_states
from .rules import FixedLinks, LinkRule, RangeLinks, ScheduledLinks
from .spec import NetworkSpec

__all__ = ["PerfectChannel", "NetworkChannel", "Links", "open_channel", "rule_of"]

#: Fleets up to this many nodes use dense matrices for the neighbour sums.
DENSE_LIMIT = 256


class Links:
    """Structures of one topology for the channel, each built on first use.

    Parameters
    ----------
    topology : Topology
    """

    def __init__(self, topology: Topology) -> None:
        self.topology = topology
        self.src = topology.sources
        self.dst = topology.targets
        self.weights = topology.weights

    @cached_property
    def rows_T(self) -> np.ndarray | None:
        """Dense ``[L2 L1]^T``, ``(N+1, N)``, for small fleets (None beyond :data:`DENSE_LIMIT` nodes)."""
        t = self.topology
        return t.follower_rows.T.toarray() if t.n_nodes <= DENSE_LIMIT else None

    @cached_property
    def rows(self) -> sp.csr_matrix:
        """Sparse ``[L2 L1]``, ``(N, N+1)``."""
        return self.topology.follower_rows

    @cached_property
    def gather(self) -> sp.csr_matrix:
        """``(N, E)``: sums per-edge values into their receivers."""
        n, e = self.topology.n_followers, self.topology.n_edges
        return sp.csr_matrix((np.ones(e), (self.dst - 1, np.arange(e))), shape=(n, e))

    @cached_property
    def gather_weighted(self) -> sp.csr_matrix:
        """:attr:`gather` with the weights ``a_ij``."""
        n, e = self.topology.n_followers, self.topology.n_edges
        return sp.csr_matrix((self.weights, (self.dst - 1, np.arange(e))), shape=(n, e))

    @cached_property
    def degree(self) -> np.ndarray:
        """``(N,)`` in-degrees ``sum_j a_ij`` (leader included)."""
        return np.asarray(self.gather_weighted.sum(axis=1)).ravel()

    @cached_property
    def leader_mask(self) -> np.ndarray:
        """``(N,)`` 1 where ``a_i0 > 0``, NaN elsewhere."""
        return np.where(self.topology.leader_weights > 0, 1.0, np.nan)

    @cached_property
    def leader_edge(self) -> np.ndarray:
        """``(N,)`` index of edge ``0 -> i``, or -1."""
        out = np.full(self.topology.n_followers, -1, dtype=np.int64)
        from_leader = np.flatnonzero(self.src == 0)
        out[self.dst[from_leader] - 1] = from_leader
        return out

    @cached_property
    def keys(self) -> np.ndarray:
        """``(E,)`` sorted edge keys ``target (N+1) + source`` (the topology's edge order)."""
        return self.dst * self.topology.n_nodes + self.src

    def edge_index(self, sources: np.ndarray, targets: np.ndarray) -> np.ndarray:
        """Indices of the edges ``sources -> targets`` (arrays of any equal shape), -1 where absent."""
        wanted = np.asarray(targets) * self.topology.n_nodes + np.asarray(sources)
        idx = np.searchsorted(self.keys, wanted)
        found = idx < self.keys.size
        found[found] = self.keys[idx[found]] == wanted[found]
        return np.where(found, idx, -1)

    def relative(self, m: np.ndarray) -> np.ndarray:
        """``sum_j a_ij (m_i - m_j)`` for ``m (k, N+1)``; returns ``(k, N)``."""
        if self.rows_T is not None:
            return m @ self.rows_T
        return np.vstack([self.rows @ row for row in m])


def _relative_all(links: Links, names: list[str], splits: np.ndarray, sent: dict[str, np.ndarray]) -> dict:
    """Relative sums of every message, in one product when there are several."""
    if len(names) == 1:
        return {names[0]: links.relative(sent[names[0]])}
    stacked = links.relative(np.vstack([sent[name] for name in names]))
    return dict(zip(names, np.vsplit(stacked, splits)))


def _per_edge_sum(G: sp.csr_matrix, values: np.ndarray) -> np.ndarray:
    """``G @`` each row of ``values (k, E)``; returns ``(k, N)``."""
    return np.vstack([G @ row for row in values])


class _Views:
    """Which views of the messages a law reads, from its declared flags."""

    def __init__(self, protocol: Protocol) -> None:
        self.names = [m.name for m in protocol.messages]
        self.splits = np.cumsum([m.size for m in protocol.messages])[:-1]
        self.relative = protocol.needs_relative
        self.edges = protocol.needs_edges
        self.leader = protocol.needs_leader_difference
        self.heard = protocol.needs_heard
        self.per_edge = self.edges or self.leader or self.heard

    def received(self, links: Links, sent: dict, relative: dict, heard: dict | None, mask) -> Received:
        """The :class:`Received` of one delivery: ``heard`` is what each in-edge delivered (None: ``sent`` as is)."""
        if not self.per_edge:
            return Received(relative)
        kwargs: dict = {"links": links}
        if heard is None:  # delivered as sent: the views that need per-edge values gather them here, heard lazily
            if self.edges or self.leader:
                heard = {name: m[:, links.src] for name, m in sent.items()}
            kwargs["sent"] = sent
        if self.edges:
            kwargs["edge_difference"] = {name: sent[name][:, links.dst] - v for name, v in heard.items()}
            kwargs["edge_weights"] = links.weights
        if self.leader:
            from_leader = {}
            has = links.leader_edge >= 0
            for name, v in heard.items():
                out = np.full((v.shape[0], links.leader_edge.size), np.nan)
                out[:, has] = sent[name][:, 1:][:, has] - v[:, links.leader_edge[has]]
                from_leader[name] = out
            kwargs["from_leader"] = from_leader
        if self.heard:
            kwargs["heard"] = heard
            kwargs["delivered"] = mask
        return Received(relative, **kwargs)


class PerfectChannel:
    """A fixed topology without delay or loss (the network assumed in chapter 4).

    Parameters
    ----------
    topology : Topology
    protocol : Protocol
        Decides which views of the messages are built.
    """

    stepped = False
    noise = None

    def __init__(self, topology: Topology, protocol: Protocol) -> None:
        self.topology = topology
        self.links = Links(topology)
        self._views = v = _Views(protocol)
        self._plain_single = len(v.names) == 1 and v.relative and not v.per_edge

    def begin_step(self, t: float, y: np.ndarray) -> None:
        """Nothing changes between steps on a perfect network."""

    def receive(self, t: float, sent: dict[str, np.ndarray]) -> Received:
        """Deliver ``sent`` (name -> ``(size, N+1)``) to every follower."""
        links = self.links
        v = self._views
        if self._plain_single:  # the common case, kept short: one message, sums only
            name = v.names[0]
            return Received({name: links.relative(sent[name])})
        relative = _relative_all(links, v.names, v.splits, sent) if v.relative else {}
        return v.received(links, sent, relative, None, None)

    def topology_pieces(self, t_end: float) -> list[tuple[float, float, Topology]]:
        """The topologies in force during the run: the one graph."""
        return [(0.0, np.inf, self.topology)]

    def link_record(self, times: np.ndarray, base: Topology, faults=()) -> LinkRecord:
        """Every link's state at the saved times: up."""
        return link_states(times, self.topology_pieces(np.inf), base)

    def measured(self, t_end: float) -> dict:
        """What the channel measured during the run, for ``metrics.json["network"]``: nothing on a perfect one."""
        return {}


class NetworkChannel:
    """Links of a rule, with effects (see the module docstring); one per run, it holds that run's state.

    Parameters
    ----------
    rule : LinkRule
        Which links are in force at each step.
    protocol : Protocol
    spec : NetworkSpec
        The effects: output delay, loss and noise (and the schedule or range the rule was built from).
    dt : float
        Step [s], to size the history buffers.
    rng : numpy.random.Generator
        Drives loss and noise.
    base : Topology, optional
        The scenario's graph (default: the rule's first topology), for the traffic counts.
    """

    stepped = True

    def __init__(
        self,
        rule: LinkRule,
        protocol: Protocol,
        spec: NetworkSpec,
        *,
        dt: float,
        rng: np.random.Generator,
        base: Topology | None = None,
    ) -> None:
        self.rule = rule
        delay = spec.output_delay
        self.output_delay = OutputDelay(delay, spec.horizon, dt) if delay is not None and delay.active else None
        self.loss = PacketLoss(spec.loss, rng) if is_lossy(spec.loss) else None
        self.noise_effect = OutputNoise(float(spec.noise_std), rng) if spec.noise_std > 0 else None
        self.dt = dt
        self._messages = protocol.messages
        self._views = _Views(protocol)
        self.links: Links | None = None
        self.base = base
        self.topology_log: list[tuple[float, Topology]] = []
        self._commit_at: float | None = None
        self.noise = None
        self.floats_sent = 0
        self.floats_delivered = 0
        self.link_steps = 0
        self.link_steps_delivered = 0
        self._ever_delivered = np.zeros(0, dtype=np.int64)  # sorted keys source (N+1) + target, under loss
        self._delivered_now: np.ndarray | None = None

    def begin_step(self, t: float, y: np.ndarray) -> None:
        """Called once at the start of every integration step, with the true outputs ``y (q, N+1)``."""
        topology = self.rule.at(t, y)
        changed = self.links is None or topology is not self.links.topology
        if changed and (not self.topology_log or not _same(self.topology_log[-1][1], topology)):
            self._switch(topology)
            self.topology_log.append((float(t), topology))
        n_edges = self.links.src.size
        mask = None if self.loss is None else self.loss.draw(self.links.src)
        if self.noise_effect is not None:
            self.noise = self.noise_effect.draw(y.shape)
        n_nodes = (self.base or self.links.topology).n_nodes
        per_msg = sum(m.size for m in self._messages)
        delivered = n_edges if mask is None else int(mask.sum())
        if mask is not None:
            self._delivered_now |= mask
        self.link_steps += n_edges
        self.link_steps_delivered += delivered
        self.floats_sent += per_msg * n_nodes
        self.floats_delivered += per_msg * delivered
        self._commit_at = t

    def hold_links(self, t: float, steps: int) -> None:
        """Account for ``steps`` steps from ``t`` on the links the rule puts in force at ``t``, as that many
        :meth:`begin_step` calls would (the compiled engine, which integrates them itself).  Only for a
        rule that ignores the outputs (a schedule) and a channel without loss or noise."""
        if self.loss is not None or self.noise_effect is not None or self.rule.ranged:
            raise ValueError("hold_links needs a channel without loss or noise, on links that ignore the outputs")
        self.begin_step(t, np.zeros((0, 0)))
        n_nodes = (self.base or self.links.topology).n_nodes
        more = steps - 1
        self.link_steps += self.links.src.size * more
        self.link_steps_delivered += self.links.src.size * more
        self.floats_sent += sum(m.size for m in self._messages) * n_nodes * more
        self.floats_delivered += sum(m.size for m in self._messages) * self.links.src.size * more
        self._commit_at = None

    def _fold_deliveries(self) -> None:
        """Add the links in force that delivered since the last switch (under loss: the others all do)."""
        if self.loss is not None:
            links = self.links
            n = links.topology.n_nodes
            keys = (links.src * n + links.dst)[self._delivered_now]
            self._ever_delivered = np.union1d(self._ever_delivered, keys)
            self._delivered_now[:] = False

    def links_ever_delivered(self) -> list[tuple[int, int]]:
        """Links that delivered at least one message during the run (without loss: every link put in force)."""
        if not self.topology_log:
            return []
        n = self.links.topology.n_nodes
        if self.loss is None:
            keys = np.unique(np.concatenate([g.sources * n + g.targets for _, g in self.topology_log]))
        else:
            self._fold_deliveries()
            keys = self._ever_delivered
        return [(int(k // n), int(k % n)) for k in keys]

    def _switch(self, topology: Topology) -> None:
        old = self.links
        new = Links(topology)
        if old is not None:
            self._fold_deliveries()
            if self.loss is not None:
                self.loss.carry(old.edge_index(new.src, new.dst))
        self._delivered_now = np.zeros(new.src.size, dtype=bool)
        self.links = new

    # ------------------------------------------------------------------ delivery
    def receive(self, t: float, sent: dict[str, np.ndarray]) -> Received:
        """Deliver ``sent`` (name -> ``(size, N+1)``) over the network as it is at ``t``."""
        commit = self._commit_at == t
        self._commit_at = None if commit else self._commit_at
        heard = sent if self.output_delay is None else self.output_delay.heard(t, sent, commit)
        links = self.links
        v = self._views
        if heard is sent and self.loss is None:
            # nothing delays or drops messages now: exactly the perfect channel's arithmetic
            relative = _relative_all(links, v.names, v.splits, sent) if v.relative else {}
            return v.received(links, sent, relative, None, None)
        edge_values = {}
        for name, m in heard.items():
            values = m[:, links.src]
            if self.loss is not None:
                values = self.loss.deliver(name, values, commit)
            edge_values[name] = values
        relative = (
            {
                name: sent[name][:, 1:] * links.degree - _per_edge_sum(links.gather_weighted, values)
                for name, values in edge_values.items()
            }
            if v.relative
            else {}
        )
        return v.received(links, sent, relative, edge_values, None if self.loss is None else self.loss.mask)

    # ------------------------------------------------------------------ reports
    def topology_pieces(self, t_end: float) -> list[tuple[float, float, Topology]]:
        """The topologies in force during the run, as ``(start, end, topology)``."""
        log = self.topology_log
        ends = [t for t, _ in log[1:]] + [t_end]
        return [(s, e, g) for (s, g), e in zip(log, ends)]

    def link_record(self, times: np.ndarray, base: Topology, faults=()) -> LinkRecord:
        """Every candidate link's :class:`~formationkit.network.links.LinkState` at the saved times."""
        pieces = self.topology_pieces(float(times[-1]) if len(times) else 0.0) or [(0.0, np.inf, base)]
        return link_states(
            times,
            pieces,
            base,
            faults=faults,
            ranged=self.rule.ranged,
            loss=None if self.loss is None else self.loss.loss,
            delay=self.output_delay,
        )

    def measured(self, t_end: float) -> dict:
        """What the channel measured during the run, for ``metrics.json["network"]``: the topologies in force
        (``pieces``), the fraction of link-steps that delivered and the links that ever delivered."""
        return {
            "pieces": self.topology_pieces(t_end),
            "delivered_fraction": self.link_steps_delivered / self.link_steps if self.link_steps else None,
            "ever_delivered": self.links_ever_delivered(),
        }


def rule_of(spec: NetworkSpec | None, topology: Topology) -> LinkRule:
    """The link rule of a ``[network]`` table: its schedule, its range links, else the scenario's graph."""
    if spec is not None and spec.schedule is not None:
        return ScheduledLinks(spec.schedule)
    if spec is not None and spec.link_range is not None:
        return RangeLinks(topology.n_followers, *spec.link_range)
    return FixedLinks(topology)


def open_channel(
    topology: Topology,
    protocol: Protocol,
    spec: NetworkSpec | None,
    *,
    dt: float,
    rng: np.random.Generator,
    rule: LinkRule | None = None,
) -> PerfectChannel | NetworkChannel:
    """The channel of one run: perfect where the rule is fixed and no effect is active, else a
    :class:`NetworkChannel`.

    Parameters
    ----------
    topology : Topology
        The scenario's graph.
    protocol : Protocol
        The law (its messages and the views it reads).
    spec : NetworkSpec or None
        The designed ``[network]`` table (None: a perfect network).
    dt : float
        Step [s].
    rng : numpy.random.Generator
        Drives loss and noise.
    rule : LinkRule, optional
        The law's own link rule (chapter 3's nearest neighbours); default :func:`rule_of` ``spec``.
    """
    rule = rule_of(spec, topology) if rule is None else rule
    if rule.fixed and (spec is None or not spec.channel_effects):
        return PerfectChannel(rule.at(0.0, np.zeros((0, 0))), protocol)
    return NetworkChannel(rule, protocol, spec or NetworkSpec(), dt=dt, rng=rng, base=topology)


def _same(a: Topology, b: Topology) -> bool:
    return a is b or (
        a.n_edges == b.n_edges
        and np.array_equal(a.sources, b.sources)
        and np.array_equal(a.targets, b.targets)
        and np.array_equal(a.weights, b.weights)
    )
