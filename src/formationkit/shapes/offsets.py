"""Time-varying formation references ``h_i(t)`` (Definition 4.8, (4.5)-(4.6), Example 4.11).

A :class:`Formation` is a schedule of phases; in each phase every follower
``i`` has an offset ``h_i(t)`` in state space, with an exact time derivative.
Offsets jump at phase boundaries (``h`` is piecewise continuously
differentiable, Definition 4.8).  Two kinds of phase exist:

* :class:`ExpressionOffsets`: ``h_i(t)`` written out as ``n`` expressions in
  ``t`` and the follower index ``i`` (Example-1 of section 4.6).
* :class:`PolygonOffsets`: a rotating, scaled polygon in output space
  (Example 4.11).  ``n_anchors`` anchor points ``r(t) a(phi(t) + 2 pi (k-1)/n_anchors)``
  lie on the curve ``a(theta)``, ``phi(t) = int_0^t omega``; follower ``i`` sits
  at the mean of a group of anchors (a vertex, or the midpoint of an edge).
  The state offset is the output offset and its derivatives,
  ``h = [p, p', p'', ...]``, which is compatible with chains of integrators
  such as the double integrator of Example 4.11.

Compatibility (4.5), ``h' = A h + B u_r``, is checked by :func:`check_compatibility`,
which also fits the constant ``K_h`` of (4.6) and reports both residuals.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
import sympy

from ..errors import AssumptionError, ScenarioError
from ..expressions import ExpressionVector, parse

__all__ = [
    "ExpressionOffsets",
    "PolygonOffsets",
    "FormationPhase",
    "Formation",
    "PhaseCompatibility",
    "check_compatibility",
    "NAMED_GROUPS",
]

#: Named anchor groups of Example 4.11 (6 followers on 6 anchors), with the
#: printed typos corrected: the thesis lists the parallelogram first and the
#: triangle second, and repeats h6 in the hexagon.  Checked by the tests: each
#: set sums to zero (the leader lies inside) and has the named shape.
NAMED_GROUPS: dict[str, tuple[tuple[int, ...], ...]] = {
    "triangle": ((1,), (1, 3), (3,), (3, 5), (5,), (5, 1)),
    "parallelogram": ((1,), (1, 3), (3,), (4,), (4, 6), (6,)),
    "hexagon": ((1,), (2,), (3,), (4,), (5,), (6,)),
}


class OffsetFunction:
    """Interface: ``evaluate(t) -> (h, hdot)``, each ``(n, N)`` (component-major, one column per follower)."""

    n_followers: int
    n: int

    @property
    def time_invariant(self) -> bool:
        """True when ``h`` does not depend on ``t`` (then ``h' = 0`` exactly); False where unknown."""
        return False

    def evaluate(self, t: float) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover - interface
        raise NotImplementedError

    def evaluate_many(
        self, times: np.ndarray, out: tuple[np.ndarray, np.ndarray] | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """``(h, hdot)`` at every time of ``times (T,)``, each ``(T, n, N)``.

        Every entry is computed elementwise (no reduction whose order depends on ``T``), so the
        value at a time does not depend on which other times are evaluated with it: the compiled
        engine evaluates a run's references in chunks, and an ensemble's member equals its run alone.
        This default evaluates time by time; the offsets below vectorize over time.

        ``out``: two ``(T, n, N)`` arrays (views allowed) to write into and return, instead of new ones.
        """
        times = np.asarray(times, dtype=float)
        h, hdot = (
            out
            if out is not None
            else (np.empty((times.size, self.n, self.n_followers)), np.empty((times.size, self.n, self.n_followers)))
        )
        for k, t in enumerate(times):
            h[k], hdot[k] = self.evaluate(float(t))
        return h, hdot


def _deliver(h: np.ndarray, hdot: np.ndarray, out: tuple[np.ndarray, np.ndarray] | None):
    """``(h, hdot)`` copied into ``out``, or as new contiguous arrays: one copy either way."""
    if out is None:
        return np.ascontiguousarray(h), np.ascontiguousarray(hdot)
    out[0][...] = h
    out[1][...] = hdot
    return out


@dataclass(frozen=True, eq=False)
class ExpressionOffsets(OffsetFunction):
    """``h_i(t)`` given as ``n`` expressions in ``t`` and ``i`` (1-based follower index).

    Examples
    --------
    Example-1 of section 4.6 (``omega = 1``)::

        ExpressionOffsets.from_strings(8, ["2*sin(t+(i-1)*pi/4) - 2*cos(t+(i-1)*pi/4)",
                                           "-2*cos(t+(i-1)*pi/4)", "2*sin(t+(i-1)*pi/4)"])
    """

    n_followers: int
    h: ExpressionVector
    hdot: ExpressionVector = field(init=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "hdot", self.h.diff("t"))
        object.__setattr__(self, "_both", self.h + self.hdot)
        object.__setattr__(self, "_i", np.arange(1, self.n_followers + 1, dtype=float))

    @classmethod
    def from_strings(cls, n_followers: int, texts: Sequence[str], *, where: str = "formation.h") -> ExpressionOffsets:
        return cls(n_followers, ExpressionVector.from_strings(texts, symbols=("t", "i"), where=where))

    @property
    def n(self) -> int:
        return len(self.h)

    @property
    def time_invariant(self) -> bool:
        return all("t" not in {sym.name for sym in e.free_symbols} for e in self.h.exprs)

    def evaluate(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        both = self._both.stacked(t, self._i)
        return both[: self.n], both[self.n :]

    def evaluate_many(
        self, times: np.ndarray, out: tuple[np.ndarray, np.ndarray] | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        times = np.asarray(times, dtype=float)
        both = np.broadcast_to(
            self._both.stacked(times[:, None], self._i[None, :]), (2 * self.n, times.size, self.n_followers)
        )
        both = both.transpose(1, 0, 2)  # (T, 2n, N)
        return _deliver(both[:, : self.n], both[:, self.n :], out)


@dataclass(frozen=True, eq=False)
class PolygonOffsets(OffsetFunction):
    """A rotating polygon of scale ``r(t)`` (Example 4.11), lifted to state space.

    Parameters
    ----------
    anchor : sequence of str
        The curve ``a(theta)`` in output space (``q`` expressions in ``theta``);
        Example 4.11 uses ``["sin(theta) - cos(theta)", "2*sin(theta)"]``.
    n_anchors : int
        Number of anchor points, at ``theta_k = phi(t) + 2 pi (k - 1) / n_anchors``.
    groups : sequence of sequences of int
        For each follower, the anchors (1-based) whose mean is its position.
    scale : str
        ``r(t)`` [m].
    omega : str
        Rotation rate ``omega(t)`` [rad/s]; ``phi(t) = int_0^t omega``.
    order : int
        Number of stacked derivatives in the state, ``n = order * q``.
    """

    anchor: tuple[str, ...]
    n_anchors: int
    groups: tuple[tuple[int, ...], ...]
    scale: str
    omega: str
    order: int
    where: str = "formation"

    def __post_init__(self) -> None:
        where = self.where
        if self.n_anchors < 1:
            raise ScenarioError(f"{where}.n_anchors = {self.n_anchors}: expected >= 1")
        if self.order < 1:
            raise ScenarioError(f"{where}: the agent state must stack at least the output (order >= 1)")
        for i, g in enumerate(self.groups):
            if not g or any((not isinstance(k, int)) or k < 1 or k > self.n_anchors for k in g):
                raise ScenarioError(
                    f"{where}.groups[{i}] = {list(g)!r}: expected a non-empty list of anchor ids in 1..{self.n_anchors}"
                )
        t, theta = sympy.Symbol("t", real=True), sympy.Symbol("theta", real=True)
        r = parse(self.scale, allowed=("t",), where=f"{where}.scale")
        w = parse(self.omega, allowed=("t",), where=f"{where}.omega")
        tau = sympy.Symbol("tau", real=True)
        phi = sympy.integrate(w.subs(t, tau), (tau, 0, t))
        curve = [parse(a, allowed=("theta",), where=f"{where}.anchor[{k}]") for k, a in enumerate(self.anchor)]
        # p(t) = r(t) a(theta(t)), theta = phi(t) + beta.  By the chain rule every time
        # derivative is p^(m) = sum_k C[m][k](t) a^(k)(theta): scalar coefficients of t
        # times curve derivatives in theta, so the per-anchor arrays are evaluated once.
        coeffs = [[r]]
        for _ in range(self.order):
            prev = coeffs[-1]
            nxt = [sympy.Integer(0)] * (len(prev) + 1)
            for k, c in enumerate(prev):
                nxt[k] += sympy.diff(c, t)
                nxt[k + 1] += c * sympy.diff(phi, t)
            coeffs.append(nxt)
        curve_derivs = [curve]
        for _ in range(self.order):
            curve_derivs.append([sympy.diff(e, theta) for e in curve_derivs[-1]])
        flat = [sympy.simplify(c) for row in coeffs for c in row]
        object.__setattr__(self, "_coeffs", ExpressionVector(tuple([phi] + flat), ("t",)))
        object.__setattr__(self, "_curve", ExpressionVector(tuple(e for d in curve_derivs for e in d), ("theta",)))
        rows = np.repeat(np.arange(len(self.groups)), [len(g) for g in self.groups])
        cols = np.array([k - 1 for g in self.groups for k in g], dtype=np.int64)
        vals = np.concatenate([np.full(len(g), 1.0 / len(g)) for g in self.groups])
        identity = len(self.groups) == self.n_anchors and all(g == (i + 1,) for i, g in enumerate(self.groups))
        W = None if identity else sp.csr_matrix((vals, (rows, cols)), shape=(len(self.groups), self.n_anchors))
        object.__setattr__(self, "_W", W)
        object.__setattr__(self, "_beta", 2 * np.pi * np.arange(self.n_anchors) / self.n_anchors)
        # index map so that M[k q + j, m q + j] = C[m, k] for the flattened lower-triangular C
        m_idx, k_idx = np.tril_indices(self.order + 1)
        j = np.arange(self.q)
        object.__setattr__(self, "_mix_rows", (k_idx[:, None] * self.q + j).ravel())
        object.__setattr__(self, "_mix_cols", (m_idx[:, None] * self.q + j).ravel())
        object.__setattr__(self, "_mix_coeff", np.repeat(np.arange(m_idx.size), self.q))

    @property
    def n_followers(self) -> int:
        return len(self.groups)

    @property
    def q(self) -> int:
        return len(self.anchor)

    @property
    def n(self) -> int:
        return self.order * self.q

    @property
    def time_invariant(self) -> bool:
        """A polygon that neither turns nor scales (``omega = 0``, constant ``r``)."""
        return self._coeffs.is_constant

    def evaluate(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        q, K = self.q, self.order + 1
        c = self._coeffs(float(t))
        M = np.zeros((K * q, K * q))
        M[self._mix_cols, self._mix_rows] = c[1:][self._mix_coeff]  # kron(C, I_q), C[m, k] of the chain rule
        d = M @ self._curve.stacked(c[0] + self._beta)  # rows p, p', ..., p^(order); anchors
        if self._W is not None:
            d = np.ascontiguousarray((self._W @ d.T).T)  # follower = mean of its anchors
        return d[: self.n], d[q:]

    def evaluate_many(
        self, times: np.ndarray, out: tuple[np.ndarray, np.ndarray] | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        # as evaluate, with the chain-rule mix written as a sum of elementwise products (see the base class)
        times = np.asarray(times, dtype=float)
        q, K, T = self.q, self.order + 1, times.size
        c = np.broadcast_to(self._coeffs.stacked(times), (len(self._coeffs), T))
        M = np.zeros((K * q, K * q, T))
        M[self._mix_cols, self._mix_rows] = c[1:][self._mix_coeff]
        curve = np.broadcast_to(self._curve.stacked(c[0][:, None] + self._beta[None, :]), (K * q, T, self.n_anchors))
        d = np.zeros((K * q, T, self.n_anchors))
        for a, b in zip(*np.nonzero(M.any(axis=2))):
            d[a] += M[a, b][:, None] * curve[b]
        if self._W is not None:  # follower = mean of its anchors
            d = (
                (self._W @ d.transpose(2, 0, 1).reshape(self.n_anchors, -1))
                .reshape(len(self.groups), K * q, T)
                .transpose(1, 2, 0)
            )
        d = d.transpose(1, 0, 2)  # (T, K q, N)
        return _deliver(d[:, : self.n], d[:, q:], out)


@dataclass(frozen=True)
class FormationPhase:
    """Offsets valid on ``[start, end)``."""

    start: float
    end: float
    offsets: OffsetFunction


@dataclass(frozen=True, eq=False)
class Formation:
    """A schedule of offset phases covering ``[0, inf)``.

    ``h(t)`` uses the phase with ``start <= t < end``; the last phase extends
    to infinity.  A formation is pure data (no cache: one plan's formation is
    shared by every run and thread; the runtime caches per run).

    Parameters
    ----------
    phases : tuple of FormationPhase
        The phases in time order, at least one; all of the same number of followers ``N``
        and state size ``n``.

    Raises
    ------
    ScenarioError
        No phase, or phases that disagree on ``(N, n)``.
    """

    phases: tuple[FormationPhase, ...]

    def __post_init__(self) -> None:
        if not self.phases:
            raise ScenarioError("formation.phases is empty: give at least one phase")
        sizes = {(p.offsets.n_followers, p.offsets.n) for p in self.phases}
        if len(sizes) != 1:
            raise ScenarioError(f"formation phases disagree on (followers, state size): {sorted(sizes)}")
        object.__setattr__(self, "_ends", np.array([p.end for p in self.phases[:-1]]))

    @property
    def n_followers(self) -> int:
        return self.phases[0].offsets.n_followers

    @property
    def n(self) -> int:
        return self.phases[0].offsets.n

    @property
    def switch_times(self) -> tuple[float, ...]:
        return tuple(float(e) for e in self._ends)

    @property
    def time_invariant(self) -> bool:
        """One phase whose offsets do not depend on ``t``: ``h`` is the same at every time, ``h' = 0``."""
        return len(self.phases) == 1 and self.phases[0].offsets.time_invariant

    def phase_index(self, t: float) -> int:
        """Index into :attr:`phases` of the phase in force at ``t``, the one with ``start <= t < end``.

        Parameters
        ----------
        t : float
            Time [s].

        Returns
        -------
        int
        """
        return int(np.searchsorted(self._ends, t, side="right"))

    def evaluate(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """``(h(t), h'(t))``, each ``(n, N)``.

        Parameters
        ----------
        t : float
            Time [s]; the phase in force at ``t`` gives the offsets (:meth:`phase_index`).

        Returns
        -------
        h, hdot : (n, N) array
            The offsets of the followers, one column each, and their time derivatives.
        """
        phases = self.phases
        return (phases[0] if len(phases) == 1 else phases[self.phase_index(t)]).offsets.evaluate(t)

    def evaluate_many(
        self, times: np.ndarray, out: tuple[np.ndarray, np.ndarray] | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """``(h, h')`` at every time of ``times (T,)``, each ``(T, n, N)``, written into ``out`` if given
        (see :meth:`OffsetFunction.evaluate_many`).

        Parameters
        ----------
        times : (T,) array
            Times [s], in any order; each takes the phase in force at it.
        out : tuple of two (T, n, N) arrays, optional
            Arrays (views allowed) to write ``h`` and ``h'`` into and return, instead of new ones.

        Returns
        -------
        h, hdot : (T, n, N) array
            The offsets and their time derivatives at every time.
        """
        times = np.asarray(times, dtype=float)
        if len(self.phases) == 1:
            return self.phases[0].offsets.evaluate_many(times, out)
        index = np.searchsorted(self._ends, times, side="right")
        h, hdot = (
            out
            if out is not None
            else (np.empty((times.size, self.n, self.n_followers)), np.empty((times.size, self.n, self.n_followers)))
        )
        for k in np.unique(index):
            at = index == k
            h[at], hdot[at] = self.phases[k].offsets.evaluate_many(times[at])
        return h, hdot


@dataclass(frozen=True)
class PhaseCompatibility:
    """Result of (4.5)/(4.6) for one phase.

    Attributes
    ----------
    start, end : float
    residual : float
        ``max ||h' - A h - B u_r||`` with the least-squares ``u_r = B^+ (h' - A h)``
        over the sampled times and followers; zero iff (4.5) holds.
    relative_residual : float
        ``residual / max(1, max ||h'||)``.
    K_h : (p, n) array
        Least-squares constant gain with ``u_r ~ K_h h`` (4.6).
    K_h_residual : float
        ``max ||h' - (A + B K_h) h||``: zero iff (4.6) holds with a constant ``K_h``.
    """

    start: float
    end: float
    residual: float
    relative_residual: float
    K_h: np.ndarray
    K_h_residual: float

    def to_dict(self) -> dict:
        return {
            "start": self.start,
            "end": None if np.isinf(self.end) else self.end,
            "residual": self.residual,
            "relative_residual": self.relative_residual,
            "K_h": self.K_h.tolist(),
            "K_h_residual": self.K_h_residual,
        }


def check_compatibility(
    formation: Formation,
    A: np.ndarray,
    B: np.ndarray,
    *,
    horizon: float,
    samples: int = 64,
    rtol: float = 1e-6,
) -> tuple[PhaseCompatibility, ...]:
    """Check (4.5) ``h_i' = A h_i + B u_{i,r}`` on every phase and fit ``K_h`` of (4.6).

    Each phase is sampled at ``samples`` interior times (the last phase up to
    ``horizon``).

    Raises
    ------
    AssumptionError
        If some phase violates (4.5) by more than ``rtol`` (relative); the
        message gives the residual, the phase and the follower.
    """
    A = np.asarray(A, float)
    B = np.asarray(B, float)
    if formation.n != A.shape[0]:
        raise ScenarioError(
            f"formation offsets have {formation.n} components: expected n = {A.shape[0]} (the agent state size)"
        )
    Bp = np.linalg.pinv(B)
    reports = []
    for k, phase in enumerate(formation.phases):
        start = phase.start
        end = min(phase.end, horizon) if np.isfinite(phase.end) else max(horizon, start + 1.0)
        if end <= start:
            end = start + 1.0
        ts = start + (end - start) * (np.arange(samples) + 0.5) / samples
        H, D = zip(*(phase.offsets.evaluate(float(t)) for t in ts))
        H = np.concatenate([h.T for h in H])  # (samples * N, n), rows: time-major, then follower
        D = np.concatenate([d.T for d in D])
        rhs = D - H @ A.T
        ur = rhs @ Bp.T
        res = np.linalg.norm(rhs - ur @ B.T, axis=1)
        worst = int(np.argmax(res))
        residual = float(res[worst])
        scale = max(1.0, float(np.linalg.norm(D, axis=1).max()))
        Kh = np.linalg.lstsq(H, ur, rcond=None)[0].T if np.any(H) else np.zeros((B.shape[1], A.shape[0]))
        kh_res = float(np.linalg.norm(D - H @ (A + B @ Kh).T, axis=1).max())
        report = PhaseCompatibility(float(start), float(phase.end), residual, residual / scale, Kh, kh_res)
        if report.relative_residual > rtol:
            n_f = formation.n_followers
            raise AssumptionError(
                f"formation phase {k} (t in [{start:g}, {phase.end:g})) is not compatible with the agent "
                f"dynamics (4.5): ||h' - A h - B u_r|| reaches {residual:.3g} (relative {report.relative_residual:.3g}) "
                f"for follower {worst % n_f + 1} at t = {ts[worst // n_f]:.4g}; the offset must satisfy "
                "h' = A h + B u_r for some u_r (e.g. velocity components equal to the derivative of positions)"
            )
        reports.append(report)
    return tuple(reports)
