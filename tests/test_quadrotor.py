"""Nonlinear quadrotor model (2.6)-(2.9) and its rotor mixer: analytic facts and bad input."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from formationkit.dynamics.quadrotor import Quadrotor, QuadrotorParams
from formationkit.errors import ModelError

P = QuadrotorParams()
Q = Quadrotor(P)


def _state(**kw) -> np.ndarray:
    names = ["X", "Y", "Z", "Xd", "Yd", "Zd", "phi", "theta", "psi", "phid", "thetad", "psid"]
    x = np.zeros((12, 1))
    for k, v in kw.items():
        x[names.index(k), 0] = v
    return x


def _inputs(uz=0.0, uphi=0.0, utheta=0.0, upsi=0.0) -> np.ndarray:
    return np.array([[uz], [uphi], [utheta], [upsi]], dtype=float)


def _rk4(f, x, dt, n):
    for k in range(n):
        t = k * dt
        k1 = f(t, x)
        k2 = f(t + dt / 2, x + dt / 2 * k1)
        k3 = f(t + dt / 2, x + dt / 2 * k2)
        k4 = f(t + dt, x + dt * k3)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


# ------------------------------------------------------------------ hover
@pytest.mark.parametrize("psi", [0.0, 0.7, -2.5])
def test_level_hover_stays_put(psi):
    x = _state(X=1.0, Y=-2.0, Z=3.0, psi=psi)
    dx = Q.derivative_from_inputs(0.0, x, _inputs(uz=P.mass * P.g))
    np.testing.assert_allclose(dx, 0.0, atol=1e-12)


@pytest.mark.parametrize("phi, theta", [(0.1, 0.0), (0.0, -0.2), (0.15, 0.25)])
def test_tilted_hover_thrust_holds_altitude(phi, theta):
    # u_z = M g / (cos phi cos theta) cancels gravity exactly along Z (2.8)
    x = _state(Z=2.0, phi=phi, theta=theta, psi=0.3)
    uz = P.mass * P.g / (np.cos(phi) * np.cos(theta))
    dx = Q.derivative_from_inputs(0.0, x, _inputs(uz=uz))
    assert abs(dx[5, 0]) < 1e-12
    np.testing.assert_allclose(dx[9:12], 0.0, atol=1e-12)  # zero torques, zero rates
    # and the horizontal acceleration is the thrust direction R e_z (X: g tan theta at psi = 0 ...)
    d = Q.thrust_direction(x)
    np.testing.assert_allclose(dx[3:5, 0], uz * d[0:2, 0] / P.mass, rtol=1e-14)


def test_hover_rotor_speeds_stay_put():
    w = np.full((4, 1), P.hover_speed)
    dx = Q.derivative(0.0, _state(Z=1.0), w)
    np.testing.assert_allclose(dx, 0.0, atol=1e-12)


def test_thrust_direction_is_rotation_matrix_third_column():
    # R = Rz(psi) Ry(theta) Rx(phi); R e_z checked against explicit matrices
    rng = np.random.default_rng(3)
    for _ in range(5):
        phi, theta, psi = rng.uniform(-1.0, 1.0, 3)
        Rx = np.array([[1, 0, 0], [0, np.cos(phi), -np.sin(phi)], [0, np.sin(phi), np.cos(phi)]])
        Ry = np.array([[np.cos(theta), 0, np.sin(theta)], [0, 1, 0], [-np.sin(theta), 0, np.cos(theta)]])
        Rz = np.array([[np.cos(psi), -np.sin(psi), 0], [np.sin(psi), np.cos(psi), 0], [0, 0, 1]])
        expected = (Rz @ Ry @ Rx)[:, 2]
        got = Q.thrust_direction(_state(phi=phi, theta=theta, psi=psi))[:, 0]
        np.testing.assert_allclose(got, expected, atol=1e-15)


# -------------------------------------------------------------- free fall
def test_free_fall_accelerates_at_g():
    q = Quadrotor(dataclasses.replace(P, Kf=(0.0, 0.0, 0.0)))
    x0 = _state(X=0.5, Y=0.25, Z=10.0)
    dx = q.derivative_from_inputs(0.0, x0, _inputs())
    assert dx[5, 0] == -P.g
    assert np.all(dx[[0, 1, 2, 3, 4, 6, 7, 8, 9, 10, 11]] == 0.0)
    # RK4 is exact for z'' = -g (a quadratic): z0 - g t^2 / 2
    dt, n = 0.01, 150
    x = _rk4(lambda t, x: q.derivative_from_inputs(t, x, _inputs()), x0, dt, n)
    T = dt * n
    assert x[2, 0] == pytest.approx(10.0 - 0.5 * P.g * T**2, abs=1e-12)
    assert x[5, 0] == pytest.approx(-P.g * T, abs=1e-12)
    assert x[0, 0] == 0.5 and x[1, 0] == 0.25


def test_free_fall_with_drag_from_rest_starts_at_g():
    dx = Q.derivative_from_inputs(0.0, _state(Z=5.0), _inputs())
    assert dx[5, 0] == -P.g
    # and drag opposes the velocity: Zdd = -g - K_fz Zd / M
    dx = Q.derivative_from_inputs(0.0, _state(Zd=-3.0), _inputs())
    assert dx[5, 0] == pytest.approx(-P.g + P.Kf[2] * 3.0 / P.mass, rel=1e-14)


# ---------------------------------------------------------------- pure yaw
def test_pure_yaw_torque_changes_only_psi():
    x = _state(X=1.0, Z=2.0, psi=0.4, psid=0.3)
    hover = _inputs(uz=P.mass * P.g)
    u_psi = 0.02
    base = Q.derivative_from_inputs(0.0, x, hover)
    yawed = Q.derivative_from_inputs(0.0, x, hover + _inputs(upsi=u_psi))
    diff = yawed - base
    assert diff[11, 0] == u_psi / P.Iz
    assert np.all(diff[:11] == 0.0)
    # integrated: only psi and psid move, psi = psi0 + psid0 t + u_psi/(2 Iz) t^2
    dt, n = 0.01, 100
    xT = _rk4(lambda t, s: Q.derivative_from_inputs(t, s, hover + _inputs(upsi=u_psi)), x, dt, n)
    T = dt * n
    np.testing.assert_allclose(xT[[0, 1, 3, 4, 6, 7, 9, 10]], x[[0, 1, 3, 4, 6, 7, 9, 10]], atol=0.0)
    assert abs(xT[2, 0] - 2.0) < 1e-12
    assert xT[8, 0] == pytest.approx(0.4 + 0.3 * T + 0.5 * u_psi / P.Iz * T**2, abs=1e-12)


def test_pure_yaw_from_rotor_speeds():
    # a yaw-only command through the mixer: Omega_1 = Omega_2, Omega_3 = Omega_4, so Omega_r = 0
    mixed = Q.mix(_inputs(uz=P.mass * P.g, upsi=0.01))
    assert not mixed.saturated[0]
    w = mixed.rotor_speeds
    assert Q.rotor_mix(w)[0] == 0.0
    dx = Q.derivative(0.0, _state(Z=1.0), w)
    np.testing.assert_allclose(dx[:11], 0.0, atol=1e-12)
    assert dx[11, 0] == pytest.approx(0.01 / P.Iz, rel=1e-12)


# ---------------------------------------------------- gyroscopic term (2.9)
def test_gyroscopic_term_signs_as_in_2_9():
    x = _state(phid=-0.2, thetad=0.3)
    omega_r = np.array([50.0])
    dx = Q.derivative_from_inputs(0.0, x, _inputs(), omega_r)
    assert dx[9, 0] == pytest.approx(-P.Jr * 0.3 * 50.0 / P.Ix, rel=1e-14)
    assert dx[10, 0] == pytest.approx(+P.Jr * -0.2 * 50.0 / P.Iy, rel=1e-14)
    assert dx[11, 0] == 0.0  # Ix == Iy: no coupling into yaw


def test_rotor_speeds_full_rotational_rhs():
    w = np.array([[190.0], [210.0], [195.0], [205.0]])
    x = _state(phid=0.1, thetad=-0.4, psid=0.7)
    assert Q.rotor_mix(w)[0] == -190.0 + 210.0 - 195.0 + 205.0
    s = w[:, 0] ** 2
    u_phi = P.b * P.arm * (s[2] - s[3])
    u_theta = P.b * P.arm * (s[0] - s[1])
    u_psi = P.sigma * (s[0] + s[1] - s[2] - s[3])
    Wr = 30.0
    dx = Q.derivative(0.0, x, w)
    phidd = -0.4 * 0.7 * (P.Iy - P.Iz) / P.Ix - P.Jr * -0.4 * Wr / P.Ix + u_phi / P.Ix
    thetadd = 0.1 * 0.7 * (P.Iz - P.Ix) / P.Iy + P.Jr * 0.1 * Wr / P.Iy + u_theta / P.Iy
    psidd = 0.1 * -0.4 * (P.Ix - P.Iy) / P.Iz + u_psi / P.Iz
    np.testing.assert_allclose(dx[9:12, 0], [phidd, thetadd, psidd], rtol=1e-12)
    assert dx[5, 0] == pytest.approx(P.b * s.sum() / P.mass - P.g, rel=1e-12)


# -------------------------------------------------------------------- mixer
def test_mixer_round_trip_when_not_saturated():
    rng = np.random.default_rng(0)
    m = 50
    cmd = np.stack(
        [
            P.mass * P.g * rng.uniform(0.6, 1.6, m),
            rng.uniform(-0.2, 0.2, m),
            rng.uniform(-0.2, 0.2, m),
            rng.uniform(-0.01, 0.01, m),
        ]
    )
    mixed = Q.mix(cmd)
    assert not mixed.saturated.any()
    np.testing.assert_allclose(mixed.achieved, cmd, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(Q.forces(mixed.rotor_speeds), cmd, rtol=1e-12, atol=1e-15)
    assert mixed.rotor_speeds.shape == (4, m) and mixed.saturated.shape == (m,)


def test_mixer_flags_saturation_per_vehicle():
    hover = P.mass * P.g
    cmd = np.array(
        [
            [hover, 1.5 * P.max_thrust, hover, -1.0, hover],
            [0.0, 0.0, 5.0, 0.0, 0.0],  # roll torque beyond b l omega_max^2
            [0.0, 0.0, 0.0, 0.0, 0.0],
            [0.0, 0.0, 0.0, 0.0, 0.0],
        ]
    )
    mixed = Q.mix(cmd)
    np.testing.assert_array_equal(mixed.saturated, [False, True, True, True, False])
    # the achieved values are what the clipped rotors give, not the command
    assert mixed.achieved[0, 1] == pytest.approx(P.max_thrust, rel=1e-12)
    assert mixed.achieved[0, 3] == 0.0  # negative thrust: all rotors clipped to omega_min = 0
    assert np.all(mixed.rotor_speeds <= P.omega_max) and np.all(mixed.rotor_speeds >= P.omega_min)
    assert abs(mixed.achieved[1, 2]) < 5.0


# -------------------------------------------------------- batched vs single
def test_batched_equals_single():
    rng = np.random.default_rng(7)
    m = 3
    x = rng.normal(size=(12, m)) * 0.3
    w = P.hover_speed + rng.uniform(-20.0, 20.0, size=(4, m))
    batched = Q.derivative(0.0, x, w)
    mixed = Q.mix(Q.forces(w) * 1.01)
    for i in range(m):
        single = Q.derivative(0.0, x[:, i : i + 1], w[:, i : i + 1])
        np.testing.assert_allclose(batched[:, i : i + 1], single, rtol=1e-14, atol=1e-14)
        one = Q.mix(Q.forces(w[:, i : i + 1]) * 1.01)
        np.testing.assert_allclose(mixed.rotor_speeds[:, i : i + 1], one.rotor_speeds, rtol=1e-14)


# ---------------------------------------------------------------- bad input
@pytest.mark.parametrize(
    "changes, words",
    [
        ({"mass": -0.5}, ["mass = -0.5", "> 0", "[kg]"]),
        ({"mass": 0.0}, ["mass = 0.0", "> 0"]),
        ({"Ix": -3e-3}, ["Ix = -0.003", "> 0", "[kg m^2]"]),
        ({"Iz": 0.0}, ["Iz = 0.0", "> 0"]),
        ({"Kf": (0.0, -1.0, 0.0)}, ["Kf[1] = -1.0", ">= 0", "[N s/m]"]),
        ({"Kf": (0.0, 0.0)}, ["Kf = (0.0, 0.0)", "three numbers"]),
        ({"omega_max": 150.0}, ["omega_max = 150.0", "cannot lift", "M_q g", "expected omega_max >"]),
        ({"omega_min": 300.0, "omega_max": 200.0}, ["omega_max", "omega_min < omega_max"]),
        ({"omega_min": 250.0}, ["omega_min", "never descend"]),
        ({"mass": "heavy"}, ["mass = 'heavy'", "expected a number"]),
    ],
)
def test_bad_parameters_refused(changes, words):
    with pytest.raises(ModelError) as info:
        dataclasses.replace(P, **changes)
    msg = str(info.value)
    for w in words:
        assert w in msg
    assert not msg.startswith("quadrotor.")  # the scenario layer adds the key, not the model


def test_default_parameters_are_the_cited_set():
    assert P.mass == 0.486 and P.Ix == P.Iy == 3.8278e-3 and P.Iz == 7.6566e-3
    assert P.b == 2.9842e-5 and P.sigma == 3.2320e-7 and P.arm == 0.25
    assert 190.0 < P.hover_speed < 210.0 and P.max_thrust > 2.5 * P.mass * P.g
