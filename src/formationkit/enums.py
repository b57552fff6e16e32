"""Small enumerations shared by several layers (at the bottom of the package, imported by all)."""

from __future__ import annotations

from enum import Enum

__all__ = ["Integrator"]


class Integrator(str, Enum):
    """Integration schemes a scenario may choose."""

    RK4 = "rk4"
    EULER = "euler"
    ADAPTIVE = "adaptive"
