"""What issue 20 removed stays removed, checked statically with :mod:`ast` (no imports).

* No code asks a plan or a runtime for its type: the chapter is resolved once, as ``Scenario.mission_kind``,
  and each layer looks its part up by it.
* The designs of the chapters name no vehicle kind: they ask the plant registry for a capability
  (``build``, ``build_point``, ``build_ground``, ``build_path_leader``).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "formationkit"
PLAN_AND_RUNTIME_TYPES = {
    "Plan",
    "UavUgvPlan",
    "SpacePlan",
    "Runtime",
    "TvfLoop",
    "UavUgvLoop",
    "SpaceLoop",
    "PerfectChannel",
    "NetworkChannel",
}
VEHICLE_KINDS = {"linear", "quadrotor", "unicycle", "holonomic", "virtual", "rotorpy"}


def _modules(*packages: str) -> list[Path]:
    return sorted(p for package in packages for p in (SRC / package).rglob("*.py"))


def _type_tests(tree: ast.AST):
    """``isinstance(x, T)`` / ``type(x) is T`` / ``type(x) is not T`` with the names ``T`` they test."""
    for node in ast.walk(tree):
        if isinstance(node, ast.Call) and getattr(node.func, "id", None) == "isinstance" and len(node.args) == 2:
            kinds = node.args[1].elts if isinstance(node.args[1], ast.Tuple) else [node.args[1]]
            yield node.lineno, {getattr(k, "id", getattr(k, "attr", "")) for k in kinds}
        calls_type = isinstance(node, ast.Compare) and getattr(getattr(node, "left", None), "func", None)
        if (
            calls_type
            and getattr(node.left.func, "id", None) == "type"
            and any(isinstance(o, ast.Is | ast.IsNot) for o in node.ops)
        ):
            yield node.lineno, {getattr(c, "id", getattr(c, "attr", "")) for c in node.comparators}


@pytest.mark.parametrize("path", _modules("."), ids=lambda p: str(p.relative_to(SRC)))
def test_no_code_asks_a_plan_or_a_runtime_for_its_type(path):
    tree = ast.parse(path.read_text(), filename=str(path))
    found = [
        (line, names & PLAN_AND_RUNTIME_TYPES) for line, names in _type_tests(tree) if names & PLAN_AND_RUNTIME_TYPES
    ]
    assert not found, f"{path.relative_to(SRC)}: type tests on {found}; look the mission up by Scenario.mission_kind"


#: Modules that write scenario documents (their kinds are scenario content, like the built-in files).
SCENARIO_WRITERS = {"studies/bench.py"}


def _outside_plants() -> list[Path]:
    return [
        p
        for p in _modules(".")
        if p.relative_to(SRC).parts[0] != "plants" and p.relative_to(SRC).as_posix() not in SCENARIO_WRITERS
    ]


@pytest.mark.parametrize("path", _outside_plants(), ids=lambda p: str(p.relative_to(SRC)))
def test_no_code_outside_the_plants_names_a_vehicle_kind(path):
    tree = ast.parse(path.read_text(), filename=str(path))
    named = [
        (node.lineno, node.value)
        for node in ast.walk(tree)
        if isinstance(node, ast.Constant) and isinstance(node.value, str) and node.value in VEHICLE_KINDS
    ]
    assert not named, (
        f"{path.relative_to(SRC)}: vehicle kinds named at {named}; ask the plant registry for a capability"
    )


def test_the_checks_find_what_they_look_for(tmp_path):
    """The scans are not vacuous: the code they would refuse is found in a sample."""
    sample = ast.parse("if isinstance(plan, (Plan, int)) or type(loop) is Runtime:\n    kind = 'unicycle'\n")
    assert [names & PLAN_AND_RUNTIME_TYPES for _, names in _type_tests(sample)] == [{"Plan"}, {"Runtime"}]
    assert any(isinstance(n, ast.Constant) and n.value in VEHICLE_KINDS for n in ast.walk(sample))
