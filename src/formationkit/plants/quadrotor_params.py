"""The parameter model of ``kind = "quadrotor"`` (``[agents.quadrotor]``, ``[groups.quadrotor]``), apart from the
plant so that a scenario is validated without loading the model (pydantic only).

Its registry entry (:mod:`formationkit.plants.registry`) names it; the scenario schema types its
``quadrotor`` tables with it; :func:`~formationkit.plants.quadrotor.build_quadrotor_plant` reads the values.
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

__all__ = ["QuadrotorParams"]


class QuadrotorParams(BaseModel):
    """Overrides of the default quadrotor parameters (SI units; see :mod:`formationkit.dynamics.quadrotor`)."""

    # NaN and infinities refused, unknown keys refused, as everywhere in a scenario
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    mass: float | None = Field(default=None, description="[kg]")
    Ix: float | None = Field(default=None, description="[kg m^2]")
    Iy: float | None = Field(default=None, description="[kg m^2]")
    Iz: float | None = Field(default=None, description="[kg m^2]")
    Jr: float | None = Field(default=None, description="rotor inertia [kg m^2]")
    arm: float | None = Field(default=None, description="[m]")
    b: float | None = Field(default=None, description="thrust factor [N s^2]")
    sigma: float | None = Field(default=None, description="drag factor [N m s^2]")
    Kf: list[float] | None = Field(default=None, description="translational drag [N s/m], three entries")
    omega_min: float | None = Field(default=None, description="rotor speed limits [rad/s]")
    omega_max: float | None = Field(default=None, description="[rad/s]")
    model: Literal["thesis", "rigid-body"] = Field(
        default="thesis",
        description="'thesis': (2.9) with Euler-angle rates as body rates (the thesis's form); "
        "'rigid-body': (2.6)-(2.7) integrated exactly with body rates",
    )
    plant: Literal["formationkit", "rotorpy"] = Field(
        default="formationkit",
        description="'rotorpy': fly each vehicle on RotorPy's Multirotor (pip install formationkit[rotorpy])",
    )
    collision_radius: float | None = Field(
        default=None,
        gt=0,
        description="radius of the sphere that encloses the vehicle [m]; default 1.5 arm (a rotor of radius arm/2 "
        "at each arm's tip)",
    )
    altitude: str | float | int | None = Field(
        default=None,
        description="Z_r(t) [m] of a quadrotor group without the leader (with the leader: set by its state and input)",
    )
