"""What each agent receives from its in-neighbours.

The channel is the only place where the graph meets the protocols: it turns
what every node transmitted (``(size, N+1)`` arrays, column 0 the leader) into
what each follower receives (:class:`~formationkit.protocols.base.Received`).

* :class:`PerfectChannel`: the fixed, instantaneous, lossless network of
  chapter 4.  ``sum_j a_ij (m_i - m_j)`` is one product with the follower
  rows ``[L2 L1]`` of the Laplacian (4.8) for all messages at once (dense up
  to 256 nodes, where a sparse product's fixed cost would dominate; CSR
  beyond), so no Python loop runs over agents or edges.
* :class:`NetworkChannel`: the same over an imperfect network (a
  :class:`~formationkit.network.spec.NetworkSpec`): a topology that
  switches on a schedule, follows inter-agent distances or loses links and
  agents to faults; delayed messages (agent i hears at t what j sent at
  t - tau); per-link packet loss with the receiver holding the last message;
  measurement noise.  Where no effect is active at a step it computes exactly
  what :class:`PerfectChannel` computes, bit for bit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree

from ..graphs import Topology
from ..protocols.base import Protocol, Received
from .history import History
from .spec import NetworkSpec

__all__ = ["PerfectChannel", "NetworkChannel", "Links"]

#: Fleets up to this many nodes use dense matrices for the neighbour sums.
DENSE_LIMIT = 256


@dataclass(frozen=True, eq=False)
class Links:
    """Precomputed structures of one topology for the channel."""

    topology: Topology
    rows_T: np.ndarray | None  # dense [L2 L1]^T, (N+1, N), small fleets
    rows: sp.csr_matrix | None  # sparse [L2 L1], (N, N+1), large fleets
    src: np.ndarray
    dst: np.ndarray
    weights: np.ndarray
    gather: sp.csr_matrix  # (N, E): sums per-edge values into receivers
    gather_weighted: sp.csr_matrix  # the same with a_ij
    degree: np.ndarray  # (N,) in-degrees sum_j a_ij (leader included)
    leader_mask: np.ndarray  # (N,) 1 where a_i0 > 0, NaN elsewhere
    leader_edge: np.ndarray  # (N,) index of edge 0 -> i, or -1

    @classmethod
    def of(cls, topology: Topology) -> Links:
        rows = topology.follower_rows
        small = topology.n_nodes <= DENSE_LIMIT
        n, e = topology.n_followers, topology.n_edges
        dst, src, w = topology.targets, topology.sources, topology.weights
        gather = sp.csr_matrix((np.ones(e), (dst - 1, np.arange(e))), shape=(n, e))
        gather_w = sp.csr_matrix((w, (dst - 1, np.arange(e))), shape=(n, e))
        leader_edge = np.full(n, -1, dtype=np.int64)
        from_leader = np.flatnonzero(src == 0)
        leader_edge[dst[from_leader] - 1] = from_leader
        return cls(
            topology,
            rows.T.toarray() if small else None,
            None if small else rows,
            src,
            dst,
            w,
            gather,
            gather_w,
            np.asarray(gather_w.sum(axis=1)).ravel(),
            np.where(topology.leader_weights > 0, 1.0, np.nan),
            leader_edge,
        )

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


class PerfectChannel:
    """A fixed topology without delay or loss (the network assumed in chapter 4).

    Parameters
    ----------
    topology : Topology
    protocol : Protocol
        Decides which views of the messages are built.
    """

    def __init__(self, topology: Topology, protocol: Protocol) -> None:
        self.topology = topology
        self.links = Links.of(topology)
        self._names = [m.name for m in protocol.messages]
        self._splits = np.cumsum([m.size for m in protocol.messages])[:-1]
        self._needs_edges = protocol.needs_edges
        self._needs_leader = protocol.needs_leader_difference
        self._plain_single = len(self._names) == 1 and not (self._needs_edges or self._needs_leader)

    noise = None

    def receive(self, t: float, sent: dict[str, np.ndarray]) -> Received:
        """Deliver ``sent`` (name -> ``(size, N+1)``) to every follower."""
        links = self.links
        if self._plain_single:  # the common case, kept short: one message, sums only
            name = self._names[0]
            return Received({name: links.relative(sent[name])})
        relative = _relative_all(links, self._names, self._splits, sent)
        if not (self._needs_edges or self._needs_leader):
            return Received(relative)
        kwargs = {}
        if self._needs_edges:
            kwargs["edge_difference"] = {name: m[:, links.dst] - m[:, links.src] for name, m in sent.items()}
            kwargs["edge_weights"] = links.weights
            kwargs["gather"] = links.gather
        if self._needs_leader:
            kwargs["from_leader"] = {name: (m[:, 1:] - m[:, :1]) * links.leader_mask for name, m in sent.items()}
        return Received(relative, **kwargs)


class NetworkChannel:
    """An imperfect network (see the module docstring); one per run, it holds that run's state.

    Parameters
    ----------
    base : Topology
        The scenario's graph (used when there is neither a schedule nor range links).
    protocol : Protocol
    spec : NetworkSpec
        Schedule, range links, output delay, loss and noise.
    dt : float
        Step [s], to size the history buffers.
    rng : numpy.random.Generator
        Drives loss and noise.
    """

    def __init__(
        self, base: Topology, protocol: Protocol, spec: NetworkSpec, *, dt: float, rng: np.random.Generator
    ) -> None:
        self.base = base
        self.schedule = spec.schedule
        self.link_range = spec.link_range
        delay = spec.output_delay
        self.output_delay = delay if delay is not None and delay.active else None
        self.loss = spec.loss if spec.loss is not None and _lossy(spec.loss) else None
        self.noise_std = float(spec.noise_std)
        self.dt = dt
        self.horizon = spec.horizon
        self._messages = protocol.messages
        self._names = [m.name for m in protocol.messages]
        self._splits = np.cumsum([m.size for m in protocol.messages])[:-1]
        self._needs_edges = protocol.needs_edges
        self._needs_leader = protocol.needs_leader_difference
        self._links_cache: dict[int, Links] = {}
        self.rng = rng
        self.links = self._links_for(self.schedule.at(0.0) if self.schedule else self.base)
        self.topology_log: list[tuple[float, Topology]] = []
        self._range_active: set[tuple[int, int]] | None = None
        self._histories: dict[str, History] = {}
        self._held: dict[str, np.ndarray] = {}
        self._mask = None
        self._bad_state = None
        self._commit_at: float | None = None
        self.noise = None
        self.floats_sent = 0
        self.floats_delivered = 0
        self.link_steps = 0
        self.link_steps_delivered = 0
        self._delivered_links: dict[tuple[int, int], int] = {}
        self._delivered_now = np.zeros(self.links.src.size, dtype=np.int64)

    def _links_for(self, topology: Topology) -> Links:
        links = self._links_cache.get(id(topology))
        if links is None:
            links = Links.of(topology)
            self._links_cache[id(topology)] = links
        return links

    def _range_topology(self, y: np.ndarray) -> Topology:
        radius, hysteresis = self.link_range
        pts = y[:2].T if y.shape[0] >= 2 else np.column_stack([y[0], np.zeros(y.shape[1])])
        pairs = cKDTree(pts).query_pairs(radius + hysteresis, output_type="ndarray")
        d = np.linalg.norm(pts[pairs[:, 0]] - pts[pairs[:, 1]], axis=1)
        prev = self._range_active
        keep = d < radius
        if prev is not None:
            keep |= np.array([(int(a), int(b)) in prev for a, b in pairs], dtype=bool) & (d <= radius + hysteresis)
        chosen = pairs[keep]
        self._range_active = {(int(a), int(b)) for a, b in chosen}
        edges = [(int(a), int(b)) for a, b in chosen if b != 0] + [(int(b), int(a)) for a, b in chosen if a != 0]
        return Topology.from_edges(self.base.n_followers, edges)

    def begin_step(self, t: float, y: np.ndarray) -> None:
        """Called once at the start of every integration step, with the true outputs ``y (q, N+1)``."""
        if self.schedule is not None:
            topology = self.schedule.at(t)
        elif self.link_range is not None:
            topology = self._range_topology(y)
        else:
            topology = self.links.topology
        if not self.topology_log or not _same(self.topology_log[-1][1], topology):
            self._switch(topology)
            self.topology_log.append((float(t), topology))
        n_edges = self.links.src.size
        if self.loss is not None:
            self._mask = self._draw_loss(n_edges)
        if self.noise_std > 0:
            self.noise = self.rng.normal(0.0, self.noise_std, size=y.shape)
        per_msg = sum(m.size for m in self._messages)
        delivered = n_edges if self._mask is None else int(self._mask.sum())
        self._delivered_now += 1 if self._mask is None else self._mask
        self.link_steps += n_edges
        self.link_steps_delivered += delivered
        self.floats_sent += per_msg * self.base.n_nodes
        self.floats_delivered += per_msg * delivered
        self._commit_at = t

    def _fold_deliveries(self) -> None:
        links = self.links
        for s_, d_, c in zip(links.src.tolist(), links.dst.tolist(), self._delivered_now.tolist()):
            self._delivered_links[(s_, d_)] = self._delivered_links.get((s_, d_), 0) + c

    def links_ever_delivered(self) -> list[tuple[int, int]]:
        """Links that delivered at least one message during the run."""
        self._fold_deliveries()
        self._delivered_now[:] = 0
        return [k for k, c in self._delivered_links.items() if c > 0]

    def _switch(self, topology: Topology) -> None:
        old = self.links
        new = self._links_for(topology)
        if self.topology_log:
            self._fold_deliveries()
        self._delivered_now = np.zeros(new.src.size, dtype=np.int64)
        key_old = {(int(s), int(d)): k for k, (s, d) in enumerate(zip(old.src, old.dst))}
        idx = np.array([key_old.get((int(s), int(d)), -1) for s, d in zip(new.src, new.dst)], dtype=np.int64)
        ok = idx >= 0
        if self._bad_state is not None:  # Gilbert-Elliott: persisting links keep their state
            bad = np.zeros(new.src.size, dtype=bool)
            bad[ok] = self._bad_state[idx[ok]]
            self._bad_state = bad
        if self._held:
            for name, held in self._held.items():
                carried = np.full((held.shape[0], new.src.size), np.nan)
                carried[:, ok] = held[:, idx[ok]]
                self._held[name] = carried  # NaN: a new link, filled at its first reception
        self.links = new

    def _draw_loss(self, n_edges: int) -> np.ndarray:
        loss = self.loss
        lossy = np.ones(n_edges, dtype=bool) if loss.links == "all" else (self.links.src == 0)
        if loss.model == "bernoulli":
            lost = self.rng.random(n_edges) < loss.probability
        else:
            if self._bad_state is None or self._bad_state.size != n_edges:
                self._bad_state = np.zeros(n_edges, dtype=bool)
            r = self.rng.random(n_edges)
            bad = self._bad_state
            bad = np.where(bad, r >= loss.p_bad_to_good, r < loss.p_good_to_bad)
            self._bad_state = bad
            p = np.where(bad, loss.loss_bad, loss.loss_good)
            lost = self.rng.random(n_edges) < p
        return ~(lost & lossy)

    # ------------------------------------------------------------------ delivery
    def _delayed(self, t: float, sent: dict[str, np.ndarray], commit: bool) -> dict[str, np.ndarray]:
        if self.output_delay is None:
            return sent
        if commit:
            for name, m in sent.items():
                hist = self._histories.get(name)
                if hist is None:
                    hist = self._histories[name] = History(m.shape, self.horizon, self.dt)
                hist.commit(t, m)
        tau = self.output_delay(t)
        if tau <= 0:
            return sent
        return {name: self._histories[name].at(t - tau, t, m) for name, m in sent.items()}

    def receive(self, t: float, sent: dict[str, np.ndarray]) -> Received:
        """Deliver ``sent`` (name -> ``(size, N+1)``) over the network as it is at ``t``."""
        commit = self._commit_at == t
        self._commit_at = None if commit else self._commit_at
        heard = self._delayed(t, sent, commit)
        links = self.links
        if heard is sent and self.loss is None:
            # nothing delays or drops messages now: exactly the perfect channel's arithmetic
            relative = _relative_all(links, self._names, self._splits, sent)
            edge_values = (
                {name: m[:, links.src] for name, m in sent.items()}
                if (self._needs_edges or self._needs_leader)
                else None
            )
        else:
            edge_values = {}
            for name, m in heard.items():
                v = m[:, links.src]
                if self.loss is not None:
                    held = self._held.get(name)
                    if held is None or held.shape[1] != v.shape[1]:
                        held = v.copy()
                    held = np.where(np.isnan(held), v, held)
                    if commit:
                        held[:, self._mask] = v[:, self._mask]
                        self._held[name] = held
                    v = np.where(self._mask, v, held)
                edge_values[name] = v
            relative = {
                name: sent[name][:, 1:] * links.degree - _per_edge_sum(links.gather_weighted, v)
                for name, v in edge_values.items()
            }
        if not (self._needs_edges or self._needs_leader):
            return Received(relative)
        kwargs = {}
        if self._needs_edges:
            kwargs["edge_difference"] = {name: sent[name][:, links.dst] - v for name, v in edge_values.items()}
            kwargs["edge_weights"] = links.weights
            kwargs["gather"] = links.gather
        if self._needs_leader:
            from_leader = {}
            has = links.leader_edge >= 0
            for name, v in edge_values.items():
                out = np.full((v.shape[0], links.leader_edge.size), np.nan)
                out[:, has] = sent[name][:, 1:][:, has] - v[:, links.leader_edge[has]]
                from_leader[name] = out
            kwargs["from_leader"] = from_leader
        return Received(relative, **kwargs)

    # ------------------------------------------------------------------ reports
    def topology_pieces(self, t_end: float) -> list[tuple[float, float, Topology]]:
        """The topologies in force during the run, as ``(start, end, topology)``."""
        log = self.topology_log
        ends = [t for t, _ in log[1:]] + [t_end]
        return [(s, e, g) for (s, g), e in zip(log, ends)]


def _lossy(loss) -> bool:
    if loss.model == "bernoulli":
        return loss.probability > 0
    return loss.loss_good > 0 or (loss.loss_bad > 0 and loss.p_good_to_bad > 0)


def _same(a: Topology, b: Topology) -> bool:
    return a is b or (
        a.n_edges == b.n_edges
        and np.array_equal(a.sources, b.sources)
        and np.array_equal(a.targets, b.targets)
        and np.array_equal(a.weights, b.weights)
    )
