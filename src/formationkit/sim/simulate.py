"""``simulate(plan) -> Trajectory``: a fresh runtime for every run."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..enums import MissionKind
from ..network.accounting import exchange_per_step, network_report
from ..synthesis.plan import Plan
from ..synthesis.space import SpacePlan
from ..synthesis.uav_ugv import UavUgvPlan
from .engine import Recording, integrate
from .runtime import Runtime
from .space import SpaceRuntime, build_space_dataset
from .trajectory import Trajectory, build_dataset
from .uav_ugv import UavUgvRuntime, build_uav_ugv_dataset

__all__ = ["simulate", "build_runtime", "trajectory_of"]


def build_runtime(plan: Plan, rng: np.random.Generator | None = None) -> tuple[Runtime, np.ndarray]:
    """The runtime of one run and its initial state.

    ``rng`` (default ``numpy.random.default_rng(scenario.seed)``) first draws the
    initial-state samples ``eta``; the network's randomness gets a stream spawned from it.
    """
    rng = np.random.default_rng(plan.scenario.seed) if rng is None else rng
    runtime = Runtime(plan, rng.spawn(1)[0])  # spawning draws nothing: eta below is the same
    return runtime, runtime.initial_state(rng)


def simulate(
    plan: Plan | UavUgvPlan | SpacePlan,
    *,
    rng: np.random.Generator | None = None,
    progress: Callable[[float], None] | None = None,
) -> Trajectory:
    """Integrate the designed closed loop and record it.

    Nothing of the run is kept on ``plan``: every call builds its own
    :class:`~formationkit.sim.runtime.Runtime` (network buffers, input history),
    so one plan may be simulated from several threads or processes at once.

    Parameters
    ----------
    plan : Plan
        From :func:`formationkit.design`.
    rng : numpy.random.Generator, optional
        Source of the initial-state samples ``eta`` and, through a spawned stream, of the
        network's loss and noise; defaults to ``numpy.random.default_rng(scenario.seed)``,
        so a run is reproducible bit for bit.
    progress : callable, optional
        Called with the simulated time [s] as the run advances.
    """
    return RUNS[plan.scenario.mission_kind](plan, rng, progress)


def _simulate_tvf(plan: Plan, rng: np.random.Generator | None, progress) -> Trajectory:
    """A chapter-4 run: the team, its protocol and the network closed into one :class:`Runtime`."""
    runtime, X0 = build_runtime(plan, rng)
    rec = integrate(runtime, X0, plan.settings, progress=progress)
    return trajectory_of(plan, runtime, rec)


def trajectory_of(plan: Plan, runtime: Runtime, rec: Recording) -> Trajectory:
    """The :class:`Trajectory` of a chapter-4 run from its runtime and recording (shared with ensembles)."""
    ex = exchange_per_step(plan.protocol, plan.topology)
    attrs = _base_attrs(plan) | {
        "floats_sent_per_agent_step": ex.floats_sent_per_agent,
        "floats_received_per_agent_step": ex.floats_received_per_agent,
    }
    network = None
    if plan.network is not None:
        t_end = float(rec.times[-1]) if rec.times.size else 0.0
        network = network_report(runtime.channel, plan.protocol, plan.topology, plan.settings.dt, t_end)
    return Trajectory(build_dataset(runtime, rec, attrs), rec.status, network)


def _base_attrs(plan: Plan | UavUgvPlan | SpacePlan) -> dict:
    """The attributes every run's Dataset has, ``mission`` (:class:`~formationkit.enums.MissionKind`) first."""
    return {
        "mission": plan.scenario.mission_kind.value,
        "scenario": plan.scenario.name,
        "plan_key": plan.key,
        "protocol": plan.protocol.equation,
        "integrator": plan.settings.integrator.value,
        "dt": plan.settings.dt,
    }


def _simulate_mission(plan: UavUgvPlan, rng: np.random.Generator | None, progress) -> Trajectory:
    """A chapter-2 mission: the robots' ``eta`` (friction and disturbance) are drawn from ``rng``."""
    rng = np.random.default_rng(plan.scenario.seed) if rng is None else rng
    runtime = UavUgvRuntime(plan)
    rec = integrate(runtime, runtime.initial_state(rng), plan.settings, progress=progress)
    floats = sum(m.size for m in plan.law.messages)
    attrs = _base_attrs(plan) | {
        "switch_time": plan.law.switch_time,
        "lambda1": plan.law.lambda1,
        "floats_sent_by_leader_step": floats,
        "floats_sent_per_agent_step": floats / plan.topology.n_nodes,
        "floats_received_per_agent_step": floats,
    }
    return Trajectory(build_uav_ugv_dataset(runtime, rec, attrs), rec.status, None)


def _simulate_space(plan: SpacePlan, rng: np.random.Generator | None, progress) -> Trajectory:
    """A chapter-3 deployment; ``rng`` draws the ``eta`` the initial-state expressions may use."""
    rng = np.random.default_rng(plan.scenario.seed) if rng is None else rng
    runtime = SpaceRuntime(plan)
    rec = integrate(runtime, runtime.initial_state(rng), plan.settings, progress=progress)
    floats = sum(m.size for m in plan.law.messages)
    attrs = _base_attrs(plan) | {
        "lambda1": plan.law.lambda1,
        "lambda2": plan.law.lambda2,
        "secure_distance": plan.law.secure_distance,
        "floats_sent_per_agent_step": floats,
        "floats_received_per_agent_step": floats * plan.law.neighbours,
    }
    return Trajectory(build_space_dataset(runtime, rec, attrs), rec.status, None)


RUNS: dict[MissionKind, Callable[..., Trajectory]] = {
    MissionKind.TVF: _simulate_tvf,
    MissionKind.UAV_UGV: _simulate_mission,
    MissionKind.SPACE_CURVE: _simulate_space,
}
"""How each mission is run: ``RUNS[kind](plan, rng, progress) -> Trajectory``."""
