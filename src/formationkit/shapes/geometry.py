"""Plane geometry of sampled closed curves: self-crossings."""

from __future__ import annotations

import numpy as np

__all__ = ["self_intersections", "distance_to_closed_curve"]


def _orient(a, b, c):
    return np.sign(
        (b[..., 0] - a[..., 0]) * (c[..., 1] - a[..., 1]) - (b[..., 1] - a[..., 1]) * (c[..., 0] - a[..., 0])
    )


def self_intersections(points, block: int = 512) -> list[tuple[int, int]]:
    """Pairs ``(i, j)`` of non-adjacent edges of the closed polygon that cross (proper crossings)."""
    P = np.asarray(points, dtype=float)[:, :2]
    M = P.shape[0]
    a, b = P, np.roll(P, -1, axis=0)
    found: list[tuple[int, int]] = []
    idx = np.arange(M)
    for s in range(0, M, block):
        i = idx[s : s + block]
        A, B = a[i][:, None], b[i][:, None]
        C, D = a[None], b[None]
        o1, o2 = _orient(A, B, C), _orient(A, B, D)
        o3, o4 = _orient(C, D, A), _orient(C, D, B)
        cross = (o1 * o2 < 0) & (o3 * o4 < 0)
        j = idx[None, :]
        gap = np.abs(i[:, None] - j)
        cross &= (gap > 1) & (gap < M - 1) & (j > i[:, None])
        ii, jj = np.nonzero(cross)
        found.extend((int(i[p]), int(q)) for p, q in zip(ii, jj))
        if len(found) > 10:
            break
    return found


def distance_to_closed_curve(points: np.ndarray, curve: np.ndarray) -> np.ndarray:
    """Euclidean distance of ``points (m, d)`` to the closed polyline through ``curve (k, d)`` [m].

    The nearest vertex is found with a KD-tree, then the two segments at it are measured exactly, so
    the error is the polyline's sagitta (about ``L^2 / (8 R)`` for segments of length ``L`` on a radius
    ``R``), not half the vertex spacing.
    """
    from scipy.spatial import cKDTree

    curve = np.asarray(curve, dtype=float)
    points = np.asarray(points, dtype=float)
    k = curve.shape[0]
    _, idx = cKDTree(curve).query(points)
    best = np.full(points.shape[0], np.inf)
    for a, b in ((idx - 1) % k, idx), (idx, (idx + 1) % k):
        A, B = curve[a], curve[b]
        AB = B - A
        s = np.clip(((points - A) * AB).sum(axis=1) / np.maximum((AB * AB).sum(axis=1), 1e-300), 0.0, 1.0)
        best = np.minimum(best, np.linalg.norm(points - (A + s[:, None] * AB), axis=1))
    return best
