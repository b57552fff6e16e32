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
