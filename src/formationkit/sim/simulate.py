"""``simulate(plan) -> Trajectory``."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..synthesis.plan import Plan
from ..network.accounting import exchange_per_step, network_report
from .engine import integrate
from .trajectory import Trajectory, build_dataset

__all__ = ["simulate"]


def simulate(
    plan: Plan,
    *,
    rng: np.random.Generator | None = None,
    progress: Callable[[float], None] | None = None,
) -> Trajectory:
    """Integrate the designed closed loop and record it.

    Parameters
    ----------
    plan : Plan
        From :func:`formationkit.design`.
    rng : numpy.random.Generator, optional
        Source of the initial-state samples ``eta``; defaults to
        ``numpy.random.default_rng(scenario.seed)``, so a run is reproducible bit for bit.
    progress : callable, optional
        Called with the simulated time [s] as the run advances.
    """
    rng = np.random.default_rng(plan.scenario.seed) if rng is None else rng
    X0 = plan.initial_state(rng)
    plan.loop.reset(rng.spawn(1)[0], plan.settings)      # network randomness: its own stream
    rec = integrate(plan.loop, X0, plan.settings, progress=progress)
    ex = exchange_per_step(plan.protocol, plan.topology)
    attrs = {
        "scenario": plan.scenario.name,
        "protocol": plan.protocol.equation,
        "integrator": plan.settings.integrator.value,
        "dt": plan.settings.dt,
        "floats_sent_per_agent_step": ex.floats_sent_per_agent,
        "floats_received_per_agent_step": ex.floats_received_per_agent,
    }
    network = network_report(plan, rec) if plan.scenario.network is not None else None
    return Trajectory(build_dataset(plan.loop, rec, attrs), rec.status, network)
