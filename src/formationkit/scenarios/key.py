"""The content key of a resolved scenario: the name of its plan (``Plan.key``) and of a study's row on disk.

It lives with the scenarios, below the design, so that a study can tell which of its runs are done
(by key) without importing the design and simulation layers.
"""

from __future__ import annotations

import hashlib
import json

__all__ = ["scenario_key"]

_LATER_TABLES = ("safety", "obstacles")


def scenario_key(scenario) -> str:
    """A stable content key of a resolved scenario: SHA-256 of its canonical JSON (every default filled in).

    Tables added after keys were first written (``safety``, ``obstacles``: issue 25) are left out when absent, so that a
    scenario without them keeps the key it had.
    """
    data = scenario.model_dump(mode="json")
    for name in _LATER_TABLES:
        if data.get(name) is None:
            data.pop(name, None)
    text = json.dumps(data, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()
