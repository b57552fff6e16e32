"""A run as one MCAP file that Foxglove opens directly (written with the ``mcap`` package).

Channels:

* ``/scene``: ``foxglove.SceneUpdate`` (JSON), one per saved time: an entity per vehicle (a sphere, its name
  as text), ``desired`` (where each follower should be: chapter 4's ``y_0 + C h_i``, chapter 2's references)
  and ``links`` (a line per link that was up at that instant, from ``link_state``);
* ``/signals``: ``formationkit.Signals`` (JSON), the scalar signals for Foxglove's plots: per agent the formation
  error's components and norm (message paths such as ``/signals.formation_error_norm.agent1``);
* ``/agentI/pose``, ``/agentI/odom``, ``/formation_error``: the ROS 2 messages of :mod:`formationkit.lab.ros`
  (CDR with ``ros2msg`` schemas), so that the file is a flight log ``formationkit import`` reads too.

The JSON schemas are written here for the fields used (Foxglove picks its panels by the schema's name,
``foxglove.SceneUpdate``); the messages follow Foxglove's published message schemas.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .ros import (
    FLOAT64_ARRAY,
    ODOMETRY,
    POSE,
    WORLD_FRAME,
    body_velocities,
    error_message,
    odometry_message,
    pose_message,
    quaternions,
    typestore,
)
from .tracks import Tracks, agent_name

__all__ = ["SCENE_SCHEMA", "SIGNALS_SCHEMA", "scene_update", "write_mcap"]


def _obj(props: dict, required: tuple[str, ...] = ()) -> dict:
    out = {"type": "object", "properties": props}
    if required:
        out["required"] = list(required)
    return out


_NUM = {"type": "number"}
_TIME = _obj({"sec": {"type": "integer"}, "nsec": {"type": "integer"}}, ("sec", "nsec"))
_VEC = _obj({"x": _NUM, "y": _NUM, "z": _NUM}, ("x", "y", "z"))
_QUAT = _obj({"x": _NUM, "y": _NUM, "z": _NUM, "w": _NUM}, ("x", "y", "z", "w"))
_POSE = _obj({"position": _VEC, "orientation": _QUAT}, ("position", "orientation"))
_COLOR = _obj({"r": _NUM, "g": _NUM, "b": _NUM, "a": _NUM}, ("r", "g", "b", "a"))
_ARRAY = {"type": "array"}
#: JSON schema of the ``foxglove.SceneUpdate`` messages written (the fields used).
SCENE_SCHEMA = {
    "title": "foxglove.SceneUpdate",
    "description": "An update to the entities displayed in a 3D scene",
    **_obj(
        {
            "deletions": _ARRAY,
            "entities": {
                "type": "array",
                "items": _obj(
                    {
                        "timestamp": _TIME,
                        "frame_id": {"type": "string"},
                        "id": {"type": "string"},
                        "lifetime": _TIME,
                        "frame_locked": {"type": "boolean"},
                        "metadata": _ARRAY,
                        "spheres": {"type": "array", "items": _obj({"pose": _POSE, "size": _VEC, "color": _COLOR})},
                        "lines": {
                            "type": "array",
                            "items": _obj(
                                {
                                    "type": {"type": "integer"},
                                    "pose": _POSE,
                                    "thickness": _NUM,
                                    "scale_invariant": {"type": "boolean"},
                                    "points": {"type": "array", "items": _VEC},
                                    "color": _COLOR,
                                    "colors": _ARRAY,
                                    "indices": _ARRAY,
                                }
                            ),
                        },
                        "texts": {
                            "type": "array",
                            "items": _obj(
                                {
                                    "pose": _POSE,
                                    "billboard": {"type": "boolean"},
                                    "font_size": _NUM,
                                    "scale_invariant": {"type": "boolean"},
                                    "color": _COLOR,
                                    "text": {"type": "string"},
                                }
                            ),
                        },
                    }
                ),
            },
        }
    ),
}
#: JSON schema of the ``/signals`` messages.
SIGNALS_SCHEMA = {
    "title": "formationkit.Signals",
    "description": "A run's scalar signals at one saved time: the formation error per agent and component, its norm",
    **_obj(
        {
            "timestamp": _TIME,
            "time": _NUM,
            "formation_error": {"type": "object", "additionalProperties": {"type": "object"}},
            "formation_error_norm": {"type": "object", "additionalProperties": _NUM},
        }
    ),
}
_IDENTITY = {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}
_VEHICLE = {"r": 0.12, "g": 0.47, "b": 0.71, "a": 1.0}
_LEADER = {"r": 0.84, "g": 0.15, "b": 0.16, "a": 1.0}
_DESIRED = {"r": 0.17, "g": 0.63, "b": 0.17, "a": 0.5}
_LINK = {"r": 0.5, "g": 0.5, "b": 0.5, "a": 0.8}


def _time(t: float) -> dict:
    ns = round(float(t) * 1e9)
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def _vec(p: np.ndarray) -> dict:
    return {"x": float(p[0]), "y": float(p[1]), "z": float(p[2])}


def scene_update(tracks: Tracks, k: int, quats: np.ndarray, size: float) -> dict:
    """The ``foxglove.SceneUpdate`` of saved time ``k``: vehicles, desired formation, links up at that instant.

    Parameters
    ----------
    tracks : Tracks
    k : int
        Index of the saved time.
    quats : (T, N+1, 4) array
        The nodes' orientations (:func:`~formationkit.lab.ros.quaternions`).
    size : float
        Diameter [m] of a vehicle's sphere.
    """
    stamp = _time(tracks.times[k])
    common = {"timestamp": stamp, "frame_id": WORLD_FRAME, "lifetime": {"sec": 0, "nsec": 0}, "frame_locked": False}
    entities = []
    pos = tracks.positions[k]
    diameter = {"x": size, "y": size, "z": size}
    for a in range(tracks.n_nodes):
        q = quats[k, a]
        pose = {"position": _vec(pos[a]), "orientation": dict(zip("xyzw", map(float, q)))}
        label = {"position": _vec(pos[a] + [0.0, 0.0, size]), "orientation": _IDENTITY}
        entities.append(
            {
                **common,
                "id": agent_name(a),
                "metadata": [{"key": "kind", "value": tracks.kinds[a]}],
                "spheres": [{"pose": pose, "size": diameter, "color": _LEADER if a == 0 else _VEHICLE}],
                "texts": [
                    {
                        "pose": label,
                        "billboard": True,
                        "font_size": 14.0,
                        "scale_invariant": True,
                        "color": _LEADER if a == 0 else _VEHICLE,
                        "text": agent_name(a),
                    }
                ],
            }
        )
    desired = tracks.desired[k, 1:]
    shown = desired[np.all(np.isfinite(desired), axis=1)]
    entities.append(
        {
            **common,
            "id": "desired",
            "metadata": [],
            "spheres": [
                {"pose": {"position": _vec(p), "orientation": _IDENTITY}, "size": diameter, "color": _DESIRED}
                for p in shown
            ],
        }
    )
    points = []
    if tracks.link_state is not None:
        up = (tracks.link_state[k] & 1).astype(bool)
        for s, d in zip(tracks.link_source[up], tracks.link_target[up]):
            points += [_vec(pos[s]), _vec(pos[d])]
    entities.append(
        {
            **common,
            "id": "links",
            "metadata": [],
            "lines": [
                {
                    "type": 2,  # LINE_LIST: one segment per pair of points
                    "pose": {"position": {"x": 0.0, "y": 0.0, "z": 0.0}, "orientation": _IDENTITY},
                    "thickness": 2.0,
                    "scale_invariant": True,
                    "points": points,
                    "color": _LINK,
                    "colors": [],
                    "indices": [],
                }
            ],
        }
    )
    return {"deletions": [], "entities": entities}


def _signals(tracks: Tracks, k: int) -> dict:
    err = tracks.formation_error
    out = {"timestamp": _time(tracks.times[k]), "time": float(tracks.times[k])}
    if err is not None:
        out["formation_error"] = {
            agent_name(a): {lab: float(v) for lab, v in zip(tracks.error_labels, err[k, a])}
            for a in range(tracks.n_nodes)
            if np.all(np.isfinite(err[k, a]))
        }
        out["formation_error_norm"] = {
            agent_name(a): float(np.linalg.norm(err[k, a]))
            for a in range(tracks.n_nodes)
            if np.all(np.isfinite(err[k, a]))
        }
    return out


def write_mcap(tracks: Tracks, path: Path, size: float = 0.2) -> dict:
    """Write the MCAP file ``path`` (see the module docstring).

    Parameters
    ----------
    tracks : Tracks
    path : pathlib.Path
        The file (a temporary one: the caller renames it into place).
    size : float
        Diameter [m] of a vehicle's sphere in the scene.

    Returns
    -------
    dict
        ``{topic: message count}``.
    """
    from mcap.writer import CompressionType, Writer

    ts = typestore()
    quats = quaternions(tracks.euler)
    vb = body_velocities(quats, tracks.velocities)
    counts: dict[str, int] = {}
    with open(path, "wb") as stream:
        writer = Writer(stream, compression=CompressionType.ZSTD)
        writer.start(profile="", library="formationkit")

        def ros_channel(topic: str, msgtype: str) -> int:
            schema = writer.register_schema(
                name=msgtype, encoding="ros2msg", data=ts.generate_msgdef(msgtype, ros_version=2)[0].encode()
            )
            return writer.register_channel(topic=topic, message_encoding="cdr", schema_id=schema)

        def json_channel(topic: str, schema: dict) -> int:
            sid = writer.register_schema(name=schema["title"], encoding="jsonschema", data=json.dumps(schema).encode())
            return writer.register_channel(topic=topic, message_encoding="json", schema_id=sid)

        scene = json_channel("/scene", SCENE_SCHEMA)
        signals = json_channel("/signals", SIGNALS_SCHEMA)
        agents = {
            a: (ros_channel(f"/{agent_name(a)}/pose", POSE), ros_channel(f"/{agent_name(a)}/odom", ODOMETRY))
            for a in range(tracks.n_nodes)
        }
        err = ros_channel("/formation_error", FLOAT64_ARRAY) if tracks.formation_error is not None else None

        def add(channel: int, ns: int, data: bytes) -> None:
            writer.add_message(channel_id=channel, log_time=ns, publish_time=ns, data=data)

        for k, t in enumerate(tracks.times):
            ns = round(float(t) * 1e9)
            add(scene, ns, json.dumps(scene_update(tracks, k, quats, size), allow_nan=False).encode())
            add(signals, ns, json.dumps(_signals(tracks, k), allow_nan=False).encode())
            for a, (c_pose, c_odom) in agents.items():
                p, q = tracks.positions[k, a], quats[k, a]
                add(c_pose, ns, ts.serialize_cdr(pose_message(t, p, q), POSE))
                add(c_odom, ns, ts.serialize_cdr(odometry_message(t, p, q, vb[k, a], agent_name(a)), ODOMETRY))
            if err is not None:
                msg = error_message(tracks.formation_error[k], tracks.error_labels)
                add(err, ns, ts.serialize_cdr(msg, FLOAT64_ARRAY))
        writer.finish()
    T = tracks.times.size
    counts = {"/scene": T, "/signals": T}
    for a in agents:
        counts[f"/{agent_name(a)}/pose"] = counts[f"/{agent_name(a)}/odom"] = T
    if err is not None:
        counts["/formation_error"] = T
    return counts
