"""compare-protocols and delay-margin through the CLI."""

from __future__ import annotations

import json

import pytest
import tomli_w
from typer.testing import CliRunner

from conftest import builtin_dict
from formationkit.cli import app
from formationkit.scenarios.schema import NetworkTable
from formationkit.studies.compare import protocol_variant
from formationkit.studies.delay_margin import delay_network

runner = CliRunner()


@pytest.fixture
def short_ex1(tmp_path):
    d = builtin_dict("ch4-ex1")
    d["simulation"] |= {"t_end": 1.0}
    path = tmp_path / "short.toml"
    path.write_text(tomli_w.dumps(d))
    return path


def test_protocol_variants_satisfy_their_assumptions():
    d = builtin_dict("ch4-ex1")
    full, notes = protocol_variant(d, "full-access")
    heard = {e[1] for e in full["graph"]["edges"] if e[0] == 0}
    assert heard == set(range(1, 9)) and "leader links added to [2, 3, 4, 5, 6, 7, 8]" in notes[0]
    assert d["graph"]["edges"] != full["graph"]["edges"], "the original must not be modified"
    li, notes = protocol_variant(d, "observer-leader-input")
    assert li["protocol"]["c0"] == 1.0 and li["protocol"]["alpha"] == 0.05


def test_compare_protocols_json_counts_bytes(short_ex1):
    res = runner.invoke(app, ["compare-protocols", str(short_ex1), "--json"])
    assert res.exit_code == 0, res.output
    rows = {r["protocol"]: r for r in json.loads(res.stdout)}
    assert set(rows) == {"(4.3)", "(4.9)", "(4.25)", "(4.34)", "(4.56)"}
    dt = 0.005
    # (4.34) sends q = 2 floats; (4.25) sends v (n = 3) and y - C h (q = 2); (4.56) sends s (2) and x - h (3);
    # the baselines (4.3) and (4.9) send x - h (3)
    assert rows["(4.3)"]["bytes_per_agent_per_s"] == pytest.approx(3 * 8 / dt)
    assert rows["(4.9)"]["bytes_per_agent_per_s"] == pytest.approx(3 * 8 / dt)
    assert rows["(4.3)"]["global_information"] and "min Re lambda" in rows["(4.3)"]["needs"]
    assert rows["(4.3)"]["closed_loop_rightmost"] < 0 and "c = 1 / min Re lambda(L1) = 4.08" in rows["(4.3)"]["note"]
    assert rows["(4.34)"]["needs"] == "outputs only" and not rows["(4.34)"]["global_information"]
    assert rows["(4.9)"]["needs"].startswith("full states") and "undirected" in rows["(4.9)"]["note"]
    assert rows["(4.34)"]["bytes_per_agent_per_s"] == pytest.approx(2 * 8 / dt)
    assert rows["(4.25)"]["bytes_per_agent_per_s"] == pytest.approx(5 * 8 / dt)
    assert rows["(4.56)"]["bytes_per_agent_per_s"] == pytest.approx(5 * 8 / dt)
    assert "leader links added" in rows["(4.25)"]["note"]
    for r in rows.values():
        assert r["output_error_final_max"] >= 0 and r["status"] == "finished"


def test_delay_network_replaces_delays_only():
    d = builtin_dict("ch4-ex3-switching")
    base = NetworkTable.model_validate(d["network"] | {"output_delay": [{"start": 1.0, "delay": 0.2}]})
    v = delay_network(base, "input_delay", 0.1)
    assert [(s.start, s.delay) for s in v.input_delay] == [(0.0, 0.1)] and v.output_delay == []
    assert v.schedule == base.schedule, "the rest of the network is kept"
    assert base.output_delay[0].delay == 0.2, "the original must not be modified"
    assert delay_network(None, "output_delay", 0.0) is None


def test_delay_margin_json_and_plot(tmp_path, monkeypatch):
    import formationkit.synthesis.plan as plan_module

    designs = []
    real_design = plan_module.design
    monkeypatch.setattr(plan_module, "design", lambda sc: designs.append(sc.name) or real_design(sc))
    d = builtin_dict("ch4-ex1")
    d["simulation"] |= {"t_end": 8.0}
    path = tmp_path / "s.toml"
    path.write_text(tomli_w.dumps(d))
    plot = tmp_path / "dm.png"
    res = runner.invoke(
        app,
        [
            "delay-margin",
            str(path),
            "--json",
            "--band",
            "0.5",
            "--upper",
            "0.2",
            "--iterations",
            "2",
            "--plot",
            str(plot),
        ],
    )
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    assert 0.0 <= out["output_delay_margin"] <= 0.2 and 0.0 <= out["input_delay_margin"] <= 0.2
    assert len(designs) == 1, "the gains are designed once; each trial delay swaps the network only"
    assert sum(len(p) for p in out["points"].values()) >= 6
    pts = out["points"]["input_delay"]
    assert pts[0]["delay"] == 0.0 and len(pts) >= 2
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_delay_margin_refuses_a_scenario_that_never_settles(tmp_path):
    d = builtin_dict("ch4-ex1")
    d["simulation"] |= {"t_end": 0.5}
    path = tmp_path / "s.toml"
    path.write_text(tomli_w.dumps(d))
    res = runner.invoke(app, ["delay-margin", str(path), "--band", "1e-6"])
    assert res.exit_code == 2
    assert "does not settle" in res.output


def test_compare_protocols_refuses_cleanly_on_an_adjacency_graph(tmp_path):
    d = builtin_dict("ch4-ex1")
    n = 9
    adj = [[0.0] * n for _ in range(n)]
    for e in d["graph"].pop("edges"):
        adj[int(e[1])][int(e[0])] = float(e[2])
    d["graph"]["adjacency"] = adj
    d["simulation"] |= {"t_end": 0.5}
    path = tmp_path / "adj.toml"
    path.write_text(tomli_w.dumps(d))
    res = runner.invoke(app, ["compare-protocols", str(path), "--json"])
    assert res.exit_code == 0, res.output
    rows = {r["protocol"]: r for r in json.loads(res.stdout)}
    assert rows["(4.25)"]["status"] == "refused" and "graph.edges" in rows["(4.25)"]["note"]
    assert rows["(4.9)"]["status"] == "refused" and "graph.edges" in rows["(4.9)"]["note"]
    assert rows["(4.34)"]["status"] == "finished" and rows["(4.3)"]["status"] == "finished"
