"""``plot_run``: the figures of any run, chosen by its mission (chapter 4's TVF tracking, chapter 2's or 3's deployment)."""

from __future__ import annotations

import pathlib
from collections.abc import Callable

import xarray as xr

from ..enums import FigureSet, MissionKind
from .plots import plot_tvf_run
from .space import plot_space
from .uav_ugv import plot_uav_ugv

__all__ = ["plot_run"]


def plot_run(
    ds: xr.Dataset, directory: pathlib.Path | str, which: FigureSet | str = FigureSet.ALL
) -> list[pathlib.Path]:
    """Write the PNG figures of one run into ``directory`` and return their paths.

    The figures are the mission's (:data:`FIGURES`, by ``ds.attrs["mission"]``): chapter 4's
    :func:`~formationkit.viz.plots.plot_tvf_run`, chapter 2's :func:`~formationkit.viz.uav_ugv.plot_uav_ugv`,
    chapter 3's :func:`~formationkit.viz.space.plot_space`.

    Parameters
    ----------
    ds : xarray.Dataset
        The run's record (``Trajectory.dataset``, or ``trajectory.nc`` opened).
    directory : str or pathlib.Path
        Where the figures are written; created if missing (not when nothing is written).
    which : FigureSet or str
        ``"all"`` (the default: every figure of the mission and of its plants), ``"summary"`` (the
        mission's first two, about half a second each: see :class:`~formationkit.enums.FigureSet`) or
        ``"none"``.

    Returns
    -------
    list of pathlib.Path
        The files written.
    """
    return FIGURES[MissionKind.of(ds.attrs)](ds, directory, FigureSet(which))


FIGURES: dict[MissionKind, Callable[..., list[pathlib.Path]]] = {
    MissionKind.TVF: plot_tvf_run,
    MissionKind.UAV_UGV: plot_uav_ugv,
    MissionKind.SPACE_CURVE: plot_space,
}
"""The figures of each mission (the run's ``attrs["mission"]``): ``FIGURES[kind](ds, directory, which)``."""
