"""The built-ins with designed gains give their recorded designs and, from those gains, their recorded runs.

``tests/golden/<name>.json`` (written by ``tests/golden/record.py``) holds a design and a run, and each is
checked against what it can be expected to reproduce:

* **The design** is an interior-point solution of LMIs (4.41) and (4.59) (CVXPY + Clarabel), exact only to
  the solver's stopping tolerances, so another build of the solver or of BLAS moves it (by about 1e-5 on
  this machine's ``Q`` when the tolerances are tightened to 1e-12).  It is compared at the bounds that those
  tolerances imply, derived beside each assertion below, and the recorded gains must satisfy the LMIs
  strictly with their recorded margins.
* **The run** is simulated from the recorded gains, given as ``[gains] K, Q, F, S``: the same arithmetic on
  any machine up to the rounding of BLAS kernels, so it is compared at 1e-10.  A failure there means the
  simulation changed, never the solver build.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import clarabel
import numpy as np
import pytest

import formationkit as fk
from formationkit.scenarios.load import builtin_names, parse_scenario

GOLDEN = Path(__file__).resolve().parent / "golden"
sys.path.insert(0, str(GOLDEN))
from record import NAMES, builtin_document, design_record, digest  # noqa: E402

RECORDED = sorted(p.stem for p in GOLDEN.glob("*.json"))
U = np.finfo(float).eps / 2
"""The unit roundoff of float64."""


def _solver_accuracy(objective: float) -> float:
    """How far an interior-point solution may be from optimal: Clarabel stops once the duality gap is below
    ``tol_gap_abs + tol_gap_rel |f|`` and the residuals below ``tol_feas`` (its defaults, which CVXPY passes)."""
    s = clarabel.DefaultSettings()
    return s.tol_gap_abs + s.tol_gap_rel * abs(objective) + s.tol_feas


def _numbers(value) -> np.ndarray:
    return np.array(value, dtype=float)  # JSON null -> NaN


def _load(name: str) -> dict:
    return json.loads((GOLDEN / f"{name}.json").read_text())


def test_every_designed_builtin_is_recorded():
    assert set(RECORDED) == set(NAMES)
    assert set(NAMES) <= set(builtin_names())


@pytest.fixture(scope="module", params=RECORDED)
def designs(request):
    """(recorded design, fresh plan of the built-in, its fresh design record)."""
    plan = fk.design(fk.load_scenario(request.param))
    return _load(request.param)["design"], plan, design_record(plan)


def test_recorded_gains_satisfy_the_lmis_strictly_with_their_margins(designs):
    recorded, plan, _ = designs
    A, B, C = plan.design.agent.A, plan.design.agent.B, plan.design.agent.C
    Q = _numbers(recorded["gains"]["Q"])
    W = Q @ A + A.T @ Q - 2 * C.T @ C  # LMI (4.41)
    # eigvalsh is backward stable: a symmetric eigenvalue moves by at most ~ n u ||W|| under rounding
    eig_tol = 4 * len(Q) * U * np.linalg.norm(W, 2)
    assert np.linalg.eigvalsh(W).max() < 0 and np.linalg.eigvalsh(Q).min() > 0
    assert abs(np.linalg.eigvalsh(W).max() - recorded["lmi_4_41"]["max_eig_W"]) <= eig_tol
    assert abs(np.linalg.eigvalsh(Q).min() - recorded["lmi_4_41"]["min_eig_Q"]) <= eig_tol
    np.testing.assert_array_equal(_numbers(recorded["gains"]["F"]), -np.linalg.inv(Q) @ C.T)  # F = -Q^-1 C^T
    if recorded["gains"]["S"] is not None:
        S = _numbers(recorded["gains"]["S"])
        Acl = A + B @ _numbers(recorded["gains"]["K"])
        V = S @ Acl + Acl.T @ S  # LMI (4.59)
        eig_tol = 4 * len(S) * U * np.linalg.norm(V, 2)
        assert np.linalg.eigvalsh(V).max() < 0 and np.linalg.eigvalsh(S).min() > 0
        assert abs(np.linalg.eigvalsh(V).max() - recorded["lmi_4_59"]["max_eig"]) <= eig_tol


def test_design_reproduces_K_G_and_lambda0_to_rounding(designs):
    recorded, plan, fresh = designs
    K_rec, K_new = _numbers(recorded["gains"]["K"]), _numbers(fresh["gains"]["K"])
    # pole placement is direct linear algebra: its result moves under rounding by about n u times the
    # condition of the closed-loop eigenvector matrix X (the sensitivity of the placed eigenvalues)
    X = np.linalg.eig(plan.design.agent.A + plan.design.agent.B @ K_rec)[1]
    n = len(X)
    k_tol = n * n * U * np.linalg.cond(X) * np.linalg.norm(K_rec)
    assert np.linalg.norm(K_new - K_rec) <= k_tol
    # the placed eigenvalues: Bauer-Fike, |d lambda| <= cond(X) ||E||_2 for the rounding E ~ n u ||A + B K||
    M = plan.design.agent.A + plan.design.agent.B @ K_rec
    poles = np.sort_complex(np.asarray(plan.scenario.gains.poles, complex))
    placed = np.sort_complex(np.linalg.eigvals(M))
    np.testing.assert_allclose(placed, poles, rtol=0, atol=np.linalg.cond(X) * n * n * U * np.linalg.norm(M, 2))
    # G = L1^-T 1: a linear solve, relative error <= n u cond(L1) (each component, up to a factor of order 1);
    # lambda_0 = lambda_min(G L1 + L1^T G) then moves by <= 2 ||dG||_inf ||L1||_2 (Weyl) plus its own rounding
    L1 = plan.topology.L1
    N = L1.shape[0]
    G_rec = _numbers(recorded["G"])
    g_tol = N * N * U * np.linalg.cond(L1)
    np.testing.assert_allclose(_numbers(fresh["G"]), G_rec, rtol=g_tol, atol=0)
    lam_tol = 2 * g_tol * np.abs(G_rec).max() * np.linalg.norm(L1, 2) * (1 + N * U)
    assert abs(fresh["lambda0"] - recorded["lambda0"]) <= lam_tol


def test_design_reproduces_the_lmi_solutions_to_the_solvers_accuracy(designs):
    recorded, plan, fresh = designs
    A, C = plan.design.agent.A, plan.design.agent.C
    # Q maximises log det Q over {W <= -m*/2 I, Q <= I}: -log det is 1-strongly convex there (its Hessian
    # Q^-1 (x) Q^-1 >= I when Q <= I), so an eps-optimal Q lies within sqrt(2 eps) of the optimum, and two
    # eps-optimal solutions within 2 sqrt(2 eps) of each other (Frobenius norm); their objectives within 2 eps.
    Q_rec, Q_new = _numbers(recorded["gains"]["Q"]), _numbers(fresh["gains"]["Q"])
    eps_Q = _solver_accuracy(recorded["objectives"]["log_det_Q"])
    q_tol = 2 * np.sqrt(2 * eps_Q)
    assert abs(fresh["objectives"]["log_det_Q"] - recorded["objectives"]["log_det_Q"]) <= 2 * eps_Q
    assert np.linalg.norm(Q_new - Q_rec) <= q_tol
    # F = -Q^-1 C^T: dF = Q^-1 dQ Q^-1 C^T to first order
    f_tol = q_tol * np.linalg.norm(C, 2) / np.linalg.eigvalsh(Q_rec).min() ** 2
    assert np.linalg.norm(_numbers(fresh["gains"]["F"]) - _numbers(recorded["gains"]["F"]), 2) <= 2 * f_tol
    # the margin of (4.41) moves by at most ||dW||_2 <= 2 ||A||_2 ||dQ||_2 (Weyl)
    w_tol = 2 * np.linalg.norm(A, 2) * q_tol
    assert abs(fresh["lmi_4_41"]["max_eig_W"] - recorded["lmi_4_41"]["max_eig_W"]) <= w_tol
    if recorded["gains"]["S"] is None:
        assert fresh["gains"]["S"] is None
        return
    # S minimises trace S over LMI (4.59) with S >= I, a strictly feasible SDP: its objective is known to
    # 2 eps, and an eps-optimal point lies within O(sqrt(eps)) of the solution set (Sturm's error bound for
    # SDPs of singularity degree 1), the constant here taken as ||S||_2
    S_rec, S_new = _numbers(recorded["gains"]["S"]), _numbers(fresh["gains"]["S"])
    eps_S = _solver_accuracy(recorded["objectives"]["trace_S"])
    assert abs(fresh["objectives"]["trace_S"] - recorded["objectives"]["trace_S"]) <= 2 * eps_S
    assert np.linalg.norm(S_new - S_rec) <= 2 * np.sqrt(2 * eps_S) * np.linalg.norm(S_rec, 2)
    # alpha = alpha_margin sup ||u_0|| on the time grid: no solver involved
    assert fresh["gains"]["alpha"] == pytest.approx(recorded["gains"]["alpha"], rel=16 * U)


@pytest.mark.parametrize("name", RECORDED)
def test_run_from_the_recorded_gains_matches_the_recorded_run(name):
    ref = _load(name)
    new = json.loads(json.dumps(digest(name, ref["design"]["gains"])).replace("NaN", "null"))
    assert new["times"] == ref["times"]
    for var, recorded in ref["variables"].items():
        assert var in new["variables"], f"{name}: variable {var} is no longer recorded"
        assert new["variables"][var]["dims"] == recorded["dims"]
        np.testing.assert_allclose(
            _numbers(new["variables"][var]["values"]),
            _numbers(recorded["values"]),
            rtol=1e-10,
            atol=1e-10,
            err_msg=f"{name}: {var}",
        )
    old_summary, new_summary = ref["metrics"]["summary"], new["metrics"]["summary"]
    for key, value in old_summary.items():
        if isinstance(value, float):
            np.testing.assert_allclose(new_summary[key], value, rtol=1e-10, atol=1e-12, err_msg=f"{name}: {key}")
        else:
            assert new_summary[key] == value, f"{name}: summary.{key}"
    assert new["metrics"]["status_detail"] == ref["metrics"]["status_detail"]
    assert new["metrics"]["status"] == ref["metrics"]["status"]
    assert new["metrics"].get("degraded_reasons") == ref["metrics"].get("degraded_reasons")


def test_given_gains_reproduce_the_designed_run_bit_for_bit():
    """The premise of the golden runs: a plan from its own designed gains, given, is the same plan."""
    document = builtin_document("fleet-20")
    document["simulation"]["t_end"] = 1.0
    designed = fk.design(parse_scenario(document, source="test"))
    gains = design_record(designed)["gains"]
    document["gains"] = {key: gains[key] for key in ("K", "Q", "F", "S")}
    given = fk.design(parse_scenario(document, source="test"))
    assert set(given.design.gains.given) == {"K", "Q", "F", "S"}
    for a, b in [
        (designed.design.gains.K, given.design.gains.K),
        (designed.design.gains.Q, given.design.gains.Q),
        (designed.design.gains.F, given.design.gains.F),
        (designed.design.gains.S, given.design.gains.S),
    ]:
        np.testing.assert_array_equal(a, b)
    assert designed.design.gains.alpha == given.design.gains.alpha
    one, two = fk.simulate(designed).dataset, fk.simulate(given).dataset
    for var in one.data_vars:
        np.testing.assert_array_equal(one[var].values, two[var].values, err_msg=var)
