"""Holonomic robots of chapter 3 (3.4): ``p' = u``, the velocity commanded directly, batched."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from ..errors import ModelError
from .base import Signal, SignalRole

__all__ = ["HolonomicPlant", "build_holonomic_plant"]


@dataclass(frozen=True, eq=False)
class HolonomicPlant:
    """Point robots in space with velocity inputs (3.4): state ``p (3, m)`` [m], input ``u (3, m)`` [m/s]."""

    n_states = 3
    n_vehicle_states = 3
    leader_extra_inputs = 0
    signals = (
        Signal("position", "position X, Y, Z [m]", "m", ("X", "Y", "Z"), "xyz", role=SignalRole.POSITION),
        Signal("velocity", "velocity input u_i (3.4)", "m/s", ("x", "y", "z"), "axis"),
    )

    def check_step(self, dt: float) -> None:
        """Any step: (3.4) is integrated exactly for a constant input."""

    def initial_state(self, vehicles: np.ndarray, eta: np.ndarray) -> np.ndarray:
        return np.array(vehicles, dtype=float)

    def formation_state(self, X: np.ndarray) -> np.ndarray:
        return X

    def point(self, X: np.ndarray) -> np.ndarray:
        """The robots' positions ``p (3, m)`` [m]: where chapter 3's law is evaluated and what it steers."""
        return X

    def derivative_into(self, t: float, out: np.ndarray, X: np.ndarray, u: np.ndarray) -> None:
        out[:] = u

    def records(self, t: float, X: np.ndarray, u: np.ndarray) -> dict[str, np.ndarray]:
        return {"position": X, "velocity": u}


def build_holonomic_plant(params: Mapping, context) -> HolonomicPlant:
    """``kind = "holonomic"``: no parameters.

    Parameters
    ----------
    params : Mapping
        The group's parameter table; must be empty.
    context : PlantContext
        Unused: the model (3.4) needs nothing besides the step.

    Returns
    -------
    HolonomicPlant

    Raises
    ------
    ModelError
        ``params`` names any parameter.
    """
    if params:
        raise ModelError(f"{sorted(params)[0]} is not a holonomic-robot parameter: the model (3.4) has none")
    return HolonomicPlant()
