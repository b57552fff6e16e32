"""Chapter 3's deployment onto a planar curve in space (3.5)-(3.13), batched over robots.

``u_i = u_i^DP + u_i^DN + u_i^C`` (3.5)-(3.6):

* (3.11), parallel: ``u^DP = -lambda_1 (H + dH/dt) grad H / (|grad H|^2 + epsilon)`` on the cylinder
  ``H(p) = H_2(u(p), v(p))`` through the curve (spec 1.2: its zero set is the generalized cylinder, so
  ``grad H`` is orthogonal to the plane's normal ``mu``); ``dH/dt`` only for a moving curve (A8);
* (3.12), normal: ``u^DN = -lambda_2 D mu`` (``- D'`` for a moving plane), ``D = mu . (p - p_0)``;
* (3.13), coordination: springs to the ``k`` nearest neighbours (recomputed every step), gain
  ``K_rr = Krr_near`` where ``|H| < H_0`` else ``Krr_far``, in one of three readings (spec A5):
  ``ONE_SIDED`` ``K (D_s - D)^+ (p_i - p_j)`` (default: repels only closer than ``D_s``), ``PRINTED``
  ``K (D_s - D)(p_i - p_j)``, ``UNIT`` ``K (D_s - D)(p_i - p_j) / D``.

A robot uses its own position, the shape broadcast and its neighbours' positions: it declares its
position as its message (3 floats), so the exchange is counted and locality can be tested.  Who hears
whom is the network's link rule (:class:`~formationkit.network.rules.NearestLinks`), and the positions
reach the law as the channel delivers them (delayed, or held after a loss, under ``[network]``).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np

from ..graphs import nearest_neighbours
from ..shapes.implicit import PlanarImplicit3D
from .base import Message

__all__ = ["Spring", "SpaceDeploymentLaw", "CurveFrame"]


class Spring(str, enum.Enum):
    ONE_SIDED = "one-sided"
    PRINTED = "printed"
    UNIT = "unit"


@dataclass(frozen=True, eq=False)
class CurveFrame:
    """The curve's rigid motion: ``p_0(t)`` and the spin ``alpha(t)`` about the normal (None: fixed).

    ``H(p, t) = H(R_spin(-alpha) (p - p_0(t)) + p_0(0))`` for the spin ``R_spin`` about ``mu``.
    """

    center: object = None  # ExpressionVector of 3 expressions in t, or None
    spin: object = None  # ExpressionVector of 1 expression in t, or None

    @property
    def moving(self) -> bool:
        return self.center is not None or self.spin is not None


def _rotate_about(axis: np.ndarray, angle: float, vectors: np.ndarray) -> np.ndarray:
    """Rodrigues' rotation of ``vectors (3, m)`` by ``angle`` about the unit ``axis``."""
    c, s = np.cos(angle), np.sin(angle)
    k = axis[:, None]
    a0, a1, a2 = axis
    v0, v1, v2 = vectors
    # axis x vectors, written out: numpy.cross's products and differences, without its per-call axis handling
    cross = np.stack((a1 * v2 - a2 * v1, a2 * v0 - a0 * v2, a0 * v1 - a1 * v0))
    return vectors * c + cross * s + k * (k * vectors).sum(axis=0) * (1 - c)


@dataclass(frozen=True, eq=False)
class SpaceDeploymentLaw:
    """Parameters of (3.5)-(3.13); see the module docstring."""

    H: PlanarImplicit3D
    lambda1: float
    lambda2: float
    secure_distance: float
    neighbours: int
    spring: Spring
    Krr_near: float
    Krr_far: float
    H0: float
    epsilon: float
    frame: CurveFrame = CurveFrame()
    feedforward: bool = True

    equation = "(3.5)-(3.13)"
    fields = ()
    edge_fields = ()
    needs_relative = False  # a robot reads its neighbours' positions themselves (heard), not sums
    needs_heard = True
    needs_edges = False
    needs_leader_difference = False

    @property
    def messages(self) -> tuple[Message, ...]:
        return (Message("position", 3, "p_j, to the robots that count j among their nearest neighbours"),)

    # ------------------------------------------------------------------ the curve in force
    def to_body(self, p: np.ndarray, t: float) -> np.ndarray:
        """Points ``(3, m)`` in the curve's frame at ``t = 0`` (identity for a fixed curve)."""
        f = self.frame
        if not f.moving:
            return p
        c0 = self.H.p[:, None]
        c = c0 if f.center is None else np.asarray(f.center(float(t)), dtype=float)[:, None]
        q = p - c
        if f.spin is not None:
            q = _rotate_about(self.H.normal, -float(f.spin(float(t))[0]), q)
        return q + c0

    def to_body_many(self, times: np.ndarray, p: np.ndarray) -> np.ndarray:
        """:meth:`to_body` at every saved time: ``p (T, 3, m)`` at ``times (T,)`` -> ``(T, 3, m)``.

        The curve in force is the fixed curve moved rigidly, so distances to it, ``H`` and the plane
        distance at ``p`` are those of the fixed curve at these points.
        """
        if not self.frame.moving:
            return p
        return np.stack([self.to_body(p[k], float(t)) for k, t in enumerate(times)]) if len(times) else p

    def curve_points(self, t: float, delta: np.ndarray, curve) -> np.ndarray:
        """The curve ``(3, k)`` in force at ``t`` from the fixed curve's points ``curve.points(delta)``."""
        return self.move_curve(t, curve.points(delta).T)

    def move_curve(self, t: float, pts: np.ndarray) -> np.ndarray:
        """Points ``(3, k)`` of the fixed curve carried to where the curve is at ``t`` (the inverse of
        :meth:`to_body`)."""
        f = self.frame
        if not f.moving:
            return pts
        c0 = self.H.p[:, None]
        c = c0 if f.center is None else np.asarray(f.center(float(t)), dtype=float)[:, None]
        q = pts - c0
        if f.spin is not None:
            q = _rotate_about(self.H.normal, float(f.spin(float(t))[0]), q)
        return q + c

    def _H_and_plane(self, p: np.ndarray, t: float):
        """``H (m,)``, world ``grad H (3, m)`` and the plane distance ``D (m,)`` at ``t``."""
        q = self.to_body(p, t)
        Hv, g = self.H.value_and_gradient(q.T)
        D = self.H.plane_distance(q.T)
        g = g.T
        if self.frame.spin is not None:  # the gradient turns with the curve
            g = _rotate_about(self.H.normal, float(self.frame.spin(float(t))[0]), g)
        return np.asarray(Hv, dtype=float), g, np.asarray(D, dtype=float)

    # ------------------------------------------------------------------ the three terms
    def terms(self, t: float, p: np.ndarray, heard: np.ndarray):
        """``(u_parallel, u_normal, u_coordination)``, each ``(3, m)`` [m/s], and ``H (m,)``.

        Parameters
        ----------
        p : (3, m) array
            The robots' positions (or reference particles) [m].
        heard : (3, m, k) array
            The positions each robot holds of its ``k`` nearest neighbours (what they transmitted, as the
            network delivered it), nearest first.
        """
        Hv, g, D = self._H_and_plane(p, t)
        mu = self.H.normal[:, None]  # a spin about the normal keeps the plane
        rate_H = 0.0
        rate_D = 0.0
        if self.frame.moving and self.feedforward:
            h = 1e-6
            H2, _, D2 = self._H_and_plane(p, t + h)
            rate_H = (H2 - Hv) / h  # partial dH/dt at fixed p (spec A8)
            rate_D = (D2 - D) / h
        norm2 = (g * g).sum(axis=0)
        u_par = -(self.lambda1 * Hv + rate_H) / (norm2 + self.epsilon) * g
        u_nor = -(self.lambda2 * D + rate_D) * mu
        u_coo = self.coordination(p, Hv, heard)
        return u_par, u_nor, u_coo, Hv

    def coordination(self, p: np.ndarray, Hv: np.ndarray, heard: np.ndarray) -> np.ndarray:
        """(3.13) with the adaptive gain, summed over each robot's neighbours (their positions ``heard
        (3, m, k)``), ``(3, m)``."""
        K = np.where(np.abs(Hv) < self.H0, self.Krr_near, self.Krr_far)
        out = np.zeros_like(p)
        for k in range(heard.shape[2]):  # a few neighbours; each a vectorized pass over the fleet
            diff = p - heard[:, :, k]
            dist = np.sqrt((diff * diff).sum(axis=0))
            gap = self.secure_distance - dist
            if self.spring is Spring.ONE_SIDED:
                gap = np.maximum(gap, 0.0)
            elif self.spring is Spring.UNIT:
                gap = np.divide(gap, dist, out=np.zeros_like(gap), where=dist > 0)
            out = out + K * gap * diff
        return out

    def nearest(self, positions: np.ndarray) -> np.ndarray:
        """Each robot's ``k`` nearest other robots by current distance, ``(m, k)`` (a KD-tree: O(m log m))."""
        return nearest_neighbours(positions, self.neighbours)

    def plane_distance(self, p: np.ndarray, t: float) -> np.ndarray:
        return self._H_and_plane(p, t)[2]

    def ipf(self, p: np.ndarray, t: float) -> np.ndarray:
        return self._H_and_plane(p, t)[0]
