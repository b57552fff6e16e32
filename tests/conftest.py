"""Shared helpers: built-in scenarios as dictionaries to modify in tests."""

from __future__ import annotations

import copy
import tomllib
from importlib import resources

import pytest

HANG_WATCHDOG_S = 3600
"""The longest any subprocess or wait of the tests may take before it is taken for hung: a watchdog, not a
time limit.  The slowest honest one (a built-in run through the CLI with a first numba compile) takes a few
minutes on a loaded 2-core machine; an hour is far beyond it and still inside CI's 90 minutes."""


def builtin_dict(name: str) -> dict:
    """A built-in scenario as a plain dict (a fresh deep copy each call)."""
    text = resources.files("formationkit.scenarios.builtin").joinpath(f"{name}.toml").read_text()
    return copy.deepcopy(tomllib.loads(text))


@pytest.fixture
def ex1_dict() -> dict:
    return builtin_dict("ch4-ex1-designed")
