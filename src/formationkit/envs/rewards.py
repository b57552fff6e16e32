"""The environments' default reward: minus one follower's formation error at the current time.

* Chapter 4: ``-||x_i - x_0 - h_i||``, the norm of the TVF tracking error (4.13).
* Chapter 3: ``-sqrt(H(p_i)^2 + D(p_i)^2)``, with ``H`` the in-plane implicit polynomial (3.3) (about the
  distance to the curve's cylinder) and ``D`` the signed distance to the curve's plane (3.12), both in force
  at ``t``: zero exactly on the curve.

A reward is a function of the environment's simulator and the follower; it may read the whole state (a
reward is the designer's, not the agent's: the agent's observation stays local).
"""

from __future__ import annotations

import numpy as np

from ..enums import MissionKind

__all__ = ["formation_error", "formation_error_reward"]


def formation_error(sim, agent: int) -> float:
    """Follower ``agent``'s formation error at ``sim.t`` (see the module docstring), >= 0.

    Parameters
    ----------
    sim : Simulator
        The run (NumPy engine).
    agent : int
        The follower, ``1..N``.
    """
    mission, t = sim.runtime.mission, sim.t
    if sim.plan.scenario.mission_kind == MissionKind.TVF:
        x = mission.formation_states(sim.state)
        h, _ = mission.references(t)
        return float(np.linalg.norm(x[:, agent] - x[:, 0] - h[:, agent]))
    p = mission.views(sim.state)[1][:, agent - 1 : agent]
    law = mission.law
    return float(np.hypot(law.ipf(p, t)[0], law.plane_distance(p, t)[0]))


def formation_error_reward(sim, agent: int) -> float:
    """The default reward, ``-formation_error(sim, agent)``.

    Parameters
    ----------
    sim : Simulator
        The run (NumPy engine).
    agent : int
        The follower, ``1..N``.
    """
    return -formation_error(sim, agent)
