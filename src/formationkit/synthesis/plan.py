"""``design(scenario) -> Plan``: check every assumption, design the gains, return pure data.

Nothing is simulated before all checks pass; each failed check raises an
error that names the assumption (``AssumptionError``) or the design step
(``DesignError``).  A :class:`Plan` holds only designed, immutable,
picklable specifications; :func:`formationkit.simulate` builds the runtime
from it afresh for every run.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from ..dynamics.linear import LinearAgent
from ..enums import MissionKind
from ..errors import AssumptionError, ScenarioError
from ..expressions import ExpressionVector, time_limit, working_on
from ..graphs import TopologyReport
from ..network.schedule import CutOffInterval
from ..protocols.common import ObserverGains
from ..scenarios.schema import NetworkTable, Scenario
from ..shapes.offsets import Formation, PhaseCompatibility, check_compatibility
from .builders import (
    build_formation,
    build_initial_states,
    build_leader_input,
    build_network,
    build_settings,
    build_team,
    build_topology,
    check_initial_coupling,
    input_bound,
)
from .checks import (
    check_coupling_expression,
    check_formation_offsets,
    check_initial_expressions,
    check_plant_profiles,
    check_recording_memory,
    check_time_expressions,
    recording_floats_per_sample,
    require_detectable,
    require_stabilizable,
)
from .gains import feedback_gain
from .lmi import solve_observer_lmi, verify_observer_lmi
from .protocols import ProtocolRequest, protocol_entry
from .space import design_space
from .specs import InitialStates, Plan, law_dict, scenario_key
from .uav_ugv import design_uav_ugv

__all__ = ["Gains", "Diagnostics", "Plan", "TvfDesign", "design", "with_network", "scenario_key"]


@dataclass(frozen=True)
class Gains:
    """Designed gains (Algorithm 4.21; Theorems 4.16, 4.18, 4.22, 4.27).

    Attributes
    ----------
    K : (p, n) array
        Feedback gain with ``A + B K`` Hurwitz.
    Q : (n, n) array
        Solution of LMI (4.41).
    F : (n, q) array
        ``-Q^-1 C^T`` (Algorithm 4.21, step 3).
    P : (n, n) array
        ``Q^-1``, the ``P`` of (4.15) and Theorems 4.16/4.18.
    S : (n, n) array or None
        Solution of LMI (4.59), protocol (4.56) only.
    alpha : float or None
        Switching gain of (4.56).
    Gamma : (q, q) array
        ``I_q``.
    given : tuple of str
        The gains the scenario gave (verified, not designed), e.g. ``("K", "Q", "F", "S", "alpha")``.
    """

    K: np.ndarray
    Q: np.ndarray
    F: np.ndarray
    P: np.ndarray
    S: np.ndarray | None
    alpha: float | None
    Gamma: np.ndarray
    given: tuple[str, ...] = ()

    def to_dict(self) -> dict:
        """The gains as JSON-ready lists (``plan.json["gains"]``).

        Returns
        -------
        dict
            ``K``, ``F``, ``Q``, ``P``, ``S``, ``Gamma`` as nested lists (None when absent),
            ``alpha``, ``given`` and ``designed`` (those of ``K``, ``Q``, ``F``, ``S``, ``alpha`` that
            were designed, not given).
        """
        out = {
            k: (None if v is None else np.asarray(v).tolist())
            for k, v in (
                ("K", self.K),
                ("F", self.F),
                ("Q", self.Q),
                ("P", self.P),
                ("S", self.S),
                ("Gamma", self.Gamma),
            )
        }
        out["alpha"] = self.alpha
        out["given"] = list(self.given)
        out["designed"] = [
            k
            for k in ("K", "Q", "F", "S", "alpha")
            if k not in self.given and (k not in ("S", "alpha") or out[k] is not None)
        ]
        return out


def _eig_list(values: np.ndarray) -> list:
    return [[float(v.real), float(v.imag)] for v in np.sort_complex(np.asarray(values, complex))]


@dataclass(frozen=True)
class Diagnostics:
    """Evidence that the design meets the theorem's conditions.

    Attributes
    ----------
    closed_loop_eigenvalues : (n,) array
        Eigenvalues of ``A + B K``.
    observer_eigenvalues : (n,) array
        Eigenvalues of ``A + F C`` (Hurwitz by (4.55)).
    lmi_4_41 : dict
        Margins of LMI (4.41): ``max_eig_W`` (< 0) and ``min_eig_Q`` (> 0).
    lmi_4_59 : dict or None
        Margins of LMI (4.59), protocol (4.56) only: ``max_eig`` (< 0) and ``min_eig_S`` (> 0).
    leader_input_bound : float
        ``max ||u_0(t)||`` sampled over the run (0 for no leader input).
    compatibility : tuple of PhaseCompatibility
        Per formation phase, the (4.5) residual and the fitted ``K_h`` of (4.6).
    no_spanning_tree : tuple of CutOffInterval
        Intervals of the network schedule in which Assumption 4.17 fails.
    warnings : tuple of str
        Conditions outside the theorem that do not stop the run.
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
        """The diagnostics as JSON-ready values (``plan.json["diagnostics"]``).

        Returns
        -------
        dict
            The attributes by name, eigenvalues as sorted ``[real, imag]`` pairs, phases and
            intervals as dicts; ``no_spanning_tree`` under the key ``no_spanning_tree_intervals``.
        """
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
class TvfDesign:
    """What chapter 4's design produces besides the law: the plan's :attr:`~Plan.design` for a ``tvf`` mission.

    Attributes
    ----------
    agent : LinearAgent
        The linear model (4.4) every plant exposes and the protocol is designed for.
    topology_report : TopologyReport
    formation : Formation
    leader_input : ExpressionVector or None
        ``u_0(t)``; None for zero.
    gains : Gains
    diagnostics : Diagnostics
    """

    agent: LinearAgent
    topology_report: TopologyReport
    formation: Formation
    leader_input: ExpressionVector | None
    gains: Gains
    diagnostics: Diagnostics

    @property
    def warnings(self) -> tuple[str, ...]:
        return self.diagnostics.warnings

    def to_dict(self, plan: Plan) -> dict:
        p = plan.law
        return {
            "protocol": {
                "kind": str(plan.scenario.protocol.kind),
                "equation": p.equation,
                "output_only": not p.uses_state,
                "messages": law_dict(p)["messages"],
            },
            "gains": self.gains.to_dict(),
            "diagnostics": self.diagnostics.to_dict(),
            "topology": {
                **self.topology_report.to_dict(),
                "followers": plan.topology.n_followers,
                "edges": plan.topology.n_edges,
            },
        }


def _given_F(F: np.ndarray, expected: np.ndarray, rtol: float) -> np.ndarray:
    """A given ``F`` must be ``-Q^-1 C^T`` (Algorithm 4.21, step 3) to ``rtol`` (printed values are rounded)."""
    if F.shape != expected.shape:
        raise ScenarioError(f"gains.F has shape {F.shape}: expected {expected.shape} (n x q)")
    gap = float(np.abs(F - expected).max())
    scale = float(np.abs(expected).max())
    if gap > rtol * scale:
        raise AssumptionError(
            f"gains.F is not -Q^-1 C^T for the given Q: they differ by up to {gap:.4g} "
            f"({gap / scale:.3g} relative, above gains.F_rtol = {rtol:g}); -Q^-1 C^T = "
            f"{np.round(expected, 4).tolist()}"
        )
    return F


def _cut_off_warnings(cut_off: tuple[CutOffInterval, ...], network: NetworkTable | None) -> list[str]:
    warnings = []
    for c in cut_off:
        end = "the end" if c.end is None else f"{c.end:g} s"
        warnings.append(
            f"from {c.start:g} s to {end} the graph has no spanning tree rooted at the leader "
            f"(Assumption 4.17 fails): followers {list(c.cut_off)} are cut off"
        )
    if network is not None and network.range is not None:
        warnings.append(
            "links follow inter-agent distances (network.range): Assumption 4.17 is checked during the "
            "run and reported in metrics.json"
        )
    return warnings


# ---------------------------------------------------------------------- design
def design(scenario: Scenario) -> Plan:
    """Check the assumptions of the chosen protocol's theorem and design its gains.

    Steps: the team's plants and their common model, PBH tests (Assumptions
    4.12, 4.13); topology checks (4.17 always, and the protocol's own: 4.14 for
    (4.11), full leader access for (4.25)); formation compatibility (4.5);
    ``K``; LMI (4.41) giving ``Q``, ``F``; the protocol's extra design (LMI
    (4.59) and ``alpha >= sup ||u_0||`` for (4.56), Assumption 4.25); the network.

    A scenario with a ``[mission]`` is designed by chapter 2's rules
    (:func:`~formationkit.synthesis.uav_ugv.design_uav_ugv`) or, with ``kind = "space-curve"``, chapter 3's
    (:func:`~formationkit.synthesis.space.design_space`); every chapter returns a :class:`Plan`.

    Every expression of the scenario is evaluated on its domain (the run's time grid, every
    follower) and the recording's size is checked against the memory budget
    (:mod:`~formationkit.synthesis.checks`); the symbolic work runs under
    :func:`~formationkit.expressions.time_limit`.

    Parameters
    ----------
    scenario : Scenario
        A validated scenario (:func:`formationkit.load_scenario`).

    Returns
    -------
    Plan
        The checked design; its :attr:`~Plan.design` holds what the chapter's design produced
        (:class:`TvfDesign`, :class:`~formationkit.synthesis.uav_ugv.UavUgvDesign`,
        :class:`~formationkit.synthesis.space.SpaceDesign`).

    Raises
    ------
    ScenarioError, AssumptionError, DesignError
    """
    with time_limit(f"design of scenario {scenario.name!r}"):
        return DESIGNS[scenario.mission_kind](scenario)


def _design(scenario: Scenario) -> Plan:
    settings = build_settings(scenario)
    check_recording_memory(settings, scenario.graph.followers + 1, lower_bound=True)
    with working_on("the team's vehicles (altitude profiles from leader.input or quadrotor.altitude)"):
        team, agent = build_team(scenario, settings)
    check_plant_profiles(team, scenario, settings)
    require_stabilizable(agent.A, agent.B)
    require_detectable(agent.A, agent.C)

    topology = build_topology(scenario)
    topology.require_spanning_tree()
    entry = protocol_entry(scenario.protocol.kind)
    entry.check_topology(topology)
    report = topology.report()

    leader_group = team[0]
    n_leader = leader_group.plant.n_vehicle_states
    if len(scenario.leader.x0) != n_leader:
        raise ScenarioError(
            f"leader.x0 has {len(scenario.leader.x0)} entries: expected n = {n_leader} "
            f"(the state of a {leader_group.kind} vehicle)"
        )
    followers = build_initial_states(scenario, team)
    check_initial_expressions(followers, team, scenario)
    with working_on("formation (its offsets h, scale, omega and anchor)"):
        formation = build_formation(scenario, agent)
    check_formation_offsets(formation, settings)
    compatibility = check_compatibility(formation, agent.A, agent.B, horizon=settings.t_end)

    g = scenario.gains
    fb = feedback_gain(
        agent.A,
        agent.B,
        poles=None if g.poles is None else np.asarray(g.poles, float),
        lqr_weights=None if g.lqr is None else (np.asarray(g.lqr.Q, float), np.asarray(g.lqr.R, float)),
        K=None if g.K is None else np.asarray(g.K, float),
    )
    lmi = solve_observer_lmi(agent.A, agent.C) if g.Q is None else verify_observer_lmi(agent.A, agent.C, g.Q)
    Q = lmi.X
    P = np.linalg.inv(Q)
    F = -P @ agent.C.T
    if g.F is not None:
        F = _given_F(np.asarray(g.F, float), F, g.F_rtol)
    observer = ObserverGains(agent, fb.K, F, Q)

    u0 = build_leader_input(scenario, agent, leader_group.plant.leader_extra_inputs)
    if u0 is not None:
        check_time_expressions(u0, [f"leader.input[{k}]" for k in range(len(u0))], settings)
    e0 = input_bound(u0, settings.t_end)
    if g.S is not None and scenario.protocol.kind != "observer-leader-input":
        raise ScenarioError(
            f"gains.S is the S of LMI (4.59), used by protocol (4.56) only; protocol.kind = "
            f"{scenario.protocol.kind!r}: omit it"
        )
    S_given = None if g.S is None else np.asarray(g.S, float)
    built = entry.build(ProtocolRequest(scenario.protocol, observer, agent, e0, S_given, topology))
    protocol = built.protocol
    coupling = ExpressionVector.from_strings([scenario.protocol.c0], symbols=("i", "eta"), where="protocol.c0")
    check_coupling_expression(coupling, scenario.graph.followers)
    check_initial_coupling(coupling, scenario.graph.followers, built.coupling_lower)
    check_recording_memory(settings, recording_floats_per_sample(team, protocol, topology.n_nodes, topology.n_edges))
    network, cut_off = build_network(scenario, topology, protocol, settings)
    diagnostics = Diagnostics(
        closed_loop_eigenvalues=fb.eigenvalues,
        observer_eigenvalues=np.linalg.eigvals(agent.A + F @ agent.C),
        lmi_4_41={"max_eig_W": lmi.lhs_max_eigenvalue, "min_eig_Q": lmi.min_eigenvalue},
        lmi_4_59=built.lmi_4_59,
        leader_input_bound=e0,
        compatibility=compatibility,
        no_spanning_tree=cut_off,
        warnings=tuple(built.warnings) + tuple(_cut_off_warnings(cut_off, scenario.network)),
    )
    given = tuple(k for k, v in (("K", g.K), ("Q", g.Q), ("F", g.F), ("S", g.S)) if v is not None) + (
        ("alpha",) if built.alpha is not None and scenario.protocol.alpha != "auto" else ()
    )
    gains = Gains(K=fb.K, Q=Q, F=F, P=P, S=built.S, alpha=built.alpha, Gamma=np.eye(agent.q), given=given)
    initial = InitialStates(np.asarray(scenario.leader.x0, float), followers, coupling)
    return Plan.of(
        scenario,
        team,
        topology,
        protocol,
        network,
        settings,
        initial,
        TvfDesign(agent, report, formation, u0, gains, diagnostics),
    )


DESIGNS: dict[MissionKind, Callable[[Scenario], Plan]] = {
    MissionKind.TVF: _design,
    MissionKind.UAV_UGV: design_uav_ugv,
    MissionKind.SPACE_CURVE: design_space,
}
"""The design of each mission (:attr:`Scenario.mission_kind`): the one place that tells the chapters apart."""


def with_network(plan: Plan, network: NetworkTable | None) -> Plan:
    """``plan`` on another network (``[network]`` table, or None for a perfect one), without redesigning the gains.

    The gains of chapter 4 do not depend on the network, so studies that vary only the network
    (delay margins, loss sweeps) design once and call this per variant.

    Parameters
    ----------
    plan : Plan
        A chapter-4 design (:func:`design`).
    network : NetworkTable or None
        The scenario's ``[network]`` table to use instead of ``plan``'s; None for a perfect network.

    Returns
    -------
    Plan
        ``plan`` with the new network in its scenario, key and network spec, and its diagnostics'
        cut-off intervals and their warnings recomputed.

    Raises
    ------
    ScenarioError, AssumptionError
        As :func:`design` for a network (bad schedules or delays, a time-varying topology for a
        protocol that cannot run on one).
    """
    scenario = plan.scenario.model_copy(update={"network": network})
    spec, cut_off = build_network(scenario, plan.topology, plan.protocol, plan.settings)
    old = plan.design.diagnostics
    kept = tuple(w for w in old.warnings if w not in _cut_off_warnings(old.no_spanning_tree, plan.scenario.network))
    diagnostics = replace(old, no_spanning_tree=cut_off, warnings=kept + tuple(_cut_off_warnings(cut_off, network)))
    return replace(
        plan,
        scenario=scenario,
        key=scenario_key(scenario),
        network=spec,
        design=replace(plan.design, diagnostics=diagnostics),
    )
