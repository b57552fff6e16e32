"""``formationkit bench`` measures what users run (issue 21): the thesis's examples, the cold start, contention.

Facts only: the rows' keys and their arithmetic, the subprocesses' environments, the busy process's end.
The slow parts (a cold numba compile, full-length examples) are replaced by stand-ins or shortened.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from formationkit.cli import app
from formationkit.studies import bench
from formationkit.studies.bench import (
    COLD_CASE,
    ENSEMBLE_CASE,
    EXAMPLE_CASE,
    NUMPY_OVERRIDE,
    OBSERVER_CASE,
    QUADROTOR_CASE,
    UNICYCLE_CASE,
    run_bench,
)

SHORT = ("simulation.t_end=0.05",)


def _positive(row: dict, *keys: str) -> None:
    for key in keys:
        assert isinstance(row[key], float | int) and math.isfinite(row[key]) and row[key] > 0, (key, row[key])


@pytest.fixture
def fake_runs(monkeypatch):
    """``formationkit run`` subprocesses replaced by a record of what they were asked (0.25 s each, exit 0)."""
    calls = []

    def run_seconds(name, directory, overrides=(), repeats=1, **env):
        assert Path(directory).is_dir()
        calls.append({"name": name, "overrides": tuple(overrides), "repeats": repeats, "env": env})
        return 0.25 if NUMPY_OVERRIDE not in overrides else 0.5, 0

    monkeypatch.setattr(bench, "_run_seconds", run_seconds)
    return calls


# ---------------------------------------------------------------------------------------------- examples
def test_an_example_row_times_the_run_and_simulate_against_the_numpy_engine(fake_runs):
    (row,) = run_bench([], unicycle_sizes=[], examples=["ch4-ex1"], example_overrides=SHORT, min_seconds=0.01)
    assert (row["kind"], row["case"], row["engine"]) == ("example", "ch4-ex1", "compiled")
    assert row["steps"] == 10 and row["vehicles"] == 9  # t_end 0.05 s at dt 5 ms; the leader and 8 followers
    _positive(row, "run_s", "numpy_run_s", "simulate_s", "numpy_simulate_s", "vehicle_steps_per_s")
    _positive(row, "numpy_vehicle_steps_per_s", "ratio_to_numpy", "run_ratio_to_numpy")
    assert row["run_ratio_to_numpy"] == row["numpy_run_s"] / row["run_s"] == 2.0
    assert row["ratio_to_numpy"] == row["numpy_simulate_s"] / row["simulate_s"]
    assert row["vehicle_steps_per_s"] == row["vehicles"] * row["steps"] / row["simulate_s"]
    assert row["run_exit_codes"] == [0, 0] and "contended" not in row
    # the run as given, then the same with the NumPy engine; the override comes last so that it wins
    assert [c["overrides"] for c in fake_runs] == [SHORT, (*SHORT, NUMPY_OVERRIDE)]
    assert all(c["name"] == "ch4-ex1" and c["env"] == {} for c in fake_runs)


def test_a_chapter_3_example_runs_on_numpy_and_counts_its_robots(fake_runs):
    (row,) = run_bench([], unicycle_sizes=[], examples=["ch3-ex2"], example_overrides=SHORT, min_seconds=0.01)
    assert row["engine"] == "numpy" and row["vehicles"] == bench._vehicles(bench._example_plan("ch3-ex2"))
    assert row["steps"] == 5
    _positive(row, "simulate_s", "numpy_simulate_s", "vehicle_steps_per_s")


def test_run_seconds_runs_formationkit_run_in_a_subprocess_and_cleans_up(tmp_path):
    seconds, code = bench._run_seconds("ch3-ex1", tmp_path, SHORT, repeats=1)
    assert code == 0 and math.isfinite(seconds) and seconds > 0
    assert list(tmp_path.iterdir()) == []  # the run directory went with its temporary parent


def test_a_failed_run_says_what_failed(tmp_path):
    with pytest.raises(RuntimeError, match="formationkit run ch3-ex2 exited with code 2"):
        bench._run_seconds("ch3-ex2", tmp_path, ("simulation.dt=-1",), repeats=1)


def test_bench_cli_examples_table_and_json(monkeypatch, fake_runs):
    monkeypatch.setattr(bench, "EXAMPLES", ("ch4-ex1",))
    real = bench.bench_example
    monkeypatch.setattr(bench, "bench_example", lambda name, **kw: real(name, **{**kw, "overrides": SHORT}))
    runner = CliRunner()
    res = runner.invoke(app, ["bench", "--examples", "--min-seconds", "0.01", "--json"])
    assert res.exit_code == 0, res.output
    (row,) = json.loads(res.stdout)  # naming --examples measures the examples only
    assert row["kind"] == EXAMPLE_CASE and row["case"] == "ch4-ex1"
    res = runner.invoke(app, ["bench", "--examples", "--min-seconds", "0.01"])
    assert res.exit_code == 0, res.output
    assert "thesis's examples" in res.stdout and "ch4-ex1" in res.stdout and "(4.34)" not in res.stdout
    # --example picks scenarios one by one; one that does not load is refused before anything runs
    res = runner.invoke(app, ["bench", "--example", "ch3-ex2", "--min-seconds", "0.01", "--json"])
    assert res.exit_code == 0, res.output
    assert [r["case"] for r in json.loads(res.stdout)] == ["ch3-ex2"]
    calls = len(fake_runs)
    res = runner.invoke(app, ["bench", "--example", "ch4-ex1", "--example", "no-such-example"])
    assert res.exit_code == 2 and "no-such-example" in res.output and len(fake_runs) == calls


# -------------------------------------------------------------------------------------------- cold start
def test_the_cold_start_runs_twice_on_one_fresh_numba_cache(monkeypatch):
    seen = []

    def child_json(code, args, what, env):
        cache = Path(env["NUMBA_CACHE_DIR"])
        seen.append(cache)
        assert cache.is_dir() and args[0] == "ch4-ex1" and json.loads(args[1]) == []
        if len(seen) == 1:
            assert list(cache.iterdir()) == []  # empty for the cold run
            (cache / "kernel.nbi").write_text("")
        return {"setup_s": 1.0, "simulate_s": 30.0 if len(seen) == 1 else 0.5, "status": "finished"}

    monkeypatch.setattr(bench, "_child_json", child_json)
    (row,) = run_bench([], unicycle_sizes=[], cold="ch4-ex1")
    assert len(seen) == 2 and seen[0] == seen[1] and not seen[0].exists()  # one cache, removed afterwards
    assert (row["kind"], row["case"], row["scenario"]) == ("cold-start", COLD_CASE, "ch4-ex1")
    assert (row["cold_simulate_s"], row["warm_simulate_s"], row["compile_s"]) == (30.0, 0.5, 29.5)
    assert row["cache_files"] == 1
    _positive(row, "cold_setup_s", "warm_setup_s", "cold_process_s", "warm_process_s")


def test_the_cold_start_script_runs_for_real_on_numpy():
    row = bench.bench_cold_start("ch3-ex2", overrides=SHORT)
    _positive(row, "cold_simulate_s", "warm_simulate_s", "cold_setup_s", "warm_process_s")
    assert row["compile_s"] == row["cold_simulate_s"] - row["warm_simulate_s"]


def test_bench_cli_cold_table(monkeypatch):
    fake = {
        "kind": "cold-start",
        "case": COLD_CASE,
        "scenario": "ch4-ex1",
        **dict.fromkeys(("cold_simulate_s", "warm_simulate_s", "compile_s", "cold_setup_s", "warm_setup_s"), 1.0),
        **dict.fromkeys(("cold_process_s", "warm_process_s"), 2.0),
        "cache_files": 3,
    }
    monkeypatch.setattr(bench, "bench_cold_start", lambda name, **kw: {**fake, "scenario": name})
    res = CliRunner().invoke(app, ["bench", "--cold"])
    assert res.exit_code == 0, res.output
    assert "cold start" in res.stdout and "ch4-ex1" in res.stdout and "(4.34)" not in res.stdout


# --------------------------------------------------------------------------------------------- contended
@pytest.fixture
def busy(monkeypatch):
    """The busy processes the bench starts."""
    started = []
    real = bench.start_busy_process

    def start():
        started.append(real())
        return started[-1]

    monkeypatch.setattr(bench, "start_busy_process", start)
    return started


def _gone(proc: subprocess.Popen) -> bool:
    return proc.returncode is not None and proc.poll() is not None


def test_contended_rows_compare_default_threads_with_one_and_stop_the_busy_process(monkeypatch, busy):
    """The rows' own measurements for real; the fresh processes (tested below) replaced by a record."""
    children = []

    def rate_in_child(case, key, seconds, overrides=(), **env):
        assert len(busy) == 1 and busy[0].poll() is None  # contended
        children.append((case, key, env))
        return {"rate": 2.0e5 if env else 1.0e5, "threads": 1 if env else 2}

    monkeypatch.setattr(bench, "_rate_in_child", rate_in_child)
    (observer,) = run_bench([2], unicycle_sizes=[], contended=True, min_seconds=0.01)
    assert len(busy) == 1 and _gone(busy[0])
    assert observer["case"] == OBSERVER_CASE and observer["contended"] is True
    _positive(observer, "agent_steps_per_s", "naive_agent_steps_per_s", "numpy_agent_steps_per_s")
    assert (observer["default_threads"], observer["default_threads_rate"], observer["one_thread_rate"]) == (2, 1e5, 2e5)
    assert observer["thread_ratio"] == 0.5
    assert children == [(OBSERVER_CASE, 2, {}), (OBSERVER_CASE, 2, {"NUMBA_NUM_THREADS": "1"})]
    # rows with no compiled engine have no threads to compare
    for row in ({"case": UNICYCLE_CASE, "n": 3}, {"kind": "example", "case": "ch3-ex1", "engine": "numpy"}):
        assert bench._contended_columns(row, 0.01) == {}
    assert children == children[:2]


def test_the_compiled_rates_of_contended_rows_measure_for_real():
    for case, key in ((OBSERVER_CASE, 2), (QUADROTOR_CASE, 2), (ENSEMBLE_CASE, 3), (EXAMPLE_CASE, "ch4-ex1")):
        rate = bench.COMPILED_RATES[case](key, 0.01, SHORT)
        assert math.isfinite(rate) and rate > 0, case


def test_the_one_thread_child_runs_on_one_thread():
    assert bench._rate_in_child(OBSERVER_CASE, 2, 0.01, NUMBA_NUM_THREADS="1")["threads"] == 1


@pytest.mark.parametrize("error", [RuntimeError("a measurement failed"), KeyboardInterrupt()])
def test_the_busy_process_runs_during_the_measurements_and_is_gone_when_one_raises(monkeypatch, busy, error):
    def measure(n, min_seconds):
        assert len(busy) == 1 and busy[0].poll() is None  # busy while measuring
        raise error

    monkeypatch.setattr(bench, "_observer_row", measure)
    with pytest.raises(type(error)):
        run_bench([2], unicycle_sizes=[], contended=True)
    assert len(busy) == 1 and _gone(busy[0])


def test_the_busy_loop_ends_itself_when_the_bench_dies():
    """The busy process holds our pipe: reading it to its end returns once the orphaned loop has exited.

    The parent exits at once, most likely before the loop's interpreter has started: the loop must still
    see that its parent is gone.
    """
    start = (
        f"import os, subprocess, sys; subprocess.Popen([sys.executable, '-c', {bench.BUSY_CODE!r}, str(os.getpid())])"
    )
    parent = subprocess.Popen([sys.executable, "-c", start], stdout=subprocess.PIPE)
    try:
        out, _ = parent.communicate(timeout=120)  # EOF: the parent and the busy loop it left behind are gone
    finally:
        parent.kill()
    assert parent.returncode == 0 and out == b""


def test_contended_examples_time_their_run_on_one_thread(monkeypatch, fake_runs):
    monkeypatch.setattr(
        bench,
        "_rate_in_child",
        lambda case, key, seconds, overrides=(), **env: {"rate": 3.0 if env else 4.0, "threads": 1 if env else 2},
    )
    (row,) = run_bench([], unicycle_sizes=[], examples=["ch4-ex1"], example_overrides=SHORT, contended=True)
    assert (row["default_threads"], row["default_threads_rate"], row["one_thread_rate"]) == (2, 4.0, 3.0)
    assert row["thread_ratio"] == 4.0 / 3.0
    assert fake_runs[-1]["env"] == {"NUMBA_NUM_THREADS": "1"} and fake_runs[-1]["overrides"] == SHORT
    assert row["one_thread_run_s"] == 0.25 and row["run_thread_ratio"] == 1.0


def test_bench_cli_contended_table_and_json(monkeypatch, busy):
    monkeypatch.setattr(
        bench,
        "_thread_columns",
        lambda case, key, seconds, overrides=(): {
            "default_threads": 2,
            "default_threads_rate": 1.0e6,
            "one_thread_rate": 2.0e6,
            "thread_ratio": 0.5,
        },
    )
    runner = CliRunner()
    res = runner.invoke(app, ["bench", "--sizes", "2", "--contended", "--min-seconds", "0.01", "--json"])
    assert res.exit_code == 0, res.output
    (row,) = json.loads(res.stdout)
    assert row["contended"] is True and row["thread_ratio"] == 0.5 and "agent_steps_per_s" in row
    res = runner.invoke(app, ["bench", "--sizes", "2", "--contended", "--min-seconds", "0.01"])
    assert res.exit_code == 0, res.output
    assert "contended" in res.stdout and "missed" in res.stdout and "0.50" in res.stdout
    assert len(busy) == 2 and all(_gone(p) for p in busy)
