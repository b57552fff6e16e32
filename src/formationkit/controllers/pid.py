"""Batched continuous-time PID (2.48) with a filtered derivative and back-calculation anti-windup.

The controller's memory is an explicit state array, so that it is integrated
by the same Runge-Kutta step as the vehicle.  For ``k`` channels (say roll and
pitch) of ``m`` vehicles sharing one set of gains the state is component-major
``(2k, m)``: rows ``0..k-1`` are the error integrals ``xi``, rows ``k..2k-1``
the derivative-filter states ``xf``.

Output::

    u = kp e + ki xi + D

with the derivative term ``D`` either

* filtered error derivative, ``D = kd s / (tau s + 1) e``:
  ``D = kd (e - xf) / tau``, ``xf' = (e - xf) / tau``  (``rate`` not given);
* filtered measured rate, ``D = kd / (tau s + 1) rate``:
  ``D = kd xf``, ``xf' = (rate - xf) / tau``, or ``D = kd rate`` when
  ``tau == 0``  (``rate`` given, e.g. ``-phid``: derivative on measurement,
  which avoids the derivative kick of a jumping reference).

Anti-windup by back-calculation (Astrom and Hagglund): with the achieved
output ``u_sat`` (clipped to the limits, or what the actuator delivered),
``xi' = e + (u_sat - u) / (ki T_t)``; ``T_t`` defaults to ``sqrt(T_i T_d)``
(``T_i`` without derivative action).  The right-hand side stays continuous,
as RK4 needs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import ModelError

__all__ = ["PidGains"]


def _number(name: str, value, *, minimum: float | None = 0.0, allow_inf: bool = False) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ModelError(f"{name} = {value!r}: expected a number") from None
    if math.isnan(v) or (not allow_inf and not math.isfinite(v)):
        raise ModelError(f"{name} = {value!r}: expected a finite number")
    if minimum is not None and v < minimum:
        raise ModelError(f"{name} = {value!r}: expected a number >= {minimum}")
    return v


@dataclass(frozen=True)
class PidGains:
    """Gains of one PID loop, parallel form ``u = kp e + ki int e + kd de/dt``.

    Parameters
    ----------
    kp, ki, kd : float
        Proportional, integral [1/s] and derivative [s] gains, >= 0 (units of
        the output per unit of error).
    tau : float
        Derivative-filter time constant [s], >= 0; 0 is allowed only with a
        measured ``rate`` (no filter).
    u_min, u_max : float
        Output limits (``-inf``/``inf`` for none), ``u_min < u_max``.
    tracking_tau : float or None
        Back-calculation time constant ``T_t`` [s] > 0; None for
        ``sqrt(T_i T_d)`` (or ``T_i`` when ``kd == 0``).
    name : str
        The loop's own label, used in error messages (``"cascade.attitude"``:
        ``cascade.attitude.kp = -1.0: ...``); not a scenario key.

    Raises
    ------
    ModelError
        Negative gains or time constants, or ``u_min >= u_max``; the message
        names the gain (``pid.kp``, ``pid.tau`` ...).
    """

    kp: float
    ki: float = 0.0
    kd: float = 0.0
    tau: float = 0.01
    u_min: float = -math.inf
    u_max: float = math.inf
    tracking_tau: float | None = None
    name: str = "pid"

    def __post_init__(self) -> None:
        n = self.name
        for key in ("kp", "ki", "kd", "tau"):
            object.__setattr__(self, key, _number(f"{n}.{key}", getattr(self, key)))
        lo = _number(f"{n}.u_min", self.u_min, minimum=None, allow_inf=True)
        hi = _number(f"{n}.u_max", self.u_max, minimum=None, allow_inf=True)
        if not lo < hi:
            raise ModelError(f"{n}.u_min = {lo!r}, u_max = {hi!r}: expected u_min < u_max")
        object.__setattr__(self, "u_min", lo)
        object.__setattr__(self, "u_max", hi)
        if self.tracking_tau is None:
            tt = 0.0
            if self.ki > 0.0:
                Ti = self.kp / self.ki if self.kp > 0.0 else 1.0 / self.ki
                Td = self.kd / self.kp if self.kp > 0.0 else 0.0
                tt = math.sqrt(Ti * Td) if Td > 0.0 else Ti
        else:
            tt = _number(f"{n}.tracking_tau", self.tracking_tau)
            if tt <= 0.0:
                raise ModelError(f"{n}.tracking_tau = {self.tracking_tau!r}: expected a time constant > 0 [s]")
        object.__setattr__(self, "tracking_tau", tt)

    @classmethod
    def from_standard(cls, Kp: float, Ti: float = math.inf, Td: float = 0.0, **kwargs) -> PidGains:
        """Gains of the positional (standard) form (2.48), ``K_p [e + 1/T_i int e + T_d de/dt]``.

        Parameters
        ----------
        Kp : float
        Ti : float
            Integral time [s] > 0 (``inf`` for no integral action).
        Td : float
            Derivative time [s] >= 0.
        **kwargs
            ``tau``, ``u_min``, ``u_max``, ``tracking_tau``, ``name``.

        Raises
        ------
        ModelError
            ``Ti <= 0``, ``Td < 0``, or bad gains (see :class:`PidGains`).
        """
        name = kwargs.get("name", "pid")
        Ti = _number(f"{name}.Ti", Ti, allow_inf=True)
        if Ti <= 0.0:
            raise ModelError(f"{name}.Ti = {Ti!r}: expected an integral time > 0 [s] (inf for none)")
        Td = _number(f"{name}.Td", Td)
        return cls(kp=Kp, ki=(Kp / Ti if math.isfinite(Ti) else 0.0), kd=Kp * Td, **kwargs)

    # ------------------------------------------------------------------ state
    @staticmethod
    def initial_state(k: int, m: int) -> np.ndarray:
        """Zero state ``(2k, m)`` for ``k`` channels of ``m`` vehicles."""
        return np.zeros((2 * k, m))

    def output(self, error: np.ndarray, state: np.ndarray, rate: np.ndarray | None = None) -> np.ndarray:
        """Unsaturated output ``u = kp e + ki xi + D``.

        Parameters
        ----------
        error : (k, m) array
        state : (2k, m) array
        rate : (k, m) array or None
            Derivative of the error taken from a measurement (e.g. ``-phid``);
            None to differentiate ``error`` through the filter.

        Returns
        -------
        (k, m) array
        """
        k = error.shape[0]
        xi, xf = state[:k], state[k:]
        return self.kp * error + self.ki * xi + self._derivative_term(error, xf, rate)

    def saturate(self, u: np.ndarray) -> np.ndarray:
        """``u`` clipped to ``[u_min, u_max]``."""
        if self.u_min == -math.inf and self.u_max == math.inf:
            return u
        return np.minimum(np.maximum(u, self.u_min), self.u_max)

    def state_derivative(
        self,
        error: np.ndarray,
        state: np.ndarray,
        u_unsaturated: np.ndarray,
        u_saturated: np.ndarray,
        rate: np.ndarray | None = None,
    ) -> np.ndarray:
        """``d state / dt`` ``(2k, m)``: integrator with back-calculation, derivative filter."""
        k = error.shape[0]
        xf = state[k:]
        out = np.empty_like(state, dtype=float)
        if self.ki > 0.0:
            out[:k] = error + (u_saturated - u_unsaturated) * (1.0 / (self.ki * self.tracking_tau))
        else:
            out[:k] = 0.0
        if self.tau > 0.0:
            signal = error if rate is None else rate
            out[k:] = (signal - xf) * (1.0 / self.tau)
        else:
            out[k:] = 0.0
        return out

    def _derivative_term(self, error, xf, rate):
        if self.kd == 0.0:
            return 0.0
        if rate is None:
            if self.tau == 0.0:
                raise ModelError(
                    f"{self.name}.tau = 0 with derivative action on the error: expected a filter time "
                    f"constant tau > 0, or pass the measured rate"
                )
            return (self.kd / self.tau) * (error - xf)
        if self.tau == 0.0:
            return self.kd * rate
        return self.kd * xf
