"""The viewer and the report, Python side: link states, the decimation rule, page data, sizes, bad input.

The pages themselves are driven in a real browser by ``tests/test_viewer_browser.py``.
"""

from __future__ import annotations

import base64
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import xarray as xr
from typer.testing import CliRunner

import formationkit as fk
from formationkit.cli import app
from formationkit.graphs import Topology
from formationkit.network.links import LinkState, link_states
from formationkit.plants.base import Signal
from formationkit.viz.positions import world_positions
from formationkit.viz.report import report_html
from formationkit.viz.viewer import Decimation, RunFiles, page_data, read_run, viewer_html, viewer_page

runner = CliRunner()
# the viewer reads recordings, whatever engine made them: the reference engine spares the tests numba's compile
NUMPY = ("--set", "simulation.engine=numpy")
UP, LOSSY, DELAYED = int(LinkState.UP), int(LinkState.LOSSY), int(LinkState.DELAYED)
SCHEDULE, FAULT, RANGE = int(LinkState.CUT_BY_SCHEDULE), int(LinkState.CUT_BY_FAULT), int(LinkState.OUT_OF_RANGE)


def decode(o: dict) -> np.ndarray:
    raw = base64.b64decode(o["data"])
    a = np.frombuffer(raw, dtype="<f4" if o["dtype"] == "f4" else np.uint8)
    return a.reshape(o["shape"])


@pytest.fixture(scope="module")
def ex2_run(tmp_path_factory) -> Path:
    """A short ch4-ex2 run directory (quadrotors: position, attitude, rotor saturation are declared)."""
    d = tmp_path_factory.mktemp("viewer") / "ex2"
    res = runner.invoke(app, ["run", "ch4-ex2", "--set", "simulation.t_end=0.3", *NUMPY, "--no-figures", "-o", str(d)])
    assert (d / "trajectory.nc").is_file(), res.output
    return d


def listing(*dirs: Path) -> list[str]:
    return sorted(str(p) for d in dirs for p in d.rglob("*"))


# ---------------------------------------------------------------------------------------------- link states
def test_link_states_flags_schedule_faults_loss_delay_and_range():
    a = Topology.from_edges(3, [(0, 1), (1, 2), (2, 3)])
    b = Topology.from_edges(3, [(0, 1), (1, 3)])
    times = np.array([0.0, 1.0, 2.0, 3.0])
    faults = [type("F", (), {"time": 2.5, "link": [0, 1], "agent": None})()]
    rec = link_states(
        times,
        [(0.0, 1.5, a), (1.5, np.inf, b)],
        a,
        faults=faults,
        loss=type("L", (), {"links": "leader"})(),
        delay=lambda t: 0.1 if t >= 1.0 else 0.0,
    )
    links = list(zip(rec.sources.tolist(), rec.targets.tolist()))
    assert links == [(0, 1), (1, 2), (1, 3), (2, 3)]
    s = rec.states
    # t = 0: graph a in force; the leader's link is lossy; (1, 3) belongs to the later graph only
    assert s[0].tolist() == [UP | LOSSY, UP, SCHEDULE, UP]
    # t = 1: the delay is on
    assert s[1].tolist() == [UP | LOSSY | DELAYED, UP | DELAYED, SCHEDULE, UP | DELAYED]
    # t = 2: graph b; (1, 2) and (2, 3) cut by the schedule
    assert s[2].tolist() == [UP | LOSSY | DELAYED, SCHEDULE, UP | DELAYED, SCHEDULE]
    # t = 3: the leader's link failed at 2.5 (in a real run the channel's graph no longer has it)
    rec = link_states(
        times, [(0.0, 1.5, a), (1.5, 2.5, b), (2.5, np.inf, Topology.from_edges(3, [(1, 3)]))], a, faults=faults
    )
    assert rec.states[3].tolist() == [FAULT, SCHEDULE, UP, SCHEDULE]
    ranged = link_states(times[:1], [(0.0, np.inf, b)], a, ranged=True)
    assert ranged.states[0].tolist() == [UP, RANGE, UP, RANGE]
    assert ranged.delay is None


def test_recorded_link_states_follow_the_scenario_schedule_and_faults():
    e0 = [[0, 1], [0, 4], [1, 2], [2, 3], [3, 4], [4, 5], [5, 6], [6, 1]]
    e1 = [[0, 2], [2, 1], [1, 3], [3, 5], [5, 4], [4, 6], [6, 2]]
    sc = fk.load_scenario(
        "double-integrator-switching",
        overrides=(
            f"network.schedule=[{{start = 0.0, end = 0.4, edges = {e0}}}, {{start = 0.4, edges = {e1}}}]",
            "network.faults=[{time = 0.7, link = [2, 1]}, {time = 0.9, agent = 5}]",
            'network.loss={probability = 0.3, links = "leader"}',
            "network.output_delay=[{start = 0.0, end = 0.5, delay = 0.0}, {start = 0.5, delay = 0.05}]",
            "simulation.t_end=1.2",
            "simulation.engine=numpy",
        ),
    )
    ds = fk.simulate(fk.design(sc)).dataset
    links = list(zip(ds.link_source.values.tolist(), ds.link_target.values.tolist()))
    assert set(map(tuple, e0 + e1)) == set(links)
    checked = 0
    for t, row in zip(ds.time.values, ds.link_state.values):
        if min(abs(t - b) for b in (0.4, 0.5, 0.7, 0.9)) < 1e-9:
            continue  # a saved time on a break: either side is right
        edges = {tuple(e) for e in (e0 if t < 0.4 else e1)}
        faulted = {(s, d) for s, d in links if (t >= 0.7 and (s, d) == (2, 1)) or (t >= 0.9 and s == 5)}
        for (s, d), flags in zip(links, row.tolist()):
            if (s, d) in edges and (s, d) not in faulted:
                assert flags == UP | (LOSSY if s == 0 else 0) | (DELAYED if t > 0.5 else 0), (t, s, d, flags)
            else:
                assert flags == (FAULT if (s, d) in faulted else SCHEDULE), (t, s, d, flags)
        checked += 1
    assert checked > 15
    np.testing.assert_array_equal(ds.message_delay.values > 0, ds.time.values >= 0.5)


def test_perfect_network_records_the_graph_always_up(ex2_run):
    ds = read_run(ex2_run).dataset
    assert (ds.link_state.values == UP).all()
    assert ds.sizes["link"] == 9 and "message_delay" not in ds


# ---------------------------------------------------------------------------------------------- decimation
def test_decimation_rule_keeps_first_and_last_and_a_constant_stride():
    frames = Decimation(max_frames=100).frames(1000, 1.0)
    assert frames[0] == 0 and frames[-1] == 999 and frames.size <= 100
    stride = np.diff(frames)[:-1]
    assert (stride == np.ceil(1000 / 99)).all()
    # the byte budget binds before max_frames: 45 MB at 3e5 bytes per frame holds 149 frames
    frames = Decimation(max_frames=2000, max_megabytes=45).frames(10_000, 3e5)
    assert 100 <= frames.size <= 149
    np.testing.assert_array_equal(Decimation().frames(50, 1.0), np.arange(50))
    # fewer frames asked for than MIN_FRAMES is a choice, not a page too large: kept, not refused
    frames = Decimation(max_frames=50).frames(1000, 1.0)
    assert frames[0] == 0 and frames[-1] == 999 and frames.size <= 50


def test_decimation_refuses_a_run_too_large_and_names_the_options():
    with pytest.raises(fk.FormationError, match=r"--agents.*--max-size-mb"):
        Decimation(max_megabytes=45).frames(10_000, 1e6)
    with pytest.raises(fk.FormationError, match="--max-frames"):
        Decimation(max_frames=1)


# ---------------------------------------------------------------------------------------------- page data
def test_page_holds_the_recorded_positions_desired_formation_links_and_signals(ex2_run):
    run = read_run(ex2_run)
    ds = run.dataset
    data = page_data(run)
    T = ds.sizes["time"]
    assert data["times"] == ds.time.values.tolist() and data["meta"]["decimation"]["frames"] == T
    pos, three_d = world_positions(ds)
    assert three_d and data["meta"]["three_d"]
    np.testing.assert_array_equal(decode(data["positions"]), pos.astype(np.float32))
    # desired formation: y_0 + C h_i (Definition 4.10), from the recorded offsets h, around the leader
    desired = decode(data["desired"]["points"])
    expected = pos[:, :1, :2] + ds.h.values[:, 1:, :2]
    np.testing.assert_allclose(desired[..., :2], expected, rtol=1e-5, atol=1e-4)
    np.testing.assert_array_equal(decode(data["links"]["states"]), ds.link_state.values)
    names = [s["name"] for s in data["series"]]
    assert names[:3] == ["output_error", "c", "u"]
    assert {"attitude", "rotor_saturated", "thrust_torques"} <= set(names) and "position" not in names


def test_a_signal_a_new_plant_declares_is_drawn(ex2_run):
    run = read_run(ex2_run)
    ds = run.dataset.copy()
    sig = Signal("battery", "battery state of charge", "1", ("cell_a", "cell_b"), "cell")
    ds["battery"] = xr.Variable(
        ("time", "agent", "cell"), np.ones((ds.sizes["time"], ds.sizes["agent"], 2)), sig.to_attrs()
    )
    ds = ds.assign_coords(cell=["cell_a", "cell_b"])
    data = page_data(RunFiles(run.directory, ds, run.plan, run.metrics, run.scenario, "", ()))
    battery = next(s for s in data["series"] if s["name"] == "battery")
    assert battery["labels"] == ["cell_a", "cell_b"] and battery["values"]["shape"] == [ds.sizes["time"], 7, 2]


def test_agent_subset_keeps_the_leader_and_the_links_among_shown_agents(ex2_run):
    data = page_data(read_run(ex2_run), Decimation(agents=(1, 2, 4)))
    assert data["meta"]["agents"] == [0, 1, 2, 4]
    assert decode(data["positions"]).shape[1] == 4
    shown = {0, 1, 2, 4}
    assert all(s in shown and t in shown for s, t in zip(data["links"]["sources"], data["links"]["targets"]))


def _tiled(ds: xr.Dataset, n_times: int, n_agents: int | None = None, keep=None) -> xr.Dataset:
    """``ds`` repeated to ``n_times`` saved times (and ``n_agents`` nodes), its variables as float32."""
    if keep is not None:
        ds = ds[[v for v in keep if v in ds]]
    T = ds.sizes["time"]
    dt = float(ds.time.values[1] - ds.time.values[0])
    out = ds.isel(time=np.arange(n_times) % T).assign_coords(time=np.arange(n_times) * dt)
    if n_agents is not None:
        n = ds.sizes["agent"]
        out = out.isel(agent=np.r_[0, 1 + np.arange(n_agents - 1) % (n - 1)]).assign_coords(agent=np.arange(n_agents))
    return out.map(lambda v: v.astype(np.float32) if v.dtype == np.float64 else v, keep_attrs=True)


def test_ch4_ex2_page_of_the_full_run_is_under_10_mb(ex2_run):
    run = read_run(ex2_run)
    ds = _tiled(run.dataset, 4501)  # t_end = 45 s at save_every = 0.01 s
    html = viewer_html(RunFiles(run.directory, ds, run.plan, run.metrics, run.scenario, "", ()))
    size = len(html.encode())
    print(f"ch4-ex2 full-length viewer page: {size / 1e6:.2f} MB")
    assert size < 10e6


def test_a_1000_agent_page_is_decimated_under_50_mb(tmp_path):
    d = tmp_path / "fleet"
    runner.invoke(app, ["run", "fleet-20", "--set", "simulation.t_end=1", *NUMPY, "--no-figures", "-o", str(d)])
    run = read_run(d)
    ds = _tiled(run.dataset, 2001, 1001, keep=("y", "output_error", "c", "u", "link_state"))
    data = page_data(RunFiles(d, ds, run.plan, run.metrics, run.scenario, "", ()))
    dec = data["meta"]["decimation"]
    assert dec["all_agents"] == 1001 and 100 <= dec["frames"] < 2001 and dec["stride"] > 1
    size = len(viewer_page(data).encode())
    print(f"1001-agent viewer page: {size / 1e6:.1f} MB, {dec['frames']} of 2001 saved times")
    assert size < 50e6


# ---------------------------------------------------------------------------------------------- CLI
def test_view_and_report_write_self_contained_pages(ex2_run, tmp_path):
    import matplotlib.pyplot as plt

    run_dir = tmp_path / "run"
    shutil.copytree(ex2_run, run_dir)
    (run_dir / "figures").mkdir(exist_ok=True)
    for name in ("a", "b"):
        plt.imsave(run_dir / "figures" / f"{name}.png", np.arange(16.0).reshape(4, 4))
    res = runner.invoke(app, ["view", str(run_dir)])
    assert res.exit_code == 0, res.output
    page = (run_dir / "viewer.html").read_text()
    assert "default-src 'none'" in page and "http://" not in page and "https://" not in page
    res = runner.invoke(app, ["report", str(run_dir), "-o", str(tmp_path / "r.html")])
    assert res.exit_code == 0, res.output
    report = (tmp_path / "r.html").read_text()
    for section in ("Scenario", "Assumption checks and gains", "Metrics", "Figures", "Viewer"):
        assert f"<h2>{section}</h2>" in report
    assert report.count("data:image/png;base64,") == 2
    assert "Assumption 4.17" in report and "LMI (4.41)" in report and 'id="fk-viewer"' in report


def test_report_of_a_sweep_has_its_results_table_and_figures(tmp_path):
    import matplotlib.pyplot as plt
    import pyarrow as pa
    import pyarrow.parquet as pq

    d = tmp_path / "sweep"
    (d / "figures").mkdir(parents=True)
    (d / "sweep.toml").write_text('name = "demo-sweep"\n')
    pq.write_table(
        pa.table({"alpha": [0.3, 0.1, 0.2], "status": ["finished", "diverged", "finished"]}), d / "results.parquet"
    )
    plt.imsave(d / "figures" / "final_error.png", np.eye(3))
    html = report_html(d)
    body = html[html.index("<h2>Results</h2>") : html.index("<h2>Figures</h2>")]
    assert body.count("<tr>") == 4 and "fk-sort" in body and 'data-v="0.1"' in body
    assert html.count("data:image/png;base64,") == 1 and "demo-sweep" in html


def test_bad_inputs_exit_2_and_write_nothing(ex2_run, tmp_path):
    stray = tmp_path / "not-a-run"
    stray.mkdir()
    (stray / "notes.txt").write_text("hello")
    missing = tmp_path / "missing"
    missing.mkdir()
    shutil.copy(ex2_run / "plan.json", missing)
    broken = tmp_path / "broken"
    shutil.copytree(ex2_run, broken)
    (broken / "trajectory.nc").write_bytes(b"not netcdf at all")
    sweep = tmp_path / "sweep"
    sweep.mkdir()
    (sweep / "sweep.toml").write_text("")
    taken = tmp_path / "taken.html"
    taken.write_text("mine")
    cases = [
        (["view", str(stray)], "not a run directory"),
        (["report", str(stray)], "not a run directory"),
        (["view", str(tmp_path / "nowhere")], "no such directory"),
        (["view", str(missing)], "trajectory.nc: missing"),
        (["view", str(broken)], "not a formationkit trajectory"),
        (["view", str(ex2_run), "-o", str(tmp_path / "big.html"), "--max-size-mb", "0.05"], "--agents"),
        (["view", str(ex2_run), "-o", str(taken)], "already exists"),
        (["report", str(ex2_run), "-o", str(taken)], "already exists"),
        (["view", str(ex2_run), "-o", str(tmp_path)], f"e.g. {tmp_path / 'viewer.html'}"),
        (["report", str(ex2_run), "-o", str(tmp_path)], f"e.g. {tmp_path / 'report.html'}"),
        (["view", str(sweep)], "formationkit report"),
        (["view", str(ex2_run), "-o", str(tmp_path / "x.html"), "--agents", "1-"], "--agents"),
        (["view", str(ex2_run), "-o", str(tmp_path / "x.html"), "--agents", "99"], "0..6"),
    ]
    before = listing(tmp_path, ex2_run)
    for args, message in cases:
        res = runner.invoke(app, args)
        assert res.exit_code == 2, (args, res.output)
        assert message in " ".join(res.output.split()), (args, res.output)
    assert listing(tmp_path, ex2_run) == before
    assert taken.read_text() == "mine"
    res = runner.invoke(app, ["view", str(ex2_run), "-o", str(taken), "--overwrite"])
    assert res.exit_code == 0 and taken.read_text().startswith("<!doctype html>")


def test_sizes_in_the_page_metadata_are_json(ex2_run):
    data = page_data(read_run(ex2_run))
    json.dumps(data, allow_nan=False)
