"""Where a scenario's obstacles are at any time: their centres and the centres' first two derivatives.

An obstacle's centre (``[[obstacles]] centre``) is three numbers or expressions in ``t``; one
:class:`~formationkit.expressions.ExpressionVector` holds every obstacle's ``c(t)``, ``c'(t)`` and ``c''(t)``
(exact SymPy derivatives), evaluated for all saved times at once (the record) or at one time (the filter).
"""

from __future__ import annotations

import numpy as np

from ..expressions import ExpressionVector, parse

__all__ = ["ObstacleMotion"]


class ObstacleMotion:
    """The centres of ``obstacles`` over time, and their radii and kinds.

    Parameters
    ----------
    obstacles : sequence of ObstacleTable
        ``kind``, ``centre`` (numbers or expressions in ``t``), ``radius``.
    """

    def __init__(self, obstacles) -> None:
        self.obstacles = tuple(obstacles)
        self.radii = np.array([float(ob.radius) for ob in self.obstacles])
        self.cylinder = np.array([ob.kind == "cylinder" for ob in self.obstacles], dtype=bool)
        exprs = tuple(
            parse(entry, allowed=("t",), where=f"obstacles[{k}].centre[{j}]")
            for k, ob in enumerate(self.obstacles)
            for j, entry in enumerate(ob.centre)
        )
        c = ExpressionVector(exprs, ("t",))
        dc = c.diff("t")
        self._all = c + dc + dc.diff("t")
        self.moving = not c.is_constant

    def __len__(self) -> int:
        return len(self.obstacles)

    def at(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(c, c', c'')`` at ``t``: each ``(K, 3)`` for a number ``t``, ``(T, K, 3)`` for times ``(T,)``.

        Parameters
        ----------
        t : float or numpy.ndarray
            The time(s) [s].
        """
        K = len(self.obstacles)
        if K == 0:
            shape = np.shape(t) + (0, 3)
            return np.zeros(shape), np.zeros(shape), np.zeros(shape)
        values = np.asarray(self._all(np.asarray(t, dtype=float) if np.ndim(t) else float(t)), dtype=float)
        values = np.broadcast_to(values, np.shape(t) + (9 * K,)).reshape(np.shape(t) + (3, K, 3))
        return values[..., 0, :, :], values[..., 1, :, :], values[..., 2, :, :]
