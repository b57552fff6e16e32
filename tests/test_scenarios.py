"""Tests of the scenario files: built-ins, TOML round trip, and errors that name the key and value.

Every bad input is a small modification of the built-in ch4-ex1 scenario (thesis
Example-1), passed through ``parse_scenario`` and then ``design``; each must fail
with a specific error class and a message that names the offending key and/or value.
"""

from __future__ import annotations

import copy
import re
import tomllib
from importlib import resources

import numpy as np
import pytest

from formationkit.errors import AssumptionError, DesignError, FormationError, ScenarioError
from formationkit.scenarios.load import (
    builtin_names,
    list_scenarios,
    load_scenario,
    parse_scenario,
    scenario_to_toml,
)
from formationkit.scenarios.schema import Scenario
from formationkit.synthesis.plan import design

BUILTINS = builtin_names()
EX1_A = np.array([[0.0, -1.0, 1.0], [0.0, 0.0, 0.5], [-1.0, -1.0, 0.0]])
# Thesis Example-1 gain K for poles (-1.5, -1.5, -2.5).
THESIS_K = np.array([[-0.875, 2.25, -2.75], [1.875, -2.75, 0.75]])


def ex1_dict() -> dict:
    """A fresh parsed copy of the built-in ch4-ex1-designed TOML (gains designed, so tests can change them)."""
    raw = resources.files("formationkit.scenarios.builtin").joinpath("ch4-ex1-designed.toml").read_text("utf-8")
    return tomllib.loads(raw)


# ---------------------------------------------------------------------- built-ins
def test_expected_builtins_present():
    assert "ch4-ex1" in BUILTINS
    assert "double-integrator-leader-input" in BUILTINS
    assert sorted(BUILTINS) == BUILTINS


def test_list_scenarios_names_and_descriptions():
    listed = list_scenarios()
    assert [name for name, _ in listed] == BUILTINS
    for name, desc in listed:
        assert desc.strip(), f"built-in {name!r} has no description"
        assert "\n" not in desc


@pytest.mark.parametrize("name", BUILTINS)
def test_builtin_loads_and_designs(name):
    sc = load_scenario(name)
    assert isinstance(sc, Scenario)
    assert sc.name == name
    plan = design(sc)
    if sc.mission is not None:  # chapters 2 and 3: tests/test_ch2_mission.py, test_ch3_space.py
        assert plan.to_dict()["mission"] == sc.mission.kind and plan.key
        return
    n = plan.design.agent.n
    assert plan.design.gains.K.shape == (plan.design.agent.p, n)
    assert plan.design.gains.F.shape == (n, plan.design.agent.q)
    # A + BK and A + FC are Hurwitz, LMI (4.41) holds strictly.
    assert np.all(np.real(plan.design.diagnostics.closed_loop_eigenvalues) < 0)
    assert np.all(np.real(plan.design.diagnostics.observer_eigenvalues) < 0)
    assert plan.design.diagnostics.lmi_4_41["max_eig_W"] < 0
    assert plan.design.diagnostics.lmi_4_41["min_eig_Q"] > 0
    np.testing.assert_allclose(plan.design.gains.P @ plan.design.gains.Q, np.eye(n), atol=1e-8)
    assert plan.design.topology_report.to_dict()["spanning_tree"] is True
    # the plan serializes (what `check --json` prints)
    d = plan.to_dict()
    assert d["scenario"] == name
    assert d["topology"]["followers"] == sc.graph.followers


def test_ch4_ex1_matches_thesis_gain():
    plan = design(load_scenario("ch4-ex1"))
    np.testing.assert_allclose(plan.design.gains.K, THESIS_K, atol=1e-9)
    np.testing.assert_allclose(
        np.sort(np.linalg.eigvals(EX1_A + plan.design.agent.B @ plan.design.gains.K).real),
        [-2.5, -1.5, -1.5],
        atol=1e-6,
    )
    assert plan.design.gains.S is None and plan.design.gains.alpha is None
    assert plan.topology.n_followers == 8


@pytest.mark.parametrize("name", BUILTINS)
def test_scenario_to_toml_round_trips(name, tmp_path):
    sc = load_scenario(name)
    text = scenario_to_toml(sc)
    again = parse_scenario(tomllib.loads(text), source="resolved")
    assert again == sc
    # the resolved file is a fixed point and loads from disk as well
    assert scenario_to_toml(again) == text
    path = tmp_path / f"{name}.resolved.toml"
    path.write_text(text, encoding="utf-8")
    assert load_scenario(path) == sc
    assert load_scenario(str(path)) == sc


def test_resolved_toml_fills_defaults():
    data = tomllib.loads(scenario_to_toml(load_scenario("ch4-ex1")))
    # keys absent from the built-in file appear with their defaults
    assert data["simulation"]["integrator"] == "rk4"
    assert data["metrics"]["settling_band"] == pytest.approx(0.05)
    assert data["protocol"]["kind"] == "observer"
    assert data["protocol"]["c0"] == 0.5


def test_unmodified_dict_is_valid():
    """The base of the bad-input table must itself design cleanly."""
    design(parse_scenario(ex1_dict(), source="test"))


# ---------------------------------------------------------------------- bad inputs
def _set(path: str, value):
    """Modifier setting ``data[a][b]... = value`` for a dotted path (ints index lists)."""

    def apply(d):
        keys = [int(k) if k.isdigit() else k for k in path.split(".")]
        node = d
        for k in keys[:-1]:
            node = node[k]
        node[keys[-1]] = value

    return apply


def _delete(path: str):
    def apply(d):
        keys = [int(k) if k.isdigit() else k for k in path.split(".")]
        node = d
        for k in keys[:-1]:
            node = node[k]
        del node[keys[-1]]

    return apply


def _remove_edge(edge):
    def apply(d):
        d["graph"]["edges"] = [e for e in d["graph"]["edges"] if e[:2] != list(edge)]

    return apply


def _phases_out_of_order(d):
    ph = d["formation"]["phases"][0]
    d["formation"]["phases"] = [dict(ph, until=10.0), dict(ph, until=5.0), copy.deepcopy(ph)]


def _phase_until_missing_not_last(d):
    ph = d["formation"]["phases"][0]
    d["formation"]["phases"] = [copy.deepcopy(ph), dict(ph, until=5.0)]


def _c_blind_to_unstable_mode(d):
    """C whose rows are orthogonal to the eigenvector of A's unstable eigenvalue 0.312908."""
    w, V = np.linalg.eig(EX1_A)
    k = int(np.argmax(w.real))
    v = V[:, k].real
    v = v / v[0]
    d["agents"]["C"] = [[-float(v[1]), 1.0, 0.0], [-float(v[2]), 0.0, 1.0]]


def _drop_last_h(d):
    d["formation"]["phases"][0]["h"].pop()


BAD_INPUTS = [
    pytest.param(_set("colour", "red"), ScenarioError, ["colour", "unknown key"], id="unknown-top-level-key"),
    pytest.param(
        _set("simulation.dtt", 0.1), ScenarioError, ["simulation.dtt", "0.1", "unknown key"], id="unknown-nested-key"
    ),
    pytest.param(
        _set("agents.B", [[0.0, 0.0], [0.0, 1.0]]), ScenarioError, ["agents.B", "(2, 2)", "3 rows"], id="B-wrong-rows"
    ),
    pytest.param(
        _set("agents.C", [[1.0, 0.0], [0.0, 1.0]]),
        ScenarioError,
        ["agents.C", "(2, 2)", "3 columns"],
        id="C-wrong-columns",
    ),
    pytest.param(
        _set("agents.A", [[0.0, -1.0, 1.0], [0.0, 0.0, 0.5]]),
        ScenarioError,
        ["agents.A", "(2, 3)", "square"],
        id="A-not-square",
    ),
    pytest.param(
        _set("agents.A.0.1", "x"), ScenarioError, ["agents.A[0][1]", "'x'", "number"], id="non-numeric-matrix-entry"
    ),
    pytest.param(_delete("initial"), ScenarioError, ["initial", "missing"], id="missing-initial"),
    pytest.param(
        _set("simulation.dt", -0.1), ScenarioError, ["simulation.dt", "-0.1", "greater than 0"], id="negative-dt"
    ),
    pytest.param(
        _set("simulation.t_end", 20.003),
        ScenarioError,
        ["simulation.t_end", "20.003", "not a multiple of dt", "0.005"],
        id="t_end-not-multiple-of-dt",
    ),
    pytest.param(
        _set("simulation.save_every", 0.0123),
        ScenarioError,
        ["simulation.save_every", "0.0123", "multiple of dt"],
        id="save_every-not-multiple-of-dt",
    ),
    pytest.param(
        _set("leader.x0", [1.0, 2.0]), ScenarioError, ["leader.x0", "2 entries", "n = 3"], id="leader-x0-wrong-length"
    ),
    pytest.param(
        _set("initial.x", ["0", "0", "0", "0"]),
        ScenarioError,
        ["initial.x", "4 entries", "n = 3"],
        id="initial-x-wrong-length",
    ),
    pytest.param(
        _set("formation.phases.0.h.0", "2*sin(w*t)"),
        ScenarioError,
        ["formation.phases[0].h[0]", "2*sin(w*t)", "unknown symbol", "'w'"],
        id="unknown-symbol",
    ),
    pytest.param(_drop_last_h, ScenarioError, ["formation.phases[0].h", "2 entries", "n = 3"], id="h-wrong-length"),
    pytest.param(
        _phases_out_of_order,
        ScenarioError,
        ["formation.phases[1].until", "5", "increasing"],
        id="phase-until-out-of-order",
    ),
    pytest.param(
        _phase_until_missing_not_last,
        ScenarioError,
        ["formation.phases[0].until", "missing"],
        id="phase-until-missing-not-last",
    ),
    pytest.param(
        _remove_edge((0, 1)),
        AssumptionError,
        ["followers [1, 2, 3, 4, 5, 6, 7, 8]", "not reachable", "Assumption 4.17"],
        id="no-spanning-tree-leader-edge",
    ),
    pytest.param(
        _remove_edge((7, 8)),
        AssumptionError,
        ["followers [8]", "not reachable", "Assumption 4.17"],
        id="no-spanning-tree-one-follower",
    ),
    pytest.param(
        _c_blind_to_unstable_mode, AssumptionError, ["not detectable", "0.312908", "Assumption 4.13"], id="undetectable"
    ),
    pytest.param(
        _set("agents.B", [[0.0, 0.0], [0.0, 0.0], [0.0, 0.0]]),
        AssumptionError,
        ["not stabilizable", "0.312908", "Assumption 4.12"],
        id="unstabilizable",
    ),
    pytest.param(
        _set("formation.phases.0.h", ["sin(t)", "0", "0"]),
        AssumptionError,
        ["formation phase 0", "(4.5)", "reaches"],
        id="incompatible-h",
    ),
    pytest.param(
        _set("protocol.kind", "edge-adaptive"),
        AssumptionError,
        ["directed", "(4.11)", "Assumption 4.14"],
        id="edge-adaptive-on-directed-graph",
    ),
    pytest.param(
        _set("protocol.kind", "full-access"),
        AssumptionError,
        ["followers [2, 3, 4, 5, 6, 7, 8]", "do not hear the leader", "(4.25)"],
        id="full-access",
    ),
    pytest.param(
        _set("protocol.kind", "dance"), ScenarioError, ["protocol.kind", "'dance'"], id="unknown-protocol-kind"
    ),
    pytest.param(
        _set("gains", {"K": [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]}),
        DesignError,
        ["A + B K is not Hurwitz", "given"],
        id="given-K-not-stabilizing",
    ),
    pytest.param(
        _set("gains", {"K": [[1.0, 0.0], [0.0, 1.0]]}),
        DesignError,
        ["gains.K", "(2, 2)", "(2, 3)"],
        id="given-K-wrong-shape",
    ),
    pytest.param(
        _set("gains.poles", [-1.0, -2.0]), DesignError, ["gains.poles", "2 entries", "n = 3"], id="poles-wrong-count"
    ),
    pytest.param(
        _set("gains.poles", [-1.0, -2.0, 0.5]),
        DesignError,
        ["gains.poles", "0.5", "negative real part"],
        id="unstable-pole",
    ),
    pytest.param(
        _set("gains.K", [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]),
        ScenarioError,
        ["gains", "at most one of gains.poles, gains.lqr, gains.K"],
        id="poles-and-K",
    ),
]


@pytest.mark.parametrize("modify, error, fragments", BAD_INPUTS)
def test_bad_input(modify, error, fragments):
    data = ex1_dict()
    modify(data)
    with pytest.raises(error) as info:
        design(parse_scenario(data, source="test"))
    msg = str(info.value)
    for fragment in fragments:
        assert fragment in msg, f"{fragment!r} not in error message:\n{msg}"
    assert isinstance(info.value, FormationError)


def test_incompatible_h_reports_residual_value():
    """h = (sin t, 0, 0): h' - A h = (cos t, 0, sin t); B covers components 2, 3, so ||res|| = |cos t| <= 1."""
    data = ex1_dict()
    data["formation"]["phases"][0]["h"] = ["sin(t)", "0", "0"]
    with pytest.raises(AssumptionError) as info:
        design(parse_scenario(data, source="test"))
    m = re.search(r"reaches ([0-9.eE+-]+)", str(info.value))
    assert m, str(info.value)
    assert 0.9 < float(m.group(1)) <= 1.0 + 1e-9


def test_full_access_is_an_assumption_error():
    """The class and theorem of the full-access check are right."""
    data = ex1_dict()
    data["protocol"]["kind"] = "full-access"
    with pytest.raises(AssumptionError, match=r"do not hear the leader.*\(4\.25\)"):
        design(parse_scenario(data, source="test"))


def test_full_access_with_every_follower_hearing_leader_designs():
    data = ex1_dict()
    data["protocol"]["kind"] = "full-access"
    data["graph"]["edges"] += [[0, i, 1.0] for i in range(2, 9)]
    plan = design(parse_scenario(data, source="test"))
    assert plan.scenario.protocol.kind == "full-access"


def test_validation_error_names_source():
    data = ex1_dict()
    data["simulation"]["dtt"] = 0.1
    with pytest.raises(ScenarioError, match=r"^my-source: invalid scenario"):
        parse_scenario(data, source="my-source")


def test_validation_lists_every_error():
    data = ex1_dict()
    data["simulation"]["dtt"] = 0.1
    data["leader"]["x00"] = [0.0]
    with pytest.raises(ScenarioError) as info:
        parse_scenario(data, source="test")
    assert "simulation.dtt" in str(info.value)
    assert "leader.x00" in str(info.value)


# ---------------------------------------------------------------------- files and names
def test_malformed_toml_names_file(tmp_path):
    path = tmp_path / "broken.toml"
    path.write_text('name = "broken"\n[agents\nA = [[0.0]]\n', encoding="utf-8")
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    msg = str(info.value)
    assert str(path) in msg
    assert "not valid TOML" in msg


def test_file_with_schema_error_names_file(tmp_path):
    data = ex1_dict()
    del data["initial"]
    import tomli_w

    path = tmp_path / "noinit.toml"
    path.write_text(tomli_w.dumps(data), encoding="utf-8")
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert str(path) in str(info.value)
    assert "initial" in str(info.value)


def test_nonexistent_file_lists_builtins(tmp_path):
    path = tmp_path / "does-not-exist.toml"
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    msg = str(info.value)
    assert str(path) in msg
    assert "no such scenario file" in msg
    for name in BUILTINS:
        assert name in msg


def test_unknown_builtin_name_lists_builtins():
    with pytest.raises(ScenarioError) as info:
        load_scenario("ch4-ex99")
    msg = str(info.value)
    assert "'ch4-ex99'" in msg
    assert "built-in names" in msg
    for name in BUILTINS:
        assert name in msg


def test_directory_is_not_a_scenario(tmp_path):
    with pytest.raises(ScenarioError, match="is a directory; expected a scenario .toml file"):
        load_scenario(tmp_path)


@pytest.mark.parametrize(
    "kind, c0, fragment",
    [
        ("observer", 0.0, "> 0"),
        ("observer", "eta - 0.5", "> 0"),
        ("observer-leader-input", "0.5 + eta", ">= 1 (Theorem 4.27)"),
    ],
)
def test_initial_coupling_weights_are_checked(kind, c0, fragment):
    data = ex1_dict()
    data["protocol"] = {"kind": kind, "c0": c0} | ({"alpha": 0.1} if kind != "observer" else {})
    with pytest.raises(AssumptionError) as info:
        design(parse_scenario(data, source="test"))
    assert fragment in str(info.value) and "protocol.c0" in str(info.value)
