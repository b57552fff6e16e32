"""Metrics of a chapter-3 deployment: distances to the curve and its plane, arrival times.

The separations (``min_separation``, ``min_separation_final``, collisions) are every chapter's
(:func:`formationkit.safety.monitor.separation_summary`, added by :func:`run_metrics`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..enums import MissionKind
from ..scenarios.schema import MetricsTable
from ..sim.trajectory import Trajectory
from .run_metrics import Metrics, run_metrics

__all__ = ["AgentMetrics", "evaluate_space"]

#: Within this distance of the curve [m] an agent counts as on it (``time_to_curve``).
ON_CURVE = 0.05


@dataclass(frozen=True)
class AgentMetrics:
    """One robot: ``distance_to_curve_final`` [m] (Euclidean, not |H|), ``plane_distance_final`` [m],
    ``time_to_curve`` [s] (first time within :data:`ON_CURVE` of the curve for good; None if never), and for
    quadrotors ``position_error_final`` [m] and ``attitude_error_final`` [rad]."""

    id: int
    kind: str
    distance_to_curve_final: float
    plane_distance_final: float
    time_to_curve: float | None
    position_error_final: float | None
    attitude_error_final: float | None


def _settled(t: np.ndarray, d: np.ndarray, band: float) -> float | None:
    outside = np.flatnonzero(~(d <= band))
    if outside.size == 0:
        return float(t[0])
    return None if outside[-1] == t.size - 1 else float(t[outside[-1] + 1])


def evaluate_space(trajectory: Trajectory, options: MetricsTable | None = None) -> Metrics:
    """Distances to the curve and to its plane, separations and settling of every robot of a chapter-3 run.

    Parameters
    ----------
    trajectory : Trajectory
        A chapter-3 run.
    options : MetricsTable, optional
        Unused: a mission's metrics have no options (the signature is :func:`formationkit.evaluate`'s).
    """
    ds = trajectory.dataset
    t = ds["time"].values
    dist = ds["distance_to_curve"].values[:, 1:]
    plane = ds["plane_distance"].values[:, 1:]
    pos = ds["position"].values[:, 1:, :]
    ref = ds["reference"].values[:, 1:, :]
    att_err = ds["attitude_error"].values[:, 1:, :] if "attitude_error" in ds else None
    kinds = ds["kind"].values[1:]
    agents = []
    for j in range(dist.shape[1]):
        agents.append(
            AgentMetrics(
                id=j + 1,
                kind=str(kinds[j]),
                distance_to_curve_final=float(dist[-1, j]),
                plane_distance_final=float(plane[-1, j]),
                time_to_curve=_settled(t, dist[:, j], ON_CURVE),
                position_error_final=None if att_err is None else float(np.linalg.norm(ref[-1, j] - pos[-1, j])),
                attitude_error_final=None if att_err is None else float(np.abs(att_err[-1, j]).max()),
            )
        )
    coordination = np.linalg.norm(ds["u_coordination"].values[:, 1:, :], axis=-1)
    arrive = [a.time_to_curve for a in agents]
    summary = {
        "t_end": float(t[-1]) if t.size else 0.0,
        "distance_to_curve_final_max": float(dist[-1].max()),
        "plane_distance_final_max": float(np.abs(plane[-1]).max()),
        "time_to_curve_max": None if any(a is None for a in arrive) else float(max(arrive)),
        "min_separation": np.inf,  # a lone robot's; with two or more, run_metrics gives every chapter's
        "min_separation_final": np.inf,
        "coordination_active_fraction": float(np.mean(coordination > 0)),
        "floats_sent_per_agent_step": int(ds.attrs.get("floats_sent_per_agent_step", 0)),
    }
    return run_metrics(trajectory, MissionKind.SPACE_CURVE, summary, agents)
