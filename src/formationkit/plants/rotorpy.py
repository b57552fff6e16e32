"""Quadrotors flown on RotorPy's ``Multirotor``: an independent vehicle model behind the same cascade.

``agents.quadrotor.plant = "rotorpy"`` (issue 11) keeps everything of the
built-in quadrotor plant (:class:`~formationkit.plants.quadrotor.QuadrotorPlant`)
except the vehicle: the formation protocol's virtual accelerations (4.77), the
altitude profile, the cascade of Fig. 2.10 with the map (4.76) and its rotor
mixer are the same objects, and the rotor speeds they command drive RotorPy 3.0's
rigid body (``rotorpy.vehicles.multirotor.Multirotor``, J. Folk et al., "RotorPy:
A Python-based multirotor simulator with aerodynamics for education and
research", 2023) instead of formationkit's own model.  ``model`` (``"thesis"``,
default, or ``"rigid-body"``) still picks the cascade's torque law, the one written
for that model (:meth:`~formationkit.dynamics.quadrotor.QuadrotorBase.torques`),
so ``model = "rigid-body", plant = "rotorpy"`` flies the exact-kinematics cascade on
an independent exact rigid body.  RotorPy is an optional extra
(``pip install formationkit[rotorpy]``), imported only when such a plant is built.

The parameter map (:func:`rotorpy_params`)
------------------------------------------
* mass, inertia ``diag(I_x, I_y, I_z)``, thrust coefficient ``k_eta = b``,
  yaw-moment coefficient ``k_m = sigma``, rotor limits ``[omega_min, omega_max]``;
* rotor geometry and spin directions read off the mixer of Section 2.2.2
  (:meth:`~formationkit.dynamics.quadrotor.Quadrotor.forces`): rotors 1, 2 on
  the body x arm at ``x = -l, +l`` (``u_theta = b l (Om1^2 - Om2^2)``), rotors 3, 4
  on the y arm at ``y = +l, -l`` (``u_phi = b l (Om3^2 - Om4^2)``), rotor
  directions ``(+1, +1, -1, -1)`` (``u_psi = sigma (Om1^2 + Om2^2 - Om3^2 - Om4^2)``),
  so that RotorPy's wrench ``sum_i r_i x T_i + dir_i k_m Om_i^2 e_z`` is exactly
  ``[u_phi, u_theta, u_psi]``;
* translational drag matched at hover: RotorPy's drag is quadratic parasitic drag
  (``c_D``, set to 0) and the rotor H-force ``H_i = -Omega_i diag(k_d, k_d, k_z) v_i``
  at each hub (``v_i`` the hub's body-frame airspeed), linear in the airspeed like
  ``-K_f v`` of (2.8).  With ``k_d = K_fx / (4 Omega_h)``, ``k_z = K_fz / (4 Omega_h)``
  (``Omega_h`` the hover speed) the four rotors of a level vehicle at hover speed
  give exactly ``-K_f v``; elsewhere RotorPy's drag acts in the body frame and
  scales with the rotor speeds, and its hub forces damp the body rates slightly
  (time constant about 190 s at the defaults), which (2.9) has not.  RotorPy has one
  ``k_d`` for body x and y, so ``K_fx = K_fy`` is required; with ``K_f = 0`` the
  aerodynamics are off (``aero = False``, half the cost of an evaluation).
  Translational lift ``k_h`` and flapping ``k_flap`` are 0.  Without the matched drag, the
  ``ch4-ex2`` leader, flown open loop at up to 1.8 m/s, ends 0.69 m away from the
  built-in plant's after 45 s (the followers with it; the formation errors agree);
* no rotor inertia: RotorPy has no gyroscopic rotor term, so ``J_r`` is dropped
  (``J_r`` is 1/130 of ``I_x``, and ``Omega_r = 0`` whenever roll and pitch torques
  are zero, see :mod:`formationkit.dynamics.quadrotor`);
* motors instantaneous: RotorPy's motor is a first-order lag with time constant
  ``tau_m`` (``Om' = (Om_cmd - Om) / tau_m``), and its wrench is computed from the
  rotor-speed *state*.  :meth:`RotorPyQuadrotor.derivative` evaluates
  ``Multirotor.statedot`` with the rotor-speed state set to the commanded
  (clipped) speeds, which is the limit ``tau_m -> 0`` exactly, the motor of the
  built-in model.  ``tau_m`` (required by the constructor) then enters nothing;
* gravity: RotorPy fixes ``g = 9.81 m/s^2``; other values are refused.

How it is integrated
--------------------
The engine integrates one flat state with fixed-step RK4.  The plant's
vehicle rows are RotorPy's own state ``[x, v, q, w]`` (``q`` the scalar-last
quaternion ``[i, j, k, w]`` of the body-to-world rotation, ``w`` the body rates),
and the plant's derivative is RotorPy's: ``x' = v``, ``(v', w')`` from
``Multirotor.statedot`` and ``q' = rotorpy.vehicles.multirotor.quat_dot(q, w)``.
At every RK4 stage the cascade samples the vehicle state and its rotor
command is held constant over that evaluation, as ``statedot`` assumes (the
command is a function of the stage's state, exactly as for the built-in
plant).  Our RK4 thus integrates RotorPy's model with the step the scenario
chose, rather than ``Multirotor.step`` (SciPy's adaptive RK45 per vehicle and
per step, with a zero-order hold over ``dt``): one integrator for the whole
team, the same stages and step as the built-in plant, so the comparison
measures the vehicle models and not two integrators or a hold; a true hold over
``dt`` would need a per-step hook for plants, which a plant (parameters only, no
run state) cannot keep.  ``Multirotor.step`` would also renormalize ``q`` after
every step; RK4 keeps ``|q| = 1`` to its order (the kinematics preserve the
norm; ``max | |q| - 1 |`` after the 45 s of ``ch4-ex2`` at 2.5 ms: 6.7e-10), and every
use here normalizes.

The cascade sees the vehicle through its Euler view, the 12 rows of the
scenario layout (:mod:`formationkit.dynamics.quadrotor`): the Z-Y-X angles of
``q`` and their rates (2.7) from the body rates, computed by the rigid body's own
conversions (RotorPy's state is the rigid body's with the quaternion's scalar
last); records are ``base``'s, computed from that same view, so metrics, figures
and ``animate`` are unchanged.

RotorPy's ``Multirotor`` is a one-vehicle model: the derivative calls it once
per vehicle, the one Python loop over vehicles inside a step in formationkit
(a team of 7 makes about 28 calls per RK4 step).
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass, field
from types import ModuleType

import numpy as np

from ..dynamics.quadrotor import N_STATES as N_EULER_STATES
from ..dynamics.quadrotor import QuadrotorParams, RigidBodyQuadrotor
from ..errors import ModelError
from .quadrotor import FORMATION_ROWS, QuadrotorPlant

__all__ = [
    "INSTALL_HINT",
    "N_ROTORPY_STATES",
    "RotorPyQuadrotor",
    "RotorPyQuadrotorPlant",
    "euler_state",
    "import_multirotor",
    "rotorpy_params",
    "rotorpy_plant",
    "rotorpy_state",
]

#: What to run when RotorPy is missing.
INSTALL_HINT = "pip install formationkit[rotorpy]"

#: Rows of RotorPy's vehicle state ``[x (3), v (3), q = [i, j, k, w] (4), w (3)]``.
N_ROTORPY_STATES = 13
_X, _V, _Q, _W = slice(0, 3), slice(3, 6), slice(6, 10), slice(10, 13)
#: RotorPy's rows in the order of the rigid body's ``[x, v, q_w, q_x, q_y, q_z, w]``, and back: the
#: two states differ only in where the quaternion keeps its scalar.
_TO_RIGID_BODY = np.array([0, 1, 2, 3, 4, 5, 9, 6, 7, 8, 10, 11, 12])
_TO_ROTORPY = np.argsort(_TO_RIGID_BODY)
#: Its Euler view and back (no parameter enters them).
_EULER_VIEW = RigidBodyQuadrotor()

#: RotorPy's fixed gravitational acceleration [m/s^2] (``Multirotor.g``).
ROTORPY_G = 9.81

#: ``tau_m`` handed to RotorPy's constructor [s]; it enters nothing here (motors are instantaneous).
_UNUSED_MOTOR_TIME_CONSTANT = 1e-3

_NO_WIND = np.zeros(3)
_NO_WIND.setflags(write=False)


def import_multirotor() -> ModuleType:
    """``rotorpy.vehicles.multirotor``, or a ModelError that says how to install it.

    Raises
    ------
    ModelError
        RotorPy is not importable: ``plant = 'rotorpy' needs ...: pip install formationkit[rotorpy]``.
    """
    try:
        return importlib.import_module("rotorpy.vehicles.multirotor")
    except ImportError as exc:
        raise ModelError(
            f"plant = 'rotorpy' needs RotorPy, an optional extra that is not installed ({exc}): "
            f"{INSTALL_HINT}, or use plant = 'formationkit'"
        ) from None


# ----------------------------------------------------------------- state layouts
def _rigid_body(state: np.ndarray) -> np.ndarray:
    """The rigid body's layout (:class:`~formationkit.dynamics.quadrotor.RigidBodyQuadrotor`, scalar-first
    quaternion) of RotorPy states ``(13, m)``."""
    return np.asarray(state, dtype=float)[_TO_RIGID_BODY]


def rotorpy_state(euler: np.ndarray) -> np.ndarray:
    """RotorPy's ``[x, v, q, w]`` ``(13, m)`` of Euler-view states ``(12, m)`` (the scenario layout of
    :mod:`formationkit.dynamics.quadrotor`): the quaternion of the Z-Y-X angles, the body rates of
    their rates (2.7)."""
    return _EULER_VIEW.from_euler_state(np.asarray(euler, dtype=float))[_TO_ROTORPY]


def euler_state(state: np.ndarray) -> np.ndarray:
    """The Euler view ``(12, m)`` ``[X, Y, Z, Xd, Yd, Zd, phi, theta, psi, phid, thetad, psid]`` of RotorPy
    states ``(13, m)``: the vehicle as the cascade and the recorded signals see it."""
    return _EULER_VIEW.euler_state(_rigid_body(state))


# ----------------------------------------------------------------- parameters and vehicle
def rotorpy_params(params: QuadrotorParams) -> dict:
    """RotorPy's ``quad_params`` of a formationkit quadrotor (the map of the module docstring).

    Parameters
    ----------
    params : QuadrotorParams

    Returns
    -------
    dict
        Keys of ``rotorpy.vehicles.hummingbird_params.quad_params``; of the aerodynamic
        coefficients only the rotor drag ``k_d``, ``k_z`` are nonzero (drag matched at hover).

    Raises
    ------
    ModelError
        ``params`` not a QuadrotorParams, ``g`` other than RotorPy's 9.81 m/s^2, or ``K_fx != K_fy``.
    """
    if not isinstance(params, QuadrotorParams):
        raise ModelError(f"params = {params!r}: expected a QuadrotorParams")
    if params.g != ROTORPY_G:
        raise ModelError(
            f"g = {params.g!r}: RotorPy's Multirotor fixes g = {ROTORPY_G} m/s^2; expected {ROTORPY_G} "
            "with plant = 'rotorpy'"
        )
    kfx, kfy, kfz = params.Kf
    if kfx != kfy:
        raise ModelError(
            f"Kf = {list(params.Kf)}: RotorPy's rotor drag has one coefficient for body x and y; "
            "expected Kf[0] == Kf[1] with plant = 'rotorpy'"
        )
    per_rotor = 4.0 * params.hover_speed  # sum of the four rotor speeds at hover [rad/s]
    arm = params.arm
    return {
        "mass": params.mass,
        "Ixx": params.Ix,
        "Iyy": params.Iy,
        "Izz": params.Iz,
        "Ixy": 0.0,
        "Ixz": 0.0,
        "Iyz": 0.0,
        "c_Dx": 0.0,
        "c_Dy": 0.0,
        "c_Dz": 0.0,
        "num_rotors": 4,
        "rotor_pos": {
            "r1": np.array([-arm, 0.0, 0.0]),  # u_theta = b l (Om1^2 - Om2^2): tau_y = -x T
            "r2": np.array([arm, 0.0, 0.0]),
            "r3": np.array([0.0, arm, 0.0]),  # u_phi = b l (Om3^2 - Om4^2): tau_x = y T
            "r4": np.array([0.0, -arm, 0.0]),
        },
        "rotor_directions": np.array([1.0, 1.0, -1.0, -1.0]),  # u_psi = sigma (Om1^2 + Om2^2 - Om3^2 - Om4^2)
        "rotor_speed_min": params.omega_min,
        "rotor_speed_max": params.omega_max,
        "k_eta": params.b,
        "k_m": params.sigma,
        "k_d": kfx / per_rotor,
        "k_z": kfz / per_rotor,  # sum_i H_i = -K_f v for a level vehicle at hover
        "k_h": 0.0,
        "k_flap": 0.0,
        "tau_m": _UNUSED_MOTOR_TIME_CONSTANT,
        "motor_noise_std": 0.0,
    }


@dataclass(frozen=True, eq=False)
class RotorPyQuadrotor:
    """RotorPy's ``Multirotor`` with formationkit's parameters, batched by a loop over vehicles.

    Parameters
    ----------
    params : QuadrotorParams

    Attributes
    ----------
    multirotor : rotorpy.vehicles.multirotor.Multirotor
        Built from :func:`rotorpy_params`, ``cmd_motor_speeds`` abstraction, no ground contact,
        aerodynamics (the rotor drag) on unless ``K_f = 0``.

    Raises
    ------
    ModelError
        RotorPy not installed (with the ``pip install`` line), or parameters RotorPy cannot take.
    """

    params: QuadrotorParams = field(default_factory=QuadrotorParams)
    multirotor: object = field(init=False, repr=False)
    _quat_dot: object = field(init=False, repr=False)
    _limits: RigidBodyQuadrotor = field(init=False, repr=False)  # its rotor limits (clip_speeds)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_limits", RigidBodyQuadrotor(self.params))
        module = import_multirotor()
        vehicle = module.Multirotor(
            rotorpy_params(self.params),
            control_abstraction="cmd_motor_speeds",
            aero=any(k > 0.0 for k in self.params.Kf),
            enable_ground=False,
        )
        object.__setattr__(self, "multirotor", vehicle)
        object.__setattr__(self, "_quat_dot", module.quat_dot)

    def derivative(self, t: float, state: np.ndarray, rotor_speeds: np.ndarray) -> np.ndarray:
        """RotorPy's right-hand side with instantaneous motors.

        ``x' = v``; ``(v', w')`` = ``Multirotor.statedot`` at rotor speeds equal to ``rotor_speeds``
        (Newton-Euler: ``m v' = m g + R (T + sum_i H_i)``, ``I w' = M - w x I w``, no wind);
        ``q' = quat_dot(q, w)``.

        Parameters
        ----------
        t : float
            Time [s] (unused: the model is time invariant).
        state : (13, m) array
            ``[x, v, q, w]`` (:data:`N_ROTORPY_STATES`).
        rotor_speeds : (4, m) array
            ``Omega_1..Omega_4`` [rad/s], clipped to ``[omega_min, omega_max]`` as RotorPy's motors are.

        Returns
        -------
        (13, m) array
        """
        # the speeds become the rotor-speed state, which statedot does not clip (it clips the command)
        speeds = self._limits.clip_speeds(rotor_speeds)
        out = np.empty(np.shape(state))
        out[_X] = state[_V]
        vehicle, quat_dot = self.multirotor, self._quat_dot
        for j in range(state.shape[1]):  # RotorPy's Multirotor is one vehicle: no batched form in numpy
            q, w, om = state[_Q, j], state[_W, j], speeds[:, j]
            # rotor-speed state = command: the instantaneous motor (tau_m -> 0) of the built-in model
            s = {"x": state[_X, j], "v": state[_V, j], "q": q, "w": w, "wind": _NO_WIND, "rotor_speeds": om}
            sd = vehicle.statedot(s, {"cmd_motor_speeds": om}, 0.0)
            out[_V, j] = sd["vdot"]
            out[_Q, j] = quat_dot(q, w)
            out[_W, j] = sd["wdot"]
        return out

    def wrench(self, rotor_speeds: np.ndarray) -> np.ndarray:
        """Body thrust and torques ``[F_z, tau_x, tau_y, tau_z]`` ``(4, m)`` RotorPy computes at rest.

        RotorPy's ``compute_body_wrench`` at zero body rates and airspeed: compare with
        :meth:`formationkit.dynamics.quadrotor.Quadrotor.forces` (the same ``[u_z, u_phi, u_theta, u_psi]``).

        Parameters
        ----------
        rotor_speeds : (4, m) array
            Rotor speeds of ``m`` vehicles, one column per vehicle [rad/s].

        Returns
        -------
        (4, m) array
            ``[F_z, tau_x, tau_y, tau_z]`` per vehicle [N, N m, N m, N m].
        """
        speeds = np.asarray(rotor_speeds, dtype=float)
        out = np.empty(speeds.shape)
        for j in range(speeds.shape[1]):
            force, moment = self.multirotor.compute_body_wrench(np.zeros(3), speeds[:, j], np.zeros(3))
            out[0, j] = force[2]
            out[1:, j] = moment
        return out


# ----------------------------------------------------------------- the plant
@dataclass(frozen=True, eq=False)
class RotorPyQuadrotorPlant:
    """The quadrotor plant of Example-2 on RotorPy's vehicle: ``base``'s cascade and references, RotorPy's body.

    Node state, component-major ``(13 + 13, m)``: rows 0-12 RotorPy's ``[x, v, q, w]``
    (:data:`N_ROTORPY_STATES`), then the cascade's controller rows (those of ``base``, the
    rotor-saturation clock last).  Scenario states stay the 12-row Euler view (converted by
    :func:`rotorpy_state`); the formation-level state ``[X, Y, Xd, Yd]`` and every declared
    signal are ``base``'s.

    Parameters
    ----------
    base : QuadrotorPlant
        The built-in plant whose controller, altitude profile, model (4.4) and signals are used;
        its vehicle model (``model = "thesis"`` or ``"rigid-body"``) is the one the cascade's
        torque law was written for (:meth:`~formationkit.dynamics.quadrotor.QuadrotorBase.torques`),
        and its parameters are mapped onto RotorPy's (:func:`rotorpy_params`).

    Raises
    ------
    ModelError
        ``base`` not a QuadrotorPlant, RotorPy missing, or parameters RotorPy cannot take.
    """

    base: QuadrotorPlant
    vehicle: RotorPyQuadrotor = field(init=False, repr=False)
    n_vehicle_states = N_EULER_STATES

    @property
    def collision_radius(self) -> float:
        """``base``'s collision radius [m]."""
        return self.base.collision_radius

    def __post_init__(self) -> None:
        if not isinstance(self.base, QuadrotorPlant):
            raise ModelError(f"base = {self.base!r}: expected a QuadrotorPlant")
        object.__setattr__(self, "vehicle", RotorPyQuadrotor(self.base.quadrotor.params))

    @property
    def model(self):
        return self.base.model

    @property
    def leader_extra_inputs(self) -> int:
        return self.base.leader_extra_inputs

    @property
    def altitude(self):
        """``base``'s altitude profile ``[Z_r, Zd_r, Zdd_r]`` (checked by ``design`` on the run's grid)."""
        return self.base.altitude

    @property
    def signals(self):
        return self.base.signals

    @property
    def controller(self):
        return self.base.controller

    @property
    def quadrotor(self):
        """The formationkit model the cascade is written for (not the one flown)."""
        return self.base.quadrotor

    @property
    def n_states(self) -> int:
        return N_ROTORPY_STATES + self.base.controller.n_states

    def formation_state(self, X: np.ndarray) -> np.ndarray:
        return X[FORMATION_ROWS]  # position and velocity lead both layouts

    def initial_state(self, vehicles: np.ndarray, eta: np.ndarray) -> np.ndarray:
        """Plant state ``(n_states, m)`` from Euler-view vehicle states ``(12, m)`` (controllers at rest)."""
        joint = self.base.initial_state(vehicles, eta)
        return np.concatenate([rotorpy_state(vehicles), joint[self.base.quadrotor.n :]])

    def euler_view(self, X: np.ndarray) -> np.ndarray:
        """The vehicles' 12-row Euler view ``(12, m)`` of plant states ``X``."""
        return euler_state(X[:N_ROTORPY_STATES])

    def check_step(self, dt: float) -> None:
        """The cascade's RK4 step bound (see :meth:`CascadeController.check_step`); RotorPy's body
        linearizes at hover to the same loops."""
        self.base.check_step(dt)

    def derivative_into(self, t: float, out: np.ndarray, X: np.ndarray, u: np.ndarray) -> None:
        x = X[:N_ROTORPY_STATES]
        ctrl = self.base.controller.control(t, euler_state(x), X[N_ROTORPY_STATES:], self.base.references(t, u))
        out[:N_ROTORPY_STATES] = self.vehicle.derivative(t, x, ctrl.rotor_speeds)
        out[N_ROTORPY_STATES:] = ctrl.dstate

    def records(self, t: float, X: np.ndarray, u: np.ndarray) -> dict[str, np.ndarray]:
        """``base``'s signals, of the same vehicles in ``base``'s own state layout."""
        own = self.base.quadrotor.from_euler_state(euler_state(X[:N_ROTORPY_STATES]))
        return self.base.records(t, np.concatenate([own, X[N_ROTORPY_STATES:]]), u)


def rotorpy_plant(base: QuadrotorPlant) -> RotorPyQuadrotorPlant:
    """``base`` flown on RotorPy (``agents.quadrotor.plant = "rotorpy"``).

    Raises
    ------
    ModelError
        RotorPy is not installed (``pip install formationkit[rotorpy]``), ``base`` flies a mission
        path (only the chapter-4 plant of Example-2 is offered on RotorPy), or its parameters have
        no RotorPy counterpart (``g``, ``K_fx != K_fy``).
    """
    if base.path is not None:
        raise ModelError(
            "plant = 'rotorpy' flies the chapter-4 quadrotors of Example-2 (acceleration mode); "
            "a quadrotor on a mission path uses plant = 'formationkit'"
        )
    return RotorPyQuadrotorPlant(base)
