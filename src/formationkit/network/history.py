"""Time histories for delays: what a signal was ``tau`` seconds ago, interpolated."""

from __future__ import annotations

import numpy as np

from ..expressions import ExpressionVector, parse

__all__ = ["History", "PiecewiseDelay"]


class History:
    """A ring buffer of committed samples ``(t_k, value_k)`` with linear interpolation.

    Queries after the last committed sample interpolate towards the current
    value (so a delay shorter than a step still works); queries before the
    first sample return it (the signal is taken as constant before ``t = 0``).

    Parameters
    ----------
    shape : tuple
        Shape of one sample.
    horizon : float
        Longest delay asked for [s].
    dt : float
        Commit interval [s]; the buffer keeps ``horizon / dt + 3`` samples.
    """

    def __init__(self, shape: tuple[int, ...], horizon: float, dt: float) -> None:
        self.capacity = int(np.ceil(horizon / dt)) + 3
        self.times = np.full(self.capacity, np.nan)
        self.values = np.zeros((self.capacity,) + tuple(shape))
        self.count = 0

    def commit(self, t: float, value: np.ndarray) -> None:
        k = self.count % self.capacity
        self.times[k] = t
        self.values[k] = value
        self.count += 1

    def _sample(self, j: int) -> tuple[float, np.ndarray]:
        k = j % self.capacity
        return self.times[k], self.values[k]

    def at(self, t_query: float, t_now: float, current: np.ndarray) -> np.ndarray:
        """The value at ``t_query <= t_now`` (``current`` is the value at ``t_now``)."""
        if self.count == 0 or t_query >= t_now:
            return current
        last = self.count - 1
        t_last, v_last = self._sample(last)
        if t_query >= t_last:
            if t_now == t_last:
                return v_last
            w = (t_query - t_last) / (t_now - t_last)
            return v_last + w * (current - v_last)
        first = max(0, self.count - self.capacity)
        t_first, v_first = self._sample(first)
        if t_query <= t_first:
            return v_first
        # samples are committed at a fixed step: locate by arithmetic, then interpolate
        lo, hi = first, last
        while hi - lo > 1:
            mid = (lo + hi) // 2
            if self._sample(mid)[0] <= t_query:
                lo = mid
            else:
                hi = mid
        t0, v0 = self._sample(lo)
        t1, v1 = self._sample(hi)
        w = (t_query - t0) / (t1 - t0)
        return v0 + w * (v1 - v0)


class PiecewiseDelay:
    """``tau(t)`` [s]: expressions in ``t`` on ``[start, end)`` segments, zero elsewhere.

    Raises
    ------
    ScenarioError
        Through :func:`formationkit.expressions.parse`, for a malformed expression.
    """

    def __init__(self, segments, *, where: str) -> None:
        self.segments = []
        for k, seg in enumerate(segments):
            expr = parse(seg.delay, allowed=("t",), where=f"{where}[{k}].delay")
            end = np.inf if seg.end is None else float(seg.end)
            self.segments.append((float(seg.start), end, ExpressionVector((expr,), ("t",))))

    @property
    def active(self) -> bool:
        return bool(self.segments)

    def __call__(self, t: float) -> float:
        for start, end, f in self.segments:
            if start <= t < end:
                return float(f(t)[0])
        return 0.0

    def maximum(self, t_end: float, samples: int = 2001) -> tuple[float, float]:
        """``(max tau, min tau)`` sampled on ``[0, t_end]``."""
        ts = np.linspace(0.0, t_end, samples)
        vals = np.array([self(t) for t in ts])
        return float(vals.max()), float(vals.min())
