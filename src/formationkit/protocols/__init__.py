"""Control laws: chapter 4's protocols (4.11), (4.25), (4.34), (4.56), chapter 2's UAV-UGV law and chapter
3's deployment law, with what they transmit and receive."""

from __future__ import annotations

from ..exports import lazy_exports

__all__, __getattr__, __dir__ = lazy_exports(
    __name__,
    {
        "Message": "base",
        "Field": "base",
        "Measurements": "base",
        "Received": "base",
        "Protocol": "base",
        "EdgeAdaptiveProtocol": "edge_adaptive",
        "FullAccessProtocol": "full_access",
        "ObserverProtocol": "observer_tvf",
        "LeaderInputProtocol": "observer_tvf",
        "UavUgvLaw": "uav_ugv",
        "SpaceDeploymentLaw": "space_deployment",
    },
)
