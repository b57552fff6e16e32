"""Learning environments on formationkit's runs: a PettingZoo ``ParallelEnv`` whose agents are a scenario's
followers (:class:`FormationEnv`), a Gymnasium single-agent wrapper for centralized training
(:class:`CentralizedEnv`), and :func:`protocol_policy`, which acts exactly as the built-in protocol.

Needs the optional extra: ``pip install 'formationkit[envs]'`` (PettingZoo and Gymnasium); nothing else in
formationkit imports them.
"""

from __future__ import annotations

try:
    import gymnasium  # noqa: F401
    import pettingzoo  # noqa: F401
except ImportError as err:  # pragma: no cover - the extra is installed for the tests
    raise ImportError(
        f"formationkit.envs needs PettingZoo and Gymnasium ({err.name} is missing): pip install 'formationkit[envs]'"
    ) from err

from .centralized import CentralizedEnv
from .observation import AgentObservation
from .parallel import FormationEnv, agent_name, protocol_policy
from .rewards import formation_error, formation_error_reward

__all__ = [
    "AgentObservation",
    "CentralizedEnv",
    "FormationEnv",
    "agent_name",
    "formation_error",
    "formation_error_reward",
    "protocol_policy",
]
