"""The simulation loop: integrate a :class:`~formationkit.sim.runtime.Runtime`, record at a save interval, report status."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..enums import Engine
from ..errors import SimulationError
from ..synthesis.specs import SimulationSettings
from .compiled import compiled_support, integrate_compiled, uses_compiled
from .integrators import Integrator, euler_step, rk4_step
from .recording import Recording, RunStatus, Status
from .recording import divergence_status as _divergence
from .runtime import Runtime

__all__ = ["Recording", "RunStatus", "Status", "integrate"]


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

    ``settings.engine`` picks the implementation: the compiled kernel (:mod:`.compiled`) where it
    applies (``auto``, ``compiled``), else this module's NumPy loop, the reference.

    Raises
    ------
    SimulationError
        ``engine = 'compiled'`` for a run the kernel does not cover (the message says why), or the
        adaptive integrator on an imperfect network or a discontinuous protocol.
    """
    engine = settings.engine
    if engine != Engine.NUMPY:
        reason = compiled_support(loop, settings)
        if engine == Engine.COMPILED and reason is not None:
            raise SimulationError(
                f"simulation.engine = 'compiled' cannot run this scenario: {reason}; use 'auto' or 'numpy'"
            )
        if reason is None and uses_compiled(loop.plan, settings):
            return integrate_compiled(loop, X0, settings, progress=progress)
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
    f = loop.derivative
    dt = settings.dt
    stride = settings.save_stride
    limit = settings.divergence_limit
    report_every = max(1, settings.n_steps // 200)
    rec = Recording(settings.save_times.size)
    X = np.array(X0, dtype=float)
    begin_step = loop.begin_step if loop.stepped else None
    for k in range(settings.n_steps + 1):
        t = k * dt
        if begin_step is not None and k < settings.n_steps:
            begin_step(t, X)
        first = f(t, X, None)
        if k % stride == 0 or k == settings.n_steps:  # t_end is always recorded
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
    from scipy.integrate import solve_ivp  # (scipy.optimize and scipy.spatial with it: only for this scheme)

    limit = settings.divergence_limit

    def rhs(t, X):
        if progress is not None:
            progress(t)
        return loop.derivative(t, X, None).dX

    def exploded(t, X):
        m = np.max(np.abs(X))
        return limit - m if np.isfinite(m) else -1.0

    exploded.terminal = True
    times = settings.save_times
    sol = solve_ivp(
        rhs,
        (0.0, settings.t_end),
        np.asarray(X0, float),
        method="RK45",
        t_eval=times,
        rtol=settings.rtol,
        atol=settings.atol,
        first_step=settings.dt,
        events=exploded,
    )
    rec = Recording(max(1, sol.t.size))
    for t, X in zip(sol.t, sol.y.T):
        rec.add(float(t), X, loop.derivative(float(t), X, None))
    if sol.status == 1 or not sol.success:
        t_bad = (
            float(sol.t_events[0][0])
            if sol.status == 1 and sol.t_events[0].size
            else float(sol.t[-1] if sol.t.size else 0)
        )
        X_bad = sol.y_events[0][0] if sol.status == 1 and sol.y_events[0].size else sol.y[:, -1]
        rec.status = _divergence(loop, X_bad, t_bad, limit, Integrator.ADAPTIVE)
        if not sol.success and sol.status != 1:
            rec.status = RunStatus(
                Status.DIVERGED, t_bad, rec.status.agent, f"adaptive integrator failed: {sol.message}"
            )
    if progress is not None:
        progress(float(rec.times[-1]) if rec.times.size else 0.0)
    return rec
