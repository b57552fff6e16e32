"""Nonlinear quadrotor models (2.6)-(2.9), batched over vehicles, with their rotor mixer.

Two rotational models share the parameters, the mixer and the translational
equations (2.8) (:class:`RotationalModel`, the scenario key
``agents.quadrotor.model``):

* ``"thesis"`` (:class:`Quadrotor`, the default): (2.9), Euler-angle rates
  treated as body rates, the small-angle form the thesis integrates;
* ``"rigid-body"`` (:class:`RigidBodyQuadrotor`): the exact rigid body
  (2.6)-(2.7), a unit-quaternion attitude and body rates ``w_B``.

Both expose the same *Euler view* (:meth:`QuadrotorBase.euler_state`), the
12-row layout below, which is what scenarios give as initial states, what the
cascade controller measures and what the plants record.

State of ``m`` quadrotors of the thesis model (and the Euler view of both),
component-major ``(12, m)`` (one column per vehicle)::

    row  0..2   X, Y, Z                 position of the mass centre  [m]
    row  3..5   Xd, Yd, Zd              velocity                     [m/s]
    row  6..8   phi, theta, psi         roll, pitch, yaw (Z-Y-X)     [rad]
    row  9..11  phid, thetad, psid      Euler-angle rates            [rad/s]

Inputs, ``(4, m)``: either the four rotor speeds ``Omega_1..Omega_4`` [rad/s]
(:meth:`Quadrotor.derivative`) or the generalized forces
``[u_z, u_phi, u_theta, u_psi]`` [N, N m, N m, N m] together with the rotor mix
``Omega_r`` (:meth:`Quadrotor.derivative_from_inputs`).

Notes on the printed equations
------------------------------
* ``u_y``: (4.74) prints ``u_y = cos phi sin psi sin theta - sin phi sin psi``;
  the last factor must be ``cos psi`` (second component of ``R e_z`` for the
  Z-Y-X rotation matrix), as (2.8)/Section 2.2.2 itself prints it.  The
  correct ``R e_z`` is used here.
* Gyroscopic torque: (2.6) prints ``G_a = [J_r thetad Omega_r, J_r phid
  Omega_r, 0]`` but (2.9) has ``-J_r thetad Omega_r / I_x`` in the roll row;
  (2.9), which is Bouabdallah's model, is implemented.
* Rotor numbering: the printed mixer (``u_theta = b l (Om1^2 - Om2^2)``,
  ``u_psi = sigma (Om1^2 + Om2^2 - Om3^2 - Om4^2)``) puts rotors 1, 2 on one
  arm and spinning the same way, while the printed
  ``Omega_r = -Om1 + Om2 - Om3 + Om4`` pairs 1 with 3 (Bouabdallah's numbering).
  Both are implemented as printed (the issue asks for them); the consequence
  is that ``Omega_r = 0`` whenever the roll and pitch torques are zero.  The
  gyroscopic term is small (``J_r`` is 1/130 of ``I_x``) either way.
* (2.9) is written in Euler-angle rates (the small-angle form of (2.6)-(2.7)
  used throughout the thesis); it is what :class:`Quadrotor` integrates.
* (2.6) prints ``I_q \\ddot w_B``: the body rates' *first* derivative is
  meant (Euler's equations).  Its gyroscopic term ``G_a`` is the torque of the
  rotors' angular momentum ``J_r Omega_r e_z`` carried by the turning body,
  ``-w_B x (J_r Omega_r e_z) = [-J_r q Omega_r, J_r p Omega_r, 0]``, which is
  (2.9)'s roll and pitch terms with ``(p, q)`` for ``(phid, thetad)``;
  :class:`RigidBodyQuadrotor` uses it.

Rotor speeds are clipped to ``[omega_min, omega_max]`` by the models
themselves (:meth:`QuadrotorBase.derivative`), not only by :meth:`~QuadrotorBase.mix`.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field
from typing import ClassVar, NamedTuple

import numpy as np

from ..errors import ModelError
from ..params import positive

__all__ = [
    "QuadrotorParams",
    "QuadrotorBase",
    "Quadrotor",
    "RigidBodyQuadrotor",
    "RotationalModel",
    "make_quadrotor",
    "MixResult",
    "N_STATES",
    "N_RIGID_BODY_STATES",
    "N_INPUTS",
    "QUATERNION_RESTORING_RATE",
    "quaternion_from_euler",
    "euler_from_quaternion",
    "check_rigid_body_inertia",
    "rotational_model",
    "rotation_matrix",
    "body_rates_from_euler_rates",
    "euler_rates_from_body_rates",
]

#: Rows of the thesis model's state and of every model's Euler view (the scenario layout).
N_STATES = 12
#: Rows of the rigid-body state ``[position, velocity, quaternion, body rates]``.
N_RIGID_BODY_STATES = 13
N_INPUTS = 4

#: Rate ``k`` [1/s] of the term ``k (1 - |q|^2) q`` that makes the unit sphere attractive in the
#: quaternion kinematics of :class:`RigidBodyQuadrotor` (zero on the sphere, so the exact flow is
#: unchanged; it only removes the integrator's O(dt^5) drift of ``|q|``).  ``2 k dt`` stays far
#: inside RK4's stability region for any step the attitude loop allows.
QUATERNION_RESTORING_RATE = 1.0


class RotationalModel(enum.Enum):
    """Which rotational dynamics a quadrotor integrates (``agents.quadrotor.model``)."""

    THESIS = "thesis"  # (2.9): Euler-angle rates as body rates (small angles)
    RIGID_BODY = "rigid-body"  # (2.6)-(2.7): unit quaternion and body rates, exact


#: Units of the parameters, quoted in the error messages.
_UNITS = {
    "mass": "kg",
    "Ix": "kg m^2",
    "Iy": "kg m^2",
    "Iz": "kg m^2",
    "Jr": "kg m^2",
    "arm": "m",
    "b": "N s^2",
    "sigma": "N m s^2",
    "Kf": "N s/m",
    "g": "m/s^2",
    "omega_min": "rad/s",
    "omega_max": "rad/s",
}


def _positive(name: str, value, *, allow_zero: bool = False, unit: str | None = None) -> float:
    """``value`` as a finite float > 0 (>= 0 with ``allow_zero``) with the unit of the parameter ``name``."""
    return positive(name, value, unit=_UNITS.get(name) if unit is None else unit, allow_zero=allow_zero)


@dataclass(frozen=True)
class QuadrotorParams:
    """Physical parameters of a quadrotor, SI units (Section 2.2.2).

    The defaults are the identified parameters of the small quadrotor of
    L. Derafa, T. Madani, A. Benallegue, "Dynamic modelling and experimental
    identification of four rotors helicopter parameters", IEEE ICIT 2006
    (the set reused by many later quadrotor-control papers, e.g. Mokhtari
    and Benallegue): ``M_q = 0.486 kg``, ``I_x = I_y = 3.8278e-3``,
    ``I_z = 7.6566e-3 kg m^2``, ``J_r = 2.8385e-5 kg m^2``, ``l = 0.25 m``,
    ``b = 2.9842e-5 N s^2``, ``d = 3.2320e-7 N m s^2``,
    ``K_f = (5.5670e-4, 5.5670e-4, 6.3540e-4) N s/m``.  The rotor-speed
    limits are not in that source; ``omega_max = 350 rad/s`` gives a
    thrust-to-weight ratio of 3.1 (hover at 200 rad/s).

    Parameters
    ----------
    mass : float
        ``M_q`` [kg], > 0.
    Ix, Iy, Iz : float
        Principal moments of inertia [kg m^2], > 0.
    Jr : float
        Rotor inertia ``J_r`` [kg m^2], >= 0.
    arm : float
        Arm length ``l`` (motor to centre) [m], > 0.
    b : float
        Thrust coefficient [N s^2]: one rotor lifts ``b Omega^2``.
    sigma : float
        Drag-torque coefficient ``sigma`` (``d``) [N m s^2].
    Kf : tuple of 3 floats
        Translational drag ``(K_fx, K_fy, K_fz)`` [N s/m], >= 0.
    g : float
        Gravitational acceleration [m/s^2].
    omega_min, omega_max : float
        Rotor-speed limits [rad/s], ``0 <= omega_min < omega_max``, and
        ``4 b omega_max^2 > M_q g`` (the rotors must be able to lift the body).

    Raises
    ------
    ModelError
        A non-positive mass, inertia, arm or coefficient, negative drag, or
        rotor limits that cannot lift the vehicle; the message names the
        parameter (``mass``, ``Kf[1]`` ...), without any scenario key.
    """

    mass: float = 0.486
    Ix: float = 3.8278e-3
    Iy: float = 3.8278e-3
    Iz: float = 7.6566e-3
    Jr: float = 2.8385e-5
    arm: float = 0.25
    b: float = 2.9842e-5
    sigma: float = 3.2320e-7
    Kf: tuple = (5.5670e-4, 5.5670e-4, 6.3540e-4)
    g: float = 9.81
    omega_min: float = 0.0
    omega_max: float = 350.0

    def __post_init__(self) -> None:
        for name in ("mass", "Ix", "Iy", "Iz", "arm", "b", "sigma", "g"):
            object.__setattr__(self, name, _positive(name, getattr(self, name)))
        object.__setattr__(self, "Jr", _positive("Jr", self.Jr, allow_zero=True))
        try:
            kf = tuple(float(k) for k in self.Kf)
        except (TypeError, ValueError):
            raise ModelError(f"Kf = {self.Kf!r}: expected three numbers (K_fx, K_fy, K_fz) [N s/m]") from None
        if len(kf) != 3:
            raise ModelError(f"Kf = {self.Kf!r}: expected three numbers (K_fx, K_fy, K_fz) [N s/m]")
        for i, k in enumerate(kf):
            _positive(f"Kf[{i}]", k, allow_zero=True, unit="N s/m")
        object.__setattr__(self, "Kf", kf)
        wmin = _positive("omega_min", self.omega_min, allow_zero=True)
        wmax = _positive("omega_max", self.omega_max)
        if wmax <= wmin:
            raise ModelError(f"omega_max = {wmax!r} <= omega_min = {wmin!r}: expected omega_min < omega_max [rad/s]")
        max_thrust = 4.0 * self.b * wmax**2
        weight = self.mass * self.g
        if max_thrust <= weight:
            need = math.sqrt(weight / (4.0 * self.b))
            raise ModelError(
                f"omega_max = {wmax!r} rad/s cannot lift the vehicle: 4 b omega_max^2 = "
                f"{max_thrust:.4g} N <= M_q g = {weight:.4g} N; expected omega_max > {need:.4g} rad/s "
                f"(hover speed), in practice about 1.5-2 times that"
            )
        if 4.0 * self.b * wmin**2 >= weight:
            raise ModelError(
                f"omega_min = {wmin!r} rad/s: 4 b omega_min^2 = {4.0 * self.b * wmin**2:.4g} N "
                f">= M_q g = {weight:.4g} N, the vehicle could never descend; expected a lower omega_min"
            )
        object.__setattr__(self, "omega_min", wmin)
        object.__setattr__(self, "omega_max", wmax)

    @property
    def hover_speed(self) -> float:
        """Rotor speed [rad/s] at which the four rotors carry the weight, ``sqrt(M_q g / 4 b)``."""
        return math.sqrt(self.mass * self.g / (4.0 * self.b))

    @property
    def max_thrust(self) -> float:
        """Largest total thrust ``4 b omega_max^2`` [N]."""
        return 4.0 * self.b * self.omega_max**2


class MixResult(NamedTuple):
    """What the rotors deliver for a commanded ``[u_z, u_phi, u_theta, u_psi]``.

    Attributes
    ----------
    rotor_speeds : (4, m) array
        ``Omega_1..Omega_4`` after clipping to ``[omega_min, omega_max]`` [rad/s].
    achieved : (4, m) array
        ``[u_z, u_phi, u_theta, u_psi]`` those speeds produce [N, N m, N m, N m].
    saturated : (m,) bool array
        True where a rotor speed had to be clipped (achieved != commanded).
    """

    rotor_speeds: np.ndarray
    achieved: np.ndarray
    saturated: np.ndarray


# ------------------------------------------------------------------ rotations
def rotation_matrix(q: np.ndarray) -> np.ndarray:
    """Body-to-world rotation ``R(q)`` of unit quaternions ``q = [q_w, q_x, q_y, q_z]``, shape ``(3, 3, m)``.

    Hamilton convention, scalar first: a body vector ``v_B`` is ``R v_B`` in the world frame.
    ``q`` is normalized first, so a quaternion that drifted off the unit sphere still gives a rotation.

    Parameters
    ----------
    q : (4, m) array

    Returns
    -------
    (3, 3, m) array
    """
    q = np.asarray(q, dtype=float)
    w, x, y, z = q / np.sqrt(np.sum(q * q, axis=0))
    R = np.empty((3, 3) + w.shape)
    R[0, 0] = 1.0 - 2.0 * (y * y + z * z)
    R[0, 1] = 2.0 * (x * y - w * z)
    R[0, 2] = 2.0 * (x * z + w * y)
    R[1, 0] = 2.0 * (x * y + w * z)
    R[1, 1] = 1.0 - 2.0 * (x * x + z * z)
    R[1, 2] = 2.0 * (y * z - w * x)
    R[2, 0] = 2.0 * (x * z - w * y)
    R[2, 1] = 2.0 * (y * z + w * x)
    R[2, 2] = 1.0 - 2.0 * (x * x + y * y)
    return R


def quaternion_from_euler(phi, theta, psi) -> np.ndarray:
    """Unit quaternion ``(4, m)`` of the Z-Y-X Euler angles: ``R = R_z(psi) R_y(theta) R_x(phi)``, as (2.8).

    Parameters
    ----------
    phi, theta, psi : (m,) arrays
        Roll, pitch, yaw [rad].
    """
    cr, sr = np.cos(0.5 * np.asarray(phi, float)), np.sin(0.5 * np.asarray(phi, float))
    cp, sp = np.cos(0.5 * np.asarray(theta, float)), np.sin(0.5 * np.asarray(theta, float))
    cy, sy = np.cos(0.5 * np.asarray(psi, float)), np.sin(0.5 * np.asarray(psi, float))
    q = np.empty((4,) + np.shape(cr * cp * cy))
    q[0] = cr * cp * cy + sr * sp * sy
    q[1] = sr * cp * cy - cr * sp * sy
    q[2] = cr * sp * cy + sr * cp * sy
    q[3] = cr * cp * sy - sr * sp * cy
    return q


def euler_from_quaternion(q: np.ndarray) -> np.ndarray:
    """Z-Y-X Euler angles ``[phi, theta, psi]`` ``(3, m)`` [rad] of quaternions ``q (4, m)`` (normalized first).

    ``phi, psi`` in ``(-pi, pi]``, ``theta`` in ``[-pi/2, pi/2]`` (the Euler angles' own range:
    a yaw that turned past pi is reported wrapped).
    """
    q = np.asarray(q, dtype=float)
    w, x, y, z = q / np.sqrt(np.sum(q * q, axis=0))
    out = np.empty((3,) + w.shape)
    out[0] = np.arctan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    out[1] = np.arcsin(np.clip(2.0 * (w * y - z * x), -1.0, 1.0))
    out[2] = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return out


def euler_rates_from_body_rates(phi, theta, w_B: np.ndarray) -> np.ndarray:
    """(2.7): ``[phid, thetad, psid] = W(phi, theta) w_B``, shape ``(3, m)`` [rad/s].

    Singular at ``theta = +-pi/2`` (``1 / cos theta``), where the Euler angles themselves are.
    """
    p, q, r = w_B
    sphi, cphi = np.sin(phi), np.cos(phi)
    a = q * sphi + r * cphi
    out = np.empty((3,) + np.shape(a))
    out[0] = p + a * np.tan(theta)
    out[1] = q * cphi - r * sphi
    out[2] = a / np.cos(theta)
    return out


def body_rates_from_euler_rates(phi, theta, eta_dot: np.ndarray) -> np.ndarray:
    """The inverse of (2.7): ``w_B = [phid - psid sin theta, thetad cos phi + psid cos theta sin phi,
    -thetad sin phi + psid cos theta cos phi]``, shape ``(3, m)`` [rad/s]."""
    phid, thetad, psid = eta_dot
    sphi, cphi = np.sin(phi), np.cos(phi)
    sth, cth = np.sin(theta), np.cos(theta)
    out = np.empty((3,) + np.shape(phid + phi))
    out[0] = phid - psid * sth
    out[1] = thetad * cphi + psid * cth * sphi
    out[2] = -thetad * sphi + psid * cth * cphi
    return out


def check_rigid_body_inertia(Ix, Iy, Iz) -> np.ndarray:
    """``I_q = diag(I_x, I_y, I_z)`` ``(3, 3)`` [kg m^2] of a rigid body, refused unless positive definite.

    Raises
    ------
    ModelError
        A principal moment that is not a finite number > 0, named with its value:
        ``Ix = -1.0: the rigid body's inertia diag(Ix, Iy, Iz) must be positive definite ...``.
    """
    moments = []
    for name, value in (("Ix", Ix), ("Iy", Iy), ("Iz", Iz)):
        try:
            v = float(value)
        except (TypeError, ValueError):
            v = math.nan
        if not (math.isfinite(v) and v > 0.0):
            raise ModelError(
                f"{name} = {value!r}: the rigid body's inertia diag(Ix, Iy, Iz) must be positive "
                "definite; expected a moment of inertia > 0 [kg m^2]"
            )
        moments.append(v)
    return np.diag(moments)


# ---------------------------------------------------------------- the models
@dataclass(frozen=True, eq=False)
class QuadrotorBase:
    """What every quadrotor model has: its parameters, the rotor mixer and the Euler view.

    A model's own state has :attr:`n` rows per vehicle (component-major ``(n, m)``);
    its *Euler view* (:meth:`euler_state`) is the 12-row layout of the module
    docstring, the one scenarios, the cascade controller and the records use.

    Parameters
    ----------
    params : QuadrotorParams

    Raises
    ------
    ModelError
        ``params`` is not a :class:`QuadrotorParams`.

    Notes
    -----
    Every method acts column by column with elementwise NumPy operations (no
    matrix products, no loop over vehicles), so a batch of ``m`` vehicles gives
    bitwise the same columns as ``m`` single-vehicle calls.
    """

    params: QuadrotorParams = field(default_factory=QuadrotorParams)
    n: ClassVar[int] = N_STATES
    p: ClassVar[int] = N_INPUTS
    model: ClassVar[RotationalModel]

    def __post_init__(self) -> None:
        if not isinstance(self.params, QuadrotorParams):
            raise ModelError(f"params = {self.params!r}: expected a QuadrotorParams")

    # ------------------------------------------------------------------ inputs
    def forces(self, rotor_speeds: np.ndarray) -> np.ndarray:
        """Generalized forces of Section 2.2.2 from rotor speeds.

        ``u_z = b sum Omega_i^2``, ``u_phi = b l (Omega_3^2 - Omega_4^2)``,
        ``u_theta = b l (Omega_1^2 - Omega_2^2)``,
        ``u_psi = sigma (Omega_1^2 + Omega_2^2 - Omega_3^2 - Omega_4^2)``.

        Parameters
        ----------
        rotor_speeds : (4, m) array [rad/s]

        Returns
        -------
        (4, m) array
            ``[u_z, u_phi, u_theta, u_psi]`` [N, N m, N m, N m].
        """
        P = self.params
        w = np.asarray(rotor_speeds, dtype=float)
        s1, s2, s3, s4 = w * w
        bl = P.b * P.arm
        out = np.empty(w.shape)
        out[0] = P.b * (s1 + s2 + s3 + s4)
        out[1] = bl * (s3 - s4)
        out[2] = bl * (s1 - s2)
        out[3] = P.sigma * ((s1 + s2) - (s3 + s4))
        return out

    @staticmethod
    def rotor_mix(rotor_speeds: np.ndarray) -> np.ndarray:
        """``Omega_r = -Omega_1 + Omega_2 - Omega_3 + Omega_4`` (Section 2.2.2) [rad/s], shape ``(m,)``."""
        w1, w2, w3, w4 = np.asarray(rotor_speeds, dtype=float)
        return (w2 + w4) - (w1 + w3)

    def clip_speeds(self, rotor_speeds: np.ndarray) -> np.ndarray:
        """Rotor speeds ``(4, m)`` clipped to ``[omega_min, omega_max]`` [rad/s] (what the motors can turn).

        Idempotent on speeds already inside the limits (bit for bit), so speeds from :meth:`mix`
        pass unchanged.
        """
        P = self.params
        return np.minimum(np.maximum(np.asarray(rotor_speeds, dtype=float), P.omega_min), P.omega_max)

    def mix(self, commands: np.ndarray) -> MixResult:
        """Rotor speeds for commanded forces, clipped to the rotor limits; saturation reported.

        Inverts the map of :meth:`forces` exactly:
        ``Om1^2 + Om2^2 = (u_z/b + u_psi/sigma)/2``,
        ``Om3^2 + Om4^2 = (u_z/b - u_psi/sigma)/2``,
        ``Om1^2 - Om2^2 = u_theta/(b l)``, ``Om3^2 - Om4^2 = u_phi/(b l)``,
        then clips each ``Omega_i^2`` to ``[omega_min^2, omega_max^2]``.

        Parameters
        ----------
        commands : (4, m) array
            Desired ``[u_z, u_phi, u_theta, u_psi]`` [N, N m, N m, N m].

        Returns
        -------
        MixResult
            Clipped rotor speeds ``(4, m)``, the forces they achieve ``(4, m)``
            and the ``(m,)`` mask of vehicles whose command was not achievable.
        """
        P = self.params
        commands = np.asarray(commands, dtype=float)
        uz, uphi, utheta, upsi = commands
        thrust = uz / P.b
        yaw = upsi / P.sigma
        bl = P.b * P.arm
        s12 = 0.5 * (thrust + yaw)
        s34 = 0.5 * (thrust - yaw)
        d12 = utheta / bl
        d34 = uphi / bl
        sq = np.empty(commands.shape)
        sq[0] = 0.5 * (s12 + d12)
        sq[1] = 0.5 * (s12 - d12)
        sq[2] = 0.5 * (s34 + d34)
        sq[3] = 0.5 * (s34 - d34)
        clipped = np.minimum(np.maximum(sq, P.omega_min**2), P.omega_max**2)
        saturated = (clipped != sq).any(axis=0)
        speeds = np.sqrt(clipped)
        return MixResult(speeds, self.forces(speeds), saturated)

    # --------------------------------------------------------------- dynamics
    def derivative_from_inputs(self, t: float, state: np.ndarray, inputs: np.ndarray, omega_r=None) -> np.ndarray:
        """Right-hand side of the model's own state from ``[u_z, u_phi, u_theta, u_psi]`` and ``Omega_r``."""
        raise NotImplementedError

    def derivative(self, t: float, state: np.ndarray, rotor_speeds: np.ndarray) -> np.ndarray:
        """Right-hand side of the model's own state ``(n, m)`` from the four rotor speeds.

        Parameters
        ----------
        t : float
            Time [s].
        state : (n, m) array
        rotor_speeds : (4, m) array
            ``Omega_1..Omega_4`` [rad/s]; clipped to ``[omega_min, omega_max]``
            first (:meth:`clip_speeds`): no motor turns faster than it can.

        Returns
        -------
        (n, m) array
        """
        w = self.clip_speeds(rotor_speeds)
        return self.derivative_from_inputs(t, state, self.forces(w), self.rotor_mix(w))

    # ------------------------------------------------------------- Euler view
    def euler_state(self, state: np.ndarray) -> np.ndarray:
        """The Euler view ``(12, m)`` of the model's state ``(n, m)`` (module docstring)."""
        raise NotImplementedError

    def from_euler_state(self, euler: np.ndarray) -> np.ndarray:
        """The model's state ``(n, m)`` of an Euler-view state ``(12, m)`` (scenario initial states)."""
        raise NotImplementedError

    def euler_derivative(self, state: np.ndarray, dstate: np.ndarray) -> np.ndarray:
        """Time derivative ``(12, m)`` of the Euler view, given the state and its derivative ``(n, m)``:
        ``[velocity, acceleration, Euler rates, Euler accelerations]``."""
        raise NotImplementedError

    def thrust_direction(self, state: np.ndarray) -> np.ndarray:
        """``R e_z`` ``(3, m)`` of the model's own state: the ``u_x, u_y`` of (2.8) and its ``z`` factor."""
        raise NotImplementedError

    def torques(self, euler: np.ndarray, a: np.ndarray) -> np.ndarray:
        """Body torques ``[u_phi, u_theta, u_psi]`` ``(3, m)`` [N m] for the cascade's attitude-loop
        accelerations ``a = [a_phi, a_theta, a_psi]`` ``(3, m)`` [rad/s^2] at the Euler-view state
        ``euler (12, m)``.

        The loops are designed on the Euler angles, as (2.9); each model says how their accelerations
        become torques (:class:`Quadrotor`: ``I a``; :class:`RigidBodyQuadrotor`: roll and pitch through
        (2.7), yaw in the body frame).  The models' own coupling terms (Coriolis, gyroscopic) are not
        cancelled.
        """
        raise NotImplementedError

    def euler_accelerations(self, euler: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """The inverse of :meth:`torques`: the Euler-angle accelerations ``(3, m)`` of torques ``tau (3, m)``."""
        raise NotImplementedError

    def hover_state(self, position: np.ndarray, psi=0.0) -> np.ndarray:
        """The model's state ``(n, m)`` at rest at ``position (3, m)`` [m] with yaw ``psi`` [rad]."""
        position = np.asarray(position, dtype=float)
        x = np.zeros((N_STATES,) + position.shape[1:])
        x[0:3] = position
        x[8] = psi
        return self.from_euler_state(x)


@dataclass(frozen=True, eq=False)
class Quadrotor(QuadrotorBase):
    """The thesis's quadrotor model (2.8)-(2.9), batched; its state is the Euler view itself.

    Parameters
    ----------
    params : QuadrotorParams

    Raises
    ------
    ModelError
        ``params`` is not a :class:`QuadrotorParams`.

    Notes
    -----
    Valid at small angles only: (2.9) treats the Euler-angle rates as body rates,
    i.e. takes the matrix of (2.7) to be the identity.  :class:`RigidBodyQuadrotor`
    integrates (2.6)-(2.7) without that approximation.
    """

    model: ClassVar[RotationalModel] = RotationalModel.THESIS

    @staticmethod
    def thrust_direction(state: np.ndarray) -> np.ndarray:
        """``R_q(phi, theta, psi) e_z`` (Z-Y-X Euler angles), shape ``(3, m)``.

        ``[cos phi cos psi sin theta + sin phi sin psi,
        cos phi sin psi sin theta - sin phi cos psi, cos phi cos theta]``: the
        ``u_x, u_y`` of (2.8) and the ``z`` factor of its third row.
        """
        phi, theta, psi = state[6], state[7], state[8]
        cphi, sphi = np.cos(phi), np.sin(phi)
        cth, sth = np.cos(theta), np.sin(theta)
        cpsi, spsi = np.cos(psi), np.sin(psi)
        out = np.empty((3,) + np.shape(phi))
        out[0] = cphi * cpsi * sth + sphi * spsi
        out[1] = cphi * spsi * sth - sphi * cpsi
        out[2] = cphi * cth
        return out

    def derivative_from_inputs(self, t: float, state: np.ndarray, inputs: np.ndarray, omega_r=None) -> np.ndarray:
        """Right-hand side (2.8)-(2.9) from the generalized forces.

        ``Xdd = (-K_fx Xd + u_z u_x) / M_q``, ``Ydd = (-K_fy Yd + u_z u_y) / M_q``,
        ``Zdd = -g + (-K_fz Zd + u_z cos theta cos phi) / M_q``;
        ``phidd = thetad psid (I_y - I_z)/I_x - J_r thetad Omega_r / I_x + u_phi / I_x``,
        ``thetadd = phid psid (I_z - I_x)/I_y + J_r phid Omega_r / I_y + u_theta / I_y``,
        ``psidd = phid thetad (I_x - I_y)/I_z + u_psi / I_z``.

        Parameters
        ----------
        t : float
            Time [s] (unused: the model is time invariant).
        state : (12, m) array
            See the module docstring.
        inputs : (4, m) array
            ``[u_z, u_phi, u_theta, u_psi]`` [N, N m, N m, N m].
        omega_r : (m,) array or None
            Rotor mix ``Omega_r`` [rad/s] of the gyroscopic term; None means 0.

        Returns
        -------
        (12, m) array
            ``d state / dt``.
        """
        P = self.params
        uz, uphi, utheta, upsi = inputs
        xd, yd, zd = state[3], state[4], state[5]
        phid, thetad, psid = state[9], state[10], state[11]
        ux, uy, uzz = self.thrust_direction(state)
        kfx, kfy, kfz = P.Kf
        M = P.mass
        out = np.empty(np.shape(state), dtype=float)
        out[0:3] = state[3:6]
        out[3] = (uz * ux - kfx * xd) / M
        out[4] = (uz * uy - kfy * yd) / M
        out[5] = (uz * uzz - kfz * zd) / M - P.g
        out[6:9] = state[9:12]
        roll = thetad * psid * ((P.Iy - P.Iz) / P.Ix) + uphi / P.Ix
        pitch = phid * psid * ((P.Iz - P.Ix) / P.Iy) + utheta / P.Iy
        if omega_r is not None and P.Jr != 0.0:
            roll = roll - (P.Jr / P.Ix) * thetad * omega_r
            pitch = pitch + (P.Jr / P.Iy) * phid * omega_r
        out[9] = roll
        out[10] = pitch
        out[11] = phid * thetad * ((P.Ix - P.Iy) / P.Iz) + upsi / P.Iz
        return out

    def torques(self, euler: np.ndarray, a: np.ndarray) -> np.ndarray:
        """(2.9): ``[I_x a_phi, I_y a_theta, I_z a_psi]``."""
        P = self.params
        out = np.empty(np.shape(a))
        out[0] = P.Ix * a[0]
        out[1] = P.Iy * a[1]
        out[2] = P.Iz * a[2]
        return out

    def euler_accelerations(self, euler: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """(2.9): ``[u_phi / I_x, u_theta / I_y, u_psi / I_z]``."""
        P = self.params
        out = np.empty(np.shape(tau))
        out[0] = tau[0] / P.Ix
        out[1] = tau[1] / P.Iy
        out[2] = tau[2] / P.Iz
        return out

    def euler_state(self, state: np.ndarray) -> np.ndarray:
        """The state itself (the thesis model's state is the Euler view), not a copy."""
        return state

    def from_euler_state(self, euler: np.ndarray) -> np.ndarray:
        """A float copy of ``euler (12, m)``."""
        return np.array(euler, dtype=float)

    def euler_derivative(self, state: np.ndarray, dstate: np.ndarray) -> np.ndarray:
        """``dstate`` itself."""
        return dstate


@dataclass(frozen=True, eq=False)
class RigidBodyQuadrotor(QuadrotorBase):
    """The exact rigid body (2.6)-(2.7), batched over vehicles, with a unit-quaternion attitude.

    State ``(13, m)``, component-major::

        rows  0..2   X, Y, Z                 position of the mass centre (world)     [m]
        rows  3..5   Xd, Yd, Zd              velocity (world)                         [m/s]
        rows  6..9   q_w, q_x, q_y, q_z      unit quaternion, body to world (Hamilton, scalar first)
        rows 10..12  p, q, r                 body rates w_B (body frame)              [rad/s]

    Equations ((2.6) with ``I_q = diag(I_x, I_y, I_z)``, attitude kinematics of the quaternion
    instead of the Euler angles of (2.7)):

    * ``M_q Xdd = -diag(K_f) Xd - M_q g e_z + u_z R(q) e_z``;
    * ``I_q w_B' = -w_B x I_q w_B - w_B x (J_r Omega_r e_z) + tau``, ``tau = [u_phi, u_theta, u_psi]``;
    * ``q' = q (x) [0, w_B] / 2 + k (1 - |q|^2) q`` with ``k`` = :data:`QUATERNION_RESTORING_RATE`:
      the last term is zero on the unit sphere (the exact flow keeps ``|q| = 1``) and pulls
      the integrated ``q`` back onto it.

    The Euler view (:meth:`euler_state`) gives the Z-Y-X angles of ``q`` (yaw wrapped to
    ``(-pi, pi]``) and their rates from (2.7); at small angles the model is (2.9).

    Parameters
    ----------
    params : QuadrotorParams
        The inertia ``diag(I_x, I_y, I_z)`` must be positive definite (it is: ``QuadrotorParams``
        refuses a moment of inertia that is not > 0).

    Raises
    ------
    ModelError
        ``params`` is not a :class:`QuadrotorParams`, or its inertia is not positive definite.
    """

    n: ClassVar[int] = N_RIGID_BODY_STATES
    model: ClassVar[RotationalModel] = RotationalModel.RIGID_BODY

    def __post_init__(self) -> None:
        super().__post_init__()
        check_rigid_body_inertia(self.params.Ix, self.params.Iy, self.params.Iz)

    @property
    def inertia(self) -> np.ndarray:
        """``I_q = diag(I_x, I_y, I_z)`` [kg m^2], shape ``(3, 3)``."""
        P = self.params
        return check_rigid_body_inertia(P.Ix, P.Iy, P.Iz)

    def thrust_direction(self, state: np.ndarray) -> np.ndarray:
        """``R(q) e_z`` ``(3, m)``, the third column of the rotation (``q`` normalized)."""
        q = state[6:10]
        w, x, y, z = q / np.sqrt(np.sum(q * q, axis=0))
        out = np.empty((3,) + w.shape)
        out[0] = 2.0 * (x * z + w * y)
        out[1] = 2.0 * (y * z - w * x)
        out[2] = 1.0 - 2.0 * (x * x + y * y)
        return out

    def derivative_from_inputs(self, t: float, state: np.ndarray, inputs: np.ndarray, omega_r=None) -> np.ndarray:
        """Right-hand side of (2.6) with quaternion kinematics (class docstring).

        Parameters
        ----------
        t : float
            Time [s] (unused: the model is time invariant).
        state : (13, m) array
        inputs : (4, m) array
            ``[u_z, u_phi, u_theta, u_psi]`` [N, N m, N m, N m]: thrust along the body ``z`` axis
            and the body torques ``tau`` of (2.6).
        omega_r : (m,) array or None
            Rotor mix ``Omega_r`` [rad/s] of the gyroscopic torque; None means 0.

        Returns
        -------
        (13, m) array
        """
        P = self.params
        uz, uphi, utheta, upsi = inputs
        xd, yd, zd = state[3], state[4], state[5]
        qw, qx, qy, qz = state[6], state[7], state[8], state[9]
        p, q, r = state[10], state[11], state[12]
        ux, uy, uzz = self.thrust_direction(state)
        kfx, kfy, kfz = P.Kf
        M = P.mass
        out = np.empty(np.shape(state), dtype=float)
        out[0:3] = state[3:6]
        out[3] = (uz * ux - kfx * xd) / M
        out[4] = (uz * uy - kfy * yd) / M
        out[5] = (uz * uzz - kfz * zd) / M - P.g
        restore = QUATERNION_RESTORING_RATE * (1.0 - (qw * qw + qx * qx + qy * qy + qz * qz))
        out[6] = -0.5 * (qx * p + qy * q + qz * r) + restore * qw
        out[7] = 0.5 * (qw * p + qy * r - qz * q) + restore * qx
        out[8] = 0.5 * (qw * q + qz * p - qx * r) + restore * qy
        out[9] = 0.5 * (qw * r + qx * q - qy * p) + restore * qz
        roll = q * r * ((P.Iy - P.Iz) / P.Ix) + uphi / P.Ix
        pitch = p * r * ((P.Iz - P.Ix) / P.Iy) + utheta / P.Iy
        if omega_r is not None and P.Jr != 0.0:
            roll = roll - (P.Jr / P.Ix) * q * omega_r
            pitch = pitch + (P.Jr / P.Iy) * p * omega_r
        out[10] = roll
        out[11] = pitch
        out[12] = p * q * ((P.Ix - P.Iy) / P.Iz) + upsi / P.Iz
        return out

    def _tilt_terms(self, euler: np.ndarray):
        """Body rates ``(p, q, r)`` and the trigonometry of the Euler view, for :meth:`torques`."""
        phi, theta = euler[6], euler[7]
        sphi, cphi = np.sin(phi), np.cos(phi)
        tth, cth = np.tan(theta), np.cos(theta)
        w = body_rates_from_euler_rates(phi, theta, euler[9:12])
        return sphi, cphi, tth, cth, w

    def torques(self, euler: np.ndarray, a: np.ndarray) -> np.ndarray:
        """Tilt first: body torques whose roll and pitch Euler accelerations (2.7) are ``a[0], a[1]``
        exactly, with the yaw axis commanded in the body frame, ``r' = a[2]``, as (2.9) does.

        From ``thetad = q cos phi - r sin phi`` and ``phid = p + A tan theta``,
        ``A = q sin phi + r cos phi``:
        ``r' = a_psi``, ``q' = (a_theta + r' sin phi + phid A) / cos phi``,
        ``p' = a_phi - A' tan theta - A thetad / cos^2 theta`` with
        ``A' = q' sin phi + r' cos phi + phid thetad``; ``tau = I_q w_B'``.  The body's own
        ``-w_B x I_q w_B`` and gyroscopic torques are left in place, as (2.9) leaves its coupling
        terms.  Inverting the yaw row of (2.7) as well would ask the weak yaw axis (rotor drag,
        ``sigma``) for ``I_z sin(phi) a_theta``, far beyond what the rotors give at large roll.
        """
        P = self.params
        sphi, cphi, tth, cth, (_, q, r) = self._tilt_terms(euler)
        phid, thetad = euler[9], euler[10]
        A = q * sphi + r * cphi
        dr = a[2]
        dq = (a[1] + dr * sphi + phid * A) / cphi
        dA = dq * sphi + dr * cphi + phid * thetad
        dp = a[0] - dA * tth - A * thetad / (cth * cth)
        out = np.empty(np.shape(a))
        out[0] = P.Ix * dp
        out[1] = P.Iy * dq
        out[2] = P.Iz * dr
        return out

    def euler_accelerations(self, euler: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """The inverse of :meth:`torques`: ``[phidd, thetadd]`` of (2.7) and the body yaw acceleration."""
        P = self.params
        sphi, cphi, tth, cth, (_, q, r) = self._tilt_terms(euler)
        phid, thetad = euler[9], euler[10]
        A = q * sphi + r * cphi
        dp, dq, dr = tau[0] / P.Ix, tau[1] / P.Iy, tau[2] / P.Iz
        dA = dq * sphi + dr * cphi + phid * thetad
        out = np.empty(np.shape(tau))
        out[0] = dp + dA * tth + A * thetad / (cth * cth)
        out[1] = dq * cphi - dr * sphi - phid * A
        out[2] = dr
        return out

    def euler_state(self, state: np.ndarray) -> np.ndarray:
        """``(12, m)``: position, velocity, the Z-Y-X angles of ``q`` and their rates (2.7)."""
        out = np.empty((N_STATES,) + np.shape(state)[1:])
        out[0:6] = state[0:6]
        out[6:9] = euler_from_quaternion(state[6:10])
        out[9:12] = euler_rates_from_body_rates(out[6], out[7], state[10:13])
        return out

    def from_euler_state(self, euler: np.ndarray) -> np.ndarray:
        """``(13, m)`` of ``euler (12, m)``: the quaternion of the angles, the body rates of their rates."""
        euler = np.asarray(euler, dtype=float)
        out = np.empty((N_RIGID_BODY_STATES,) + euler.shape[1:])
        out[0:6] = euler[0:6]
        out[6:10] = quaternion_from_euler(euler[6], euler[7], euler[8])
        out[10:13] = body_rates_from_euler_rates(euler[6], euler[7], euler[9:12])
        return out

    def euler_derivative(self, state: np.ndarray, dstate: np.ndarray) -> np.ndarray:
        """``(12, m)``: ``[velocity, acceleration, eta', eta'']`` with ``eta'' = d/dt (W(eta) w_B)`` (2.7)."""
        e = self.euler_state(state)
        phi, theta = e[6], e[7]
        phid, thetad = e[9], e[10]
        q, r = state[11], state[12]
        dp, dq, dr = dstate[10], dstate[11], dstate[12]
        sphi, cphi = np.sin(phi), np.cos(phi)
        cth, tth = np.cos(theta), np.tan(theta)
        a = q * sphi + r * cphi  # psid cos theta
        da = dq * sphi + dr * cphi + phid * (q * cphi - r * sphi)
        out = np.empty_like(e)
        out[0:6] = dstate[0:6]
        out[6:9] = e[9:12]
        out[9] = dp + da * tth + a * thetad / (cth * cth)
        out[10] = dq * cphi - dr * sphi - phid * a
        out[11] = da / cth + a * tth * thetad / cth
        return out


_MODELS = {RotationalModel.THESIS: Quadrotor, RotationalModel.RIGID_BODY: RigidBodyQuadrotor}


def make_quadrotor(model: RotationalModel | str, params: QuadrotorParams) -> QuadrotorBase:
    """The quadrotor of rotational ``model`` (``"thesis"`` or ``"rigid-body"``) with ``params``.

    Raises
    ------
    ModelError
        An unknown model name (``model = 'x': expected one of 'thesis', 'rigid-body'``), or bad params.
    """
    return _MODELS[rotational_model(model)](params)


def rotational_model(model: RotationalModel | str) -> RotationalModel:
    """``model`` as a :class:`RotationalModel`; a ModelError naming the value and the choices otherwise."""
    if isinstance(model, RotationalModel):
        return model
    try:
        return RotationalModel(model)
    except ValueError:
        names = ", ".join(repr(m.value) for m in RotationalModel)
        raise ModelError(f"model = {model!r}: expected one of {names}") from None
