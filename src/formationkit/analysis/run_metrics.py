"""What every run's metrics share: one :class:`Metrics` type, the plants' declared summaries, degradation.

Each mission computes its own summary entries and per-follower numbers (:mod:`formationkit.analysis.metrics`
for chapter 4, :mod:`~formationkit.analysis.uav_ugv` for chapter 2, :mod:`~formationkit.analysis.space` for
chapter 3); :func:`run_metrics` adds what the plants declare and why a finished run was degraded, the same
for all of them.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import asdict, dataclass

import numpy as np
import xarray as xr

from ..enums import MissionKind
from ..plants.base import Reduction, Summary, declared_signals
from ..safety.monitor import collision_reason, filter_summary, obstacle_reason, obstacle_summary, separation_summary
from ..sim.trajectory import Trajectory

__all__ = [
    "Metrics",
    "run_metrics",
    "declared_summaries",
    "degradation",
    "MIN_DELIVERED_FRACTION",
    "MAX_SATURATION_FRACTION",
]

#: A finished run is ``degraded`` when its network delivered less than this fraction of the link-steps.
MIN_DELIVERED_FRACTION = 0.5
#: ... or when some follower had a saturated rotor for more than this fraction of the run.
MAX_SATURATION_FRACTION = 0.1


def _spans(seconds: float) -> str:
    return f"{seconds:.3g} s"


def degradation(status: dict, summary: dict, network: dict | None) -> tuple[str, ...]:
    """Why a run that finished was nevertheless degraded (empty: it was not).

    A finished run is degraded when

    * its network had no directed spanning tree rooted at the leader for a while
      (Assumption 4.17 failed on an interval: the cut-off followers cannot track, Theorem 4.19
      does not apply there);
    * the network delivered less than :data:`MIN_DELIVERED_FRACTION` of its link-steps
      (``network.delivered_fraction``), or nothing at all, or some followers never heard the
      leader through links that delivered (``network.cut_off_by_loss``);
    * some follower had a saturated rotor (``rotor_saturation_time``) for more than
      :data:`MAX_SATURATION_FRACTION` of the run: the feedback linearization (4.76) behind
      the protocol's double integrator did not hold;
    * two vehicles collided (``first_collision``: closer than their collision radii's sum at a saved time,
      :func:`formationkit.safety.monitor.separation_summary`), or one entered an obstacle
      (``first_obstacle_contact``), where the scenario asks for safety (``[safety]`` or ``[[obstacles]]``).

    Parameters
    ----------
    status : dict
        The engine's status (``RunStatus.to_dict()``); only ``"finished"`` runs can be degraded.
    summary : dict
        The run's summary metrics (``t_end``, optional ``rotor_saturation_time``).
    network : dict or None
        ``metrics.json["network"]`` (:func:`formationkit.network.accounting.network_report`).

    Returns
    -------
    tuple of str
        One sentence per reason, each naming the metric and its value.
    """
    if status.get("status") != "finished":
        return ()
    reasons = []
    t_end = float(summary.get("t_end") or 0.0)
    if network:
        intervals = network.get("no_spanning_tree_intervals") or []
        if intervals:
            total = sum((t_end if iv.get("end") is None else min(iv["end"], t_end)) - iv["start"] for iv in intervals)
            shown = "; ".join(
                f"{iv['start']:g}-{'end' if iv.get('end') is None else format(iv['end'], 'g')} s "
                f"(cut off: {', '.join(map(str, iv.get('cut_off', [])))})"
                for iv in intervals[:5]
            )
            more = f"; {len(intervals) - 5} more" if len(intervals) > 5 else ""
            reasons.append(
                f"the network had no spanning tree rooted at the leader for {_spans(total)} of "
                f"{_spans(t_end)} (Assumption 4.17): {shown}{more} "
                "(network.no_spanning_tree_intervals)"
            )
        delivered = network.get("delivered_fraction")
        if delivered is not None and delivered == 0.0:
            reasons.append("the network delivered no message at all (network.delivered_fraction = 0)")
        elif delivered is not None and delivered < MIN_DELIVERED_FRACTION:
            reasons.append(
                f"the network delivered {100 * delivered:.1f} % of its messages, less than "
                f"{100 * MIN_DELIVERED_FRACTION:.0f} % (network.delivered_fraction)"
            )
        cut = network.get("cut_off_by_loss") or []
        if cut and delivered != 0.0:
            reasons.append(
                f"followers {', '.join(map(str, cut))} never heard the leader through the links that "
                "delivered (network.cut_off_by_loss)"
            )
    saturated = summary.get("rotor_saturation_time")
    if saturated is not None and t_end > 0 and saturated > MAX_SATURATION_FRACTION * t_end:
        reasons.append(
            f"a follower's rotors were saturated for {_spans(saturated)} of {_spans(t_end)}, more than "
            f"{100 * MAX_SATURATION_FRACTION:.0f} % of the run (summary.rotor_saturation_time): the "
            "feedback linearization (4.76) did not hold"
        )
    for reason in (collision_reason(summary), obstacle_reason(summary)):
        if reason is not None:
            reasons.append(reason)
    return tuple(reasons)


@dataclass(frozen=True)
class Metrics:
    """Summary of a run of any mission; ``to_dict()`` is ``metrics.json``.

    Attributes
    ----------
    mission : MissionKind
        What the run flew; it picks the followers' metrics and the summary's own entries.
    status : dict
        The engine's outcome (``RunStatus.to_dict()``: ``finished`` or ``diverged``, with time,
        agent and message).
    summary : dict
        Team-wide metrics: ``t_end`` [s], the mission's own (chapter 4: the final, mean and maximum output
        and state errors, settling, coupling weights, effort, exchanged floats, ``chattering_index``;
        chapter 2: deployment and tracking; chapter 3: distances to the curve, separations) and the
        metrics the plants declare with their signals (:func:`declared_summaries`).
    followers : tuple
        One per follower, in node order ``1..N``: the mission's per-follower dataclass
        (:class:`~formationkit.analysis.metrics.FollowerMetrics`,
        :class:`~formationkit.analysis.uav_ugv.RobotMetrics`, :class:`~formationkit.analysis.space.AgentMetrics`).
    network : dict or None
        The network report (:func:`formationkit.network.accounting.network_report`,
        ``Trajectory.network``); None when the scenario has no ``[network]`` table.
    degraded : tuple of str
        Why a finished run was degraded (:func:`degradation`); ``metrics.json["status"]`` is
        ``"degraded"`` when it is not empty.
    """

    mission: MissionKind
    status: dict
    summary: dict
    followers: tuple
    network: dict | None = None
    degraded: tuple[str, ...] = ()

    @property
    def outcome(self) -> str:
        """``finished``, ``degraded`` or ``diverged``: ``metrics.json["status"]``."""
        return "degraded" if self.degraded else self.status["status"]

    def to_dict(self) -> dict:
        """``metrics.json``: ``mission``, ``status`` (:attr:`outcome`), ``status_detail``, ``summary`` and ``followers``.

        ``degraded_reasons`` is added when the run was degraded and ``network`` when there is a
        network report.
        """
        out = {
            "mission": self.mission.value,
            "status": self.outcome,
            "status_detail": self.status,
            "summary": self.summary,
            "followers": [asdict(f) for f in self.followers],
        }
        if self.degraded:
            out["degraded_reasons"] = list(self.degraded)
        if self.network is not None:
            out["network"] = self.network
        return out


def _reduce(values: np.ndarray, t: np.ndarray, summary: Summary) -> float:
    """One declared metric of a signal ``values (time, agent[, component])`` over the followers."""
    v = values[:, 1:]
    if v.ndim == 2:
        v = v[:, :, None]
    if summary.components is not None:
        v = v[:, :, list(summary.components)]
    if summary.reduction is Reduction.PEAK_ABS:
        return float(np.nanmax(np.abs(v)))
    if summary.reduction is Reduction.FINAL_ABS_MAX:
        return float(np.nanmax(np.abs(v[-1])))
    step = float(np.median(np.diff(t))) if t.size > 1 else 0.0
    active = np.nan_to_num(v, nan=0.0).max(axis=2) > 0  # (time, follower)
    return float((active.sum(axis=0) * step).max())


def declared_summaries(ds: xr.Dataset) -> dict[str, float]:
    """The summary metrics the plants declare with their signals (:class:`~formationkit.plants.base.Summary`).

    For quadrotors ``peak_tilt_rad`` (max |roll|, |pitch|), ``peak_combined_tilt_rad`` (the largest angle between
    a thrust axis and the vertical, which ``max_tilt`` bounds), ``rotor_saturation_time`` (the longest time any
    follower had a saturated rotor, integrated on the save grid) and the final altitude and attitude errors.
    Followers whose plant lacks a signal do not count; a signal no follower has (chapter 2's leader's) gives none.

    Parameters
    ----------
    ds : xarray.Dataset
        A run's record.

    Returns
    -------
    dict
        ``{name: value}`` in the order the signals are declared.
    """
    t = ds["time"].values
    out: dict[str, float] = {}
    for signal in declared_signals(ds.data_vars):
        values = ds[signal.name].values
        if not signal.summaries or not np.isfinite(values[:, 1:]).any():
            continue
        for declared in signal.summaries:
            out[declared.name] = _reduce(values, t, declared)
    return out


def run_metrics(trajectory: Trajectory, mission: MissionKind, summary: dict, followers: Iterable) -> Metrics:
    """A mission's own numbers completed with what every run has: declared summaries and degradation.

    Parameters
    ----------
    trajectory : Trajectory
        The run.
    mission : MissionKind
        What it flew.
    summary : dict
        The mission's summary entries (``t_end`` first); the declared summaries are added after them.
    followers : iterable
        The mission's per-follower metrics, in node order.

    Returns
    -------
    Metrics
    """
    ds = trajectory.dataset
    summary = summary | separation_summary(ds) | obstacle_summary(ds) | filter_summary(ds) | declared_summaries(ds)
    status = trajectory.status.to_dict()
    return Metrics(
        mission=mission,
        status=status,
        summary=summary,
        followers=tuple(followers),
        network=trajectory.network,
        degraded=degradation(status, summary, trajectory.network),
    )
