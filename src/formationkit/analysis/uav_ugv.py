"""Metrics of a chapter-2 mission: deployment (task 1) and TVF tracking (task 2), per robot (Table 2.2)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..enums import MissionKind
from ..scenarios.schema import MetricsTable
from ..sim.trajectory import Trajectory
from .run_metrics import Metrics, run_metrics

__all__ = ["RobotMetrics", "evaluate_uav_ugv", "signed_peak", "distance_to_polygon", "time_to_stay_within"]

#: Distance to the desired curve that counts as "on the curve" for ``time_to_curve`` [m] (the 5 cm of
#: chapter 3's ``time_to_curve``).
ON_CURVE = 0.05


def signed_peak(values: np.ndarray) -> float:
    """The value of largest magnitude, with its sign (the "overshoot" rows of Table 2.2)."""
    finite = values[np.isfinite(values)]
    return float(finite[np.argmax(np.abs(finite))]) if finite.size else float("nan")


def distance_to_polygon(points: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    """Distance from every point to a closed polygon, at every time.

    Parameters
    ----------
    points : (T, m, 2) array
        The points (robots' positions) at every time.
    polygon : (T, P, 2) array
        The closed polygon (the recorded desired curve, last vertex joined to the first) at every time.

    Returns
    -------
    (T, m) array
        The Euclidean distance to the nearest segment [m].  On the recorded 96-vertex curve this
        overestimates the distance to the true curve by at most the polygon's sagitta (mm for the
        built-ins' curves).
    """
    a = polygon[:, None, :, :]  # (T, 1, P, 2)
    ab = np.roll(polygon, -1, axis=1)[:, None, :, :] - a
    ap = points[:, :, None, :] - a  # (T, m, P, 2)
    length2 = np.maximum((ab**2).sum(axis=-1), np.finfo(float).tiny)
    s = np.clip((ap * ab).sum(axis=-1) / length2, 0.0, 1.0)
    return np.sqrt(((ap - s[..., None] * ab) ** 2).sum(axis=-1)).min(axis=-1)


def time_to_stay_within(t: np.ndarray, distance: np.ndarray, tol: float) -> float | None:
    """The first time from which ``distance`` stays ``<= tol`` to the end (None if it ends above ``tol``).

    Parameters
    ----------
    t : (T,) array
        Saved times [s].
    distance : (T,) array
        The distance at those times [m].
    tol : float
        The bound [m].
    """
    above = np.flatnonzero(~(distance <= tol))
    if above.size == 0:
        return float(t[0]) if t.size else None
    return float(t[above[-1] + 1]) if above[-1] + 1 < t.size else None


@dataclass(frozen=True)
class RobotMetrics:
    """One robot's numbers.

    ``tvf`` (over task 2): ``mean_abs_ex``, ``mean_abs_ey`` [m] (time averages of the robot-frame
    errors (2.23)), ``ex_overshoot``, ``ey_overshoot`` [m] (signed peaks), ``final_error`` [m].
    ``deployment`` (over task 1): ``ipf_log_slope`` [1/s], the least-squares slope of ``ln |H|`` at
    the robot (the flow (2.22) gives ``-lambda_1`` for the reference particle);
    ``error_before_switch`` [m], ``||(e_x, e_y)||`` against the deployment reference at the last saved time
    before task 2 (the thesis's "almost nil at t = 4.9 s", Fig. 2.14); ``curve_distance_at_switch`` [m], the
    robot's distance to the desired curve then (what the reference jumps by when task 2 starts: it sets
    the first e_x peak of task 2); ``time_to_curve`` [s], the first time from which the robot stays within
    :data:`ON_CURVE` of the desired curve in force (task 1's fixed curve, then the curve carried by the
    leader) to the end of the run (None if it does not).
    """

    id: int
    kind: str
    tvf: dict
    deployment: dict


def evaluate_uav_ugv(trajectory: Trajectory, options: MetricsTable | None = None) -> Metrics:
    """Deployment and tracking metrics of every robot (see :class:`RobotMetrics`).

    Parameters
    ----------
    trajectory : Trajectory
        A chapter-2 run.
    options : MetricsTable, optional
        Unused: a mission's metrics have no options (the signature is :func:`formationkit.evaluate`'s).
    """
    ds = trajectory.dataset
    t = ds["time"].values
    task2 = ds["task"].values == 2
    task1 = ~task2
    e = ds["tracking_error"].values  # (T, N+1, 3)
    H = np.abs(ds["ipf"].values)  # (T, N+1)
    kinds = ds["kind"].values
    distance = distance_to_polygon(ds["pose"].values[:, 1:, :2], ds["curve"].values)  # (T, N)
    last1 = np.flatnonzero(task1)[-1] if task1.any() else None
    robots = []
    for j in range(1, ds.sizes["agent"]):
        ex, ey = e[:, j, 0], e[:, j, 1]
        tvf = {
            "mean_abs_ex": float(np.mean(np.abs(ex[task2]))) if task2.any() else None,
            "mean_abs_ey": float(np.mean(np.abs(ey[task2]))) if task2.any() else None,
            "ex_overshoot": signed_peak(ex[task2]) if task2.any() else None,
            "ey_overshoot": signed_peak(ey[task2]) if task2.any() else None,
            "final_error": float(np.hypot(ex[-1], ey[-1])),
        }
        fit = task1 & (H[:, j] > 0)
        slope = float(np.polyfit(t[fit], np.log(H[fit, j]), 1)[0]) if fit.sum() >= 3 else None
        switched = task2.any() and last1 is not None
        deployment = {
            "ipf_log_slope": slope,
            "error_before_switch": float(np.hypot(ex[last1], ey[last1])) if switched else None,
            "curve_distance_at_switch": float(distance[last1, j - 1]) if switched else None,
            "time_to_curve": time_to_stay_within(t, distance[:, j - 1], ON_CURVE),
        }
        robots.append(RobotMetrics(j, str(kinds[j]), tvf, deployment))

    def worst(key: str, group: str) -> float | None:
        values = [abs(getattr(r, group)[key]) for r in robots if getattr(r, group)[key] is not None]
        return float(max(values)) if values else None

    summary = {
        "t_end": float(t[-1]) if t.size else 0.0,
        "switch_time": float(ds.attrs.get("switch_time", np.nan)),
        "tvf_mean_abs_ex_max": worst("mean_abs_ex", "tvf"),
        "tvf_mean_abs_ey_max": worst("mean_abs_ey", "tvf"),
        "tvf_final_error_max": worst("final_error", "tvf"),
        "deployment_error_before_switch_max": worst("error_before_switch", "deployment"),
        "curve_distance_at_switch_max": worst("curve_distance_at_switch", "deployment"),
        "time_to_curve_max": None
        if any(r.deployment["time_to_curve"] is None for r in robots)
        else worst("time_to_curve", "deployment"),
        "floats_sent_by_leader_step": int(ds.attrs.get("floats_sent_by_leader_step", 0)),
    }
    if "tilt" in ds:  # the leading quadrotor's combined tilt, the thrust axis from the vertical (issue 22)
        summary["leader_peak_combined_tilt_rad"] = float(np.nanmax(ds["tilt"].values[:, 0]))
    return run_metrics(trajectory, MissionKind.UAV_UGV, summary, robots)
