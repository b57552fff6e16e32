"""Chapter 2 end to end: a quadrotor leads three ground robots onto its curve, then along a TVF (issue 9).

The two built-ins are the thesis's simulation, case 2 (robust torque law (2.45)) and case 1 (a velocity servo
that ignores the dynamics), both on the dynamic, disturbed robots.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from formationkit import evaluate, simulate
from formationkit.cli import app
from formationkit.errors import AssumptionError, ScenarioError
from formationkit.scenarios.load import load_scenario
from formationkit.sim.simulate import build_runtime
from formationkit.synthesis.plan import design


@pytest.fixture(scope="module")
def cases():
    out = {}
    for name in ("ch2-uav-ugv", "ch2-case1"):
        trajectory = simulate(design(load_scenario(name)))
        out[name] = (trajectory, evaluate(trajectory))
    return out


def test_both_cases_finish_and_end_on_the_moving_curve(cases):
    for name, (_trajectory, metrics) in cases.items():
        assert metrics.status["status"] == "finished", name
        assert [r.kind for r in metrics.followers] == ["unicycle"] * 3
    assert cases["ch2-uav-ugv"][1].summary["tvf_final_error_max"] < 0.01  # [m]
    ds = cases["ch2-uav-ugv"][0].dataset
    assert list(ds["task"].values[[0, -1]]) == [1, 2]
    # the leader flew Table 2.1 (corrected): it ends near (10, 50) heading -x, at 6 m
    np.testing.assert_allclose(ds["pose"].values[-1, 0, :2], [10.0, 50.0], atol=0.5)
    assert abs(ds["position"].values[-1, 0, 2] - 6.0) < 0.1  # 4 s after the 1 m altitude step of Table 2.1


def test_case_2_beats_case_1_for_every_robot(cases):
    """Table 2.2's claim: the robust torque loop lowers mean |e_x| and mean |e_y| of every robot."""
    c2, c1 = cases["ch2-uav-ugv"][1].followers, cases["ch2-case1"][1].followers
    for r2, r1 in zip(c2, c1):
        assert r2.tvf["mean_abs_ex"] < 0.5 * r1.tvf["mean_abs_ex"], r2.id
        assert r2.tvf["mean_abs_ey"] < 0.5 * r1.tvf["mean_abs_ey"], r2.id


def test_the_robots_H_decays_at_the_flows_rate(cases):
    """During task 1 ln|H| at each robot follows the slope -lambda_1 of the reference flow (2.22)."""
    for r in cases["ch2-uav-ugv"][1].followers:
        assert r.deployment["ipf_log_slope"] == pytest.approx(-0.5, abs=0.02)
    ds = cases["ch2-uav-ugv"][0].dataset
    H = np.abs(ds["ipf"].values[:, 1:])
    task1 = ds["task"].values == 1
    assert np.all(H[task1][-1] < 0.15 * H[0])  # exp(-0.5 * 4.9) = 0.086 for the particle


def test_case_2_is_insensitive_to_the_disturbance_seed():
    means = []
    for seed in (1, 2, 3):
        m = evaluate(simulate(design(load_scenario("ch2-uav-ugv", overrides=[f"seed={seed}"]))))
        means.append([r.tvf["mean_abs_ex"] for r in m.followers] + [r.tvf["mean_abs_ey"] for r in m.followers])
    means = np.array(means)
    assert np.all(np.ptp(means, axis=0) < 0.1 * means.mean(axis=0) + 1e-3)


def test_a_fleet_equals_robots_run_alone_bit_for_bit():
    base = ["simulation.t_end=6", "groups[1].params.disturbed=false"]
    fleet = simulate(design(load_scenario("ch2-uav-ugv", overrides=base))).dataset
    starts = [[-5.4, 15.96, 0.0], [4.76, 30.71, 0.05], [11.52, 7.36, 1.58]]
    for j, q0 in enumerate(starts, start=1):
        alone = simulate(
            design(
                load_scenario(
                    "ch2-uav-ugv",
                    overrides=base
                    + ["graph.followers=1", "graph.edges=[[0, 1]]", "groups[1].nodes=[1]", f"groups[1].initial=[{q0}]"],
                )
            )
        ).dataset
        np.testing.assert_array_equal(fleet["pose"].values[:, j], alone["pose"].values[:, 1])
        np.testing.assert_array_equal(fleet["wheel_torque"].values[:, j], alone["wheel_torque"].values[:, 1])


@pytest.mark.parametrize("t", [1.0, 7.0])  # task 1 and task 2
def test_a_robot_does_not_react_to_another_robot(t):
    plan = design(load_scenario("ch2-uav-ugv"))
    loop, X = build_runtime(plan, np.random.default_rng(0))
    if plan.law.in_task2(t):
        loop.begin_step(t, X)
    base = loop.derivative(t, X).dX
    Y = X.copy()
    _, R, z = loop.mission.views(Y)
    R[:3, 1] += [0.7, -0.3, 0.2]  # move robot 2 ...
    z[:, 1] += 0.5
    d = loop.derivative(t, Y).dX
    for j in (0, 2):  # ... robots 1 and 3 do not notice
        np.testing.assert_array_equal(loop.mission.views(d)[1][:, j], loop.mission.views(base)[1][:, j])
        np.testing.assert_array_equal(loop.mission.views(d)[2][:, j], loop.mission.views(base)[2][:, j])
    assert not np.array_equal(loop.mission.views(d)[1][:, 1], loop.mission.views(base)[1][:, 1])


def test_the_curve_parameters_are_fixed_from_the_state_at_the_switch():
    """delta_j (spec A6) comes from the robots' postures and the leader's broadcast at T_d itself, also when
    T_d is a step's end, where the last Runge-Kutta stage of the step before is evaluated (at T_d, from a
    stage state, which must not fix it)."""
    from formationkit.sim.engine import integrate

    plan = design(load_scenario("ch2-robotino-tvf", ["simulation.t_end=20.5"]))
    runtime, X0 = build_runtime(plan)
    rec = integrate(runtime, X0, plan.settings)
    k = int(np.flatnonzero(np.isclose(rec.times, plan.law.switch_time, rtol=0, atol=1e-9))[0])
    mission, X = runtime.mission, rec.states[k]
    _, R, _ = mission.views(X)
    expected = plan.law.curve_parameters(mission.robots.posture(R), mission.broadcast(rec.times[k], X, None))
    assert np.array_equal(runtime.step, expected)


def test_check_and_run_through_the_cli(tmp_path):
    runner = CliRunner()
    res = runner.invoke(app, ["check", "ch2-uav-ugv"])
    assert res.exit_code == 0, res.output
    assert "Assumption 5" in res.output and "path jumps" in res.output
    res = runner.invoke(
        app, ["run", "ch2-uav-ugv", "-o", str(tmp_path / "run"), "--set", "simulation.t_end=6", "--figures", "all"]
    )
    assert res.exit_code == 0, res.output
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert set(metrics["followers"][0]["tvf"]) >= {"mean_abs_ex", "mean_abs_ey", "ex_overshoot", "ey_overshoot"}
    assert set(metrics["followers"][0]["deployment"]) == {
        "ipf_log_slope",
        "error_before_switch",
        "curve_distance_at_switch",
        "time_to_curve",
    }
    figures = {p.stem for p in (tmp_path / "run" / "figures").iterdir()}
    assert {"paths", "ipf", "tracking_errors", "ugv_velocities", "ugv_torques", "thrust_torques"} <= figures
    assert {"attitude_errors", "altitude_errors"} <= figures
    res = runner.invoke(app, ["animate", str(tmp_path / "run"), "--frames", "3"])
    assert res.exit_code == 0, res.output


@pytest.mark.parametrize(
    "overrides, error, fragment",
    [
        (
            ["groups[1].params.gamma=[0.9, 0.435]"],
            ScenarioError,
            "gamma[0] = 0.9 does not exceed the disturbance bound 1",
        ),
        (["mission.Kx=-1"], ScenarioError, "mission.Kx"),
        (["mission.filter_time=0.01"], ScenarioError, "mission.filter_time = 0.01 s is too small for simulation.dt"),
        (["graph.edges=[[0, 1], [0, 2], [2, 3]]"], AssumptionError, "followers [3] do not hear the leader"),
        (["groups[1].params.wheel_radius=0"], ScenarioError, "wheel_radius = 0"),
        (["groups[1].params.omni={wheel_radius = -1, centre_distance = 0.13}"], ScenarioError, "wheel_radius = -1"),
        (
            ["groups[1].params.K4=[80, 80]"],
            ScenarioError,
            "simulation.dt: dt = 0.02 s is too large for the velocity loop",
        ),
    ],
)
def test_bad_missions_are_refused_with_the_key(overrides, error, fragment):
    with pytest.raises(error) as info:
        design(load_scenario("ch2-uav-ugv", overrides=overrides))
    assert fragment in str(info.value)


def test_a_robot_that_would_deploy_onto_an_acnode_is_refused():
    """The thesis's task-1 shape has an acnode at (-3.632, -41.790), 55.5 m from the curve (spec 1.1)."""
    starts = "[[-3.63, -41.5, 0], [4.76, 30.71, 0.05], [11.52, 7.36, 1.58]]"
    with pytest.raises(
        AssumptionError,
        match=r"robot 1 starting at \(-3.63, -41.5\) would deploy to "
        r"\(-3.632, -41.79\), 55.5 m from the curve",
    ):
        design(load_scenario("ch2-uav-ugv", overrides=[f"groups[1].initial={starts}"]))


def test_a_shape_that_starts_crossing_itself_is_refused_with_the_time():
    with pytest.raises(ScenarioError, match=r"mission.shape.tvf: the curve starts crossing itself at task time 1.25 s"):
        design(load_scenario("ch2-uav-ugv", overrides=['mission.shape.tvf.B="B1 - 30*sin(0.05*pi*t)"']))
    with pytest.raises(ScenarioError, match="mission.shape: the EFD curve crosses itself"):
        design(load_scenario("ch2-uav-ugv", overrides=["mission.shape.B=[3, 9]", "mission.shape.D=[0.5, 1]"]))


#: The IPF printed in section 2.7 (L761), term by term.
PRINTED_IPF = [
    (4, 0, 1e-3),
    (3, 1, -1 / 2600),
    (3, 0, -9e-3),
    (2, 2, 5e-4),
    (2, 1, -0.026),
    (2, 0, 0.39),
    (1, 3, -1e-4),
    (1, 2, 4e-3),
    (1, 1, -0.1),
    (1, 0, -0.57),
    (0, 3, 2.5e-3),
    (0, 2, -0.04),
    (0, 1, -1.8),
    (0, 0, 27.3),
]


def test_the_printed_ipf_is_reported_as_not_vanishing_on_its_curve():
    terms = ", ".join(f"{{i = {i}, j = {j}, coefficient = {c!r}}}" for i, j, c in PRINTED_IPF)
    plan = design(load_scenario("ch2-uav-ugv", overrides=[f"mission.shape.implicit=[{terms}]"]))
    (warning,) = [w for w in plan.warnings if "does not vanish on its curve" in w]
    assert "erratum E12" in warning
    far = [float(x.split(" m")[0]) for x in warning.split("ending ")[1].split(", ")]
    assert max(far) > 1.0  # metres off the true curve, as the spec measured


def test_remark_2_8_cross_coupling_is_off_by_default_and_moves_the_leader_when_on():
    base = ["simulation.t_end=10"]
    off = simulate(design(load_scenario("ch2-uav-ugv", overrides=base))).dataset
    on = simulate(design(load_scenario("ch2-uav-ugv", overrides=base + ["mission.cross_coupling=0.5"]))).dataset
    task1 = off["task"].values == 1
    # identical during task 1, and the leader deviates from its path in task 2 to reduce the robots' errors
    np.testing.assert_array_equal(on["pose"].values[task1], off["pose"].values[task1])
    assert not np.array_equal(on["pose"].values[~task1, 0], off["pose"].values[~task1, 0])
    err = lambda ds: np.linalg.norm(ds["tracking_error"].values[~task1, 1:, :2], axis=-1).mean()  # noqa: E731
    assert err(on) < err(off)
    with pytest.raises(ScenarioError, match="a 'virtual' leader has none"):
        design(load_scenario("ch2-robotino-tvf", overrides=["mission.cross_coupling=0.5"]))
