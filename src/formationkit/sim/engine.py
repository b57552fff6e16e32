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

__all__ = ["FixedStepper", "Recording", "RunStatus", "Status", "integrate", "on_compiled_engine"]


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
    if on_compiled_engine(loop, settings):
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
    stepper = FixedStepper(loop, X0, settings)
    report_every = max(1, settings.n_steps // 200)
    while stepper.advance():
        if progress is not None and (stepper.k - 1) % report_every == 0:
            progress(stepper.t)
    rec = stepper.recording
    if progress is not None:
        progress(settings.t_end if rec.status.status == Status.FINISHED else rec.status.time)
    return rec


def on_compiled_engine(loop: Runtime, settings: SimulationSettings) -> bool:
    """Whether ``settings.engine`` puts the runtime ``loop`` on the compiled kernel (:mod:`.compiled`): ``auto``
    where the kernel covers the run (and :func:`~formationkit.sim.compiled.uses_compiled` takes it),
    ``compiled`` always.

    Raises
    ------
    SimulationError
        ``engine = 'compiled'`` for a run the kernel does not cover (the message says why).
    """
    engine = settings.engine
    if engine == Engine.NUMPY:
        return False
    reason = compiled_support(loop, settings)
    if engine == Engine.COMPILED and reason is not None:
        raise SimulationError(
            f"simulation.engine = 'compiled' cannot run this scenario: {reason}; use 'auto' or 'numpy'"
        )
    return reason is None and uses_compiled(loop.plan, settings)


class FixedStepper:
    """The NumPy engine's fixed-step loop (RK4 or explicit Euler), one step per :meth:`advance`.

    :func:`integrate` runs it to the end; :class:`~formationkit.sim.simulator.Simulator` holds it
    between steps.  Step ``k`` starts at ``t_k = k dt``: the runtime begins the step (the network's links,
    losses and noise), the right-hand side is evaluated there (and recorded at a save time), and the
    integrator takes the state to ``t_{k+1}``; after the last step the final time is evaluated and
    recorded too.  The run stops at a state that is non-finite or beyond ``divergence_limit``.

    Parameters
    ----------
    loop : Runtime
    X0 : array
        The flat initial state.
    settings : SimulationSettings

    Attributes
    ----------
    k : int
        Steps taken.
    X : array
        The state at :attr:`t`.
    recording : Recording
        What has been recorded so far (its ``status`` says how the run ended, once :attr:`done`).
    done : bool
        The run reached ``t_end`` or diverged.
    """

    def __init__(self, loop: Runtime, X0: np.ndarray, settings: SimulationSettings) -> None:
        self.loop = loop
        self.settings = settings
        self._step = rk4_step if settings.integrator == Integrator.RK4 else euler_step
        self._begin_step = loop.begin_step if loop.stepped else None
        self._stride = settings.save_stride
        self.k = 0
        self.X = np.array(X0, dtype=float)
        self.recording = Recording(settings.save_times.size)
        self.done = False
        if settings.n_steps == 0:
            self._evaluate(0.0, record=True)
            self.done = True

    @property
    def t(self) -> float:
        """The time of the current state, ``k dt`` [s]."""
        return self.k * self.settings.dt

    def _evaluate(self, t: float, record: bool):
        first = self.loop.derivative(t, self.X, None)
        if record:
            self.recording.add(t, self.X, first)
        return first

    def advance(self) -> bool:
        """Take one step; False once the run has ended (reached ``t_end``, or diverged on this step)."""
        if self.done:
            return False
        s = self.settings
        k, dt = self.k, s.dt
        t = k * dt
        if self._begin_step is not None:
            self._begin_step(t, self.X)
        first = self._evaluate(t, record=k % self._stride == 0)
        X = self._step(self.loop.derivative, t, self.X, (k + 1) * dt, first)
        if not (X.max() < s.divergence_limit and X.min() > -s.divergence_limit):  # also catches NaN
            self.recording.status = _divergence(self.loop, X, t + dt, s.divergence_limit, s.integrator)
            self.done = True
            return False
        self.X = X
        self.k = k + 1
        if self.k == s.n_steps:  # t_end is always recorded
            self._evaluate(self.t, record=True)
            self.done = True
        return True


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
