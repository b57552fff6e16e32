"""A run's record as an xarray Dataset (dims ``time``, ``agent``, ``component``, ...)."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import xarray as xr

from .closed_loop import ClosedLoop
from .engine import Recording, RunStatus

__all__ = ["Trajectory", "build_dataset"]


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

    def to_netcdf(self, path: str | Path) -> None:
        """Write the dataset (h5netcdf engine), atomically."""
        path = Path(path)
        tmp = path.with_name(f".{path.name}.tmp")
        self.dataset.to_netcdf(tmp, engine="h5netcdf")
        os.replace(tmp, path)


_RECORD_DIMS = {
    "position": ("xyz", "position X, Y, Z [m]"),
    "attitude": ("angle", "Euler angles phi, theta, psi [rad]"),
    "attitude_error": ("angle", "attitude tracking error zeta_i - zeta_i^r [rad] (Fig. 4.16)"),
    "thrust_torques": ("actuator", "achieved thrust F [N] and torques tau_phi, tau_theta, tau_psi [N m] (Fig. 4.19)"),
}
_RECORD_COORDS = {"xyz": ("X", "Y", "Z"), "angle": ("phi", "theta", "psi"),
                  "actuator": ("thrust", "tau_phi", "tau_theta", "tau_psi")}


def _leader_nan(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float)
    a[:, 0] = np.nan
    return a


def build_dataset(loop: ClosedLoop, rec: Recording, attrs: dict) -> xr.Dataset:
    """Assemble the Dataset from a recording (post-processing, not in the time loop)."""
    a = loop.agent
    n, N1 = a.n, loop.n_nodes
    times = np.asarray(rec.times)
    T = times.size
    states = np.stack(rec.states) if T else np.zeros((0, loop.size))
    # the engine is component-major; the Dataset is (time, agent, component)
    blocks = states[:, : loop.node_size].reshape(T, loop.width, N1)
    nodes = blocks.transpose(0, 2, 1)
    x = np.stack([loop.plant.formation_state(b[: loop.n_plant]) for b in blocks]).transpose(0, 2, 1) if T \
        else np.zeros((0, N1, n))
    h = np.stack([loop.references(float(t))[0].T for t in times]) if T else np.zeros((0, N1, n))
    y = x @ a.C.T
    state_error = _leader_nan(x - x[:, :1, :] - h)
    output_error = _leader_nan(y - y[:, :1, :] - h @ a.C.T)
    u = np.stack(rec.inputs).transpose(0, 2, 1) if T else np.zeros((0, N1, a.p))
    coords = {"time": times, "agent": np.arange(N1), "component": np.arange(n),
              "output": np.arange(a.q), "input": np.arange(a.p)}
    data = {
        "x": (("time", "agent", "component"), x, {"long_name": "state x_i", "units": "SI"}),
        "y": (("time", "agent", "output"), y, {"long_name": "output y_i = C x_i", "units": "SI"}),
        "h": (("time", "agent", "component"), h, {"long_name": "formation offset h_i(t)", "units": "SI"}),
        "u": (("time", "agent", "input"), u, {"long_name": "control input u_i (agent 0: leader u_0)"}),
        "state_error": (("time", "agent", "component"), state_error,
                        {"long_name": "TVF tracking error x_i - x_0 - h_i (4.13)"}),
        "output_error": (("time", "agent", "output"), output_error,
                         {"long_name": "output TVF tracking error y_i - y_0 - C h_i (Definition 4.10)"}),
    }
    for name, sl in loop.field_slices().items():
        f = next(f for f in loop.protocol.fields if f.name == name)
        values = _leader_nan(nodes[:, :, sl])
        if f.size == 1:
            data[name] = (("time", "agent"), values[:, :, 0], {"long_name": f.description})
        elif f.size == n:
            data[name] = (("time", "agent", "component"), values, {"long_name": f.description})
    if {"v", "w"} <= data.keys():
        # q_i of (4.38) from the recorded states, and the local observer error w_i - q_i (Fig. 4.10),
        # with the graph in force at each saved time
        v_minus_x = np.nan_to_num(data["v"][1][:, 1:, :]) - state_error[:, 1:, :]
        q = np.stack([loop.topology_at(float(t)).follower_rows[:, 1:] @ m
                      for t, m in zip(times, v_minus_x)]) if T else np.zeros((0, N1 - 1, n))   # (4.40)
        err = np.full((T, N1, n), np.nan)
        err[:, 1:, :] = data["w"][1][:, 1:, :] - q
        data["local_observer_error"] = (("time", "agent", "component"), err,
                                        {"long_name": "local observer error w_i - q_i (4.54)"})
    records = getattr(loop.plant, "records", None)
    if records is not None and T:
        # plant-specific signals (quadrotors: positions, attitude errors, thrust and torques, saturation)
        per_time = []
        for k, t in enumerate(times):
            inputs = rec.applied[k]
            u0 = inputs[:, 0] if loop.leader_input is not None else None
            per_time.append(records(float(t), blocks[k][: loop.n_plant], inputs[:, 1:], u0))
        for name in per_time[0]:
            values = np.stack([r[name] for r in per_time]).transpose(0, 2, 1)     # (time, agent, k)
            extra_dim = _RECORD_DIMS.get(name)
            if extra_dim is None:
                data[name] = (("time", "agent"), values[:, :, 0], {"long_name": name.replace("_", " ")})
            else:
                data[name] = (("time", "agent", extra_dim[0]), values, {"long_name": extra_dim[1]})
        for dim, labels in _RECORD_COORDS.items():
            if any(dim in v[0] for v in data.values()):
                coords[dim] = list(labels)
    if loop.width_e:
        edges = states[:, loop.node_size:].reshape(T, loop.width_e, loop.n_edge_states).transpose(0, 2, 1)
        coords["edge"] = np.arange(loop.n_edge_states)
        coords["edge_source"] = ("edge", loop.topology.sources)
        coords["edge_target"] = ("edge", loop.topology.targets)
        for k, f in enumerate(loop.protocol.edge_fields):
            data[f.name] = (("time", "edge"), edges[:, :, k], {"long_name": f.description})
    ds = xr.Dataset({k: xr.Variable(*v) for k, v in data.items()}, coords=coords)
    ds.time.attrs["units"] = "s"
    ds.attrs.update({k: ("" if v is None else v) for k, v in attrs.items()})
    st: RunStatus = rec.status
    ds.attrs.update({"status": st.status.value, "status_message": st.message,
                     "status_time": np.nan if st.time is None else st.time,
                     "status_agent": -1 if st.agent is None else st.agent})
    return ds
