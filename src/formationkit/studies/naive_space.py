"""Naive reference for chapter 3's deployment in space: a Python loop over robots, neighbours by brute force.

This is the straightforward implementation the batched :class:`~formationkit.sim.space.SpaceRuntime`
is measured against (``formationkit bench``, the ``space-deployment`` entry, so it ships with the
package) and cross-checked with (``tests/test_bench_space.py``): the same equations, the same
integrator, one robot at a time, scalars only:

* each robot's ``k`` nearest other robots, found by a brute-force scan of the whole fleet
  (:func:`nearest_naive`: O(N) per robot, O(N^2) per step, where the runtime builds a KD-tree,
  O(N log N)), once at the start of every step and held over its stages, like the runtime's
  ``begin_step``;
* the parallel term (3.11) ``u^DP = -lambda_1 H grad H / (|grad H|^2 + epsilon)``, from the
  in-plane polynomial's ``value_and_gradient`` at that one robot's plane coordinates;
* the normal term (3.12) ``u^DN = -lambda_2 D mu``;
* the coordination term (3.13), the springs to those neighbours with the adaptive gain ``K_rr``,
  in the plan's reading (one-sided, printed or unit);
* holonomic robots (3.4): ``p' = u``.

The scan is "naive" in its algorithm, not in its arithmetic: for each robot it computes the squared
distances to all robots in one numpy pass and keeps the ``k`` smallest; a pure-Python double loop
would cost N^2 interpreted iterations per step (1e8 at N = 1e4, about a minute) and measure the
interpreter rather than the algorithm.  Everything else is scalar Python.  Only the runtime's
layout, its law's parameters and the curve's implicit polynomial are borrowed.  It is deliberately
not vectorized over robots; it is not used by formationkit itself.  Fixed curves only (no
``[mission.motion]``).
"""

from __future__ import annotations

import math

import numpy as np

from ..enums import Integrator
from ..errors import SimulationError
from ..plants.holonomic import HolonomicPlant
from ..protocols.space_deployment import Spring

__all__ = ["simulate_naive_space", "nearest_naive"]


def nearest_naive(P: np.ndarray, i: int, k: int) -> list[int]:
    """The ``k`` robots nearest robot ``i`` (columns of ``P (3, N)``, itself excluded), nearest first.

    A brute-force scan: the squared distance to every robot, then the ``k`` smallest.  (Exact ties,
    which random positions do not produce, may be ordered differently from the runtime's KD-tree.)
    """
    d2 = (P[0] - P[0, i]) ** 2 + (P[1] - P[1, i]) ** 2 + (P[2] - P[2, i]) ** 2
    d2[i] = np.inf
    cand = np.argpartition(d2, k - 1)[:k] if k < d2.size else np.arange(d2.size)
    order = sorted((float(d2[j]), int(j)) for j in cand if j != i)
    return [j for _, j in order[:k]]


def simulate_naive_space(
    runtime, X0: np.ndarray, dt: float, n_steps: int, integrator: Integrator | str | None = None
) -> np.ndarray:
    """Integrate a :class:`~formationkit.sim.space.SpaceRuntime` of holonomic robots robot by robot.

    Parameters
    ----------
    runtime : Runtime
    X0 : array
        Flat initial state in the runtime's layout.
    dt : float
        Step [s].
    n_steps : int
    integrator : Integrator or str, optional
        ``"euler"`` or ``"rk4"``; default the plan's ``simulation.integrator``.

    Returns the final flat state in the runtime's layout.

    Raises
    ------
    SimulationError
        The robots are not holonomic, the curve moves, or the integrator is adaptive.
    """
    mission = runtime.mission  # the chapter's closed loop: its views of the flat state
    law = mission.law
    if not isinstance(mission.plant, HolonomicPlant):
        raise SimulationError(
            f"the naive space deployment loop needs holonomic robots (kind = 'holonomic'), got {mission.group.kind!r}"
        )
    if law.frame.moving:
        raise SimulationError("the naive space deployment loop covers a fixed curve only ([mission.motion] is set)")
    scheme = Integrator(integrator if integrator is not None else mission.plan.settings.integrator)
    if scheme not in (Integrator.EULER, Integrator.RK4):
        raise SimulationError(f"the naive space deployment loop integrates with 'euler' or 'rk4', got {scheme.value!r}")
    H = law.H
    H2 = H.planar  # the in-plane polynomial, evaluated at one robot's (u, v) at a time
    R = [[float(H.R[a, b]) for b in range(3)] for a in range(3)]
    o = [float(c) for c in H.p]
    mu = [R[0][2], R[1][2], R[2][2]]
    lam1, lam2, eps = law.lambda1, law.lambda2, law.epsilon
    Ds, k_nb, H0, K_near, K_far = law.secure_distance, law.neighbours, law.H0, law.Krr_near, law.Krr_far
    spring = law.spring
    N = mission.N

    def velocity(x, y, z, nbrs, P):
        """(3.11) + (3.12) + (3.13) for one robot at ``(x, y, z)`` with neighbours ``nbrs`` (columns of ``P``)."""
        dx, dy, dz = x - o[0], y - o[1], z - o[2]  # plane coordinates, summed as PlanarImplicit3D does
        u = dx * R[0][0] + dy * R[1][0] + dz * R[2][0]
        v = dx * R[0][1] + dy * R[1][1] + dz * R[2][1]
        w = dx * R[0][2] + dy * R[1][2] + dz * R[2][2]
        value, grad = H2.value_and_gradient(u, v)
        Hv, gu, gv = float(value), float(grad[0]), float(grad[1])
        g = [gu * R[0][0] + gv * R[0][1], gu * R[1][0] + gv * R[1][1], gu * R[2][0] + gv * R[2][1]]
        norm2 = g[0] * g[0] + g[1] * g[1] + g[2] * g[2]
        a = -(lam1 * Hv + 0.0) / (norm2 + eps)  # (3.11), a fixed curve: dH/dt = 0
        b = -(lam2 * w + 0.0)  # (3.12), a fixed plane
        K = K_near if abs(Hv) < H0 else K_far
        c = [0.0, 0.0, 0.0]  # (3.13)
        p = (x, y, z)
        for j in nbrs:
            diff = [p[0] - P[0][j], p[1] - P[1][j], p[2] - P[2][j]]
            dist = math.sqrt(diff[0] * diff[0] + diff[1] * diff[1] + diff[2] * diff[2])
            gap = Ds - dist
            if spring is Spring.ONE_SIDED:
                gap = max(gap, 0.0)
            elif spring is Spring.UNIT:
                gap = gap / dist if dist > 0 else 0.0
            for m in range(3):
                c[m] = c[m] + K * gap * diff[m]
        return [a * g[m] + b * mu[m] + c[m] for m in range(3)]

    def rhs(X, nbrs):
        cols = mission.views(X)[1].tolist()  # the positions (3, N)
        rates = [velocity(cols[0][i], cols[1][i], cols[2][i], nbrs[i], cols) for i in range(N)]
        dX = np.empty_like(X)
        mission.views(dX)[0][:] = np.array(rates, dtype=float).T  # (3.4): p' = u
        return dX

    X = np.array(X0, dtype=float)
    for k in range(n_steps):
        t, t_next = k * dt, (k + 1) * dt
        step = t_next - t
        P = mission.views(X)[1]
        nbrs = [nearest_naive(P, i, k_nb) for i in range(N)]  # once per step, held over the stages
        k1 = rhs(X, nbrs)
        if scheme is Integrator.EULER:
            X = X + step * k1
            continue
        k2 = rhs(X + (0.5 * step) * k1, nbrs)
        k3 = rhs(X + (0.5 * step) * k2, nbrs)
        k4 = rhs(X + step * k3, nbrs)
        X = X + (step / 6.0) * (2.0 * (k2 + k3) + k1 + k4)  # RK4 summed in the engine's order
    return X
