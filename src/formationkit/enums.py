"""Small enumerations shared by several layers (at the bottom of the package, imported by all)."""

from __future__ import annotations

from collections.abc import Mapping
from enum import Enum

__all__ = ["Integrator", "Engine", "MissionKind", "FigureSet"]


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


class MissionKind(str, Enum):
    """What a run flies: the chapter whose law closes the loop.

    Resolved once from the scenario (:attr:`formationkit.scenarios.schema.Scenario.mission_kind`); every
    plan carries it in its scenario (``plan.scenario.mission_kind``), every run's Dataset as ``attrs["mission"]`` and every
    ``metrics.json`` as ``"mission"``, and each layer looks up its part of the mission (design, run,
    metrics, figures, printout) by it.
    """

    TVF = "tvf"
    """Chapter 4: time-varying formation tracking of linear agents or quadrotors (4.11)-(4.56)."""
    UAV_UGV = "uav-ugv"
    """Chapter 2: ground robots deploy onto a curve around a quadrotor leader, then track its TVF."""
    SPACE_CURVE = "space-curve"
    """Chapter 3: robots or quadrotors deploy onto a planar curve in space (3.11)-(3.13)."""

    @classmethod
    def of(cls, attrs: Mapping) -> MissionKind:
        """The mission recorded in ``attrs``.

        Parameters
        ----------
        attrs : mapping
            A Dataset's attributes or a ``metrics.json`` document; runs written before the mission was
            recorded have no ``mission`` and are chapter 4's.

        Returns
        -------
        MissionKind
        """
        return cls(str(attrs.get("mission") or cls.TVF.value))


class FigureSet(str, Enum):
    """Which PNG figures of a run are written (``formationkit run --figures``, :func:`formationkit.plot_run`).

    Each figure costs about half a second of matplotlib, so ``run`` writes the summary by default.
    """

    NONE = "none"
    """No figures (``run`` then writes no ``figures/`` directory)."""
    SUMMARY = "summary"
    """The mission's first figures, those looked at first: chapter 4's trajectories and tracking errors,
    chapter 2's paths and tracking errors, chapter 3's snapshots and ``|H|``/plane distances."""
    ALL = "all"
    """Every figure of the mission and every figure its plants declare."""
