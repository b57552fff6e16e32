"""Step a run yourself: ``Simulator(plan)``, the loop of :func:`~formationkit.sim.simulate.simulate` held
between steps.

A :class:`Simulator` integrates with the engine ``simulate`` would use (the NumPy engine's
:class:`~formationkit.sim.engine.FixedStepper`, or the compiled kernel's
:meth:`~formationkit.sim.compiled.CompiledBatch.advance`, which cuts its chunks where the steps asked
for end and is the same run however it is cut), so stepping to ``t_end`` gives ``simulate``'s
trajectory bit for bit.  Between steps it shows the time, the state (read only) and, on the NumPy
engine, what each agent received from the network, and it takes commands that replace an agent's
law: what a learning controller, a vehicle's own computer or a test needs to hold the loop.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from ..enums import Engine, Integrator
from ..errors import SimulationError
from .compiled import CompiledBatch
from .engine import FixedStepper, on_compiled_engine
from .recording import RunStatus
from .simulate import build_runtime, trajectory_of
from .trajectory import Trajectory

__all__ = ["Observation", "Simulator"]


@dataclass(frozen=True)
class Observation:
    """What one agent received from the network at the start of a step, as the channel delivered it.

    Attributes
    ----------
    agent : int
        The receiving node (a follower, ``1..N``).
    t : float
        The step's start [s].
    relative : dict of str to (size,) arrays
        ``sum_j a_ij (m_i - m_j)`` of each message the law reads as a sum (delays and losses included).
    heard : dict of str to dict of int to (size,) arrays
        Each message as it arrived from each in-neighbour ``j`` (laws that read their neighbours' messages
        one by one: chapter 3's positions, (4.11)'s and (4.25)'s per-link values).
    delivered : dict of int to bool
        Whether the link from each in-neighbour delivered this step's message (all True without loss).
    """

    agent: int
    t: float
    relative: dict
    heard: dict
    delivered: dict


class Simulator:
    """A run of ``plan`` held between steps (see the module docstring).

    Parameters
    ----------
    plan : Plan
        From :func:`formationkit.design`.
    rng : numpy.random.Generator, optional
        As for :func:`~formationkit.sim.simulate.simulate` (default: the scenario's seed).
    engine : {"auto", "numpy", "compiled"}, optional
        Overrides ``simulation.engine``.  :meth:`observation` and :meth:`set_command` need the NumPy engine
        (the kernel integrates chunks of steps without a channel in between).

    Raises
    ------
    SimulationError
        The adaptive integrator (it has no steps to hold: use ``rk4``), or ``engine = 'compiled'`` for a run
        the kernel does not cover.
    """

    def __init__(self, plan, *, rng: np.random.Generator | None = None, engine: str | None = None) -> None:
        settings = plan.settings if engine is None else dataclasses.replace(plan.settings, engine=Engine(engine))
        if settings.integrator == Integrator.ADAPTIVE:
            raise SimulationError(
                "simulation.integrator = 'adaptive' cannot be stepped from outside (its steps are its own): use 'rk4'"
            )
        self.plan = plan
        self.settings = settings
        self.runtime, X0 = build_runtime(plan, rng)
        self._batch: CompiledBatch | None = None
        self._stepper: FixedStepper | None = None
        if on_compiled_engine(self.runtime, settings):
            self._batch = CompiledBatch([(self.runtime, X0)], settings)
        else:
            self._stepper = FixedStepper(self.runtime, X0, settings)
            self._listen()
        self._received: tuple[float, object] | None = None

    # ------------------------------------------------------------------ stepping
    @property
    def engine(self) -> Engine:
        """The engine integrating this run (``numpy`` or ``compiled``, never ``auto``)."""
        return Engine.NUMPY if self._batch is None else Engine.COMPILED

    @property
    def k(self) -> int:
        """Steps taken."""
        return self._stepper.k if self._batch is None else self._batch.k

    @property
    def t(self) -> float:
        """The time of the current state, ``k dt`` [s]."""
        return self.k * self.settings.dt

    @property
    def done(self) -> bool:
        """The run reached ``t_end`` or diverged."""
        return self._stepper.done if self._batch is None else self._batch.done

    @property
    def status(self) -> RunStatus | None:
        """How the run ended (None while it runs)."""
        if not self.done:
            return None
        return self._recording().status

    @property
    def state(self) -> np.ndarray:
        """The flat closed-loop state at :attr:`t` (plants, the law's fields, per-edge states), read only."""
        X = self._stepper.X if self._batch is None else self._batch.X
        view = X.view()
        view.flags.writeable = False
        return view

    def step(self, n: int = 1) -> int:
        """Take ``n`` steps (fewer where the run ends first); the number taken.

        Parameters
        ----------
        n : int
            Steps of ``simulation.dt`` to take.

        Raises
        ------
        ValueError
            ``n`` is not a non-negative integer.
        """
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
            raise ValueError(f"n = {n!r}: expected a number of steps, an integer >= 0")
        before = self.k
        if self._batch is not None:
            self._batch.advance(before + int(n))
        else:
            stepper = self._stepper
            for _ in range(int(n)):
                self._step_start = stepper.t
                if not stepper.advance():
                    break
        return self.k - before

    def run(self) -> Trajectory:
        """Step to the end; the run's :class:`~formationkit.sim.trajectory.Trajectory` (``simulate``'s)."""
        self.step(self.settings.n_steps - self.k)
        return self.trajectory()

    def trajectory(self) -> Trajectory:
        """What has been recorded so far (every save time up to the last step's start; the whole run once
        :attr:`done`), as ``simulate`` would return it.

        Raises
        ------
        SimulationError
            Nothing has been recorded yet (take a step first).
        """
        rec = self._recording()
        if rec.times.size == 0:
            raise SimulationError("nothing has been recorded yet: take a step first (Simulator.step)")
        return trajectory_of(self.plan, self.runtime, rec)

    def _recording(self):
        return self._stepper.recording if self._batch is None else self._batch.recordings()[0]

    # ------------------------------------------------------------------ what the agents receive and command
    def _listen(self) -> None:
        """Keep what the channel delivers at each step's start (the evaluation whose inputs the step holds)."""
        channel = self.runtime.channel
        deliver = channel.receive
        self._step_start = 0.0

        def receive(t: float, sent: dict):
            got = deliver(t, sent)
            if t == self._step_start:
                self._received = (t, got)
            return got

        channel.receive = receive

    def _agent(self, i, what: str) -> int:
        N = self.plan.topology.n_followers
        if isinstance(i, bool) or not isinstance(i, (int, np.integer)) or not 1 <= i <= N:
            raise ValueError(f"{what}: agent = {i!r}: expected a follower, an integer in 1..{N}")
        return int(i)

    def _numpy_only(self, what: str) -> None:
        if self._batch is not None:
            raise SimulationError(
                f"{what} needs the NumPy engine (the compiled kernel integrates whole chunks of steps, with no "
                "channel or command in between): Simulator(plan, engine='numpy')"
            )

    def observation(self, i: int) -> Observation:
        """What follower ``i`` received at the start of the last step taken (delays, losses and noise included).

        Parameters
        ----------
        i : int
            The follower, ``1..N``.

        Raises
        ------
        SimulationError
            On the compiled engine, or before the first step.
        ValueError
            ``i`` is not a follower.
        """
        self._numpy_only("Simulator.observation")
        i = self._agent(i, "Simulator.observation")
        if self._received is None:
            raise SimulationError("no step has been taken yet: nothing has been received (Simulator.step)")
        t, got = self._received
        links = self.runtime.channel.links
        into = np.flatnonzero(links.dst == i)
        sources = [int(j) for j in links.src[into]]
        heard = {name: {j: v[:, e].copy() for j, e in zip(sources, into)} for name, v in got.heard.items()}
        mask = got.delivered
        if mask is None:  # a law that reads only sums: the channel's draw of this step says which links delivered
            loss = getattr(self.runtime.channel, "loss", None)
            mask = None if loss is None else loss.mask
        delivered = {j: True if mask is None else bool(mask[e]) for j, e in zip(sources, into)}
        relative = {name: v[:, i - 1].copy() for name, v in got.relative.items()}
        return Observation(agent=i, t=float(t), relative=relative, heard=heard, delivered=delivered)

    def set_command(self, i: int, u) -> None:
        """Replace follower ``i``'s command by ``u`` from the next step on (``None``: its law commands again).

        The command is what the law would output: the model input ``u_i`` of (4.4) in chapter 4 (before
        any input delay), the point's velocity (3.5) in chapter 3.

        Parameters
        ----------
        i : int
            The follower, ``1..N``.
        u : array_like or None
            The command (``p`` numbers in chapter 4, 3 in chapter 3), or None to give the command back to the law.

        Raises
        ------
        SimulationError
            On the compiled engine, or a mission whose commands cannot be set (chapter 2's cascade).
        ValueError
            ``i`` is not a follower, or ``u`` is not a finite vector of the command's size.
        """
        self._numpy_only("Simulator.set_command")
        i = self._agent(i, "Simulator.set_command")
        size = getattr(self.runtime.mission, "command_size", None)
        if size is None:
            raise SimulationError(
                f"Simulator.set_command: the {self.plan.scenario.mission_kind.value} mission's commands cannot be "
                "set from outside (chapters 3 and 4 take them)"
            )
        if u is None:
            self.runtime.commands.pop(i, None)
            return
        value = np.asarray(u, dtype=float).reshape(-1)
        if value.size != size or not np.all(np.isfinite(value)):
            raise ValueError(f"Simulator.set_command: u = {u!r}: expected {size} finite numbers")
        self.runtime.commands[i] = value
