"""``design`` for chapter 3: robots deploying onto a planar curve in space (pure data, like the other plans).

Checks: the 3-D EFD vectors are planar to the stated tolerance (the plane and its in-plane 2-D EFD
derived, the residual reported); every robot's deployment flow (3.11)-(3.12) ends on the curve (not
at an acnode of the in-plane polynomial); no two robots start at one point; ``k`` is below the
number of other robots; explicit Euler's decay ``1 - lambda dt`` stays in (0, 1); the printed
two-sided spring's growth ``K_rr D dt`` is estimated.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..enums import Integrator
from ..errors import AssumptionError, FormationError, ScenarioError
from ..expressions import ExpressionVector
from ..plants.registry import PointContext, capable_entry, plant_parameters, point_kinds
from ..protocols.space_deployment import CurveFrame, SpaceDeploymentLaw, Spring
from ..scenarios.schema import Scenario
from ..shapes.deployment import integrate_flow
from ..shapes.efd import EFD3D, PlanarEFD3D
from ..shapes.geometry import distance_to_closed_curve
from ..shapes.implicit import PlanarImplicit3D, acnodes
from .builders import build_initial_states, build_law_network, build_settings, build_topology, keyed_error
from .checks import (
    check_encloses_area,
    check_initial_expressions,
    check_recording_memory,
    check_shape_table,
    check_start_positions,
    check_time_expressions,
    recording_floats_per_sample,
    require_finite_flow,
)
from .specs import GroupSpec, InitialStates, Plan, law_dict

__all__ = ["SpaceDesign", "design_space"]

#: The ``[network]`` entries a chapter-3 deployment refuses, and why.
NETWORK_UNSUPPORTED = {
    "schedule": "chapter 3's links follow the k nearest neighbours (mission.neighbours), found again every step",
    "range": "chapter 3's links follow the k nearest neighbours (mission.neighbours), found again every step",
    "faults": "faults are not supported in chapter-3 deployments yet",
    "input_delay": "chapter-3 robots apply their velocity commands at once; an input delay is not supported yet",
    "loss.links=leader": "the shape broadcast 0 -> i is the curve (3.1), a program of time every robot knows; "
    "loss applies to the neighbours' positions: use network.loss.links = 'all'",
}


@dataclass(frozen=True, eq=False)
class SpaceDesign:
    """What chapter 3's design produces besides the law: the plan's :attr:`~formationkit.synthesis.specs.Plan.design`
    for a ``space-curve`` mission.

    Attributes
    ----------
    curve : PlanarEFD3D
    planarity_residual : float
        Third over first singular value of the coefficient vectors (0 for an exactly planar curve).
    warnings : tuple of str
    """

    curve: PlanarEFD3D
    planarity_residual: float
    warnings: tuple[str, ...]

    def to_dict(self, plan: Plan) -> dict:
        law = plan.law
        return {
            "protocol": law_dict(law),
            "gains": {
                "lambda1": law.lambda1,
                "lambda2": law.lambda2,
                "secure_distance": law.secure_distance,
                "neighbours": law.neighbours,
                "spring": law.spring.value,
                "Krr_near": law.Krr_near,
                "Krr_far": law.Krr_far,
                "H0": law.H0,
            },
            "curve": {
                "normal": self.curve.normal.tolist(),
                "origin": self.curve.p.tolist(),
                "planarity_residual": self.planarity_residual,
                "in_plane_efd": self.curve.efd.to_dict(),
            },
            "diagnostics": {"warnings": list(self.warnings)},
        }


def _curve(scenario: Scenario) -> tuple[PlanarEFD3D, float]:
    sh = scenario.mission.shape
    sizes = {len(getattr(sh, k)) for k in "ABCDEF"}
    if len(sizes) != 1:
        raise ScenarioError(
            f"mission.shape: A..F have {[len(getattr(sh, k)) for k in 'ABCDEF']} entries: expected "
            "one per harmonic, the same number for each"
        )
    check_shape_table(sh, "ABCDEF")
    efd = EFD3D(sh.center, sh.A, sh.B, sh.C, sh.D, sh.E, sh.F)
    M = np.vstack([efd.cos_coefficients, efd.sin_coefficients])
    s = np.linalg.svd(M, compute_uv=False)
    residual = float(s[2] / s[0]) if s.size >= 3 and s[0] > 0 else 0.0
    try:
        planar = efd.planar(tol=sh.planarity_tol)
    except FormationError as exc:
        raise ScenarioError(
            f"mission.shape: {exc} (planarity residual {residual:.3g} > mission.shape.planarity_tol "
            f"= {sh.planarity_tol:g})"
        ) from None
    check_encloses_area(planar.efd.points(np.linspace(0, 2 * np.pi, 512, endpoint=False)))
    return planar, residual


def _frame(scenario: Scenario) -> tuple[CurveFrame, bool]:
    m = scenario.mission.motion
    if m is None:
        return CurveFrame(), True
    center = (
        None
        if m.center is None
        else ExpressionVector.from_strings(m.center, symbols=("t",), where="mission.motion.center")
    )
    spin = ExpressionVector.from_strings([m.spin], symbols=("t",), where="mission.motion.spin")
    settings = build_settings(scenario)
    if center is not None:
        check_time_expressions(center, [f"mission.motion.center[{k}]" for k in range(3)], settings, also_derivatives=1)
    check_time_expressions(spin, ["mission.motion.spin"], settings, also_derivatives=1)
    return CurveFrame(center, None if spin.is_constant and not np.any(spin(0.0)) else spin), m.feedforward


def design_space(scenario: Scenario) -> Plan:
    """Check a chapter-3 scenario and build its plan (see the module docstring).

    Raises
    ------
    ScenarioError, AssumptionError
    """
    settings = build_settings(scenario)
    check_recording_memory(settings, scenario.graph.followers + 1, lower_bound=True)
    ms = scenario.mission
    if scenario.groups is None or len(scenario.groups) != 1:
        raise ScenarioError(
            "a space-curve [mission] needs one [[groups]] table: the robots, nodes 1..N, of a kind that can "
            f"deploy in space ({', '.join(map(repr, point_kinds()))}; node 0, the curve's centre, is virtual)"
        )
    (table,) = scenario.groups
    N = scenario.graph.followers
    if sorted(table.nodes) != list(range(1, N + 1)):
        raise ScenarioError(f"groups[0]: the robots are nodes 1..{N} (got nodes = {table.nodes})")
    entry = capable_entry(table.kind, "build_point", where="groups[0].kind", role="deploy onto a space curve")
    if ms.neighbours > N - 1:
        raise ScenarioError(f"mission.neighbours = {ms.neighbours}: expected at most {N - 1} (the other robots)")
    if settings.integrator is Integrator.EULER:
        for name in ("lambda1", "lambda2"):
            lam = getattr(ms, name)
            if lam * settings.dt >= 1:
                raise ScenarioError(
                    f"mission.{name} = {lam:g} with simulation.dt = {settings.dt:g}: explicit Euler's "
                    f"decay factor 1 - {name} dt = {1 - lam * settings.dt:.3g} is not in (0, 1), the "
                    "decay would overshoot or oscillate; reduce dt below 1/lambda"
                )
    topology = build_topology(scenario)
    try:
        context = PointContext(dt=settings.dt, KP=ms.KP, KD=ms.KD, max_tilt=ms.max_tilt)
        params, params_where = plant_parameters(entry, table, "groups[0]")
        plant = entry.build_point(params, context)
        plant.check_step(settings.dt)
    except ScenarioError:
        raise
    except FormationError as exc:
        raise keyed_error(params_where, params, exc) from None
    team = (GroupSpec(table.name, table.kind, np.arange(1, N + 1), plant),)
    curve, residual = _curve(scenario)
    H = PlanarImplicit3D.of(curve)
    frame, feedforward = _frame(scenario)
    law = SpaceDeploymentLaw(
        H,
        ms.lambda1,
        ms.lambda2,
        ms.secure_distance,
        ms.neighbours,
        Spring(ms.spring),
        ms.Krr_near,
        ms.Krr_far,
        ms.H0,
        ms.epsilon,
        frame,
        feedforward,
    )
    network = build_law_network(scenario, topology, law, settings, unsupported=NETWORK_UNSUPPORTED)
    followers = build_initial_states(scenario, team, virtual_leader=True)
    check_initial_expressions(followers, team, scenario)
    check_recording_memory(settings, recording_floats_per_sample(team, law, N + 1))
    starts = followers[0].stacked(np.arange(1, N + 1, dtype=float), np.full(N, 0.5))[:3]
    check_start_positions(starts, "groups[0].initial" if table.initial is not None else "initial.x")
    warnings = (
        [f"the 3-D EFD vectors are planar to {residual:.2g} (relative): the plane through them is used"]
        if residual > 1e-12
        else []
    )
    _check_starts(starts, law, curve, ms, settings, warnings)
    initial = InitialStates(
        np.zeros(0), followers, ExpressionVector.from_strings(["0"], symbols=("i", "eta"), where="mission")
    )
    return Plan.of(
        scenario, team, topology, law, network, settings, initial, SpaceDesign(curve, residual, tuple(warnings))
    )


def _check_starts(starts: np.ndarray, law: SpaceDeploymentLaw, curve: PlanarEFD3D, ms, settings, warnings) -> None:
    from scipy.spatial import cKDTree  # chapter 3 only: a chapter-4 run does not import scipy.spatial

    N = starts.shape[1]
    tree = cKDTree(starts.T)
    pairs = sorted(tree.query_pairs(1e-9))
    if pairs:
        i, j = pairs[0]
        raise ScenarioError(
            f"robots {i + 1} and {j + 1} start at the same point {starts[:, i].tolist()}: the "
            "coordination term (3.13) has no direction there; move one"
        )
    if ms.spring == "printed":
        spread = float(np.max(np.ptp(starts, axis=1))) if N > 1 else 0.0
        estimate = ms.Krr_far * spread * settings.dt
        message = (
            f"the printed two-sided spring (3.13) grows like K_rr D: K_rr_far D_max dt = {ms.Krr_far:g} x "
            f"{spread:.3g} m x {settings.dt:g} s = {estimate:.3g}"
        )
        if estimate >= 1:
            raise ScenarioError(
                message + " >= 1: the step would explode (spec A5: it diverges within 0.04 s); use "
                "spring = 'one-sided' or 'unit', or a much smaller dt"
            )
        if estimate > 0.1:
            warnings.append(message + ": close to the explicit step's limit")
    # the deployment flow without coordination, onto the curve at rest, ends on it, not at an acnode (spec 1.5)
    lam = min(ms.lambda1, ms.lambda2)
    still = replace(law, frame=CurveFrame())

    def deployment(p: np.ndarray) -> np.ndarray:  # u^DP + u^DN: the flow without springs
        u_par, u_nor, _, _ = still.terms(0.0, p, np.zeros(p.shape + (0,)))
        return u_par + u_nor

    with np.errstate(all="ignore"):  # a flow that overflows is refused below, not warned about
        ends = integrate_flow(deployment, starts, 8 * np.log(10.0) / lam)
    points = curve.points(np.linspace(0, 2 * np.pi, 4096, endpoint=False))
    size = float(np.ptp(points, axis=0).max())
    require_finite_flow(ends, starts, "(3.11)-(3.12)", size)
    dist = distance_to_closed_curve(ends.T, points)
    found = acnodes(law.H, curve)
    for j in np.flatnonzero(dist > 1e-3 * size):
        near = min(found, key=lambda a: np.linalg.norm(np.asarray(a.position) - ends[:, j]), default=None)
        where = "" if near is None else f" (the acnode at {np.round(near.position, 3).tolist()})"
        raise AssumptionError(
            f"robot {j + 1} starting at {np.round(starts[:, j], 3).tolist()} would deploy to "
            f"{np.round(ends[:, j], 3).tolist()}, {dist[j]:.3g} m from the curve{where}: the flow "
            "(3.11) stops where H and grad H vanish; start it elsewhere or change the shape"
        )
    for a in found:
        warnings.append(
            f"the in-plane implicit polynomial has an acnode at {np.round(a.position, 3).tolist()}, "
            f"{a.distance_to_curve:.3g} m from the curve: it attracts the deployment flow (no robot "
            "starts in its basin)"
        )
