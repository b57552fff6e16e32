"""General linear agents (4.4): ``x' = A x + B u``, ``y = C x``, batched over agents."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import ModelError

__all__ = ["LinearAgent"]


def _matrix(name: str, value, ndim: int = 2) -> np.ndarray:
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ModelError(f"{name} = {value!r}: expected a matrix of numbers ({exc})") from None
    if arr.ndim != ndim or 0 in arr.shape:
        raise ModelError(f"{name} has shape {arr.shape}: expected a non-empty {ndim}-D matrix")
    if not np.all(np.isfinite(arr)):
        raise ModelError(f"{name} contains non-finite entries: {arr.tolist()!r}")
    arr.setflags(write=False)
    return arr


def _selected_columns(C: np.ndarray) -> slice | np.ndarray | None:
    """Columns picked by ``C`` if it is made of distinct rows of the identity, else None."""
    if not np.all((C == 0) | (C == 1)) or not np.all(C.sum(axis=1) == 1) or np.any(C.sum(axis=0) > 1):
        return None
    cols = np.argmax(C, axis=1)
    if np.all(np.diff(cols) == 1):
        return slice(int(cols[0]), int(cols[-1]) + 1)
    return cols


@dataclass(frozen=True, eq=False)
class LinearAgent:
    """Identical LTI agent dynamics (4.4).

    Parameters
    ----------
    A : (n, n) array
        State matrix.
    B : (n, p) array
        Input matrix.
    C : (q, n) array
        Output matrix.

    Attributes
    ----------
    n : int
        Number of states (rows of ``A``); set from the matrices, not passed.
    p : int
        Number of inputs (columns of ``B``).
    q : int
        Number of outputs (rows of ``C``).

    Raises
    ------
    ModelError
        A matrix that is not numeric, finite and non-empty, a non-square ``A``, or ``B``, ``C``
        whose size does not match ``A``; the message names the matrix (``A``, ``B``, ``C``).

    Notes
    -----
    The right-hand side is batched component-major: ``x`` is ``(n, n_agents)``,
    ``u`` is ``(p, n_agents)`` (one column per agent), so ``x' = A x + B u``
    is one matrix product per term.
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray

    def __post_init__(self) -> None:
        A, B, C = _matrix("A", self.A), _matrix("B", self.B), _matrix("C", self.C)
        n = A.shape[0]
        if A.shape != (n, n):
            raise ModelError(f"A has shape {A.shape}: expected a square matrix")
        if B.shape[0] != n:
            raise ModelError(f"B has shape {B.shape}: expected {n} rows to match A ({n}x{n})")
        if C.shape[1] != n:
            raise ModelError(f"C has shape {C.shape}: expected {n} columns to match A ({n}x{n})")
        # plain attributes, not properties: they are read in every step
        object.__setattr__(self, "n", n)
        object.__setattr__(self, "p", B.shape[1])
        object.__setattr__(self, "q", C.shape[0])
        object.__setattr__(self, "A", A)
        object.__setattr__(self, "B", B)
        object.__setattr__(self, "C", C)
        # C = rows of the identity (outputs are states, as for the thesis's C = [I 0]):
        # taking columns is exact and several times cheaper than a matrix product
        object.__setattr__(self, "_C_columns", _selected_columns(C))

    n: int = field(init=False)
    p: int = field(init=False)
    q: int = field(init=False)

    def derivative(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """(4.4): ``x' = A x + B u`` for ``x (n, m)``, ``u (p, m)``; returns ``(n, m)``.

        Parameters
        ----------
        x : (n, m) array
            States of ``m`` agents, one column per agent.
        u : (p, m) array
            Their inputs.

        Returns
        -------
        (n, m) array
            ``x'``.
        """
        return self.A @ x + self.B @ u

    def output(self, x: np.ndarray) -> np.ndarray:
        """(4.4): ``y = C x`` for ``x (n, m)``; returns ``(q, m)``.

        When ``C`` selects consecutive states the result is a read-only view
        into ``x`` (no copy in the hot loop).

        Parameters
        ----------
        x : (n, m) array
            States of ``m`` agents, one column per agent.

        Returns
        -------
        (q, m) array
            Outputs ``y``.
        """
        rows = self._C_columns
        if rows is None:
            return self.C @ x
        if isinstance(rows, np.ndarray):
            return x[rows]
        view = x[rows]
        view.flags.writeable = False
        return view
