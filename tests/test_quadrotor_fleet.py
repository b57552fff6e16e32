"""Quadrotor fleets through the whole pipeline: ch4-ex2 (thesis Example-2) and its bad inputs."""

from __future__ import annotations

import json

import numpy as np
import pytest
import tomli_w
from typer.testing import CliRunner

from conftest import builtin_dict
from formationkit.cli import app
from formationkit.errors import ScenarioError
from formationkit.scenarios.load import parse_scenario
from formationkit.synthesis.plan import design

runner = CliRunner()


@pytest.fixture(scope="module")
def ex2_runs(tmp_path_factory):
    """ch4-ex2-designed through the CLI, with the discontinuous switching (4.58) and with the boundary layer."""
    root = tmp_path_factory.mktemp("ex2")
    results = {}
    for switching in ("sign", "boundary-layer"):
        d = builtin_dict("ch4-ex2-designed")
        d["protocol"]["switching"] = switching
        path = root / f"{switching}.toml"
        path.write_text(tomli_w.dumps(d))
        out = root / switching
        res = runner.invoke(app, ["run", str(path), "-o", str(out), "--no-figures"])
        assert res.exit_code == 0, res.output
        results[switching] = (out, json.loads((out / "metrics.json").read_text()))
    return results


def test_ex2_tracks_the_target_within_a_small_neighbourhood(ex2_runs):
    """Final x-y TVF errors below 0.1 m (measured about 0.05 m).

    The bound: the target's input is rejected by the switching term, not cancelled, and the
    last shape switch (to the hexagon, r still shrinking) is 15 s before the end; from initial
    errors of about 20 m the errors decay into a band set by the chattering of the
    discontinuous term at dt = 5 ms and the local observer's offset (see DESIGN-NOTES)."""
    _, m = ex2_runs["sign"]
    s = m["summary"]
    assert m["status"] == "finished"
    assert s["output_error_max"] > 10.0
    assert s["output_error_final_max"] < 0.1
    assert s["altitude_error_final_max"] < 0.01
    assert s["coupling_settled"] is True
    assert 0.0 < s["peak_tilt_rad"] < 1.0
    assert s["rotor_saturation_time"] >= 0.0
    assert len(m["followers"]) == 6


def test_boundary_layer_lowers_the_chattering_index(ex2_runs):
    sign = ex2_runs["sign"][1]["summary"]
    smooth = ex2_runs["boundary-layer"][1]["summary"]
    assert smooth["chattering_index"] < 0.5 * sign["chattering_index"]
    assert smooth["output_error_final_max"] < 0.2


def test_ex2_records_attitude_and_actuators(ex2_runs):
    import xarray as xr

    out, _ = ex2_runs["sign"]
    with xr.open_dataset(out / "trajectory.nc", engine="h5netcdf") as ds:
        assert ds["position"].dims == ("time", "agent", "xyz")
        assert ds["thrust_torques"].sizes["actuator"] == 4
        assert ds["attitude_error"].sizes["angle"] == 3
        # hovering thrust at the end: about m g per vehicle (the target climbs slowly)
        thrust = ds["thrust_torques"].values[-1, 1:, 0]
        assert np.all(np.abs(thrust / (0.486 * 9.81) - 1.0) < 0.1)


def test_animation_from_a_saved_run(ex2_runs):
    out, _ = ex2_runs["boundary-layer"]
    res = runner.invoke(app, ["animate", str(out), "--frames", "5"])
    assert res.exit_code == 0, res.output
    gif = out / "animation.gif"
    assert gif.read_bytes()[:6] in (b"GIF89a", b"GIF87a")
    from PIL import Image

    assert Image.open(gif).n_frames == 5
    assert not list(out.glob(".animation*"))


def test_animate_refuses_a_directory_without_results(tmp_path):
    res = runner.invoke(app, ["animate", str(tmp_path)])
    assert res.exit_code == 2
    assert "no trajectory.nc" in res.output


@pytest.mark.parametrize(
    "change, fragment",
    [
        (lambda d: d["agents"].__setitem__("quadrotor", {"mass": -1.0}), "mass"),
        (lambda d: d["agents"].__setitem__("quadrotor", {"Ix": -1e-3}), "Ix"),
        (lambda d: d["agents"].__setitem__("quadrotor", {"omega_max": 100.0}), "lift"),
        (lambda d: d["simulation"].update(dt=0.05, save_every=0.05), "simulation.dt"),
        (lambda d: d["agents"].__setitem__("A", [[0.0]]), "omit A, B, C"),
        (lambda d: d["leader"].__setitem__("x0", [0.0, 0.0, 10.0]), "leader.x0"),
    ],
)
def test_bad_quadrotor_input_is_refused_before_simulating(change, fragment):
    d = builtin_dict("ch4-ex2")
    change(d)
    with pytest.raises(ScenarioError) as info:
        design(parse_scenario(d, source="test"))
    assert fragment in str(info.value)


def test_alpha_covers_the_xy_part_of_the_target_input():
    plan = design(parse_scenario(builtin_dict("ch4-ex2"), source="test"))
    t = np.linspace(0, 45, 100001)
    xy = np.hypot(2 / 50, 3 / 50 - np.exp(-0.2 * t) / 10)
    assert plan.design.diagnostics.leader_input_bound == pytest.approx(xy.max(), abs=1e-6)
    assert plan.design.gains.alpha >= plan.design.diagnostics.leader_input_bound


def test_the_thesis_exact_example_2_uses_the_printed_gains_and_tracks(tmp_path):
    """ch4-ex2: the printed K, Q (the printed P, typo corrected), F, S and alpha = 0.08, each verified; tracking
    starts after the climb (protocol.start = 7 s): no virtual input before it."""
    res = runner.invoke(app, ["check", "ch4-ex2", "--json"])
    assert res.exit_code == 0, res.output
    gains = json.loads(res.stdout)["gains"]
    assert gains["given"] == ["K", "Q", "F", "S", "alpha"] and gains["alpha"] == 0.08
    assert gains["S"][0][0] == 42.8006 and gains["Q"][0][3] == 0.0
    res = runner.invoke(app, ["run", "ch4-ex2", "-o", str(tmp_path / "run"), "--no-figures"])
    assert res.exit_code == 0, res.output
    s = json.loads((tmp_path / "run" / "metrics.json").read_text())["summary"]
    assert s["output_error_final_max"] < 0.05 and s["altitude_error_final_max"] < 0.01
    from formationkit.io.netcdf import read_dataset

    ds = read_dataset(tmp_path / "run" / "trajectory.nc")
    before = ds["time"].values < 7.0
    assert np.all(ds["u"].values[before, 1:] == 0.0) and np.any(ds["u"].values[~before, 1:] != 0.0)
