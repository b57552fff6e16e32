"""A virtual leader: a reference point that moves exactly along its path (the Robotino experiments, L855-863).

State ``(8, 1)``: ``[x, y, z, psi, x', y', z', psi']`` [m, rad, m/s, rad/s], whose
derivative is the path's velocity and acceleration, so the positions are the path
itself (to the integrator's accuracy).  The velocity states are not: the point rests at the path's start
until ``path_start`` and a path may start moving at once (``ch2-robotino-tvf``'s arc starts at 0.1 m/s and
0.1 rad/s), a jump that integrating the acceleration cannot make, so they stay off by the path's initial
velocity.  The broadcast therefore takes the velocities from the path (the derivative's position rows),
which makes it exact.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from ..controllers.path import PiecewisePath
from ..errors import ModelError
from .base import Signal, SignalRole

__all__ = ["VirtualLeader", "build_virtual_leader"]


@dataclass(frozen=True, eq=False)
class VirtualLeader:
    """A point on ``path`` from ``tau = t - path_start`` (before: the path's start, at rest)."""

    path: PiecewisePath
    path_start: float = 0.0
    n_states = 8
    n_vehicle_states = 8
    leader_extra_inputs = 0
    vehicle_states = "x, y, z, psi and their rates"
    accepts_acceleration_feedforward = False  # a point on its path has no attitude loops to feed
    signals = (Signal("position", "position X, Y, Z [m]", "m", ("X", "Y", "Z"), "xyz", role=SignalRole.POSITION),)

    def check_step(self, dt: float) -> None:
        """Any step: the state is the path's integral."""

    def initial_state(self, vehicles: np.ndarray, eta: np.ndarray) -> np.ndarray:
        return vehicles

    def formation_state(self, X: np.ndarray) -> np.ndarray:
        return X[[0, 1, 4, 5]]

    def derivative_into(self, t: float, out: np.ndarray, X: np.ndarray, u: np.ndarray) -> None:
        _, v, a = self.path.evaluate(t - self.path_start)
        out[:4] = v[:, None]
        out[4:] = a[:, None]

    def broadcast(self, X: np.ndarray, dX: np.ndarray) -> np.ndarray:
        """``[x, y, psi, x', y', psi', x'', y'', psi'']`` (see ``protocols/uav_ugv.LEADER_BROADCAST``): the pose
        from the state, the velocities and accelerations from the path (``dX``, :meth:`derivative_into`; the
        velocity states miss a jump of the path's velocity at its start, see the module docstring)."""
        return np.array([X[0, 0], X[1, 0], X[3, 0], dX[0, 0], dX[1, 0], dX[3, 0], dX[4, 0], dX[5, 0], dX[7, 0]])

    def records(self, t: float, X: np.ndarray, u: np.ndarray) -> dict[str, np.ndarray]:
        return {"position": X[:3]}


def build_virtual_leader(params: Mapping, context) -> VirtualLeader:
    """``kind = "virtual"`` as chapter 2's leader: a point moving exactly along the mission's path.

    Parameters
    ----------
    params : Mapping
        Must be empty: the point has no parameters.
    context : PathContext
        The path and when it starts.

    Returns
    -------
    VirtualLeader

    Raises
    ------
    ModelError
        ``params`` names any parameter.
    """
    if params:
        raise ModelError(f"{sorted(params)[0]} is not a virtual-leader parameter: a point on its path has none")
    return VirtualLeader(context.path, context.start)
