"""The plant registry: vehicle kinds a scenario can name (``agents.kind``, ``groups[k].kind``).

Adding a vehicle is its model (``dynamics/``), its plant (a class with the
:class:`~formationkit.plants.base.Plant` interface), one :func:`register_plant`
call and tests; nothing else in formationkit names vehicle kinds.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass

from ..errors import ModelError
from ..registry import Registry
from .base import Plant
from .holonomic import build_holonomic_plant
from .linear import build_linear_plant
from .quadrotor import build_quadrotor_plant
from .rotorpy import rotorpy_plant
from .unicycle import build_unicycle_plant

__all__ = ["PlantContext", "PlantEntry", "register_plant", "unregister_plant", "plant_entry", "registered_kinds"]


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
class PlantEntry:
    """A registered vehicle kind.

    Attributes
    ----------
    kind : str
        The name scenarios use.
    build : callable
        ``build(params: Mapping, context: PlantContext) -> Plant``; ``params`` is the
        group's parameter table.  Raises :class:`~formationkit.errors.FormationError`
        subclasses; ``design`` prefixes the scenario key.
    description : str
        One line for ``formationkit check`` and the docs.
    """

    kind: str
    build: Callable[[Mapping, PlantContext], Plant]
    description: str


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


def plant_entry(kind: str, *, where: str) -> PlantEntry:
    """The entry of ``kind``; a ScenarioError naming ``where`` and the registered kinds otherwise."""
    return _PLANTS.get(kind, where=where)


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


register_plant(PlantEntry("linear", build_linear_plant, "general linear agents (4.4) with A, B, C"))
register_plant(
    PlantEntry(
        "quadrotor",
        build_quadrotor_group,
        "nonlinear quadrotors (2.6)-(2.9) with the cascade of Fig. 2.10, x-y motion "
        "linearized to the double integrator of Example-2 (4.76); plant = 'rotorpy': "
        "RotorPy's Multirotor behind the same cascade",
    )
)
register_plant(
    PlantEntry(
        "unicycle",
        build_unicycle_plant,
        "wheeled ground robots (2.11)-(2.13) with a velocity-tracking inner loop (2.45)",
    )
)
register_plant(PlantEntry("holonomic", build_holonomic_plant, "holonomic point robots in space (3.4): p' = u"))
