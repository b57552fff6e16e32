"""The plan every chapter's design returns, and its parts that are not gains: settings, the team's groups,
initial states.

Everything here is immutable data (frozen dataclasses of numbers, arrays,
expressions and plant parameters): a plan pickles, ships to worker processes
and is shared between threads; the runtime is built from it for each run.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..enums import Engine, Integrator
from ..errors import SimulationError
from ..expressions import ExpressionVector
from ..plants.base import Plant
from ..scenarios import key as _key

__all__ = ["Plan", "SimulationSettings", "GroupSpec", "InitialStates", "ExplicitStates", "scenario_key", "law_dict"]


def scenario_key(scenario) -> str:
    """A stable content key of a resolved scenario: SHA-256 of its canonical JSON (every default filled in).

    Computed by :func:`formationkit.scenarios.key.scenario_key`, below the design, so that a study can key
    its runs without importing this module."""
    return _key.scenario_key(scenario)


#: Most fixed steps of a run (``t_end / dt``); larger counts are not exact in a double.
MAX_STEPS = 1e15


@dataclass(frozen=True)
class SimulationSettings:
    """Time span, step and recording.

    Attributes
    ----------
    t_end : float
        Final time [s].
    dt : float
        Fixed step [s] (RK4, Euler); the initial step hint for the adaptive scheme.
    save_every : float
        Recording interval [s], a multiple of ``dt``.
    integrator : Integrator
    rtol, atol : float
        Tolerances of the adaptive scheme (RK45, ``scipy.integrate.solve_ivp``).
    divergence_limit : float
        A state component beyond this magnitude counts as divergence.
    engine : Engine
        ``auto`` (compiled where it applies), ``numpy`` (the reference) or ``compiled``.
    """

    t_end: float
    dt: float
    save_every: float
    integrator: Integrator = Integrator.RK4
    rtol: float = 1e-6
    atol: float = 1e-9
    divergence_limit: float = 1e8
    engine: Engine = Engine.AUTO

    def __post_init__(self) -> None:
        if not (self.t_end > 0 and np.isfinite(self.t_end)):
            raise SimulationError(f"simulation.t_end = {self.t_end!r}: expected a finite time > 0 [s]")
        if not (0 < self.dt <= self.t_end):
            raise SimulationError(f"simulation.dt = {self.dt!r}: expected 0 < dt <= t_end = {self.t_end}")
        for name in ("t_end", "save_every"):  # step counts must be exact integers in a double
            if not (getattr(self, name) / self.dt <= MAX_STEPS):
                raise SimulationError(
                    f"simulation.{name} / dt = {getattr(self, name):g} / {self.dt:g} is more than "
                    f"{MAX_STEPS:g} steps: choose a larger simulation.dt"
                )
        if abs(self.n_steps * self.dt - self.t_end) > 1e-9 * max(1.0, self.t_end):
            raise SimulationError(
                f"simulation.t_end = {self.t_end} is not a multiple of dt = {self.dt}: choose t_end = "
                f"{self.n_steps * self.dt:g} or a dt that divides it"
            )
        if abs(self.save_stride * self.dt - self.save_every) > 1e-9 * max(1.0, self.save_every) or self.save_stride < 1:
            raise SimulationError(
                f"simulation.save_every = {self.save_every} is not a positive multiple of dt = {self.dt}: "
                f"choose e.g. {max(1, self.save_stride) * self.dt:g}"
            )

    @property
    def n_steps(self) -> int:
        return round(self.t_end / self.dt)

    @property
    def save_stride(self) -> int:
        return round(self.save_every / self.dt)

    @property
    def save_times(self) -> np.ndarray:
        """Recording times: every ``save_every`` from 0, and ``t_end`` always."""
        steps = np.arange(0, self.n_steps + 1, self.save_stride)
        if steps[-1] != self.n_steps:
            steps = np.append(steps, self.n_steps)
        return steps * self.dt


@dataclass(frozen=True, eq=False)
class GroupSpec:
    """One group of the team: a plant batched over some nodes.

    Attributes
    ----------
    name : str
    kind : str
        The registered vehicle kind.
    nodes : (m,) int array
        Node ids (0 = the leader), increasing.
    plant : Plant
    """

    name: str
    kind: str
    nodes: np.ndarray
    plant: Plant

    @property
    def has_leader(self) -> bool:
        return bool(self.nodes[0] == 0)


@dataclass(frozen=True, eq=False)
class ExplicitStates:
    """Initial follower states given one by one: ``states (m, n_vehicle_states)``."""

    states: np.ndarray

    def stacked(self, i: np.ndarray, eta: np.ndarray) -> np.ndarray:
        return self.states.T.copy()


@dataclass(frozen=True, eq=False)
class InitialStates:
    """How the initial state is drawn: per group, expressions in ``i`` and ``eta`` (or explicit states).

    Attributes
    ----------
    leader : (n_vehicle_states,) array
        ``leader.x0``.
    followers : tuple
        Per group, an :class:`~formationkit.expressions.ExpressionVector` in ``(i, eta)`` or
        :class:`ExplicitStates` for the group's followers (None for a group of the leader alone).
    coupling : ExpressionVector
        ``c_i(0)`` in ``(i, eta)``.
    """

    leader: np.ndarray
    followers: tuple[ExpressionVector | ExplicitStates | None, ...]
    coupling: ExpressionVector


@dataclass(frozen=True, eq=False)
class Plan:
    """A checked design, ready to simulate, in any chapter: pure data (the analogue of SciPy's
    ``place_poles`` result).

    Attributes
    ----------
    scenario : Scenario
    key : str
        :func:`scenario_key` of ``scenario``: equal keys, equal plans.
    team : tuple of GroupSpec
        The vehicle groups, sorted by their first node.
    topology : Topology
        The scenario's graph (chapter 2: who hears the leader's broadcast; chapter 3: the shape
        broadcast, the neighbour links following distances during the run).
    law
        The control law: a protocol of chapter 4 ((4.25), (4.34), (4.56)), chapter 2's
        :class:`~formationkit.protocols.uav_ugv.UavUgvLaw` or chapter 3's
        :class:`~formationkit.protocols.space_deployment.SpaceDeploymentLaw`.
    network : NetworkSpec or None
        The designed ``[network]`` table; None for a perfect network.
    settings : SimulationSettings
    initial : InitialStates
    design
        What the chapter's design produced besides: ``TvfDesign`` (the linear model (4.4), the graph's
        report, the formation, the leader's input, the gains and their diagnostics), ``UavUgvDesign``
        (the leader's path, the task-1 curve, the path's jumps) or ``SpaceDesign`` (the planar curve in
        space and its planarity residual).
    """

    scenario: object
    key: str
    team: tuple[GroupSpec, ...]
    topology: object
    law: object
    network: object
    settings: SimulationSettings
    initial: InitialStates
    design: object

    @classmethod
    def of(cls, scenario, team, topology, law, network, settings, initial, design) -> Plan:
        """The plan of ``scenario``, its key computed (:func:`scenario_key`).

        Parameters
        ----------
        scenario, team, topology, law, network, settings, initial, design
            As the attributes of the same names.

        Returns
        -------
        Plan
        """
        return cls(scenario, scenario_key(scenario), team, topology, law, network, settings, initial, design)

    @property
    def protocol(self):
        """The law, by chapter 4's name for it."""
        return self.law

    @property
    def mission(self):
        """The :class:`~formationkit.enums.MissionKind` of the scenario."""
        return self.scenario.mission_kind

    @property
    def warnings(self) -> tuple[str, ...]:
        """What the design warns about (it still runs)."""
        return tuple(self.design.warnings)

    def to_dict(self) -> dict:
        """Everything ``formationkit check --json`` prints (and ``plan.json`` holds): the scenario, key,
        mission and team, then the chapter's design."""
        return {
            "scenario": self.scenario.name,
            "key": self.key,
            "mission": self.mission.value,
            "team": [{"name": g.name, "kind": g.kind, "nodes": g.nodes.tolist()} for g in self.team],
            **self.design.to_dict(self),
        }


def law_dict(law) -> dict:
    """A law's equation and declared messages, for ``plan.json``."""
    return {
        "equation": law.equation,
        "messages": [{"name": m.name, "floats": m.size, "content": m.description} for m in law.messages],
    }
