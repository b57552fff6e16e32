"""Trajectories on disk: netCDF through h5netcdf, written atomically."""

from __future__ import annotations

from pathlib import Path

import xarray as xr

from ..errors import FormationError
from .atomic import atomic_file

__all__ = ["write_dataset", "read_dataset"]


def write_dataset(ds: xr.Dataset, path: str | Path) -> Path:
    """Write a run's Dataset to ``path`` (``trajectory.nc``), atomically."""
    with atomic_file(path, ".nc") as tmp:
        ds.to_netcdf(tmp, engine="h5netcdf")
    return Path(path)


def read_dataset(path: str | Path) -> xr.Dataset:
    """Load a saved ``trajectory.nc`` fully into memory (the file is closed on return).

    Raises
    ------
    FormationError
        If the file is missing or is not a netCDF file.
    """
    path = Path(path)
    if not path.is_file():
        raise FormationError(f"{path}: no such trajectory file")
    try:
        with xr.open_dataset(path, engine="h5netcdf") as ds:
            return ds.load()
    except (OSError, ValueError) as exc:
        raise FormationError(f"{path}: not a formationkit trajectory (netCDF) file ({exc})") from None
