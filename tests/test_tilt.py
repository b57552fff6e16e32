"""The tilt-magnitude limit: the thrust direction clipped to a cone around the vertical (issue 22).

:func:`limit_tilt` is checked analytically (azimuth kept, magnitude bounded, the identity inside the
cone), the cascade's references and its flown attitude against the limit, and the compiled kernel against
the NumPy cascade on a run whose references start on the cone.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from conftest import builtin_dict
from formationkit.controllers.quadrotor_cascade import (
    AttitudeMap,
    CascadeController,
    GuidanceMode,
    attitude_reference_feedback_linearized,
    attitude_reference_thrust_direction,
    combined_tilt,
    limit_tilt,
)
from formationkit.dynamics.quadrotor import N_STATES
from formationkit.scenarios.load import parse_scenario
from formationkit.synthesis.plan import design

U = np.finfo(float).eps

components = st.floats(-100.0, 100.0).filter(lambda x: x == 0.0 or abs(x) > 1e-100)  # |h|^2 does not underflow
angles = st.floats(0.01, 1.5)


@settings(max_examples=300, deadline=None)
@given(components, components, st.floats(0.1, 100.0), angles)
def test_the_clip_keeps_the_azimuth_and_bounds_the_tilt(hx, hy, v, tilt):
    (cx,), (cy,) = limit_tilt(np.array([hx]), np.array([hy]), v, tilt)
    h, c = math.hypot(hx, hy), math.hypot(cx, cy)
    assert c <= h * (1 + 4 * U)  # never lengthened
    assert math.atan2(c, v) <= tilt + 8 * U  # inside the cone
    if h <= v * math.tan(tilt):
        assert (cx, cy) == (hx, hy)  # the identity inside the cone, bit for bit
    else:
        assert math.atan2(c, v) == pytest.approx(tilt, abs=8 * U)  # on its boundary
        # the same azimuth: the clipped vector is a non-negative multiple of the given one
        assert cx * hy - cy * hx == pytest.approx(0.0, abs=8 * U * h * h)
        assert cx * hx + cy * hy >= 0.0


@given(components, components, st.floats(-100.0, 0.0), angles)
def test_no_lift_means_upright(hx, hy, v, tilt):
    (cx,), (cy,) = limit_tilt(np.array([hx]), np.array([hy]), v, tilt)
    assert cx == 0.0 and cy == 0.0


def test_zero_horizontal_is_left_alone():
    cx, cy = limit_tilt(np.zeros(2), np.zeros(2), np.array([9.81, 0.0]), 0.5)
    assert np.all(cx == 0.0) and np.all(cy == 0.0)  # no 0/0


@settings(max_examples=200, deadline=None)
@given(st.floats(-1.5, 1.5), st.floats(-1.5, 1.5))
def test_combined_tilt_is_the_angle_of_the_thrust_axis(phi, theta):
    """``atan2`` form against ``acos(cos phi cos theta)``, the angle of ``R e_z`` from ``e_z``."""
    expected = math.acos(max(-1.0, min(1.0, math.cos(phi) * math.cos(theta))))
    assert combined_tilt(np.float64(phi), np.float64(theta)) == pytest.approx(expected, abs=2e-8)
    assert combined_tilt(np.float64(phi), 0.0) == pytest.approx(abs(phi), abs=4 * U)


@settings(max_examples=200, deadline=None)
@given(components, components, st.floats(-5.0, 5.0), st.floats(-math.pi, math.pi), angles)
def test_both_maps_turn_the_clipped_direction_into_references_of_that_tilt(ax, ay, az, psi, tilt):
    """(2.47) and (4.76) keep the direction's angle from the vertical: the references' combined tilt
    is the clipped direction's, hence at most the limit, and the references' azimuth is the direction's."""
    g = 9.81
    a, p = np.array([ax]), np.array([psi])
    cases = {
        "2.47": (g + az, lambda cx, cy: attitude_reference_thrust_direction(cx, cy, np.array([az]), p, g)),
        "4.76": (g, lambda cx, cy: attitude_reference_feedback_linearized(cx, cy, p, g)),
    }
    for v, amap in cases.values():
        cx, cy = limit_tilt(a, np.array([ay]), v, tilt)
        phi_r, theta_r = amap(cx, cy)
        want = math.atan2(math.hypot(cx[0], cy[0]), v)
        assert combined_tilt(phi_r, theta_r)[0] == pytest.approx(want, abs=1e-12)
        assert combined_tilt(phi_r, theta_r)[0] <= tilt + 1e-12


def _rich_state(m: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    x = np.zeros((N_STATES, m))
    x[6:9] = rng.uniform(-0.3, 0.3, (3, m))
    x[9:12] = rng.uniform(-1.0, 1.0, (3, m))
    refs = np.zeros((4, m))
    az, mag = rng.uniform(-np.pi, np.pi, m), rng.uniform(10.0, 40.0, m)  # [m/s^2]: beyond the cone's g tan 0.59
    refs[0], refs[1] = mag * np.cos(az), mag * np.sin(az)
    refs[2] = rng.uniform(-1.0, 1.0, m)
    return x, refs


@pytest.mark.parametrize(
    "mode, amap",
    [
        (GuidanceMode.ACCELERATION, AttitudeMap.FEEDBACK_LINEARIZATION),
        (GuidanceMode.WAYPOINT, AttitudeMap.THRUST_DIRECTION),
        (GuidanceMode.WAYPOINT, AttitudeMap.FEEDBACK_LINEARIZATION),
    ],
)
def test_the_cascade_references_reach_the_cone_and_not_past_it(mode, amap):
    """Clipping each angle apart let the combined tilt reach ``acos(cos^2 0.59) = 0.81`` rad; the cone holds it at 0.59."""
    c = CascadeController(mode=mode, attitude_map=amap, max_tilt=0.6, tilt_margin=0.01)
    x, refs = _rich_state(50, 1)
    out = c.control(0.0, x, c.initial_state(50), refs)
    tilt = combined_tilt(out.attitude_reference[0], out.attitude_reference[1])
    assert tilt.max() <= c.reference_tilt + 1e-12
    if mode is GuidanceMode.ACCELERATION:  # every command is far outside: all on the boundary
        np.testing.assert_allclose(tilt, c.reference_tilt, rtol=0, atol=1e-12)


def test_the_azimuth_of_the_command_is_kept_in_acceleration_mode():
    """At zero yaw, (4.76)'s references point the thrust along ``(u_x, u_y)``: ``R e_z`` horizontal is parallel to it."""
    c = CascadeController(mode=GuidanceMode.ACCELERATION, max_tilt=0.6)
    x, refs = _rich_state(20, 2)
    x[8] = 0.0
    out = c.control(0.0, x, c.initial_state(20), refs)
    phi, theta = out.attitude_reference[0], out.attitude_reference[1]
    dx, dy = np.cos(phi) * np.sin(theta), -np.sin(phi)  # R e_z at psi = 0
    np.testing.assert_allclose(np.arctan2(dy, dx), np.arctan2(refs[1], refs[0]), rtol=0, atol=1e-12)


@pytest.fixture(scope="module")
def ch4_ex2_start():
    """The first 3 s of ``ch4-ex2-designed`` (the protocol's start commands far beyond the cone)."""
    import formationkit as fk

    d = builtin_dict("ch4-ex2-designed")
    d["simulation"]["t_end"] = 3.0
    plan = design(parse_scenario(d, source="test"))
    return plan, fk.simulate(plan)


def test_the_flown_tilt_stays_within_max_tilt(ch4_ex2_start):
    plan, run = ch4_ex2_start
    tilt = np.asarray(run.dataset["tilt"])
    controller = plan.team[0].plant.controller
    assert tilt.max() <= controller.max_tilt  # the margin covers the coupling terms
    assert tilt.max() >= controller.reference_tilt - 0.05  # and the references did reach the cone


def test_compiled_kernel_clips_as_the_numpy_cascade():
    """Boundary-layer ch4-ex2 (a smooth law, compiled under auto) from its start, when the clip is active."""
    pytest.importorskip("numba")
    from formationkit.sim.compiled import uses_compiled
    from test_compiled import _both, assert_close

    d = builtin_dict("ch4-ex2-designed")
    d["protocol"].update(switching="boundary-layer", epsilon=0.01)
    d["simulation"]["t_end"] = 1.0
    plan = design(parse_scenario(d, source="test"))
    assert uses_compiled(plan)
    compiled, reference = _both(plan)
    assert_close(plan, compiled, reference)
    # the clip was active: some command lay outside the cone
    u = np.asarray(reference.inputs)
    g = plan.team[0].plant.quadrotor.params.g
    bound = g * math.tan(plan.team[0].plant.controller.reference_tilt)
    assert np.hypot(u[:, 0], u[:, 1]).max() > bound


def test_chapter_3s_tracking_plant_clips_to_the_missions_limit():
    """ch3-ex2's quadrotors: ``mission.max_tilt`` (30 deg) is the cone of their cascade (thrust-direction map (2.47))."""
    from formationkit.plants.quadrotor import tracking_quadrotor_plant

    plant = tracking_quadrotor_plant({}, 2.0, 3.0, 0.5236)
    c = plant.controller
    assert c.max_tilt == 0.5236 and c.attitude_map is AttitudeMap.THRUST_DIRECTION
    x, refs = _rich_state(30, 3)
    refs = np.concatenate([refs, np.zeros((6, 30))])  # the particle layout (10 rows)
    refs[:2] = 30.0 * refs[:2]  # waypoints 300-1200 m off: the position PID saturates beyond the cone
    out = c.control(0.0, x, c.initial_state(30), refs)
    tilt = combined_tilt(out.attitude_reference[0], out.attitude_reference[1])
    assert tilt.max() <= c.reference_tilt + 1e-12 and tilt.max() >= c.reference_tilt - 1e-12


def test_chapter_2s_leader_reports_its_combined_tilt():
    """The chapter-2 quadrotor leads (it is no follower): its peak combined tilt is reported apart, within the limit."""
    import formationkit as fk

    d = builtin_dict("ch2-uav-ugv")
    d["simulation"]["t_end"] = 6.0
    plan = fk.design(parse_scenario(d, source="test"))
    run = fk.simulate(plan)
    s = fk.evaluate(run).to_dict()["summary"]
    tilt = np.asarray(run.dataset["tilt"])[:, 0]
    assert s["leader_peak_combined_tilt_rad"] == float(np.nanmax(tilt))
    assert 0.0 < s["leader_peak_combined_tilt_rad"] <= 0.6
