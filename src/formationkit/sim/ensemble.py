"""Ensembles: runs of one structure integrated together, split back into per-run trajectories.

Monte Carlo over seeds and initial states, gain sweeps and formation sweeps repeat one structure:
the same fleet size, agent model sizes and protocol kind, with different seeds, initial states, gains,
graphs or formation parameters.  :func:`simulate_ensemble` stacks such runs on the agent axis (each
member's nodes a block of a block-diagonal graph) and integrates them in one compiled engine run
(:class:`~formationkit.sim.compiled.CompiledBatch`), then cuts the record back into one
:class:`~formationkit.sim.trajectory.Trajectory` per run.  Each member's arithmetic is that of its
run alone, so every trajectory equals ``simulate(plan)`` bit for bit, status included (a member
that diverges stops there; the others go on).  Runs that cannot be batched (:func:`batch_key` is
None) are simulated one by one.

Example
-------
>>> plans = [design(load_scenario("ch4-ex1-designed", overrides={"seed": s})) for s in range(100)]  # doctest: +SKIP
>>> trajectories = simulate_ensemble(plans)                                                          # doctest: +SKIP
"""

from __future__ import annotations

from collections.abc import Callable, Hashable, Sequence

from ..enums import MissionKind
from ..synthesis.plan import Plan
from .compiled import CompiledBatch, has_delays, plant_kind, protocol_mode, uses_compiled
from .simulate import build_runtime, simulate, trajectory_of
from .trajectory import Trajectory

__all__ = ["RECORD_FLOATS", "batch_key", "simulate_ensemble"]

#: Floats of saved states and inputs one batch may hold (a larger group is integrated in several batches).
RECORD_FLOATS = 25_000_000


def batch_key(plan) -> Hashable | None:
    """What runs must share to be integrated in one batch; None when ``plan`` cannot be batched.

    Plans with equal keys have the same protocol kind (and switching or boundary layer), plant kind
    (linear agents, or quadrotors of one rotational model), model sizes ``(n, p, q)``, fleet size, state size (for (4.11) the number of edges) and simulation
    settings (``t_end``, ``dt``, ``save_every``, ``divergence_limit``, ``engine``).  A plan is batched
    only where ``simulate(plan)`` runs on the compiled kernel
    (:func:`~formationkit.sim.compiled.uses_compiled`): a chapter-4 plan of one group of linear
    agents or quadrotors on a perfect network, integrated with RK4.

    Parameters
    ----------
    plan : Plan

    Returns
    -------
    hashable or None
    """
    if plan.scenario.mission_kind is not MissionKind.TVF or not uses_compiled(plan) or has_delays(plan):
        return None  # (a run with delays is compiled one per kernel call: its histories are its own)
    a = plan.design.agent
    proto = plan.protocol
    s = plan.settings
    n_edges = plan.topology.n_edges if proto.edge_fields else 0
    plant = plan.team[0].plant
    return (
        "compiled",
        protocol_mode(proto),
        bool(proto.smooth),
        plant_kind(plant),
        plant.n_states,
        a.n,
        a.p,
        a.q,
        plan.topology.n_nodes,
        n_edges,
        s.t_end,
        s.dt,
        s.save_every,
        s.divergence_limit,
        s.engine.value,
    )


def _record_floats(plan: Plan) -> int:
    """Floats of one run's saved states and inputs."""
    n_saves = plan.settings.save_times.size
    n_nodes = plan.topology.n_nodes
    a = plan.design.agent
    width = sum(f.size for f in plan.protocol.fields)
    size = (plan.team[0].plant.n_states + width) * n_nodes + (plan.topology.n_edges if plan.protocol.edge_fields else 0)
    return n_saves * (size + a.p * n_nodes)


def simulate_ensemble(plans: Sequence, progress: Callable[[int, int], None] | None = None) -> list[Trajectory]:
    """Simulate every plan, batching those of one structure; the trajectories in the plans' order.

    Each trajectory equals ``simulate(plan)`` bit for bit (``rng`` the default of the plan's
    scenario seed).  Plans are grouped by :func:`batch_key`; a group is integrated in one compiled
    engine run per at most :data:`RECORD_FLOATS` floats of records, a plan without a key on its own.

    Parameters
    ----------
    plans : sequence of Plan
    progress : callable, optional
        Called as ``progress(done, total)`` with the number of runs finished whenever some finish.

    Returns
    -------
    list of Trajectory
        ``out[k]`` is the run of ``plans[k]``.
    """
    plans = list(plans)
    total = len(plans)
    out: list[Trajectory | None] = [None] * total
    groups: dict[Hashable, list[int]] = {}
    alone: list[int] = []
    for k, plan in enumerate(plans):
        key = batch_key(plan)
        if key is None:
            alone.append(k)
        else:
            groups.setdefault(key, []).append(k)
    done = 0
    for members in groups.values():
        indexes: dict = {}  # the members' coordinate indexes (times, agents, components), made once
        per_batch = max(1, RECORD_FLOATS // max(1, _record_floats(plans[members[0]])))
        for lo in range(0, len(members), per_batch):
            batch = members[lo : lo + per_batch]
            built = [build_runtime(plans[k]) for k in batch]
            recordings = CompiledBatch(built, plans[batch[0]].settings).run()
            for k, (runtime, _), rec in zip(batch, built, recordings):
                out[k] = trajectory_of(plans[k], runtime, rec, indexes)
            done += len(batch)
            if progress is not None:
                progress(done, total)
    for k in alone:
        out[k] = simulate(plans[k])
        done += 1
        if progress is not None:
            progress(done, total)
    return out  # type: ignore[return-value]
