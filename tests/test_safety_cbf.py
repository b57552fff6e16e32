"""The barrier-certificate safety filter (issue 25): its QP, its locality, and fleet-crossing with and without it."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import formationkit as fk
from formationkit.errors import ScenarioError
from formationkit.safety.cbf import BarrierFilter, barrier_order, filter_commands, solve_agent_qp


def _feasible_problem(seed: int, N: int, K: int, d: int):
    """Random constraints per follower with a known feasible point each (so every QP is feasible)."""
    rng = np.random.default_rng(seed)
    dst = np.repeat(np.arange(1, N + 1), K)
    normals = rng.normal(size=(N * K, d))
    inside = rng.normal(size=(d, N))
    bounds = np.einsum("ed,ed->e", normals, inside[:, dst - 1].T) - rng.exponential(size=N * K) * rng.integers(
        0, 2, N * K
    )
    u_hat = rng.normal(scale=3.0, size=(d, N))
    return u_hat, dst, normals, bounds


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), N=st.integers(1, 5), K=st.integers(1, 6), d=st.sampled_from([2, 3]))
def test_filtered_command_satisfies_the_constraints_and_is_the_projection(seed, N, K, d):
    u_hat, dst, normals, bounds = _feasible_problem(seed, N, K, d)
    u, infeasible = filter_commands(u_hat, dst, normals, bounds)
    assert infeasible == 0
    for i in range(N):
        mine = dst == i + 1
        Ni, bi = normals[mine], bounds[mine]
        scale = np.abs(Ni) @ np.abs(u[:, i]) + np.abs(bi)
        assert (Ni @ u[:, i] - bi >= -1e-7 * scale).all()
        # the projection: no feasible point is closer to u_hat (Clarabel's optimum as the reference)
        ref, ok = solve_agent_qp(u_hat[:, i], Ni, bi)
        assert ok
        assert np.linalg.norm(u[:, i] - u_hat[:, i]) <= np.linalg.norm(ref - u_hat[:, i]) + 1e-6


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), N=st.integers(1, 5), K=st.integers(0, 6))
def test_inactive_constraints_leave_the_nominal_command_bit_for_bit(seed, N, K):
    rng = np.random.default_rng(seed)
    d = 2
    u_hat = rng.normal(size=(d, N))
    dst = np.repeat(np.arange(1, N + 1), K)
    normals = rng.normal(size=(N * K, d))
    bounds = np.einsum("ed,ed->e", normals, u_hat[:, dst - 1].T) - rng.exponential(size=N * K)  # all satisfied
    u, _ = filter_commands(u_hat, dst, normals, bounds)
    assert np.array_equal(u, u_hat)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), order=st.sampled_from([1, 2]))
def test_the_filter_is_local(seed, order):
    """Perturbing a node that follower i does not hear changes nothing of i's command."""
    rng = np.random.default_rng(seed)
    N, d = 6, 2
    f = BarrierFilter(order, d, 1.0, 2.0)
    x = rng.uniform(-2, 2, (order * d, N + 1))
    u_hat = rng.normal(size=(d, N))
    edges = [(j, i) for i in range(1, N + 1) for j in range(N + 1) if j != i and rng.random() < 0.4]
    src = np.array([e[0] for e in edges], dtype=int)
    dst = np.array([e[1] for e in edges], dtype=int)
    u, _ = f.apply(x, u_hat, src, dst)
    i = int(rng.integers(1, N + 1))
    heard = set(src[dst == i].tolist()) | {i}
    # who i's constraints depend on besides their positions: whether they filter too and hear i (the share)
    others = [k for k in range(N + 1) if k not in heard]
    if not others:
        return
    x2 = x.copy()
    x2[:, others] += rng.normal(scale=5.0, size=(x.shape[0], len(others)))
    u2, _ = f.apply(x2, u_hat, src, dst)
    assert np.array_equal(u[:, i - 1], u2[:, i - 1])


def test_barrier_order_of_the_models():
    assert barrier_order(np.zeros((2, 2)), np.eye(2)) == 1
    A = np.zeros((4, 4))
    A[0, 2] = A[1, 3] = 1
    B = np.zeros((4, 2))
    B[2, 0] = B[3, 1] = 1
    assert barrier_order(A, B) == 2
    with pytest.raises(ScenarioError, match="single integrators"):
        barrier_order(-np.eye(2), np.eye(2))


def _crossing(filter_kind: str):
    scenario = fk.load_scenario("fleet-crossing", [f"safety.filter={filter_kind}", "simulation.t_end=14"])
    plan = fk.design(scenario)
    return plan, fk.evaluate(fk.simulate(plan)).to_dict()


def test_fleet_crossing_collides_without_the_filter_and_keeps_its_distance_with_it():
    plan, bare = _crossing("none")
    assert bare["status"] == "degraded"
    first = bare["summary"]["first_collision"]
    assert first is not None and first["distance"] < first["threshold"]
    assert bare["summary"]["collision_intervals"] >= 1
    assert any("collided" in r for r in bare["degraded_reasons"])

    plan, safe = _crossing("cbf")
    D = plan.scenario.safety.distance
    # the barrier holds in continuous time; RK4 at dt = 0.01 s keeps it to well below a millimetre
    assert safe["summary"]["min_separation"] >= D - 1e-3
    assert safe["summary"]["first_collision"] is None
    assert safe["status"] == "finished"
    assert safe["summary"]["safety_correction_max"] > 0


def test_compiled_engine_refuses_the_filter():
    from formationkit.sim.compiled import plan_support

    plan = fk.design(fk.load_scenario("fleet-crossing", ["safety.filter=cbf"]))
    assert "filter" in plan_support(plan)
    assert plan_support(fk.design(fk.load_scenario("fleet-crossing"))) is None


def _crossing_with_a_pillar(filter_kind: str, centre=(0.0, -0.65, 0.0)):
    import tomllib
    from importlib import resources

    from formationkit.scenarios.load import parse_scenario

    text = resources.files("formationkit.scenarios.builtin").joinpath("fleet-crossing.toml").read_text()
    doc = tomllib.loads(text)
    doc["obstacles"] = [{"kind": "cylinder", "centre": list(centre), "radius": 0.3}]  # on row 2's way
    doc["simulation"]["t_end"] = 14.0
    doc["safety"]["filter"] = filter_kind
    plan = fk.design(parse_scenario(doc, source="fleet-crossing with a pillar"))
    return plan, fk.evaluate(fk.simulate(plan)).to_dict()


def test_the_filter_keeps_the_fleet_out_of_a_pillar():
    plan, bare = _crossing_with_a_pillar("none")
    first = bare["summary"]["first_obstacle_contact"]
    assert first is not None and first["clearance"] < 0
    assert any("entered an obstacle" in r for r in bare["degraded_reasons"])
    plan, safe = _crossing_with_a_pillar("cbf")
    s = plan.scenario.safety
    # the barrier keeps every centre D_s/2 beyond the pillar's surface: clearance >= D_s/2 - r (RK4 to < 1 mm)
    assert safe["summary"]["min_obstacle_clearance"] >= s.distance / 2 - s.linear_radius - 1e-3
    assert safe["summary"]["first_obstacle_contact"] is None
    assert safe["summary"]["first_collision"] is None
    assert safe["status"] == "finished"


def test_obstacle_clearance_against_its_definition():
    from formationkit.safety.monitor import obstacle_clearance
    from formationkit.scenarios.schema import ObstacleTable

    rng = np.random.default_rng(5)
    points = rng.uniform(-5, 5, (7, 9, 3))
    radii = rng.uniform(0.1, 0.4, 9)
    obstacles = [
        ObstacleTable(kind="sphere", centre=[1.0, 2.0, 0.5], radius=1.2),
        ObstacleTable(kind="cylinder", centre=[-2.0, 0.0, 99.0], radius=0.7),
    ]
    got = obstacle_clearance(points, radii, obstacles, np.arange(7.0))
    for k in range(7):
        for i in range(9):
            p = points[k, i]
            sphere = np.linalg.norm(p - [1.0, 2.0, 0.5]) - 1.2
            cylinder = np.hypot(p[0] + 2.0, p[1]) - 0.7
            assert np.isclose(got[k, i], min(sphere, cylinder) - radii[i])


def test_the_filter_avoids_a_moving_pillar():
    """The pillar drifts up across the rows (0.1 m/s) while they cross: its motion enters the barrier."""
    centre = ("0", "-1.5 + 0.1*t", "0")
    plan, bare = _crossing_with_a_pillar("none", centre)
    assert bare["summary"]["first_obstacle_contact"] is not None
    plan, safe = _crossing_with_a_pillar("cbf", centre)
    s = plan.scenario.safety
    assert safe["summary"]["min_obstacle_clearance"] >= s.distance / 2 - s.linear_radius - 1e-3
    assert safe["summary"]["first_collision"] is None


def test_obstacle_motion_derivatives_are_exact():
    from formationkit.safety.obstacles import ObstacleMotion
    from formationkit.scenarios.schema import ObstacleTable

    motion = ObstacleMotion([ObstacleTable(kind="sphere", centre=["sin(t)", "t**2", 2.0], radius=1.0)])
    t = np.array([0.0, 0.7, 2.0])
    c, dc, ddc = motion.at(t)
    np.testing.assert_allclose(c[:, 0], np.column_stack([np.sin(t), t**2, np.full(3, 2.0)]))
    np.testing.assert_allclose(dc[:, 0], np.column_stack([np.cos(t), 2 * t, np.zeros(3)]))
    np.testing.assert_allclose(ddc[:, 0], np.column_stack([-np.sin(t), np.full(3, 2.0), np.zeros(3)]))
    one = motion.at(0.7)
    np.testing.assert_allclose(one[1], dc[1])
