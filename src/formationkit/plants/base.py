"""What a plant is: one group's vehicles and inner loops behind the linear model (4.4).

Chapter 4's protocols are designed for the linear model (4.4); a *plant* is
what that model stands for.  For linear agents the plant is the model itself;
for quadrotors (Example-2) it is the nonlinear vehicle with its cascade, whose
x-y motion is made a double integrator by feedback linearization (4.76).

A plant is batched over the ``m`` nodes of its group, component-major: its
state is ``(n_states, m)``, one column per node.  It declares

* the formation-level state it exposes to the protocol (``formation_state``,
  the ``x_i`` of (4.4), ``(n, m)``) and takes the model input ``u_i`` (``(p, m)``);
* the signals it records (:class:`Signal`: name, components, units, meaning),
  from which metrics, figures and animations choose what to compute and draw.

Signals travel with a run: :meth:`Signal.to_attrs` writes the declaration
into the netCDF variable's attributes and :func:`declared_signals` reads it
back, so a saved ``trajectory.nc`` is enough for the figures.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from enum import Enum
from typing import Protocol as TypingProtocol

import numpy as np

from ..dynamics.linear import LinearAgent

__all__ = ["Plant", "Signal", "SignalRole", "Summary", "Reduction", "FigureSpec", "declared_signals"]


class SignalRole(str, Enum):
    """What a signal means to the viewers, beyond its name."""

    POSITION = "position"  # world position X, Y, Z [m]: drawn in 3-D


class Reduction(str, Enum):
    """How a metric is reduced from a signal over the followers."""

    PEAK_ABS = "peak_abs"  # max over time, followers and chosen components of |s|
    FINAL_ABS_MAX = "final_abs_max"  # max over followers and components of |s(t_end)|
    TIME_ACTIVE = "time_active"  # longest time any follower had s > 0, at the save interval [s]


@dataclass(frozen=True)
class Summary:
    """A scalar metric of a signal, reported under ``metrics.json["summary"][name]``."""

    name: str
    reduction: Reduction
    components: tuple[int, ...] | None = None  # None: all components

    def to_text(self) -> str:
        return json.dumps([self.name, self.reduction.value, None if self.components is None else list(self.components)])

    @classmethod
    def from_text(cls, text: str) -> Summary:
        name, reduction, components = json.loads(text)
        return cls(name, Reduction(reduction), None if components is None else tuple(components))


@dataclass(frozen=True)
class FigureSpec:
    """A per-component time-series figure of a signal (``figures/<stem>.png``)."""

    stem: str
    title: str
    symbol: str
    leader: bool = False  # draw the leader's curve too


@dataclass(frozen=True)
class Signal:
    """A quantity a plant records at every saved time.

    Attributes
    ----------
    name : str
        Dataset variable name.
    description : str
        What it is, with the thesis equation or figure.
    units : str
    components : tuple of str
        Labels of its components (empty: a scalar per node).
    dim : str or None
        Dataset dimension of the components (e.g. ``"xyz"``); None for a scalar.
    role : SignalRole or None
    figure : FigureSpec or None
    summaries : tuple of Summary
    """

    name: str
    description: str
    units: str
    components: tuple[str, ...] = ()
    dim: str | None = None
    role: SignalRole | None = None
    figure: FigureSpec | None = None
    summaries: tuple[Summary, ...] = field(default=())

    def __post_init__(self) -> None:
        if bool(self.components) != (self.dim is not None):
            raise ValueError(f"signal {self.name!r}: give both components and dim, or neither (a scalar)")

    @property
    def size(self) -> int:
        return max(1, len(self.components))

    def to_attrs(self) -> dict[str, str]:
        """netCDF attributes that declare the signal (read back by :func:`declared_signals`)."""
        attrs = {"long_name": self.description, "units": self.units, "fk_signal": "1"}
        if self.role is not None:
            attrs["fk_role"] = self.role.value
        if self.figure is not None:
            f = self.figure
            attrs["fk_figure"] = json.dumps([f.stem, f.title, f.symbol, f.leader])
        if self.summaries:
            attrs["fk_summaries"] = json.dumps([s.to_text() for s in self.summaries])
        return attrs


def declared_signals(variables: Mapping) -> list[Signal]:
    """The plant signals declared in a Dataset's variables (``ds.data_vars``), in order."""
    out = []
    for name, var in variables.items():
        attrs = var.attrs
        if attrs.get("fk_signal") != "1":
            continue
        extra = [d for d in var.dims if d not in ("time", "agent")]
        figure = None
        if "fk_figure" in attrs:
            stem, title, symbol, leader = json.loads(attrs["fk_figure"])
            figure = FigureSpec(stem, title, symbol, bool(leader))
        summaries = tuple(Summary.from_text(s) for s in json.loads(attrs.get("fk_summaries", "[]")))
        labels = tuple(str(v) for v in var[extra[0]].values) if extra else ()
        out.append(
            Signal(
                str(name),
                str(attrs.get("long_name", name)),
                str(attrs.get("units", "")),
                labels,
                extra[0] if extra else None,
                SignalRole(attrs["fk_role"]) if "fk_role" in attrs else None,
                figure,
                summaries,
            )
        )
    return out


class Plant(TypingProtocol):
    """Interface of a plant (see the module docstring); frozen parameters only, no run state.

    Attributes
    ----------
    model : LinearAgent
        The linear model (4.4) the protocol is designed for, state size ``n``.
    n_states : int
        Plant state rows per node (vehicle and controller states).
    n_vehicle_states : int
        Entries of an initial state as a scenario gives it (``leader.x0``, ``initial.x``).
    leader_extra_inputs : int
        Entries of ``leader.input`` beyond the model's ``p`` that this plant reads when it
        carries the leader (the quadrotor's vertical acceleration); 0 for none.
    signals : tuple of Signal
        What :meth:`records` returns, in order.
    """

    model: LinearAgent
    n_states: int
    n_vehicle_states: int
    leader_extra_inputs: int
    signals: tuple[Signal, ...]

    def initial_state(self, vehicles: np.ndarray, eta: np.ndarray) -> np.ndarray:
        """Plant states ``(n_states, m)`` from scenario initial states ``(n_vehicle_states, m)``.

        ``eta (m,)`` is each node's seeded U[0, 1) sample (NaN for the leader), the same that
        initial-state expressions see; plants with per-vehicle random parameters draw them from it.
        """

    def check_step(self, dt: float) -> None:
        """Raise :class:`~formationkit.errors.ModelError` if the fixed step ``dt`` [s] is too large for the plant."""

    def formation_state(self, X: np.ndarray) -> np.ndarray:
        """The model state ``x_i`` (``(n, m)``) of plant states ``X (n_states, m)``."""

    def derivative_into(self, t: float, out: np.ndarray, X: np.ndarray, u: np.ndarray) -> None:
        """Write the derivative of ``X (n_states, m)`` under model inputs ``u (p, m)`` into ``out``."""

    def records(self, t: float, X: np.ndarray, u: np.ndarray) -> dict[str, np.ndarray]:
        """The declared signals at one saved time, each ``(size, m)``."""


def records_over_time(plant, times: np.ndarray, X: np.ndarray, u: np.ndarray) -> dict[str, np.ndarray]:
    """The declared signals of ``plant`` at every saved time, each ``(T, size, m)``.

    ``X (T, n_states, m)`` are the plant states and ``u (T, p, m)`` the model inputs at the saved
    ``times (T,)``.  A plant that batches them over time offers ``records_many(times, X, u)``; any other
    gives :meth:`Plant.records` time after time.
    """
    many = getattr(plant, "records_many", None)
    if many is not None:
        return many(times, X, u)
    per_time = [plant.records(float(t), X[k], u[k]) for k, t in enumerate(times)]
    return {name: np.stack([r[name] for r in per_time]) for name in per_time[0]} if per_time else {}
