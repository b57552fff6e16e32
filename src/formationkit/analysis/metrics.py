"""``evaluate(trajectory) -> Metrics``: numbers only (figures live in :mod:`formationkit.viz`)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import xarray as xr

from ..enums import MissionKind
from ..plants.kinds import LINEAR
from ..scenarios.schema import MetricsTable
from ..sim.trajectory import Trajectory
from .run_metrics import MAX_SATURATION_FRACTION, MIN_DELIVERED_FRACTION, Metrics, degradation, run_metrics
from .space import evaluate_space
from .uav_ugv import evaluate_uav_ugv

__all__ = [
    "FollowerMetrics",
    "Metrics",
    "evaluate",
    "settling_time",
    "chattering_index",
    "moving_average",
    "degradation",
    "MIN_DELIVERED_FRACTION",
    "MAX_SATURATION_FRACTION",
]


def moving_average(u: np.ndarray, width: int) -> np.ndarray:
    """Centred moving average of ``u`` along its first axis over an odd ``width`` of samples, the ends
    extended by their first and last values.

    The arithmetic of ``scipy.ndimage.uniform_filter1d(u, width, axis=0, mode="nearest")``, bit for bit
    (tested): a running sum, advanced one sample at a time, divided by ``width``.  Importing
    ``scipy.ndimage`` for it cost a tenth of a short ``run``.

    Parameters
    ----------
    u : (T, ...) array
    width : int
        Odd number of samples averaged, ``>= 1``.

    Returns
    -------
    (T, ...) array
    """
    half = width // 2
    padded = np.concatenate([np.repeat(u[:1], half, axis=0), u, np.repeat(u[-1:], half, axis=0)], axis=0)
    first = np.cumsum(padded[:width], axis=0)[-1:]  # summed in order, as the running sum starts
    return np.cumsum(np.concatenate([first, padded[width:] - padded[:-width]], axis=0), axis=0) / width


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
    step = float(np.median(np.diff(t)))
    width = max(3, round(window / step) | 1)
    residual = u - moving_average(u, width)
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


def evaluate(trajectory: Trajectory, options: MetricsTable | None = None) -> Metrics:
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
    options : MetricsTable, optional
        The scenario's ``[metrics]`` table: ``settling_band`` [m] and ``coupling_rtol``; the
        defaults when None.  Unused for the missions of chapters 2 and 3.

    Returns
    -------
    Metrics
        Of the run's mission (``ds.attrs["mission"]``, :data:`EVALUATIONS`): chapter 4's below, chapter 2's
        :func:`~formationkit.analysis.uav_ugv.evaluate_uav_ugv`, chapter 3's
        :func:`~formationkit.analysis.space.evaluate_space`; every one with the plants' declared summaries
        and the degradation reasons (:func:`~formationkit.analysis.run_metrics.run_metrics`).
    """
    return EVALUATIONS[MissionKind.of(trajectory.dataset.attrs)](trajectory, options or MetricsTable())


def evaluate_tvf(trajectory: Trajectory, options: MetricsTable) -> Metrics:
    """The metrics of a chapter-4 run (see :func:`evaluate`)."""
    ds = trajectory.dataset
    t = ds["time"].values
    ey = np.linalg.norm(ds["output_error"].values[:, 1:, :], axis=-1)  # (T, N)
    ex = np.linalg.norm(ds["state_error"].values[:, 1:, :], axis=-1)
    u = ds["u"].values[:, 1:, :]
    effort = _trapezoid(np.sum(u**2, axis=-1), t)
    finished = trajectory.status.status.value == "finished"
    c_final, settled = _coupling(ds, t, options.coupling_rtol, finished)
    kinds = ds["kind"].values[1:] if "kind" in ds.coords else [LINEAR] * ey.shape[1]  # runs written before kinds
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
    return run_metrics(trajectory, MissionKind.TVF, summary, followers)


EVALUATIONS: dict[MissionKind, Callable[[Trajectory, MetricsTable], Metrics]] = {
    MissionKind.TVF: evaluate_tvf,
    MissionKind.UAV_UGV: evaluate_uav_ugv,
    MissionKind.SPACE_CURVE: evaluate_space,
}
"""The metrics of each mission (the run's ``attrs["mission"]``)."""
