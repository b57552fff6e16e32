"""Chapter 2's ground-robot controllers, batched over robots: kinematic tracking (2.17)-(2.33) and torques (2.39)-(2.46).

Every function takes component-major arrays (one column per robot) and
depends only on the robot's own state and the leader's broadcast: a robot's
command is local by construction.  The printed equations carry errata; the
forms here are the corrected ones of ``specs/ch2-uav-ugv.md``:

* (2.17)-(2.18) with ``atan2`` and ``w_r = (x' y'' - y' x'') / (x'^2 + y'^2)`` (E4);
* (2.23) with ``R(theta)^T``, the robot-frame error of Kanayama and Fierro-Lewis (E5);
* (2.31)-(2.32): ``v_c = [R(theta)^T p_r']_x + K_x e_x``, the exact feed-forward (E7);
* (2.45) with ``+gamma sign(e_v)``, the sign (2.46) and its proof need (E11).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..dynamics.unicycle import Unicycle, apply2
from ..errors import ModelError
from ..params import positive

__all__ = [
    "TrackingGains",
    "TorqueGains",
    "robot_frame_error",
    "virtual_unicycle",
    "turn_rate",
    "REST_SPEED",
    "kinematic_command",
    "tvf_reference",
    "tvf_command",
    "robust_torque",
    "torque_switch",
    "velocity_servo_torque",
]

_J = np.array([[0.0, -1.0], [1.0, 0.0]])


@dataclass(frozen=True)
class TrackingGains:
    """Gains of the velocity commands (2.24) and (2.31)-(2.33).

    Attributes
    ----------
    Kx : float   [1/s]
    Ky : float   [1/m^2]
    Ktheta : float   [1/m]
    Kv : float   [m/s]
    robustifier : bool
        Add the term ``xi_w`` of (2.33) (the spec finds it changes little; on by the thesis).
    """

    Kx: float = 1.2
    Ky: float = 1.2
    Ktheta: float = 1.5
    Kv: float = 5.0
    robustifier: bool = True

    def __post_init__(self) -> None:
        for name, unit in (("Kx", "1/s"), ("Ky", "1/m^2"), ("Ktheta", "1/m"), ("Kv", "m/s")):
            object.__setattr__(self, name, positive(name, getattr(self, name), unit=unit))


@dataclass(frozen=True)
class TorqueGains:
    """Gains of the robust torque law (2.44)-(2.45).

    Attributes
    ----------
    K4 : (2,) array   diagonal of ``K_4`` [1/s]
    gamma : (2,) array
        Sign-term amplitudes [N, N m]; Assumption 5 needs ``gamma_i > |tau_d,i|``.
    boundary_layer : (2,) array or None
        ``phi`` of ``sat(e_v / phi)`` replacing ``sign(e_v)`` [m/s, rad/s]; None for the sign.
    """

    K4: tuple[float, float] = (1.5, 1.5)
    gamma: tuple[float, float] = (1.15, 0.435)
    boundary_layer: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        for name in ("K4", "gamma") + (("boundary_layer",) if self.boundary_layer is not None else ()):
            value = tuple(getattr(self, name))
            if len(value) != 2:
                raise ModelError(f"{name} = {list(value)}: expected two numbers (linear, angular)")
            unit = {"K4": "1/s", "gamma": "N, N m", "boundary_layer": "m/s, rad/s"}[name]
            checked = tuple(positive(f"{name}[{k}]", v, unit=unit) for k, v in enumerate(value))
            object.__setattr__(self, name, np.array(checked))

    def require_bound(self, bound: np.ndarray) -> None:
        """Assumption 5: ``gamma_i > bound_i`` (the disturbance bound [N, N m])."""
        bound = np.asarray(bound, dtype=float)
        bad = np.flatnonzero(~(self.gamma > bound))
        if bad.size:
            i = int(bad[0])
            raise ModelError(
                f"gamma[{i}] = {self.gamma[i]:g} does not exceed the disturbance bound "
                f"{bound[i]:g} (Assumption 5 needs gamma_i > tau_d,max,i): raise it"
            )


def _rotate_to_body(theta: np.ndarray, vec: np.ndarray) -> np.ndarray:
    """``R(theta)^T vec`` for ``vec (2, m)``."""
    c, s = np.cos(theta), np.sin(theta)
    return np.stack([c * vec[0] + s * vec[1], -s * vec[0] + c * vec[1]])


def robot_frame_error(q: np.ndarray, q_r: np.ndarray) -> np.ndarray:
    """(2.23), corrected (E5): ``[e_x, e_y] = R(theta)^T (p_r - p)``, ``e_theta = theta_r - theta``; ``(3, m)``."""
    e = np.empty_like(q)
    e[:2] = _rotate_to_body(q[2], q_r[:2] - q[:2])
    e[2] = q_r[2] - q[2]
    return e


#: Reference speed [m/s] below which the turn rate of (2.18) is faded out (spec A3).
REST_SPEED = 1e-3


def turn_rate(pdot: np.ndarray, pddot: np.ndarray) -> np.ndarray:
    """``(x' y'' - y' x'') / (x'^2 + y'^2 + v_0^2)``: the heading rate of a moving reference, ``(m,)`` [rad/s].

    ``v_0 =`` :data:`REST_SPEED` fades it to 0 as the reference comes to rest, where the heading is
    undefined (the deployment's filtered reference starts at rest): without it the rate jumps from
    the rest value 0 to the flow's turning rate within the first instant.  Above a few ``v_0`` it is
    (2.18) to within ``(v_0 / |p'|)^2``.
    """
    speed2 = pdot[0] ** 2 + pdot[1] ** 2
    return (pdot[0] * pddot[1] - pdot[1] * pddot[0]) / (speed2 + REST_SPEED**2)


def virtual_unicycle(pdot: np.ndarray, pddot: np.ndarray, fallback_heading: np.ndarray):
    """(2.17)-(2.18), corrected (E4): heading, speed and turn rate of a reference point moving at ``pdot``.

    Where the reference is at rest (``|p'| = 0``), the heading is ``fallback_heading`` (the limit
    direction at the start of the deployment, spec A3); the turn rate is :func:`turn_rate`.

    Returns
    -------
    theta_r, v_r, w_r : (m,) arrays   [rad, m/s, rad/s]
    """
    speed2 = pdot[0] ** 2 + pdot[1] ** 2
    theta_r = np.where(speed2 > 0, np.arctan2(pdot[1], pdot[0]), fallback_heading)
    return theta_r, np.sqrt(speed2), turn_rate(pdot, pddot)


def kinematic_command(e: np.ndarray, v_r: np.ndarray, w_r: np.ndarray, gains: TrackingGains) -> np.ndarray:
    """(2.24): ``v_c = v_r cos e_th + K_x e_x``, ``w_c = w_r + (v_r + K_v)(K_y e_y + K_th sin e_th)``; ``(2, m)``."""
    g = gains
    return np.stack([v_r * np.cos(e[2]) + g.Kx * e[0], w_r + (v_r + g.Kv) * (g.Ky * e[1] + g.Ktheta * np.sin(e[2]))])


def _rotate(psi: np.ndarray, vec: np.ndarray) -> np.ndarray:
    c, s = np.cos(psi), np.sin(psi)
    return np.stack([c * vec[0] - s * vec[1], s * vec[0] + c * vec[1]])


def tvf_reference(leader: np.ndarray, o: np.ndarray, odot: np.ndarray, oddot: np.ndarray):
    """(2.25)-(2.27): each robot's reference on the moving curve ``p_r = p_q + R(psi_q) o_j``.

    Parameters
    ----------
    leader : (9,) or (9, m) array
        The leader's broadcast ``[x_q, y_q, psi_q, x_q', y_q', psi_q', x_q'', y_q'', psi_q'']``.
    o, odot, oddot : (2, m) arrays
        The robots' curve offsets ``EFDs(delta_j, tau)`` (centre excluded) and their time derivatives [m, m/s, m/s^2].

    Returns
    -------
    p_r, pdot_r, pddot_r : (2, m) arrays
    """
    leader = np.asarray(leader, dtype=float)
    if leader.ndim == 1:
        leader = leader[:, None]
    p, psi, pd, psid, pdd, psidd = leader[0:2], leader[2], leader[3:5], leader[5], leader[6:8], leader[8]
    Ro, RJo, RJJo = _rotate(psi, o), _rotate(psi, _J @ o), _rotate(psi, _J @ (_J @ o))
    p_r = p + Ro
    pdot_r = pd + psid * RJo + _rotate(psi, odot)
    pddot_r = pdd + psidd * RJo + psid**2 * RJJo + 2 * psid * _rotate(psi, _J @ odot) + _rotate(psi, oddot)
    return p_r, pdot_r, pddot_r


def tvf_command(
    q: np.ndarray,
    e: np.ndarray,
    pdot_r: np.ndarray,
    thetadot_r: np.ndarray,
    leader: np.ndarray,
    o: np.ndarray,
    odot: np.ndarray,
    offset: float,
    gains: TrackingGains,
) -> np.ndarray:
    """(2.31)-(2.33), corrected (E7): the TVF velocity command ``[v_c, w_c]``, ``(2, m)``.

    ``v_c = [R(theta)^T p_r']_x + K_x e_x`` (equal to ``v_q cos(theta - rho_q) + K_x e_x + xi_v``);
    ``w_c = theta_r' + (v_q + K_v)(K_y e_y + K_th sin e_th) + xi_w``, with ``xi_w`` of (2.33) using
    ``|psi_q'|`` when ``gains.robustifier``.  ``offset`` is the robots' ``d`` [m].
    """
    g = gains
    leader = np.asarray(leader, dtype=float).reshape(9, -1)
    v_q = np.hypot(leader[3], leader[4])
    psid = leader[5]
    v_c = _rotate_to_body(q[2], pdot_r)[0] + g.Kx * e[0]
    w_c = thetadot_r + (v_q + g.Kv) * (g.Ky * e[1] + g.Ktheta * np.sin(e[2]))
    if g.robustifier:
        r, s = np.hypot(o[0], o[1]), np.hypot(odot[0], odot[1])
        ey = np.abs(e[1])
        w_c = w_c - ey / (1.0 / g.Ky + ey * offset) * (
            np.abs(psid) * (offset + r) + (v_q + g.Kv) * g.Ktheta * offset + s + g.Kv
        )
    return np.stack([v_c, w_c])


def robust_torque(
    model: Unicycle,
    v: np.ndarray,
    v_c: np.ndarray,
    vdot_c: np.ndarray,
    friction: np.ndarray,
    gains: TorqueGains,
    switch: np.ndarray | None = None,
) -> np.ndarray:
    """(2.39)-(2.45), sign corrected (E11): wheel torques ``[tau_R, tau_L]`` [N m], ``(2, m)``::

        e_v = v_c - v,   f = M v_c' + V_m(theta') v_c + F(v)          (2.39), (2.41)
        tau = B^-1 [ M K_4 e_v + f + gamma (.) sign(e_v) ]             (2.45)

    so that ``M e_v' = -(M K_4 + V_m) e_v + tau_d - gamma (.) sign(e_v)`` (2.46).  With
    ``gains.boundary_layer`` the sign is ``sat(e_v / phi)``.  ``friction`` is ``F(v)``, known to
    the controller (spec A10); ``vdot_c`` the exact derivative of the velocity command.  ``switch``
    overrides ``sign(e_v)`` (:func:`torque_switch` at the start of a step, held over its stages).
    """
    e_v = v_c - v
    f = apply2(model.M, vdot_c) + model.coriolis(v, v_c) + friction
    switch = torque_switch(v, v_c, gains) if switch is None else switch
    return apply2(model.B_inv, apply2(model.M, gains.K4[:, None] * e_v) + f + gains.gamma[:, None] * switch)


def torque_switch(v: np.ndarray, v_c: np.ndarray, gains: TorqueGains) -> np.ndarray:
    """The discontinuous term of (2.45): ``sign(v_c - v)``, or ``sat((v_c - v) / phi)`` with a boundary layer."""
    e_v = v_c - v
    phi = gains.boundary_layer
    return np.sign(e_v) if phi is None else np.clip(e_v / phi[:, None], -1.0, 1.0)


def velocity_servo_torque(model: Unicycle, v: np.ndarray, v_c: np.ndarray, gains: TorqueGains) -> np.ndarray:
    """Case 1 of section 2.5, variant 1c of the spec: a model-free velocity servo ``tau = B^-1 M K_4 (v_c - v)``."""
    return apply2(model.B_inv, apply2(model.M, gains.K4[:, None] * (v_c - v)))
