"""Teams of groups (issue 8): several vehicle kinds on one graph, each batched on its own arrays."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from conftest import builtin_dict
from formationkit import evaluate, simulate
from formationkit.errors import ScenarioError
from formationkit.scenarios.load import load_scenario, parse_scenario
from formationkit.synthesis.plan import design


@pytest.fixture(scope="module")
def mixed_run():
    plan = design(load_scenario("mixed-fleet"))
    trajectory = simulate(plan)
    return plan, trajectory, evaluate(trajectory, plan.scenario.metrics)


def test_mixed_fleet_finishes_and_encloses_the_target(mixed_run):
    plan, trajectory, metrics = mixed_run
    assert [(g.name, g.kind, g.nodes.tolist()) for g in plan.team] == [
        ("air", "quadrotor", [0, 1, 2, 3]),
        ("ground", "linear", [4, 5, 6]),
    ]
    assert metrics.status["status"] == "finished"
    assert metrics.summary["output_error_final_max"] < 0.05  # the settling band of the scenario
    assert metrics.summary["output_error_max"] > 1.0  # from a start far from the formation
    assert [f.kind for f in metrics.followers] == ["quadrotor"] * 3 + ["linear"] * 3
    ds = trajectory.dataset
    assert list(ds["kind"].values) == ["quadrotor"] * 4 + ["linear"] * 3
    # quadrotor signals exist for the air group only; the ground robots have none
    pos = ds["position"].values
    assert np.isfinite(pos[:, :4]).all() and np.isnan(pos[:, 4:]).all()
    assert abs(pos[-1, 1:4, 2] - pos[-1, 0, 2]).max() < 0.05  # the quadrotors fly at the target's height
    assert 0 < metrics.summary["peak_tilt_rad"] < 0.7


def test_followers_that_do_not_hear_another_group_are_unaffected_by_it():
    """In mixed-fleet, followers 1-3 hear only the target and each other (3 -> 5 feeds the second cycle, nothing
    comes back), so they must evolve exactly as in ch4-ex2-designed (the same gains), where 4-6 are quadrotors too."""
    runs = []
    for name in ("mixed-fleet", "ch4-ex2-designed"):
        # both on the NumPy engine: a team of several groups is not compiled, and ch4-ex2-designed would be
        # (its switching function makes the compiled engine its reference), agreeing only to rounding
        sc = load_scenario(
            name, overrides=["simulation.t_end=6", "simulation.save_every=0.05", 'simulation.engine="numpy"']
        )
        runs.append(simulate(design(sc)).dataset)
    mixed, quads = runs
    np.testing.assert_array_equal(mixed["x"].values[:, :4], quads["x"].values[:, :4])
    assert not np.array_equal(mixed["x"].values[:, 4:], quads["x"].values[:, 4:])


def _mixed() -> dict:
    import tomllib
    from importlib import resources

    text = resources.files("formationkit.scenarios.builtin").joinpath("mixed-fleet.toml").read_text()
    return tomllib.loads(text)


def _with(modify):
    d = copy.deepcopy(_mixed())
    modify(d)
    return d


BAD_TEAMS = [
    pytest.param(
        lambda d: d["groups"][1]["nodes"].append(3),
        "node 3 is in two groups, 'air' and 'ground'",
        id="node-in-two-groups",
    ),
    pytest.param(lambda d: d["groups"][1]["nodes"].remove(6), "nodes [6] are in no group", id="node-in-no-group"),
    pytest.param(
        lambda d: d["groups"][1]["nodes"].append(9),
        "groups[1].nodes lists node 9: the graph has nodes 0..6",
        id="node-out-of-range",
    ),
    pytest.param(
        lambda d: d["groups"][1].update(A=[[0, 0, 1, 0], [0, 0, 0, 1], [0, 0, -1, 0], [0, 0, 0, -1]]),
        "group 'ground' (linear) has a linear model (4.4) different from group 'air'",
        id="models-differ",
    ),
    pytest.param(
        lambda d: d["groups"][1].update(kind="hovercraft", A=None, B=None, C=None),
        "groups[1].kind = 'hovercraft': unknown vehicle kind",
        id="unknown-kind",
    ),
    pytest.param(lambda d: d["groups"][1].pop("initial"), "groups[1].initial is missing", id="no-initial"),
    pytest.param(
        lambda d: d["groups"][1].update(initial=["0", "0", "0"]),
        "groups[1].initial has 3 entries: expected n = 4",
        id="initial-size",
    ),
    pytest.param(
        lambda d: (
            d.update(groups=[d["groups"][1] | {"nodes": [0, 4, 5, 6]}, d["groups"][0] | {"nodes": [1, 2, 3]}]),
            d["leader"].update(x0=[3.0, 4.0, 0.0, 0.0], input=d["leader"]["input"][:2]),
        ),
        "a quadrotor group without the leader needs its altitude reference",
        id="quadrotors-no-altitude",
    ),
]


@pytest.mark.parametrize("modify, fragment", BAD_TEAMS)
def test_bad_teams_are_refused_with_the_key(modify, fragment):
    d = _with(modify)
    for g in d["groups"]:  # TOML has no null: drop the keys a case set to None
        for k in [k for k, v in g.items() if v is None]:
            del g[k]
    with pytest.raises(ScenarioError) as info:
        design(parse_scenario(d, source="t"))
    assert fragment in str(info.value)


def test_agents_and_groups_are_exclusive():
    d = _mixed()
    d["agents"] = builtin_dict("ch4-ex2")["agents"]
    with pytest.raises(ScenarioError, match=r"give exactly one of \[agents\] .* or \[\[groups\]\]"):
        parse_scenario(d, source="t")


def test_a_quadrotor_group_without_the_leader_flies_its_altitude():
    """The leader a planar double integrator, quadrotor followers at a given altitude profile."""
    d = _mixed()
    air, ground = d["groups"]
    ground["nodes"] = [0, 4, 5, 6]
    air["nodes"] = [1, 2, 3]
    air["quadrotor"] = {"altitude": "5 + 0.1*t"}
    d["leader"]["x0"] = [3.0, 4.0, 0.0, 0.0]
    d["leader"]["input"] = d["leader"]["input"][:2]
    d["simulation"] |= {"t_end": 20.0, "save_every": 0.1}
    plan = design(parse_scenario(d, source="t"))
    assert [g.name for g in plan.team] == ["ground", "air"]  # sorted by first node: the leader's first
    ds = simulate(plan).dataset
    z = ds["position"].values[-1, 1:4, 2]
    np.testing.assert_allclose(z, 5 + 0.1 * 20.0, atol=0.05)


def test_the_leaders_quadrotor_group_refuses_an_altitude():
    d = _mixed()
    d["groups"][0]["quadrotor"] = {"altitude": 3.0}
    with pytest.raises(ScenarioError, match=r"groups\[0\]\.quadrotor\.altitude is set by the leader"):
        design(parse_scenario(d, source="t"))
