"""A vehicle's reference path: pieces of expressions in time, with exact derivatives (Table 2.1).

Each piece gives ``[x, y, z, psi](tau)`` on ``[start, until)``; before the
first piece's start (``tau < 0``) the reference holds the path's start at
rest.  Velocities and accelerations are the exact (symbolic) derivatives, the
feed-forward rows of the cascade's references.  :meth:`PiecewisePath.jumps`
lists where consecutive pieces do not meet (Table 2.1 as printed jumps by up
to 80 m, erratum E10 of the chapter-2 spec).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..expressions import ExpressionVector

__all__ = ["PiecewisePath", "PathJump"]


@dataclass(frozen=True)
class PathJump:
    """A discontinuity of the path at ``time`` [s]: the jump of each of x, y, z [m] and psi [rad]."""

    time: float
    jump: tuple[float, float, float, float]

    def to_dict(self) -> dict:
        return {"time": self.time, "x": self.jump[0], "y": self.jump[1], "z": self.jump[2], "psi": self.jump[3]}


@dataclass(frozen=True, eq=False)
class PiecewisePath:
    """Reference ``[x, y, z, psi](tau)`` by pieces (``tau`` [s]; m, m, m, rad).

    Parameters
    ----------
    ends : tuple of float
        End of every piece but the last (increasing); the last runs for ever.
    pieces : tuple of ExpressionVector
        Four expressions in ``t`` each.
    """

    ends: tuple[float, ...]
    pieces: tuple[ExpressionVector, ...]
    _derivatives: tuple = field(init=False, repr=False, default=())

    def __post_init__(self) -> None:
        if len(self.pieces) != len(self.ends) + 1:
            raise ValueError("a path needs one more piece than piece ends")
        stacked = tuple(p + p.diff("t") + p.diff("t").diff("t") for p in self.pieces)  # one compiled function each
        object.__setattr__(self, "_derivatives", stacked)

    def _piece(self, tau: float) -> int:
        return int(np.searchsorted(np.asarray(self.ends), tau, side="right"))

    def evaluate(self, tau: float) -> np.ndarray:
        """``(3, 4)``: rows value, first and second derivative of ``[x, y, z, psi]`` at ``tau`` (held before 0)."""
        values = np.array(self._derivatives[self._piece(max(tau, 0.0))](max(float(tau), 0.0)), dtype=float)
        out = values.reshape(3, 4)
        if tau < 0:
            out[1:] = 0.0
        return out

    def references(self, tau: float) -> np.ndarray:
        """The cascade's WAYPOINT references with feed-forward, ``(12,)``:
        ``[X, Y, Z, psi, Zd, Zdd, Xd, Yd, Xdd, Ydd, psid, psidd]`` (see ``controllers/quadrotor_cascade``)."""
        p, v, a = self.evaluate(tau)
        return np.array([p[0], p[1], p[2], p[3], v[2], a[2], v[0], v[1], a[0], a[1], v[3], a[3]])

    def jumps(self, atol: float = 1e-6) -> list[PathJump]:
        """Piece boundaries where the position or heading jumps by more than ``atol``."""
        out = []
        for k, end in enumerate(self.ends):
            left = np.asarray(self.pieces[k](float(end)), dtype=float)
            right = np.asarray(self.pieces[k + 1](float(end)), dtype=float)
            d = right - left
            if np.any(np.abs(d) > atol):
                out.append(PathJump(float(end), tuple(float(v) for v in d)))
        return out
