"""Chapter 2's presentation (issue 22, item 4): what the metrics and figures say, and when they are taken."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from formationkit import evaluate, simulate
from formationkit.analysis.uav_ugv import ON_CURVE, distance_to_polygon, time_to_stay_within
from formationkit.scenarios.load import load_scenario
from formationkit.synthesis.plan import design
from formationkit.viz.uav_ugv import _leader_only, plot_uav_ugv


@pytest.fixture(scope="module")
def case2():
    trajectory = simulate(design(load_scenario("ch2-uav-ugv")))
    return trajectory, evaluate(trajectory)


def test_the_error_before_the_switch_is_almost_nil_and_the_curve_still_far(case2):
    """L808: the errors are "almost nil at t = 4.9 s" (the robots track their deployment references), while
    lambda_1 = 0.5 for 4.9 s leaves the robots about a metre off the curve: the jump of the reference at the
    switch, not the tracking, sets the first e_x peak of task 2."""
    _, metrics = case2
    for r in metrics.followers:
        d, tvf = r.deployment, r.tvf
        assert d["error_before_switch"] < ON_CURVE, r.id
        assert d["curve_distance_at_switch"] > 0.5, r.id
        assert abs(tvf["ex_overshoot"]) == pytest.approx(d["curve_distance_at_switch"], rel=0.1), r.id
        assert d["time_to_curve"] > metrics.summary["switch_time"], r.id
    assert metrics.summary["deployment_error_before_switch_max"] == max(
        r.deployment["error_before_switch"] for r in metrics.followers
    )


def test_the_uav_attitude_figure_draws_the_leader(case2, tmp_path):
    """Fig. 2.13's analogue: the robots have no attitude, so the figure draws the quadrotor leader."""
    trajectory, _ = case2
    ds = trajectory.dataset
    assert _leader_only(ds) == {
        "altitude_errors": "altitude_error",
        "attitude_errors": "attitude_error",
        "thrust_torques": "thrust_torques",
    }
    assert np.isfinite(ds["attitude_error"].values[:, 0]).all()
    written = {p.stem for p in plot_uav_ugv(ds, tmp_path)}
    assert {"attitude_errors", "altitude_errors", "thrust_torques"} <= written


def test_distance_to_a_square():
    square = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])[None]
    points = np.array([[[0.5, 0.5], [2.0, 0.5], [-1.0, -1.0], [0.5, 0.0]]])
    np.testing.assert_allclose(distance_to_polygon(points, square)[0], [0.5, 1.0, np.sqrt(2.0), 0.0])


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(0.0, 1.0), min_size=1, max_size=30), st.floats(0.01, 0.99))
def test_time_to_stay_within_is_the_start_of_the_last_stretch_within(values, tol):
    d = np.array(values)
    t = np.arange(d.size) * 0.1
    found = time_to_stay_within(t, d, tol)
    if d[-1] > tol:
        assert found is None
    else:
        k = round(found / 0.1)
        assert np.all(d[k:] <= tol)
        assert k == 0 or d[k - 1] > tol
