"""Metrics of a chapter-2 mission: deployment (task 1) and TVF tracking (task 2), per robot (Table 2.2)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..enums import MissionKind
from ..scenarios.schema import MetricsTable
from ..sim.trajectory import Trajectory
from .run_metrics import Metrics, run_metrics

__all__ = ["RobotMetrics", "evaluate_uav_ugv", "signed_peak"]


def signed_peak(values: np.ndarray) -> float:
    """The value of largest magnitude, with its sign (the "overshoot" rows of Table 2.2)."""
    finite = values[np.isfinite(values)]
    return float(finite[np.argmax(np.abs(finite))]) if finite.size else float("nan")


@dataclass(frozen=True)
class RobotMetrics:
    """One robot's numbers.

    ``tvf`` (over task 2): ``mean_abs_ex``, ``mean_abs_ey`` [m] (time averages of the robot-frame
    errors (2.23)), ``ex_overshoot``, ``ey_overshoot`` [m] (signed peaks), ``final_error`` [m].
    ``deployment`` (over task 1): ``ipf_log_slope`` [1/s], the least-squares slope of ``ln |H|`` at
    the robot (the flow (2.22) gives ``-lambda_1`` for the reference particle), and
    ``error_at_switch`` [m], ``||(e_x, e_y)||`` when task 2 starts.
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
        at_switch = float(np.hypot(ex[task2][0], ey[task2][0])) if task2.any() else None
        robots.append(RobotMetrics(j, str(kinds[j]), tvf, {"ipf_log_slope": slope, "error_at_switch": at_switch}))

    def worst(key: str, group: str) -> float | None:
        values = [abs(getattr(r, group)[key]) for r in robots if getattr(r, group)[key] is not None]
        return float(max(values)) if values else None

    summary = {
        "t_end": float(t[-1]) if t.size else 0.0,
        "switch_time": float(ds.attrs.get("switch_time", np.nan)),
        "tvf_mean_abs_ex_max": worst("mean_abs_ex", "tvf"),
        "tvf_mean_abs_ey_max": worst("mean_abs_ey", "tvf"),
        "tvf_final_error_max": worst("final_error", "tvf"),
        "deployment_error_at_switch_max": worst("error_at_switch", "deployment"),
        "floats_sent_by_leader_step": int(ds.attrs.get("floats_sent_by_leader_step", 0)),
    }
    if "tilt" in ds:  # the leading quadrotor's combined tilt, the thrust axis from the vertical (issue 22)
        summary["leader_peak_combined_tilt_rad"] = float(np.nanmax(ds["tilt"].values[:, 0]))
    return run_metrics(trajectory, MissionKind.UAV_UGV, summary, robots)
