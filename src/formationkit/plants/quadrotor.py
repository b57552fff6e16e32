"""Quadrotor groups behind the double-integrator model of Example-2 ((4.74)-(4.77)).

Each node is a nonlinear quadrotor flown by the cascade of Fig. 2.10 in
acceleration mode; its rotational model is the thesis's (2.9) or the exact
rigid body (2.6)-(2.7) (``model = "thesis"`` or ``"rigid-body"`` in the
group's quadrotor table, :func:`quadrotor_model`).  Whatever the model, the
plant exposes and records the same signals (attitude as Z-Y-X Euler angles,
the model's Euler view).  In acceleration mode the formation protocol's input ``u_i`` is the
virtual x-y acceleration of (4.77), turned into roll and pitch references by
the feedback-linearizing map (4.76); altitude and yaw are held by PID.  The
protocol sees ``x_i = [X, Y, Xd, Yd]`` (the model of Example-2,
``A = [[0, I], [0, 0]]``, ``B = [0; I]``, ``C = [I 0]``); the nonlinear vehicle
and its controllers are what is integrated.

Altitude: every vehicle of the group tracks the mission altitude profile
``Z_r(t)``.  When the group carries the leader (the target of Example-2) it
is ``Z_0(0) + int int u_{0,z}``, the z part of the leader's unknown input;
followers fly the same profile, i.e. they enclose the target at its planned
height (the thesis holds altitude apart by PID without saying at which
reference).  A quadrotor group without the leader flies ``altitude`` [m]
(an expression in ``t``), a key of its parameter table.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
import sympy

from ..controllers.path import PiecewisePath
from ..controllers.pid import PidGains
from ..controllers.quadrotor_cascade import (
    SATURATION_CLOCK_ROW,
    AttitudeMap,
    CascadeController,
    GuidanceMode,
    combined_tilt,
)
from ..dynamics.linear import LinearAgent
from ..dynamics.quadrotor import (
    N_STATES,
    QuadrotorBase,
    QuadrotorParams,
    RotationalModel,
    check_rigid_body_inertia,
    make_quadrotor,
    rotational_model,
)
from ..errors import ModelError, ScenarioError
from ..expressions import ExpressionVector, parse
from .base import FigureSpec, Reduction, Signal, SignalRole, Summary

__all__ = [
    "QuadrotorPlant",
    "double_integrator_xy",
    "altitude_profile",
    "build_quadrotor_plant",
    "path_quadrotor_plant",
    "tracking_quadrotor_plant",
    "build_path_quadrotor_plant",
    "ParticleQuadrotorPlant",
    "build_particle_quadrotor_plant",
    "quadrotor_model",
]

#: Rows of the vehicle state that form the double-integrator state [X, Y, Xd, Yd].
FORMATION_ROWS = np.array([0, 1, 3, 4])

_ANGLES = ("phi", "theta", "psi")

#: What a quadrotor group records, with the figures and metrics of Example-2.
QUADROTOR_SIGNALS = (
    Signal("position", "position X, Y, Z [m]", "m", ("X", "Y", "Z"), "xyz", role=SignalRole.POSITION),
    Signal(
        "altitude_error",
        "altitude error Z_i - Z_r",
        "m",
        figure=FigureSpec("altitude_errors", "Altitude errors $Z_i - Z_i^r$ (cf. Fig. 4.14)", "Z_i - Z_r"),
        summaries=(Summary("altitude_error_final_max", Reduction.FINAL_ABS_MAX),),
    ),
    Signal(
        "attitude",
        "Euler angles phi, theta, psi [rad]",
        "rad",
        _ANGLES,
        "angle",
        summaries=(Summary("peak_tilt_rad", Reduction.PEAK_ABS, (0, 1)),),
    ),
    Signal(
        "tilt",
        "combined tilt: the angle between the thrust axis and the vertical, acos(cos phi cos theta) [rad]",
        "rad",
        summaries=(Summary("peak_combined_tilt_rad", Reduction.PEAK_ABS),),
    ),
    Signal(
        "attitude_error",
        "attitude tracking error zeta_i - zeta_i^r [rad] (Fig. 4.16), yaw wrapped to [-pi, pi)",
        "rad",
        _ANGLES,
        "angle",
        figure=FigureSpec(
            "attitude_errors", "Attitude errors $\\zeta_i - \\zeta_i^r$ [rad] (cf. Fig. 4.16)", "\\tilde\\zeta_i"
        ),
        summaries=(Summary("attitude_error_final_max", Reduction.FINAL_ABS_MAX),),
    ),
    Signal(
        "thrust_torques",
        "achieved thrust F [N] and torques tau_phi, tau_theta, tau_psi [N m] (Fig. 4.19)",
        "N, N m",
        ("thrust", "tau_phi", "tau_theta", "tau_psi"),
        "actuator",
        figure=FigureSpec(
            "thrust_torques", "Thrust [N] and torques [N m] (cf. Fig. 4.19)", "(F, \\tau)_i", leader=True
        ),
    ),
    Signal("rotor_saturated", "1 where a rotor speed command was clipped to [omega_min, omega_max]", "1"),
    Signal(
        "rotor_saturation_time",
        "time [s] a rotor speed command has been clipped so far, integrated on the "
        "step grid (at most dt per step: never more than the time flown)",
        "s",
        summaries=(Summary("rotor_saturation_time", Reduction.FINAL_ABS_MAX),),
    ),
)

#: Keys of a quadrotor table that are not :class:`QuadrotorParams` fields.
_NOT_PARAMS = ("altitude", "model", "plant", "collision_radius")


def quadrotor_model(params: Mapping) -> QuadrotorBase:
    """The vehicle model of a quadrotor table: ``model`` (``"thesis"``, default, or ``"rigid-body"``)
    with the :class:`QuadrotorParams` overrides of the table.

    ``altitude`` and ``plant`` are read by the plant builders, not here.

    Raises
    ------
    ModelError
        Bad parameters (named: ``mass = -1.0: expected a finite number > 0 [kg]``), a rigid body
        whose inertia is not positive definite (``Ix = -1.0: the rigid body's inertia diag(Ix, Iy,
        Iz) must be positive definite ...``) or an unknown ``model``.
    """
    overrides = {k: v for k, v in params.items() if v is not None and k not in _NOT_PARAMS}
    if "Kf" in overrides:
        overrides["Kf"] = tuple(overrides["Kf"])
    model = rotational_model(params.get("model") or RotationalModel.THESIS)
    if model is RotationalModel.RIGID_BODY:  # said as the rigid body's condition, before the generic check
        check_rigid_body_inertia(*(overrides.get(k, getattr(QuadrotorParams, k)) for k in ("Ix", "Iy", "Iz")))
    return make_quadrotor(model, QuadrotorParams(**overrides))


#: The default collision radius of a quadrotor in arm lengths: the arm and a rotor of radius arm/2 at its tip.
ROTOR_SPAN = 1.5


def _radius(params: Mapping) -> float | None:
    r = params.get("collision_radius")
    return None if r is None else float(r)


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
    return ExpressionVector((_simplified(z), _simplified(v), a), ("t",))


def _simplified(e: sympy.Expr) -> sympy.Expr:
    """``sympy.simplify``, except for numbers far from 1 (|x| outside [1e-100, 1e100]), on which its exact
    rational arithmetic runs for minutes (``leader.x0`` of 1e-300 m): those stay as they are."""
    extreme = any(not 1e-100 <= abs(float(f)) <= 1e100 for f in e.atoms(sympy.Float) if f != 0)
    return e if extreme else sympy.simplify(e)


@dataclass(frozen=True, eq=False)
class QuadrotorPlant:
    """Quadrotors with cascade controllers in acceleration mode (Example-2).

    Node state, component-major ``(n + 13, m)``: rows ``0..n-1`` the vehicle model's
    own state (thesis model, ``n = 12``:
    ``[X, Y, Z, Xd, Yd, Zd, phi, theta, psi, phid, thetad, psid]``; rigid body,
    ``n = 13``: ``[X, Y, Z, Xd, Yd, Zd, q_w, q_x, q_y, q_z, p, q, r]``), then the
    13 controller rows (see :mod:`formationkit.controllers.quadrotor_cascade`;
    the last is the rotor-saturation clock).  Initial states are given in the
    12-row Euler layout for both models (:attr:`n_vehicle_states`).

    Parameters
    ----------
    controller : CascadeController
        In acceleration mode with the feedback-linearizing attitude map (4.76).
    altitude : ExpressionVector
        ``[Z_r, Zd_r, Zdd_r](t)`` (:func:`altitude_profile`).
    """

    controller: CascadeController
    altitude: ExpressionVector | None
    model: LinearAgent = field(default_factory=double_integrator_xy)
    path: PiecewisePath | None = None
    path_start: float = 0.0
    radius: float | None = None  # the scenario's collision_radius; None: :data:`ROTOR_SPAN` arms
    n_vehicle_states = N_STATES
    leader_extra_inputs = 1
    signals = QUADROTOR_SIGNALS
    vehicle_states = "X, Y, Z, Xd, Yd, Zd, phi, theta, psi and their rates"
    accepts_acceleration_feedforward = True  # on a path: Remark 2.8's term, added to the acceleration feed-forward

    def __post_init__(self) -> None:
        waypoint = self.controller.mode is GuidanceMode.WAYPOINT
        if self.path is not None and not waypoint:
            raise ModelError("a quadrotor plant on a path needs its cascade in waypoint mode")
        if not waypoint and self.altitude is None:
            raise ModelError("a quadrotor plant driven by virtual accelerations (4.77) needs its altitude profile")

    @property
    def quadrotor(self) -> QuadrotorBase:
        return self.controller.quadrotor

    @property
    def collision_radius(self) -> float:
        """The radius [m] of the sphere about the vehicle's centre that encloses it (collisions, issue 25)."""
        return float(self.radius) if self.radius is not None else ROTOR_SPAN * float(self.quadrotor.params.arm)

    @property
    def n_states(self) -> int:
        return self.controller.n_joint

    def formation_state(self, X: np.ndarray) -> np.ndarray:
        return X[FORMATION_ROWS]  # position and velocity lead every model's state

    def euler_view(self, X: np.ndarray) -> np.ndarray:
        """The vehicles' 12-row Euler view ``(12, m)`` of plant states ``X``."""
        return self.quadrotor.euler_state(X[: self.quadrotor.n])

    def initial_state(self, vehicles: np.ndarray, eta: np.ndarray) -> np.ndarray:
        """Plant state ``(n_states, m)`` from vehicle states ``(12, m)`` (Euler layout; controllers at rest)."""
        return self.controller.initial_joint_state(vehicles)

    def references(self, t: float, u: np.ndarray) -> np.ndarray:
        """Cascade references: on a path, the path's ``(12, m)`` waypoints with feed-forward at
        ``tau = t - path_start``, ``u`` added to the acceleration feed-forward; in waypoint mode without a path, ``u`` itself (the rows of
        ``ReferenceRow``: a reference particle and its rate, chapter 3); else ``(6, m)``: virtual
        accelerations ``u``, ``Z_r``, ``psi_r = 0``, the altitude feed-forwards."""
        if self.path is not None:
            refs = np.repeat(self.path.references(t - self.path_start)[:, None], u.shape[1], axis=1)
            refs[8:10] += u[:2]  # an acceleration feed-forward (Remark 2.8); zero by default
            return refs
        if self.controller.mode is GuidanceMode.WAYPOINT:
            return u  # the input is the references themselves (chapter 3)
        refs = np.zeros((6, u.shape[1]))
        refs[:2] = u
        z, zd, zdd = self.altitude(float(t))
        refs[2], refs[4], refs[5] = z, zd, zdd
        return refs

    def broadcast(self, X: np.ndarray, dX: np.ndarray) -> np.ndarray:
        """What a leading quadrotor broadcasts (Assumption 2): ``[X, Y, psi, X', Y', psi', X'', Y'', psi'']``,
        the accelerations from its model and inputs, of node column 0 (Euler view: ``psi`` and its rates)."""
        n = self.quadrotor.n
        E = self.quadrotor.euler_state(X[:n])
        dE = self.quadrotor.euler_derivative(X[:n], dX[:n])
        return np.array([E[0, 0], E[1, 0], E[8, 0], E[3, 0], E[4, 0], E[11, 0], dE[3, 0], dE[4, 0], dE[11, 0]])

    def check_step(self, dt: float) -> None:
        """Refuse a step ``dt`` [s] too large for the attitude loop (see :meth:`CascadeController.check_step`)."""
        self.controller.check_step(dt)

    def derivative_into(self, t: float, out: np.ndarray, X: np.ndarray, u: np.ndarray) -> None:
        out[:] = self.controller.closed_loop_derivative(t, X, self.references(t, u))

    def records(self, t: float, X: np.ndarray, u: np.ndarray) -> dict[str, np.ndarray]:
        return self._signals(X, self.references(t, u))

    def records_many(self, times: np.ndarray, X: np.ndarray, u: np.ndarray) -> dict[str, np.ndarray]:
        """:meth:`records` at every saved time at once: ``X (T, n_states, m)``, ``u (T, p, m)``; each ``(T, size, m)``.

        The cascade is time invariant, so the saved times enter only through the references; the
        vehicles of all times are evaluated together as ``T m`` columns, each column's arithmetic that of
        its time alone.
        """
        T, _, m = X.shape
        refs = np.stack([self.references(float(t), u[k]) for k, t in enumerate(times)])
        out = self._signals(_columns(X), _columns(refs))
        return {name: v.reshape(v.shape[0], T, m).transpose(1, 0, 2) for name, v in out.items()}

    def _signals(self, X: np.ndarray, refs: np.ndarray) -> dict[str, np.ndarray]:
        """The declared signals of plant states ``X (n_states, m)`` under cascade references ``refs``."""
        c = self.controller
        n = self.quadrotor.n
        E = self.euler_view(X)
        ctrl = c.control(math.nan, E, X[n:], refs)  # (the time: unused, the controller is time invariant)
        attitude_error = E[6:9] - ctrl.attitude_reference
        # the yaw error wrapped to [-pi, pi), as the yaw loop sees it: the rigid body's yaw is reported
        # in (-pi, pi] while a yaw reference may ramp past pi (the chapter-2 leader)
        attitude_error[2] = np.remainder(attitude_error[2] + math.pi, 2.0 * math.pi) - math.pi
        return {
            "position": X[:3],
            "altitude_error": (X[2] - refs[2])[None, :],
            "attitude": E[6:9],
            "tilt": combined_tilt(E[6], E[7])[None, :],
            "attitude_error": attitude_error,
            "thrust_torques": ctrl.achieved,
            "rotor_saturated": ctrl.saturated.astype(float)[None, :],
            "rotor_saturation_time": X[n + SATURATION_CLOCK_ROW][None, :],
        }


def _columns(A: np.ndarray) -> np.ndarray:
    """``(T, rows, m)`` as ``(rows, T m)``: time after time, each time's ``m`` columns together."""
    return A.transpose(1, 0, 2).reshape(A.shape[1], A.shape[0] * A.shape[2])


def _require_builtin_plant(params: Mapping, role: str) -> None:
    """Refuse ``plant = "rotorpy"`` where only the built-in plant exists (waypoint-mode missions)."""
    plant = params.get("plant", "formationkit")
    if plant != "formationkit":
        raise ModelError(
            f"plant = {plant!r}: {role} flies only formationkit's own model; RotorPy is offered for "
            "chapter-4 quadrotor groups; omit plant (or set plant = 'formationkit')"
        )


def path_quadrotor_plant(params: Mapping, path: PiecewisePath, start: float) -> QuadrotorPlant:
    """A quadrotor flying ``path`` (from ``tau = t - start``) in waypoint mode with feed-forward (Table 2.1).

    ``params`` as for :func:`build_quadrotor_plant` (vehicle overrides; no ``altitude``: the path has it).
    """
    if params.get("altitude") is not None:
        raise ModelError("altitude is given by the leader's path (z): omit it")
    _require_builtin_plant(params, "a chapter-2 leader on its path")
    controller = CascadeController(quadrotor_model(params), mode=GuidanceMode.WAYPOINT)
    return QuadrotorPlant(controller, None, path=path, path_start=float(start), radius=_radius(params))


@dataclass(frozen=True, eq=False)
class ParticleQuadrotorPlant:
    """Chapter 3's quadrotors: each tracks its own reference particle ``chi^r`` (3.15), steered by the law.

    The law of (3.5)-(3.13) is evaluated at the particles (spec A7) and commands their velocity,
    ``chi^r' = u``; the vehicle's cascade tracks the particle with the PD (3.16) in waypoint mode, the
    particle's velocity as feed-forward (references ``[chi^r, psi_r = 0, u_z, 0, u_x, u_y, 0, 0]``).

    State per vehicle: :attr:`tracker`'s rows (the quadrotor and its cascade), then ``chi^r (3,)`` [m].

    Attributes
    ----------
    tracker : QuadrotorPlant
        The vehicles and their cascade in waypoint mode (:func:`tracking_quadrotor_plant`).
    """

    tracker: QuadrotorPlant
    n_vehicle_states = N_STATES
    leader_extra_inputs = 0
    signals = QUADROTOR_SIGNALS

    @property
    def model(self) -> LinearAgent:
        return self.tracker.model

    @property
    def n_states(self) -> int:
        return self.tracker.n_states + 3

    @property
    def collision_radius(self) -> float:
        """The vehicles' collision radius [m] (:attr:`QuadrotorPlant.collision_radius`)."""
        return self.tracker.collision_radius

    def point(self, X: np.ndarray) -> np.ndarray:
        """The reference particles ``chi^r (3, m)`` [m]: where the law is evaluated and what it steers."""
        return X[self.tracker.n_states :]

    def formation_state(self, X: np.ndarray) -> np.ndarray:
        return self.tracker.formation_state(X[: self.tracker.n_states])

    def initial_state(self, vehicles: np.ndarray, eta: np.ndarray) -> np.ndarray:
        """The vehicles at rest with their controllers, each particle on its vehicle's position."""
        n = self.tracker.n_states
        X = np.empty((n + 3, vehicles.shape[1]))
        X[:n] = self.tracker.initial_state(vehicles, eta)
        X[n:] = X[:3]
        return X

    def references(self, X: np.ndarray, u: np.ndarray) -> np.ndarray:
        """The cascade's references ``(10, m)``: the particles, ``psi_r = 0``, and their velocity ``u`` as feed-forward."""
        refs = np.zeros((10, u.shape[1]))
        refs[:3] = self.point(X)
        refs[4] = u[2]
        refs[6:8] = u[:2]
        return refs

    def check_step(self, dt: float) -> None:
        """Refuse a step ``dt`` [s] too large for the attitude loop."""
        self.tracker.check_step(dt)

    def derivative_into(self, t: float, out: np.ndarray, X: np.ndarray, u: np.ndarray) -> None:
        """The vehicles tracking their particles, and the particles moving at ``u (3, m)`` [m/s]."""
        n = self.tracker.n_states
        self.tracker.derivative_into(t, out[:n], X[:n], self.references(X, u))
        out[n:] = u

    def records(self, t: float, X: np.ndarray, u: np.ndarray) -> dict[str, np.ndarray]:
        return self.tracker.records(t, X[: self.tracker.n_states], self.references(X, u))


def build_particle_quadrotor_plant(params: Mapping, context) -> ParticleQuadrotorPlant:
    """``kind = "quadrotor"`` in chapter 3: :class:`ParticleQuadrotorPlant` with the mission's PD and tilt limit.

    Parameters
    ----------
    params : Mapping
        Vehicle overrides as for :func:`build_quadrotor_plant` (no ``altitude``: the particles give it).
    context : PointContext
        The mission's tracking gains ``KP``, ``KD`` and ``max_tilt``.

    Returns
    -------
    ParticleQuadrotorPlant
    """
    return ParticleQuadrotorPlant(tracking_quadrotor_plant(params, context.KP, context.KD, context.max_tilt))


def build_path_quadrotor_plant(params: Mapping, context) -> QuadrotorPlant:
    """``kind = "quadrotor"`` as chapter 2's leader: :func:`path_quadrotor_plant` on the mission's path.

    Parameters
    ----------
    params : Mapping
        Vehicle overrides as for :func:`build_quadrotor_plant` (no ``altitude``: the path has it).
    context : PathContext
        The path and when it starts.

    Returns
    -------
    QuadrotorPlant
    """
    return path_quadrotor_plant(params, context.path, context.start)


def tracking_quadrotor_plant(params: Mapping, KP: float, KD: float, max_tilt: float) -> QuadrotorPlant:
    """Quadrotors tracking reference particles (3.16)-(3.17), corrected: PD ``a = K_P e + K_D e'`` on the
    position error in every axis, the thrust-direction attitude map (2.47) with a tilt limit.

    The plant's input is its references ``[X_r, Y_r, Z_r, psi_r, Zd_r, Zdd_r, Xd_r, Yd_r, Xdd_r, Ydd_r]``.
    """
    if params.get("altitude") is not None:
        raise ModelError("altitude is given by the reference particles: omit it")
    _require_builtin_plant(params, "a chapter-3 quadrotor tracking its reference particle")
    pd = {"kp": KP, "ki": 0.0, "kd": KD, "tau": 0.02}
    controller = CascadeController(
        quadrotor_model(params),
        mode=GuidanceMode.WAYPOINT,
        attitude_map=AttitudeMap.THRUST_DIRECTION,
        position=PidGains(**pd, u_min=-6.0, u_max=6.0, name="cascade.position"),
        altitude=PidGains(**pd, u_min=-6.0, u_max=8.0, name="cascade.altitude"),
        max_tilt=max_tilt,
    )
    return QuadrotorPlant(controller, None, radius=_radius(params))


def build_quadrotor_plant(params: Mapping, context) -> QuadrotorPlant:
    """``kind = "quadrotor"``: parameter overrides of :class:`QuadrotorParams`, ``model`` and ``altitude``.

    ``model = "thesis"`` (default) flies (2.9), ``"rigid-body"`` the exact rigid body
    (2.6)-(2.7) (:func:`quadrotor_model`); ``plant`` is for the registry's builder
    (``"rotorpy"``), not read here.

    The altitude profile comes from the leader's initial state and vertical
    input when the group carries the leader, else from ``params["altitude"]``.

    Raises
    ------
    ModelError
        Bad vehicle parameters (a rigid body's inertia that is not positive definite among them),
        an unknown ``model``, or no altitude reference.
    ScenarioError
        A leader state of the wrong size.
    """
    controller = CascadeController(quadrotor_model(params), mode=GuidanceMode.ACCELERATION)
    if context.leader_state is not None:
        if params.get("altitude") is not None:
            raise ModelError(
                "altitude is set by the leader's initial state and vertical input in a group that "
                "carries the leader: omit it"
            )
        x0 = context.leader_state
        if len(x0) != N_STATES:
            raise ScenarioError(
                f"leader.x0 has {len(x0)} entries: expected the {N_STATES} quadrotor states "
                "X, Y, Z, Xd, Yd, Zd, phi, theta, psi, phid, thetad, psid"
            )
        spec = context.leader_input
        vertical = spec[2] if spec is not None and len(spec) == 3 else None
        altitude = altitude_profile(float(x0[2]), float(x0[5]), vertical, where="leader.input[2]")
    elif params.get("altitude") is not None:
        z = parse(params["altitude"], allowed=("t",), where="altitude")
        t = sympy.Symbol("t", real=True)
        altitude = ExpressionVector((z, sympy.diff(z, t), sympy.diff(z, t, 2)), ("t",))
    else:
        raise ModelError(
            "a quadrotor group without the leader needs its altitude reference: set "
            "altitude = <metres, an expression in t> in its parameters"
        )
    return QuadrotorPlant(controller, altitude, radius=_radius(params))
