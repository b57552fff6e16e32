"""Domain classes refuse bad parameters with ModelError, naming the parameter as they know it.

The scenario layer adds the scenario key (``agents.quadrotor: ...``); the model itself must not.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from formationkit.controllers.pid import PidGains
from formationkit.controllers.quadrotor_cascade import CascadeController
from formationkit.dynamics.linear import LinearAgent
from formationkit.dynamics.quadrotor import Quadrotor, QuadrotorParams
from formationkit.errors import FormationError, ModelError

SCENARIO_PREFIXES = ("agents.", "quadrotor.", "scenario")

I2 = np.eye(2)
B2 = np.array([[0.0], [1.0]])
C2 = np.array([[1.0, 0.0]])


def _linear(**changes):
    kw = {"A": I2, "B": B2, "C": C2}
    kw.update(changes)
    return LinearAgent(**kw)


# (id, constructor, kwargs, fragments the message must contain: the parameter first)
CASES = [
    # LinearAgent
    ("A-not-square", _linear, {"A": np.zeros((2, 3))}, ["A has shape (2, 3)", "expected a square matrix"]),
    ("B-rows", _linear, {"B": np.zeros((3, 1))}, ["B has shape (3, 1)", "expected 2 rows to match A (2x2)"]),
    ("C-columns", _linear, {"C": np.zeros((1, 3))}, ["C has shape (1, 3)", "expected 2 columns to match A (2x2)"]),
    ("A-not-numeric", _linear, {"A": [["a", "b"], ["c", "d"]]}, ["A = ", "expected a matrix of numbers"]),
    ("A-1d", _linear, {"A": [1.0, 2.0]}, ["A has shape (2,)", "non-empty 2-D matrix"]),
    ("B-empty", _linear, {"B": np.zeros((2, 0))}, ["B has shape (2, 0)", "non-empty 2-D matrix"]),
    ("C-nonfinite", _linear, {"C": [[math.nan, 0.0]]}, ["C contains non-finite entries"]),
    # QuadrotorParams
    ("mass-negative", QuadrotorParams, {"mass": -1.0}, ["mass = -1.0", "expected a finite number > 0 [kg]"]),
    ("mass-text", QuadrotorParams, {"mass": "heavy"}, ["mass = 'heavy'", "expected a number [kg]"]),
    ("Ix-zero", QuadrotorParams, {"Ix": 0.0}, ["Ix = 0.0", "> 0 [kg m^2]"]),
    ("Jr-negative", QuadrotorParams, {"Jr": -1e-5}, ["Jr = -1e-05", ">= 0 [kg m^2]"]),
    ("arm-inf", QuadrotorParams, {"arm": math.inf}, ["arm = inf", "> 0 [m]"]),
    ("g-zero", QuadrotorParams, {"g": 0.0}, ["g = 0.0", "> 0 [m/s^2]"]),
    (
        "Kf-short",
        QuadrotorParams,
        {"Kf": (0.0, 0.0)},
        ["Kf = (0.0, 0.0)", "expected three numbers (K_fx, K_fy, K_fz) [N s/m]"],
    ),
    ("Kf-text", QuadrotorParams, {"Kf": ("a", 0.0, 0.0)}, ["Kf = ('a', 0.0, 0.0)", "three numbers"]),
    ("Kf-negative", QuadrotorParams, {"Kf": (0.0, 0.0, -1.0)}, ["Kf[2] = -1.0", ">= 0 [N s/m]"]),
    (
        "omega-order",
        QuadrotorParams,
        {"omega_min": 300.0, "omega_max": 200.0},
        ["omega_max = 200.0 <= omega_min = 300.0", "expected omega_min < omega_max [rad/s]"],
    ),
    (
        "omega_max-lift",
        QuadrotorParams,
        {"omega_max": 150.0},
        ["omega_max = 150.0", "cannot lift", "expected omega_max >"],
    ),
    ("omega_min-descend", QuadrotorParams, {"omega_min": 250.0}, ["omega_min = 250.0", "never descend"]),
    # PidGains
    ("kp-negative", PidGains, {"kp": -1.0}, ["kp = -1.0", "expected a number >= 0"]),
    ("ki-text", PidGains, {"kp": 1.0, "ki": "x"}, ["ki = 'x'", "expected a number"]),
    ("kd-nan", PidGains, {"kp": 1.0, "kd": math.nan}, ["kd = nan", "expected a finite number"]),
    ("tau-negative", PidGains, {"kp": 1.0, "tau": -0.1}, ["tau = -0.1", ">= 0"]),
    ("limits-order", PidGains, {"kp": 1.0, "u_min": 1.0, "u_max": 0.0}, ["u_min = 1.0, u_max = 0.0", "u_min < u_max"]),
    (
        "tracking_tau-zero",
        PidGains,
        {"kp": 1.0, "ki": 1.0, "tracking_tau": 0.0},
        ["tracking_tau = 0.0", "expected a time constant > 0 [s]"],
    ),
    ("Ti-zero", PidGains.from_standard, {"Kp": 1.0, "Ti": 0.0}, ["Ti = 0.0", "integral time > 0 [s]"]),
    ("Td-negative", PidGains.from_standard, {"Kp": 1.0, "Td": -1.0}, ["Td = -1.0", ">= 0"]),
    # the vehicle and the cascade around them
    ("Quadrotor-params", Quadrotor, {"params": {"mass": 1.0}}, ["params = ", "expected a QuadrotorParams"]),
    ("cascade-tilt", CascadeController, {"max_tilt": 2.0}, ["max_tilt = 2.0", "(0, pi/2) rad"]),
    ("cascade-mode", CascadeController, {"mode": "waypoint"}, ["mode = 'waypoint'", "expected one of"]),
    ("cascade-gains", CascadeController, {"yaw": 1.0}, ["yaw = 1.0", "expected PidGains"]),
]


@pytest.mark.parametrize("make, kwargs, fragments", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_bad_parameter_raises_model_error(make, kwargs, fragments):
    with pytest.raises(ModelError) as info:
        make(**kwargs)
    msg = str(info.value)
    assert isinstance(info.value, FormationError) and isinstance(info.value, ValueError)
    for fragment in fragments:
        assert fragment in msg, f"{fragment!r} not in {msg!r}"
    for prefix in SCENARIO_PREFIXES:
        assert prefix not in msg, f"scenario prefix {prefix!r} in {msg!r}"


def test_pid_label_qualifies_the_gain():
    # the loop's own label (not a scenario key) says which loop the gain belongs to
    with pytest.raises(ModelError, match=r"^roll\.kp = -2\.0: expected a number >= 0"):
        PidGains(kp=-2.0, name="roll")
    with pytest.raises(ModelError, match=r"^pid\.kp = -2\.0"):
        PidGains(kp=-2.0)


def test_unfiltered_derivative_on_the_error_is_a_model_error():
    gains = PidGains(kp=1.0, kd=1.0, tau=0.0)
    e = np.ones((1, 1))
    with pytest.raises(ModelError, match=r"pid\.tau = 0 with derivative action on the error"):
        gains.output(e, gains.initial_state(1, 1))
    assert gains.output(e, gains.initial_state(1, 1), rate=e)[0, 0] == 2.0  # measured rate: allowed


def test_good_parameters_still_accepted():
    agent = _linear()
    assert (agent.n, agent.p, agent.q) == (2, 1, 1)
    assert QuadrotorParams().mass == 0.486
    assert PidGains(kp=1.0, ki=1.0).tracking_tau == 1.0
    CascadeController()
