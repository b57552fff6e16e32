"""``CentralizedEnv``: a :class:`~formationkit.envs.parallel.FormationEnv` as one Gymnasium agent, for
centralized training.

The observation is every follower's observation concatenated in follower order (``agent_1`` first); the
action is the joint command, the followers' commands concatenated in the same order (an all-NaN block
leaves that follower's protocol in command); the reward is the sum of the followers' rewards.  The
episode terminates when the parallel one does (divergence, or its ``terminate``) and is truncated at
``t_end``.
"""

from __future__ import annotations

from typing import ClassVar

import gymnasium
import numpy as np
from gymnasium import spaces

from .parallel import FormationEnv

__all__ = ["CentralizedEnv"]


class CentralizedEnv(gymnasium.Env):
    """A :class:`FormationEnv`'s followers as one agent (see the module docstring).

    Parameters
    ----------
    scenario : str, Path, Scenario or FormationEnv
        What :class:`FormationEnv` takes, or one already built.
    **options
        :class:`FormationEnv`'s keyword arguments (with a name, a path or a Scenario).

    Attributes
    ----------
    parallel : FormationEnv
        The multi-agent environment it drives.
    """

    metadata: ClassVar[dict] = {"render_modes": []}

    def __init__(self, scenario, **options) -> None:
        self.parallel = scenario if isinstance(scenario, FormationEnv) else FormationEnv(scenario, **options)
        env = self.parallel
        agents = env.possible_agents
        sizes = [env.observation_space(a).shape[0] for a in agents]
        self._splits = np.cumsum([env.command_size] * len(agents))[:-1]
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(sum(sizes),), dtype=np.float64)
        one = env.action_space(agents[0])
        self.action_space = spaces.Box(np.tile(one.low, len(agents)), np.tile(one.high, len(agents)), dtype=np.float64)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """A new episode (:meth:`FormationEnv.reset` with ``seed``); ``(observation, info)``.

        Parameters
        ----------
        seed : int, optional
            The episode's seed (the scenario's when None).
        options : dict, optional
            Unused.
        """
        super().reset(seed=seed)
        observations, _ = self.parallel.reset(seed=seed)
        return self._joint(observations), self._info()

    def step(self, action):
        """Apply the joint command; ``(observation, reward, terminated, truncated, info)``.

        Parameters
        ----------
        action : array or None
            The followers' commands concatenated (None or NaN blocks: their protocols' commands).
        """
        env = self.parallel
        agents = env.possible_agents
        if action is None:
            parts = [None] * len(agents)
        else:
            u = np.asarray(action, dtype=float).reshape(-1)
            if u.size != self.action_space.shape[0]:
                raise ValueError(
                    f"CentralizedEnv.step: action of size {u.size}: expected {self.action_space.shape[0]} numbers"
                )
            parts = np.split(u, self._splits)
        observations, rewards, terminations, truncations, _ = env.step(dict(zip(agents, parts)))
        terminated = any(terminations.values())
        truncated = any(truncations.values()) and not terminated
        return self._joint(observations), float(sum(rewards.values())), terminated, truncated, self._info()

    def _joint(self, observations: dict) -> np.ndarray:
        return np.concatenate([observations[a] for a in self.parallel.possible_agents])

    def _info(self) -> dict:
        return self.parallel._info()
