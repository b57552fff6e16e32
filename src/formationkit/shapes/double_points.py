"""Real double points of an EFD curve found from its parametrization, with a proven bound on where they lie.

An acnode of the implicit polynomial (2.5) of a curve (2.1) is a real point reached by a pair of complex
conjugate parameters ``delta = a +- i b`` (``b != 0``): the coefficients are real, so ``r(a - i b)`` is the
conjugate of ``r(a + i b)``, and the point is real when both are equal.  With

    cos(k (a + i b)) = cos(ka) cosh(kb) - i sin(ka) sinh(kb),
    sin(k (a + i b)) = sin(ka) cosh(kb) + i cos(ka) sinh(kb),

``Im r(a + i b) = sinh(b) F(a, c)`` with ``c = cosh b`` and

    F(a, c) = sum_k U_{k-1}(c) w_k(a),    w_k(a) = (-A_k sin ka + B_k cos ka, -C_k sin ka + D_k cos ka),

(``U`` the Chebyshev polynomials of the second kind, ``sinh(kb) = sinh(b) U_{k-1}(cosh b)``), and the point
itself is ``Re r = center + sum_k T_k(c) (A_k cos ka + B_k sin ka, C_k cos ka + D_k sin ka)``.  So the
acnodes are the real solutions ``(a, c)`` of ``F = 0`` with ``c > 1``; ``c = 1`` gives the cusps
(``r'(a) = 0``, as ``U_{k-1}(1) = k``) and ``-1 <= c < 1`` (``b`` imaginary) the real self-crossings.

**The bound.**  ``|w_k(a)|`` lies between the semi-axes ``sigma_k <= rho_k`` of the k-th harmonic's
ellipse (the singular values of ``[[A_k, B_k], [C_k, D_k]]``), so

    |F(a, c)| >= U_{n-1}(c) sigma_n - sum_{k < n} U_{k-1}(c) rho_k =: g(c),

and no solution has ``g(c) > 0``.  When the last harmonic's ellipse is not flat (``sigma_n > 0``),
``U_{n-1}`` outgrows the others and ``g > 0`` beyond its largest real root ``c*``: every acnode has
``c <= c*`` and hence lies within ``R* = sum_k T_k(c*) rho_k`` of the centre.  The search (damped Newton
on ``F = 0`` from a grid of starts in ``a`` and ``b = arccosh c``, vectorized) covers ``1 <= c <= c*``: it
is complete up to the usual caveat of a grid of starts, and nothing lies beyond ``R*``.  When
``sigma_n = 0`` there is no such bound; the search then covers ``c <= C_FALLBACK`` and says so.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.polynomial import chebyshev as npcheb
from numpy.polynomial import polynomial as nppoly

from .efd import EFD

__all__ = ["AcnodeBound", "acnode_bound", "parametric_acnodes", "significant", "C_FALLBACK"]

C_FALLBACK = 1.0e4
"""``cosh(Im delta)`` searched when the last harmonic is flat (no proven bound)."""

LISTED_SIZES = 1000.0
"""Acnodes farther than this many curve sizes from the centre are not listed (a nearly flat last harmonic puts
them at ~1/its size: 1e9 m for a circle fitted with a 1e-9 second harmonic, where no robot starts and ``H``
cannot be evaluated)."""


@dataclass(frozen=True)
class AcnodeBound:
    """Where the acnodes of a curve can be.

    Parameters
    ----------
    c_max : float
        Largest ``cosh(Im delta)`` an acnode can have (searched up to it).
    radius : float
        Every acnode searched lies within this distance of the curve's centre [m].
    proven : bool
        True when no acnode can lie beyond ``radius`` (the last harmonic's ellipse is not flat); False when
        the search stopped at :data:`C_FALLBACK` without a proof.
    listed : float
        Acnodes are listed up to this distance from the centre (:data:`LISTED_SIZES` curve sizes) [m].
    """

    c_max: float
    radius: float
    proven: bool
    listed: float = np.inf

    def describe(self) -> str:
        """One sentence for users."""
        if self.proven and self.radius <= self.listed:
            return f"complete: no acnode can lie farther than {self.radius:.4g} m from the curve's centre"
        if self.proven:
            return (
                f"complete to {self.listed:.4g} m from the curve's centre ({LISTED_SIZES:g} curve sizes; "
                f"acnodes beyond, up to the bound {self.radius:.4g} m, are not listed)"
            )
        return (
            f"searched to {min(self.radius, self.listed):.4g} m from the curve's centre (the last harmonic is a "
            "flat ellipse, so no bound is proven beyond)"
        )


def _harmonic_axes(efd: EFD) -> tuple[np.ndarray, np.ndarray]:
    """``(sigma_k, rho_k)``: the semi-minor and semi-major axes of each harmonic's ellipse."""
    M = np.stack([np.stack([efd.A, efd.B], axis=1), np.stack([efd.C, efd.D], axis=1)], axis=1)  # (n, 2, 2)
    s = np.linalg.svd(M, compute_uv=False)
    return s[:, 1], s[:, 0]


def _u_power(k: int) -> np.ndarray:
    """Power-basis coefficients of ``U_k``."""
    u = [np.array([1.0]), np.array([0.0, 2.0])]
    while len(u) <= k:
        u.append(nppoly.polysub(nppoly.polymulx(2.0 * u[-1]), u[-2]))
    return u[k]


def significant(efd: EFD) -> EFD:
    """``efd`` without its trailing harmonics that are zero to rounding (``<= 1e-14`` of the largest
    coefficient, as :func:`~formationkit.shapes.implicit.implicitize` drops them): a fit with more harmonics
    than the curve has is the same curve.

    Parameters
    ----------
    efd : EFD
    """
    mags = np.abs(np.stack([efd.A, efd.B, efd.C, efd.D], axis=1)).max(axis=1)
    keep = np.flatnonzero(mags > 1e-14 * mags.max()) if mags.max() > 0 else np.array([0])
    n = int(keep[-1]) + 1
    return efd if n == efd.n_harmonics else EFD(efd.center, efd.A[:n], efd.B[:n], efd.C[:n], efd.D[:n])


def acnode_bound(efd: EFD) -> AcnodeBound:
    """The largest ``c = cosh(Im delta)`` an acnode of ``efd`` can have, and the radius it implies (module docstring).

    Parameters
    ----------
    efd : EFD
        Trailing harmonics that are zero to rounding are dropped first (:func:`significant`).
    """
    efd = significant(efd)
    sigma, rho = _harmonic_axes(efd)
    n = efd.n_harmonics
    size = float(rho.sum()) or 1.0
    proven = n == 1 or sigma[-1] > 1e-12 * size
    if n == 1:
        c_max = 1.0
    elif proven:
        g = sigma[-1] * _u_power(n - 1)
        for k in range(1, n):
            g = nppoly.polysub(g, rho[k - 1] * _u_power(k - 1))
        roots = nppoly.polyroots(g)
        real = roots[np.abs(roots.imag) <= 1e-9 * np.maximum(1.0, np.abs(roots))].real
        c_max = float(max([1.0, *real[real >= 1.0]]))
    else:
        c_max = C_FALLBACK
    T = [npcheb.chebval(c_max, np.eye(n + 1)[k]) for k in range(1, n + 1)]
    size = float(np.ptp(efd.points(np.linspace(0, 2 * np.pi, 256, endpoint=False)), axis=0).max())
    return AcnodeBound(c_max, float(np.dot(T, rho)), bool(proven), LISTED_SIZES * size)


def _F(efd: EFD, a: np.ndarray, c: np.ndarray):
    """``F (m, 2)``, ``dF/da (m, 2)``, ``dF/dc (m, 2)`` and a magnitude scale ``(m,)`` at ``(a, c)``."""
    n = efd.n_harmonics
    F = np.zeros((a.size, 2))
    Fa = np.zeros_like(F)
    Fc = np.zeros_like(F)
    scale = np.zeros(a.size)
    _, rho = _harmonic_axes(efd)
    u_prev, u = np.zeros_like(c), np.ones_like(c)  # U_{-1}, U_0
    du_prev, du = np.zeros_like(c), np.zeros_like(c)
    for k in range(1, n + 1):
        s, co = np.sin(k * a), np.cos(k * a)
        w = np.stack([-efd.A[k - 1] * s + efd.B[k - 1] * co, -efd.C[k - 1] * s + efd.D[k - 1] * co], axis=1)
        dw = -k * np.stack([efd.A[k - 1] * co + efd.B[k - 1] * s, efd.C[k - 1] * co + efd.D[k - 1] * s], axis=1)
        F += u[:, None] * w
        Fa += u[:, None] * dw
        Fc += du[:, None] * w
        scale += np.abs(u) * rho[k - 1]
        u_prev, u = u, 2.0 * c * u - u_prev
        du_prev, du = du, 2.0 * u_prev + 2.0 * c * du - du_prev
    return F, Fa, Fc, np.maximum(scale, np.finfo(float).tiny)


def _point(efd: EFD, a: np.ndarray, c: np.ndarray) -> np.ndarray:
    """``Re r(a + i b)`` with ``cosh b = c``: ``(m, 2)``."""
    out = np.tile(efd.center, (a.size, 1))
    t_prev, t = np.ones_like(c), c.copy()  # T_0, T_1
    for k in range(1, efd.n_harmonics + 1):
        s, co = np.sin(k * a), np.cos(k * a)
        out += t[:, None] * np.stack([efd.A[k - 1] * co + efd.B[k - 1] * s, efd.C[k - 1] * co + efd.D[k - 1] * s], 1)
        t_prev, t = t, 2.0 * c * t - t_prev
    return out


def parametric_acnodes(
    efd: EFD, *, starts_a: int | None = None, starts_b: int = 16, max_iter: int = 80, tol: float = 1e-11
) -> tuple[np.ndarray, AcnodeBound]:
    """The real points ``r(a +- i b)``, ``b > 0``, of the curve: its acnodes (module docstring).

    Parameters
    ----------
    efd : EFD
    starts_a : int, optional
        Newton starts in ``a`` over ``[0, 2 pi)`` (default ``16 n_h``).
    starts_b : int
        Starts in ``b`` over ``(0, arccosh c_max]``.
    max_iter : int
        Newton iterations.
    tol : float
        Converged when ``|F|`` is below ``tol`` times its scale.

    Returns
    -------
    positions : (K, 2) array
        The acnodes' positions [m] within ``bound.listed`` of the centre, duplicates merged.
    bound : AcnodeBound
        How far they were searched (and whether nothing lies beyond).
    """
    efd = significant(efd)
    bound = acnode_bound(efd)
    n = efd.n_harmonics
    if n == 1 or bound.c_max <= 1.0:
        return np.zeros((0, 2)), bound
    ma = int(starts_a) if starts_a is not None else 16 * n
    b_max = float(np.arccosh(bound.c_max))
    ga, gb = np.meshgrid(2 * np.pi * np.arange(ma) / ma, b_max * np.arange(1, starts_b + 1) / starts_b)
    a, c = ga.ravel(), np.cosh(gb.ravel())
    active = np.ones(a.size, dtype=bool)
    for _ in range(int(max_iter)):
        idx = np.flatnonzero(active)
        if idx.size == 0:
            break
        F, Fa, Fc, scale = _F(efd, a[idx], c[idx])
        det = Fa[:, 0] * Fc[:, 1] - Fa[:, 1] * Fc[:, 0]
        ok = np.abs(det) > 1e-300
        safe = np.where(ok, det, 1.0)
        da = -(Fc[:, 1] * F[:, 0] - Fc[:, 0] * F[:, 1]) / safe
        dc = -(-Fa[:, 1] * F[:, 0] + Fa[:, 0] * F[:, 1]) / safe
        da = np.clip(np.where(ok, da, 0.0), -0.5, 0.5)
        dc = np.clip(np.where(ok, dc, 0.0), -0.5 * np.maximum(c[idx], 1.0), 0.5 * np.maximum(c[idx], 1.0))
        merit = np.linalg.norm(F, axis=1) / scale
        alpha = np.ones(idx.size)
        todo = np.arange(idx.size)
        for step in 0.5 ** np.arange(8):
            Ft, _, _, st = _F(efd, a[idx[todo]] + step * da[todo], c[idx[todo]] + step * dc[todo])
            alpha[todo] = step
            todo = todo[np.linalg.norm(Ft, axis=1) / st >= merit[todo]]
            if todo.size == 0:
                break
        a[idx] += alpha * da
        c[idx] += alpha * dc
        done = (merit <= tol) | ~ok | (c[idx] < -2.0) | (c[idx] > 4.0 * bound.c_max)
        active[idx[done]] = False
    F, _, _, scale = _F(efd, a, c)
    keep = (
        (np.linalg.norm(F, axis=1) / scale <= 1e3 * tol)
        & (np.abs(c) > 1.0 + 1e-9)
        & (np.abs(c) <= bound.c_max * (1 + 1e-9))
    )
    a, c = a[keep], c[keep]
    flip = c < 0  # (a, c) with c < -1 is the pair (a - pi) +- i b' with cosh b' = -c
    a, c = np.where(flip, a - np.pi, a), np.abs(c)
    P = _point(efd, a, c)
    P = P[np.linalg.norm(P - efd.center, axis=1) <= bound.listed]
    size = bound.listed / LISTED_SIZES
    reps: list[np.ndarray] = []
    for p in P:
        if not any(np.linalg.norm(p - q) <= 1e-6 * max(size, np.linalg.norm(q - efd.center)) for q in reps):
            reps.append(p)
    return (np.array(reps) if reps else np.zeros((0, 2))), bound
