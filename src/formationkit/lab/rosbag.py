"""A run as a ROS 2 bag, written with ``rosbags`` (no ROS install): the topics of :mod:`formationkit.lab.ros`.

Storage ``mcap`` by default (what ROS 2 Jazzy records), ``sqlite3`` on request; bag format version 9.
"""

from __future__ import annotations

from pathlib import Path

from .ros import (
    FLOAT64_ARRAY,
    ODOMETRY,
    POSE,
    body_velocities,
    error_message,
    odometry_message,
    pose_message,
    quaternions,
    typestore,
)
from .tracks import Tracks, agent_name

__all__ = ["STORAGES", "write_rosbag"]

#: ``--storage`` values.
STORAGES = ("mcap", "sqlite3")


def write_rosbag(tracks: Tracks, path: Path, storage: str = "mcap") -> dict:
    """Write the bag directory ``path`` (which must not exist).

    Parameters
    ----------
    tracks : Tracks
    path : pathlib.Path
    storage : str
        ``mcap`` or ``sqlite3``.

    Returns
    -------
    dict
        ``{topic: message count}``.
    """
    from rosbags.rosbag2 import StoragePlugin, Writer

    ts = typestore()
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    quats = quaternions(tracks.euler)
    vb = body_velocities(quats, tracks.velocities)
    counts: dict[str, int] = {}
    with Writer(path, version=9, storage_plugin=plugin) as writer:
        conns = {}
        for a in range(tracks.n_nodes):
            name = agent_name(a)
            conns[a] = (
                writer.add_connection(f"/{name}/pose", POSE, typestore=ts),
                writer.add_connection(f"/{name}/odom", ODOMETRY, typestore=ts),
            )
        err = None
        if tracks.formation_error is not None:
            err = writer.add_connection("/formation_error", FLOAT64_ARRAY, typestore=ts)
        for k, t in enumerate(tracks.times):
            ns = round(float(t) * 1e9)
            for a, (c_pose, c_odom) in conns.items():
                p, q = tracks.positions[k, a], quats[k, a]
                writer.write(c_pose, ns, ts.serialize_cdr(pose_message(t, p, q), POSE))
                odom = odometry_message(t, p, q, vb[k, a], agent_name(a))
                writer.write(c_odom, ns, ts.serialize_cdr(odom, ODOMETRY))
            if err is not None:
                msg = error_message(tracks.formation_error[k], tracks.error_labels)
                writer.write(err, ns, ts.serialize_cdr(msg, FLOAT64_ARRAY))
        for c_pose, c_odom in conns.values():
            counts[c_pose.topic] = counts[c_odom.topic] = tracks.times.size
        if err is not None:
            counts[err.topic] = tracks.times.size
    return counts
