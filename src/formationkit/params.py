"""Checking a model's own parameters: finite numbers with units, named as the model names them."""

from __future__ import annotations

import math

from .errors import ModelError

__all__ = ["positive"]


def positive(name: str, value, *, unit: str | None = None, allow_zero: bool = False) -> float:
    """``value`` as a finite float > 0 (>= 0 with ``allow_zero``).

    Raises
    ------
    ModelError
        ``"<name> = <value>: expected a finite number > 0 [<unit>]"``.
    """
    suffix = f" [{unit}]" if unit else ""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ModelError(f"{name} = {value!r}: expected a number{suffix}") from None
    ok = (v >= 0.0) if allow_zero else (v > 0.0)
    if not (math.isfinite(v) and ok):
        what = "a finite number >= 0" if allow_zero else "a finite number > 0"
        raise ModelError(f"{name} = {value!r}: expected {what}{suffix}")
    return v
