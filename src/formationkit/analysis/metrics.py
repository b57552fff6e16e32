"""``evaluate(trajectory) -> Metrics``: numbers only (figures live in :mod:`formationkit.viz`)."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import xarray as xr

from ..plants.base import Reduction, Summary, declared_signals
from ..scenarios.schema import MetricsOptions
from ..sim.trajectory import Trajectory
from .mission import MissionMetrics, evaluate_mission
from .space import SpaceMetrics, evaluate_space

__all__ = [
    "FollowerMetrics",
    "Metrics",
    "evaluate",
    "settling_time",
    "chattering_index",
    "degradation",
    "MIN_DELIVERED_FRACTION",
    "MAX_SATURATION_FRACTION",
]

#: A finished run is ``degraded`` when its network delivered less than this fraction of the link-steps.
MIN_DELIVERED_FRACTION = 0.5
#: ... or when some follower had a saturated rotor for more than this fraction of the run.
MAX_SATURATION_FRACTION = 0.1


def chattering_index(t: np.ndarray, u: np.ndarray, window: float = 0.2, span: float = 1.0) -> float:
    """High-frequency activity of the inputs: total variation per second of ``u - smooth(u)``.

    ``smooth`` is a moving average over ``window`` seconds, so slow motion counts
    little and switching at the step rate (chattering) counts fully.  The rate
    is computed over consecutive ``span``-second intervals and the median is
    taken, so the few intervals of initial convergence and formation switches
    (steps in ``u``, not chattering) do not dominate.  Mean over followers;
    ``u`` is ``(T, N, p)``.
    """
    if t.size < 3:
        return 0.0
    from scipy.ndimage import uniform_filter1d

    step = float(np.median(np.diff(t)))
    width = max(3, round(window / step) | 1)
    residual = u - uniform_filter1d(u, size=width, axis=0, mode="nearest")
    tv = np.linalg.norm(np.diff(residual, axis=0), axis=-1)  # (T-1, N)
    bins = np.floor((t[1:] - t[0]) / span).astype(int)
    sums = np.zeros((bins.max() + 1, tv.shape[1]))
    np.add.at(sums, bins, tv)
    widths = np.bincount(bins) * step
    rates = sums[widths > 0] / widths[widths > 0, None]
    return float(np.median(rates, axis=0).mean())


def settling_time(t: np.ndarray, error: np.ndarray, band: float) -> float | None:
    """First time after which ``error`` stays within ``band`` for good; None if it never settles.

    Parameters
    ----------
    t : (T,) array
    error : (T,) array of non-negative errors
    band : float
    """
    outside = np.flatnonzero(~(error <= band))
    if outside.size == 0:
        return float(t[0])
    last = outside[-1]
    return None if last == t.size - 1 else float(t[last + 1])


@dataclass(frozen=True)
class FollowerMetrics:
    """Per-follower tracking metrics (Definition 4.10, (4.13)).

    Errors are Euclidean norms: output error ``||y_i - y_0 - C h_i||`` and
    state error ``||x_i - x_0 - h_i||``.
    """

    id: int
    kind: str
    output_error_final: float
    output_error_max: float
    output_error_mean: float
    output_error_rms: float
    state_error_final: float
    state_error_max: float
    settling_time: float | None
    coupling_final: float | None
    control_effort: float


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
      the protocol's double integrator did not hold.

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
    return tuple(reasons)


@dataclass(frozen=True)
class Metrics:
    """Summary of a run; ``to_dict()`` is ``metrics.json``.

    Attributes
    ----------
    status : dict
        The engine's outcome (``RunStatus.to_dict()``: ``finished`` or ``diverged``, with time,
        agent and message).
    summary : dict
        Team-wide metrics: ``t_end`` [s], the final, mean and maximum output and state errors,
        ``settling_band`` and ``settling_time_max`` [s], coupling weights, ``control_effort_total``,
        exchanged floats per agent and step, ``chattering_index`` and the metrics the plants declare.
    followers : tuple of FollowerMetrics
        One per follower, in node order ``1..N``.
    network : dict or None
        The network report (:func:`formationkit.network.accounting.network_report`,
        ``Trajectory.network``); None when the scenario has no ``[network]`` table.
    degraded : tuple of str
        Why a finished run was degraded (:func:`degradation`); ``metrics.json["status"]`` is
        ``"degraded"`` when it is not empty.
    """

    status: dict
    summary: dict
    followers: tuple[FollowerMetrics, ...]
    network: dict | None = None
    degraded: tuple[str, ...] = ()

    @property
    def outcome(self) -> str:
        """``finished``, ``degraded`` or ``diverged``: ``metrics.json["status"]``."""
        return "degraded" if self.degraded else self.status["status"]

    def to_dict(self) -> dict:
        """``metrics.json``: ``status`` (:attr:`outcome`), ``status_detail``, ``summary`` and ``followers``.

        ``degraded_reasons`` is added when the run was degraded and ``network`` when there is a
        network report.
        """
        out = {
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


def _trapezoid(values: np.ndarray, t: np.ndarray) -> np.ndarray:
    if t.size < 2:
        return np.zeros(values.shape[1:])
    return np.trapezoid(values, t, axis=0)


def _coupling(ds: xr.Dataset, t: np.ndarray, rtol: float, finished: bool) -> tuple[np.ndarray | None, bool | None]:
    """Final coupling weights per follower and whether they settled.

    Settled: the run finished and, over the last 10 % of it (at least three
    samples), no weight changes by more than ``rtol`` relative to its final
    value.  For edge weights, the follower's value is the mean over its in-edges.
    """
    if "c" in ds:
        c = ds["c"].values[:, 1:]
    elif "c_edge" in ds:
        tgt = ds["edge_target"].values
        N = ds.sizes["agent"] - 1
        counts = np.bincount(tgt - 1, minlength=N)
        ce = ds["c_edge"].values
        c = np.stack([np.bincount(tgt - 1, weights=row, minlength=N) for row in ce]) / np.maximum(counts, 1)
    else:
        return None, None
    tail = t >= t[-1] - 0.1 * (t[-1] - t[0])
    if tail.sum() < 3 or not finished:
        return c[-1], False
    window = c[tail]
    change = (window.max(axis=0) - window.min(axis=0)) / np.maximum(np.abs(c[-1]), 1e-12)
    return c[-1], bool(np.all(change <= rtol))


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


def evaluate(trajectory: Trajectory, options: MetricsOptions | None = None) -> Metrics | MissionMetrics | SpaceMetrics:
    """Tracking errors, settling, coupling weights, effort and exchanged floats of a run.

    ``summary.chattering_index`` (:func:`chattering_index`) measures the
    high-frequency activity of the followers' inputs at the save interval: the
    discontinuous switching of (4.56) raises it, a boundary layer lowers it.
    The summary adds the metrics the plants declare with their signals
    (:class:`~formationkit.plants.base.Summary`): for quadrotors ``peak_tilt_rad``
    (max |roll|, |pitch|), ``rotor_saturation_time`` (the longest time any follower
    had a saturated rotor, integrated on the step grid: never more than the run) and the final altitude and
    attitude errors.  Followers whose plant lacks a signal do not count.

    A run that finished but lost its spanning tree, most of its messages or its rotors'
    authority is ``degraded`` (:func:`degradation`; ``Metrics.degraded`` holds the reasons).

    Parameters
    ----------
    trajectory : Trajectory
        The run (:func:`formationkit.simulate`).
    options : MetricsOptions, optional
        The scenario's ``[metrics]`` table: ``settling_band`` [m] and ``coupling_rtol``; the
        defaults when None.  Unused for the missions of chapters 2 and 3.

    Returns
    -------
    Metrics or MissionMetrics or SpaceMetrics
        :class:`Metrics` for chapter 4; a run with a ``mission`` attribute gives
        :class:`~formationkit.analysis.space.SpaceMetrics` (``space-curve``, chapter 3) or
        :class:`~formationkit.analysis.mission.MissionMetrics` (chapter 2).
    """
    ds = trajectory.dataset
    if ds.attrs.get("mission") == "space-curve":  # chapter 3: distances to the curve, separations
        return evaluate_space(trajectory)
    if ds.attrs.get("mission"):  # chapter 2: deployment and TVF tracking metrics
        return evaluate_mission(trajectory)
    options = options or MetricsOptions()
    t = ds["time"].values
    ey = np.linalg.norm(ds["output_error"].values[:, 1:, :], axis=-1)  # (T, N)
    ex = np.linalg.norm(ds["state_error"].values[:, 1:, :], axis=-1)
    u = ds["u"].values[:, 1:, :]
    effort = _trapezoid(np.sum(u**2, axis=-1), t)
    finished = trajectory.status.status.value == "finished"
    c_final, settled = _coupling(ds, t, options.coupling_rtol, finished)
    kinds = ds["kind"].values[1:] if "kind" in ds.coords else ["linear"] * ey.shape[1]
    followers = []
    for k in range(ey.shape[1]):
        followers.append(
            FollowerMetrics(
                id=k + 1,
                kind=str(kinds[k]),
                output_error_final=float(ey[-1, k]),
                output_error_max=float(ey[:, k].max()),
                output_error_mean=float(ey[:, k].mean()),
                output_error_rms=float(np.sqrt(np.mean(ey[:, k] ** 2))),
                state_error_final=float(ex[-1, k]),
                state_error_max=float(ex[:, k].max()),
                settling_time=settling_time(t, ey[:, k], options.settling_band),
                coupling_final=None if c_final is None else float(c_final[k]),
                control_effort=float(effort[k]),
            )
        )
    settle = [f.settling_time for f in followers]
    chattering = chattering_index(t, u)
    summary_values: dict[str, float] = {}
    summary = {
        "t_end": float(t[-1]) if t.size else 0.0,
        "output_error_final_max": float(ey[-1].max()),
        "output_error_final_mean": float(ey[-1].mean()),
        "output_error_max": float(ey.max()),
        "state_error_final_max": float(ex[-1].max()),
        "settling_band": options.settling_band,
        "settling_time_max": None if any(s is None for s in settle) else float(max(settle)),
        "coupling_settled": settled,
        "coupling_final_max": None if c_final is None else float(np.max(c_final)),
        "control_effort_total": float(effort.sum()),
        "floats_sent_per_agent_step": int(ds.attrs.get("floats_sent_per_agent_step", 0)),
        "floats_received_per_agent_step": float(ds.attrs.get("floats_received_per_agent_step", 0.0)),
        "chattering_index": chattering,
    }
    for signal in declared_signals(ds.data_vars):
        # what the plants declared (quadrotors: peak tilt, rotor saturation time, final altitude/attitude errors)
        for declared in signal.summaries:
            summary_values[declared.name] = _reduce(ds[signal.name].values, t, declared)
    summary.update(summary_values)
    status = trajectory.status.to_dict()
    return Metrics(
        status=status,
        summary=summary,
        followers=tuple(followers),
        network=trajectory.network,
        degraded=degradation(status, summary, trajectory.network),
    )
