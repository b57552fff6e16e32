"""Chapter 2's ground-robot law: deploy onto the leader's curve (task 1), then track its TVF (task 2).

Every robot runs it alone, from its own posture and the leader's broadcast
(Assumptions 1-2): the leader's pose, velocities and accelerations, and the
EFD vectors of the shape with their time derivatives.  Robots exchange
nothing, so their commands are local by construction (batched: one column
per robot, no coupling between columns).

**Task 1, deployment** (2.16)-(2.24), ``t < T_d``: a reference particle
``p_r`` flows down the shape's implicit polynomial, ``p_r' = F(p_r)`` (2.22)
(evaluated on the particle, spec A2), a first-order filter
``tau_f p_f' = p_r - p_f`` smooths it, (2.17)-(2.18) turn it into a virtual
unicycle and (2.24) tracks it.  Protocol fields: ``p_r`` and ``p_f`` (2 + 2).

**Task 2, TVF tracking** (2.25)-(2.33), ``t >= T_d``: robot j's reference is
``p_q + R(psi_q) EFDs(delta_j, tau)`` with ``delta_j`` fixed at ``T_d``
(:meth:`UavUgvLaw.curve_parameters`), tracked with (2.31)-(2.33).

The broadcast reaches the robots over the run's channel (:meth:`UavUgvLaw.transmit`): on a perfect one
every robot holds the leader's message of now; under ``[network]`` a delayed one, or the last one it
received.  A robot then uses the leader's pose of that message and the shape at its time stamp.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np

from ..controllers.unicycle import (
    TrackingGains,
    kinematic_command,
    robot_frame_error,
    turn_rate,
    tvf_command,
    tvf_reference,
    virtual_unicycle,
)
from ..shapes.deployment import deployment_velocity
from ..shapes.efd import DynamicEFD
from ..shapes.implicit import ImplicitPolynomial
from .base import Field, Message

__all__ = ["CurveParameter", "UavUgvLaw", "LEADER_BROADCAST"]

#: The leader's pose broadcast, 9 floats (Assumption 2, L603-605).
LEADER_BROADCAST = ("x_q", "y_q", "psi_q", "xd_q", "yd_q", "psid_q", "xdd_q", "ydd_q", "psidd_q")


class CurveParameter(str, enum.Enum):
    """How robot j's curve parameter ``delta_j`` is chosen at ``T_d`` (spec A6)."""

    NEAREST = "nearest"  # the nearest curve point to the robot (no jump of the reference along the curve)
    POLAR = "polar"  # the robot's polar angle in the leader frame (the literal reading of L548)


@dataclass(frozen=True, eq=False)
class UavUgvLaw:
    """The chapter-2 law, parameters only.

    Parameters
    ----------
    H : ImplicitPolynomial
        Implicit polynomial (2.5) of the task-1 curve in world coordinates [m].
    shape : DynamicEFD
        The curve's EFD in task-2 time ``tau`` (its centre is not used: task 2 centres it on the leader).
    gains : TrackingGains
    lambda1 : float
        Decay rate of H in (2.22) [1/s].
    filter_time : float
        ``tau_f`` of the reference filter [s].
    epsilon : float
        Regularization of ``|grad H|^2`` in (2.22).
    switch_time : float
        ``T_d`` [s].
    offset : float
        The robots' ``d`` [m] (in (2.33)).
    curve_parameter : CurveParameter
    """

    H: ImplicitPolynomial
    shape: DynamicEFD
    gains: TrackingGains
    lambda1: float
    filter_time: float
    epsilon: float
    switch_time: float
    offset: float
    curve_parameter: CurveParameter = CurveParameter.NEAREST
    cross_coupling: float = 0.0

    equation = "(2.22)-(2.33)"
    edge_fields = ()
    needs_relative = False  # a robot reads the leader's broadcast itself (heard), not sums
    needs_heard = True
    needs_edges = False
    needs_leader_difference = False
    fields = (
        Field("p_r", 2, "deployment reference particle (2.22) [m]"),
        Field("p_f", 2, "low-pass filtered reference [m]"),
    )

    @property
    def messages(self) -> tuple[Message, ...]:
        n = 4 * self.shape.n_harmonics
        return (
            Message("leader_state", len(LEADER_BROADCAST), "leader pose, velocities, accelerations (leader only)"),
            Message("efd", 3 * n, "A, B, C, D(tau) and their first two time derivatives (leader only)"),
        )

    def transmit(
        self, t: float, broadcast: np.ndarray, n_nodes: int, out: dict[str, np.ndarray] | None = None
    ) -> dict[str, np.ndarray]:
        """What the nodes send, name -> ``(size, N+1)``: the leader's broadcast in column 0, nothing (NaN) from
        the robots.

        The EFD vectors (2.4) are a program of the task time known in advance, so the message carries their
        time stamp ``t`` (one float) in their place: a robot evaluates the vectors at the stamp of the message
        it holds, which is what receiving them (late, or an old one after a loss) would give.  The exchange
        is counted at the declared size.  ``out``, from an earlier call, is filled in place (the robots'
        columns stay NaN).
        """
        if out is None:
            out = {"leader_state": np.full((broadcast.size, n_nodes), np.nan), "efd": np.full((1, n_nodes), np.nan)}
        out["leader_state"][:, 0] = broadcast
        out["efd"][0, 0] = t
        return out

    def initial_fields(self, q: np.ndarray) -> np.ndarray:
        """``[p_r; p_f] (4, m)`` at the robots' positions (spec A3)."""
        return np.vstack([q[:2], q[:2]])

    def in_task2(self, t: float) -> bool:
        return t >= self.switch_time

    # ------------------------------------------------------------------ task 1
    def deployment(self, q: np.ndarray, z: np.ndarray):
        """Task 1 at postures ``q (3, m)`` and fields ``z (4, m)``: ``(command (2, m), dz (4, m), reference (3, m), e)``."""
        p_r, p_f = z[:2], z[2:4]
        F, _ = deployment_velocity(self.H, p_r, self.lambda1, self.epsilon)
        pdot = (p_r - p_f) / self.filter_time
        pddot = (F - pdot) / self.filter_time
        theta_r, v_r, w_r = virtual_unicycle(pdot, pddot, np.arctan2(F[1], F[0]))
        ref = np.vstack([p_f, theta_r])
        e = robot_frame_error(q, ref)
        return kinematic_command(e, v_r, w_r, self.gains), np.vstack([F, pdot]), ref, e

    # ------------------------------------------------------------------ task 2
    def offsets(self, tau: float, delta: np.ndarray):
        """``o, o', o''`` ``(2, m)`` of the curve at ``delta (m,)`` and task time ``tau`` (2.4)."""
        return (
            self.shape.offsets(delta, tau).T,
            self.shape.offsets_dt(delta, tau).T,
            self.shape.offsets_dt2(delta, tau).T,
        )

    def tracking(self, tau: float, q: np.ndarray, leader: np.ndarray, delta: np.ndarray):
        """Task 2: ``(command (2, m), reference (3, m), e (3, m))`` (2.25)-(2.33)."""
        o, od, odd = self.offsets(tau, delta)
        p_r, pdot_r, pddot_r = tvf_reference(leader, o, od, odd)
        theta_r = np.arctan2(pdot_r[1], pdot_r[0])
        thetadot_r = turn_rate(pdot_r, pddot_r)
        ref = np.vstack([p_r, theta_r])
        e = robot_frame_error(q, ref)
        return tvf_command(q, e, pdot_r, thetadot_r, leader, o, od, self.offset, self.gains), ref, e

    def leader_feedforward(self, tau: float, q: np.ndarray, leader: np.ndarray, delta: np.ndarray) -> np.ndarray:
        """Remark 2.8: ``-k [sum_j e_x |e_x|, sum_j e_y |e_y|]`` [m/s^2] in world axes, the robots' squared
        position errors (with their signs, so that the leader moves to reduce them) fed into its
        acceleration loop; ``(2, 1)``, zero when ``cross_coupling = 0``.

        Only the pose and velocities of ``leader`` are used (its accelerations are not yet known).
        """
        if self.cross_coupling == 0.0:
            return np.zeros((2, 1))
        o, od, odd = self.offsets(tau, delta)
        p_r, _, _ = tvf_reference(leader, o, od, odd)
        e = p_r - q[:2]
        return (-self.cross_coupling * (e * np.abs(e)).sum(axis=1))[:, None]

    def curve_parameters(self, q: np.ndarray, leader: np.ndarray, samples: int = 4096) -> np.ndarray:
        """``delta_j`` at the switch, from each robot's position and the leader's pose (spec A6)."""
        x_q, y_q, psi = leader[0], leader[1], leader[2]
        c, s = np.cos(psi), np.sin(psi)
        rel = np.array([c * (q[0] - x_q) + s * (q[1] - y_q), -s * (q[0] - x_q) + c * (q[1] - y_q)])  # leader frame
        if self.curve_parameter is CurveParameter.POLAR:
            return np.mod(np.arctan2(rel[1], rel[0]), 2 * np.pi)
        grid = np.linspace(0.0, 2 * np.pi, samples, endpoint=False)
        curve = self.shape.offsets(grid, 0.0)  # (samples, 2)
        d2 = (curve[:, 0:1] - rel[0]) ** 2 + (curve[:, 1:2] - rel[1]) ** 2  # (samples, m)
        return grid[np.argmin(d2, axis=0)]
