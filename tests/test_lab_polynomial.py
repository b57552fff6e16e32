"""The piecewise 7th-degree polynomial of ``export --format crazyswarm2`` (:mod:`formationkit.lab.polynomial`),
checked against an independent evaluation: Horner's rule on each CSV column, as Crazyswarm's ``uav_trajectory``
evaluates it."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from formationkit.lab.crazyswarm import POLYNOMIAL_HEADER, polynomial_rows
from formationkit.lab.polynomial import DEGREE, fit_piecewise


def horner(coefficients, tau: float) -> float:
    """``sum c_k tau^k`` with the coefficients in increasing powers (Crazyswarm's layout)."""
    value = 0.0
    for c in reversed(list(coefficients)):
        value = value * tau + c
    return value


def evaluate_rows(rows: np.ndarray, t: float, derivative: int = 0) -> np.ndarray:
    """x, y, z, yaw at ``t`` from the 33-column rows, by Horner on each column block (an independent evaluator)."""
    start = 0.0
    for k, row in enumerate(rows):
        if t <= start + row[0] or k == len(rows) - 1:
            tau = min(max(t - start, 0.0), row[0])
            out = []
            for axis in range(4):
                c = np.asarray(row[1 + 8 * axis : 9 + 8 * axis], dtype=float)
                for _ in range(derivative):
                    c = c[1:] * np.arange(1, c.size)
                out.append(horner(c, tau))
            return np.array(out)
        start += row[0]
    raise AssertionError("unreachable")


def samples(T: int = 801, t_end: float = 8.0):
    t = np.linspace(0.0, t_end, T)
    p = np.column_stack([np.sin(t) + 0.2 * np.sin(3.1 * t), np.cos(0.7 * t), 1.0 + 0.1 * t**2 / t_end, 0.3 * t])
    return t, p


def test_header_is_crazyswarms_33_columns():
    assert len(POLYNOMIAL_HEADER) == 33
    assert POLYNOMIAL_HEADER[:3] == ["Duration", "x^0", "x^1"] and POLYNOMIAL_HEADER[-1] == "yaw^7"
    assert POLYNOMIAL_HEADER[9] == "y^0" and POLYNOMIAL_HEADER[17] == "z^0" and POLYNOMIAL_HEADER[25] == "yaw^0"


@pytest.mark.parametrize("tolerance", [1e-2, 1e-4])
def test_fit_meets_the_tolerance_by_horner(tolerance):
    t, p = samples()
    fit = fit_piecewise(t, p, tolerance=tolerance, max_pieces=31)
    assert fit.within_tolerance and fit.position_deviation <= tolerance
    rows = polynomial_rows(fit.polynomial)
    assert rows.shape[1] == 33 and rows.shape[0] <= 31
    assert rows[:, 0].sum() == pytest.approx(t[-1], rel=1e-12)
    horner_values = np.array([evaluate_rows(rows, tk) for tk in t])
    deviation = np.linalg.norm(horner_values[:, :3] - p[:, :3], axis=1).max()
    assert deviation <= tolerance
    assert deviation == pytest.approx(fit.position_deviation, rel=1e-6, abs=1e-12)
    # the evaluator of the module agrees with Horner's rule, derivatives included
    for d in range(3):
        ours = fit.polynomial.evaluate(t[::40], d)
        theirs = np.array([evaluate_rows(rows, tk, d) for tk in t[::40]])
        np.testing.assert_allclose(ours, theirs, rtol=1e-9, atol=1e-9)


def test_pieces_are_continuous_to_the_jerk_and_beyond():
    """At each knot, the left piece at its end and the right piece at 0 agree in derivatives 0..6 (C6)."""
    t, p = samples()
    fit = fit_piecewise(t, p, tolerance=1e-5, max_pieces=31)
    rows = polynomial_rows(fit.polynomial)
    assert rows.shape[0] > 3
    for left, right in itertools.pairwise(rows):
        for axis in range(4):
            cl = left[1 + 8 * axis : 9 + 8 * axis]
            cr = right[1 + 8 * axis : 9 + 8 * axis]
            for d in range(DEGREE):
                scale = max(1.0, np.abs(cl).max() * max(1.0, left[0]) ** DEGREE)
                assert horner(cl, left[0]) == pytest.approx(horner(cr, 0.0), abs=1e-7 * scale), (axis, d)
                cl = cl[1:] * np.arange(1, cl.size)
                cr = cr[1:] * np.arange(1, cr.size)


def test_a_degree_seven_polynomial_is_one_exact_piece():
    t = np.linspace(0.0, 3.0, 200)
    coeffs = np.array([0.5, -1.0, 0.3, 0.2, -0.05, 0.01, -0.002, 0.0001])
    x = np.polynomial.polynomial.polyval(t, coeffs)
    fit = fit_piecewise(t, np.column_stack([x, 2 * x, -x, 0 * x]), tolerance=1e-9, max_pieces=31)
    assert fit.polynomial.durations.size == 1
    np.testing.assert_allclose(fit.polynomial.coefficients[0, 0], coeffs, atol=1e-8)


def test_budget_too_small_is_reported_not_hidden():
    t, p = samples(T=2001, t_end=40.0)
    fit = fit_piecewise(t, p, tolerance=1e-6, max_pieces=3)
    assert not fit.within_tolerance and fit.polynomial.durations.size <= 3
    assert fit.position_deviation > 1e-6 and t[0] <= fit.worst_time <= t[-1]


def test_sparse_samples_run_out_before_the_budget():
    """With few saved times, pieces are split down to two samples each, then the fit says it ran out."""
    t = np.linspace(0.0, 2.0, 41)
    p = np.column_stack([np.abs(t - 1.05), 0 * t, 0 * t, 0 * t])  # a kink: no C6 spline follows it exactly
    fit = fit_piecewise(t, p, tolerance=1e-9, max_pieces=31)
    assert fit.exhausted and not fit.within_tolerance
    assert 4 < fit.polynomial.durations.size < 31
    assert fit.polynomial.durations.size + DEGREE <= t.size  # no more coefficients than samples
