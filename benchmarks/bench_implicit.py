"""Benchmark: H and grad H of a degree-12 implicit polynomial at 10^6 points vs a naive monomial loop.

Run as ``python benchmarks/bench_implicit.py``.  The vectorized path
(:meth:`ImplicitPolynomial.value_and_gradient`: one pass over a precomputed
Chebyshev basis) is timed on 10^6 points; the naive reference loops in Python
over points and over the world monomials ``a_ij x^i y^j`` (value and both
partial derivatives) on fewer points, and its rate is extrapolated.  Both are
measured in the same run, and the ratio is printed.
"""

from __future__ import annotations

import time

import numpy as np

from formationkit.shapes.efd import EFD
from formationkit.shapes.implicit import implicitize


def naive_value_and_gradient(terms, xs, ys):
    out = []
    for x, y in zip(xs, ys):
        h = gx = gy = 0.0
        for i, j, a in terms:
            h += a * x**i * y**j
            if i:
                gx += a * i * x ** (i - 1) * y**j
            if j:
                gy += a * j * x**i * y ** (j - 1)
        out.append((h, gx, gy))
    return out


def main(n_points: int = 1_000_000, n_naive: int = 5_000, n_harmonics: int = 6) -> dict:
    rng = np.random.default_rng(0)
    k = np.arange(1, n_harmonics + 1)
    A, B, C, D = rng.normal(size=(4, n_harmonics)) * 0.3 / k**2
    A[0] += 1.5
    D[0] += 1.0
    H = implicitize(EFD([0.0, 0.0], A, B, C, D), check_branches=False)
    terms = [(t["i"], t["j"], t["coefficient"]) for t in H.terms()]
    x, y = rng.uniform(-2, 2, size=(2, n_points))
    H.value_and_gradient(x[:1000], y[:1000])  # warm up
    t0 = time.perf_counter()
    v, _g = H.value_and_gradient(x, y)
    fast = time.perf_counter() - t0
    t0 = time.perf_counter()
    ref = np.array(naive_value_and_gradient(terms, x[:n_naive].tolist(), y[:n_naive].tolist()))
    slow = time.perf_counter() - t0
    err = float(np.abs(ref[:, 0] - v[:n_naive]).max() / (1 + np.abs(v[:n_naive]).max()))
    result = {
        "degree": H.degree,
        "terms": len(terms),
        "points": n_points,
        "points_per_s": n_points / fast,
        "naive_points_per_s": n_naive / slow,
        "ratio": (n_points / fast) / (n_naive / slow),
        "max_rel_difference": err,
    }
    print(f"H and grad H, degree {H.degree} ({len(terms)} monomials), {n_points:.0e} points")
    print(f"  vectorized (Chebyshev basis, one pass): {result['points_per_s']:.3g} points/s ({fast:.2f} s)")
    print(
        f"  naive Python loop over monomials:       {result['naive_points_per_s']:.3g} points/s "
        f"(on {n_naive} points, extrapolated)"
    )
    print(f"  ratio: {result['ratio']:.0f}x   (max relative difference of H: {err:.1e})")
    return result


if __name__ == "__main__":
    main()
