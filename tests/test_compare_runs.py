"""Tests of ``formationkit compare RUN_A RUN_B`` and :mod:`formationkit.studies.compare_runs`.

Run directories are fake: a ``metrics.json`` written into ``tmp_path`` (no simulation).
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from formationkit.cli import app
from formationkit.errors import FormationError
from formationkit.studies.compare_runs import (
    compare_runs,
    compare_values,
    flatten_numbers,
    load_run_metrics,
    run_family,
)

runner = CliRunner()


def invoke(*args):
    result = runner.invoke(app, [str(a) for a in args])
    if result.exception is not None and not isinstance(result.exception, SystemExit):
        raise result.exception
    return result


def robot(i: int, kind: str, scale: float = 1.0, **tvf) -> dict:
    t = {
        "mean_abs_ex": 0.1 * scale,
        "mean_abs_ey": 0.2 * scale,
        "ex_overshoot": -0.5 * scale,
        "ey_overshoot": 0.4 * scale,
        "final_error": 0.01 * scale,
    }
    t.update(tvf)
    return {"id": i, "kind": kind, "tvf": t, "deployment": {"ipf_log_slope": -2.0 * scale, "error_at_switch": 0.3}}


def mission(followers, **summary) -> dict:
    s = {
        "t_end": 60.0,
        "switch_time": 20.0,
        "tvf_mean_abs_ex_max": 0.1,
        "tvf_final_error_max": 0.01,
        "floats_sent_by_leader_step": 12,
    }
    s.update(summary)
    return {"status": "finished", "status_detail": {"status": "finished"}, "summary": s, "followers": followers}


def ch4(n: int = 2, scale: float = 1.0) -> dict:
    fs = [
        {
            "id": i,
            "kind": "double-integrator",
            "output_error_final": 1e-3 * scale * i,
            "output_error_max": 2.0 * i,
            "output_error_mean": 0.3,
            "output_error_rms": 0.5 * scale,
            "state_error_final": 1e-3,
            "state_error_max": 2.0,
            "settling_time": 3.0 * scale if i == 1 else None,
            "coupling_final": 2.5,
            "control_effort": 80.0 * scale,
        }
        for i in range(1, n + 1)
    ]
    return {
        "status": "finished",
        "summary": {
            "t_end": 20.0,
            "output_error_final_max": 1e-3 * scale * n,
            "coupling_settled": True,
            "settling_time_max": None,
            "floats_sent_per_agent_step": 2,
        },
        "followers": fs,
    }


def write_run(path: Path, metrics) -> Path:
    path.mkdir(parents=True, exist_ok=True)
    (path / "metrics.json").write_text(metrics if isinstance(metrics, str) else json.dumps(metrics))
    return path


def row(rows: list[dict], metric: str) -> dict:
    return next(r for r in rows if r["metric"] == metric)


# ---------------------------------------------------------------- pure logic


def test_flatten_dotted_names_keeps_nulls_drops_non_numbers():
    flat = flatten_numbers(
        {
            "id": 3,
            "kind": "ugv",
            "ok": True,
            "xs": [1, 2],
            "tvf": {"a": 1.5, "b": None, "deep": {"c": 2}},
            "nan": float("nan"),
            "n": 4,
        }
    )
    assert flat == {"tvf.a": 1.5, "tvf.b": None, "tvf.deep.c": 2, "nan": None, "n": 4}


def test_compare_values_ratio_of_magnitudes_and_undefined_cases():
    assert compare_values(2.0, 3.0) == {"a": 2.0, "b": 3.0, "diff": 1.0, "ratio": 1.5}
    r = compare_values(-0.5, 0.25)  # signed peaks: ratio of magnitudes, diff signed
    assert r["ratio"] == pytest.approx(0.5) and r["diff"] == pytest.approx(0.75)
    assert compare_values(-2.0, -1.0)["ratio"] == pytest.approx(0.5)
    assert compare_values(0.0, 1.0) == {"a": 0.0, "b": 1.0, "diff": 1.0, "ratio": None}
    assert compare_values(None, 1.0) == {"a": None, "b": 1.0, "diff": None, "ratio": None}
    assert compare_values(1.0, None)["ratio"] is None
    assert compare_values(1.0, 0.0)["ratio"] == 0.0


def test_families():
    assert run_family(mission([robot(1, "ugv")])) == "uav-ugv"
    assert run_family(ch4()) == "tvf"
    assert run_family({"summary": {}, "followers": []}) is None


def test_mission_ratios_known_numbers():
    a = mission([robot(1, "ugv"), robot(2, "ugv"), robot(3, "robotino")])
    b = mission([robot(1, "ugv", 2.0), robot(2, "ugv", 0.5), robot(3, "robotino", 4.0)], tvf_mean_abs_ex_max=0.3)
    cmp = compare_runs(a, b)
    assert cmp["family"] == "uav-ugv" and cmp["ratio"] == "|B| / |A|"
    assert [f["id"] for f in cmp["followers"]] == [1, 2, 3]
    f1, f2, f3 = cmp["followers"]
    names = [r["metric"] for r in f1["metrics"]]
    assert names == [
        "tvf.mean_abs_ex",
        "tvf.mean_abs_ey",
        "tvf.ex_overshoot",
        "tvf.ey_overshoot",
        "tvf.final_error",
        "deployment.ipf_log_slope",
        "deployment.error_at_switch",
    ]
    assert row(f1["metrics"], "tvf.mean_abs_ex")["ratio"] == pytest.approx(2.0)
    assert row(f2["metrics"], "tvf.mean_abs_ey")["ratio"] == pytest.approx(0.5)
    assert row(f3["metrics"], "tvf.final_error")["ratio"] == pytest.approx(4.0)
    # signed peak: -0.5 against -2.0 -> |B|/|A| = 4, diff -1.5
    r = row(f3["metrics"], "tvf.ex_overshoot")
    assert r["a"] == -0.5 and r["b"] == -2.0
    assert r["ratio"] == pytest.approx(4.0) and r["diff"] == pytest.approx(-1.5)
    assert row(f1["metrics"], "deployment.ipf_log_slope")["ratio"] == pytest.approx(2.0)  # -4 / -2
    assert row(f1["metrics"], "deployment.error_at_switch")["ratio"] == pytest.approx(1.0)
    assert f1["kind_a"] == f1["kind_b"] == "ugv"
    assert row(cmp["summary"], "tvf_mean_abs_ex_max")["ratio"] == pytest.approx(3.0)
    assert row(cmp["summary"], "switch_time")["ratio"] == pytest.approx(1.0)
    assert cmp["followers_only_in_a"] == cmp["followers_only_in_b"] == []
    assert cmp["follower_counts_differ"] is False


def test_signs_differ_ratio_is_still_magnitudes():
    a = mission([robot(1, "ugv", ex_overshoot=0.2)])
    b = mission([robot(1, "ugv", ex_overshoot=-0.6)])
    r = row(compare_runs(a, b)["followers"][0]["metrics"], "tvf.ex_overshoot")
    assert r["ratio"] == pytest.approx(3.0) and r["diff"] == pytest.approx(-0.8)


def test_nulls_and_zero_give_no_ratio():
    a = mission([robot(1, "ugv", mean_abs_ex=None, final_error=0.0)])
    b = mission([robot(1, "ugv", ey_overshoot=None, final_error=0.5)])
    rows = compare_runs(a, b)["followers"][0]["metrics"]
    assert row(rows, "tvf.mean_abs_ex") == {
        "metric": "tvf.mean_abs_ex",
        "a": None,
        "b": 0.1,
        "diff": None,
        "ratio": None,
    }
    assert row(rows, "tvf.ey_overshoot")["ratio"] is None and row(rows, "tvf.ey_overshoot")["a"] == 0.4
    assert row(rows, "tvf.final_error")["ratio"] is None and row(rows, "tvf.final_error")["diff"] == 0.5


def test_chapter4_flat_fields_and_null_settling_time():
    cmp = compare_runs(ch4(2), ch4(2, scale=2.0))
    assert cmp["family"] == "tvf"
    f1, f2 = cmp["followers"]
    assert row(f1["metrics"], "output_error_rms")["ratio"] == pytest.approx(2.0)
    assert row(f1["metrics"], "control_effort")["ratio"] == pytest.approx(2.0)
    assert row(f1["metrics"], "settling_time")["ratio"] == pytest.approx(2.0)
    assert row(f2["metrics"], "settling_time") == {
        "metric": "settling_time",
        "a": None,
        "b": None,
        "diff": None,
        "ratio": None,
    }
    assert row(f2["metrics"], "output_error_max")["ratio"] == pytest.approx(1.0)
    assert "id" not in [r["metric"] for r in f1["metrics"]]
    summary = [r["metric"] for r in cmp["summary"]]
    assert "coupling_settled" not in summary and "settling_time_max" in summary
    assert row(cmp["summary"], "output_error_final_max")["ratio"] == pytest.approx(2.0)


def test_followers_and_metrics_present_in_one_run_only():
    a = ch4(3)
    b = ch4(2)
    b["followers"].append({**b["followers"][0], "id": 7})
    b["followers"][0]["extra_metric"] = 1.0
    del b["followers"][1]["control_effort"]
    del a["summary"]["floats_sent_per_agent_step"]
    cmp = compare_runs(a, b)
    assert [f["id"] for f in cmp["followers"]] == [1, 2]
    assert cmp["followers_only_in_a"] == [3] and cmp["followers_only_in_b"] == [7]
    assert cmp["follower_counts_differ"] is False  # 3 and 3
    assert cmp["followers"][0]["only_in_b"] == ["extra_metric"]
    assert cmp["followers"][1]["only_in_a"] == ["control_effort"]
    assert "control_effort" not in [r["metric"] for r in cmp["followers"][1]["metrics"]]
    assert cmp["summary_only_in_b"] == ["floats_sent_per_agent_step"]
    cmp = compare_runs(ch4(3), ch4(1))
    assert cmp["follower_counts_differ"] is True and cmp["followers_only_in_a"] == [2, 3]
    assert cmp["a"]["followers"] == 3 and cmp["b"]["followers"] == 1


def test_family_mismatch_names_which_is_which():
    with pytest.raises(FormationError, match=r"runs/a is a chapter-2 mission run, runs/b is a chapter-4 run"):
        compare_runs(mission([robot(1, "ugv")]), ch4(), labels=("runs/a", "runs/b"))
    with pytest.raises(FormationError, match=r"A is a chapter-4 run, B is a chapter-2 mission run"):
        compare_runs(ch4(), mission([robot(1, "ugv")]))


# ---------------------------------------------------------------- loader


def test_load_run_metrics(tmp_path):
    d = write_run(tmp_path / "run", mission([robot(1, "ugv")]))
    assert load_run_metrics(d)["summary"]["switch_time"] == 20.0


def test_load_errors_name_the_problem(tmp_path):
    with pytest.raises(FormationError, match=r"nope: no such run directory"):
        load_run_metrics(tmp_path / "nope")
    (tmp_path / "file").write_text("x")
    with pytest.raises(FormationError, match="not a directory"):
        load_run_metrics(tmp_path / "file")
    (tmp_path / "empty").mkdir()
    with pytest.raises(FormationError, match=r"empty[/\\]metrics\.json: missing"):
        load_run_metrics(tmp_path / "empty")
    write_run(tmp_path / "bad", "{not json")
    with pytest.raises(FormationError, match=r"bad[/\\]metrics\.json: invalid JSON at line 1"):
        load_run_metrics(tmp_path / "bad")
    write_run(tmp_path / "list", [1, 2])
    with pytest.raises(FormationError, match=r"list[/\\]metrics\.json: expected a JSON object"):
        load_run_metrics(tmp_path / "list")
    write_run(tmp_path / "nosum", {"followers": []})
    with pytest.raises(FormationError, match=r"metrics\.json: invalid metrics: 'summary'"):
        load_run_metrics(tmp_path / "nosum")
    write_run(tmp_path / "nofol", {"summary": {"switch_time": 1.0}})
    with pytest.raises(FormationError, match=r"'followers' is missing"):
        load_run_metrics(tmp_path / "nofol")
    write_run(tmp_path / "noid", {"summary": {"switch_time": 1.0}, "followers": [{"kind": "ugv"}]})
    with pytest.raises(FormationError, match=r"followers\[0\] has no integer 'id'"):
        load_run_metrics(tmp_path / "noid")
    m = ch4(2)
    m["followers"][1]["id"] = 1
    write_run(tmp_path / "dup", m)
    with pytest.raises(FormationError, match="follower id 1 appears twice"):
        load_run_metrics(tmp_path / "dup")
    write_run(tmp_path / "alien", {"summary": {"x": 1}, "followers": [{"id": 1, "y": 2}]})
    with pytest.raises(FormationError, match=r"alien[/\\]metrics\.json: not the metrics of a known mission"):
        load_run_metrics(tmp_path / "alien")


# ---------------------------------------------------------------- CLI


@pytest.fixture
def missions(tmp_path):
    a = write_run(tmp_path / "case1", mission([robot(1, "ugv"), robot(2, "ugv"), robot(3, "ugv")]))
    b = write_run(tmp_path / "case2", mission([robot(1, "ugv", 2.0), robot(2, "ugv", 3.0), robot(4, "ugv")]))
    return a, b


def test_cli_table(missions):
    a, b = missions
    r = invoke("compare", a, b)
    assert r.exit_code == 0, r.output
    for name in (
        "tvf.mean_abs_ex",
        "tvf.ex_overshoot",
        "deployment.ipf_log_slope",
        "deployment.error_at_switch",
        "tvf_final_error_max",
        "|B|/|A|",
        "summary",
    ):
        assert name in r.output
    assert "followers only in A: 3" in r.output and "followers only in B: 4" in r.output


def test_cli_json(missions):
    a, b = missions
    r = invoke("compare", a, b, "--json")
    assert r.exit_code == 0, r.output
    cmp = json.loads(r.stdout)
    assert cmp["run_a"] == str(a) and cmp["run_b"] == str(b)
    assert cmp["ratio"] == "|B| / |A|" and cmp["family"] == "uav-ugv"
    assert row(cmp["followers"][1]["metrics"], "tvf.ex_overshoot")["ratio"] == pytest.approx(3.0)
    assert cmp["followers_only_in_a"] == [3] and cmp["followers_only_in_b"] == [4]


def test_cli_many_followers_shows_30(tmp_path):
    a = write_run(tmp_path / "a", ch4(35))
    b = write_run(tmp_path / "b", ch4(35, scale=2.0))
    r = invoke("compare", a, b)
    assert r.exit_code == 0, r.output
    assert "5 more followers" in r.output
    assert len(json.loads(invoke("compare", a, b, "--json").stdout)["followers"]) == 35


def test_cli_errors_exit_2(tmp_path, missions):
    a, _ = missions
    c = write_run(tmp_path / "ch4", ch4())
    r = invoke("compare", a, c)
    assert r.exit_code == 2
    assert "different families" in r.output and "chapter-2 mission run" in r.output
    r = invoke("compare", a, tmp_path / "missing")
    assert r.exit_code == 2 and "no such run directory" in r.output
    (tmp_path / "empty").mkdir()
    r = invoke("compare", tmp_path / "empty", a, "--json")
    assert r.exit_code == 2 and "metrics.json" in r.output


# ---------------------------------------------------------------- real runs of every mission


def _short_run(tmp_path: Path, name: str, *sets: str) -> Path:
    out = tmp_path / name.replace(".", "-")
    r = invoke("run", name, "-o", out, "--no-figures", *(a for s in sets for a in ("--set", s)))
    assert r.exit_code in (0, 1), r.output  # 1: finished but degraded is still a run to compare
    return out


def test_every_mission_names_itself_and_chapter_3_runs_compare(tmp_path):
    """metrics.json says which mission a run flew; two chapter-3 deployments compare (they were refused)."""
    short = "simulation.t_end=2.0"
    ch3_a = _short_run(tmp_path, "ch3-ex1", short)
    ch3_b = _short_run(tmp_path / "b", "ch3-ex1", short, "mission.lambda1=0.4")
    ch4 = _short_run(tmp_path, "ch4-ex1", short)
    assert json.loads((ch3_a / "metrics.json").read_text())["mission"] == "space-curve"
    assert json.loads((ch4 / "metrics.json").read_text())["mission"] == "tvf"
    cmp = json.loads(invoke("compare", ch3_a, ch3_b, "--json").stdout)
    assert cmp["family"] == "space-curve" and cmp["followers"]
    assert all(r["a"] == r["b"] for r in cmp["summary"] if r["metric"] == "t_end")
    moved = [r for f in cmp["followers"] for r in f["metrics"] if r["diff"] not in (0, None)]
    assert moved, "a slower decay rate must change the chapter-3 metrics"
    r = invoke("compare", ch3_a, ch4)
    assert r.exit_code == 2 and "chapter-3 deployment run" in r.output and "chapter-4 run" in r.output
