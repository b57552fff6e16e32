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

    radius: float = 0.1  # collision_radius [m]: a stated default (a point robot has no footprint)
    n_states = 3
    n_vehicle_states = 3
    leader_extra_inputs = 0
    signals = (
        Signal("position", "position X, Y, Z [m]", "m", ("X", "Y", "Z"), "xyz", role=SignalRole.POSITION),
        Signal("velocity", "velocity input u_i (3.4)", "m/s", ("x", "y", "z"), "axis"),
    )

    @property
    def collision_radius(self) -> float:
        """The radius [m] of the sphere about the robot's position that encloses it (issue 25)."""
        return float(self.radius)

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
    """``kind = "holonomic"``: one optional parameter, ``collision_radius`` [m] (default 0.1 m).

    Parameters
    ----------
    params : Mapping
        The group's parameter table: nothing but ``collision_radius``.
    context : PlantContext
        Unused: the model (3.4) needs nothing besides the step.

    Returns
    -------
    HolonomicPlant

    Raises
    ------
    ModelError
        ``params`` names another parameter, or a radius that is not a finite number > 0.
    """
    other = sorted(set(params) - {"collision_radius"})
    if other:
        raise ModelError(
            f"{other[0]} is not a holonomic-robot parameter: the model (3.4) has none (only collision_radius)"
        )
    r = params.get("collision_radius")
    if r is None:
        return HolonomicPlant()
    if isinstance(r, bool) or not isinstance(r, (int, float)) or not 0 < r < float("inf"):
        raise ModelError(f"collision_radius = {r!r}: expected a finite number > 0 [m]")
    return HolonomicPlant(float(r))
