"""The exponential convergence rate of a run's tracking error (Remark 4.28)."""

from __future__ import annotations

import numpy as np

from ..sim.trajectory import Trajectory

__all__ = ["convergence_rate"]


def convergence_rate(trajectory: Trajectory, start: float = 0.25, floor: float = 1e-9) -> float | None:
    """Least-squares decay rate ``-d ln(e(t)) / dt`` [1/s] of ``e(t) = max_i ||y_i - y_0 - C h_i||``.

    Remark 4.28: the TVF tracking error of (4.34) decays exponentially, at a rate set by the
    eigenvalues of ``A + BK``, ``A + FC`` and by the topology through ``G`` of Lemma 4.2.  The rate is
    the slope of a straight line fitted to ``ln e(t)`` over the run after the fraction ``start`` of its
    span (the transient of the adaptive coupling is left out) and while ``e > floor`` (round-off).

    Parameters
    ----------
    trajectory : Trajectory
        A finished run with an ``output_error`` variable ``(time, agent, output)``, leader at agent 0.
    start : float
        Fraction of the run (0..1) before which samples are ignored.
    floor : float
        Errors at or below this are round-off and ignored [SI].

    Returns
    -------
    float or None
        The rate (positive: converging); None when fewer than three samples qualify, the run did
        not finish, or it records no output error (chapter-2/3 missions).
    """
    ds = trajectory.dataset
    if "output_error" not in ds or trajectory.status.status.value not in ("finished", "degraded"):
        return None
    t = ds["time"].values
    e = np.linalg.norm(ds["output_error"].values[:, 1:, :], axis=-1).max(axis=1)
    use = (t >= t[0] + start * (t[-1] - t[0])) & (e > floor) & np.isfinite(e)
    if use.sum() < 3:
        return None
    slope = np.polyfit(t[use], np.log(e[use]), 1)[0]
    return float(-slope)
