"""Turning a scenario's tables into designed specifications (the parts of ``design`` that are not gains).

Every builder validates what it reads and raises :class:`ScenarioError` or
:class:`AssumptionError` naming the scenario key; domain errors of the
models (:class:`~formationkit.errors.ModelError`) get the key prefixed here.
"""

from __future__ import annotations

import re

import numpy as np

from ..dynamics.linear import LinearAgent
from ..errors import AssumptionError, FormationError, ScenarioError, TopologyError
from ..expressions import ExpressionVector
from ..graphs import Topology
from ..network.history import PiecewiseDelay
from ..network.schedule import TopologySchedule
from ..network.spec import NetworkSpec
from ..plants.registry import PlantContext, capable_entry, plant_parameters
from ..scenarios.schema import Scenario
from ..shapes.offsets import NAMED_GROUPS, ExpressionOffsets, Formation, FormationPhase, PolygonOffsets
from .checks import check_delays
from .specs import ExplicitStates, GroupSpec, SimulationSettings

__all__ = [
    "keyed_error",
    "build_settings",
    "build_team",
    "build_topology",
    "build_formation",
    "build_leader_input",
    "input_bound",
    "build_network",
    "build_law_network",
    "build_initial_states",
    "check_initial_coupling",
]


def build_settings(scenario: Scenario) -> SimulationSettings:
    s = scenario.simulation
    try:
        return SimulationSettings(
            s.t_end, s.dt, s.save_every or s.dt, s.integrator, s.rtol, s.atol, s.divergence_limit, s.engine
        )
    except FormationError as exc:
        raise ScenarioError(str(exc)) from None


def keyed_error(where: str, params: dict, exc: Exception) -> ScenarioError:
    """A model's error with its scenario key: ``agents.A has shape ...``, ``agents.quadrotor: ...``."""
    text = str(exc)
    first = re.match(r"([A-Za-z_]\w*)(\[\d+\])?\b", text)
    if first and first.group(1) in params:
        return ScenarioError(f"{where}.{text}")
    return ScenarioError(f"{where}: {text}")


def _fleet_tables(scenario: Scenario, virtual_leader: bool = False) -> list[tuple[str, str, object, list[int], object]]:
    """``(where, name, table, nodes, initial)`` per group; ``[agents]`` is one group over every node.

    With ``virtual_leader`` node 0 belongs to no group (chapter 3: the curve's centre).
    """
    N = scenario.graph.followers
    if scenario.agents is not None:
        return [("agents", scenario.agents.kind, scenario.agents, list(range(N + 1)), scenario.initial.x)]
    out = []
    for k, g in enumerate(scenario.groups):
        initial = g.initial if g.initial is not None else (scenario.initial.x if scenario.initial else None)
        out.append((f"groups[{k}]", g.name, g, sorted(g.nodes), initial))
    owner: dict[int, str] = {}
    for where, name, _, nodes, _ in out:
        for i in nodes:
            if i > N:
                raise ScenarioError(f"{where}.nodes lists node {i}: the graph has nodes 0..{N} (graph.followers = {N})")
            if i in owner:
                raise ScenarioError(f"node {i} is in two groups, {owner[i]!r} and {name!r}: give each node one group")
            owner[i] = name
    missing = sorted(set(range(1 if virtual_leader else 0, N + 1)) - owner.keys())
    if missing:
        raise ScenarioError(f"nodes {missing} are in no group: every node 0..{N} needs one (groups[k].nodes)")
    return out


def build_team(scenario: Scenario, settings: SimulationSettings) -> tuple[tuple[GroupSpec, ...], LinearAgent]:
    """The team's groups with their plants, and the common linear model (4.4) the protocol is designed for.

    Raises
    ------
    ScenarioError
        Unknown vehicle kind, bad parameters (with the key), nodes in no group or in two,
        a ``simulation.dt`` too large for a plant, or groups whose linear models differ.
    """
    leader = scenario.leader
    groups = []
    for where, name, table, nodes, _ in _fleet_tables(scenario):
        entry = capable_entry(
            table.kind, "build", where=f"{where}.kind", role="be a chapter-4 agent (it exposes no linear model (4.4))"
        )
        carries_leader = nodes[0] == 0
        context = PlantContext(
            dt=settings.dt,
            leader_state=tuple(leader.x0) if carries_leader else None,
            leader_input=tuple(leader.input) if carries_leader and leader.input is not None else None,
        )
        params, params_where = plant_parameters(entry, table, where)
        try:
            plant = entry.build(params, context)
        except ScenarioError:
            raise
        except FormationError as exc:
            raise keyed_error(params_where, params, exc) from None
        try:
            plant.check_step(settings.dt)
        except FormationError as exc:
            raise ScenarioError(f"simulation.dt: {exc}") from None
        groups.append(GroupSpec(name, table.kind, np.asarray(nodes, dtype=np.int64), plant))
    groups.sort(key=lambda g: int(g.nodes[0]))
    model = groups[0].plant.model
    for g in groups[1:]:
        m = g.plant.model
        if not (
            m.A.shape == model.A.shape
            and m.B.shape == model.B.shape
            and m.C.shape == model.C.shape
            and np.allclose(m.A, model.A)
            and np.allclose(m.B, model.B)
            and np.allclose(m.C, model.C)
        ):
            raise ScenarioError(
                f"group {g.name!r} ({g.kind}) has a linear model (4.4) different from group {groups[0].name!r} "
                f"({groups[0].kind}): the protocols of chapter 4 need one model (A, B, C) for every agent; "
                f"here A is {m.A.tolist()} against {model.A.tolist()}"
            )
    return tuple(groups), model


def build_initial_states(scenario: Scenario, team: tuple[GroupSpec, ...], *, virtual_leader: bool = False):
    """Per group, the initial follower states: expressions in ``(i, eta)`` or explicit states."""
    tables = {
        name: (where, nodes, initial) for where, name, _, nodes, initial in _fleet_tables(scenario, virtual_leader)
    }
    out = []
    for g in team:
        where, nodes, initial = tables[g.name]
        key = "initial.x" if where == "agents" else f"{where}.initial"
        n_states = g.plant.n_vehicle_states
        m = sum(1 for i in nodes if i > 0)
        if m == 0:
            out.append(None)
            continue
        if initial is None:
            raise ScenarioError(
                f"{key} is missing: give the initial states of group {g.name!r} "
                f"({n_states} expressions in i and eta), or a top-level [initial] table"
            )
        if initial and isinstance(initial[0], list):
            states = np.asarray(initial, dtype=float)
            if states.shape != (m, n_states):
                raise ScenarioError(
                    f"{key} is a {states.shape} array of states: expected one state of {n_states} entries for each "
                    f"of the {m} followers, or {n_states} expressions in i and eta"
                )
            out.append(ExplicitStates(states))
        else:
            if len(initial) != n_states:
                raise ScenarioError(f"{key} has {len(initial)} entries: expected n = {n_states}")
            out.append(ExpressionVector.from_strings(initial, symbols=("i", "eta"), where=key))
    return tuple(out)


def build_topology(scenario: Scenario) -> Topology:
    """The graph of ``[graph]`` (edges or adjacency), node 0 the leader."""
    g = scenario.graph
    try:
        if g.edges is not None:
            return Topology.from_edges(g.followers, g.edges)
        topo = Topology.from_adjacency(np.asarray(g.adjacency, float))
    except TopologyError as exc:
        raise ScenarioError(f"graph.{'edges' if g.edges is not None else 'adjacency'}: {exc}") from None
    if topo.n_followers != g.followers:
        raise ScenarioError(
            f"graph.adjacency is {topo.n_nodes}x{topo.n_nodes}: expected {g.followers + 1}x{g.followers + 1} "
            f"(graph.followers = {g.followers} plus the leader)"
        )
    return topo


def _groups(spec, n_followers: int, where: str) -> tuple[tuple[int, ...], ...]:
    if isinstance(spec, str):
        if spec == "polygon":
            return tuple((i,) for i in range(1, n_followers + 1))
        if spec not in NAMED_GROUPS:
            raise ScenarioError(f"{where} = {spec!r}: expected one of {sorted(NAMED_GROUPS) + ['polygon']} or a list")
        groups = NAMED_GROUPS[spec]
    else:
        groups = tuple(tuple(int(k) for k in g) for g in spec)
    if len(groups) != n_followers:
        raise ScenarioError(f"{where} lists {len(groups)} followers: expected graph.followers = {n_followers}")
    return groups


def build_formation(scenario: Scenario, agent: LinearAgent) -> Formation:
    """The formation schedule ``h_i(t)`` of ``[formation]`` (Definition 4.8), for the model ``agent``."""
    fs = scenario.formation
    N = scenario.graph.followers
    phases, start = [], 0.0
    for k, ph in enumerate(fs.phases):
        where = f"formation.phases[{k}]"
        end = float(ph.until) if ph.until is not None else np.inf
        if ph.until is None and k != len(fs.phases) - 1:
            raise ScenarioError(f"{where}.until is missing: only the last phase may run for ever")
        if end <= start:
            raise ScenarioError(f"{where}.until = {end:g}: expected phases in increasing time order (> {start:g})")
        if ph.h is not None:
            if len(ph.h) != agent.n:
                raise ScenarioError(f"{where}.h has {len(ph.h)} entries: expected n = {agent.n} (one per state)")
            offsets = ExpressionOffsets.from_strings(N, ph.h, where=f"{where}.h")
        else:
            q = len(fs.anchor)
            if q != agent.q or agent.n % q:
                raise ScenarioError(
                    f"formation.anchor has {q} components: a polygon needs q = {agent.q} (outputs) and a state "
                    f"made of stacked output derivatives (n = {agent.n} a multiple of q); give offsets h instead"
                )
            n_anchors = fs.n_anchors or N
            offsets = PolygonOffsets(
                tuple(fs.anchor),
                n_anchors,
                _groups(ph.groups, N, f"{where}.groups"),
                str(ph.scale),
                str(fs.omega),
                agent.n // q,
                where=where,
            )
        phases.append(FormationPhase(start, end, offsets))
        start = end
    return Formation(tuple(phases))


def build_leader_input(scenario: Scenario, agent: LinearAgent, extra: int) -> ExpressionVector | None:
    """``u_0(t)`` (``p`` expressions in ``t``), None for zero; ``extra`` further entries are the leader plant's own."""
    spec = scenario.leader.input
    if spec is None:
        return None
    if extra and len(spec) in range(agent.p, agent.p + extra + 1):
        spec = spec[: agent.p]  # the rest is read by the leader's plant (a quadrotor's vertical acceleration)
    elif len(spec) != agent.p:
        raise ScenarioError(
            f"leader.input has {len(spec)} entries: expected p = {agent.p} (one per input)"
            + (f" or up to p + {extra} (with the leader vehicle's own inputs)" if extra else "")
        )
    u0 = ExpressionVector.from_strings(spec, symbols=("t",), where="leader.input")
    return None if u0.is_constant and not np.any(u0(0.0)) else u0


def input_bound(u0: ExpressionVector | None, t_end: float) -> float:
    """``max ||u_0(t)||`` on a fine grid of ``[0, t_end]`` (and a little beyond, for safety)."""
    if u0 is None:
        return 0.0
    ts = np.linspace(0.0, t_end, 20001)
    return float(np.linalg.norm(u0(ts), axis=-1).max())


def build_network(scenario: Scenario, topology: Topology, protocol, settings: SimulationSettings):
    """The designed ``[network]`` table: ``(NetworkSpec or None, cut-off intervals)``; None for a perfect network.

    Raises
    ------
    ScenarioError
        Bad schedules or delays.
    AssumptionError
        A time-varying topology for a protocol that cannot run on one.
    """
    net = scenario.network
    if net is None:
        return None, ()
    schedule = None
    faults = [(f.time, f.link, f.agent) for f in net.faults]
    if net.schedule is not None or faults:
        intervals = (
            [(it.start, it.edges) for it in net.schedule]
            if net.schedule is not None
            else [
                (
                    0.0,
                    [
                        [int(j), int(i), float(w)]
                        for j, i, w in zip(topology.sources, topology.targets, topology.weights)
                    ],
                )
            ]
        )
        schedule = TopologySchedule.build(topology.n_followers, intervals, faults)
    output_delay = PiecewiseDelay(net.output_delay, where="network.output_delay")
    input_delay = PiecewiseDelay(net.input_delay, where="network.input_delay")
    check_delays(output_delay, "network.output_delay", settings)
    check_delays(input_delay, "network.input_delay", settings)
    horizons = {}
    for name, d in (("output_delay", output_delay), ("input_delay", input_delay)):
        horizons[name] = 0.0
        if d.active:
            high, low = d.maximum(settings.t_end)
            if low < 0:
                raise ScenarioError(f"network.{name} becomes negative ({low:g} s): a delay must be >= 0")
            # a delay longer than the run reaches back before t = 0, where a history holds its first sample:
            # t_end / dt samples hold the whole run, so a longer buffer (1e6 s of delay) is never needed
            horizons[name] = min(high, settings.t_end)
    time_varying = schedule is not None or net.range is not None
    if net.schedule is not None and net.schedule[-1].end is not None and net.schedule[-1].end < settings.t_end:
        raise ScenarioError(
            f"network.schedule[{len(net.schedule) - 1}].end = {net.schedule[-1].end:g} is before simulation.t_end = "
            f"{settings.t_end:g}: omit the last interval's end (it then lasts for ever) or add an interval"
        )
    if time_varying and protocol.needs_leader_difference:
        raise AssumptionError(
            f"protocol {protocol.equation} needs every follower to hear the leader at all times; a time-varying "
            "topology (network.schedule, network.range or faults) can take leader links away: use protocol "
            "'observer' (4.34)"
        )
    if time_varying and protocol.edge_fields:
        raise AssumptionError(
            f"protocol {protocol.equation} keeps one coupling weight per link and cannot run on a time-varying "
            "topology (network.schedule, network.range or link faults): use protocol 'observer' (4.34)"
        )
    spec = NetworkSpec(
        schedule=schedule,
        link_range=None if net.range is None else (net.range.radius, net.range.hysteresis),
        output_delay=output_delay if output_delay.active else None,
        input_delay=input_delay if input_delay.active else None,
        loss=net.loss,
        noise_std=net.noise.std if net.noise else 0.0,
        horizon=horizons["output_delay"],
        input_horizon=horizons["input_delay"],
    )
    cut = tuple(schedule.no_spanning_tree(settings.t_end)) if schedule is not None else ()
    return spec, cut


def build_law_network(
    scenario: Scenario, topology: Topology, law, settings: SimulationSettings, *, unsupported: dict[str, str]
) -> NetworkSpec | None:
    """The ``[network]`` table of a mission whose law allows only some of its entries (chapters 2 and 3).

    Parameters
    ----------
    unsupported : mapping of entry name to reason
        ``[network]`` entries (``schedule``, ``range``, ``output_delay``, ``input_delay``, ``loss``,
        ``faults``, ``noise``, or ``loss.links=leader``) the mission refuses, with why.

    Raises
    ------
    ScenarioError
        An unsupported entry is given (the message names it and says why), or any error of
        :func:`build_network`.
    """
    net = scenario.network
    if net is None:
        return None
    entries = ("schedule", "range", "output_delay", "input_delay", "loss", "faults", "noise")
    given = {name for name in entries if getattr(net, name)}
    if net.loss is not None and net.loss.links == "leader":
        given.add("loss.links=leader")
    for name, reason in unsupported.items():
        if name in given:
            shown = "network.loss.links = 'leader'" if name == "loss.links=leader" else f"network.{name}"
            raise ScenarioError(f"{shown}: {reason}")
    spec, _ = build_network(scenario, topology, law, settings)
    return spec


def check_initial_coupling(c_expr: ExpressionVector, n_followers: int, lower: float) -> None:
    """``c_i(0) > 0`` (Theorems 4.16, 4.18, 4.22), ``>= 1`` for (4.56) (Theorem 4.27), for every i and eta."""
    i = np.arange(1, n_followers + 1, dtype=float)
    values = np.concatenate([c_expr.stacked(i, np.full(i.shape, eta))[0] for eta in (0.0, 0.5, 1.0)])
    worst = float(values.min())
    ok = worst >= lower if lower > 0 else worst > 0
    if not ok:
        need = f">= {lower:g} (Theorem 4.27)" if lower > 0 else "> 0"
        raise AssumptionError(
            f"protocol.c0 = {c_expr.exprs[0]} gives c_i(0) = {worst:g} for some follower: "
            f"the initial coupling weights must be {need}"
        )
