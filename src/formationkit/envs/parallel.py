"""``FormationEnv``: a scenario's followers as the agents of a PettingZoo ``ParallelEnv``.

The environment holds a :class:`~formationkit.Simulator` on the NumPy engine.  Agent ``"agent_i"`` is
follower ``i``; its observation is :class:`~formationkit.envs.observation.AgentObservation` (its own
measurement, its protocol's state, the messages it received: never another agent's state), its action is
its command (:meth:`~formationkit.Simulator.set_command`: the model input ``u_i`` of (4.4) in chapter 4, the
point's velocity (3.5) in chapter 3).  An action of ``None``, an all-NaN vector, or no entry for the
agent, leaves its protocol in command: :func:`protocol_policy` then runs the built-in protocol exactly.
One :meth:`~FormationEnv.step` is ``action_steps`` simulator steps with the commands held.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import ClassVar

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from ..enums import Engine
from ..errors import SimulationError
from ..scenarios.load import load_scenario
from ..scenarios.schema import Scenario
from ..sim.recording import Status
from ..sim.simulator import Simulator
from ..synthesis.plan import design
from .observation import AgentObservation
from .rewards import formation_error_reward

__all__ = ["FormationEnv", "protocol_policy", "agent_name"]


def agent_name(i: int) -> str:
    """The agent id of follower ``i``: ``"agent_i"``.

    Parameters
    ----------
    i : int
        The follower, ``1..N``.
    """
    return f"agent_{int(i)}"


class FormationEnv(ParallelEnv):
    """A scenario's followers as a PettingZoo parallel environment (see the module docstring).

    Parameters
    ----------
    scenario : str, Path or Scenario
        A built-in name, a ``.toml`` path, or a parsed scenario (chapters 3 and 4: chapter 2's commands
        cannot be set from outside yet).
    overrides : sequence of str, optional
        ``KEY=VALUE`` as ``--set`` takes them (a name or a path only).
    action_steps : int, optional
        Simulator steps per environment step, the commands held (default 1: one step of ``dt``).
    action_bound : float, optional
        The action space is ``[-action_bound, action_bound]`` per component (default: unbounded).  Actions
        are not clipped: any finite command is applied.
    reward : callable, optional
        ``reward(simulator, i) -> float`` after each step (default
        :func:`~formationkit.envs.rewards.formation_error_reward`: minus the agent's formation error).
    terminate : callable, optional
        ``terminate(simulator) -> bool`` after each step: True ends the episode for every agent
        (terminated).  A diverged run always terminates; reaching ``t_end`` truncates.

    Attributes
    ----------
    plan : Plan
        The designed scenario (once, at construction).
    simulator : Simulator
        The run of the current episode (a new one at every :meth:`reset`).
    """

    metadata: ClassVar[dict] = {"name": "formationkit_v0", "render_modes": []}

    def __init__(
        self,
        scenario: str | Path | Scenario,
        *,
        overrides: Sequence[str] = (),
        action_steps: int = 1,
        action_bound: float | None = None,
        reward: Callable | None = None,
        terminate: Callable | None = None,
    ) -> None:
        if isinstance(scenario, Scenario):
            if overrides:
                raise ValueError("FormationEnv: overrides apply to a scenario's name or path, not a parsed Scenario")
        else:
            scenario = load_scenario(scenario, overrides)
        if isinstance(action_steps, bool) or not isinstance(action_steps, (int, np.integer)) or action_steps < 1:
            raise ValueError(f"FormationEnv: action_steps = {action_steps!r}: expected an integer >= 1")
        if action_bound is not None and not (np.isfinite(action_bound) and action_bound > 0):
            raise ValueError(f"FormationEnv: action_bound = {action_bound!r}: expected a finite number > 0, or None")
        plan = design(scenario)
        self.plan = dataclasses.replace(plan, settings=dataclasses.replace(plan.settings, engine=Engine.NUMPY))
        self.action_steps = int(action_steps)
        self.reward = formation_error_reward if reward is None else reward
        self.terminate = terminate
        self.simulator = Simulator(self.plan, rng=np.random.default_rng(scenario.seed))
        size = getattr(self.simulator.runtime.mission, "command_size", None)
        if size is None:
            raise SimulationError(
                f"FormationEnv: the {scenario.mission_kind.value} mission's commands cannot be set from outside "
                "(Simulator.set_command takes chapters 3 and 4 only)"
            )
        self.command_size = size
        N = plan.topology.n_followers
        self.possible_agents = [agent_name(i) for i in range(1, N + 1)]
        self.agents: list[str] = []
        self.views = {agent_name(i): AgentObservation(self.plan, i) for i in range(1, N + 1)}
        bound = np.inf if action_bound is None else float(action_bound)
        self.observation_spaces = {
            a: spaces.Box(-np.inf, np.inf, shape=(v.size,), dtype=np.float64) for a, v in self.views.items()
        }
        self.action_spaces = {
            a: spaces.Box(-bound, bound, shape=(size,), dtype=np.float64) for a in self.possible_agents
        }
        self.state_space = spaces.Box(-np.inf, np.inf, shape=(self.simulator.runtime.size,), dtype=np.float64)

    # ------------------------------------------------------------------ spaces
    def observation_space(self, agent: str) -> spaces.Box:
        """The agent's observation space (the same object at every call).

        Parameters
        ----------
        agent : str
            ``"agent_i"``.
        """
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Box:
        """The agent's action space, its command (the same object at every call).

        Parameters
        ----------
        agent : str
            ``"agent_i"``.
        """
        return self.action_spaces[agent]

    def layout(self, agent: str) -> dict[str, slice]:
        """Where each entry sits in the agent's observation (:attr:`AgentObservation.layout`).

        Parameters
        ----------
        agent : str
            ``"agent_i"``.
        """
        return dict(self.views[agent].layout)

    # ------------------------------------------------------------------ episode
    def reset(self, seed: int | None = None, options: dict | None = None):
        """A new episode: a fresh simulator at ``t = 0`` whose randomness (initial samples, network loss and
        noise) comes from ``numpy.random.default_rng(seed)`` (the scenario's seed when None, as
        ``formationkit run``); ``(observations, infos)``.

        Parameters
        ----------
        seed : int, optional
            The episode's seed.
        options : dict, optional
            Unused (PettingZoo's signature).
        """
        seed = self.plan.scenario.seed if seed is None else seed
        self.simulator = Simulator(self.plan, rng=np.random.default_rng(seed))
        self.agents = list(self.possible_agents)
        return self._observations(), {a: self._info() for a in self.agents}

    def step(self, actions: dict):
        """Apply the agents' commands for ``action_steps`` steps; ``(observations, rewards, terminations,
        truncations, infos)``.

        Parameters
        ----------
        actions : dict of str to array or None
            Each agent's command; None, an all-NaN vector or no entry: its protocol's own command.

        Raises
        ------
        ValueError
            An unknown agent, a command of the wrong size, or non-finite but not all NaN.
        SimulationError
            The episode is over (:meth:`reset` first).
        """
        if not self.agents:
            raise SimulationError("FormationEnv.step: the episode is over (reset first)")
        unknown = set(actions) - set(self.agents)
        if unknown:
            raise ValueError(f"FormationEnv.step: actions for {sorted(unknown)}: expected agents of {self.agents}")
        sim = self.simulator
        for n, agent in enumerate(self.possible_agents, start=1):
            sim.set_command(n, _command(actions.get(agent), agent))
        sim.step(self.action_steps)
        diverged = sim.done and sim.status.status != Status.FINISHED
        ended = diverged or (self.terminate is not None and bool(self.terminate(sim)))
        truncated = sim.done and not ended
        agents = self.agents
        observations = self._observations()
        rewards = {a: float(self.reward(sim, n)) for n, a in enumerate(self.possible_agents, start=1) if a in agents}
        terminations = dict.fromkeys(agents, ended)
        truncations = dict.fromkeys(agents, truncated)
        infos = {a: self._info() for a in agents}
        if ended or truncated:
            self.agents = []
        return observations, rewards, terminations, truncations, infos

    def observe(self, agent: str) -> np.ndarray:
        """The agent's observation now (a new array).

        Parameters
        ----------
        agent : str
            ``"agent_i"``.
        """
        return self.views[agent](self.simulator)

    def state(self) -> np.ndarray:
        """The whole closed-loop state (for a centralized critic; no agent observes it)."""
        return np.array(self.simulator.state)

    def trajectory(self):
        """The episode so far as ``simulate`` would record it (:meth:`formationkit.Simulator.trajectory`)."""
        return self.simulator.trajectory()

    def render(self):
        """No rendering (``formationkit view`` draws a recorded run)."""
        return None

    def close(self) -> None:
        """Nothing to release."""

    def _observations(self) -> dict[str, np.ndarray]:
        return {a: self.observe(a) for a in self.agents}

    def _info(self) -> dict:
        sim = self.simulator
        status = sim.status
        return {"t": sim.t, "status": None if status is None else status.status.value}


def _command(action, agent: str):
    """``None`` where the protocol keeps command (None or all NaN), else the action as a float vector."""
    if action is None:
        return None
    u = np.asarray(action, dtype=float).reshape(-1)
    if u.size and np.isnan(u).all():
        return None
    if not np.all(np.isfinite(u)):
        raise ValueError(f"FormationEnv.step: action of {agent} = {action!r}: expected finite numbers, or all NaN")
    return u


def protocol_policy(env) -> Callable:
    """A policy that acts exactly as the scenario's protocol: it leaves every agent's law in command.

    With it an episode is the scenario's run bit for bit (``formationkit run``, ``simulate`` on the NumPy
    engine): the commands are the law's own, evaluated at every stage of every step, not held.

    Parameters
    ----------
    env : FormationEnv or CentralizedEnv
        The environment it acts in.

    Returns
    -------
    callable
        ``policy(observations) -> actions``: for a :class:`FormationEnv`, ``{agent: None}`` for every live
        agent; for the single-agent wrapper, a joint action of NaN (every agent's protocol).
    """
    parallel = getattr(env, "parallel", None)
    if parallel is not None:  # the centralized wrapper: one joint action
        space = env.action_space

        def joint(observation):
            return np.full(space.shape, np.nan)

        return joint

    def act(observations):
        return dict.fromkeys(env.agents)

    return act
