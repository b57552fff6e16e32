"""A piecewise polynomial of degree 7 fitted to a sampled trajectory, continuous to the 6th derivative.

Crazyswarm's onboard trajectories (``uav_trajectory``) are pieces of 7th-degree polynomials in the time since
each piece's start.  The fit here is scipy's least-squares B-spline of degree 7 (``make_lsq_spline``, ``k = 7``):
at simple interior knots a degree-7 spline is C6, so position, velocity, acceleration and jerk (and more) are
continuous at the knots.  Knots are added where the fit is worst (the worst piece is split in two at its middle)
until the largest position deviation over the samples is within the tolerance, or the piece budget is spent.
The spline is then written piece by piece in the power basis (``PPoly.from_spline``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["DEGREE", "PiecewisePolynomial", "PolynomialFit", "fit_piecewise"]

#: Degree of every piece (Crazyswarm's ``poly4d`` holds 8 coefficients per axis).
DEGREE = 7
#: Fewest samples each half of a split piece keeps: more than the degree while some piece allows it (short
#: pieces around a kink would otherwise take the budget), else 2 (the least-squares fit stays well posed as
#: long as the samples interlace the B-splines (Schoenberg-Whitney); a split scipy refuses is not made).
MIN_SAMPLES_PER_PIECE = (DEGREE + 2, 2)


@dataclass(frozen=True)
class PiecewisePolynomial:
    """Pieces of polynomials in the time since each piece's start.

    Attributes
    ----------
    start : float
        Time [s] of the first piece's start.
    durations : (P,) array
        Each piece's duration [s].
    coefficients : (P, D, 8) array
        Per piece and dimension, the coefficients of ``tau^0 .. tau^7`` (increasing powers).
    """

    start: float
    durations: np.ndarray
    coefficients: np.ndarray

    @property
    def breaks(self) -> np.ndarray:
        """The pieces' start times and the end time, ``(P + 1,)``."""
        return self.start + np.concatenate([[0.0], np.cumsum(self.durations)])

    def evaluate(self, t: np.ndarray, derivative: int = 0) -> np.ndarray:
        """Values (or a derivative) at times ``t`` ``(T,)``, ``(T, D)``; times outside are clamped to the ends.

        Parameters
        ----------
        t : (T,) array
        derivative : int
            0 for the values, 1 for the first derivative, ...
        """
        t = np.asarray(t, dtype=float)
        b = self.breaks
        k = np.clip(np.searchsorted(b, t, side="right") - 1, 0, self.durations.size - 1)
        tau = np.clip(t - b[k], 0.0, self.durations[k])
        c = self.coefficients[k]  # (T, D, 8)
        powers = np.arange(DEGREE + 1)
        if derivative:
            factor = np.ones(DEGREE + 1)
            for d in range(derivative):
                factor = factor * np.maximum(powers - d, 0)
            c = (c * factor)[..., derivative:]
            powers = powers[derivative:] - derivative
        return np.einsum("tdk,tk->td", c, tau[:, None] ** powers[None, :])


@dataclass(frozen=True)
class PolynomialFit:
    """The result of :func:`fit_piecewise`.

    Attributes
    ----------
    polynomial : PiecewisePolynomial
    position_deviation : float
        Largest Euclidean distance [m] between the polynomial and the samples (the first three dimensions).
    within_tolerance : bool
    worst_time : float
        The sample time [s] of the largest deviation.
    exhausted : bool
        True when no piece could be split further (too few samples), before the budget was spent.
    """

    polynomial: PiecewisePolynomial
    position_deviation: float
    within_tolerance: bool
    worst_time: float = 0.0
    exhausted: bool = False


def _spline(t: np.ndarray, values: np.ndarray, interior: np.ndarray):
    from scipy.interpolate import make_lsq_spline

    knots = np.concatenate([np.repeat(t[0], DEGREE + 1), interior, np.repeat(t[-1], DEGREE + 1)])
    return make_lsq_spline(t, values, knots, k=DEGREE, axis=0)


def _to_pieces(spline, start: float) -> PiecewisePolynomial:
    from scipy.interpolate import BSpline, PPoly

    # one dimension at a time (from_spline takes scalar splines); c: (8, intervals, D), decreasing powers
    per_dim = [PPoly.from_spline(BSpline(spline.t, spline.c[:, d], DEGREE)) for d in range(spline.c.shape[1])]
    x = per_dim[0].x
    c = np.stack([pp.c for pp in per_dim], axis=-1)
    keep = np.flatnonzero(np.diff(x) > 0)
    durations = np.diff(x)[keep]
    coefficients = np.transpose(c[::-1, keep, :], (1, 2, 0))  # (P, D, 8), increasing powers
    return PiecewisePolynomial(float(start), durations, np.ascontiguousarray(coefficients))


def fit_piecewise(t: np.ndarray, values: np.ndarray, *, tolerance: float, max_pieces: int) -> PolynomialFit:
    """Fit a C6 piecewise 7th-degree polynomial to ``values (T, D)`` sampled at increasing ``t (T,)``.

    The first three dimensions are the position (the tolerance is on their Euclidean deviation); the others
    (yaw) are fitted with the same knots.  Starting from one piece, the piece whose samples deviate most is
    split at its middle, until the deviation is at most ``tolerance`` or ``max_pieces`` pieces are used (or no
    piece can be split while keeping enough samples).

    Parameters
    ----------
    t : (T,) array
        Strictly increasing sample times [s], at least ``DEGREE + 1`` of them.
    values : (T, D) array
        Samples; ``D >= 3``.
    tolerance : float
        Largest position deviation [m] accepted.
    max_pieces : int
        Most pieces allowed.

    Returns
    -------
    PolynomialFit
        The best fit found within the budget (``within_tolerance`` False if it does not meet the tolerance).
    """
    t = np.asarray(t, dtype=float)
    values = np.asarray(values, dtype=float)
    if t.size < DEGREE + 1:
        raise ValueError(f"{t.size} samples: a degree-{DEGREE} fit needs at least {DEGREE + 1}")
    interior = np.empty(0)
    spline = _spline(t, values, interior)
    exhausted = False
    while True:
        error = np.linalg.norm(spline(t)[:, :3] - values[:, :3], axis=1)
        worst = float(error.max())
        if worst <= tolerance or interior.size + 1 >= max_pieces:
            break
        bounds = np.concatenate([[t[0]], interior, [t[-1]]])
        piece = np.clip(np.searchsorted(bounds, t, side="right") - 1, 0, bounds.size - 2)
        per_piece = np.full(bounds.size - 1, -1.0)
        np.maximum.at(per_piece, piece, error)
        split = None
        for fewest in MIN_SAMPLES_PER_PIECE:
            for k in np.argsort(per_piece)[::-1]:
                mid = 0.5 * (bounds[k] + bounds[k + 1])
                inside = (t >= bounds[k]) & (t < bounds[k + 1])
                if min(np.count_nonzero(inside & (t < mid)), np.count_nonzero(inside & (t >= mid))) < fewest:
                    continue
                trial = np.sort(np.append(interior, mid))
                try:
                    candidate = _spline(t, values, trial)
                except (ValueError, np.linalg.LinAlgError):  # the samples no longer interlace the B-splines
                    continue
                if np.all(np.isfinite(candidate.c)):
                    split = (trial, candidate)
                    break
            if split is not None:
                break
        if split is None:
            exhausted = True
            break
        interior, spline = split
    return PolynomialFit(
        _to_pieces(spline, t[0]), worst, worst <= tolerance, float(t[int(np.argmax(error))]), exhausted
    )
