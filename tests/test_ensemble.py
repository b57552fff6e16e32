"""Ensembles: runs batched on the agent axis equal the same runs made one by one, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import builtin_dict
from formationkit.scenarios.load import load_scenario, parse_scenario
from formationkit.sim import ensemble
from formationkit.sim.compiled import CompiledBatch
from formationkit.sim.ensemble import batch_key, simulate_ensemble
from formationkit.sim.simulate import build_runtime, simulate
from formationkit.studies.bench import bench_scenario
from formationkit.synthesis.plan import design

pytest.importorskip("numba")


def _plan(d: dict):
    return design(parse_scenario(d, source="test"))


def _assert_identical(a, b) -> None:
    assert a.status == b.status
    assert set(a.dataset.data_vars) == set(b.dataset.data_vars)
    for name in b.dataset.data_vars:
        np.testing.assert_array_equal(a.dataset[name].values, b.dataset[name].values, err_msg=name)
    np.testing.assert_array_equal(a.dataset.time.values, b.dataset.time.values)
    assert a.dataset.attrs == b.dataset.attrs


def _members() -> list[dict]:
    """Ten-agent runs of one structure: other seeds, gains, formations, graphs, starts; member 3 diverges."""
    out = []
    for k in range(6):
        d = bench_scenario(10, seed=k)  # seed: initial draws and a different random graph
        d["simulation"]["t_end"] = 0.5
        d["protocol"]["c0"] = 1.0 + 0.25 * k  # an adaptive gain's start
        d["formation"]["phases"][0]["scale"] = 10.0 + k
        d["formation"]["omega"] = 0.1 * (k % 3)
        out.append(d)
    out[3]["initial"]["x"][0] = "1e4*eta"  # blows up: its status, not a crashed ensemble
    out[4]["protocol"]["start"] = 0.2
    return out


def test_batched_members_equal_their_runs_alone_bit_for_bit():
    plans = [_plan(d) for d in _members()]
    assert len({batch_key(p) for p in plans}) == 1
    # one kernel call, two stacked blocks: member 4 starts its protocol later, the others share every gain
    blocks = CompiledBatch([build_runtime(p) for p in plans], plans[0].settings).blocks
    assert sorted(map(len, blocks)) == [1, 5]
    batched = simulate_ensemble(plans)
    alone = [simulate(p) for p in plans]
    assert [t.status.status.value for t in batched].count("diverged") == 1
    assert batched[3].status.status.value == "diverged" and batched[3].status.agent is not None
    for a, b in zip(batched, alone):
        _assert_identical(a, b)
    # the diverged member's record ends where its run alone ends; the others run to t_end
    assert batched[3].dataset.sizes["time"] < batched[0].dataset.sizes["time"] == 6


def test_other_gains_and_protocols_batch_too():
    """(4.56) with other boundary layers and seeds, and the edge-based (4.11) with other c0, each batched with its variants."""
    base = builtin_dict("fleet-20")
    base["simulation"]["t_end"] = 0.5
    variants = []
    for k in range(3):
        d = {**base, "seed": k, "protocol": {**base["protocol"], "epsilon": 0.005 * (k + 1)}}
        variants.append(_plan(d))
    from test_protocols import _undirected_followers

    edge = _undirected_followers(builtin_dict("ch4-ex1"))
    edge["simulation"]["t_end"] = 0.5
    edge_plans = [_plan({**edge, "protocol": {**edge["protocol"], "c0": c0}}) for c0 in (0.5, 1.0)]
    plans = variants + edge_plans
    keys = [batch_key(p) for p in plans]
    assert len(set(keys[:3])) == 1 and len(set(keys[3:])) == 1 and keys[0] != keys[3]
    for a, p in zip(simulate_ensemble(plans), plans):
        _assert_identical(a, simulate(p))


def test_unbatchable_plans_run_alone_in_order(monkeypatch):
    """Missions, vehicle plants and network effects have no key; the order of the result is the plans'."""
    d = builtin_dict("double-integrator-delays")
    d["simulation"]["t_end"] = 0.1
    network = _plan(d)
    assert batch_key(network) is None
    assert batch_key(design(load_scenario("ch3-ex1"))) is None
    numpy_engine = bench_scenario(10)
    numpy_engine["simulation"].update(t_end=0.5, engine="numpy")
    assert batch_key(_plan(numpy_engine)) is None
    small = [_plan({**m, "seed": 100 + k}) for k, m in enumerate(_members()[:3])]
    monkeypatch.setattr(ensemble, "RECORD_FLOATS", 1)  # one run per batch: batches split cleanly
    calls = []
    plans = [small[0], network, small[1], small[2]]
    out = simulate_ensemble(plans, progress=lambda done, total: calls.append((done, total)))
    for a, p in zip(out, plans):
        _assert_identical(a, simulate(p))
    assert calls[-1] == (4, 4) and [c[0] for c in calls] == sorted(c[0] for c in calls)


def test_structure_decides_the_key():
    a = _plan(_members()[0])
    other_size = bench_scenario(11)
    other_size["simulation"]["t_end"] = 0.5
    other_step = _members()[0]
    other_step["simulation"]["dt"] = 0.005
    assert batch_key(a) != batch_key(_plan(other_size))
    assert batch_key(a) != batch_key(_plan(other_step))
    assert simulate_ensemble([]) == []


def test_bench_reports_the_ensemble_with_its_baselines():
    import json

    from typer.testing import CliRunner

    from formationkit.cli import app

    res = CliRunner().invoke(app, ["bench", "--ensemble-runs", "12", "--min-seconds", "0.01", "--json"])
    assert res.exit_code == 0, res.output
    (row,) = json.loads(res.stdout)
    assert row["kind"] == "ensemble" and row["runs"] == 12 and row["n"] == 10
    for key in ("agent_steps_per_s", "sequential_agent_steps_per_s", "sequential_compiled_agent_steps_per_s"):
        assert row[key] > 0
    assert row["speedup"] == row["agent_steps_per_s"] / row["sequential_agent_steps_per_s"]


def test_full_access_members_hear_their_own_leader():
    """(4.25): each follower's observer uses its own run's leader output, not the first stacked run's."""
    from test_protocols import _full_access

    plans = []
    for k in range(2):
        d = _full_access(builtin_dict("ch4-ex1"))
        d["simulation"]["t_end"] = 0.5
        d["leader"]["x0"] = [float(v) + 3.0 * k for v in d["leader"]["x0"]]  # same gains: one stacked block
        plans.append(_plan(d))
    assert [len(b) for b in CompiledBatch([build_runtime(p) for p in plans], plans[0].settings).blocks] == [2]
    for a, p in zip(simulate_ensemble(plans), plans):
        _assert_identical(a, simulate(p))
