"""The exact rigid body (2.6)-(2.7) beside the thesis form (2.9): analytic facts, invariants, the two
models against each other, rotor clipping and the saturation clock (issue 11, item 4)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import expm

from formationkit.controllers.quadrotor_cascade import (
    DEFAULT_ATTITUDE_GAINS,
    SATURATION_CLOCK_ROW,
    CascadeController,
    GuidanceMode,
    combined_tilt,
)
from formationkit.dynamics.quadrotor import (
    N_RIGID_BODY_STATES,
    Quadrotor,
    QuadrotorParams,
    RigidBodyQuadrotor,
    body_rates_from_euler_rates,
    euler_from_quaternion,
    euler_rates_from_body_rates,
    make_quadrotor,
    quaternion_from_euler,
    rotation_matrix,
)
from formationkit.errors import ModelError
from formationkit.plants.quadrotor import quadrotor_model

P = QuadrotorParams()
RB = RigidBodyQuadrotor(P)
TH = Quadrotor(P)


def _rk4(f, x, dt, n, record=None):
    for k in range(n):
        t = k * dt
        k1 = f(t, x)
        k2 = f(t + dt / 2, x + dt / 2 * k1)
        k3 = f(t + dt / 2, x + dt / 2 * k2)
        k4 = f(t + dt, x + dt * k3)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        if record is not None:
            record(x)
    return x


def _euler(**kw) -> np.ndarray:
    names = ["X", "Y", "Z", "Xd", "Yd", "Zd", "phi", "theta", "psi", "phid", "thetad", "psid"]
    x = np.zeros((12, 1))
    for k, v in kw.items():
        x[names.index(k), 0] = v
    return x


def _hat(w):
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


# ------------------------------------------------------------ conversions
def test_quaternion_and_rotation_agree_with_the_z_y_x_euler_matrix():
    rng = np.random.default_rng(11)
    phi, psi = rng.uniform(-3.0, 3.0, (2, 6))
    theta = rng.uniform(-1.4, 1.4, 6)
    q = quaternion_from_euler(phi, theta, psi)
    np.testing.assert_allclose(np.sum(q * q, axis=0), 1.0, atol=1e-15)
    R = rotation_matrix(q)
    for k in range(6):
        c, s = np.cos, np.sin
        Rx = np.array([[1, 0, 0], [0, c(phi[k]), -s(phi[k])], [0, s(phi[k]), c(phi[k])]])
        Ry = np.array([[c(theta[k]), 0, s(theta[k])], [0, 1, 0], [-s(theta[k]), 0, c(theta[k])]])
        Rz = np.array([[c(psi[k]), -s(psi[k]), 0], [s(psi[k]), c(psi[k]), 0], [0, 0, 1]])
        np.testing.assert_allclose(R[:, :, k], Rz @ Ry @ Rx, atol=1e-14)
    np.testing.assert_allclose(euler_from_quaternion(q), np.stack([phi, theta, psi]), atol=1e-12)
    # the thrust direction R e_z of both models is the same function of the attitude
    x = np.zeros((12, 6))
    x[6], x[7], x[8] = phi, theta, psi
    np.testing.assert_allclose(RB.thrust_direction(RB.from_euler_state(x)), TH.thrust_direction(x), atol=1e-14)


def test_body_and_euler_rates_are_inverse_maps_and_2_7_is_the_kinematics():
    rng = np.random.default_rng(5)
    eta = rng.uniform(-1.0, 1.0, (3, 4))
    w = rng.normal(size=(3, 4))
    rates = euler_rates_from_body_rates(eta[0], eta[1], w)
    np.testing.assert_allclose(body_rates_from_euler_rates(eta[0], eta[1], rates), w, atol=1e-13)
    # (2.7) against the derivative of the Euler angles of R(t) = R0 expm(hat(w) t), central differences
    h = 1e-6
    for k in range(4):
        R0 = rotation_matrix(quaternion_from_euler(*eta[:, k : k + 1]))[:, :, 0]
        angles = []
        for t in (-h, h):
            R = R0 @ expm(_hat(w[:, k]) * t)
            angles.append([np.arctan2(R[2, 1], R[2, 2]), -np.arcsin(R[2, 0]), np.arctan2(R[1, 0], R[0, 0])])
        np.testing.assert_allclose((np.array(angles[1]) - np.array(angles[0])) / (2 * h), rates[:, k], atol=1e-7)


# ------------------------------------------------------------ analytic facts
@pytest.mark.parametrize("psi", [0.0, 0.7, -2.5])
def test_hover_is_an_equilibrium(psi):
    x = RB.hover_state(np.array([[1.0], [-2.0], [3.0]]), psi)
    assert x.shape == (N_RIGID_BODY_STATES, 1)
    np.testing.assert_allclose(RB.derivative(0.0, x, np.full((4, 1), P.hover_speed)), 0.0, atol=1e-12)
    np.testing.assert_allclose(RB.euler_state(x)[8], psi, atol=1e-15)


def test_free_fall_is_a_parabola_whatever_the_attitude_and_rates():
    # no thrust, no drag: the mass centre falls at g while the body tumbles (RK4 is exact on a parabola)
    quad = RigidBodyQuadrotor(QuadrotorParams(Kf=(0.0, 0.0, 0.0)))
    x0 = quad.from_euler_state(
        _euler(X=1.0, Z=50.0, Xd=0.5, Zd=2.0, phi=0.4, theta=-0.3, psi=1.0, phid=1.0, thetad=-2.0, psid=0.5)
    )
    T, n = 2.0, 400
    x = _rk4(lambda t, s: quad.derivative(t, s, np.zeros((4, 1))), x0, T / n, n)
    np.testing.assert_allclose(x[0:3, 0], [1.0 + 0.5 * T, 0.0, 50.0 + 2.0 * T - 0.5 * P.g * T**2], atol=1e-10)
    np.testing.assert_allclose(x[3:6, 0], [0.5, 0.0, 2.0 - P.g * T], atol=1e-12)


def test_a_constant_body_rate_rotates_as_the_matrix_exponential():
    # isotropic inertia, no rotor inertia: torque free, w_B stays constant and R(t) = R0 expm(hat(w) t)
    quad = RigidBodyQuadrotor(QuadrotorParams(Ix=5e-3, Iy=5e-3, Iz=5e-3, Jr=0.0))
    w = np.array([0.7, -1.1, 2.3])
    x0 = quad.hover_state(np.zeros((3, 1)))
    x0[6:10, 0] = quaternion_from_euler(np.array(0.3), np.array(-0.2), np.array(0.9))
    x0[10:13, 0] = w
    T, n = 2.0, 2000
    rotor = np.full((4, 1), P.hover_speed)
    x = _rk4(lambda t, s: quad.derivative(t, s, rotor), x0, T / n, n)
    np.testing.assert_allclose(x[10:13, 0], w, atol=1e-13)
    expected = rotation_matrix(x0[6:10])[:, :, 0] @ expm(_hat(w) * T)
    np.testing.assert_allclose(rotation_matrix(x[6:10])[:, :, 0], expected, atol=1e-11)


def test_torque_free_asymmetric_body_conserves_energy_and_angular_momentum():
    # I_x < I_y < I_z, spun near the intermediate axis: it tumbles (the rate about y reverses,
    # Dzhanibekov), yet 1/2 w^T I w and the world angular momentum R I w stay put; |q| = 1
    quad = RigidBodyQuadrotor(QuadrotorParams(Ix=4e-3, Iy=6e-3, Iz=9e-3, Jr=0.0, Kf=(0.0, 0.0, 0.0)))
    I = quad.inertia
    x0 = quad.hover_state(np.zeros((3, 1)))
    x0[10:13, 0] = [0.05, 4.0, 0.05]
    q_rate = []
    x = _rk4(
        lambda t, s: quad.derivative(t, s, np.zeros((4, 1))), x0, 1e-3, 6000, record=lambda s: q_rate.append(s[11, 0])
    )
    assert min(q_rate) < -3.0, "the intermediate-axis spin should have flipped"
    w0, w = x0[10:13, 0], x[10:13, 0]
    assert abs(0.5 * w @ I @ w - 0.5 * w0 @ I @ w0) < 1e-9 * (0.5 * w0 @ I @ w0)
    L0 = rotation_matrix(x0[6:10])[:, :, 0] @ I @ w0
    L = rotation_matrix(x[6:10])[:, :, 0] @ I @ w
    np.testing.assert_allclose(L, L0, atol=1e-9 * np.linalg.norm(L0))
    assert abs(np.sum(x[6:10, 0] ** 2) - 1.0) < 1e-12
    R = rotation_matrix(x[6:10])[:, :, 0]
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-14)


def test_a_quaternion_off_the_unit_sphere_is_pulled_back():
    x0 = RB.hover_state(np.zeros((3, 1)))
    x0[6:10] *= 1.01
    x0[10:13, 0] = [0.3, -0.2, 0.1]
    rotor = np.full((4, 1), P.hover_speed)
    x = _rk4(lambda t, s: RB.derivative(t, s, rotor), x0, 0.01, 300)
    # d(|q|^2 - 1)/dt = -2 k |q|^2 (|q|^2 - 1), k = 1/s: the deviation falls by ~e^-6 in 3 s
    assert abs(np.sum(x[6:10, 0] ** 2) - 1.0) < 0.0201 * 5e-3


def test_batched_columns_equal_single_vehicle_calls():
    rng = np.random.default_rng(2)
    e = np.zeros((12, 5))
    e[0:6] = rng.normal(size=(6, 5))
    e[6:9] = rng.uniform(-0.8, 0.8, (3, 5))
    e[9:12] = rng.normal(size=(3, 5))
    x = RB.from_euler_state(e)
    w = rng.uniform(150.0, 250.0, (4, 5))
    d = RB.derivative(0.0, x, w)
    for k in range(5):
        np.testing.assert_array_equal(d[:, k : k + 1], RB.derivative(0.0, x[:, k : k + 1], w[:, k : k + 1]))
    np.testing.assert_allclose(RB.euler_state(x), e, atol=1e-12)


def test_euler_derivative_is_the_rate_of_the_euler_view():
    rng = np.random.default_rng(8)
    e = np.zeros((12, 3))
    e[3:6] = rng.normal(size=(3, 3))
    e[6:9] = rng.uniform(-0.7, 0.7, (3, 3))
    e[9:12] = rng.normal(size=(3, 3))
    x = RB.from_euler_state(e)
    w = rng.uniform(150.0, 250.0, (4, 3))
    dx = RB.derivative(0.0, x, w)
    h = 1e-6
    fd = (RB.euler_state(x + h * dx) - RB.euler_state(x - h * dx)) / (2 * h)
    np.testing.assert_allclose(RB.euler_derivative(x, dx), fd, atol=1e-6)


def test_the_torque_map_inverts_and_is_the_thesis_one_at_rest():
    rng = np.random.default_rng(4)
    e = np.zeros((12, 4))
    e[6:9] = rng.uniform(-0.6, 0.6, (3, 4))
    e[9:12] = rng.normal(size=(3, 4))
    a = rng.normal(scale=20.0, size=(3, 4))
    np.testing.assert_allclose(RB.euler_accelerations(e, RB.torques(e, a)), a, rtol=1e-12, atol=1e-12)
    level = np.zeros((12, 4))
    np.testing.assert_allclose(RB.torques(level, a), TH.torques(level, a), rtol=1e-15)
    # at rest in any attitude (no rates: no coupling torques), the torques give the roll and pitch
    # accelerations a[0:2] of the Euler angles exactly, and the body yaw acceleration a[2]
    still = e.copy()
    still[9:12] = 0.0
    x = RB.from_euler_state(still)
    dx = RB.derivative_from_inputs(0.0, x, np.vstack([np.full((1, 4), P.mass * P.g), RB.torques(still, a)]))
    np.testing.assert_allclose(RB.euler_derivative(x, dx)[9:11], a[0:2], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(dx[12], a[2], rtol=1e-12)


# ------------------------------------------------------------- bad input
@pytest.mark.parametrize("key, value", [("Ix", -1.0), ("Iy", 0.0), ("Iz", float("nan"))])
def test_a_rigid_body_with_an_inertia_not_positive_definite_is_refused(key, value):
    with pytest.raises(
        ModelError,
        match=rf"^{key} = {value!r}: the rigid body's inertia diag\(Ix, Iy, Iz\) must be "
        r"positive definite",
    ):
        quadrotor_model({"model": "rigid-body", key: value})


def test_an_unknown_model_is_refused():
    with pytest.raises(ModelError, match=r"^model = 'exact': expected one of 'thesis', 'rigid-body'"):
        make_quadrotor("exact", P)


def test_the_scenario_key_selects_the_model():
    assert isinstance(quadrotor_model({}), Quadrotor)
    assert isinstance(quadrotor_model({"model": "thesis", "altitude": "10", "plant": "formationkit"}), Quadrotor)
    rb = quadrotor_model({"model": "rigid-body", "mass": 0.5, "Kf": [0.0, 0.0, 0.0]})
    assert isinstance(rb, RigidBodyQuadrotor) and rb.params.mass == 0.5 and rb.params.Kf == (0.0, 0.0, 0.0)


# ------------------------------------------------ the two models, one cascade
def _fly(model, a, T=3.0, dt=0.005):
    """Both models under the same cascade (ACCELERATION mode) and virtual accelerations
    ``(a, 0.7 a)`` for 1 s, ``-(a, 0.7 a)`` for 1 s, then hover; positions and peak tilt."""
    c = CascadeController(model(P), mode=GuidanceMode.ACCELERATION)
    x = c.initial_joint_state(_euler(Z=5.0))
    positions = []

    def refs(t):
        u = a if t < 1.0 else -a if t < 2.0 else 0.0
        return np.array([[u], [0.7 * u], [5.0], [0.0]])

    tilt = [0.0]

    def record(s):
        e = c.quadrotor.euler_state(s[: c.quadrotor.n])
        positions.append(e[0:3, 0].copy())
        tilt[0] = max(tilt[0], np.abs(e[6:8, 0]).max())

    _rk4(lambda t, s: c.closed_loop_derivative(t, s, refs(t)), x, dt, round(T / dt), record)
    return np.array(positions), tilt[0]


def test_the_models_agree_at_small_angles_and_differ_at_large_ones():
    """Measured: 1.2e-4 m at 0.05 rad, 9.4e-4 m at 0.10 rad (the difference is third order in the
    angle: (2.9) drops products of angles and rates), 0.15 m at 0.55 rad of tilt."""
    diffs, tilts = {}, {}
    for a in (0.5, 1.0, 6.0):
        p_th, tilt_th = _fly(Quadrotor, a)
        p_rb, tilt_rb = _fly(RigidBodyQuadrotor, a)
        diffs[a] = np.abs(p_th - p_rb).max()
        tilts[a] = max(tilt_th, tilt_rb)
    assert tilts[0.5] < 0.06 and tilts[6.0] > 0.5
    assert diffs[0.5] < 2e-4
    assert 6.0 < diffs[1.0] / diffs[0.5] < 10.0  # third order: 2^3 = 8
    assert diffs[6.0] > 0.1


# ------------------------------------------------------- the tilt limit
def test_the_attitude_loop_has_real_poles_and_a_monotone_step_response():
    kp, ki, kd, tau = (DEFAULT_ATTITUDE_GAINS[k] for k in ("kp", "ki", "kd", "tau"))
    assert ki == 0.0
    np.testing.assert_allclose(np.sort(np.roots([tau, 1.0, kd + kp * tau, kp]).real), [-60.0, -25.0, -15.0])

    def step(ki):
        # [phi, phid, xi, xf] with phi_r = 1: D on the filtered measured rate (the cascade's loop)
        A = np.array([[0, 1, 0, 0], [-kp, 0, ki, kd], [-1, 0, 0, 0], [0, -1 / tau, 0, -1 / tau]], dtype=float)
        b = np.array([0.0, kp, 1.0, 0.0])
        M = np.zeros((5, 5))
        M[:4, :4], M[:4, 4] = A, b
        E = expm(M * 1e-3)
        s, out = np.zeros(5), []
        s[4] = 1.0
        for _ in range(4000):
            s = E @ s
            out.append(s[0])
        return np.array(out)

    y = step(0.0)
    assert y.max() <= 1.0 + 1e-12 and np.all(np.diff(y) >= -1e-12)
    # with the former integral gain the loop is type 3 and must overshoot a step (int e dt = 0): 2.3 %
    assert step(50.0).max() > 1.02


@pytest.mark.parametrize("model", [Quadrotor, RigidBodyQuadrotor])
def test_a_reference_beyond_the_limit_on_both_axes_keeps_the_attitude_inside(model):
    # what the protocol's start does in ch4-ex2: (u_x, u_y) jump far beyond the tilt limit at once; the
    # combined tilt (the thrust axis from the vertical) is what the cone bounds (issue 22)
    c = CascadeController(model(P), mode=GuidanceMode.ACCELERATION)
    x = c.initial_joint_state(_euler(Z=10.0))
    ref = np.array([[15.0], [-15.0], [10.0], [0.0]])
    tilt = [0.0]

    def record(s):
        e = c.quadrotor.euler_state(s[: c.quadrotor.n])
        tilt[0] = max(tilt[0], float(combined_tilt(e[6, 0], e[7, 0])))

    _rk4(lambda t, s: c.closed_loop_derivative(t, s, ref), x, 0.0025, 400, record)
    assert c.reference_tilt - 0.01 < tilt[0] < c.max_tilt


@pytest.mark.parametrize("margin", [-0.1, 0.6, "x"])
def test_bad_tilt_margin_refused(margin):
    with pytest.raises(ModelError, match=r"^tilt_margin = .*: expected an angle in \[0, max_tilt = 0\.6\) rad"):
        CascadeController(tilt_margin=margin)


# ------------------------------------------------- clipping and the clock
@pytest.mark.parametrize("quad", [TH, RB], ids=["thesis", "rigid-body"])
def test_the_models_clip_rotor_speeds(quad):
    x = quad.from_euler_state(_euler(Z=1.0, phi=0.2, phid=0.5))
    wild = np.array([[900.0], [-50.0], [200.0], [351.0]])
    clipped = np.array([[P.omega_max], [P.omega_min], [200.0], [P.omega_max]])
    np.testing.assert_array_equal(quad.derivative(0.0, x, wild), quad.derivative(0.0, x, clipped))
    inside = np.array([[150.0], [220.0], [349.0], [10.0]])
    np.testing.assert_array_equal(quad.clip_speeds(inside), inside)


@pytest.mark.parametrize("model", [Quadrotor, RigidBodyQuadrotor])
def test_the_saturation_clock_never_runs_faster_than_time(model):
    # omega_max just above hover: the climb to 30 m asks more thrust than the rotors give
    weak = QuadrotorParams(omega_max=1.04 * P.hover_speed)
    c = CascadeController(model(weak), mode=GuidanceMode.ACCELERATION)
    x = c.initial_joint_state(_euler(Z=0.0))
    ref = np.array([[0.0], [0.0], [30.0], [0.0]])
    clock = []
    dt, n = 0.0025, 400
    row = c.quadrotor.n + SATURATION_CLOCK_ROW
    _rk4(lambda t, s: c.closed_loop_derivative(t, s, ref), x, dt, n, lambda s: clock.append(s[row, 0]))
    clock = np.array(clock)
    steps = np.diff(np.concatenate([[0.0], clock]))
    assert np.all(steps >= 0.0) and np.all(steps <= dt * (1 + 1e-12))
    assert clock[-1] == pytest.approx(n * dt, rel=1e-12)  # saturated throughout


# ------------------------------------------------------------ end to end
def test_both_models_run_ch4_ex2_with_the_same_signals_and_a_bounded_saturation_time():
    """``agents.quadrotor.model`` through the pipeline; with rotors barely able to lift the vehicles the
    climb saturates them throughout, and the saturation time is the run's length, not one save
    interval more (the former count of saved samples reported 0.51 s for this 0.5 s run)."""
    import formationkit as fk

    runs = {}
    for model in ("thesis", "rigid-body"):
        scenario = fk.load_scenario(
            "ch4-ex2",
            [
                "simulation.t_end=0.5",
                f"agents.quadrotor.model={model}",
                f"agents.quadrotor.omega_max={1.04 * P.hover_speed}",
            ],
        )
        plan = fk.design(scenario)
        assert type(plan.team[0].plant.quadrotor) is {"thesis": Quadrotor, "rigid-body": RigidBodyQuadrotor}[model]
        trajectory = fk.simulate(plan)
        runs[model] = (trajectory.dataset, fk.evaluate(trajectory).summary)
    (ds_th, s_th), (ds_rb, s_rb) = runs["thesis"], runs["rigid-body"]
    assert {v: ds_th[v].dims for v in ds_th.data_vars} == {v: ds_rb[v].dims for v in ds_rb.data_vars}
    for s in (s_th, s_rb):
        assert s["rotor_saturation_time"] == pytest.approx(0.5, rel=1e-9)
        assert s["rotor_saturation_time"] <= 0.5 + 1e-12
    assert ds_th["rotor_saturated"].values[:, 1:].sum(axis=0).min() == 51  # every saved sample
    # the same signal: roll and pitch of the two models within 1e-2 rad while the followers level off
    # from tilts of up to 0.2 rad and turn their yaw by up to 0.5 rad (a first-order coupling in (2.7))
    np.testing.assert_allclose(ds_rb["attitude"].values[..., :2], ds_th["attitude"].values[..., :2], atol=1e-2)
