"""The ROS 2 side: the optional extra's check, the type store and the messages every ROS writer sends.

``rosbags`` (pure Python, no ROS install) serializes and deserializes ROS 2 messages (CDR) with its type store
of ROS 2 Humble; ``mcap`` reads and writes MCAP files.  Both come with ``formationkit[ros]``.

Messages per node ``agentI`` (:func:`~formationkit.lab.tracks.agent_name`), stamped with the run's time:

* ``/agentI/pose``: ``geometry_msgs/msg/PoseStamped`` in frame ``world`` (orientation from roll, pitch, yaw,
  ``R = Rz(yaw) Ry(pitch) Rx(roll)``);
* ``/agentI/odom``: ``nav_msgs/msg/Odometry``, pose in ``world``, twist in the body frame ``agentI``
  (``child_frame_id``, as REP 105 has it: the world velocity rotated by ``R^T``);
* ``/formation_error``: ``std_msgs/msg/Float64MultiArray``, row-major ``(agent, component)`` with
  ``layout.dim[0].label = "agent"`` and ``layout.dim[1].label`` the components' names joined by commas
  (``X,Y`` in chapter 4: ``y_i - y_0 - C h_i``, Definition 4.10; ``e_x,e_y,e_theta`` in chapter 2 (2.23));
  NaN at the leader.
"""

from __future__ import annotations

from functools import cache

import numpy as np

from ..errors import FormationError

__all__ = [
    "INSTALL_HINT",
    "POSE",
    "ODOMETRY",
    "TF",
    "FLOAT64_ARRAY",
    "WORLD_FRAME",
    "require_ros",
    "typestore",
    "quaternions",
    "stamp",
    "pose_message",
    "body_velocities",
    "world_velocities",
    "odometry_message",
    "error_message",
]

#: What to run when the extra is missing.
INSTALL_HINT = "pip install 'formationkit[ros]'"
POSE = "geometry_msgs/msg/PoseStamped"
ODOMETRY = "nav_msgs/msg/Odometry"
TF = "tf2_msgs/msg/TFMessage"
FLOAT64_ARRAY = "std_msgs/msg/Float64MultiArray"
#: The fixed frame of every pose.
WORLD_FRAME = "world"


def require_ros(what: str) -> None:
    """Raise a :class:`FormationError` naming the install command unless ``rosbags`` and ``mcap`` import.

    Parameters
    ----------
    what : str
        What needs them, for the message (e.g. ``"--format rosbag2"``).
    """
    import importlib.util

    missing = [m for m in ("rosbags", "mcap") if importlib.util.find_spec(m) is None]
    if missing:
        raise FormationError(
            f"{what} needs the optional packages {', '.join(missing)} (ROS 2 bags and MCAP without a ROS "
            f"install): {INSTALL_HINT}"
        )


@cache
def typestore():
    """``rosbags``' type store of ROS 2 Humble's messages."""
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_HUMBLE)


def quaternions(euler: np.ndarray) -> np.ndarray:
    """Unit quaternions ``(..., 4)`` as ``(x, y, z, w)`` of roll, pitch, yaw ``(..., 3)``: ``Rz(yaw) Ry(pitch) Rx(roll)``.

    Parameters
    ----------
    euler : (..., 3) array
    """
    from scipy.spatial.transform import Rotation

    flat = np.asarray(euler, dtype=float).reshape(-1, 3)
    q = Rotation.from_euler("ZYX", flat[:, ::-1]).as_quat()
    return q.reshape(euler.shape[:-1] + (4,))


def stamp(t: float):
    """A ``builtin_interfaces/msg/Time`` of ``t`` seconds, rounded to the nanosecond.

    Parameters
    ----------
    t : float
    """
    ns = round(float(t) * 1e9)
    return typestore().types["builtin_interfaces/msg/Time"](sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def _header(t: float, frame: str):
    return typestore().types["std_msgs/msg/Header"](stamp=stamp(t), frame_id=frame)


def _pose(p: np.ndarray, q: np.ndarray):
    types = typestore().types
    return types["geometry_msgs/msg/Pose"](
        position=types["geometry_msgs/msg/Point"](x=float(p[0]), y=float(p[1]), z=float(p[2])),
        orientation=types["geometry_msgs/msg/Quaternion"](x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3])),
    )


def pose_message(t: float, p: np.ndarray, q: np.ndarray):
    """A ``PoseStamped`` at ``t`` [s]: position ``p (3,)`` [m], orientation ``q (4,)`` (x, y, z, w) in ``world``.

    Parameters
    ----------
    t : float
    p : (3,) array
    q : (4,) array
    """
    return typestore().types[POSE](header=_header(t, WORLD_FRAME), pose=_pose(p, q))


def body_velocities(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """World velocities ``v (..., 3)`` in the body frames of orientations ``q (..., 4)``: ``R^T v``.

    Parameters
    ----------
    q : (..., 4) array
    v : (..., 3) array
    """
    from scipy.spatial.transform import Rotation

    return Rotation.from_quat(q.reshape(-1, 4)).inv().apply(v.reshape(-1, 3)).reshape(v.shape)


def world_velocities(q: np.ndarray, vb: np.ndarray) -> np.ndarray:
    """Body-frame velocities ``vb (..., 3)`` in the world frame: ``R vb`` (the inverse of :func:`body_velocities`).

    Parameters
    ----------
    q : (..., 4) array
    vb : (..., 3) array
    """
    from scipy.spatial.transform import Rotation

    return Rotation.from_quat(q.reshape(-1, 4)).apply(vb.reshape(-1, 3)).reshape(vb.shape)


def odometry_message(t: float, p: np.ndarray, q: np.ndarray, vb: np.ndarray, body: str):
    """An ``Odometry`` at ``t``: pose in ``world``, the twist ``vb (3,)`` [m/s] in the body frame.

    Parameters
    ----------
    t : float
    p : (3,) array
    q : (4,) array
    vb : (3,) array
        The velocity in the body frame (:func:`body_velocities`).
    body : str
        ``child_frame_id``, the frame of the twist.
    """
    types = typestore().types
    zeros = np.zeros(36)
    vec = types["geometry_msgs/msg/Vector3"]
    twist = types["geometry_msgs/msg/Twist"](
        linear=vec(x=float(vb[0]), y=float(vb[1]), z=float(vb[2])), angular=vec(x=0.0, y=0.0, z=0.0)
    )
    return types[ODOMETRY](
        header=_header(t, WORLD_FRAME),
        child_frame_id=body,
        pose=types["geometry_msgs/msg/PoseWithCovariance"](pose=_pose(p, q), covariance=zeros),
        twist=types["geometry_msgs/msg/TwistWithCovariance"](twist=twist, covariance=zeros),
    )


def error_message(values: np.ndarray, labels: tuple[str, ...]):
    """A ``Float64MultiArray`` of the formation error ``values (N+1, q)`` (row-major, agent by component).

    Parameters
    ----------
    values : (N+1, q) array
    labels : tuple of str
        The components' names.
    """
    types = typestore().types
    dim = types["std_msgs/msg/MultiArrayDimension"]
    n, q = values.shape
    layout = types["std_msgs/msg/MultiArrayLayout"](
        dim=[dim(label="agent", size=n, stride=n * q), dim(label=",".join(labels), size=q, stride=q)], data_offset=0
    )
    return types[FLOAT64_ARRAY](layout=layout, data=np.ascontiguousarray(values, dtype=np.float64).ravel())
