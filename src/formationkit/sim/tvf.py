"""Chapter 4's closed loop: a team of plants that expose the linear model (4.4), one of the protocols
(4.25), (4.34), (4.56), a time-varying formation ``h(t)`` and a leader input ``u_0(t)``.

The protocol sees only the formation-level state ``x (n, N+1)`` every plant exposes; the leader's
protocol rows stay zero, and with ``h_0 = 0`` the protocols' messages then give exactly the leader terms
``a_i0 (...)`` of the thesis.  Run state: the input delay's history (``network.input_delay``).
"""

from __future__ import annotations

import numpy as np

from ..network.history import History
from ..plants.base import records_over_time
from ..plants.linear import LinearPlant
from ..protocols.base import Measurements
from ..safety.cbf import build_filter
from .recording import Recording
from .runtime import Evaluation, Runtime

__all__ = ["TvfLoop"]


class TvfLoop:
    """How a chapter-4 plan closes its loop (see the module docstring); one per run.

    Parameters
    ----------
    plan : Plan
    """

    link_rule = None
    ungrouped = ("none", "none")  # every node is in a group

    def __init__(self, plan) -> None:
        self.plan = plan
        self.agent = a = plan.design.agent
        self.formation = plan.design.formation
        self.protocol = proto = plan.protocol
        self.leader_input = plan.design.leader_input
        self.n_nodes = plan.topology.n_nodes
        self._Bpinv = np.linalg.pinv(a.B)
        self._zero_u0 = np.zeros(a.p)
        self._ref_cache: list = [None, None]
        self._u0_cache: list = [None, None]
        spec = plan.network
        self.input_delay = spec.input_delay if spec is not None else None
        self._input_history = None
        self._commit_input_at: float | None = None
        if self.input_delay is not None:
            self._input_history = History((a.p, plan.topology.n_followers), spec.input_horizon, plan.settings.dt)
        self.stepped = self._input_history is not None
        self.safety = build_filter(
            plan.scenario.safety, a, plan.scenario.obstacles
        )  # [safety] filter = "cbf": the commands' barrier filter
        self.start = float(plan.scenario.protocol.start)
        self.smooth = proto.smooth
        self.discontinuity = f"protocol {proto.equation} with the switching function (4.58)"

    @property
    def command_size(self) -> int:
        """The size of a follower's command, its model input ``u_i`` of (4.4) (which a Simulator may set)."""
        return self.agent.p

    def bind(self, runtime: Runtime) -> None:
        self.runtime = runtime
        self.layout = runtime.layout
        self.channel = runtime.channel
        only = self.layout.single
        # one group over every node: no gather or scatter, and linear agents are their own state
        self._single = only
        self._model_state = only is not None and isinstance(only.plant, LinearPlant)

    # ------------------------------------------------------------------ what the plants expose
    def formation_states(self, X: np.ndarray) -> np.ndarray:
        """The model states ``x (n, N+1)`` every plant exposes to the protocol."""
        only = self._single
        if only is not None:
            block = only.view(X)
            return block if self._model_state else only.plant.formation_state(block)
        x = np.empty((self.agent.n, self.n_nodes))
        for b in self.layout.blocks:
            x[:, b.nodes] = b.plant.formation_state(b.view(X))
        return x

    def outputs(self, t: float, X: np.ndarray) -> np.ndarray:
        return self.agent.output(self.formation_states(X))

    def initial_fields(self, X: np.ndarray, eta: np.ndarray) -> None:
        """The coupling weights ``c_i(0)`` (protocol.c0), per agent and per in-edge."""
        N = self.n_nodes - 1
        c0 = self.plan.initial.coupling.stacked(np.arange(1, N + 1, dtype=float), eta)[0]
        rows = self.layout.field_rows()
        if "c" in rows:
            self.layout.law_states(X)[rows["c"].start, 1:] = c0
        if self.layout.width_e:
            self.layout.edge_states(X)[:] = float(c0[0])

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

    # ------------------------------------------------------------------ run state
    def begin_step(self, t: float, X: np.ndarray, step: object) -> None:
        """Mark the step's start for the input delay's history (committed at the step's first evaluation)."""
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
    def derivative(self, t: float, X: np.ndarray, held: object, step: object) -> Evaluation:
        a = self.agent
        proto = self.protocol
        layout = self.layout
        x = self.formation_states(X)
        z = layout.law_states(X)
        ze = layout.edge_states(X)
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
        u = self.runtime.commanded(u)
        signals = None
        if self.safety is not None:  # the barrier filter replaces the command as a set command does
            links = self.channel.links
            nominal = u
            u, _ = self.safety.apply(x, nominal, links.src, links.dst, t)
            signals = (u - nominal,)
        u0 = self.leader_u(t)
        dX = np.zeros(X.shape)  # the leader's protocol rows stay zero
        applied = u if self._input_history is None else self._applied_input(t, u)
        inputs = self._node_inputs(u0, applied)
        only = self._single
        if only is not None:
            only.plant.derivative_into(t, only.view(dX), only.view(X), inputs)
        else:
            for b in layout.blocks:
                b.plant.derivative_into(t, b.view(dX), b.view(X), inputs[:, b.nodes])
        layout.law_states(dX)[:, 1:] = dz
        if layout.width_e:
            dX[layout.node_size :] = dze.ravel()
        return Evaluation(dX, u, u0, held, applied, signals=signals)

    # ------------------------------------------------------------------ recording
    def records(self, times: np.ndarray, states: np.ndarray, inputs: np.ndarray) -> list[dict[str, np.ndarray]]:
        """Declared signals at every saved time, one ``{name: (size, N+1)}`` per time; NaN for nodes of plants
        without it.  Each group's are computed for all times at once (:func:`records_over_time`).

        ``states (T, size)``; ``inputs (T, p, N+1)`` are the model inputs the plants received (leader in column 0).
        """
        T = times.size
        out: dict[str, np.ndarray] = {}
        sizes = {s.name: s.size for s in self.runtime.signals()}
        for b in self.layout.blocks:
            if not b.plant.signals:
                continue
            X = states[:, b.start : b.stop].reshape(T, b.plant.n_states, b.nodes.size)
            values = records_over_time(b.plant, times, X, inputs[:, :, b.nodes])
            for name, v in values.items():
                full = out.get(name)
                if full is None:
                    full = out[name] = np.full((T, sizes[name], self.n_nodes), np.nan)
                full[:, :, b.nodes] = v
        return [{name: full[k] for name, full in out.items()} for k in range(T)]

    def record(self, rec: Recording) -> tuple[dict, dict, list[dict]]:
        """The formation-level variables (``x``, ``y``, ``h``, ``u``, the errors (4.13) and of Definition 4.10,
        the protocol's states, the local observer error (4.54)), their coordinates, and the plants' signals at
        every saved time."""
        layout = self.layout
        a = self.agent
        n, N1 = a.n, self.n_nodes
        times = np.asarray(rec.times)
        T = times.size
        x = np.stack([self.formation_states(X).T for X in rec.states]) if T else np.zeros((0, N1, n))
        z = np.stack([layout.law_states(X).T for X in rec.states]) if T else np.zeros((0, N1, layout.width_z))
        h = np.zeros((T, N1, n))  # h_0 = 0; the followers' offsets only (not the references' u_r)
        for k, t in enumerate(times):
            h[k, 1:] = self.formation.evaluate(float(t))[0].T
        y = x @ a.C.T
        state_error = _leader_nan(x - x[:, :1, :] - h)
        output_error = _leader_nan(y - y[:, :1, :] - h @ a.C.T)
        u = np.stack(rec.inputs).transpose(0, 2, 1) if T else np.zeros((0, N1, a.p))
        coords = {"component": np.arange(n), "output": np.arange(a.q), "input": np.arange(a.p)}
        data = {
            "x": (("time", "agent", "component"), x, {"long_name": "state x_i", "units": "SI"}),
            "y": (("time", "agent", "output"), y, {"long_name": "output y_i = C x_i", "units": "SI"}),
            "h": (("time", "agent", "component"), h, {"long_name": "formation offset h_i(t)", "units": "SI"}),
            "u": (("time", "agent", "input"), u, {"long_name": "control input u_i (agent 0: leader u_0)"}),
            "state_error": (
                ("time", "agent", "component"),
                state_error,
                {"long_name": "TVF tracking error x_i - x_0 - h_i (4.13)"},
            ),
            "output_error": (
                ("time", "agent", "output"),
                output_error,
                {"long_name": "output TVF tracking error y_i - y_0 - C h_i (Definition 4.10)"},
            ),
        }
        for f in self.protocol.fields:
            values = _leader_nan(z[:, :, layout.field_rows()[f.name]])
            if f.size == 1:
                data[f.name] = (("time", "agent"), values[:, :, 0], {"long_name": f.description})
            elif f.size == n:
                data[f.name] = (("time", "agent", "component"), values, {"long_name": f.description})
        if {"v", "w"} <= data.keys():
            # q_i of (4.38) from the recorded states, and the local observer error w_i - q_i (Fig. 4.10),
            # with the graph in force at each saved time
            v_minus_x = np.nan_to_num(data["v"][1][:, 1:, :]) - state_error[:, 1:, :]
            q = _follower_sums(self.runtime, times, v_minus_x)  # (4.40)
            err = np.full((T, N1, n), np.nan)
            err[:, 1:, :] = data["w"][1][:, 1:, :] - q
            data["local_observer_error"] = (
                ("time", "agent", "component"),
                err,
                {"long_name": "local observer error w_i - q_i (4.54)"},
            )
        if self.safety is not None and T:
            correction = np.full((T, N1, a.p), np.nan)
            correction[:, 1:] = np.asarray(rec.signals).reshape(T, a.p, N1 - 1).transpose(0, 2, 1)
            data["safety_correction"] = (
                ("time", "agent", "input"),
                correction,
                {"long_name": "u_i - u_hat_i: how much the safety filter changed the command", "units": "SI"},
            )
        # only plants that declare signals have any to record
        per_time = self.records(times, rec.states, rec.applied) if self.runtime.signals() and T else []
        if layout.width_e:
            edges = (
                np.stack([layout.edge_states(X).T for X in rec.states])
                if T
                else np.zeros((0, layout.n_edge_states, layout.width_e))
            )
            topology = self.plan.topology
            coords["edge"] = np.arange(layout.n_edge_states)
            coords["edge_source"] = ("edge", topology.sources)
            coords["edge_target"] = ("edge", topology.targets)
            for k, f in enumerate(self.protocol.edge_fields):
                data[f.name] = (("time", "edge"), edges[:, :, k], {"long_name": f.description})
        return data, coords, per_time


def _leader_nan(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float)
    a[:, 0] = np.nan
    return a


def _follower_sums(runtime: Runtime, times: np.ndarray, m: np.ndarray) -> np.ndarray:
    """``sum_j a_ij (m_i - m_j)`` over the followers' in-neighbours, ``(T, N, k)`` of ``m (T, N, k)``
    (the leader's ``m_0 = 0``), with the graph in force at each saved time.

    One sparse product per run of consecutive times under the same graph (a CSR product of several
    columns accumulates each column as the product of one does), not one slice and product per time.
    """
    T, N, k = m.shape
    out = np.empty((T, N, k))
    graphs = [runtime.topology_at(float(t)) for t in times]
    start = 0
    while start < T:
        stop = start
        while stop < T and graphs[stop] is graphs[start]:
            stop += 1
        L1 = graphs[start].follower_rows[:, 1:]
        block = m[start:stop].transpose(1, 0, 2).reshape(N, (stop - start) * k)
        out[start:stop] = np.asarray(L1 @ block).reshape(N, stop - start, k).transpose(1, 0, 2)
        start = stop
    return out
