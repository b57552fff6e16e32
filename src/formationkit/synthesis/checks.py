"""PBH tests of Assumptions 4.12 (stabilizable) and 4.13 (detectable)."""

from __future__ import annotations

import numpy as np

from ..errors import AssumptionError

__all__ = ["uncontrollable_modes", "unobservable_modes", "require_stabilizable", "require_detectable"]


def _rank_deficient_modes(A: np.ndarray, M: np.ndarray, *, side: str, rtol: float) -> list[complex]:
    """Eigenvalues ``s`` of ``A`` where ``[sI - A, M]`` (or its dual) loses rank."""
    n = A.shape[0]
    modes = []
    scale = max(1.0, float(np.abs(A).max()), float(np.abs(M).max()))
    for s in np.linalg.eigvals(A):
        block = np.hstack([s * np.eye(n) - A, M]) if side == "right" else np.vstack([s * np.eye(n) - A, M])
        sv = np.linalg.svd(block, compute_uv=False)
        if sv[n - 1] <= rtol * scale:
            if not any(abs(s - m) <= 1e-8 * scale for m in modes):
                modes.append(complex(s))
    return modes


def uncontrollable_modes(A: np.ndarray, B: np.ndarray, *, rtol: float = 1e-9) -> list[complex]:
    """Eigenvalues ``s`` of ``A`` with ``rank [sI - A, B] < n`` (PBH test)."""
    return _rank_deficient_modes(np.asarray(A, float), np.asarray(B, float), side="right", rtol=rtol)


def unobservable_modes(A: np.ndarray, C: np.ndarray, *, rtol: float = 1e-9) -> list[complex]:
    """Eigenvalues ``s`` of ``A`` with ``rank [sI - A; C] < n`` (PBH test)."""
    return _rank_deficient_modes(np.asarray(A, float), np.asarray(C, float), side="left", rtol=rtol)


def _fmt(s: complex) -> str:
    return f"{s.real:.6g}" if abs(s.imag) < 1e-12 else f"{s.real:.6g}{s.imag:+.6g}j"


def require_stabilizable(A: np.ndarray, B: np.ndarray) -> None:
    """Raise :class:`AssumptionError` naming each uncontrollable eigenvalue with Re >= 0."""
    bad = [s for s in uncontrollable_modes(A, B) if s.real >= 0]
    if bad:
        raise AssumptionError(
            f"(A, B) is not stabilizable (Assumption 4.12): the eigenvalue(s) {', '.join(map(_fmt, bad))} "
            "of A are uncontrollable and not stable; change B so that these modes are actuated"
        )


def require_detectable(A: np.ndarray, C: np.ndarray) -> None:
    """Raise :class:`AssumptionError` naming each unobservable eigenvalue with Re >= 0."""
    bad = [s for s in unobservable_modes(A, C) if s.real >= 0]
    if bad:
        raise AssumptionError(
            f"(A, C) is not detectable (Assumption 4.13): the eigenvalue(s) {', '.join(map(_fmt, bad))} "
            "of A are unobservable and not stable; measure more outputs (change C)"
        )
