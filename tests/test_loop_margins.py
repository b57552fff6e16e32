"""Linear delay margins of the quadrotor loops (studies/loop_margins.py): closed forms and the time domain."""

from __future__ import annotations

import math

import control as ct
import numpy as np
import pytest

from formationkit.controllers.quadrotor_cascade import CascadeController
from formationkit.errors import ModelError
from formationkit.studies.loop_margins import attitude_loop, delay_margin_of, loop_delay_margins

K_EX2 = np.array([[-1.6, 0.0, -2.6, 0.0], [0.0, -1.6, 0.0, -2.6]])  # Example-2


def _pd_delay_margin(kp: float, kd: float) -> float:
    """Closed form for L = (kd s + kp) / s^2: |L(jw)| = 1 at w^2 = (kd^2 + sqrt(kd^4 + 4 kp^2)) / 2."""
    w = math.sqrt((kd**2 + math.sqrt(kd**4 + 4 * kp**2)) / 2)
    return math.atan2(kd * w, kp) / w


def test_ideal_formation_loop_matches_the_closed_form():
    margins = loop_delay_margins(K_EX2, CascadeController().attitude)
    assert margins.formation_without_attitude_lag == pytest.approx(_pd_delay_margin(1.6, 2.6), rel=1e-9)


def test_attitude_lag_only_shrinks_the_formation_margin():
    m = loop_delay_margins(K_EX2, CascadeController().attitude)
    assert m.attitude < 0.09 < m.formation < m.formation_without_attitude_lag


def _delayed_loop_growth(L: ct.TransferFunction, delay: float, dt: float = 1e-4, t_end: float = 6.0) -> float:
    """Ratio of the late to the early peak of the unity-feedback loop ``L`` with a pure input delay."""
    sys = ct.ss(L)
    A, B, C = (np.asarray(M, float) for M in (sys.A, sys.B, sys.C))
    n_delay = round(delay / dt)
    buffer = np.zeros(n_delay + 1)
    x = np.zeros(A.shape[0])
    x[0] = 1.0  # an initial perturbation
    peaks = []
    for k in range(int(t_end / dt)):
        y = float((C @ x)[0])
        buffer[k % (n_delay + 1)] = -y  # u(t) = -y(t), applied n_delay steps later
        u = buffer[(k + 1) % (n_delay + 1)]
        x = x + dt * (A @ x + B[:, 0] * u)
        peaks.append(abs(y))
    peaks = np.array(peaks)
    half = peaks.size // 2
    return peaks[half:].max() / peaks[:half].max()


@pytest.mark.parametrize("factor, grows", [(0.8, False), (1.2, True)])
def test_attitude_loop_margin_separates_decay_from_growth(factor, grows):
    L = attitude_loop(CascadeController().attitude)
    margin = delay_margin_of(L)
    growth = _delayed_loop_growth(L, factor * margin, t_end=1.5)
    assert bool(growth > 1.0) == grows


def test_unstable_or_wrong_sign_loops_are_refused():
    with pytest.raises(ModelError, match="expected negative position and velocity gains"):
        loop_delay_margins(-K_EX2, CascadeController().attitude)
    s = ct.tf("s")
    with pytest.raises(ModelError, match="unstable without any delay"):
        delay_margin_of(1 / (s - 1) ** 2)
    with pytest.raises(ModelError, match="never crosses unit gain"):
        delay_margin_of(0.1 / (s + 1))


def test_example_3_delay_sits_between_the_two_loop_margins():
    """ch4-ex3-delays flies Example-2's printed gains; its 90 ms input delay is inside the formation loop's
    margin and beyond the attitude loop's (the README's explanation of Example-3, scenario 2)."""
    from formationkit.scenarios.load import load_scenario

    ex3, ex2 = load_scenario("ch4-ex3-delays"), load_scenario("ch4-ex2")
    assert ex3.gains == ex2.gains and ex3.protocol == ex2.protocol
    (segment,) = ex3.network.input_delay
    m = loop_delay_margins(np.asarray(ex3.gains.K), CascadeController().attitude)
    assert m.attitude < segment.delay < m.formation
