"""Reference feed-forward of the cascade's WAYPOINT position loop and of its yaw loop ((2.47), (2.48)).

The references may carry the reference velocity and acceleration (rows
:class:`ReferenceRow` ``XD .. YDD``, and ``PSID``, ``PSIDD`` for yaw): the
position loop (2.48) then gives ``a_xy = [Xdd_r, Ydd_r] + PID(e_p)`` with its
filtered derivative acting on ``Xd_r - Xd`` instead of ``-Xd``, and (2.47)
turns ``a_xy`` into the attitude references.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from formationkit.controllers.quadrotor_cascade import (
    REFERENCE_SIZES,
    CascadeController,
    GuidanceMode,
    ReferenceRow,
    attitude_reference_thrust_direction,
)
from formationkit.dynamics.quadrotor import Quadrotor, QuadrotorParams
from formationkit.errors import ScenarioError
from test_cascade import _rk4

R = ReferenceRow


def _circle(t, radius, w, z, *, phase=0.0, centre=(0.0, 0.0), feedforward=True, yaw_rate=None):
    """Reference ``(n, m)`` of circles ``X_r = c_x + A cos(w t + phase)``, ``Y_r = c_y + A sin(.)``.

    All arguments broadcast over the ``m`` vehicles.  ``feedforward``: the
    ``(10, m)`` layout with the exact derivatives; otherwise the ``(4, m)``
    layout.  ``yaw_rate``: a yaw ramp ``psi_r = yaw_rate t`` with its
    feed-forward rows (``(12, m)``), else ``psi_r = 0``.
    """
    radius, w, z, phase = (np.atleast_1d(np.asarray(v, dtype=float)) for v in (radius, w, z, phase))
    m = max(len(radius), len(w), len(z), len(phase))
    a = w * t + phase
    c, s = np.cos(a), np.sin(a)
    n = 12 if yaw_rate is not None else (10 if feedforward else 4)
    r = np.zeros((n, m))
    r[R.X] = centre[0] + radius * c
    r[R.Y] = centre[1] + radius * s
    r[R.Z] = z
    if feedforward:
        r[R.XD] = -radius * w * s
        r[R.YD] = radius * w * c
        r[R.XDD] = -radius * w * w * c
        r[R.YDD] = -radius * w * w * s
    if yaw_rate is not None:
        r[R.PSI] = yaw_rate * t
        r[R.PSID] = yaw_rate
    return r


def _fly_circle(c, feedforward, *, radius=1.0, w=0.8, z=1.0, dt=0.005, T=20.0):
    """RK4 flight of one quadrotor starting at rest on the circle's start point; horizontal errors [m]."""
    x0 = np.zeros((12, 1))
    x0[0], x0[2] = radius, z
    X = c.initial_joint_state(x0)
    n = round(T / dt)
    err = np.empty(n)
    alt = np.empty(n)
    k = [0]

    def record(t, x):
        r = _circle(t, radius, w, z, feedforward=False)
        err[k[0]] = math.hypot(x[0, 0] - r[R.X, 0], x[1, 0] - r[R.Y, 0])
        alt[k[0]] = abs(x[2, 0] - z)
        k[0] += 1

    _rk4(
        lambda t, x: c.closed_loop_derivative(t, x, _circle(t, radius, w, z, feedforward=feedforward)),
        X,
        0.0,
        dt,
        n,
        record,
    )
    return dt * np.arange(1, n + 1), err, alt


# ------------------------------------------------------------------ circle
def test_feedforward_tracks_a_circle():
    """1 m circle at 0.8 rad/s, constant altitude, 20 s at dt = 0.005, RMS over t >= 8 s.

    Without feed-forward the position loop (2.48) (PD, D on ``-Xd``) follows
    ``X/X_r = kp / (s^2 + kd s + kp)``; at ``w = 0.8`` rad/s the error
    ``|1 - kp/(kp - w^2 + j kd w)| = 0.876`` of the radius is the linear
    prediction, and 0.856 m is measured.  With feed-forward the linear error
    dynamics are homogeneous; what remains is the inner loops' lag: the
    attitude PID (D on the measured rate) lags a moving reference by about
    ``kd/kp`` s, an acceleration error ``delta ~ (kd/kp) A w^3 = 0.055 m/s^2``,
    i.e. a position error ``delta / |kp - w^2 + j kd w| = 0.022`` m; 0.0210 m
    is measured (41 times smaller).
    """
    c = CascadeController(Quadrotor(QuadrotorParams()), mode=GuidanceMode.WAYPOINT)
    kp, kd, w, A = c.position.kp, c.position.kd, 0.8, 1.0
    t, e_fb, alt_fb = _fly_circle(c, False)
    _, e_ff, alt_ff = _fly_circle(c, True)
    steady = t >= 8.0
    rms_fb = float(np.sqrt(np.mean(e_fb[steady] ** 2)))
    rms_ff = float(np.sqrt(np.mean(e_ff[steady] ** 2)))
    print(f"circle RMS error: without feed-forward {rms_fb:.4f} m, with {rms_ff:.4f} m, ratio {rms_fb / rms_ff:.1f}")

    loop = kp - w * w + 1j * kd * w
    linear_fb = abs(1.0 - kp / loop) * A
    assert 0.8 < rms_fb < 0.9
    assert rms_fb == pytest.approx(linear_fb, rel=0.05)
    lag = (c.attitude.kd / c.attitude.kp) * A * w**3 / abs(loop)
    assert rms_ff < 0.025
    assert rms_ff < 1.25 * lag
    assert rms_fb / rms_ff > 30.0
    # the error is steady, not a decaying transient nor a drift
    assert e_ff[steady].max() < 0.025
    assert max(alt_fb[steady].max(), alt_ff[steady].max()) < 1e-3


def test_feedforward_velocity_makes_the_d_term_act_on_the_velocity_error():
    # (2.48) with D on the filtered rate: dxf/dt = (rate - xf)/tau, rate = Xd_r - Xd with the
    # velocity row, -Xd without; the position reference itself never enters the filter.
    c = CascadeController()
    rng = np.random.default_rng(3)
    m = 4
    x = np.zeros((12, m))
    x[0:6] = rng.normal(size=(6, m))
    z = rng.normal(scale=0.1, size=(c.n_states, m))
    r = np.zeros((10, m))
    r[0:4] = rng.normal(size=(4, m))
    r[R.XD : R.YD + 1] = rng.normal(size=(2, m))
    tau = c.position.tau
    out = c.control(0.0, x, z, r)
    np.testing.assert_allclose(out.dstate[2:4], (r[R.XD : R.YD + 1] - x[3:5] - z[2:4]) / tau, rtol=1e-13)
    # no derivative kick: a jump of the position reference leaves the filter alone
    rj = r.copy()
    rj[R.X] += 5.0
    rj[R.Y] -= 3.0
    outj = c.control(0.0, x, z, rj)
    np.testing.assert_array_equal(outj.dstate[2:4], out.dstate[2:4])


def test_feedforward_acceleration_is_added_to_the_pid_output():
    # at the reference's position and velocity the virtual acceleration is Xdd_r: with the
    # attitude at rest, (2.47) gives the attitude references of a_xy = (Xdd_r, Ydd_r).
    c = CascadeController()
    x = np.zeros((12, 1))
    x[0:2, 0] = [0.3, -0.2]
    x[3:5, 0] = [0.5, 0.1]
    z = c.initial_state(1)  # derivative filter at its steady value for a zero velocity error
    r = np.zeros((10, 1))
    r[[R.X, R.Y], 0] = x[0:2, 0]
    r[[R.XD, R.YD], 0] = x[3:5, 0]
    r[[R.XDD, R.YDD], 0] = [0.7, -0.4]
    out = c.control(0.0, x, z, r)
    phi_r, theta_r = attitude_reference_thrust_direction(
        np.array([0.7]), np.array([-0.4]), np.zeros(1), np.zeros(1), 9.81
    )
    np.testing.assert_allclose(out.attitude_reference[0:2, 0], [phi_r[0], theta_r[0]], rtol=1e-14)


# ------------------------------------------------------------------- yaw ramp
def test_yaw_rate_feedforward_tracks_a_ramp():
    """Hover with the chapter-2 leader's yaw ramp ``psi_r = 0.26 t`` (Table 2.1).

    Without feed-forward the yaw PID (D on ``-psid``) needs its integral to
    carry ``kd psid_r``: a transient error of about ``kd w / kp`` rad that dies
    out with the triple pole at -2.5 rad/s.  With ``psid_r`` the error stays
    at round-off from a vehicle already turning at the ramp's rate.
    """
    c = CascadeController()
    w = 0.26
    dt, T = 0.005, 6.0
    n = round(T / dt)
    errs = {}
    for ff in (False, True):
        x0 = np.zeros((12, 1))
        x0[2] = 1.0
        x0[11] = w  # already turning at the ramp's rate
        e = np.empty(n)
        k = [0]

        def ref(t):
            r = _circle(t, 0.0, 0.0, 1.0, feedforward=True, yaw_rate=w)
            return r if ff else r[:4]

        def record(t, x):
            e[k[0]] = abs((x[8, 0] - w * t + math.pi) % (2 * math.pi) - math.pi)
            k[0] += 1

        _rk4(lambda t, x: c.closed_loop_derivative(t, x, ref(t)), c.initial_joint_state(x0), 0.0, dt, n, record)
        errs[ff] = e
    rms_fb = float(np.sqrt(np.mean(errs[False] ** 2)))
    rms_ff = float(np.sqrt(np.mean(errs[True] ** 2)))
    print(f"yaw ramp RMS error over {T} s: without feed-forward {rms_fb:.3g} rad, with {rms_ff:.3g} rad")
    assert errs[False].max() > 0.05
    assert errs[True].max() < 1e-9
    assert rms_fb / max(rms_ff, 1e-300) > 1e6


# ------------------------------------------------------- old behaviour intact
@pytest.mark.parametrize("mode", [GuidanceMode.WAYPOINT, GuidanceMode.ACCELERATION])
def test_zero_feedforward_rows_are_bitwise_the_old_behaviour(mode):
    """A reference at rest with zero feed-forward rows flies exactly as the shorter layouts."""
    c = CascadeController(mode=mode)
    rng = np.random.default_rng(11)
    m = 3
    x0 = np.zeros((12, m))
    x0[0:6] = rng.normal(size=(6, m))
    x0[6:12] = rng.uniform(-0.1, 0.1, size=(6, m))
    base = np.array([[1.0, -2.0, 0.5], [-1.0, 0.0, 3.0], [2.0, 1.0, 0.0], [0.0, 0.5, -1.0]])
    if mode is GuidanceMode.ACCELERATION:
        base[0:2] *= 0.3
    runs = {}
    for n_rows in REFERENCE_SIZES:
        ref = np.zeros((n_rows, m))
        ref[:4] = base
        dt, n = 0.004, 250
        runs[n_rows] = _rk4(lambda t, x: c.closed_loop_derivative(t, x, ref), c.initial_joint_state(x0), 0.0, dt, n)
        out = c.control(1.0, runs[n_rows][:12], runs[n_rows][12:], ref)
        if n_rows == 4:
            out4 = out
        else:
            for a, b in zip(out, out4):
                np.testing.assert_array_equal(a, b)
    for n_rows in REFERENCE_SIZES[1:]:
        np.testing.assert_array_equal(runs[n_rows], runs[4])


def test_acceleration_mode_ignores_the_horizontal_feedforward_rows():
    c = CascadeController(mode=GuidanceMode.ACCELERATION)
    rng = np.random.default_rng(2)
    x = rng.normal(scale=0.1, size=(12, 2))
    z = rng.normal(scale=0.1, size=(c.n_states, 2))
    r6 = rng.normal(scale=0.5, size=(6, 2))
    r10 = np.concatenate([r6, rng.normal(size=(4, 2))])
    for a, b in zip(c.control(0.0, x, z, r6), c.control(0.0, x, z, r10)):
        np.testing.assert_array_equal(a, b)


# ------------------------------------------------------------ batched vs single
def test_batched_feedforward_equals_single():
    c = CascadeController()
    radius, w = np.array([1.0, 0.5, 2.0]), np.array([0.8, -0.5, 0.3])
    zr, phase = np.array([1.0, 2.0, 0.5]), np.array([0.0, 1.0, -2.0])
    yaw_rate = np.array([0.26, 0.0, -0.4])
    rng = np.random.default_rng(7)
    m = 3
    x0 = np.zeros((12, m))
    x0[0:3] = rng.normal(size=(3, m))
    x0[6:9] = rng.uniform(-0.1, 0.1, size=(3, m))

    def ref(t, cols=slice(None)):
        return _circle(t, radius[cols], w[cols], zr[cols], phase=phase[cols], yaw_rate=yaw_rate[cols])

    dt, n = 0.005, 200
    XB = _rk4(lambda t, x: c.closed_loop_derivative(t, x, ref(t)), c.initial_joint_state(x0), 0.0, dt, n)
    assert ref(0.0).shape == (12, m)
    for i in range(m):
        cols = slice(i, i + 1)
        Xi = _rk4(
            lambda t, x: c.closed_loop_derivative(t, x, ref(t, cols)), c.initial_joint_state(x0[:, cols]), 0.0, dt, n
        )
        np.testing.assert_allclose(XB[:, cols], Xi, rtol=1e-14, atol=1e-14)


# ---------------------------------------------------------------- bad layouts
@pytest.mark.parametrize("n_rows", [3, 5, 7, 11, 13])
def test_bad_reference_rows_refused(n_rows):
    c = CascadeController()
    with pytest.raises(ScenarioError, match=rf"^references have {n_rows} rows: expected one of \(4, 6, 10, 12\)"):
        c.control(0.0, np.zeros((12, 1)), c.initial_state(1), np.zeros((n_rows, 1)))
