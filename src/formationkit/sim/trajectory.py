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


def build_dataset(runtime: Runtime, rec: Recording, attrs: dict) -> xr.Dataset:
    """Assemble a run's Dataset from its recording (post-processing, not in the time loop), in any chapter.

    Every run has ``time`` and ``agent`` (``kind`` and ``group`` label every agent), the links' states at
    the saved times (``link_state``, as the channel recorded them) and each signal the team's plants
    declare, as a variable ``(time, agent[, dim])`` carrying its declaration (NaN for nodes whose plant
    lacks it).  The mission's closed loop adds its own variables (:meth:`ClosedLoop.record`).
    """
    times = np.asarray(rec.times)
    kinds, groups = runtime.node_kinds()
    coords = {"time": times, "agent": np.arange(runtime.n_nodes), "kind": ("agent", kinds), "group": ("agent", groups)}
    data, mission_coords, per_time = runtime.mission.record(rec)
    coords.update(mission_coords)
    signals = runtime.signals()
    if signals and times.size:
        add_signals(data, coords, signals, per_time)
    network = runtime.plan.scenario.network
    faults = network.faults if network is not None else ()
    links, link_coords = runtime.channel.link_record(times, runtime.topology, faults=faults).to_variables()
    data.update(links)
    coords.update(link_coords)
    return assemble_dataset(data, coords, attrs, rec.status)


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
