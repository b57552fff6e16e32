"""Bad flight logs get one clear error (exit 2) naming the file and the topic, and leave nothing behind
(``formationkit import``, issue 23); the ROS formats without ``formationkit[ros]`` name the install command.

The logs are made here (no simulation): a synthetic fleet of ``ch4-ex2``'s 7 nodes over 1 s.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from formationkit.cli import app

pytest.importorskip("rosbags", reason="formationkit[ros] is not installed")
pytest.importorskip("mcap", reason="formationkit[ros] is not installed")

from formationkit.lab.foxglove import write_mcap
from formationkit.lab.ros import ODOMETRY, body_velocities, odometry_message, quaternions, typestore
from formationkit.lab.rosbag import write_rosbag
from formationkit.lab.tracks import Tracks

runner = CliRunner()
N_NODES = 7
SCENARIO = ("--scenario", "ch4-ex2", "--set", "simulation.t_end=1")


def invoke(*args):
    result = runner.invoke(app, [str(a) for a in args])
    if result.exception is not None and not isinstance(result.exception, SystemExit):
        raise result.exception
    return result


def fleet(t_end: float = 1.0, step: float = 0.01) -> Tracks:
    t = np.arange(0.0, t_end + step / 2, step)
    T = t.size
    a = np.arange(N_NODES)
    pos = np.stack([np.cos(0.3 * t[:, None] + a), np.sin(0.3 * t[:, None] + a), 1.0 + 0.0 * t[:, None] + 0 * a], axis=2)
    vel = np.gradient(pos, t, axis=0)
    euler = np.zeros((T, N_NODES, 3))
    return Tracks(
        run=Path("synthetic"),
        mission="tvf",
        scenario="ch4-ex2",
        times=t,
        kinds=("quadrotor",) * N_NODES,
        positions=pos,
        velocities=vel,
        euler=euler,
        body_velocity=None,
        formation_error=np.zeros((T, N_NODES, 2)),
        error_labels=("X", "Y"),
        desired=pos.copy(),
        link_source=np.zeros(0, int),
        link_target=np.zeros(0, int),
        link_state=None,
    )


def refused(tmp_path: Path, log: Path, *extra, scenario=SCENARIO) -> str:
    """Import ``log``; assert exit 2 and that nothing was left; return the message (one line)."""
    target = tmp_path / "out" / "real"
    r = invoke("import", log, *scenario, "-o", target, *extra)
    assert r.exit_code == 2, r.output
    assert not target.exists()
    assert not list((tmp_path / "out").glob(".*")) if (tmp_path / "out").exists() else True
    return " ".join(r.output.split())


@pytest.fixture(scope="module")
def bag(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("logs") / "bag"
    write_rosbag(fleet(), path)
    return path


def test_a_good_log_is_imported(bag, tmp_path):
    r = invoke("import", bag, *SCENARIO, "-o", tmp_path / "real")
    assert r.exit_code == 0, r.output
    assert "unmapped: /agent0/pose" in " ".join(r.output.split())


def test_missing_topic(bag, tmp_path):
    msg = refused(tmp_path, bag, "--map", "/cf9/pose=0")
    assert f"{bag}" in msg and "/cf9/pose" in msg and "not in the log" in msg


def test_empty_topic(tmp_path):
    from rosbags.rosbag2 import Writer

    tracks = fleet()
    ts = typestore()
    quats = quaternions(tracks.euler)
    vb = body_velocities(quats, tracks.velocities)
    path = tmp_path / "empty"
    with Writer(path, version=9) as writer:
        conns = [writer.add_connection(f"/agent{a}/odom", ODOMETRY, typestore=ts) for a in range(N_NODES)]
        for k, t in enumerate(tracks.times):
            for a in range(N_NODES):
                if a != 3:
                    msg = odometry_message(t, tracks.positions[k, a], quats[k, a], vb[k, a], f"agent{a}")
                    writer.write(conns[a], round(t * 1e9), ts.serialize_cdr(msg, ODOMETRY))
    msg = refused(tmp_path, path)
    assert "/agent3/odom" in msg and "no messages" in msg and str(path) in msg


def _csv(tmp_path: Path, tracks: Tracks, name="log.csv", shuffle_agent: int | None = None) -> Path:
    rows = []
    for a in range(N_NODES):
        t = tracks.times.copy()
        if a == shuffle_agent:
            t[10], t[11] = t[11], t[10]
        for k in range(t.size):
            rows.append((t[k], str(a), *tracks.positions[k, a]))
    path = tmp_path / name
    pd.DataFrame(rows, columns=["t", "agent", "x", "y", "z"]).to_csv(path, index=False)
    return path


def test_time_going_backwards(tmp_path):
    log = _csv(tmp_path, fleet(), shuffle_agent=2)
    msg = refused(tmp_path, log)
    assert str(log) in msg and "2 (csv)" in msg and "time goes backwards at message 11" in msg


def test_agent_missing_from_the_map(bag, tmp_path):
    maps = [x for a in range(N_NODES - 1) for x in ("--map", f"/agent{a}/odom={a}")]
    msg = refused(tmp_path, bag, *maps)
    assert "agents 6 of the scenario's 7 nodes are missing from the map" in msg and "/agent6/odom" in msg


def test_overlapping_maps(bag, tmp_path):
    msg = refused(tmp_path, bag, "--map", "/agent1/odom=1", "--map", "/agent1/pose=1")
    assert "overlapping map" in msg and "/agent1/odom" in msg and "/agent1/pose" in msg
    map_file = tmp_path / "map.toml"
    map_file.write_text('[map]\n"/agent1/odom" = 1\n')
    msg = refused(tmp_path, bag, "--map-file", map_file, "--map", "/agent1/odom=2")
    assert "overlapping maps" in msg and "/agent1/odom" in msg


def test_truncated_and_corrupt_files(tmp_path):
    good = tmp_path / "good.mcap"
    write_mcap(fleet(), good)
    data = good.read_bytes()
    truncated = tmp_path / "truncated.mcap"
    truncated.write_bytes(data[: len(data) // 2])
    msg = refused(tmp_path, truncated)
    assert str(truncated) in msg and ("cannot be read" in msg or "shorter than the scenario" in msg)
    corrupt = tmp_path / "corrupt.mcap"
    corrupt.write_bytes(data[:64] + bytes(range(256)) * 8 + data[64 + 2048 :])
    msg = refused(tmp_path, corrupt)
    assert str(corrupt) in msg and "cannot be read as a MCAP file" in msg
    not_a_bag = tmp_path / "bagdir"
    not_a_bag.mkdir()
    (not_a_bag / "metadata.yaml").write_text("this: [is not a bag\n")
    assert "cannot be read as a ROS 2 bag" in refused(tmp_path, not_a_bag)


def test_a_message_type_it_cannot_read(bag, tmp_path):
    maps = [x for a in range(N_NODES) for x in ("--map", f"/agent{a}/odom={a}")]
    msg = refused(tmp_path, bag, *maps[:-2], "--map", "/formation_error=6")
    assert "/formation_error (std_msgs/msg/Float64MultiArray)" in msg and "cannot read poses from" in msg


def test_a_log_shorter_than_the_scenario(bag, tmp_path):
    msg = refused(tmp_path, bag, scenario=("--scenario", "ch4-ex2", "--set", "simulation.t_end=3"))
    assert "shorter than the scenario's 0..3 s" in msg and "/agent0/odom" in msg


def test_not_a_log_and_not_a_chapter_4_scenario(bag, tmp_path):
    other = tmp_path / "log.txt"
    other.write_text("t,x\n")
    assert "not a flight log formationkit reads" in refused(tmp_path, other)
    msg = refused(tmp_path, bag, scenario=("--scenario", "ch2-uav-ugv"))
    assert "chapter-4" in msg and "uav-ugv" in msg


def test_ros_formats_without_the_extra_name_the_install_command(monkeypatch, tmp_path, bag):
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "rosbags" else real(name, *a))
    for fmt in ("rosbag2", "mcap"):
        r = invoke("export", tmp_path, "--format", fmt, "-o", tmp_path / "x")
        assert r.exit_code == 2 and "pip install 'formationkit[ros]'" in " ".join(r.output.split())
        assert not (tmp_path / "x").exists()
    msg = refused(tmp_path, bag)
    assert "pip install 'formationkit[ros]'" in msg
