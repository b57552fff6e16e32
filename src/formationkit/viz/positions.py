"""Where the vehicles are, for drawing: declared world positions, else the output plane."""

from __future__ import annotations

import numpy as np
import xarray as xr

from ..plants.base import SignalRole, declared_signals

__all__ = ["world_positions"]


def world_positions(ds: xr.Dataset) -> tuple[np.ndarray, bool]:
    """``(positions (time, agent, 3), three_d)`` of a run's Dataset.

    A signal with role ``POSITION`` gives the world position of the nodes whose
    plant declares it; every other node is drawn at its first two outputs
    ``y_i`` with ``Z = 0`` (planar agents), or at the origin for a run without outputs.  ``three_d`` is True
    when any plant declares a position.
    """
    pos = np.zeros((ds.sizes["time"], ds.sizes["agent"], 3))
    if "y" in ds:
        y = np.asarray(ds["y"].values, dtype=float)
        pos[..., : min(2, y.shape[2])] = y[..., :2]
    declared = [s.name for s in declared_signals(ds.data_vars) if s.role is SignalRole.POSITION]
    if not declared:
        return pos, False
    world = ds[declared[0]].transpose("time", "agent", ...).values
    return np.where(np.isfinite(world), world, pos), True
