"""Sweeps on a local ``dask.distributed`` cluster of two worker processes: equal to single runs, a killed worker.

One cluster serves both tests (starting worker processes is most of their time); the sweep reaches
it through ``--scheduler``, as it would an existing cluster.
"""

from __future__ import annotations

import json
import os
import signal
import threading
import time

import pytest
from typer.testing import CliRunner

from conftest import HANG_WATCHDOG_S
from formationkit.cli import app
from formationkit.studies.runs import DaskPool, InProcessPool
from formationkit.studies.sweep import base_document, load_sweep, prepare, read_table, run_sweep, sweep_directory

distributed = pytest.importorskip("distributed")
runner = CliRunner()

C0 = [0.5, 1.0, 1.5, 2.0]
MUST_HOLD = f"""
scenario = "ch4-ex1"
seeds = 4
[set]
"simulation.t_end" = 1.0
[grid]
"protocol.c0" = {C0}
"""


@pytest.fixture(scope="module")
def cluster():
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as c:
        yield c


def test_two_worker_sweep_equals_formationkit_run_one_by_one(tmp_path, cluster):
    """The issue's must-hold: 16 runs of ch4-ex1 (4 seeds x 4 gains) on 2 workers, each equal to `formationkit run`."""
    path = tmp_path / "sweep.toml"
    path.write_text(MUST_HOLD)
    res = runner.invoke(
        app,
        ["sweep", str(path), "-o", str(tmp_path / "sweep"), "--scheduler", cluster.scheduler_address, "--no-figures"],
    )
    assert res.exit_code == 0, res.output
    assert "16 runs: 16 finished" in res.output
    rows = read_table(tmp_path / "sweep" / "results.parquet")
    assert len(rows) == 16 and len({r["key"] for r in rows}) == 16
    for row in rows:
        out = tmp_path / f"run-{row['run']}"
        res = runner.invoke(
            app,
            [
                "run",
                "ch4-ex1",
                "--set",
                "simulation.t_end=1.0",
                "--set",
                f"seed={row['seed']}",
                "--set",
                f"protocol.c0={row['protocol.c0']}",
                "-o",
                str(out),
                "--no-figures",
            ],
        )
        assert res.exit_code == 0, res.output
        metrics = json.loads((out / "metrics.json").read_text())
        plan = json.loads((out / "plan.json").read_text())
        assert row["key"] == plan["key"]
        assert row["status"] == metrics["status"]
        summary = {k: v for k, v in metrics["summary"].items() if v is None or isinstance(v, (bool, int, float))}
        assert summary and {k: row[k] for k in summary} == summary, f"run {row['run']} differs from formationkit run"


KILL = """
scenario = "ch4-ex1"
seeds = 4
[set]
"simulation.t_end" = 20.0
[grid]
"protocol.c0" = [0.5, 1.0, 1.5, 2.0]
"""


def _wait_for(predicate, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout:g} s waiting for {what}")
        time.sleep(0.02)


def test_a_killed_worker_loses_nothing_and_changes_nothing(tmp_path, cluster):
    path = tmp_path / "kill.toml"
    path.write_text(KILL)
    spec = load_sweep(path)
    spec = spec.resolved(base_document(spec))
    tasks = prepare(spec, source="kill")
    pool = DaskPool(distributed.Client(cluster))
    out = tmp_path / "killed"
    try:
        pids = list(pool.client.run(os.getpid).values())
        assert len(pids) == 2
        result: dict = {}
        thread = threading.Thread(
            target=lambda: result.update(rows=run_sweep(spec, sweep_directory(out, spec), pool, tasks, figures=False))
        )
        thread.start()
        _wait_for(
            lambda: (out / "rows").is_dir() and any((out / "rows").glob("*.json")), HANG_WATCHDOG_S, "the first row"
        )
        at_kill = len(list((out / "rows").glob("*.json")))
        os.kill(pids[0], signal.SIGKILL)
        thread.join(timeout=HANG_WATCHDOG_S)
        assert not thread.is_alive(), "the sweep must finish after losing a worker"
    finally:
        pool.close()
    assert at_kill < len(tasks), "the worker was killed mid-sweep"
    undisturbed = run_sweep(spec, sweep_directory(tmp_path / "calm", spec), InProcessPool(), tasks, figures=False)
    assert result["rows"] == undisturbed
    assert read_table(out / "results.parquet") == read_table(tmp_path / "calm" / "results.parquet")
    assert sorted(p.name for p in (out / "rows").iterdir()) == sorted(f"{t.key}.json" for t in tasks), (
        "one finished row per run, nothing half-written"
    )
