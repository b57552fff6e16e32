"""Scenario overrides from the command line: ``--set dotted.key=value``.

An override changes one value of a parsed scenario document before it is
validated, so the schema checks it exactly as if it had been written in the
file::

    simulation.t_end=40
    formation.phases[0].scale="2 + sin(t)"
    gains.K=[[1, 2, 3], [4, 5, 6]]
    network.loss={probability = 0.1}
    protocol.kind=observer

``KEY`` is a dotted path of identifiers, each optionally followed by list
indexes (``phases[0]``).  ``VALUE`` is a TOML value; a bare word (letters,
digits, ``-``, ``_``, ``.``) that is not valid TOML is taken as a string.
Missing tables on the path are created; unknown keys are left for the schema
to reject with its usual message.
"""

from __future__ import annotations

import copy
import re
import tomllib
from collections.abc import Sequence

from ..errors import ScenarioError

__all__ = ["parse_override", "apply_overrides", "apply_values", "format_key"]

Key = tuple[str | int, ...]

_EXAMPLE = "e.g. --set simulation.t_end=40 or --set formation.phases[0].scale='\"2 + sin(t)\"'"
_IDENT = r"[A-Za-z_][A-Za-z0-9_]*"
_PART = re.compile(rf"(?P<name>{_IDENT})(?P<indexes>(?:\[[0-9]+\])*)")
_INDEX = re.compile(r"\[([0-9]+)\]")
_BARE_WORD = re.compile(r"[A-Za-z0-9_.\-]+")


def format_key(key: Key) -> str:
    """A key path as written on the command line: ``("formation", "phases", 0, "h")`` -> ``formation.phases[0].h``."""
    out = ""
    for part in key:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += f".{part}" if out else part
    return out


def _fail(text: str, problem: str) -> ScenarioError:
    return ScenarioError(f"override {text!r}: {problem}")


def _parse_key(text: str, key_text: str) -> Key:
    key = key_text.strip()
    if not key:
        raise _fail(text, f"the key before '=' is empty; expected KEY=VALUE, {_EXAMPLE}")
    parts: list[str | int] = []
    for segment in key.split("."):
        match = _PART.fullmatch(segment)
        if match is None:
            shown = repr(segment) if segment else "an empty part"
            raise _fail(
                text,
                f"key {key!r} has {shown}, which is not an identifier optionally followed by list "
                f"indexes (a dotted path such as simulation.t_end or formation.phases[0].scale); {_EXAMPLE}",
            )
        parts.append(match["name"])
        parts.extend(int(i) for i in _INDEX.findall(match["indexes"]))
    return tuple(parts)


def _parse_value(text: str, value_text: str) -> object:
    try:
        doc = tomllib.loads("v = " + value_text)
    except tomllib.TOMLDecodeError as exc:
        word = value_text.strip()
        if _BARE_WORD.fullmatch(word):
            return word
        if not word:
            problem = "the value after '=' is empty"
        else:
            problem = f"value {value_text!r} is neither a TOML value nor a bare word ({exc})"
        raise _fail(
            text,
            f'{problem}; expected a TOML value such as 40, 0.5, true, "2 + sin(t)" (quote strings that contain '
            f"spaces or symbols), [1, 2] or {{probability = 0.1}}; {_EXAMPLE}",
        ) from None
    if set(doc) != {"v"}:
        raise _fail(text, f"value {value_text!r} is more than one TOML value; give a single value, {_EXAMPLE}")
    return doc["v"]


def parse_override(text: str) -> tuple[Key, object]:
    """Parse one ``KEY=VALUE`` override.

    Parameters
    ----------
    text
        ``KEY=VALUE``: ``KEY`` is a dotted path of identifiers, each optionally
        followed by list indexes (``formation.phases[0].scale``); ``VALUE`` is a
        TOML value, or a bare word (letters, digits, ``-``, ``_``, ``.``) taken
        as a string.

    Returns
    -------
    tuple
        ``(key, value)``: the key path as a tuple of names (str) and list
        indexes (int), and the parsed value.

    Raises
    ------
    ScenarioError
        If ``=`` is missing, the key is empty or not a dotted path, or the
        value is not valid; the message names the override and gives an example.
    """
    if "=" not in text:
        raise _fail(text, f"missing '='; expected KEY=VALUE, {_EXAMPLE}")
    key_text, value_text = text.split("=", 1)
    return _parse_key(text, key_text), _parse_value(text, value_text)


def _describe(node: object) -> str:
    if isinstance(node, dict):
        return "a table"
    if isinstance(node, list):
        return f"a list of {len(node)} element(s)"
    shown = repr(node)
    if len(shown) > 40:
        shown = shown[:37] + "..."
    return f"a {type(node).__name__} ({shown})"


def _set(data: dict, text: str, key: Key, value: object) -> None:
    node: object = data
    for depth, part in enumerate(key):
        here = format_key(key[:depth]) or "the top level"
        last = depth == len(key) - 1
        if isinstance(part, int):
            if not isinstance(node, list):
                raise _fail(text, f"{here} is {_describe(node)}, not a list, so it cannot be indexed with [{part}]")
            if part >= len(node):
                raise _fail(
                    text,
                    f"{format_key(key[: depth + 1])}: index out of range, {here} is {_describe(node)} "
                    f"(to add elements, set the whole list, e.g. --set {here}=[...])",
                )
        elif not isinstance(node, dict):
            raise _fail(text, f"{here} is {_describe(node)}, not a table, so it has no key {part!r}")
        if last:
            node[part] = value  # type: ignore[index]
            return
        if isinstance(part, str) and part not in node:  # type: ignore[operator]
            if isinstance(key[depth + 1], int):
                raise _fail(
                    text,
                    f"{format_key(key[: depth + 1])} is not set, so it cannot be indexed with [{key[depth + 1]}] "
                    f"(set the whole list instead, e.g. --set {format_key(key[: depth + 1])}=[...])",
                )
            node[part] = {}  # type: ignore[index]
        node = node[part]  # type: ignore[index]


def apply_overrides(data: dict, overrides: Sequence[str]) -> dict:
    """Apply ``KEY=VALUE`` overrides (see :func:`parse_override`) to a parsed scenario document.

    Overrides are applied in order, so a later one wins.  Missing tables on a
    key path are created; unknown keys are kept, for the schema to reject.

    Parameters
    ----------
    data
        The parsed TOML document; it is not modified.
    overrides
        ``KEY=VALUE`` strings, e.g. ``["simulation.t_end=40", "protocol.kind=observer"]``.

    Returns
    -------
    dict
        A deep copy of ``data`` with the overrides applied.

    Raises
    ------
    ScenarioError
        If an override is malformed, indexes a list out of range, indexes a
        value that is not a list, or descends into a value that is not a table;
        the message names the override, the key path and what is there.
    """
    if isinstance(overrides, str):
        raise TypeError(f"overrides must be a sequence of 'KEY=VALUE' strings, not one string ({overrides!r})")
    parsed = [(text, *parse_override(text)) for text in overrides]
    out = copy.deepcopy(data)
    for text, key, value in parsed:
        _set(out, text, key, value)
    return out


def apply_values(data: dict, values: Sequence[tuple[str, object]]) -> dict:
    """Apply ``(KEY, value)`` pairs whose values are already parsed (a sweep's axes), like :func:`apply_overrides`.

    ``KEY`` is the dotted key of ``--set``; the value is used as is (a number, string, list or table),
    so no TOML text is formatted and re-parsed.  Messages name ``KEY=value``.

    Raises
    ------
    ScenarioError
        As :func:`apply_overrides`.
    """
    out = copy.deepcopy(data)
    for key_text, value in values:
        text = f"{key_text}={value!r}"
        _set(out, text, _parse_key(text, key_text), copy.deepcopy(value))
    return out
