"""The plant registry: vehicle kinds a scenario can name (``agents.kind``, ``groups[k].kind``).

Adding a vehicle is its model (``dynamics/``), its plant (a class with the
:class:`~formationkit.plants.base.Plant` interface), one :func:`register_plant`
call and tests; nothing else in formationkit names vehicle kinds.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass

from ..controllers.path import PiecewisePath
from ..errors import ModelError, ScenarioError
from ..registry import Registry
from .base import Plant
from .holonomic import build_holonomic_plant
from .kinds import LINEAR, VIRTUAL
from .linear import build_linear_plant
from .quadrotor import build_particle_quadrotor_plant, build_path_quadrotor_plant, build_quadrotor_plant
from .quadrotor_params import QuadrotorParams
from .rotorpy import rotorpy_plant
from .ugv_leader import build_path_ugv_leader
from .unicycle import build_unicycle_plant
from .virtual import build_virtual_leader

__all__ = [
    "PlantContext",
    "PointContext",
    "PathContext",
    "PlantEntry",
    "capable_entry",
    "kinds_with",
    "point_kinds",
    "register_plant",
    "unregister_plant",
    "plant_entry",
    "registered_kinds",
    "plant_parameters",
    "PARAMETER_TABLES",
]


@dataclass(frozen=True)
class PlantContext:
    """What a plant builder may know besides its parameters.

    Attributes
    ----------
    dt : float
        The fixed step [s].
    leader_state : tuple of float or None
        ``leader.x0`` when the group carries the leader (node 0), else None.
    leader_input : tuple or None
        ``leader.input`` (expressions in ``t``) when the group carries the leader.
    """

    dt: float
    leader_state: tuple | None = None
    leader_input: tuple | None = None


@dataclass(frozen=True)
class PointContext:
    """What a chapter-3 plant builder may know besides its parameters: the mission's tracking loop.

    Vehicles whose velocity is commanded directly (holonomic robots) ignore it; vehicles that track a
    reference particle (quadrotors, (3.15)-(3.17)) take their PD gains and tilt limit from it.

    Attributes
    ----------
    dt : float
        The fixed step [s].
    KP : float
        ``mission.KP``, the PD (3.16) position gain [1/s^2].
    KD : float
        ``mission.KD``, its velocity gain [1/s].
    max_tilt : float
        ``mission.max_tilt`` [rad].
    """

    dt: float
    KP: float
    KD: float
    max_tilt: float


@dataclass(frozen=True)
class PathContext:
    """What a chapter-2 leader builder may know besides its parameters: the path it flies.

    Attributes
    ----------
    dt : float
        The fixed step [s].
    path : PiecewisePath
        The leader's path (``mission.path``).
    start : float
        When the path starts [s] (``mission.switch_time``: the leader waits at its start during the deployment).
    """

    dt: float
    path: PiecewisePath
    start: float


@dataclass(frozen=True)
class PlantEntry:
    """A registered vehicle kind, with what it can be in each chapter.

    Attributes
    ----------
    kind : str
        The name scenarios use.
    build : callable or None
        ``build(params: Mapping, context: PlantContext) -> Plant``, the vehicle as a chapter-4 agent: it
        exposes the linear model (4.4) its protocol is designed for.  ``params`` is the group's parameter
        table.  Every builder raises :class:`~formationkit.errors.FormationError` subclasses; ``design``
        prefixes the scenario key.  None: the kind cannot be a chapter-4 agent.
    description : str
        One line for ``formationkit check`` and the docs.
    build_point : callable or None
        ``build_point(params: Mapping, context: PointContext) -> Plant``, the vehicle as a chapter-3 robot:
        a plant with ``point(X) -> (3, m)``, the point the deployment law (3.11)-(3.13) is evaluated at, whose
        input is that point's velocity ``(3, m)`` [m/s].  None: the kind cannot deploy onto a space curve.
    build_ground : callable or None
        ``build_ground(params: Mapping, context: PlantContext) -> Plant``, the vehicle as a chapter-2 ground
        robot: a plant with ``posture(X) -> (3, m)`` (``[x, y, theta]`` of its controlled point),
        ``posture_rate(X, v_c)``, ``smooth`` and ``hold(X, u)``, whose input is the velocity command and its
        rate ``[v_c, w_c, v_c', w_c'] (4, m)`` of (2.24)/(2.31)-(2.33).  None: not a chapter-2 robot.
    build_path_leader : callable or None
        ``build_path_leader(params: Mapping, context: PathContext) -> Plant``, the vehicle as chapter 2's
        leader on its path: a plant with ``broadcast(X, dX)`` (Assumption 2), ``vehicle_states`` (what its
        ``leader.x0`` holds, for messages) and ``accepts_acceleration_feedforward`` (Remark 2.8), whose
        input is an acceleration feed-forward ``(2, 1)``.  None: it cannot lead a chapter-2 mission.
    table : str or None
        Where a scenario's ``[agents]`` / ``[[groups]]`` table holds the kind's parameters: a sub-table
        (``"params"``, the default; ``"quadrotor"``), or None for the table's own ``A``, ``B``, ``C``
        (general linear agents).
    params : type or None
        The parameter model (a pydantic model) the table is validated with; None: the builders validate
        the free-form table themselves.
    positions : bool
        The formation-level model (4.4) the kind exposes is the double integrator of positions [m] and
        velocities [m/s] driven by accelerations [m/s^2] (figures then give SI units); False: the units
        of the agent's own matrices, which formationkit does not know.
    grounded : bool
        The vehicle moves on the ground plane (a pose track ``x, y, theta``, as it is exported to the lab);
        False: it moves in space (exported as a flight trajectory).
    """

    kind: str
    build: Callable[[Mapping, PlantContext], Plant] | None
    description: str
    build_point: Callable[[Mapping, PointContext], Plant] | None = None
    build_ground: Callable[[Mapping, PlantContext], Plant] | None = None
    build_path_leader: Callable[[Mapping, PathContext], Plant] | None = None
    table: str | None = "params"
    params: type | None = None
    positions: bool = False
    grounded: bool = False


_PLANTS: Registry[PlantEntry] = Registry("vehicle kind", "formationkit.plants.registry.register_plant")


def register_plant(entry: PlantEntry, *, replace: bool = False) -> PlantEntry:
    """Make ``entry.kind`` available to scenarios; refuses to shadow a kind unless ``replace``.

    Parameters
    ----------
    entry : PlantEntry
        The vehicle kind, its builder and its description.
    replace : bool, optional
        Replace another entry already registered under ``entry.kind`` (registering the same entry
        again is always allowed).

    Returns
    -------
    PlantEntry
        ``entry``.

    Raises
    ------
    ValueError
        Another entry of the same kind is registered and ``replace`` is False.
    """
    return _PLANTS.register(entry, replace=replace)


def unregister_plant(kind: str) -> None:
    """Forget a kind (for tests that register their own)."""
    _PLANTS.unregister(kind)


def registered_kinds() -> list[str]:
    return _PLANTS.kinds()


def kinds_with(capability: str) -> list[str]:
    """The registered kinds whose entry has the builder ``capability`` (``"build_point"``, ...)."""
    return [kind for kind in registered_kinds() if getattr(_PLANTS.get(kind, where="kind"), capability) is not None]


def capable_entry(kind: str, capability: str, *, where: str, role: str) -> PlantEntry:
    """The entry of ``kind`` if it has the builder ``capability``; a ScenarioError naming ``where``, the
    ``role`` (``"deploy onto a space curve"``) and the kinds that can, otherwise."""
    entry = plant_entry(kind, where=where)
    if getattr(entry, capability) is None:
        able = ", ".join(map(repr, kinds_with(capability))) or "none"
        raise ScenarioError(
            f"{where} = {kind!r}: this vehicle kind cannot {role} (its registry entry has no {capability}); "
            f"kinds that can: {able}"
        )
    return entry


def ground_kinds() -> list[str]:
    """The registered kinds that move on the ground plane (their entry is ``grounded``)."""
    return [kind for kind in registered_kinds() if _PLANTS.get(kind, where="ground_kinds").grounded]


def point_kinds() -> list[str]:
    """The registered kinds that can be chapter-3 robots (their entry has ``build_point``)."""
    return kinds_with("build_point")


def plant_entry(kind: str, *, where: str) -> PlantEntry:
    """The entry of ``kind``; a ScenarioError naming ``where`` and the registered kinds otherwise."""
    return _PLANTS.get(kind, where=where)


#: The sub-tables of ``[agents]`` / ``[[groups]]`` that hold a kind's parameters.
PARAMETER_TABLES = ("quadrotor", "params")
_MATRICES = ("A", "B", "C")


def plant_parameters(entry: PlantEntry, table, where: str) -> tuple[dict, str]:
    """The parameters ``entry``'s builders receive from a scenario's ``[agents]`` / ``[[groups]]`` table, and
    their scenario key (for errors).

    Parameters
    ----------
    entry : PlantEntry
    table : AgentsTable or GroupTable
        The scenario table (``A``, ``B``, ``C`` and the sub-tables of :data:`PARAMETER_TABLES`).
    where : str
        Its key (``agents``, ``groups[1]``).

    Returns
    -------
    (dict, str)
        The parameters (validated by ``entry.params`` when the kind has a model), and where they sit.

    Raises
    ------
    ScenarioError
        The table gives parameters that are not its kind's (matrices for a kind with its own model,
        another kind's table, no matrices for a kind that takes them), or values the model refuses.
    """
    matrices = {name: getattr(table, name) for name in _MATRICES}
    given = [name for name in PARAMETER_TABLES if getattr(table, name) is not None]
    if entry.table is None:
        if any(m is None for m in matrices.values()):
            raise ScenarioError(f"{where}.kind = {entry.kind!r} needs A, B and C (its parameters are the matrices)")
        if given:
            raise ScenarioError(f"{where}.{given[0]}: kind = {entry.kind!r} takes A, B and C, not a parameter table")
        return matrices, where
    if any(m is not None for m in matrices.values()):
        raise ScenarioError(f"{where}.kind = {entry.kind!r} implies its own model: omit A, B, C")
    key = f"{where}.{entry.table}"
    for name in given:
        if name != entry.table:
            raise ScenarioError(f"{where}.{name} is not for kind = {entry.kind!r}: its parameters go in [{key}]")
    raw = getattr(table, entry.table)
    if raw is None:
        return {}, key
    if hasattr(raw, "model_dump"):  # typed by the schema already (the entry's model)
        return raw.model_dump(exclude_none=True), key
    if entry.params is None:
        return dict(raw), key
    try:
        return entry.params.model_validate(raw).model_dump(exclude_none=True), key
    except ValueError as exc:  # pydantic's ValidationError is a ValueError
        first = exc.errors()[0] if hasattr(exc, "errors") else {"loc": (), "msg": str(exc)}
        loc = ".".join(str(part) for part in first["loc"])
        raise ScenarioError(f"{key}{'.' + loc if loc else ''}: {first['msg']}") from None


def build_quadrotor_group(params: Mapping, context: PlantContext) -> Plant:
    """``kind = "quadrotor"``: the built-in plant, or on ``plant = "rotorpy"`` the same cascade flying
    RotorPy's vehicle (:mod:`formationkit.plants.rotorpy`; ``model`` then picks the cascade's torque law).

    The choice is made here, not in :func:`build_quadrotor_plant`, because the RotorPy plant wraps the
    built-in one (an import of it from ``plants.quadrotor`` would be a cycle).

    Parameters
    ----------
    params : Mapping
        The group's parameter table: ``plant`` (``"formationkit"``, the default, or ``"rotorpy"``)
        and the rest as :func:`build_quadrotor_plant` reads them (not modified).
    context : PlantContext
        Passed to :func:`build_quadrotor_plant` (the leader's state and input set the altitude
        profile of the group that carries the leader).

    Returns
    -------
    Plant
        A :class:`~formationkit.plants.quadrotor.QuadrotorPlant`, or a
        :class:`~formationkit.plants.rotorpy.RotorPyQuadrotorPlant` wrapping one.

    Raises
    ------
    ModelError
        ``plant`` not one of ``formationkit``, ``rotorpy``; RotorPy not installed; as :func:`build_quadrotor_plant`.
    """
    params = dict(params)
    plant = params.pop("plant", "formationkit")
    if plant == "formationkit":
        return build_quadrotor_plant(params, context)
    if plant == "rotorpy":
        return rotorpy_plant(build_quadrotor_plant(params, context))
    raise ModelError(
        f"plant = {plant!r}: expected 'formationkit' (the built-in model) or 'rotorpy' "
        "(RotorPy's Multirotor, pip install formationkit[rotorpy])"
    )


register_plant(PlantEntry(LINEAR, build_linear_plant, "general linear agents (4.4) with A, B, C", table=None))
register_plant(
    PlantEntry(
        "quadrotor",
        build_quadrotor_group,
        "nonlinear quadrotors (2.6)-(2.9) with the cascade of Fig. 2.10, x-y motion "
        "linearized to the double integrator of Example-2 (4.76); plant = 'rotorpy': "
        "RotorPy's Multirotor behind the same cascade",
        build_point=build_particle_quadrotor_plant,
        build_path_leader=build_path_quadrotor_plant,
        table="quadrotor",
        params=QuadrotorParams,
        positions=True,
    )
)
register_plant(
    PlantEntry(
        "unicycle",
        None,
        "wheeled ground robots (2.11)-(2.13) with a velocity-tracking inner loop (2.45)",
        build_ground=build_unicycle_plant,
        build_path_leader=build_path_ugv_leader,  # Remark 2.7: a UGV leader
        positions=True,
        grounded=True,
    )
)
register_plant(
    PlantEntry(
        VIRTUAL,
        None,
        "a virtual leader: a reference point moving exactly along chapter 2's path (the Robotino experiments)",
        build_path_leader=build_virtual_leader,
        positions=True,
        grounded=True,
    )
)
register_plant(
    PlantEntry(
        "holonomic",
        build_holonomic_plant,
        "holonomic point robots in space (3.4): p' = u",
        build_point=build_holonomic_plant,
        positions=True,
    )
)
