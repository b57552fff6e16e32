"""Where a run's vehicles are and how close they come: the Dataset's separation variables and the metrics.

Positions come from the plants' declared ``position`` signal (quadrotors, unicycles and Robotinos,
holonomic robots; chapter 2's leader among them).  Linear agents (4.4) declare none: their output
``y_i = C x_i`` is taken as their position [m] only when the scenario has a ``[safety]`` table (which says
so) and ``q <= 3`` (padded with zeros to X, Y, Z); without it their outputs have no known units and they
are not checked.  Nodes without a collision radius (a virtual leader, chapter 3's curve centre) are no
vehicles and take no part.

The Dataset gets ``collision_radius (agent)`` and ``min_distance (time, agent)``, the distance to the
nearest other vehicle (:func:`~formationkit.safety.separation.nearest_vehicles`); ``metrics.json``'s
summary gets ``min_separation``, ``min_separation_final``, ``first_collision`` and ``collision_intervals``
(:func:`separation_summary`), and a run with a collision is degraded.
"""

from __future__ import annotations

import numpy as np

from ..plants.kinds import LINEAR
from .obstacles import ObstacleMotion
from .separation import collisions, nearest_vehicles

__all__ = [
    "filter_summary",
    "node_radii",
    "vehicle_positions",
    "separation_variables",
    "separation_summary",
    "collision_reason",
]


def node_radii(runtime) -> np.ndarray:
    """Every node's collision radius [m], ``(N+1,)``; NaN for nodes that take no part (see the module docstring).

    Parameters
    ----------
    runtime : Runtime
        The run's runtime (its groups' plants and the scenario's ``[safety]`` table).
    """
    safety = runtime.plan.scenario.safety
    radii = np.full(runtime.n_nodes, np.nan)
    for b in runtime.blocks:
        r = getattr(b.plant, "collision_radius", None)
        if b.group.kind == LINEAR:
            q = b.plant.model.q
            r = safety.linear_radius if safety is not None and q <= 3 else None
        if r is not None:
            radii[b.nodes] = float(r)
    return radii


def vehicle_positions(position, y, radii: np.ndarray, kinds, least: int = 2) -> np.ndarray | None:
    """``(T, N+1, 3)`` positions [m] of the nodes with a radius (NaN elsewhere), or None when fewer than ``least``.

    Parameters
    ----------
    position : numpy.ndarray or None
        The ``position`` signal ``(T, N+1, 3)`` (NaN for nodes without it), if any plant declares it.
    y : numpy.ndarray or None
        Chapter 4's outputs ``(T, N+1, q)``, read for linear nodes with a radius.
    radii : numpy.ndarray
        ``(N+1,)`` collision radii (:func:`node_radii`).
    kinds : array of str
        ``(N+1,)`` every node's vehicle kind.
    least : int, optional
        The fewest vehicles worth a result (2 for separations).
    """
    has = np.isfinite(radii)
    if has.sum() < least:
        return None
    T = (position if position is not None else y).shape[0]
    out = np.full((T, radii.size, 3), np.nan)
    if position is not None:
        out[:] = position
    linear = has & (np.asarray(kinds) == LINEAR)
    if linear.any() and y is not None:
        q = y.shape[2]
        out[:, linear] = 0.0
        out[:, linear, :q] = y[:, linear]
    out[:, ~has] = np.nan
    return out


def separation_variables(runtime, data: dict, kinds, times: np.ndarray) -> dict:
    """``collision_radius``, ``min_distance`` and with obstacles ``obstacle_clearance`` for a run's Dataset
    (empty without two vehicles, or one and an obstacle).

    Parameters
    ----------
    runtime : Runtime
        The run's runtime.
    data : dict
        The Dataset's variables so far (``{name: (dims, values, attrs)}``): ``position``, ``y``.
    kinds : array of str
        ``(N+1,)`` every node's vehicle kind.
    times : numpy.ndarray
        ``(T,)`` the saved times [s] (where moving obstacles are).
    """
    radii = node_radii(runtime)
    safety = runtime.plan.scenario.safety
    # a scenario that asks for safety (a [safety] table, or obstacles) is degraded by a collision
    degrade = safety.collisions == "degrade" if safety is not None else bool(runtime.plan.scenario.obstacles)
    obstacles_given = bool(runtime.plan.scenario.obstacles)
    pos = vehicle_positions(_values(data, "position"), _values(data, "y"), radii, kinds, 1 if obstacles_given else 2)
    if pos is None:
        return {}
    obstacles = runtime.plan.scenario.obstacles or ()
    extra = {}
    if obstacles:
        extra["obstacle_clearance"] = (
            ("time", "agent"),
            obstacle_clearance(pos, radii, obstacles, times),
            {"long_name": "gap between the vehicle's sphere and the nearest obstacle (negative: inside)", "units": "m"},
        )
    distance, _ = nearest_vehicles(pos)
    distance[:, ~np.isfinite(radii)] = np.nan
    return extra | {
        "collision_radius": (
            ("agent",),
            radii,
            {
                "long_name": "radius of the sphere about the position that encloses the vehicle (NaN: no vehicle)",
                "units": "m",
                "fk_collisions": "degrade" if degrade else "report",
            },
        ),
        "min_distance": (
            ("time", "agent"),
            np.where(np.isinf(distance), np.nan, distance),
            {"long_name": "distance to the nearest other vehicle (centres)", "units": "m"},
        ),
    }


def _values(data: dict, name: str):
    entry = data.get(name)
    return None if entry is None else np.asarray(entry[1], dtype=float)


def separation_summary(ds) -> dict:
    """``min_separation`` (its minimum over time and vehicles) and ``min_separation_final`` [m], the
    ``first_collision`` (``{time, agents, distance, threshold}`` or None) and ``collision_intervals`` (maximal
    runs of consecutive saved times with some pair closer than its radii's sum) of a run's Dataset, and
    ``collisions_degrade`` (whether a collision degrades the run: ``[safety] collisions``); empty when it has
    no ``min_distance``.

    Parameters
    ----------
    ds : xarray.Dataset
        A run's record.
    """
    if "min_distance" not in ds:
        return {}
    radii = ds["collision_radius"].values
    y = ds["y"].values if "y" in ds else None
    position = ds["position"].values if "position" in ds else None
    pos = vehicle_positions(position, y, radii, ds["kind"].values)
    d = ds["min_distance"].values
    finite = np.isfinite(d)
    out: dict = {
        "min_separation": float(d[finite].min()) if finite.any() else np.inf,  # inf: no two vehicles
        "min_separation_final": float(np.nanmin(d[-1])) if finite[-1].any() else np.inf,
    }
    pairs, dist = collisions(pos, np.nan_to_num(radii, nan=0.0))
    t = ds["time"].values
    if pairs.shape[0]:
        k, i, j = (int(v) for v in pairs[0])
        out["first_collision"] = {
            "time": float(t[k]),
            "agents": [i, j],
            "distance": float(dist[0]),
            "threshold": float(radii[i] + radii[j]),
        }
        steps = np.unique(pairs[:, 0])
        out["collision_intervals"] = int(1 + np.count_nonzero(np.diff(steps) > 1))
    else:
        out["first_collision"] = None
        out["collision_intervals"] = 0
    out["collisions_degrade"] = ds["collision_radius"].attrs.get("fk_collisions") == "degrade"
    return out


def collision_reason(summary: dict) -> str | None:
    """The degraded reason of a run whose vehicles collided (None: they did not).

    Only where the scenario has a ``[safety]`` table with ``collisions = "degrade"`` (its default) or, without
    one, obstacles; otherwise collisions are reported in the summary only.

    Parameters
    ----------
    summary : dict
        The run's summary (:func:`separation_summary`'s entries).
    """
    first = summary.get("first_collision")
    if not first or not summary.get("collisions_degrade"):
        return None
    i, j = first["agents"]
    return (
        f"vehicles {i} and {j} collided at t = {first['time']:g} s ({first['distance']:.3g} m apart, less than "
        f"their radii's sum {first['threshold']:.3g} m); {summary['collision_intervals']} collision interval(s) "
        "(summary.first_collision)"
    )


def filter_summary(ds) -> dict:
    """What the safety filter did (``safety_correction``, :mod:`formationkit.safety.cbf`): ``safety_correction_max``
    (the largest ``|u_i - u_hat_i|`` over followers and saved times) and ``safety_active_fraction`` (the
    fraction of follower-samples it changed); empty without a filter.

    Parameters
    ----------
    ds : xarray.Dataset
        A run's record.
    """
    if "safety_correction" not in ds:
        return {}
    norm = np.linalg.norm(ds["safety_correction"].values[:, 1:], axis=-1)
    if norm.size == 0:
        return {}
    return {"safety_correction_max": float(norm.max()), "safety_active_fraction": float(np.mean(norm > 0))}


def obstacle_clearance(points: np.ndarray, radii: np.ndarray, obstacles, times: np.ndarray) -> np.ndarray:
    """``(T, M)``: every vehicle's gap [m] to the nearest obstacle's surface, its own radius taken off.

    A sphere's surface is ``|p - c(t)| = R``; a vertical cylinder's ``|(p - c(t))_XY| = R`` (every Z).  NaN
    for absent vehicles.

    Parameters
    ----------
    points : numpy.ndarray
        ``(T, M, 3)`` positions [m].
    radii : numpy.ndarray
        ``(M,)`` collision radii [m] (NaN: no vehicle).
    obstacles : sequence of ObstacleTable
        ``kind``, ``centre`` (numbers or expressions in ``t``), ``radius``.
    times : numpy.ndarray
        ``(T,)`` the times of ``points`` [s].
    """
    motion = ObstacleMotion(obstacles)
    centres = motion.at(np.asarray(times, dtype=float))[0]  # (T, K, 3)
    gap = np.full(points.shape[:2], np.inf)
    for k in range(len(motion)):
        d = points - centres[:, k][:, None, :]
        if motion.cylinder[k]:
            d = d[..., :2]
        gap = np.fmin(gap, np.linalg.norm(d, axis=-1) - motion.radii[k])
    out = gap - radii
    out[~np.isfinite(points).all(axis=-1)] = np.nan
    return out


def obstacle_summary(ds) -> dict:
    """``min_obstacle_clearance`` [m], ``first_obstacle_contact`` (``{time, agent, clearance}`` or None) and
    ``obstacle_contact_intervals`` of a run's Dataset; empty without obstacles.

    Parameters
    ----------
    ds : xarray.Dataset
        A run's record.
    """
    if "obstacle_clearance" not in ds:
        return {}
    g = ds["obstacle_clearance"].values
    finite = np.isfinite(g)
    out: dict = {"min_obstacle_clearance": float(g[finite].min()) if finite.any() else None}
    hit = np.where(finite, g, np.inf) < 0
    steps = np.flatnonzero(hit.any(axis=1))
    if steps.size:
        k = int(steps[0])
        i = int(np.argmin(np.where(hit[k], g[k], np.inf)))
        out["first_obstacle_contact"] = {"time": float(ds["time"].values[k]), "agent": i, "clearance": float(g[k, i])}
        out["obstacle_contact_intervals"] = int(1 + np.count_nonzero(np.diff(steps) > 1))
    else:
        out["first_obstacle_contact"] = None
        out["obstacle_contact_intervals"] = 0
    return out


def obstacle_reason(summary: dict) -> str | None:
    """The degraded reason of a run whose vehicles touched an obstacle (None: none did, or collisions are
    only reported: ``[safety] collisions = "report"``).

    Parameters
    ----------
    summary : dict
        The run's summary (:func:`obstacle_summary`'s and :func:`separation_summary`'s entries).
    """
    first = summary.get("first_obstacle_contact")
    if not first or summary.get("collisions_degrade") is False:
        return None
    return (
        f"vehicle {first['agent']} entered an obstacle at t = {first['time']:g} s (clearance {first['clearance']:.3g} m); "
        f"{summary['obstacle_contact_intervals']} contact interval(s) (summary.first_obstacle_contact)"
    )
