"""Naive reference for protocol (4.34): a Python loop over agents and in-neighbours.

This is the straightforward implementation the batched engine is measured
against (``formationkit bench``, so it ships with the package) and
cross-checked with (``tests/test_reference.py``):
same equations, same RK4, one agent at a time.  It is deliberately not
vectorized over agents; it is not used by formationkit itself.
"""

from __future__ import annotations

import numpy as np


def simulate_naive(loop, X0: np.ndarray, dt: float, n_steps: int) -> np.ndarray:
    """Integrate ``loop`` (a :class:`~formationkit.sim.runtime.Runtime` of linear agents running
    ObserverProtocol, u_0 = 0) with RK4, agent by agent.

    Only the runtime's layout (where each agent's state lives in the flat vector) is borrowed.
    Returns the final flat state in the engine's layout.
    """
    a = loop.mission.agent
    A, B, C = a.A, a.B, a.C
    g = loop.protocol.gains
    K, F, Q = g.K, g.F, g.Q
    Acl = A + B @ K
    n = a.n
    N = loop.topology.n_followers
    Bp = np.linalg.pinv(B)
    in_nbrs = [[] for _ in range(N + 1)]
    for j, i, w in zip(loop.topology.sources, loop.topology.targets, loop.topology.weights):
        in_nbrs[int(i)].append((int(j), float(w)))

    def unpack(X):
        x, z = loop.mission.formation_states(X), loop.law_states(X)  # the engine's layout: one column per agent
        return (
            [x[:, i] for i in range(N + 1)],
            [z[:n, i] for i in range(N + 1)],
            [z[n : 2 * n, i] for i in range(N + 1)],
            [z[2 * n, i] for i in range(N + 1)],
        )

    def rhs(t, X):
        x, v, w, c = unpack(X)
        h, hdot = loop.mission.formation.evaluate(t)
        h, hdot = h.T, hdot.T  # one row per follower
        s = [-(C @ x[0])]
        for i in range(1, N + 1):
            s.append(C @ (v[i] + h[i - 1]) - C @ x[i])
        dX = np.zeros_like(X)
        dx, dz = loop.mission.formation_states(dX), loop.law_states(dX)
        dx[:, 0] = A @ x[0]
        for i in range(1, N + 1):
            pi = np.zeros(C.shape[0])
            for j, aij in in_nbrs[i]:
                pi += aij * (s[i] - s[j])
            mu = w[i] @ Q @ w[i]
            u_r = Bp @ (hdot[i - 1] - A @ h[i - 1])
            u = u_r + K @ v[i]
            dx[:, i] = A @ x[i] + B @ u
            dz[:n, i] = Acl @ v[i] + F @ ((c[i] + mu) * pi)
            dz[n : 2 * n, i] = A @ w[i] + B @ (K @ v[i]) + F @ (C @ w[i] - pi)
            dz[2 * n, i] = pi @ pi
        return dX

    X = np.array(X0, dtype=float)
    for k in range(n_steps):
        t = k * dt
        k1 = rhs(t, X)
        k2 = rhs(t + dt / 2, X + dt / 2 * k1)
        k3 = rhs(t + dt / 2, X + dt / 2 * k2)
        k4 = rhs(t + dt, X + dt * k3)
        X = X + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return X
