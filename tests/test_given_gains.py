"""Gains given by the scenario (issue 11, item 1): Q, F, S and alpha besides K, each verified, never trusted."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from formationkit.cli import app
from formationkit.errors import AssumptionError, ScenarioError
from formationkit.scenarios.load import load_scenario
from formationkit.synthesis.plan import design


def _matrix(M) -> str:
    return json.dumps(np.asarray(M).tolist())


@pytest.fixture(scope="module")
def designed():
    return design(load_scenario("ch4-ex2-designed"))


def test_given_gains_equal_to_the_designed_ones_are_accepted_and_reported(designed):
    g = designed.design.gains
    table = ", ".join(f"{k} = {_matrix(v)}" for k, v in (("K", g.K), ("Q", g.Q), ("F", g.F), ("S", g.S)))
    res = CliRunner().invoke(
        app, ["check", "ch4-ex2-designed", "--json", "--set", "protocol.alpha=0.08", "--set", f"gains={{{table}}}"]
    )
    assert res.exit_code == 0, res.output
    gains = json.loads(res.stdout)["gains"]
    assert gains["given"] == ["K", "Q", "F", "S", "alpha"] and gains["designed"] == []
    np.testing.assert_allclose(gains["S"], g.S)
    assert gains["alpha"] == 0.08


def _with_gains(**gains):
    table = ", ".join(f"{k} = {_matrix(v)}" for k, v in gains.items())
    return load_scenario("ch4-ex2-designed", overrides=[f"gains={{{table}}}"])


def test_a_given_Q_is_checked_against_lmi_4_41(designed):
    with pytest.raises(
        AssumptionError,
        match=r"gains.Q fails LMI \(4.41\): the largest eigenvalue of "
        r"Q A \+ A\^T Q - 2 C\^T C is 0.4142",
    ):
        design(_with_gains(Q=np.eye(4)))
    with pytest.raises(AssumptionError, match="gains.Q is not symmetric"):
        design(_with_gains(Q=designed.design.gains.Q + np.triu(np.ones((4, 4)), 1)))
    with pytest.raises(AssumptionError, match="gains.Q is not positive definite: its smallest eigenvalue is -1"):
        design(_with_gains(Q=-np.eye(4)))


def test_a_given_F_must_be_minus_Q_inverse_C_transpose(designed):
    g = designed.design.gains
    design(_with_gains(Q=g.Q, F=g.F * (1 + 1e-3)))  # printed rounding passes
    with pytest.raises(AssumptionError, match=r"gains.F is not -Q\^-1 C\^T for the given Q"):
        design(_with_gains(Q=g.Q, F=2 * g.F))
    with pytest.raises(ScenarioError, match="gains.F needs gains.Q"):
        design(_with_gains(F=g.F))


def test_a_given_S_is_checked_against_lmi_4_59(designed):
    with pytest.raises(
        AssumptionError,
        match=r"gains.S fails LMI \(4.59\): the largest eigenvalue of "
        r"S \(A \+ BK\) \+ \(A \+ BK\)\^T S is .*, not < 0",
    ):
        design(_with_gains(S=np.eye(4)))
    with pytest.raises(ScenarioError, match=r"gains.S is the S of LMI \(4.59\), used by protocol \(4.56\) only"):
        design(load_scenario("ch4-ex1", overrides=[f"gains.S={_matrix(np.eye(3))}"]))


def test_check_says_which_gains_were_given(designed):
    res = CliRunner().invoke(app, ["check", "ch4-ex2-designed", "--set", f"gains.S={_matrix(designed.design.gains.S)}"])
    assert res.exit_code == 0, res.output
    assert "gains given by the scenario (each verified): S; designed: K, Q, F, alpha" in res.output
