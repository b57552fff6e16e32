"""What the closed loop integrates for each node: the plant behind the linear model.

Chapter 4's protocols are designed for the linear model (4.4); a *plant* is
what that model stands for.  For linear agents the plant is the model itself.
For quadrotors (Example-2) it is the nonlinear vehicle with its inner loops,
whose x-y translation is made a double integrator by feedback linearization
(4.74)-(4.77): the protocol's input is the virtual acceleration.

A plant owns ``n_states`` rows of each node's column in the closed-loop state
(component-major, one column per node, column 0 the leader).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol as TypingProtocol

import numpy as np

from .linear import LinearAgent

__all__ = ["Plant", "LinearPlant"]


class Plant(TypingProtocol):
    """Interface of a plant.

    Attributes
    ----------
    model : LinearAgent
        The linear model (4.4) the protocol is designed for, state size ``n``.
    n_states : int
        Plant state rows per node.
    """

    model: LinearAgent
    n_states: int

    def formation_state(self, X: np.ndarray) -> np.ndarray:
        """The model state ``x_i`` (``(n, m)``) of plant states ``X (n_states, m)``."""

    def derivative_into(self, t: float, out: np.ndarray, X: np.ndarray, u: np.ndarray, u0: np.ndarray | None) -> None:
        """Write the plant derivative of all nodes into ``out (n_states, N+1)``.

        ``u (p, N)`` are the followers' model inputs, ``u0 (p,)`` the leader's
        (None for zero).
        """


@dataclass(frozen=True, eq=False)
class LinearPlant:
    """The linear agents (4.4) themselves: ``x' = A x + B u``."""

    model: LinearAgent

    @property
    def n_states(self) -> int:
        return self.model.n

    def formation_state(self, X: np.ndarray) -> np.ndarray:
        return X

    def derivative_into(self, t: float, out: np.ndarray, X: np.ndarray, u: np.ndarray, u0: np.ndarray | None) -> None:
        a = self.model
        np.matmul(a.A, X, out=out)                  # (4.4) for every node, in place
        out[:, 1:] += a.B @ u
        if u0 is not None:
            out[:, 0] += a.B @ u0
