"""Wheeled ground robots of chapter 2: the offset-point unicycle (2.10)-(2.11) and its dynamics (2.12)-(2.15).

Batched component-major: a fleet of ``m`` robots has postures ``q (3, m)``
(``[x, y, theta]`` of the point c at distance ``d`` ahead of the rear axle,
in m, m, rad) and body velocities ``v (2, m)`` (``[v, w]`` in m/s, rad/s).

Kinematics (2.11)::

    q' = S^T(theta) v,   S^T = [[cos th, -d sin th], [sin th, d cos th], [0, 1]]

Dynamics (2.12)-(2.13), wheel torques ``tau = [tau_R, tau_L]`` [N m]::

    M v' + V_m(theta') v + F(v) + tau_d = B tau
    M   = diag(m + 2 I_w / R_w^2,  I + 2 L_w^2 I_w / R_w^2)
    V_m = [[0, -m_c d theta'], [m_c d theta', 0]]      (skew-symmetric: Remark 2.1)
    B   = [[1, 1], [L_w, -L_w]] / R_w

The thesis gives ``m = 15 kg``, ``I = 0.71 kg m^2``, ``R_w = 0.1 m``,
``L_w = 0.32 m``, ``d = 0.05 m`` (L783) but not ``m_c``, ``m_w``, ``I_w``,
``I_c``, ``I_m``: ``I_w = 0`` and ``m_c = m`` by default (spec M6).  Friction
and disturbance of the thesis's simulation (L785-789) are
:func:`thesis_friction` and :func:`thesis_disturbance`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..params import positive

__all__ = ["UnicycleParams", "Unicycle", "thesis_friction", "thesis_disturbance", "THESIS_DISTURBANCE_BOUND", "apply2"]

#: ``|tau_d,i(t)| <= bound_i`` for every ``eta`` in [0, 1] (Assumption 5, L785): [N, N m].
THESIS_DISTURBANCE_BOUND = np.array([1.0, 0.42])


def apply2(A: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``A @ x`` for a 2x2 ``A`` and ``x (2, m)``, written out element by element.

    A matrix product's rounding depends on the batch (BLAS kernels and
    blocking); this does not, so a fleet's arrays give every robot exactly
    what it would get alone.
    """
    return np.stack([A[0, 0] * x[0] + A[0, 1] * x[1], A[1, 0] * x[0] + A[1, 1] * x[1]])


@dataclass(frozen=True)
class UnicycleParams:
    """Physical parameters of a differential-drive robot (SI units; thesis values as defaults).

    Attributes
    ----------
    mass : float
        ``m = m_c + 2 m_w`` [kg].
    inertia : float
        ``I = I_c + m_c d^2 + 2 m_w L_w^2 + 2 I_m`` about the vertical axis [kg m^2].
    wheel_radius : float
        ``R_w`` [m].
    half_track : float
        ``L_w``, half the distance between the wheels [m].
    offset : float
        ``d``, distance of the controlled point c ahead of the rear axle [m] (0 allowed).
    body_mass : float or None
        ``m_c`` [kg], in the Coriolis matrix ``V_m``; None: ``mass`` (spec M6).
    wheel_inertia : float
        ``I_w`` [kg m^2] of each wheel about its axle (0 allowed, spec M6).
    """

    mass: float = 15.0
    inertia: float = 0.71
    wheel_radius: float = 0.1
    half_track: float = 0.32
    offset: float = 0.05
    body_mass: float | None = None
    wheel_inertia: float = 0.0

    def __post_init__(self) -> None:
        for name, unit in (("mass", "kg"), ("inertia", "kg m^2"), ("wheel_radius", "m"), ("half_track", "m")):
            object.__setattr__(self, name, positive(name, getattr(self, name), unit=unit))
        object.__setattr__(self, "offset", positive("offset", self.offset, unit="m", allow_zero=True))
        object.__setattr__(
            self, "wheel_inertia", positive("wheel_inertia", self.wheel_inertia, unit="kg m^2", allow_zero=True)
        )
        mc = self.mass if self.body_mass is None else positive("body_mass", self.body_mass, unit="kg")
        object.__setattr__(self, "body_mass", mc)


@dataclass(frozen=True, eq=False)
class Unicycle:
    """The robot model; every method is batched over robots (last axis).

    Parameters
    ----------
    params : UnicycleParams
    """

    params: UnicycleParams = field(default_factory=UnicycleParams)

    def __post_init__(self) -> None:
        p = self.params
        Rw, Lw, Iw = p.wheel_radius, p.half_track, p.wheel_inertia
        M = np.diag([p.mass + 2 * Iw / Rw**2, p.inertia + 2 * Lw**2 * Iw / Rw**2])
        B = np.array([[1.0, 1.0], [Lw, -Lw]]) / Rw
        for name, value in (("M", M), ("B", B), ("M_inv", np.linalg.inv(M)), ("B_inv", np.linalg.inv(B))):
            value.setflags(write=False)
            object.__setattr__(self, name, value)

    def kinematics(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """(2.11): ``q' = S^T(theta) v`` for ``q (3, m)``, ``v (2, m)``; returns ``(3, m)``."""
        d = self.params.offset
        c, s = np.cos(q[2]), np.sin(q[2])
        lin, ang = v[0], v[1]
        return np.stack([c * lin - d * s * ang, s * lin + d * c * ang, ang])

    def coriolis(self, v: np.ndarray, x: np.ndarray | None = None) -> np.ndarray:
        """``V_m(theta') x`` of (2.12) with ``theta' = w = v[1]`` (``x`` defaults to ``v``), ``(2, m)``.

        ``V_m(theta') v = [-m_c d w^2, m_c d v w]``; (2.41) applies it to the command ``v_c``.
        """
        x = v if x is None else x
        kw = self.params.body_mass * self.params.offset * v[1]
        return np.stack([-kw * x[1], kw * x[0]])

    def acceleration(self, v: np.ndarray, tau: np.ndarray, friction: np.ndarray, disturbance: np.ndarray) -> np.ndarray:
        """(2.12)-(2.13) solved for ``v'``: ``M^-1 (B tau - V_m v - F - tau_d)``, all ``(2, m)``."""
        return apply2(self.M_inv, apply2(self.B, tau) - self.coriolis(v) - friction - disturbance)

    def computed_torque(self, v: np.ndarray, u: np.ndarray, friction: np.ndarray) -> np.ndarray:
        """(2.14): wheel torques ``B^-1 (M u + V_m v + F)`` that give ``v' = u - M^-1 tau_d`` (2.15)."""
        return apply2(self.B_inv, apply2(self.M, u) + self.coriolis(v) + friction)

    def wheel_speeds(self, v: np.ndarray) -> np.ndarray:
        """Right and left wheel speeds ``[phi_R', phi_L']`` [rad/s] of body velocities ``v (2, m)``."""
        p = self.params
        return np.stack([v[0] + p.half_track * v[1], v[0] - p.half_track * v[1]]) / p.wheel_radius


def thesis_friction(v: np.ndarray, eta: np.ndarray) -> np.ndarray:
    """Friction of the thesis's simulation (L787): ``F = [0.1 eta v, 0.12 (1 - eta) w]`` [N, N m].

    ``eta (m,)`` is one seeded U[0, 1) draw per robot (the thesis's ``delta_j``, spec A9).
    """
    return np.stack([0.1 * eta * v[0], 0.12 * (1.0 - eta) * v[1]])


def thesis_disturbance(t: float, eta: np.ndarray) -> np.ndarray:
    """Disturbance of the thesis's simulation (L785) [N, N m], ``(2, m)``::

        tau_d = [0.7 exp(-0.5 t) + 0.3 eta cos 2t,  0.3 exp(-0.3 eta t) + 0.12 sin 3t]

    bounded by :data:`THESIS_DISTURBANCE_BOUND` for every ``eta`` in [0, 1].
    """
    eta = np.asarray(eta, dtype=float)
    return np.stack(
        [
            0.7 * np.exp(-0.5 * t) + 0.3 * eta * np.cos(2 * t),
            0.3 * np.exp(-0.3 * eta * t) + 0.12 * np.sin(3 * t) + 0.0 * eta,
        ]
    )
