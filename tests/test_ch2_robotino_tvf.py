"""``ch2-robotino-tvf`` settles (issue 22, item 5): the virtual leader broadcasts its path's velocity.

The leader's arc starts moving at 0.1 m/s and 0.1 rad/s when task 2 begins; its integrated velocity states
cannot make that jump, and the broadcast used to read them, so the robots heard a leader velocity off by
(0.1 m/s, 0.1 rad/s) for the whole task: reference headings off by up to 2 rad, e_y growing to 0.18 m.
"""

from __future__ import annotations

import numpy as np
import pytest

from formationkit import evaluate, simulate
from formationkit.scenarios.load import load_scenario
from formationkit.synthesis.plan import design


def _arc(tau: float) -> np.ndarray:
    """The scenario's path (its [[mission.path]]) and its exact rates at task time ``tau``."""
    s, c = np.sin(0.1 * tau), np.cos(0.1 * tau)
    return np.array([0.5 + s, 2.5 - c, 0.1 * tau, 0.1 * c, 0.1 * s, 0.1, -0.01 * s, 0.01 * c, 0.0])


def test_the_virtual_leader_broadcasts_its_paths_velocity():
    plan = design(load_scenario("ch2-robotino-tvf"))
    leader = plan.team[0].plant
    for tau in (0.0, 5.0, 17.0):
        t = plan.law.switch_time + tau
        pose = _arc(tau)
        X = np.zeros((8, 1))
        X[[0, 1, 3], 0] = pose[:3]  # the integrated velocity states are left wrong (zero) on purpose
        dX = np.empty_like(X)
        leader.derivative_into(t, dX, X, np.zeros((2, 1)))
        np.testing.assert_allclose(leader.broadcast(X, dX), pose, atol=1e-12)


@pytest.fixture(scope="module")
def run():
    trajectory = simulate(design(load_scenario("ch2-robotino-tvf")))
    return trajectory, evaluate(trajectory)


def test_the_robots_settle_on_the_moving_curve(run):
    trajectory, metrics = run
    ds = trajectory.dataset
    t = ds["time"].values
    e = ds["tracking_error"].values[:, 1:]
    late = t >= 30.0
    assert metrics.status["status"] == "finished"
    assert metrics.summary["tvf_final_error_max"] < 0.01  # [m]
    assert np.abs(e[late, :, 2]).max() < 0.05  # heading error [rad], was up to pi near 30 s
    for r in metrics.followers:
        assert r.deployment["time_to_curve"] is not None and r.deployment["time_to_curve"] < 25.0, r.id
    # the error does not grow: over the last 10 s it stays within its value at 40 s (plus 1 mm)
    final = np.hypot(e[:, :, 0], e[:, :, 1])
    k40 = int(np.argmin(np.abs(t - 40.0)))
    assert np.all(final[k40:] <= final[k40] + 1e-3)
