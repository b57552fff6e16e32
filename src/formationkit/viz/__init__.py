"""Figures, animations, the browser viewer and the report."""

from __future__ import annotations

from ..exports import lazy_exports

__all__, __getattr__, __dir__ = lazy_exports(
    __name__,
    {
        "plot_run": "figures",
        "animate_run": "animation",
        "report_html": "report",
    },
)
