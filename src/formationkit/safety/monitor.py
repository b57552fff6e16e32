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


def vehicle_positions(position, y, radii: np.ndarray, kinds) -> np.ndarray | None:
    """``(T, N+1, 3)`` positions [m] of the nodes with a radius (NaN elsewhere), or None when fewer than two.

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
    """
    has = np.isfinite(radii)
    if has.sum() < 2:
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


def separation_variables(runtime, data: dict, kinds) -> dict:
    """``collision_radius`` and ``min_distance`` for a run's Dataset (empty without two vehicles).

    Parameters
    ----------
    runtime : Runtime
        The run's runtime.
    data : dict
        The Dataset's variables so far (``{name: (dims, values, attrs)}``): ``position``, ``y``.
    kinds : array of str
        ``(N+1,)`` every node's vehicle kind.
    """
    radii = node_radii(runtime)
    safety = runtime.plan.scenario.safety
    degrade = safety is not None and safety.collisions == "degrade"
    pos = vehicle_positions(_values(data, "position"), _values(data, "y"), radii, kinds)
    if pos is None:
        return {}
    distance, _ = nearest_vehicles(pos)
    distance[:, ~np.isfinite(radii)] = np.nan
    return {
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
        "min_separation": float(d[finite].min()) if finite.any() else None,
        "min_separation_final": float(np.nanmin(d[-1])) if finite[-1].any() else None,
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

    Only where the scenario's ``[safety] collisions = "degrade"`` (the default of a ``[safety]`` table):
    without the table, or with ``"report"``, collisions are reported in the summary only.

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
