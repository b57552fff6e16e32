"""Chapter 2's ground robots: unicycle kinematics and dynamics (2.10)-(2.15), the omni-wheel map (2.53),
the tracking laws (2.17)-(2.33), the robust torque law (2.39)-(2.46) and the deployment flow (2.22)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from formationkit.controllers.unicycle import (
    TorqueGains,
    TrackingGains,
    kinematic_command,
    robot_frame_error,
    robust_torque,
    tvf_reference,
    velocity_servo_torque,
    virtual_unicycle,
)
from formationkit.dynamics.robotino import OmniWheels
from formationkit.dynamics.unicycle import (
    THESIS_DISTURBANCE_BOUND,
    Unicycle,
    UnicycleParams,
    thesis_disturbance,
    thesis_friction,
)
from formationkit.errors import ModelError
from formationkit.shapes.deployment import deployment_velocity
from formationkit.shapes.efd import EFD
from formationkit.shapes.implicit import implicitize

ROBOT = Unicycle()
angles = st.floats(-10, 10, allow_nan=False)
small = st.floats(-5, 5, allow_nan=False)


# ---------------------------------------------------------------------- kinematics (2.11)
def test_kinematics_known_answers():
    d = ROBOT.params.offset
    q = np.array([[0.0, 1.0], [0.0, 2.0], [0.0, math.pi / 2]])
    v = np.array([[2.0, 0.0], [0.0, 3.0]])
    qd = ROBOT.kinematics(q, v)
    np.testing.assert_allclose(qd[:, 0], [2.0, 0.0, 0.0])  # straight ahead
    np.testing.assert_allclose(qd[:, 1], [-3.0 * d, 0.0, 3.0], atol=1e-15)  # turning on the spot, heading +y


@given(theta=angles, v=small, w=small)
def test_the_body_frame_velocity_of_point_c_is_v_and_d_w(theta, v, w):
    """``R(theta)^T [x', y'] = [v, d w]`` for any posture (the spec's note on (2.11))."""
    qd = ROBOT.kinematics(np.array([[0.0], [0.0], [theta]]), np.array([[v], [w]]))[:, 0]
    c, s = math.cos(theta), math.sin(theta)
    np.testing.assert_allclose(
        [c * qd[0] + s * qd[1], -s * qd[0] + c * qd[1], qd[2]], [v, ROBOT.params.offset * w, w], atol=1e-12
    )


# ---------------------------------------------------------------------- dynamics (2.12)-(2.15)
def test_thesis_matrices():
    np.testing.assert_allclose(ROBOT.M, np.diag([15.0, 0.71]))  # I_w = 0 (spec M6)
    np.testing.assert_allclose(ROBOT.B, [[10.0, 10.0], [3.2, -3.2]])


@given(v=small, w=small, x0=small, x1=small)
def test_the_coriolis_matrix_is_skew_symmetric(v, w, x0, x1):
    """Remark 2.1: ``x^T V_m x = 0`` (M is constant, so ``x^T (M' - 2 V_m) x = 0``)."""
    x = np.array([[x0], [x1]])
    assert abs(float(x[:, 0] @ ROBOT.coriolis(np.array([[v], [w]]), x)[:, 0])) < 1e-9 * (1 + abs(v * w * x0 * x1))


def test_computed_torque_cancels_the_dynamics():
    """(2.14)-(2.15): with tau = B^-1 (M u + V_m v + F), v' = u - M^-1 tau_d."""
    rng = np.random.default_rng(0)
    v, u, eta = rng.normal(size=(2, 5)), rng.normal(size=(2, 5)), rng.random(5)
    F, tau_d = thesis_friction(v, eta), thesis_disturbance(1.3, eta)
    vdot = ROBOT.acceleration(v, ROBOT.computed_torque(v, u, F), F, tau_d)
    np.testing.assert_allclose(vdot, u - ROBOT.M_inv @ tau_d, atol=1e-12)


def test_batched_robots_equal_single_robots_bit_for_bit():
    rng = np.random.default_rng(1)
    v, tau, eta, q = rng.normal(size=(2, 7)), rng.normal(size=(2, 7)), rng.random(7), rng.normal(size=(3, 7))
    batched = ROBOT.acceleration(v, tau, thesis_friction(v, eta), thesis_disturbance(0.4, eta))
    kin = ROBOT.kinematics(q, v)
    for j in range(7):
        s = slice(j, j + 1)
        single = ROBOT.acceleration(
            v[:, s], tau[:, s], thesis_friction(v[:, s], eta[s]), thesis_disturbance(0.4, eta[s])
        )
        assert np.array_equal(single[:, 0], batched[:, j])
        assert np.array_equal(ROBOT.kinematics(q[:, s], v[:, s])[:, 0], kin[:, j])


def test_the_thesis_disturbance_stays_within_its_bound():
    t = np.linspace(0, 40, 4001)[:, None]
    eta = np.linspace(0, 1, 11)[None, :]
    tau_d = np.stack([thesis_disturbance(float(ti), eta[0]) for ti in t[:, 0]])  # (T, 2, m)
    assert np.all(np.abs(tau_d).max(axis=(0, 2)) <= THESIS_DISTURBANCE_BOUND + 1e-12)
    assert np.abs(tau_d).max(axis=(0, 2))[0] > 0.99 * THESIS_DISTURBANCE_BOUND[0]  # the bound is tight


def test_wheel_speeds_of_a_differential_drive():
    np.testing.assert_allclose(ROBOT.wheel_speeds(np.array([[1.0], [0.0]]))[:, 0], [10.0, 10.0])
    np.testing.assert_allclose(ROBOT.wheel_speeds(np.array([[0.0], [1.0]]))[:, 0], [3.2, -3.2])


@pytest.mark.parametrize(
    "kwargs, fragment",
    [
        ({"mass": 0.0}, "mass = 0.0: expected a finite number > 0 [kg]"),
        ({"wheel_radius": -0.1}, "wheel_radius = -0.1: expected a finite number > 0 [m]"),
        ({"half_track": float("nan")}, "half_track = nan"),
        ({"offset": -0.01}, "offset = -0.01: expected a finite number >= 0 [m]"),
    ],
)
def test_bad_robot_parameters(kwargs, fragment):
    with pytest.raises(ModelError, match=fragment.replace("[", r"\[").replace("]", r"\]")):
        UnicycleParams(**kwargs)


# ---------------------------------------------------------------------- Robotino (2.53)
def test_omni_wheel_map_known_answers():
    w = OmniWheels(wheel_radius=0.04, centre_distance=0.13)
    h = math.sqrt(3) / 2
    np.testing.assert_allclose(w.wheel_speeds(np.array([[1.0], [0.0], [0.0]]))[:, 0], [-h / 0.04, 0.0, h / 0.04])
    np.testing.assert_allclose(
        w.wheel_speeds(np.array([[0.0], [1.0], [0.0]]))[:, 0], [0.5 / 0.04, -1 / 0.04, 0.5 / 0.04]
    )
    np.testing.assert_allclose(w.wheel_speeds(np.array([[0.0], [0.0], [2.0]]))[:, 0], [2 * 0.13 / 0.04] * 3)


def test_omni_wheel_map_inverts_the_printed_matrix():
    """The printed form of (2.53) is the inverse of a matrix given entry by entry."""
    w = OmniWheels(wheel_radius=0.05, centre_distance=0.2)
    c, s, L = math.cos(math.pi / 6), math.sin(math.pi / 6), 0.2
    printed = np.array([[-2 * c / 3, 0, 2 * c / 3], [2 * s / 3, -2 / 3, 2 * s / 3], [1 / (3 * L)] * 3])
    np.testing.assert_allclose(w.inverse, 0.05 * printed, atol=1e-14)
    body = np.random.default_rng(2).normal(size=(3, 4))
    np.testing.assert_allclose(w.body_velocities(w.wheel_speeds(body)), body, atol=1e-12)
    np.testing.assert_array_equal(
        w.unicycle_wheel_speeds(body[[0, 2]]), w.wheel_speeds(np.vstack([body[0], np.zeros(4), body[2]]))
    )


@pytest.mark.parametrize(
    "kwargs, name", [({"wheel_radius": 0.0}, "wheel_radius"), ({"centre_distance": -1.0}, "centre_distance")]
)
def test_bad_omni_wheel_parameters(kwargs, name):
    with pytest.raises(ModelError, match=f"^{name} = "):
        OmniWheels(**kwargs)


# ---------------------------------------------------------------------- tracking laws
@given(x=small, y=small, th=angles, dx=small, dy=small, dth=angles, rot=angles)
def test_the_robot_frame_error_is_invariant_to_a_rotation_of_the_world(x, y, th, dx, dy, dth, rot):
    q = np.array([[x], [y], [th]])
    qr = q + np.array([[dx], [dy], [dth]])
    c, s = math.cos(rot), math.sin(rot)
    R = np.array([[c, -s], [s, c]])

    def turned(p):
        return np.vstack([R @ p[:2], p[2:] + rot])

    np.testing.assert_allclose(robot_frame_error(turned(q), turned(qr)), robot_frame_error(q, qr), atol=1e-9)


def test_the_robot_frame_error_uses_the_transpose():
    """E5: a reference straight ahead of a robot heading +y is a pure e_x."""
    e = robot_frame_error(np.array([[0.0], [0.0], [math.pi / 2]]), np.array([[0.0], [1.0], [math.pi / 2]]))
    np.testing.assert_allclose(e[:, 0], [1.0, 0.0, 0.0], atol=1e-15)


def test_kinematic_command_with_zero_error_is_the_feed_forward():
    g = TrackingGains()
    vc = kinematic_command(np.zeros((3, 2)), np.array([0.3, 1.0]), np.array([0.1, -0.2]), g)
    np.testing.assert_allclose(vc, [[0.3, 1.0], [0.1, -0.2]])


def test_virtual_unicycle_on_a_circle_and_at_rest():
    t = 0.7
    pd = np.array([[-math.sin(t)], [math.cos(t)]]) * 2.0
    pdd = np.array([[-math.cos(t)], [-math.sin(t)]]) * 2.0
    th, v, w = virtual_unicycle(pd, pdd, np.zeros(1))
    np.testing.assert_allclose([th[0], v[0], w[0]], [t + math.pi / 2, 2.0, 1.0], rtol=1e-6)  # v_0 = 1 mm/s
    th, v, w = virtual_unicycle(np.zeros((2, 1)), np.ones((2, 1)), np.array([0.3]))
    assert (th[0], v[0], w[0]) == (0.3, 0.0, 0.0)


def test_tvf_reference_derivatives_agree_with_finite_differences():
    """(2.26)-(2.27) against central differences of p_r(t) = p_q(t) + R(psi(t)) o(t)."""

    def leader(t):
        return np.array([t**2, np.sin(t), 0.4 * t**2, 2 * t, np.cos(t), 0.8 * t, 2.0, -np.sin(t), 0.8])

    def offsets(t):
        o = np.array([[3 + np.sin(t)], [1 - 0.5 * t**2]])
        od = np.array([[np.cos(t)], [-t]])
        odd = np.array([[-np.sin(t)], [-1.0]])
        return o, od, odd

    t, h = 1.1, 1e-5

    def pr(s):
        return tvf_reference(leader(s), *offsets(s))[0]

    p, pd, pdd = tvf_reference(leader(t), *offsets(t))
    np.testing.assert_allclose(pd, (pr(t + h) - pr(t - h)) / (2 * h), rtol=1e-7)
    np.testing.assert_allclose(pdd, (pr(t + h) - 2 * p + pr(t - h)) / h**2, rtol=1e-4)


# ---------------------------------------------------------------------- torques (2.39)-(2.46)
def test_robust_torque_gives_the_closed_loop_2_46():
    """With (2.45) (sign corrected) the velocity error obeys M e_v' = -(M K4 + V_m) e_v + tau_d - gamma sign(e_v)."""
    rng = np.random.default_rng(3)
    v, v_c, vdot_c, eta = rng.normal(size=(2, 6)), rng.normal(size=(2, 6)), rng.normal(size=(2, 6)), rng.random(6)
    gains = TorqueGains()
    F, tau_d = thesis_friction(v, eta), thesis_disturbance(2.0, eta)
    tau = robust_torque(ROBOT, v, v_c, vdot_c, F, gains)
    e_v = v_c - v
    lhs = ROBOT.M @ (vdot_c - ROBOT.acceleration(v, tau, F, tau_d))
    rhs = -(ROBOT.M @ (gains.K4[:, None] * e_v) + ROBOT.coriolis(v, e_v)) + tau_d - gains.gamma[:, None] * np.sign(e_v)
    np.testing.assert_allclose(lhs, rhs, atol=1e-12)


def test_the_sign_term_rejects_the_disturbance_and_the_servo_does_not():
    """A constant velocity command under the thesis's disturbance: (2.45) drives e_v into a thin band,
    the model-free servo of case 1 keeps the offset tau_d / (M K4)."""
    eta = np.array([0.5])
    gains = TorqueGains(boundary_layer=(0.01, 0.01))
    v_c = np.array([[1.0], [0.5]])
    finals = []
    for law in ("robust", "servo"):
        v = np.zeros((2, 1))
        dt = 0.001
        for k in range(10000):
            t = k * dt
            F = thesis_friction(v, eta)
            tau = (
                robust_torque(ROBOT, v, v_c, np.zeros((2, 1)), F, gains)
                if law == "robust"
                else velocity_servo_torque(ROBOT, v, v_c, gains)
            )
            v = v + dt * ROBOT.acceleration(v, tau, F, thesis_disturbance(t, eta))
        finals.append(np.abs(v_c - v)[:, 0])
    robust, servo = finals
    assert np.all(robust < 0.012)
    assert servo[1] > 5 * robust[1]


def test_gamma_must_exceed_the_disturbance_bound():
    TorqueGains().require_bound(THESIS_DISTURBANCE_BOUND)
    with pytest.raises(ModelError, match=r"gamma\[1\] = 0.4 does not exceed the disturbance bound 0.42"):
        TorqueGains(gamma=(1.15, 0.4)).require_bound(THESIS_DISTURBANCE_BOUND)
    with pytest.raises(ModelError, match=r"K4\[0\] = -1"):
        TorqueGains(K4=(-1.0, 1.0))


# ---------------------------------------------------------------------- deployment flow (2.22)
def test_the_deployment_flow_decays_H_exponentially():
    """Along p' = F(p), H(p(t)) = H(p(0)) exp(-lambda_1 t), to RK4 accuracy, for the thesis's task-1 shape."""
    H = implicitize(EFD([10.0, 20.0], [7.0, 0.5], [3.0, 0.0], [1.0, 0.2], [7.0, 1.0]))
    p = np.array([[-5.4, 4.76, 11.52], [15.96, 30.71, 7.36]])  # the thesis's initial robot positions (L753)
    lam, dt, steps = 0.5, 0.01, 490

    def f(x):
        return deployment_velocity(H, x, lam)[0]

    H0 = H.value(p[0], p[1])
    for _ in range(steps):
        k1 = f(p)
        k2 = f(p + dt / 2 * k1)
        k3 = f(p + dt / 2 * k2)
        k4 = f(p + dt * k3)
        p = p + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    np.testing.assert_allclose(H.value(p[0], p[1]), H0 * math.exp(-lam * steps * dt), rtol=1e-7)


def test_the_gradient_convention_of_the_force():
    """F points down H: moving along F lowers |H| to first order."""
    H = implicitize(EFD([0.0, 0.0], [2.0], [0.0], [0.0], [2.0]))  # circle of radius 2
    p = np.array([[3.0, 0.5], [0.0, 0.2]])
    F, regularized = deployment_velocity(H, p, 1.0, epsilon=1e-9)
    assert not regularized.any()
    np.testing.assert_allclose(F[:, 0] / np.linalg.norm(F[:, 0]), [-1.0, 0.0], atol=1e-9)  # outside: inwards
    np.testing.assert_allclose(F[:, 1] / np.linalg.norm(F[:, 1]), p[:, 1] / np.linalg.norm(p[:, 1]), atol=1e-9)
    _, regularized = deployment_velocity(H, np.zeros((2, 1)), 1.0, epsilon=1e-3)  # the centre
    assert regularized.all()
