"""Remark 2.7: chapter 2 with a ground robot leading (``ch2-ugv-leader``): the leader follows its path as a
unicycle, broadcasts its own pose and rates, and the robots track the curve it carries."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import builtin_dict
from formationkit.errors import ScenarioError
from formationkit.plants.ugv_leader import UgvLeader
from formationkit.scenarios.load import load_scenario, parse_scenario
from formationkit.sim.simulate import simulate
from formationkit.synthesis.plan import design


@pytest.fixture(scope="module")
def run():
    plan = design(load_scenario("ch2-ugv-leader"))
    return plan, simulate(plan).dataset


def _path_pose(plan, t: float) -> np.ndarray:
    leader = plan.team[0].plant
    p = leader.path.evaluate(t - leader.path_start)[0]
    return np.array([p[0], p[1], p[3]])


def test_the_leader_is_a_unicycle_on_its_path(run):
    plan, ds = run
    leader = plan.team[0].plant
    assert isinstance(leader, UgvLeader) and plan.team[0].kind == "unicycle"
    t = ds["time"].values
    pose = ds["pose"].values[:, 0, :]
    late = np.flatnonzero(t >= 10.0)  # the path starts at 5 m/s at 4.9 s; the leader starts from rest
    off = [np.hypot(*(pose[k, :2] - _path_pose(plan, t[k])[:2])) for k in late]
    heading = [abs(pose[k, 2] - _path_pose(plan, t[k])[2]) for k in late]
    worst = late[int(np.argmax(off))]
    # within 0.45 m (0.42 measured, where the path's speed jumps from 3.9 to 5 m/s at 20.9 s) and 0.05 rad
    assert max(off) < 0.45 and 20.9 <= t[worst] <= 22.0 and max(heading) < 0.05, (t[worst], max(heading))
    held = np.hypot(pose[t < 4.9, 0] - 10.0, pose[t < 4.9, 1] - 20.0)
    assert held.max() < 0.01, "it holds its start during the deployment (its sign term chatters about v = 0)"


def test_the_robots_track_the_curve_the_ugv_carries(run):
    _, ds = run
    assert ds.attrs.get("status", "finished") != "diverged"
    e = ds["tracking_error"].values[-1, 1:, :2]
    assert np.abs(e).max() < 0.1  # 3.3 cm measured


def test_the_broadcast_rates_are_the_derivatives_of_the_pose():
    """x', y', theta' and x'', y'', theta'' of the broadcast against finite differences along the leader's motion."""
    plan = design(load_scenario("ch2-ugv-leader"))
    leader = plan.team[0].plant
    X = leader.initial_state(np.array([[10.0], [20.0], [0.3]]), np.array([np.nan]))
    X[3:5, 0] = [2.0, 0.4]
    t, h = 7.0, 1e-6
    dX = np.empty_like(X)
    leader.derivative_into(t, dX, X, np.zeros((4, 1)))
    b = leader.broadcast(X, dX)
    X2 = X + h * dX
    dX2 = np.empty_like(X)
    leader.derivative_into(t + h, dX2, X2, np.zeros((4, 1)))
    b2 = leader.broadcast(X2, dX2)
    np.testing.assert_allclose(b[3:6], (b2[:3] - b[:3]) / h, rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(b[6:9], (b2[3:6] - b[3:6]) / h, rtol=1e-3, atol=1e-3)


def test_the_leader_x0_is_its_pose():
    d = builtin_dict("ch2-ugv-leader")
    d["leader"]["x0"] = [10.0, 20.0, 5.0, 0.0]
    with pytest.raises(ScenarioError, match="expected the 3 states x, y, theta"):
        design(parse_scenario(d, source="x0"))
