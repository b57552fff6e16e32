"""A run's record as an xarray Dataset (dims ``time``, ``agent``, ``component``, ...)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import xarray as xr

from .engine import Recording, RunStatus
from .runtime import Runtime

__all__ = ["Trajectory", "build_dataset", "add_signals", "assemble_dataset"]


@dataclass(frozen=True, eq=False)
class Trajectory:
    """The result of :func:`formationkit.simulate`.

    Attributes
    ----------
    dataset : xarray.Dataset
        Variables ``x``, ``y``, ``h``, ``u``, ``output_error``, ``state_error``
        and the protocol's states (``v``, ``w``, ``c``, ...), leader at agent 0.
    status : RunStatus
    network : dict or None
        What the network did (intervals without spanning tree, exchanged bytes), when the
        scenario has a ``[network]`` table.
    """

    dataset: xr.Dataset
    status: RunStatus
    network: dict | None = None


def _leader_nan(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float)
    a[:, 0] = np.nan
    return a


def build_dataset(loop: Runtime, rec: Recording, attrs: dict) -> xr.Dataset:
    """Assemble the Dataset from a recording (post-processing, not in the time loop).

    Besides the formation-level variables every run has, each signal the
    team's plants declare becomes a variable ``(time, agent[, dim])`` carrying
    its declaration in its attributes (NaN for nodes whose plant lacks it);
    ``kind`` and ``group`` label every agent.
    """
    a = loop.agent
    n, N1 = a.n, loop.n_nodes
    times = np.asarray(rec.times)
    T = times.size
    x = np.stack([loop.formation_states(X).T for X in rec.states]) if T else np.zeros((0, N1, n))
    z = np.stack([loop.protocol_states(X).T for X in rec.states]) if T else np.zeros((0, N1, loop.width_z))
    h = np.stack([loop.references(float(t))[0].T for t in times]) if T else np.zeros((0, N1, n))
    y = x @ a.C.T
    state_error = _leader_nan(x - x[:, :1, :] - h)
    output_error = _leader_nan(y - y[:, :1, :] - h @ a.C.T)
    u = np.stack(rec.inputs).transpose(0, 2, 1) if T else np.zeros((0, N1, a.p))
    kinds, groups = loop.node_kinds()
    coords = {
        "time": times,
        "agent": np.arange(N1),
        "component": np.arange(n),
        "output": np.arange(a.q),
        "input": np.arange(a.p),
        "kind": ("agent", kinds),
        "group": ("agent", groups),
    }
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
    for f in loop.protocol.fields:
        values = _leader_nan(z[:, :, loop.field_rows()[f.name]])
        if f.size == 1:
            data[f.name] = (("time", "agent"), values[:, :, 0], {"long_name": f.description})
        elif f.size == n:
            data[f.name] = (("time", "agent", "component"), values, {"long_name": f.description})
    if {"v", "w"} <= data.keys():
        # q_i of (4.38) from the recorded states, and the local observer error w_i - q_i (Fig. 4.10),
        # with the graph in force at each saved time
        v_minus_x = np.nan_to_num(data["v"][1][:, 1:, :]) - state_error[:, 1:, :]
        q = _follower_sums(loop, times, v_minus_x)  # (4.40)
        err = np.full((T, N1, n), np.nan)
        err[:, 1:, :] = data["w"][1][:, 1:, :] - q
        data["local_observer_error"] = (
            ("time", "agent", "component"),
            err,
            {"long_name": "local observer error w_i - q_i (4.54)"},
        )
    signals = loop.signals()
    if signals and T:
        per_time = [loop.records(float(t), X, inputs) for t, X, inputs in zip(times, rec.states, rec.applied)]
        add_signals(data, coords, signals, per_time)
    if loop.width_e:
        edges = (
            np.stack([loop.edge_states(X).T for X in rec.states])
            if T
            else np.zeros((0, loop.n_edge_states, loop.width_e))
        )
        coords["edge"] = np.arange(loop.n_edge_states)
        coords["edge_source"] = ("edge", loop.topology.sources)
        coords["edge_target"] = ("edge", loop.topology.targets)
        for k, f in enumerate(loop.protocol.edge_fields):
            data[f.name] = (("time", "edge"), edges[:, :, k], {"long_name": f.description})
    links, link_coords = _link_record(loop, times).to_variables()
    data.update(links)
    coords.update(link_coords)
    return assemble_dataset(data, coords, attrs, rec.status)


def _follower_sums(loop: Runtime, times: np.ndarray, m: np.ndarray) -> np.ndarray:
    """``sum_j a_ij (m_i - m_j)`` over the followers' in-neighbours, ``(T, N, k)`` of ``m (T, N, k)``
    (the leader's ``m_0 = 0``), with the graph in force at each saved time.

    One sparse product per run of consecutive times under the same graph (a CSR product of several
    columns accumulates each column as the product of one does), not one slice and product per time.
    """
    T, N, k = m.shape
    out = np.empty((T, N, k))
    graphs = [loop.topology_at(float(t)) for t in times]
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


def _link_record(loop: Runtime, times: np.ndarray):
    """Every link's :class:`~formationkit.network.links.LinkState` at the saved times (what the viewer draws)."""
    network = loop.plan.scenario.network
    return loop.channel.link_record(times, loop.topology, faults=network.faults if network is not None else ())


def add_signals(data: dict, coords: dict, signals, per_time: list[dict]) -> None:
    """Add each declared signal as ``(time, agent[, dim])`` from per-saved-time ``{name: (size, N+1)}`` dicts."""
    for sig in signals:
        values = np.stack([r[sig.name] for r in per_time]).transpose(0, 2, 1)  # (time, agent, k)
        if sig.dim is None:
            data[sig.name] = (("time", "agent"), values[:, :, 0], sig.to_attrs())
        else:
            data[sig.name] = (("time", "agent", sig.dim), values, sig.to_attrs())
            coords[sig.dim] = list(sig.components)


def assemble_dataset(data: dict, coords: dict, attrs: dict, status: RunStatus) -> xr.Dataset:
    """The Dataset of ``{name: (dims, values, attrs)}`` with the run's attributes and its status."""
    ds = xr.Dataset({k: xr.Variable(*v) for k, v in data.items()}, coords=coords)
    ds.time.attrs["units"] = "s"
    ds.attrs.update({k: ("" if v is None else v) for k, v in attrs.items()})
    ds.attrs.update(
        {
            "status": status.status.value,
            "status_message": status.message,
            "status_time": np.nan if status.time is None else status.time,
            "status_agent": -1 if status.agent is None else status.agent,
        }
    )
    return ds
