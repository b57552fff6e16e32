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
from .efd import EFD

__all__ = [
    "ImplicitPolynomial",
    "PlanarImplicit3D",
    "ExtraneousBranchWarning",
    "implicitize",
    "extraneous_branches",
    "curve_residual",
]

_CHUNK = 1 << 15


class ExtraneousBranchWarning(UserWarning):
    """The zero set of H has branches away from the curve (a controller descending H may stop there)."""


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
        x, y = np.broadcast_arrays(np.asarray(x, dtype=float), np.asarray(y, dtype=float))
        shape = x.shape
        u = ((x - self.center[0]) / self.scale).reshape(-1)
        v = ((y - self.center[1]) / self.scale).reshape(-1)
        H = np.empty(u.size)
        G = np.empty((u.size, 2))
        cT = self.chebyshev.T
        d = self.degree
        for s in range(0, u.size, _CHUNK):
            sl = slice(s, s + _CHUNK)
            Tu, dTu = _cheb_basis(u[sl], d, True)
            Tv, dTv = _cheb_basis(v[sl], d, True)
            W = cT @ Tu            # W[j] = sum_i c_ij T_i(u)
            Wu = cT @ dTu
            H[sl] = np.einsum("jn,jn->n", W, Tv)
            G[sl, 0] = np.einsum("jn,jn->n", Wu, Tv)
            G[sl, 1] = np.einsum("jn,jn->n", W, dTv)
        G /= self.scale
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
        return [{"i": int(i), "j": int(j), "coefficient": float(W[i, j])}
                for i in range(d + 1) for j in range(d + 1 - i) if abs(W[i, j]) > atol]

    def to_dict(self) -> dict:
        """The ``implicit`` object of ``shape.json``."""
        return {"degree": self.degree, "terms": self.terms()}

    @classmethod
    def from_terms(cls, terms: Sequence[Mapping], degree: int | None = None, *, center=(0.0, 0.0),
                   scale: float = 1.0, where: str = "implicit.terms") -> ImplicitPolynomial:
        """Build from world monomials ``[{i, j, coefficient}]``; ``center, scale`` set the internal scaling.

        Pick ``center, scale`` near the curve (its centre and radius) for accurate evaluation.
        """
        rows = []
        for n, t in enumerate(terms):
            try:
                i, j, c = int(t["i"]), int(t["j"]), float(t["coefficient"])
            except (KeyError, TypeError, ValueError):
                raise ScenarioError(f"{where}[{n}] = {t!r}: expected {{i, j, coefficient}} with integers i, j "
                                    "and a number") from None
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
        Q = np.linalg.inv(_cheb_to_power(d))   # power -> Chebyshev (exact, triangular)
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
    return cols, norms, s, Vt[s.size - k:].T if k else np.zeros((len(cols), 0))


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


def implicitize(efd: EFD, *, check_branches: bool = True, null_tol: float = 1e-12,
                samples: int | None = None) -> ImplicitPolynomial:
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
    Tu, dTu = _cheb_basis(u, d_max, True)
    Tv, dTv = _cheb_basis(v, d_max, True)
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
                ExtraneousBranchWarning, stacklevel=2,
            )
    return H


def curve_residual(H: ImplicitPolynomial, efd: EFD, n_points: int = 10_000) -> float:
    """Max ``|H|`` over ``n_points`` equally spaced points of the curve."""
    P = efd.points(2.0 * np.pi * np.arange(n_points) / n_points)
    return float(np.abs(H.value(P[:, 0], P[:, 1])).max())


def extraneous_branches(H: ImplicitPolynomial, efd: EFD, *, grid: int = 160, margin: float = 0.5,
                        tol_cells: float = 3.0) -> np.ndarray:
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
        return (np.asarray(points, dtype=float) - self.p) @ self.R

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
        return H, g @ self.R[:, :2].T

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
        return [{"i": i, "j": j, "k": k, "coefficient": float(W[i, j, k])}
                for i in range(d + 1) for j in range(d + 1 - i) for k in range(d + 1 - i - j) if W[i, j, k] != 0.0]

    def to_dict(self) -> dict:
        return {"degree": self.degree, "terms": self.terms()}
