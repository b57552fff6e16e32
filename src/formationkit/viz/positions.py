"""Where the vehicles are, for drawing: declared world positions, else the output plane."""

from __future__ import annotations

import numpy as np
import xarray as xr

from ..plants.base import SignalRole, declared_signals

__all__ = ["desired_formation", "world_positions"]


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


def desired_formation(ds: xr.Dataset, pos: np.ndarray) -> np.ndarray:
    """The desired formation at every saved time, ``(time, k, 3)``, drawn next to the positions ``pos``.

    Chapter 4: the leader plus each follower's offset, ``y_0 + C h_i`` in the output plane
    (Definition 4.10: ``y_i - output_error_i``), placed around the leader's world position
    (``k = N`` points, follower order).  Chapters 2 and 3: the desired ``curve`` itself (chapter 2's
    at ``Z = 0``, chapter 3's in space; ``k`` curve points).
    """
    if "curve" in ds:
        curve = np.asarray(ds["curve"].values, dtype=float)
        if curve.shape[2] == 2:  # a curve in the ground plane (chapter 2)
            curve = np.concatenate([curve, np.zeros(curve.shape[:2] + (1,))], axis=2)
        return curve
    y = np.asarray(ds["y"].values, dtype=float)
    offsets = y[:, 1:, :2] - np.asarray(ds["output_error"].values, dtype=float)[:, 1:, :2] - y[:, :1, :2]
    desired = np.repeat(pos[:, :1, :], pos.shape[1] - 1, axis=1).copy()
    desired[..., : offsets.shape[2]] += offsets
    return desired
