"""Vehicles as the runtime sees them (plants) and the registry that describes each kind."""

from __future__ import annotations

from ..exports import lazy_exports

__all__, __getattr__, __dir__ = lazy_exports(
    __name__,
    {
        "register_plant": "registry",
        "unregister_plant": "registry",
        "PlantEntry": "registry",
        "PlantContext": "registry",
        "PointContext": "registry",
        "PathContext": "registry",
        "plant_entry": "registry",
        "registered_kinds": "registry",
        "kinds_with": "registry",
        "Plant": "base",
        "Signal": "base",
        "SignalRole": "base",
        "Summary": "base",
    },
)
