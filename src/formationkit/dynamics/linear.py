"""General linear agents (4.4): ``x' = A x + B u``, ``y = C x``, batched over agents."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ScenarioError

__all__ = ["LinearAgent"]


def _matrix(name: str, value, ndim: int = 2) -> np.ndarray:
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ScenarioError(f"{name} = {value!r}: expected a matrix of numbers ({exc})") from None
    if arr.ndim != ndim or 0 in arr.shape:
        raise ScenarioError(f"{name} has shape {arr.shape}: expected a non-empty {ndim}-D matrix")
    if not np.all(np.isfinite(arr)):
        raise ScenarioError(f"{name} contains non-finite entries: {arr.tolist()!r}")
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class LinearAgent:
    """Identical LTI agent dynamics (4.4).

    Parameters
    ----------
    A : (n, n) array
    B : (n, p) array
    C : (q, n) array

    Notes
    -----
    The right-hand side is batched: ``x`` is ``(n_agents, n)``, ``u`` is
    ``(n_agents, p)``; rows are agents, so ``x' = x A^T + u B^T``.
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray

    def __post_init__(self) -> None:
        A, B, C = _matrix("agents.A", self.A), _matrix("agents.B", self.B), _matrix("agents.C", self.C)
        n = A.shape[0]
        if A.shape != (n, n):
            raise ScenarioError(f"agents.A has shape {A.shape}: expected a square matrix")
        if B.shape[0] != n:
            raise ScenarioError(f"agents.B has shape {B.shape}: expected {n} rows to match A ({n}x{n})")
        if C.shape[1] != n:
            raise ScenarioError(f"agents.C has shape {C.shape}: expected {n} columns to match A ({n}x{n})")
        object.__setattr__(self, "A", A)
        object.__setattr__(self, "B", B)
        object.__setattr__(self, "C", C)
        object.__setattr__(self, "_At", np.ascontiguousarray(A.T))
        object.__setattr__(self, "_Bt", np.ascontiguousarray(B.T))
        object.__setattr__(self, "_Ct", np.ascontiguousarray(C.T))

    @property
    def n(self) -> int:
        return self.A.shape[0]

    @property
    def p(self) -> int:
        return self.B.shape[1]

    @property
    def q(self) -> int:
        return self.C.shape[0]

    def derivative(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """(4.4): ``x' = A x + B u`` for ``x (m, n)``, ``u (m, p)``; returns ``(m, n)``."""
        return x @ self._At + u @ self._Bt

    def output(self, x: np.ndarray) -> np.ndarray:
        """(4.4): ``y = C x`` for ``x (m, n)``; returns ``(m, q)``."""
        return x @ self._Ct
