"""The runtime of a chapter-3 deployment: robots flowing onto a planar curve in space.

State (flat, component-major): the robots' plant states ``X = [V (n_states, N)]``.  The law of
(3.5)-(3.13) is evaluated at each robot's point (``plant.point(V)``: a holonomic robot's position; a
quadrotor's reference particle ``chi^r``, spec A7, a state of its plant) and commands that point's
velocity, which is the plant's input.  Run state: each robot's nearest neighbours, recomputed at the
start of every step (their points are what they transmit).
"""

from __future__ import annotations

import numpy as np
import xarray as xr

from ..graphs import Topology
from ..network.links import link_states
from ..shapes.geometry import distance_to_closed_curve
from ..synthesis.space import SpacePlan
from .engine import Recording
from .runtime import Evaluation
from .trajectory import add_signals, assemble_dataset

__all__ = ["SpaceRuntime", "build_space_dataset"]

CURVE_POINTS = 96
"""Points of the curve in force recorded at every saved time (figures, animation)."""
_DENSE = np.linspace(0, 2 * np.pi, 4096, endpoint=False)  # polyline for distances to the curve (sagitta ~1e-5 m)


class SpaceRuntime:
    """A chapter-3 plan ready to integrate, with fresh run state."""

    def __init__(self, plan: SpacePlan) -> None:
        self.plan = plan
        self.law = plan.law
        (self.group,) = plan.team
        self.plant = self.group.plant
        self.N = N = plan.topology.n_followers
        self.n_nodes = N + 1
        self.size = self.plant.n_states * N
        self.neighbours: np.ndarray | None = None
        self.stepped = True
        self.smooth = True
        self.discontinuity = ""

    def views(self, X: np.ndarray):
        """``(plant states (n_states, N), the points the law steers (3, N))``, views of ``X``."""
        V = X.reshape(self.plant.n_states, self.N)
        return V, self.plant.point(V)

    def initial_state(self, rng: np.random.Generator) -> np.ndarray:
        eta = rng.random(self.N)
        X = np.zeros(self.size)
        V, _ = self.views(X)
        vehicles = self.plan.initial.followers[0].stacked(np.arange(1, self.N + 1, dtype=float), eta)
        V[:] = self.plant.initial_state(vehicles, eta)
        return X

    def begin_step(self, t: float, X: np.ndarray) -> None:
        """The nearest neighbours of every robot's point, for this step."""
        self.neighbours = self.law.nearest(self.views(X)[1])

    def _neighbours(self, X: np.ndarray) -> np.ndarray:
        if self.neighbours is None:
            self.begin_step(0.0, X)
        return self.neighbours

    def rates(self, t: float, X: np.ndarray, neighbours: np.ndarray | None = None):
        """``(u (3, N), (u_parallel, u_normal, u_coordination), H)`` at the robots' points, with the step's
        neighbour sets (or the given ``neighbours (N, k)``)."""
        P = self.views(X)[1]
        nb = self._neighbours(X) if neighbours is None else neighbours
        u_par, u_nor, u_coo, H = self.law.terms(t, P, nb, P)
        return u_par + u_nor + u_coo, (u_par, u_nor, u_coo), H

    def derivative(self, t: float, X: np.ndarray, held: object = None) -> Evaluation:
        V, _ = self.views(X)
        u, _, _ = self.rates(t, X)
        dX = np.empty_like(X)
        self.plant.derivative_into(t, self.views(dX)[0], V, u)
        return Evaluation(dX, u, np.zeros(3), None, u)

    def first_bad_node(self, X: np.ndarray, limit: float) -> int:
        V, _ = self.views(X)
        bad = (~np.isfinite(V) | (np.abs(np.nan_to_num(V, nan=np.inf)) > limit)).any(axis=0)
        return int(np.flatnonzero(bad)[0]) + 1

    # ------------------------------------------------------------------ recording
    def centre(self, t: float) -> np.ndarray:
        f = self.law.frame
        return self.law.H.p.copy() if f.center is None else np.asarray(f.center(float(t)), dtype=float)

    def snapshot(self, t: float, X: np.ndarray, applied: np.ndarray) -> dict[str, np.ndarray]:
        """What a saved time records; the neighbour sets are those of the step that starts at it (a saved time
        is a step's start), found again from the saved state, not the runtime's last ones."""
        V, P = self.views(X)
        neighbours = self.law.nearest(P)
        _, (u_par, u_nor, u_coo), _ = self.rates(t, X, neighbours)
        pos = V[:3]

        def nodes(values: np.ndarray, leader=np.nan) -> np.ndarray:
            out = np.full((values.shape[0], self.n_nodes), np.nan)
            out[:, 0] = leader
            out[:, 1:] = values
            return out

        out = {
            "ipf": nodes(self.law.ipf(pos, t)[None, :]),
            "plane_distance": nodes(self.law.plane_distance(pos, t)[None, :]),
            "u_parallel": nodes(u_par),
            "u_normal": nodes(u_nor),
            "u_coordination": nodes(u_coo),
            "reference": nodes(P),
            "distance_to_curve": nodes(
                distance_to_closed_curve(pos.T, self.law.curve_points(t, _DENSE, self.plan.curve).T)[None, :]
            ),
            "curve": self.law.curve_points(t, np.linspace(0, 2 * np.pi, CURVE_POINTS, endpoint=False), self.plan.curve),
        }
        records = self.plant.records(t, V, applied)
        for name, values in records.items():
            out[name] = nodes(values)
        out["position"][:, 0] = self.centre(t)
        out["neighbours"] = neighbours
        return out

    def signals(self):
        return list(self.plant.signals)


_VARS = {
    "ipf": (None, "m", "H at the robot (3.3): the in-plane implicit polynomial, ~ distance to the cylinder"),
    "plane_distance": (None, "m", "signed distance D^RP to the curve's plane (3.12)"),
    "u_parallel": ("axis", "m/s", "parallel term u^DP (3.11)"),
    "u_normal": ("axis", "m/s", "normal term u^DN (3.12)"),
    "u_coordination": ("axis", "m/s", "coordination term u^C (3.13)"),
    "reference": ("axis", "m", "reference particle chi^r (3.15) (holonomic robots: the position)"),
    "distance_to_curve": (None, "m", "Euclidean distance to the curve in force (not |H|: H also vanishes at acnodes)"),
}


def build_space_dataset(loop: SpaceRuntime, rec: Recording, attrs: dict) -> xr.Dataset:
    """The Dataset of a chapter-3 run: H, plane distances, the three terms, the curve in force, the signals."""
    times = np.asarray(rec.times)
    snaps = [loop.snapshot(float(t), X, u[:, 1:]) for t, X, u in zip(times, rec.states, rec.applied)]
    coords = {
        "time": times,
        "agent": np.arange(loop.n_nodes),
        "kind": ("agent", np.array(["virtual"] + [loop.group.kind] * loop.N)),
        "group": ("agent", np.array(["centre"] + [loop.group.name] * loop.N)),
        "axis": ["x", "y", "z"],
        "xyz": ["X", "Y", "Z"],
    }
    data = {}
    for name, (dim, units, text) in _VARS.items():
        values = np.stack([s[name] for s in snaps]).transpose(0, 2, 1)
        data[name] = (
            ("time", "agent") if dim is None else ("time", "agent", dim),
            values[:, :, 0] if dim is None else values,
            {"long_name": text, "units": units},
        )
    data["curve"] = (
        ("time", "curve_point", "xyz"),
        np.stack([s["curve"].T for s in snaps]),
        {"long_name": "the desired curve in force (3.1)", "units": "m"},
    )
    links, link_coords = _neighbour_links(loop, times, [s["neighbours"] for s in snaps]).to_variables()
    data.update(links)
    coords.update(link_coords)
    add_signals(data, coords, loop.signals(), snaps)
    return assemble_dataset(data, coords, attrs, rec.status)


def _neighbour_links(loop: SpaceRuntime, times: np.ndarray, neighbours: list[np.ndarray]):
    """The links of every saved time: the shape's broadcast ``0 -> i`` (always up) and ``j -> i`` for each of robot
    i's nearest neighbours j then (up while j is one of them, out of range otherwise), as the viewer draws them."""
    N = loop.N
    broadcast = [(0, i) for i in range(1, N + 1)]
    pieces = []
    for t, nb in zip(times, neighbours):
        edges = broadcast + [(int(j) + 1, i + 1) for i, row in enumerate(nb) for j in row]
        pieces.append((float(t), np.inf, Topology.from_edges(N, edges)))
    return link_states(times, pieces or [(0.0, np.inf, loop.plan.topology)], loop.plan.topology, ranged=True)
