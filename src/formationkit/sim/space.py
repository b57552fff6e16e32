"""The runtime of a chapter-3 deployment: robots flowing onto a planar curve in space.

State (flat, component-major): the robots' plant states ``X = [V (n_states, N)]``.  The law of
(3.5)-(3.13) is evaluated at each robot's point (``plant.point(V)``: a holonomic robot's position; a
quadrotor's reference particle ``chi^r``, spec A7, a state of its plant) and commands that point's
velocity, which is the plant's input.  The robots transmit their points over the run's channel, whose
link rule is the law's (:class:`~formationkit.network.rules.NearestLinks`: each robot hears its ``k``
nearest others, found again at the start of every step, and the shape broadcast ``0 -> i``); the law
reads its neighbours' points as the channel delivers them (delayed, or held after a loss, under
``[network]``).
"""

from __future__ import annotations

import numpy as np

from ..network.rules import NearestLinks
from ..plants.base import records_over_time
from ..plants.kinds import VIRTUAL
from ..shapes.geometry import distance_to_closed_curve
from ..synthesis.specs import Plan
from .engine import Recording
from .runtime import Evaluation, Runtime

__all__ = ["SpaceLoop"]

CURVE_POINTS = 96
"""Points of the curve in force recorded at every saved time (figures, animation)."""
_DENSE = np.linspace(0, 2 * np.pi, 4096, endpoint=False)  # polyline for distances to the curve (sagitta ~1e-5 m)


class SpaceLoop:
    """How a chapter-3 plan closes its loop (see the module docstring); one per run.

    Its link rule (each robot's ``k`` nearest neighbours, found again at every step) is the step's state,
    held by the rule the channel applies.

    Parameters
    ----------
    plan : Plan
    """

    stepped = True
    smooth = True
    discontinuity = ""
    ungrouped = (VIRTUAL, "centre")
    command_size = 3  # a robot's command, its point's velocity (3.5) (which a Simulator may set)

    def __init__(self, plan: Plan) -> None:
        self.plan = plan
        self.law = plan.law
        (self.group,) = plan.team
        self.plant = self.group.plant
        self.N = N = plan.topology.n_followers
        self.n_nodes = N + 1
        self.rule = self.link_rule = NearestLinks(N, self.law.neighbours)

    def bind(self, runtime: Runtime) -> None:
        self.runtime = runtime
        self.channel = runtime.channel
        (self._block,) = runtime.layout.blocks

    def views(self, X: np.ndarray):
        """``(plant states (n_states, N), the points the law steers (3, N))``, views of ``X``."""
        V = self._block.view(X)
        return V, self.plant.point(V)

    def initial_fields(self, X: np.ndarray, eta: np.ndarray) -> None:
        """The law has no fields of its own."""

    def transmitted(self, t: float, X: np.ndarray) -> np.ndarray:
        """What the nodes transmit, ``(3, N+1)``: the curve's centre, then every robot's point (as it
        measures it, under ``network.noise``)."""
        out = np.empty((3, self.n_nodes))
        out[:, 0] = self.centre(t)
        out[:, 1:] = self.views(X)[1]
        return out

    def outputs(self, t: float, X: np.ndarray) -> np.ndarray:
        """The true points, from which the link rule finds every robot's nearest neighbours for the step."""
        return self.transmitted(t, X)

    def begin_step(self, t: float, X: np.ndarray, step: object) -> None:
        """Nothing beyond the channel's links (the rule's neighbour sets)."""

    def rates(self, t: float, X: np.ndarray):
        """``(u (3, N), (u_parallel, u_normal, u_coordination), H, heard (3, N, k), points (3, N))`` at the
        robots' points as they measure them, with the neighbours' points as the channel delivers them."""
        sent = self.transmitted(t, X)
        noise = self.channel.noise
        if noise is not None:
            sent = sent + noise
        P = sent[:, 1:]
        heard = self.channel.receive(t, {"position": sent}).heard_at("position", self.rule.slots)
        u_par, u_nor, u_coo, H = self.law.terms(t, P, heard)
        return self.runtime.commanded(u_par + u_nor + u_coo), (u_par, u_nor, u_coo), H, heard, P

    def derivative(self, t: float, X: np.ndarray, held: object, step: object) -> Evaluation:
        V, _ = self.views(X)
        u, terms, _, heard, P = self.rates(t, X)
        dX = np.empty_like(X)
        self.plant.derivative_into(t, self.views(dX)[0], V, u)
        return Evaluation(dX, u, np.zeros(3), None, u, (P, heard), terms)

    # ------------------------------------------------------------------ recording
    def centre(self, t: float) -> np.ndarray:
        f = self.law.frame
        return self.law.H.p.copy() if f.center is None else np.asarray(f.center(float(t)), dtype=float)

    def record(self, rec: Recording) -> tuple[dict, dict, list[dict]]:
        """The mission's variables (H, plane distances, the three terms, the curve in force), their
        coordinates, and the plants' signals at every saved time.

        Computed for all saved times at once: the curve in force is the fixed curve moved rigidly
        (:meth:`~formationkit.protocols.space_deployment.SpaceDeploymentLaw.to_body_many`), so ``H``, the
        plane distance and the distance to the curve are evaluated once, at every robot's position at
        every time carried into the fixed curve's frame.  The three terms of (3.10) are those the robots
        computed (``rec.signals``: from the points they measured and heard, delays, losses and noise
        included).
        """
        times = np.asarray(rec.times)
        T, N = times.size, self.N
        b = self._block
        V = np.asarray(rec.states).reshape(T, -1)[:, b.start : b.stop].reshape(T, self.plant.n_states, N)
        pos = V[:, :3]
        body = self.law.to_body_many(times, pos)
        flat = body.transpose(0, 2, 1).reshape(-1, 3)
        design_curve = self.plan.design.curve
        H = self.law.H

        def nodes(values: np.ndarray, leader=np.nan) -> np.ndarray:
            """``(T, k, N)`` -> ``(T, N+1, k)``, the leader's column first."""
            out = np.full((T, self.n_nodes, values.shape[1]), np.nan)
            out[:, 0] = leader
            out[:, 1:] = values.transpose(0, 2, 1)
            return out

        def scalar(values: np.ndarray) -> np.ndarray:
            return nodes(values.reshape(T, 1, N))[:, :, 0]

        terms = np.asarray(rec.signals).reshape(T, 3, 3, N)
        centres = np.stack([self.centre(float(t)) for t in times]) if T else np.zeros((0, 3))
        values = {
            "ipf": scalar(H.value(flat)),
            "plane_distance": scalar(H.plane_distance(flat)),
            "u_parallel": nodes(terms[:, 0]),
            "u_normal": nodes(terms[:, 1]),
            "u_coordination": nodes(terms[:, 2]),
            "reference": nodes(self.plant.point(V.transpose(1, 0, 2)).transpose(1, 0, 2)),
            "distance_to_curve": scalar(distance_to_closed_curve(flat, design_curve.points(_DENSE))),
        }
        coords = {"axis": ["x", "y", "z"], "xyz": ["X", "Y", "Z"]}
        data = {}
        for name, (dim, units, text) in _VARS.items():
            v = values[name]
            dims = ("time", "agent") if dim is None else ("time", "agent", dim)
            data[name] = (dims, v, {"long_name": text, "units": units})
        along = np.linspace(0, 2 * np.pi, CURVE_POINTS, endpoint=False)
        if self.law.frame.moving:
            fixed = design_curve.points(along).T
            curve = np.stack([self.law.move_curve(float(t), fixed) for t in times]) if T else np.zeros((0, 3, 0))
        else:
            curve = np.broadcast_to(design_curve.points(along).T, (T, 3, CURVE_POINTS))
        data["curve"] = (
            ("time", "curve_point", "xyz"),
            np.ascontiguousarray(curve.transpose(0, 2, 1)),
            {"long_name": "the desired curve in force (3.1)", "units": "m"},
        )
        applied = np.asarray(rec.applied)[:, :, 1:] if T else np.zeros((0, 3, N))
        signals = {}
        for name, v in records_over_time(self.plant, times, V, applied).items():
            full = np.full((T, v.shape[1], self.n_nodes), np.nan)
            full[:, :, 1:] = v
            signals[name] = full
        if "position" in signals:
            signals["position"][:, :, 0] = centres
        return data, coords, [{name: v[k] for name, v in signals.items()} for k in range(T)]


_VARS = {
    "ipf": (None, "m", "H at the robot (3.3): the in-plane implicit polynomial, ~ distance to the cylinder"),
    "plane_distance": (None, "m", "signed distance D^RP to the curve's plane (3.12)"),
    "u_parallel": ("axis", "m/s", "parallel term u^DP (3.11)"),
    "u_normal": ("axis", "m/s", "normal term u^DN (3.12)"),
    "u_coordination": ("axis", "m/s", "coordination term u^C (3.13)"),
    "reference": ("axis", "m", "reference particle chi^r (3.15) (holonomic robots: the position)"),
    "distance_to_curve": (None, "m", "Euclidean distance to the curve in force (not |H|: H also vanishes at acnodes)"),
}
