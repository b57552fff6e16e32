"""Every scenario expression is evaluated on its domain before it is trusted (issue 13, item 2).

Facts tested: the size, nesting, exponent and constant bounds of :func:`formationkit.expressions.parse`
refuse what would hang SymPy or produce non-real numbers, before SymPy sees the text; the derivative
of a step is taken almost everywhere; :func:`require_finite` names the key, the expression and the
point where it fails; ``design`` evaluates offsets, leader inputs, delays, initial states, coupling
gains, altitude profiles, paths, time-varying shapes and curve motions on the run's time grid and
every follower; NaN and infinities are refused by the schema with their key; a recording that does
not fit the memory budget is refused with the estimate and the keys that lower it.
"""

from __future__ import annotations

import threading

import numpy as np
import pytest
import sympy

from conftest import builtin_dict
from formationkit.errors import ScenarioError
from formationkit.expressions import (
    MAX_DEPTH,
    MAX_EXPONENT,
    MAX_LENGTH,
    ExpressionVector,
    parse,
    require_finite,
    time_limit,
)
from formationkit.scenarios.load import parse_scenario
from formationkit.synthesis.checks import (
    DEFAULT_MEMORY_BUDGET,
    MAX_GRID_POINTS,
    check_recording_memory,
    memory_budget,
    time_grid,
)
from formationkit.synthesis.plan import design
from formationkit.synthesis.specs import SimulationSettings


def _refused(text, fragment, where="leader.input[0]"):
    with pytest.raises(ScenarioError) as info:
        parse(text, allowed=("t",), where=where)
    msg = str(info.value)
    assert where in msg and fragment in msg, msg
    return msg


# ---------------------------------------------------------------------------- bounds before SymPy
@pytest.mark.parametrize(
    "text, fragment",
    [
        ("t**(10**10)", "exponent 1e+10"),
        ("2**(10**10)", "exponent 1e+10"),
        ("2**(-10**10)", "exponent -1e+10"),  # SymPy would build a 1e10-bit rational
        ("9**9**9", "exponent 3.8742e+08"),
        ("2**(t**101)", "exponent 101"),
        ("sin(t)**1000", "exponent 1000"),
        ("1e400", "too large for a double"),
        ("exp(1000)", "overflows a double"),
        ("10**300*10**300", "overflows a double"),
        ("log(-1)", "not a real number"),
        ("sqrt(-2) + t", "not a real number"),
        ("(-8)**(1/3)", "not a real number"),
        ("t/(1-1)", "divides by zero"),
        ("1j*t", "imaginary"),
    ],
)
def test_constants_and_exponents_are_bounded_before_sympy(text, fragment):
    _refused(text, fragment)


def test_exponent_bound_is_inclusive():
    assert parse(f"t**{MAX_EXPONENT}", allowed=("t",), where="k") == parse("t", allowed=("t",), where="k") ** 100
    parse(f"(t+1)**(-{MAX_EXPONENT})", allowed=("t",), where="k")
    _refused(f"t**{MAX_EXPONENT + 1}", f"|exponent| <= {MAX_EXPONENT}")


def test_size_and_nesting_are_bounded():
    _refused("+".join(["t"] * (MAX_LENGTH // 2 + 1)), f"at most {MAX_LENGTH}")
    _refused("+".join(["t"] * 401), "more than")
    deep = "sin(" * (MAX_DEPTH + 1) + "t" + ")" * (MAX_DEPTH + 1)
    _refused(deep, f"more than {MAX_DEPTH} levels")
    _refused("(" * 1000 + "t" + ")" * 1000, "characters" if MAX_LENGTH < 2001 else "levels")
    ok = "sin(" * (MAX_DEPTH - 2) + "t" + ")" * (MAX_DEPTH - 2)
    assert parse(ok, allowed=("t",), where="k").free_symbols


def test_a_long_flat_sum_is_not_nesting():
    # 16 harmonics, 32 terms: a flat chain of + (and of * inside a term) is long, not deep
    series = " + ".join(f"{k}*cos({k}*t) - {k}*sin({k}*t)/2" for k in range(1, 17))
    expr = parse(series, allowed=("t",), where="k")
    assert float(expr.subs(sympy.Symbol("t", real=True), 0)) == sum(range(1, 17))
    assert parse("*".join(["(1 + t)"] * (MAX_DEPTH + 4)), allowed=("t",), where="k").free_symbols
    horner = "1 + t*(" * MAX_DEPTH + "1" + ")" * MAX_DEPTH  # right operands nest: really deep
    _refused(horner, f"more than {MAX_DEPTH} levels")


def test_numbers_given_as_numbers_must_be_finite():
    for value in (float("nan"), float("inf")):
        with pytest.raises(ScenarioError, match="protocol.c0 = .*finite"):
            parse(value, allowed=("i",), where="protocol.c0")


def test_derivative_of_a_step_is_taken_almost_everywhere():
    v = ExpressionVector.from_strings(["step(t - 1)", "Abs(t - 1)", "3*sign(t)"], symbols=("t",), where="k")
    d = v.diff("t")
    t = np.array([0.0, 0.5, 2.0])
    np.testing.assert_array_equal(d(t), [[0, -1, 0], [0, -1, 0], [0, 1, 0]])
    np.testing.assert_array_equal(d.diff("t")(t), np.zeros((3, 3)))


# ---------------------------------------------------------------------------- require_finite, time grid
def test_require_finite_names_key_expression_and_point():
    v = ExpressionVector.from_strings(["sin(t)", "1/(t - 1)"], symbols=("t",), where="leader.input")
    require_finite(v, {"t": np.array([0.0, 0.5, 2.0])}, keys=["a", "b"])
    expected = r"leader\.input\[1\] = 1/\(t - 1\) is not finite at t = 1 s \(it gives inf\)"
    with pytest.raises(ScenarioError, match=expected):
        require_finite(v, {"t": np.linspace(0.0, 2.0, 5)}, keys=["leader.input[0]", "leader.input[1]"])


def test_require_finite_over_followers_and_eta_names_both():
    v = ExpressionVector.from_strings(["i", "log(eta - 0.25)/(i - 3)"], symbols=("i", "eta"), where="initial.x")
    with pytest.raises(ScenarioError, match=r"initial\.x\[1\] .* at i = 1, eta = 0 \(it gives nan\)"):
        require_finite(
            v,
            {"i": np.arange(1.0, 6.0), "eta": np.linspace(0, 1, 8, endpoint=False)},
            keys=["initial.x[0]", "initial.x[1]"],
        )
    w = ExpressionVector.from_strings(["1/(i - 3)"], symbols=("i", "eta"), where="protocol.c0")
    with pytest.raises(ScenarioError, match=r"at i = 3, eta = 0 "):
        require_finite(w, {"i": np.arange(1.0, 6.0), "eta": np.array([0.0, 0.5])}, keys=["protocol.c0"])


def test_require_finite_evaluates_in_chunks_like_at_once():
    v = ExpressionVector.from_strings(["1/(t - 7.5) + i"], symbols=("t", "i"), where="h")
    grid = np.arange(0.0, 10.0, 0.5)
    for chunk in (1, 7, 1 << 18):
        with pytest.raises(ScenarioError, match=r"at t = 7.5 s, i = 1 "):
            require_finite(v, {"t": grid, "i": np.arange(1.0, 4.0)}, keys=["h[0]"], chunk=chunk)


def test_time_grid_is_rk4s_steps_and_half_steps():
    s = SimulationSettings(1.0, 0.25, 0.25)
    np.testing.assert_allclose(time_grid(s), np.arange(9) * 0.125)
    np.testing.assert_allclose(time_grid(s, 0.3, 0.6), [0.375, 0.5])  # [start, end)
    np.testing.assert_allclose(time_grid(s, 0.5, np.inf), [0.5, 0.625, 0.75, 0.875, 1.0])
    assert time_grid(s, 2.0, 3.0).size == 0
    long = SimulationSettings(1e6, 1e-3, 1.0)
    g = time_grid(long)
    assert g.size == MAX_GRID_POINTS and g[0] == 0.0 and g[-1] == 1e6


# ---------------------------------------------------------------------------- design evaluates every expression
def _design(doc):
    return design(parse_scenario(doc, source="test"))


def _refuses(doc, *fragments):
    with pytest.raises(ScenarioError) as info:
        _design(doc)
    msg = str(info.value)
    for f in fragments:
        assert f in msg, msg
    return msg


def test_offsets_pole_on_a_half_step_is_found():
    doc = builtin_dict("ch4-ex1-designed")
    doc["formation"]["phases"][0]["h"][1] = "1/(t - 1.0025)"  # dt = 5 ms: 1.0025 is a half step
    _refuses(doc, "formation.phases[0].h[1] = 1/(t - 1.0025)", "t = 1.0025 s", "i = 1")


def test_offsets_derivative_is_checked_too():
    doc = builtin_dict("ch4-ex1-designed")
    doc["formation"]["phases"][0]["h"][0] = "sqrt(t)"  # finite, its derivative is not at 0
    _refuses(doc, "formation.phases[0].h[0] (its time derivative)", "t = 0 s")


def test_offsets_of_one_follower_only():
    doc = builtin_dict("ch4-ex1-designed")
    doc["formation"]["phases"][0]["h"][2] = "log(8 - i)"  # follower 8 of 8: log(0)
    _refuses(doc, "formation.phases[0].h[2]", "i = 8")


def test_leader_input_root_of_negative_numbers():
    doc = builtin_dict("double-integrator-leader-input")
    doc["leader"]["input"][1] = "sqrt(t - 5)"
    _refuses(doc, "leader.input[1] = sqrt(t - 5)", "t = 0 s", "(it gives nan)")


def test_delay_with_a_pole_where_it_is_in_force():
    doc = builtin_dict("double-integrator-delays")
    doc["network"]["output_delay"][0]["delay"] = "0.25 + 1/(t - 20)"
    _refuses(doc, "network.output_delay[0].delay", "t = 20 s")
    doc["network"]["output_delay"][0]["delay"] = "0.25 + 1/(t - 40)"  # outside [0, 30): not evaluated there
    _design(doc)


def test_initial_states_and_coupling_for_every_follower_and_eta():
    doc = builtin_dict("double-integrator-leader-input")
    doc["initial"]["x"][0] = "log(eta - 0.5)"
    _refuses(doc, "initial.x[0] = log(eta - 0.5)", "eta = 0")
    doc = builtin_dict("double-integrator-leader-input")
    doc["protocol"]["c0"] = "1 + 1/(i - 2)"
    _refuses(doc, "protocol.c0", "i = 2")


def test_polygon_scale_and_anchor_curve():
    doc = builtin_dict("demo")  # polygon phases; omega = 0.15 rad/s
    doc["formation"]["phases"][0]["scale"] = "1/(t - 2)"
    _refuses(doc, "formation.phases[0].scale", "t = 2 s")
    doc = builtin_dict("demo")
    doc["formation"]["anchor"] = ["1/theta", "sin(theta)"]  # anchor 1 sits at theta = phi(0) = 0
    _refuses(doc, "formation.anchor[0]", "theta = 0")


def test_quadrotor_altitude_profile_from_the_leader_input():
    doc = builtin_dict("ch4-ex2")
    doc["leader"]["input"][2] = "log(t - 1)"
    _refuses(doc, "altitude profile", "leader.input", "t = 0 s", "not real")


def test_mission_path_and_time_varying_shape():
    doc = builtin_dict("ch2-uav-ugv")
    doc["mission"]["path"][1]["x"] = "30 + 1/(t - 10)"  # piece 1 is in force on [4, 16)
    _refuses(doc, "mission.path[1].x", "t = 10 s")
    doc = builtin_dict("ch2-uav-ugv")
    doc["mission"]["shape"]["tvf"]["B"] = "B1 - sqrt(5 - t)"
    _refuses(doc, "mission.shape.tvf.B[0]", "t = 5")


def test_moving_curve_spin():
    doc = builtin_dict("ch3-moving-curve")
    doc["mission"]["motion"]["spin"] = "0.1*t + log(t - 3)"
    _refuses(doc, "mission.motion.spin", "t = 0 s")


def test_integral_without_closed_form_is_refused():
    doc = builtin_dict("demo")
    doc["formation"]["omega"] = "exp(sin(t))"  # phi = int omega has no closed form
    _refuses(doc, "Integral(exp(sin(tau)), (tau, 0, t)) has no closed form", "formation.omega")


# ---------------------------------------------------------------------------- schema: NaN and inf anywhere
@pytest.mark.parametrize(
    "path, value, key",
    [
        (("simulation", "t_end"), float("nan"), "simulation.t_end"),
        (("leader", "x0", 1), float("inf"), "leader.x0[1]"),
        (("agents", "A", 0, 0), float("-inf"), "agents.A[0][0]"),
        (("initial", "x", 0), float("nan"), "initial.x[0]"),
        (("protocol", "c0"), float("nan"), "protocol.c0"),
        (("graph", "edges", 0, 2), float("nan"), "graph.edges[0][2]"),
    ],
)
def test_schema_refuses_non_finite_numbers_with_their_key(path, value, key):
    doc = builtin_dict("ch4-ex1-designed")
    node = doc
    for p in path[:-1]:
        node = node[p]
    if isinstance(path[-1], int) and path[-1] >= len(node):
        node.append(value)
    else:
        node[path[-1]] = value
    with pytest.raises(ScenarioError) as info:
        parse_scenario(doc, source="test")
    msg = str(info.value)
    assert f"{key} = " in msg and "finite" in msg, msg


def test_schema_refuses_non_finite_in_free_form_params():
    doc = builtin_dict("ch2-robotino-circle")
    group = next(g for g in doc["groups"] if g.get("kind") == "unicycle")
    group.setdefault("params", {})["K4"] = float("nan")
    with pytest.raises(ScenarioError, match=r"params\.K4 is not finite"):
        parse_scenario(doc, source="test")


def test_schema_refuses_ragged_matrices_and_bad_edges():
    doc = builtin_dict("ch4-ex1-designed")
    doc["agents"]["A"][1] = [0.0]
    with pytest.raises(ScenarioError, match=r"agents\.A = .*same number of entries"):
        parse_scenario(doc, source="test")
    doc = builtin_dict("ch4-ex1-designed")
    doc["graph"]["edges"][0] = [0]
    with pytest.raises(ScenarioError, match=r"graph\.edges = .*expected \[source, target\]"):
        parse_scenario(doc, source="test")


# ---------------------------------------------------------------------------- memory budget
def test_memory_budget_default_and_environment(monkeypatch):
    monkeypatch.delenv("FORMATIONKIT_MEMORY_BUDGET", raising=False)
    assert memory_budget() == DEFAULT_MEMORY_BUDGET == 4 * 2**30
    for text, value in (("8GiB", 8 * 2**30), ("500MB", 500 * 10**6), ("12345", 12345), ("1.5 kib", 1536)):
        monkeypatch.setenv("FORMATIONKIT_MEMORY_BUDGET", text)
        assert memory_budget() == value
    for bad in ("lots", "-1GiB", "0", "0.5", "3 parsecs"):  # 0.5 bytes rounds to none
        monkeypatch.setenv("FORMATIONKIT_MEMORY_BUDGET", bad)
        with pytest.raises(ScenarioError, match="FORMATIONKIT_MEMORY_BUDGET"):
            memory_budget()


def test_memory_estimate_boundary_is_exact():
    s = SimulationSettings(10.0, 0.01, 0.1)  # 100 strides: 101 saved times, + 1 margin
    floats = 1000
    need = 16 * floats * (1000 // 10 + 2)
    check_recording_memory(s, floats, budget=need)
    with pytest.raises(ScenarioError, match=r"save_every = .* or more.*t_end = .* or less"):
        check_recording_memory(s, floats, budget=need - 1)


def test_design_refuses_a_recording_beyond_the_budget_and_says_how_to_lower_it(monkeypatch):
    monkeypatch.delenv("FORMATIONKIT_MEMORY_BUDGET", raising=False)
    doc = builtin_dict("ch4-ex1-designed")
    doc["simulation"].update(t_end=2e5, dt=0.005, save_every=0.005)
    msg = _refuses(
        doc, "memory budget of 4 GiB", "simulation.save_every", "simulation.t_end", "FORMATIONKIT_MEMORY_BUDGET"
    )
    assert "at least 5.36 GiB" in msg  # before the team is built: 1 float per node
    monkeypatch.setenv("FORMATIONKIT_MEMORY_BUDGET", "64GiB")
    _refuses(doc, "about 145 GiB", "above the memory budget of 64 GiB")  # 4e7 times x 9 nodes x 27 floats x 16 B
    monkeypatch.delenv("FORMATIONKIT_MEMORY_BUDGET")
    doc["simulation"]["save_every"] = 0.5  # 100 times fewer samples: fits
    assert _design(doc).settings.save_stride == 100
    monkeypatch.setenv("FORMATIONKIT_MEMORY_BUDGET", "256GiB")
    doc["simulation"]["save_every"] = 0.005
    assert _design(doc).settings.t_end == 2e5  # the same run fits a larger budget


# ---------------------------------------------------------------------------- time limit
def test_time_limit_stops_endless_symbolic_work():
    with pytest.raises(ScenarioError, match="formation.omega: the symbolic work .* within 0.05 s"):
        with time_limit("formation.omega", 0.05):
            while True:
                pass


def test_time_limit_is_a_no_op_outside_the_main_thread():
    done = []

    def work():
        with time_limit("x", 0.01):
            done.append(sum(range(1000)))

    t = threading.Thread(target=work)
    t.start()
    t.join()
    assert done == [499500]
