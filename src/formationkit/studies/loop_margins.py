"""Linear delay margins of the quadrotor loops: where an input delay can and cannot hurt.

The nonlinear answer is ``formationkit delay-margin`` (bisection over whole runs).
This module gives the linear prediction of the two loops the delay can sit in,
which is what explains Example-3, scenario 2 (section 4.6):

* the **formation loop**: the virtual input ``u_i`` of (4.77) (``Xdd = u_x``)
  closed by a state feedback ``u = K [p; v]`` (Example-2's ``K = [-1.6 I, -2.6 I]``),
  with the attitude loop's closed-loop lag in series (``theta_r = atan(u / g)``,
  ``Xdd = g tan(theta)``, linearized at hover: unit gain);
* the **attitude loop**: the cascade's attitude PID (D on the filtered measured
  rate) around ``I phidd = tau_phi``, in acceleration units (rad/s^2 per rad).

A loop with gain crossovers ``w_k`` and phase margins ``PM_k`` stays stable under
a pure delay ``T`` as long as ``T < min_k PM_k / w_k``: its delay margin.
"""

from __future__ import annotations

from dataclasses import dataclass

import control as ct
import numpy as np

from ..controllers.pid import PidGains
from ..errors import ModelError

__all__ = ["LoopDelayMargins", "delay_margin_of", "attitude_loop", "formation_loop", "loop_delay_margins"]


def delay_margin_of(L: ct.TransferFunction) -> float:
    """Delay margin [s] of the unity-feedback loop ``L``: ``min_k PM_k / w_k`` over its gain crossovers.

    Raises
    ------
    ModelError
        The loop has no gain crossover (it never reaches unit gain) or is unstable without delay.
    """
    closed = ct.feedback(L, 1)
    if np.any(np.real(closed.poles()) >= 0.0):
        raise ModelError(f"the loop {L} is unstable without any delay")
    _, pm, _, _, wgc, _ = ct.stability_margins(L, returnall=True)
    pm, wgc = np.atleast_1d(pm), np.atleast_1d(wgc)
    keep = np.isfinite(pm) & (wgc > 0)
    if not keep.any():
        raise ModelError(f"the loop {L} never crosses unit gain: its delay margin is unbounded")
    return float(np.min(np.deg2rad(pm[keep]) / wgc[keep]))


def _pid_parts(g: PidGains) -> tuple[ct.TransferFunction, ct.TransferFunction]:
    """``(C_e, C_y)``: the PI part acting on the error and the full controller acting on the measurement."""
    s = ct.tf("s")
    pi = g.kp + g.ki / s
    d = g.kd * s / (g.tau * s + 1.0)
    return pi, pi + d


def attitude_loop(gains: PidGains) -> ct.TransferFunction:
    """Loop gain ``C(s) / s^2`` of one attitude axis (acceleration units), broken at the torque input."""
    _, C = _pid_parts(gains)
    return ct.minreal(C / ct.tf("s") ** 2, verbose=False)


def formation_loop(K: np.ndarray, gains: PidGains) -> ct.TransferFunction:
    """Loop gain of one axis of (4.77) under ``u = K [p; v]``, with the closed attitude loop in series.

    ``K`` is the ``(1, 2)`` (or ``(m, 2m)``, first axis used) state-feedback gain; the attitude loop's
    reference-to-angle transfer ``T = C_e P / (1 + C P)`` (D on the measurement only) is the lag
    between the commanded and the achieved acceleration.
    """
    K = np.atleast_2d(np.asarray(K, float))
    m = K.shape[1] // 2
    kp, kd = -K[0, 0], -K[0, m]
    if kp <= 0.0 or kd <= 0.0:
        raise ModelError(f"K = {K.tolist()}: expected negative position and velocity gains (Hurwitz A + B K)")
    s = ct.tf("s")
    Ce, C = _pid_parts(gains)
    P = 1 / s**2
    T = ct.minreal(Ce * P / (1 + C * P), verbose=False)
    return ct.minreal((kd * s + kp) * T / s**2, verbose=False)


@dataclass(frozen=True)
class LoopDelayMargins:
    """Delay margins [s] of the formation loop (delay on ``u_i``) and of the attitude loop (delay on the torques)."""

    formation: float
    formation_without_attitude_lag: float
    attitude: float

    def to_dict(self) -> dict:
        return {
            "formation_s": self.formation,
            "formation_without_attitude_lag_s": self.formation_without_attitude_lag,
            "attitude_s": self.attitude,
        }


def loop_delay_margins(K: np.ndarray, gains: PidGains) -> LoopDelayMargins:
    """The three linear delay margins for a state feedback ``K`` flown through the cascade's attitude ``gains``."""
    K = np.atleast_2d(np.asarray(K, float))
    m = K.shape[1] // 2
    s = ct.tf("s")
    ideal = (-K[0, m] * s - K[0, 0]) / s**2
    return LoopDelayMargins(
        formation=delay_margin_of(formation_loop(K, gains)),
        formation_without_attitude_lag=delay_margin_of(ideal),
        attitude=delay_margin_of(attitude_loop(gains)),
    )
