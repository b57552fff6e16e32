"""``design`` for chapter 2's missions: a quadrotor leader on a path, ground robots on its curve.

The plan is pure data like a chapter-4 :class:`~formationkit.synthesis.plan.Plan`:
the team (the leader's quadrotor in waypoint mode on its path, the robots'
unicycle plants with their torque loop), the robots' law
(:class:`~formationkit.protocols.uav_ugv.UavUgvLaw`), the shape, the settings
and the initial states, with the checks of the chapter: every robot hears the
leader (Assumption 1), the torque gain exceeds the disturbance bound
(Assumption 5), the path's jumps (Table 2.1 as printed, erratum E10), and the
implicit polynomial vanishes on its curve.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..controllers.path import PathJump, PiecewisePath
from ..controllers.unicycle import TrackingGains
from ..errors import AssumptionError, FormationError, ScenarioError
from ..expressions import ExpressionVector, working_on
from ..plants.registry import PathContext, PlantContext, capable_entry, kinds_with, plant_parameters
from ..protocols.uav_ugv import CurveParameter, UavUgvLaw
from ..scenarios.schema import Scenario
from ..shapes.deployment import flow_endpoints
from ..shapes.efd import EFD, DynamicEFD
from ..shapes.geometry import self_intersections
from ..shapes.implicit import ImplicitPolynomial, curve_residual, implicitize
from .builders import build_initial_states, build_law_network, build_settings, build_topology, keyed_error
from .checks import (
    check_dynamic_shape,
    check_encloses_area,
    check_initial_expressions,
    check_path,
    check_recording_memory,
    check_shape_table,
    check_start_positions,
    recording_floats_per_sample,
    require_finite_flow,
)
from .specs import GroupSpec, InitialStates, Plan, SimulationSettings, law_dict

__all__ = ["UavUgvDesign", "design_uav_ugv"]

_BROADCAST = "chapter 2's robots hear the leader's broadcast at every step (Assumption 1)"
#: The ``[network]`` entries a chapter-2 mission refuses, and why.
NETWORK_UNSUPPORTED = {
    "schedule": f"{_BROADCAST}; a schedule of links is not supported (delay and loss are)",
    "range": f"{_BROADCAST}; range links are not supported (delay and loss are)",
    "faults": f"{_BROADCAST}; faults are not supported (delay and loss are)",
    "input_delay": "the robots' torque loops apply their commands at once; an input delay is not supported yet",
    "noise": "network.noise is noise on measured outputs; the broadcast mixes positions, angles and their rates, "
    "so one standard deviation does not fit it: not supported",
}


@dataclass(frozen=True, eq=False)
class UavUgvDesign:
    """What chapter 2's design produces besides the law: the plan's :attr:`~formationkit.synthesis.specs.Plan.design`
    for a ``uav-ugv`` mission.

    Attributes
    ----------
    path : PiecewisePath
        The leader's reference path.
    efd : EFD
        The task-1 curve (world coordinates).
    path_jumps : tuple of PathJump
    warnings : tuple of str
    """

    path: PiecewisePath
    efd: EFD
    path_jumps: tuple[PathJump, ...]
    warnings: tuple[str, ...]

    def to_dict(self, plan: Plan) -> dict:
        law = plan.law
        g = law.gains
        return {
            "protocol": law_dict(law),
            "gains": {
                "Kx": g.Kx,
                "Ky": g.Ky,
                "Ktheta": g.Ktheta,
                "Kv": g.Kv,
                "lambda1": law.lambda1,
                "filter_time": law.filter_time,
                "switch_time": law.switch_time,
            },
            "shape": self.efd.to_dict(),
            "implicit": {"degree": law.H.degree, "curve_residual": curve_residual(law.H, self.efd)},
            "diagnostics": {"path_jumps": [j.to_dict() for j in self.path_jumps], "warnings": list(self.warnings)},
        }


def _path(scenario: Scenario) -> PiecewisePath:
    pieces, ends, last = [], [], 0.0
    path = scenario.mission.path
    for k, piece in enumerate(path):
        where = f"mission.path[{k}]"
        if piece.until is None and k != len(path) - 1:
            raise ScenarioError(f"{where}.until is missing: only the last piece may run for ever")
        if piece.until is not None:
            if piece.until <= last:
                raise ScenarioError(f"{where}.until = {piece.until:g}: expected pieces in increasing time (> {last:g})")
            last = float(piece.until)
            if k != len(path) - 1:
                ends.append(last)
        pieces.append(
            ExpressionVector.from_strings([piece.x, piece.y, piece.z, piece.psi], symbols=("t",), where=where)
        )
    return PiecewisePath(tuple(ends), tuple(pieces))


def _shape(scenario: Scenario) -> tuple[EFD, DynamicEFD]:
    sh = scenario.mission.shape
    sizes = {len(sh.A), len(sh.B), len(sh.C), len(sh.D)}
    if len(sizes) != 1:
        raise ScenarioError(
            f"mission.shape: A, B, C, D have {len(sh.A)}, {len(sh.B)}, {len(sh.C)}, {len(sh.D)} "
            "entries: expected one per harmonic, the same number for each"
        )
    check_shape_table(sh, "ABCD")
    try:
        efd = EFD(sh.center, sh.A, sh.B, sh.C, sh.D)
    except FormationError as exc:
        raise ScenarioError(f"mission.shape: {exc}") from None
    check_encloses_area(efd.points(np.linspace(0, 2 * np.pi, 512, endpoint=False)))
    tvf = {} if sh.tvf is None else sh.tvf.model_dump(exclude_none=True)
    dynamic = DynamicEFD.from_strings(list(sh.center), where="mission.shape.tvf", base=efd, **tvf)
    return efd, dynamic


def _size(efd: EFD) -> float:
    pts = efd.points(np.linspace(0, 2 * np.pi, 512, endpoint=False))
    return float(np.ptp(pts, axis=0).max())


def _implicit(scenario: Scenario, efd: EFD):
    """The exact implicit polynomial of the curve, or the one the scenario gives (``mission.shape.implicit``)."""
    given = scenario.mission.shape.implicit
    if given is None:
        return implicitize(efd)
    try:
        return ImplicitPolynomial.from_terms(
            [t.model_dump() for t in given], center=efd.center, scale=0.5 * _size(efd), where="mission.shape.implicit"
        )
    except FormationError as exc:
        raise ScenarioError(f"mission.shape.implicit: {exc}") from None


def _check_simple(efd: EFD, dynamic: DynamicEFD, horizon: float, samples: int = 256) -> None:
    """The curve must not cross itself: the task-1 curve, and the moving one every 0.25 s of task 2."""
    grid = np.linspace(0, 2 * np.pi, samples, endpoint=False)
    if self_intersections(efd.points(grid)):
        raise ScenarioError(
            "mission.shape: the EFD curve crosses itself: the deployment needs a simple closed curve "
            "(its implicit polynomial has a branch through the crossing); change A, B, C, D"
        )
    if dynamic.coefficients.is_constant:  # the curve does not move: task 1's test holds for task 2
        return
    taus = np.arange(0.0, max(horizon, 0.0) + 1e-9, 0.25) if horizon <= 500.0 else np.linspace(0.0, horizon, 2001)
    for tau in taus:  # every 0.25 s, at most 2001 times
        if self_intersections(dynamic.offsets(grid, float(tau))):
            raise ScenarioError(
                f"mission.shape.tvf: the curve starts crossing itself at task time {tau:g} s "
                f"(t = {tau:g} s after switch_time): change the time-varying vectors or shorten the run"
            )


def _deployment_ends(H, efd: EFD, starts: np.ndarray, lambda1: float, epsilon: float):
    """Where every robot's deployment flow (2.22) ends, and how far that is from the curve [m]."""
    _, grad = H.value_and_gradient(starts[0], starts[1])
    for j in np.flatnonzero(np.hypot(grad[:, 0], grad[:, 1]) < 1e-9):
        raise ScenarioError(
            f"robot {j + 1} starts at ({starts[0, j]:g}, {starts[1, j]:g}), where grad H vanishes: "
            "the deployment force (2.22) is undefined there; move it"
        )
    with np.errstate(all="ignore"):  # a flow that overflows is refused below, not warned about
        ends = flow_endpoints(H, starts, lambda1, epsilon)
    require_finite_flow(ends, starts, "(2.22)", _size(efd))
    from scipy.spatial import cKDTree  # chapter 2 only: a chapter-4 run does not import scipy.spatial

    curve = cKDTree(efd.points(np.linspace(0, 2 * np.pi, 4096, endpoint=False)))
    return ends, curve.query(ends.T)[0]


def design_uav_ugv(scenario: Scenario) -> Plan:
    """Check a chapter-2 scenario and build its plan.

    Raises
    ------
    ScenarioError
        Bad tables, a team that is not one quadrotor leader and a group of unicycles, bad gains.
    AssumptionError
        A robot that does not hear the leader (Assumption 1).
    """
    settings: SimulationSettings = build_settings(scenario)
    check_recording_memory(settings, scenario.graph.followers + 1, lower_bound=True)
    ms = scenario.mission
    leaders, robots = kinds_with("build_path_leader"), kinds_with("build_ground")
    if scenario.groups is None or len(scenario.groups) != 2:
        raise ScenarioError(
            f"a [mission] needs two [[groups]]: the leader (nodes = [0], kind one of {leaders}) and "
            f"the ground robots (every other node, kind one of {robots})"
        )
    leader_table, robots_table = sorted(scenario.groups, key=lambda g: min(g.nodes))
    N = scenario.graph.followers
    k_leader, k_robots = (f"groups[{scenario.groups.index(t)}]" for t in (leader_table, robots_table))
    if leader_table.nodes != [0]:
        raise ScenarioError(
            f"group {leader_table.name!r}: the mission's leader is node 0 alone (got nodes = {leader_table.nodes})"
        )
    if sorted(robots_table.nodes) != list(range(1, N + 1)):
        raise ScenarioError(
            f"group {robots_table.name!r}: the ground robots are nodes 1..{N} (got nodes = {robots_table.nodes})"
        )
    leader_entry = capable_entry(
        leader_table.kind, "build_path_leader", where=f"{k_leader}.kind", role="lead a chapter-2 mission on its path"
    )
    robots_entry = capable_entry(robots_table.kind, "build_ground", where=f"{k_robots}.kind", role="be a ground robot")
    topology = build_topology(scenario)
    deaf = [i for i in range(1, N + 1) if topology.leader_weights[i - 1] <= 0]
    if deaf:
        raise AssumptionError(
            f"followers {deaf} do not hear the leader: chapter 2's robots need its broadcast "
            f"(Assumption 1); add edges [0, i] for i in {deaf}"
        )
    with working_on("mission.path"):
        path = _path(scenario)
    check_path(path, settings, ms.switch_time)
    leader_params, leader_where = plant_parameters(leader_entry, leader_table, k_leader)
    try:
        leader_plant = leader_entry.build_path_leader(
            leader_params, PathContext(dt=settings.dt, path=path, start=ms.switch_time)
        )
    except FormationError as exc:
        raise keyed_error(leader_where, leader_params, exc) from None
    if ms.cross_coupling and not leader_plant.accepts_acceleration_feedforward:
        raise ScenarioError(
            "mission.cross_coupling (Remark 2.8) feeds the robots' errors into the leader's roll and pitch "
            f"loops: a {leader_table.kind!r} leader has none; set it to 0"
        )
    robots_params, robots_where = plant_parameters(robots_entry, robots_table, k_robots)
    try:
        robots_plant = robots_entry.build_ground(robots_params, PlantContext(dt=settings.dt))
    except FormationError as exc:
        raise keyed_error(robots_where, robots_params, exc) from None
    for where, plant in ((k_leader, leader_plant), (k_robots, robots_plant)):
        try:
            plant.check_step(settings.dt)
        except FormationError as exc:
            raise ScenarioError(f"simulation.dt: {exc} ({where})") from None
    team = (
        GroupSpec(leader_table.name, leader_table.kind, np.array([0]), leader_plant),
        GroupSpec(robots_table.name, robots_table.kind, np.arange(1, N + 1), robots_plant),
    )
    if len(scenario.leader.x0) != leader_plant.n_vehicle_states:
        raise ScenarioError(
            f"leader.x0 has {len(scenario.leader.x0)} entries: expected the "
            f"{leader_plant.n_vehicle_states} states {leader_plant.vehicle_states}"
        )
    with working_on("mission.shape (its tvf expressions)"):
        efd, dynamic = _shape(scenario)
    check_dynamic_shape(dynamic, settings, ms.switch_time)
    _check_simple(efd, dynamic, settings.t_end - ms.switch_time)
    H = _implicit(scenario, efd)
    try:
        gains = TrackingGains(ms.Kx, ms.Ky, ms.Ktheta, ms.Kv, ms.robustifier)
    except FormationError as exc:
        raise ScenarioError(f"mission: {exc}") from None
    if ms.filter_time < 2 * settings.dt:
        raise ScenarioError(
            f"mission.filter_time = {ms.filter_time:g} s is too small for simulation.dt = "
            f"{settings.dt:g} s: expected filter_time >= 2 dt"
        )
    law = UavUgvLaw(
        H,
        dynamic,
        gains,
        ms.lambda1,
        ms.filter_time,
        ms.epsilon,
        ms.switch_time,
        robots_plant.model.params.offset,
        CurveParameter(ms.curve_parameter),
        ms.cross_coupling,
    )
    jumps = tuple(path.jumps())
    warnings = [
        f"the leader's path jumps at tau = {j.time:g} s by (x, y, z, psi) = "
        f"({', '.join(f'{v:.3g}' for v in j.jump)}) [m, m, m, rad]: the cascade will see a step (Table 2.1 "
        "as printed has such jumps; erratum E10)"
        for j in jumps
    ]
    start = path.evaluate(0.0)[0]
    x0 = np.asarray(scenario.leader.x0, float)
    if np.hypot(*(x0[:2] - start[:2])) > 1e-6:
        warnings.append(
            f"leader.x0 ({x0[0]:g}, {x0[1]:g}) is not at the path's start ({start[0]:g}, {start[1]:g}): "
            "it flies there during the deployment"
        )
    if np.hypot(*(start[:2] - efd.center)) > 1e-6:
        warnings.append(
            "the task-1 curve is not centred on the leader's hover point: the robots deploy around "
            f"({efd.center[0]:g}, {efd.center[1]:g}), the leader waits at ({start[0]:g}, {start[1]:g})"
        )
    followers = build_initial_states(scenario, team)
    check_initial_expressions(followers, team, scenario)
    check_recording_memory(settings, recording_floats_per_sample(team, law, N + 1))
    starts = followers[1].stacked(np.arange(1, N + 1, dtype=float), np.full(N, 0.5))[:2]
    check_start_positions(starts, f"{k_robots}.initial" if robots_table.initial is not None else "initial.x")
    ends, dist = _deployment_ends(H, efd, starts, ms.lambda1, ms.epsilon)
    size = _size(efd)
    residual = curve_residual(H, efd)
    if residual > 1e-6 * size:  # a given polynomial (mission.shape.implicit): say what it does
        warnings.append(
            f"the implicit polynomial does not vanish on its curve: max |H| = {residual:.3g} on the EFD "
            "curve (the printed IPF of section 2.7 lacks the y^4 term and is rounded, erratum E12): the "
            "robots deploy onto its zero set, ending " + ", ".join(f"{d:.2g} m" for d in dist) + " from the curve"
        )
    else:
        for j in np.flatnonzero(dist > 1e-3 * size):
            raise AssumptionError(
                f"robot {j + 1} starting at ({starts[0, j]:g}, {starts[1, j]:g}) would deploy to "
                f"({ends[0, j]:.4g}, {ends[1, j]:.4g}), {dist[j]:.3g} m from the curve (the flow (2.22) stops at a "
                "point where H and grad H vanish, an acnode of the implicit polynomial): start it elsewhere or "
                "change the shape"
            )
    coupling = ExpressionVector.from_strings(["0"], symbols=("i", "eta"), where="mission")
    initial = InitialStates(x0, followers, coupling)
    network = build_law_network(scenario, topology, law, settings, unsupported=NETWORK_UNSUPPORTED)
    return Plan.of(
        scenario, team, topology, law, network, settings, initial, UavUgvDesign(path, efd, jumps, tuple(warnings))
    )
