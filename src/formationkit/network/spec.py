"""What an imperfect network is, as data (the designed ``[network]`` table of a scenario)."""

from __future__ import annotations

from dataclasses import dataclass

from .history import PiecewiseDelay
from .schedule import TopologySchedule

__all__ = ["NetworkSpec"]


@dataclass(frozen=True, eq=False)
class NetworkSpec:
    """The effects a :class:`~formationkit.network.channel.NetworkChannel` applies; no run state.

    Attributes
    ----------
    schedule : TopologySchedule or None
        Graphs in force over time, faults folded in.
    link_range : tuple (radius [m], hysteresis [m]) or None
        Distance-based links between every pair of agents (and the leader).
    output_delay : PiecewiseDelay or None
        Delay of every received message [s].
    input_delay : PiecewiseDelay or None
        Delay between a follower's control law and its actuators [s].
    loss : scenario ``Loss`` table or None
    noise_std : float
        Standard deviation of the Gaussian noise on measured outputs.
    horizon : float
        Longest output delay over the run [s] (sizes the history buffers).
    input_horizon : float
        Longest input delay over the run [s].
    """

    schedule: TopologySchedule | None = None
    link_range: tuple[float, float] | None = None
    output_delay: PiecewiseDelay | None = None
    input_delay: PiecewiseDelay | None = None
    loss: object = None
    noise_std: float = 0.0
    horizon: float = 0.0
    input_horizon: float = 0.0

    @property
    def time_varying(self) -> bool:
        return self.schedule is not None or self.link_range is not None

    @property
    def channel_effects(self) -> bool:
        """True if messages are not delivered as on the perfect network (the input delay aside)."""
        return self.time_varying or self.output_delay is not None or self.loss is not None or self.noise_std > 0
