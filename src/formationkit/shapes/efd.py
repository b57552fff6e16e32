"""Elliptic Fourier descriptors (EFDs) of closed curves: (2.1)-(2.3), (3.1)-(3.2).

A closed planar curve is written as a finite Fourier series in the normalized
parameter ``delta`` in ``[0, 2 pi]`` (2.1)::

    x(delta) = a0 + sum_k A_k cos(k delta) + B_k sin(k delta)
    y(delta) = c0 + sum_k C_k cos(k delta) + D_k sin(k delta)

Classes
-------
:class:`EFD`
    2-D descriptors (2.1): evaluation and derivatives with respect to
    ``delta`` (vectorized), fitting, orientation and start-point
    normalization, reconstruction error, implicitization (see
    :mod:`formationkit.shapes.implicit`).
:class:`EFD3D`
    General 3-D descriptors (3.1) (a space curve, not necessarily planar).
:class:`PlanarEFD3D`
    A 2-D EFD placed in space by a rigid transform ``T`` (3.2); it can be fitted
    to 3-D points through their best-fit plane and gives the 3-D implicit
    function of chapter 3.
:class:`DynamicEFD`
    Time-varying descriptors (2.3)/(3.1): every coefficient an expression of
    ``t`` (parsed by :mod:`formationkit.expressions`) with exact ``d/dt``.

Fitting (:class:`FitMethod`)
----------------------------
``UNIFORM``
    The points are taken as equally spaced in ``delta``, in order, point ``p``
    (0-based) at ``delta_p = 2 pi p / M``.  The estimator is the discrete
    Fourier series: ``a0 = mean(x)``, ``A_k = (2/M) sum x_p cos(k delta_p)`` and
    so on.  Equation (2.2) *as printed* has ``1/M`` in front of the harmonic
    sums; that returns half of every coefficient ``k >= 1`` (the constant term is
    right), so the reconstruction by (2.1) is a curve shrunk by half about its
    centre.  The factor 2 is restored here (tested in ``tests/test_efd.py``).
    With ``M >= 2 n_h + 1`` points of a curve with ``n_h`` harmonics the
    estimate is exact (no aliasing).  (2.2) indexes ``i = 1..M`` with
    ``delta_i = 2 pi i / M``; that is the same set of angles, started one point later.
``ARCLENGTH``
    Kuhl & Giardina (1982): the exact Fourier coefficients of the closed
    polygon through the points, parametrized by normalized arc length
    (``delta = 2 pi s / L``, ``s`` measured from the first point).  It is what
    ``pyefd.elliptic_fourier_descriptors`` computes (implemented here
    independently; ``pyefd`` is only a test cross-check).  Unevenly spaced
    points are fine.
``GEOMETRIC`` (the default of ``formationkit shape fit``)
    The curve (2.1) nearest to the points: least squares over the coefficients *and* every point's
    parameter ``delta_p`` (orthogonal distance regression), by alternating the linear least-squares fit of
    the coefficients for fixed parameters with the projection of every point onto the curve (Gauss-Newton
    on ``(r(delta) - p) . r'(delta) = 0``), started from the uniform and from the arc-length parameters
    (the better result is kept).  Neither of the two above is (2.1)'s parametrization in general: a curve
    sampled at equal steps of ``delta`` is reproduced by ``UNIFORM`` only, and the truncated Fourier series
    of the arc-length parametrization (``ARCLENGTH``) is another curve (on 200 points of the thesis's
    chapter-2 curve, 2 harmonics: 0.743 m off, without its acnode), while points of an ``n_h``-harmonic
    curve, evenly spaced or not, are reproduced by ``GEOMETRIC`` (to rounding when the uniform start
    fits them, else to the tolerance of the iteration).  Its ``reconstruction_error`` is the largest
    distance from a point to the fitted curve.

Errors raise :class:`formationkit.errors.ScenarioError`.
"""

from __future__ import annotations

import enum
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
import sympy

from ..errors import ScenarioError
from ..expressions import ExpressionVector, parse

__all__ = [
    "FitMethod",
    "EFD",
    "EFD3D",
    "PlanarEFD3D",
    "DynamicEFD",
    "parameter_values",
    "project_parameters",
    "nearest_parameters",
    "choose_n_harmonics",
]

TWO_PI = 2.0 * np.pi


class FitMethod(str, enum.Enum):
    """How contour points are assigned their parameter ``delta`` when fitting."""

    UNIFORM = "uniform"
    ARCLENGTH = "arclength"
    GEOMETRIC = "geometric"


def _vector(value, name: str, n: int | None = None) -> np.ndarray:
    arr = np.array(value, dtype=float).reshape(-1)
    if n is not None and arr.size != n:
        raise ScenarioError(f"EFD {name} has {arr.size} entries: expected {n} (one per harmonic k = 1..n_h)")
    if not np.all(np.isfinite(arr)):
        raise ScenarioError(f"EFD {name} = {arr.tolist()} contains NaN or infinity: expected finite numbers")
    arr.setflags(write=False)
    return arr


def _check_points(points, dim: int, n_harmonics: int, where: str = "points") -> np.ndarray:
    P = np.asarray(points, dtype=float)
    if P.ndim != 2 or P.shape[1] != dim:
        raise ScenarioError(f"{where} has shape {P.shape}: expected (M, {dim}), one row per contour point")
    if not np.all(np.isfinite(P)):
        bad = int(np.flatnonzero(~np.isfinite(P).all(axis=1))[0])
        raise ScenarioError(f"{where} row {bad} = {P[bad].tolist()} is not finite: remove NaN/inf points")
    if isinstance(n_harmonics, bool) or int(n_harmonics) != n_harmonics or n_harmonics < 1:
        raise ScenarioError(f"n_harmonics = {n_harmonics!r}: expected an integer >= 1")
    if P.shape[0] < 2 * n_harmonics + 1:
        raise ScenarioError(
            f"{where} has {P.shape[0]} points: {n_harmonics} harmonics need at least 2*n_h + 1 = "
            f"{2 * n_harmonics + 1} points (use fewer harmonics or more points)"
        )
    return P


def parameter_values(points, method: FitMethod) -> np.ndarray:
    """The parameter ``delta`` of every point under ``method``.

    Parameters
    ----------
    points : (M, d) array
    method : FitMethod

    Returns
    -------
    delta : (M,) array in ``[0, 2 pi)``; ``2 pi p / M`` (uniform) or ``2 pi s_p / L`` (arc length).
    """
    P = np.asarray(points, dtype=float)
    M = P.shape[0]
    if FitMethod(method) is FitMethod.GEOMETRIC:
        raise ScenarioError("parameter_values: the geometric fit's parameters come with the fit (nearest_parameters)")
    if FitMethod(method) is FitMethod.UNIFORM:
        return TWO_PI * np.arange(M) / M
    seg = np.linalg.norm(np.roll(P, -1, axis=0) - P, axis=1)
    L = seg.sum()
    if not L > 0:
        raise ScenarioError("points: every point is the same; a contour needs a positive length")
    return TWO_PI * np.concatenate(([0.0], np.cumsum(seg[:-1]))) / L


def _fit_uniform(P: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Discrete Fourier estimate, (2.2) with the factor 2: returns centre (d,), cos (n, d), sin (n, d)."""
    M = P.shape[0]
    delta = TWO_PI * np.arange(M) / M
    kd = np.arange(1, n + 1)[:, None] * delta[None, :]
    cos_c = (2.0 / M) * np.cos(kd) @ P
    sin_c = (2.0 / M) * np.sin(kd) @ P
    return P.mean(axis=0), cos_c, sin_c


def _fit_arclength(P: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Kuhl-Giardina: Fourier coefficients of the closed polygon through P in normalized arc length."""
    dP = np.roll(P, -1, axis=0) - P
    dt = np.linalg.norm(dP, axis=1)
    keep = dt > 0
    if not np.any(keep):
        raise ScenarioError("points: every point is the same; a contour needs a positive length")
    # zero-length segments contribute nothing; dropping them avoids 0/0
    start = P[np.flatnonzero(keep)]
    dP, dt = dP[keep], dt[keep]
    t = np.concatenate(([0.0], np.cumsum(dt)))
    L = t[-1]
    k = np.arange(1, n + 1)[:, None]
    phi = TWO_PI * k * t[None, :] / L  # (n, S+1)
    dcos = np.cos(phi[:, 1:]) - np.cos(phi[:, :-1])
    dsin = np.sin(phi[:, 1:]) - np.sin(phi[:, :-1])
    const = L / (2.0 * np.pi**2 * np.arange(1, n + 1) ** 2)
    slope = dP / dt[:, None]  # (S, d)
    cos_c = const[:, None] * (dcos @ slope)
    sin_c = const[:, None] * (dsin @ slope)
    center = ((start + 0.5 * dP) * dt[:, None]).sum(axis=0) / L  # mean over arc length
    return center, cos_c, sin_c


#: Iterations of :func:`_fit_geometric` (each one linear least squares and a projection of every point).
GEOMETRIC_ITERATIONS = 200


def _harmonics_matrix(delta: np.ndarray, n: int) -> np.ndarray:
    """``[1, cos(k delta), sin(k delta)]`` for k = 1..n, ``(M, 2 n + 1)``: the linear model (2.1) in its coefficients."""
    kd = delta[:, None] * np.arange(1, n + 1)
    return np.hstack([np.ones((delta.size, 1)), np.cos(kd), np.sin(kd)])


def _least_squares(P: np.ndarray, delta: np.ndarray, n: int):
    """Centre ``(d,)``, cos ``(n, d)``, sin ``(n, d)`` of the series (2.1) closest to ``P`` at the parameters ``delta``."""
    coef, *_ = np.linalg.lstsq(_harmonics_matrix(delta, n), P, rcond=None)
    return coef[0], coef[1 : n + 1], coef[n + 1 :]


def project_parameters(center, cos_c, sin_c, P: np.ndarray, delta: np.ndarray, iterations: int = 8) -> np.ndarray:
    """Each point's parameter on the series moved to its (locally) nearest curve point.

    Gauss-Newton on ``f(delta) = (r(delta) - p) . r'(delta) = 0`` from ``delta``, each step capped at 0.25 rad
    and halved (up to 4 times) until the point's distance does not grow.

    Parameters
    ----------
    center, cos_c, sin_c : arrays
        The series (2.1): ``(d,)``, ``(n, d)``, ``(n, d)``.
    P : (M, d) array
        The points.
    delta : (M,) array
        Their current parameters.
    iterations : int
        Gauss-Newton steps.
    """
    delta = np.array(delta, dtype=float)
    dist = ((_series(center, cos_c, sin_c, delta, 0) - P) ** 2).sum(axis=1)
    for _ in range(int(iterations)):
        r = _series(center, cos_c, sin_c, delta, 0) - P
        d1 = _series(center, cos_c, sin_c, delta, 1)
        speed2 = np.maximum((d1**2).sum(axis=1), np.finfo(float).tiny)
        step = np.clip((r * d1).sum(axis=1) / speed2, -0.25, 0.25)
        todo = np.ones(delta.size, dtype=bool)
        for _ in range(5):
            trial = delta - step
            d_trial = ((_series(center, cos_c, sin_c, trial, 0) - P) ** 2).sum(axis=1)
            better = todo & (d_trial <= dist)
            delta[better], dist[better] = trial[better], d_trial[better]
            todo &= ~better
            if not todo.any():
                break
            step = 0.5 * step
    return delta


def _gauss_newton_step(P: np.ndarray, delta: np.ndarray, coef: np.ndarray, n: int, damping: float):
    """One damped Gauss-Newton step of the orthogonal distance fit: ``(coef + dc, delta + d_delta)``.

    Every point's parameter is eliminated (its block of the normal equations is the scalar ``|r'|^2``), so
    the coefficient step solves the least squares of the residuals projected off the curve's tangent,
    ``N_p (r_p + G_p dc)`` with ``N_p = I - t_p t_p^T / |t_p|^2``, and the parameter steps follow from it.
    """
    M, d = P.shape
    K = 2 * n + 1
    G = _harmonics_matrix(delta, n)  # (M, K)
    r = G @ coef - P
    t = _series(coef[0], coef[1 : n + 1], coef[n + 1 :], delta, 1)
    t2 = np.maximum((t**2).sum(axis=1), np.finfo(float).tiny)
    N = np.eye(d)[None] - t[:, :, None] * t[:, None, :] / t2[:, None, None]  # (M, d, d)
    A = (N[:, :, :, None] * G[:, None, None, :]).transpose(0, 1, 3, 2).reshape(M * d, K * d)  # column (k, j)
    b = -np.einsum("pij,pj->pi", N, r).reshape(M * d)
    scale = np.linalg.norm(A, axis=0)
    scale[scale == 0] = 1.0
    A = np.vstack([A / scale, np.sqrt(damping) * np.eye(K * d)])
    step, *_ = np.linalg.lstsq(A, np.concatenate([b, np.zeros(K * d)]), rcond=None)
    dc = (step / scale).reshape(K, d)
    d_delta = -((r + G @ dc) * t).sum(axis=1) / t2
    return coef + dc, delta + np.clip(d_delta, -0.25, 0.25)


def _cost(P: np.ndarray, delta: np.ndarray, coef: np.ndarray, n: int) -> float:
    return float(((_harmonics_matrix(delta, n) @ coef - P) ** 2).sum())


def _fit_geometric(P: np.ndarray, n: int):
    """The series nearest to ``P`` over coefficients and parameters (see :class:`FitMethod`); returns
    ``(center, cos, sin, max distance)``, the better of the uniform and the arc-length starts.

    Levenberg-Marquardt on the coefficients and every point's parameter (:func:`_gauss_newton_step`),
    each accepted step followed by a projection of the points (:func:`project_parameters`), until the
    cost stops decreasing (relative 1e-12) or the points are reproduced to rounding.
    """
    size = float(np.ptp(P, axis=0).max())
    floor = (1e-13 * size) ** 2 * P.shape[0]
    best = None
    for start in (FitMethod.UNIFORM, FitMethod.ARCLENGTH):
        delta = parameter_values(P, start)
        coef = np.vstack(_least_squares(P, delta, n))
        cost = _cost(P, delta, coef, n)
        damping = 1e-6
        for _ in range(GEOMETRIC_ITERATIONS):
            if cost <= floor:
                break
            coef_t, delta_t = _gauss_newton_step(P, delta, coef, n, damping)
            delta_t = project_parameters(coef_t[0], coef_t[1 : n + 1], coef_t[n + 1 :], P, delta_t, iterations=2)
            cost_t = _cost(P, delta_t, coef_t, n)
            if cost_t < cost:
                converged = cost - cost_t <= 1e-12 * cost
                coef, delta, cost = coef_t, delta_t, cost_t
                damping = max(damping / 10.0, 1e-12)
                if converged:
                    break
            else:
                damping *= 10.0
                if damping > 1e6:
                    break
        fit = (coef[0], coef[1 : n + 1], coef[n + 1 :])
        error = float(np.sqrt(((_series(*fit, delta, 0) - P) ** 2).sum(axis=1)).max())
        if best is None or error < best[3]:
            best = (*fit, error)
        if error <= 1e-12 * size:
            break  # the uniform start reproduced the points
    return best


def nearest_parameters(center, cos_c, sin_c, P: np.ndarray, samples: int | None = None) -> np.ndarray:
    """Each point's parameter at its nearest curve point: the nearest of ``samples`` equally spaced curve
    points (in chunks of points, so memory stays bounded), refined by :func:`project_parameters`.

    Parameters
    ----------
    center, cos_c, sin_c : arrays
        The series (2.1).
    P : (M, d) array
    samples : int, optional
        Curve points searched (default ``max(256, 128 n)``).
    """
    n = cos_c.shape[0]
    m = int(samples) if samples is not None else max(256, 128 * n)
    grid = TWO_PI * np.arange(m) / m
    C = _series(center, cos_c, sin_c, grid, 0)
    delta = np.empty(P.shape[0])
    chunk = max(1, 2**22 // m)
    for i in range(0, P.shape[0], chunk):
        d2 = ((P[i : i + chunk, None, :] - C[None, :, :]) ** 2).sum(axis=2)
        delta[i : i + chunk] = grid[np.argmin(d2, axis=1)]
    return project_parameters(center, cos_c, sin_c, P, delta)


def _fit(P: np.ndarray, n: int, method: FitMethod):
    method = FitMethod(method)
    if method is FitMethod.GEOMETRIC:
        return _fit_geometric(P, n)[:3]
    return _fit_uniform(P, n) if method is FitMethod.UNIFORM else _fit_arclength(P, n)


def _series(center: np.ndarray, cos_c: np.ndarray, sin_c: np.ndarray, delta, order: int) -> np.ndarray:
    """``d^order/d delta^order`` of center + sum_k cos_c[k] cos(k delta) + sin_c[k] sin(k delta); (..., d)."""
    delta = np.asarray(delta, dtype=float)
    n = cos_c.shape[0]
    k = np.arange(1, n + 1, dtype=float)
    kd = delta[..., None] * k  # (..., n)
    c, s = np.cos(kd), np.sin(kd)
    # d^m/dd^m cos(kd) = k^m cos(kd + m pi/2); apply the phase by cycling (c, s)
    m = order % 4
    cc, ss = [(c, s), (-s, c), (-c, -s), (s, -c)][m]
    w = k**order
    # term by term over the few harmonics (not a BLAS product): each point's rounding is then
    # independent of how many points are evaluated together
    out = (cc[..., :1] * w[0]) * cos_c[0] + (ss[..., :1] * w[0]) * sin_c[0]
    for j in range(1, n):
        out = out + (cc[..., j : j + 1] * w[j]) * cos_c[j] + (ss[..., j : j + 1] * w[j]) * sin_c[j]
    if order == 0:
        out = out + center
    return out


def _area(A, B, C, D) -> float:
    k = np.arange(1, len(A) + 1)
    return float(np.pi * np.sum(k * (A * D - B * C)))


def _validate_coefficients(efd, dim: int, others: str) -> None:
    """Check and freeze the centre (``dim`` entries) and the per-harmonic vectors of an EFD."""
    object.__setattr__(efd, "center", _vector(efd.center, "center", dim))
    A = _vector(efd.A, "A")
    if A.size < 1:
        raise ScenarioError("EFD A is empty: expected at least one harmonic")
    object.__setattr__(efd, "A", A)
    for name in others:
        object.__setattr__(efd, name, _vector(getattr(efd, name), name, A.size))
    if efd.method is not None:
        object.__setattr__(efd, "method", FitMethod(efd.method))


@dataclass(frozen=True, eq=False)
class EFD:
    """2-D elliptic Fourier descriptors (2.1).

    Parameters
    ----------
    center : (2,) array_like
        ``[a0, c0]``, the curve centre [m].
    A, B, C, D : (n_h,) array_like
        Cosine/sine coefficients of ``x`` (A, B) and ``y`` (C, D) for k = 1..n_h [m].
    method : FitMethod or None
        The estimator, when the EFD was fitted.
    reconstruction_error : float or None
        Max distance between the fitted points and the reconstruction [m], when fitted.

    Examples
    --------
    >>> circle = EFD([0, 0], [2.0], [0.0], [0.0], [2.0])
    >>> circle.points([0.0, np.pi / 2]).round(12)
    array([[2., 0.],
           [0., 2.]])
    """

    center: np.ndarray
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    method: FitMethod | None = None
    reconstruction_error: float | None = None

    def __post_init__(self) -> None:
        _validate_coefficients(self, 2, "BCD")

    # ----------------------------------------------------------------- basics
    @property
    def n_harmonics(self) -> int:
        return int(self.A.size)

    @property
    def cos_coefficients(self) -> np.ndarray:
        """(n_h, 2): ``[A_k, C_k]``, the cosine coefficient vectors."""
        return np.stack([self.A, self.C], axis=1)

    @property
    def sin_coefficients(self) -> np.ndarray:
        """(n_h, 2): ``[B_k, D_k]``."""
        return np.stack([self.B, self.D], axis=1)

    def points(self, delta) -> np.ndarray:
        """Curve points (2.1) at parameter(s) ``delta``: array of shape ``delta.shape + (2,)``."""
        return _series(self.center, self.cos_coefficients, self.sin_coefficients, delta, 0)

    def derivative(self, delta, order: int = 1) -> np.ndarray:
        """``d^order r / d delta^order`` at ``delta``, shape ``delta.shape + (2,)``."""
        if int(order) != order or order < 0:
            raise ScenarioError(f"derivative order = {order!r}: expected an integer >= 0")
        return _series(self.center, self.cos_coefficients, self.sin_coefficients, delta, int(order))

    def offsets(self, delta) -> np.ndarray:
        """The offset vector ``EFDs`` of (2.4): points minus centre."""
        return self.points(delta) - self.center

    @property
    def signed_area(self) -> float:
        """Signed area enclosed (positive when counter-clockwise): ``pi sum k (A_k D_k - B_k C_k)``."""
        return _area(self.A, self.B, self.C, self.D)

    @property
    def is_counter_clockwise(self) -> bool:
        return self.signed_area > 0

    def _replace(self, **kw) -> EFD:
        d = {
            "center": self.center,
            "A": self.A,
            "B": self.B,
            "C": self.C,
            "D": self.D,
            "method": self.method,
            "reconstruction_error": self.reconstruction_error,
        }
        d.update(kw)
        return EFD(**d)

    def reversed(self) -> EFD:
        """The same curve traversed the other way (``delta -> -delta``: B, D change sign)."""
        return self._replace(B=-self.B, D=-self.D)

    def counter_clockwise(self) -> EFD:
        """This EFD, reversed if it runs clockwise."""
        return self if self.signed_area >= 0 else self.reversed()

    def shifted(self, theta: float) -> EFD:
        """Start point moved: the new curve is ``r(delta + theta)``."""
        k = np.arange(1, self.n_harmonics + 1) * float(theta)
        c, s = np.cos(k), np.sin(k)
        return self._replace(
            A=self.A * c + self.B * s, B=self.B * c - self.A * s, C=self.C * c + self.D * s, D=self.D * c - self.C * s
        )

    def start_normalized(self) -> EFD:
        """Start point at an end of the first harmonic's major axis (Kuhl-Giardina ``theta_1``).

        The first ellipse's point at ``delta = 0`` becomes the end of its
        semi-major axis that has the larger ``x`` (ties: larger ``y``), so the
        result does not depend on where the contour started.
        """
        A1, B1, C1, D1 = self.A[0], self.B[0], self.C[0], self.D[0]
        theta = 0.5 * np.arctan2(2.0 * (A1 * B1 + C1 * D1), A1**2 + C1**2 - B1**2 - D1**2)
        out = self.shifted(theta)
        if ((out.A[0], out.C[0]) < (0.0, 0.0) and not np.isclose(out.A[0], 0.0, atol=1e-15)) or (
            np.isclose(out.A[0], 0.0, atol=1e-15) and out.C[0] < 0
        ):
            out = out.shifted(np.pi)
        return out

    # ---------------------------------------------------------------- fitting
    @classmethod
    def fit(
        cls,
        points,
        n_harmonics: int,
        method: FitMethod | str = FitMethod.ARCLENGTH,
        *,
        counter_clockwise: bool = True,
        normalize_start: bool = False,
    ) -> EFD:
        """Fit ``n_harmonics`` harmonics to a closed contour.

        Parameters
        ----------
        points : (M, 2) array_like
            Contour points in order; the last connects back to the first (do not repeat it).
        n_harmonics : int
            Needs ``M >= 2 n_harmonics + 1``.
        method : FitMethod or {"uniform", "arclength"}
            See the module docstring: ``uniform`` is (2.2) with its factor 2
            restored, ``arclength`` is Kuhl-Giardina, ``geometric`` the curve nearest to the points.
        counter_clockwise : bool
            Reverse a clockwise result (``B, D -> -B, -D``) so that the curve runs counter-clockwise.
        normalize_start : bool
            Apply :meth:`start_normalized`.

        Returns
        -------
        EFD
            With ``method`` and ``reconstruction_error`` (max point-to-reconstruction distance) set.

        Raises
        ------
        ScenarioError
            Too few points, NaNs, wrong shape, unknown method.
        """
        try:
            method = FitMethod(method)
        except ValueError:
            raise ScenarioError(f"method = {method!r}: expected one of {[m.value for m in FitMethod]}") from None
        P = _check_points(points, 2, n_harmonics)
        center, cc, sc = _fit(P, int(n_harmonics), method)
        efd = cls(center, cc[:, 0], sc[:, 0], cc[:, 1], sc[:, 1], method=method)
        err = efd.reconstruction_errors(P, method).max()
        efd = efd._replace(reconstruction_error=float(err))
        if counter_clockwise:
            efd = efd.counter_clockwise()
        if normalize_start:
            efd = efd.start_normalized()
        return efd

    def reconstruction_errors(self, points, method: FitMethod | str | None = None) -> np.ndarray:
        """Distance from every point to the reconstruction at that point's ``delta`` (same orientation).

        Parameters
        ----------
        points : (M, 2) array
        method : FitMethod, optional
            How to assign ``delta`` (default: ``self.method``, else arc length).
        """
        P = np.asarray(points, dtype=float)
        method = FitMethod(method or self.method or FitMethod.ARCLENGTH)
        if method is FitMethod.GEOMETRIC:
            cc, sc = self.cos_coefficients, self.sin_coefficients
            return np.linalg.norm(self.points(nearest_parameters(self.center, cc, sc, P)) - P, axis=1)
        return np.linalg.norm(self.points(parameter_values(P, method)) - P, axis=1)

    # --------------------------------------------------------------- implicit
    # ------------------------------------------------------------------- I/O
    def to_dict(self) -> dict:
        """The ``efd`` object of ``shape.json``."""
        return {
            "center": self.center.tolist(),
            "A": self.A.tolist(),
            "B": self.B.tolist(),
            "C": self.C.tolist(),
            "D": self.D.tolist(),
            "method": None if self.method is None else self.method.value,
            "n_harmonics": self.n_harmonics,
            "reconstruction_error": self.reconstruction_error,
        }

    @classmethod
    def from_dict(cls, d: Mapping, where: str = "efd") -> EFD:
        """Inverse of :meth:`to_dict` (``method`` and ``reconstruction_error`` optional)."""
        if not isinstance(d, Mapping):
            raise ScenarioError(f"{where} = {d!r}: expected an object with center, A, B, C, D")
        missing = [k for k in ("center", "A", "B", "C", "D") if k not in d]
        if missing:
            raise ScenarioError(f"{where} lacks {missing}: expected keys center, A, B, C, D")
        try:
            return cls(
                d["center"],
                d["A"],
                d["B"],
                d["C"],
                d["D"],
                method=d.get("method"),
                reconstruction_error=d.get("reconstruction_error"),
            )
        except (TypeError, ValueError) as exc:
            if isinstance(exc, ScenarioError):
                raise ScenarioError(f"{where}: {exc}") from None
            raise ScenarioError(f"{where}: {exc}") from None


def choose_n_harmonics(
    points, max_error: float, method: FitMethod | str = FitMethod.ARCLENGTH, n_max: int | None = None
) -> EFD:
    """The fit with the fewest harmonics whose reconstruction error is at most ``max_error``.

    Parameters
    ----------
    points : (M, 2) array
    max_error : float
        Bound on the max point-to-reconstruction distance [m].
    method : FitMethod
    n_max : int, optional
        Largest number tried (default ``(M - 1) // 2``).

    Raises
    ------
    ScenarioError
        If no ``n <= n_max`` reaches ``max_error`` (the message gives the best one).
    """
    P = np.asarray(points, dtype=float)
    if not (np.isfinite(max_error) and max_error > 0):
        raise ScenarioError(f"max_error = {max_error!r}: expected a positive number")
    n_max = (P.shape[0] - 1) // 2 if n_max is None else int(n_max)
    best = None
    for n in range(1, max(n_max, 1) + 1):
        efd = EFD.fit(P, n, method)
        if best is None or efd.reconstruction_error < best.reconstruction_error:
            best = efd
        if efd.reconstruction_error <= max_error:
            return efd
    raise ScenarioError(
        f"no number of harmonics up to {n_max} reaches max_error = {max_error:g}: the best is "
        f"{best.n_harmonics} harmonics with error {best.reconstruction_error:.3g}; allow more harmonics "
        "(needs more points) or a larger error"
    )


# ====================================================================== 3-D
@dataclass(frozen=True, eq=False)
class EFD3D:
    """3-D elliptic Fourier descriptors (3.1) (time-invariant): a closed space curve.

    Parameters
    ----------
    center : (3,) array_like
        ``[a0, c0, e0]`` [m].
    A, B, C, D, E, F : (n_h,) array_like
        Cosine/sine coefficients of x (A, B), y (C, D) and z (E, F).
    """

    center: np.ndarray
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    E: np.ndarray
    F: np.ndarray
    method: FitMethod | None = None
    reconstruction_error: float | None = None

    def __post_init__(self) -> None:
        _validate_coefficients(self, 3, "BCDEF")

    @property
    def n_harmonics(self) -> int:
        return int(self.A.size)

    @property
    def cos_coefficients(self) -> np.ndarray:
        return np.stack([self.A, self.C, self.E], axis=1)

    @property
    def sin_coefficients(self) -> np.ndarray:
        return np.stack([self.B, self.D, self.F], axis=1)

    def points(self, delta) -> np.ndarray:
        """(3.1) at ``delta``: shape ``delta.shape + (3,)``."""
        return _series(self.center, self.cos_coefficients, self.sin_coefficients, delta, 0)

    def derivative(self, delta, order: int = 1) -> np.ndarray:
        return _series(self.center, self.cos_coefficients, self.sin_coefficients, delta, int(order))

    @classmethod
    def fit(cls, points, n_harmonics: int, method: FitMethod | str = FitMethod.ARCLENGTH) -> EFD3D:
        """The extended (2.2) (``uniform``, factor 2 restored), Kuhl-Giardina or geometric fit of 3-D points."""
        try:
            method = FitMethod(method)
        except ValueError:
            raise ScenarioError(f"method = {method!r}: expected one of {[m.value for m in FitMethod]}") from None
        P = _check_points(points, 3, n_harmonics)
        center, cc, sc = _fit(P, int(n_harmonics), method)
        efd = cls(center, cc[:, 0], sc[:, 0], cc[:, 1], sc[:, 1], cc[:, 2], sc[:, 2], method=method)
        if method is FitMethod.GEOMETRIC:
            delta = nearest_parameters(efd.center, efd.cos_coefficients, efd.sin_coefficients, P)
        else:
            delta = parameter_values(P, method)
        err = np.linalg.norm(efd.points(delta) - P, axis=1).max()
        return cls(efd.center, efd.A, efd.B, efd.C, efd.D, efd.E, efd.F, method=method, reconstruction_error=float(err))

    def to_dict(self) -> dict:
        return {
            "center": self.center.tolist(),
            **{name: getattr(self, name).tolist() for name in "ABCDEF"},
            "method": None if self.method is None else self.method.value,
            "n_harmonics": self.n_harmonics,
            "reconstruction_error": self.reconstruction_error,
        }

    @classmethod
    def from_dict(cls, d: Mapping, where: str = "efd") -> EFD3D:
        missing = [k for k in ("center", "A", "B", "C", "D", "E", "F") if k not in d]
        if missing:
            raise ScenarioError(f"{where} lacks {missing}: expected keys center, A, B, C, D, E, F")
        return cls(
            d["center"],
            d["A"],
            d["B"],
            d["C"],
            d["D"],
            d["E"],
            d["F"],
            method=d.get("method"),
            reconstruction_error=d.get("reconstruction_error"),
        )

    def planar(self, tol: float = 1e-9) -> PlanarEFD3D:
        """This curve as a :class:`PlanarEFD3D` (exact when the curve is planar).

        Raises
        ------
        ScenarioError
            If the coefficient vectors do not lie in one plane (relative tolerance ``tol``).
        """
        V = np.concatenate([self.cos_coefficients, self.sin_coefficients], axis=0)  # (2n, 3)
        _, s, Vt = np.linalg.svd(V, full_matrices=True)
        if s.size >= 3 and s[2] > tol * s[0]:
            raise ScenarioError(
                f"the 3-D EFD is not planar: its coefficient vectors span 3 dimensions (singular values "
                f"{np.round(s, 6).tolist()}); a planar curve (3.2) needs the third to vanish"
            )
        R = _right_handed(Vt)
        uv = V @ R[:, :2]
        n = self.n_harmonics
        efd2 = EFD(
            [0.0, 0.0],
            uv[:n, 0],
            uv[n:, 0],
            uv[:n, 1],
            uv[n:, 1],
            method=self.method,
            reconstruction_error=self.reconstruction_error,
        )
        if efd2.signed_area < 0:  # keep the curve counter-clockwise about the normal
            R = R @ np.diag([1.0, -1.0, -1.0])
            uv = V @ R[:, :2]
            efd2 = EFD(
                [0.0, 0.0],
                uv[:n, 0],
                uv[n:, 0],
                uv[:n, 1],
                uv[n:, 1],
                method=self.method,
                reconstruction_error=self.reconstruction_error,
            )
        return PlanarEFD3D(efd2, R, self.center)


def _right_handed(Vt: np.ndarray) -> np.ndarray:
    """Columns e1, e2, e3 = rows of Vt, with e3 flipped if needed so that e1 x e2 = e3."""
    R = np.array(Vt, dtype=float).T.copy()
    if np.linalg.det(R) < 0:
        R[:, 2] = -R[:, 2]
    return R


@dataclass(frozen=True, eq=False)
class PlanarEFD3D:
    """A 2-D EFD placed in space by the rigid transform ``T = [[R, p], [0, 1]]`` (3.2).

    Parameters
    ----------
    efd : EFD
        The curve in the plane's coordinates ``(u, v)``.
    R : (3, 3) array_like
        Rotation (orthonormal, det +1); its columns are the plane axes ``e_u, e_v`` and the unit normal ``mu``.
    p : (3,) array_like
        Translation: the world position of the plane origin [m].
    """

    efd: EFD
    R: np.ndarray
    p: np.ndarray

    def __post_init__(self) -> None:
        if not isinstance(self.efd, EFD):
            raise ScenarioError(f"PlanarEFD3D.efd = {self.efd!r}: expected a 2-D EFD")
        R = np.array(self.R, dtype=float)
        if R.shape != (3, 3) or not np.allclose(R.T @ R, np.eye(3), atol=1e-9) or np.linalg.det(R) < 0:
            raise ScenarioError(f"PlanarEFD3D.R = {R.tolist()}: expected a 3x3 rotation matrix (R^T R = I, det 1)")
        R.setflags(write=False)
        object.__setattr__(self, "R", R)
        object.__setattr__(self, "p", _vector(self.p, "p (translation)", 3))

    @classmethod
    def from_transform(cls, efd: EFD, T) -> PlanarEFD3D:
        """From the 4x4 homogeneous matrix ``T`` of (3.2)."""
        T = np.asarray(T, dtype=float)
        if T.shape != (4, 4) or not np.allclose(T[3], [0, 0, 0, 1]):
            raise ScenarioError(f"T = {T.tolist()}: expected a 4x4 homogeneous rigid transform, last row [0 0 0 1]")
        return cls(efd, T[:3, :3], T[:3, 3])

    @property
    def T(self) -> np.ndarray:
        """The 4x4 homogeneous transform of (3.2)."""
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = self.R, self.p
        return T

    @property
    def normal(self) -> np.ndarray:
        """``mu``: unit normal of the plane (the curve runs counter-clockwise about it when its EFD does)."""
        return self.R[:, 2].copy()

    @property
    def n_harmonics(self) -> int:
        return self.efd.n_harmonics

    def points(self, delta) -> np.ndarray:
        """(3.2): ``T [x(delta), y(delta), 0, 1]^T``, shape ``delta.shape + (3,)``."""
        return self.efd.points(delta) @ self.R[:, :2].T + self.p

    def derivative(self, delta, order: int = 1) -> np.ndarray:
        return self.efd.derivative(delta, order) @ self.R[:, :2].T

    def to_plane(self, points) -> np.ndarray:
        """World points (..., 3) to plane coordinates ``(u, v, w)``; ``w`` is the signed distance along ``mu``."""
        return (np.asarray(points, dtype=float) - self.p) @ self.R

    def to_efd3d(self) -> EFD3D:
        """The 3-D descriptors (3.1) of this curve, by identification in (3.2)."""
        E2 = self.R[:, :2]
        center = E2 @ self.efd.center + self.p
        cc = self.efd.cos_coefficients @ E2.T
        sc = self.efd.sin_coefficients @ E2.T
        return EFD3D(
            center,
            cc[:, 0],
            sc[:, 0],
            cc[:, 1],
            sc[:, 1],
            cc[:, 2],
            sc[:, 2],
            method=self.efd.method,
            reconstruction_error=self.efd.reconstruction_error,
        )

    @classmethod
    def fit(
        cls, points, n_harmonics: int, method: FitMethod | str = FitMethod.ARCLENGTH, *, planarity_tol: float = 1e-3
    ) -> PlanarEFD3D:
        """Fit a planar curve to 3-D points: best-fit plane (SVD), then the 2-D fit in the plane.

        Parameters
        ----------
        points : (M, 3) array
        n_harmonics : int
        method : FitMethod
        planarity_tol : float
            Largest allowed distance of a point from the plane, relative to the contour's size.

        Raises
        ------
        ScenarioError
            Bad points, or points farther from their best-fit plane than ``planarity_tol``.
        """
        P = _check_points(points, 3, n_harmonics)
        origin = P.mean(axis=0)
        _, _s, Vt = np.linalg.svd(P - origin, full_matrices=True)
        R = _right_handed(Vt)
        q = (P - origin) @ R
        size = float(np.ptp(q[:, :2], axis=0).max())
        worst = float(np.abs(q[:, 2]).max())
        if not size > 0:
            raise ScenarioError("points: the contour has no extent in any plane")
        if worst > planarity_tol * size:
            raise ScenarioError(
                f"points are not planar: the farthest lies {worst:.3g} from the best-fit plane, more than "
                f"planarity_tol = {planarity_tol:g} times the contour size {size:.3g}; use EFD3D.fit for space curves"
            )
        efd = EFD.fit(q[:, :2], n_harmonics, method, counter_clockwise=False)
        if efd.signed_area < 0:  # flip the plane so the curve runs counter-clockwise about mu
            flip = np.diag([1.0, -1.0, -1.0])
            R = R @ flip
            q = q @ flip
            efd = EFD.fit(q[:, :2], n_harmonics, method, counter_clockwise=False)
        return cls(efd, R, origin)


# ========================================================= time-varying EFDs
_LETTERS_2D = ("A", "B", "C", "D")
_LETTERS_3D = ("A", "B", "C", "D", "E", "F")


@dataclass(frozen=True, eq=False)
class DynamicEFD:
    """Time-varying EFDs (2.3), or (3.1) with ``dim = 3``: every coefficient a function of ``t``.

    Parameters
    ----------
    coefficients : ExpressionVector
        Over the single symbol ``t``, in the order ``center (dim), A (n_h), B, C, D (, E, F)``.
    n_harmonics : int
    dim : {2, 3}

    Build it with :meth:`from_strings`.  ``d/dt`` is exact (symbolic, from
    :meth:`formationkit.expressions.ExpressionVector.diff`), as the UAV-UGV
    controllers need the time derivative of the offsets (2.4).
    """

    coefficients: ExpressionVector
    n_harmonics: int
    dim: int = 2
    _dt: ExpressionVector | None = field(default=None, repr=False)
    _dt2: ExpressionVector | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        if self.dim not in (2, 3):
            raise ScenarioError(f"DynamicEFD dim = {self.dim!r}: expected 2 or 3")
        if self.n_harmonics < 1:
            raise ScenarioError(f"DynamicEFD n_harmonics = {self.n_harmonics!r}: expected >= 1")
        expected = self.dim + 2 * self.dim * self.n_harmonics
        if len(self.coefficients) != expected:
            raise ScenarioError(
                f"DynamicEFD has {len(self.coefficients)} coefficient expressions: expected {expected} "
                f"(centre {self.dim} + {2 * self.dim} x {self.n_harmonics} harmonics)"
            )
        if tuple(self.coefficients.symbols) != ("t",):
            raise ScenarioError(f"DynamicEFD coefficients use symbols {self.coefficients.symbols}: expected ('t',)")
        object.__setattr__(self, "_dt", self.coefficients.diff("t"))
        object.__setattr__(self, "_dt2", self._dt.diff("t"))

    @classmethod
    def from_strings(
        cls, center: Sequence, where: str = "shape", base: EFD | EFD3D | None = None, **coefficients
    ) -> DynamicEFD:
        """Parse coefficient expressions of ``t``.

        Parameters
        ----------
        center : sequence of str or number
            ``[a0(t), c0(t)]`` or ``[a0(t), c0(t), e0(t)]``.
        where : str
            Scenario key, for error messages.
        base : EFD or EFD3D, optional
            A constant shape that the expressions may refer to: in the expression
            of ``B`` the symbol ``B`` (or ``B1``, the thesis's name for the vector
            of task 1) stands for the base value of the same harmonic, so
            ``B = "B1 - 3*sin(0.05*pi*t)"`` is the thesis's ``B_2(t)``.
            A coefficient left out is taken from ``base``.
        A, B, C, D (, E, F) : str, number or sequence of them
            One expression per harmonic, or a single one used for every harmonic.

        Raises
        ------
        ScenarioError
            Bad expression (unknown symbol, syntax), wrong lengths, missing coefficient.
        """
        dim = len(center)
        if dim not in (2, 3):
            raise ScenarioError(f"{where}.center = {list(center)!r}: expected 2 or 3 expressions")
        letters = _LETTERS_2D if dim == 2 else _LETTERS_3D
        unknown = sorted(set(coefficients) - set(letters))
        if unknown:
            raise ScenarioError(f"{where} has unknown coefficient(s) {unknown}: expected {list(letters)}")
        if base is not None and (isinstance(base, EFD3D) != (dim == 3)):
            raise ScenarioError(
                f"{where}: base EFD is {'3' if isinstance(base, EFD3D) else '2'}-D but center has {dim} entries"
            )
        n = base.n_harmonics if base is not None else None
        for name in letters:
            value = coefficients.get(name)
            if value is not None and not isinstance(value, (str, int, float)):
                n_here = len(value)
                if n is not None and n_here != n:
                    raise ScenarioError(f"{where}.{name} has {n_here} entries: expected {n} (one per harmonic)")
                n = n_here
        if n is None:
            raise ScenarioError(f"{where}: give the coefficients as lists (one per harmonic) or a base EFD")
        exprs = [parse(c, allowed=("t",), where=f"{where}.center[{i}]") for i, c in enumerate(center)]
        for name in letters:
            value = coefficients.get(name)
            if value is None:
                if base is None:
                    raise ScenarioError(f"{where} lacks coefficient {name}: give it or a base EFD")
                exprs.extend(sympy.Float(float(v)) for v in getattr(base, name))
                continue
            texts = [value] * n if isinstance(value, (str, int, float)) else list(value)
            allowed = ("t", name, f"{name}1") if base is not None else ("t",)
            for k, text in enumerate(texts):
                e = parse(text, allowed=allowed, where=f"{where}.{name}[{k}]")
                if base is not None:
                    b = float(getattr(base, name)[k])
                    e = e.subs({sympy.Symbol(name, real=True): b, sympy.Symbol(f"{name}1", real=True): b})
                exprs.append(e)
        return cls(ExpressionVector(tuple(exprs), ("t",)), int(n), dim)

    def _split(self, values: np.ndarray):
        d, n = self.dim, self.n_harmonics
        center = values[:d]
        blocks = [values[d + i * n : d + (i + 1) * n] for i in range(2 * d)]
        cos_c = np.stack(blocks[0::2], axis=1)
        sin_c = np.stack(blocks[1::2], axis=1)
        return center, cos_c, sin_c

    def at(self, t: float) -> EFD | EFD3D:
        """The (constant) EFD at time ``t``."""
        values = np.asarray(self.coefficients(float(t)), dtype=float)
        center, cc, sc = self._split(values)
        if self.dim == 2:
            return EFD(center, cc[:, 0], sc[:, 0], cc[:, 1], sc[:, 1])
        return EFD3D(center, cc[:, 0], sc[:, 0], cc[:, 1], sc[:, 1], cc[:, 2], sc[:, 2])

    def coefficients_dt(self, t: float) -> np.ndarray:
        """Exact ``d/dt`` of all coefficients at ``t``, in the order of :attr:`coefficients`."""
        return np.asarray(self._dt(float(t)), dtype=float)

    def points(self, delta, t: float, order_delta: int = 0) -> np.ndarray:
        """(2.3) at parameter(s) ``delta`` and time ``t``; ``order_delta`` differentiates in delta."""
        center, cc, sc = self._split(np.asarray(self.coefficients(float(t)), dtype=float))
        return _series(center, cc, sc, delta, int(order_delta))

    def velocity(self, delta, t: float) -> np.ndarray:
        """``d/dt`` of the curve point at fixed ``delta`` (exact): shape ``delta.shape + (dim,)``."""
        center, cc, sc = self._split(self.coefficients_dt(t))
        return _series(center, cc, sc, delta, 0)

    def offsets(self, delta, t: float) -> np.ndarray:
        """``EFDs(t)`` of (2.4): the point minus the centre."""
        center, cc, sc = self._split(np.asarray(self.coefficients(float(t)), dtype=float))
        return _series(np.zeros_like(center), cc, sc, delta, 0)

    def offsets_dt(self, delta, t: float) -> np.ndarray:
        """Exact ``d/dt`` of :meth:`offsets`."""
        _, cc, sc = self._split(self.coefficients_dt(t))
        return _series(np.zeros(self.dim), cc, sc, delta, 0)

    def offsets_dt2(self, delta, t: float) -> np.ndarray:
        """Exact ``d^2/dt^2`` of :meth:`offsets` (the ``o''`` of (2.27))."""
        _, cc, sc = self._split(np.asarray(self._dt2(float(t)), dtype=float))
        return _series(np.zeros(self.dim), cc, sc, delta, 0)
