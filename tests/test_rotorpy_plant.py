"""RotorPy as a second quadrotor plant (issue 11, item 5): parameter map, model cross-checks, ch4-ex2 on both.

Every test but the missing-extra one needs RotorPy (``pip install formationkit[rotorpy]``) and is
skipped without it.
"""

from __future__ import annotations

import pickle
import sys

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from typer.testing import CliRunner

import formationkit as fk
from formationkit.cli import app
from formationkit.dynamics.quadrotor import (
    Quadrotor,
    QuadrotorParams,
    RigidBodyQuadrotor,
)
from formationkit.errors import ModelError, ScenarioError
from formationkit.plants.base import declared_signals
from formationkit.plants.quadrotor import QUADROTOR_SIGNALS
from formationkit.plants.rotorpy import (
    INSTALL_HINT,
    RotorPyQuadrotor,
    RotorPyQuadrotorPlant,
    euler_state,
    rotorpy_params,
    rotorpy_state,
)

ROTORPY = ("agents.quadrotor.plant=rotorpy",)


@pytest.fixture(scope="module")
def multirotor():
    return pytest.importorskip("rotorpy.vehicles.multirotor")


@pytest.fixture(scope="module")
def vehicles(multirotor):
    """formationkit's model without the two terms RotorPy has no counterpart for (J_r, K_f), and RotorPy's."""
    P = QuadrotorParams(Jr=0.0, Kf=(0.0, 0.0, 0.0))
    return P, Quadrotor(P), RotorPyQuadrotor(P)


def rk4(f, x, dt, n):
    t = 0.0
    for _ in range(n):
        k1 = f(t, x)
        k2 = f(t + dt / 2, x + dt / 2 * k1)
        k3 = f(t + dt / 2, x + dt / 2 * k2)
        k4 = f(t + dt, x + dt * k3)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        t += dt
    return x


# ----------------------------------------------------------------- state layouts
def test_rotorpy_state_uses_rotorpys_quaternion_and_body_rates(multirotor):
    """RotorPy's q is scipy's scalar-last quaternion of R = Rz Ry Rx, its w the body rates of (2.7)."""
    rng = np.random.default_rng(11)
    m = 40
    x = np.vstack(
        [
            rng.normal(size=(6, m)),
            rng.uniform([-1.2, -1.2, -3.0], [1.2, 1.2, 3.0], size=(m, 3)).T,
            rng.uniform(-2.0, 2.0, size=(3, m)),
        ]
    )
    s = rotorpy_state(x)
    ref = Rotation.from_euler("ZYX", x[8:5:-1].T).as_quat().T  # [i, j, k, w]
    np.testing.assert_allclose(s[6:10] * np.sign(np.sum(s[6:10] * ref, axis=0)), ref, atol=1e-14)
    np.testing.assert_allclose(s[:6], x[:6], rtol=0, atol=0)
    # the thrust direction of (2.8) is RotorPy's R e_z
    k = np.stack([multirotor.Multirotor.rotate_k(s[6:10, j]) for j in range(m)], axis=1)
    np.testing.assert_allclose(Quadrotor().thrust_direction(x), k, atol=1e-14)
    # body rates: R^T R' = hat(w) along the Euler motion (central differences)
    h = 1e-6
    R = Rotation.from_quat(s[6:10].T).as_matrix()
    fwd, bwd = (
        Rotation.from_quat(rotorpy_state(np.vstack([x[:6], x[6:9] + d * x[9:12], x[9:12]]))[6:10].T).as_matrix()
        for d in (h, -h)
    )
    W = np.einsum("nji,njk->nik", R, (fwd - bwd) / (2 * h))
    np.testing.assert_allclose(np.stack([W[:, 2, 1], W[:, 0, 2], W[:, 1, 0]]), s[10:13], atol=1e-8)
    np.testing.assert_allclose(euler_state(s), x, atol=1e-12)
    s[6:10] *= 3.0  # an unnormalized quaternion reads as its rotation
    np.testing.assert_allclose(euler_state(s), x, atol=1e-12)


# ----------------------------------------------------------------- the parameter map
def test_hover_rotor_speed_is_the_same_on_both(vehicles, multirotor):
    P, quad, rp = vehicles
    hover = quad.mix(np.array([[P.mass * P.g], [0.0], [0.0], [0.0]])).rotor_speeds[:, 0]
    np.testing.assert_allclose(hover, P.hover_speed, rtol=1e-14)
    # RotorPy's own allocation of the hover wrench gives the same speeds ...
    m = rp.multirotor
    forces = m.TM_to_f @ np.array([P.mass * P.g, 0.0, 0.0, 0.0])
    np.testing.assert_allclose(np.sqrt(forces / m.k_eta), hover, rtol=1e-12)
    # ... and at those speeds RotorPy's body is at rest
    x = rotorpy_state(quad.hover_state(np.array([[1.0], [2.0], [10.0]]), psi=0.3))
    dx = rp.derivative(0.0, x, hover[:, None])
    np.testing.assert_allclose(dx, 0.0, atol=1e-13)


@pytest.mark.parametrize("axis, name", [(1, "roll"), (2, "pitch"), (3, "yaw")])
def test_a_pure_torque_command_gives_the_same_torque_on_both(vehicles, axis, name):
    """The mixer's torque signs match RotorPy's rotor positions and spin directions, value and sign."""
    P, quad, rp = vehicles
    for sign in (1.0, -1.0):
        cmd = np.array([[P.mass * P.g], [0.0], [0.0], [0.0]])
        cmd[axis, 0] = sign * 0.02
        speeds = quad.mix(cmd).rotor_speeds
        wrench = rp.wrench(speeds)
        np.testing.assert_allclose(wrench, cmd, rtol=1e-12, atol=1e-15, err_msg=name)
        assert np.sign(wrench[axis, 0]) == sign
        others = [k for k in (1, 2, 3) if k != axis]
        np.testing.assert_allclose(wrench[others, 0], 0.0, atol=1e-15)


def test_wrench_and_allocation_agree_for_any_command(vehicles, multirotor):
    P, quad, rp = vehicles
    rng = np.random.default_rng(13)
    cmd = np.vstack([rng.uniform(3.0, 8.0, 30), rng.uniform(-0.1, 0.1, (2, 30)), rng.uniform(-0.01, 0.01, 30)])
    mixed = quad.mix(cmd)
    assert not mixed.saturated.any()
    np.testing.assert_allclose(rp.wrench(mixed.rotor_speeds), quad.forces(mixed.rotor_speeds), rtol=1e-12)
    # RotorPy's thrust-and-moments allocation inverts the same map as mix()
    ctbm = multirotor.Multirotor(rotorpy_params(P), control_abstraction="cmd_ctbm", aero=False)
    for j in range(cmd.shape[1]):
        speeds = ctbm.get_cmd_motor_speeds({}, {"cmd_thrust": cmd[0, j], "cmd_moment": cmd[1:, j]})
        np.testing.assert_allclose(speeds, mixed.rotor_speeds[:, j], rtol=1e-10)


def test_drag_is_matched_at_hover(multirotor):
    """Level, at hover speed, moving: RotorPy's rotor drag is exactly -K_f v of (2.8), with no torque."""
    P = QuadrotorParams(Jr=0.0)
    quad, rp = Quadrotor(P), RotorPyQuadrotor(P)
    assert rp.multirotor.aero and not RotorPyQuadrotor(QuadrotorParams(Kf=(0, 0, 0))).multirotor.aero
    x = quad.hover_state(np.array([[0.0], [0.0], [10.0]]), psi=0.7)
    x[3:6, 0] = [1.5, -2.0, 0.5]
    hover = np.full((4, 1), P.hover_speed)
    ours = quad.derivative(0.0, x, hover)
    drag = -np.array(P.Kf) * x[3:6, 0] / P.mass  # of order 1e-3 m/s^2
    np.testing.assert_allclose(ours[3:6, 0], drag, rtol=1e-12, atol=1e-14)
    dx = rp.derivative(0.0, rotorpy_state(x), hover)
    np.testing.assert_allclose(dx[3:6, 0], drag, rtol=1e-10, atol=1e-14)
    np.testing.assert_allclose(dx[10:13], 0.0, atol=1e-15)


@pytest.mark.parametrize(
    "params, match",
    [
        ({"g": 9.8}, r"g = 9\.8: RotorPy's Multirotor fixes g = 9\.81"),
        ({"Kf": (1e-3, 2e-3, 1e-3)}, r"Kf = \[0\.001, 0\.002, 0\.001\]: RotorPy's rotor drag has one coefficient"),
    ],
)
def test_parameters_rotorpy_cannot_take_are_refused(multirotor, params, match):
    with pytest.raises(ModelError, match=match):
        rotorpy_params(QuadrotorParams(**params))


# ----------------------------------------------------------------- open-loop manoeuvres
def _manoeuvre(P, quad, amplitude, axes=(1.0, 2.8, 0.5)):
    """Rotor speeds of one-period sine torques on roll, pitch (twice as fast) and yaw; angles of order ``amplitude``."""
    a = amplitude * 2 * np.pi

    def speeds(t):
        cmd = np.array([[P.mass * P.g], [0.0], [0.0], [0.0]])
        if t < 1.0:
            cmd[1, 0] = axes[0] * P.Ix * a * np.sin(2 * np.pi * t)
            cmd[3, 0] = axes[2] * P.Iz * a * np.sin(2 * np.pi * t)
        if t < 0.5:
            cmd[2, 0] = axes[1] * P.Iy * a * np.sin(4 * np.pi * t)
        return quad.mix(cmd).rotor_speeds

    return speeds


def _fly_both(vehicles, speeds, t_end=1.5, dt=2e-3):
    _, quad, rp = vehicles
    x0 = quad.hover_state(np.array([[0.0], [0.0], [10.0]]))
    n = round(t_end / dt)
    ours = rk4(lambda t, x: quad.derivative(t, x, speeds(t)), x0, dt, n)
    theirs = euler_state(rk4(lambda t, x: rp.derivative(t, x, speeds(t)), rotorpy_state(x0), dt, n))
    return ours, theirs


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_single_axis_manoeuvre_agrees_to_round_off_at_any_angle(vehicles, axis):
    """About one axis the Euler-angle rates are the body rates: (2.9) is exact, the models must agree."""
    P, quad, _ = vehicles
    axes = [0.0, 0.0, 0.0]
    axes[axis] = (1.0, 4.0, 1.0)[axis]  # the pitch torque acts for half the time
    ours, theirs = _fly_both(vehicles, _manoeuvre(P, quad, 0.5, tuple(axes)))
    assert abs(ours[6 + axis, 0]) > 0.4  # a 0.5 rad manoeuvre
    np.testing.assert_allclose(theirs, ours, atol=1e-11)


def test_combined_manoeuvre_differs_only_by_the_small_angle_form(vehicles):
    """Roll, pitch and yaw together: (2.9) takes Euler-angle rates as body rates, a second-order error.

    At 0.05 rad the positions agree to 5 mm after 1.5 s (the vehicle moves 0.37 m); halving the
    angles quarters the difference (measured ratios 4.0).
    """
    P, quad, _ = vehicles
    diffs = []
    for amplitude in (0.05, 0.025):
        ours, theirs = _fly_both(vehicles, _manoeuvre(P, quad, amplitude))
        assert np.hypot(ours[0, 0], ours[1, 0]) > 6 * amplitude  # it did fly somewhere
        diffs.append(np.abs(theirs[:3] - ours[:3]).max())
    assert diffs[0] < 5e-3
    assert 3.5 < diffs[0] / diffs[1] < 4.5


def test_formationkits_rigid_body_and_rotorpy_agree_to_round_off(vehicles):
    """Two independent exact rigid bodies ((2.6)-(2.7) of issue 11, item 4, and RotorPy's): the combined
    0.2 rad manoeuvre agrees to round-off (measured 1.6e-13), where (2.9) is off by centimetres."""
    P, quad, rp = vehicles
    rigid = RigidBodyQuadrotor(P)
    speeds = _manoeuvre(P, quad, 0.2)
    x0 = quad.hover_state(np.array([[0.0], [0.0], [10.0]]))
    n = 750
    ours = rigid.euler_state(rk4(lambda t, x: rigid.derivative(t, x, speeds(t)), rigid.from_euler_state(x0), 2e-3, n))
    theirs = euler_state(rk4(lambda t, x: rp.derivative(t, x, speeds(t)), rotorpy_state(x0), 2e-3, n))
    assert np.hypot(ours[0, 0], ours[1, 0]) > 1.0
    np.testing.assert_allclose(theirs, ours, atol=1e-10)


# ----------------------------------------------------------------- the plant in a scenario
def test_missing_extra_says_how_to_install_it_and_writes_nothing(monkeypatch, tmp_path):
    for name in ("rotorpy", "rotorpy.vehicles", "rotorpy.vehicles.multirotor"):
        monkeypatch.setitem(sys.modules, name, None)  # import rotorpy now fails, as uninstalled
    out = tmp_path / "run"
    result = CliRunner().invoke(app, ["run", "ch4-ex2", "--set", "agents.quadrotor.plant=rotorpy", "-o", str(out)])
    assert result.exit_code == 2, result.output
    assert "agents.quadrotor.plant = 'rotorpy' needs RotorPy" in result.output
    assert INSTALL_HINT in result.output
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_bad_plant_name_is_refused_by_the_schema():
    with pytest.raises(ScenarioError, match="plant"):
        fk.load_scenario("ch4-ex2", ("agents.quadrotor.plant=gazebo",))


def test_the_altitude_profile_is_checked_on_rotorpy_too(multirotor):
    # design evaluates the altitude profile on the run's grid for either plant (log(t - 1) is not real at t = 0)
    for extra in ((), ROTORPY):
        with pytest.raises(ScenarioError, match=r"leader\.input .*altitude profile.*not real at t = 0 s"):
            fk.design(fk.load_scenario("ch4-ex2", ('leader.input=["0", "0", "log(t - 1)"]',) + extra))


T_SHORT = 10.0  # s: the climb, and 3 s of tracking from its start at 7 s, where the tilt peaks (at 7.5 s)


@pytest.fixture(scope="module")
def both_plants(multirotor):
    """ch4-ex2 up to T_SHORT on the built-in plant and on RotorPy (both with the default, thesis, cascade)."""
    over = (f"simulation.t_end={T_SHORT}",)
    plans = {
        name: fk.design(fk.load_scenario("ch4-ex2", over + extra))
        for name, extra in (("formationkit", ()), ("rotorpy", ROTORPY))
    }
    runs = {name: fk.simulate(plan) for name, plan in plans.items()}
    return plans, runs, {name: fk.evaluate(tr).to_dict() for name, tr in runs.items()}


def test_the_plan_is_data_and_declares_the_built_in_signals(both_plants):
    plans, runs, _ = both_plants
    plant = plans["rotorpy"].team[0].plant
    assert isinstance(plant, RotorPyQuadrotorPlant)
    assert plant.n_states == 13 + plans["formationkit"].team[0].plant.controller.n_states
    assert plant.signals == QUADROTOR_SIGNALS
    clone = pickle.loads(pickle.dumps(plans["rotorpy"]))
    assert clone.key == plans["rotorpy"].key != plans["formationkit"].key
    a, b = (runs[k].dataset for k in ("formationkit", "rotorpy"))
    assert set(a.data_vars) == set(b.data_vars)
    assert declared_signals(a.data_vars) == declared_signals(b.data_vars)
    for name in a.data_vars:
        assert a[name].dims == b[name].dims and a[name].shape == b[name].shape, name


def test_ch4_ex2_metrics_agree_on_both_plants(both_plants):
    """Measured at 10 s (x-y errors of about 3.6 m): the summaries differ by 0.010 m in the largest final
    x-y error, 0.006 m in the mean, 0.0064 rad in the peak tilt (RotorPy's higher: the cascade's thesis
    torque law on an exact rigid body), single followers by up to 0.063 m (the switching protocol (4.56)
    amplifies small differences).  Tolerances: about 3 times those."""
    _, _, metrics = both_plants
    a, b = metrics["formationkit"]["summary"], metrics["rotorpy"]["summary"]
    assert metrics["rotorpy"]["status"] == "finished"
    assert set(a) == set(b)
    for key, tol in (
        ("output_error_final_max", 0.03),
        ("output_error_final_mean", 0.02),
        ("state_error_final_max", 0.03),
        ("peak_tilt_rad", 0.02),
        ("attitude_error_final_max", 2e-3),
        ("altitude_error_final_max", 1e-4),
        ("coupling_final_max", 0.01),
    ):
        assert abs(a[key] - b[key]) < tol, (key, a[key], b[key])
    assert b["peak_tilt_rad"] < 0.6  # the must-hold of issue 11; the peak is at 7.5 s
    fa = {f["id"]: f for f in metrics["formationkit"]["followers"]}
    for f in metrics["rotorpy"]["followers"]:
        assert abs(f["output_error_final"] - fa[f["id"]]["output_error_final"]) < 0.2, f["id"]


def test_positions_agree_during_the_climb(both_plants):
    """Before tracking starts (7 s) the tilt stays below 0.19 rad: positions agree to 3 cm (measured 0.010 m)."""
    _, runs, _ = both_plants
    ds = {k: runs[k].dataset for k in ("formationkit", "rotorpy")}
    climb = ds["formationkit"].time.values < 7.0
    a, b = (ds[k]["position"].values[climb] for k in ("formationkit", "rotorpy"))
    assert np.abs(a - b).max() < 0.03
