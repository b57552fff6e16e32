"""Tests of 2-D/3-D/time-varying EFDs (2.1)-(2.3), (3.1)-(3.2) and their fitting."""

from __future__ import annotations

import numpy as np
import pyefd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from formationkit.errors import ScenarioError
from formationkit.shapes.efd import EFD, EFD3D, DynamicEFD, FitMethod, PlanarEFD3D, choose_n_harmonics

THESIS = EFD([10, 20], [7, 0.5], [3, 0], [1, 0.2], [7, 1])


def random_efd(rng, n, decay=2.0, spread=0.3):
    k = np.arange(1, n + 1)
    A, B, C, D = rng.normal(size=(4, n)) * spread / k**decay
    A[0] += 1.5
    D[0] += 1.0
    return EFD(rng.normal(size=2) * 5, A, B, C, D)


coef = st.floats(-5, 5, allow_nan=False)


@st.composite
def efds(draw, n_max=5):
    n = draw(st.integers(1, n_max))
    vals = draw(st.lists(coef, min_size=4 * n + 2, max_size=4 * n + 2))
    v = np.array(vals)
    return EFD(v[:2], v[2 : 2 + n], v[2 + n : 2 + 2 * n], v[2 + 2 * n : 2 + 3 * n], v[2 + 3 * n :])


@settings(max_examples=25, deadline=None)
@given(efds())
def test_points_match_explicit_sum(e):
    delta = np.linspace(0, 2 * np.pi, 17)
    x = e.center[0] + sum(
        e.A[k] * np.cos((k + 1) * delta) + e.B[k] * np.sin((k + 1) * delta) for k in range(e.n_harmonics)
    )
    y = e.center[1] + sum(
        e.C[k] * np.cos((k + 1) * delta) + e.D[k] * np.sin((k + 1) * delta) for k in range(e.n_harmonics)
    )
    np.testing.assert_allclose(e.points(delta), np.stack([x, y], 1), atol=1e-12)
    assert e.points(np.zeros((3, 4))).shape == (3, 4, 2)


@settings(max_examples=25, deadline=None)
@given(efds(), st.integers(1, 3))
def test_derivatives_against_finite_differences(e, order):
    d = np.linspace(0.1, 6.0, 9)
    h = 1e-4
    num = (e.derivative(d + h, order - 1) - e.derivative(d - h, order - 1)) / (2 * h)
    scale = 1 + np.abs(num).max()
    np.testing.assert_allclose(e.derivative(d, order), num, atol=1e-5 * scale * e.n_harmonics**order)


@settings(max_examples=25, deadline=None)
@given(efds(), st.integers(0, 20))
def test_uniform_round_trip_recovers_coefficients(e, extra):
    M = 2 * e.n_harmonics + 1 + extra
    P = e.points(2 * np.pi * np.arange(M) / M)
    f = EFD.fit(P, e.n_harmonics, FitMethod.UNIFORM, counter_clockwise=False)
    for name in ("center", "A", "B", "C", "D"):
        np.testing.assert_allclose(getattr(f, name), getattr(e, name), atol=1e-10)
    assert f.reconstruction_error < 1e-10


def test_printed_equation_2_2_lacks_factor_two():
    M = 50
    P = THESIS.points(2 * np.pi * np.arange(M) / M)
    delta = 2 * np.pi * np.arange(1, M + 1) / M  # (2.2): i = 1..M, point i at delta_i
    Pshift = np.roll(P, -1, axis=0)  # the point at delta_i for i = 1..M
    k = np.arange(1, 3)[:, None]
    A_printed = (np.cos(k * delta) @ Pshift[:, 0]) / M
    D_printed = (np.sin(k * delta) @ Pshift[:, 1]) / M
    np.testing.assert_allclose(A_printed, THESIS.A / 2, atol=1e-12)  # half of the true values
    np.testing.assert_allclose(D_printed, THESIS.D / 2, atol=1e-12)
    f = EFD.fit(P, 2, "uniform")
    np.testing.assert_allclose(f.A, THESIS.A, atol=1e-12)
    np.testing.assert_allclose(f.D, THESIS.D, atol=1e-12)
    # reconstructing with the printed estimate shrinks the curve by half about its centre
    half = EFD(P.mean(0), THESIS.A / 2, THESIS.B / 2, THESIS.C / 2, THESIS.D / 2)
    assert half.reconstruction_errors(P, "uniform").max() > 3.0


def test_arclength_agrees_with_pyefd_reconstruction():
    rng = np.random.default_rng(3)
    # an unevenly spaced polygon
    delta = np.sort(rng.uniform(0, 2 * np.pi, 80))
    P = THESIS.points(delta)
    for n in (1, 3, 8):
        ours = EFD.fit(P, n, "arclength", counter_clockwise=False)
        coeffs = pyefd.elliptic_fourier_descriptors(P, order=n)
        locus = pyefd.calculate_dc_coefficients(P)
        theirs = pyefd.reconstruct_contour(coeffs, locus=locus, num_points=300)
        np.testing.assert_allclose(ours.points(np.linspace(0, 2 * np.pi, 300)), theirs, atol=1e-9)


def test_orientation_and_start_normalization():
    P = THESIS.points(2 * np.pi * np.arange(60) / 60)
    cw = P[::-1]
    f = EFD.fit(cw, 2, "uniform")
    assert f.is_counter_clockwise and f.signed_area > 0
    g = EFD.fit(cw, 2, "uniform", counter_clockwise=False)
    assert g.signed_area == pytest.approx(-f.signed_area)
    # start-point normalization makes the fit independent of where the contour starts
    a = EFD.fit(P, 2, "uniform", normalize_start=True)
    b = EFD.fit(np.roll(P, 17, axis=0), 2, "uniform", normalize_start=True)
    for name in "ABCD":
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), atol=1e-10)
    # shifted is a reparametrization
    d = np.linspace(0, 6, 11)
    np.testing.assert_allclose(THESIS.shifted(0.3).points(d), THESIS.points(d + 0.3), atol=1e-12)
    circle = EFD([0, 0], [2], [0], [0], [2])
    assert circle.signed_area == pytest.approx(np.pi * 4)


def test_choose_n_harmonics_and_errors():
    rng = np.random.default_rng(5)
    e = random_efd(rng, 4, decay=1.0)
    P = e.points(2 * np.pi * np.arange(100) / 100)
    f = choose_n_harmonics(P, 1e-8, "uniform")
    assert f.n_harmonics == 4 and f.reconstruction_error < 1e-8
    g = choose_n_harmonics(P, 0.5, "uniform")
    assert g.n_harmonics < 4 and g.reconstruction_error <= 0.5
    with pytest.raises(ScenarioError, match="no number of harmonics"):
        choose_n_harmonics(P[:9], 1e-12, "arclength")
    with pytest.raises(ScenarioError, match="at least 2\\*n_h \\+ 1 = 9"):
        EFD.fit(P[:8], 4)
    bad = P.copy()
    bad[3, 1] = np.nan
    with pytest.raises(ScenarioError, match="row 3"):
        EFD.fit(bad, 2)
    with pytest.raises(ScenarioError, match="method"):
        EFD.fit(P, 2, "fourier")
    with pytest.raises(ScenarioError, match="B has 1 entries"):
        EFD([0, 0], [1, 2], [1], [0, 0], [0, 0])


def test_to_from_dict_round_trip():
    f = EFD.fit(THESIS.points(np.linspace(0, 2 * np.pi, 40, endpoint=False)), 2, "uniform")
    d = f.to_dict()
    assert set(d) == {"center", "A", "B", "C", "D", "method", "n_harmonics", "reconstruction_error"}
    g = EFD.from_dict(d)
    np.testing.assert_array_equal(g.A, f.A)
    assert g.method is FitMethod.UNIFORM


def _rotation(rng):
    Q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    return Q * np.sign(np.linalg.det(Q))


def test_planar_3d_transform_identification_and_fit():
    rng = np.random.default_rng(7)
    R, p = _rotation(rng), rng.normal(size=3) * 10
    pc = PlanarEFD3D(THESIS, R, p)
    d = np.linspace(0, 2 * np.pi, 33)
    homo = np.concatenate([THESIS.points(d), np.zeros((33, 1)), np.ones((33, 1))], axis=1)
    np.testing.assert_allclose(pc.points(d), (pc.T @ homo.T).T[:, :3], atol=1e-12)  # (3.2)
    e3 = pc.to_efd3d()
    np.testing.assert_allclose(e3.points(d), pc.points(d), atol=1e-12)  # (3.1) by identification
    # fitting from 3-D points via the best-fit plane
    M = 40
    P3 = pc.points(2 * np.pi * np.arange(M) / M)
    fitted = PlanarEFD3D.fit(P3, 2, "uniform")
    np.testing.assert_allclose(abs(fitted.normal @ pc.normal), 1.0, atol=1e-12)
    np.testing.assert_allclose(fitted.points(2 * np.pi * np.arange(M) / M), P3, atol=1e-10)
    assert fitted.efd.signed_area > 0
    # general 3-D fit, uniform, recovers the 3-D coefficients
    g = EFD3D.fit(P3, 2, "uniform")
    for name in "ABCDEF":
        np.testing.assert_allclose(getattr(g, name), getattr(e3, name), atol=1e-10)
    back = e3.planar()
    np.testing.assert_allclose(back.points(d), pc.points(d), atol=1e-10)
    noisy = P3 + np.outer(rng.normal(size=M), pc.normal)
    with pytest.raises(ScenarioError, match="not planar"):
        PlanarEFD3D.fit(noisy, 2)


def test_dynamic_efd_thesis_task2_and_exact_time_derivative():
    dyn = DynamicEFD.from_strings(["10 + 5*t", "20"], base=THESIS, B="B1 - 3*sin(0.05*pi*t)", C="C1 - sin(0.05*pi*t)")
    t = 3.0
    e = dyn.at(t)
    np.testing.assert_allclose(e.B, THESIS.B - 3 * np.sin(0.05 * np.pi * t))
    np.testing.assert_allclose(e.A, THESIS.A)
    np.testing.assert_allclose(e.center, [25, 20])
    d = np.linspace(0, 2 * np.pi, 13)
    h = 1e-5
    num = (dyn.points(d, t + h) - dyn.points(d, t - h)) / (2 * h)
    np.testing.assert_allclose(dyn.velocity(d, t), num, atol=1e-8)
    num_off = (dyn.offsets(d, t + h) - dyn.offsets(d, t - h)) / (2 * h)
    np.testing.assert_allclose(dyn.offsets_dt(d, t), num_off, atol=1e-8)
    np.testing.assert_allclose(dyn.points(d, t, order_delta=1), e.derivative(d), atol=1e-12)
    with pytest.raises(ScenarioError, match="unknown symbol"):
        DynamicEFD.from_strings(["0", "0"], base=THESIS, B="q*t")
    with pytest.raises(ScenarioError, match="lacks coefficient"):
        DynamicEFD.from_strings(["0", "0"], A=["1"], B=["0"], C=["0"])
    dyn3 = DynamicEFD.from_strings(["0", "0", "t"], A=["1"], B=["0"], C=["0"], D=["cos(t)"], E=["0"], F=["t**2"])
    np.testing.assert_allclose(dyn3.velocity(np.array([np.pi / 2]), 2.0), [[0, -np.sin(2.0), 1 + 4.0]], atol=1e-12)


# ------------------------------------------------------------------ the geometric fit (issue 22)
THESIS_ACNODE = np.array([-3.6319, -41.7895])


def _spacings(e, m=200, seed=3):
    """``m`` points of ``e``: equal steps of delta, equal steps of arc length, random parameters."""
    dense = np.linspace(0, 2 * np.pi, 40_001)
    Q = e.points(dense)
    s = np.concatenate(([0.0], np.cumsum(np.linalg.norm(np.diff(Q, axis=0), axis=1))))
    rng = np.random.default_rng(seed)
    return {
        "delta": e.points(2 * np.pi * np.arange(m) / m),
        "arc length": e.points(np.interp(np.linspace(0, s[-1], m, endpoint=False), s, dense)),
        "random": e.points(np.sort(rng.uniform(0, 2 * np.pi, m))),
    }


def _same_curve(a, b, tol):
    """Every point of ``a`` within ``tol`` of the curve ``b`` and back (the curves, not their parametrizations)."""
    grid = 2 * np.pi * np.arange(2000) / 2000
    return (
        max(
            b.reconstruction_errors(a.points(grid), "geometric").max(),
            a.reconstruction_errors(b.points(grid), "geometric").max(),
        )
        <= tol
    )


@pytest.mark.parametrize("spacing", ["delta", "arc length", "random"])
def test_geometric_fit_reproduces_the_thesis_curve_and_its_acnode_however_spaced(spacing):
    """(2.1) fitted to 200 points of the thesis's chapter-2 curve: the geometric fit is that curve to 1e-9 m
    and its implicit polynomial has the thesis shape's acnode to 1e-3 m, whatever the points' spacing."""
    from formationkit.shapes.implicit import acnodes, implicitize

    P = _spacings(THESIS)[spacing]
    fit = EFD.fit(P, 2, "geometric")
    assert fit.reconstruction_error < 1e-9
    assert _same_curve(fit, THESIS, 1e-8)
    (a,) = acnodes(implicitize(fit), fit)
    np.testing.assert_allclose(a.position, THESIS_ACNODE, atol=1e-3)


def test_uniform_and_arclength_fit_other_parametrizations_and_say_so():
    """uniform (2.2) is exact only on points at equal steps of delta; arclength (Kuhl-Giardina) fits the
    arc-length parametrization, another curve with 2 harmonics: its reconstruction error says it (0.74 m)."""
    from formationkit.shapes.implicit import acnodes, implicitize

    pts = _spacings(THESIS)
    uniform = EFD.fit(pts["delta"], 2, "uniform")
    assert uniform.reconstruction_error < 1e-12
    (a,) = acnodes(implicitize(uniform), uniform)
    np.testing.assert_allclose(a.position, THESIS_ACNODE, atol=1e-3)
    for spacing in ("arc length", "random"):
        assert EFD.fit(pts[spacing], 2, "uniform").reconstruction_error > 0.5
    for P in pts.values():
        assert EFD.fit(P, 2, "arclength").reconstruction_error > 0.5


@settings(max_examples=15, deadline=None)
@given(st.integers(1, 3), st.integers(0, 2**31 - 1))
def test_geometric_fit_of_points_on_a_curve_is_that_curve(n, seed):
    """Property: random parameters on a random (simple, smooth) EFD curve, fitted with its own number of
    harmonics: the geometric fit reproduces the points to 1e-6 of the curve's size."""
    rng = np.random.default_rng(seed)
    e = random_efd(rng, n)
    P = e.points(np.sort(rng.uniform(0, 2 * np.pi, 40 * e.n_harmonics + 20)))
    size = float(np.ptp(P, axis=0).max())
    assert EFD.fit(P, e.n_harmonics, "geometric").reconstruction_error <= 1e-6 * size
