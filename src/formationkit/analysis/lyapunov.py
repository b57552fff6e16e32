"""Lyapunov monitors: a theorem's Lyapunov function evaluated along a run, and where it rose.

Theorem 4.22 (protocol (4.34), zero leader input) is proved with

.. math::

    V_3(t) = \\tfrac12 \\sum_i g_i (2 c_i + \\mu_i) \\mu_i + \\tfrac12 \\sum_i g_i (c_i - \\delta)^2
    \\qquad (4.45)

with :math:`\\mu_i = q_i^T Q q_i` (Algorithm 4.21, step 4), :math:`q_i` of (4.38) (the run records it as
``w_i - (w_i - q_i)``: ``w`` and ``local_observer_error``), :math:`g = \\tilde L_1^{-T} 1` (Lemma 4.2 with
the README's correction: the printed :math:`\\tilde L_1^{-1} 1` does not make :math:`\\lambda_0 > 0` on
directed graphs) and :math:`\\delta = 5 g_s / (2 \\lambda_0)`, the smallest constant the proof allows after
(4.51) (:math:`g_s = \\max_i g_i`).  The proof shows :math:`\\dot V_3 \\le 0` (4.52) for the coupling
:math:`\\mu_i` built from the true :math:`q_i`; the protocol builds it from the local observer
:math:`w_i` (Remark 4.23), so :math:`V_3` may rise while :math:`w_i` has not converged: the monitor says
where, which is what a reader of the proof wants to know.

:func:`theorem_4_22` evaluates (4.45) on the saved times; :func:`monitor` summarises any such signal
(fraction of the saved steps after tracking starts where it did not rise beyond a tolerance, and the
intervals where it did); :func:`monitor_lyapunov` is the hook that records the signal on the run
(``lyapunov_4_22``; on protocol (4.56) runs ``lyapunov_4_27_v3``, the part of Theorem 4.27's function whose
derivative (4.69) bounds) and adds the summary to its metrics (``summary.lyapunov_4_22_*``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..enums import MissionKind

__all__ = ["LyapunovMonitor", "theorem_2_6", "theorem_4_22", "monitor", "monitor_lyapunov", "evaluate_run", "RTOL", "SIGNALS"]

RTOL = 1e-6
"""A rise of the function smaller than ``RTOL`` times its largest value after tracking starts is taken as
integration error, not an increase: RK4's local error at the built-ins' steps is far below it."""


@dataclass(frozen=True)
class LyapunovMonitor:
    """A Lyapunov function along a run, summarised.

    Attributes
    ----------
    nonincreasing_fraction : float
        Of the saved steps after ``start``, the fraction where the function did not rise by more than
        ``tolerance``.
    increase_intervals : list of dict
        ``{"start", "end", "rise"}`` [s, s, the function's units] for each run of consecutive steps where it
        rose by more than ``tolerance``.
    tolerance : float
        The rise taken as integration error (``RTOL`` times the function's largest value after ``start``).
    start : float
        When the check starts [s] (tracking's start).
    largest_rise : float
        The largest change from one saved time to the next after ``start`` (negative: it fell at every step).
    """

    nonincreasing_fraction: float
    increase_intervals: list
    tolerance: float
    start: float
    largest_rise: float


def theorem_4_22(q: np.ndarray, c: np.ndarray, Q: np.ndarray, g: np.ndarray, lambda0: float) -> np.ndarray:
    """The Lyapunov function (4.45) of Theorem 4.22 at every saved time.

    Parameters
    ----------
    q : (T, N, n) array
        The followers' :math:`q_i` of (4.38).
    c : (T, N) array
        Their coupling weights :math:`c_i` of (4.34).
    Q : (n, n) array
        The solution of LMI (4.41).
    g : (N,) array
        Lemma 4.2's :math:`g_i` (positive).
    lambda0 : float
        Lemma 4.2's :math:`\\lambda_0 > 0`; sets :math:`\\delta = 5 \\max g / (2 \\lambda_0)`.

    Returns
    -------
    (T,) array
    """
    delta = 5.0 * float(np.max(g)) / (2.0 * lambda0)
    mu = np.einsum("tia,ab,tib->ti", q, Q, q)
    return 0.5 * np.sum(g * (2.0 * c + mu) * mu, axis=1) + 0.5 * np.sum(g * (c - delta) ** 2, axis=1)


def theorem_2_6(error: np.ndarray, Ky: float) -> np.ndarray:
    """The Lyapunov function (2.34) of Theorem 2.6 for each robot at every saved time.

    .. math:: Q_j = \\tfrac12 \\left((e_j^x)^2 + (e_j^y)^2\\right) + (1 - \\cos e_j^\\theta) / K_y

    Parameters
    ----------
    error : (T, N, 3) array
        The robots' tracking errors ``(e_x, e_y, e_theta)`` of (2.23).
    Ky : float
        The gain ``K_y`` of (2.31)-(2.33).

    Returns
    -------
    (T, N) array
    """
    ex, ey, eth = error[..., 0], error[..., 1], error[..., 2]
    return 0.5 * (ex**2 + ey**2) + (1.0 - np.cos(eth)) / Ky


def monitor(t: np.ndarray, V: np.ndarray, start: float = 0.0, rtol: float = RTOL) -> LyapunovMonitor:
    """Where a Lyapunov function ``V(t)`` rose after ``start``.

    Parameters
    ----------
    t : (T,) array
        Saved times [s].
    V : (T,) array
        The function at those times (NaN where not computable: not counted).
    start : float
        Check from this time on [s].
    rtol : float
        Rises below ``rtol * max V`` (after ``start``) are integration error.

    Returns
    -------
    LyapunovMonitor
    """
    keep = (t >= start) & np.isfinite(V)
    tk, Vk = t[keep], V[keep]
    if tk.size < 2:
        return LyapunovMonitor(1.0, [], 0.0, float(start), 0.0)
    tol = rtol * float(np.max(np.abs(Vk)))
    steps = np.diff(Vk)
    rise = steps > tol
    intervals = []
    k = 0
    while k < rise.size:
        if rise[k]:
            j = k
            while j + 1 < rise.size and rise[j + 1]:
                j += 1
            intervals.append({"start": float(tk[k]), "end": float(tk[j + 1]), "rise": float(Vk[j + 1] - Vk[k])})
            k = j + 1
        else:
            k += 1
    return LyapunovMonitor(float(1.0 - rise.mean()), intervals, tol, float(start), float(steps.max()))


SIGNALS = {
    "(4.34)": ("lyapunov_4_22", "Lyapunov function V_3 (4.45) of Theorem 4.22"),
    "(4.56)": (
        "lyapunov_4_27_v3",
        "V_3 (4.45), the part of Theorem 4.27's V_4 (4.64) whose derivative (4.69) is <= 0 (V_4's gamma is "
        "left undetermined by the proof, so V_4 itself is not computed)",
    ),
}
"""The signal each protocol's run gets: ``{protocol: (name, description)}``."""


def evaluate_run(plan, trajectory):
    """The metrics of a run of ``plan`` as every command reports them (``run``, sweeps, ``reproduce``):
    :func:`~formationkit.analysis.metrics.evaluate` with the scenario's metrics table, then the theorems'
    Lyapunov monitors (:func:`monitor_lyapunov`, which add their signals to ``trajectory``).

    Parameters
    ----------
    plan : Plan
    trajectory : Trajectory

    Returns
    -------
    Metrics
    """
    from .metrics import evaluate

    metrics = evaluate(trajectory, plan.scenario.metrics)
    monitor_lyapunov(plan, trajectory, metrics)
    return metrics


def monitor_lyapunov(plan, trajectory, metrics) -> None:
    """Record a theorem's Lyapunov function on a run of its protocol and summarise it in the run's metrics.

    Protocol (4.34): Theorem 4.22's V_3 (4.45), as ``lyapunov_4_22``.  Chapter 2's missions: Theorem 2.6's
    Q_j (2.34) per robot over task 2, as ``lyapunov_2_34`` (the summary's fraction is the smallest robot's,
    its intervals name the robot).  Protocol (4.56): the same V_3, which
    Theorem 4.27's proof shows non-increasing (4.69) once ``alpha >= sup ||u_0||``, as ``lyapunov_4_27_v3``
    (its V_4 (4.64) adds ``sum zeta_i^T S zeta_i`` with a constant gamma the proof does not fix).  Adds the
    signal (time) to ``trajectory.dataset`` and ``<name>_nonincreasing_fraction``,
    ``<name>_increase_intervals``, ``<name>_tolerance``, ``<name>_start`` (the protocol's start) and
    ``<name>_largest_rise`` to ``metrics.summary`` (a :class:`~formationkit.analysis.run_metrics.Metrics`
    or its ``to_dict()``).  Does nothing for other protocols, or when the run lacks a term (``w``,
    ``local_observer_error``, ``c``) or the design lacks ``Q``, ``G`` or ``lambda_0``.

    Parameters
    ----------
    plan : Plan
        The run's design (``plan.to_dict()`` gives ``gains.Q``, ``topology.G``, ``topology.lambda0``).
    trajectory : Trajectory
    metrics : Metrics or dict
    """
    ds = trajectory.dataset
    if MissionKind.of(ds.attrs) is MissionKind.UAV_UGV:
        _monitor_theorem_2_6(plan, ds, metrics)
        return
    protocol = ds.attrs.get("protocol")
    if protocol not in SIGNALS or not {"w", "local_observer_error", "c"} <= set(ds.data_vars):
        return
    name, description = SIGNALS[protocol]
    doc = plan.to_dict()
    Q = (doc.get("gains") or {}).get("Q")
    topology = doc.get("topology") or {}
    if Q is None or topology.get("G") is None or not topology.get("lambda0"):
        return
    w = ds["w"].values[:, 1:, :]
    q = w - ds["local_observer_error"].values[:, 1:, :]
    V = theorem_4_22(
        q, ds["c"].values[:, 1:], np.asarray(Q, float), np.asarray(topology["G"], float), topology["lambda0"]
    )
    start = float(getattr(plan.scenario.protocol, "start", 0.0) or 0.0)
    if ds["time"].size < 2 or start >= ds["time"].values[-1]:
        return  # tracking never started
    result = monitor(ds["time"].values, V, start)
    ds[name] = (("time",), V, {"long_name": description})
    summary = metrics["summary"] if isinstance(metrics, dict) else metrics.summary
    summary.update(
        {
            f"{name}_nonincreasing_fraction": result.nonincreasing_fraction,
            f"{name}_increase_intervals": result.increase_intervals,
            f"{name}_tolerance": result.tolerance,
            f"{name}_start": result.start,
            f"{name}_largest_rise": result.largest_rise,
        }
    )


def _monitor_theorem_2_6(plan, ds, metrics) -> None:
    """Theorem 2.6's Q_j (2.34) per robot over task 2 (from ``switch_time``): ``lyapunov_2_34``."""
    gains = plan.to_dict().get("gains") or {}
    if "tracking_error" not in ds or not gains.get("Ky"):
        return
    t = ds["time"].values
    error = ds["tracking_error"].values  # (time, agent, 3); the leader's is NaN
    V = np.full(error.shape[:2], np.nan)
    V[:, 1:] = theorem_2_6(error[:, 1:, :], float(gains["Ky"]))
    start = float(gains.get("switch_time") or 0.0)
    if t.size < 2 or start >= t[-1]:
        return  # no task 2 in this run (e.g. experiment 1): nothing the theorem speaks of
    results = [monitor(t, V[:, j], start) for j in range(1, V.shape[1])]
    name = "lyapunov_2_34"
    ds[name] = (("time", "agent"), V, {"long_name": "Lyapunov function Q_j (2.34) of Theorem 2.6, per robot"})
    summary = metrics["summary"] if isinstance(metrics, dict) else metrics.summary
    summary.update(
        {
            f"{name}_nonincreasing_fraction": min(r.nonincreasing_fraction for r in results),
            f"{name}_increase_intervals": [
                {"robot": j + 1, **iv} for j, r in enumerate(results) for iv in r.increase_intervals
            ],
            f"{name}_tolerance": max(r.tolerance for r in results),
            f"{name}_start": start,
            f"{name}_largest_rise": max(r.largest_rise for r in results),
        }
    )
