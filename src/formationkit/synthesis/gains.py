"""State-feedback gain ``K`` with ``A + B K`` Hurwitz (Algorithm 4.21, step 2).

The thesis writes ``u = K v`` with ``A + BK`` Hurwitz, so the gain returned
here is the *negative* of python-control's convention ``A - BK``.

python-control is imported only when a gain is designed (pole placement or LQR): a scenario
that gives ``K`` is verified with NumPy alone, and importing python-control costs about 1.5 s.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import DesignError

__all__ = ["FeedbackDesign", "feedback_gain"]


@dataclass(frozen=True)
class FeedbackDesign:
    """How ``K`` was obtained and what it achieves.

    Attributes
    ----------
    K : (p, n) array
        Gain with ``A + B K`` Hurwitz.
    method : str
        ``"place"``, ``"lqr"`` or ``"given"``.
    eigenvalues : (n,) complex array
        Eigenvalues of ``A + B K``.
    """

    K: np.ndarray
    method: str
    eigenvalues: np.ndarray


def feedback_gain(
    A: np.ndarray,
    B: np.ndarray,
    *,
    poles: np.ndarray | None = None,
    lqr_weights: tuple[np.ndarray, np.ndarray] | None = None,
    K: np.ndarray | None = None,
) -> FeedbackDesign:
    """Design ``K`` so that ``A + B K`` is Hurwitz.

    Exactly one of ``poles`` (pole placement via :func:`control.place`),
    ``lqr_weights`` (``(Qx, R)`` for :func:`control.lqr`) or an explicit ``K``
    may be given; with none, LQR with identity weights is used.

    Raises
    ------
    DesignError
        If the placement fails or the resulting ``A + B K`` is not Hurwitz.
    """
    A = np.asarray(A, float)
    B = np.asarray(B, float)
    given = sum(x is not None for x in (poles, lqr_weights, K))
    if given > 1:
        raise DesignError("give only one of gains.poles, gains.lqr or gains.K")
    if K is not None:
        method, gain = "given", np.asarray(K, float)
        if gain.shape != (B.shape[1], A.shape[0]):
            raise DesignError(f"gains.K has shape {gain.shape}: expected {(B.shape[1], A.shape[0])} (p x n)")
    elif poles is not None:
        poles = np.asarray(poles)
        if poles.shape != (A.shape[0],):
            raise DesignError(f"gains.poles has {poles.size} entries: expected n = {A.shape[0]}")
        if np.any(np.real(poles) >= 0):
            raise DesignError(f"gains.poles = {poles.tolist()}: every pole must have a negative real part")
        import warnings

        import control

        try:
            with warnings.catch_warnings():  # scipy's "Convergence was not reached": checked below instead
                warnings.simplefilter("ignore")
                gain = -np.asarray(control.place(A, B, poles), float)
        except Exception as exc:  # python-control raises ValueError for impossible multiplicities
            raise DesignError(
                f"pole placement at {poles.tolist()} failed ({exc}); a pole may not be repeated more often "
                "than rank(B), or (A, B) is not controllable: choose distinct poles or use LQR"
            ) from None
        placed = np.sort_complex(np.linalg.eigvals(A + B @ gain))
        wanted = np.sort_complex(poles.astype(complex))
        if not np.all(np.isfinite(gain)) or np.max(np.abs(placed - wanted) / np.maximum(1.0, np.abs(wanted))) > 1e-6:
            raise DesignError(
                f"pole placement at gains.poles = {poles.tolist()} did not converge (A + B K has eigenvalues "
                f"{np.round(placed, 6).tolist()}, |K| = {np.abs(gain).max():.3g}): (A, B) may be nearly "
                "uncontrollable for these poles; choose other poles or use gains.lqr"
            )
        method = "place"
    else:
        n, p = A.shape[0], B.shape[1]
        Qx, R = lqr_weights if lqr_weights is not None else (np.eye(n), np.eye(p))
        _check_lqr_weights(np.asarray(Qx, float), np.asarray(R, float), n, p)
        import control

        try:
            gain = -np.asarray(control.lqr(A, B, np.asarray(Qx, float), np.asarray(R, float))[0], float)
        except Exception as exc:
            raise DesignError(
                f"LQR design failed ({exc}); check that (A, B) is stabilizable (Assumption 4.12), Qx >= 0 and R > 0"
            ) from None
        method = "lqr"
    eig = np.linalg.eigvals(A + B @ gain)
    if np.max(eig.real) >= 0:
        raise DesignError(
            f"A + B K is not Hurwitz (eigenvalues {np.round(eig, 6).tolist()}; method {method}): "
            "choose a stabilizing K (Algorithm 4.21, step 2)"
        )
    gain.setflags(write=False)
    return FeedbackDesign(K=gain, method=method, eigenvalues=eig)


def _check_lqr_weights(Qx: np.ndarray, R: np.ndarray, n: int, p: int) -> None:
    """Refuse LQR weights of the wrong shape, asymmetric, ``Qx`` not >= 0 or ``R`` not > 0, naming the key."""
    for name, M, size in (("gains.lqr.Q", Qx, n), ("gains.lqr.R", R, p)):
        if M.shape != (size, size):
            raise DesignError(f"{name} has shape {M.shape}: expected ({size}, {size})")
        if not np.allclose(M, M.T, rtol=1e-9, atol=1e-12):
            raise DesignError(f"{name} is not symmetric: expected a symmetric matrix")
    q_min = float(np.linalg.eigvalsh(Qx).min())
    if q_min < -1e-12 * max(1.0, float(np.abs(Qx).max())):
        raise DesignError(f"gains.lqr.Q has the eigenvalue {q_min:.6g} < 0: expected Q >= 0 (positive semidefinite)")
    r_min = float(np.linalg.eigvalsh(R).min())
    if r_min <= 0:
        raise DesignError(
            f"gains.lqr.R has the eigenvalue {r_min:.6g} <= 0: expected R > 0 (positive definite), "
            "e.g. R = [[1, 0], [0, 1]]"
        )
