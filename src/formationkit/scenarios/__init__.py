"""Scenarios: the validated schema, the built-ins, loading and ``--set`` overrides."""

from __future__ import annotations

from ..exports import lazy_exports

__all__, __getattr__, __dir__ = lazy_exports(
    __name__,
    {
        "load_scenario": "load",
        "list_scenarios": "load",
        "builtin_names": "load",
        "scenario_to_toml": "load",
        "Scenario": "schema",
        "apply_overrides": "overrides",
    },
)
