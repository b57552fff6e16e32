"""Scenario overrides (``--set dotted.key=value``): syntax, application, validation by the schema."""

from __future__ import annotations

import copy
import math

import pytest
import tomli_w
from hypothesis import given, settings
from hypothesis import strategies as st

from conftest import builtin_dict
from formationkit.errors import ScenarioError
from formationkit.scenarios.load import load_scenario
from formationkit.scenarios.overrides import apply_overrides, format_key, parse_override

# (override, key path, expected value)
GOOD = [
    ("simulation.t_end=40", ("simulation", "t_end"), 40),
    ("simulation.t_end=40.5", ("simulation", "t_end"), 40.5),
    ("simulation.t_end=1e-3", ("simulation", "t_end"), 1e-3),
    ("simulation.t_end=inf", ("simulation", "t_end"), math.inf),
    ("protocol.c0=-2", ("protocol", "c0"), -2),
    ("network.enabled=true", ("network", "enabled"), True),
    ("network.enabled=false", ("network", "enabled"), False),
    ("leader.x0=[1, 2.5, -3]", ("leader", "x0"), [1, 2.5, -3]),
    ("gains.K=[[1,2,3],[4,5,6]]", ("gains", "K"), [[1, 2, 3], [4, 5, 6]]),
    ('formation.phases[0].scale="2 + sin(t)"', ("formation", "phases", 0, "scale"), "2 + sin(t)"),
    ("formation.phases[0].scale='2 + sin(t)'", ("formation", "phases", 0, "scale"), "2 + sin(t)"),
    ('formation.phases[0].h[2]="3*sin(t)"', ("formation", "phases", 0, "h", 2), "3*sin(t)"),
    ("graph.edges[0][2]=0.5", ("graph", "edges", 0, 2), 0.5),
    ("network.loss={probability=0.1}", ("network", "loss"), {"probability": 0.1}),
    (
        "network.loss={ model = 'bernoulli', probability = 0.25 }",
        ("network", "loss"),
        {"model": "bernoulli", "probability": 0.25},
    ),
    ("network.noise.std=0.01", ("network", "noise", "std"), 0.01),
    ("protocol.kind=observer", ("protocol", "kind"), "observer"),
    ('protocol.kind="observer"', ("protocol", "kind"), "observer"),
    ("simulation.integrator=rk45-dense_v1.2", ("simulation", "integrator"), "rk45-dense_v1.2"),
    ("protocol.alpha=auto", ("protocol", "alpha"), "auto"),
    ('name="a=b"', ("name",), "a=b"),  # only the first '=' separates the key
    ("  simulation.t_end  =  7 ", ("simulation", "t_end"), 7),
    ("simulation.t_end=3 # a TOML comment", ("simulation", "t_end"), 3),
]


def _get(data: object, key: tuple) -> object:
    for part in key:
        data = data[part]  # type: ignore[index]
    return data


@pytest.mark.parametrize(("text", "key", "value"), GOOD, ids=[g[0] for g in GOOD])
def test_good_override_parses_and_applies(ex1_dict, text, key, value):
    parsed_key, parsed_value = parse_override(text)
    assert parsed_key == key
    assert parsed_value == value
    assert type(parsed_value) is type(value)

    out = apply_overrides(ex1_dict, [text])
    assert _get(out, key) == value
    assert type(_get(out, key)) is type(value)


def test_int_and_float_stay_distinct():
    assert type(parse_override("a=40")[1]) is int
    assert type(parse_override("a=40.0")[1]) is float


def test_apply_does_not_mutate_input(ex1_dict):
    before = copy.deepcopy(ex1_dict)
    out = apply_overrides(
        ex1_dict,
        ["simulation.t_end=40", "graph.edges[0][2]=0.5", "formation.phases[0].h[0]='t'", "network.noise.std=0.1"],
    )
    assert ex1_dict == before
    assert "network" not in ex1_dict
    assert out["graph"]["edges"][0] == [0, 1, 0.5]
    assert ex1_dict["graph"]["edges"][0] == [0, 1, 1.0]
    assert out["formation"]["phases"][0]["h"][0] == "t"
    assert out["graph"]["edges"][1] is not ex1_dict["graph"]["edges"][1]  # deep, not shallow, copy


def test_no_overrides_gives_equal_copy(ex1_dict):
    out = apply_overrides(ex1_dict, [])
    assert out == ex1_dict
    assert out is not ex1_dict


def test_missing_tables_are_created_and_siblings_kept(ex1_dict):
    out = apply_overrides(ex1_dict, ["network.noise.std=0.01", "network.noise.model=gaussian"])
    assert out["network"] == {"noise": {"std": 0.01, "model": "gaussian"}}
    out = apply_overrides(ex1_dict, ["simulation.dt=0.01"])
    assert out["simulation"] == {"t_end": 20.0, "dt": 0.01, "save_every": 0.05}


def test_later_override_wins(ex1_dict):
    out = apply_overrides(ex1_dict, ["simulation.t_end=5", "simulation.t_end=6"])
    assert out["simulation"]["t_end"] == 6


def test_override_can_replace_a_table_with_a_value(ex1_dict):
    # Not rejected here: the schema judges it afterwards.
    out = apply_overrides(ex1_dict, ["simulation=3"])
    assert out["simulation"] == 3


def test_unknown_keys_are_kept_for_the_schema(ex1_dict):
    out = apply_overrides(ex1_dict, ["simulation.t_ned=3"])
    assert out["simulation"]["t_ned"] == 3
    assert out["simulation"]["t_end"] == 20.0


# (override, fragments the message must contain)
BAD_SYNTAX = [
    ("simulation.t_end", ["override 'simulation.t_end'", "missing '='", "e.g. --set simulation.t_end=40"]),
    ("", ["missing '='"]),
    ("=40", ["override '=40'", "key before '=' is empty"]),
    ("  =40", ["key before '=' is empty"]),
    ("a..b=1", ["override 'a..b=1'", "an empty part", "not an identifier"]),
    (".a=1", ["an empty part"]),
    ("a.=1", ["an empty part"]),
    ("a.[0]=1", ["'[0]'", "not an identifier"]),
    ("[0]=1", ["'[0]'", "not an identifier"]),
    ("a.1b=1", ["'1b'", "not an identifier"]),
    ("a b=1", ["'a b'", "not an identifier"]),
    ("a.b[x]=1", ["'b[x]'", "not an identifier"]),
    ("a.b[-1]=1", ["'b[-1]'", "not an identifier"]),
    ("a.b[0=1", ["'b[0'", "not an identifier"]),
    ("a.b]0[=1", ["'b]0['", "not an identifier"]),
    ("simulation.t_end=", ["override 'simulation.t_end='", "value after '=' is empty", "e.g."]),
    ("simulation.t_end=   ", ["value after '=' is empty"]),
    (
        "formation.phases[0].scale=2 + sin(t)",
        ["'2 + sin(t)'", "neither a TOML value nor a bare word", "quote strings", '"2 + sin(t)"'],
    ),
    ("leader.x0=[1, 2", ["'[1, 2'", "neither a TOML value nor a bare word"]),
    ("network.loss={probability=}", ["neither a TOML value nor a bare word"]),
    ('name="unterminated', ["neither a TOML value nor a bare word"]),
    ("name=a,b", ["'a,b'", "neither a TOML value nor a bare word"]),
    ("simulation.t_end=1\nseed = 3", ["more than one TOML value"]),
]


@pytest.mark.parametrize(("text", "fragments"), BAD_SYNTAX, ids=[repr(b[0]) for b in BAD_SYNTAX])
def test_bad_syntax_is_rejected_with_a_clear_message(ex1_dict, text, fragments):
    for call in (lambda: parse_override(text), lambda: apply_overrides(ex1_dict, [text])):
        with pytest.raises(ScenarioError) as info:
            call()
        message = str(info.value)
        for fragment in fragments:
            assert fragment in message, (fragment, message)


# (override, fragments): well-formed overrides whose key path does not fit the document
BAD_PATH = [
    (
        "formation.phases[3].scale=2",
        [
            "override 'formation.phases[3].scale=2'",
            "formation.phases[3]",
            "index out of range",
            "formation.phases is a list of 1 element(s)",
        ],
    ),
    (
        "graph.edges[11]=[0, 1, 1.0]",
        ["graph.edges[11]", "out of range", "a list of 11 element(s)", "set the whole list"],
    ),
    ("graph.edges[0][3]=1", ["graph.edges[0][3]", "out of range", "graph.edges[0] is a list of 3 element(s)"]),
    ("simulation[0]=1", ["simulation is a table, not a list", "[0]"]),
    ("simulation.t_end[0]=1", ["simulation.t_end is a float (20.0), not a list", "[0]"]),
    ("simulation.t_end.x=1", ["simulation.t_end is a float (20.0), not a table", "'x'"]),
    ("protocol.kind.x.y=1", ["protocol.kind is a str ('observer'), not a table", "'x'"]),
    ("graph.edges.x=1", ["graph.edges is a list of 11 element(s), not a table", "'x'"]),
    ("network.faults[0].agent=1", ["network.faults is not set", "[0]", "set the whole list"]),
]


@pytest.mark.parametrize(("text", "fragments"), BAD_PATH, ids=[b[0] for b in BAD_PATH])
def test_key_path_that_does_not_fit_is_rejected(ex1_dict, text, fragments):
    before = copy.deepcopy(ex1_dict)
    parse_override(text)  # the syntax itself is fine
    with pytest.raises(ScenarioError) as info:
        apply_overrides(ex1_dict, [text])
    message = str(info.value)
    for fragment in fragments:
        assert fragment in message, (fragment, message)
    assert ex1_dict == before


def test_a_single_string_is_not_taken_as_a_list_of_overrides(ex1_dict):
    with pytest.raises(TypeError, match="sequence of 'KEY=VALUE' strings"):
        apply_overrides(ex1_dict, "simulation.t_end=40")


@pytest.mark.parametrize(
    ("key", "text"),
    [(("a",), "a"), (("a", "b"), "a.b"), (("a", 0, "b", 1, 2), "a[0].b[1][2]"), ((), "")],
)
def test_format_key(key, text):
    assert format_key(key) == text
    if key:
        assert parse_override(f"{text}=1")[0] == key


# --- through load_scenario: the schema validates the result ---------------------------------


def test_override_on_builtin_changes_only_that_key():
    plain = load_scenario("ch4-ex1")
    changed = load_scenario("ch4-ex1", overrides=["simulation.t_end=40"])
    assert changed.simulation.t_end == 40.0
    assert plain.simulation.t_end == 20.0
    expected = plain.model_dump()
    expected["simulation"]["t_end"] = 40.0
    assert changed.model_dump() == expected


def test_several_overrides_on_builtin():
    plain = load_scenario("ch4-ex1")
    changed = load_scenario(
        "ch4-ex1", overrides=["simulation.t_end=5", "protocol.c0=2", 'formation.phases[0].scale="2 + sin(t)"']
    )
    expected = plain.model_dump()
    expected["simulation"]["t_end"] = 5.0
    expected["protocol"]["c0"] = 2
    expected["formation"]["phases"][0]["scale"] = "2 + sin(t)"
    assert changed.model_dump() == expected


def test_empty_overrides_behave_as_before(tmp_path):
    assert load_scenario("ch4-ex1", overrides=()) == load_scenario("ch4-ex1")
    path = tmp_path / "bad.toml"
    path.write_text("[simulation]\nt_end = -1\n")
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert str(info.value).startswith(f"{path}: invalid scenario\n")
    assert "--set" not in str(info.value)


def test_schema_invalid_value_names_the_override_and_key():
    with pytest.raises(ScenarioError) as info:
        load_scenario("ch4-ex1", overrides=["simulation.t_end=-1"])
    message = str(info.value)
    assert message.startswith("built-in scenario 'ch4-ex1' with --set simulation.t_end=-1: invalid scenario\n")
    assert "  simulation.t_end = -1: Input should be greater than 0" in message


def test_unknown_key_is_rejected_by_the_schema():
    with pytest.raises(ScenarioError) as info:
        load_scenario("ch4-ex1", overrides=["simulation.t_ned=3"])
    message = str(info.value)
    assert message.startswith("built-in scenario 'ch4-ex1' with --set simulation.t_ned=3: invalid scenario\n")
    assert "simulation.t_ned = 3: unknown key" in message


def test_bare_word_is_validated_by_the_schema():
    assert load_scenario("ch4-ex1", overrides=["simulation.integrator=euler"]).simulation.integrator.value == "euler"
    with pytest.raises(ScenarioError) as info:
        load_scenario("ch4-ex1", overrides=["simulation.integrator=rk5"])
    assert "  simulation.integrator = 'rk5': Input should be 'rk4', 'euler' or 'adaptive'" in str(info.value)


def test_every_override_is_named_in_the_source():
    with pytest.raises(ScenarioError) as info:
        load_scenario("ch4-ex1", overrides=["simulation.dt=0.01", "simulation.t_end=-1"])
    assert str(info.value).startswith(
        "built-in scenario 'ch4-ex1' with --set simulation.dt=0.01 --set simulation.t_end=-1: invalid scenario\n"
    )


def test_override_error_names_the_scenario():
    with pytest.raises(ScenarioError) as info:
        load_scenario("ch4-ex1", overrides=["simulation.t_end.x=1"])
    message = str(info.value)
    assert message.startswith("built-in scenario 'ch4-ex1': override 'simulation.t_end.x=1': ")
    assert "simulation.t_end is a float (20.0), not a table" in message


def test_override_on_scenario_file(tmp_path):
    path = tmp_path / "mine.toml"
    path.write_text(tomli_w.dumps(builtin_dict("ch4-ex1")))
    changed = load_scenario(path, overrides=["simulation.dt=0.01"])
    assert changed.simulation.dt == 0.01
    with pytest.raises(ScenarioError) as info:
        load_scenario(path, overrides=["simulation.dt=0"])
    assert str(info.value).startswith(f"{path} with --set simulation.dt=0: invalid scenario\n")


# --- property --------------------------------------------------------------------------------


@settings(max_examples=200, deadline=None)
@given(st.floats(allow_nan=False))
def test_any_float_round_trips_through_apply(value):
    out = apply_overrides(builtin_dict("ch4-ex1"), [f"simulation.t_end={value!r}"])
    assert out["simulation"]["t_end"] == value
    assert type(out["simulation"]["t_end"]) is float


@settings(max_examples=50, deadline=None)
@given(
    st.floats(min_value=0.0, max_value=1e5, exclude_min=True, allow_nan=False, allow_infinity=False)
)  # t_end / dt <= MAX_STEPS
def test_any_positive_float_round_trips_through_load(value):
    assert load_scenario("ch4-ex1", overrides=[f"simulation.t_end={value!r}"]).simulation.t_end == value
