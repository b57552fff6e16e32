"""Design: every assumption checked, the gains designed, one plan returned (pure data) in every chapter."""

from __future__ import annotations

from ..exports import lazy_exports

__all__, __getattr__, __dir__ = lazy_exports(
    __name__,
    {
        "design": "plan",
        "with_network": "plan",
        "Plan": "specs",
        "TvfDesign": "plan",
        "UavUgvDesign": "uav_ugv",
        "SpaceDesign": "space",
        "Gains": "plan",
        "Diagnostics": "plan",
        "SimulationSettings": "specs",
        "GroupSpec": "specs",
        "InitialStates": "specs",
        "scenario_key": "specs",
        "feedback_gain": "gains",
        "solve_observer_lmi": "lmi",
    },
)
