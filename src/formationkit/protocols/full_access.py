"""Protocol (4.25): directed graph, every follower hears the leader (Theorem 4.18)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .base import Field, Measurements, Message, Received
from .common import ObserverGains, column_dot, quadratic_form

__all__ = ["FullAccessProtocol"]


@dataclass(frozen=True, eq=False)
class FullAccessProtocol:
    """Protocol (4.25) with ``mu_i = e_i^T P^-1 e_i`` made implementable.

    For follower ``i``::

        u_i  = u_{i,r} + K v_i
        v_i' = (A + BK) v_i + F (c_i + mu_i) pi_i
        c_i' = (cbar_i - y_i0)^T (cbar_i - y_i0)                      (Gamma = I)
        pi_i = sum_j a_ij (cbar_ij - y_ij) + a_i0 (cbar_i - y_i0)     (4.12)

    (the coupling weight adapts on the leader-relative term only, as printed in
    (4.25); every follower hears the leader).

    Theorem 4.18 takes ``mu_i = e_i^T P^-1 e_i`` with ``e_i = x_tilde_i - v_i``,
    which no agent can compute from outputs.  Because *every* follower hears
    the leader here, ``C x_tilde_i = y_i - y_0 - C h_i`` is measured, so each
    follower runs a Luenberger observer of its own TVF error::

        xhat_i' = A xhat_i + B (u_i - u_{i,r}) + F (C xhat_i - (y_i - y_0 - C h_i))

    (``A + F C`` Hurwitz by (4.55)) and uses ``mu_i = (xhat_i - v_i)^T P^-1 (xhat_i - v_i)``.
    As Remark 4.19 says, agents exchange the observer state ``v_j`` (``n``
    floats) and ``y_j - C h_j`` (``q`` floats).

    Parameters
    ----------
    gains : ObserverGains
        ``Q = P^-1`` from LMI (4.15), ``F = -P C^T``.
    """

    gains: ObserverGains

    equation = "(4.25)"
    uses_state = False
    needs_relative = True
    needs_heard = False
    needs_edges = False
    needs_leader_difference = True
    smooth = True
    edge_fields = ()

    @property
    def messages(self) -> tuple[Message, ...]:
        a = self.gains.agent
        return (
            Message("v", a.n, "distributed observer state v_j (leader: 0)"),
            Message("yh", a.q, "y_j - C h_j (leader: y_0)"),
        )

    @property
    def fields(self) -> tuple[Field, ...]:
        n = self.gains.agent.n
        return (
            Field("v", n, "distributed observer of the TVF error"),
            Field("xhat", n, "local observer of the own TVF error x_i - x_0 - h_i"),
            Field("c", 1, "adaptive coupling weight c_i"),
        )

    def transmit(self, own: Measurements, z: np.ndarray) -> dict[str, np.ndarray]:
        """What every node sends (Remark 4.19): its observer state ``v_j`` and ``y_j - C h_j``.

        Parameters
        ----------
        own : Measurements
            Measurements of nodes ``0..N`` (column 0 the leader, ``h_0 = 0``).
        z : (2n + 1, N+1) array
            Protocol states ``[v; xhat; c]`` of nodes ``0..N`` (the leader's are zero).

        Returns
        -------
        dict of str to array
            ``"v"``: ``(n, N+1)``; ``"yh"``: ``(q, N+1)`` (the leader's ``y_0``).
        """
        a = self.gains.agent
        return {"v": z[: a.n], "yh": own.y - a.output(own.h)}

    def hold(self, own, z, ze, received):
        """Nothing to hold: (4.25) is smooth.

        Parameters
        ----------
        own : Measurements
            The followers' measurements.
        z : (2n + 1, N) array
            The followers' protocol states ``[v; xhat; c]``.
        ze : empty array
            Per-in-edge states (none for this protocol).
        received : Received
            The in-neighbours' messages.

        Returns
        -------
        None
        """
        return None

    def derivative(self, own: Measurements, z: np.ndarray, ze: np.ndarray, received: Received, held):
        """Inputs and state rates of (4.25) with the local observer ``xhat_i`` (class docstring).

        Parameters
        ----------
        own : Measurements
            The followers' measurements (``u_r`` the reference inputs of (4.5)).
        z : (2n + 1, N) array
            The followers' protocol states ``[v; xhat; c]``.
        ze : empty array
            Per-in-edge states (none for this protocol); returned as their rate.
        received : Received
            ``relative["v"]``, ``relative["yh"]`` give ``pi_i`` (4.12); ``from_leader["yh"]`` the
            leader-relative term.
        held : None
            Unused (the protocol is smooth).

        Returns
        -------
        u : (p, N) array
            ``u_i = u_{i,r} + K v_i``.
        dz : (2n + 1, N) array
            ``[v_i'; xhat_i'; c_i']``.
        dze : empty array
            ``ze``.
        """
        g = self.gains
        a = g.agent
        n = a.n
        v, xhat, c = z[:n], z[n : 2 * n], z[2 * n]
        pi = a.output(received.relative["v"]) - received.relative["yh"]
        mu = quadratic_form(xhat - v, g.Q)
        du = g.K @ v
        out = np.empty_like(z)
        out[:n] = g.observer_rate(v, c + mu, pi)
        out[n : 2 * n] = a.A @ xhat + a.B @ du + g.F @ (a.output(xhat) - received.from_leader["yh"])
        leader_term = a.output(v) - received.from_leader["yh"]  # cbar_i - y_i0 = C v_i - (y_i - C h_i - y_0)
        out[2 * n] = column_dot(leader_term, leader_term)
        return own.u_r + du, out, ze
