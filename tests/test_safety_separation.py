"""The separation check (issue 25) against brute force, and what a run reports."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from formationkit.safety.separation import collisions, nearest_vehicles


def _brute(points, radii):
    T, M, _ = points.shape
    dist = np.full((T, M), np.inf)
    pairs = []
    for k in range(T):
        for i in range(M):
            for j in range(M):
                if i == j or not (np.isfinite(points[k, i]).all() and np.isfinite(points[k, j]).all()):
                    continue
                d = np.linalg.norm(points[k, i] - points[k, j])
                dist[k, i] = min(dist[k, i], d)
                if i < j and d < radii[i] + radii[j]:
                    pairs.append((k, i, j))
    return dist, pairs


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    T=st.integers(1, 6),
    M=st.integers(1, 12),
    dim=st.sampled_from([2, 3]),
    spread=st.floats(0.5, 20.0),
    holes=st.booleans(),
)
def test_detector_matches_brute_force(seed, T, M, dim, spread, holes):
    rng = np.random.default_rng(seed)
    points = rng.uniform(-spread, spread, (T, M, dim)) + rng.uniform(-100, 100, (T, 1, dim))  # each time elsewhere
    if holes:
        points[rng.random((T, M)) < 0.2] = np.nan
    radii = rng.uniform(0.05, 2.0, M)
    dist, pairs = _brute(points, radii)
    got, nearest = nearest_vehicles(points)
    np.testing.assert_allclose(got, dist, rtol=1e-12, atol=1e-12)
    finite = np.isfinite(dist)
    k, i = np.nonzero(finite)
    assert np.allclose(np.linalg.norm(points[k, i] - points[k, nearest[k, i]], axis=-1), dist[k, i])
    assert (nearest[~finite] == -1).all()
    found, d = collisions(points, radii)
    assert [tuple(map(int, p)) for p in found] == sorted(pairs)
    for (kk, a, b), dd in zip(found, d):
        assert np.isclose(dd, np.linalg.norm(points[kk, a] - points[kk, b]))


def test_blocks_give_the_same_answer(monkeypatch):
    """Times split over several trees give what one tree gives."""
    import formationkit.safety.separation as sep

    rng = np.random.default_rng(3)
    points = rng.uniform(-3, 3, (40, 9, 3))
    radii = np.full(9, 0.4)
    one = sep.nearest_vehicles(points), sep.collisions(points, radii)
    monkeypatch.setattr(sep, "BLOCK_POINTS", 20)
    monkeypatch.setattr(sep, "OWN_TREE_FROM", 10**9)
    many = sep.nearest_vehicles(points), sep.collisions(points, radii)
    for a, b in zip(one, many):
        for x, y in zip(a, b):
            np.testing.assert_array_equal(x, y)


def test_one_tree_per_time_gives_the_same_answer(monkeypatch):
    import formationkit.safety.separation as sep

    rng = np.random.default_rng(4)
    points = rng.uniform(-3, 3, (12, 30, 2))
    points[rng.random((12, 30)) < 0.1] = np.nan
    radii = rng.uniform(0.1, 0.5, 30)
    lifted = sep.nearest_vehicles(points), sep.collisions(points, radii)
    monkeypatch.setattr(sep, "OWN_TREE_FROM", 1)
    own = sep.nearest_vehicles(points), sep.collisions(points, radii)
    for a, b in zip(lifted, own):
        for x, y in zip(a, b):
            np.testing.assert_array_equal(x, y)


def test_bad_obstacles_and_radii_are_named():
    import pytest

    from formationkit.errors import ModelError, ScenarioError
    from formationkit.plants.holonomic import build_holonomic_plant
    from formationkit.scenarios.schema import ObstacleTable

    with pytest.raises(ValueError, match="centre"):
        ObstacleTable(kind="sphere", centre=["x + 1", 0, 0], radius=1.0)  # x is not t
    with pytest.raises(ValueError):
        ObstacleTable(kind="sphere", centre=[0, 0], radius=1.0)
    with pytest.raises(ModelError, match="collision_radius = -1"):
        build_holonomic_plant({"collision_radius": -1}, None)
    assert build_holonomic_plant({"collision_radius": 0.3}, None).collision_radius == 0.3
    assert issubclass(ScenarioError, ValueError)


def test_default_collision_radii_follow_the_vehicles():
    from formationkit.plants.registry import PlantContext, plant_entry
    from formationkit.plants.unicycle import build_unicycle_plant

    quad = plant_entry("quadrotor", where="kind").build({"altitude": 1.0}, PlantContext(dt=0.001))
    assert quad.collision_radius == 1.5 * quad.quadrotor.params.arm
    bigger = plant_entry("quadrotor", where="kind").build({"altitude": 1.0, "arm": 0.4}, PlantContext(dt=0.001))
    assert bigger.collision_radius == 1.5 * 0.4
    given = plant_entry("quadrotor", where="kind").build(
        {"altitude": 1.0, "collision_radius": 0.9}, PlantContext(dt=0.001)
    )
    assert given.collision_radius == 0.9
    robot = build_unicycle_plant({}, None)
    p = robot.model.params
    assert robot.collision_radius == p.half_track + abs(p.offset)
    omni = build_unicycle_plant({"omni": {"wheel_radius": 0.04, "centre_distance": 0.13}}, None)
    assert omni.collision_radius == 0.13 + 0.04 + abs(omni.model.params.offset)
