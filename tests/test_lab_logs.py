"""Flight logs that ``formationkit import`` reads (issue 23): tf frames, Unix-epoch stamps, a map file, and
sources that start at different times.  The logs are made here (no simulation)."""

from __future__ import annotations

import numpy as np
import pytest
from typer.testing import CliRunner

from formationkit.cli import app
from formationkit.io.netcdf import read_dataset

pytest.importorskip("rosbags", reason="formationkit[ros] is not installed")
pytest.importorskip("mcap", reason="formationkit[ros] is not installed")

from formationkit.lab.logs import read_log
from formationkit.lab.ros import TF, quaternions, typestore
from test_lab_bad_logs import N_NODES, SCENARIO, fleet

runner = CliRunner()
EPOCH_NS = 1_766_500_000_123_456_789  # a stamp of 2025, not a whole second


def invoke(*args):
    result = runner.invoke(app, [str(a) for a in args])
    if result.exception is not None and not isinstance(result.exception, SystemExit):
        raise result.exception
    return result


def tf_bag(path, names, lag_ns: int = 0):
    """A bag of ``/tf`` messages, one transform per node and saved time, stamped from ``EPOCH_NS``; node 1's
    transforms start ``lag_ns`` late (and so end late)."""
    from rosbags.rosbag2 import Writer

    tracks = fleet()
    ts = typestore()
    types = ts.types
    quats = quaternions(tracks.euler)
    with Writer(path, version=9) as writer:
        conn = writer.add_connection("/tf", TF, typestore=ts)
        for k, t in enumerate(tracks.times):
            transforms = []
            for a in range(N_NODES):
                ns = EPOCH_NS + round(t * 1e9) + (lag_ns if a == 1 else 0)
                p, q = tracks.positions[k, a], quats[k, a]
                transforms.append(
                    types["geometry_msgs/msg/TransformStamped"](
                        header=types["std_msgs/msg/Header"](
                            stamp=types["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9),
                            frame_id="world",
                        ),
                        child_frame_id=names[a],
                        transform=types["geometry_msgs/msg/Transform"](
                            translation=types["geometry_msgs/msg/Vector3"](x=p[0], y=p[1], z=p[2]),
                            rotation=types["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3]),
                        ),
                    )
                )
            msg = types[TF](transforms=transforms)
            writer.write(conn, EPOCH_NS + round(t * 1e9), ts.serialize_cdr(msg, TF))
    return tracks


def test_tf_frames_with_epoch_stamps_keep_their_precision(tmp_path):
    tracks = tf_bag(tmp_path / "bag", [f"agent{a}" for a in range(N_NODES)])
    contents = read_log(tmp_path / "bag")
    assert contents.start_ns == EPOCH_NS
    assert set(contents.sources) == {f"agent{a}" for a in range(N_NODES)}
    np.testing.assert_allclose(contents.sources["agent2"].t, tracks.times, rtol=0, atol=1e-12)
    r = invoke("import", tmp_path / "bag", *SCENARIO, "-o", tmp_path / "real")
    assert r.exit_code == 0, r.output
    assert "agent 3 <- agent3 (velocity by Savitzky-Golay)" in r.output
    ds = read_dataset(tmp_path / "real" / "trajectory.nc")
    np.testing.assert_allclose(ds["position"].values, tracks.positions, rtol=0, atol=1e-12)
    # the derivative filter of a slow circle: close to the true velocity (0.3 rad/s on the unit circle)
    np.testing.assert_allclose(ds["x"].values[:, :, 2:], tracks.velocities[:, :, :2], rtol=0, atol=1e-3)
    assert ds.attrs["log_start_stamp_ns"] == EPOCH_NS


def test_a_map_file_names_the_vehicles(tmp_path):
    names = [f"cf{a + 1}" for a in range(N_NODES)]
    tf_bag(tmp_path / "bag", names)
    (tmp_path / "map.toml").write_text("[map]\n" + "".join(f'"{n}" = {a}\n' for a, n in enumerate(names)))
    r = invoke("import", tmp_path / "bag", *SCENARIO, "-o", tmp_path / "real", "--map-file", tmp_path / "map.toml")
    assert r.exit_code == 0, r.output
    assert "agent 6 <- cf7" in r.output


def test_a_source_starting_late_is_refused_beyond_half_a_save_interval(tmp_path):
    tf_bag(tmp_path / "ok", [f"agent{a}" for a in range(N_NODES)], lag_ns=4_000_000)  # 4 ms < 5 ms
    assert invoke("import", tmp_path / "ok", *SCENARIO, "-o", tmp_path / "real").exit_code == 0
    tf_bag(tmp_path / "late", [f"agent{a}" for a in range(N_NODES)], lag_ns=20_000_000)
    r = invoke("import", tmp_path / "late", *SCENARIO, "-o", tmp_path / "real2")
    assert r.exit_code == 2 and "agent1 (agent 1) spans 0.020..1.020 s" in " ".join(r.output.split())
    assert not (tmp_path / "real2").exists()
