"""Linear matrix inequalities of chapter 4, solved with CVXPY and Clarabel.

* (4.41) / (4.15): ``Q A + A^T Q - 2 C^T C < 0``, ``Q > 0``; then ``F = -Q^-1 C^T``
  makes ``A + F C`` Hurwitz (4.55).  (4.15) is the same LMI in ``P^-1 = Q``.
* (4.59): ``S (A + B K) + (A + B K)^T S < 0``, ``S > 0``.

Both LMIs are strict.  The set of solutions of (4.41) is star-shaped towards
``Q = 0`` (``tQ`` is a solution for ``0 < t <= 1``), so it is normalised by
``Q <= I``.  Two convex problems pick one solution: first the largest margin
``m*`` with ``W <= -m* I`` (``m* <= 0`` means no solution: Assumption 4.13
fails); then, with half that margin imposed, ``log det Q`` is maximised.  The
second step matters: the max-margin ``Q`` alone is nearly singular, which
makes ``F = -Q^-1 C^T`` huge and the fixed-step simulation stiff.  (4.59) is homogeneous in ``S``; ``S >= I`` fixes
the scale and ``trace(S)`` is minimised.  The returned margins are the
eigenvalues checked afterwards in NumPy, not the solver's claims.

CVXPY is imported only by the solvers: a given ``Q`` or ``S`` is verified with NumPy alone, and
importing CVXPY costs about a second.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import AssumptionError, DesignError

__all__ = ["LmiSolution", "solve_observer_lmi", "solve_lyapunov_lmi", "verify_observer_lmi", "verify_lyapunov_lmi"]


@dataclass(frozen=True)
class LmiSolution:
    """Solution ``X`` of a strict LMI and its verified margins.

    Attributes
    ----------
    X : (n, n) array
        The symmetric positive-definite solution.
    lhs_max_eigenvalue : float
        Largest eigenvalue of the left-hand side (must be < 0).
    min_eigenvalue : float
        Smallest eigenvalue of ``X`` (must be > 0).
    """

    X: np.ndarray
    lhs_max_eigenvalue: float
    min_eigenvalue: float


def _solve(problem, what: str) -> None:
    """Solve the CVXPY ``problem`` with Clarabel; a solver failure is a DesignError naming ``what``."""
    import cvxpy as cp

    try:
        problem.solve(solver=cp.CLARABEL)
    except cp.error.SolverError as exc:
        raise DesignError(f"the solver failed on {what}: {exc}") from None


def _sym(X: np.ndarray) -> np.ndarray:
    return 0.5 * (X + X.T)


def solve_observer_lmi(A: np.ndarray, C: np.ndarray, *, q_min: float = 1e-6) -> LmiSolution:
    """Solve LMI (4.41) ``W = Q A + A^T Q - 2 C^T C < 0`` for ``Q > 0``.

    Returns
    -------
    LmiSolution
        ``X = Q``; ``F = -Q^-1 C^T`` (Algorithm 4.21, step 3).

    Raises
    ------
    DesignError
        If no strictly feasible ``Q`` exists: (A, C) is not detectable (Assumption 4.13).
    """
    import cvxpy as cp

    A = np.asarray(A, float)
    C = np.asarray(C, float)
    n = A.shape[0]
    Q = cp.Variable((n, n), symmetric=True)
    m = cp.Variable()
    W = Q @ A + A.T @ Q - 2 * C.T @ C
    margin = cp.Problem(cp.Maximize(m), [W << -m * np.eye(n), Q >> q_min * np.eye(n), Q << np.eye(n)])
    _solve(margin, "LMI (4.41)")
    best = None if m.value is None else float(m.value)
    if best is None or margin.status not in ("optimal", "optimal_inaccurate") or best <= 0:
        raise DesignError(
            f"LMI (4.41) Q A + A^T Q - 2 C^T C < 0 has no solution Q > 0 (solver status {margin.status}, "
            f"best margin {best}): (A, C) is not detectable (Assumption 4.13)"
        )
    centred = cp.Problem(cp.Maximize(cp.log_det(Q)), [W << -0.5 * best * np.eye(n), Q << np.eye(n)])
    _solve(centred, "LMI (4.41)")
    if Q.value is None or centred.status not in ("optimal", "optimal_inaccurate"):
        raise DesignError(f"LMI (4.41): the centring step failed (solver status {centred.status})")
    Qv = _sym(Q.value)
    lhs = float(np.linalg.eigvalsh(Qv @ A + A.T @ Qv - 2 * C.T @ C).max())
    qmin = float(np.linalg.eigvalsh(Qv).min())
    if not (lhs < 0 and qmin > 0):
        raise DesignError(
            f"LMI (4.41) is not strictly feasible (max eig W = {lhs:.3g}, min eig Q = {qmin:.3g}): "
            "(A, C) is not detectable (Assumption 4.13) or is at the boundary of detectability"
        )
    return LmiSolution(Qv, lhs, qmin)


def solve_lyapunov_lmi(Acl: np.ndarray) -> LmiSolution:
    """Solve LMI (4.59) ``S Acl + Acl^T S < 0`` for ``S > 0``, with ``Acl = A + B K``.

    Raises
    ------
    DesignError
        If ``Acl`` is not Hurwitz (no solution exists).
    """
    import cvxpy as cp

    Acl = np.asarray(Acl, float)
    n = Acl.shape[0]
    S = cp.Variable((n, n), symmetric=True)
    cons = [S >> np.eye(n), S @ Acl + Acl.T @ S << -np.eye(n)]
    problem = cp.Problem(cp.Minimize(cp.trace(S)), cons)
    _solve(problem, "LMI (4.59)")
    if S.value is None or problem.status not in ("optimal", "optimal_inaccurate"):
        raise DesignError(
            f"LMI (4.59) S (A + BK) + (A + BK)^T S < 0 has no solution S > 0 (status {problem.status}): "
            "A + B K is not Hurwitz (Algorithm 4.21, step 2)"
        )
    Sv = _sym(S.value)
    lhs = float(np.linalg.eigvalsh(Sv @ Acl + Acl.T @ Sv).max())
    smin = float(np.linalg.eigvalsh(Sv).min())
    if not (lhs < 0 and smin > 0):
        raise DesignError(f"LMI (4.59) is not strictly feasible (max eig = {lhs:.3g}, min eig S = {smin:.3g})")
    return LmiSolution(Sv, lhs, smin)


def _spd(X, name: str) -> np.ndarray:
    X = np.asarray(X, float)
    if X.ndim != 2 or X.shape[0] != X.shape[1]:
        raise AssumptionError(f"gains.{name} has shape {X.shape}: expected a square matrix")
    asym = float(np.abs(X - X.T).max())
    if asym > 1e-9 * max(1.0, float(np.abs(X).max())):
        raise AssumptionError(f"gains.{name} is not symmetric (max |{name} - {name}^T| = {asym:.3g})")
    X = _sym(X)
    low = float(np.linalg.eigvalsh(X).min())
    if not low > 0:
        raise AssumptionError(f"gains.{name} is not positive definite: its smallest eigenvalue is {low:.4g}")
    return X


def verify_observer_lmi(A: np.ndarray, C: np.ndarray, Q) -> LmiSolution:
    """Check a given ``Q`` against LMI (4.41): ``Q > 0`` and ``Q A + A^T Q - 2 C^T C < 0``.

    Raises
    ------
    AssumptionError
        Naming the violated eigenvalue.
    """
    A, C = np.asarray(A, float), np.asarray(C, float)
    Q = _spd(Q, "Q")
    if Q.shape != A.shape:
        raise AssumptionError(f"gains.Q is {Q.shape[0]}x{Q.shape[1]}: expected {A.shape[0]}x{A.shape[0]} (n x n)")
    lhs = float(np.linalg.eigvalsh(Q @ A + A.T @ Q - 2 * C.T @ C).max())
    if not lhs < 0:
        raise AssumptionError(
            f"gains.Q fails LMI (4.41): the largest eigenvalue of Q A + A^T Q - 2 C^T C is {lhs:.4g}, not < 0"
        )
    return LmiSolution(Q, lhs, float(np.linalg.eigvalsh(Q).min()))


def verify_lyapunov_lmi(Acl: np.ndarray, S) -> LmiSolution:
    """Check a given ``S`` against LMI (4.59): ``S > 0`` and ``S Acl + Acl^T S < 0``."""
    Acl = np.asarray(Acl, float)
    S = _spd(S, "S")
    if S.shape != Acl.shape:
        raise AssumptionError(f"gains.S is {S.shape[0]}x{S.shape[1]}: expected {Acl.shape[0]}x{Acl.shape[0]}")
    lhs = float(np.linalg.eigvalsh(S @ Acl + Acl.T @ S).max())
    if not lhs < 0:
        raise AssumptionError(
            f"gains.S fails LMI (4.59): the largest eigenvalue of S (A + BK) + (A + BK)^T S is {lhs:.4g}, not < 0"
        )
    return LmiSolution(S, lhs, float(np.linalg.eigvalsh(S).min()))
