"""Quadrotor fleets behind the double-integrator model of Example-2 ((4.74)-(4.77)).

Each node is a nonlinear quadrotor (2.6)-(2.9) flown by the cascade of
Fig. 2.10 in acceleration mode: the formation protocol's input ``u_i`` is the
virtual x-y acceleration of (4.77), turned into roll and pitch references by
the feedback-linearizing map (4.76); altitude and yaw are held by PID.  The
protocol sees ``x_i = [X, Y, Xd, Yd]`` (the model of Example-2,
``A = [[0, I], [0, 0]]``, ``B = [0; I]``, ``C = [I 0]``); the nonlinear vehicle
and its controllers are what is integrated.

Altitude: every vehicle tracks the mission altitude profile ``Z_r(t)``.  For
the target (the leader, node 0) it is ``Z_0(0) + int int u_{0,z}``, the z part
of its unknown input (Example-2); followers fly the same profile, i.e. they
enclose the target at its planned height (the thesis holds altitude apart by
PID without saying at which reference).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import sympy

from ..controllers.quadrotor_cascade import CascadeController, GuidanceMode
from ..errors import ScenarioError
from ..expressions import ExpressionVector, parse
from .linear import LinearAgent
from .quadrotor import N_STATES, Quadrotor

__all__ = ["QuadrotorPlant", "double_integrator_xy", "altitude_profile"]

#: Rows of the vehicle state that form the double-integrator state [X, Y, Xd, Yd].
FORMATION_ROWS = np.array([0, 1, 3, 4])


def double_integrator_xy() -> LinearAgent:
    """The x-y translational model of Example-2: ``x = [X, Y, Xd, Yd]``, ``u = [u_x, u_y]``."""
    A = np.zeros((4, 4))
    A[0, 2] = A[1, 3] = 1.0
    B = np.zeros((4, 2))
    B[2, 0] = B[3, 1] = 1.0
    return LinearAgent(A, B, np.eye(4)[:2])


def altitude_profile(z0: float, zdot0: float, accel: str | float | None, *, where: str) -> ExpressionVector:
    """``[Z_r, Zd_r, Zdd_r](t)`` with ``Zdd_r = accel(t)``, ``Z_r(0) = z0``, ``Zd_r(0) = zdot0`` (exact integrals)."""
    t, s = sympy.Symbol("t", real=True), sympy.Symbol("s", real=True)
    a = sympy.Integer(0) if accel is None else parse(accel, allowed=("t",), where=where)
    v = zdot0 + sympy.integrate(a.subs(t, s), (s, 0, t))
    z = z0 + sympy.integrate(v.subs(t, s), (s, 0, t))
    return ExpressionVector((sympy.simplify(z), sympy.simplify(v), a), ("t",))


@dataclass(frozen=True, eq=False)
class QuadrotorPlant:
    """Quadrotors with cascade controllers; the plant of :class:`~formationkit.sim.closed_loop.ClosedLoop`.

    Node state, component-major ``(24, N+1)``: rows 0-11 the vehicle
    ``[X, Y, Z, Xd, Yd, Zd, phi, theta, psi, phid, thetad, psid]``, rows 12-23
    the controller (see :mod:`formationkit.controllers.quadrotor_cascade`).

    Parameters
    ----------
    controller : CascadeController
        In acceleration mode with the feedback-linearizing attitude map (4.76).
    altitude : ExpressionVector
        ``[Z_r, Zd_r, Zdd_r](t)`` (:func:`altitude_profile`).
    """

    controller: CascadeController
    altitude: ExpressionVector
    model: LinearAgent = field(default_factory=double_integrator_xy)

    def __post_init__(self) -> None:
        if self.controller.mode is not GuidanceMode.ACCELERATION:
            raise ScenarioError("a quadrotor plant needs its cascade in acceleration mode (virtual inputs (4.77))")

    @property
    def quadrotor(self) -> Quadrotor:
        return self.controller.quadrotor

    @property
    def n_states(self) -> int:
        return N_STATES + self.controller.n_states

    def formation_state(self, X: np.ndarray) -> np.ndarray:
        return X[FORMATION_ROWS]

    def initial_state(self, vehicles: np.ndarray) -> np.ndarray:
        """Plant state ``(24, m)`` from vehicle states ``(12, m)`` (controllers at rest)."""
        return self.controller.initial_joint_state(vehicles)

    def references(self, t: float, u: np.ndarray, u0: np.ndarray | None) -> np.ndarray:
        """``(6, N+1)`` cascade references: virtual accelerations, ``Z_r``, ``psi_r = 0``, feed-forwards."""
        m = u.shape[1] + 1
        refs = np.zeros((6, m))
        refs[:2, 1:] = u
        if u0 is not None:
            refs[:2, 0] = u0
        z, zd, zdd = self.altitude(float(t))
        refs[2], refs[4], refs[5] = z, zd, zdd
        return refs

    def derivative_into(self, t: float, out: np.ndarray, X: np.ndarray, u: np.ndarray, u0: np.ndarray | None) -> None:
        out[:] = self.controller.closed_loop_derivative(t, X, self.references(t, u, u0))

    def records(self, t: float, X: np.ndarray, u: np.ndarray, u0: np.ndarray | None) -> dict[str, np.ndarray]:
        """What a run records besides the states, at one saved time (all ``(k, N+1)``)."""
        c = self.controller
        refs = self.references(t, u, u0)
        ctrl = c.control(t, X[:N_STATES], X[N_STATES:], refs)
        att_ref = ctrl.attitude_reference
        return {
            "position": X[:3],
            "altitude_error": (X[2] - refs[2])[None, :],
            "attitude": X[6:9],
            "attitude_error": X[6:9] - att_ref,
            "thrust_torques": ctrl.achieved,
            "rotor_saturated": ctrl.saturated.astype(float)[None, :],
        }
