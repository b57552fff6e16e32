"""Tests of :mod:`formationkit.expressions` (scenario expressions parsed by SymPy)."""

from __future__ import annotations

import os

import numpy as np
import pytest
import sympy
from hypothesis import given, settings
from hypothesis import strategies as st

from formationkit.errors import FormationError, ScenarioError
from formationkit.expressions import ExpressionVector, parse

T = sympy.Symbol("t", real=True)


# ---------------------------------------------------------------------- parse
def test_parse_valid_expression_is_the_right_function():
    e = parse("3 + 3*exp(-0.18*(t-15))", allowed=("t",), where="formation.phases[1].scale")
    assert e.free_symbols == {T}
    assert float(e.subs(T, 15)) == pytest.approx(6.0)
    assert float(e.subs(T, 15 + np.log(2) / 0.18)) == pytest.approx(4.5)


def test_parse_numbers():
    assert parse(3, allowed=(), where="k") == 3
    assert isinstance(parse(3, allowed=(), where="k"), sympy.Integer)
    assert float(parse(2.5, allowed=(), where="k")) == 2.5
    assert float(parse("2/50", allowed=("t",), where="k")) == pytest.approx(0.04)
    assert float(parse("pi", allowed=("t",), where="k")) == pytest.approx(np.pi)


def test_parse_unknown_symbol_names_key_and_allowed():
    with pytest.raises(ScenarioError) as exc:
        parse("2*sin(t + x)", allowed=("t", "i"), where="formation.phases[0].h[1]")
    msg = str(exc.value)
    assert "formation.phases[0].h[1]" in msg
    assert "['x']" in msg
    assert "allowed are ['t', 'i']" in msg
    assert "sin" in msg  # the allowed functions are listed too


def test_parse_refuses_a_symbol_allowed_elsewhere():
    # 'i' is a valid symbol for offsets but not for the leader input
    with pytest.raises(ScenarioError, match=r"unknown symbol\(s\) \['i'\]: allowed are \['t'\]"):
        parse("i*t", allowed=("t",), where="leader.input[0]")
    parse("i*t", allowed=("t", "i"), where="formation.h[0]")  # accepted there


@pytest.mark.parametrize("text", ["1 +", "sin(", "2**", "t t", "3 = t", ")", "t +* 2"])
def test_parse_syntax_errors_are_scenario_errors(text):
    with pytest.raises(ScenarioError) as exc:
        parse(text, allowed=("t",), where="leader.input[1]")
    assert not isinstance(exc.value, SyntaxError)
    assert isinstance(exc.value, FormationError)
    msg = str(exc.value)
    assert "leader.input[1]" in msg
    assert "not a valid expression" in msg or "not a scalar expression" in msg


@pytest.mark.parametrize("bad", [None, [1, 2], {"a": 1}, True])
def test_parse_refuses_non_expressions(bad):
    with pytest.raises(ScenarioError, match="simulation.k"):
        parse(bad, allowed=("t",), where="simulation.k")


def test_parse_refuses_empty_string():
    with pytest.raises(ScenarioError, match="empty"):
        parse("   ", allowed=("t",), where="protocol.c0")


def test_parse_refuses_non_scalar_results():
    with pytest.raises(ScenarioError, match="not a scalar expression"):
        parse("(1, 2)", allowed=("t",), where="k")


def test_parse_refuses_the_imaginary_unit():
    with pytest.raises(ScenarioError):
        parse("2*I*t", allowed=("t",), where="leader.input[0]")


def test_parse_does_not_execute_code(monkeypatch):
    monkeypatch.delenv("FORMATIONKIT_TEST_EVAL", raising=False)
    with pytest.raises(ScenarioError):
        parse("__import__('os').environ.setdefault('FORMATIONKIT_TEST_EVAL', '1')", allowed=("t",), where="k")
    assert "FORMATIONKIT_TEST_EVAL" not in os.environ


# ---------------------------------------------------------------------- ExpressionVector
def test_vector_evaluates_vectorised():
    v = ExpressionVector.from_strings(["sin(t)*i", "exp(-t) + i**2", "3"], symbols=("t", "i"), where="h")
    t = np.linspace(0, 5, 7)[:, None]
    i = np.arange(1, 5, dtype=float)[None, :]
    out = v(t, i)
    assert out.shape == (7, 4, 3)
    np.testing.assert_allclose(out[..., 0], np.sin(t) * i, atol=1e-15)
    np.testing.assert_allclose(out[..., 1], np.exp(-t) + i**2, atol=1e-14)
    np.testing.assert_array_equal(out[..., 2], 3.0)  # a constant component broadcasts
    assert len(v) == 3 and not v.is_constant
    # scalar arguments give a plain vector
    np.testing.assert_allclose(v(0.5, 2.0), [2 * np.sin(0.5), np.exp(-0.5) + 4, 3])


def test_constant_vector_broadcasts():
    v = ExpressionVector.from_strings(["2/50", 1, "pi"], symbols=("t",), where="leader.input")
    assert v.is_constant
    np.testing.assert_allclose(v(0.0), [0.04, 1.0, np.pi])
    ts = np.linspace(0, 1, 11)
    out = v(ts)
    assert out.shape == (11, 3)
    np.testing.assert_allclose(out, np.tile([0.04, 1.0, np.pi], (11, 1)))
    assert v().shape == (3,)
    two = ExpressionVector.from_strings(["1", "-2"], symbols=("i", "eta"), where="initial.x")
    assert two(np.arange(4.0), np.zeros((5, 1))).shape == (5, 4, 2)


@pytest.mark.parametrize(
    ("text", "derivative"),
    [
        ("3 + 3*exp(-0.18*(t - 15))", lambda t: -0.54 * np.exp(-0.18 * (t - 15))),
        ("2*sin(t + pi/4) - 2*cos(t + pi/4)", lambda t: 2 * np.cos(t + np.pi / 4) + 2 * np.sin(t + np.pi / 4)),
        ("t**3 - 2*t", lambda t: 3 * t**2 - 2),
        ("sqrt(1 + t**2)", lambda t: t / np.sqrt(1 + t**2)),
        ("log(2 + t)*tanh(t)", lambda t: np.tanh(t) / (2 + t) + np.log(2 + t) / np.cosh(t) ** 2),
        ("atan(t)", lambda t: 1 / (1 + t**2)),
        ("3/50 - exp(-0.2*t)/10", lambda t: 0.02 * np.exp(-0.2 * t)),
        ("7", lambda t: 0 * t),
    ],
)
def test_diff_t_matches_analytic_derivative(text, derivative):
    v = ExpressionVector.from_strings([text], symbols=("t",), where="k")
    d = v.diff("t")
    ts = np.linspace(0.1, 20.0, 37)
    np.testing.assert_allclose(d(ts)[:, 0], derivative(ts), rtol=1e-12, atol=1e-14)


def test_diff_with_respect_to_other_symbol_and_mixed():
    v = ExpressionVector.from_strings(["2*sin(t + (i-1)*pi/4)"], symbols=("t", "i"), where="h")
    dt = v.diff("t")
    di = v.diff("i")
    t = np.array([0.3, 1.7])[:, None]
    i = np.arange(1, 9, dtype=float)[None, :]
    np.testing.assert_allclose(dt(t, i)[..., 0], 2 * np.cos(t + (i - 1) * np.pi / 4), atol=1e-14)
    np.testing.assert_allclose(di(t, i)[..., 0], np.pi / 2 * np.cos(t + (i - 1) * np.pi / 4), atol=1e-14)


@settings(max_examples=40, deadline=None)
@given(
    a=st.floats(-5, 5, allow_nan=False),
    b=st.floats(-3, 3, allow_nan=False),
    c=st.floats(-2, 2, allow_nan=False),
    t=st.floats(-10, 10, allow_nan=False),
)
def test_diff_of_a_sin_bt_plus_c(a, b, c, t):
    v = ExpressionVector.from_strings([f"{a!r}*sin({b!r}*t) + {c!r}*t**2"], symbols=("t",), where="k")
    got = float(v.diff("t")(t)[0])
    assert got == pytest.approx(a * b * np.cos(b * t) + 2 * c * t, rel=1e-9, abs=1e-9)
    assert float(v(t)[0]) == pytest.approx(a * np.sin(b * t) + c * t**2, rel=1e-9, abs=1e-9)


def test_concatenation_and_subs():
    u = ExpressionVector.from_strings(["t", "2*t"], symbols=("t",), where="a")
    w = ExpressionVector.from_strings(["t**2"], symbols=("t",), where="b")
    both = u + w
    np.testing.assert_allclose(both(3.0), [3.0, 6.0, 9.0])
    with pytest.raises(ValueError):
        u + ExpressionVector.from_strings(["i"], symbols=("i",), where="c")
    s = u.subs(t=2 * T)
    np.testing.assert_allclose(s(1.5), [3.0, 6.0])


def test_step_functions_are_right_continuous():
    v = ExpressionVector.from_strings(["step(t - 1)", "Heaviside(t)"], symbols=("t",), where="k")
    np.testing.assert_array_equal(v(np.array([0.0, 1.0, 2.0])), [[0, 1], [1, 1], [1, 1]])


def test_from_strings_names_component_in_errors():
    with pytest.raises(ScenarioError, match=r"leader\.input\[1\]"):
        ExpressionVector.from_strings(["0", "y"], symbols=("t",), where="leader.input")
