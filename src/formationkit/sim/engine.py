"""The simulation loop: integrate a :class:`~formationkit.sim.runtime.Runtime`, record at a save interval, report status."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from enum import Enum

import numpy as np
from scipy.integrate import solve_ivp

from ..errors import SimulationError
from ..synthesis.specs import SimulationSettings
from .integrators import Integrator, euler_step, rk4_step
from .runtime import Runtime

__all__ = ["Status", "RunStatus", "Recording", "integrate"]


class Status(str, Enum):
    FINISHED = "finished"
    DIVERGED = "diverged"


@dataclass(frozen=True)
class RunStatus:
    """How a run ended.

    Attributes
    ----------
    status : Status
    time : float or None
        Time at which divergence was detected [s].
    agent : int or None
        Node (0 = leader) whose state first became non-finite or exploded.
    message : str
        Human-readable explanation with a hint.
    """

    status: Status
    time: float | None = None
    agent: int | None = None
    message: str = "finished"

    def to_dict(self) -> dict:
        return {"status": self.status.value, "time": self.time, "agent": self.agent, "message": self.message}


@dataclass
class Recording:
    """What a run recorded, before it becomes a :class:`~formationkit.sim.trajectory.Trajectory`."""

    times: list[float] = field(default_factory=list)
    states: list[np.ndarray] = field(default_factory=list)
    inputs: list[np.ndarray] = field(default_factory=list)       # (p, N+1), column 0 = u_0 (commanded)
    applied: list[np.ndarray] = field(default_factory=list)      # (p, N+1), as the plants receive them
    status: RunStatus = field(default_factory=lambda: RunStatus(Status.FINISHED))

    def add(self, t: float, X: np.ndarray, ev) -> None:
        """Record the state and the inputs of an evaluation ``ev`` at ``t``."""
        self.times.append(float(t))
        self.states.append(X.copy())
        self.inputs.append(np.hstack([ev.u0[:, None], ev.u]))
        self.applied.append(np.hstack([ev.u0[:, None], ev.applied]))


def _divergence(loop: Runtime, X: np.ndarray, t: float, limit: float, scheme: Integrator) -> RunStatus:
    agent = loop.first_bad_node(X, limit)
    hint = (
        "reduce simulation.dt or use simulation.integrator = 'adaptive'"
        if scheme != Integrator.ADAPTIVE
        else "the closed loop itself is unstable: check the gains, alpha and the initial coupling weights"
    )
    return RunStatus(
        Status.DIVERGED, float(t), agent,
        f"state of agent {agent} exceeded {limit:g} or became non-finite at t = {t:.6g} s "
        f"(adaptive coupling weights can grow fast from poor initial conditions); {hint}",
    )


def integrate(
    loop: Runtime,
    X0: np.ndarray,
    settings: SimulationSettings,
    *,
    progress: Callable[[float], None] | None = None,
) -> Recording:
    """Integrate ``loop`` from ``X0`` over ``[0, t_end]`` and record every ``save_every``.

    On a non-finite state or one beyond ``divergence_limit`` the run stops and
    the recording ends at the last good save, with status ``diverged``.
    """
    if settings.integrator == Integrator.ADAPTIVE:
        if loop.stepped:
            raise SimulationError(
                "simulation.integrator = 'adaptive' cannot run an imperfect network (switching links, delays, loss "
                "or noise are updated once per fixed step): use 'rk4'"
            )
        if not loop.smooth:
            raise SimulationError(
                "simulation.integrator = 'adaptive' needs a smooth right-hand side, but "
                f"{loop.discontinuity} is discontinuous: use 'rk4', or its boundary-layer option"
            )
        return _integrate_adaptive(loop, X0, settings, progress)
    step = rk4_step if settings.integrator == Integrator.RK4 else euler_step
    f = loop.evaluate
    dt = settings.dt
    stride = settings.save_stride
    limit = settings.divergence_limit
    report_every = max(1, settings.n_steps // 200)
    rec = Recording()
    X = np.array(X0, dtype=float)
    begin_step = loop.begin_step if loop.stepped else None
    for k in range(settings.n_steps + 1):
        t = k * dt
        if begin_step is not None and k < settings.n_steps:
            begin_step(t, X)
        first = f(t, X, None)
        if k % stride == 0 or k == settings.n_steps:     # t_end is always recorded
            rec.add(t, X, first)
        if k == settings.n_steps:
            break
        X = step(f, t, X, (k + 1) * dt, first)
        if not (X.max() < limit and X.min() > -limit):  # also catches NaN
            rec.status = _divergence(loop, X, t + dt, limit, settings.integrator)
            break
        if progress is not None and k % report_every == 0:
            progress(t + dt)
    if progress is not None:
        progress(settings.t_end if rec.status.status == Status.FINISHED else rec.status.time)
    return rec


def _integrate_adaptive(loop, X0, settings, progress) -> Recording:
    limit = settings.divergence_limit

    def rhs(t, X):
        if progress is not None:
            progress(t)
        return loop.evaluate(t, X, None).dX

    def exploded(t, X):
        m = np.max(np.abs(X))
        return limit - m if np.isfinite(m) else -1.0

    exploded.terminal = True
    times = settings.save_times
    sol = solve_ivp(rhs, (0.0, settings.t_end), np.asarray(X0, float), method="RK45", t_eval=times,
                    rtol=settings.rtol, atol=settings.atol, first_step=settings.dt, events=exploded)
    rec = Recording()
    for t, X in zip(sol.t, sol.y.T):
        rec.add(float(t), X, loop.evaluate(float(t), X, None))
    if sol.status == 1 or not sol.success:
        t_bad = float(sol.t_events[0][0]) if sol.status == 1 and sol.t_events[0].size else float(sol.t[-1] if sol.t.size else 0)
        X_bad = sol.y_events[0][0] if sol.status == 1 and sol.y_events[0].size else sol.y[:, -1]
        rec.status = _divergence(loop, X_bad, t_bad, limit, Integrator.ADAPTIVE)
        if not sol.success and sol.status != 1:
            rec.status = RunStatus(Status.DIVERGED, t_bad, rec.status.agent, f"adaptive integrator failed: {sol.message}")
    if progress is not None:
        progress(rec.times[-1] if rec.times else 0.0)
    return rec
