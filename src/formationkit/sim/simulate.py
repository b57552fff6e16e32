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


def build_runtime(plan, rng: np.random.Generator | None = None):
    """The runtime of one run and its initial state.

    ``rng`` (default ``numpy.random.default_rng(scenario.seed)``) first draws the
    initial-state samples ``eta``; the network's randomness gets a stream spawned from it.
    """
    rng = np.random.default_rng(plan.scenario.seed) if rng is None else rng
    runtime = RUNTIMES[plan.scenario.mission_kind](plan, rng.spawn(1)[0])  # spawning draws nothing: eta is the same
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
    runtime, X0 = build_runtime(plan, rng)
    rec = integrate(runtime, X0, plan.settings, progress=progress)
    return TRAJECTORIES[plan.scenario.mission_kind](plan, runtime, rec)


def trajectory_of(plan: Plan, runtime: Runtime, rec: Recording) -> Trajectory:
    """The :class:`Trajectory` of a chapter-4 run from its runtime and recording (shared with ensembles)."""
    ex = exchange_per_step(plan.protocol, plan.topology)
    attrs = _base_attrs(plan) | {
        "floats_sent_per_agent_step": ex.floats_sent_per_agent,
        "floats_received_per_agent_step": ex.floats_received_per_agent,
    }
    return Trajectory(build_dataset(runtime, rec, attrs), rec.status, _network(plan, runtime, rec))


def _network(plan, runtime, rec: Recording) -> dict | None:
    """``metrics.json["network"]`` of a run on a ``[network]`` (None on a perfect one)."""
    if plan.network is None:
        return None
    t_end = float(rec.times[-1]) if rec.times.size else 0.0
    return network_report(runtime.channel, plan.protocol, plan.topology, plan.settings.dt, t_end)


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


def _uav_ugv_trajectory(plan: UavUgvPlan, runtime: UavUgvRuntime, rec: Recording) -> Trajectory:
    """A chapter-2 mission's :class:`Trajectory` (the robots' ``eta`` drew their friction and disturbance)."""
    floats = sum(m.size for m in plan.law.messages)
    attrs = _base_attrs(plan) | {
        "switch_time": plan.law.switch_time,
        "lambda1": plan.law.lambda1,
        "floats_sent_by_leader_step": floats,
        "floats_sent_per_agent_step": floats / plan.topology.n_nodes,
        "floats_received_per_agent_step": floats,
    }
    return Trajectory(build_uav_ugv_dataset(runtime, rec, attrs), rec.status, _network(plan, runtime, rec))


def _space_trajectory(plan: SpacePlan, runtime: SpaceRuntime, rec: Recording) -> Trajectory:
    """A chapter-3 deployment's :class:`Trajectory`."""
    floats = sum(m.size for m in plan.law.messages)
    attrs = _base_attrs(plan) | {
        "lambda1": plan.law.lambda1,
        "lambda2": plan.law.lambda2,
        "secure_distance": plan.law.secure_distance,
        "floats_sent_per_agent_step": floats,
        "floats_received_per_agent_step": floats * plan.law.neighbours,
    }
    return Trajectory(build_space_dataset(runtime, rec, attrs), rec.status, _network(plan, runtime, rec))


RUNTIMES: dict[MissionKind, Callable] = {
    MissionKind.TVF: Runtime,
    MissionKind.UAV_UGV: UavUgvRuntime,
    MissionKind.SPACE_CURVE: SpaceRuntime,
}
"""Each mission's runtime: ``RUNTIMES[kind](plan, network_rng)``."""

TRAJECTORIES: dict[MissionKind, Callable[..., Trajectory]] = {
    MissionKind.TVF: trajectory_of,
    MissionKind.UAV_UGV: _uav_ugv_trajectory,
    MissionKind.SPACE_CURVE: _space_trajectory,
}
"""How each mission's recording becomes a :class:`Trajectory`: ``TRAJECTORIES[kind](plan, runtime, recording)``."""
