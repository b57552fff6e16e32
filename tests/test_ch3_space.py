"""Chapter 3 end to end: holonomic robots and quadrotors deploying onto planar curves in space (issue 10)."""

from __future__ import annotations

import math

import numpy as np
import pytest

import formationkit as fk
from formationkit import evaluate, simulate
from formationkit.enums import MissionKind
from formationkit.errors import AssumptionError, ScenarioError
from formationkit.scenarios.load import load_scenario
from formationkit.synthesis.plan import design

QUIET = ["mission.secure_distance=1e-6", "mission.epsilon=0"]  # no springs, no regularization: exact decay laws


def test_without_coordination_H_and_D_decay_exponentially():
    """(3.11)-(3.12) with u^C = 0: H(t) = H(0) exp(-lambda1 t), D(t) = D(0) exp(-lambda2 t), to RK4 accuracy:
    the deviation is small and falls like dt^4."""
    errors = []
    for dt in (0.04, 0.02):
        sc = load_scenario(
            "ch3-ex1",
            overrides=QUIET
            + ["simulation.integrator=rk4", "simulation.t_end=4", f"simulation.dt={dt}", "simulation.save_every=0.4"],
        )
        ds = simulate(design(sc)).dataset
        t = ds["time"].values[:, None]
        H, D = ds["ipf"].values[:, 1:], ds["plane_distance"].values[:, 1:]
        errors.append(
            (np.abs(H / (H[:1] * np.exp(-1.4 * t)) - 1).max(), np.abs(D / (D[:1] * np.exp(-1.1 * t)) - 1).max())
        )
    (eH1, eD1), (eH2, eD2) = errors
    assert eH2 < 1e-6 and eD2 < 1e-7
    assert eH1 / eH2 > 12 and eD1 / eD2 > 12  # fourth order: 16 in the limit


def test_explicit_euler_decays_the_plane_distance_geometrically():
    """Under explicit Euler, D_k = D_0 (1 - lambda2 dt)^k exactly (the terms are decoupled: grad H is in the plane)."""
    sc = load_scenario("ch3-ex1", overrides=QUIET + ["simulation.t_end=2", "simulation.save_every=0.01"])
    ds = simulate(design(sc)).dataset
    D = ds["plane_distance"].values[:, 1:]
    k = np.arange(D.shape[0])[:, None]
    np.testing.assert_allclose(D, D[:1] * (1 - 1.1 * 0.01) ** k, rtol=1e-10)


def test_the_parallel_and_normal_terms_are_orthogonal():
    ds = simulate(design(load_scenario("ch3-ex1", overrides=["simulation.t_end=5"]))).dataset
    par, nor = ds["u_parallel"].values[:, 1:], ds["u_normal"].values[:, 1:]
    dot = np.abs((par * nor).sum(axis=-1))
    assert np.all(dot <= 1e-12 * (np.linalg.norm(par, axis=-1) * np.linalg.norm(nor, axis=-1) + 1e-30))


def _law_and_points(n: int = 8, seed: int = 4):
    plan = design(load_scenario("ch3-moving-curve"))
    rng = np.random.default_rng(seed)
    return plan.law, rng.normal(scale=20.0, size=(3, n))


def test_batched_terms_equal_per_agent_terms_bit_for_bit():
    law, P = _law_and_points()
    nbr = law.nearest(P)
    batched = law.terms(3.0, P, P[:, nbr])
    for j in range(P.shape[1]):
        single = law.terms(3.0, P[:, j : j + 1], P[:, nbr[j : j + 1]])
        for b, s in zip(batched, single):
            assert np.array_equal(b[..., j], s[..., 0])


def test_a_robot_ignores_robots_that_are_not_its_nearest_neighbours():
    law, P = _law_and_points()
    nbr = law.nearest(P)
    i = 0
    others = [k for k in range(P.shape[1]) if k != i and k not in nbr[i]]
    Q = P.copy()
    Q[:, others] += 0.01  # small: the neighbour sets do not change
    assert np.array_equal(law.nearest(Q)[i], nbr[i])
    before = law.coordination(P, law.ipf(P, 0.0), P[:, nbr])[:, i]
    after = law.coordination(Q, law.ipf(Q, 0.0), Q[:, law.nearest(Q)])[:, i]
    assert np.array_equal(before, after)
    Q = P.copy()
    Q[:, nbr[i][0]] += 0.01  # a neighbour does count (when the spring acts)
    law_near = type(law)(**{**law.__dict__, "secure_distance": 1e3})
    assert not np.array_equal(
        law_near.coordination(P, law.ipf(P, 0.0), P[:, nbr])[:, i],
        law_near.coordination(Q, law.ipf(Q, 0.0), Q[:, nbr])[:, i],
    )


@pytest.fixture(scope="module")
def ex2():
    trajectory = simulate(design(load_scenario("ch3-ex2")))
    return trajectory, evaluate(trajectory)


def test_every_quadrotor_reaches_the_curve_and_keeps_the_secure_distance(ex2):
    trajectory, metrics = ex2
    assert metrics.status["status"] == "finished"
    for a in metrics.followers:
        assert a.kind == "quadrotor"
        assert a.distance_to_curve_final < 0.01 and a.time_to_curve is not None
        assert a.position_error_final < 1e-3 and a.attitude_error_final < 1e-3
    assert metrics.summary["min_separation_final"] >= 5.0 - 1e-3  # D_s, on the curve
    ds = trajectory.dataset
    err = np.linalg.norm(ds["reference"].values[:, 1:] - ds["position"].values[:, 1:], axis=-1)
    assert err[-1].max() < 0.01 * err.max()  # the position errors went to zero


def test_the_moving_curve_is_tracked_with_its_feedforward_and_lagged_without():
    short = ["simulation.t_end=15", "simulation.save_every=0.5"]
    with_ff = evaluate(simulate(design(load_scenario("ch3-moving-curve", overrides=short))))
    without = evaluate(
        simulate(design(load_scenario("ch3-moving-curve", overrides=short + ["mission.motion.feedforward=false"])))
    )
    assert with_ff.summary["distance_to_curve_final_max"] < 1e-3
    assert without.summary["distance_to_curve_final_max"] > 100 * with_ff.summary["distance_to_curve_final_max"]


@pytest.mark.parametrize(
    "overrides, error, fragment",
    [
        (["mission.shape.E=[5.0, 1.65]"], ScenarioError, "mission.shape"),
        (["mission.secure_distance=0"], ScenarioError, "mission.secure_distance"),
        (["mission.neighbours=3"], ScenarioError, "mission.neighbours = 3: expected at most 2"),
        (["mission.lambda2=-1"], ScenarioError, "mission.lambda2"),
        (["mission.lambda1=120"], ScenarioError, "explicit Euler's decay factor"),
        (["mission.spring=printed"], ScenarioError, "the printed two-sided spring (3.13) grows like K_rr D"),
        (
            ["groups[0].initial=[[1, 2, 3], [1, 2, 3], [-19.83, -1.2, -15.9]]"],
            ScenarioError,
            "robots 1 and 2 start at the same point",
        ),
    ],
)
def test_bad_deployments_are_refused(overrides, error, fragment):
    with pytest.raises(error) as info:
        design(load_scenario("ch3-ex1", overrides=overrides))
    assert fragment in str(info.value)


def test_a_start_in_an_acnode_basin_is_refused():
    starts = [
        [13.32, 25.79, 24.49] + [0] * 9,
        [-24.9, -13.78, 28.3] + [0] * 9,
        [-14.39, 18.03, 17.9] + [0] * 9,
        [8.55, 10.08, -15.89] + [0] * 9,
        [-28.69, -22.22, -22.62] + [0] * 9,
    ]
    with pytest.raises(AssumptionError, match=r"robot 5 .* 16.1 m from the curve \(the acnode at"):
        design(load_scenario("ch3-ex2", overrides=[f"groups[0].initial={starts}"]))


def test_the_given_vectors_are_planar_to_rounding():
    plan = design(load_scenario("ch3-ex1"))
    assert 0 < plan.design.planarity_residual < 1e-3
    np.testing.assert_allclose(plan.design.curve.normal, [0.0, 0.5, math.sqrt(3) / 2], atol=2e-3)  # -30 deg about x


def test_chapter_3_metrics_have_the_plants_summaries_and_can_be_degraded():
    """What the quadrotor plant declares (peak tilt, rotor saturation) and the degradation that follows from it
    are the same in chapter 3 as in chapter 4 (one metrics type for every mission)."""
    quick = ["simulation.t_end=2.0"]
    calm = fk.evaluate(fk.simulate(fk.design(fk.load_scenario("ch3-ex2", quick))))
    assert calm.mission is MissionKind.SPACE_CURVE and calm.outcome == "finished" and not calm.degraded
    assert {"peak_tilt_rad", "rotor_saturation_time", "attitude_error_final_max"} <= set(calm.summary)
    assert 0 < calm.summary["peak_tilt_rad"] <= np.pi / 2
    # rotors barely able to hover: saturated for most of the climb, so (4.76)'s premise fails and it is said
    weak = fk.load_scenario("ch3-ex2", [*quick, "groups[0].quadrotor.omega_max=205.0"])
    metrics = fk.evaluate(fk.simulate(fk.design(weak)))
    assert metrics.summary["rotor_saturation_time"] > 0.1 * 2.0
    assert metrics.outcome == "degraded" and metrics.to_dict()["status"] == "degraded"
    assert any("rotor_saturation_time" in reason for reason in metrics.degraded)


def test_every_saved_time_records_the_links_of_its_neighbour_sets():
    """link_state is recorded as in chapter 4: robot i hears the shape broadcast (0 -> i) and, at each saved time,
    exactly its k nearest robots then (the neighbour rule of (3.13) on the recorded reference points)."""
    from formationkit.graphs import nearest_neighbours
    from formationkit.network.links import LinkState

    plan = design(load_scenario("ch3-ex2", ["simulation.t_end=3.0"]))
    ds = simulate(plan).dataset
    src, dst = ds["link_source"].values, ds["link_target"].values
    up = ds["link_state"].values == LinkState.UP
    points = ds["reference"].transpose("time", "agent", "axis").values[:, 1:, :]
    changed = 0
    for k in range(ds.sizes["time"]):
        nb = nearest_neighbours(points[k].T, plan.law.neighbours) + 1
        expected = {(0, i) for i in range(1, nb.shape[0] + 1)} | {
            (int(j), i + 1) for i, row in enumerate(nb) for j in row
        }
        assert {(int(s), int(d)) for s, d in zip(src[up[k]], dst[up[k]])} == expected
        changed += k > 0 and not np.array_equal(up[k], up[k - 1])
    assert changed > 0, "the neighbour sets change during the deployment: the record follows them"
    assert set(np.unique(ds["link_state"].values)) <= {LinkState.UP, LinkState.OUT_OF_RANGE}
