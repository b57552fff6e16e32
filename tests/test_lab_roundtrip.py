"""``formationkit export`` read back by the other side's own readers, and the round trip
export -> ``formationkit import`` -> ``formationkit compare`` (issue 23).

Short runs: ``ch4-ex2`` (quadrotors, chapter 4) and ``ch2-uav-ugv`` (a quadrotor leading unicycles) over 2 s.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from formationkit.cli import app
from formationkit.io.netcdf import read_dataset

rosbags = pytest.importorskip("rosbags", reason="formationkit[ros] is not installed")
pytest.importorskip("mcap", reason="formationkit[ros] is not installed")

from formationkit.lab.ros import ODOMETRY, POSE, quaternions, typestore, world_velocities  # noqa: E402
from test_lab_polynomial import evaluate_rows  # noqa: E402

runner = CliRunner()
SHORT = ("--set", "simulation.t_end=2")
#: What the round trip must reproduce: the log stores float64 positions and velocities exactly, and time
#: stamps rounded to the nanosecond (at most 0.5 ns off the saved times: < 1e-8 m at these speeds), and the
#: velocities pass through one rotation into the body frame and back (1e-15); 1e-6 is far above both.
ROUND_TRIP_TOLERANCE = 1e-6


def invoke(*args):
    result = runner.invoke(app, [str(a) for a in args])
    if result.exception is not None and not isinstance(result.exception, SystemExit):
        raise result.exception
    return result


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("lab")
    out = {}
    for name in ("ch4-ex2", "ch2-uav-ugv"):
        r = invoke("run", name, "-o", root / name, "--no-figures", *SHORT)
        assert r.exit_code == 0, r.output
        out[name] = root / name
    return out


def test_crazyswarm2_within_tolerance_by_horner(runs, tmp_path):
    run = runs["ch4-ex2"]
    r = invoke("export", run, "--format", "crazyswarm2", "-o", tmp_path / "cf")
    assert r.exit_code == 0, r.output
    manifest = json.loads((tmp_path / "cf" / "manifest.json").read_text())
    ds = read_dataset(run / "trajectory.nc")
    t = ds["time"].values
    pos = ds["position"].values
    assert len(manifest["vehicles"]) == ds.sizes["agent"]
    for v in manifest["vehicles"]:
        rows = np.loadtxt(tmp_path / "cf" / v["file"], delimiter=",", skiprows=1, ndmin=2)
        header = (tmp_path / "cf" / v["file"]).read_text().splitlines()[0].split(",")
        assert rows.shape[1] == 33 and header[0] == "Duration" and header[-1] == "yaw^7"
        assert 1 <= rows.shape[0] <= 31 == manifest["max_pieces"]
        values = np.array([evaluate_rows(rows, tk - t[0]) for tk in t])
        deviation = np.linalg.norm(values[:, :3] - pos[:, v["agent"]], axis=1).max()
        assert deviation <= 0.01
        assert deviation == pytest.approx(v["max_position_deviation"], rel=1e-6, abs=1e-12)
        assert v["start_position"] == pytest.approx(pos[0, v["agent"]].tolist())
        assert rows[:, 0].sum() == pytest.approx(v["duration"]) == pytest.approx(t[-1] - t[0])


def test_crazyswarm2_refuses_a_budget_too_small(runs, tmp_path):
    r = invoke("export", runs["ch4-ex2"], "--format", "crazyswarm2", "-o", tmp_path / "cf", "--tolerance", "1e-7",
               "--max-pieces", "1")  # fmt: skip
    assert r.exit_code == 2
    assert "agent1 deviates" in r.output and "--tolerance" in r.output
    assert not (tmp_path / "cf").exists()


def test_ch2_leader_polynomial_and_robot_pose_csvs(runs, tmp_path):
    run = runs["ch2-uav-ugv"]
    r = invoke("export", run, "--format", "crazyswarm2", "-o", tmp_path / "cf")
    assert r.exit_code == 0, r.output
    manifest = json.loads((tmp_path / "cf" / "manifest.json").read_text())
    kinds = {v["agent"]: v["format"] for v in manifest["vehicles"]}
    assert kinds[0] == "uav_trajectory" and {kinds[j] for j in kinds if j} == {"pose"}
    ds = read_dataset(run / "trajectory.nc")
    leader = np.loadtxt(tmp_path / "cf" / "agent0.csv", delimiter=",", skiprows=1, ndmin=2)
    assert leader.shape[0] <= 31
    t = ds["time"].values
    values = np.array([evaluate_rows(leader, tk - t[0]) for tk in t])
    assert np.linalg.norm(values[:, :3] - ds["position"].values[:, 0], axis=1).max() <= 0.01
    for j in range(1, ds.sizes["agent"]):
        table = pd.read_csv(tmp_path / "cf" / f"agent{j}.csv")
        assert list(table.columns) == ["t", "x", "y", "theta", "v", "w"]
        np.testing.assert_array_equal(table["t"], ds["time"].values)
        np.testing.assert_array_equal(table["theta"], ds["pose"].values[:, j, 2])
        np.testing.assert_array_equal(table[["v", "w"]], ds["velocity"].values[:, j, :])


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_rosbag2_read_back_by_rosbags(runs, tmp_path, storage):
    from rosbags.rosbag2 import Reader

    run = runs["ch4-ex2"]
    r = invoke("export", run, "--format", "rosbag2", "--storage", storage, "-o", tmp_path / "bag")
    assert r.exit_code == 0, r.output
    ds = read_dataset(run / "trajectory.nc")
    T, n = ds.sizes["time"], ds.sizes["agent"]
    ts = typestore()
    with Reader(tmp_path / "bag") as reader:
        topics = {c.topic: (c.msgtype, c.msgcount) for c in reader.connections}
        assert topics["/agent1/pose"] == (POSE, T) and topics["/agent1/odom"] == (ODOMETRY, T)
        assert topics["/formation_error"] == ("std_msgs/msg/Float64MultiArray", T)
        assert len(topics) == 2 * n + 1
        pose = np.empty((T, n, 3))
        vel = np.empty((T, n, 3))
        error = np.empty((T, n, 2))
        index = {f"/agent{a}/{kind}": a for a in range(n) for kind in ("pose", "odom")}
        counts: dict[str, int] = {}
        for conn, stamp, raw in reader.messages():
            msg = ts.deserialize_cdr(raw, conn.msgtype)
            k = counts[conn.topic] = counts.get(conn.topic, -1) + 1
            assert stamp == round(ds["time"].values[k] * 1e9)
            if conn.msgtype == POSE:
                p = msg.pose.position
                pose[k, index[conn.topic]] = (p.x, p.y, p.z)
            elif conn.msgtype == ODOMETRY:
                o = msg.pose.pose.orientation
                v = msg.twist.twist.linear
                vel[k, index[conn.topic]] = world_velocities(np.array([o.x, o.y, o.z, o.w]), np.array([v.x, v.y, v.z]))
                assert msg.child_frame_id == conn.topic.split("/")[1]
            else:
                assert [d.label for d in msg.layout.dim] == ["agent", "X,Y"]
                error[k] = msg.data.reshape(n, 2)
    np.testing.assert_array_equal(pose, ds["position"].values)
    np.testing.assert_allclose(vel[:, :, :2], ds["x"].values[:, :, 2:], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(error, ds["output_error"].values)


def test_mcap_read_back_by_mcaps_reader(runs, tmp_path):
    from mcap.reader import make_reader

    run = runs["ch4-ex2"]
    r = invoke("export", run, "--format", "mcap", "-o", tmp_path / "run.mcap")
    assert r.exit_code == 0, r.output
    ds = read_dataset(run / "trajectory.nc")
    n = ds.sizes["agent"]
    links = ds["link_state"].values
    scenes = signals = poses = 0
    with open(tmp_path / "run.mcap", "rb") as stream:
        for schema, channel, message in make_reader(stream).iter_messages():
            if channel.topic == "/scene":
                assert schema.name == "foxglove.SceneUpdate" and schema.encoding == "jsonschema"
                scene = json.loads(message.data)
                ids = [e["id"] for e in scene["entities"]]
                assert ids == [f"agent{a}" for a in range(n)] + ["desired", "links"]
                first = scene["entities"][1]["spheres"][0]["pose"]["position"]
                assert [first[c] for c in "xyz"] == ds["position"].values[scenes, 1].tolist()
                assert len(scene["entities"][-1]["lines"][0]["points"]) == 2 * int((links[scenes] & 1).sum())
                assert len(scene["entities"][n]["spheres"]) == n - 1
                scenes += 1
            elif channel.topic == "/signals":
                sig = json.loads(message.data)
                norm = np.linalg.norm(ds["output_error"].values[signals, 2])
                assert sig["formation_error_norm"]["agent2"] == pytest.approx(norm, rel=1e-15)
                signals += 1
            elif channel.topic == "/agent3/pose":
                assert schema.encoding == "ros2msg" and channel.message_encoding == "cdr"
                msg = typestore().deserialize_cdr(message.data, schema.name)
                p = msg.pose.position
                assert [p.x, p.y, p.z] == ds["position"].values[poses, 3].tolist()
                poses += 1
    assert scenes == signals == poses == ds.sizes["time"]


def test_csv_and_mat_hold_every_per_agent_variable(runs, tmp_path):
    from scipy.io import loadmat

    run = runs["ch4-ex2"]
    assert invoke("export", run, "--format", "csv", "-o", tmp_path / "run.csv").exit_code == 0
    assert invoke("export", run, "--format", "mat", "-o", tmp_path / "run.mat").exit_code == 0
    ds = read_dataset(run / "trajectory.nc")
    table = pd.read_csv(tmp_path / "run.csv", dtype={"component": str})
    assert list(table.columns) == ["time", "agent", "signal", "component", "value"]
    z = table[(table["signal"] == "position") & (table["component"] == "Z") & (table["agent"] == 4)]
    np.testing.assert_array_equal(z["value"].to_numpy(), ds["position"].values[:, 4, 2])
    mat = loadmat(tmp_path / "run.mat")
    np.testing.assert_array_equal(mat["output_error"], ds["output_error"].values)
    np.testing.assert_array_equal(mat["time"].ravel(), ds["time"].values)


@pytest.mark.parametrize("fmt", ["rosbag2", "mcap"])
def test_round_trip_gives_the_original_metrics(runs, tmp_path, fmt):
    run = runs["ch4-ex2"]
    log = tmp_path / ("log" if fmt == "rosbag2" else "log.mcap")
    assert invoke("export", run, "--format", fmt, "-o", log).exit_code == 0
    r = invoke("import", log, "--scenario", run / "scenario.resolved.toml", "-o", tmp_path / "real")
    assert r.exit_code == 0, r.output
    r = invoke("compare", run, tmp_path / "real", "--json")
    assert r.exit_code == 0, r.output
    cmp = json.loads(r.output)
    assert cmp["b"]["source"] == "flight log" and cmp["a"]["source"] == "simulation"
    rows = [m for f in cmp["followers"] for m in f["metrics"]] + cmp["summary"]
    compared = [m for m in rows if m["a"] is not None and m["b"] is not None]
    names = {m["metric"] for m in compared}
    assert {"output_error_final", "output_error_rms", "state_error_max", "output_error_max"} <= names
    for m in compared:
        assert abs(m["diff"]) <= ROUND_TRIP_TOLERANCE * max(1.0, abs(m["a"])), m
    # what a pose log cannot hold is null, and said so
    assert {m["metric"] for m in rows if m["b"] is None} >= {"control_effort", "coupling_final"}
    assert "control_effort" in cmp["b"]["not_in_log"]
    # evaluate, view and report read the imported run
    assert invoke("view", tmp_path / "real").exit_code == 0
    assert invoke("report", tmp_path / "real").exit_code == 0
    a = read_dataset(run / "trajectory.nc")
    b = read_dataset(tmp_path / "real" / "trajectory.nc")
    for name in ("x", "y", "h", "output_error", "state_error", "position"):
        np.testing.assert_allclose(b[name].values, a[name].values, rtol=0, atol=1e-9, err_msg=name)


def test_round_trip_through_a_pose_csv_filters_the_velocities(runs, tmp_path):
    """A CSV t, agent, x, y, z, yaw has no velocities: positions come back exactly, velocities by the filter."""
    run = runs["ch4-ex2"]
    ds = read_dataset(run / "trajectory.nc")
    t, pos, yaw = ds["time"].values, ds["position"].values, ds["attitude"].values[:, :, 2]
    T, n = pos.shape[:2]
    table = pd.DataFrame(
        {
            "t": np.repeat(t, n),
            "agent": np.tile([f"cf{a + 1}" for a in range(n)], T),
            "x": pos[:, :, 0].ravel(),
            "y": pos[:, :, 1].ravel(),
            "z": pos[:, :, 2].ravel(),
            "yaw": yaw.ravel(),
        }
    )
    table.to_csv(tmp_path / "log.csv", index=False, float_format="%.17g")
    maps = [arg for a in range(n) for arg in ("--map", f"cf{a + 1}={a}")]
    r = invoke(
        "import", tmp_path / "log.csv", "--scenario", run / "scenario.resolved.toml", "-o", tmp_path / "real", *maps
    )
    assert r.exit_code == 0, r.output
    assert "Savitzky-Golay" in r.output
    b = read_dataset(tmp_path / "real" / "trajectory.nc")
    np.testing.assert_allclose(b["output_error"].values, ds["output_error"].values, rtol=0, atol=1e-9)
    vel_error = np.abs(b["x"].values[:, :, 2:] - ds["x"].values[:, :, 2:])
    assert np.nanmax(vel_error) > 0  # filtered, not copied
    quats = quaternions(b["attitude"].values)
    assert np.allclose(np.linalg.norm(quats, axis=-1), 1.0)


def test_an_existing_output_needs_overwrite_and_ch2_errors_are_labelled(runs, tmp_path):
    from rosbags.rosbag2 import Reader

    run = runs["ch2-uav-ugv"]
    target = tmp_path / "bag"
    assert invoke("export", run, "--format", "rosbag2", "-o", target).exit_code == 0
    again = invoke("export", run, "--format", "rosbag2", "-o", target)
    assert again.exit_code == 2 and "--overwrite" in again.output
    assert invoke("export", run, "--format", "rosbag2", "-o", target, "--overwrite").exit_code == 0
    assert sorted(p.name for p in target.iterdir()) == ["bag.mcap", "metadata.yaml"]
    (target / "notes.txt").write_text("mine")  # not an export's: --overwrite refuses to delete it
    refused = invoke("export", run, "--format", "rosbag2", "-o", target, "--overwrite")
    assert refused.exit_code == 2 and "would delete notes.txt" in refused.output
    assert (target / "notes.txt").read_text() == "mine" and (target / "bag.mcap").is_file()
    ds = read_dataset(run / "trajectory.nc")
    with Reader(target) as reader:
        (conn,) = [c for c in reader.connections if c.topic == "/formation_error"]
        _, _, raw = next(reader.messages(connections=[conn]))
        msg = typestore().deserialize_cdr(raw, conn.msgtype)
    assert [d.label for d in msg.layout.dim] == ["agent", "e_x,e_y,e_theta"]
    np.testing.assert_array_equal(msg.data.reshape(-1, 3)[1:], ds["tracking_error"].values[0, 1:])
    assert not list(tmp_path.glob(".*"))
