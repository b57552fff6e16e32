"""Trajectories on disk: netCDF through h5netcdf, written atomically."""

from __future__ import annotations

from pathlib import Path

import xarray as xr

from ..errors import FormationError
from .atomic import atomic_file

__all__ = ["CHUNK_BYTES", "COMPRESS_MIN_BYTES", "encoding_of", "read_dataset", "write_dataset"]

#: Numeric variables of at least this many bytes are written chunked and compressed.
COMPRESS_MIN_BYTES = 1 << 20
#: Target size of one chunk [bytes]: whole saved times, about 1 MiB of them.
CHUNK_BYTES = 1 << 20


def encoding_of(ds: xr.Dataset) -> dict:
    """The netCDF encoding of a run's Dataset: large numeric variables chunked along time and compressed.

    Chunks hold whole saved times (every agent and component of a time in one chunk), about
    :data:`CHUNK_BYTES` each, so reading a time window reads only its chunks; compression is
    deflate level 1 after the byte shuffle, lossless (values read back bit for bit), and several
    times smaller on trajectories whose agents move smoothly.  Small variables stay contiguous.
    """
    encoding = {}
    for name, var in ds.variables.items():
        if var.dtype.kind not in "fiu" or var.nbytes < COMPRESS_MIN_BYTES or var.ndim == 0:
            continue
        per_first = max(1, var.nbytes // max(1, var.shape[0]))
        first = int(min(var.shape[0], max(1, CHUNK_BYTES // per_first)))
        encoding[name] = {
            "zlib": True,
            "complevel": 1,
            "shuffle": True,
            "chunksizes": (first,) + tuple(int(d) for d in var.shape[1:]),
        }
    return encoding


def write_dataset(ds: xr.Dataset, path: str | Path) -> Path:
    """Write a run's Dataset to ``path`` (``trajectory.nc``), atomically, large variables chunked and
    compressed (:func:`encoding_of`).

    The HDF5 file is built in memory and then written with one plain ``write``: HDF5 that meets a
    full disk (``ENOSPC``) or an I/O error mid-file raises from deep inside h5py, and the library,
    left with a half-written file open, crashes the interpreter (a segmentation fault) when its
    objects are freed.  Written from memory, a full disk is an ordinary ``OSError`` that
    :func:`~formationkit.io.atomic.atomic_file` reports naming ``path`` and cleans up after.  The
    cost is one copy of the compressed file in memory, at most the size of the Dataset already held.
    """
    import io

    buffer = io.BytesIO()
    _to_netcdf(ds, buffer, encoding_of(ds))
    with atomic_file(path, ".nc") as tmp, open(tmp, "wb") as f:
        f.write(buffer.getbuffer())
    return Path(path)


def _to_netcdf(ds: xr.Dataset, path, encoding: dict) -> None:
    """``ds.to_netcdf(path, engine="h5netcdf", encoding=encoding)``, without asking dask for a scheduler.

    ``Dataset.to_netcdf`` asks dask which scheduler is active, to choose its file locks, and that
    imports ``dask.distributed`` (0.4 s of CPU, a sixth of a short ``run``) for a Dataset held in memory.
    The store ``to_netcdf`` would write is opened here with xarray's own HDF5 lock instead, and the
    Dataset is written into it by the same encoder (``Dataset.dump_to_store``): the file is the same
    (``tests/test_compiled_netcdf.py`` compares them).  A Dataset holding dask arrays takes ``to_netcdf``.
    ``path`` is a file name or a writable binary file object (``io.BytesIO``).
    """
    if any(var.chunks is not None for var in ds.variables.values()):
        ds.to_netcdf(path, engine="h5netcdf", encoding=encoding)
        return
    from xarray.backends import H5NetCDFStore
    from xarray.backends.locks import HDF5_LOCK

    store = H5NetCDFStore.open(path, mode="w", lock=HDF5_LOCK)
    try:
        ds.dump_to_store(store, encoding=encoding)
    finally:
        store.close()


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
