"""Nonlinear quadrotor rigid body (2.6)-(2.9), batched over vehicles, with its rotor mixer.

State of ``m`` quadrotors, component-major ``(12, m)`` (one column per vehicle)::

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
  used throughout the thesis); it is what is integrated.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from ..errors import ModelError
from ..params import positive

__all__ = ["QuadrotorParams", "Quadrotor", "MixResult", "N_STATES", "N_INPUTS"]

N_STATES = 12
N_INPUTS = 4


#: Units of the parameters, quoted in the error messages.
_UNITS = {
    "mass": "kg", "Ix": "kg m^2", "Iy": "kg m^2", "Iz": "kg m^2", "Jr": "kg m^2", "arm": "m",
    "b": "N s^2", "sigma": "N m s^2", "Kf": "N s/m", "g": "m/s^2", "omega_min": "rad/s", "omega_max": "rad/s",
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
            raise ModelError(
                f"omega_max = {wmax!r} <= omega_min = {wmin!r}: expected omega_min < omega_max [rad/s]"
            )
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


@dataclass(frozen=True, eq=False)
class Quadrotor:
    """Batched nonlinear quadrotor model (2.8)-(2.9).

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
    n: int = field(init=False, default=N_STATES)
    p: int = field(init=False, default=N_INPUTS)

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

    def derivative(self, t: float, state: np.ndarray, rotor_speeds: np.ndarray) -> np.ndarray:
        """Right-hand side (2.8)-(2.9) from the four rotor speeds.

        Parameters
        ----------
        t : float
            Time [s].
        state : (12, m) array
        rotor_speeds : (4, m) array
            ``Omega_1..Omega_4`` [rad/s], applied as given (clip them with
            :meth:`mix` first: this is the plant, it does not saturate).

        Returns
        -------
        (12, m) array
        """
        return self.derivative_from_inputs(t, state, self.forces(rotor_speeds), self.rotor_mix(rotor_speeds))

    def hover_state(self, position: np.ndarray, psi=0.0) -> np.ndarray:
        """State ``(12, m)`` at rest at ``position (3, m)`` [m] with yaw ``psi`` [rad]."""
        position = np.asarray(position, dtype=float)
        x = np.zeros((N_STATES,) + position.shape[1:])
        x[0:3] = position
        x[8] = psi
        return x
