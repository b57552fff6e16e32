"""Observer-type TVF tracking protocols with reduced information exchange.

* :class:`ObserverProtocol`: protocol (4.34) with the local observer (4.53),
  leader input zero (Theorem 4.22);
* :class:`LeaderInputProtocol`: protocol (4.56) for a leader with bounded,
  unknown input (Theorem 4.27), with the switching function (4.58) or its
  boundary-layer approximation.

Both transmit one ``q``-vector per agent, ``s_j = C(v_j + h_j) - y_j``; the
leader's is ``s_0 = -y_0``.  The network's relative sum of ``s`` is exactly
the signal ``pi_i = vbar_i - ybar_i`` of (4.35)-(4.37)::

    pi_i = sum_j a_ij [C(v_i - v_j) - ((y_i - C h_i) - (y_j - C h_j))]
           + a_i0 [C v_i - (y_i - y_0 - C h_i)]

Note: (4.37) as printed has ``y_i + C h_i``; the sign of ``h`` must be minus
for ``ybar = (L1 (x) C) x_tilde`` (4.39) to hold, and that is what is used.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .base import Field, Measurements, Message, Received, switching_unit
from .common import ObserverGains, column_dot, quadratic_form

__all__ = ["ObserverProtocol", "LeaderInputProtocol"]


@dataclass(frozen=True, eq=False)
class ObserverProtocol:
    """Protocol (4.34) with local observer (4.53) (Algorithm 4.21, Theorem 4.22).

    For follower ``i``::

        u_i  = u_{i,r} + K v_i                          (u_{i,r} = K_h h_i under (4.6))
        v_i' = (A + BK) v_i + F (c_i + mu_i) pi_i
        c_i' = pi_i^T pi_i                              (Gamma = I)
        w_i' = A w_i + B (u_i - u_{i,r}) + F (C w_i - pi_i)   (4.53)
        mu_i = w_i^T Q w_i                              (Step 4, with w_i estimating q_i)

    ``w_i`` is the local observer of the signal ``q_i`` (4.38) of which only
    ``C q_i = pi_i`` is available (Remark 4.23).  Output-feedback only: an
    agent transmits ``q`` floats per step and reads no state.

    Parameters
    ----------
    gains : ObserverGains
    """

    gains: ObserverGains

    equation = "(4.34)"
    uses_state = False
    needs_relative = True
    needs_heard = False
    needs_edges = False
    needs_leader_difference = False
    smooth = True
    edge_fields = ()

    @property
    def messages(self) -> tuple[Message, ...]:
        return (Message("s", self.gains.agent.q, "C(v_j + h_j) - y_j (leader: -y_0)"),)

    @property
    def fields(self) -> tuple[Field, ...]:
        n = self.gains.agent.n
        return (
            Field("v", n, "distributed observer of the TVF error x_i - x_0 - h_i"),
            Field("w", n, "local observer of q_i (4.53)"),
            Field("c", 1, "adaptive coupling weight c_i"),
        )

    def __post_init__(self) -> None:
        # M @ [v; w] gives the linear parts of v' and w' in one product:
        #   v' = (A+BK) v + ...,  w' = (A+FC) w + BK v + ...
        g = self.gains
        a = g.agent
        n = a.n
        M = np.zeros((2 * n, 2 * n))
        M[:n, :n] = g.Acl
        M[n:, :n] = a.B @ g.K
        M[n:, n:] = a.A + g.F @ a.C
        object.__setattr__(self, "_M", M)
        object.__setattr__(self, "_FF", np.vstack([g.F, -g.F]))

    def transmit(self, own: Measurements, z: np.ndarray) -> dict[str, np.ndarray]:
        """What every node sends: ``s_j = C(v_j + h_j) - y_j`` (the leader's ``-y_0``).

        Parameters
        ----------
        own : Measurements
            Measurements of nodes ``0..N`` (column 0 the leader, ``h_0 = 0``).
        z : (2n + 1, N+1) array
            Protocol states ``[v; w; c]`` of nodes ``0..N`` (the leader's are zero).

        Returns
        -------
        dict of str to array
            ``"s"``: ``(q, N+1)``; its relative sum is ``pi_i`` (4.35)-(4.37).
        """
        v = z[: self.gains.agent.n]
        return {"s": self.gains.agent.output(v + own.h) - own.y}

    def hold(self, own, z, ze, received):
        """Nothing to hold: (4.34) is smooth.

        Parameters
        ----------
        own : Measurements
            The followers' measurements.
        z : (2n + 1, N) array
            The followers' protocol states ``[v; w; c]``.
        ze : empty array
            Per-in-edge states (none for this protocol).
        received : Received
            The in-neighbours' messages.

        Returns
        -------
        None
        """
        return None

    def _rates(self, z: np.ndarray, pi: np.ndarray) -> np.ndarray:
        """``[v'; w'; c']`` of (4.34)/(4.53) for ``u_i - u_{i,r} = K v_i``, as one ``(2n+1, N)`` array."""
        g = self.gains
        n = g.agent.n
        gain = z[2 * n] + quadratic_form(z[n : 2 * n], g.Q)  # c_i + mu_i
        out = np.empty((2 * n + 1, z.shape[1]))
        rates = out[: 2 * n]
        np.matmul(self._M, z[: 2 * n], out=rates)
        drive = self._FF @ pi  # [F pi; -F pi]
        drive[:n] *= gain
        rates += drive
        out[2 * n] = column_dot(pi, pi)
        return out

    def derivative(self, own: Measurements, z: np.ndarray, ze: np.ndarray, received: Received, held):
        """Inputs and state rates of (4.34) with the local observer (4.53).

        Parameters
        ----------
        own : Measurements
            The followers' measurements (``u_r`` the reference inputs of (4.5)).
        z : (2n + 1, N) array
            The followers' protocol states ``[v; w; c]``.
        ze : empty array
            Per-in-edge states (none for this protocol); returned as their rate.
        received : Received
            ``relative["s"]`` is ``pi_i``.
        held : None
            Unused (the protocol is smooth).

        Returns
        -------
        u : (p, N) array
            ``u_i = u_{i,r} + K v_i``.
        dz : (2n + 1, N) array
            ``[v_i'; w_i'; c_i']``.
        dze : empty array
            ``ze``.
        """
        g = self.gains
        pi = received.relative["s"]
        return own.u_r + g.K @ z[: g.agent.n], self._rates(z, pi), ze


@dataclass(frozen=True, eq=False)
class LeaderInputProtocol(ObserverProtocol):
    """Protocol (4.56) for a leader with bounded unknown input (Theorem 4.27).

    For follower ``i``::

        u_i  = u_{i,r} + K v_i - alpha X(B^T S zeta_i)
        v_i' = (A + BK) v_i + F (c_i + mu_i) pi_i - alpha B [X(B^T S zeta_i) + X(B^T Q w_i)]
        c_i' = pi_i^T pi_i,   c_i(0) >= 1
        zeta_i = sum_j a_ij [(x_i - h_i) - (x_j - h_j)] + a_i0 (x_i - x_0 - h_i)      (4.57)

    with ``w_i``, ``mu_i`` as in (4.34) and ``X`` the unit vector (4.58).

    **Sign correction.**  (4.56) prints ``- alpha B [X(B^T S zeta_i) - X(B^T P q_i)]``
    in ``v_i'``.  Its own proof, (4.62), needs ``v' - x_tilde'`` to contain
    ``- alpha B X(B^T P q_i)``; since ``x_tilde'`` contains ``- alpha B X(B^T S zeta_i)``
    (from ``u_i``), the bracket must be ``X(B^T S zeta_i) + X(B^T P q_i)``.  With the
    printed sign the switching term pushes ``q`` away from zero and a steady
    error of the order of the formation size remains (checked by a test).  The
    ``P`` printed in ``X(B^T P q_i)`` is the ``Q`` of (4.41) (the proof uses
    ``mu_i = q_i^T Q q_i`` with ``mu_i' = 2 q_i^T P q_i'``), and ``q_i`` is
    replaced by its local estimate ``w_i``.

    **This protocol is not output-only**: ``zeta_i`` (4.57) is built from
    relative *states*, so every agent also transmits ``x_j - h_j`` (``n``
    floats; the leader its state ``x_0``) besides ``s_j``.  It is counted.

    Parameters
    ----------
    gains : ObserverGains
    S : (n, n) array
        Solution of LMI (4.59).
    alpha : float
        Gain of the switching term, ``alpha >= sup ||u_0(t)||`` (Assumption 4.25).
    epsilon : float
        0 for the discontinuous ``X(z) = z/||z||`` (held constant over each
        integration step); ``> 0`` for the boundary layer ``z/(||z|| + epsilon)``.
    """

    S: np.ndarray = None
    alpha: float = 0.0
    epsilon: float = 0.0

    equation = "(4.56)"
    uses_state = True

    def __post_init__(self) -> None:
        super().__post_init__()
        B = self.gains.agent.B
        object.__setattr__(self, "_BtS", B.T @ self.S)
        object.__setattr__(self, "_BtQ", B.T @ self.gains.Q)

    @property
    def smooth(self) -> bool:  # type: ignore[override]
        return self.epsilon > 0

    @property
    def messages(self) -> tuple[Message, ...]:
        a = self.gains.agent
        return (
            Message("s", a.q, "C(v_j + h_j) - y_j (leader: -y_0)"),
            Message("xh", a.n, "x_j - h_j (leader: x_0), for zeta_i of (4.57): relative states"),
        )

    def transmit(self, own: Measurements, z: np.ndarray) -> dict[str, np.ndarray]:
        """What every node sends: ``s_j`` as in (4.34) and ``x_j - h_j`` for ``zeta_i`` (4.57).

        Parameters
        ----------
        own : Measurements
            Measurements of nodes ``0..N``, full states ``x`` included (column 0 the leader, ``h_0 = 0``).
        z : (2n + 1, N+1) array
            Protocol states ``[v; w; c]`` of nodes ``0..N`` (the leader's are zero).

        Returns
        -------
        dict of str to array
            ``"s"``: ``(q, N+1)`` (the leader's ``-y_0``); ``"xh"``: ``(n, N+1)`` (the leader's ``x_0``).
        """
        out = super().transmit(own, z)
        out["xh"] = own.x - own.h
        return out

    def _switching(self, z: np.ndarray, received: Received) -> tuple[np.ndarray, np.ndarray]:
        n = self.gains.agent.n
        zeta = received.relative["xh"]
        return (switching_unit(self._BtS @ zeta, self.epsilon), switching_unit(self._BtQ @ z[n : 2 * n], self.epsilon))

    def hold(self, own, z, ze, received):
        """The switching terms, held over a step when they are discontinuous (``epsilon = 0``).

        Parameters
        ----------
        own : Measurements
            The followers' measurements.
        z : (2n + 1, N) array
            The followers' protocol states ``[v; w; c]``.
        ze : empty array
            Per-in-edge states (none for this protocol).
        received : Received
            ``relative["xh"]`` is ``zeta_i`` (4.57).

        Returns
        -------
        tuple of two (p, N) arrays, or None
            ``(X(B^T S zeta_i), X(B^T Q w_i))`` (4.58); None with a boundary layer (``epsilon > 0``),
            when :meth:`derivative` evaluates them itself.
        """
        return None if self.smooth else self._switching(z, received)

    def derivative(self, own: Measurements, z: np.ndarray, ze: np.ndarray, received: Received, held):
        """Inputs and state rates of (4.56), with the sign correction of the class docstring.

        Parameters
        ----------
        own : Measurements
            The followers' measurements (``u_r`` the reference inputs of (4.5)).
        z : (2n + 1, N) array
            The followers' protocol states ``[v; w; c]``.
        ze : empty array
            Per-in-edge states (none for this protocol); returned as their rate.
        received : Received
            ``relative["s"]`` is ``pi_i``, ``relative["xh"]`` is ``zeta_i`` (4.57).
        held : tuple of two (p, N) arrays, or None
            The switching terms from :meth:`hold`; None to evaluate them at ``z``.

        Returns
        -------
        u : (p, N) array
            ``u_i = u_{i,r} + K v_i - alpha X(B^T S zeta_i)``.
        dz : (2n + 1, N) array
            ``[v_i'; w_i'; c_i']``.
        dze : empty array
            ``ze``.
        """
        g = self.gains
        n = g.agent.n
        B = g.agent.B
        x_zeta, x_w = held if held is not None else self._switching(z, received)
        rates = self._rates(z, received.relative["s"])
        # the switching terms: u_i - u_{i,r} = K v_i - alpha X_zeta enters w' through B (u_i - u_{i,r}),
        # and v' gets -alpha B [X_zeta + X_w] (sign corrected, see the class docstring)
        alpha_B_x_zeta = B @ (self.alpha * x_zeta)
        rates[:n] -= alpha_B_x_zeta + B @ (self.alpha * x_w)
        rates[n : 2 * n] -= alpha_B_x_zeta
        return own.u_r + g.K @ z[:n] - self.alpha * x_zeta, rates, ze
