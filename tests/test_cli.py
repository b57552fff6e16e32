"""Tests of the command-line interface (``formationkit list | check | run``).

The thesis Example-1 run (ch4-ex1, 20 s) is simulated once per module and reused;
every other run uses a shortened copy of ch4-ex1 written into ``tmp_path``.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tomllib
from importlib import resources
from pathlib import Path

import numpy as np
import pytest
import tomli_w
import xarray as xr
from typer.testing import CliRunner

from conftest import HANG_WATCHDOG_S
from formationkit.cli import app
from formationkit.scenarios.load import builtin_names, load_scenario

BUILTINS = builtin_names()
THESIS_K = np.array([[-0.875, 2.25, -2.75], [1.875, -2.75, 0.75]])
RUN_FILES = ("scenario.resolved.toml", "plan.json", "trajectory.nc", "metrics.json")
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
CONSOLE_SCRIPT = Path(sys.executable).with_name("formationkit")

runner = CliRunner()


def invoke(*args: str):
    result = runner.invoke(app, [str(a) for a in args])
    # typer.Exit surfaces as SystemExit; anything else is a crash, not an error report
    if result.exception is not None and not isinstance(result.exception, SystemExit):
        raise result.exception
    return result


def ex1_dict() -> dict:
    raw = resources.files("formationkit.scenarios.builtin").joinpath("ch4-ex1.toml").read_text("utf-8")
    return tomllib.loads(raw)


def write_scenario(path: Path, modify=None, **simulation) -> Path:
    """ch4-ex1 with ``simulation`` keys overridden (None deletes) and ``modify(data)`` applied."""
    data = ex1_dict()
    for key, value in simulation.items():
        if value is None:
            data["simulation"].pop(key, None)
        else:
            data["simulation"][key] = value
    if modify is not None:
        modify(data)
    path.write_text(tomli_w.dumps(data), encoding="utf-8")
    return path


def no_spanning_tree(data: dict) -> None:
    data["graph"]["edges"] = [e for e in data["graph"]["edges"] if e[:2] != [0, 1]]


def hidden_entries(directory: Path) -> list[str]:
    return sorted(p.name for p in directory.iterdir() if p.name.startswith("."))


# ---------------------------------------------------------------------- list / check
def test_list_names_every_builtin():
    result = invoke("list")
    assert result.exit_code == 0, result.output
    lines = result.stdout.splitlines()
    for name in BUILTINS:
        assert any(line.startswith(f"{name}  ") for line in lines), result.stdout


def test_check_prints_gains():
    result = invoke("check", "ch4-ex1")
    assert result.exit_code == 0, result.output
    out = result.stdout
    for fragment in (
        "ch4-ex1",
        "Assumption 4.12",
        "Assumption 4.13",
        "Assumption 4.17",
        "LMI (4.41)",
        "K =",
        "F =",
        "Q =",
        "eig(A + BK) = [-2.5, -1.5, -1.5]",
    ):
        assert fragment in out, f"{fragment!r} missing from:\n{out}"
    k_rows = out.split("K =\n", 1)[1].splitlines()[:2]
    np.testing.assert_allclose([[float(v) for v in row.split()] for row in k_rows], THESIS_K, atol=1e-4)
    assert "S =" not in out  # protocol (4.34) has no LMI (4.59)


@pytest.fixture(scope="module")
def check_json() -> dict:
    result = invoke("check", "ch4-ex1", "--json")
    assert result.exit_code == 0, result.output
    return json.loads(result.stdout)


def test_check_json_structure(check_json):
    d = check_json
    assert d["scenario"] == "ch4-ex1"
    gains = d["gains"]
    for key in ("K", "F", "Q", "P"):
        assert isinstance(gains[key], list) and gains[key], key
    assert "S" in gains and gains["S"] is None
    assert np.asarray(gains["F"]).shape == (3, 2)
    np.testing.assert_allclose(np.asarray(gains["P"]) @ np.asarray(gains["Q"]), np.eye(3), atol=1e-8)
    diag = d["diagnostics"]
    for key in ("closed_loop_eigenvalues", "observer_eigenvalues", "lmi_4_41", "compatibility", "warnings"):
        assert key in diag, key
    assert sorted(re for re, _ in diag["closed_loop_eigenvalues"]) == pytest.approx([-2.5, -1.5, -1.5], abs=1e-6)
    assert all(re < 0 for re, _ in diag["observer_eigenvalues"])
    assert diag["lmi_4_41"]["max_eig_W"] < 0 < diag["lmi_4_41"]["min_eig_Q"]
    assert diag["lmi_4_59"] is None
    assert diag["warnings"] == []
    topo = d["topology"]
    assert topo["spanning_tree"] is True
    assert topo["unreachable"] == []
    assert topo["followers"] == 8 and topo["edges"] == 11
    assert len(topo["G"]) == 8 and all(g > 0 for g in topo["G"])
    assert topo["lambda0"] > 0
    assert topo["leader_neighbours"] == [1]
    assert d["protocol"]["kind"] == "observer" and d["protocol"]["output_only"] is True


def test_check_json_K_is_thesis_gain(check_json):
    np.testing.assert_allclose(np.asarray(check_json["gains"]["K"]), THESIS_K, rtol=0, atol=1e-9)


def test_check_unknown_scenario_lists_builtins():
    result = invoke("check", "no-such-scenario")
    assert result.exit_code == 2
    assert result.stdout == ""
    assert "no-such-scenario" in result.stderr
    for name in BUILTINS:
        assert name in result.stderr


def test_check_no_spanning_tree_fails(tmp_path):
    path = write_scenario(tmp_path / "cut.toml", no_spanning_tree)
    result = invoke("check", path)
    assert result.exit_code == 2
    assert "followers [1, 2, 3, 4, 5, 6, 7, 8] are not reachable from the leader" in result.stderr


def test_console_script_check_exit_codes(tmp_path):
    """The installed console script: 0 on success (valid JSON on stdout), 2 on a failed assumption."""
    assert CONSOLE_SCRIPT.is_file(), CONSOLE_SCRIPT
    ok = subprocess.run(
        [str(CONSOLE_SCRIPT), "check", "ch4-ex1", "--json"], capture_output=True, text=True, timeout=HANG_WATCHDOG_S
    )
    assert ok.returncode == 0, ok.stderr
    np.testing.assert_allclose(json.loads(ok.stdout)["gains"]["K"], THESIS_K, atol=1e-9)

    path = write_scenario(tmp_path / "cut.toml", no_spanning_tree)
    out_dir = tmp_path / "out"
    bad = subprocess.run(
        [str(CONSOLE_SCRIPT), "run", str(path), "-o", str(out_dir), "--no-figures"],
        capture_output=True,
        text=True,
        timeout=HANG_WATCHDOG_S,
    )
    assert bad.returncode == 2
    assert "not reachable from the leader" in bad.stderr
    assert "Traceback" not in bad.stderr
    assert not out_dir.exists()


# ---------------------------------------------------------------------- run: thesis Example-1 end to end
@pytest.fixture(scope="module")
def ex1_run(tmp_path_factory):
    parent = tmp_path_factory.mktemp("runs")
    out_dir = parent / "ex1"
    result = invoke("run", "ch4-ex1", "-o", out_dir)
    return result, out_dir, parent


def test_run_ex1_exit_and_files(ex1_run):
    result, out_dir, _parent = ex1_run
    assert result.exit_code == 0, result.output
    assert f"wrote {out_dir}/" in result.stdout.replace("\n", "")
    for name in RUN_FILES:
        assert (out_dir / name).is_file(), name
        assert (out_dir / name).stat().st_size > 0, name
    figures = sorted((out_dir / "figures").glob("*.png"))
    assert {f.stem for f in figures} == {"trajectories", "tracking_errors"}  # the summary, run's default
    for fig in figures:
        assert fig.read_bytes()[:8] == PNG_SIGNATURE, fig


def test_run_ex1_leaves_no_temporaries(ex1_run):
    _, out_dir, parent = ex1_run
    assert sorted(p.name for p in parent.iterdir()) == ["ex1"]
    assert hidden_entries(parent) == []
    assert hidden_entries(out_dir) == []


def test_run_ex1_metrics(ex1_run):
    _, out_dir, _ = ex1_run
    m = json.loads((out_dir / "metrics.json").read_text())
    assert m["status"] == "finished"
    s = m["summary"]
    assert s["output_error_final_max"] < 1e-3
    assert s["coupling_settled"] is True
    assert s["floats_sent_per_agent_step"] == 2
    assert s["t_end"] == pytest.approx(20.0)
    followers = m["followers"]
    assert len(followers) == 8
    assert [f["id"] for f in followers] == list(range(1, 9))
    for f in followers:
        for key in ("output_error_final", "output_error_max", "settling_time", "coupling_final"):
            assert key in f, key
        assert 0 <= f["output_error_final"] <= f["output_error_max"]
        assert f["output_error_final"] < 1e-3
        assert f["settling_time"] is not None and 0 <= f["settling_time"] <= 20.0
        assert f["coupling_final"] > 0.5  # c_i(0) = 0.5 and the adaptive coupling only grows


def test_run_ex1_trajectory(ex1_run):
    _, out_dir, _ = ex1_run
    with xr.open_dataset(out_dir / "trajectory.nc", engine="h5netcdf") as ds:
        assert ds.sizes["agent"] == 9
        assert ds.sizes["component"] == 3
        assert ds["x"].dims == ("time", "agent", "component")
        t = ds["time"].values
        assert t[0] == pytest.approx(0.0) and t[-1] == pytest.approx(20.0)
        assert t.size == 401  # save_every = 0.05
        assert np.all(np.isfinite(ds["x"].values))
        assert ds.attrs["status"] == "finished"
        np.testing.assert_allclose(ds["x"].values[0, 0], [0.6, 0.4, 0.2])


def test_run_ex1_resolved_scenario_and_plan(ex1_run):
    _, out_dir, _ = ex1_run
    assert load_scenario(out_dir / "scenario.resolved.toml") == load_scenario("ch4-ex1")
    plan = json.loads((out_dir / "plan.json").read_text())
    np.testing.assert_allclose(plan["gains"]["K"], THESIS_K, atol=1e-9)
    assert plan["topology"]["spanning_tree"] is True


# ---------------------------------------------------------------------- run: short scenarios
def test_run_short_no_figures_replaces_existing_output(tmp_path):
    path = write_scenario(tmp_path / "short.toml", t_end=1.0)
    out_dir = tmp_path / "out" / "short"
    out_dir.mkdir(parents=True)
    (out_dir / "figures").mkdir()  # an earlier run's (issue 26: --overwrite replaces only a run directory)
    (out_dir / "figures" / "stale.png").write_text("from an earlier run")
    refused = invoke("run", path, "-o", out_dir, "--no-figures")  # issue 13: only when asked to
    assert refused.exit_code == 2 and "--overwrite" in refused.stderr
    assert sorted(p.name for p in out_dir.iterdir()) == ["figures"]
    result = invoke("run", path, "-o", out_dir, "--no-figures", "--overwrite")
    assert result.exit_code == 0, result.output
    assert sorted(p.name for p in out_dir.iterdir()) == sorted(RUN_FILES)  # no stale file, no figures/
    assert hidden_entries(out_dir.parent) == []
    m = json.loads((out_dir / "metrics.json").read_text())
    assert m["status"] == "finished"
    assert m["summary"]["t_end"] == pytest.approx(1.0)
    with xr.open_dataset(out_dir / "trajectory.nc", engine="h5netcdf") as ds:
        assert ds.sizes["time"] == 21


def test_run_creates_missing_parents(tmp_path):
    path = write_scenario(tmp_path / "short.toml", t_end=0.5)
    out_dir = tmp_path / "a" / "b" / "c"
    result = invoke("run", path, "--output", out_dir, "--no-figures")
    assert result.exit_code == 0, result.output
    assert all((out_dir / name).is_file() for name in RUN_FILES)


def test_run_diverged(tmp_path):
    path = write_scenario(tmp_path / "diverge.toml", dt=0.5, t_end=20.0, save_every=None)
    out_dir = tmp_path / "out"
    result = invoke("run", path, "-o", out_dir, "--no-figures")
    assert result.exit_code == 1, result.output
    assert "diverged" in result.stderr
    for name in RUN_FILES:
        assert (out_dir / name).is_file(), name
    assert hidden_entries(tmp_path) == []
    m = json.loads((out_dir / "metrics.json").read_text())
    assert m["status"] == "diverged"
    assert m["status_detail"]["status"] == "diverged"
    assert m["summary"]["t_end"] < 20.0
    with xr.open_dataset(out_dir / "trajectory.nc", engine="h5netcdf") as ds:
        assert ds.attrs["status"] == "diverged"
        assert ds.sizes["time"] >= 1
        for name, var in ds.data_vars.items():
            values = var.values
            if var.dims[:2] == ("time", "agent") and not np.isfinite(values[:, 0]).any():
                values = values[:, 1:]  # follower-only variables keep NaN in the leader's row by design
            assert np.all(np.isfinite(values)), f"{name} has non-finite values"


# ---------------------------------------------------------------------- run: bad input leaves no output
def _malformed(tmp_path: Path) -> Path:
    path = tmp_path / "malformed.toml"
    path.write_text('name = "malformed"\n[agents\nA = [[0.0]]\n', encoding="utf-8")
    return path


def _cut(tmp_path: Path) -> Path:
    return write_scenario(tmp_path / "cut.toml", no_spanning_tree, t_end=1.0)


BAD_RUNS = [
    pytest.param(_malformed, ["malformed.toml", "not valid TOML"], id="malformed-toml"),
    pytest.param(
        _cut, ["followers [1, 2, 3, 4, 5, 6, 7, 8]", "not reachable", "Assumption 4.17"], id="no-spanning-tree"
    ),
]


@pytest.mark.parametrize("pre_existing", [False, True], ids=["fresh", "pre-existing"])
@pytest.mark.parametrize("make, fragments", BAD_RUNS)
def test_run_bad_input_writes_nothing(tmp_path, make, fragments, pre_existing):
    path = make(tmp_path)
    parent = tmp_path / "results"
    parent.mkdir()
    out_dir = parent / "run"
    if pre_existing:
        out_dir.mkdir()
        (out_dir / "keep.txt").write_text("precious")
        before = os.stat(out_dir / "keep.txt").st_mtime_ns
    result = invoke("run", path, "-o", out_dir)
    assert result.exit_code != 0
    assert result.exit_code == 2
    assert "error:" in result.stderr
    for fragment in fragments:
        assert fragment in result.stderr, f"{fragment!r} not in stderr:\n{result.stderr}"
    assert "wrote" not in result.stdout
    if pre_existing:
        assert sorted(p.name for p in out_dir.iterdir()) == ["keep.txt"]
        assert (out_dir / "keep.txt").read_text() == "precious"
        assert os.stat(out_dir / "keep.txt").st_mtime_ns == before
        assert sorted(p.name for p in parent.iterdir()) == ["run"]
    else:
        assert not out_dir.exists()
        assert list(parent.iterdir()) == []


def test_run_unknown_scenario(tmp_path):
    out_dir = tmp_path / "out"
    result = invoke("run", "no-such-scenario", "-o", out_dir)
    assert result.exit_code == 2
    assert "built-in names" in result.stderr
    assert not out_dir.exists()


def test_warmup_compiles_the_kernels_the_scenarios_use():
    """One line per distinct kernel: ch4-ex1 and fleet-20 are linear agents under (4.34) and (4.56);
    ch2-uav-ugv runs on NumPy and needs none."""
    result = invoke("warmup", "ch4-ex1", "fleet-20", "ch4-ex1-designed", "ch2-uav-ugv")
    assert result.exit_code == 0, result.output
    lines = [line for line in result.output.splitlines() if line.startswith("kernel ")]
    assert len(lines) == 2
    assert "(4.34)" in lines[0] and "(4.56)" in lines[1] and all("linear agents" in line for line in lines)
    assert "2 kernel(s) ready" in result.output


def test_warmup_refuses_an_unknown_scenario():
    result = invoke("warmup", "no-such-scenario")
    assert result.exit_code == 2
    assert "no-such-scenario" in result.output
