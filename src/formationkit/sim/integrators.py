"""Fixed-step integrators over the flat closed-loop state.

Discontinuous terms (the switching function (4.58)) are evaluated once at the
start of a step and held over its stages (``held``), which keeps RK4's
stages consistent and makes chattering a property of ``dt``, not of the
stage layout.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..enums import Integrator

__all__ = ["Integrator", "rk4_step", "euler_step"]


def rk4_step(f: Callable, t: float, X: np.ndarray, t_next: float, first):
    """Classical fourth-order Runge-Kutta step from ``t`` to ``t_next``.

    ``first = f(t, X)`` is the evaluation at the step start.  ``t_next`` is
    passed (not ``t + dt``) so that the last stage of one step and the first
    stage of the next ask for the very same time, and time-dependent
    references are computed once for both.
    """
    dt = t_next - t
    t_mid = t + 0.5 * dt
    held = first.held
    k1 = first.dX
    k2 = f(t_mid, X + (0.5 * dt) * k1, held).dX
    k3 = f(t_mid, X + (0.5 * dt) * k2, held).dX
    k4 = f(t_next, X + dt * k3, held).dX
    k2 += k3
    k2 *= 2.0
    k2 += k1
    k2 += k4
    k2 *= dt / 6.0
    k2 += X
    return k2


def euler_step(f: Callable, t: float, X: np.ndarray, t_next: float, first):
    """Explicit Euler step from ``t`` to ``t_next``; ``first`` is the evaluation at ``t``."""
    return X + (t_next - t) * first.dX
