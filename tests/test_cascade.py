"""PID (2.48) and the quadrotor cascade (Fig. 2.10, (2.47), (4.76)-(4.77)) flying the nonlinear model."""

from __future__ import annotations

import math

import numpy as np
import pytest

from formationkit.controllers.pid import PidGains
from formationkit.controllers.quadrotor_cascade import (
    AttitudeMap,
    CascadeController,
    GuidanceMode,
    attitude_reference_feedback_linearized,
    attitude_reference_thrust_direction,
)
from formationkit.dynamics.quadrotor import Quadrotor
from formationkit.errors import ModelError, ScenarioError

G = 9.81


def _rk4(f, x, t0, dt, n, record=None):
    for k in range(n):
        t = t0 + k * dt
        k1 = f(t, x)
        k2 = f(t + dt / 2, x + dt / 2 * k1)
        k3 = f(t + dt / 2, x + dt / 2 * k2)
        k4 = f(t + dt, x + dt * k3)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        if record is not None:
            record(t + dt, x)
    return x


# ---------------------------------------------------------------------- PID
def test_pid_from_standard_form():
    k = PidGains.from_standard(Kp=2.0, Ti=4.0, Td=0.5, tau=0.01)
    assert (k.kp, k.ki, k.kd) == (2.0, 0.5, 1.0)
    assert PidGains.from_standard(Kp=3.0).ki == 0.0


def test_pid_filtered_derivative_of_a_ramp():
    # e = t: D = kd s/(tau s + 1) e -> kd (1 - exp(-t/tau))
    pid = PidGains(kp=0.0, kd=2.0, tau=0.05)
    s = pid.initial_state(1, 1)

    def f(t, s):
        return pid.state_derivative(np.array([[t]]), s, 0.0, 0.0)

    T = 0.2
    sT = _rk4(f, s, 0.0, 1e-3, 200)
    D = pid.output(np.array([[T]]), sT)
    assert D[0, 0] == pytest.approx(2.0 * (1.0 - math.exp(-T / 0.05)), rel=1e-6)


def test_pid_back_calculation_stops_windup():
    # constant error 1, output clipped at 1: the integral settles at xi = (u_max - kp e) / ki
    # (plus the tracking offset) instead of growing like t.
    pid = PidGains(kp=0.5, ki=2.0, u_min=-1.0, u_max=1.0)
    e = np.ones((1, 1))

    def f(t, s):
        u = pid.output(e, s)
        return pid.state_derivative(e, s, u, pid.saturate(u))

    s = _rk4(f, pid.initial_state(1, 1), 0.0, 0.01, 2000)  # 20 s
    xi = s[0, 0]
    Tt = pid.tracking_tau
    # steady state: e + (u_max - (kp e + ki xi)) / (ki Tt) = 0  ->  xi = (u_max - kp e + ki Tt e) / ki
    expected = (1.0 - 0.5 + 2.0 * Tt) / 2.0
    assert xi == pytest.approx(expected, rel=1e-9)
    assert xi < 2.0  # without anti-windup it would be 20


@pytest.mark.parametrize(
    "kwargs, words",
    [
        ({"kp": -1.0}, ["pid.kp", ">= 0"]),
        ({"kp": 1.0, "tau": -0.1}, ["pid.tau", ">= 0"]),
        ({"kp": 1.0, "u_min": 1.0, "u_max": 0.0}, ["u_min < u_max"]),
        ({"kp": 1.0, "ki": 1.0, "tracking_tau": 0.0}, ["tracking_tau", "> 0"]),
    ],
)
def test_pid_bad_gains(kwargs, words):
    with pytest.raises(ModelError) as info:
        PidGains(**kwargs)
    for w in words:
        assert w in str(info.value)


# ------------------------------------------------------------ attitude maps
def test_attitude_maps_invert_the_thrust_direction():
    # With u_z = M (g + a_z) / (cos phi cos theta) the horizontal acceleration is
    # (g + a_z) d_xy / d_z, d = R e_z.  (2.47) must give d_xy / d_z = a_xy / (g + a_z),
    # and (4.76) (a_z = 0 in the feedback-linearized loop) d_xy / d_z = u_xy / g: (4.77).
    rng = np.random.default_rng(1)
    m = 20
    ax, ay, az = rng.uniform(-3, 3, m), rng.uniform(-3, 3, m), rng.uniform(-2, 2, m)
    psi = rng.uniform(-3, 3, m)
    quad = Quadrotor()
    for (phi_r, theta_r), vertical in (
        (attitude_reference_thrust_direction(ax, ay, az, psi, G), G + az),
        (attitude_reference_feedback_linearized(ax, ay, psi, G), G),
    ):
        x = np.zeros((12, m))
        x[6], x[7], x[8] = phi_r, theta_r, psi
        d = quad.thrust_direction(x)
        np.testing.assert_allclose(d[0] / d[2], ax / vertical, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(d[1] / d[2], ay / vertical, rtol=1e-12, atol=1e-14)


def test_feedback_linearization_is_4_76_at_zero_yaw():
    ux, uy = np.array([1.3, -0.4]), np.array([-0.7, 2.0])
    phi_r, theta_r = attitude_reference_feedback_linearized(ux, uy, np.zeros(2), G)
    np.testing.assert_array_equal(theta_r, np.arctan(ux / G))
    np.testing.assert_array_equal(phi_r, np.arctan(-uy * np.cos(np.arctan(ux / G)) / G))


# ------------------------------------------------------------ waypoint flight
def test_cascade_flies_to_a_waypoint_and_holds_it():
    c = CascadeController()
    X = c.initial_joint_state(np.zeros((12, 1)))
    ref = np.array([[1.0], [-1.0], [2.0], [0.0]])
    dt, T = 0.002, 10.0
    n = round(T / dt)
    errors = np.empty(n)
    tilt = np.empty(n)
    k = [0]

    def record(t, x):
        errors[k[0]] = np.linalg.norm(x[0:3, 0] - ref[0:3, 0])
        tilt[k[0]] = np.abs(x[6:8, 0]).max()
        k[0] += 1

    X = _rk4(lambda t, x: c.closed_loop_derivative(t, x, ref), X, 0.0, dt, n, record)
    hold = errors[-round(2.0 / dt) :]
    assert hold.max() < 0.05, f"waypoint hold error {hold.max():.4f} m over the last 2 s"
    assert errors[round(1.0 / dt)] > 0.3  # it did have to fly there
    assert tilt.max() < c.max_tilt
    out = c.control(T, X[:12], X[12:], ref)
    assert not out.saturated.any()
    assert abs(X[8, 0]) < 1e-9  # yaw held


def test_cascade_yaw_waypoint_wraps():
    c = CascadeController()
    x0 = np.zeros((12, 1))
    x0[8] = 3.0  # psi_r = -3.0 is 0.28 rad away through +-pi, not 6 rad
    X = c.initial_joint_state(x0)
    ref = np.array([[0.0], [0.0], [0.0], [-3.0]])
    X = _rk4(lambda t, x: c.closed_loop_derivative(t, x, ref), X, 0.0, 0.004, 750)
    err = (X[8, 0] - (-3.0) + math.pi) % (2 * math.pi) - math.pi
    assert abs(err) < 1e-2


# --------------------------------------------- feedback linearization (4.77)
def test_feedback_linearized_xy_loop_tracks_double_integrator():
    """(4.76) turns the x-y dynamics into (4.77) up to the attitude loop's lag.

    Both the quadrotor and a double integrator (same initial state) are driven
    by the same law ``u = a_ref + k1 (p_ref - p) + k2 (v_ref - v)`` on a circle
    of radius 1 m at 0.6 rad/s.  The quadrotor's acceleration differs from
    ``u`` by ``delta ~ g (theta - theta_r)``: the attitude loop's derivative
    acts on the measured rate, so it lags a moving reference by about
    ``kd/kp`` seconds, ``delta ~ (kd/kp) |du/dt| ~ (kd/kp) A w^3 = 0.023 m/s^2``
    (drag adds ``K_f v / M < 1e-3``).  The bound asserted is twice that,
    ``delta_max = 2 (kd/kp) A w^3``, after the first 2 s (the start has a
    jump in ``u``).  The difference of the two positions obeys
    ``e'' + k2 e' + k1 e = delta``, whose gain is at most ``1/k1`` for
    ``zeta = 1``: hence ``|X_quad - X_di| <= delta_max / k1`` once the start-up
    transient has passed; and < 5 cm throughout.
    """
    c = CascadeController(mode=GuidanceMode.ACCELERATION)
    assert c.attitude_map is AttitudeMap.FEEDBACK_LINEARIZATION
    A, w, k1, k2, Zr = 1.0, 0.6, 1.0, 2.0, 1.0

    def law(t, p, v):
        s, co = math.sin(w * t), math.cos(w * t)
        pr = np.array([[A * s], [A * (1 - co)]])
        vr = np.array([[A * w * co], [A * w * s]])
        ar = np.array([[-A * w * w * s], [A * w * w * co]])
        return ar + k1 * (pr - p) + k2 * (vr - v)

    mismatch = []

    nj = c.n_joint

    def f(t, S):
        J, D = S[:nj], S[nj:]
        u = law(t, J[0:2], J[3:5])
        r = np.concatenate([u, [[Zr], [0.0]]])
        dJ = c.closed_loop_derivative(t, J, r)
        mismatch.append((t, np.abs(dJ[3:5, 0] - u[:, 0]).max()))
        out = np.empty_like(S)
        out[:nj] = dJ
        out[nj : nj + 2] = D[2:4]
        out[nj + 2 : nj + 4] = law(t, D[0:2], D[2:4])
        return out

    x0 = np.zeros((12, 1))
    x0[2] = Zr
    S = np.concatenate([c.initial_joint_state(x0), np.zeros((4, 1))])
    dt, T = 0.002, 6.5
    n = round(T / dt)
    err = np.empty(n)
    times = dt * np.arange(1, n + 1)
    k = [0]

    def record(t, s):
        err[k[0]] = np.abs(s[0:2, 0] - s[nj : nj + 2, 0]).max()
        k[0] += 1

    S = _rk4(f, S, 0.0, dt, n, record)
    kd_over_kp = c.attitude.kd / c.attitude.kp
    delta_max = 2.0 * kd_over_kp * A * w**3
    mis = np.array([m for t, m in mismatch if t >= 2.0])
    assert mis.max() < delta_max, f"(4.77) mismatch {mis.max():.4f} m/s^2 > {delta_max:.4f}"
    assert err[times >= 4.0].max() < delta_max / k1
    assert err.max() < 0.05
    # the quadrotor really moved on the circle and held its altitude
    assert np.hypot(S[0, 0] - A * math.sin(w * T), S[1, 0] - A * (1 - math.cos(w * T))) < 0.05
    assert abs(S[2, 0] - Zr) < 1e-3


# ------------------------------------------------------------ batched vs single
def test_batched_closed_loop_equals_single():
    c = CascadeController()
    rng = np.random.default_rng(5)
    m = 3
    x0 = np.zeros((12, m))
    x0[0:3] = rng.normal(size=(3, m))
    x0[6:9] = rng.uniform(-0.1, 0.1, size=(3, m))
    ref = np.array([[1.0, -2.0, 0.5], [-1.0, 0.0, 3.0], [2.0, 1.0, 0.0], [0.0, 0.5, -1.0]])

    def f(t, x):
        return c.closed_loop_derivative(t, x, ref)

    dt, n = 0.004, 150
    XB = _rk4(f, c.initial_joint_state(x0), 0.0, dt, n)
    for i in range(m):
        ri = ref[:, i : i + 1]
        Xi = _rk4(lambda t, x: c.closed_loop_derivative(t, x, ri), c.initial_joint_state(x0[:, i : i + 1]), 0.0, dt, n)
        np.testing.assert_allclose(XB[:, i : i + 1], Xi, rtol=1e-14, atol=1e-14)


# ------------------------------------------------------------- step-size checks
def test_attitude_bandwidth_and_step_bound():
    c = CascadeController()
    lam = c.attitude_loop_bandwidth()
    assert 15.0 < lam < 200.0  # faster than omega_n = 15 rad/s because of the rate filter pole
    eig = c.linearized_eigenvalues()
    # the linearized cascade at hover is stable; the five zero eigenvalues are the
    # position and attitude integrators, inert with the default ki = 0, and the saturation clock
    assert c.position.ki == 0.0 and c.attitude.ki == 0.0
    assert np.sum(np.abs(eig) < 1e-9) == 5
    assert np.all(eig.real[np.abs(eig) >= 1e-9] < -0.1)
    bound = c.max_step()
    assert bound == pytest.approx(2.5 / max(lam, np.abs(eig).max()))
    # RK4's amplification factor is < 1 for every eigenvalue at the bound
    z = bound * eig[np.abs(eig) >= 1e-9]
    assert np.all(np.abs(1 + z + z**2 / 2 + z**3 / 6 + z**4 / 24) < 1.0)
    c.check_step(0.002)
    c.check_step(0.01)


@pytest.mark.parametrize("dt", [0.05, 1.0])
def test_too_large_step_refused(dt):
    c = CascadeController()
    with pytest.raises(ScenarioError) as info:
        c.check_step(dt)
    msg = str(info.value)
    assert f"dt = {dt}" in msg and "attitude loop" in msg and "dt <=" in msg and "sub-step" in msg


@pytest.mark.parametrize("dt", [0.0, -0.01, float("nan")])
def test_nonpositive_step_refused(dt):
    with pytest.raises(ScenarioError, match="expected a step size > 0"):
        CascadeController().check_step(dt)


def test_too_large_step_really_diverges():
    # the check is not arbitrary: 1.5x the bound blows the attitude loop up
    c = CascadeController()
    dt = 1.5 * c.max_step()
    x0 = np.zeros((12, 1))
    x0[6] = 0.05
    X = _rk4(lambda t, x: c.closed_loop_derivative(t, x, np.zeros((4, 1))), c.initial_joint_state(x0), 0.0, dt, 60)
    assert not np.all(np.abs(X[6:8]) < 0.05)


def test_bad_controller_settings():
    with pytest.raises(ModelError, match=r"^max_tilt = 2\.0: expected an angle in \(0, pi/2\) rad"):
        CascadeController(max_tilt=2.0)
    with pytest.raises(ModelError, match=r"^mode = 'waypoint': expected one of"):
        CascadeController(mode="waypoint")
    with pytest.raises(ModelError, match=r"^attitude = 1\.0: expected PidGains"):
        CascadeController(attitude=1.0)
    with pytest.raises(ModelError, match=r"^quadrotor = None: expected a Quadrotor"):
        CascadeController(quadrotor=None)
