"""Ground-robot groups of chapter 2: unicycles (2.11)-(2.13) with their velocity-tracking inner loop.

Node state, component-major ``(6, m)``: the posture ``[x, y, theta]`` of the
controlled point c [m, m, rad], the body velocities ``[v, w]`` [m/s, rad/s],
and ``eta``, the robot's seeded U[0, 1) sample that sets its friction and
disturbance (the thesis's ``delta_j``, L785-787; a constant state, ``eta' = 0``).

The plant's input is the velocity command and its time derivative,
``u = [v_c, w_c, v_c', w_c']`` (4, m), from the kinematic laws of chapter 2.
The inner loop turns it into wheel torques:

* ``ROBUST``: the robust torque law (2.45), sign corrected (case 2 of section 2.5);
* ``SERVO``: the model-free velocity servo ``B^-1 M K_4 e_v`` (case 1, variant 1c of the spec);
* ``KINEMATIC``: perfect velocity tracking (Assumption 4): ``v = v_c`` is imposed,
  no torques (the Robotino experiments and the kinematic bench).

Friction and disturbance are the thesis's (:func:`thesis_friction`,
:func:`thesis_disturbance`) or none.
"""

from __future__ import annotations

import enum
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from ..controllers.unicycle import TorqueGains, robust_torque, torque_switch, velocity_servo_torque
from ..dynamics.robotino import OmniWheels
from ..dynamics.unicycle import THESIS_DISTURBANCE_BOUND, Unicycle, UnicycleParams, thesis_disturbance, thesis_friction
from ..errors import ModelError
from .base import FigureSpec, Signal, SignalRole

__all__ = ["InnerLoop", "UnicyclePlant", "build_unicycle_plant"]


class InnerLoop(str, enum.Enum):
    ROBUST = "robust"
    SERVO = "servo"
    KINEMATIC = "kinematic"


_SIGNALS = (
    Signal(
        "position", "position of the controlled point c (Z = 0)", "m", ("X", "Y", "Z"), "xyz", role=SignalRole.POSITION
    ),
    Signal(
        "velocity",
        "body velocities v_j, w_j",
        "m/s, rad/s",
        ("v", "w"),
        "body",
        figure=FigureSpec("ugv_velocities", "UGV velocities $v_j$ [m/s], $w_j$ [rad/s] (cf. Fig. 2.15)", "v_j"),
    ),
    Signal(
        "wheel_torque",
        "wheel torques tau_R, tau_L",
        "N m",
        ("right", "left"),
        "wheel",
        figure=FigureSpec(
            "ugv_torques", "UGV wheel torques $\\tau_{R,j}, \\tau_{L,j}$ [N m] (cf. Fig. 2.16)", "\\tau_j"
        ),
    ),
    Signal(
        "wheel_speed",
        "wheel speeds (differential drive: right, left; Robotino: wheels 1-3)",
        "rad/s",
        ("1", "2", "3"),
        "wheels",
    ),
)


@dataclass(frozen=True, eq=False)
class UnicyclePlant:
    """A group of unicycles (see the module docstring).

    Parameters
    ----------
    model : Unicycle
    loop : InnerLoop
    gains : TorqueGains
    disturbed : bool
        Apply the thesis's friction and disturbance.
    omni : OmniWheels or None
        Record the Robotino's three wheel speeds (2.53) instead of two differential-drive ones.
    """

    model: Unicycle = field(default_factory=Unicycle)
    loop: InnerLoop = InnerLoop.ROBUST
    gains: TorqueGains = field(default_factory=TorqueGains)
    disturbed: bool = True
    omni: OmniWheels | None = None
    radius: float | None = None  # the scenario's collision_radius; None: the footprint's
    n_states = 6
    n_vehicle_states = 3
    leader_extra_inputs = 0
    signals = _SIGNALS

    @property
    def collision_radius(self) -> float:
        """The radius [m] of the circle about the controlled point c that encloses the robot (issue 25).

        Default from the footprint: a differential-drive base is the circle through its wheels
        (``half_track``) about the axle's centre, seen from c (``offset`` ahead): ``half_track + |offset|``;
        a Robotino's base reaches its omni wheels, ``centre_distance + wheel_radius`` (2.53), plus ``|offset|``.
        """
        if self.radius is not None:
            return float(self.radius)
        p = self.model.params
        body = self.omni.centre_distance + self.omni.wheel_radius if self.omni is not None else p.half_track
        return float(body + abs(p.offset))

    def __post_init__(self) -> None:
        if self.loop is InnerLoop.ROBUST and self.disturbed:
            self.gains.require_bound(THESIS_DISTURBANCE_BOUND)

    def check_step(self, dt: float) -> None:
        """The inner loop's gain ``K_4`` must be resolved by the step: ``dt K_4 < 1``."""
        if self.loop is not InnerLoop.KINEMATIC and dt * float(np.max(self.gains.K4)) >= 1.0:
            raise ModelError(
                f"dt = {dt:g} s is too large for the velocity loop K4 = {self.gains.K4.tolist()} 1/s: "
                f"use dt < {1.0 / float(np.max(self.gains.K4)):.3g}"
            )

    def initial_state(self, vehicles: np.ndarray, eta: np.ndarray) -> np.ndarray:
        """Postures ``(3, m)`` at rest (spec M5), with each robot's ``eta``."""
        X = np.zeros((6, vehicles.shape[1]))
        X[:3] = vehicles
        X[5] = eta
        return X

    def formation_state(self, X: np.ndarray) -> np.ndarray:
        return X[:3]

    def posture(self, X: np.ndarray) -> np.ndarray:
        """The postures ``q = [x, y, theta] (3, m)`` of the controlled points (2.11), what chapter 2's laws read."""
        return X[:3]

    def posture_rate(self, X: np.ndarray, vc: np.ndarray) -> np.ndarray:
        """``q'`` (2.11) ``(3, m)`` under the velocity command ``vc = [v_c, w_c] (2, m)``: the robots move with
        their body velocities (the command itself for the kinematic loop)."""
        return self.model.kinematics(X[:3], vc if self.loop is InnerLoop.KINEMATIC else X[3:5])

    def _forces(self, t: float, X: np.ndarray):
        if not self.disturbed:
            zero = np.zeros((2, X.shape[1]))
            return zero, zero
        return thesis_friction(X[3:5], X[5]), thesis_disturbance(t, X[5])

    @property
    def smooth(self) -> bool:
        """False when the inner loop has the discontinuous sign term of (2.45) (held over a step)."""
        return not (self.loop is InnerLoop.ROBUST and self.gains.boundary_layer is None)

    def hold(self, X: np.ndarray, u: np.ndarray) -> np.ndarray | None:
        """The sign term of (2.45) at the start of a step, held over its stages."""
        return torque_switch(X[3:5], u[:2], self.gains) if self.loop is InnerLoop.ROBUST else None

    def velocities(self, X: np.ndarray, u: np.ndarray) -> np.ndarray:
        """The body velocities ``[v, w]`` the robots move with: their state, or the command (kinematic)."""
        return u[:2] if self.loop is InnerLoop.KINEMATIC else X[3:5]

    def torques(self, t: float, X: np.ndarray, u: np.ndarray, held: np.ndarray | None = None) -> np.ndarray:
        """Wheel torques ``(2, m)`` [N m] of the inner loop for commands ``u = [v_c, w_c, v_c', w_c']``."""
        if self.loop is InnerLoop.KINEMATIC:
            return np.zeros((2, X.shape[1]))
        friction, _ = self._forces(t, X)
        if self.loop is InnerLoop.ROBUST:
            return robust_torque(self.model, X[3:5], u[:2], u[2:4], friction, self.gains, held)
        return velocity_servo_torque(self.model, X[3:5], u[:2], self.gains)

    def derivative_into(
        self, t: float, out: np.ndarray, X: np.ndarray, u: np.ndarray, held: np.ndarray | None = None
    ) -> None:
        out[:3] = self.model.kinematics(X[:3], self.velocities(X, u))
        if self.loop is InnerLoop.KINEMATIC:
            out[3:5] = u[2:4]
        else:
            friction, disturbance = self._forces(t, X)
            out[3:5] = self.model.acceleration(X[3:5], self.torques(t, X, u, held), friction, disturbance)
        out[5] = 0.0

    def records(self, t: float, X: np.ndarray, u: np.ndarray) -> dict[str, np.ndarray]:
        v = self.velocities(X, u)
        speeds = np.full((3, X.shape[1]), np.nan)
        if self.omni is not None:
            speeds[:] = self.omni.unicycle_wheel_speeds(v)
        else:
            speeds[:2] = self.model.wheel_speeds(v)
        return {
            "position": np.vstack([X[:2], np.zeros((1, X.shape[1]))]),
            "velocity": v,
            "wheel_torque": self.torques(t, X, u),
            "wheel_speed": speeds,
        }


_OWN_KEYS = {"loop", "K4", "gamma", "boundary_layer", "disturbed", "omni", "collision_radius"}


def build_unicycle_plant(params: Mapping, context) -> UnicyclePlant:
    """``kind = "unicycle"``: ``[groups.params]`` keys ``mass``, ``inertia``, ``wheel_radius``,
    ``half_track``, ``offset``, ``body_mass``, ``wheel_inertia`` (:class:`UnicycleParams`), ``loop``
    (robust | servo | kinematic), ``K4``, ``gamma``, ``boundary_layer``, ``disturbed`` (bool) and
    ``omni = {wheel_radius, centre_distance}`` for the Robotino's wheels (2.53) and ``collision_radius`` [m]
    (default: :attr:`UnicyclePlant.collision_radius`).

    Parameters
    ----------
    params : Mapping
        The group's parameter table (the keys above; the :class:`UnicycleParams` keys in SI units,
        ``omni`` in [m]).  ``loop`` defaults to ``"robust"``, ``disturbed`` to True; ``K4``,
        ``gamma`` and ``boundary_layer`` are pairs (linear, angular) overriding :class:`TorqueGains`.
    context : PlantContext
        Unused: a unicycle group needs nothing besides its parameters.

    Returns
    -------
    UnicyclePlant

    Raises
    ------
    ModelError
        An unknown key, an unknown ``loop``, a gain that is not a list of two, an ``omni`` that is
        not a table of ``wheel_radius`` and ``centre_distance``, or values that
        :class:`UnicycleParams`, :class:`TorqueGains` or :class:`OmniWheels` reject.
    """
    p = dict(params)
    known = set(UnicycleParams.__dataclass_fields__)
    unknown = sorted(set(p) - known - _OWN_KEYS)
    if unknown:
        raise ModelError(f"{unknown[0]} is not a unicycle parameter: expected some of {sorted(known | _OWN_KEYS)}")
    try:
        loop = InnerLoop(p.get("loop", "robust"))
    except ValueError:
        raise ModelError(f"loop = {p.get('loop')!r}: expected one of {[m.value for m in InnerLoop]}") from None
    for k in ("K4", "gamma", "boundary_layer"):
        if p.get(k) is not None and not isinstance(p[k], (list, tuple)):
            raise ModelError(f"{k} = {p[k]!r}: expected a list of two gains (linear, angular)")
    gains = TorqueGains(**{k: tuple(p[k]) for k in ("K4", "gamma", "boundary_layer") if p.get(k) is not None})
    omni = p.get("omni")
    if omni is not None and (not isinstance(omni, Mapping) or set(omni) - {"wheel_radius", "centre_distance"}):
        raise ModelError(f"omni = {omni!r}: expected a table {{wheel_radius = ..., centre_distance = ...}} [m]")
    return UnicyclePlant(
        Unicycle(UnicycleParams(**{k: v for k, v in p.items() if k in known})),
        loop,
        gains,
        bool(p.get("disturbed", True)),
        None if omni is None else OmniWheels(**omni),
        _radius(p.get("collision_radius")),
    )


def _radius(value) -> float | None:
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0 or value == float("inf"):
        raise ModelError(f"collision_radius = {value!r}: expected a finite number > 0 [m]")
    return float(value)
