"""A ground robot as chapter 2's leader (Remark 2.7): a unicycle (2.11)-(2.13) that tracks the mission's path.

Remark 2.7 replaces the UAV leader by a UGV "with behavior dynamics described by (2.11) and (2.12)", and
``[x_q, y_q, psi_q]`` by ``[x_ugv, y_ugv, theta_ugv]`` in (2.25)-(2.26).  The leader here is one
:class:`~formationkit.plants.unicycle.UnicyclePlant` (its state ``[x, y, theta, v, w, eta]``, its inner
loop, its friction and disturbance) driven along ``mission.path`` by the kinematic tracking law (2.24)
(the path's ``x, y`` are the reference of its controlled point, ``psi`` its heading: Table 2.1's ``psi`` is
the path's tangent), with the path's speed and turn rate as feed-forward.  The inner loop's ``v_c'`` is
the feed-forward's derivative (the feedback part's is left out: a lag the inner loop's ``K_4`` absorbs).
Before ``path_start`` it holds its start.  Its friction and disturbance take ``eta = 0.5`` (the runtime draws
one for each follower only).

It broadcasts what a leader does (:data:`~formationkit.protocols.uav_ugv.LEADER_BROADCAST`):
``[x, y, theta, x', y', theta', x'', y'', theta'']`` of its controlled point, the rates from (2.11) and
their derivatives from its accelerations (2.12): the robots' law (2.31)-(2.33) then uses ``v_ugv``,
``w_ugv``, ``theta_ugv`` in place of the quadrotor's, as Remark 2.7 says.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from ..controllers.path import PiecewisePath
from ..controllers.unicycle import TrackingGains, kinematic_command, robot_frame_error
from ..errors import ModelError
from .unicycle import UnicyclePlant, build_unicycle_plant

__all__ = ["UgvLeader", "build_path_ugv_leader"]

_PATH_GAINS = ("Kx", "Ky", "Ktheta", "Kv")


@dataclass(frozen=True, eq=False)
class UgvLeader:
    """A unicycle leader on ``path`` from ``tau = t - path_start`` (module docstring).

    Parameters
    ----------
    robot : UnicyclePlant
        The leader's body, inner loop and disturbances.
    path : PiecewisePath
        The mission's path (its ``z`` is ignored).
    path_start : float
        When the path starts [s].
    gains : TrackingGains
        Of its path-tracking law (2.24).
    """

    robot: UnicyclePlant
    path: PiecewisePath
    path_start: float = 0.0
    gains: TrackingGains = field(default_factory=TrackingGains)
    n_states = 6
    n_vehicle_states = 3
    leader_extra_inputs = 0
    vehicle_states = "x, y, theta of the controlled point c"
    accepts_acceleration_feedforward = False  # Remark 2.8 feeds a quadrotor's roll and pitch loops

    @property
    def signals(self):
        return self.robot.signals

    @property
    def smooth(self) -> bool:
        return self.robot.smooth

    def check_step(self, dt: float) -> None:
        """The inner loop's bound on the step (:meth:`UnicyclePlant.check_step`).

        Parameters
        ----------
        dt : float
            The fixed step [s].
        """
        self.robot.check_step(dt)

    def initial_state(self, vehicles: np.ndarray, eta: np.ndarray) -> np.ndarray:
        """At rest at ``vehicles (3, 1)``; the runtime draws ``eta`` for followers only, so the leader's
        friction and disturbance take ``eta = 0.5`` (the middle of U[0, 1)).

        Parameters
        ----------
        vehicles : (3, 1) array
            The leader's ``[x, y, theta]`` (``leader.x0``).
        eta : (1,) array
            NaN for the leader.

        Returns
        -------
        (6, 1) array
        """
        return self.robot.initial_state(vehicles, np.where(np.isfinite(eta), eta, 0.5))

    def formation_state(self, X: np.ndarray) -> np.ndarray:
        return X[:3]

    def command(self, t: float, X: np.ndarray) -> np.ndarray:
        """The inner loop's input ``[v_c, w_c, v_c', w_c'] (4, 1)``: (2.24) on the path's pose, with the path's
        speed and turn rate as feed-forward (zero before the path starts).

        Parameters
        ----------
        t : float
            Time [s].
        X : (6, 1) array
            The leader's state.

        Returns
        -------
        (4, 1) array
        """
        p, v, a = self.path.evaluate(t - self.path_start)
        psi = p[3]
        c, s = np.cos(psi), np.sin(psi)
        v_r = v[0] * c + v[1] * s
        vd_r = a[0] * c + a[1] * s + v[3] * (-v[0] * s + v[1] * c)
        q_r = np.array([[p[0]], [p[1]], [psi]])
        e = robot_frame_error(X[:3], q_r)
        vc = kinematic_command(e, np.array([v_r]), np.array([v[3]]), self.gains)
        return np.vstack([vc, [[vd_r]], [[a[3]]]])

    def derivative_into(self, t: float, out: np.ndarray, X: np.ndarray, u: np.ndarray) -> None:
        self.robot.derivative_into(t, out, X, self.command(t, X))

    def broadcast(self, X: np.ndarray, dX: np.ndarray) -> np.ndarray:
        """``[x, y, theta, x', y', theta', x'', y'', theta'']`` of the controlled point (module docstring).

        Parameters
        ----------
        X : (6, 1) array
            The leader's state.
        dX : (6, 1) array
            Its derivative (:meth:`derivative_into`).

        Returns
        -------
        (9,) array
        """
        d = self.robot.model.params.offset
        th = X[2, 0]
        c, s = np.cos(th), np.sin(th)
        lin, ang = dX[0, 0] * c + dX[1, 0] * s, dX[2, 0]  # (2.11) inverted: the body velocities it moves with
        dlin, dang = dX[3, 0], dX[4, 0]
        xdd = c * dlin - s * ang * lin - d * (c * ang**2 + s * dang)
        ydd = s * dlin + c * ang * lin + d * (-s * ang**2 + c * dang)
        return np.array([X[0, 0], X[1, 0], th, dX[0, 0], dX[1, 0], dX[2, 0], xdd, ydd, dang])

    def records(self, t: float, X: np.ndarray, u: np.ndarray) -> dict[str, np.ndarray]:
        return self.robot.records(t, X, self.command(t, X))


def build_path_ugv_leader(params: Mapping, context) -> UgvLeader:
    """``kind = "unicycle"`` as chapter 2's leader (Remark 2.7): the unicycle's parameters
    (:func:`~formationkit.plants.unicycle.build_unicycle_plant`) and, for its path tracking (2.24), ``Kx``,
    ``Ky``, ``Ktheta``, ``Kv`` (default: :class:`TrackingGains`'s, the thesis's L771).

    Parameters
    ----------
    params : Mapping
        The leader group's parameter table.
    context : PathContext
        The path, when it starts, the step.

    Returns
    -------
    UgvLeader

    Raises
    ------
    ModelError
        What :func:`build_unicycle_plant` or :class:`TrackingGains` rejects.
    """
    p = dict(params)
    path_gains = {k: p.pop(k) for k in _PATH_GAINS if k in p}
    try:
        gains = TrackingGains(**{k: float(v) for k, v in path_gains.items()})
    except (TypeError, ValueError) as exc:
        raise ModelError(f"the leader's path-tracking gains {path_gains}: {exc}") from None
    return UgvLeader(build_unicycle_plant(p, context), context.path, context.start, gains)
