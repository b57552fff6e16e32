"""The scenario file format (TOML), validated by pydantic.

Every table forbids unknown keys, so a typo is an error, not a silent default.
Expressions are strings in named symbols (see :mod:`formationkit.expressions`):
``t`` (time [s]) for time-varying quantities, ``i`` (1-based follower index)
and ``eta`` (one seeded uniform sample in [0, 1) per follower) for initial values.
"""

from __future__ import annotations

import math
from enum import Enum
from typing import Annotated, Any, Literal

from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Discriminator,
    Field,
    NonNegativeFloat,
    PositiveFloat,
    Tag,
    field_validator,
    model_validator,
)

from ..enums import Engine, Integrator, MissionKind
from ..plants.kinds import LINEAR
from ..plants.quadrotor_params import QuadrotorParams

__all__ = ["Scenario", "ProtocolKind", "SwitchingKind"]

Number = float | int
Expr = str | float | int


#: Largest magnitude of a matrix entry: squares and products of a few such entries stay finite.
MAX_MATRIX_ENTRY = 1e100
#: Most integration steps (``t_end / dt``) a scenario may ask for: 1e8 steps of a small fleet already take
#: hours; a typo such as ``dt = 1e-9`` would otherwise start a run that never ends.
MAX_STEPS = 1e8


def _rectangular(rows: list[list[float]]) -> list[list[float]]:
    if not rows or not rows[0]:
        raise ValueError("expected a non-empty matrix: a list of rows, each a list of numbers")
    widths = sorted({len(r) for r in rows})
    if len(widths) != 1:
        raise ValueError(f"rows have {widths} entries: every row of a matrix needs the same number of entries")
    big = max(abs(x) for r in rows for x in r)
    if big > MAX_MATRIX_ENTRY:
        raise ValueError(
            f"an entry of magnitude {big:g} exceeds {MAX_MATRIX_ENTRY:g}: products in the design "
            "(LMIs, Riccati equations) would overflow; rescale the model"
        )
    return rows


def _edge_rows(edges: list[list[float | int]]) -> list[list[float | int]]:
    for k, e in enumerate(edges):
        if len(e) not in (2, 3):
            raise ValueError(f"edge [{k}] = {e}: expected [source, target] or [source, target, weight]")
        for v in e[:2]:
            if isinstance(v, bool) or not (float(v).is_integer() and 0 <= v < 2**31):
                raise ValueError(f"edge [{k}] = {e}: node ids must be integers >= 0 (0 is the leader)")
    return edges


#: A list of rows of equal length (NaN and infinities refused, as everywhere).
Matrix = Annotated[list[list[float]], AfterValidator(_rectangular)]
#: ``[source, target]`` or ``[source, target, weight]`` rows.
Edges = Annotated[list[list[Number]], AfterValidator(_edge_rows)]


def known_keys() -> frozenset[str]:
    """Every key name of every table of the schema (for "did you mean" on an unknown key)."""
    names: set[str] = set()
    stack = [_Strict]
    while stack:
        cls = stack.pop()
        names.update(cls.model_fields)
        stack.extend(cls.__subclasses__())
    return frozenset(names)


def _numbers_only(annotation) -> bool:
    """Whether a field's type takes numbers and nothing else (``int``, ``float``, optionally None)."""
    import types
    import typing

    if annotation in (int, float):
        return True
    origin = typing.get_origin(annotation)
    if origin is Annotated:
        return _numbers_only(typing.get_args(annotation)[0])
    if origin in (typing.Union, types.UnionType):
        members = [a for a in typing.get_args(annotation) if a is not type(None)]
        return bool(members) and all(_numbers_only(a) for a in members)
    return False


class _Strict(BaseModel):
    # NaN and infinities are refused in every float, list and matrix (TOML has nan and inf literals)
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    @field_validator("*", mode="before")
    @classmethod
    def _a_number_is_a_number(cls, value, info):
        """A number field refuses a string (``followers = "8"``) and a boolean (``followers = true``),
        which pydantic would otherwise read as 8 and 1."""
        if isinstance(value, (str, bool)):
            field = cls.model_fields.get(info.field_name) if info.field_name else None
            if field is not None and _numbers_only(field.annotation):
                if isinstance(value, bool):
                    raise ValueError("expected a number, not a boolean")
                raise ValueError("expected a number, not a string (write it without quotes)")
        return value


def _nonfinite_path(value: Any, path: str = "") -> str | None:
    """The first key path (``.a[2]``) under ``value`` holding a NaN or infinite float, or None."""
    if isinstance(value, float):
        return None if math.isfinite(value) else path
    if isinstance(value, dict):
        items = value.items()
    elif isinstance(value, (list, tuple)):
        items = enumerate(value)
    else:
        return None
    for k, v in items:
        found = _nonfinite_path(v, f"{path}[{k}]" if isinstance(k, int) else f"{path}.{k}")
        if found is not None:
            return found
    return None


def _finite_params(value: dict[str, Any] | None, where: str) -> dict[str, Any] | None:
    """``[agents.params]`` tables are free-form: refuse NaN and infinities in them too."""
    bad = None if value is None else _nonfinite_path(value)
    if bad is not None:
        raise ValueError(f"{where}{bad} is not finite: expected a finite number")
    return value


class ProtocolKind(str, Enum):
    """Protocol families of chapter 4."""

    EDGE_ADAPTIVE = "edge-adaptive"  # (4.11)
    FULL_ACCESS = "full-access"  # (4.25)
    OBSERVER = "observer"  # (4.34) + (4.53)
    LEADER_INPUT = "observer-leader-input"  # (4.56)


class SwitchingKind(str, Enum):
    """Switching function of (4.56)."""

    SIGN = "sign"  # X(z) = z / ||z||, (4.58)
    BOUNDARY_LAYER = "boundary-layer"  # z / (||z|| + epsilon)


class AgentsTable(_Strict):
    """The fleet when every node is of one vehicle kind.

    Where a kind's parameters go is its registry entry's (:attr:`~formationkit.plants.registry.PlantEntry.table`):
    general linear agents (4.4) take ``A``, ``B``, ``C``; quadrotors the ``[agents.quadrotor]`` table
    (:class:`~formationkit.plants.quadrotor_params.QuadrotorParams`); other kinds ``[agents.params]``.
    The design checks that a table gives its kind's parameters and no other
    (:func:`~formationkit.plants.registry.plant_parameters`).
    """

    kind: str = LINEAR
    A: Matrix | None = None
    B: Matrix | None = None
    C: Matrix | None = None
    quadrotor: QuadrotorParams | None = None
    params: dict[str, Any] | None = Field(default=None, description="parameters of a registered vehicle kind")

    @field_validator("params")
    @classmethod
    def _finite(cls, value):
        return _finite_params(value, "params")


class GroupTable(_Strict):
    """One group of a team: vehicles of one kind on the given nodes (0 = the leader), batched together.

    Parameters as in ``[agents]``; ``initial`` gives the initial states of the group's followers
    (expressions in ``i``, the follower's node id, and ``eta``, or one state per follower).
    """

    name: str = Field(min_length=1)
    kind: str = LINEAR
    nodes: list[int] = Field(min_length=1, description="node ids of the group; 0 is the leader")
    A: Matrix | None = None
    B: Matrix | None = None
    C: Matrix | None = None
    quadrotor: QuadrotorParams | None = None
    params: dict[str, Any] | None = None
    initial: list[Expr] | Matrix | None = Field(
        default=None, description="x_i(0) of the group's followers; default: the top-level [initial] table"
    )

    @field_validator("params")
    @classmethod
    def _finite(cls, value):
        return _finite_params(value, "params")

    @model_validator(mode="after")
    def _tables(self):
        if len(set(self.nodes)) != len(self.nodes) or min(self.nodes) < 0:
            raise ValueError(f"group {self.name!r}: nodes = {self.nodes} must be distinct node ids >= 0")
        return self


class GraphTable(_Strict):
    """Edges ``[source, target]`` or ``[source, target, weight]``: the target hears the source; node 0 is the leader."""

    followers: int = Field(ge=1)
    edges: Edges | None = None
    adjacency: Matrix | None = None

    @model_validator(mode="after")
    def _one_form(self):
        if (self.edges is None) == (self.adjacency is None):
            raise ValueError("give exactly one of graph.edges or graph.adjacency")
        return self


class LeaderTable(_Strict):
    x0: list[Number]
    input: list[Expr] | None = Field(default=None, description="u_0(t): p expressions in t; omitted means zero")

    @field_validator("x0")
    @classmethod
    def _moderate(cls, v):
        for k, x in enumerate(v):
            if abs(x) > MAX_MATRIX_ENTRY:
                raise ValueError(
                    f"leader.x0[{k}] = {x:g}: larger than {MAX_MATRIX_ENTRY:g} in magnitude (its squares would "
                    "overflow the metrics)"
                )
        return v


class PhaseTable(_Strict):
    """One phase of the formation schedule, valid until ``until`` (the last one: for ever)."""

    until: PositiveFloat | None = None
    h: list[Expr] | None = Field(default=None, description="h_i(t): n expressions in t and i")
    groups: str | list[list[int]] | None = Field(
        default=None, description="polygon: anchor ids per follower, or 'triangle'/'parallelogram'/'hexagon'/'polygon'"
    )
    scale: Expr = 1.0

    @model_validator(mode="after")
    def _one_kind(self):
        if (self.h is None) == (self.groups is None):
            raise ValueError("give exactly one of h (explicit offsets) or groups (polygon)")
        return self


class FormationTable(_Strict):
    anchor: list[str] = Field(
        default_factory=lambda: ["cos(theta)", "sin(theta)"], description="polygon curve a(theta) in output space"
    )
    n_anchors: int | None = Field(default=None, ge=1, description="default: number of followers")
    omega: Expr = 0.0
    phases: list[PhaseTable] = Field(min_length=1)


class ProtocolTable(_Strict):
    kind: str = Field(
        default=ProtocolKind.OBSERVER.value,
        description="a registered protocol (formationkit.synthesis.protocols): "
        + ", ".join(k.value for k in ProtocolKind),
    )
    c0: Expr = Field(default=1.0, description="c_i(0): expression in i and eta (edge-adaptive: a number)")
    k: PositiveFloat = Field(default=1.0, description="adaptation gain k_ij of (4.11)")
    alpha: PositiveFloat | Literal["auto"] = Field(default="auto", description="(4.56): alpha >= sup ||u_0||")
    alpha_margin: PositiveFloat = Field(default=1.05, description="alpha = margin * sup ||u_0|| when 'auto'")
    switching: SwitchingKind = SwitchingKind.SIGN
    epsilon: PositiveFloat = Field(default=0.01, description="boundary-layer width of X(z)")
    start: NonNegativeFloat = Field(
        default=0.0,
        description="formation tracking starts at this time [s]; before it "
        "the followers' model inputs are zero (quadrotors climb and hover) and the "
        "protocol's states rest",
    )


class LqrTable(_Strict):
    Q: Matrix
    R: Matrix


class GainsTable(_Strict):
    """``K`` by poles, LQR or given; ``Q`` (LMI (4.41)), ``F = -Q^-1 C^T`` and ``S`` (LMI (4.59), protocol
    (4.56)) designed unless given, and every given one verified."""

    poles: list[float] | None = None
    lqr: LqrTable | None = None
    K: Matrix | None = None
    Q: Matrix | None = None
    F: Matrix | None = None
    S: Matrix | None = None
    F_rtol: PositiveFloat = Field(
        default=5e-3, description="relative tolerance of a given F against -Q^-1 C^T (printed gains are rounded)"
    )

    @model_validator(mode="after")
    def _at_most_one(self):
        if sum(x is not None for x in (self.poles, self.lqr, self.K)) > 1:
            raise ValueError("give at most one of gains.poles, gains.lqr, gains.K")
        if self.F is not None and self.Q is None:
            raise ValueError("gains.F needs gains.Q: F = -Q^-1 C^T is checked against it")
        return self


class InitialTable(_Strict):
    x: list[Expr] | Matrix = Field(
        description="x_i(0): n expressions in i and eta, or an explicit list of N state vectors"
    )


class SimulationTable(_Strict):
    t_end: PositiveFloat
    dt: PositiveFloat
    save_every: PositiveFloat | None = Field(default=None, description="default: dt")
    integrator: Integrator = Integrator.RK4
    rtol: PositiveFloat = 1e-6
    atol: PositiveFloat = 1e-9
    divergence_limit: PositiveFloat = 1e8
    engine: Engine = Field(default=Engine.AUTO, description="auto | numpy (reference) | compiled (numba kernel)")

    @model_validator(mode="after")
    def _bounded(self):
        steps = self.t_end / self.dt
        if steps > MAX_STEPS:
            raise ValueError(
                f"simulation.t_end / simulation.dt = {self.t_end:g} / {self.dt:g} = {steps:.3g} steps, more than "
                f"the {MAX_STEPS:.0e} a run may take: raise simulation.dt or shorten simulation.t_end"
            )
        if self.save_every is not None and self.t_end / self.save_every > MAX_STEPS:
            raise ValueError(
                f"simulation.t_end / simulation.save_every = {self.t_end / self.save_every:.3g} saved times, more "
                f"than {MAX_STEPS:.0e}: raise simulation.save_every"
            )
        return self


class MetricsTable(_Strict):
    settling_band: PositiveFloat = Field(default=0.05, description="output error band for settling time [m]")
    coupling_rtol: PositiveFloat = Field(
        default=1e-3,
        description="coupling weights count as settled when they change by less than this "
        "(relative) over the last 10% of the run",
    )


class SafetyTable(_Strict):
    """Separation of the vehicles (issue 25): how collisions are counted and the safety filter, if any.

    Its presence also declares that linear agents' outputs ``y_i = C x_i`` (``q <= 3``) are positions [m],
    so that their separation is checked (without it, linear agents' outputs have no known units).
    """

    filter: Literal["none", "cbf"] = Field(
        default="none", description="'cbf': the distributed barrier-certificate filter (chapter-4 linear agents)"
    )
    distance: PositiveFloat = Field(default=0.5, description="the filter's safety distance D_s [m]")
    gamma: PositiveFloat = Field(default=2.0, description="the barrier's class-K gain gamma [1/s]")
    linear_radius: PositiveFloat = Field(default=0.1, description="collision radius of linear agents [m]")
    collisions: Literal["degrade", "report"] = Field(
        default="degrade",
        description="'degrade': a collision makes the run degraded; 'report': only metrics.json reports it "
        "(without a [safety] table collisions are reported only, so that the thesis's examples keep their status)",
    )


class ObstacleTable(_Strict):
    """An obstacle (``[[obstacles]]``, issue 25): a sphere, or a vertical cylinder (infinite in Z), at rest or
    moving (its centre's entries expressions in ``t``)."""

    kind: Literal["sphere", "cylinder"]
    centre: list[Expr] = Field(
        min_length=3, max_length=3, description="X, Y, Z [m], numbers or expressions in t (a cylinder's axis: X, Y)"
    )
    radius: PositiveFloat = Field(description="[m]")

    @field_validator("centre")
    @classmethod
    def _in_t(cls, centre):
        from ..expressions import parse

        for k, entry in enumerate(centre):
            if isinstance(entry, str):
                parse(entry, allowed=("t",), where=f"centre[{k}]")
        return centre


class TopologyIntervalTable(_Strict):
    """The graph in force on ``[start, end)`` (``end`` omitted: for ever)."""

    start: NonNegativeFloat
    end: PositiveFloat | None = None
    edges: Edges


class DelaySegmentTable(_Strict):
    """A delay [s] in force on ``[start, end)``; an expression in ``t`` (>= 0) or a number."""

    start: NonNegativeFloat = 0.0
    end: PositiveFloat | None = None
    delay: Expr


class RangeTable(_Strict):
    """Distance-based links: j -> i exists while ||y_i - y_j|| < radius (dropped beyond radius + hysteresis)."""

    radius: PositiveFloat
    hysteresis: NonNegativeFloat = 0.0


class LossTable(_Strict):
    """Per-link packet loss; the receiver holds the last message it received."""

    model: Literal["bernoulli", "gilbert-elliott"] = "bernoulli"
    probability: float = Field(default=0.0, ge=0.0, le=1.0, description="bernoulli: loss probability per step")
    p_good_to_bad: float = Field(default=0.0, ge=0.0, le=1.0)
    p_bad_to_good: float = Field(default=1.0, ge=0.0, le=1.0)
    loss_good: float = Field(default=0.0, ge=0.0, le=1.0)
    loss_bad: float = Field(default=1.0, ge=0.0, le=1.0)
    links: Literal["all", "leader"] = "all"


class FaultTable(_Strict):
    """From ``time`` on, a link ``[source, target]`` is cut, or an agent stops transmitting."""

    time: NonNegativeFloat
    link: list[int] | None = None
    agent: int | None = None

    @model_validator(mode="after")
    def _one_kind(self):
        if (self.link is None) == (self.agent is None):
            raise ValueError("give exactly one of link = [source, target] or agent = id")
        if self.link is not None and len(self.link) != 2:
            raise ValueError(f"link = {self.link}: expected [source, target]")
        return self


class NoiseTable(_Strict):
    """Gaussian noise on every measured output, standard deviation ``std`` [output units]."""

    std: NonNegativeFloat


def _check_intervals(items, what: str) -> None:
    last_end = 0.0
    for k, it in enumerate(items):
        if it.end is not None and it.end <= it.start:
            raise ValueError(f"{what}[{k}]: end = {it.end} must be after start = {it.start}")
        if k and it.start < last_end:
            raise ValueError(
                f"{what}[{k}] starts at {it.start}, before the previous interval ends ({last_end}): intervals must be "
                "sorted and must not overlap"
            )
        if k and items[k - 1].end is None:
            raise ValueError(f"{what}[{k - 1}] has no end but is followed by another interval")
        last_end = it.end if it.end is not None else float("inf")


class NetworkTable(_Strict):
    """The channel between agents (issue: switching, delays, loss, faults); omitted = a perfect network."""

    schedule: list[TopologyIntervalTable] | None = None
    range: RangeTable | None = None
    output_delay: list[DelaySegmentTable] = Field(default_factory=list)
    input_delay: list[DelaySegmentTable] = Field(default_factory=list)
    loss: LossTable | None = None
    faults: list[FaultTable] = Field(default_factory=list)
    noise: NoiseTable | None = None

    @model_validator(mode="after")
    def _consistent(self):
        if self.schedule is not None and self.range is not None:
            raise ValueError("give at most one of network.schedule and network.range")
        if self.schedule is not None:
            if not self.schedule:
                raise ValueError("network.schedule is empty")
            if self.schedule[0].start != 0:
                raise ValueError(f"network.schedule[0].start = {self.schedule[0].start}: the schedule must start at 0")
            _check_intervals(self.schedule, "network.schedule")
            for k, it in enumerate(self.schedule[:-1]):
                if it.end != self.schedule[k + 1].start:
                    raise ValueError(
                        f"network.schedule[{k}] ends at {it.end} but the next starts at "
                        f"{self.schedule[k + 1].start}: leave no gap"
                    )
        _check_intervals(self.output_delay, "network.output_delay")
        _check_intervals(self.input_delay, "network.input_delay")
        return self


class PathPieceTable(_Strict):
    """One piece of the leader's reference path, valid until ``until`` (the last piece: for ever).

    Expressions in ``t``, the task-2 time ``tau = t - switch_time`` [s] (before task 2 the leader
    holds the path's start, at rest): positions [m] and heading ``psi`` [rad].
    """

    until: PositiveFloat | None = None
    x: Expr
    y: Expr
    z: Expr
    psi: Expr = 0.0


class TvfTable(_Strict):
    """Time-varying EFD vectors of task 2 (2.3): per harmonic, expressions in the task-2 time ``t``.

    A vector left out keeps its task-1 value; in the expression of ``B`` the symbol ``B1`` is the
    task-1 value of the same harmonic (``B = "B1 - 3*sin(0.05*pi*t)"``).
    """

    A: list[Expr] | Expr | None = None
    B: list[Expr] | Expr | None = None
    C: list[Expr] | Expr | None = None
    D: list[Expr] | Expr | None = None


class ImplicitTermTable(_Strict):
    """One term ``coefficient x^i y^j`` of an implicit polynomial (2.5), in world coordinates [m]."""

    i: int = Field(ge=0)
    j: int = Field(ge=0)
    coefficient: float


class ShapeTable(_Strict):
    """A closed formation curve by its elliptic Fourier descriptors (2.1), harmonics 1..n_h [m].

    ``implicit`` replaces the exact implicit polynomial of the curve by given terms (e.g. the
    thesis's printed IPF of section 2.7, to see erratum E12); design reports how far it is from
    vanishing on the curve.
    """

    center: list[float] = Field(min_length=2, max_length=2, description="(a_0, c_0): the task-1 centre [m]")
    A: list[float] = Field(min_length=1)
    B: list[float] = Field(min_length=1)
    C: list[float] = Field(min_length=1)
    D: list[float] = Field(min_length=1)
    tvf: TvfTable | None = None
    implicit: list[ImplicitTermTable] | None = None


class MissionTable(_Strict):
    """Chapter 2: ground robots deploy onto a curve around a quadrotor leader (task 1), then track the
    time-varying formation it carries (task 2).  Gains as in the thesis (L771-789); the robots' torque
    loop (case 1 or 2 of section 2.5) is their group's (``[groups.params] loop``)."""

    kind: Literal["uav-ugv"] = "uav-ugv"
    switch_time: PositiveFloat = Field(description="T_d: end of the deployment, start of task 2 [s]")
    lambda1: PositiveFloat = Field(default=0.5, ge=1e-9, description="decay rate of H in the deployment (2.22) [1/s]")
    filter_time: PositiveFloat = Field(default=0.2, description="low-pass filter of the reference particle [s]")
    epsilon: NonNegativeFloat = Field(default=1e-6, description="regularization of |grad H|^2 in (2.22)")
    Kx: PositiveFloat = 1.2
    Ky: PositiveFloat = 1.2
    Ktheta: PositiveFloat = 1.5
    Kv: PositiveFloat = 5.0
    robustifier: bool = Field(default=True, description="the term xi_w of (2.33)")
    cross_coupling: NonNegativeFloat = Field(
        default=0.0,
        description="Remark 2.8: gain [1/(m s^2)] feeding the robots' squared errors (signed, world "
        "axes) into the leader's roll and pitch loops during task 2; 0 = off",
    )
    curve_parameter: Literal["nearest", "polar"] = "nearest"
    shape: ShapeTable
    path: list[PathPieceTable] = Field(min_length=1)


class Shape3DTable(_Strict):
    """A planar closed curve in space by its 3-D EFD vectors (3.1), harmonics 1..n_h [m].

    The vectors must lie in one plane (Remark 3.1): ``planarity_tol`` (relative) accepts coefficients
    rounded to two decimals, as the thesis prints them.
    """

    center: list[float] = Field(min_length=3, max_length=3, description="(a_0, c_0, e_0) [m]")
    A: list[float] = Field(min_length=1)
    B: list[float] = Field(min_length=1)
    C: list[float] = Field(min_length=1)
    D: list[float] = Field(min_length=1)
    E: list[float] = Field(min_length=1)
    F: list[float] = Field(min_length=1)
    planarity_tol: PositiveFloat = 2e-3


class MotionTable(_Strict):
    """A rigid motion of the curve (section 3.1's moving centre, not in the thesis's examples).

    ``center``: the centre's position, three expressions in ``t`` [m] (default: fixed);
    ``spin``: the rotation angle about the plane's normal, an expression in ``t`` [rad].
    """

    center: list[Expr] | None = Field(default=None, min_length=3, max_length=3)
    spin: Expr = 0.0
    feedforward: bool = Field(default=True, description="dH/dt and the plane's motion in (3.11)-(3.12) (spec A8)")


class SpaceMissionTable(_Strict):
    """Chapter 3: robots deploy onto a planar curve in space: (3.11) on the cylinder through the curve,
    (3.12) onto its plane, (3.13) springs between nearest neighbours (Examples 1 and 2, L1096-1142)."""

    kind: Literal["space-curve"]
    lambda1: PositiveFloat = Field(ge=1e-9, description="decay rate of H (3.11) [1/s]")
    lambda2: PositiveFloat = Field(ge=1e-9, description="decay rate of the plane distance (3.12) [1/s]")
    secure_distance: PositiveFloat = Field(description="D_s of (3.13) [m]")
    neighbours: int = Field(default=2, ge=1, description="nearest neighbours of (3.13), recomputed every step")
    spring: Literal["one-sided", "printed", "unit"] = Field(
        default="one-sided", description="reading of (3.13) (spec A5): repel below D_s; as printed; unit-vector"
    )
    Krr_near: PositiveFloat = Field(default=2.0, description="spring gain where |H| < H0")
    Krr_far: PositiveFloat = Field(default=6.0, description="spring gain where |H| >= H0")
    H0: PositiveFloat = Field(
        description="threshold of the adaptive spring gain, in H's normalization "
        "(unit mean gradient on the curve: H ~ distance near it) [m]"
    )
    epsilon: NonNegativeFloat = Field(default=1e-6, description="regularization of |grad H|^2 in (3.11)")
    KP: PositiveFloat = Field(default=1.0, description="quadrotors: PD (3.16) position gain [1/s^2]")
    KD: PositiveFloat = Field(default=2.0, description="quadrotors: PD (3.16) velocity gain [1/s]")
    max_tilt: PositiveFloat = Field(
        default=0.5236,
        description="quadrotors: the largest angle between the commanded thrust and the vertical [rad] (30 deg, spec M3)",
    )
    shape: Shape3DTable
    motion: MotionTable | None = None


def _mission_kind(value) -> str:
    kind = value.get("kind", "uav-ugv") if isinstance(value, dict) else getattr(value, "kind", "uav-ugv")
    return kind if kind in ("uav-ugv", "space-curve") else "uav-ugv"


class Scenario(_Strict):
    """A complete, validated scenario; see the built-in files for examples.

    Give exactly one of ``agents`` and ``groups`` and exactly one of ``formation`` and ``mission``;
    ``initial`` is required with ``agents``.

    Attributes
    ----------
    name : str
        The scenario's name (in messages and the run's outputs).
    description : str
        Free text; empty by default.
    seed : int
        Seeds ``numpy.random.default_rng`` (a non-negative integer), a run's default source of the
        initial-state samples ``eta`` and of the network's loss and noise.
    agents : AgentsTable or None
        The fleet when every node is of one vehicle kind (``[agents]``).
    groups : list of GroupTable or None
        A team of vehicle groups (``[[groups]]``), instead of ``agents``; names must be distinct.
    graph : GraphTable
        The interaction topology: ``followers`` and ``edges`` or ``adjacency`` (node 0 the leader).
    leader : LeaderTable
        The leader's initial state ``x0`` and input ``u_0(t)`` (omitted: zero).
    formation : FormationTable or None
        The time-varying formation of chapter 4: offsets ``h_i(t)`` by phase.
    mission : MissionTable or SpaceMissionTable or None
        A mission of chapter 2 (``kind = "uav-ugv"``, the default) or chapter 3
        (``kind = "space-curve"``), instead of ``formation``.
    protocol : ProtocolTable
        The protocol kind (a registered one: (4.11), (4.25), (4.34), (4.56)) and its parameters.
    gains : GainsTable
        ``K`` by poles, LQR or given; ``Q``, ``F``, ``S`` designed unless given.
    initial : InitialTable or None
        The followers' initial states ``x_i(0)`` (expressions in ``i`` and ``eta``, or one state per
        follower).
    simulation : SimulationTable
        ``t_end`` and ``dt`` [s], the save interval, the integrator, its tolerances and the engine.
    network : NetworkTable or None
        The channel (switching, delays, loss, faults, noise); None for a perfect network.
    metrics : MetricsTable
        ``settling_band`` [m] and ``coupling_rtol`` for :func:`formationkit.evaluate`.
    safety : SafetyTable or None
        Collision counting and the safety filter (``[safety]``); None: no filter, linear agents unchecked.
    obstacles : list of ObstacleTable or None
        Static obstacles (``[[obstacles]]``): every vehicle's clearance to them is recorded, and the filter avoids them.
    """

    name: str
    description: str = ""
    seed: int = Field(default=0, ge=0, description="seeds numpy.random.default_rng (a non-negative integer)")
    agents: AgentsTable | None = None
    groups: list[GroupTable] | None = Field(
        default=None, min_length=1, description="a team of vehicle groups, instead of [agents]"
    )
    graph: GraphTable
    leader: LeaderTable
    formation: FormationTable | None = None
    mission: (
        Annotated[
            Annotated[MissionTable, Tag("uav-ugv")] | Annotated[SpaceMissionTable, Tag("space-curve")],
            Discriminator(_mission_kind),
        ]
        | None
    ) = None
    protocol: ProtocolTable = ProtocolTable()
    gains: GainsTable = GainsTable()
    initial: InitialTable | None = None
    simulation: SimulationTable
    network: NetworkTable | None = None
    metrics: MetricsTable = MetricsTable()
    safety: SafetyTable | None = None
    obstacles: list[ObstacleTable] | None = None

    @property
    def mission_kind(self) -> MissionKind:
        """The mission this scenario flies: chapter 4's ``tvf`` with a ``[formation]``, else its ``[mission]``'s."""
        return MissionKind.TVF if self.mission is None else MissionKind(self.mission.kind)

    @model_validator(mode="after")
    def _one_fleet(self):
        if (self.agents is None) == (self.groups is None):
            raise ValueError("give exactly one of [agents] (one vehicle kind) or [[groups]] (a team of groups)")
        if (self.formation is None) == (self.mission is None):
            raise ValueError("give exactly one of [formation] (chapter 4) or [mission] (chapter 2)")
        if self.agents is not None and self.initial is None:
            raise ValueError("[initial] is missing: it is required with [agents]")
        if self.groups is not None:
            names = [g.name for g in self.groups]
            if len(set(names)) != len(names):
                raise ValueError(f"groups have repeated names: {names}")
        return self
