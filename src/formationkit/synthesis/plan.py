"""``design(scenario) -> Plan``: check every assumption, design the gains, close the loop.

Nothing is simulated before all checks pass; each failed check raises an
error that names the assumption (``AssumptionError``) or the design step
(``DesignError``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..controllers.quadrotor_cascade import CascadeController, GuidanceMode
from ..dynamics.linear import LinearAgent
from ..dynamics.quadrotor import N_STATES, Quadrotor, QuadrotorParams
from ..dynamics.quadrotor_plant import QuadrotorPlant, altitude_profile
from ..errors import AssumptionError, FormationError, ScenarioError, TopologyError
from ..expressions import ExpressionVector, parse
from ..graphs import Topology, TopologyReport
from ..protocols.common import ObserverGains
from ..protocols.edge_adaptive import EdgeAdaptiveProtocol
from ..protocols.full_access import FullAccessProtocol
from ..protocols.observer_tvf import LeaderInputProtocol, ObserverProtocol
from ..scenarios.schema import ProtocolKind, Scenario, SwitchingKind
from ..shapes.offsets import (
    NAMED_GROUPS,
    ExpressionOffsets,
    Formation,
    FormationPhase,
    PhaseCompatibility,
    PolygonOffsets,
    check_compatibility,
)
from ..network.channel import NetworkChannel
from ..network.history import PiecewiseDelay
from ..network.schedule import CutOffInterval, TopologySchedule
from ..sim.closed_loop import ClosedLoop
from ..sim.engine import SimulationSettings
from .checks import require_detectable, require_stabilizable
from .gains import feedback_gain
from .lmi import solve_lyapunov_lmi, solve_observer_lmi

__all__ = ["Gains", "Diagnostics", "Plan", "design", "build_topology", "build_formation"]


@dataclass(frozen=True)
class Gains:
    """Designed gains (Algorithm 4.21; Theorems 4.16, 4.18, 4.22, 4.27).

    Attributes
    ----------
    K : (p, n) array      ``A + B K`` Hurwitz
    Q : (n, n) array      LMI (4.41)
    F : (n, q) array      ``-Q^-1 C^T``
    P : (n, n) array      ``Q^-1``, the ``P`` of (4.15) and Theorems 4.16/4.18
    S : (n, n) array or None   LMI (4.59), protocol (4.56) only
    alpha : float or None      switching gain of (4.56)
    Gamma : (q, q) array  ``I_q``
    """

    K: np.ndarray
    Q: np.ndarray
    F: np.ndarray
    P: np.ndarray
    S: np.ndarray | None
    alpha: float | None
    Gamma: np.ndarray

    def to_dict(self) -> dict:
        out = {k: (None if v is None else np.asarray(v).tolist()) for k, v in
               (("K", self.K), ("F", self.F), ("Q", self.Q), ("P", self.P), ("S", self.S), ("Gamma", self.Gamma))}
        out["alpha"] = self.alpha
        return out


def _eig_list(values: np.ndarray) -> list:
    return [[float(v.real), float(v.imag)] for v in np.sort_complex(np.asarray(values, complex))]


@dataclass(frozen=True)
class Diagnostics:
    """Evidence that the design meets the theorem's conditions.

    Attributes
    ----------
    closed_loop_eigenvalues : eigenvalues of ``A + B K``
    observer_eigenvalues : eigenvalues of ``A + F C`` (Hurwitz by (4.55))
    lmi_4_41 : dict with ``max_eig_W`` (< 0) and ``min_eig_Q`` (> 0)
    lmi_4_59 : dict or None, ``max_eig`` (< 0) and ``min_eig_S`` (> 0)
    leader_input_bound : float, ``max ||u_0(t)||`` sampled over the run
    compatibility : per phase, the (4.5) residual and fitted ``K_h``
    no_spanning_tree : intervals of the network schedule in which Assumption 4.17 fails
    warnings : conditions outside the theorem that do not stop the run
    """

    closed_loop_eigenvalues: np.ndarray
    observer_eigenvalues: np.ndarray
    lmi_4_41: dict
    lmi_4_59: dict | None
    leader_input_bound: float
    compatibility: tuple[PhaseCompatibility, ...]
    no_spanning_tree: tuple[CutOffInterval, ...] = ()
    warnings: tuple[str, ...] = ()

    def to_dict(self) -> dict:
        return {
            "closed_loop_eigenvalues": _eig_list(self.closed_loop_eigenvalues),
            "observer_eigenvalues": _eig_list(self.observer_eigenvalues),
            "lmi_4_41": self.lmi_4_41,
            "lmi_4_59": self.lmi_4_59,
            "leader_input_bound": self.leader_input_bound,
            "compatibility": [c.to_dict() for c in self.compatibility],
            "no_spanning_tree_intervals": [c.to_dict() for c in self.no_spanning_tree],
            "warnings": list(self.warnings),
        }


@dataclass(frozen=True, eq=False)
class Plan:
    """A checked design, ready to simulate (the analogue of SciPy's ``place_poles`` result).

    Attributes
    ----------
    scenario : Scenario
    agent : LinearAgent
    topology : Topology
    topology_report : TopologyReport
    formation : Formation
    gains : Gains
    diagnostics : Diagnostics
    loop : ClosedLoop
    settings : SimulationSettings
    """

    scenario: Scenario
    agent: LinearAgent
    topology: Topology
    topology_report: TopologyReport
    formation: Formation
    gains: Gains
    diagnostics: Diagnostics
    loop: ClosedLoop
    settings: SimulationSettings
    _initial: tuple = field(repr=False, default=())

    @property
    def protocol(self):
        return self.loop.protocol

    def initial_state(self, rng: np.random.Generator) -> np.ndarray:
        """Flat initial state; ``eta`` (one U[0, 1) sample per follower) is drawn from ``rng``."""
        x_expr, c_expr = self._initial
        N = self.topology.n_followers
        eta = rng.random(N)
        i = np.arange(1, N + 1, dtype=float)
        loop = self.loop
        vehicles = np.empty((len(self.scenario.leader.x0), N + 1))
        vehicles[:, 0] = np.asarray(self.scenario.leader.x0, float)
        vehicles[:, 1:] = x_expr.stacked(i, eta)
        plant_init = getattr(loop.plant, "initial_state", None)
        x = plant_init(vehicles) if plant_init is not None else vehicles
        z = np.zeros((loop.width_z, N))
        ze = None
        c0 = c_expr.stacked(i, eta)[0]
        slices = loop.field_slices()
        if "c" in slices:
            z[slices["c"].start - loop.n_plant] = c0
        if loop.width_e:
            ze = np.full((loop.width_e, loop.n_edge_states), float(c0[0]))
        return loop.pack(x, z, ze)

    def to_dict(self) -> dict:
        """Everything ``formationkit check --json`` prints."""
        p = self.protocol
        return {
            "scenario": self.scenario.name,
            "protocol": {"kind": self.scenario.protocol.kind.value, "equation": p.equation,
                         "output_only": not p.uses_state,
                         "messages": [{"name": m.name, "floats": m.size, "content": m.description}
                                      for m in p.messages]},
            "gains": self.gains.to_dict(),
            "diagnostics": self.diagnostics.to_dict(),
            "topology": {**self.topology_report.to_dict(), "followers": self.topology.n_followers,
                         "edges": self.topology.n_edges},
        }


class _ExplicitStates:
    """Initial follower states given one by one (``initial.x`` as an N x n list)."""

    def __init__(self, states: np.ndarray) -> None:
        self.states = states

    def stacked(self, i: np.ndarray, eta: np.ndarray) -> np.ndarray:
        return self.states.T.copy()


# ---------------------------------------------------------------------- builders
def build_topology(scenario: Scenario) -> Topology:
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
            offsets = PolygonOffsets(tuple(fs.anchor), n_anchors, _groups(ph.groups, N, f"{where}.groups"),
                                     str(ph.scale), str(fs.omega), agent.n // q, where=where)
        phases.append(FormationPhase(start, end, offsets))
        start = end
    return Formation(tuple(phases))


def _leader_input(scenario: Scenario, agent: LinearAgent) -> ExpressionVector | None:
    spec = scenario.leader.input
    if spec is None:
        return None
    quad = scenario.agents.kind == "quadrotor"
    if quad and len(spec) in (agent.p, agent.p + 1):
        spec = spec[: agent.p]          # the third entry is the target's vertical acceleration (build_plant)
    elif len(spec) != agent.p:
        raise ScenarioError(f"leader.input has {len(spec)} entries: expected p = {agent.p} (one per input)"
                            + (" or p + 1 (with the vertical acceleration)" if quad else ""))
    u0 = ExpressionVector.from_strings(spec, symbols=("t",), where="leader.input")
    return None if u0.is_constant and not np.any(u0(0.0)) else u0


def _input_bound(u0: ExpressionVector | None, t_end: float) -> float:
    """``max ||u_0(t)||`` on a fine grid of ``[0, t_end]`` (and a little beyond, for safety)."""
    if u0 is None:
        return 0.0
    ts = np.linspace(0.0, t_end, 20001)
    return float(np.linalg.norm(u0(ts), axis=-1).max())


def build_network(scenario: Scenario, topology: Topology, protocol, settings: SimulationSettings):
    """The channel, the input delay and the cut-off intervals of a scenario's ``[network]`` table.

    Returns ``(channel or None, input_delay or None, intervals)``; ``None`` for a
    perfect network.
    """
    net = scenario.network
    if net is None:
        return None, None, ()
    schedule = None
    faults = [(f.time, f.link, f.agent) for f in net.faults]
    if net.schedule is not None or faults:
        intervals = [(it.start, it.edges) for it in net.schedule] if net.schedule is not None else \
            [(0.0, [[int(j), int(i), float(w)] for j, i, w in zip(topology.sources, topology.targets,
                                                                  topology.weights)])]
        schedule = TopologySchedule.build(topology.n_followers, intervals, faults)
    output_delay = PiecewiseDelay(net.output_delay, where="network.output_delay")
    input_delay = PiecewiseDelay(net.input_delay, where="network.input_delay")
    for name, d in (("output_delay", output_delay), ("input_delay", input_delay)):
        if d.active:
            high, low = d.maximum(settings.t_end)
            if low < 0:
                raise ScenarioError(f"network.{name} becomes negative ({low:g} s): a delay must be >= 0")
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
    loss_on = net.loss is not None
    trivial = not (time_varying or output_delay.active or loss_on or (net.noise and net.noise.std > 0))
    channel = None
    if not trivial:
        channel = NetworkChannel(
            topology, protocol, schedule=schedule,
            link_range=None if net.range is None else (net.range.radius, net.range.hysteresis),
            output_delay=output_delay, loss=net.loss, noise_std=net.noise.std if net.noise else 0.0,
            dt=settings.dt, horizon=output_delay.maximum(settings.t_end)[0] if output_delay.active else 0.0,
        )
    cut = tuple(schedule.no_spanning_tree(settings.t_end)) if schedule is not None else ()
    return channel, (input_delay if input_delay.active else None), cut


def _check_initial_coupling(c_expr: ExpressionVector, n_followers: int, lower: float) -> None:
    """``c_i(0) > 0`` (Theorems 4.16, 4.18, 4.22), ``>= 1`` for (4.56) (Theorem 4.27), for every i and eta."""
    i = np.arange(1, n_followers + 1, dtype=float)
    values = np.concatenate([c_expr.stacked(i, np.full(i.shape, eta))[0] for eta in (0.0, 0.5, 1.0)])
    worst = float(values.min())
    ok = worst >= lower if lower > 0 else worst > 0
    if not ok:
        need = f">= {lower:g} (Theorem 4.27)" if lower > 0 else "> 0"
        raise AssumptionError(f"protocol.c0 = {c_expr.exprs[0]} gives c_i(0) = {worst:g} for some follower: "
                              f"the initial coupling weights must be {need}")


def build_plant(scenario: Scenario, settings: SimulationSettings) -> QuadrotorPlant:
    """Quadrotors with cascade controllers for ``agents.kind = "quadrotor"`` (Example-2).

    Raises
    ------
    ScenarioError
        Bad vehicle parameters (non-positive mass or inertia, rotors that cannot lift it) or a
        ``simulation.dt`` too large for the attitude loop.
    """
    table = scenario.agents.quadrotor
    overrides = {} if table is None else {k: v for k, v in table.model_dump().items() if v is not None}
    if "Kf" in overrides:
        overrides["Kf"] = tuple(overrides["Kf"])
    try:
        params = QuadrotorParams(**overrides)
        controller = CascadeController(Quadrotor(params), mode=GuidanceMode.ACCELERATION)
    except FormationError as exc:
        raise ScenarioError(f"agents.quadrotor: {exc}") from None
    try:
        controller.check_step(settings.dt)
    except FormationError as exc:
        raise ScenarioError(f"simulation.dt: {exc}") from None
    x0 = scenario.leader.x0
    if len(x0) != N_STATES:
        raise ScenarioError(f"leader.x0 has {len(x0)} entries: expected the {N_STATES} quadrotor states "
                            "X, Y, Z, Xd, Yd, Zd, phi, theta, psi, phid, thetad, psid")
    spec = scenario.leader.input
    vertical = spec[2] if spec is not None and len(spec) == 3 else None
    altitude = altitude_profile(float(x0[2]), float(x0[5]), vertical, where="leader.input[2]")
    return QuadrotorPlant(controller, altitude)


def _settings(scenario: Scenario) -> SimulationSettings:
    s = scenario.simulation
    try:
        return SimulationSettings(s.t_end, s.dt, s.save_every or s.dt, s.integrator, s.rtol, s.atol,
                                  s.divergence_limit)
    except FormationError as exc:
        raise ScenarioError(str(exc)) from None


# ---------------------------------------------------------------------- design
def design(scenario: Scenario) -> Plan:
    """Check the assumptions of the chosen protocol's theorem and design its gains.

    Steps: agent matrices and PBH tests (Assumptions 4.12, 4.13); topology
    checks (4.14 for (4.11), 4.17 always, full leader access for (4.25));
    formation compatibility (4.5); ``K``; LMI (4.41) giving ``Q``, ``F``;
    LMI (4.59) and ``alpha >= sup ||u_0||`` for (4.56) (Assumption 4.25).

    Raises
    ------
    ScenarioError, AssumptionError, DesignError
    """
    settings = _settings(scenario)
    ag = scenario.agents
    plant = build_plant(scenario, settings) if ag.kind == "quadrotor" else None
    agent = plant.model if plant is not None else LinearAgent(ag.A, ag.B, ag.C)
    n_plant_state = N_STATES if plant is not None else agent.n
    require_stabilizable(agent.A, agent.B)
    require_detectable(agent.A, agent.C)

    topology = build_topology(scenario)
    topology.require_spanning_tree()
    kind = scenario.protocol.kind
    if kind == ProtocolKind.EDGE_ADAPTIVE:
        topology.require_undirected_followers()
    if kind == ProtocolKind.FULL_ACCESS:
        topology.require_full_leader_access()
    report = topology.report()

    if len(scenario.leader.x0) != n_plant_state:
        what = "the quadrotor states X, Y, Z, Xd, Yd, Zd, phi, theta, psi and their rates" if plant else "the state"
        raise ScenarioError(f"leader.x0 has {len(scenario.leader.x0)} entries: expected n = {n_plant_state} ({what})")
    explicit_x = bool(scenario.initial.x) and isinstance(scenario.initial.x[0], list)
    N = scenario.graph.followers
    if explicit_x:
        shape = np.shape(np.asarray(scenario.initial.x, dtype=float))
        if shape != (N, n_plant_state):
            raise ScenarioError(
                f"initial.x is a {shape} array of states: expected one state of {n_plant_state} entries for each "
                f"of the {N} followers, or {n_plant_state} expressions in i and eta"
            )
    elif len(scenario.initial.x) != n_plant_state:
        raise ScenarioError(f"initial.x has {len(scenario.initial.x)} entries: expected n = {n_plant_state}")
    formation = build_formation(scenario, agent)
    compatibility = check_compatibility(formation, agent.A, agent.B, horizon=settings.t_end)

    g = scenario.gains
    fb = feedback_gain(
        agent.A, agent.B,
        poles=None if g.poles is None else np.asarray(g.poles, float),
        lqr_weights=None if g.lqr is None else (np.asarray(g.lqr.Q, float), np.asarray(g.lqr.R, float)),
        K=None if g.K is None else np.asarray(g.K, float),
    )
    lmi = solve_observer_lmi(agent.A, agent.C)
    Q = lmi.X
    P = np.linalg.inv(Q)
    F = -P @ agent.C.T
    observer = ObserverGains(agent, fb.K, F, Q)

    u0 = _leader_input(scenario, agent)
    e0 = _input_bound(u0, settings.t_end)
    warnings = []
    S = alpha = None
    lmi59 = None
    pc = scenario.protocol
    if kind == ProtocolKind.LEADER_INPUT:
        sol = solve_lyapunov_lmi(agent.A + agent.B @ fb.K)
        S = sol.X
        lmi59 = {"max_eig": sol.lhs_max_eigenvalue, "min_eig_S": sol.min_eigenvalue}
        if pc.alpha == "auto":
            if e0 == 0:
                raise AssumptionError(
                    "protocol.alpha = 'auto' but the leader input is zero: set protocol.alpha > 0, or use "
                    "protocol.kind = 'observer' (4.34), which needs no switching term"
                )
            alpha = pc.alpha_margin * e0
        else:
            alpha = float(pc.alpha)
            if alpha < e0:
                raise AssumptionError(
                    f"protocol.alpha = {alpha:g} is below the leader input bound sup ||u_0(t)|| = {e0:.6g} "
                    "on [0, t_end] (Theorem 4.27 needs alpha >= e_0, Assumption 4.25): raise alpha or use 'auto'"
                )
        c0 = parse(pc.c0, allowed=("i", "eta"), where="protocol.c0")
        if c0.is_number and float(c0) < 1:
            raise AssumptionError(f"protocol.c0 = {float(c0):g}: Theorem 4.27 needs c_i(0) >= 1")
        eps = pc.epsilon if pc.switching == SwitchingKind.BOUNDARY_LAYER else 0.0
        protocol = LeaderInputProtocol(observer, S=S, alpha=alpha, epsilon=eps)
    else:
        if e0 > 0:
            warnings.append(
                f"the leader input is not zero (sup ||u_0|| = {e0:.4g}); Theorems 4.16, 4.18 and 4.22 assume "
                "u_0 = 0, expect a residual tracking error; protocol 'observer-leader-input' (4.56) handles it"
            )
        if kind == ProtocolKind.EDGE_ADAPTIVE:
            c0 = parse(pc.c0, allowed=("i", "eta"), where="protocol.c0")
            if not c0.is_number:
                raise ScenarioError(
                    f"protocol.c0 = {pc.c0!r}: protocol (4.11) needs one number, c_ij(0) = c_ji(0) on every link"
                )
            protocol = EdgeAdaptiveProtocol(observer, k=pc.k)
        elif kind == ProtocolKind.FULL_ACCESS:
            protocol = FullAccessProtocol(observer)
        else:
            protocol = ObserverProtocol(observer)

    if explicit_x:
        states = np.asarray(scenario.initial.x, dtype=float)
        x_expr = _ExplicitStates(states)
    else:
        x_expr = ExpressionVector.from_strings(scenario.initial.x, symbols=("i", "eta"), where="initial.x")
    c_expr = ExpressionVector.from_strings([pc.c0], symbols=("i", "eta"), where="protocol.c0")
    _check_initial_coupling(c_expr, scenario.graph.followers, 1.0 if kind == ProtocolKind.LEADER_INPUT else 0.0)
    channel, input_delay, cut_off = build_network(scenario, topology, protocol, settings)
    for c in cut_off:
        end = "the end" if c.end is None else f"{c.end:g} s"
        warnings.append(f"from {c.start:g} s to {end} the graph has no spanning tree rooted at the leader "
                        f"(Assumption 4.17 fails): followers {list(c.cut_off)} are cut off")
    if scenario.network is not None and scenario.network.range is not None:
        warnings.append("links follow inter-agent distances (network.range): Assumption 4.17 is checked during the "
                        "run and reported in metrics.json")
    loop = ClosedLoop(agent, topology, formation, protocol, u0, channel=channel, input_delay=input_delay,
                      plant=plant)
    diagnostics = Diagnostics(
        closed_loop_eigenvalues=fb.eigenvalues,
        observer_eigenvalues=np.linalg.eigvals(agent.A + F @ agent.C),
        lmi_4_41={"max_eig_W": lmi.lhs_max_eigenvalue, "min_eig_Q": lmi.min_eigenvalue},
        lmi_4_59=lmi59,
        leader_input_bound=e0,
        compatibility=compatibility,
        no_spanning_tree=cut_off,
        warnings=tuple(warnings),
    )
    gains = Gains(K=fb.K, Q=Q, F=F, P=P, S=S, alpha=alpha, Gamma=np.eye(agent.q))
    return Plan(scenario, agent, topology, report, formation, gains, diagnostics, loop, settings,
                (x_expr, c_expr))
