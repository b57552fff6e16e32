"""Tests of exact implicitization (2.5), (3.3): H = 0 on the curve, signs, closed forms, section 2.7."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from formationkit.errors import ScenarioError
from formationkit.io.contour import self_intersections
from formationkit.shapes.efd import EFD, PlanarEFD3D
from formationkit.shapes.implicit import (
    ExtraneousBranchWarning,
    ImplicitPolynomial,
    PlanarImplicit3D,
    curve_residual,
    extraneous_branches,
    implicitize,
)

THESIS = EFD([10, 20], [7, 0.5], [3, 0], [1, 0.2], [7, 1])
#: The IPF printed in section 2.7 for THESIS, as (i, j, a_ij) of x^i y^j.
PRINTED_IPF = [
    (4, 0, 1e-3),
    (3, 1, -1 / 2600),
    (3, 0, -9e-3),
    (2, 2, 5e-4),
    (2, 1, -0.026),
    (2, 0, 0.39),
    (1, 3, -1e-4),
    (1, 2, 4e-3),
    (1, 1, -0.1),
    (1, 0, -0.57),
    (0, 3, 2.5e-3),
    (0, 2, -0.04),
    (0, 1, -1.8),
    (0, 0, 27.3),
]


def random_efd(rng, n, decay=2.0, spread=0.3):
    k = np.arange(1, n + 1)
    A, B, C, D = rng.normal(size=(4, n)) * spread / k**decay
    A[0] += 1.5
    D[0] += 1.0
    return EFD(rng.normal(size=2) * 5, A, B, C, D)


def normals(efd, delta):
    dP = efd.derivative(delta)
    n = np.stack([dP[:, 1], -dP[:, 0]], axis=1) / np.linalg.norm(dP, axis=1)[:, None]
    return n * np.sign(efd.signed_area)


def winding(curve, q):
    """Winding number of the closed polygon ``curve`` around points q (K, 2)."""
    d = curve[None, :, :] - q[:, None, :]
    ang = np.arctan2(d[..., 1], d[..., 0])
    dang = np.diff(np.concatenate([ang, ang[:, :1]], axis=1), axis=1)
    dang = (dang + np.pi) % (2 * np.pi) - np.pi
    return np.round(dang.sum(axis=1) / (2 * np.pi)).astype(int)


def mean_grad(H, efd, m=4000):
    d = 2 * np.pi * np.arange(m) / m
    P, sp = efd.points(d), np.linalg.norm(efd.derivative(d), axis=1)
    return float((np.linalg.norm(H.gradient(*P.T), axis=1) * sp).sum() / sp.sum())


def test_circle_closed_form():
    x0, y0, R = 3.0, -2.0, 2.5
    H = implicitize(EFD([x0, y0], [R], [0], [0], [R]))
    W = H.monomial_coefficients()
    expected = np.zeros((3, 3))
    expected[2, 0] = expected[0, 2] = 1
    expected[1, 0], expected[0, 1], expected[0, 0] = -2 * x0, -2 * y0, x0**2 + y0**2 - R**2
    factor = W[2, 0]
    assert factor == pytest.approx(1 / (2 * R), rel=1e-12)  # positive, mean ||grad H|| = 2 R factor = 1
    np.testing.assert_allclose(W / factor, expected, atol=1e-11)
    assert H.value(x0, y0) == pytest.approx(-R / 2)


@pytest.mark.parametrize("seed", range(5))
def test_ellipse_is_the_conic(seed):
    rng = np.random.default_rng(seed)
    e = EFD(rng.normal(size=2) * 3, [rng.uniform(1, 3)], [rng.normal()], [rng.normal()], [rng.uniform(1, 3)])
    H = implicitize(e)
    Mi = np.linalg.inv(np.array([[e.A[0], e.B[0]], [e.C[0], e.D[0]]]))
    Q = Mi.T @ Mi  # (q - c)^T Q (q - c) - 1 = 0
    c = e.center
    conic = np.zeros((3, 3))
    conic[2, 0], conic[0, 2], conic[1, 1] = Q[0, 0], Q[1, 1], 2 * Q[0, 1]
    conic[1, 0] = -2 * (Q[0, 0] * c[0] + Q[0, 1] * c[1])
    conic[0, 1] = -2 * (Q[1, 1] * c[1] + Q[0, 1] * c[0])
    conic[0, 0] = c @ Q @ c - 1
    W = H.monomial_coefficients()
    ratio = W[2, 0] / conic[2, 0]
    assert ratio > 0
    np.testing.assert_allclose(W, ratio * conic, atol=1e-10 * np.abs(W).max())


@pytest.mark.parametrize("n", range(1, 7))
def test_H_vanishes_on_curve_random_shapes(n):
    """max |H| on 10^4 curve points < 1e-9 after normalization, for n_h = 1..6.

    Achieved with this method (seeded shapes): ~1e-14 for n_h <= 3, ~1e-12..1e-10 for
    n_h = 4..6, where the null space becomes numerically wide (see the module docstring).
    """
    rng = np.random.default_rng(100 + n)
    for _ in range(3):
        e = random_efd(rng, n)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ExtraneousBranchWarning)
            H = implicitize(e)
        assert H.degree == 2 * n
        assert curve_residual(H, e, 10_000) < 1e-9
        assert mean_grad(H, e) == pytest.approx(1.0, rel=1e-9)
        # right sign just inside / outside, along the normals (1 % of the size)
        d = np.linspace(0, 2 * np.pi, 200, endpoint=False)
        P, nn = e.points(d), normals(e, d)
        eps = 0.01 * np.ptp(P, axis=0).max()
        assert np.all(H.value(*(P - eps * nn).T) < 0)
        assert np.all(H.value(*(P + eps * nn).T) > 0)


def test_signs_at_interior_points_by_winding_number():
    rng = np.random.default_rng(9)
    for n in (1, 2, 3):
        e = random_efd(rng, n)
        curve = e.points(np.linspace(0, 2 * np.pi, 2000, endpoint=False))
        assert not self_intersections(curve)
        H = implicitize(e)
        lo, hi = curve.min(0), curve.max(0)
        q = rng.uniform(lo, hi, size=(400, 2))
        w = winding(curve, q)
        from scipy.spatial import cKDTree

        far = cKDTree(curve).query(q)[0] > 0.05 * np.ptp(curve, axis=0).max()
        inside = (w != 0) & far
        assert inside.sum() > 20
        assert np.all(H.value(*q[inside].T) < 0)
    # thesis shape: the centre is inside, far points are outside
    H = implicitize(THESIS)
    assert H.value(10, 20) < 0 and H.value(30, 20) > 0 and H.value(10, -5) > 0


@settings(max_examples=25, deadline=None)
@given(st.integers(1, 3), st.integers(0, 2**32 - 1))
def test_property_random_coefficients_vanish(n, seed):
    rng = np.random.default_rng(seed)
    e = random_efd(rng, n, decay=1.0, spread=0.5)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ExtraneousBranchWarning)
        H = implicitize(e, check_branches=False)
    assert curve_residual(H, e, 2000) < 1e-9


def test_thesis_section_2_7_printed_ipf_does_not_vanish():
    """Section 2.7 prints an IPF for THESIS.  Ours vanishes on the curve; the printed one does not.

    Recorded: normalized by its mean ||grad H|| on the curve, the printed polynomial runs from
    about -10.6 to -0.61 along the curve (never zero: its zero set misses the curve).  It is
    our polynomial (scaled to the printed x^4 coefficient 1e-3) rounded, with the y^4 term
    (5.78e-5) dropped and y^2 = -0.04 instead of -0.0351.
    """
    H = implicitize(THESIS)
    assert curve_residual(H, THESIS) < 1e-12
    printed = ImplicitPolynomial.from_terms(
        [{"i": i, "j": j, "coefficient": c} for i, j, c in PRINTED_IPF], center=(10, 20), scale=8.0
    )
    d = 2 * np.pi * np.arange(10_000) / 10_000
    P = THESIS.points(d)
    v = printed.value(*P.T) / mean_grad(printed, THESIS)
    assert v.max() < -0.5 and v.min() == pytest.approx(-10.58, abs=0.05)
    W = H.monomial_coefficients()
    ours = W * (1e-3 / W[4, 0])
    for i, j, c in PRINTED_IPF:
        if (i, j) not in ((0, 2), (0, 1), (0, 0), (1, 3), (1, 0), (0, 3)):
            assert ours[i, j] == pytest.approx(c, rel=0.15), (i, j)
    assert ours[3, 1] == pytest.approx(-1 / 2600, rel=1e-3)
    assert ours[0, 4] == pytest.approx(5.78e-5, rel=1e-2)  # missing from the print


def test_gradient_and_terms_round_trip():
    rng = np.random.default_rng(4)
    e = random_efd(rng, 3)
    H = implicitize(e)
    x, y = rng.uniform(-2, 2, size=(2, 50)) + e.center[:, None]
    v, g = H.value_and_gradient(x, y)
    np.testing.assert_allclose(v, H.value(x, y), atol=1e-13)
    h = 1e-6
    num = np.stack(
        [(H.value(x + h, y) - H.value(x - h, y)) / (2 * h), (H.value(x, y + h) - H.value(x, y - h)) / (2 * h)], axis=1
    )
    np.testing.assert_allclose(g, num, atol=1e-6)
    # world monomials evaluate to the same H
    W = H.monomial_coefficients()
    naive = sum(W[i, j] * x**i * y**j for i in range(7) for j in range(7 - i))
    np.testing.assert_allclose(naive, v, atol=1e-9)
    H2 = ImplicitPolynomial.from_terms(H.to_dict()["terms"], H.degree, center=e.center, scale=2.0)
    np.testing.assert_allclose(H2.value(x, y), v, atol=1e-10)
    assert H.value(np.zeros((2, 3)), 0.0).shape == (2, 3) and H.gradient(x[:4], y[:4]).shape == (4, 2)


def test_degenerate_curves():
    twice = EFD([1, 1], [0, 2], [0, 0], [0, 0], [0, 2])  # a circle traversed twice
    H = implicitize(twice)
    assert curve_residual(H, twice) < 1e-12
    assert H.value(1, 1) < 0 and H.value(4, 1) > 0
    trailing = EFD([0, 0], [1, 0, 0], [0, 0, 0], [0, 0, 0], [1, 0, 0])
    assert implicitize(trailing).degree == 2
    with pytest.raises(ScenarioError, match="point"):
        implicitize(EFD([0, 0], [0], [0], [0], [0]))


def test_extraneous_branches_are_detected_and_warned():
    circle = EFD([0, 0], [1], [0], [0], [1])
    # H = (x^2 + y^2 - 1)(x - 1.4): a line of zeros away from the curve
    terms = [(3, 0, 1), (1, 2, 1), (1, 0, -1), (2, 0, -1.4), (0, 2, -1.4), (0, 0, 1.4)]
    H = ImplicitPolynomial.from_terms([{"i": i, "j": j, "coefficient": c} for i, j, c in terms])
    extra = extraneous_branches(H, circle)
    assert extra.shape[0] > 0 and np.allclose(extra[:, 0], 1.4, atol=0.05)
    assert extraneous_branches(implicitize(circle), circle).shape[0] == 0
    with warnings.catch_warnings():
        warnings.simplefilter("error", ExtraneousBranchWarning)
        implicitize(THESIS)  # the thesis shape has none
    rng = np.random.default_rng(0)
    k = np.arange(1, 6)
    A, B, C, D = rng.normal(size=(4, 5)) * 0.3 / k**2
    A[0] += 1.5
    D[0] += 1.0
    with pytest.warns(ExtraneousBranchWarning, match="extraneous"):
        implicitize(EFD([0, 0], A, B, C, D))


def test_planar_3d_implicit_function():
    rng = np.random.default_rng(2)
    Q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    R = Q * np.sign(np.linalg.det(Q))
    pc = PlanarEFD3D(THESIS, R, [1.0, 2.0, 3.0])
    H3 = PlanarImplicit3D.of(pc)
    d = np.linspace(0, 2 * np.pi, 500)
    C = pc.points(d)
    assert np.abs(H3.value(C)).max() < 1e-12
    np.testing.assert_allclose(H3.normal, R[:, 2])
    q = C[:5] + 0.7 * H3.normal
    np.testing.assert_allclose(H3.plane_distance(q), 0.7, atol=1e-12)
    np.testing.assert_allclose(H3.value(q), 0.0, atol=1e-12)  # H is a cylinder over the curve
    F, gF = H3.potential(q, lambda2=2.0)
    np.testing.assert_allclose(F, 0.5 * 2.0 * 0.49, atol=1e-12)
    np.testing.assert_allclose(gF @ H3.normal, 2.0 * 0.7, atol=1e-10)
    x = rng.normal(size=(6, 3)) + np.array([1, 2, 3])
    h = 1e-6
    _, g = H3.value_and_gradient(x)
    num = np.stack([(H3.value(x + h * e) - H3.value(x - h * e)) / (2 * h) for e in np.eye(3)], axis=1)
    np.testing.assert_allclose(g, num, atol=1e-6)
    W = H3.monomial_coefficients()
    naive = sum(
        W[i, j, k] * x[:, 0] ** i * x[:, 1] ** j * x[:, 2] ** k
        for i in range(5)
        for j in range(5 - i)
        for k in range(5 - i - j)
    )
    np.testing.assert_allclose(naive, H3.value(x), atol=1e-8)
    assert all(set(t) == {"i", "j", "k", "coefficient"} for t in H3.to_dict()["terms"])


def _reference_value_and_gradient(H, x, y):
    """The NumPy form of ``ImplicitPolynomial.value_and_gradient`` the compiled one replaced: the recurrences of
    ``_cheb_basis`` over all points, ``W = cT @ T(u)`` and ``sum_j W_j T_j(v)`` summed term by term from the first."""
    from formationkit.shapes.implicit import _cheb_basis

    u = (np.asarray(x, float) - H.center[0]) / H.scale
    v = (np.asarray(y, float) - H.center[1]) / H.scale
    cT = H.chebyshev.T
    Tu, dTu = _cheb_basis(u, H.degree, True)
    Tv, dTv = _cheb_basis(v, H.degree, True)

    def combine(T):
        out = cT[:, :1] * T[0]
        for i in range(1, T.shape[0]):
            out = out + cT[:, i : i + 1] * T[i]
        return out

    def dot_rows(W, T):
        out = W[0] * T[0]
        for j in range(1, W.shape[0]):
            out = out + W[j] * T[j]
        return out

    W, Wu = combine(Tu), combine(dTu)
    G = np.stack([dot_rows(Wu, Tv), dot_rows(W, dTv)], axis=-1) / H.scale
    return dot_rows(W, Tv), G


@settings(max_examples=60, deadline=None)
@given(
    degree=st.integers(0, 10),
    seed=st.integers(0, 2**32 - 1),
    spread=st.floats(1e-3, 1e3),
)
def test_the_compiled_evaluation_is_the_numpy_form_bit_for_bit(degree, seed, spread):
    """``value_and_gradient`` (numba, point by point) gives the very doubles of the NumPy form, at any degree,
    scale and point, one point or many: its operations are the same, in the same order."""
    rng = np.random.default_rng(seed)
    c = rng.normal(size=(degree + 1, degree + 1))
    i, j = np.indices(c.shape)
    c[i + j > degree] = 0.0
    H = ImplicitPolynomial(c, rng.normal(size=2) * spread, float(rng.uniform(0.1, 10.0) * spread))
    x, y = rng.normal(size=(2, 37)) * spread
    value, grad = H.value_and_gradient(x, y)
    ref_value, ref_grad = _reference_value_and_gradient(H, x, y)
    np.testing.assert_array_equal(value, ref_value)
    np.testing.assert_array_equal(grad, ref_grad)
    one_value, one_grad = H.value_and_gradient(x[5], y[5])
    assert one_value == value[5] and np.array_equal(one_grad, grad[5])
