"""Critical points and acnodes (isolated real zeros) of the implicit polynomial H (2.5); why they matter for (2.22).

The chapter-2 shape (spec section 1.1, recommendation R1) has one real acnode.  It is checked three ways:
Newton (the code under test), an exact resultant of H_x, H_y on the world monomials (sympy), and the
parametrization alone (a real point x(a + ib), y(a + ib) with b != 0 is a double point of the curve).
"""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest
import sympy as sp
import typer
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import fsolve
from typer.testing import CliRunner

from formationkit.cli.shape import shape_app
from formationkit.errors import ScenarioError
from formationkit.shapes.double_points import parametric_acnodes
from formationkit.shapes.efd import EFD, PlanarEFD3D
from formationkit.shapes.implicit import (
    AcnodeWarning,
    CriticalPoint,
    PlanarImplicit3D,
    acnode_search_bound,
    acnodes,
    critical_points,
    extraneous_branches,
    implicitize,
)

THESIS = EFD([10, 20], [7, 0.5], [3, 0], [1, 0.2], [7, 1])
#: Its acnode (also found by the resultant and by the parametrization below).
ACNODE = np.array([-3.6318675882, -41.7895152696])
ACNODE_DISTANCE = 55.5171967


@pytest.fixture(scope="module")
def thesis():
    H = implicitize(THESIS)
    return H, critical_points(H, THESIS)


def dense_distance(efd, q, m=400_000):
    return float(np.linalg.norm(efd.points(2 * np.pi * np.arange(m) / m) - q, axis=1).min())


# ------------------------------------------------------------------------------ analytic facts
def test_circle_one_critical_point_at_centre_not_an_acnode():
    x0, y0, R = 3.0, -2.0, 2.5
    circle = EFD([x0, y0], [R], [0], [0], [R])
    H = implicitize(circle)
    cps = critical_points(H, circle)
    assert len(cps) == 1
    cp = cps[0]
    assert isinstance(cp, CriticalPoint) and cp.kind == "minimum" and cp.is_extremum
    np.testing.assert_allclose(cp.position, [x0, y0], atol=1e-12)
    np.testing.assert_allclose(cp.value, -R / 2, rtol=1e-12)  # H = (r^2 - R^2) / (2R)
    np.testing.assert_allclose(cp.hessian_eigenvalues, [1 / R, 1 / R], rtol=1e-12)
    np.testing.assert_allclose(cp.distance_to_curve, R, rtol=1e-12)
    assert acnodes(H, circle) == ()
    with pytest.raises(AttributeError):
        cp.value = 0.0  # frozen


def test_ellipse_centre_only():
    ellipse = EFD([1.0, 4.0], [3.0], [1.0], [0.5], [2.0])  # rotated, general ellipse
    H = implicitize(ellipse)
    assert H.degree == 2
    cps = critical_points(H, ellipse)
    assert len(cps) == 1 and cps[0].kind == "minimum" and cps[0].value < 0
    np.testing.assert_allclose(cps[0].position, ellipse.center, atol=1e-10)
    assert acnodes(H, ellipse, points=cps) == ()


def test_hessian_matches_finite_differences_of_the_gradient(thesis):
    H, _ = thesis
    rng = np.random.default_rng(3)
    q = rng.normal(size=(7, 2)) * 20 + [10, 20]
    h = 1e-5
    num = np.stack([(H.gradient(*(q + h * e).T) - H.gradient(*(q - h * e).T)) / (2 * h) for e in np.eye(2)], axis=2)
    K = H.hessian(*q.T)
    np.testing.assert_allclose(K, num, rtol=1e-6, atol=1e-8)
    np.testing.assert_array_equal(K, np.swapaxes(K, 1, 2))
    v, g, _K2 = H.value_gradient_hessian(q[:, 0], q[:, 1])
    np.testing.assert_allclose(v, H.value(*q.T), rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(g, H.gradient(*q.T), rtol=1e-13, atol=1e-13)


# ------------------------------------------------------------------------- the chapter-2 shape
def test_thesis_shape_critical_points_and_its_acnode(thesis):
    H, cps = thesis
    kinds = sorted((cp.kind, round(float(cp.value), 3)) for cp in cps)
    # interior minimum, a saddle outside (H > 0) and the acnode (H = 0): 3 real critical points in all
    assert kinds == [("minimum", -3.155), ("minimum", -0.0), ("saddle", 10.05)]
    found = acnodes(H, THESIS, points=cps)
    assert len(found) == 1
    a = found[0]
    np.testing.assert_allclose(a.position, ACNODE, atol=1e-8)
    # H ~ 0 and grad H ~ 0 there, evaluated independently of the solver
    assert abs(float(H.value(*a.position))) < 1e-7
    assert np.linalg.norm(H.gradient(*a.position)) < 1e-10
    # definite Hessian (finite differences of the gradient): H has a local minimum 0, an isolated zero
    h = 1e-4
    K = np.stack(
        [(H.gradient(*(a.position + h * e)) - H.gradient(*(a.position - h * e))) / (2 * h) for e in np.eye(2)], axis=1
    )
    eig = np.linalg.eigvalsh(0.5 * (K + K.T))
    assert eig[0] > 0.05 and eig[1] > 0.05
    np.testing.assert_allclose(a.hessian_eigenvalues, eig, rtol=1e-6)
    th = np.linspace(0, 2 * np.pi, 64)
    ring = a.position + 0.05 * np.stack([np.cos(th), np.sin(th)], axis=1)
    assert np.all(H.value(*ring.T) > 1e-4)
    # off the curve, at the reported distance (dense samples, independent of the refined distance)
    np.testing.assert_allclose(a.distance_to_curve, dense_distance(THESIS, a.position), atol=1e-5)
    np.testing.assert_allclose(a.distance_to_curve, ACNODE_DISTANCE, atol=1e-6)
    assert a.distance_to_curve > 16.0
    # ... and the sign-change test does not see it, even in a box that contains it
    assert extraneous_branches(H, THESIS, margin=4.0, grid=200).shape[0] == 0
    assert a.to_dict() == {
        "position": [float(a.position[0]), float(a.position[1])],
        "distance_to_curve": a.distance_to_curve,
    }


def test_a_small_box_of_critical_points_misses_it_but_the_parametric_search_does_not():
    """The Newton search on grad H = 0 covers a box (``margin`` curve sizes); the curve's parametrization
    finds the acnode wherever it is (issue 22: ch3-ex2's third acnode, 352.9 m away, was outside the box)."""
    H = implicitize(THESIS)
    assert not [cp for cp in critical_points(H, THESIS, margin=1.0) if cp.is_extremum and abs(cp.value) < 1e-6]
    for margin in (1.0, 4.0):
        (a,) = acnodes(H, THESIS, margin=margin)
        np.testing.assert_allclose(a.position, ACNODE, atol=1e-6)


def real_critical_points_by_resultant(H):
    """All real solutions of H_x = H_y = 0 in the plane: Res_y(H_x, H_y)(x) = 0, then a common y (sympy, exact
    rational arithmetic on the world monomial coefficients of (2.5))."""
    x, y = sp.symbols("x y")
    W = H.monomial_coefficients()
    d = H.degree
    P = sum(sp.Rational(float(W[i, j])) * x**i * y**j for i in range(d + 1) for j in range(d + 1 - i))
    Hx, Hy = sp.diff(P, x), sp.diff(P, y)
    res = sp.Poly(sp.resultant(Hx, Hy, y), x)
    out = []
    for r in res.nroots(n=30):
        if abs(sp.im(r)) > 1e-12 * (1 + abs(r)):
            continue
        xv = sp.re(r)
        for ry in sp.Poly(Hx.subs(x, xv), y).nroots(n=30):
            if abs(sp.im(ry)) < 1e-10 * (1 + abs(ry)) and abs(Hy.subs({x: xv, y: sp.re(ry)})) < 1e-8:
                out.append((float(xv), float(sp.re(ry)), float(P.subs({x: xv, y: sp.re(ry)}))))
    return out


def test_cross_check_exact_resultant(thesis):
    H, cps = thesis
    exact = real_critical_points_by_resultant(H)
    assert len(exact) == len(cps) == 3  # the Newton search misses none, in the whole plane
    for xe, ye, he in exact:
        match = [cp for cp in cps if np.linalg.norm(cp.position - [xe, ye]) < 1e-7]
        assert len(match) == 1
        np.testing.assert_allclose(match[0].value, he, atol=1e-9)
    assert sum(abs(he) < 1e-7 for *_, he in exact) == 1  # one real zero among them: the acnode
    acnode = next((xe, ye) for xe, ye, he in exact if abs(he) < 1e-7)
    np.testing.assert_allclose(acnode, ACNODE, atol=1e-8)


def real_points_of_complex_parameters(e, b_starts=(0.3, 1.0, 2.0)):
    """Real points reached by complex parameters delta = a + ib, b != 0 (and by their conjugates): double
    points of the curve that are not on the real trace.  Uses the EFD alone, not H (scipy's fsolve on the
    complex series, independently of formationkit's search)."""

    def xy(z):
        k = np.arange(1, e.n_harmonics + 1)
        with np.errstate(all="ignore"):  # fsolve may wander to huge b: those starts fail, quietly
            c, s = np.cos(np.multiply.outer(z, k)), np.sin(np.multiply.outer(z, k))
            return e.center[0] + c @ e.A + s @ e.B, e.center[1] + c @ e.C + s @ e.D

    def f(ab):  # Im / b: removes the trivial solutions b = 0 (the real curve itself)
        x, y = xy(ab[0] + 1j * ab[1])
        return [x.imag / ab[1], y.imag / ab[1]]

    points = []
    for a0 in np.linspace(0, 2 * np.pi, 24, endpoint=False):
        for b0 in b_starts:
            ab, _, ier, _ = fsolve(f, [a0, b0], full_output=True)
            if ier == 1 and abs(ab[1]) > 1e-6 and np.max(np.abs(f(ab))) < 1e-9:
                x, y = xy(ab[0] + 1j * ab[1])
                points.append([x.real, y.real])
    return np.array(points).reshape(-1, 2)


def test_cross_check_parametrization_only():
    points = real_points_of_complex_parameters(THESIS)
    assert points.shape[0] > 0
    np.testing.assert_allclose(points, np.broadcast_to(ACNODE, points.shape), atol=1e-6)  # one real one only


@pytest.mark.parametrize("seed", range(6))
def test_random_two_harmonic_shapes_match_the_parametrization(seed):
    rng = np.random.default_rng(seed)
    A, B, C, D = rng.normal(size=(4, 2)) * [1.0, 0.4]
    A[0] += 2.0
    D[0] += 1.5
    e = EFD(rng.normal(size=2) * 5, A, B, C, D)
    C_ = e.points(2 * np.pi * np.arange(2000) / 2000)
    lo, hi = C_.min(axis=0), C_.max(axis=0)
    size = float((hi - lo).max())
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        H = implicitize(e)
    found = np.array([a.position for a in acnodes(H, e)]).reshape(-1, 2)
    bound = acnode_search_bound(e)
    b_max = float(np.arccosh(bound.c_max)) if bound.c_max > 1 else 0.1
    expected = real_points_of_complex_parameters(e, np.linspace(0.1, b_max, 12))
    expected = expected[np.linalg.norm(expected - e.center, axis=1) <= bound.listed]
    for q in expected:  # nothing fsolve finds is missed, wherever it is
        assert np.linalg.norm(q - e.center) <= bound.radius * (1 + 1e-9)
        assert np.min(np.linalg.norm(found - q, axis=1), initial=np.inf) < 1e-6 * max(size, np.linalg.norm(q))
    for q in found:  # and every acnode listed is a real point of complex parameters
        assert np.min(np.linalg.norm(expected - q, axis=1), initial=np.inf) < 1e-6 * max(size, np.linalg.norm(q))


def test_cross_check_brute_force_grid(thesis):
    """The minimum of H^2 + |grad H|^2 over a fine grid of the search box, away from the curve, is at the acnode."""
    H, _ = thesis
    xs = np.linspace(-120, 140, 521)
    ys = np.linspace(-110, 150, 521)  # 0.5 m cells
    X, Y = np.meshgrid(xs, ys)
    v, g = H.value_and_gradient(X, Y)
    F = v**2 + (g**2).sum(axis=-1)
    near_curve = np.abs(v) < 3.0  # H ~ signed distance: a band around the curve
    F[near_curve & (np.hypot(X - 10, Y - 20) < 15)] = np.inf
    k = np.unravel_index(np.argmin(F), F.shape)
    assert np.hypot(X[k] - ACNODE[0], Y[k] - ACNODE[1]) < 2.0  # F is flat along the soft Hessian axis
    for half in (2.0, 0.05):  # zoom: 1 cm, then 0.25 mm cells
        xs = np.linspace(X[k] - half, X[k] + half, 401)
        ys = np.linspace(Y[k] - half, Y[k] + half, 401)
        X, Y = np.meshgrid(xs, ys)
        v, g = H.value_and_gradient(X, Y)
        F = v**2 + (g**2).sum(axis=-1)
        k = np.unravel_index(np.argmin(F), F.shape)
    assert np.hypot(X[k] - ACNODE[0], Y[k] - ACNODE[1]) < 2e-3 and F[k] < 1e-8


# ---------------------------------------------------------------------- why acnodes matter: (2.22)
def test_deployment_flow_started_near_the_acnode_converges_to_it(thesis):
    H, _ = thesis
    eps = 1e-14

    def rate(p):
        v, g = H.value_and_gradient(p[:, 0], p[:, 1])
        return -(v / ((g**2).sum(axis=1) + eps))[:, None] * g  # (2.22) with lambda = 1

    th = np.linspace(0, 2 * np.pi, 8, endpoint=False)
    p = ACNODE + 0.1 * np.stack([np.cos(th), np.sin(th)], axis=1)
    dt = 0.05
    for _ in range(300):
        k1 = rate(p)
        k2 = rate(p + 0.5 * dt * k1)
        k3 = rate(p + 0.5 * dt * k2)
        k4 = rate(p + dt * k3)
        p = p + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    dist = np.linalg.norm(p - ACNODE, axis=1)
    assert np.all(dist < 1e-3)  # from 0.1 m: trapped, 55 m from the curve
    assert np.all(np.abs(H.value(p[:, 0], p[:, 1])) < 1e-7)  # and |H| ~ 0 there: it looks converged


# ---------------------------------------------------------------------------------- 3-D, warnings
def test_planar_3d_acnode_mapped_to_3d():
    c, s = np.cos(0.4), np.sin(0.4)
    R = np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    curve = PlanarEFD3D(THESIS, R, [1.0, 2.0, 3.0])
    H3 = PlanarImplicit3D.of(curve)
    found = acnodes(H3, curve)
    assert len(found) == 1
    q = found[0].position
    np.testing.assert_allclose(q, R[:, :2] @ ACNODE + [1, 2, 3], atol=1e-7)
    assert abs(float(H3.value(q))) < 1e-7 and abs(float(H3.plane_distance(q))) < 1e-9
    np.testing.assert_allclose(found[0].distance_to_curve, ACNODE_DISTANCE, atol=1e-6)
    with pytest.raises(ScenarioError, match="PlanarEFD3D"):
        acnodes(H3, THESIS)


def test_implicitize_warns_on_request_and_bad_parameters():
    with pytest.warns(AcnodeWarning, match=r"acnode\) at \[-3.6319, -41.7895\], 55.52 m"):
        implicitize(THESIS, check_acnodes=True)
    with warnings.catch_warnings():
        warnings.simplefilter("error", AcnodeWarning)
        implicitize(THESIS)  # off by default
        implicitize(EFD([0, 0], [1], [0], [0], [1]), check_acnodes=True)
    H = implicitize(THESIS)
    with pytest.raises(ScenarioError, match="margin = -1"):
        critical_points(H, THESIS, margin=-1)
    with pytest.raises(ScenarioError, match="starts >= 2"):
        critical_points(H, THESIS, starts=1)
    with pytest.raises(ScenarioError, match="2-D EFD"):
        critical_points(H, PlanarEFD3D(THESIS, np.eye(3), [0, 0, 0]))


# ------------------------------------------------------------------------------------------ CLI
def test_cli_fit_writes_acnodes_and_warns(tmp_path):
    app = typer.Typer()
    app.add_typer(shape_app, name="shape")
    f = tmp_path / "contour.csv"
    np.savetxt(f, THESIS.points(2 * np.pi * np.arange(50) / 50), delimiter=",", header="x,y", comments="")
    out = tmp_path / "shape.json"
    r = CliRunner().invoke(app, ["shape", "fit", str(f), "-n", "2", "--method", "uniform", "-o", str(out)])
    assert r.exit_code == 0, r.output
    listed = json.loads(out.read_text())["implicit"]["acnodes"]
    assert len(listed) == 1 and set(listed[0]) == {"position", "distance_to_curve"}
    np.testing.assert_allclose(listed[0]["position"], ACNODE, atol=1e-6)
    np.testing.assert_allclose(listed[0]["distance_to_curve"], ACNODE_DISTANCE, atol=1e-5)
    text = " ".join(r.output.split())
    assert "warning:" in text and "acnode) at [-3.6319, -41.7895], 55.52 m from the curve" in text
    assert "1 acnode(s)" in text
    assert "acnode" in r.stderr and "warning" not in r.stdout  # warnings go to stderr
    png = tmp_path / "s.png"
    r = CliRunner().invoke(app, ["shape", "show", str(out), "-o", str(png)])
    assert r.exit_code == 0 and png.exists()
    assert "acnode) at [-3.6319, -41.7895]" in " ".join(r.output.split())


# ----------------------------------------------------------------- the parametric search and its bound (issue 22)
@settings(max_examples=25, deadline=None)
@given(
    st.lists(st.floats(-1.0, 1.0), min_size=8, max_size=8),
    st.floats(0.2, 1.0),
)
def test_every_real_point_of_complex_parameters_is_found_within_the_proven_bound(c, top):
    """Property: for a 2-harmonic curve with a non-flat second harmonic, every real point reached by complex
    parameters (found independently by fsolve from many starts) lies within the proven radius and is listed."""
    A, B, C, D = (np.array(c[2 * i : 2 * i + 2]) for i in range(4))
    A[0], D[0] = A[0] + 3.0, D[0] + 3.0
    # a second harmonic with semi-axes of at least top/4: the bound is proven
    A[1], B[1], C[1], D[1] = top, 0.25 * top * np.sign(B[1] or 1.0), 0.0, top
    e = EFD([0.0, 0.0], A, B, C, D)
    bound = acnode_search_bound(e)
    assert bound.proven
    found, _ = parametric_acnodes(e)
    b_max = float(np.arccosh(bound.c_max)) if bound.c_max > 1 else 0.1
    expected = real_points_of_complex_parameters(e, np.linspace(0.05, b_max, 10))
    size = float(np.ptp(e.points(np.linspace(0, 2 * np.pi, 512)), axis=0).max())
    for q in expected:
        assert np.linalg.norm(q - e.center) <= bound.radius * (1 + 1e-9) + 1e-9
        if np.linalg.norm(q - e.center) <= bound.listed:
            assert np.min(np.linalg.norm(found - q, axis=1), initial=np.inf) < 1e-6 * max(size, np.linalg.norm(q))


def test_ch3_ex2_has_three_acnodes_and_all_are_found():
    """ch3-ex2's in-plane quartic: 16.1 m, 258.3 m and 352.9 m from the curve (the last beyond the former box)."""
    from formationkit.scenarios.load import load_scenario
    from formationkit.synthesis.plan import design

    plan = design(load_scenario("ch3-ex2"))
    found = acnodes(plan.law.H, plan.design.curve)
    np.testing.assert_allclose([a.distance_to_curve for a in found], [16.14, 258.32, 352.89], atol=0.01)
    bound = acnode_search_bound(plan.design.curve)
    assert bound.proven and all(np.linalg.norm(a.position - plan.design.curve.p) <= bound.radius for a in found)


def test_a_flat_last_harmonic_has_no_proven_bound():
    e = EFD([0.0, 0.0], [3.0, 0.5], [0.0, 0.0], [0.0, 0.5], [3.0, 0.0])  # second harmonic: a segment
    bound = acnode_search_bound(e)
    assert not bound.proven and "no bound is proven" in bound.describe()
