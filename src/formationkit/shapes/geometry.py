"""Plane geometry of sampled closed curves: self-crossings."""

from __future__ import annotations

import numpy as np

__all__ = ["self_intersections"]


def _orient(a, b, c):
    return np.sign((b[..., 0] - a[..., 0]) * (c[..., 1] - a[..., 1]) - (b[..., 1] - a[..., 1]) * (c[..., 0] - a[..., 0]))


def self_intersections(points, block: int = 512) -> list[tuple[int, int]]:
    """Pairs ``(i, j)`` of non-adjacent edges of the closed polygon that cross (proper crossings)."""
    P = np.asarray(points, dtype=float)[:, :2]
    M = P.shape[0]
    a, b = P, np.roll(P, -1, axis=0)
    found: list[tuple[int, int]] = []
    idx = np.arange(M)
    for s in range(0, M, block):
        i = idx[s:s + block]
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
