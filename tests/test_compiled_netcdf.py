"""Large runs are written chunked and compressed, and read back bit for bit."""

from __future__ import annotations

import h5py
import numpy as np

from formationkit.io.netcdf import (
    CHUNK_BYTES,
    COMPRESS_MIN_BYTES,
    read_dataset,
    write_dataset,
)
from formationkit.scenarios.load import parse_scenario
from formationkit.sim.simulate import simulate
from formationkit.studies.bench import bench_scenario
from formationkit.synthesis.plan import design


def test_large_variables_are_chunked_by_time_compressed_and_lossless(tmp_path):
    d = bench_scenario(300)
    d["simulation"].update(t_end=1.2, save_every=0.01)
    ds = simulate(design(parse_scenario(d, source="test"))).dataset
    path = write_dataset(ds, tmp_path / "trajectory.nc")
    back = read_dataset(path)
    for name in ds.data_vars:
        np.testing.assert_array_equal(back[name].values, ds[name].values, err_msg=name)
    with h5py.File(path, "r") as f:
        x = f["x"]
        assert ds["x"].nbytes >= COMPRESS_MIN_BYTES
        assert x.compression == "gzip" and x.shuffle
        assert x.chunks[1:] == x.shape[1:]  # whole saved times per chunk
        assert x.chunks[0] * np.prod(x.shape[1:]) * 8 <= CHUNK_BYTES
        assert f["time"].chunks is None  # small variables stay contiguous
        stored = x.id.get_storage_size()
    assert stored < ds["x"].nbytes


def _layout(path) -> dict:
    """Every HDF5 dataset of a file: dtype, shape, chunks, filters and data, and its attributes' names
    (the dimension scales' references are addresses, so only their presence is compared)."""
    found = {}
    with h5py.File(path, "r") as f:

        def visit(name, obj):
            if isinstance(obj, h5py.Dataset):
                found[name] = (
                    obj.dtype,
                    obj.shape,
                    obj.chunks,
                    obj.compression,
                    obj.compression_opts,
                    obj.shuffle,
                    obj[()].tolist() if obj.dtype.kind == "O" else obj[()].tobytes(),  # strings by value
                    sorted(obj.attrs),
                )

        f.visititems(visit)
        found["/"] = sorted(f.attrs)
    return found


def test_the_file_is_the_one_to_netcdf_writes_without_importing_distributed(tmp_path):
    """``write_dataset`` bypasses ``to_netcdf``'s look for a dask scheduler (it imports dask.distributed):
    the same variables, encodings, chunks, filters and bytes, and the same Dataset read back."""
    import subprocess
    import sys

    import xarray as xr

    from formationkit.io.netcdf import encoding_of

    d = bench_scenario(300)
    d["simulation"].update(t_end=1.2, save_every=0.01)
    ds = simulate(design(parse_scenario(d, source="test"))).dataset
    assert encoding_of(ds)  # a compressed variable is among them
    ours = write_dataset(ds, tmp_path / "ours.nc")
    theirs = tmp_path / "theirs.nc"
    ds.to_netcdf(theirs, engine="h5netcdf", encoding=encoding_of(ds))
    assert _layout(ours) == _layout(theirs)
    a, b = read_dataset(ours), read_dataset(theirs)
    assert a.identical(b) and a.identical(ds)
    for name in a.variables:  # by repr: a _FillValue of NaN is not equal to itself
        ea, eb = ({k: v for k, v in e.encoding.items() if k != "source"} for e in (a[name], b[name]))
        assert repr(ea) == repr(eb), name
    code = (
        "import sys; import numpy as np, xarray as xr; from formationkit.io.netcdf import write_dataset; "
        "ds = xr.Dataset({'x': (('time', 'agent'), np.zeros((3, 2)))}); "
        f"write_dataset(ds, {str(tmp_path / 'small.nc')!r}); "
        "assert 'distributed' not in sys.modules, 'dask.distributed was imported'"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
    assert xr.open_dataset(tmp_path / "small.nc", engine="h5netcdf").load()["x"].shape == (3, 2)
