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

The same hook records Theorem 4.16's :math:`V_1` (4.18) on protocol (4.11) runs (``lyapunov_4_16``:
:math:`e_i = \\tilde x_i - v_i` from the recorded ``state_error`` and ``v``, the edge weights ``c_edge``,
:math:`\\alpha = 1/\\lambda_{\\min}(\\hat L_1)`, the smallest constant with :math:`\\alpha \\lambda_i \\ge 1`
of (4.23)), Theorem 4.18's :math:`V_2` (4.27) on protocol (4.25) runs (``lyapunov_4_18``: :math:`\\mu_i =
e_i^T P^{-1} e_i` with the true :math:`e_i`, :math:`\\alpha = 5 g_s / (2 \\lambda_0)`), and on chapter 2's
missions with the robust torque loop (2.45) (case 2) Theorem 2.9's :math:`\\tilde Q_j` (2.49) per robot
(``lyapunov_2_49``: :math:`e_{vjc} = v_j - v_{jc}` from the recorded body velocities and commands,
:math:`\\bar M_j` the robot model's inertia matrix).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..enums import MissionKind

__all__ = [
    "LyapunovMonitor",
    "theorem_2_6",
    "theorem_2_9",
    "theorem_4_16",
    "theorem_4_18",
    "theorem_4_22",
    "monitor",
    "monitor_lyapunov",
    "evaluate_run",
    "RTOL",
    "SIGNALS",
]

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


def theorem_4_18(e: np.ndarray, c: np.ndarray, Q: np.ndarray, g: np.ndarray, lambda0: float) -> np.ndarray:
    """The Lyapunov function (4.27) of Theorem 4.18 at every saved time.

    .. math:: V_2 = \\tfrac12 \\sum_i g_i (2 c_i + \\mu_i) \\mu_i + \\tfrac12 \\sum_i g_i (c_i - \\alpha)^2,
              \\qquad \\mu_i = e_i^T P^{-1} e_i

    It has the form of (4.45) with :math:`e_i` for :math:`q_i` and :math:`\\alpha` for :math:`\\delta`;
    :math:`\\alpha = 5 g_s / (2 \\lambda_0)` is the smallest constant with which (4.32) gives (4.33) (the
    minimum over :math:`c_i + \\mu_i` of :math:`\\tfrac{\\lambda_0}{2} s^2 - 2 g_i s + \\alpha g_i -
    g_i^2 / (2\\lambda_0)` is :math:`\\alpha g_i - 5 g_i^2 / (2 \\lambda_0)`), as after (4.51); the printed
    :math:`\\alpha \\ge \\max_i 5 g_i / \\sqrt{2 \\lambda_0}` does not follow from (4.32).

    Parameters
    ----------
    e : (T, N, n) array
        The observer errors :math:`e_i = \\tilde x_i - v_i` of (4.14).
    c : (T, N) array
        The coupling weights :math:`c_i` of (4.25).
    Q : (n, n) array
        :math:`P^{-1}` of LMI (4.15).
    g : (N,) array
        Lemma 4.2's :math:`g_i` for :math:`\\hat L_1`.
    lambda0 : float
        Lemma 4.2's :math:`\\lambda_0 > 0`.

    Returns
    -------
    (T,) array
    """
    return theorem_4_22(e, c, Q, g, lambda0)


def theorem_4_16(
    e: np.ndarray, c_edge: np.ndarray, sources: np.ndarray, Q: np.ndarray, k: float, alpha: float
) -> np.ndarray:
    """The Lyapunov function (4.18) of Theorem 4.16 at every saved time.

    .. math:: V_1 = \\sum_i e_i^T P^{-1} e_i + \\sum_i \\sum_{j \\ne i} \\frac{(c_{ij} - \\alpha)^2}{2 k_{ij}}
              + \\sum_i \\frac{(c_i - \\alpha)^2}{k_i}

    The double sum runs over the follower links that exist (a pair without a link has a constant
    :math:`c_{ij}`, which adds a constant); each undirected link appears twice, once per direction, as in
    (4.18).

    Parameters
    ----------
    e : (T, N, n) array
        The observer errors :math:`e_i = \\tilde x_i - v_i` of (4.14).
    c_edge : (T, E) array
        The weights of the in-edges ``j -> i``: :math:`c_{ij}`, and :math:`c_i` on the leader's edges.
    sources : (E,) int array
        Each in-edge's source (0: the leader).
    Q : (n, n) array
        :math:`P^{-1}` of LMI (4.15).
    k : float
        The adaptation gain :math:`k_{ij} = k_i = k`.
    alpha : float
        The constant of (4.18).

    Returns
    -------
    (T,) array
    """
    leader = np.asarray(sources) == 0
    d2 = (c_edge - alpha) ** 2
    return np.einsum("tia,ab,tib->t", e, Q, e) + d2[:, ~leader].sum(axis=1) / (2.0 * k) + d2[:, leader].sum(axis=1) / k


def theorem_2_9(error: np.ndarray, velocity_error: np.ndarray, Ky: float, M: np.ndarray) -> np.ndarray:
    """The Lyapunov function (2.49) of Theorem 2.9 for each robot at every saved time.

    .. math:: \\tilde Q_j = Q_j + \\tfrac12 e_{vjc}^T \\bar M_j e_{vjc}

    with :math:`Q_j` of (2.34) (:func:`theorem_2_6`).

    Parameters
    ----------
    error : (T, N, 3) array
        The robots' tracking errors ``(e_x, e_y, e_theta)`` of (2.23).
    velocity_error : (T, N, 2) array
        Their velocity errors :math:`e_{vjc} = v_j - v_{jc}` (linear, angular).
    Ky : float
        The gain ``K_y`` of (2.31)-(2.33).
    M : (2, 2) array
        The robots' inertia matrix :math:`\\bar M_j` of (2.12).

    Returns
    -------
    (T, N) array
    """
    return theorem_2_6(error, Ky) + 0.5 * np.einsum("tja,ab,tjb->tj", velocity_error, M, velocity_error)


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
    "(4.11)": (
        "lyapunov_4_16",
        "Lyapunov function V_1 (4.18) of Theorem 4.16, alpha = 1 / lambda_min(L1 + D) (the smallest with "
        "alpha lambda_i >= 1, (4.23))",
    ),
    "(4.25)": (
        "lyapunov_4_18",
        "Lyapunov function V_2 (4.27) of Theorem 4.18 with the true e_i = x~_i - v_i (the protocol's mu_i uses "
        "its local observer), alpha = 5 g_s / (2 lambda_0) (the smallest (4.32) allows; the printed "
        "5 g_i / sqrt(2 lambda_0) does not follow from it)",
    ),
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
        _monitor_theorem_2_9(plan, ds, metrics)
        return
    protocol = ds.attrs.get("protocol")
    if protocol not in SIGNALS:
        return
    needed = {"(4.11)": {"v", "state_error", "c_edge"}, "(4.25)": {"v", "state_error", "c"}}
    if not needed.get(protocol, {"w", "local_observer_error", "c"}) <= set(ds.data_vars):
        return
    name, description = SIGNALS[protocol]
    doc = plan.to_dict()
    Q = (doc.get("gains") or {}).get("Q")
    topology = doc.get("topology") or {}
    if Q is None:
        return
    Q = np.asarray(Q, float)
    if protocol == "(4.11)":
        V = _theorem_4_16_along(plan, ds, Q)
    elif protocol == "(4.25)":
        V = _theorem_4_18_along(ds, Q, topology)
    else:
        V = _theorem_4_22_along(ds, Q, topology)
    if V is None:
        return
    start = float(getattr(plan.scenario.protocol, "start", 0.0) or 0.0)
    if ds["time"].size < 2 or start >= ds["time"].values[-1]:
        return  # tracking never started
    result = monitor(ds["time"].values, V, start)
    ds[name] = (("time",), V, {"long_name": description})
    _summarise(metrics, name, result)


def _summarise(metrics, name: str, result: LyapunovMonitor) -> None:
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


def _theorem_4_22_along(ds, Q: np.ndarray, topology: dict) -> np.ndarray | None:
    """V_3 (4.45) from the recorded ``w``, ``local_observer_error`` and ``c`` (None when a term is missing)."""
    if not {"w", "local_observer_error", "c"} <= set(ds.data_vars):
        return None
    if topology.get("G") is None or not topology.get("lambda0"):
        return None
    w = ds["w"].values[:, 1:, :]
    q = w - ds["local_observer_error"].values[:, 1:, :]
    return theorem_4_22(q, ds["c"].values[:, 1:], Q, np.asarray(topology["G"], float), topology["lambda0"])


def _observer_error(ds) -> np.ndarray | None:
    """``e_i = x~_i - v_i`` (4.14) of the followers, ``(T, N, n)``; None when ``v`` is not recorded."""
    if not {"v", "state_error"} <= set(ds.data_vars):
        return None
    return ds["state_error"].values[:, 1:, :] - ds["v"].values[:, 1:, :]


def _theorem_4_18_along(ds, Q: np.ndarray, topology: dict) -> np.ndarray | None:
    """V_2 (4.27) from the recorded ``state_error``, ``v`` and ``c``."""
    e = _observer_error(ds)
    if e is None or "c" not in ds or topology.get("G") is None or not topology.get("lambda0"):
        return None
    return theorem_4_18(e, ds["c"].values[:, 1:], Q, np.asarray(topology["G"], float), topology["lambda0"])


def _theorem_4_16_along(plan, ds, Q: np.ndarray) -> np.ndarray | None:
    """V_1 (4.18) from the recorded ``state_error``, ``v`` and ``c_edge``; alpha = 1 / lambda_min(L1)."""
    e = _observer_error(ds)
    if e is None or "c_edge" not in ds:
        return None
    top = plan.topology
    L1 = top.L1
    alpha = 1.0 / float(np.linalg.eigvalsh(0.5 * (L1 + L1.T)).min())  # L1 symmetric (Assumption 4.14)
    k = float(getattr(plan.protocol, "k", 1.0))
    return theorem_4_16(e, ds["c_edge"].values, np.asarray(top.sources), Q, k, alpha)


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


def _monitor_theorem_2_9(plan, ds, metrics) -> None:
    """Theorem 2.9's Q~_j (2.49) per robot over task 2, on runs with the robust torque loop (2.45):
    ``lyapunov_2_49``."""
    from ..plants.unicycle import InnerLoop

    gains = plan.to_dict().get("gains") or {}
    team = getattr(plan, "team", ())
    robots = team[1].plant if len(team) > 1 else None
    if getattr(robots, "loop", None) is not InnerLoop.ROBUST or not gains.get("Ky"):
        return
    if not {"tracking_error", "velocity", "u"} <= set(ds.data_vars):
        return
    t = ds["time"].values
    start = float(gains.get("switch_time") or 0.0)
    if t.size < 2 or start >= t[-1]:
        return
    nodes = np.asarray(plan.team[1].nodes)
    ev = ds["velocity"].values[:, nodes, :2] - ds["u"].values[:, nodes, :2]  # e_vjc = v_j - v_jc
    V = np.full(ds["tracking_error"].shape[:2], np.nan)
    V[:, nodes] = theorem_2_9(ds["tracking_error"].values[:, nodes, :], ev, float(gains["Ky"]), robots.model.M)
    results = [monitor(t, V[:, j], start) for j in nodes]
    name = "lyapunov_2_49"
    ds[name] = (
        ("time", "agent"),
        V,
        {"long_name": "Lyapunov function Q~_j (2.49) of Theorem 2.9, per robot: Q_j (2.34) + e_vjc^T M_j e_vjc / 2"},
    )
    summary = metrics["summary"] if isinstance(metrics, dict) else metrics.summary
    summary.update(
        {
            f"{name}_nonincreasing_fraction": min(r.nonincreasing_fraction for r in results),
            f"{name}_increase_intervals": [
                {"robot": int(j), **iv} for j, r in zip(nodes, results) for iv in r.increase_intervals
            ],
            f"{name}_tolerance": max(r.tolerance for r in results),
            f"{name}_start": start,
            f"{name}_largest_rise": max(r.largest_rise for r in results),
        }
    )
