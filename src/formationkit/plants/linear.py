"""The linear agents (4.4) as their own plant: ``x' = A x + B u``."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from ..dynamics.linear import LinearAgent
from .base import Signal

__all__ = ["LinearPlant", "build_linear_plant"]


@dataclass(frozen=True, eq=False)
class LinearPlant:
    """The linear agents (4.4) themselves: ``x' = A x + B u``; they record nothing beyond ``x``."""

    model: LinearAgent
    leader_extra_inputs = 0
    signals: tuple[Signal, ...] = ()

    @property
    def n_states(self) -> int:
        return self.model.n

    @property
    def n_vehicle_states(self) -> int:
        return self.model.n

    def initial_state(self, vehicles: np.ndarray, eta: np.ndarray) -> np.ndarray:
        return vehicles

    def formation_state(self, X: np.ndarray) -> np.ndarray:
        return X

    def check_step(self, dt: float) -> None:
        """Any step suits a linear plant (RK4's own stability limit is checked by divergence)."""

    def derivative_into(self, t: float, out: np.ndarray, X: np.ndarray, u: np.ndarray) -> None:
        a = self.model
        np.matmul(a.A, X, out=out)  # (4.4) for every node, in place
        out += a.B @ u

    def records(self, t: float, X: np.ndarray, u: np.ndarray) -> dict[str, np.ndarray]:
        return {}


def build_linear_plant(params: Mapping, context) -> LinearPlant:
    """``kind = "linear"``: the matrices ``A``, ``B``, ``C`` of (4.4).

    Parameters
    ----------
    params : Mapping
        The group's parameter table with keys ``A`` ``(n, n)``, ``B`` ``(n, p)`` and ``C`` ``(q, n)``.
    context : PlantContext
        Unused: a linear plant needs nothing besides its matrices.

    Returns
    -------
    LinearPlant

    Raises
    ------
    ModelError
        A matrix that :class:`~formationkit.dynamics.linear.LinearAgent` rejects.
    """
    return LinearPlant(LinearAgent(params["A"], params["B"], params["C"]))
