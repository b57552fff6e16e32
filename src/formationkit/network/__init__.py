"""The network between agents: link rules (who hears whom), effects (delay, loss, noise), the channel that
applies them, and what a run's network did (link states, traffic)."""

from __future__ import annotations

from ..exports import lazy_exports

__all__, __getattr__, __dir__ = lazy_exports(
    __name__,
    {
        "open_channel": "channel",
        "PerfectChannel": "channel",
        "NetworkChannel": "channel",
        "LinkRule": "rules",
        "FixedLinks": "rules",
        "ScheduledLinks": "rules",
        "RangeLinks": "rules",
        "NearestLinks": "rules",
        "OutputDelay": "effects",
        "PacketLoss": "effects",
        "OutputNoise": "effects",
        "NetworkSpec": "spec",
        "TopologySchedule": "schedule",
        "PiecewiseDelay": "history",
        "LinkState": "links",
        "LinkRecord": "links",
        "network_report": "accounting",
        "exchange_per_step": "accounting",
    },
)
