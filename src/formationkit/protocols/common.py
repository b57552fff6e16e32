"""Pieces shared by the observer-type protocols of chapter 4."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..dynamics.linear import LinearAgent

__all__ = ["ObserverGains", "quadratic_form"]


def quadratic_form(z: np.ndarray, M: np.ndarray) -> np.ndarray:
    """Row-wise ``z_i^T M z_i`` for ``z (m, k)``; returns ``(m,)``."""
    return np.einsum("ij,ij->i", z @ M, z)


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
        Acl = a.A + a.B @ self.K
        object.__setattr__(self, "AclT", np.ascontiguousarray(Acl.T))
        object.__setattr__(self, "KT", np.ascontiguousarray(self.K.T))
        object.__setattr__(self, "FT", np.ascontiguousarray(self.F.T))

    def observer_rate(self, v: np.ndarray, gain: np.ndarray | None, pi: np.ndarray) -> np.ndarray:
        """``(A + BK) v_i + F g_i pi_i`` (second line of (4.25), (4.34)); ``gain`` is ``(N,)`` or None for 1."""
        drive = pi if gain is None else gain[:, None] * pi
        return v @ self.AclT + drive @ self.FT
