"""Tests of :mod:`formationkit.shapes.offsets` (Definition 4.8, (4.5)-(4.6), Example 4.11, Example-1)."""

from __future__ import annotations

import functools
import re

import numpy as np
import pytest

from formationkit.dynamics.linear import LinearAgent
from formationkit.errors import AssumptionError, ScenarioError
from formationkit.scenarios.load import load_scenario
from formationkit.shapes.offsets import (
    NAMED_GROUPS,
    ExpressionOffsets,
    Formation,
    FormationPhase,
    PolygonOffsets,
    check_compatibility,
)
from formationkit.synthesis.plan import build_formation


def _agent_rows(offsets, t):
    """``(h, hdot)`` with one row per follower (evaluate() is component-major: one column per follower)."""
    h, hdot = offsets.evaluate(t)
    return h.T, hdot.T


ANCHOR = ("sin(theta) - cos(theta)", "2*sin(theta)")
OMEGA = 0.15
R_VAR = "3 + 3*exp(-0.18*(t - 15))"

A_DI = np.block([[np.zeros((2, 2)), np.eye(2)], [np.zeros((2, 4))]])
B_DI = np.vstack([np.zeros((2, 2)), np.eye(2)])

A1 = np.array([[0.0, -1.0, 1.0], [0.0, 0.0, 0.5], [-1.0, -1.0, 0.0]])
B1 = np.array([[0.0, 0.0], [0.0, 1.0], [1.0, 0.0]])
H_EX1 = [
    "2*sin(t + (i-1)*pi/4) - 2*cos(t + (i-1)*pi/4)",
    "-2*cos(t + (i-1)*pi/4)",
    "2*sin(t + (i-1)*pi/4)",
]
KH_THESIS_EX1 = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 0.5]])

TIMES = [0.0, 1.3, 7.0, 15.0, 22.5, 40.0]


@functools.cache
def polygon(groups, scale="3", omega=str(OMEGA)) -> PolygonOffsets:
    """Example 4.11's polygon (built once per argument set: SymPy makes construction slow)."""
    if isinstance(groups, str):
        groups = NAMED_GROUPS[groups]
    return PolygonOffsets(ANCHOR, 6, groups, scale, omega, 2)


def anchors(t: float, r: float, phi: float | None = None) -> np.ndarray:
    """The six anchor points ``r a(phi + (k-1) pi/3)`` of Example 4.11, shape (6, 2)."""
    phi = OMEGA * t if phi is None else phi
    th = phi + np.arange(6) * np.pi / 3
    return r * np.stack([np.sin(th) - np.cos(th), 2 * np.sin(th)], axis=1)


def single(offsets) -> Formation:
    return Formation((FormationPhase(0.0, np.inf, offsets),))


def cross(u: np.ndarray, v: np.ndarray) -> float:
    return float(u[0] * v[1] - u[1] * v[0])


# ---------------------------------------------------------------------- named groups
def test_named_groups_are_the_corrected_ones():
    assert NAMED_GROUPS["triangle"] == ((1,), (1, 3), (3,), (3, 5), (5,), (5, 1))
    assert NAMED_GROUPS["parallelogram"] == ((1,), (1, 3), (3,), (4,), (4, 6), (6,))
    assert NAMED_GROUPS["hexagon"] == ((1,), (2,), (3,), (4,), (5,), (6,))


@pytest.mark.parametrize("name", ["triangle", "parallelogram", "hexagon"])
@pytest.mark.parametrize("t", TIMES)
def test_offsets_sum_to_zero(name, t):
    off = polygon(name, scale=R_VAR)
    h, hdot = _agent_rows(off, t)
    assert h.shape == (6, 4) and hdot.shape == (6, 4)
    # the leader lies at the centroid of the followers: sum h_i = 0 (and so do its derivatives)
    np.testing.assert_allclose(h.sum(axis=0), 0.0, atol=1e-12)
    np.testing.assert_allclose(hdot.sum(axis=0), 0.0, atol=1e-12)
    assert np.abs(h[:, :2]).max() > 1.0  # not trivially zero


@pytest.mark.parametrize("t", TIMES)
def test_vertex_followers_sit_on_the_anchors(t):
    r = 3 + 3 * np.exp(-0.18 * (t - 15))
    a = anchors(t, r)
    for name in ("triangle", "parallelogram", "hexagon"):
        p = _agent_rows(polygon(name, scale=R_VAR), t)[0][:, :2]
        for i, g in enumerate(NAMED_GROUPS[name]):
            np.testing.assert_allclose(p[i], a[[k - 1 for k in g]].mean(axis=0), atol=1e-12)


@pytest.mark.parametrize("t", TIMES)
def test_triangle_shape(t):
    p = _agent_rows(polygon("triangle"), t)[0][:, :2]
    # vertices 1, 3, 5 (followers 1, 3, 5) and the edge midpoints 2, 4, 6
    for a, m, b in ((0, 1, 2), (2, 3, 4), (4, 5, 0)):
        assert cross(p[m] - p[a], p[b] - p[a]) == pytest.approx(0.0, abs=1e-12)  # on one line
        np.testing.assert_allclose(p[m], 0.5 * (p[a] + p[b]), atol=1e-12)
    # the three vertices are not collinear: a genuine triangle
    assert abs(cross(p[2] - p[0], p[4] - p[0])) > 1.0
    # 6 positions on exactly 3 lines: no midpoint lies on the line of the other two vertices
    assert abs(cross(p[3] - p[0], p[2] - p[0])) > 1e-3


@pytest.mark.parametrize("t", TIMES)
def test_parallelogram_shape(t):
    p = _agent_rows(polygon("parallelogram", scale=R_VAR), t)[0][:, :2]
    p1, p2, p3, p4, p5, p6 = p
    # vertices in order 1, 3, 4, 6: the diagonals 1-4 and 3-6 bisect each other
    np.testing.assert_allclose(p1 + p4, p3 + p6, atol=1e-12)
    # equivalently, opposite sides are equal vectors
    np.testing.assert_allclose(p3 - p1, p4 - p6, atol=1e-12)
    np.testing.assert_allclose(p4 - p3, p6 - p1, atol=1e-12)
    # 2 and 5 are the midpoints of the sides 1-3 and 4-6
    np.testing.assert_allclose(p2, 0.5 * (p1 + p3), atol=1e-12)
    np.testing.assert_allclose(p5, 0.5 * (p4 + p6), atol=1e-12)
    # non-degenerate: adjacent sides are not parallel
    assert abs(cross(p3 - p1, p6 - p1)) > 1.0
    # the printed (uncorrected) order 1, 3, 5 is not a parallelogram vertex set
    assert not np.allclose(p1 + p4, p3 + p5)


@pytest.mark.parametrize("t", TIMES)
def test_hexagon_shape(t):
    p = _agent_rows(polygon("hexagon", scale=R_VAR), t)[0][:, :2]
    d = np.linalg.norm(p[:, None] - p[None], axis=-1)
    assert d[~np.eye(6, dtype=bool)].min() > 0.5  # 6 distinct vertices
    # centrally symmetric (opposite vertices k and k+3) and convex (consistent turning direction)
    np.testing.assert_allclose(p[:3] + p[3:], 0.0, atol=1e-12)
    turns = [cross(p[(k + 1) % 6] - p[k], p[(k + 2) % 6] - p[(k + 1) % 6]) for k in range(6)]
    assert all(x > 0 for x in turns) or all(x < 0 for x in turns)


def test_printed_hexagon_typo_would_repeat_a_vertex():
    # the printed hexagon lists h6 twice; the corrected one must not
    printed = ((1,), (2,), (3,), (4,), (6,), (6,))
    p = _agent_rows(polygon(printed), 2.0)[0][:, :2]
    np.testing.assert_allclose(p[4], p[5])
    assert np.abs(p.sum(axis=0)).max() > 0.5  # and its offsets do not sum to zero


# ---------------------------------------------------------------------- derivatives
@pytest.mark.parametrize(
    ("scale", "omega"),
    [("3", "0.15"), (R_VAR, "0.15"), (R_VAR, "0.15 + 0.05*sin(t)"), ("2 + t/10", "0.3")],
)
@pytest.mark.parametrize("name", ["triangle", "parallelogram", "hexagon"])
def test_polygon_velocity_is_the_time_derivative(scale, omega, name):
    off = polygon(name, scale=scale, omega=omega)
    eps = 1e-5
    for t in (0.7, 16.0, 33.0):
        h, hdot = _agent_rows(off, t)
        hp, _ = _agent_rows(off, t + eps)
        hm, _ = _agent_rows(off, t - eps)
        numeric = (hp - hm) / (2 * eps)
        # velocity components of h are the derivative of its position components
        np.testing.assert_allclose(h[:, 2:], numeric[:, :2], atol=1e-7)
        # and hdot is the derivative of the whole of h
        np.testing.assert_allclose(hdot, numeric, atol=1e-7)
        np.testing.assert_allclose(hdot[:, :2], h[:, 2:], atol=1e-13)


def test_polygon_positions_with_varying_rotation_rate():
    off = polygon("hexagon", scale="2", omega="0.15 + 0.05*sin(t)")
    for t in (0.0, 2.0, 9.0):
        phi = 0.15 * t + 0.05 * (1 - np.cos(t))  # int_0^t omega
        np.testing.assert_allclose(_agent_rows(off, t)[0][:, :2], anchors(t, 2.0, phi), atol=1e-12)


def test_polygon_constant_scale_matches_printed_velocity():
    # with r constant, the printed velocity rows r w (cos + sin), 2 r w cos are exact
    off = polygon("hexagon", scale="3")
    for t in (0.0, 5.0, 12.0):
        th = OMEGA * t + np.arange(6) * np.pi / 3
        v = np.stack([3 * OMEGA * (np.cos(th) + np.sin(th)), 2 * 3 * OMEGA * np.cos(th)], axis=1)
        np.testing.assert_allclose(_agent_rows(off, t)[0][:, 2:], v, atol=1e-12)


def test_expression_offsets_derivative_is_exact():
    off = ExpressionOffsets.from_strings(8, H_EX1)
    for t in (0.0, 0.4, 3.0):
        th = t + np.arange(8) * np.pi / 4
        h, hdot = _agent_rows(off, t)
        np.testing.assert_allclose(h, 2 * np.stack([np.sin(th) - np.cos(th), -np.cos(th), np.sin(th)], 1), atol=1e-12)
        np.testing.assert_allclose(hdot, 2 * np.stack([np.cos(th) + np.sin(th), np.sin(th), np.cos(th)], 1), atol=1e-12)
        np.testing.assert_allclose(h.sum(axis=0), 0.0, atol=1e-12)  # "sum h_i = 0" of Example-1


# ---------------------------------------------------------------------- compatibility (4.5)-(4.6)
@pytest.mark.parametrize("scale", ["3", R_VAR])
@pytest.mark.parametrize("name", ["triangle", "parallelogram", "hexagon"])
def test_polygon_is_compatible_with_double_integrator(scale, name):
    (rep,) = check_compatibility(single(polygon(name, scale=scale)), A_DI, B_DI, horizon=45.0)
    assert rep.residual < 1e-10
    assert rep.relative_residual < 1e-10
    assert rep.K_h.shape == (2, 4)


def test_thesis_K_h_reproduces_constant_scale_polygon():
    # Example 4.11: K_h = [-w^2 I, 0] when r is constant
    Kh = np.hstack([-(OMEGA**2) * np.eye(2), np.zeros((2, 2))])
    off = polygon("hexagon", scale="3")
    for t in (0.0, 3.0, 11.0):
        h, hdot = _agent_rows(off, t)
        np.testing.assert_allclose(hdot, h @ (A_DI + B_DI @ Kh).T, atol=1e-12)
    (rep,) = check_compatibility(single(off), A_DI, B_DI, horizon=15.0)
    assert rep.K_h_residual < 1e-10


def test_ch4_ex1_offsets_compatible_and_K_h():
    off = ExpressionOffsets.from_strings(8, H_EX1)
    (rep,) = check_compatibility(single(off), A1, B1, horizon=20.0)
    assert rep.residual < 1e-10
    assert rep.K_h_residual < 1e-10
    Kh = rep.K_h
    assert Kh.shape == (2, 3)
    for t in (0.1, 2.0, 7.5, 19.0):
        h, hdot = _agent_rows(off, t)
        # the fitted K_h reproduces h' = (A + B K_h) h ...
        np.testing.assert_allclose(hdot, h @ (A1 + B1 @ Kh).T, atol=1e-10)
        # ... as does the thesis's K_h = [1 0 0; 0 0 0.5]; both agree on the span of the offsets
        np.testing.assert_allclose(hdot, h @ (A1 + B1 @ KH_THESIS_EX1).T, atol=1e-12)
        np.testing.assert_allclose(h @ (Kh - KH_THESIS_EX1).T, 0.0, atol=1e-10)


def _printed_velocity_offsets(scale: str) -> ExpressionOffsets:
    th = f"({OMEGA}*t + (i-1)*pi/3)"
    r = f"({scale})"
    return ExpressionOffsets.from_strings(
        6,
        [
            f"{r}*(sin{th} - cos{th})",
            f"2*{r}*sin{th}",
            f"{r}*{OMEGA}*(cos{th} + sin{th})",
            f"2*{r}*{OMEGA}*cos{th}",
        ],
    )


def test_printed_velocity_rows_are_compatible_when_scale_is_constant():
    (rep,) = check_compatibility(single(_printed_velocity_offsets("3")), A_DI, B_DI, horizon=15.0)
    assert rep.residual < 1e-12


def test_printed_velocity_rows_refused_when_scale_varies():
    horizon, samples = 10.0, 64
    off = _printed_velocity_offsets("3 + 3*exp(-0.18*t)")
    with pytest.raises(AssumptionError) as exc:
        check_compatibility(single(off), A_DI, B_DI, horizon=horizon, samples=samples)
    msg = str(exc.value)
    # the missing term is r'(t) a(theta): ||h' - A h - B u_r|| = |r'(t)| ||(sin - cos, 2 sin)||
    ts = (np.arange(samples) + 0.5) / samples * horizon
    th = OMEGA * ts[:, None] + np.arange(6)[None] * np.pi / 3
    res = 0.54 * np.exp(-0.18 * ts)[:, None] * np.hypot(np.sin(th) - np.cos(th), 2 * np.sin(th))
    expected = float(res.max())
    got = float(re.search(r"reaches ([0-9.eE+-]+)", msg).group(1))
    assert got == pytest.approx(expected, rel=5e-3)
    assert f"{expected:.3g}" in msg
    # bounded by the analytic sup over continuous time: 0.54 * max ||a(theta)|| = 0.54 * 2.288 at t = 0
    amax = np.hypot(
        np.sin(np.linspace(0, 2 * np.pi, 100001)) - np.cos(np.linspace(0, 2 * np.pi, 100001)),
        2 * np.sin(np.linspace(0, 2 * np.pi, 100001)),
    ).max()
    assert 0.9 * 0.54 * amax < got <= 0.54 * amax * 1.001
    assert "phase 0" in msg and "(4.5)" in msg
    follower = int(re.search(r"for follower (\d+)", msg).group(1))
    # followers 3 and 6 sit on opposite anchors (a(theta + pi) = -a(theta)) and tie for the worst
    assert res[:, follower - 1].max() == pytest.approx(expected, rel=1e-12)
    t_msg = float(re.search(r"at t = ([0-9.eE+-]+)", msg).group(1))
    assert t_msg == pytest.approx(ts[np.argmax(res[:, follower - 1])], rel=1e-3)


def test_compatibility_refuses_wrong_state_size():
    with pytest.raises(ScenarioError, match="components"):
        check_compatibility(single(polygon("hexagon")), A1, B1, horizon=10.0)


# ---------------------------------------------------------------------- Formation schedule
def _const(value: float) -> ExpressionOffsets:
    return ExpressionOffsets.from_strings(2, [str(value), "0"])


def test_formation_phase_lookup_at_boundaries():
    f = Formation(
        (
            FormationPhase(0.0, 15.0, _const(1)),
            FormationPhase(15.0, 30.0, _const(2)),
            FormationPhase(30.0, np.inf, _const(3)),
        )
    )
    assert f.switch_times == (15.0, 30.0)
    cases = [(0.0, 0), (14.999999, 0), (np.nextafter(15.0, 0.0), 0), (15.0, 1), (29.9, 1), (30.0, 2), (1e6, 2)]
    for t, k in cases:
        assert f.phase_index(t) == k, t
        assert _agent_rows(f, t)[0][0, 0] == k + 1, t
    # re-querying in reverse order is not fooled by the one-entry cache
    for t, k in reversed(cases):
        assert _agent_rows(f, t)[0][0, 0] == k + 1, t


def test_builtin_schedule_switches_at_15s():
    sc = load_scenario("double-integrator-leader-input")
    agent = LinearAgent(sc.agents.A, sc.agents.B, sc.agents.C)
    f = build_formation(sc, agent)
    assert f.switch_times == (15.0, 30.0) and len(f.phases) == 3
    before = np.nextafter(15.0, 0.0)
    # just before 15 s: the triangle with r = 3; follower 4 is the midpoint of anchors 3 and 5
    p = _agent_rows(f, before)[0][:, :2]
    a = anchors(before, 3.0)
    np.testing.assert_allclose(p[3], 0.5 * (a[2] + a[4]), atol=1e-9)
    # at 15 s: the parallelogram with r(15) = 6; follower 4 sits on anchor 4
    p = _agent_rows(f, 15.0)[0][:, :2]
    a = anchors(15.0, 6.0)
    np.testing.assert_allclose(p[3], a[3], atol=1e-12)
    np.testing.assert_allclose(p[1], 0.5 * (a[0] + a[2]), atol=1e-12)
    # at 30 s: the hexagon
    np.testing.assert_allclose(_agent_rows(f, 30.0)[0][:, :2], anchors(30.0, 3 + 3 * np.exp(-0.18 * 15)), atol=1e-12)


def test_formation_validation():
    with pytest.raises(ScenarioError, match="empty"):
        Formation(())
    with pytest.raises(ScenarioError, match="disagree"):
        Formation(
            (
                FormationPhase(0.0, 1.0, _const(1)),
                FormationPhase(1.0, np.inf, ExpressionOffsets.from_strings(3, ["0", "0"])),
            )
        )
    with pytest.raises(ScenarioError, match="anchor ids"):
        PolygonOffsets(ANCHOR, 6, ((1,), (7,)), "1", "0", 2)
