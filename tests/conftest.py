"""Shared helpers: built-in scenarios as dictionaries to modify in tests."""

from __future__ import annotations

import copy
import tomllib
from importlib import resources

import pytest


def builtin_dict(name: str) -> dict:
    """A built-in scenario as a plain dict (a fresh deep copy each call)."""
    text = resources.files("formationkit.scenarios.builtin").joinpath(f"{name}.toml").read_text()
    return copy.deepcopy(tomllib.loads(text))


@pytest.fixture
def ex1_dict() -> dict:
    return builtin_dict("ch4-ex1-designed")
