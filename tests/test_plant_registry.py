"""A vehicle kind defined only here runs end to end: ``run``, metrics, figures and ``animate``.

The plant is a planar point mass whose acceleration lags the command by a
first-order actuator, ``a' = (u - a) / tau``: six states per vehicle, the
double integrator ``[X, Y, Xd, Yd]`` exposed to the protocol.  It declares one
signal (the actuator lag ``u - a``) with a figure and a metric; nothing in
formationkit is edited to make it work.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import pytest
import tomli_w
from typer.testing import CliRunner

from conftest import builtin_dict
from formationkit.cli import app
from formationkit.errors import ModelError, ScenarioError
from formationkit.io.netcdf import read_dataset
from formationkit.plants.base import FigureSpec, Reduction, Signal, SignalRole, Summary
from formationkit.plants.quadrotor import double_integrator_xy
from formationkit.plants.registry import PlantEntry, register_plant, registered_kinds, unregister_plant
from formationkit.scenarios.load import parse_scenario
from formationkit.synthesis.plan import design

LAG = Signal(
    "actuator_lag",
    "commanded minus achieved acceleration u_i - a_i",
    "m/s^2",
    ("x", "y"),
    "axis",
    figure=FigureSpec("actuator_lag", "Actuator lag $u_i - a_i$", "u_i - a_i"),
    summaries=(Summary("actuator_lag_peak", Reduction.PEAK_ABS),),
)


@dataclass(frozen=True, eq=False)
class LaggedPoint:
    tau: float
    n_states = 6
    n_vehicle_states = 4
    leader_extra_inputs = 0
    signals = (LAG,)

    def __post_init__(self) -> None:
        if not self.tau > 0:
            raise ModelError(f"tau = {self.tau!r}: expected an actuator time constant > 0 [s]")
        object.__setattr__(self, "model", double_integrator_xy())

    def check_step(self, dt: float) -> None:
        if dt > self.tau / 2:
            raise ModelError(f"dt = {dt} is too large for the actuator lag tau = {self.tau} s: use dt <= tau / 2")

    def initial_state(self, vehicles, eta):
        return np.vstack([vehicles, np.zeros((2, vehicles.shape[1]))])

    def formation_state(self, X):
        return X[:4]

    def derivative_into(self, t, out, X, u):
        out[:2] = X[2:4]
        out[2:4] = X[4:6]
        out[4:6] = (u - X[4:6]) / self.tau

    def records(self, t, X, u):
        return {"actuator_lag": u - X[4:6]}


def build_lagged_point(params: Mapping, context) -> LaggedPoint:
    return LaggedPoint(float(params.get("tau", 0.05)))


@pytest.fixture
def lagged_kind():
    entry = register_plant(PlantEntry("lagged-point", build_lagged_point, "point mass with actuator lag (test)"))
    yield entry
    unregister_plant("lagged-point")


def _scenario(tau: float = 0.05) -> dict:
    d = builtin_dict("double-integrator-leader-input")
    d["agents"] = {"kind": "lagged-point", "params": {"tau": tau}}
    d["simulation"] |= {"t_end": 8.0, "save_every": 0.05}
    return d


def test_a_registered_plant_runs_end_to_end(lagged_kind, tmp_path):
    assert "lagged-point" in registered_kinds()
    path = tmp_path / "lagged.toml"
    path.write_text(tomli_w.dumps(_scenario()))
    runner = CliRunner()
    res = runner.invoke(app, ["run", str(path), "-o", str(tmp_path / "run"), "--figures", "all"])
    assert res.exit_code == 0, res.output
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert {f["kind"] for f in metrics["followers"]} == {"lagged-point"}
    # the declared metric is reduced from the declared signal, which the run recorded with its declaration
    ds = read_dataset(tmp_path / "run" / "trajectory.nc")
    assert ds["actuator_lag"].attrs["units"] == "m/s^2" and list(ds["axis"].values) == ["x", "y"]
    lag = np.abs(ds["actuator_lag"].values[:, 1:])
    assert metrics["summary"]["actuator_lag_peak"] == pytest.approx(lag.max())
    # a first-order lag from rest: 0 < |u - a| <= 2 max |u|
    assert 0 < lag.max() <= 2 * np.abs(ds["u"].values[:, 1:]).max()
    assert (tmp_path / "run" / "figures" / "actuator_lag.png").is_file()
    plan = json.loads((tmp_path / "run" / "plan.json").read_text())
    assert plan["team"] == [{"name": "lagged-point", "kind": "lagged-point", "nodes": list(range(7))}]
    res = runner.invoke(app, ["animate", str(tmp_path / "run"), "--frames", "4"])
    assert res.exit_code == 0, res.output
    assert (tmp_path / "run" / "animation.gif").stat().st_size > 0


def test_a_slower_actuator_lags_more(lagged_kind):
    from formationkit import evaluate, simulate

    peaks = [
        evaluate(simulate(design(parse_scenario(_scenario(tau), source="t")))).summary["actuator_lag_peak"]
        for tau in (0.02, 0.1)
    ]
    assert peaks[1] > 2 * peaks[0]


def test_registered_plant_errors_get_the_scenario_key(lagged_kind):
    with pytest.raises(ScenarioError, match=r"^agents\.params\.tau = -1\.0: expected an actuator time constant"):
        design(parse_scenario(_scenario(tau=-1.0), source="t"))
    d = _scenario(tau=0.005)
    with pytest.raises(ScenarioError, match=r"^simulation\.dt: dt = 0\.005 is too large"):
        design(parse_scenario(d, source="t"))


def test_an_unknown_kind_names_the_registered_ones():
    d = _scenario()
    with pytest.raises(
        ScenarioError,
        match=r"agents\.kind = 'lagged-point': unknown vehicle kind; registered: "
        r"\['holonomic', 'linear', 'quadrotor', 'unicycle', 'virtual'\]",
    ):
        design(parse_scenario(d, source="t"))


def test_a_kind_cannot_be_registered_twice(lagged_kind):
    with pytest.raises(ValueError, match="already registered"):
        register_plant(PlantEntry("lagged-point", build_lagged_point, "again"))


# ------------------------------------------------------------------ chapter 3: vehicles that deploy in space
def _space_run(name: str, kind: str | None = None, **params):
    """A short run of the chapter-3 built-in ``name``, its robots of ``kind`` (default: as built in)."""
    d = builtin_dict(name)
    d["simulation"]["t_end"] = 1.0
    if kind is not None:
        d["groups"][0]["kind"] = kind
        d["groups"][0].pop("quadrotor", None)
        d["groups"][0]["params"] = params or None
        if not params:
            d["groups"][0].pop("params")
    from formationkit import simulate

    return simulate(design(parse_scenario(d, source="test"))).dataset


@pytest.mark.parametrize(("name", "kind"), [("ch3-ex1", "holonomic"), ("ch3-ex2", "quadrotor")])
def test_a_registered_copy_deploys_in_space_exactly_as_the_original(name, kind):
    from formationkit.plants.registry import plant_entry

    original = plant_entry(kind, where="test")
    register_plant(PlantEntry(f"copy-of-{kind}", original.build, "a copy", build_point=original.build_point))
    try:
        copy, builtin = _space_run(name, f"copy-of-{kind}"), _space_run(name)
    finally:
        unregister_plant(f"copy-of-{kind}")
    assert set(copy.data_vars) == set(builtin.data_vars)
    for var in builtin.data_vars:
        np.testing.assert_array_equal(copy[var].values, builtin[var].values, err_msg=var)
    assert copy["kind"].values[1] == f"copy-of-{kind}"


@dataclass(frozen=True, eq=False)
class DraggedPoint:
    """A point robot whose velocity lags the command, ``v' = (u - v) / tau``: ``[p, v]``, the point ``p``."""

    tau: float
    n_states = 6
    n_vehicle_states = 3
    leader_extra_inputs = 0
    signals = (Signal("position", "position", "m", ("X", "Y", "Z"), "xyz", role=SignalRole.POSITION),)

    def check_step(self, dt: float) -> None:
        if dt > self.tau / 2:
            raise ModelError(f"dt = {dt} is too large for tau = {self.tau} s")

    def initial_state(self, vehicles, eta):
        return np.vstack([vehicles, np.zeros_like(vehicles)])

    def point(self, X):
        return X[:3]

    def formation_state(self, X):
        return X

    def derivative_into(self, t, out, X, u):
        out[:3] = X[3:]
        out[3:] = (u - X[3:]) / self.tau

    def records(self, t, X, u):
        return {"position": X[:3]}


def test_a_vehicle_defined_here_deploys_onto_a_space_curve():
    """Only its registry entry's build_point is needed; a kind without one is refused, naming those that can."""

    def build(params: Mapping, context) -> DraggedPoint:
        return DraggedPoint(float(params.get("tau", 0.1)))

    register_plant(PlantEntry("dragged-point", build, "a point robot with a velocity lag", build_point=build))
    try:
        fast = _space_run("ch3-ex1", "dragged-point", tau=0.02)
        slow = _space_run("ch3-ex1", "dragged-point", tau=0.5)
    finally:
        unregister_plant("dragged-point")
    start = fast["ipf"].values[0, 1:]
    assert np.all(np.abs(fast["ipf"].values[-1, 1:]) < np.abs(start))  # every robot moves towards the curve
    assert np.abs(slow["ipf"].values[-1, 1:]).sum() > np.abs(fast["ipf"].values[-1, 1:]).sum()  # a lag slows it
    with pytest.raises(
        ScenarioError,
        match=r"groups\[0\]\.kind = 'unicycle': this vehicle kind cannot deploy onto a space curve .*build_point.*"
        r"kinds that can: 'holonomic', 'quadrotor'$",
    ):
        _space_run("ch3-ex1", "unicycle")


# ------------------------------------------------------------------ every chapter: a copy is the original
def _as_copies(table: dict) -> None:
    """Make a scenario's vehicle table name the copy of its kind, its parameters in ``params``."""
    params = table.pop("quadrotor", None) or table.pop("params", None)  # linear kinds keep A, B, C
    table["kind"] = f"copy-of-{table['kind']}"
    if params:
        table["params"] = params


@pytest.mark.parametrize(
    ("name", "t_end"), [("ch4-ex2-designed", 1.0), ("ch2-uav-ugv", 6.0), ("ch2-robotino-tvf", 6.0), ("ch3-ex2", 1.0)]
)
def test_registered_copies_give_every_chapter_the_original_results(name, t_end):
    """Each built-in vehicle kind registered again under a new name (every builder of its entry) flies the
    same run bit for bit: chapter 4's quadrotors, chapter 2's quadrotor or virtual leader and unicycles,
    chapter 3's quadrotors; nothing in formationkit tells the kinds apart by their names."""
    from dataclasses import replace

    from formationkit import simulate
    from formationkit.plants.registry import plant_entry

    originals = builtin_dict(name)
    originals["simulation"]["t_end"] = t_end
    copies = builtin_dict(name)
    copies["simulation"]["t_end"] = t_end
    tables = copies["groups"] if "groups" in copies else [copies["agents"]]
    kinds = {t["kind"] for t in tables}
    for table in tables:
        _as_copies(table)
    for kind in kinds:  # the copy takes its parameters (validated by the original's model) in [params]
        entry = plant_entry(kind, where="test")
        register_plant(replace(entry, kind=f"copy-of-{kind}", table=None if entry.table is None else "params"))
    try:
        copy = simulate(design(parse_scenario(copies, source="test"))).dataset
    finally:
        for kind in kinds:
            unregister_plant(f"copy-of-{kind}")
    builtin = simulate(design(parse_scenario(originals, source="test"))).dataset
    assert set(copy.data_vars) == set(builtin.data_vars)
    for var in builtin.data_vars:
        np.testing.assert_array_equal(copy[var].values, builtin[var].values, err_msg=f"{name}: {var}")
    assert all(str(k) == f"copy-of-{b}" for k, b in zip(copy["kind"].values[1:], builtin["kind"].values[1:]))


def test_a_registered_kind_with_a_parameter_model_is_validated_with_the_key():
    """An entry's parameter model (here the quadrotor's) checks ``[groups.params]`` of a kind registered from
    Python, naming the key and the field; a table of another kind's is refused, naming where its own go."""
    from dataclasses import replace

    from formationkit.plants.registry import plant_entry

    register_plant(replace(plant_entry("quadrotor", where="test"), kind="typed-copy", table="params"))
    try:
        d = builtin_dict("ch3-ex2")
        d["groups"][0] |= {"kind": "typed-copy", "params": {"omega_max": "fast"}}
        with pytest.raises(ScenarioError, match=r"^groups\[0\]\.params\.omega_max: Input should be a valid number"):
            design(parse_scenario(d, source="test"))
        d["groups"][0] |= {"params": {"omega_max": 400.0, "masss": 1.0}}
        with pytest.raises(ScenarioError, match=r"^groups\[0\]\.params\.masss: Extra inputs are not permitted"):
            design(parse_scenario(d, source="test"))
        d["groups"][0] = {k: v for k, v in d["groups"][0].items() if k != "params"} | {"quadrotor": {"mass": 1.0}}
        with pytest.raises(
            ScenarioError, match=r"groups\[0\]\.quadrotor is not for kind = 'typed-copy'.*groups\[0\]\.params"
        ):
            design(parse_scenario(d, source="test"))
    finally:
        unregister_plant("typed-copy")
