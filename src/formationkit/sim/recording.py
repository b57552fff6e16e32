"""What a run records and how it ended: preallocated record arrays and the run's status."""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

import numpy as np

from ..enums import Integrator

__all__ = ["Recording", "RunStatus", "Status", "divergence_status"]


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


class Recording:
    """What a run recorded, before it becomes a :class:`~formationkit.sim.trajectory.Trajectory`.

    The arrays are allocated once, for ``capacity`` saved times (the settings' save times), at the
    first :meth:`add`, and filled in place; :attr:`times`, :attr:`states`, :attr:`inputs` and
    :attr:`applied` are views of the saved part.

    Parameters
    ----------
    capacity : int
        Number of saved times the run can record.

    Attributes
    ----------
    times : (T,) array
    states : (T, size) array
        Flat closed-loop states.
    inputs : (T, p, N+1) array
        Node inputs as commanded, column 0 the leader's ``u_0``.
    applied : (T, p, N+1) array
        As the plants received them (input delay).
    heard : (T, size) array
        What the law used of the network (the evaluation's ``heard``), for laws that report it.
    signals : (T, size) array
        What the law computed that the recording keeps (the evaluation's ``signals``), for laws that report it.
    status : RunStatus
    """

    def __init__(self, capacity: int) -> None:
        self.capacity = int(capacity)
        self.count = 0
        self._times = np.empty(self.capacity)
        self._states: np.ndarray | None = None
        self._inputs: np.ndarray | None = None
        self._applied: np.ndarray | None = None
        self._heard: np.ndarray | None = None
        self._signals: np.ndarray | None = None
        self.status = RunStatus(Status.FINISHED)

    @classmethod
    def from_arrays(
        cls, times: np.ndarray, states: np.ndarray, inputs: np.ndarray, applied: np.ndarray, status: RunStatus
    ) -> Recording:
        """A recording of arrays filled elsewhere (the compiled engine's record buffers)."""
        rec = cls(times.shape[0])
        rec._times, rec._states, rec._inputs, rec._applied = times, states, inputs, applied
        rec.count = times.shape[0]
        rec.status = status
        return rec

    def add(self, t: float, X: np.ndarray, ev) -> None:
        """Record the state and the inputs of an evaluation ``ev`` at ``t``."""
        k = self.count
        if self._states is None:
            p, n_followers = np.shape(ev.u)
            self._states = np.empty((self.capacity, X.size))
            self._inputs = np.empty((self.capacity, p, n_followers + 1))
            self._applied = np.empty((self.capacity, p, n_followers + 1))
            if ev.heard is not None:
                self._heard = np.empty((self.capacity, sum(np.size(a) for a in ev.heard)))
            if ev.signals is not None:
                self._signals = np.empty((self.capacity, sum(np.size(a) for a in ev.signals)))
        if k >= self.capacity:
            raise RuntimeError(f"recording is full ({self.capacity} saved times)")
        self._times[k] = t
        self._states[k] = X
        self._inputs[k, :, 0] = ev.u0
        self._inputs[k, :, 1:] = ev.u
        self._applied[k, :, 0] = ev.u0
        self._applied[k, :, 1:] = ev.applied
        if self._heard is not None:  # flattened here, at saved times only
            self._heard[k] = np.concatenate([np.ravel(a) for a in ev.heard])
        if self._signals is not None:
            self._signals[k] = np.concatenate([np.ravel(a) for a in ev.signals])
        self.count = k + 1

    @property
    def times(self) -> np.ndarray:
        return self._times[: self.count]

    @property
    def states(self) -> np.ndarray:
        return np.zeros((0, 0)) if self._states is None else self._states[: self.count]

    @property
    def inputs(self) -> np.ndarray:
        return np.zeros((0, 0, 0)) if self._inputs is None else self._inputs[: self.count]

    @property
    def applied(self) -> np.ndarray:
        return np.zeros((0, 0, 0)) if self._applied is None else self._applied[: self.count]

    @property
    def heard(self) -> np.ndarray:
        """``(T, size)``: what the law used of the network at each saved time (laws that report it)."""
        return np.zeros((0, 0)) if self._heard is None else self._heard[: self.count]

    @property
    def signals(self) -> np.ndarray:
        """``(T, size)``: what the law computed at each saved time that the recording keeps (laws that report it)."""
        return np.zeros((0, 0)) if self._signals is None else self._signals[: self.count]


def divergence_status(loop, X: np.ndarray, t: float, limit: float, scheme: Integrator) -> RunStatus:
    """The status of a run whose state ``X`` at ``t`` is non-finite or beyond ``limit``."""
    agent = loop.first_bad_node(X, limit)
    hint = (
        "reduce simulation.dt or use simulation.integrator = 'adaptive'"
        if scheme != Integrator.ADAPTIVE
        else "the closed loop itself is unstable: check the gains, alpha and the initial coupling weights"
    )
    return RunStatus(
        Status.DIVERGED,
        float(t),
        agent,
        f"state of agent {agent} exceeded {limit:g} or became non-finite at t = {t:.6g} s "
        f"(adaptive coupling weights can grow fast from poor initial conditions); {hint}",
    )
