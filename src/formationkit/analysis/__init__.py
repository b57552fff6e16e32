"""Metrics of a run, in every chapter: one ``Metrics`` type, the plants' declared summaries, degradation."""

from __future__ import annotations

from ..exports import lazy_exports

__all__, __getattr__, __dir__ = lazy_exports(
    __name__,
    {
        "evaluate": "metrics",
        "Metrics": "run_metrics",
        "convergence_rate": "convergence",
    },
)
