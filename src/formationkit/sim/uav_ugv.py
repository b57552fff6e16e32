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
"""

from __future__ import annotations

import numpy as np
import xarray as xr

from ..network.links import link_states
from ..shapes.deployment import deployment_velocity
from ..synthesis.uav_ugv import UavUgvPlan
from .engine import Recording
from .runtime import Evaluation
from .trajectory import add_signals, assemble_dataset

__all__ = ["UavUgvRuntime", "build_uav_ugv_dataset"]

_H = 1e-6
CURVE_POINTS = 96
"""Points of the desired curve recorded at every saved time (figures, animation)."""


class UavUgvRuntime:
    """A chapter-2 plan ready to integrate, with fresh run state."""

    def __init__(self, plan: UavUgvPlan) -> None:
        self.plan = plan
        self.law = plan.law
        self.leader_group, self.robot_group = plan.team
        self.leader = self.leader_group.plant
        self.robots = self.robot_group.plant
        self.n_nodes = plan.topology.n_nodes
        self.N = N = self.n_nodes - 1
        self._nl = nl = self.leader.n_states
        self._nr = nr = self.robots.n_states
        self._robot_slice = slice(nl, nl + nr * N)
        self._z_slice = slice(nl + nr * N, nl + (nr + 4) * N)
        self.size = nl + (nr + 4) * N
        self.delta: np.ndarray | None = None
        self.stepped = True
        self.smooth = self.robots.smooth
        self.discontinuity = "the robots' torque law (2.45) with its sign term"
        self._zero = np.zeros((2, 1))

    # ------------------------------------------------------------------ layout
    def views(self, X: np.ndarray):
        """``(leader (n_l, 1), robots (n_r, N), z (4, N))`` views."""
        return (
            X[: self._nl].reshape(self._nl, 1),
            X[self._robot_slice].reshape(self._nr, self.N),
            X[self._z_slice].reshape(4, self.N),
        )

    def initial_state(self, rng: np.random.Generator) -> np.ndarray:
        init = self.plan.initial
        eta = rng.random(self.N)
        X = np.zeros(self.size)
        L, R, z = self.views(X)
        L[:] = self.leader.initial_state(init.leader[:, None], np.full(1, np.nan))
        ids = np.arange(1, self.N + 1, dtype=float)
        R[:] = self.robots.initial_state(init.followers[1].stacked(ids, eta), eta)
        z[:] = self.law.initial_fields(self.robots.posture(R))
        return X

    # ------------------------------------------------------------------ the leader
    def _leader_input(self, t: float, L: np.ndarray, R: np.ndarray) -> np.ndarray:
        """The leader's acceleration feed-forward ``(2, 1)``: Remark 2.8's term from the robots' errors in task 2
        (computed from its pose and velocities), else zero."""
        if not (self.law.cross_coupling and self.law.in_task2(t) and self.delta is not None):
            return self._zero
        dL = np.empty_like(L)
        self.leader.derivative_into(t, dL, L, self._zero)
        return self.law.leader_feedforward(
            t - self.law.switch_time, self.robots.posture(R), self.leader.broadcast(L, dL), self.delta
        )

    def _leader(self, t: float, L: np.ndarray, R: np.ndarray):
        """The leader's derivative and its broadcast (the accelerations from its model and inputs)."""
        dL = np.empty_like(L)
        self.leader.derivative_into(t, dL, L, self._leader_input(t, L, R))
        return dL, self.leader.broadcast(L, dL)

    def broadcast(self, t: float, X: np.ndarray) -> np.ndarray:
        """The leader's broadcast ``(9,)`` at ``(t, X)`` (see :data:`~formationkit.protocols.uav_ugv.LEADER_BROADCAST`)."""
        L, R, _ = self.views(X)
        return self._leader(t, L, R)[1]

    # ------------------------------------------------------------------ the robots' law
    def command(self, t: float, q: np.ndarray, z: np.ndarray, b: np.ndarray):
        """``(v_c (2, N), z' (4, N), reference (3, N), e (3, N))`` in the task in force at ``t``."""
        law = self.law
        if law.in_task2(t):
            vc, ref, e = law.tracking(t - law.switch_time, q, b, self.delta)
            return vc, np.zeros_like(z), ref, e
        return law.deployment(q, z)

    def begin_step(self, t: float, X: np.ndarray) -> None:
        """Fix every robot's curve parameter at the first step of task 2 (spec A6)."""
        if self.delta is None and self.law.in_task2(t):
            _, R, _ = self.views(X)
            self.delta = self.law.curve_parameters(self.robots.posture(R), self.broadcast(t, X))

    def _delta_at(self, t: float, X: np.ndarray) -> None:
        if self.delta is None and self.law.in_task2(t):  # an evaluation past T_d before its step began (adaptive)
            self.begin_step(t, X)

    def derivative(self, t: float, X: np.ndarray, held: object = None) -> Evaluation:
        L, R, z = self.views(X)
        self._delta_at(t, X)
        dL, b = self._leader(t, L, R)
        q = self.robots.posture(R)
        vc, dz, _, _ = self.command(t, q, z, b)
        # the command's rate along the flow, on the side of t that stays in the same task
        side = -1.0 if (not self.law.in_task2(t) and self.law.in_task2(t + _H)) else 1.0
        h = side * _H
        qdot = self.robots.posture_rate(R, vc)
        b_rate = np.concatenate([b[3:9], np.zeros(3)])
        vc_h, _, _, _ = self.command(t + h, q + h * qdot, z + h * dz, b + h * b_rate)
        u = np.vstack([vc, (vc_h - vc) / h])
        if held is None and not self.smooth:
            held = self.robots.hold(R, u)
        dX = np.empty_like(X)
        dLv, dR, dZ = self.views(dX)
        dLv[:] = dL
        self.robots.derivative_into(t, dR, R, u, held)
        dZ[:] = dz
        u_nodes = np.zeros((4, 1))
        return Evaluation(dX, u, u_nodes[:, 0], held, u)

    def first_bad_node(self, X: np.ndarray, limit: float) -> int:
        L, R, z = self.views(X)
        if not (np.all(np.isfinite(L)) and np.abs(L).max() <= limit):
            return 0
        bad = (~np.isfinite(R) | (np.abs(np.nan_to_num(R, nan=np.inf)) > limit)).any(axis=0) | (
            ~np.isfinite(z) | (np.abs(np.nan_to_num(z, nan=np.inf)) > limit)
        ).any(axis=0)
        return int(np.flatnonzero(bad)[0]) + 1

    # ------------------------------------------------------------------ recording
    def snapshot(self, t: float, X: np.ndarray, u: np.ndarray) -> dict[str, np.ndarray]:
        """What a saved time records: poses, references, errors, H at the robots, the plants' signals."""
        L, R, z = self.views(X)
        self._delta_at(t, X)
        b = self.broadcast(t, X)
        q = self.robots.posture(R)
        _vc, _, ref, e = self.command(t, q, z, b)
        _, regularized = deployment_velocity(self.law.H, z[:2], self.law.lambda1, self.law.epsilon)
        H = self.law.H.value(q[0], q[1])
        grid = np.linspace(0.0, 2 * np.pi, CURVE_POINTS, endpoint=False)
        if self.law.in_task2(t):
            o = self.law.shape.offsets(grid, t - self.law.switch_time).T
            c, s_ = np.cos(b[2]), np.sin(b[2])
            curve = np.vstack([b[0] + c * o[0] - s_ * o[1], b[1] + s_ * o[0] + c * o[1]])
        else:
            curve = self.plan.efd.points(grid).T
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
            (self.leader_group, self.leader, L, self._leader_input(t, L, R)),
            (self.robot_group, self.robots, R, u),
        ):
            for name, values in plant.records(t, block, inputs).items():
                full = out.setdefault(name, np.full((values.shape[0], self.n_nodes), np.nan))
                full[:, group.nodes] = values
        return out

    def signals(self):
        seen = {}
        for plant in (self.leader, self.robots):
            for s in plant.signals:
                seen.setdefault(s.name, s)
        return list(seen.values())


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


def build_uav_ugv_dataset(loop: UavUgvRuntime, rec: Recording, attrs: dict) -> xr.Dataset:
    """The mission's Dataset: poses, references, errors, H, the task in force and the plants' signals."""
    times = np.asarray(rec.times)
    snaps = [loop.snapshot(float(t), X, u[:, 1:]) for t, X, u in zip(times, rec.states, rec.applied)]
    coords = {
        "time": times,
        "agent": np.arange(loop.n_nodes),
        "kind": ("agent", np.array([loop.leader_group.kind] + [loop.robot_group.kind] * loop.N)),
        "group": ("agent", np.array([loop.leader_group.name] + [loop.robot_group.name] * loop.N)),
    }
    data = {}
    for name, (dim, labels, units, text) in _MISSION_VARS.items():
        values = np.stack([s[name] for s in snaps]).transpose(0, 2, 1)
        if dim is None:
            data[name] = (("time", "agent"), values[:, :, 0], {"long_name": text, "units": units})
        else:
            data[name] = (("time", "agent", dim), values, {"long_name": text, "units": units})
            coords[dim] = list(labels)
    u = np.stack(rec.applied).transpose(0, 2, 1) if times.size else np.zeros((0, loop.n_nodes, 4))
    u[:, 0, :] = np.nan
    data["u"] = (
        ("time", "agent", "command"),
        u,
        {"long_name": "velocity command [v_c, w_c] and its derivative (2.24)/(2.31)-(2.33)"},
    )
    coords["command"] = ["v_c", "w_c", "vd_c", "wd_c"]
    data["task"] = (
        ("time",),
        np.where(times >= loop.law.switch_time, 2, 1),
        {"long_name": "task in force: 1 deployment, 2 TVF tracking"},
    )
    data["curve"] = (
        ("time", "curve_point", "plane"),
        np.stack([s["curve"].T for s in snaps]),
        {"long_name": "the desired curve: task 1 fixed, task 2 carried by the leader (2.25)", "units": "m"},
    )
    coords["plane"] = ["X", "Y"]
    delta = np.full(loop.n_nodes, np.nan)
    if loop.delta is not None:
        delta[1:] = loop.delta
    data["curve_parameter"] = (("agent",), delta, {"long_name": "delta_j held in task 2", "units": "rad"})
    # every robot hears the leader's broadcast (Assumption 1), on a perfect channel for now
    links, link_coords = link_states(times, [(0.0, np.inf, loop.plan.topology)], loop.plan.topology).to_variables()
    data.update(links)
    coords.update(link_coords)
    add_signals(data, coords, loop.signals(), snaps)
    return assemble_dataset(data, coords, attrs, rec.status)
