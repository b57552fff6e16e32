"""Files: run directories, atomic writes, netCDF, contours."""

from __future__ import annotations

from ..exports import lazy_exports

__all__, __getattr__, __dir__ = lazy_exports(
    __name__,
    {
        "RunDirectory": "run_directory",
        "atomic_directory": "atomic",
        "atomic_file": "atomic",
        "read_dataset": "netcdf",
        "write_dataset": "netcdf",
        "read_contour": "contour",
    },
)
