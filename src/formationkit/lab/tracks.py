"""What a run directory's vehicles did, in the form every exporter writes: world positions, velocities,
orientations and the formation error at the saved times.

Read from ``trajectory.nc`` through the run readers (:func:`formationkit.io.netcdf.read_dataset`,
:func:`formationkit.viz.positions.world_positions`).  Velocities are the recorded ones where the run has them
(chapter 4's formation state ``x = [X, Y, X', Y']`` (4.4) for quadrotors, the body velocity ``v`` of a
ground robot (2.11)); the others (a quadrotor's ``Z'``, any other agent) are the second-order central
differences of the positions (``numpy.gradient``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import FormationError
from ..io.run_directory import RunDirectory
from ..plants.registry import ground_kinds

__all__ = ["Tracks", "read_tracks", "agent_name"]


def agent_name(agent: int) -> str:
    """The name of node ``agent`` in every exported file and topic: ``agent0`` (the leader), ``agent1``, ..."""
    return f"agent{int(agent)}"


@dataclass(frozen=True)
class Tracks:
    """The vehicles of one run at its saved times.

    Attributes
    ----------
    run : pathlib.Path
        The run directory.
    mission : str
        ``attrs["mission"]`` (``tvf``, ``uav-ugv``, ``space-curve``).
    scenario : str
        ``attrs["scenario"]``.
    times : (T,) array
        Saved times [s].
    kinds : tuple of str
        Each node's vehicle kind (leader first).
    positions : (T, N+1, 3) array
        World positions [m].
    velocities : (T, N+1, 3) array
        World velocities [m/s].
    euler : (T, N+1, 3) array
        Roll, pitch, yaw [rad] (zero roll and pitch for ground robots and planar agents).
    body_velocity : (T, N+1, 2) array or None
        A ground robot's ``(v, w)`` [m/s, rad/s] (2.11); NaN for other nodes; None when no node has it.
    formation_error : (T, N+1, q) array or None
        Chapter 4's output error ``y_i - y_0 - C h_i`` (Definition 4.10), chapter 2's robot-frame tracking error
        (2.23); NaN at the leader; None for a run without one.
    error_labels : tuple of str
        Names of the formation error's components.
    desired : (T, N+1, 3) array
        Where each node should be (the leader: where it is): chapter 4's ``y_0 + C h_i`` placed around the
        leader, chapter 2's robot references; NaN where the run has none.
    link_source, link_target : (L,) int arrays
    link_state : (T, L) uint8 array or None
        The links' flags at the saved times (bit 0: up), as the channel recorded them.
    """

    run: Path
    mission: str
    scenario: str
    times: np.ndarray
    kinds: tuple[str, ...]
    positions: np.ndarray
    velocities: np.ndarray
    euler: np.ndarray
    body_velocity: np.ndarray | None
    formation_error: np.ndarray | None
    error_labels: tuple[str, ...]
    desired: np.ndarray
    link_source: np.ndarray
    link_target: np.ndarray
    link_state: np.ndarray | None

    @property
    def n_nodes(self) -> int:
        """Number of nodes, leader included."""
        return len(self.kinds)

    def is_ground(self, agent: int) -> bool:
        """True for a ground robot (exported as a pose CSV)."""
        return self.kinds[agent] in ground_kinds()


def read_tracks(run_dir: str | Path) -> Tracks:
    """The :class:`Tracks` of a run directory written by ``formationkit run`` (or ``formationkit import``).

    Raises
    ------
    FormationError
        No run directory, no ``trajectory.nc``, or fewer than two saved times.
    """
    from ..io.netcdf import read_dataset
    from ..viz.positions import desired_formation, world_positions

    run_dir = Path(run_dir)
    files = RunDirectory(run_dir)
    if not run_dir.is_dir():
        raise FormationError(f"{run_dir}: no such run directory (write one with 'formationkit run SCENARIO -o DIR')")
    if not files.trajectory.is_file():
        raise FormationError(f"{files.trajectory}: missing; {run_dir} is not a finished run directory")
    ds = read_dataset(files.trajectory)
    t = np.asarray(ds["time"].values, dtype=float)
    if t.size < 2:
        raise FormationError(f"{files.trajectory}: {t.size} saved time(s); an export needs at least two")
    pos, _ = world_positions(ds)
    T, n_nodes = pos.shape[:2]
    kinds = tuple(str(k) for k in ds["kind"].values) if "kind" in ds.coords else ("",) * n_nodes  # ("": unknown)
    vel = np.gradient(pos, t, axis=0)
    euler = np.zeros((T, n_nodes, 3))
    if "attitude" in ds:
        att = ds["attitude"].transpose("time", "agent", ...).values
        euler = np.where(np.isfinite(att), att, euler)
    body = None
    if "pose" in ds:  # chapter 2: [X, Y, psi] of the leader, [x, y, theta] of the robots
        pose = ds["pose"].transpose("time", "agent", ...).values
        grounded = ground_kinds()  # the wheeled robots of chapter 2 (2.11), the virtual leader on its path
        ground = np.array([k in grounded for k in kinds])
        euler[:, ground, 2] = pose[:, ground, 2]
    if "velocity" in ds and ds["velocity"].ndim == 3 and ds["velocity"].shape[2] == 2:
        body = ds["velocity"].transpose("time", "agent", ...).values
        for j in range(n_nodes):
            if np.all(np.isfinite(body[:, j])):
                c, s = np.cos(euler[:, j, 2]), np.sin(euler[:, j, 2])
                vel[:, j, 0], vel[:, j, 1], vel[:, j, 2] = body[:, j, 0] * c, body[:, j, 0] * s, 0.0
    if "x" in ds and "y" in ds and ds.sizes.get("component") == 2 * ds.sizes.get("output", 0):
        q = ds.sizes["output"]
        x = ds["x"].values
        if np.allclose(x[:, :, :q], ds["y"].values, equal_nan=True):  # x = [position, velocity], C = [I 0]
            vel[:, :, :q] = x[:, :, q:]
    err, labels = None, ()
    if "output_error" in ds:
        err = np.asarray(ds["output_error"].values, dtype=float)
        labels = tuple("XYZ"[k] if k < 3 else f"y{k}" for k in range(err.shape[2]))
    elif "tracking_error" in ds:
        err = ds["tracking_error"].transpose("time", "agent", ...).values
        labels = tuple(str(v) for v in ds[ds["tracking_error"].dims[2]].values)
    desired = np.full((T, n_nodes, 3), np.nan)
    desired[:, 0] = pos[:, 0]
    if "reference" in ds:  # chapter 2: the robots' references (ground plane)
        ref = ds["reference"].transpose("time", "agent", ...).values
        desired[:, 1:, :2] = ref[:, 1:, :2]
        desired[:, 1:, 2] = 0.0
    elif "output_error" in ds and "y" in ds:
        desired[:, 1:] = desired_formation(ds, pos)
    if "link_state" in ds:
        src, dst = ds["link_source"].values.astype(int), ds["link_target"].values.astype(int)
        links = ds["link_state"].values.astype(np.uint8)
    else:
        src, dst, links = np.zeros(0, int), np.zeros(0, int), None
    return Tracks(
        run=run_dir,
        mission=str(ds.attrs.get("mission", "")),
        scenario=str(ds.attrs.get("scenario", "")),
        times=t,
        kinds=kinds,
        positions=pos,
        velocities=vel,
        euler=euler,
        body_velocity=body,
        formation_error=err,
        error_labels=labels,
        desired=desired,
        link_source=src,
        link_target=dst,
        link_state=links,
    )
