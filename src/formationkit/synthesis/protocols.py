"""The protocol registry: how ``design`` turns ``[protocol]`` into a protocol and its extra gains.

Each entry names the topology conditions of its theorem and builds the
protocol from the common observer gains (``K``, ``F``, ``Q`` of Algorithm
4.21).  Adding a protocol is its class (``protocols/``), one
:func:`register_protocol` call and tests.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..dynamics.linear import LinearAgent
from ..errors import AssumptionError, DesignError, ScenarioError
from ..expressions import parse
from ..graphs import Topology
from ..protocols.common import ObserverGains
from ..protocols.edge_adaptive import EdgeAdaptiveProtocol
from ..protocols.full_access import FullAccessProtocol
from ..protocols.observer_tvf import LeaderInputProtocol, ObserverProtocol
from ..protocols.state_consensus import AdaptiveStateProtocol, StaticConsensusProtocol, coupling_bound
from ..registry import Registry
from ..scenarios.schema import ProtocolKind, ProtocolTable, SwitchingKind
from .lmi import solve_lyapunov_lmi, solve_observer_lmi, verify_lyapunov_lmi

__all__ = [
    "ProtocolRequest",
    "ProtocolDesign",
    "ProtocolEntry",
    "register_protocol",
    "protocol_entry",
    "registered_protocols",
    "consensus_gain",
]


@dataclass(frozen=True)
class ProtocolRequest:
    """What a protocol builder is given.

    Attributes
    ----------
    table : Protocol
        The scenario's ``[protocol]`` table (:class:`formationkit.scenarios.schema.ProtocolTable`).
    observer : ObserverGains
        ``K``, ``F``, ``Q`` of Algorithm 4.21 for the team's model.
    agent : LinearAgent
        The team's common linear model (4.4).
    leader_input_bound : float
        ``sup ||u_0(t)||`` on ``[0, t_end]`` (0 for no leader input).
    S : (n, n) array or None
        A given ``S`` of LMI (4.59) (verified instead of designed).
    topology : Topology or None
        The scenario's graph: only the baselines (4.3), whose gain bound needs the whole graph's
        eigenvalues, read it (the fully distributed protocols never do).
    """

    table: ProtocolTable
    observer: ObserverGains
    agent: LinearAgent
    leader_input_bound: float
    S: np.ndarray | None = None
    topology: Topology | None = None


@dataclass(frozen=True)
class ProtocolDesign:
    """A built protocol with what its theorem added to the design.

    Attributes
    ----------
    protocol : Protocol
        The protocol the simulation runs.
    S : (n, n) array or None
        Solution of LMI (4.59) (protocol (4.56) only).
    alpha : float or None
        Switching gain of (4.56).
    lmi_4_59 : dict or None
        The margins of LMI (4.59): ``max_eig`` (< 0) and ``min_eig_S`` (> 0).
    warnings : tuple of str
        Conditions outside the theorem that do not stop the run (a nonzero leader input for
        (4.11), (4.25), (4.34)).
    coupling_lower : float
        ``c_i(0) >= coupling_lower`` (Theorem 4.27: 1); 0 means ``c_i(0) > 0``.
    """

    protocol: object
    S: np.ndarray | None = None
    alpha: float | None = None
    lmi_4_59: dict | None = None
    warnings: tuple[str, ...] = ()
    coupling_lower: float = 0.0


@dataclass(frozen=True)
class ProtocolEntry:
    """A registered protocol kind: ``check_topology(topology)`` raises when its theorem's graph conditions fail."""

    kind: str
    description: str
    check_topology: Callable[[Topology], None]
    build: Callable[[ProtocolRequest], ProtocolDesign]


_PROTOCOLS: Registry[ProtocolEntry] = Registry("protocol", "formationkit.synthesis.protocols.register_protocol")


def register_protocol(entry: ProtocolEntry, *, replace: bool = False) -> ProtocolEntry:
    """Make ``entry.kind`` available as ``protocol.kind``; refuses to shadow a kind unless ``replace``."""
    return _PROTOCOLS.register(entry, replace=replace)


def registered_protocols() -> list[str]:
    return _PROTOCOLS.kinds()


def protocol_entry(kind: str) -> ProtocolEntry:
    """The entry of ``protocol.kind``; a ScenarioError listing the registered kinds otherwise."""
    return _PROTOCOLS.get(kind, where="protocol.kind")


def _zero_input_warnings(request: ProtocolRequest) -> tuple[str, ...]:
    e0 = request.leader_input_bound
    if e0 > 0:
        return (
            f"the leader input is not zero (sup ||u_0|| = {e0:.4g}); Theorems 4.16, 4.18 and 4.22 assume "
            "u_0 = 0, expect a residual tracking error; protocol 'observer-leader-input' (4.56) handles it",
        )
    return ()


def _any_topology(topology: Topology) -> None:
    """Assumption 4.17 (a spanning tree from the leader) is checked for every protocol by ``design``."""


def _edge_adaptive(request: ProtocolRequest) -> ProtocolDesign:
    """(4.11): :class:`EdgeAdaptiveProtocol` with the adaptation gain ``protocol.k`` (Theorem 4.16).

    Parameters
    ----------
    request : ProtocolRequest
        The scenario's ``[protocol]`` table, the observer gains ``K``, ``F``, ``Q`` of Algorithm 4.21,
        the team's model and ``sup ||u_0||``.

    Returns
    -------
    ProtocolDesign
        The protocol, with a warning when the leader input is not zero.

    Raises
    ------
    ScenarioError
        ``protocol.c0`` is not one number (``c_ij(0) = c_ji(0)`` on every link).
    """
    pc = request.table
    c0 = parse(pc.c0, allowed=("i", "eta"), where="protocol.c0")
    if not c0.is_number:
        raise ScenarioError(
            f"protocol.c0 = {pc.c0!r}: protocol (4.11) needs one number, c_ij(0) = c_ji(0) on every link"
        )
    return ProtocolDesign(EdgeAdaptiveProtocol(request.observer, k=pc.k), warnings=_zero_input_warnings(request))


def _full_access(request: ProtocolRequest) -> ProtocolDesign:
    """(4.25): :class:`FullAccessProtocol` (Theorem 4.18).

    Parameters
    ----------
    request : ProtocolRequest
        The scenario's ``[protocol]`` table, the observer gains ``K``, ``F``, ``Q`` of Algorithm 4.21,
        the team's model and ``sup ||u_0||``.

    Returns
    -------
    ProtocolDesign
        The protocol, with a warning when the leader input is not zero.
    """
    return ProtocolDesign(FullAccessProtocol(request.observer), warnings=_zero_input_warnings(request))


def _observer(request: ProtocolRequest) -> ProtocolDesign:
    """(4.34) with the local observer (4.53): :class:`ObserverProtocol` (Theorem 4.22).

    Parameters
    ----------
    request : ProtocolRequest
        The scenario's ``[protocol]`` table, the observer gains ``K``, ``F``, ``Q`` of Algorithm 4.21,
        the team's model and ``sup ||u_0||``.

    Returns
    -------
    ProtocolDesign
        The protocol, with a warning when the leader input is not zero.
    """
    return ProtocolDesign(ObserverProtocol(request.observer), warnings=_zero_input_warnings(request))


def _leader_input(request: ProtocolRequest) -> ProtocolDesign:
    """(4.56): ``S`` from LMI (4.59), ``alpha >= sup ||u_0||`` (Assumption 4.25), ``c_i(0) >= 1``.

    ``alpha = "auto"`` takes ``protocol.alpha_margin * sup ||u_0||``; a given ``S`` is verified
    instead of designed; ``switching = "boundary-layer"`` uses ``protocol.epsilon``.

    Parameters
    ----------
    request : ProtocolRequest
        The scenario's ``[protocol]`` table, the observer gains ``K``, ``F``, ``Q`` of Algorithm 4.21,
        the team's model, ``sup ||u_0||`` and a given ``S`` of LMI (4.59) (None: design it).

    Returns
    -------
    ProtocolDesign
        :class:`LeaderInputProtocol`, ``S``, ``alpha``, the margins of LMI (4.59) and
        ``coupling_lower = 1`` (Theorem 4.27).

    Raises
    ------
    AssumptionError
        ``alpha = "auto"`` with a zero leader input, a given ``alpha`` below ``sup ||u_0||``, a
        numeric ``c0 < 1``, or a given ``S`` that fails LMI (4.59).
    DesignError
        LMI (4.59) has no solution (``A + B K`` is not Hurwitz).
    """
    pc, agent, e0 = request.table, request.agent, request.leader_input_bound
    Acl = agent.A + agent.B @ request.observer.K
    sol = solve_lyapunov_lmi(Acl) if request.S is None else verify_lyapunov_lmi(Acl, request.S)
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
    protocol = LeaderInputProtocol(request.observer, S=sol.X, alpha=alpha, epsilon=eps)
    return ProtocolDesign(
        protocol,
        S=sol.X,
        alpha=alpha,
        lmi_4_59={"max_eig": sol.lhs_max_eigenvalue, "min_eig_S": sol.min_eigenvalue},
        coupling_lower=1.0,
    )


def consensus_gain(A: np.ndarray, B: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The state-feedback consensus gain of [20] (protocols (4.3), (4.9)): ``K = -B^T P^-1``, ``P > 0`` with
    ``A P + P A^T - 2 B B^T < 0`` (the dual of LMI (4.41), solved by the same solver).

    Parameters
    ----------
    A : (n, n) array
    B : (n, p) array

    Returns
    -------
    K : (p, n) array
    P_inv : (n, n) array
        ``P^-1``; (4.9)'s ``Gamma = P^-1 B B^T P^-1``.

    Raises
    ------
    DesignError
        ``(A, B)`` is not stabilizable.
    """
    try:
        P = solve_observer_lmi(np.asarray(A, float).T, np.asarray(B, float).T).X
    except DesignError as exc:
        raise DesignError(
            f"the consensus gain of (4.3)/(4.9): A P + P A^T - 2 B B^T < 0 has no solution P > 0, (A, B) is not "
            f"stabilizable (Assumption 4.12) ({exc})"
        ) from None
    P_inv = np.linalg.inv(P)
    return -B.T @ P_inv, P_inv


def _static_consensus(request: ProtocolRequest) -> ProtocolDesign:
    """(4.3): :class:`StaticConsensusProtocol` with ``c = protocol.c0`` and [20]'s ``K`` (:func:`consensus_gain`).

    Parameters
    ----------
    request : ProtocolRequest
        The scenario's ``[protocol]`` table (``c0`` is the constant ``c``), the team's model and its graph.

    Returns
    -------
    ProtocolDesign
        The protocol, with a warning when ``c`` is below ``1 / min Re lambda(L1)`` and another when the
        closed loop (4.3) on this graph is unstable (its rightmost eigenvalue).

    Raises
    ------
    ScenarioError
        ``protocol.c0`` is not one positive number.
    """
    pc, agent = request.table, request.agent
    c0 = parse(pc.c0, allowed=("i", "eta"), where="protocol.c0")
    if not c0.is_number or float(c0) <= 0:
        raise ScenarioError(
            f"protocol.c0 = {pc.c0!r}: protocol (4.3) needs one number c > 0, its constant coupling gain"
        )
    c = float(c0)
    K, _ = consensus_gain(agent.A, agent.B)
    protocol = StaticConsensusProtocol(K, c, agent.n)
    warnings = list(_zero_input_warnings(request))
    if request.topology is not None:
        bound = coupling_bound(request.topology.L1)
        if c < bound:
            warnings.append(
                f"protocol (4.3): c = {c:g} is below 1 / min Re lambda(L1) = {bound:.4g}, the bound of [20] that "
                "needs the whole graph's eigenvalues (global information)"
            )
        if request.topology.n_followers * agent.n <= 2000:
            from ..protocols.state_consensus import closed_loop_matrix

            rightmost = float(
                np.linalg.eigvals(closed_loop_matrix(agent.A, agent.B @ K, c * request.topology.L1)).real.max()
            )
            if rightmost >= 0:
                warnings.append(
                    f"protocol (4.3) with c = {c:g} is unstable on this graph: the closed loop's rightmost eigenvalue "
                    f"has real part {rightmost:.4g} >= 0"
                )
    return ProtocolDesign(protocol, warnings=tuple(warnings))


def _undirected_for_4_9(topology: Topology) -> None:
    """(4.9)'s edge weights need an undirected follower graph, as (4.11)'s (the message names (4.9)).

    Parameters
    ----------
    topology : Topology
        The scenario's graph.

    Raises
    ------
    AssumptionError
        The follower graph is directed.
    """
    try:
        topology.require_undirected_followers()
    except AssumptionError as exc:
        raise AssumptionError(str(exc).replace("protocol (4.11)", "protocol (4.9)")) from None


def _adaptive_state(request: ProtocolRequest) -> ProtocolDesign:
    """(4.9): :class:`AdaptiveStateProtocol` with [20]'s ``K_2`` and ``Gamma = P^-1 B B^T P^-1``, ``k = protocol.k``.

    Parameters
    ----------
    request : ProtocolRequest
        The scenario's ``[protocol]`` table (``c0``: ``c_ij(0)``, one number; ``k``) and the team's model.

    Returns
    -------
    ProtocolDesign
        The protocol, with a warning when the leader input is not zero.

    Raises
    ------
    ScenarioError
        ``protocol.c0`` is not one number (``c_ij(0) = c_ji(0)`` on every link).
    """
    pc, agent = request.table, request.agent
    c0 = parse(pc.c0, allowed=("i", "eta"), where="protocol.c0")
    if not c0.is_number:
        raise ScenarioError(
            f"protocol.c0 = {pc.c0!r}: protocol (4.9) needs one number, c_ij(0) = c_ji(0) on every link"
        )
    K, P_inv = consensus_gain(agent.A, agent.B)
    Gamma = P_inv @ agent.B @ agent.B.T @ P_inv
    return ProtocolDesign(AdaptiveStateProtocol(K, Gamma, k=pc.k), warnings=_zero_input_warnings(request))


register_protocol(
    ProtocolEntry(
        ProtocolKind.EDGE_ADAPTIVE.value,
        "edge-based adaptive protocol (4.11), Theorem 4.16",
        Topology.require_undirected_followers,
        _edge_adaptive,
    )
)
register_protocol(
    ProtocolEntry(
        ProtocolKind.FULL_ACCESS.value,
        "full leader access (4.25), Theorem 4.18",
        Topology.require_full_leader_access,
        _full_access,
    )
)
register_protocol(
    ProtocolEntry(
        ProtocolKind.OBSERVER.value,
        "observer-based, reduced exchange (4.34) + (4.53), Theorem 4.22",
        _any_topology,
        _observer,
    )
)
register_protocol(
    ProtocolEntry(
        ProtocolKind.LEADER_INPUT.value,
        "bounded unknown leader input (4.56), Theorem 4.27",
        _any_topology,
        _leader_input,
    )
)
register_protocol(
    ProtocolEntry(
        "static-consensus",
        "baseline: static state consensus (4.3) of [20], constant c (needs the graph's eigenvalues)",
        _any_topology,
        _static_consensus,
    )
)
register_protocol(
    ProtocolEntry(
        "adaptive-state",
        "baseline: relative-state TVF protocol (4.9) of [36], edge-adaptive weights (needs full states)",
        _undirected_for_4_9,
        _adaptive_state,
    )
)
