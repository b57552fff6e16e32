"""Naive reference for chapter 2's deployment (task 1): a Python loop over robots.

This is the straightforward implementation the batched mission runtime is
measured against (``formationkit bench``, the ``unicycles-deployment`` entry,
so it ships with the package) and cross-checked with
(``tests/test_bench_unicycles.py``): the same equations, the same RK4, one
robot at a time, scalars only:

* the reference particle's flow (2.22), ``p_r' = F(p_r)``, from
  ``H.value_and_gradient`` at that one particle;
* the filter ``tau_f p_f' = p_r - p_f``;
* the virtual unicycle (2.17)-(2.18) (corrected, E4, with the rest fade of
  :func:`~formationkit.controllers.unicycle.turn_rate`);
* the robot-frame error (2.23) (E5) and the command (2.24);
* the kinematics (2.11) of a robot that tracks its command perfectly
  (``[groups.params] loop = "kinematic"``).

A kinematic robot's velocity rows integrate the command's rate, which the
runtime takes as a one-sided difference along the flow (step ``h = 1e-6`` s,
see :mod:`formationkit.sim.uav_ugv`); the loop here does the same per robot,
since it changes the state.  The leader (one node, not what is measured) is
advanced with its own plant's derivative; in task 1 its broadcast does not
enter the robots' law.  It is deliberately not vectorized over robots; it is
not used by formationkit itself.
"""

from __future__ import annotations

import math

import numpy as np

from ..controllers.unicycle import REST_SPEED
from ..errors import SimulationError
from ..plants.unicycle import InnerLoop
from ..sim.uav_ugv import _H

__all__ = ["simulate_naive_unicycles"]

# numpy's functions, on scalars here, round like the batched law's; the C library's (math) can differ by an ulp
# (atan2 does on common platforms; sin and cos where numpy has its own SIMD kernels), which the command's
# one-sided difference (step 1e-6 s) would magnify to ~1e-10 in the velocity rows.
_atan2, _cos, _sin = np.arctan2, np.cos, np.sin


def simulate_naive_unicycles(runtime, X0: np.ndarray, dt: float, n_steps: int) -> np.ndarray:
    """Integrate a :class:`~formationkit.sim.uav_ugv.UavUgvRuntime` of kinematic unicycles in task 1 with RK4,
    robot by robot.

    Only the runtime's layout (where each robot's posture, velocities and fields live in the flat
    vector), its law's parameters and its leader's plant are borrowed.  Returns the final flat state
    in the runtime's layout.

    Raises
    ------
    SimulationError
        The robots are not kinematic, or the run reaches the task switch (only task 1 is implemented).
    """
    mission = runtime.mission  # the chapter's closed loop: its views of the flat state
    law = mission.law
    robots = mission.robots
    if robots.loop is not InnerLoop.KINEMATIC:
        raise SimulationError(
            f"the naive deployment loop needs kinematic robots (loop = 'kinematic'), got loop = {robots.loop.value!r}"
        )
    if n_steps * dt + _H >= law.switch_time:
        raise SimulationError(
            f"the naive deployment loop covers task 1 only: {n_steps} steps of {dt:g} s reach "
            f"switch_time = {law.switch_time:g} s"
        )
    H = law.H
    lam, eps, tau_f = law.lambda1, law.epsilon, law.filter_time
    Kx, Ky, Kth, Kv = law.gains.Kx, law.gains.Ky, law.gains.Ktheta, law.gains.Kv
    d = robots.model.params.offset
    rest2 = REST_SPEED**2
    N = mission.N
    zero_input = np.zeros((2, 1))

    def command(x, y, th, prx, pry, pfx, pfy):
        """(2.22), filter, (2.17)-(2.18), (2.23), (2.24) for one robot: ``v_c, w_c`` and ``z' = [F, p_f']``."""
        value, grad = H.value_and_gradient(prx, pry)
        gx, gy = float(grad[0]), float(grad[1])
        k = -lam * float(value) / (gx * gx + gy * gy + eps)
        Fx, Fy = k * gx, k * gy
        pdx, pdy = (prx - pfx) / tau_f, (pry - pfy) / tau_f
        pddx, pddy = (Fx - pdx) / tau_f, (Fy - pdy) / tau_f
        speed2 = pdx * pdx + pdy * pdy
        theta_r = float(_atan2(pdy, pdx) if speed2 > 0 else _atan2(Fy, Fx))
        v_r = math.sqrt(speed2)
        w_r = (pdx * pddy - pdy * pddx) / (speed2 + rest2)
        c, s = float(_cos(th)), float(_sin(th))
        dx, dy = pfx - x, pfy - y
        ex, ey, eth = c * dx + s * dy, -s * dx + c * dy, theta_r - th
        v_c = v_r * float(_cos(eth)) + Kx * ex
        w_c = w_r + (v_r + Kv) * (Ky * ey + Kth * float(_sin(eth)))
        return v_c, w_c, Fx, Fy, pdx, pdy

    def rhs(t, X):
        dX = np.zeros_like(X)
        L, R, z = mission.views(X)
        dL, dR, dz = mission.views(dX)
        mission.leader.derivative_into(t, dL, L, zero_input)  # the leader (not measured)
        h = -_H if (not law.in_task2(t) and law.in_task2(t + _H)) else _H
        for j in range(N):
            x, y, th = float(R[0, j]), float(R[1, j]), float(R[2, j])
            prx, pry, pfx, pfy = float(z[0, j]), float(z[1, j]), float(z[2, j]), float(z[3, j])
            v, w, Fx, Fy, pdx, pdy = command(x, y, th, prx, pry, pfx, pfy)
            c, s = float(_cos(th)), float(_sin(th))
            xd, yd, thd = c * v - d * s * w, s * v + d * c * w, w  # (2.11), v = v_c (kinematic)
            vh, wh, _, _, _, _ = command(
                x + h * xd, y + h * yd, th + h * thd, prx + h * Fx, pry + h * Fy, pfx + h * pdx, pfy + h * pdy
            )
            dR[0, j], dR[1, j], dR[2, j] = xd, yd, thd
            dR[3, j], dR[4, j] = (vh - v) / h, (wh - w) / h  # the velocity rows follow the command
            dz[0, j], dz[1, j], dz[2, j], dz[3, j] = Fx, Fy, pdx, pdy
        return dX

    # RK4 summed in the engine's order (sim/integrators.rk4_step): the velocity rows integrate a difference
    # quotient with step 1e-6 s, which turns an ulp of the postures into ~1e-10 there.
    X = np.array(X0, dtype=float)
    for k in range(n_steps):
        t, t_next = k * dt, (k + 1) * dt
        step = t_next - t
        k1 = rhs(t, X)
        k2 = rhs(t + 0.5 * step, X + (0.5 * step) * k1)
        k3 = rhs(t + 0.5 * step, X + (0.5 * step) * k2)
        k4 = rhs(t_next, X + step * k3)
        X = X + (step / 6.0) * (2.0 * (k2 + k3) + k1 + k4)
    return X
