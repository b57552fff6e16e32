"""Fixed-step integrators over the flat closed-loop state.

Discontinuous terms (the switching function (4.58)) are evaluated once at the
start of a step and held over its stages (``held``), which keeps RK4's
stages consistent and makes chattering a property of ``dt``, not of the
stage layout.
"""

from __future__ import annotations

from collections.abc import Callable
from enum import Enum

import numpy as np

__all__ = ["Integrator", "rk4_step", "euler_step"]


class Integrator(str, Enum):
    """Integration schemes a scenario may choose."""

    RK4 = "rk4"
    EULER = "euler"
    ADAPTIVE = "adaptive"


def rk4_step(f: Callable, t: float, X: np.ndarray, dt: float, first):
    """Classical fourth-order Runge-Kutta step; ``first = f(t, X)`` is the evaluation at the step start."""
    held = first.held
    k1 = first.dX
    k2 = f(t + 0.5 * dt, X + (0.5 * dt) * k1, held).dX
    k3 = f(t + 0.5 * dt, X + (0.5 * dt) * k2, held).dX
    k4 = f(t + dt, X + dt * k3, held).dX
    return X + (dt / 6.0) * (k1 + 2.0 * (k2 + k3) + k4)


def euler_step(f: Callable, t: float, X: np.ndarray, dt: float, first):
    """Explicit Euler step; ``first`` is the evaluation at the step start."""
    return X + dt * first.dX
