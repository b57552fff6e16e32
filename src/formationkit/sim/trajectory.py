"""A run's record as an xarray Dataset (dims ``time``, ``agent``, ``component``, ...)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd
import xarray as xr
from xarray.indexes import PandasIndex

from ..safety.monitor import separation_variables
from .engine import Recording, RunStatus
from .runtime import Runtime

__all__ = ["Trajectory", "build_dataset", "dataset_variables", "add_signals", "assemble_dataset"]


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


def build_dataset(runtime: Runtime, rec: Recording, attrs: dict, indexes: dict | None = None) -> xr.Dataset:
    """Assemble a run's Dataset from its recording (post-processing, not in the time loop), in any chapter.

    Every run has ``time`` and ``agent`` (``kind`` and ``group`` label every agent), the links' states at
    the saved times (``link_state``, as the channel recorded them) and each signal the team's plants
    declare, as a variable ``(time, agent[, dim])`` carrying its declaration (NaN for nodes whose plant
    lacks it).  The mission's closed loop adds its own variables (:meth:`ClosedLoop.record`).

    ``indexes``: the coordinate indexes of runs built before (see :func:`assemble_dataset`), e.g. an
    ensemble's, whose members share their times and axes.
    """
    data, coords = dataset_variables(runtime, rec)
    return assemble_dataset(data, coords, attrs, rec.status, indexes)


def dataset_variables(runtime: Runtime, rec: Recording) -> tuple[dict, dict]:
    """``(data, coords)`` of a run's Dataset (see :func:`build_dataset`), before :func:`assemble_dataset`."""
    times = np.asarray(rec.times)
    kinds, groups = runtime.node_kinds()
    coords = {"time": times, "agent": np.arange(runtime.n_nodes), "kind": ("agent", kinds), "group": ("agent", groups)}
    data, mission_coords, per_time = runtime.mission.record(rec)
    coords.update(mission_coords)
    signals = runtime.signals()
    if signals and times.size:
        add_signals(data, coords, signals, per_time)
    if times.size:
        data.update(separation_variables(runtime, data, kinds, times))  # issue 25: every chapter
    network = runtime.plan.scenario.network
    faults = network.faults if network is not None else ()
    links, link_coords = runtime.channel.link_record(times, runtime.topology, faults=faults).to_variables()
    data.update(links)
    coords.update(link_coords)
    return data, coords


def add_signals(data: dict, coords: dict, signals, per_time: list[dict]) -> None:
    """Add each declared signal as ``(time, agent[, dim])`` from per-saved-time ``{name: (size, N+1)}`` dicts."""
    for sig in signals:
        values = np.stack([r[sig.name] for r in per_time]).transpose(0, 2, 1)  # (time, agent, k)
        if sig.dim is None:
            data[sig.name] = (("time", "agent"), values[:, :, 0], sig.to_attrs())
        else:
            data[sig.name] = (("time", "agent", sig.dim), values, sig.to_attrs())
            coords[sig.dim] = list(sig.components)


#: Attributes of coordinates, by name (what ``assemble_dataset`` sets on them).
COORD_ATTRS = {"time": {"units": "s"}}

# xarray's own constructor of a Dataset from checked parts (what its methods build their results with);
# private, hence looked up once and replaced by the public constructor where an xarray lacks it
_construct_direct = getattr(xr.Dataset, "_construct_direct", None)


def assemble_dataset(
    data: dict, coords: dict, attrs: dict, status: RunStatus, indexes: dict | None = None
) -> xr.Dataset:
    """The Dataset of ``{name: (dims, values, attrs)}`` with the run's attributes and its status.

    Built in one go from the finished arrays: each variable is made once, each dimension
    coordinate's index once from its values, and the Dataset from both, without the alignment
    and merge of ``xarray.Dataset(data_vars, coords)`` (nothing here needs aligning: every array
    was cut to the run's dimensions).  The result is the one that constructor gives (variables
    in the order ``data`` then ``coords``; ``tests/test_trajectory_dataset.py`` checks it).

    Parameters
    ----------
    data : dict
        ``{name: (dims, values[, attrs])}``, the data variables.
    coords : dict
        ``{name: values}`` (a dimension coordinate) or ``{name: (dims, values[, attrs])}``.
    attrs : dict
        The run's attributes (None is written as "").
    status : RunStatus
    indexes : dict, optional
        Dimension coordinates made before (their indexes and index variables), by name and values:
        one whose values equal this run's is reused (an index is immutable, so Datasets may share it;
        each Dataset gets its own coordinate variable), new ones are added.
    """
    variables = {name: _variable(*spec) for name, spec in data.items()}
    own = {}
    for name, spec in coords.items():
        var = _variable(*spec) if isinstance(spec, tuple) else _variable((name,), spec, COORD_ATTRS.get(name))
        if var.dims == (name,):  # a dimension coordinate: indexed, as xarray does by default
            own[name], var = _indexed(name, var, indexes)
        variables[name] = var
    meta = {k: ("" if v is None else v) for k, v in attrs.items()}
    meta.update(
        {
            "status": status.status.value,
            "status_message": status.message,
            "status_time": np.nan if status.time is None else status.time,
            "status_agent": -1 if status.agent is None else status.agent,
        }
    )
    if _construct_direct is None:  # an xarray without it: the public constructor (slower, the same Dataset)
        data_vars = {k: v for k, v in variables.items() if k not in coords}
        return xr.Dataset(data_vars, coords=xr.Coordinates({k: variables[k] for k in coords}, own), attrs=meta)
    return _construct_direct(variables, set(coords), None, meta, own)


def _variable(dims, values, attrs=None) -> xr.Variable:
    """A Variable; a plain array (or list) of numbers or strings as it is (what xarray would convert it to,
    without its checks for other array types, which import Dask the first time)."""
    if isinstance(values, list):
        array = np.asarray(values)
        values = array if array.dtype.kind not in "OMm" else values
    plain = type(values) is np.ndarray and values.dtype.kind not in "OMm"
    return xr.Variable(dims, values, attrs, fastpath=plain)


def _indexed(name: str, var: xr.Variable, known: dict | None) -> tuple[PandasIndex, xr.IndexVariable]:
    """The default index of a dimension coordinate and its coordinate variable (what
    ``PandasIndex.from_variables`` and ``create_variables`` make, without their checks).

    With ``known``, an index of the same values made before is reused, and so is its coordinate
    variable's data (a copy of the variable with its own attributes: both wrap one immutable
    ``pandas.Index``, as ``IndexVariable.copy`` does)."""
    values = var.values
    key = None
    if known is not None and values.dtype.kind != "O":
        key = (name, values.dtype.str, values.shape, values.tobytes())
        found = known.get(key)
        if found is not None and found[1].attrs == var.attrs:
            return found[0], found[1].copy(deep=False)
    index = pd.Index(values, dtype=object) if values.dtype.kind == "O" else pd.Index(values)
    index.name = name
    made = PandasIndex(index, name, coord_dtype=var.dtype)
    coordinate = made.create_variables({name: var})[name]
    if key is None:
        return made, coordinate
    known[key] = (made, coordinate)  # kept as made: each Dataset gets a copy
    return made, coordinate.copy(deep=False)
