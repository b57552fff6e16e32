"""Separation of the vehicles at every saved time: nearest distances and collisions, in every chapter (issue 25).

Every vehicle kind declares a collision radius (``plant.collision_radius`` [m]: the sphere about its
recorded position that encloses it); two vehicles ``i, j`` collide at a saved time when
``|p_i - p_j| < r_i + r_j``.  Nodes that are not vehicles (a virtual leader, chapter 3's curve centre)
and linear agents whose outputs are not known to be positions (no ``[safety]`` table) have no radius
and take no part.

The nearest other vehicle of every vehicle at every saved time is found with one k-d tree
(:class:`scipy.spatial.cKDTree`) over all saved times at once: each time's points are lifted into a
fourth coordinate ``k * gap`` with ``gap`` larger than any distance within a time, so a point's nearest
neighbours are those of its own time (their fourth coordinates are the same double, the difference
exactly 0: the distances are those of the positions alone).  Collisions are the pairs the same tree
finds within ``2 max r`` and that are closer than their radii's sum.  The cost is ``O(T N log N)``,
not ``O(T N^2)``; the times are taken in blocks of at most :data:`BLOCK_POINTS` points, and from
:data:`OWN_TREE_FROM` vehicles on one time per tree (faster there: measured below).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Separation", "nearest_vehicles", "collisions", "separation", "BLOCK_POINTS"]

#: Points (times x vehicles) per k-d tree: the times are split into blocks of at most this many.
BLOCK_POINTS = 2_000_000
#: From this many vehicles on, each saved time gets its own tree (measured at N = 1e4: 2-3 times faster
#: than one lifted tree over many times, whose gain is the fewer calls at small N).
OWN_TREE_FROM = 512


def _times_per_tree(M: int) -> int:
    return 1 if M >= OWN_TREE_FROM else max(1, BLOCK_POINTS // max(M, 1))


@dataclass(frozen=True)
class Separation:
    """The separation of a run's vehicles at its saved times.

    Attributes
    ----------
    distance : numpy.ndarray
        ``(T, M)``: the distance [m] from each vehicle's position to its nearest other vehicle's (inf: none).
    nearest : numpy.ndarray
        ``(T, M)`` int: that vehicle's column (-1: none).
    pairs : numpy.ndarray
        ``(K, 3)`` int: ``(time index, i, j)`` with ``i < j`` of every colliding pair, sorted by time then pair.
    pair_distance : numpy.ndarray
        ``(K,)``: their distances [m].
    """

    distance: np.ndarray
    nearest: np.ndarray
    pairs: np.ndarray
    pair_distance: np.ndarray


def _lifted(points: np.ndarray, valid: np.ndarray, gap: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The valid points of ``points (T, M, d)`` with their time as a 4th coordinate ``k gap``; their (time, column)."""
    k, col = np.nonzero(valid)
    lifted = np.empty((k.size, points.shape[2] + 1))
    lifted[:, :-1] = points[k, col]
    lifted[:, -1] = k * gap
    return lifted, k, col


def _gap(points: np.ndarray, valid: np.ndarray, reach: float) -> float:
    """A time separation larger than every distance within a time and than ``reach``."""
    if not valid.any():
        return 1.0
    p = points[valid]
    span = float(np.linalg.norm(p.max(axis=0) - p.min(axis=0)))
    return 2.0 * (span + reach) + 1.0


def nearest_vehicles(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The distance to, and column of, every vehicle's nearest other vehicle at every time.

    Parameters
    ----------
    points : numpy.ndarray
        ``(T, M, d)`` positions [m]; rows with a non-finite entry are absent at that time.

    Returns
    -------
    (numpy.ndarray, numpy.ndarray)
        ``distance (T, M)`` [m] (inf where there is no other vehicle or the vehicle is absent) and
        ``nearest (T, M)`` int (-1 there).
    """
    from scipy.spatial import cKDTree

    points = np.asarray(points, dtype=float)
    T, M, _ = points.shape
    distance = np.full((T, M), np.inf)
    nearest = np.full((T, M), -1, dtype=np.int64)
    valid = np.isfinite(points).all(axis=2)
    per_block = _times_per_tree(M)
    for start in range(0, T, per_block):
        stop = min(T, start + per_block)
        v = valid[start:stop]
        if v.sum() < 2:
            continue
        gap = _gap(points[start:stop], v, 0.0)
        lifted, k, col = _lifted(points[start:stop], v, gap)
        d, idx = cKDTree(lifted).query(lifted, k=2)
        other = idx[:, 1]
        same = (other < lifted.shape[0]) & (d[:, 1] < gap)  # a neighbour of the same time
        other = np.where(same, other, 0)
        distance[start + k[same], col[same]] = d[same, 1]
        nearest[start + k[same], col[same]] = col[other[same]]
    return distance, nearest


def collisions(points: np.ndarray, radii: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Every pair of vehicles closer than the sum of their radii, at every time.

    Parameters
    ----------
    points : numpy.ndarray
        ``(T, M, d)`` positions [m] (rows with a non-finite entry absent at that time).
    radii : numpy.ndarray
        ``(M,)`` collision radii [m], finite and >= 0.

    Returns
    -------
    (numpy.ndarray, numpy.ndarray)
        ``pairs (K, 3)`` int ``(time index, i, j)``, ``i < j``, sorted; ``distance (K,)`` [m].
    """
    from scipy.spatial import cKDTree

    points = np.asarray(points, dtype=float)
    radii = np.asarray(radii, dtype=float)
    T, M, _ = points.shape
    reach = 2.0 * float(radii.max()) if M else 0.0
    found, dist = [np.zeros((0, 3), dtype=np.int64)], [np.zeros(0)]
    valid = np.isfinite(points).all(axis=2)
    per_block = _times_per_tree(M)
    for start in range(0, T, per_block):
        stop = min(T, start + per_block)
        v = valid[start:stop]
        if v.sum() < 2 or reach <= 0:
            continue
        gap = _gap(points[start:stop], v, reach)
        lifted, k, col = _lifted(points[start:stop], v, gap)
        ab = cKDTree(lifted).query_pairs(reach, output_type="ndarray")
        if ab.size == 0:
            continue
        a, b = ab[:, 0], ab[:, 1]
        d = np.linalg.norm(lifted[a, :-1] - lifted[b, :-1], axis=1)
        hit = d < radii[col[a]] + radii[col[b]]
        a, b, d = a[hit], b[hit], d[hit]
        i, j = np.minimum(col[a], col[b]), np.maximum(col[a], col[b])
        found.append(np.column_stack([start + k[a], i, j]))
        dist.append(d)
    pairs, distance = np.concatenate(found), np.concatenate(dist)
    order = np.lexsort((pairs[:, 2], pairs[:, 1], pairs[:, 0]))
    return pairs[order], distance[order]


def separation(points: np.ndarray, radii: np.ndarray) -> Separation:
    """:func:`nearest_vehicles` and :func:`collisions` of ``points (T, M, d)`` with ``radii (M,)``.

    Parameters
    ----------
    points : numpy.ndarray
        ``(T, M, d)`` positions [m].
    radii : numpy.ndarray
        ``(M,)`` collision radii [m].

    Returns
    -------
    Separation
    """
    distance, nearest = nearest_vehicles(points)
    pairs, pair_distance = collisions(points, radii)
    return Separation(distance, nearest, pairs, pair_distance)
