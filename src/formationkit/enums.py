"""Small enumerations shared by several layers (at the bottom of the package, imported by all)."""

from __future__ import annotations

from enum import Enum

__all__ = ["Integrator", "Engine"]


class Integrator(str, Enum):
    """Integration schemes a scenario may choose."""

    RK4 = "rk4"
    EULER = "euler"
    ADAPTIVE = "adaptive"


class Engine(str, Enum):
    """Which implementation integrates a chapter-4 run (``simulation.engine``).

    ``numpy`` is the reference (every scenario); ``compiled`` fuses the whole fixed step (protocol,
    linear plant and the network's relative sums) into one numba kernel and refuses a scenario it
    does not cover; ``auto`` takes ``compiled`` where it applies and ``numpy`` elsewhere.
    """

    AUTO = "auto"
    NUMPY = "numpy"
    COMPILED = "compiled"
