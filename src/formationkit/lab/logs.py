"""A flight log read into per-source samples: a ROS 2 bag, an MCAP file or a CSV table.

Sources and what they give:

* a topic of ``geometry_msgs/msg/PoseStamped`` (position, orientation) or ``nav_msgs/msg/Odometry`` (also the
  velocity: its twist, in the ``child_frame_id`` body frame (REP 105), rotated into the world frame), named by
  the topic (``/cf3/pose``);
* each ``child_frame_id`` of ``tf2_msgs/msg/TFMessage`` on ``/tf`` (a transform from the world frame), named
  by the frame (``cf3``);
* each value of the ``agent`` column of a CSV ``t, agent, x, y, z[, yaw]`` (seconds, metres, radians).

Bags are read with ``rosbags`` (directories with ``metadata.yaml``, ``sqlite3`` or ``mcap`` storage); an MCAP file
with ``mcap``'s reader, its ROS 2 (CDR) channels deserialized by ``rosbags``' type store.  Times are the
messages' header stamps.  Every problem is one :class:`~formationkit.errors.FormationError` naming the file and
the topic.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import FormationError
from .ros import ODOMETRY, POSE, TF, typestore, world_velocities

__all__ = ["POSE_TYPES", "Samples", "LogContents", "read_log", "check_samples"]

#: Message types a source can be read from.
POSE_TYPES = (POSE, ODOMETRY, TF)


@dataclass(frozen=True)
class Samples:
    """One source's samples, in the order of the log.

    Attributes
    ----------
    source : str
        Topic, tf frame or CSV agent.
    msgtype : str
        The message type (``csv`` for a CSV table).
    t : (K,) array
        Header stamps [s], from the log's earliest stamp (:attr:`LogContents.start_ns`; a CSV's own times).
    position : (K, 3) array
        [m], in the world frame.
    orientation : (K, 4) array
        Unit quaternions ``(x, y, z, w)``.
    velocity : (K, 3) array or None
        World velocity [m/s] (Odometry only).
    """

    source: str
    msgtype: str
    t: np.ndarray
    position: np.ndarray
    orientation: np.ndarray
    velocity: np.ndarray | None


@dataclass(frozen=True)
class LogContents:
    """What a log holds.

    Attributes
    ----------
    path : pathlib.Path
    sources : dict
        ``{source: Samples}`` of every source of a readable type (empty ones included: ``t`` of size 0).
    others : dict
        ``{topic: message type}`` of the topics of other types.
    start_ns : int
        The earliest header stamp of the log's pose sources [ns] (0 for a CSV): the samples' time origin, kept in
        integer nanoseconds so that stamps of the Unix epoch lose no precision.
    """

    path: Path
    sources: dict[str, Samples]
    others: dict[str, str]
    start_ns: int = 0


class _Collector:
    """Samples of one source, appended message by message."""

    def __init__(self, source: str, msgtype: str) -> None:
        self.source, self.msgtype = source, msgtype
        self.t: list[int] = []
        self.p: list[tuple] = []
        self.q: list[tuple] = []
        self.v: list[tuple] = []

    def add(self, t: int, p, q, v=None) -> None:
        self.t.append(t)
        self.p.append((p.x, p.y, p.z))
        self.q.append((q.x, q.y, q.z, q.w))
        if v is not None:
            self.v.append((v.x, v.y, v.z))

    def samples(self, start_ns: int) -> Samples:
        q = np.array(self.q, dtype=float).reshape(-1, 4)
        vel = None
        if self.msgtype == ODOMETRY:
            vb = np.array(self.v, dtype=float).reshape(-1, 3)
            vel = world_velocities(q, vb) if len(vb) else vb
        return Samples(
            self.source,
            self.msgtype,
            (np.array(self.t, dtype=np.int64) - start_ns) * 1e-9,
            np.array(self.p, dtype=float).reshape(-1, 3),
            q,
            vel,
        )


def _stamp(header) -> int:
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


def _add_message(collectors: dict, topic: str, msgtype: str, msg) -> None:
    if msgtype == POSE:
        collectors.setdefault(topic, _Collector(topic, POSE)).add(
            _stamp(msg.header), msg.pose.position, msg.pose.orientation
        )
    elif msgtype == ODOMETRY:
        pose, twist = msg.pose.pose, msg.twist.twist
        collectors.setdefault(topic, _Collector(topic, ODOMETRY)).add(
            _stamp(msg.header), pose.position, pose.orientation, twist.linear
        )
    elif msgtype == TF:
        for tf in msg.transforms:
            frame = tf.child_frame_id.lstrip("/")
            tr = tf.transform
            collectors.setdefault(frame, _Collector(frame, TF)).add(_stamp(tf.header), tr.translation, tr.rotation)


def _read_bag(path: Path) -> tuple[dict, dict]:
    from rosbags.rosbag2 import Reader

    ts = typestore()
    collectors: dict[str, _Collector] = {}
    others: dict[str, str] = {}
    with Reader(path) as reader:
        for conn in reader.connections:
            if conn.msgtype in (POSE, ODOMETRY):
                collectors.setdefault(conn.topic, _Collector(conn.topic, conn.msgtype))
            elif conn.msgtype != TF:
                others[conn.topic] = conn.msgtype
        wanted = [c for c in reader.connections if c.msgtype in POSE_TYPES]
        for conn, _, raw in reader.messages(connections=wanted):
            _add_message(collectors, conn.topic, conn.msgtype, ts.deserialize_cdr(raw, conn.msgtype))
    return collectors, others


def _read_mcap(path: Path) -> tuple[dict, dict]:
    from mcap.reader import make_reader

    ts = typestore()
    collectors: dict[str, _Collector] = {}
    others: dict[str, str] = {}
    with open(path, "rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        if summary is not None:
            for channel in summary.channels.values():
                schema = summary.schemas.get(channel.schema_id)
                name = schema.name if schema is not None else ""
                if channel.message_encoding == "cdr" and name in (POSE, ODOMETRY):
                    collectors.setdefault(channel.topic, _Collector(channel.topic, name))
                elif not (channel.message_encoding == "cdr" and name == TF):
                    others[channel.topic] = f"{name or 'no schema'} ({channel.message_encoding})"
        for schema, channel, message in reader.iter_messages():
            name = schema.name if schema is not None else ""
            if channel.message_encoding == "cdr" and name in POSE_TYPES:
                _add_message(collectors, channel.topic, name, ts.deserialize_cdr(message.data, name))
            elif channel.topic not in others and channel.topic not in collectors:
                others[channel.topic] = f"{name or 'no schema'} ({channel.message_encoding})"
    return collectors, others


def _read_csv(path: Path) -> tuple[dict, dict]:
    import pandas as pd

    try:
        table = pd.read_csv(path, dtype={"agent": str})
    except (ValueError, pd.errors.ParserError, UnicodeDecodeError) as exc:
        raise FormationError(f"{path}: not a CSV table t, agent, x, y, z[, yaw] ({exc})") from None
    table.columns = [str(c).strip() for c in table.columns]
    missing = [c for c in ("t", "agent", "x", "y", "z") if c not in table.columns]
    if missing:
        raise FormationError(
            f"{path}: columns {', '.join(missing)} missing; expected a CSV with columns t, agent, x, y, z[, yaw] "
            f"(found {', '.join(table.columns)})"
        )
    cols = ["t", "x", "y", "z"] + (["yaw"] if "yaw" in table.columns else [])
    numbers = table[cols].apply(pd.to_numeric, errors="coerce")
    bad = numbers.isna().any(axis=1) | table["agent"].isna()
    if bad.any():
        row = int(np.flatnonzero(bad.to_numpy())[0])
        raise FormationError(
            f"{path}: line {row + 2}: expected numbers t, x, y, z[, yaw] and an agent, got {table.iloc[row].to_dict()}"
        )
    from scipy.spatial.transform import Rotation

    sources = {}
    for agent, rows in table.groupby("agent", sort=False):
        key = str(agent).strip()
        n = numbers.loc[rows.index]
        yaw = n["yaw"].to_numpy() if "yaw" in n else np.zeros(len(n))
        q = Rotation.from_euler("z", yaw[:, None]).as_quat().reshape(-1, 4)
        sources[key] = Samples(key, "csv", n["t"].to_numpy(float), n[["x", "y", "z"]].to_numpy(float), q, None)
    return sources, {}


def read_log(path: str | Path) -> LogContents:
    """Read every pose source of the log at ``path`` (see the module docstring).

    Parameters
    ----------
    path : str or Path
        A bag directory (with ``metadata.yaml``), an ``.mcap`` file or a ``.csv`` file.

    Raises
    ------
    FormationError
        The path is missing or of no known kind, or the file is truncated or corrupt (the reader's message
        is given).
    """
    path = Path(path)
    if not path.exists():
        raise FormationError(f"{path}: no such flight log")
    if path.is_dir():
        if not (path / "metadata.yaml").is_file():
            raise FormationError(f"{path}: a directory without metadata.yaml is not a ROS 2 bag")
        kind, reader = "ROS 2 bag", _read_bag
    elif path.suffix.lower() == ".mcap":
        kind, reader = "MCAP file", _read_mcap
    elif path.suffix.lower() == ".csv":
        kind, reader = "CSV table", _read_csv
    else:
        raise FormationError(
            f"{path}: not a flight log formationkit reads: expected a ROS 2 bag directory, an .mcap or a .csv file"
        )
    try:
        found, others = reader(path)
    except FormationError:
        raise
    except Exception as exc:  # each reader's own errors: truncated, corrupt, undecodable messages
        raise FormationError(f"{path}: cannot be read as a {kind}: {type(exc).__name__}: {exc}") from None
    firsts = [v.t[0] for v in found.values() if isinstance(v, _Collector) and v.t]
    start = min(firsts) if firsts else 0
    sources = {k: (v.samples(start) if isinstance(v, _Collector) else v) for k, v in found.items()}
    return LogContents(path, sources, others, start)


def check_samples(log: Path, s: Samples) -> None:
    """Refuse an empty source, one with non-finite values or one whose time goes backwards.

    Parameters
    ----------
    log : pathlib.Path
        The log, for the message.
    s : Samples
    """
    where = f"{log}: {s.source} ({s.msgtype})"
    if s.t.size == 0:
        raise FormationError(f"{where}: no messages (an empty topic)")
    if s.t.size < 2:
        raise FormationError(f"{where}: one message; at least two are needed to resample it")
    back = np.flatnonzero(np.diff(s.t) < 0)
    if back.size:
        k = int(back[0])
        raise FormationError(
            f"{where}: time goes backwards at message {k + 1}: stamp {s.t[k + 1]:.9f} s after {s.t[k]:.9f} s"
        )
    values = [s.t, s.position, s.orientation] + ([s.velocity] if s.velocity is not None else [])
    if not all(np.all(np.isfinite(v)) for v in values):
        raise FormationError(f"{where}: non-finite values (NaN or infinity) in the messages")
