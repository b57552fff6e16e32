"""``plot_run``: the figures of any run, chosen by what the run is (chapter 4's TVF tracking, chapter 2's mission)."""

from __future__ import annotations

import pathlib

import xarray as xr

from .mission import plot_mission
from .plots import plot_tvf_run
from .space import plot_space

__all__ = ["plot_run"]


def plot_run(ds: xr.Dataset, directory: pathlib.Path | str) -> list[pathlib.Path]:
    """Write the PNG figures of one run into ``directory`` and return their paths.

    A chapter-2 mission (``ds.attrs["mission"]``) gets :func:`~formationkit.viz.mission.plot_mission`, a
    chapter-3 one (``ds.attrs["mission"] == "space-curve"``) :func:`~formationkit.viz.space.plot_space`,
    every other run :func:`~formationkit.viz.plots.plot_tvf_run`.

    Parameters
    ----------
    ds : xarray.Dataset
        The run's record (``Trajectory.dataset``, or ``trajectory.nc`` opened).
    directory : str or pathlib.Path
        Where the figures are written; created if missing.

    Returns
    -------
    list of pathlib.Path
        The files written.
    """
    if ds.attrs.get("mission") == "space-curve":
        return plot_space(ds, directory)
    if ds.attrs.get("mission"):
        return plot_mission(ds, directory)
    return plot_tvf_run(ds, directory)
