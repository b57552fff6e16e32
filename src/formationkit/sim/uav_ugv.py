"""The runtime of a chapter-2 mission: the leader on its path, the robots on its curve.

State layout (flat, component-major)::

    X = [ leader (n_l, 1) | robots (n_r, N) | z (4, N) ]
    z = [p_r; p_f]: the deployment reference particle and its filtered copy (2.22)

with ``n_l`` and ``n_r`` the leader's and the robots' plant states (a quadrotor with its cascade, a unicycle
with its inner loop: ``n_r = 6``); the laws read the robots' postures (``plant.posture``).

One evaluation, in causal order: the leader's derivative (its cascade on the
path), its broadcast (pose, velocities, and the accelerations of its model,
Assumption 2), every robot's command from its own posture and the broadcast,
the command's time derivative, and the robots' derivatives through their
torque loops.  The command's derivative ``v_c'`` (needed by (2.45)) is a
one-sided difference along the flow, ``(g(t + h, q + h q', z + h z', b + h b') -
g(t, q, z, b)) / h`` with ``h = 1e-6`` s, never straddling the task switch; the
broadcast's own rate ``b'`` takes the leader's jerk as zero (it is not
broadcast).  Run state: the curve parameters ``delta_j``, fixed at the switch.

The broadcast goes through the run's channel (the scenario's links from node 0, with the effects of
``[network]``): each robot acts on the message it holds, ``(b_j, s_j)``, the leader's state and its time
stamp (:meth:`~formationkit.protocols.uav_ugv.UavUgvLaw.transmit`).  Robots holding messages of the same
stamp hold the same message, so the law runs once per distinct stamp (once on a perfect or a delayed
network; a few times after losses), never per robot.  A message held after a loss does not change along
the flow, so its rate in ``v_c'`` is zero.  The leader's feed-forward (Remark 2.8) reads the robots'
postures over a perfect link.
"""

from __future__ import annotations

import numpy as np

from ..shapes.deployment import deployment_velocity
from ..synthesis.specs import Plan
from .engine import Recording
from .runtime import Evaluation, Runtime

__all__ = ["UavUgvLoop"]

_H = 1e-6
CURVE_POINTS = 96
"""Points of the desired curve recorded at every saved time (figures, animation)."""


class UavUgvLoop:
    """How a chapter-2 plan closes its loop (see the module docstring); one per run.

    Step state: the robots' curve parameters ``delta_j (N,)``, fixed at the first step of task 2 (None
    before).

    Parameters
    ----------
    plan : Plan
    """

    link_rule = None
    stepped = True
    ungrouped = ("none", "none")  # every node is in a group
    discontinuity = "the robots' torque law (2.45) with its sign term"

    def __init__(self, plan: Plan) -> None:
        self.plan = plan
        self.law = plan.law
        self.leader_group, self.robot_group = plan.team
        self.leader = self.leader_group.plant
        self.robots = self.robot_group.plant
        self.n_nodes = plan.topology.n_nodes
        self.N = self.n_nodes - 1
        self.smooth = self.robots.smooth
        self._zero = np.zeros((2, 1))
        self._sent: dict | None = None

    def bind(self, runtime: Runtime) -> None:
        self.runtime = runtime
        self.channel = runtime.channel
        self._leader_block, self._robot_block = runtime.layout.blocks
        self._layout = runtime.layout

    # ------------------------------------------------------------------ layout
    def views(self, X: np.ndarray):
        """``(leader (n_l, 1), robots (n_r, N), z (4, N))`` views (``z``: the robots' columns of the law's fields)."""
        return self._leader_block.view(X), self._robot_block.view(X), self._layout.law_states(X)[:, 1:]

    def initial_fields(self, X: np.ndarray, eta: np.ndarray) -> None:
        """The reference particles and their filtered copies at the robots' positions (spec A3)."""
        _, R, z = self.views(X)
        z[:] = self.law.initial_fields(self.robots.posture(R))

    def outputs(self, t: float, X: np.ndarray) -> np.ndarray:
        """The leader's broadcast in column 0 (what the link rule sees)."""
        return self.law.transmit(t, self.broadcast(t, X, self.runtime.step), self.n_nodes)["leader_state"]

    # ------------------------------------------------------------------ the leader
    def _leader_input(self, t: float, L: np.ndarray, R: np.ndarray, delta: np.ndarray | None) -> np.ndarray:
        """The leader's acceleration feed-forward ``(2, 1)``: Remark 2.8's term from the robots' errors in task 2
        (computed from its pose and velocities), else zero."""
        if not (self.law.cross_coupling and self.law.in_task2(t) and delta is not None):
            return self._zero
        dL = np.empty_like(L)
        self.leader.derivative_into(t, dL, L, self._zero)
        return self.law.leader_feedforward(
            t - self.law.switch_time, self.robots.posture(R), self.leader.broadcast(L, dL), delta
        )

    def _leader(self, t: float, L: np.ndarray, R: np.ndarray, delta: np.ndarray | None):
        """The leader's derivative and its broadcast (the accelerations from its model and inputs)."""
        dL = np.empty_like(L)
        self.leader.derivative_into(t, dL, L, self._leader_input(t, L, R, delta))
        return dL, self.leader.broadcast(L, dL)

    def broadcast(self, t: float, X: np.ndarray, delta: np.ndarray | None) -> np.ndarray:
        """The leader's broadcast ``(9,)`` at ``(t, X)`` (see :data:`~formationkit.protocols.uav_ugv.LEADER_BROADCAST`)."""
        L, R, _ = self.views(X)
        return self._leader(t, L, R, delta)[1]

    # ------------------------------------------------------------------ what the robots hear
    def heard(self, t: float, b: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(b_j (9, N), s_j (N,), fresh (N,))`` at ``t``, the leader broadcasting ``b`` now: the leader's
        message each robot holds, its time stamp, and whether it arrived this step (False: held after a loss)."""
        self._sent = self.law.transmit(t, b, self.n_nodes, self._sent)  # one buffer: the channel copies what it keeps
        received = self.channel.receive(t, self._sent)
        state, fresh = received.from_leader_heard("leader_state")
        stamp, _ = received.from_leader_heard("efd")
        return state, stamp[0], fresh

    def _groups(self, b: np.ndarray, stamps: np.ndarray, fresh: np.ndarray) -> list[tuple]:
        """The robots holding one message, ``[(columns, message (9,), stamp, rate)]`` with ``rate`` 1 where the
        message arrived this step (it moves with the leader along the flow), 0 where it is held: one entry
        (every robot) unless losses left robots with older messages."""
        if np.all(stamps == stamps[0]) and np.all(fresh == fresh[0]):
            return [(slice(None), b[:, 0], float(stamps[0]), float(fresh[0]))]
        groups = []
        for s, f in sorted(set(zip(stamps.tolist(), fresh.tolist()))):
            cols = np.flatnonzero((stamps == s) & (fresh == f))
            groups.append((cols, b[:, cols[0]], float(s), float(f)))
        return groups

    @staticmethod
    def _along_flow(groups: list[tuple], h: float) -> list[tuple]:
        """``groups`` a time ``h`` later along the flow: each delivered message advanced by its rates (the
        leader's jerk taken as zero), each held one unchanged."""
        zero = np.zeros(3)
        return [(cols, m + h * r * np.concatenate([m[3:9], zero]), s + h * r, r) for cols, m, s, r in groups]

    def _task_time(self, stamp: float) -> float:
        """The task-2 time ``tau`` of a message stamped ``stamp`` (0 for one sent before the switch)."""
        return max(stamp, self.law.switch_time) - self.law.switch_time

    # ------------------------------------------------------------------ the robots' law
    def command(self, t: float, q: np.ndarray, z: np.ndarray, groups: list[tuple], delta):
        """``(v_c (2, N), z' (4, N), reference (3, N), e (3, N))`` in the task in force at ``t``, each robot
        acting on the message it holds (``groups``, :meth:`_groups`), with its curve parameter ``delta (N,)``
        in task 2."""
        law = self.law
        if not law.in_task2(t):
            return law.deployment(q, z)
        if len(groups) == 1:
            _, m, s, _ = groups[0]
            vc, ref, e = law.tracking(self._task_time(s), q, m, delta)
        else:
            vc, ref, e = np.empty((2, self.N)), np.empty((3, self.N)), np.empty((3, self.N))
            for cols, m, s, _ in groups:
                vc[:, cols], ref[:, cols], e[:, cols] = law.tracking(self._task_time(s), q[:, cols], m, delta[cols])
        return vc, np.zeros_like(z), ref, e

    def begin_step(self, t: float, X: np.ndarray, delta: np.ndarray | None) -> np.ndarray | None:
        """The curve parameters: fixed at the first step of task 2 from the message each robot holds then
        (spec A6), kept after."""
        if delta is not None or not self.law.in_task2(t):
            return delta
        L, R, _ = self.views(X)
        held, stamps, fresh = self.heard(t, self._leader(t, L, R, None)[1])
        q = self.robots.posture(R)
        delta = np.empty(self.N)
        for cols, m, _, _ in self._groups(held, stamps, fresh):
            delta[cols] = self.law.curve_parameters(q[:, cols], m)
        return delta

    def _delta(self, t: float, X: np.ndarray, delta: np.ndarray | None) -> np.ndarray | None:
        """``delta``, or the parameters an evaluation past ``T_d`` before its step began would fix."""
        return self.begin_step(t, X, None) if delta is None and self.law.in_task2(t) else delta

    def derivative(self, t: float, X: np.ndarray, held: object, delta: np.ndarray | None) -> Evaluation:
        L, R, z = self.views(X)
        delta = self._delta(t, X, delta)
        dL, b = self._leader(t, L, R, delta)
        messages, stamps, fresh = self.heard(t, b)
        groups = self._groups(messages, stamps, fresh)
        q = self.robots.posture(R)
        vc, dz, _, _ = self.command(t, q, z, groups, delta)
        # the command's rate along the flow, on the side of t that stays in the same task; a held message
        # does not change, a delivered one changes as the leader moves
        side = -1.0 if (not self.law.in_task2(t) and self.law.in_task2(t + _H)) else 1.0
        h = side * _H
        qdot = self.robots.posture_rate(R, vc)
        vc_h, _, _, _ = self.command(t + h, q + h * qdot, z + h * dz, self._along_flow(groups, h), delta)
        u = np.vstack([vc, (vc_h - vc) / h])
        if held is None and not self.smooth:
            held = self.robots.hold(R, u)
        dX = np.zeros_like(X)  # the leader's column of the law's fields stays zero
        dLv, dR, dZ = self.views(dX)
        dLv[:] = dL
        self.robots.derivative_into(t, dR, R, u, held)
        dZ[:] = dz
        u_nodes = np.zeros((4, 1))
        return Evaluation(dX, u, u_nodes[:, 0], held, u, (messages, stamps, fresh))

    # ------------------------------------------------------------------ recording
    def snapshot(self, t: float, X: np.ndarray, u: np.ndarray, heard: np.ndarray, delta) -> dict[str, np.ndarray]:
        """What a saved time records: poses, references, errors, H at the robots, the plants' signals; the
        references from the messages the robots held then (``heard``, as the run recorded it: ``b_j (9, N)``,
        the stamps ``(N,)`` and whether each arrived that step, flattened)."""
        L, R, z = self.views(X)
        delta = self._delta(t, X, delta)
        b = self.broadcast(t, X, delta)
        q = self.robots.posture(R)
        N = self.N
        groups = self._groups(heard[: 9 * N].reshape(9, N), heard[9 * N : 10 * N], heard[10 * N :] > 0)
        _vc, _, ref, e = self.command(t, q, z, groups, delta)
        _, regularized = deployment_velocity(self.law.H, z[:2], self.law.lambda1, self.law.epsilon)
        H = self.law.H.value(q[0], q[1])
        grid = np.linspace(0.0, 2 * np.pi, CURVE_POINTS, endpoint=False)
        if self.law.in_task2(t):
            o = self.law.shape.offsets(grid, t - self.law.switch_time).T
            c, s_ = np.cos(b[2]), np.sin(b[2])
            curve = np.vstack([b[0] + c * o[0] - s_ * o[1], b[1] + s_ * o[0] + c * o[1]])
        else:
            curve = self.plan.design.efd.points(grid).T
        out = {
            "pose": np.column_stack([b[:3], q]),
            "reference": np.column_stack([np.full(3, np.nan), ref]),
            "tracking_error": np.column_stack([np.full(3, np.nan), e]),
            "ipf": np.concatenate([[np.nan], H])[None, :],
            "curve": curve,
            "regularized": np.concatenate([[np.nan], regularized & ~self.law.in_task2(t)])[None, :],
        }
        out["tracking_error"][2] = np.remainder(out["tracking_error"][2] + np.pi, 2 * np.pi) - np.pi
        for group, plant, block, inputs in (
            (self.leader_group, self.leader, L, self._leader_input(t, L, R, delta)),
            (self.robot_group, self.robots, R, u),
        ):
            for name, values in plant.records(t, block, inputs).items():
                full = out.setdefault(name, np.full((values.shape[0], self.n_nodes), np.nan))
                full[:, group.nodes] = values
        return out

    def record(self, rec: Recording) -> tuple[dict, dict, list[dict]]:
        """The mission's variables (poses, references, errors, H, the task in force, the curve, the curve
        parameters), their coordinates, and the plants' signals at every saved time."""
        times = np.asarray(rec.times)
        delta = self.runtime.step
        snaps = [
            self.snapshot(float(t), X, u[:, 1:], heard, delta)
            for t, X, u, heard in zip(times, rec.states, rec.applied, rec.heard)
        ]
        coords, data = {}, {}
        for name, (dim, labels, units, text) in _MISSION_VARS.items():
            values = np.stack([s[name] for s in snaps]).transpose(0, 2, 1)
            if dim is None:
                data[name] = (("time", "agent"), values[:, :, 0], {"long_name": text, "units": units})
            else:
                data[name] = (("time", "agent", dim), values, {"long_name": text, "units": units})
                coords[dim] = list(labels)
        u = np.stack(rec.applied).transpose(0, 2, 1) if times.size else np.zeros((0, self.n_nodes, 4))
        u[:, 0, :] = np.nan
        data["u"] = (
            ("time", "agent", "command"),
            u,
            {"long_name": "velocity command [v_c, w_c] and its derivative (2.24)/(2.31)-(2.33)"},
        )
        coords["command"] = ["v_c", "w_c", "vd_c", "wd_c"]
        data["task"] = (
            ("time",),
            np.where(times >= self.law.switch_time, 2, 1),
            {"long_name": "task in force: 1 deployment, 2 TVF tracking"},
        )
        data["curve"] = (
            ("time", "curve_point", "plane"),
            np.stack([s["curve"].T for s in snaps]),
            {"long_name": "the desired curve: task 1 fixed, task 2 carried by the leader (2.25)", "units": "m"},
        )
        coords["plane"] = ["X", "Y"]
        curve_parameter = np.full(self.n_nodes, np.nan)
        if delta is not None:
            curve_parameter[1:] = delta
        data["curve_parameter"] = (
            ("agent",),
            curve_parameter,
            {"long_name": "delta_j held in task 2", "units": "rad"},
        )
        return data, coords, snaps


_MISSION_VARS = {
    "pose": ("posture", ("x", "y", "theta"), "m, m, rad", "posture: leader [X, Y, psi], robots [x, y, theta] (2.11)"),
    "reference": (
        "posture",
        ("x", "y", "theta"),
        "m, m, rad",
        "robot reference q_jr: task 1 (2.17)-(2.18), task 2 (2.25)-(2.27)",
    ),
    "tracking_error": (
        "error",
        ("e_x", "e_y", "e_theta"),
        "m, m, rad",
        "robot-frame tracking error (2.23), e_theta wrapped to (-pi, pi]",
    ),
    "ipf": (None, (), "m", "H at the robot, the deployment error (2.16) (H ~ signed distance near the curve)"),
    "regularized": (
        None,
        (),
        "1",
        "1 while the robot's reference particle is where |grad H|^2 < 10 epsilon: "
        "the force (2.22) is regularized there (near a critical point of H)",
    ),
}
