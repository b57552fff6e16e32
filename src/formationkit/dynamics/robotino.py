"""The Robotino's three omni-wheels (2.53): wheel speeds from body velocities, and back.

Chapter 2's experiments drive Festo Robotinos as unicycles: ``v_x = v_c``,
``v_y = 0``, ``w = w_c`` in the body frame, and (2.53) turns that into the three
wheel speeds::

    [phi_1', phi_2', phi_3'] = (1 / R_w) [[-sqrt(3)/2, 1/2, L],
                                          [ 0,        -1,   L],
                                          [ sqrt(3)/2, 1/2, L]] [v_x, v_y, w]

(the closed form of the printed inverse, checked by multiplication).  The
thesis gives neither ``R_w`` nor ``L`` (spec M4); the defaults are the
OpenRobotino API's drive layout: ``rw = 0.037 m`` (wheel radius) and
``rb = 0.13 m`` (centre to wheel).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..params import positive

__all__ = ["OmniWheels"]


@dataclass(frozen=True, eq=False)
class OmniWheels:
    """The wheel map (2.53) of a three-wheeled omnidirectional base.

    Parameters
    ----------
    wheel_radius : float
        ``R_w`` [m].
    centre_distance : float
        ``L``, from the centre of the base to each wheel [m].
    """

    wheel_radius: float = 0.037
    centre_distance: float = 0.13

    def __post_init__(self) -> None:
        object.__setattr__(self, "wheel_radius", positive("wheel_radius", self.wheel_radius, unit="m"))
        object.__setattr__(self, "centre_distance", positive("centre_distance", self.centre_distance, unit="m"))
        h = math.sqrt(3.0) / 2.0
        L = self.centre_distance
        W = np.array([[-h, 0.5, L], [0.0, -1.0, L], [h, 0.5, L]]) / self.wheel_radius
        W_inv = np.linalg.inv(W)
        for name, value in (("matrix", W), ("inverse", W_inv)):
            value.setflags(write=False)
            object.__setattr__(self, name, value)

    def wheel_speeds(self, body: np.ndarray) -> np.ndarray:
        """(2.53): wheel speeds [rad/s] ``(3, m)`` of body velocities ``[v_x, v_y, w]`` ``(3, m)`` [m/s, m/s, rad/s]."""
        return self.matrix @ body

    def body_velocities(self, wheels: np.ndarray) -> np.ndarray:
        """The inverse of (2.53) (its printed form): body velocities of wheel speeds ``(3, m)``."""
        return self.inverse @ wheels

    def unicycle_wheel_speeds(self, v: np.ndarray) -> np.ndarray:
        """Wheel speeds of unicycle commands ``[v, w]`` ``(2, m)``, driven with ``v_y = 0``."""
        return self.matrix[:, [0, 2]] @ v
