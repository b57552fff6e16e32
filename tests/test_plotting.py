"""Tests of :mod:`formationkit.viz` figures on small synthetic run datasets."""

from __future__ import annotations

import numpy as np
import pytest
import xarray as xr

from formationkit.enums import FigureSet
from formationkit.viz.figures import plot_run
from formationkit.viz.plots import MAX_POINTS, _decimate

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
ALL = {"trajectories", "tracking_errors", "observer", "local_observer", "coupling", "inputs"}


def nan_leader(a: np.ndarray) -> np.ndarray:
    """Blank the leader row (agent 0), as follower-only variables are stored."""
    a = a.copy()
    a[:, 0] = np.nan
    return a


def _run(followers=4, n=3, q=2, p=2, steps=20, *, coupling="c", local=True, seed=0) -> xr.Dataset:
    """Build a Dataset following the run schema: a circular TVF around a moving leader."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 10.0, steps)
    agents = followers + 1
    C = np.eye(q, n)
    angle = 2 * np.pi * np.arange(agents)[None, :] / followers + 0.3 * t[:, None]
    h = np.zeros((steps, agents, n))
    h[..., 0], h[..., 1] = 2 * np.cos(angle), 2 * np.sin(angle)
    h[:, 0] = 0.0
    x0 = np.stack([np.sin(0.1 * k * t + k) * (k + 1) for k in range(n)], axis=1)
    decay = np.exp(-t)[:, None, None]
    x = x0[:, None, :] + h + decay * rng.normal(size=(1, agents, n))
    x[:, 0] = x0
    y = x @ C.T
    state_error = x - x0[:, None, :] - h
    output_error = y - y[:, :1] - h @ C.T
    dims3 = ("time", "agent", "component")
    data = {
        "x": (dims3, x),
        "y": (("time", "agent", "output"), y),
        "h": (dims3, h),
        "u": (("time", "agent", "input"), decay[..., :1] * rng.normal(size=(steps, agents, p))),
        "output_error": (("time", "agent", "output"), nan_leader(output_error)),
        "state_error": (dims3, nan_leader(state_error)),
        "v": (dims3, nan_leader(x0[:, None, :] + 0.5 * decay * rng.normal(size=(1, agents, n)))),
    }
    if local:
        data["w"] = (dims3, nan_leader(x))
        data["local_observer_error"] = (dims3, nan_leader(decay * rng.normal(size=(1, agents, n))))
    coords = {
        "time": t,
        "agent": np.arange(agents),
        "component": np.arange(n),
        "output": np.arange(q),
        "input": np.arange(p),
    }
    if coupling == "c":
        data["c"] = (("time", "agent"), nan_leader(np.log1p(t)[:, None] * np.ones((1, agents))))
    elif coupling == "c_edge":
        src = np.r_[np.zeros(followers, int), np.arange(1, followers + 1)]
        dst = np.r_[np.arange(1, followers + 1), np.roll(np.arange(1, followers + 1), 1)]
        data["c_edge"] = (("time", "edge"), np.log1p(t)[:, None] * (1 + np.arange(src.size)))
        coords |= {"edge": np.arange(src.size), "edge_source": ("edge", src), "edge_target": ("edge", dst)}
    return xr.Dataset(data, coords=coords, attrs={"scenario": "synthetic", "protocol": "(4.34)", "status": "finished"})


def _check(paths, directory, expected):
    assert [p.parent for p in paths] == [directory] * len(paths)
    assert {p.stem for p in paths} == expected
    assert {p.name for p in directory.iterdir()} == {f"{name}.png" for name in expected}  # no temp files left
    for path in paths:
        data = path.read_bytes()
        assert data.startswith(PNG_SIGNATURE), path
        assert len(data) > 10_000, path


def test_all_figures_and_overwrite(tmp_path):
    out = tmp_path / "figs" / "nested"  # created on demand
    first = plot_run(_run(), out)
    _check(first, out, ALL)
    assert plot_run(_run(seed=1), out) == first  # existing files are replaced in place
    _check(first, out, ALL)


def test_edge_coupling_without_local_observer(tmp_path):
    paths = plot_run(_run(coupling="c_edge", local=False), str(tmp_path))
    _check(paths, tmp_path, ALL - {"local_observer"})


def test_four_states_no_3d(tmp_path):
    _check(plot_run(_run(n=4, coupling=None), tmp_path), tmp_path, ALL - {"coupling"})


def test_scalar_output(tmp_path):
    _check(plot_run(_run(n=2, q=1, p=1), tmp_path), tmp_path, ALL)


def test_many_followers_and_divergence(tmp_path):
    ds = _run(followers=300, steps=30, coupling="c_edge")
    ds["x"][-1, 5:] = np.inf  # a diverged run: non-finite tails must not break drawing
    ds["output_error"][-1, 1:] = np.nan
    ds.attrs["status"] = "diverged"
    _check(plot_run(ds, tmp_path), tmp_path, ALL)


def test_summary_and_none_select_from_the_full_set(tmp_path):
    """``--figures summary`` is trajectories and tracking errors, drawn as in the full set; ``none`` writes
    nothing and creates no directory."""
    ds = _run()
    summary = plot_run(ds, tmp_path / "summary", "summary")
    _check(summary, tmp_path / "summary", {"trajectories", "tracking_errors"})
    full = plot_run(ds, tmp_path / "all", FigureSet.ALL)
    for path in summary:
        assert path.read_bytes() == (tmp_path / "all" / path.name).read_bytes(), path.name
    assert {p.stem for p in full} == ALL
    assert plot_run(ds, tmp_path / "none", FigureSet.NONE) == []
    assert not (tmp_path / "none").exists()


def test_decimation_keeps_every_peak_and_both_ends():
    """A long series is drawn from each bucket's extremes: a one-sample spike survives, the ends are
    drawn, short series are drawn as they are, and a bucket of NaN stays a gap."""
    n = 200_003
    t = np.linspace(0.0, 100.0, n)
    y = np.column_stack([np.sin(t), np.cos(3 * t)])
    y[123_457, 0] = 50.0  # one sample
    y[7, 1] = -40.0
    y[150_000:150_500, 1] = np.nan  # wider than a bucket
    x, d = _decimate(t, y)
    assert x.shape == d.shape and x.shape[0] <= MAX_POINTS + 2
    assert np.nanmax(d[:, 0]) == 50.0 and np.nanmin(d[:, 1]) == -40.0
    assert np.nanmax(d[:, 1]) == np.nanmax(y[:, 1]) and np.nanmin(d[:, 0]) == np.nanmin(y[:, 0])
    assert (x[0] == t[0]).all() and (x[-1] == t[-1]).all()
    assert (d[0] == y[0]).all() and (d[-1] == y[-1]).all()
    assert (np.diff(x, axis=0) >= 0).all()  # each line in time order
    assert np.isnan(d[:, 1]).any() and not np.isnan(d[:, 0]).any()
    for k in range(2):  # every drawn point is a sample of its line
        i = np.searchsorted(t, x[:, k])
        assert np.array_equal(y[i, k], d[:, k], equal_nan=True)
    x1, d1 = _decimate(t, y[:, 0])
    assert x1.ndim == d1.ndim == 1 and np.array_equal(d1, d[:, 0])
    short = np.arange(MAX_POINTS, dtype=float)
    assert _decimate(short, short)[1] is short


def test_a_long_run_is_drawn(tmp_path):
    _check(plot_run(_run(steps=20_000), tmp_path), tmp_path, ALL)


@pytest.mark.parametrize(
    "name, summary",
    [("ch2-uav-ugv", {"paths", "tracking_errors"}), ("ch3-ex1", {"snapshots", "ipf_plane"})],
)
def test_each_mission_summary_is_part_of_its_full_set(tmp_path, name, summary):
    from formationkit.scenarios.load import load_scenario
    from formationkit.sim.simulate import simulate
    from formationkit.synthesis.plan import design

    ds = simulate(design(load_scenario(name, overrides=("simulation.t_end=1.0",)))).dataset
    first = plot_run(ds, tmp_path / "summary", FigureSet.SUMMARY)
    assert {p.stem for p in first} == summary
    full = {p.stem for p in plot_run(ds, tmp_path / "all")}
    assert summary < full
    for path in first:
        assert path.read_bytes() == (tmp_path / "all" / path.name).read_bytes(), path.name
