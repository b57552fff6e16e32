"""Tests of :mod:`formationkit.design` (Algorithm 4.21; LMIs (4.41) and (4.59); PBH tests; ``design``)."""

from __future__ import annotations

import copy
import tomllib
import warnings
from importlib import resources

import control
import numpy as np
import pytest

from formationkit.errors import AssumptionError, DesignError
from formationkit.scenarios.load import builtin_names, load_scenario, parse_scenario
from formationkit.synthesis.checks import (
    require_detectable,
    require_stabilizable,
    uncontrollable_modes,
    unobservable_modes,
)
from formationkit.synthesis.gains import feedback_gain
from formationkit.synthesis.lmi import solve_lyapunov_lmi, solve_observer_lmi
from formationkit.synthesis.plan import Plan, design

# Example-1 of section 4.6
A1 = np.array([[0.0, -1.0, 1.0], [0.0, 0.0, 0.5], [-1.0, -1.0, 0.0]])
B1 = np.array([[0.0, 0.0], [0.0, 1.0], [1.0, 0.0]])
C1 = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
POLES1 = [-1.5, -1.5, -2.5]
K_THESIS = np.array([[-0.875, 2.25, -2.75], [1.875, -2.75, 0.75]])

# double integrator of Example 4.11
A2 = np.block([[np.zeros((2, 2)), np.eye(2)], [np.zeros((2, 4))]])
B2 = np.vstack([np.zeros((2, 2)), np.eye(2)])
C2 = np.hstack([np.eye(2), np.zeros((2, 2))])

SYSTEMS = {"ch4-ex1": (A1, B1, C1), "double-integrator": (A2, B2, C2)}


def _raw(name: str) -> dict:
    raw = resources.files("formationkit.scenarios.builtin").joinpath(f"{name}.toml").read_bytes()
    return tomllib.loads(raw.decode("utf-8"))


def _design_dict(data: dict) -> Plan:
    return design(parse_scenario(data, source="test"))


def _hurwitz(M: np.ndarray) -> bool:
    return bool(np.linalg.eigvals(M).real.max() < 0)


# ---------------------------------------------------------------------- feedback gain
def test_pole_placement_ch4_ex1_matches_thesis():
    fb = feedback_gain(A1, B1, poles=np.array(POLES1))
    assert fb.method == "place"
    eig = np.sort(np.linalg.eigvals(A1 + B1 @ fb.K).real)
    np.testing.assert_allclose(eig, np.sort(POLES1), atol=1e-8)
    np.testing.assert_allclose(np.linalg.eigvals(A1 + B1 @ fb.K).imag, 0.0, atol=1e-8)
    np.testing.assert_allclose(np.sort(fb.eigenvalues.real), np.sort(POLES1), atol=1e-8)
    np.testing.assert_allclose(fb.K, K_THESIS, atol=1e-10)
    # python-control's convention is A - B K
    np.testing.assert_allclose(fb.K, -np.asarray(control.place(A1, B1, POLES1)), atol=1e-10)


def test_pole_placement_double_integrator_distinct_complex_poles():
    poles = np.array([-1.0 + 0.5j, -1.0 - 0.5j, -2.0, -3.0])
    fb = feedback_gain(A2, B2, poles=poles)
    got = np.sort_complex(np.linalg.eigvals(A2 + B2 @ fb.K))
    np.testing.assert_allclose(got, np.sort_complex(poles), atol=1e-8)
    np.testing.assert_allclose(fb.K, -np.asarray(control.place(A2, B2, poles)), atol=1e-10)


def test_pole_placement_example_2_gain():
    # Example-2: K = [-1.6 I, -2.6 I] places (s + 1)(s + 1.6) on each axis
    fb = feedback_gain(A2, B2, poles=np.array([-1.0, -1.0, -1.6, -1.6]))
    np.testing.assert_allclose(fb.K, np.hstack([-1.6 * np.eye(2), -2.6 * np.eye(2)]), atol=1e-9)


def test_lqr_default_weights_matches_control():
    for A, B, _ in SYSTEMS.values():
        fb = feedback_gain(A, B)
        assert fb.method == "lqr"
        assert _hurwitz(A + B @ fb.K)
        Kc, _, _ = control.lqr(A, B, np.eye(A.shape[0]), np.eye(B.shape[1]))
        np.testing.assert_allclose(fb.K, -np.asarray(Kc), atol=1e-9)


def test_lqr_given_weights_matches_control_and_riccati():
    Qx = np.diag([1.0, 2.0, 3.0])
    R = np.diag([0.5, 4.0])
    fb = feedback_gain(A1, B1, lqr_weights=(Qx, R))
    Kc, X, _ = control.lqr(A1, B1, Qx, R)
    np.testing.assert_allclose(fb.K, -np.asarray(Kc), atol=1e-9)
    # the optimal gain is -R^-1 B^T X with X solving the algebraic Riccati equation
    X = np.asarray(X)
    np.testing.assert_allclose(A1.T @ X + X @ A1 - X @ B1 @ np.linalg.solve(R, B1.T) @ X + Qx, 0.0, atol=1e-8)
    np.testing.assert_allclose(fb.K, -np.linalg.solve(R, B1.T @ X), atol=1e-9)
    assert _hurwitz(A1 + B1 @ fb.K)


def test_given_gain_is_checked():
    fb = feedback_gain(A1, B1, K=K_THESIS)
    assert fb.method == "given"
    np.testing.assert_array_equal(fb.K, K_THESIS)
    with pytest.raises(DesignError, match="not Hurwitz"):
        feedback_gain(A1, B1, K=np.zeros((2, 3)))  # A of Example-1 has the unstable eigenvalue 0.3129
    with pytest.raises(DesignError, match="not Hurwitz"):
        feedback_gain(A2, B2, K=np.zeros((2, 4)))  # double integrator: eigenvalue 0
    with pytest.raises(DesignError, match="not Hurwitz"):
        feedback_gain(A2, B2, K=np.hstack([np.eye(2), -np.eye(2)]))  # s^2 + s - 1 has a root > 0
    with pytest.raises(DesignError, match="shape"):
        feedback_gain(A1, B1, K=np.zeros((3, 2)))


def test_bad_pole_requests_raise_design_error():
    with pytest.raises(DesignError, match="negative real part"):
        feedback_gain(A1, B1, poles=np.array([-1.0, -2.0, 0.5]))
    with pytest.raises(DesignError, match="negative real part"):
        feedback_gain(A1, B1, poles=np.array([-1.0, -2.0, 0.0]))
    with pytest.raises(DesignError, match="entries"):
        feedback_gain(A1, B1, poles=np.array([-1.0, -2.0]))
    # a pole repeated more often than rank(B) = 2 cannot be placed
    with pytest.raises(DesignError, match="failed"):
        feedback_gain(A1, B1, poles=np.array([-1.0, -1.0, -1.0]))
    with pytest.raises(DesignError, match="only one"):
        feedback_gain(A1, B1, poles=np.array(POLES1), K=K_THESIS)


# ---------------------------------------------------------------------- PBH checks
def test_require_detectable_names_the_unstable_unobserved_eigenvalue():
    A = np.diag([2.5, -1.0])
    C = np.array([[0.0, 1.0]])
    assert unobservable_modes(A, C) == [2.5]
    with pytest.raises(AssumptionError) as exc:
        require_detectable(A, C)
    msg = str(exc.value)
    assert "eigenvalue(s) 2.5 of A are unobservable" in msg
    assert "4.13" in msg
    # the LMI (4.41) has no solution either
    with pytest.raises(DesignError, match="not detectable"):
        solve_observer_lmi(A, C)


def test_require_detectable_complex_pair():
    A = np.zeros((3, 3))
    A[:2, :2] = [[0.5, 2.0], [-2.0, 0.5]]
    A[2, 2] = -1.0
    C = np.array([[0.0, 0.0, 1.0]])
    with pytest.raises(AssumptionError) as exc:
        require_detectable(A, C)
    msg = str(exc.value)
    assert "0.5+2j" in msg and "0.5-2j" in msg


def test_detectable_but_not_observable_passes():
    A = np.diag([-3.0, 1.0])
    C = np.array([[0.0, 1.0]])
    assert unobservable_modes(A, C) == [-3.0]
    require_detectable(A, C)  # the unobserved mode is stable
    sol = solve_observer_lmi(A, C)
    F = -np.linalg.solve(sol.X, C.T)
    assert _hurwitz(A + F @ C)


def test_require_stabilizable_names_the_unstable_unactuated_eigenvalue():
    A = np.diag([3.0, -1.0])
    B = np.array([[0.0], [1.0]])
    assert uncontrollable_modes(A, B) == [3.0]
    with pytest.raises(AssumptionError) as exc:
        require_stabilizable(A, B)
    msg = str(exc.value)
    assert "eigenvalue(s) 3 of A are uncontrollable" in msg
    assert "4.12" in msg
    require_stabilizable(np.diag([-3.0, 1.0]), B)  # the unactuated mode is stable


def test_thesis_systems_pass_pbh_tests():
    for A, B, C in SYSTEMS.values():
        assert uncontrollable_modes(A, B) == []
        assert unobservable_modes(A, C) == []
        require_stabilizable(A, B)
        require_detectable(A, C)


# ---------------------------------------------------------------------- LMIs
@pytest.mark.parametrize("name", sorted(SYSTEMS))
def test_observer_lmi_4_41(name):
    A, _, C = SYSTEMS[name]
    sol = solve_observer_lmi(A, C)
    Q = sol.X
    np.testing.assert_array_equal(Q, Q.T)
    eig_q = np.linalg.eigvalsh(Q)
    assert eig_q.min() > 0
    W = Q @ A + A.T @ Q - 2 * C.T @ C
    eig_w = np.linalg.eigvalsh(0.5 * (W + W.T))
    assert eig_w.max() < 0
    assert sol.lhs_max_eigenvalue == pytest.approx(eig_w.max(), rel=1e-9, abs=1e-12)
    assert sol.min_eigenvalue == pytest.approx(eig_q.min(), rel=1e-9, abs=1e-12)
    # property (4.55): F = -Q^-1 C^T makes A + F C Hurwitz
    F = -np.linalg.solve(Q, C.T)
    assert _hurwitz(A + F @ C)
    # and the Lyapunov certificate: Q (A + F C) + (A + F C)^T Q = W < 0
    Acl = A + F @ C
    np.testing.assert_allclose(Q @ Acl + Acl.T @ Q, W, atol=1e-9)


@pytest.mark.parametrize("name", sorted(SYSTEMS))
def test_lyapunov_lmi_4_59(name):
    A, B, _ = SYSTEMS[name]
    K = feedback_gain(A, B, poles=np.array(POLES1 if name == "ch4-ex1" else [-1.0, -1.0, -1.6, -1.6])).K
    Acl = A + B @ K
    sol = solve_lyapunov_lmi(Acl)
    S = sol.X
    np.testing.assert_array_equal(S, S.T)
    assert np.linalg.eigvalsh(S).min() > 0
    lhs = S @ Acl + Acl.T @ S
    assert np.linalg.eigvalsh(0.5 * (lhs + lhs.T)).max() < 0
    assert sol.lhs_max_eigenvalue < 0 and sol.min_eigenvalue > 0


def test_lyapunov_lmi_refuses_non_hurwitz():
    with pytest.raises(DesignError):
        solve_lyapunov_lmi(A1)  # A of Example-1 has eigenvalue 0.3129 > 0


# ---------------------------------------------------------------------- design()
@pytest.fixture(scope="module")
def plans() -> dict[str, Plan]:
    return {name: design(load_scenario(name)) for name in builtin_names()}


def test_builtin_names():
    assert {"ch4-ex1", "double-integrator-leader-input"} <= set(builtin_names())


@pytest.mark.parametrize("name", ["ch4-ex1-designed", "double-integrator-leader-input"])
def test_design_diagnostics_agree_with_the_facts(plans, name):
    plan = plans[name]
    A, B, C = plan.design.agent.A, plan.design.agent.B, plan.design.agent.C
    g, d = plan.design.gains, plan.design.diagnostics
    # K: A + B K Hurwitz, with the requested poles
    eig = np.linalg.eigvals(A + B @ g.K)
    assert eig.real.max() < 0
    assert np.all(np.asarray(d.closed_loop_eigenvalues).real < 0)
    np.testing.assert_allclose(np.sort(np.real(eig)), np.sort(np.real(d.closed_loop_eigenvalues)), atol=1e-9)
    np.testing.assert_allclose(np.sort(eig.real), np.sort(plan.scenario.gains.poles), atol=1e-8)
    # LMI (4.41) and (4.55)
    Q = g.Q
    W = Q @ A + A.T @ Q - 2 * C.T @ C
    assert np.linalg.eigvalsh(0.5 * (W + W.T)).max() < 0
    assert np.linalg.eigvalsh(Q).min() > 0
    assert d.lmi_4_41["max_eig_W"] < 0 and d.lmi_4_41["min_eig_Q"] > 0
    np.testing.assert_allclose(g.P, np.linalg.inv(Q), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(g.F, -g.P @ C.T, rtol=1e-9, atol=1e-12)
    assert np.all(np.asarray(d.observer_eigenvalues).real < 0)
    np.testing.assert_allclose(
        np.sort_complex(d.observer_eigenvalues), np.sort_complex(np.linalg.eigvals(A + g.F @ C)), atol=1e-9
    )
    np.testing.assert_array_equal(g.Gamma, np.eye(C.shape[0]))
    # formation compatibility (4.5) holds on every phase
    assert d.compatibility
    for c in d.compatibility:
        assert c.residual < 1e-9
        assert c.K_h_residual < 1e-9
    # topology
    rep = plan.design.topology_report
    assert rep.spanning_tree and rep.lambda0 > 0
    assert rep.G is not None and np.all(rep.G > 0)


def test_design_ch4_ex1_specifics(plans):
    plan = plans["ch4-ex1"]
    rep = plan.design.topology_report
    assert rep.leader_neighbours == (1,)
    assert rep.spanning_tree is True
    assert rep.strongly_connected_followers is False
    assert rep.undirected_followers is False
    assert rep.unreachable == ()
    np.testing.assert_allclose(plan.design.gains.K, K_THESIS, atol=1e-10)
    assert plan.design.gains.S is None and plan.design.gains.alpha is None
    assert plan.design.diagnostics.lmi_4_59 is None
    assert plan.design.diagnostics.leader_input_bound == 0.0
    assert plan.design.diagnostics.warnings == ()
    out = plan.to_dict()
    assert out["topology"]["followers"] == 8 and out["topology"]["edges"] == 11
    assert out["protocol"]["kind"] == "observer"


def test_design_leader_input_specifics(plans):
    plan = plans["double-integrator-leader-input"]
    d, g = plan.design.diagnostics, plan.design.gains
    t_end = plan.scenario.simulation.t_end
    # u0 = (0.04, 0.06 - 0.1 e^{-0.2 t}); ||u0|| is largest at t_end (the bound -> sqrt(0.04^2 + 0.06^2))
    analytic = float(np.hypot(0.04, 0.06 - 0.1 * np.exp(-0.2 * t_end)))
    assert d.leader_input_bound == pytest.approx(analytic, abs=1e-6)
    assert d.leader_input_bound < np.hypot(0.04, 0.06)
    ts = np.linspace(0, t_end, 1001)
    assert np.hypot(0.04, 0.06 - 0.1 * np.exp(-0.2 * ts)).max() == pytest.approx(analytic, abs=1e-12)
    # alpha = 'auto' -> 1.05 * sup ||u0|| (Assumption 4.25)
    assert g.alpha == pytest.approx(1.05 * d.leader_input_bound, rel=1e-12)
    # LMI (4.59)
    S = g.S
    Acl = plan.design.agent.A + plan.design.agent.B @ g.K
    assert np.linalg.eigvalsh(S).min() > 0
    assert np.linalg.eigvalsh(S @ Acl + Acl.T @ S).max() < 0
    assert d.lmi_4_59["max_eig"] < 0 and d.lmi_4_59["min_eig_S"] > 0
    rep = plan.design.topology_report
    assert rep.leader_neighbours == (1, 4)
    assert rep.strongly_connected_followers is True  # the directed ring 1 -> ... -> 6 -> 1


def test_design_refuses_graph_without_spanning_tree():
    data = _raw("ch4-ex1")
    # drop 4 -> 5 and 3 -> 5: 5 then hears nobody, and 6, 7, 8 only hear 5 and each other
    data["graph"]["edges"] = [e for e in data["graph"]["edges"] if e[:2] not in ([4, 5], [3, 5])]
    with pytest.raises(AssumptionError) as exc:
        _design_dict(data)
    assert "followers [5, 6, 7, 8] are not reachable" in str(exc.value)


def test_design_edge_adaptive_refuses_directed_followers():
    data = _raw("ch4-ex1")
    data["protocol"]["kind"] = "edge-adaptive"
    with pytest.raises(AssumptionError, match="directed") as exc:
        _design_dict(data)
    assert "4.14" in str(exc.value)


def test_design_edge_adaptive_accepts_undirected_followers():
    data = _raw("ch4-ex1")
    data["protocol"]["kind"] = "edge-adaptive"
    ring = [[i, i % 8 + 1, 1.0] for i in range(1, 9)]
    data["graph"]["edges"] = [[0, 1, 1.0]] + ring + [[j, i, w] for i, j, w in ring]
    plan = _design_dict(data)
    assert plan.design.topology_report.undirected_followers is True
    assert plan.design.topology_report.strongly_connected_followers is True


def test_design_full_access_refuses_missing_leader_edges():
    data = _raw("ch4-ex1")
    data["protocol"]["kind"] = "full-access"
    with pytest.raises(AssumptionError) as exc:
        _design_dict(data)
    assert "followers [2, 3, 4, 5, 6, 7, 8] do not hear the leader" in str(exc.value)


def test_design_full_access_accepts_full_leader_access():
    data = _raw("ch4-ex1")
    data["protocol"]["kind"] = "full-access"
    data["graph"]["edges"] = data["graph"]["edges"] + [[0, i, 0.5] for i in range(2, 9)]
    plan = _design_dict(data)
    assert plan.design.topology_report.leader_neighbours == tuple(range(1, 9))


def test_design_leader_input_alpha_below_bound():
    data = _raw("double-integrator-leader-input")
    data["protocol"]["alpha"] = 0.05
    t_end = data["simulation"]["t_end"]
    bound = float(np.hypot(0.04, 0.06 - 0.1 * np.exp(-0.2 * t_end)))
    assert bound > 0.05
    with pytest.raises(AssumptionError) as exc:
        _design_dict(data)
    msg = str(exc.value)
    assert f"{bound:.6g}" in msg
    assert "alpha = 0.05" in msg
    # an alpha above the bound is accepted as given
    data["protocol"]["alpha"] = 0.08
    plan = _design_dict(data)
    assert plan.design.gains.alpha == 0.08


def test_design_leader_input_auto_alpha_needs_nonzero_input():
    data = _raw("double-integrator-leader-input")
    del data["leader"]["input"]
    with pytest.raises(AssumptionError, match="leader input is zero"):
        _design_dict(data)


def test_design_warns_on_leader_input_with_observer_protocol():
    data = copy.deepcopy(_raw("double-integrator-leader-input"))
    data["protocol"] = {"kind": "observer", "c0": 1.0}
    plan = _design_dict(data)
    assert plan.design.gains.S is None
    assert len(plan.design.diagnostics.warnings) == 1
    assert "u_0 = 0" in plan.design.diagnostics.warnings[0]


def test_design_refuses_unstabilizable_and_undetectable_agents():
    data = _raw("ch4-ex1")
    data["agents"]["B"] = [[0.0, 0.0], [0.0, 0.0], [0.0, 0.0]]
    with pytest.raises(AssumptionError, match="not stabilizable"):
        _design_dict(data)
    data = _raw("ch4-ex1")
    data["agents"]["C"] = [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]
    with pytest.raises(AssumptionError, match="not detectable"):
        _design_dict(data)


@pytest.mark.parametrize("eps", [1e-6, 1e-9, 1e-12])
def test_pole_placement_that_does_not_reach_its_poles_is_refused(eps):
    """A nearly uncontrollable pair: the placed eigenvalues miss the requested poles (K ~ 1/eps), which a design
    must say instead of passing the gain on (scipy's "Convergence was not reached" warning alone did not)."""
    from formationkit.synthesis.gains import feedback_gain

    A = np.diag([1.0, 1.0 + eps])
    B = np.array([[1.0], [1.0]])
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no raw library warning reaches the user either
        with pytest.raises(DesignError, match=r"gains.poles = \[-1.0, -2.0\] did not converge"):
            feedback_gain(A, B, poles=np.array([-1.0, -2.0]))


def test_pole_placement_reaches_repeated_poles_up_to_the_rank_of_b():
    from formationkit.synthesis.gains import feedback_gain

    A = np.array([[0.0, 1, 0, 0], [0, 0, 0, 0], [0, 0, 0, 1], [0, 0, 0, 0]])
    B = np.array([[0.0, 0], [1, 0], [0, 0], [0, 1]])
    design = feedback_gain(A, B, poles=np.array([-1.0, -1.0, -1.6, -1.6]))
    np.testing.assert_allclose(np.sort_complex(design.eigenvalues), [-1.6, -1.6, -1.0, -1.0], atol=1e-9)
