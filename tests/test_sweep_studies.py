"""Studies on the sweep machinery: the convergence rate, the built-in studies, resumption of compare-protocols."""

from __future__ import annotations

import json

import numpy as np
import pytest
import tomli_w
import xarray as xr
from typer.testing import CliRunner

from conftest import builtin_dict
from formationkit.analysis.convergence import convergence_rate
from formationkit.cli import app
from formationkit.graphs import Topology
from formationkit.sim.recording import RunStatus, Status
from formationkit.sim.trajectory import Trajectory
from formationkit.studies.runs import InProcessPool, RowStore
from formationkit.studies.sweep import base_document, prepare, read_table, run_sweep, sweep_directory
from formationkit.studies.topology import convergence_study, delay_margin_study, random_graphs, topology_measures

runner = CliRunner()


def _trajectory(t, e, status=Status.FINISHED):
    err = np.zeros((t.size, 3, 2))
    err[:, 0] = np.nan
    err[:, 1, 0] = e
    err[:, 2, 1] = 0.5 * e
    ds = xr.Dataset({"output_error": (("time", "agent", "output"), err)}, coords={"time": t})
    return Trajectory(ds, RunStatus(status))


def test_convergence_rate_of_an_exponential_is_its_exponent():
    t = np.linspace(0.0, 10.0, 201)
    e = 3.0 * np.exp(-0.7 * t) * (1 + 0.5 * np.exp(-5 * t))  # a fast transient the fit leaves out
    assert convergence_rate(_trajectory(t, e)) == pytest.approx(0.7, rel=1e-4)
    assert convergence_rate(_trajectory(t, np.maximum(np.exp(-4 * t), 1e-12))) == pytest.approx(4.0, rel=1e-6), (
        "samples at the round-off floor are ignored"
    )
    assert convergence_rate(_trajectory(t, e, Status.DIVERGED)) is None


def test_random_graph_families_are_leader_rooted_and_reproducible():
    family = random_graphs(8, 4, seed=3)
    assert family == random_graphs(8, 4, seed=3) and family != random_graphs(8, 4, seed=4)
    degrees = []
    for _, edges in family:
        T = Topology.from_edges(8, edges)
        assert T.has_spanning_tree
        degrees.append(T.n_edges / 8)
    assert degrees[0] == 1.0 and degrees[-1] > degrees[0], "a tree first, denser graphs after"


def test_convergence_study_rows_carry_lambda0_of_their_graph(tmp_path):
    spec = convergence_study(graphs=3, t_end=4.0)
    spec = spec.resolved(base_document(spec))
    tasks = prepare(spec, source="study", measures=(topology_measures,))
    rows = run_sweep(spec, sweep_directory(tmp_path / "out", spec), InProcessPool(), tasks, figures=False)
    for row, (name, edges) in zip(rows, random_graphs(8, 3)):
        assert row["variant"] == name and row["status"] == "finished"
        g, lam0 = Topology.from_edges(8, edges).lemma_4_2()
        assert row["lambda0"] == pytest.approx(lam0, rel=1e-12) and row["g_min"] == pytest.approx(g.min())
        assert row["mean_in_degree"] == pytest.approx(len(edges) / 8)
        assert row["convergence_rate"] > 0
    assert [r["key"] for r in read_table(tmp_path / "out" / "results.parquet")] == [t.key for t in tasks]


def test_delay_margin_study_resumes_from_its_rows(tmp_path):
    base = builtin_dict("ch4-ex1")
    base["simulation"] |= {"t_end": 1.0}
    store = RowStore(tmp_path / "rows")
    states = []
    rows = delay_margin_study(
        base,
        graphs=2,
        band=50.0,
        upper=0.1,
        iterations=1,
        store=store,
        progress=lambda s: states.append((s.done, s.reused)),
    )
    assert [r["output_delay_margin"] for r in rows] == [0.1, 0.1], "a generous band settles at the upper delay"
    assert states[-1][1] == 0
    states.clear()
    again = delay_margin_study(
        base,
        graphs=2,
        band=50.0,
        upper=0.1,
        iterations=1,
        store=RowStore(tmp_path / "rows"),
        progress=lambda s: states.append((s.done, s.reused)),
    )
    assert again == rows and all(done == reused for done, reused in states), "every trial is reused"


def test_compare_protocols_with_a_directory_resumes(tmp_path):
    d = builtin_dict("ch4-ex1")
    d["simulation"] |= {"t_end": 0.5}
    path = tmp_path / "s.toml"
    path.write_text(tomli_w.dumps(d))
    out = tmp_path / "cmp"
    first = runner.invoke(app, ["compare-protocols", str(path), "--json", "-o", str(out)])
    assert first.exit_code == 0, first.output
    assert len(read_table(out / "results.parquet")) == 5 and len(list((out / "rows").glob("*.json"))) == 5
    again = runner.invoke(app, ["compare-protocols", str(path), "--json", "-o", str(out)])
    assert again.exit_code == 0 and "(5 from earlier)" in again.stderr
    assert json.loads(again.stdout) == json.loads(first.stdout)
    d["simulation"]["t_end"] = 0.6
    path.write_text(tomli_w.dumps(d))
    other = runner.invoke(app, ["compare-protocols", str(path), "-o", str(out)])
    assert other.exit_code == 2 and "another study" in other.output
