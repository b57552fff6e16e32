"""``simulate(plan) -> Trajectory``: a fresh runtime for every run."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..enums import MissionKind
from ..network.accounting import exchange_per_step, network_report
from ..synthesis.plan import Plan
from .engine import Recording, integrate
from .runtime import Runtime
from .space import SpaceLoop
from .trajectory import Trajectory, build_dataset
from .tvf import TvfLoop
from .uav_ugv import UavUgvLoop

__all__ = ["simulate", "build_runtime", "trajectory_of"]


def build_runtime(plan, rng: np.random.Generator | None = None) -> tuple[Runtime, np.ndarray]:
    """The runtime of one run (its mission's closed loop, :data:`LOOPS`) and its initial state.

    ``rng`` (default ``numpy.random.default_rng(scenario.seed)``) first draws the
    initial-state samples ``eta``; the network's randomness gets a stream spawned from it.
    """
    rng = np.random.default_rng(plan.scenario.seed) if rng is None else rng
    loop = LOOPS[plan.scenario.mission_kind](plan)
    runtime = Runtime(plan, rng.spawn(1)[0], loop)  # spawning draws nothing: eta below is the same
    return runtime, runtime.initial_state(rng)


def simulate(
    plan: Plan,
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
    return trajectory_of(plan, runtime, rec)


def trajectory_of(plan, runtime: Runtime, rec: Recording, indexes: dict | None = None) -> Trajectory:
    """The :class:`Trajectory` of a run from its runtime and recording (shared with ensembles, whose
    members share their coordinate ``indexes``: see :func:`~formationkit.sim.trajectory.assemble_dataset`)."""
    attrs = _base_attrs(plan) | ATTRS[plan.scenario.mission_kind](plan)
    return Trajectory(build_dataset(runtime, rec, attrs, indexes), rec.status, _network(plan, runtime, rec))


def _network(plan, runtime: Runtime, rec: Recording) -> dict | None:
    """``metrics.json["network"]`` of a run on a ``[network]`` (None on a perfect one)."""
    if plan.network is None:
        return None
    t_end = float(rec.times[-1]) if rec.times.size else 0.0
    return network_report(runtime.channel, plan.protocol, plan.topology, plan.settings.dt, t_end)


def _base_attrs(plan) -> dict:
    """The attributes every run's Dataset has, ``mission`` (:class:`~formationkit.enums.MissionKind`) first."""
    return {
        "mission": plan.scenario.mission_kind.value,
        "scenario": plan.scenario.name,
        "plan_key": plan.key,
        "protocol": plan.protocol.equation,
        "integrator": plan.settings.integrator.value,
        "dt": plan.settings.dt,
    }


def _tvf_attrs(plan) -> dict:
    """Chapter 4: the floats each agent sends and receives per step on the scenario's graph."""
    ex = exchange_per_step(plan.protocol, plan.topology)
    return {
        "floats_sent_per_agent_step": ex.floats_sent_per_agent,
        "floats_received_per_agent_step": ex.floats_received_per_agent,
    }


def _uav_ugv_attrs(plan) -> dict:
    """Chapter 2: the switch time, the deployment rate and the leader's broadcast per step."""
    floats = sum(m.size for m in plan.law.messages)
    return {
        "switch_time": plan.law.switch_time,
        "lambda1": plan.law.lambda1,
        "floats_sent_by_leader_step": floats,
        "floats_sent_per_agent_step": floats / plan.topology.n_nodes,
        "floats_received_per_agent_step": floats,
    }


def _space_attrs(plan) -> dict:
    """Chapter 3: the law's rates and secure distance, and each robot's position to its neighbours per step."""
    floats = sum(m.size for m in plan.law.messages)
    return {
        "lambda1": plan.law.lambda1,
        "lambda2": plan.law.lambda2,
        "secure_distance": plan.law.secure_distance,
        "floats_sent_per_agent_step": floats,
        "floats_received_per_agent_step": floats * plan.law.neighbours,
    }


LOOPS: dict[MissionKind, Callable] = {
    MissionKind.TVF: TvfLoop,
    MissionKind.UAV_UGV: UavUgvLoop,
    MissionKind.SPACE_CURVE: SpaceLoop,
}
"""Each mission's closed loop: ``LOOPS[kind](plan)``, one per run."""

ATTRS: dict[MissionKind, Callable[..., dict]] = {
    MissionKind.TVF: _tvf_attrs,
    MissionKind.UAV_UGV: _uav_ugv_attrs,
    MissionKind.SPACE_CURVE: _space_attrs,
}
"""What each mission adds to its Dataset's attributes: ``ATTRS[kind](plan)``."""
