"""The chapter-2 variants that switch to tracking once the robots are on the curve (issue 22, item 5).

In the thesis's scenario (switch at 4.9 s, lambda_1 = 0.5) the robots are still about a metre off the curve when
the reference jumps; ``ch2-case1-settled`` and ``ch2-case2-settled`` switch at 12 s, when all three are within
5 cm, so that Table 2.2's peaks come from the tracking.
"""

from __future__ import annotations

import pytest

from formationkit import evaluate, simulate
from formationkit.analysis.uav_ugv import ON_CURVE
from formationkit.scenarios.load import load_scenario
from formationkit.synthesis.plan import design


@pytest.fixture(scope="module")
def settled():
    out = {}
    for name in ("ch2-case2-settled", "ch2-case1-settled"):
        out[name] = evaluate(simulate(design(load_scenario(name))))
    return out


def test_the_robots_are_on_the_curve_when_task_2_starts(settled):
    for name, metrics in settled.items():
        assert metrics.summary["switch_time"] == 12.0, name
        for r in metrics.followers:
            assert r.deployment["curve_distance_at_switch"] < ON_CURVE, (name, r.id)
            assert r.deployment["error_before_switch"] < ON_CURVE, (name, r.id)


def test_case_2_tracks_within_the_thesis_bound_and_beats_case_1(settled):
    """Without the jump the robust loop's e_x peaks stay below the thesis's case-2 peaks of Table 2.2
    (0.32, 0.55, 1.23 m) and below case 1's, robot by robot."""
    c2, c1 = settled["ch2-case2-settled"].followers, settled["ch2-case1-settled"].followers
    for r2, r1, thesis in zip(c2, c1, (0.32, 0.55, 1.23)):
        assert abs(r2.tvf["ex_overshoot"]) < thesis, r2.id
        assert abs(r2.tvf["ex_overshoot"]) < abs(r1.tvf["ex_overshoot"]), r2.id
        assert r2.tvf["mean_abs_ex"] < r1.tvf["mean_abs_ex"], r2.id
        assert r2.deployment["time_to_curve"] is not None, r2.id
