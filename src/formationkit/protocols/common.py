"""Pieces shared by the observer-type protocols of chapter 4."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..dynamics.linear import LinearAgent

__all__ = ["ObserverGains", "quadratic_form", "column_dot"]


def column_dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Per-agent ``a_i^T b_i`` for ``(k, N)`` arrays (agent = column); returns ``(N,)``.

    (``einsum`` is faster for large fleets, a product and a sum for small ones.)
    """
    if a.shape[1] > 512:
        return np.einsum("ij,ij->j", a, b)
    return (a * b).sum(axis=0)


def quadratic_form(z: np.ndarray, M: np.ndarray) -> np.ndarray:
    """Per-agent ``z_i^T M z_i`` for ``z (k, N)`` and symmetric ``M``; returns ``(N,)``."""
    return column_dot(M @ z, z)


@dataclass(frozen=True, eq=False)
class ObserverGains:
    """Gains of the distributed observer ``v_i`` common to (4.11), (4.25), (4.34), (4.56).

    Attributes
    ----------
    agent : LinearAgent
    K : (p, n) array
        ``A + B K`` Hurwitz.
    F : (n, q) array
        ``F = -Q^-1 C^T`` (Algorithm 4.21, step 3).
    Q : (n, n) array
        Solution of LMI (4.41) (``P^-1`` of (4.15)).
    """

    agent: LinearAgent
    K: np.ndarray
    F: np.ndarray
    Q: np.ndarray

    def __post_init__(self) -> None:
        a = self.agent
        object.__setattr__(self, "Acl", a.A + a.B @ self.K)

    def observer_rate(self, v: np.ndarray, gain: np.ndarray | None, pi: np.ndarray) -> np.ndarray:
        """``(A + BK) v_i + F g_i pi_i`` (second line of (4.25), (4.34)) for ``v (n, N)``, ``pi (q, N)``.

        ``gain`` is ``(N,)``, or None for a gain of 1.
        """
        drive = pi if gain is None else gain * pi
        return self.Acl @ v + self.F @ drive
