"""A run's Dataset, built in one go (``sim.trajectory.assemble_dataset``), is the one xarray's constructor gives.

The reference below is the public construction ``xarray.Dataset(data_vars, coords=coords)`` followed by
the attributes, from the same variables: equal values are not enough, the two must be identical (names,
order, dtypes, attributes, indexes), in every chapter.
"""

from __future__ import annotations

import numpy as np
import pytest
import xarray as xr

from formationkit.scenarios.load import load_scenario
from formationkit.sim import trajectory as trajectory_module
from formationkit.sim.engine import integrate
from formationkit.sim.simulate import build_runtime
from formationkit.sim.trajectory import assemble_dataset, dataset_variables
from formationkit.synthesis.plan import design

CASES = {
    "ch4-ex1": ["simulation.t_end=0.5", "simulation.engine='numpy'"],
    "ch4-ex3-delays": ["simulation.t_end=0.3"],  # a delayed network: message_delay, link flags
    "mixed-fleet": ["simulation.t_end=0.2"],  # quadrotors and linear agents: the plants' signals
    "ch2-uav-ugv": ["simulation.t_end=0.2"],
    "ch3-ex1": ["simulation.t_end=0.2"],
}


def reference_dataset(data: dict, coords: dict, attrs: dict, status) -> xr.Dataset:
    """What ``assemble_dataset`` was before issue 21: xarray's public constructor, then the attributes."""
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


def assert_same_dataset(a: xr.Dataset, b: xr.Dataset) -> None:
    xr.testing.assert_identical(a, b)
    assert list(a.variables) == list(b.variables) and list(a.coords) == list(b.coords)
    assert dict(a.sizes) == dict(b.sizes) and list(a.dims) == list(b.dims)
    for name, var in a.variables.items():
        other = b.variables[name]
        assert type(var) is type(other) and var.dtype == other.dtype, name
        assert var.encoding == other.encoding, name
    assert list(a.xindexes) == list(b.xindexes)
    for name, index in a.xindexes.items():
        other = b.xindexes[name]
        assert type(index) is type(other) and type(index.index) is type(other.index), name
        assert index.index.dtype == other.index.dtype and index.coord_dtype == other.coord_dtype, name
        assert index.index.name == other.index.name == name


@pytest.fixture(scope="module", params=sorted(CASES))
def parts(request):
    plan = design(load_scenario(request.param, overrides=CASES[request.param]))
    runtime, X0 = build_runtime(plan)
    rec = integrate(runtime, X0, plan.settings)
    data, coords = dataset_variables(runtime, rec)
    return data, coords, {"scenario": plan.scenario.name, "nothing": None}, rec.status


def test_the_dataset_is_the_one_of_xarrays_constructor(parts):
    data, coords, attrs, status = parts
    expected = reference_dataset(data, coords, attrs, status)
    assert_same_dataset(assemble_dataset(data, coords, attrs, status), expected)
    assert assemble_dataset(data, coords, attrs, status).time.attrs == {"units": "s"}


def test_the_public_constructor_gives_it_too_where_xarray_lacks_the_direct_one(parts, monkeypatch):
    data, coords, attrs, status = parts
    monkeypatch.setattr(trajectory_module, "_construct_direct", None)
    assert_same_dataset(assemble_dataset(data, coords, attrs, status), reference_dataset(data, coords, attrs, status))


def test_shared_indexes_are_reused_only_for_equal_values():
    plan = design(load_scenario("ch4-ex1", overrides=["simulation.t_end=0.3", "simulation.engine='numpy'"]))
    runtime, X0 = build_runtime(plan)
    rec = integrate(runtime, X0, plan.settings)
    data, coords = dataset_variables(runtime, rec)
    shorter = dict(coords, time=coords["time"][:-1])
    cut = {k: (dims, v[:-1] if dims[0] == "time" else v, *rest) for k, (dims, v, *rest) in data.items()}
    known: dict = {}
    first = assemble_dataset(data, coords, {}, rec.status, known)
    again = assemble_dataset(data, coords, {}, rec.status, known)
    other = assemble_dataset(cut, shorter, {}, rec.status, known)
    assert again.xindexes["time"] is first.xindexes["time"] and again.xindexes["agent"] is first.xindexes["agent"]
    assert other.xindexes["time"] is not first.xindexes["time"] and other.xindexes["agent"] is first.xindexes["agent"]
    assert_same_dataset(other, reference_dataset(cut, shorter, {}, rec.status))
    assert_same_dataset(again, reference_dataset(data, coords, {}, rec.status))
    again.time.attrs["note"] = "mine"  # a Dataset's coordinate variables are its own
    assert "note" not in first.time.attrs


@pytest.mark.parametrize("model", ["thesis", "rigid-body"])
def test_quadrotor_signals_of_all_saved_times_at_once_equal_them_time_by_time(model):
    """``QuadrotorPlant.records_many`` (the Dataset's path) gives each saved time what ``records`` gives it
    alone, bit for bit: the times are folded into columns, and each column's arithmetic is its own."""
    from formationkit.plants.base import records_over_time

    overrides = ["simulation.t_end=1.0", "simulation.engine='numpy'", f"agents.quadrotor.model='{model}'"]
    plan = design(load_scenario("ch4-ex2-designed", overrides=overrides))
    loop, X0 = build_runtime(plan)
    rec = integrate(loop, X0, plan.settings)
    (block,) = loop.layout.blocks
    plant, T = block.plant, rec.times.size
    X = rec.states[:, block.start : block.stop].reshape(T, plant.n_states, block.nodes.size)
    u = rec.applied[:, :, block.nodes]
    many = records_over_time(plant, rec.times, X, u)
    assert set(many) == {s.name for s in plant.signals}
    for k, t in enumerate(rec.times):
        one = plant.records(float(t), X[k], u[k])
        for name, values in one.items():
            np.testing.assert_array_equal(many[name][k], values, err_msg=f"{name} at t = {t}")
