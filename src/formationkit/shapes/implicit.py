"""Implicit polynomial functions (IPFs) of EFD curves: (2.5) and (3.3).

A curve with ``n_h`` harmonics (2.1) is algebraic of degree at most
``d = 2 n_h`` (a line meets it where a trigonometric polynomial of degree
``n_h`` vanishes: at most ``2 n_h`` points).  :func:`implicitize` returns the
polynomial ``H`` of degree ``d`` whose zero set contains the whole curve,
normalized so that ``H < 0`` inside, ``H > 0`` outside and the mean of
``||grad H||`` over the curve (per unit arc length) is 1.

Method, and why
---------------
``H(x(delta), y(delta))`` is a trigonometric polynomial of degree ``d n_h =
2 n_h^2`` in ``delta``; it vanishes identically iff it vanishes at more than
``4 n_h^2`` equally spaced ``delta``.  So the coefficients of ``H`` span the
null space of the matrix of basis polynomials evaluated at
``M > max(4 n_h^2, #basis)`` (we take several times more) equally spaced curve points;
this is *exact* implicitization (not a least-squares fit): the null space is
the ideal of the curve in degree ``d``, one-dimensional for a generic curve.
The null vector is the right singular vector of the smallest singular value;
the result is accepted only if that value is ~0 relative to the largest and
well separated from the next (otherwise the degree is lowered to the smallest
one with a one-dimensional null space, e.g. for a curve whose true degree is
below ``2 n_h``; if none exists, :class:`ScenarioError`).

Conditioning decides whether ``n_h = 6`` (degree 12, 91 coefficients) can
reach ``|H| < 1e-9`` on the curve: monomials ``x^i y^j`` of world coordinates
are hopeless (the thesis's shape sits at (10, 20): ``x^12 ~ 1e12``).  So
coordinates are first centred and scaled, ``u = (x - x_c) / s``, to the box
``[-1, 1]^2``, and the basis is the tensor Chebyshev basis ``T_i(u) T_j(v)``,
``i + j <= d``, which spans the same polynomials as the monomials but is well
conditioned on the box.  ``H`` is kept and evaluated in that basis (Clenshaw
is not needed: ``T_i`` and ``T_i'`` follow from their three-term recurrences,
so ``H`` and its gradient come out of one pass over a precomputed basis,
vectorized).  The world-coordinate monomial coefficients ``a_ij`` of (2.5),
for export (``shape.json``), are obtained exactly from the Chebyshev ones by
the change of basis ``T -> power`` and the binomial expansion of the affine
change of variables (floating point, no fitting); evaluating that expanded
form is itself ill-conditioned for high degrees far from the origin, which is
why the object evaluates the scaled form.  A resultant (Sylvester determinant
after ``z = e^{i delta}``) would also be exact but needs symbolic or
polynomial-matrix determinants of size ``4 n_h``; the null-space route gives
the same polynomial with plain dense linear algebra.

Sign: ``H`` is flipped so that ``grad H`` points outward on the curve (the
arc-length mean of ``grad H . n_out`` is positive), which for a simple closed
curve and a regular ``H`` means ``H < 0`` just inside; the tests check it at
interior points found by the winding number.  Scale: divided by the
arc-length mean of ``||grad H||`` on the curve.

Extraneous branches
-------------------
The zero set of ``H`` may contain more than the curve (other real branches of
the same algebraic curve, e.g. from self-overlapping parts of the
complexified curve).  A controller descending ``|H|`` would stop there.
:func:`extraneous_branches` samples ``H`` on a grid around the curve and
returns grid points where ``H`` changes sign farther than a tolerance from
the curve; :func:`implicitize` warns (:class:`ExtraneousBranchWarning`) when
there are any.  They are reported, not removed.

Acnodes (isolated real zeros)
-----------------------------
``H`` may also vanish at isolated real points off the curve, where
``grad H = 0`` too and ``H`` has a local extremum 0 (acnodes).  The exact
quartic of a generic 2-harmonic curve is rational (genus 0), so it has 3
double points counting complex ones and those at infinity; a real one off a
simple closed curve is an acnode.  They attract the deployment flow (2.22),
``dp/dt = -lambda H grad H / ||grad H||^2``, and a sign test cannot see them.
:func:`critical_points` finds the real critical points of ``H`` in a wide box
(damped Newton on ``grad H = 0`` from a grid of starts, vectorized) and
:func:`acnodes` keeps the local extrema where ``H`` vanishes, off the curve,
with their distance to it.  ``implicitize(..., check_acnodes=True)`` warns
(:class:`AcnodeWarning`) with each position and distance.  The chapter-2
shape has one, at (-3.6319, -41.7895), 55.5 m from the curve (its other two
double points are a complex-conjugate pair); ``tests/test_acnodes.py`` checks
it against an exact resultant and against the parametrization (a real point
``x(a + ib)`` with ``b != 0`` is reached by the conjugate parameters too).

The IPF printed in section 2.7
------------------------------
For the chapter-2 shape (centre (10, 20), A = [7, 0.5], B = [3, 0],
C = [1, 0.2], D = [7, 1]) the thesis prints a quartic ``H``.  Scaled so that
its ``x^4`` coefficient is the printed ``1e-3``, the polynomial computed here
is ``1e-3 x^4 - 3.846e-4 x^3 y - 8.89e-3 x^3 + 5.18e-4 x^2 y^2 - 0.0259 x^2 y
+ 0.390 x^2 - 9.25e-5 x y^3 + 3.79e-3 x y^2 - 0.105 x y - 0.569 x
+ 5.78e-5 y^4 + 2.54e-3 y^3 - 0.0351 y^2 - 1.784 y + 27.31``: the printed
coefficients are these, rounded (``-1/2600 = -3.846e-4`` exactly), except
that the ``y^4`` term is missing and ``y^2`` reads ``-0.04``.  The printed
polynomial does *not* vanish on the curve: it is negative all along it
(from -39.6 to -2.3; normalized by its mean gradient on the curve, from
-10.6 to -0.61), so its zero set misses the curve entirely, while the
polynomial computed here vanishes there to ~1e-14.  (The dropped
``5.78e-5 y^4`` alone is ~9 at y = 20.)  ``tests/test_implicit.py`` checks
these numbers.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.polynomial import chebyshev as npcheb

from ..errors import ScenarioError
from .double_points import acnode_bound, parametric_acnodes
from .efd import EFD

__all__ = [
    "ImplicitPolynomial",
    "PlanarImplicit3D",
    "ExtraneousBranchWarning",
    "implicitize",
    "extraneous_branches",
    "curve_residual",
    "CriticalPoint",
    "AcnodeWarning",
    "critical_points",
    "acnodes",
    "acnode_search_bound",
    "warn_acnodes",
]

_CHUNK = 1 << 15


class ExtraneousBranchWarning(UserWarning):
    """The zero set of H has branches away from the curve (a controller descending H may stop there)."""


class AcnodeWarning(UserWarning):
    """H has isolated real zeros (acnodes) off the curve: the deployment flow (2.22) can converge to them."""


def _cheb_basis(u: np.ndarray, d: int, with_derivative: bool):
    """T_0..T_d at u (shape (d+1,) + u.shape), and T_k' if asked, by the three-term recurrences."""
    T = np.empty((d + 1,) + u.shape)
    T[0] = 1.0
    if d >= 1:
        T[1] = u
    for k in range(1, d):
        T[k + 1] = 2.0 * u * T[k] - T[k - 1]
    if not with_derivative:
        return T, None
    dT = np.empty_like(T)
    dT[0] = 0.0
    if d >= 1:
        dT[1] = 1.0
    for k in range(1, d):
        dT[k + 1] = 2.0 * T[k] + 2.0 * u * dT[k] - dT[k - 1]
    return T, dT


def _cheb_basis2(u: np.ndarray, d: int):
    """T_k, T_k' and T_k'' at u (each shape (d+1,) + u.shape): differentiate the recurrence twice."""
    T, dT = _cheb_basis(u, d, True)
    d2T = np.zeros_like(T)
    for k in range(1, d):
        d2T[k + 1] = 4.0 * dT[k] + 2.0 * u * d2T[k] - d2T[k - 1]
    return T, dT, d2T


def _cheb_to_power(d: int) -> np.ndarray:
    """(d+1, d+1) matrix P with power coefficients = P @ Chebyshev coefficients (exact integers)."""
    P = np.zeros((d + 1, d + 1))
    for i in range(d + 1):
        e = np.zeros(i + 1)
        e[i] = 1.0
        P[: i + 1, i] = npcheb.cheb2poly(e)
    return P


def _mul_linear(P: np.ndarray, form: np.ndarray) -> np.ndarray:
    """Multiply the dense polynomial P (coefficient array over n variables) by ``form[0] + sum form[k+1] x_k``."""
    out = form[0] * P
    for axis in range(P.ndim):
        if form[axis + 1] != 0.0:
            shifted = np.zeros_like(P)
            idx_to = [slice(None)] * P.ndim
            idx_from = [slice(None)] * P.ndim
            idx_to[axis] = slice(1, None)
            idx_from[axis] = slice(None, -1)
            shifted[tuple(idx_to)] = P[tuple(idx_from)]
            out = out + form[axis + 1] * shifted
    return out


def _compose(p: np.ndarray, forms: Sequence[np.ndarray], nvar: int) -> np.ndarray:
    """``sum p[i, j] u^i v^j`` with u, v linear forms in nvar variables, as a dense array (d+1,)*nvar.

    Horner in u outside, Horner in v inside; every step multiplies by a linear form (exact expansion).
    """
    d = p.shape[0] - 1
    shape = (d + 1,) * nvar
    fu, fv = (np.asarray(f, dtype=float) for f in forms)

    def const(c):
        out = np.zeros(shape)
        out[(0,) * nvar] = c
        return out

    result = np.zeros(shape)
    for i in range(d, -1, -1):
        q = np.zeros(shape)
        for j in range(d - i, -1, -1):
            q = _mul_linear(q, fv) + const(p[i, j])
        result = _mul_linear(result, fu) + q
    return result


@dataclass(frozen=True, eq=False)
class ImplicitPolynomial:
    """``H(x, y) = sum_{i+j <= d} c_ij T_i(u) T_j(v)``, ``u = (x - x_c)/s``, ``v = (y - y_c)/s`` (2.5).

    Parameters
    ----------
    chebyshev : (d+1, d+1) array
        Coefficients ``c_ij`` of ``T_i(u) T_j(v)``; entries with ``i + j > d`` must be 0.
    center : (2,) array
        ``(x_c, y_c)`` of the scaling [m].
    scale : float
        ``s`` [m].
    curve_residual : float or None
        Max ``|H|`` found on the curve when implicitized (a check of exactness).

    Use :meth:`value`, :meth:`gradient`, :meth:`value_and_gradient` on arrays of
    points and :meth:`terms` for the world-coordinate monomials ``a_ij x^i y^j``.
    """

    chebyshev: np.ndarray
    center: np.ndarray
    scale: float
    curve_residual: float | None = None

    def __post_init__(self) -> None:
        c = np.array(self.chebyshev, dtype=float)
        if c.ndim != 2 or c.shape[0] != c.shape[1] or c.shape[0] < 1:
            raise ScenarioError(f"implicit chebyshev coefficients have shape {c.shape}: expected (d+1, d+1)")
        d = c.shape[0] - 1
        i, j = np.indices(c.shape)
        if np.any(c[i + j > d] != 0):
            raise ScenarioError(f"implicit coefficients with i + j > degree {d} must be zero")
        if not np.all(np.isfinite(c)):
            raise ScenarioError("implicit coefficients contain NaN or infinity")
        c.setflags(write=False)
        object.__setattr__(self, "chebyshev", c)
        object.__setattr__(self, "_cT", np.ascontiguousarray(c.T))  # the compiled evaluation's layout
        center = np.array(self.center, dtype=float).reshape(-1)
        if center.shape != (2,) or not np.all(np.isfinite(center)):
            raise ScenarioError(f"implicit center = {center.tolist()}: expected two finite numbers")
        center.setflags(write=False)
        object.__setattr__(self, "center", center)
        if not (np.isfinite(self.scale) and self.scale > 0):
            raise ScenarioError(f"implicit scale = {self.scale!r}: expected a positive number")
        object.__setattr__(self, "scale", float(self.scale))

    @property
    def degree(self) -> int:
        return self.chebyshev.shape[0] - 1

    # ------------------------------------------------------------- evaluation
    def value_and_gradient(self, x, y) -> tuple[np.ndarray, np.ndarray]:
        """``H`` and ``grad H = (dH/dx, dH/dy)`` in one pass.

        Parameters
        ----------
        x, y : array_like, broadcastable
            World coordinates [m].

        Returns
        -------
        H : array, broadcast shape
        grad : array, broadcast shape + (2,)
        """
        from .implicit_kernel import value_and_gradient  # numba, loaded on first use

        x, y = np.broadcast_arrays(np.asarray(x, dtype=float), np.asarray(y, dtype=float))
        shape = x.shape
        H = np.empty(x.size)
        G = np.empty((x.size, 2))
        value_and_gradient(
            self._cT, float(self.center[0]), float(self.center[1]), self.scale, x.reshape(-1), y.reshape(-1), H, G
        )
        return H.reshape(shape), G.reshape(shape + (2,))

    def value(self, x, y) -> np.ndarray:
        """``H(x, y)`` at broadcastable arrays of world coordinates."""
        x, y = np.broadcast_arrays(np.asarray(x, dtype=float), np.asarray(y, dtype=float))
        shape = x.shape
        u = ((x - self.center[0]) / self.scale).reshape(-1)
        v = ((y - self.center[1]) / self.scale).reshape(-1)
        H = np.empty(u.size)
        cT = self.chebyshev.T
        for s in range(0, u.size, _CHUNK):
            sl = slice(s, s + _CHUNK)
            Tu, _ = _cheb_basis(u[sl], self.degree, False)
            Tv, _ = _cheb_basis(v[sl], self.degree, False)
            H[sl] = np.einsum("jn,jn->n", cT @ Tu, Tv)
        return H.reshape(shape)

    def gradient(self, x, y) -> np.ndarray:
        """``grad H`` at broadcastable arrays: shape ``broadcast + (2,)``."""
        return self.value_and_gradient(x, y)[1]

    def _scaled_derivatives(self, u: np.ndarray, v: np.ndarray):
        """At flat arrays of *scaled* coordinates: ``H``, ``(H_u, H_v)`` (n, 2), the Hessian in u, v (n, 2, 2)
        and ``sum |c_ij T_i(u) T_j(v)|`` (the magnitude of the terms that cancel where ``H`` is ~0)."""
        n = u.size
        H = np.empty(n)
        G = np.empty((n, 2))
        K = np.empty((n, 2, 2))
        mag = np.empty(n)
        c = self.chebyshev
        cT = c.T
        d = self.degree
        for s in range(0, n, _CHUNK):
            sl = slice(s, s + _CHUNK)
            Tu, dTu, d2Tu = _cheb_basis2(u[sl], d)
            Tv, dTv, d2Tv = _cheb_basis2(v[sl], d)
            W, Wu, Wuu = cT @ Tu, cT @ dTu, cT @ d2Tu
            H[sl] = np.einsum("jn,jn->n", W, Tv)
            G[sl, 0] = np.einsum("jn,jn->n", Wu, Tv)
            G[sl, 1] = np.einsum("jn,jn->n", W, dTv)
            K[sl, 0, 0] = np.einsum("jn,jn->n", Wuu, Tv)
            K[sl, 0, 1] = K[sl, 1, 0] = np.einsum("jn,jn->n", Wu, dTv)
            K[sl, 1, 1] = np.einsum("jn,jn->n", W, d2Tv)
            mag[sl] = np.einsum("jn,jn->n", np.abs(cT) @ np.abs(Tu), np.abs(Tv))
        return H, G, K, mag

    def value_gradient_hessian(self, x, y) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``H``, ``grad H`` and the Hessian of ``H`` in one pass (world coordinates).

        Parameters
        ----------
        x, y : array_like, broadcastable
            World coordinates [m].

        Returns
        -------
        H : array, broadcast shape
        grad : array, broadcast shape + (2,)
            ``(dH/dx, dH/dy)`` [1/m times the unit of H].
        hessian : array, broadcast shape + (2, 2)
            ``[[H_xx, H_xy], [H_xy, H_yy]]`` (symmetric).
        """
        x, y = np.broadcast_arrays(np.asarray(x, dtype=float), np.asarray(y, dtype=float))
        shape = x.shape
        u = ((x - self.center[0]) / self.scale).reshape(-1)
        v = ((y - self.center[1]) / self.scale).reshape(-1)
        H, G, K, _ = self._scaled_derivatives(u, v)
        return H.reshape(shape), (G / self.scale).reshape(shape + (2,)), (K / self.scale**2).reshape(shape + (2, 2))

    def hessian(self, x, y) -> np.ndarray:
        """Hessian of ``H`` at broadcastable arrays: shape ``broadcast + (2, 2)``."""
        return self.value_gradient_hessian(x, y)[2]

    def __call__(self, x, y) -> np.ndarray:
        return self.value(x, y)

    # ----------------------------------------------------------------- export
    def scaled_monomials(self) -> np.ndarray:
        """(d+1, d+1) power coefficients ``p_ij`` of ``u^i v^j`` (scaled coordinates)."""
        P = _cheb_to_power(self.degree)
        return P @ self.chebyshev @ P.T

    def monomial_coefficients(self) -> np.ndarray:
        """(d+1, d+1) array ``a[i, j]`` of ``x^i y^j`` in world coordinates (exact expansion)."""
        return self._world()

    def _world(self) -> np.ndarray:
        s, (xc, yc) = self.scale, self.center
        d = self.degree

        # u^a = sum_m binom(a, m) x^m (-xc)^(a-m) / s^a : L[m, a]
        def lift(c0: float) -> np.ndarray:
            L = np.zeros((d + 1, d + 1))
            for a in range(d + 1):
                for m in range(a + 1):
                    L[m, a] = math.comb(a, m) * (-c0) ** (a - m) / s**a
            return L

        Lx, Ly = lift(xc), lift(yc)
        W = Lx @ self.scaled_monomials() @ Ly.T
        i, j = np.indices(W.shape)
        W[i + j > d] = 0.0
        return W

    def terms(self, atol: float = 0.0) -> list[dict]:
        """``[{i, j, coefficient}]`` of ``a_ij x^i y^j`` in world coordinates (for ``shape.json``)."""
        W = self._world()
        d = self.degree
        return [
            {"i": int(i), "j": int(j), "coefficient": float(W[i, j])}
            for i in range(d + 1)
            for j in range(d + 1 - i)
            if abs(W[i, j]) > atol
        ]

    def to_dict(self) -> dict:
        """The ``implicit`` object of ``shape.json``."""
        return {"degree": self.degree, "terms": self.terms()}

    @classmethod
    def from_terms(
        cls,
        terms: Sequence[Mapping],
        degree: int | None = None,
        *,
        center=(0.0, 0.0),
        scale: float = 1.0,
        where: str = "implicit.terms",
    ) -> ImplicitPolynomial:
        """Build from world monomials ``[{i, j, coefficient}]``; ``center, scale`` set the internal scaling.

        Pick ``center, scale`` near the curve (its centre and radius) for accurate evaluation.
        """
        rows = []
        for n, t in enumerate(terms):
            try:
                i, j, c = int(t["i"]), int(t["j"]), float(t["coefficient"])
            except (KeyError, TypeError, ValueError):
                raise ScenarioError(
                    f"{where}[{n}] = {t!r}: expected {{i, j, coefficient}} with integers i, j and a number"
                ) from None
            if i < 0 or j < 0 or not np.isfinite(c):
                raise ScenarioError(f"{where}[{n}] = {t!r}: expected i, j >= 0 and a finite coefficient")
            rows.append((i, j, c))
        d = max([i + j for i, j, _ in rows] + [0]) if degree is None else int(degree)
        W = np.zeros((d + 1, d + 1))
        for i, j, c in rows:
            if i + j > d:
                raise ScenarioError(f"{where}: term x^{i} y^{j} exceeds degree {d}")
            W[i, j] += c
        s = float(scale)
        xc, yc = (float(v) for v in center)
        # x = xc + s u, y = yc + s v: compose the world polynomial with these forms
        p = _compose(W, [np.array([xc, s, 0.0]), np.array([yc, 0.0, s])], 2)
        Q = np.linalg.inv(_cheb_to_power(d))  # power -> Chebyshev (exact, triangular)
        c = Q @ p @ Q.T
        i, j = np.indices(c.shape)
        c[i + j > d] = 0.0
        return cls(c, (xc, yc), s)


def _curve_samples(efd: EFD, M: int):
    delta = 2.0 * np.pi * np.arange(M) / M
    return delta, efd.points(delta), efd.derivative(delta, 1)


def _effective_harmonics(efd: EFD) -> EFD:
    """Drop trailing harmonics that are all zero (relative to the curve size)."""
    mags = np.abs(np.stack([efd.A, efd.B, efd.C, efd.D], axis=1)).max(axis=1)
    size = mags.max()
    if not size > 0:
        raise ScenarioError("the EFD has all harmonic coefficients zero: the curve is a point, it has no implicit form")
    keep = np.flatnonzero(mags > 1e-14 * size)
    n = int(keep[-1]) + 1
    return EFD(efd.center, efd.A[:n], efd.B[:n], efd.C[:n], efd.D[:n])


def _basis_matrix(Tu, Tv, d: int):
    cols = [(i, j) for i in range(d + 1) for j in range(d + 1 - i)]
    return cols, np.stack([Tu[i] * Tv[j] for i, j in cols], axis=1)


def _unpack(cols, h, d: int) -> np.ndarray:
    c = np.zeros((d + 1, d + 1))
    for (i, j), value in zip(cols, h):
        c[i, j] = value
    return c


def _null_space(Tu, Tv, d: int, null_tol: float):
    """Right singular vectors of the column-normalized degree-d basis matrix with sigma <= null_tol sigma_max."""
    cols, Mtx = _basis_matrix(Tu, Tv, d)
    norms = np.linalg.norm(Mtx, axis=0)
    _, s, Vt = np.linalg.svd(Mtx / norms, full_matrices=False)
    k = int(np.sum(s <= null_tol * s[0]))
    return cols, norms, s, Vt[s.size - k :].T if k else np.zeros((len(cols), 0))


def _distance_like_member(efd: EFD, P, dP, speed, center, scale, cols, norms, N, d: int) -> np.ndarray:
    """The member of the (numerical) null space N closest to the signed distance at offset points.

    Offsets ``P +- eps n_out`` for eps = 2 % and 5 % of the curve size, kept only where the
    nearest curve point is still about eps away (so they are truly inside/outside); the
    targets are -eps / +eps (the "3L" idea of Blane et al. 2000, but constrained to
    polynomials that vanish on the curve, so exactness is kept).
    """
    from scipy.spatial import cKDTree

    n_out = np.sign(efd.signed_area) * np.stack([dP[:, 1], -dP[:, 0]], axis=1) / speed[:, None]
    size = 2.0 * scale
    tree = cKDTree(P)
    pts, target = [], []
    for frac in (0.02, 0.05):
        eps = frac * size
        for sgn in (-1.0, 1.0):
            Q = P + sgn * eps * n_out
            dist, _ = tree.query(Q)
            keep = dist > 0.9 * eps
            pts.append(Q[keep])
            target.append(np.full(int(keep.sum()), sgn * eps))
    Q = np.concatenate(pts)
    t = np.concatenate(target)
    u, v = (Q - center).T / scale
    Tu, _ = _cheb_basis(u, d, False)
    Tv, _ = _cheb_basis(v, d, False)
    B = np.stack([Tu[i] * Tv[j] for i, j in cols], axis=1) / norms
    a, *_ = np.linalg.lstsq(B @ N, t, rcond=None)
    return _unpack(cols, (N @ a) / norms, d)


def implicitize(
    efd: EFD,
    *,
    check_branches: bool = True,
    null_tol: float = 1e-12,
    samples: int | None = None,
    check_acnodes: bool = False,
) -> ImplicitPolynomial:
    """The implicit polynomial ``H`` of degree ``2 n_h`` of an EFD curve, normalized (see module docstring).

    Parameters
    ----------
    efd : EFD
    check_branches : bool
        Look for extraneous zero-set branches on a grid and warn (:class:`ExtraneousBranchWarning`).
    null_tol : float
        Smallest singular value, relative to the largest, accepted as zero.
    samples : int, optional
        Number of curve points in the monomial matrix (default: enough for exactness, several times the
        number of coefficients).
    check_acnodes : bool
        Also look for isolated real zeros of ``H`` off the curve (:func:`acnodes`, default options) and warn
        (:class:`AcnodeWarning`) for each.  Off by default (it costs a Newton search, ~10-200 ms).

    Returns
    -------
    ImplicitPolynomial
        ``H = 0`` on the curve, ``H < 0`` inside, mean ``||grad H||`` = 1 on the curve.

    Raises
    ------
    ScenarioError
        If no polynomial of degree <= 2 n_h has a one-dimensional null space (degenerate curve).

    Examples
    --------
    >>> H = implicitize(EFD([1.0, 2.0], [3.0], [0.0], [0.0], [3.0]))   # circle of radius 3
    >>> round(float(H.value(1.0, 2.0)), 12)                          # -R^2 / (2R)
    -1.5
    """
    if not isinstance(efd, EFD):
        raise ScenarioError(f"implicitize needs a 2-D EFD, got {type(efd).__name__}")
    work = _effective_harmonics(efd)
    n = work.n_harmonics
    d_max = 2 * n
    n_basis = (d_max + 1) * (d_max + 2) // 2
    M = int(samples) if samples is not None else max(6 * n_basis, 8 * n * n + 16, 64)
    delta, P, dP = _curve_samples(work, M)
    lo, hi = P.min(axis=0), P.max(axis=0)
    center = 0.5 * (lo + hi)
    scale = 0.5 * float((hi - lo).max())
    if not scale > 0:
        raise ScenarioError("the EFD curve has no extent: it has no implicit form")
    u, v = (P - center).T / scale
    Tu, _dTu = _cheb_basis(u, d_max, True)
    Tv, _dTv = _cheb_basis(v, d_max, True)
    speed = np.linalg.norm(dP, axis=1)
    cols, norms, s, N = _null_space(Tu, Tv, d_max, null_tol)
    if N.shape[1] == 1:
        c = _unpack(cols, N[:, 0] / norms, d_max)
    elif N.shape[1] > 1:
        # Several polynomials of degree 2 n_h vanish on the curve.  If the curve has a lower degree
        # exactly (e.g. traversed twice), take its minimal polynomial; otherwise the curve is close to
        # a lower-degree one and the null space is numerically wide (all its members vanish on the
        # curve to rounding): take the member closest to a signed distance near the curve.
        c = None
        for d in range(1, d_max):
            cols_d, norms_d, s_d, N_d = _null_space(Tu, Tv, d, 1e-14)
            if N_d.shape[1] == 1 and (s_d.size < 2 or s_d[-2] > 1e-8 * s_d[0]):
                c = np.zeros((d_max + 1, d_max + 1))
                c[: d + 1, : d + 1] = _unpack(cols_d, N_d[:, 0] / norms_d, d)
                break
        if c is None:
            c = _distance_like_member(work, P, dP, speed, center, scale, cols, norms, N, d_max)
    else:
        raise ScenarioError(
            f"implicitization failed: no polynomial of degree <= {d_max} vanishes on this curve "
            f"(smallest singular value {s[-1]:.3g} relative to {s[0]:.3g}, above null_tol = {null_tol:g}); "
            "the EFD may be too large in dynamic range, try fewer harmonics"
        )
    H = ImplicitPolynomial(c, center, scale)
    _, G = H.value_and_gradient(P[:, 0], P[:, 1])
    outward = np.sign(work.signed_area) * np.stack([dP[:, 1], -dP[:, 0]], axis=1)  # |outward| = speed
    flux = np.einsum("ni,ni->n", G, outward).sum()
    mean_grad = float((np.linalg.norm(G, axis=1) * speed).sum() / speed.sum())
    if not mean_grad > 0:
        raise ScenarioError("implicitization failed: grad H vanishes on the whole curve (singular curve)")
    factor = (1.0 if flux >= 0 else -1.0) / mean_grad
    # residual on points between the ones used (exactness check)
    delta_mid = delta + np.pi / M
    Pm = work.points(delta_mid)
    H = ImplicitPolynomial(c * factor, center, scale)
    residual = float(np.abs(H.value(Pm[:, 0], Pm[:, 1])).max())
    H = ImplicitPolynomial(c * factor, center, scale, curve_residual=residual)
    if check_branches:
        extra = extraneous_branches(H, efd)
        if extra.shape[0]:
            warnings.warn(
                f"the zero set of the implicit polynomial (degree {H.degree}) has {extra.shape[0]} grid point(s) "
                f"with a sign change farther than 3 grid cells from the curve, e.g. at "
                f"{np.round(extra[0], 4).tolist()}: a controller descending H may stop on these extraneous "
                "branches; fewer harmonics or a smoother contour usually removes them",
                ExtraneousBranchWarning,
                stacklevel=2,
            )
    if check_acnodes:
        warn_acnodes(acnodes(H, efd), stacklevel=2)
    return H


def curve_residual(H: ImplicitPolynomial, efd: EFD, n_points: int = 10_000) -> float:
    """Max ``|H|`` over ``n_points`` equally spaced points of the curve."""
    P = efd.points(2.0 * np.pi * np.arange(n_points) / n_points)
    return float(np.abs(H.value(P[:, 0], P[:, 1])).max())


def extraneous_branches(
    H: ImplicitPolynomial, efd: EFD, *, grid: int = 160, margin: float = 0.5, tol_cells: float = 3.0
) -> np.ndarray:
    """Grid points near which ``H`` changes sign although they are far from the curve.

    Parameters
    ----------
    H : ImplicitPolynomial
    efd : EFD
        The curve.
    grid : int
        Grid points per side, on the curve's bounding box enlarged by ``margin`` times its size on each side.
    margin : float
    tol_cells : float
        Distance to the curve, in grid cells, beyond which a sign change is extraneous.

    Returns
    -------
    (K, 2) array
        Midpoints of grid edges with a sign change farther than ``tol_cells`` cells from the curve.
    """
    from scipy.spatial import cKDTree

    m = max(2000, 40 * efd.n_harmonics * grid // 10)
    C = efd.points(2.0 * np.pi * np.arange(m) / m)
    lo, hi = C.min(axis=0), C.max(axis=0)
    size = float((hi - lo).max())
    lo, hi = lo - margin * size, hi + margin * size
    xs = np.linspace(lo[0], hi[0], grid)
    ys = np.linspace(lo[1], hi[1], grid)
    X, Y = np.meshgrid(xs, ys, indexing="xy")
    S = np.sign(H.value(X, Y))
    mids = []
    hx = (S[:, 1:] * S[:, :-1]) < 0
    mids.append(np.stack([0.5 * (X[:, 1:] + X[:, :-1])[hx], Y[:, 1:][hx]], axis=1))
    hy = (S[1:, :] * S[:-1, :]) < 0
    mids.append(np.stack([X[1:, :][hy], 0.5 * (Y[1:, :] + Y[:-1, :])[hy]], axis=1))
    pts = np.concatenate(mids, axis=0)
    if pts.shape[0] == 0:
        return pts
    cell = max(xs[1] - xs[0], ys[1] - ys[0])
    dist, _ = cKDTree(C).query(pts)
    return pts[dist > tol_cells * cell]


@dataclass(frozen=True, eq=False)
class PlanarImplicit3D:
    """The implicit function of a planar 3-D curve (chapter 3, (3.3), (3.7)).

    ``H(x, y, z) = H2(u, v)`` with ``(u, v, w) = R^T (P - p)`` the plane coordinates of
    the point: ``H2`` is the 2-D IPF in the plane, ``w = D^{RP}`` the signed distance
    to the plane and ``mu = R[:, 2]`` its unit normal.

    Parameters
    ----------
    planar : ImplicitPolynomial
        ``H2`` in plane coordinates.
    R : (3, 3) array
        Rotation of (3.2) (columns ``e_u, e_v, mu``).
    p : (3,) array
        Plane origin [m].
    """

    planar: ImplicitPolynomial
    R: np.ndarray
    p: np.ndarray

    def __post_init__(self) -> None:
        R = np.array(self.R, dtype=float)
        if R.shape != (3, 3) or not np.allclose(R.T @ R, np.eye(3), atol=1e-9):
            raise ScenarioError(f"PlanarImplicit3D.R = {R.tolist()}: expected a 3x3 rotation matrix")
        R.setflags(write=False)
        object.__setattr__(self, "R", R)
        p = np.array(self.p, dtype=float).reshape(3)
        p.setflags(write=False)
        object.__setattr__(self, "p", p)

    @classmethod
    def of(cls, curve, **kwargs) -> PlanarImplicit3D:
        """The implicit function of a :class:`~formationkit.shapes.efd.PlanarEFD3D` (its in-plane EFD implicitized).

        ``kwargs`` go to :func:`implicitize`.
        """
        return cls(implicitize(curve.efd, **kwargs), curve.R, curve.p)

    @property
    def normal(self) -> np.ndarray:
        """``mu``, the unit normal of the curve's plane."""
        return self.R[:, 2].copy()

    @property
    def degree(self) -> int:
        return self.planar.degree

    def _uvw(self, points) -> np.ndarray:
        d = np.asarray(points, dtype=float) - self.p
        R = self.R  # (d @ R) term by term: each point's rounding independent of the batch
        return np.stack([d[..., 0] * R[0, k] + d[..., 1] * R[1, k] + d[..., 2] * R[2, k] for k in range(3)], axis=-1)

    def value(self, points) -> np.ndarray:
        """``H(x, y, z)`` at points (..., 3)."""
        q = self._uvw(points)
        return self.planar.value(q[..., 0], q[..., 1])

    def plane_distance(self, points) -> np.ndarray:
        """Signed distance ``D^{RP}`` to the plane along ``mu``, (...,)."""
        return self._uvw(points)[..., 2]

    def value_and_gradient(self, points) -> tuple[np.ndarray, np.ndarray]:
        """``H`` and its world gradient (..., 3) (``grad H`` lies in the plane)."""
        q = self._uvw(points)
        H, g = self.planar.value_and_gradient(q[..., 0], q[..., 1])
        R = self.R
        return H, np.stack([g[..., 0] * R[k, 0] + g[..., 1] * R[k, 1] for k in range(3)], axis=-1)

    def potential(self, points, lambda2: float) -> tuple[np.ndarray, np.ndarray]:
        """(3.7): ``F = H + lambda2/2 ||D^{RP} mu||^2`` and its gradient ``grad H + lambda2 D^{RP} mu``."""
        H, g = self.value_and_gradient(points)
        w = self.plane_distance(points)
        return H + 0.5 * lambda2 * w**2, g + lambda2 * w[..., None] * self.normal

    def monomial_coefficients(self) -> np.ndarray:
        """(d+1,)*3 array ``a[i, j, k]`` of ``x^i y^j z^k`` (3.3), exact expansion of ``H2(u(P), v(P))``."""
        W2 = self.planar._world()
        eu, ev = self.R[:, 0], self.R[:, 1]
        fu = np.concatenate(([-eu @ self.p], eu))
        fv = np.concatenate(([-ev @ self.p], ev))
        return _compose(W2, [fu, fv], 3)

    def terms(self) -> list[dict]:
        W = self.monomial_coefficients()
        d = self.degree
        return [
            {"i": i, "j": j, "k": k, "coefficient": float(W[i, j, k])}
            for i in range(d + 1)
            for j in range(d + 1 - i)
            for k in range(d + 1 - i - j)
            if W[i, j, k] != 0.0
        ]

    def to_dict(self) -> dict:
        return {"degree": self.degree, "terms": self.terms()}


# ------------------------------------------------------------------ critical points and acnodes
@dataclass(frozen=True, eq=False)
class CriticalPoint:
    """A real critical point of an implicit polynomial ``H`` (2.5): ``grad H = 0``.

    Parameters
    ----------
    position : (2,) or (3,) array
        World position [m] (3 entries for a planar 3-D shape: the in-plane point mapped by (3.2)).
    value : float
        ``H`` there (``H`` is normalized so that it is about the signed distance near the curve).
    gradient_norm : float
        ``||grad H||`` there (~0: the residual of the solver).
    hessian_eigenvalues : (2,) array
        Eigenvalues of the (in-plane) Hessian of ``H``, ascending [unit of H / m^2].
    distance_to_curve : float
        Euclidean distance to the nearest point of the curve [m].
    kind : str
        ``"minimum"``, ``"maximum"``, ``"saddle"`` or ``"degenerate"`` (an eigenvalue ~0 relative to the other).
    """

    position: np.ndarray
    value: float
    gradient_norm: float
    hessian_eigenvalues: np.ndarray
    distance_to_curve: float
    kind: str

    def __post_init__(self) -> None:
        for name in ("position", "hessian_eigenvalues"):
            a = np.array(getattr(self, name), dtype=float)
            a.setflags(write=False)
            object.__setattr__(self, name, a)
        for name in ("value", "gradient_norm", "distance_to_curve"):
            object.__setattr__(self, name, float(getattr(self, name)))

    @property
    def is_extremum(self) -> bool:
        """True for a local minimum or maximum (definite Hessian)."""
        return self.kind in ("minimum", "maximum")

    def to_dict(self) -> dict:
        """``{"position": [...], "distance_to_curve": d}``: an entry of ``implicit.acnodes`` in ``shape.json``."""
        return {"position": [float(c) for c in self.position], "distance_to_curve": self.distance_to_curve}


def _classify(eig: np.ndarray, degenerate_tol: float) -> str:
    lo, hi = float(eig[0]), float(eig[1])
    big = max(abs(lo), abs(hi))
    if big == 0.0 or min(abs(lo), abs(hi)) <= degenerate_tol * big:
        return "degenerate"
    if lo > 0:
        return "minimum"
    if hi < 0:
        return "maximum"
    return "saddle"


def _newton_direction(G: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Newton step ``-K^{-1} G`` for grad = 0 (vectorized 2x2 solve); where K is ~singular, the Cauchy step
    of ``|G|^2 / 2`` along ``-K G`` instead (a descent direction for the merit function)."""
    a, b, c = K[:, 0, 0], K[:, 0, 1], K[:, 1, 1]
    det = a * c - b * b
    knorm2 = a * a + 2 * b * b + c * c
    ok = np.abs(det) > 1e-13 * knorm2
    safe = np.where(ok, det, 1.0)
    step = -np.stack([c * G[:, 0] - b * G[:, 1], a * G[:, 1] - b * G[:, 0]], axis=1) / safe[:, None]
    KG = np.einsum("nij,nj->ni", K, G)
    kg2 = np.einsum("ni,ni->n", KG, KG)
    cauchy = -KG * (np.einsum("ni,ni->n", G, G) / np.where(kg2 > 0, kg2, 1.0))[:, None]
    return np.where(ok[:, None], step, cauchy)


def _curve_distance(efd: EFD, Q: np.ndarray, samples: int | None = None) -> np.ndarray:
    """Distance from points Q (K, 2) to the curve: nearest of dense samples, then Newton on the parameter."""
    if Q.shape[0] == 0:
        return np.zeros(0)
    m = int(samples) if samples is not None else max(4096, 2048 * efd.n_harmonics)
    delta = 2.0 * np.pi * np.arange(m) / m
    C = efd.points(delta)
    d2 = ((Q[:, None, :] - C[None, :, :]) ** 2).sum(axis=-1)
    t = delta[np.argmin(d2, axis=1)]
    for _ in range(4):
        r = efd.points(t) - Q
        d1, dd = efd.derivative(t, 1), efd.derivative(t, 2)
        f = np.einsum("ni,ni->n", r, d1)
        fp = np.einsum("ni,ni->n", d1, d1) + np.einsum("ni,ni->n", r, dd)
        t = t - np.where(fp > 0, f / np.where(fp > 0, fp, 1.0), 0.0)
    refined = np.linalg.norm(efd.points(t) - Q, axis=1)
    return np.minimum(refined, np.sqrt(d2.min(axis=1)))


def _planar_parts(H, efd):
    """(2-D H, 2-D EFD, lift) where lift maps (K, 2) plane points to world positions."""
    if isinstance(H, PlanarImplicit3D):
        curve = efd
        if not (hasattr(curve, "efd") and hasattr(curve, "R") and hasattr(curve, "p")):
            raise ScenarioError(
                "critical points of a PlanarImplicit3D need its PlanarEFD3D curve "
                f"(got {type(efd).__name__}): pass the curve given to PlanarImplicit3D.of"
            )
        R, p = H.R, H.p
        return H.planar, curve.efd, (lambda uv: uv @ R[:, :2].T + p)
    if not isinstance(H, ImplicitPolynomial):
        raise ScenarioError(f"critical points need an ImplicitPolynomial or PlanarImplicit3D, got {type(H).__name__}")
    if not isinstance(efd, EFD):
        raise ScenarioError(f"critical points of a 2-D implicit polynomial need its 2-D EFD, got {type(efd).__name__}")
    return H, efd, _identity


def _identity(uv):
    return uv


def critical_points(
    H,
    efd,
    *,
    margin: float = 8.0,
    starts: int = 33,
    max_iter: int = 200,
    step_tol: float = 1e-10,
    merge_tol: float = 1e-6,
    degenerate_tol: float = 1e-9,
) -> tuple[CriticalPoint, ...]:
    """The real critical points (``grad H = 0``) of the implicit polynomial ``H`` (2.5) in a box around the curve.

    Damped Newton on ``grad H = 0`` (Jacobian: the Hessian of ``H``) from two grids of starts,
    ``starts x starts`` over the box and ``(2 starts - 1)^2`` over the curve's bounding box enlarged by
    half its size (where critical points crowd), all starts iterated at once (vectorized); each step is
    halved up to 8 times until
    ``||grad H||`` decreases and is capped at a quarter of the box.  Converged points (relative Newton
    step ``<= step_tol``) inside the box are merged (``merge_tol``) and polished.  ``H`` of degree ``d``
    has at most ``(d - 1)^2`` isolated critical points (Bezout), so a fine grid of starts finds all of
    those in the box in practice; this is not a proof of completeness.

    Why: at an isolated real zero of ``H`` (an acnode, :func:`acnodes`) the deployment flow (2.22),
    ``dp/dt = -lambda H grad H / ||grad H||^2``, has an attracting equilibrium off the curve.

    Parameters
    ----------
    H : ImplicitPolynomial or PlanarImplicit3D
        From :func:`implicitize` (or :meth:`PlanarImplicit3D.of`: the search is then in the curve's
        plane and positions are mapped to 3-D by (3.2)).
    efd : EFD or PlanarEFD3D
        The curve of ``H`` (its size sets the box, and distances are measured to it).
    margin : float
        The box is the curve's bounding box enlarged on each side by ``margin`` times the curve's size
        (largest bounding-box side).  Acnodes of the thesis's chapter-2/3 shapes lie 16-55 m from curves
        of size ~10-15 m (3.6 sizes for the chapter-2 shape), hence the default 8.
    starts : int
        Newton starts per side of the box (twice as dense near the curve).
    max_iter : int
        Newton iterations.
    step_tol : float
        Convergence: Newton step ``<= step_tol (1 + |q|)`` in the scaled coordinates ``q`` of ``H``.
    merge_tol : float
        Points closer than ``merge_tol`` times the curve size are the same critical point.
    degenerate_tol : float
        A Hessian eigenvalue below ``degenerate_tol`` times the other (in magnitude) makes the point "degenerate".

    Returns
    -------
    tuple of CriticalPoint
        Sorted by distance to the curve, nearest first.

    Raises
    ------
    ScenarioError
        If a parameter is out of range (``margin >= 0``, ``starts >= 2``, ``max_iter >= 1``), or
        ``H`` / ``efd`` are not a matching pair.

    Examples
    --------
    >>> circle = EFD([1.0, 2.0], [3.0], [0.0], [0.0], [3.0])
    >>> [(cp.position.round(9).tolist(), cp.kind) for cp in critical_points(implicitize(circle), circle)]
    [([1.0, 2.0], 'minimum')]
    """
    H2, curve, lift = _planar_parts(H, efd)
    if not (np.isfinite(margin) and margin >= 0):
        raise ScenarioError(f"critical_points: margin = {margin!r}: expected a number >= 0 (curve sizes)")
    if int(starts) < 2 or int(max_iter) < 1:
        raise ScenarioError(
            f"critical_points: starts = {starts!r}, max_iter = {max_iter!r}: expected starts >= 2 and max_iter >= 1"
        )
    m = max(2000, 1000 * curve.n_harmonics)
    C = curve.points(2.0 * np.pi * np.arange(m) / m)
    lo, hi = C.min(axis=0), C.max(axis=0)
    size = float((hi - lo).max())
    if not size > 0:
        raise ScenarioError("critical_points: the curve has no extent")
    s, c0 = H2.scale, H2.center
    blo = (lo - margin * size - c0) / s  # box in scaled coordinates
    bhi = (hi + margin * size - c0) / s
    width = float((bhi - blo).max())
    n = int(starts)
    # two grids of starts: the whole box, and the curve's bounding box enlarged by half its size on each
    # side, where critical points (interior extrema, saddles, acnodes near the curve) crowd
    grids = []
    for g_lo, g_hi, m_g in ((blo, bhi, n), ((lo - 0.5 * size - c0) / s, (hi + 0.5 * size - c0) / s, 2 * n - 1)):
        gu, gv = np.meshgrid(np.linspace(g_lo[0], g_hi[0], m_g), np.linspace(g_lo[1], g_hi[1], m_g), indexing="xy")
        grids.append(np.stack([gu.ravel(), gv.ravel()], axis=1))
    Z = np.concatenate(grids)
    active = np.ones(Z.shape[0], dtype=bool)
    alphas = 0.5 ** np.arange(9)
    max_step = 0.25 * width
    for _ in range(int(max_iter)):
        idx = np.flatnonzero(active)
        if idx.size == 0:
            break
        z = Z[idx]
        _, G, K, _ = H2._scaled_derivatives(z[:, 0], z[:, 1])
        step = _newton_direction(G, K)
        norm = np.linalg.norm(step, axis=1)
        step *= np.minimum(1.0, max_step / np.where(norm > 0, norm, 1.0))[:, None]
        small = np.linalg.norm(step, axis=1) <= step_tol * (1.0 + np.linalg.norm(z, axis=1))
        # backtracking on ||grad||^2: halve the step of the starts whose merit did not decrease
        phi0 = (G**2).sum(axis=1)
        alpha = np.ones(idx.size)
        todo = np.arange(idx.size)
        for _k, a in enumerate(alphas):
            trial = z[todo] + a * step[todo]
            _, Gt = H2.value_and_gradient(trial[:, 0] * s + c0[0], trial[:, 1] * s + c0[1])
            alpha[todo] = a
            todo = todo[(Gt**2).sum(axis=1) * s * s >= phi0[todo]]
            if todo.size == 0:
                break
        Z[idx] = z + alpha[:, None] * step
        stalled = np.zeros(idx.size, dtype=bool)
        stalled[todo] = True  # no step length decreased ||grad||: a false local minimum
        far = np.linalg.norm(Z[idx] - 0.5 * (blo + bhi), axis=1) > 2.0 * width
        active[idx[small | far | stalled]] = False
    # final full Newton step: converged where it is tiny
    _, G, K, _ = H2._scaled_derivatives(Z[:, 0], Z[:, 1])
    step = _newton_direction(G, K)
    ok = np.linalg.norm(step, axis=1) <= 1e3 * step_tol * (1.0 + np.linalg.norm(Z, axis=1))
    ok &= np.all((blo - 1e-9 * width <= Z) & (bhi + 1e-9 * width >= Z), axis=1)
    Z = Z[ok]
    reps = []
    tol = merge_tol * size / s
    while Z.shape[0]:
        close = np.linalg.norm(Z - Z[0], axis=1) <= tol
        reps.append(Z[close].mean(axis=0))
        Z = Z[~close]
    if not reps:
        return ()
    Z = np.array(reps)
    for _ in range(3):  # polish
        _, G, K, _ = H2._scaled_derivatives(Z[:, 0], Z[:, 1])
        Z = Z + _newton_direction(G, K)
    Hv, G, K, _ = H2._scaled_derivatives(Z[:, 0], Z[:, 1])
    world = Z * s + c0
    dist = _curve_distance(curve, world)
    eig = np.linalg.eigvalsh(K) / s**2
    out = [
        CriticalPoint(
            lift(world[k]), Hv[k], np.linalg.norm(G[k]) / s, eig[k], dist[k], _classify(eig[k], degenerate_tol)
        )
        for k in range(world.shape[0])
    ]
    return tuple(sorted(out, key=lambda cp: cp.distance_to_curve))


def acnodes(
    H,
    efd,
    *,
    radius_tol: float = 1e-3,
    on_curve_tol: float = 1e-3,
    points: Sequence[CriticalPoint] | None = None,
    **search,
) -> tuple[CriticalPoint, ...]:
    """Isolated real zeros of ``H`` off the curve (acnodes): attracting equilibria of the deployment flow (2.22).

    An acnode is a real point where ``H = 0`` and ``grad H = 0`` with a definite Hessian, so ``H`` has a
    local extremum 0 there and the point is an isolated point of the zero set of (2.5).  A generic
    2-harmonic (quartic) EFD curve is rational, so it has 3 double points counting complex ones and those
    at infinity; real ones off a simple closed curve are acnodes.  The flow ``dp/dt = -lambda H grad H /
    ||grad H||^2`` of (2.22) converges to them from nearby, and :func:`extraneous_branches` (a sign
    test) cannot see them.

    A critical point (from :func:`critical_points`) with value ``h`` and Hessian eigenvalues
    ``lambda_1 <= lambda_2`` counts as an acnode when it is a local extremum, farther than
    ``on_curve_tol`` curve sizes from the curve, and ``sqrt(2 |h| / min |lambda_i|) <= radius_tol``
    curve sizes: the level ``H = 0`` passes (or would pass, after a change of ``H`` of ``|h|``) within
    that radius of the point.  This test is scale-free and does not depend on how large ``H``'s terms
    are far from the curve.

    Parameters
    ----------
    H : ImplicitPolynomial or PlanarImplicit3D
    efd : EFD or PlanarEFD3D
        The curve of ``H``.
    radius_tol : float
        See above, as a fraction of the curve size.
    on_curve_tol : float
        Critical points nearer than this fraction of the curve size are singular points of the curve
        itself, not acnodes.
    points : sequence of CriticalPoint, optional
        Critical points already computed by :func:`critical_points` (else they are computed with ``search``).
    **search
        Options of :func:`critical_points` (``margin``, ``starts``, ...).

    Returns
    -------
    tuple of CriticalPoint
        Sorted by distance to the curve.  Empty for a circle or an ellipse (the only critical point
        is the centre, where ``H < 0``).
    """
    H2, curve, lift = _planar_parts(H, efd)
    if points is None:
        points = critical_points(H, efd, **search)
    m = max(2000, 1000 * curve.n_harmonics)
    C = curve.points(2.0 * np.pi * np.arange(m) / m)
    size = float((C.max(axis=0) - C.min(axis=0)).max())
    found = []
    for cp in points:
        if not cp.is_extremum or cp.distance_to_curve <= on_curve_tol * size:
            continue
        lam = float(np.abs(cp.hessian_eigenvalues).min())
        if math.sqrt(2.0 * abs(cp.value) / lam) <= radius_tol * size:
            found.append(cp)
    # the curve's own acnodes, from its parametrization, wherever they are (the box above is finite)
    extra, _ = parametric_acnodes(curve)
    if extra.shape[0]:
        dist = _curve_distance(curve, extra)
        known = [cp.position for cp in found]
        for p, d in zip(extra, dist):
            world = lift(p)
            if d <= on_curve_tol * size or any(np.linalg.norm(world - q) <= 1e-6 * max(size, d) for q in known):
                continue
            z = (p - H2.center) / H2.scale
            with np.errstate(all="ignore"):  # far away the scaled basis may overflow: H is then not evaluated
                Hv, G, K, _ = H2._scaled_derivatives(z[None, 0], z[None, 1])
                eig = np.linalg.eigvalsh(np.nan_to_num(K[0])) / H2.scale**2
            kind = _classify(eig, 1e-9) if np.all(np.isfinite(K[0])) else "minimum"  # isolated: an extremum
            found.append(CriticalPoint(world, Hv[0], np.linalg.norm(G[0]) / H2.scale, eig, d, kind))
    return tuple(sorted(found, key=lambda cp: cp.distance_to_curve))


def acnode_search_bound(efd):
    """How far :func:`acnodes` finds the curve's acnodes (:class:`~formationkit.shapes.double_points.AcnodeBound`).

    Parameters
    ----------
    efd : EFD or PlanarEFD3D
        The curve (a planar 3-D one is searched in its plane; the radius is the same in space).
    """
    return acnode_bound(efd if isinstance(efd, EFD) else efd.efd)


def warn_acnodes(found: Sequence[CriticalPoint], *, stacklevel: int = 2) -> None:
    """Issue one :class:`AcnodeWarning` per acnode (position and distance to the curve)."""
    for cp in found:
        warnings.warn(
            f"the implicit polynomial H has an isolated real zero (acnode) at "
            f"{np.round(cp.position, 4).tolist()}, {cp.distance_to_curve:.4g} m from the curve: the deployment "
            "flow (2.22) converges to it from nearby; start the robots near the curve (closer than the acnode) "
            "or change the shape",
            AcnodeWarning,
            stacklevel=stacklevel + 1,
        )
