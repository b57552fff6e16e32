"""Sweeps in this process: the sweep file, its expansion, bad input, failed runs as rows, resumption.

The Dask runs (2 workers, a killed worker) are in ``test_sweep_dask.py``.
"""

from __future__ import annotations

import importlib.machinery
import json
import os
import shutil
import subprocess
import sys
import types

import pytest
from typer.testing import CliRunner

import formationkit
from conftest import HANG_WATCHDOG_S
from formationkit.cli import app
from formationkit.errors import FormationError, ScenarioError
from formationkit.studies import runs as runs_module
from formationkit.studies.runs import InProcessPool, RowStore, execute, open_pool
from formationkit.studies.sweep import (
    base_document,
    expand,
    load_sweep,
    prepare,
    read_table,
    run_sweep,
    sweep_directory,
)

runner = CliRunner()

ISSUE_FORM = """
scenario = "ch4-ex1"
seeds = 4                       # four runs, with the scenario's top-level seed = 0, 1, 2, 3
[set]                           # fixed overrides for every run
"simulation.t_end" = 0.5
[grid]                          # the cartesian product of these
"protocol.c0" = [0.5, 1.0]
"""


def write(tmp_path, text: str, name: str = "sweep.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def resolved(path):
    spec = load_sweep(path)
    return spec.resolved(base_document(spec))


def test_the_issue_form_expands_to_grid_times_seeds(tmp_path):
    spec = load_sweep(write(tmp_path, ISSUE_FORM))
    runs = expand(spec)
    assert spec.count == len(runs) == 8
    assert [r.values for r in runs[:5]] == [{"protocol.c0": 0.5}] * 4 + [{"protocol.c0": 1.0}]
    assert [dict(r.overrides)["seed"] for r in runs] == [0, 1, 2, 3] * 2, "seeds vary fastest"
    tasks = prepare(spec, source="s")
    assert [t.scenario.seed for t in tasks] == [0, 1, 2, 3] * 2
    assert {t.scenario.protocol.c0 for t in tasks} == {0.5, 1.0}
    assert all(t.scenario.simulation.t_end == 0.5 for t in tasks)
    assert len({t.key for t in tasks}) == 8


def test_unquoted_dotted_keys_mean_the_same_and_variants_and_draws_multiply(tmp_path):
    text = """
scenario = "ch4-ex1"
[set]
simulation.t_end = 0.5          # an unquoted dotted key: a nested table, flattened to the same override
[grid]
protocol.c0 = [0.5, 1.0]
[random]
draws = 3
seed = 11
"leader.x0[0]" = { uniform = [0.0, 1.0] }
[[variants]]
name = "slow"
set = { "simulation.dt" = 0.01 }
[[variants]]
name = "fast"
"""
    spec = load_sweep(write(tmp_path, text))
    assert spec.set == {"simulation.t_end": 0.5} and list(spec.grid) == ["protocol.c0"]
    runs = expand(spec)
    assert len(runs) == spec.count == 2 * 2 * 3
    draws = [r.values["leader.x0[0]"] for r in runs[:3]]
    assert len(set(draws)) == 3 and all(0 <= d < 1 for d in draws)
    assert [r.values["leader.x0[0]"] for r in expand(load_sweep(write(tmp_path, text, "again.toml")))][:3] == draws
    other = text.replace("seed = 11", "seed = 12")
    assert [r.values["leader.x0[0]"] for r in expand(load_sweep(write(tmp_path, other, "o.toml")))][:3] != draws
    tasks = prepare(spec, source="s")
    assert {t.scenario.simulation.dt for t in tasks if t.values["variant"] == "slow"} == {0.01}
    assert tasks[0].scenario.leader.x0[0] == draws[0] and tasks[0].scenario.leader.x0[1] == 0.4


@pytest.mark.parametrize(
    "body, expected",
    [
        ('[grid]\n"protocol.c00" = [0.5]', ["run 0 (protocol.c00=0.5)", "protocol.c00", "unknown key"]),
        ('[grid]\n"simulation.dt" = [0.005, -1.0]', ["run 1 (simulation.dt=-1.0)", "simulation.dt", "greater than 0"]),
        ('[grid]\n"protocol.c0" = []', ["grid", "protocol.c0", "empty"]),
        ('[grid]\n"protocol.c0" = 0.5', ["grid", "protocol.c0", "expected a list"]),
        ('[grid]\n"protocol.c0" = [0.5, 0.5]', ["run 1", "same scenario as run 0"]),
        ('[set]\n"protocol.c0" = 1.0\n[grid]\n"protocol.c0" = [0.5]', ["protocol.c0", "[grid]", "[set]"]),
        ("seeds = 3\n[grid]\nseed = [1, 2]", ["seed", "[grid]", "seeds"]),
        ("seeds = []", ["seeds", "at least one seed"]),
        ('colour = "red"', ["colour", "unknown key"]),
        ('[random]\ndraws = 2\n"protocol.c0" = { uniform = [2.0, 1.0] }', ["random", "protocol.c0", "lo < hi"]),
        ('[[variants]]\nname = "a"\n[[variants]]\nname = "a"', ["variants", "unique"]),
    ],
)
def test_bad_sweep_files_are_refused_before_any_run(tmp_path, body, expected):
    path = write(tmp_path, 'scenario = "ch4-ex1"\n' + body + "\n")
    with pytest.raises(ScenarioError) as info:
        prepare(load_sweep(path), source=str(path))
    for text in expected:
        assert text in str(info.value), str(info.value)


def test_cli_bad_input_writes_nothing(tmp_path):
    out = tmp_path / "out"
    cases = [
        ('scenario = "ch4-ex1"\nseeds = 4\n', ["--limit", "3"], "more than the limit of 3"),
        ('scenario = "nope"\n', [], "neither a scenario file nor a built-in"),
        (
            'scenario = "ch4-ex1"\n[set]\n"simulation.t_end" = 0.2\n',
            ["--scheduler", "tcp://127.0.0.1:1"],
            "no Dask scheduler answers",
        ),
        (
            'scenario = "ch4-ex1"\n[grid]\n"simulation.integrator" = ["rk4", "nope"]\n',
            ["--workers", "1"],
            "run 1 (simulation.integrator=nope)",
        ),
    ]
    for text, options, message in cases:
        res = runner.invoke(app, ["sweep", str(write(tmp_path, text)), "-o", str(out), *options])
        assert res.exit_code == 2, res.output
        assert message in res.output, res.output
        assert not out.exists(), f"{message}: nothing may be written"
    with pytest.raises(FormationError, match="expected tcp://HOST:PORT"):
        open_pool(scheduler="127.0.0.1")


def test_failed_and_diverged_runs_are_rows_and_the_sweep_goes_on(tmp_path):
    path = write(
        tmp_path,
        """
scenario = "ch4-ex1"
[set]
"simulation.t_end" = 0.5
[grid]
"protocol.c0" = [-1.0, 0.5]
"simulation.divergence_limit" = [1e8, 2.0]
""",
    )
    spec = resolved(path)
    rows = run_sweep(
        spec, sweep_directory(tmp_path / "out", spec), InProcessPool(), prepare(spec, source="s"), figures=False
    )
    by = {(r["protocol.c0"], r["simulation.divergence_limit"]): r for r in rows}
    assert by[(-1.0, 1e8)]["status"] == "refused" and "c_i(0)" in by[(-1.0, 1e8)]["message"]
    assert by[(0.5, 2.0)]["status"] == "diverged" and by[(0.5, 2.0)]["message"]
    assert by[(0.5, 1e8)]["status"] == "finished" and by[(0.5, 1e8)]["output_error_final_max"] > 0
    table = read_table(tmp_path / "out" / "results.parquet")
    assert [r["status"] for r in table] == [r["status"] for r in rows]
    assert list(table[0])[:6] == ["run", "protocol.c0", "simulation.divergence_limit", "seed", "key", "status"]


SIX = """
scenario = "ch4-ex1"
seeds = 3
[set]
"simulation.t_end" = 0.5
[grid]
"protocol.c0" = [0.5, 1.0]
"""


def test_interrupted_sweep_keeps_finished_runs_and_a_rerun_computes_only_the_rest(tmp_path, monkeypatch):
    monkeypatch.setattr(runs_module, "ensemble_available", lambda: False)  # one run per chunk
    spec = resolved(write(tmp_path, SIX))
    tasks = prepare(spec, source="s")
    out = tmp_path / "out"

    def interrupt(state):
        if state.done == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_sweep(spec, sweep_directory(out, spec), InProcessPool(), tasks, progress=interrupt)
    assert len(list((out / "rows").glob("*.json"))) == 2
    assert len(read_table(out / "results.parquet")) == 2, "the table holds the finished runs"
    leftovers = [p.name for p in out.rglob(".*")]
    assert leftovers == [], f"half-written files left: {leftovers}"

    states = []
    rows = run_sweep(
        spec, sweep_directory(out, spec), InProcessPool(), tasks, progress=lambda s: states.append((s.done, s.reused))
    )
    assert states[0] == (2, 2) and states[-1] == (6, 2), "only the four missing runs are computed"
    fresh = run_sweep(spec, sweep_directory(tmp_path / "fresh", spec), InProcessPool(), tasks, figures=False)
    assert rows == fresh
    assert read_table(out / "results.parquet") == read_table(tmp_path / "fresh" / "results.parquet")
    assert (out / "figures").is_dir() and list((out / "figures").glob("*.png"))


def test_a_directory_of_another_sweep_is_refused(tmp_path):
    one = write(tmp_path, 'scenario = "ch4-ex1"\n[set]\n"simulation.t_end" = 0.2\n', "one.toml")
    two = write(tmp_path, 'scenario = "ch4-ex1"\n[set]\n"simulation.t_end" = 0.3\n', "two.toml")
    out = tmp_path / "out"
    res = runner.invoke(app, ["sweep", str(one), "-o", str(out), "--workers", "1", "--no-figures"])
    assert res.exit_code == 0, res.output
    before = sorted(p.name for p in out.rglob("*"))
    res = runner.invoke(app, ["sweep", str(two), "-o", str(out), "--workers", "1"])
    assert res.exit_code == 2 and "holds the results of another study" in res.output, res.output
    assert sorted(p.name for p in out.rglob("*")) == before
    res = runner.invoke(app, ["sweep", str(one), "-o", str(out), "--workers", "1", "--no-figures"])
    assert res.exit_code == 0 and "1 runs (1 from earlier): 1 finished" in res.output, res.output
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "notes.txt").write_text("mine")
    res = runner.invoke(app, ["sweep", str(one), "-o", str(tmp_path / "other")])
    assert res.exit_code == 2 and "not a study directory" in res.output
    # the resolved spec is itself a sweep file of the same sweep
    assert load_sweep(out / "sweep.toml").hash == resolved(one).hash


def test_trajectories_are_written_per_key(tmp_path):
    path = write(tmp_path, 'scenario = "ch4-ex1"\nseeds = 2\n[set]\n"simulation.t_end" = 0.2\n')
    res = runner.invoke(app, ["sweep", str(path), "-o", str(tmp_path / "out"), "--workers", "1", "--trajectories"])
    assert res.exit_code == 0, res.output
    from formationkit.io.netcdf import read_dataset

    for row in read_table(tmp_path / "out" / "results.parquet"):
        ds = read_dataset(tmp_path / "out" / "runs" / f"{row['key']}.nc")
        assert ds.attrs["plan_key"] == row["key"] and float(ds.time[-1]) == pytest.approx(0.2)


def test_runs_that_share_a_batch_key_go_through_simulate_ensemble(tmp_path, monkeypatch):
    """The integration with ``formationkit.sim.ensemble`` (a stand-in here): grouped by batch_key, same rows."""
    from formationkit.sim.simulate import simulate

    calls = []
    fake = types.ModuleType(runs_module.ENSEMBLE_MODULE)
    fake.__spec__ = importlib.machinery.ModuleSpec(runs_module.ENSEMBLE_MODULE, None)
    fake.batch_key = lambda plan: None if plan.scenario.protocol.c0 == 0.5 else plan.design.agent.n
    fake.simulate_ensemble = lambda plans: calls.append(len(plans)) or [simulate(p) for p in plans]
    spec = resolved(
        write(
            tmp_path,
            'scenario = "ch4-ex1"\nseeds = 2\n[set]\n"simulation.t_end" = 0.2\n'
            '[grid]\n"protocol.c0" = [0.5, 1.0, 2.0]\n',
        )
    )
    tasks = prepare(spec, source="s")
    alone = execute(tasks, InProcessPool())
    monkeypatch.setitem(sys.modules, runs_module.ENSEMBLE_MODULE, fake)
    assert runs_module.ensemble_available()
    batched = execute(tasks, InProcessPool(), RowStore(tmp_path / "rows"))
    assert sum(calls) == 4 and min(calls) > 1, "the runs of c0 = 1 and 2 are batched; c0 = 0.5 cannot batch"
    assert batched == alone
    assert json.loads((tmp_path / "rows" / f"{tasks[0].key}.json").read_text()) == alone[0]


def test_a_scenario_file_is_read_relative_to_the_sweep_file(tmp_path):
    import tomli_w

    from conftest import builtin_dict

    (tmp_path / "sub").mkdir()
    d = builtin_dict("ch4-ex1")
    d["name"] = "mine"
    (tmp_path / "sub" / "base.toml").write_text(tomli_w.dumps(d))
    path = write(tmp_path / "sub", 'scenario = "base.toml"\nseeds = [5, 9]\n')
    spec = load_sweep(path)
    assert spec.scenario == str(tmp_path / "sub" / "base.toml")
    tasks = prepare(spec, source=str(path))
    assert [(t.scenario.name, t.scenario.seed) for t in tasks] == [("mine", 5), ("mine", 9)]
    assert resolved(path).base == d, "the resolved spec holds the base document itself"


def test_a_scheduler_without_workers_is_refused_not_waited_for():
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=0, dashboard_address=None) as cluster:
        with pytest.raises(FormationError, match="has no workers"):
            open_pool(scheduler=cluster.scheduler_address, timeout=0.5)


# ---------------------------------------------------------------------------- reruns (issue 21)
FOUR = """
scenario = "ch4-ex1"
seeds = 2
[set]
"simulation.t_end" = 0.2
[grid]
"protocol.c0" = [0.5, 1.0]
"""


def _files(out) -> dict:
    """Every file and folder of a sweep directory with its inode and modification time [ns]."""
    return {p.relative_to(out).as_posix(): (p.stat().st_ino, p.stat().st_mtime_ns) for p in [out, *out.rglob("*")]}


def _no_cluster_and_no_run(monkeypatch) -> None:
    """Starting a Dask cluster or client, or computing a run, fails the test."""
    distributed = pytest.importorskip("distributed")

    def refuse(*args, **kwargs):
        raise AssertionError("a rerun with nothing missing started a cluster or computed a run")

    monkeypatch.setattr(distributed, "LocalCluster", refuse)
    monkeypatch.setattr(distributed, "Client", refuse)
    monkeypatch.setattr(runs_module, "run_chunk", refuse)


def test_a_finished_sweep_reruns_at_once_without_a_cluster_and_rewrites_nothing(tmp_path, monkeypatch):
    path, out = write(tmp_path, FOUR), tmp_path / "out"
    res = runner.invoke(app, ["sweep", str(path), "-o", str(out), "--workers", "1"])
    assert res.exit_code == 0, res.output
    before = _files(out)
    assert any(name.startswith("figures/") for name in before)
    _no_cluster_and_no_run(monkeypatch)
    res = runner.invoke(app, ["sweep", str(path), "-o", str(out), "--workers", "2"])
    assert res.exit_code == 0, res.output
    assert "4 runs (4 from earlier): 4 finished" in res.output and "sweep: 4 runs" in res.output, res.output
    assert _files(out) == before, "no row, table, figure or spec file is written again"


def test_a_rerun_reads_what_is_done_without_importing_dask_or_the_simulation(tmp_path):
    path, out = write(tmp_path, FOUR), tmp_path / "out"
    res = runner.invoke(app, ["sweep", str(path), "-o", str(out), "--workers", "1", "--no-figures"])
    assert res.exit_code == 0, res.output
    script = (
        "import json, sys\n"
        "from formationkit.cli import app\n"
        f"sys.argv = ['formationkit', 'sweep', {str(path)!r}, '-o', {str(out)!r}, '--no-figures']\n"
        "try:\n    app()\nexcept SystemExit as exc:\n    code = exc.code\n"
        "heavy = ('dask', 'distributed', 'numba', 'xarray', 'matplotlib', 'pyarrow', 'sympy', 'scipy',\n"
        "         'formationkit.sim', 'formationkit.synthesis.plan', 'formationkit.analysis', 'formationkit.viz')\n"
        "print(json.dumps([code, sorted(m for m in sys.modules if m.split('.')[0] in heavy or m.startswith(heavy))]))\n"
    )
    src = str(os.path.dirname(os.path.dirname(formationkit.__file__)))
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([src, os.environ.get("PYTHONPATH", "")]))
    done = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, env=env, timeout=HANG_WATCHDOG_S
    )
    code, imported = json.loads(done.stdout.strip().splitlines()[-1])
    assert code in (0, None), done.stderr
    assert imported == [], f"a rerun with nothing missing imported {imported}"
    assert "4 runs (4 from earlier)" in done.stdout


def test_a_rerun_with_runs_missing_computes_those_only_and_consolidates_again(tmp_path, monkeypatch):
    path, out = write(tmp_path, FOUR), tmp_path / "out"
    assert runner.invoke(app, ["sweep", str(path), "-o", str(out), "--workers", "1"]).exit_code == 0
    table = read_table(out / "results.parquet")
    lost = out / "rows" / f"{table[2]['key']}.json"
    lost.unlink()
    before = _files(out)
    distributed = pytest.importorskip("distributed")
    monkeypatch.setattr(distributed, "LocalCluster", lambda *a, **k: pytest.fail("one run needs no cluster"))
    res = runner.invoke(app, ["sweep", str(path), "-o", str(out), "--workers", "2"])
    assert res.exit_code == 0 and "4 runs (3 from earlier): 4 finished" in res.output, res.output
    after = _files(out)
    rows = {name for name in after if name.startswith("rows/")}
    assert {name for name in rows if after[name] != before.get(name)} == {f"rows/{lost.name}"}
    assert after["results.parquet"] != before["results.parquet"] and read_table(out / "results.parquet") == table
    figures = [name for name in after if name.endswith(".png")]
    assert figures and all(after[name] != before[name] for name in figures), "the figures are drawn again"


def test_a_table_or_figures_older_than_the_rows_are_written_again(tmp_path, monkeypatch):
    path, out = write(tmp_path, FOUR), tmp_path / "out"
    assert runner.invoke(app, ["sweep", str(path), "-o", str(out), "--workers", "1", "--no-figures"]).exit_code == 0
    table = read_table(out / "results.parquet")
    assert not (out / "figures").exists()
    _no_cluster_and_no_run(monkeypatch)
    res = runner.invoke(app, ["sweep", str(path), "-o", str(out), "--workers", "2"])  # figures asked for now
    assert res.exit_code == 0, res.output
    assert list((out / "figures").glob("*.png"))
    (out / "results.parquet").unlink()  # as if the process died between its last row and the table
    shutil.rmtree(out / "figures")
    rows = {k: v for k, v in _files(out).items() if k.startswith("rows/")}
    res = runner.invoke(app, ["sweep", str(path), "-o", str(out), "--workers", "2"])
    assert res.exit_code == 0, res.output
    assert read_table(out / "results.parquet") == table and list((out / "figures").glob("*.png"))
    assert {k: v for k, v in _files(out).items() if k.startswith("rows/")} == rows


def test_the_pool_fits_the_runs_left():
    distributed = pytest.importorskip("distributed")
    started = []

    class Cluster:
        def __init__(self, n_workers, **kwargs):
            started.append(n_workers)

        def close(self):
            pass

    class Client:
        def __init__(self, cluster):
            pass

        def scheduler_info(self):
            return {"workers": dict.fromkeys(range(started[-1]))}

        def close(self):
            pass

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(distributed, "LocalCluster", Cluster)
        mp.setattr(distributed, "Client", Client)
        mp.setattr(runs_module, "machine_workers", lambda: 8)  # workers beyond the cores are capped
        assert isinstance(open_pool(4, runs=0), InProcessPool)
        assert isinstance(open_pool(4, scheduler="tcp://127.0.0.1:1", runs=0), InProcessPool), "not contacted"
        assert isinstance(open_pool(4, runs=1), InProcessPool)
        assert open_pool(4, runs=3).workers == 3 and open_pool(2, runs=30).workers == 2
        assert open_pool(4).workers == 4
    assert started == [3, 2, 4]
    assert [t.key for t in runs_module.missing([], RowStore(None))] == []
