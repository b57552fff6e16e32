"""The implicit polynomial ``H`` and its gradient, compiled (numba), point by point.

Chapters 2 and 3 evaluate ``H`` of (2.5)/(3.3) and ``grad H`` at every robot at every stage of every
step ((2.22), (3.11)); for the few robots of the thesis's examples the NumPy evaluation is dominated by
the cost of its twenty array operations per call, not by arithmetic.  This kernel does, for each point,
exactly the operations of :meth:`~formationkit.shapes.implicit.ImplicitPolynomial.value_and_gradient`'s
NumPy form in the same order (the Chebyshev recurrences, each ``W_j = sum_i c_ij T_i(u)`` from ``i = 0``,
then ``sum_j W_j T_j(v)`` from ``j = 0``), so its results are the same doubles
(``tests/test_implicit.py`` checks it against that form, kept there as the reference).
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["value_and_gradient"]


@njit(cache=True, nogil=True)
def _basis(u, T, dT):
    """``T_k(u)`` and ``T_k'(u)`` for ``k = 0..d`` by the three-term recurrences."""
    d = T.size - 1
    T[0] = 1.0
    dT[0] = 0.0
    if d >= 1:
        T[1] = u
        dT[1] = 1.0
    for k in range(1, d):
        T[k + 1] = 2.0 * u * T[k] - T[k - 1]
        dT[k + 1] = 2.0 * T[k] + 2.0 * u * dT[k] - dT[k - 1]


@njit(cache=True, nogil=True)
def value_and_gradient(cT, cx, cy, scale, x, y, H, G):
    """``H`` and ``grad H`` of the Chebyshev form ``H = sum c_ij T_i(u) T_j(v)`` at the points ``(x, y)``.

    Parameters
    ----------
    cT : (d+1, d+1) array
        The coefficients transposed, ``cT[j, i] = c_ij``.
    cx, cy, scale : float
        ``u = (x - cx) / scale``, ``v = (y - cy) / scale``.
    x, y : (n,) arrays
        World coordinates [m].
    H : (n,) array
        Out: the values.
    G : (n, 2) array
        Out: ``(dH/dx, dH/dy)``.
    """
    d = cT.shape[0] - 1
    Tu = np.empty(d + 1)
    dTu = np.empty(d + 1)
    Tv = np.empty(d + 1)
    dTv = np.empty(d + 1)
    for p in range(x.size):
        _basis((x[p] - cx) / scale, Tu, dTu)
        _basis((y[p] - cy) / scale, Tv, dTv)
        h = 0.0
        gu = 0.0
        gv = 0.0
        for j in range(d + 1):
            w = cT[j, 0] * Tu[0]
            wu = cT[j, 0] * dTu[0]
            for i in range(1, d + 1):
                w = w + cT[j, i] * Tu[i]
                wu = wu + cT[j, i] * dTu[i]
            if j == 0:
                h = w * Tv[0]
                gu = wu * Tv[0]
                gv = w * dTv[0]
            else:
                h = h + w * Tv[j]
                gu = gu + wu * Tv[j]
                gv = gv + w * dTv[j]
        H[p] = h
        G[p, 0] = gu / scale
        G[p, 1] = gv / scale
