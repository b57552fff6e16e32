"""The virtual force of chapter 2's deployment (2.19)-(2.22), and chapter 3's alike: flow onto ``H = 0``.

A point-mass particle moving at ``p' = F(p)`` with::

    F(p) = -lambda_1 H(p) grad H(p) / (|grad H(p)|^2 + epsilon)

has ``dH/dt = -lambda_1 H |grad H|^2 / (|grad H|^2 + epsilon)``: with
``epsilon = 0``, ``H(p(t)) = H(p(0)) exp(-lambda_1 t)`` exactly (2.22), for any
scale of ``H``.  ``F`` is undefined where ``grad H = 0`` (the critical points
of ``H``: an interior extremum, saddles, acnodes), and unbounded near a
critical point where ``H != 0``; ``epsilon > 0`` regularizes it there and
changes the flow only where ``|grad H|^2`` is comparable to ``epsilon``.
:func:`deployment_velocity` also says which points were in that region.
"""

from __future__ import annotations

import numpy as np

__all__ = ["deployment_velocity", "flow_endpoints", "integrate_flow"]


def deployment_velocity(H, points: np.ndarray, lambda1: float, epsilon: float = 0.0):
    """(2.22): the particle velocity ``F (2, m)`` [m/s] at ``points (2, m)``, and where it was regularized.

    Parameters
    ----------
    H : ImplicitPolynomial
        The shape's implicit polynomial (``value_and_gradient(x, y)``).
    points : (2, m) array   [m]
    lambda1 : float
        Decay rate of ``H`` [1/s].
    epsilon : float
        Regularization of ``|grad H|^2`` (in H's units squared per m^2; 0 for the exact force).

    Returns
    -------
    F : (2, m) array
    regularized : (m,) bool array
        Points where ``|grad H|^2 < 10 epsilon`` (the flow there is slowed by more than 9 %).
    """
    value, grad = H.value_and_gradient(points[0], points[1])
    grad = np.moveaxis(np.asarray(grad, dtype=float), -1, 0).reshape(2, -1)
    norm2 = grad[0] ** 2 + grad[1] ** 2
    F = -lambda1 * np.asarray(value, dtype=float).reshape(-1) / (norm2 + epsilon) * grad
    return F, norm2 < 10.0 * epsilon


def integrate_flow(velocity, starts: np.ndarray, duration: float, steps: int = 160) -> np.ndarray:
    """Where ``p' = velocity(p)`` takes ``starts (d, m)`` in ``duration`` [s] (RK4, ``steps`` steps)."""
    p = np.array(starts, dtype=float)
    dt = duration / steps
    for _ in range(steps):
        k1 = velocity(p)
        k2 = velocity(p + 0.5 * dt * k1)
        k3 = velocity(p + 0.5 * dt * k2)
        k4 = velocity(p + dt * k3)
        p = p + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return p


def flow_endpoints(
    H, starts: np.ndarray, lambda1: float, epsilon: float = 0.0, *, decades: float = 8.0, steps: int = 160
) -> np.ndarray:
    """Where the flow (2.22) takes particles started at ``starts (2, m)``: over ``t = decades ln 10 / lambda_1``.

    Along the exact flow ``|H|`` falls by ``decades`` orders of magnitude in that time; a particle that
    ends off the curve was caught by a critical point of ``H`` where it vanishes (an acnode), the only
    place other than the curve where the flow can stop with ``H = 0``.
    """
    return integrate_flow(
        lambda x: deployment_velocity(H, x, lambda1, epsilon)[0], starts, decades * np.log(10.0) / lambda1, steps
    )
