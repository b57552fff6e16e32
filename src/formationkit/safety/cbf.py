"""The distributed safety filter ``[safety] filter = "cbf"``: barrier certificates on chapter 4's commands.

Each follower ``i`` minimally modifies its nominal command ``u_hat_i`` (the protocol's (4.25), (4.34) or
(4.56)) so that a barrier constraint holds with every node ``j`` it hears (the links in force at the
step: the graph, its schedule, range links and faults), in the style of the Robotarium's barrier
certificates (Wang, Ames & Egerstedt, "Safety barrier certificates for collisions-free multirobot
systems", IEEE T-RO 2017).  With ``h_ij = |p_i - p_j|^2 - D_s^2`` (``D_s`` the safety distance):

* single integrators ``p' = u``: ``h' >= -gamma h``, i.e. ``2 (p_i - p_j)^T (u_i - u_j) >= -gamma h_ij``;
* double integrators ``p'' = u`` (Example-2's formation-level model (4.76) among them): the exponential
  barrier ``h'' + 2 gamma h' + gamma^2 h >= 0`` (both roots at ``-gamma``), i.e.
  ``2 (p_i - p_j)^T (u_i - u_j) >= -(2 |v_i - v_j|^2 + 4 gamma (p_i - p_j)^T (v_i - v_j) + gamma^2 h_ij)``,
  which keeps ``h >= 0`` from any start with ``h >= 0`` and ``h' + gamma h >= 0``.

Obstacles (``[[obstacles]]``, at rest or moving) add ``h = |p_i - c(t)|^2 - (R + D_s/2)^2`` per follower, all of
it its own, with the obstacle's motion ``c'``, ``c''`` in its derivatives.
The pair's constraint is shared: each side takes half of its right-hand side when both hear each other
and both filter (the Robotarium's decentralized split; the two halves add up to the pair's constraint);
a follower takes all of it towards a node that does not hear it or does not filter (the leader, whose
input ``u_0`` is its own, taken as zero in the constraint: under (4.56) the followers do not know it).  Each follower then solves ``min |u - u_hat|^2  s.t.  n_k^T u >= b_k`` over its
constraints, a projection onto a polyhedron:

* with no violated constraint the answer is ``u_hat`` itself;
* otherwise the projection onto one violated half-space, ``u_hat + (b_k - n_k^T u_hat) n_k / |n_k|^2``, is
  the answer when it satisfies all the agent's constraints (the feasible set lies in that half-space, so
  the projection onto the larger set that lands in the smaller is the projection onto the smaller): a
  closed form, batched over the followers, which decides nearly every case;
* else the agent's small QP is solved by Clarabel (an interior-point conic solver, already installed
  with cvxpy for the LMI design; chosen over OSQP for its accuracy at default settings, which the
  constraints' satisfaction needs).  An infeasible QP (a follower squeezed from opposite sides) keeps
  the projection onto its most violated constraint, and is counted.

Neighbours' positions and velocities are read as they are at the evaluation over the links in force:
output delays and losses do not apply to what the filter reads (they would need the channel to carry a
message of the filter's own).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ScenarioError
from .obstacles import ObstacleMotion

__all__ = ["BarrierFilter", "barrier_order", "solve_agent_qp", "filter_commands"]

#: Relative slack below which a constraint counts as satisfied (floating-point rounding of ``n^T u``).
FEASIBILITY_RTOL = 1e-9


def barrier_order(A: np.ndarray, B: np.ndarray) -> int:
    """1 for single integrators ``p' = u`` (``A = 0``, ``B = I``), 2 for double integrators ``[p; v]' = [v; u]``.

    Parameters
    ----------
    A : numpy.ndarray
        ``(n, n)`` of the model (4.4).
    B : numpy.ndarray
        ``(n, p)``.

    Raises
    ------
    ScenarioError
        Any other model: the filter's barriers are those of single and double integrators.
    """
    n, p = B.shape
    if n == p and not A.any() and np.array_equal(B, np.eye(n)):
        return 1
    if n == 2 * p:
        A2 = np.zeros((n, n))
        A2[:p, p:] = np.eye(p)
        B2 = np.zeros((n, p))
        B2[p:] = np.eye(p)
        if np.array_equal(A, A2) and np.array_equal(B, B2):
            return 2
    raise ScenarioError(
        "safety.filter = 'cbf': the agents' model (4.4) must be single integrators (A = 0, B = I) or double "
        "integrators (x = [p; v], A = [[0, I], [0, 0]], B = [[0], [I]]) of positions [m]"
    )


def solve_agent_qp(u_hat: np.ndarray, normals: np.ndarray, bounds: np.ndarray) -> tuple[np.ndarray, bool]:
    """``argmin |u - u_hat|^2  s.t.  normals @ u >= bounds``, by Clarabel; ``(u, solved)``.

    Parameters
    ----------
    u_hat : numpy.ndarray
        ``(d,)`` the nominal command.
    normals : numpy.ndarray
        ``(K, d)`` the constraints' normals ``n_k``.
    bounds : numpy.ndarray
        ``(K,)`` their bounds ``b_k``.

    Returns
    -------
    (numpy.ndarray, bool)
        The solution, and False (with ``u_hat``) when Clarabel found the constraints infeasible.
    """
    import clarabel
    import scipy.sparse as sp

    d = u_hat.size
    P = sp.identity(d, format="csc")
    A = sp.csc_matrix(-np.asarray(normals, dtype=float))
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    solver = clarabel.DefaultSolver(
        P,
        -np.asarray(u_hat, dtype=float),
        A,
        -np.asarray(bounds, dtype=float),
        [clarabel.NonnegativeConeT(len(bounds))],
        settings,
    )
    result = solver.solve()
    if str(result.status) not in ("Solved", "AlmostSolved"):
        return np.asarray(u_hat, dtype=float), False
    return np.asarray(result.x, dtype=float), True


def _satisfied(normals: np.ndarray, bounds: np.ndarray, u: np.ndarray) -> bool:
    lhs = normals @ u
    scale = np.abs(normals) @ np.abs(u) + np.abs(bounds)
    return bool((lhs - bounds >= -FEASIBILITY_RTOL * scale).all())


def filter_commands(
    u_hat: np.ndarray, dst: np.ndarray, normals: np.ndarray, bounds: np.ndarray
) -> tuple[np.ndarray, int]:
    """Every follower's projection of its command onto its constraints (see the module docstring).

    Parameters
    ----------
    u_hat : numpy.ndarray
        ``(d, N)`` the nominal commands, follower ``i`` in column ``i - 1``.
    dst : numpy.ndarray
        ``(E,)`` the follower (node number ``>= 1``) each constraint belongs to.
    normals : numpy.ndarray
        ``(E, d)``.
    bounds : numpy.ndarray
        ``(E,)``.

    Returns
    -------
    (numpy.ndarray, int)
        The filtered commands ``(d, N)`` and the number of followers whose QP was infeasible.
    """
    u = np.array(u_hat, dtype=float)
    if dst.size == 0:
        return u, 0
    col = dst - 1
    slack = np.einsum("ed,ed->e", normals, u_hat[:, col].T) - bounds
    nn = np.einsum("ed,ed->e", normals, normals)
    violated = (slack < 0) & (nn > 0)
    infeasible = 0
    for i in np.unique(col[violated]):
        mine = np.flatnonzero((col == i) & (nn > 0))
        Ni, bi = normals[mine], bounds[mine]
        base = u_hat[:, i]
        order = mine[np.argsort(slack[mine] / np.sqrt(nn[mine]))]  # most violated first
        done = False
        for e in order:
            if slack[e] >= 0:
                break
            candidate = base - slack[e] / nn[e] * normals[e]
            if _satisfied(Ni, bi, candidate):
                u[:, i], done = candidate, True
                break
        if not done:
            solution, ok = solve_agent_qp(base, Ni, bi)
            if ok:
                u[:, i] = solution
            else:
                e = order[0]
                u[:, i] = base - slack[e] / nn[e] * normals[e]
                infeasible += 1
    return u, infeasible


@dataclass(frozen=True, eq=False)
class BarrierFilter:
    """The filter of one run (see the module docstring).

    Attributes
    ----------
    order : int
        1 (single integrators) or 2 (double integrators), :func:`barrier_order`.
    dim : int
        Position components ``d`` (the model's ``p``).
    distance : float
        The safety distance ``D_s`` [m].
    gamma : float
        The barrier's gain ``gamma`` [1/s].
    obstacles : ObstacleMotion or None
        The scenario's obstacles (:mod:`formationkit.safety.obstacles`).
    planar : bool
        Every obstacle measured in X-Y (planar agents); vertical cylinders always are.
    """

    order: int
    dim: int
    distance: float
    gamma: float
    obstacles: ObstacleMotion | None = None
    planar: bool = False  # every obstacle seen in X-Y (planar agents, d < 3)

    def obstacle_constraints(self, t: float, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(dst, normals, bounds)`` of every follower's constraint against every obstacle at ``t``.

        ``h = |p_i - c|^2 - (R + D_s / 2)^2`` (a vertical cylinder's, and any obstacle's for planar agents, in
        X-Y), the barrier of the agents' order with the obstacle's own motion ``c'``, ``c''`` in it
        (``h' = 2 (p - c)^T (v - c')``), all of it the follower's.

        Parameters
        ----------
        t : float
            The time [s].
        x : numpy.ndarray
            ``(n, N+1)`` the formation-level states, leader in column 0.
        """
        motion, d, g = self.obstacles, self.dim, self.gamma
        N = x.shape[1] - 1
        K = 0 if motion is None else len(motion)
        if K == 0 or N == 0:
            return np.zeros(0, dtype=int), np.zeros((0, d)), np.zeros(0)
        c, dc, ddc = (np.zeros((K, d)) for _ in range(3))
        m = min(d, 3)
        for full, part in zip(motion.at(float(t)), (c, dc, ddc)):
            part[:, :m] = full[:, :m]
        keep = np.ones((K, d))
        keep[motion.cylinder | self.planar, 2:] = 0.0
        dp = (x[:d, 1:].T[:, None, :] - c[None]) * keep[None]  # (N, K, d)
        h = np.einsum("nkd,nkd->nk", dp, dp) - (motion.radii + self.distance / 2) ** 2
        if self.order == 1:
            rhs = 2 * np.einsum("nkd,kd->nk", dp, dc * keep) - g * h
        else:
            dv = (x[d : 2 * d, 1:].T[:, None, :] - dc[None]) * keep[None]
            rhs = 2 * np.einsum("nkd,kd->nk", dp, ddc * keep) - (
                2 * np.einsum("nkd,nkd->nk", dv, dv) + 4 * g * np.einsum("nkd,nkd->nk", dp, dv) + g * g * h
            )
        dst = np.repeat(np.arange(1, N + 1), K)
        return dst, 2.0 * dp.reshape(N * K, d), rhs.reshape(N * K)

    def constraints(self, x: np.ndarray, src: np.ndarray, dst: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The normals ``(E, d)`` and bounds ``(E,)`` of the constraints of every link ``src -> dst``.

        Parameters
        ----------
        x : numpy.ndarray
            ``(n, N+1)`` the formation-level states, leader in column 0.
        src : numpy.ndarray
            ``(E,)`` the nodes heard.
        dst : numpy.ndarray
            ``(E,)`` the followers that hear them.
        """
        d, g = self.dim, self.gamma
        dp = (x[:d, dst] - x[:d, src]).T  # (E, d)
        h = np.einsum("ed,ed->e", dp, dp) - self.distance**2
        if self.order == 1:
            rhs = -g * h
        else:
            dv = (x[d : 2 * d, dst] - x[d : 2 * d, src]).T
            rhs = -(2 * np.einsum("ed,ed->e", dv, dv) + 4 * g * np.einsum("ed,ed->e", dp, dv) + g * g * h)
        pairs = set(zip(src.tolist(), dst.tolist()))
        mutual = np.fromiter(((j, i) in pairs for i, j in zip(src.tolist(), dst.tolist())), bool, src.size)
        share = np.where(mutual & (src > 0), 0.5, 1.0)
        return 2.0 * dp, share * rhs

    def apply(
        self, x: np.ndarray, u_hat: np.ndarray, src: np.ndarray, dst: np.ndarray, t: float = 0.0
    ) -> tuple[np.ndarray, int]:
        """The filtered commands ``(d, N)`` of the nominal ``u_hat (d, N)`` with the links ``src -> dst`` heard,
        and the number of followers whose QP was infeasible.

        Parameters
        ----------
        x : numpy.ndarray
            ``(n, N+1)`` the formation-level states, leader in column 0.
        u_hat : numpy.ndarray
            ``(d, N)`` the nominal commands.
        src : numpy.ndarray
            ``(E,)`` the nodes heard.
        dst : numpy.ndarray
            ``(E,)`` the followers that hear them.
        t : float, optional
            The time [s] (where moving obstacles are).
        """
        normals, bounds = self.constraints(x, src, dst)
        if self.obstacles is not None and len(self.obstacles):
            od, on, ob = self.obstacle_constraints(t, x)
            dst, normals, bounds = np.concatenate([dst, od]), np.vstack([normals, on]), np.concatenate([bounds, ob])
        return filter_commands(u_hat, dst, normals, bounds)


def build_filter(safety, agent, obstacles=None) -> BarrierFilter | None:
    """The run's filter from ``[safety]``, the model (4.4) and the scenario's obstacles, or None without one.

    Parameters
    ----------
    safety : SafetyTable or None
        The scenario's ``[safety]`` table.
    agent : LinearAgent
        The formation-level model.
    obstacles : sequence of ObstacleTable, optional
        ``[[obstacles]]``: spheres and vertical cylinders (for planar agents both are discs in X-Y).
    """
    if safety is None or safety.filter == "none":
        return None
    obstacles = tuple(obstacles or ())
    return BarrierFilter(
        barrier_order(agent.A, agent.B),
        agent.p,
        float(safety.distance),
        float(safety.gamma),
        ObstacleMotion(obstacles) if obstacles else None,
        agent.p < 3,
    )
