"""Simulation: one runtime for every chapter, its engines (NumPy reference, compiled kernel), ensembles
and the recorded trajectory."""

from __future__ import annotations

from ..exports import lazy_exports

__all__, __getattr__, __dir__ = lazy_exports(
    __name__,
    {
        "build_runtime": "simulate",
        "trajectory_of": "simulate",
        "Runtime": "runtime",
        "StateLayout": "runtime",
        "ClosedLoop": "runtime",
        "Evaluation": "runtime",
        "Trajectory": "trajectory",
        "build_dataset": "trajectory",
        "integrate": "engine",
        "Recording": "recording",
        "RunStatus": "recording",
        "Status": "recording",
        "simulate_ensemble": "ensemble",
        "TvfLoop": "tvf",
        "UavUgvLoop": "uav_ugv",
        "SpaceLoop": "space",
    },
)
