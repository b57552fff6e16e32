"""Cascade flight controller of Fig. 2.10, with the feedback-linearizing map (4.76).

Outer loops (acceleration units, m/s^2 and rad/s^2, so that the gains do not
depend on the vehicle's mass and inertia):

* altitude PID (2.48) on ``Z_r - Z`` gives ``a_z``; thrust
  ``u_z = M_q (g + a_z) / (cos phi cos theta)`` (gravity compensation of
  Section 4.6);
* yaw PID on ``psi_r - psi`` (wrapped to ``(-pi, pi]``) gives
  ``u_psi = I_z a_psi``;
* horizontal motion, one of two :class:`GuidanceMode`:

  - ``WAYPOINT``: position PID (2.48) on ``e_p = (X_r - X, Y_r - Y)`` gives
    virtual accelerations ``a_xy = [Xdd_r, Ydd_r] + PID(e_p)`` (reference
    acceleration feed-forward; zero when the rows are absent);
  - ``ACCELERATION``: ``(a_x, a_y) = (u_x, u_y)`` are given, the virtual
    inputs of the double integrators (4.77) that the formation protocols
    drive.

Attitude references, one of two :class:`AttitudeMap`:

* ``THRUST_DIRECTION`` (2.47): with the unit thrust direction
  ``d = [a_x, a_y, g + a_z] / |.|``,
  ``phi_r = asin(d_x sin psi - d_y cos psi)``,
  ``theta_r = asin((d_x cos psi + d_y sin psi) / cos phi_r)``;
* ``FEEDBACK_LINEARIZATION`` (4.76): ``theta_r = atan(u_x / g)``,
  ``phi_r = atan(-u_y cos(theta_r) / g)``, with ``(u_x, u_y)`` first rotated
  into the yaw frame by ``-psi`` (the identity at the thesis's ``psi = 0``;
  for other yaw angles this keeps (4.77) exact instead of wrong).

Both maps make ``Xdd = a_x``, ``Ydd = a_y`` exactly when the attitude equals
its reference and drag is neglected.  Both turn the same desired thrust
direction ``[a_x, a_y, v]`` into angles (``v = g + a_z`` for (2.47), ``v = g``
for (4.76)), whose angle from the vertical is the *combined tilt*
``acos(cos phi cos theta)`` of the references.  That direction is clipped
first to the cone ``max_tilt - tilt_margin`` around the vertical, keeping
its azimuth (:func:`limit_tilt`: ``(a_x, a_y)`` scaled down, ``v`` kept):
``max_tilt`` bounds the vehicle's combined tilt, and the margin absorbs what
the models' coupling terms add to the attitude loop's (monotone) response.
Clipping roll and pitch apart would let the combined tilt reach
``acos(cos^2 max_tilt)`` (0.81 rad for 0.6 rad).  The cone is convex in
``(phi, theta)`` (``log cos phi + log cos theta`` is concave), so identical
roll and pitch loops with a non-negative impulse response keep an attitude that
starts inside it inside it.  Inner attitude loops on
``(phi_r - phi, theta_r - theta)`` give ``u_phi = I_x a_phi``,
``u_theta = I_y a_theta`` on the thesis model (2.9); on the rigid body the
body torques whose roll and pitch Euler-angle accelerations, through the
kinematics (2.7), are ``a_phi`` and ``a_theta``, with the yaw axis commanded
in the body frame, ``u_psi = I_z a_psi`` ("tilt first",
:meth:`~formationkit.dynamics.quadrotor.QuadrotorBase.torques`).  The
attitude loops are PD by default (``T_i = inf`` in (2.48)), tuned for real
closed-loop poles, so that the attitude's step response is monotone and the
tilt limit on the reference bounds the attitude itself (see
:data:`DEFAULT_ATTITUDE_GAINS`).  The derivative terms act on the measured rates
(``-Zd``, ``-Xd``, ``-phid``, ...), low-pass filtered, so that a jumping
reference gives no derivative kick; where a reference carries its own rate
(``Zd_r``, ``Xd_r``, ``Yd_r``, ``psid_r``) they act on the filtered rate
error (``Zd_r - Zd``, ``Xd_r - Xd``, ...) instead, still with no derivative
of the position reference, and the reference acceleration (``Zdd_r``,
``Xdd_r``, ``psidd_r``, ...) is added to the loop's saturated PID output:
with perfect inner loops the tracking error then obeys the homogeneous
``e'' + kd e' + kp e = 0`` (plus the integral) instead of being driven by
the reference's motion.  The commands go through the rotor mixer;
the forces actually achieved feed the back-calculation anti-windup and are
returned with the saturation mask.

Controller state, component-major ``(13, m)``::

    rows 0..3   position PID  [xi_x, xi_y, xf_x, xf_y]   (unused in ACCELERATION mode)
    rows 4..5   altitude PID  [xi_z, xf_z]
    rows 6..7   yaw PID       [xi_psi, xf_psi]
    rows 8..11  attitude PID  [xi_phi, xi_theta, xf_phi, xf_theta]
    row  12     saturation clock: the time [s] the mixer has clipped a rotor
                speed, integrated on the step grid with the loops (its rate
                is 1 while the mixer saturates, else 0: it grows by at most
                ``dt`` per step and never exceeds the time flown)

Vehicle models: the controller measures the *Euler view* of any
:class:`~formationkit.dynamics.quadrotor.QuadrotorBase` (angles and their
rates (2.7)) and outputs thrust and body torques ``[u_z, u_phi, u_theta,
u_psi]``, through the rotor mixer; the thesis model (2.9) and the rigid body
(2.6)-(2.7) are flown by the same law (:meth:`CascadeController.closed_loop_derivative`).

References, component-major ``(n, m)`` with ``n`` one of
:data:`REFERENCE_SIZES` ``= (4, 6, 10, 12)``; each longer layout extends the
shorter ones, and absent rows mean zero feed-forward (the row numbers are
named by :class:`ReferenceRow`)::

    rows 0..3   [X_r, Y_r, Z_r, psi_r]       [m, m, m, rad]            (n >= 4)
                ACCELERATION: [u_x, u_y, Z_r, psi_r]  [m/s^2, m/s^2, m, rad]
    rows 4..5   [Zd_r, Zdd_r]                [m/s, m/s^2]              (n >= 6)
    rows 6..9   [Xd_r, Yd_r, Xdd_r, Ydd_r]   [m/s, m/s, m/s^2, m/s^2]  (n >= 10)
    rows 10..11 [psid_r, psidd_r]            [rad/s, rad/s^2]          (n == 12)

* rows 4, 5: feed-forward of a moving altitude reference;
* rows 6..9: feed-forward of a moving horizontal reference, WAYPOINT mode
  only (ignored in ACCELERATION mode, where ``(u_x, u_y)`` already are the
  accelerations); a reference velocity turns the position loop's derivative
  term from ``-Xd`` into ``Xd_r - Xd``;
* rows 10, 11: feed-forward of a moving yaw reference (both modes), e.g. the
  ramp ``psi_r = 0.26 (tau - 4)`` of the chapter-2 leader (Table 2.1) has
  ``psid_r = 0.26 rad/s``, ``psidd_r = 0``.

Zero feed-forward rows give exactly (bit for bit) the behaviour of the
shorter layout.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from ..dynamics.quadrotor import N_STATES, Quadrotor, QuadrotorBase
from ..errors import ModelError, ScenarioError
from .pid import PidGains

__all__ = [
    "GuidanceMode",
    "ReferenceRow",
    "REFERENCE_SIZES",
    "AttitudeMap",
    "CascadeController",
    "ControlOutput",
    "attitude_reference_thrust_direction",
    "attitude_reference_feedback_linearized",
    "limit_tilt",
    "combined_tilt",
    "RK4_STABILITY_LIMIT",
    "DEFAULT_ATTITUDE_GAINS",
    "SATURATION_CLOCK_ROW",
]

#: ``dt |lambda|`` allowed for RK4: the real-axis limit is 2.785 and the
#: imaginary-axis limit 2.828; 2.5 keeps every direction of the left half
#: plane inside the stability region with a margin.
RK4_STABILITY_LIMIT = 2.5

N_CONTROLLER_STATES = 13
_POS, _ALT, _YAW, _ATT = slice(0, 4), slice(4, 6), slice(6, 8), slice(8, 12)
#: Row of the controller state that integrates the time the mixer saturated [s].
SATURATION_CLOCK_ROW = 12

#: Default roll and pitch loop (acceleration units, rad/s^2 per rad): PD with the derivative on the
#: measured rate through a filter ``tau = 0.01 s``.  The closed loop around ``phidd = a_phi`` is
#: ``phi / phi_r = kp (tau s + 1) / (tau s^3 + s^2 + (kd + kp tau) s + kp)``, with these gains
#: ``(s + 15)(s + 25)(s + 60)``: real poles, the zero at -1/tau left of them all, so a step of
#: the reference is approached from below without overshoot and the tilt limit on the reference
#: bounds the attitude.  An integral term cannot do that: around a double integrator it makes the
#: loop type 3, the error of any reference step then integrates to zero and the attitude must
#: overshoot (the former ``ki = 50`` overshot the clipped reference of ch4-ex2 by 2.3 %,
#: 0.614 rad for a 0.6 rad limit).  Nothing in the models exerts a constant torque, so the PD
#: loop has no offset to integrate away.
DEFAULT_ATTITUDE_GAINS = {"kp": 225.0, "ki": 0.0, "kd": 25.5, "tau": 0.01, "u_min": -120.0, "u_max": 120.0}


class ReferenceRow(enum.IntEnum):
    """Row of each reference signal in the ``(n, m)`` reference array (module docstring).

    ``X`` and ``Y`` hold ``X_r``, ``Y_r`` [m] in WAYPOINT mode and the virtual
    accelerations ``u_x``, ``u_y`` [m/s^2] in ACCELERATION mode.
    """

    X = 0
    Y = 1
    Z = 2
    PSI = 3
    ZD = 4
    ZDD = 5
    XD = 6
    YD = 7
    XDD = 8
    YDD = 9
    PSID = 10
    PSIDD = 11


#: Allowed numbers of reference rows: base, + altitude rates, + horizontal
#: rates, + yaw rates (each layout extends the previous one).
REFERENCE_SIZES = (4, 6, 10, 12)

_R = ReferenceRow
_XY, _XYD, _XYDD = slice(_R.X, _R.Y + 1), slice(_R.XD, _R.YD + 1), slice(_R.XDD, _R.YDD + 1)


class GuidanceMode(enum.Enum):
    """What the first two reference rows mean."""

    WAYPOINT = "waypoint"
    ACCELERATION = "acceleration"


class AttitudeMap(enum.Enum):
    """How the horizontal accelerations become roll and pitch references."""

    THRUST_DIRECTION = "2.47"
    FEEDBACK_LINEARIZATION = "4.76"


class ControlOutput(NamedTuple):
    """One evaluation of :meth:`CascadeController.control` (a tuple, fields named).

    Attributes
    ----------
    rotor_speeds : (4, m) array
        Clipped rotor speeds to apply [rad/s].
    achieved : (4, m) array
        ``[u_z, u_phi, u_theta, u_psi]`` the rotors deliver [N, N m, N m, N m].
    saturated : (m,) bool array
        Vehicles whose command had to be clipped.
    dstate : (13, m) array
        Controller-state derivative (13 rows, the saturation clock last).
    attitude_reference : (3, m) array
        ``[phi_r, theta_r, psi_r]`` [rad].
    commanded : (4, m) array
        ``[u_z, u_phi, u_theta, u_psi]`` before the mixer.
    """

    rotor_speeds: np.ndarray
    achieved: np.ndarray
    saturated: np.ndarray
    dstate: np.ndarray
    attitude_reference: np.ndarray
    commanded: np.ndarray


def attitude_reference_thrust_direction(ax, ay, az, psi, g):
    """(2.47): roll and pitch references from the desired thrust direction.

    Parameters
    ----------
    ax, ay, az : (m,) arrays
        Desired accelerations [m/s^2] (``az`` excludes gravity).
    psi : (m,) array
        Yaw [rad].
    g : float
        Gravity [m/s^2].

    Returns
    -------
    phi_r, theta_r : (m,) arrays [rad]
    """
    fz = g + az
    norm = np.sqrt(ax * ax + ay * ay + fz * fz)
    dx, dy = ax / norm, ay / norm
    c, s = np.cos(psi), np.sin(psi)
    phi_r = np.arcsin(np.clip(dx * s - dy * c, -1.0, 1.0))
    theta_r = np.arcsin(np.clip((dx * c + dy * s) / np.cos(phi_r), -1.0, 1.0))
    return phi_r, theta_r


def limit_tilt(hx, hy, v, max_tilt):
    """Clip the direction ``[h_x, h_y, v]`` to the cone of half-angle ``max_tilt`` around the vertical.

    The horizontal part is scaled by ``s = min(1, max(v, 0) tan(max_tilt) / |h|)``, ``v`` is kept:
    the azimuth ``atan2(h_y, h_x)`` is unchanged, a direction inside the cone is returned as it is
    (bit for bit), and one outside lands on its boundary, ``atan2(|s h|, v) = max_tilt``.  A
    direction at or below the horizontal (``v <= 0``, no lift to tilt) is made vertical.  Scaling is
    rotation invariant, so clipping world-frame and yaw-frame accelerations is the same.

    Parameters
    ----------
    hx, hy : (m,) arrays
        Horizontal components, e.g. the desired accelerations ``a_x``, ``a_y`` [m/s^2].
    v : float or (m,) array
        Vertical component, ``g + a_z`` for (2.47) and ``g`` for (4.76) [m/s^2].
    max_tilt : float
        Half-angle of the cone [rad], in ``(0, pi/2)``.

    Returns
    -------
    hx, hy : (m,) arrays
        The clipped horizontal components.
    """
    h = np.sqrt(hx * hx + hy * hy)
    bound = np.maximum(v, 0.0) * math.tan(max_tilt)
    outside = h > bound
    s = np.where(outside, bound / np.where(outside, h, 1.0), 1.0)
    return hx * s, hy * s


def combined_tilt(phi, theta):
    """The angle between the body z axis (the thrust axis) and the vertical [rad], of Z-Y-X Euler angles.

    ``R e_z`` has the vertical component ``cos phi cos theta`` and the horizontal magnitude
    ``sqrt(sin^2 phi + cos^2 phi sin^2 theta)`` for any yaw (2.7); their ``atan2`` is accurate
    at small angles, where ``acos(cos phi cos theta)`` is not.

    Parameters
    ----------
    phi, theta : arrays
        Roll and pitch [rad].

    Returns
    -------
    array
        The combined tilt in ``[0, pi]`` [rad].
    """
    sphi, cphi = np.sin(phi), np.cos(phi)
    sth = np.sin(theta)
    return np.arctan2(np.sqrt(sphi * sphi + (cphi * sth) ** 2), cphi * np.cos(theta))


def attitude_reference_feedback_linearized(ux, uy, psi, g):
    """(4.76): ``theta_r = atan(u_x/g)``, ``phi_r = atan(-u_y cos(theta_r)/g)``.

    ``(u_x, u_y)`` are first rotated into the yaw frame by ``-psi`` (identity
    at ``psi = 0``, the thesis's case), so that (4.77) ``Xdd = u_x``,
    ``Ydd = u_y`` holds for any yaw.

    Parameters
    ----------
    ux, uy : (m,) arrays
        Virtual accelerations (4.77) [m/s^2].
    psi : (m,) array
        Yaw [rad].
    g : float

    Returns
    -------
    phi_r, theta_r : (m,) arrays [rad]
    """
    c, s = np.cos(psi), np.sin(psi)
    uxb = c * ux + s * uy
    uyb = c * uy - s * ux
    theta_r = np.arctan(uxb / g)
    phi_r = np.arctan(-uyb * np.cos(theta_r) / g)
    return phi_r, theta_r


def _loop_matrix(gains: PidGains) -> np.ndarray:
    """Linearized PID loop around a double integrator, D on the filtered measured rate.

    State ``[e_int plant position, velocity, xi, xf]`` with zero reference.
    """
    kp, ki, kd, tau = gains.kp, gains.ki, gains.kd, gains.tau
    if tau > 0.0:
        return np.array(
            [[0.0, 1.0, 0.0, 0.0], [-kp, 0.0, ki, kd], [-1.0, 0.0, 0.0, 0.0], [0.0, -1.0 / tau, 0.0, -1.0 / tau]]
        )
    return np.array([[0.0, 1.0, 0.0], [-kp, -kd, ki], [-1.0, 0.0, 0.0]])


@dataclass(frozen=True, eq=False)
class CascadeController:
    """Cascade PID flight controller (Fig. 2.10, (2.47)-(2.48), (4.76)), batched over vehicles.

    Parameters
    ----------
    quadrotor : QuadrotorBase
        The vehicle model (:class:`~formationkit.dynamics.quadrotor.Quadrotor`, the thesis's (2.9),
        or :class:`~formationkit.dynamics.quadrotor.RigidBodyQuadrotor`); its mass, inertia,
        gravity and rotor limits are used, and it is what :meth:`closed_loop_derivative` integrates.
    mode : GuidanceMode
        ``WAYPOINT`` (position loop) or ``ACCELERATION`` (virtual inputs (4.77)).
    attitude_map : AttitudeMap or None
        None picks (2.47) in WAYPOINT mode and (4.76) in ACCELERATION mode.
    position, altitude, yaw, attitude : PidGains
        Loop gains in acceleration units (m/s^2 per m, rad/s^2 per rad); the
        defaults fly the default quadrotor: attitude PD with closed-loop poles
        -15, -25, -60 rad/s (:data:`DEFAULT_ATTITUDE_GAINS`); yaw and altitude PIDs with a triple pole at -2.5 and
        -1.5 rad/s (``(s + a)^3``: ``kd = 3a``, ``kp = 3a^2``, ``ki = a^3``);
        position PD ``omega_n = 1.41 rad/s``, ``zeta = 0.92`` (no integral:
        nothing pushes a hovering vehicle sideways in the model).
    max_tilt : float
        Bound on the combined tilt ``acos(cos phi cos theta)`` (the thrust axis from the vertical)
        [rad], in ``(0, pi/2)``.
    tilt_margin : float
        The desired thrust direction is clipped to ``max_tilt - tilt_margin`` from the vertical
        (:func:`limit_tilt`), so that the references' combined tilt is at most that [rad],
        ``0 <= tilt_margin < max_tilt``.  The default attitude loop approaches a reference step
        from below (:data:`DEFAULT_ATTITUDE_GAINS`), so the margin only has to cover the coupling
        terms of the vehicle model (Coriolis, gyroscopic, the kinematics (2.7) at large roll and
        pitch): in ``ch4-ex2``, whose protocol start steps both references to the limit, they added
        at most 5e-4 rad to roll or pitch under the former per-axis clip, and the flown combined tilt
        stays below ``max_tilt - tilt_margin`` under the cone (0.58998 rad for 0.59); the default
        0.01 rad leaves twenty times that.

    Raises
    ------
    ModelError
        Bad gains, mode, attitude map or tilt bound (the message names the
        field: ``max_tilt``, ``mode`` ...); bad ``PidGains`` raise it when built.
    """

    quadrotor: QuadrotorBase = field(default_factory=Quadrotor)
    mode: GuidanceMode = GuidanceMode.WAYPOINT
    attitude_map: AttitudeMap | None = None
    position: PidGains = field(
        default_factory=lambda: PidGains(
            kp=2.0, ki=0.0, kd=2.6, tau=0.02, u_min=-4.0, u_max=4.0, name="cascade.position"
        )
    )
    altitude: PidGains = field(
        default_factory=lambda: PidGains(
            kp=6.75, ki=3.375, kd=4.5, tau=0.02, u_min=-6.0, u_max=8.0, name="cascade.altitude"
        )
    )
    yaw: PidGains = field(
        default_factory=lambda: PidGains(
            kp=18.75, ki=15.625, kd=7.5, tau=0.02, u_min=-6.0, u_max=6.0, name="cascade.yaw"
        )
    )
    attitude: PidGains = field(default_factory=lambda: PidGains(**DEFAULT_ATTITUDE_GAINS, name="cascade.attitude"))
    max_tilt: float = 0.6
    tilt_margin: float = 0.01
    n_states: int = field(init=False, default=N_CONTROLLER_STATES)

    def __post_init__(self) -> None:
        if not isinstance(self.quadrotor, QuadrotorBase):
            raise ModelError(f"quadrotor = {self.quadrotor!r}: expected a Quadrotor or RigidBodyQuadrotor")
        if not isinstance(self.mode, GuidanceMode):
            raise ModelError(f"mode = {self.mode!r}: expected one of {[m.name for m in GuidanceMode]}")
        amap = self.attitude_map
        if amap is None:
            amap = (
                AttitudeMap.THRUST_DIRECTION
                if self.mode is GuidanceMode.WAYPOINT
                else AttitudeMap.FEEDBACK_LINEARIZATION
            )
        if not isinstance(amap, AttitudeMap):
            raise ModelError(f"attitude_map = {amap!r}: expected one of {[m.name for m in AttitudeMap]}")
        object.__setattr__(self, "attitude_map", amap)
        for name in ("position", "altitude", "yaw", "attitude"):
            if not isinstance(getattr(self, name), PidGains):
                raise ModelError(f"{name} = {getattr(self, name)!r}: expected PidGains")
        try:
            tilt = float(self.max_tilt)
        except (TypeError, ValueError):
            tilt = math.nan
        if not 0.0 < tilt < 0.5 * math.pi:
            raise ModelError(f"max_tilt = {self.max_tilt!r}: expected an angle in (0, pi/2) rad")
        object.__setattr__(self, "max_tilt", tilt)
        try:
            margin = float(self.tilt_margin)
        except (TypeError, ValueError):
            margin = math.nan
        if not 0.0 <= margin < tilt:
            raise ModelError(f"tilt_margin = {self.tilt_margin!r}: expected an angle in [0, max_tilt = {tilt!r}) rad")
        object.__setattr__(self, "tilt_margin", margin)

    @property
    def reference_tilt(self) -> float:
        """The bound ``max_tilt - tilt_margin`` [rad] on the references' combined tilt."""
        return self.max_tilt - self.tilt_margin

    # ----------------------------------------------------------------- states
    def initial_state(self, m: int) -> np.ndarray:
        """Zero controller state ``(13, m)`` (the saturation clock at 0 s)."""
        return np.zeros((N_CONTROLLER_STATES, int(m)))

    @property
    def n_vehicle(self) -> int:
        """Rows of the vehicle model's own state (12 for the thesis model, 13 for the rigid body)."""
        return self.quadrotor.n

    @property
    def n_joint(self) -> int:
        """Rows of the joint state ``[vehicle (n_vehicle); controller (13)]``."""
        return self.quadrotor.n + N_CONTROLLER_STATES

    def initial_joint_state(self, vehicle_state: np.ndarray) -> np.ndarray:
        """``[model state of vehicle_state; zeros]``, shape ``(n_joint, m)``.

        ``vehicle_state`` ``(12, m)`` is the Euler view (the scenario layout), converted to the
        model's own state (:meth:`QuadrotorBase.from_euler_state`).
        """
        x = self.quadrotor.from_euler_state(np.asarray(vehicle_state, dtype=float))
        return np.concatenate([x, self.initial_state(x.shape[1])])

    # ---------------------------------------------------------------- control
    def control(
        self, t: float, vehicle_state: np.ndarray, controller_state: np.ndarray, references: np.ndarray
    ) -> ControlOutput:
        """Rotor speeds and controller-state derivative for ``m`` vehicles.

        Parameters
        ----------
        t : float
            Time [s] (unused: the controller is time invariant).
        vehicle_state : (12, m) array
            The Euler view of the vehicles (:meth:`QuadrotorBase.euler_state`).
        controller_state : (13, m) array
        references : (n, m) array, n in :data:`REFERENCE_SIZES` (4, 6, 10, 12)
            See the module docstring and :class:`ReferenceRow` (the meaning
            of rows 0, 1 depends on :attr:`mode`; rows 4.. are optional
            feed-forwards).

        Returns
        -------
        ControlOutput

        Raises
        ------
        ScenarioError
            ``references`` with a number of rows not in :data:`REFERENCE_SIZES`.
        """
        quad = self.quadrotor
        P = quad.params
        g = P.g
        x, z, r = vehicle_state, controller_state, references
        psi = x[8]
        n_ref = r.shape[0]
        if n_ref not in REFERENCE_SIZES:
            raise ScenarioError(
                f"references have {n_ref} rows: expected one of {REFERENCE_SIZES} "
                f"([X_r, Y_r, Z_r, psi_r], + [Zd_r, Zdd_r], + [Xd_r, Yd_r, Xdd_r, Ydd_r], + [psid_r, psidd_r])"
            )
        has_ff = n_ref >= 6
        has_xy_ff = n_ref >= 10
        has_yaw_ff = n_ref >= 12

        # altitude: a_z, then thrust with gravity compensation
        ez = (r[2] - x[2])[None]
        rz = ((r[4] if has_ff else 0.0) - x[5])[None]
        az_u = self.altitude.output(ez, z[_ALT], rz)
        az_pid = self.altitude.saturate(az_u)
        az = az_pid + r[5] if has_ff else az_pid

        # horizontal virtual accelerations
        if self.mode is GuidanceMode.WAYPOINT:
            # (2.48) on e_p, D on the filtered velocity error; a_xy = Xdd_r + sat(PID)
            exy = r[_XY] - x[0:2]
            rxy = r[_XYD] - x[3:5] if has_xy_ff else -x[3:5]
            axy_u = self.position.output(exy, z[_POS], rxy)
            axy_pid = self.position.saturate(axy_u)
            dpos = self.position.state_derivative(exy, z[_POS], axy_u, axy_pid, rxy)
            axy = axy_pid + r[_XYDD] if has_xy_ff else axy_pid
        else:
            axy = r[0:2]
            dpos = np.zeros_like(z[_POS])

        # attitude references: the thrust direction [a_x, a_y, v] clipped to the tilt cone, then the map
        if self.attitude_map is AttitudeMap.THRUST_DIRECTION:
            ax, ay = limit_tilt(axy[0], axy[1], g + az[0], self.reference_tilt)
            phi_r, theta_r = attitude_reference_thrust_direction(ax, ay, az[0], psi, g)
        else:
            ax, ay = limit_tilt(axy[0], axy[1], g, self.reference_tilt)
            phi_r, theta_r = attitude_reference_feedback_linearized(ax, ay, psi, g)
        psi_r = r[3]

        # yaw and attitude loops (D on the measured rates; yaw: on psid_r - psid with its feed-forward)
        epsi = (np.remainder(psi_r - psi + math.pi, 2.0 * math.pi) - math.pi)[None]
        rpsi = ((r[_R.PSID] - x[11]) if has_yaw_ff else -x[11])[None]
        apsi_u = self.yaw.output(epsi, z[_YAW], rpsi)
        apsi_pid = self.yaw.saturate(apsi_u)
        apsi = apsi_pid + r[_R.PSIDD] if has_yaw_ff else apsi_pid
        eatt = np.empty((2,) + phi_r.shape)
        eatt[0] = phi_r - x[6]
        eatt[1] = theta_r - x[7]
        ratt = -x[9:11]
        aatt_u = self.attitude.output(eatt, z[_ATT], ratt)
        aatt = self.attitude.saturate(aatt_u)

        # generalized forces, mixer, achieved values
        tiltcos = np.maximum(np.cos(x[6]) * np.cos(x[7]), 0.2)
        uz = P.mass * (g + az[0]) / tiltcos
        commanded = np.empty((4,) + uz.shape)
        commanded[0] = uz
        # torques that give the Euler-angle accelerations [a_phi, a_theta, a_psi]: I a for (2.9),
        # through the kinematics (2.7) for the rigid body (QuadrotorBase.torques)
        a_euler = np.empty((3,) + uz.shape)
        a_euler[0] = aatt[0]
        a_euler[1] = aatt[1]
        a_euler[2] = apsi[0]
        commanded[1:4] = quad.torques(x, a_euler)
        mixed = quad.mix(commanded)
        ach = mixed.achieved
        sat = mixed.saturated
        ff = r[5] if has_ff else 0.0
        az_ach = np.where(sat, ach[0] * tiltcos / P.mass - g - ff, az_pid[0])[None]
        a_ach = quad.euler_accelerations(x, ach[1:4])
        aatt_ach = np.where(sat, a_ach[0:2], aatt)
        if has_yaw_ff:
            apsi_ach = np.where(sat, a_ach[2] - r[_R.PSIDD], apsi_pid[0])[None]
        else:
            apsi_ach = np.where(sat, a_ach[2], apsi[0])[None]

        dz = np.empty_like(z, dtype=float)
        dz[_POS] = dpos
        dz[_ALT] = self.altitude.state_derivative(ez, z[_ALT], az_u, az_ach, rz)
        dz[_YAW] = self.yaw.state_derivative(epsi, z[_YAW], apsi_u, apsi_ach, rpsi)
        dz[_ATT] = self.attitude.state_derivative(eatt, z[_ATT], aatt_u, aatt_ach, ratt)
        dz[SATURATION_CLOCK_ROW] = sat
        att_ref = np.empty((3,) + phi_r.shape)
        att_ref[0] = phi_r
        att_ref[1] = theta_r
        att_ref[2] = psi_r
        return ControlOutput(mixed.rotor_speeds, ach, sat, dz, att_ref, commanded)

    def closed_loop_derivative(self, t: float, joint_state: np.ndarray, references: np.ndarray) -> np.ndarray:
        """Derivative of ``[vehicle model state (n_vehicle); controller state (13)]``, ``(n_joint, m)``, for RK4.

        The controller sees the vehicle's Euler view; the model integrates the rotor speeds
        (clipped by the model too) with its own equations.
        """
        n = self.quadrotor.n
        x = joint_state[:n]
        z = joint_state[n:]
        out = self.control(t, self.quadrotor.euler_state(x), z, references)
        dX = np.empty(joint_state.shape)
        dX[:n] = self.quadrotor.derivative(t, x, out.rotor_speeds)
        dX[n:] = out.dstate
        return dX

    # ------------------------------------------------------- step-size checks
    def attitude_loop_bandwidth(self) -> float:
        """Fastest eigenvalue magnitude [rad/s] of the linearized roll/pitch and yaw loops.

        Each loop is the PID (D on the filtered rate) around ``phidd = a_phi``
        (``psidd = a_psi``), linearized at hover.
        """
        return max(float(np.max(np.abs(np.linalg.eigvals(_loop_matrix(k))))) for k in (self.attitude, self.yaw))

    def linearized_eigenvalues(self) -> np.ndarray:
        """Eigenvalues of the whole closed loop (vehicle + controller, ``n_joint`` states) at hover.

        Central finite differences of :meth:`closed_loop_derivative` at rest
        at the origin with zero references (``Omega_r = 0`` there).  The saturation
        clock (and, for the rigid body, the quaternion's norm) adds eigenvalues 0
        (``-2 k``) that do not limit the step.
        """
        n = self.n_joint
        x0 = self.initial_joint_state(np.zeros((N_STATES, 1)))
        r = np.zeros((4, 1))
        h = 1e-6
        J = np.empty((n, n))
        for j in range(n):
            e = np.zeros((n, 1))
            e[j] = h
            J[:, j] = (
                (self.closed_loop_derivative(0.0, x0 + e, r) - self.closed_loop_derivative(0.0, x0 - e, r)) / (2 * h)
            )[:, 0]
        return np.linalg.eigvals(J)

    def max_step(self) -> float:
        """Largest RK4 step [s]: ``RK4_STABILITY_LIMIT / |lambda|_max`` over the loops and the full linearization."""
        lam = max(self.attitude_loop_bandwidth(), float(np.max(np.abs(self.linearized_eigenvalues()))))
        return RK4_STABILITY_LIMIT / lam

    def check_step(self, dt: float) -> None:
        """Refuse a step too large for RK4 to integrate the attitude loop stably.

        Raises
        ------
        ScenarioError
            ``dt`` not positive, or ``dt |lambda_max| > 2.5``.  ``dt`` is a run
            setting, not a parameter of the controller, hence not a ModelError.
        """
        try:
            dt_f = float(dt)
        except (TypeError, ValueError):
            raise ScenarioError(f"dt = {dt!r}: expected a step size > 0 [s]") from None
        if not (math.isfinite(dt_f) and dt_f > 0.0):
            raise ScenarioError(f"dt = {dt!r}: expected a step size > 0 [s]")
        bound = self.max_step()
        if dt_f > bound:
            lam = RK4_STABILITY_LIMIT / bound
            raise ScenarioError(
                f"dt = {dt_f!r} s is too large for the quadrotor attitude loop: its fastest eigenvalue is "
                f"|lambda| = {lam:.4g} rad/s and RK4 needs dt * |lambda| <= {RK4_STABILITY_LIMIT}, i.e. "
                f"dt <= {bound:.4g} s; use a smaller dt, sub-step the vehicle loop, or slow the attitude "
                f"gains (larger derivative-filter tau, smaller kp/kd)"
            )
