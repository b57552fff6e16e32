"""A claim's verdict from the runs' documents: pure functions, no simulation.

A run's *document* is ``{"metrics": metrics.json, "plan": plan.json, "row": the study row}``.  A metric
path (:func:`lookup`) walks it: ``summary.state_error_final_max``, ``followers[*].tvf.ex_overshoot``
(``[*]``: every entry, a list), ``network.no_spanning_tree_intervals[0].cut_off``; a path starts in
``metrics.json`` unless its first word is ``plan`` or ``row``.  :func:`judge` compares the measured value
with the claim's (:class:`~formationkit.studies.claims.Check`) and says ``reproduced``, ``deviates`` or
``not checkable`` with the reason (a missing run, a missing or null metric).
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from dataclasses import dataclass

from .claims import Check, Claim

__all__ = [
    "REPRODUCED",
    "DEVIATES",
    "NOT_CHECKABLE",
    "VERDICTS",
    "MetricMissing",
    "Verdict",
    "lookup",
    "judge",
]

REPRODUCED = "reproduced"
DEVIATES = "deviates"
NOT_CHECKABLE = "not checkable"
VERDICTS = (REPRODUCED, DEVIATES, NOT_CHECKABLE)
"""The three verdicts, in the order the report counts them."""

_ROOTS = ("plan", "row")
_TOKEN = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)((?:\[(?:\d+|\*)\])*)$")


class MetricMissing(LookupError):
    """A metric path that the document does not hold (``args[0]``: the part that is missing)."""


@dataclass(frozen=True)
class Verdict:
    """The outcome of one claim.

    Attributes
    ----------
    status : str
        ``reproduced``, ``deviates`` or ``not checkable``.
    measured : object
        The measured value (a number, a list, a bool), or None.
    detail : str
        Why (the comparison made, or what is missing).
    """

    status: str
    measured: object = None
    detail: str = ""


def _steps(path: str) -> list[str | int]:
    steps: list[str | int] = []
    for part in path.split("."):
        m = _TOKEN.match(part)
        if m is None:
            raise ValueError(f"metric path {path!r}: {part!r} is not a name with optional [index] or [*]")
        steps.append(m.group(1))
        steps.extend("*" if i == "*" else int(i) for i in re.findall(r"\[(\d+|\*)\]", m.group(2)))
    return steps


def _walk(node, steps: list, done: str):
    if not steps:
        return node
    step, rest = steps[0], steps[1:]
    if step == "*":
        if not isinstance(node, list):
            raise MetricMissing(f"{done}[*] (not a list)")
        return [_walk(item, rest, f"{done}[{k}]") for k, item in enumerate(node)]
    if isinstance(step, int):
        if not isinstance(node, list) or step >= len(node):
            raise MetricMissing(f"{done}[{step}]")
        return _walk(node[step], rest, f"{done}[{step}]")
    if not isinstance(node, Mapping) or step not in node:
        raise MetricMissing(f"{done}.{step}" if done else step)
    return _walk(node[step], rest, f"{done}.{step}" if done else step)


def lookup(document: Mapping, path: str):
    """The value at ``path`` in a run's document (see the module docstring).

    Parameters
    ----------
    document : mapping
        ``{"metrics": ..., "plan": ..., "row": ...}`` (any may be absent).
    path : str

    Returns
    -------
    object
        A value, or a list of them for a path with ``[*]``.

    Raises
    ------
    MetricMissing
        If a key or index on the way is missing (naming the path up to it).
    ValueError
        If ``path`` is malformed.
    """
    steps = _steps(path)
    if steps and steps[0] in _ROOTS:
        root, steps, done = steps[0], steps[1:], str(steps[0])
    else:
        root, done = "metrics", ""
    if root not in document or document[root] is None:
        raise MetricMissing(f"{root} (the run has no {root} record)")
    return _walk(document[root], steps, done)


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _nulls(value) -> bool:
    if isinstance(value, list):
        return any(_nulls(v) for v in value)
    return value is None or (isinstance(value, float) and not math.isfinite(value))


def _ratio(a, b):
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            raise ValueError(f"the two runs give {len(a)} and {len(b)} values")
        return [_ratio(x, y) for x, y in zip(a, b)]
    if isinstance(a, list):
        return [_ratio(x, b) for x in a]
    if isinstance(b, list):
        return [_ratio(a, y) for y in b]
    if not (_is_number(a) and _is_number(b)):
        raise ValueError(f"a ratio needs numbers (got {a!r} and {b!r})")
    return math.inf if b == 0 else a / b


def _holds(check: Check, measured, value, claim: Claim) -> bool:
    if check is Check.CLOSE:
        return abs(measured - value) <= claim.tolerance + claim.rel_tolerance * abs(value)
    if check is Check.AT_MOST:
        return measured <= value
    if check is Check.AT_LEAST:
        return measured >= value
    if check is Check.BETWEEN:
        return value[0] <= measured <= value[1]
    raise AssertionError(check)  # pragma: no cover


def _pairs(measured, value, check: Check) -> list[tuple[object, object]]:
    """``(measured, reference)`` pairs: a list against a scalar each entry, two lists entry by entry."""
    elementwise = isinstance(value, list) and check is not Check.BETWEEN
    if isinstance(measured, list):
        if elementwise:
            if len(measured) != len(value):
                raise ValueError(f"{len(measured)} values measured against {len(value)} in the thesis")
            return list(zip(measured, value))
        return [(m, value) for m in measured]
    if elementwise:
        raise ValueError(f"one value measured against {len(value)} in the thesis")
    return [(measured, value)]


def _tolerance_text(claim: Claim) -> str:
    """``within ±0.05 of``, ``within 30 % of`` or ``within ±(0.05 + 25 %) of``."""
    if not claim.rel_tolerance:
        return f"within ±{claim.tolerance:g} of"
    if not claim.tolerance:
        return f"within {100 * claim.rel_tolerance:g} % of"
    return f"within ±({claim.tolerance:g} + {100 * claim.rel_tolerance:g} %) of"


def _compare(claim: Claim, measured) -> Verdict:
    check, value = claim.check, claim.value
    if check is Check.EQUALS:
        a, b = measured, value
        if claim.unordered and isinstance(a, list) and isinstance(b, list):
            a, b = sorted(a, key=str), sorted(b, key=str)
        ok = a == b
        return Verdict(REPRODUCED if ok else DEVIATES, measured, f"expected {value!r}")
    try:
        pairs = _pairs(measured, value, check)
    except ValueError as exc:
        return Verdict(NOT_CHECKABLE, measured, str(exc))
    if not all(_is_number(m) for m, _ in pairs):
        return Verdict(NOT_CHECKABLE, measured, "the metric is not a number")
    failing = [k for k, (m, v) in enumerate(pairs) if not _holds(check, m, v, claim)]
    text = {
        Check.CLOSE: _tolerance_text(claim),
        Check.AT_MOST: "at most",
        Check.AT_LEAST: "at least",
        Check.BETWEEN: "between",
    }[check]
    detail = f"{text} {value!r}"
    if failing and len(pairs) > 1:
        detail += f"; fails for entries {[k + 1 for k in failing]}"
    return Verdict(DEVIATES if failing else REPRODUCED, measured, detail)


def _run_problem(name: str, document: Mapping | None) -> str | None:
    if document is None:
        return f"scenario {name} was not run (leave --only out, or add its chapter)"
    row = document.get("row") or {}
    if document.get("metrics") is None:
        status = row.get("status", "missing")
        message = row.get("message") or ""
        return f"the run of {name} {status}" + (f": {message}" if message else "")
    return None


def judge(claim: Claim, documents: Mapping[str, Mapping | None]) -> Verdict:
    """The verdict of ``claim`` given the documents of the runs it needs (a pure function).

    Parameters
    ----------
    claim : Claim
    documents : mapping
        ``{scenario name: {"metrics": ..., "plan": ..., "row": ...}}``; a missing name (or None) is a run
        that was not made, a document without ``metrics`` a run that was refused or failed.

    Returns
    -------
    Verdict
        ``not checkable`` for ``check = "none"`` (with ``claim.why``), a missing run, a missing or null
        metric (``"metric X missing"``) or values that cannot be compared; otherwise ``reproduced`` or
        ``deviates`` with the comparison made.
    """
    if claim.check is Check.NONE:
        return Verdict(NOT_CHECKABLE, None, claim.why)
    values = []
    for name in claim.scenarios:
        document = documents.get(name)
        problem = _run_problem(name, document)
        if problem is not None:
            return Verdict(NOT_CHECKABLE, None, problem)
        try:
            value = lookup(document, claim.metric)
        except MetricMissing as exc:
            return Verdict(NOT_CHECKABLE, None, f"metric {claim.metric} missing ({exc.args[0]} in {name})")
        if _nulls(value):
            return Verdict(NOT_CHECKABLE, value, f"metric {claim.metric} is null in {name} (not measured in this run)")
        values.append(value)
    measured = values[0]
    if claim.versus is not None:
        try:
            measured = _ratio(values[0], values[1])
        except ValueError as exc:
            return Verdict(NOT_CHECKABLE, None, f"{claim.scenario} / {claim.versus}: {exc}")
    verdict = _compare(claim, measured)
    if claim.versus is not None:
        verdict = Verdict(verdict.status, verdict.measured, f"{claim.scenario} / {claim.versus}: {verdict.detail}")
    return verdict
