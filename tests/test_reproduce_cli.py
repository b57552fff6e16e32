"""``formationkit reproduce --only ch3`` end to end on shortened runs, then resumed with nothing to do.

The runs are cut to 2 s (``--set simulation.t_end=2``), so the verdicts are not the thesis's: what is
checked is the pipeline (rows, trajectories, figures, report, counts) and that a finished reproduction
computes and draws nothing when run again.
"""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from formationkit.cli import app
from formationkit.studies.claims import load_claims
from formationkit.studies.reproduce import select
from formationkit.studies.runs import InProcessPool
from formationkit.studies.verdicts import VERDICTS

ARGS = ["reproduce", "--only", "ch3", "--set", "simulation.t_end=2", "--workers", "1"]


@pytest.fixture(scope="module")
def reproduced(tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduce") / "r"
    result = CliRunner().invoke(app, [*ARGS, "-o", str(out)])
    assert result.exit_code == 0, result.output
    return out, result.output


def test_the_report_has_a_row_per_claim_and_counts_them(reproduced):
    out, printed = reproduced
    expected = select(load_claims(), ["ch3"])
    data = json.loads((out / "claims.json").read_text())
    assert [c["id"] for c in data["claims"]] == [c.id for c in expected.claims]
    assert set(data["counts"]) == set(VERDICTS)
    assert sum(data["counts"].values()) == len(expected.claims)
    for row in data["claims"]:
        assert row["verdict"] in VERDICTS and row["line"] > 0
    md = (out / "report.md").read_text()
    summary = (
        f"{len(expected.claims)} claims: {data['counts']['reproduced']} reproduced, "
        f"{data['counts']['deviates']} deviate, {data['counts']['not checkable']} not checkable"
    )
    assert summary in md and summary in " ".join(printed.split())
    html = (out / "report.html").read_text()
    assert summary in html and "data:image/png;base64," in html
    for claim in expected.claims:
        assert f"| {claim.id} | L{claim.line} |" in md


def test_every_selected_figure_is_drawn_and_linked(reproduced):
    out, _ = reproduced
    md = (out / "report.md").read_text()
    for figure in select(load_claims(), ["ch3"]).figures:
        path = out / "figures" / figure.scenario / figure.file
        assert path.is_file() and path.stat().st_size > 0, figure.label
        assert f"](figures/{figure.scenario}/{figure.file})" in md


def test_a_short_run_is_judged_from_its_own_metrics(reproduced):
    out, _ = reproduced
    rows = {r["id"]: r for r in json.loads((out / "claims.json").read_text())["claims"]}
    # 2 s of ch3-ex1: the robots are still far from the curve, and the report says so
    assert rows["ch3-ex1-reaches-curve"]["verdict"] == "deviates"
    assert rows["ch3-ex1-reaches-curve"]["measured"] > 0.05
    assert "simulation.t_end=2" in (out / "report.md").read_text().splitlines()[0]


def test_resume_computes_and_draws_nothing(reproduced, monkeypatch):
    out, _ = reproduced
    import formationkit.studies.runs as runs
    import formationkit.viz.figures as figures

    def refuse(*args, **kwargs):
        raise AssertionError("a finished reproduction must not simulate or draw again")

    monkeypatch.setattr(runs, "run_chunk", refuse)
    monkeypatch.setattr(figures, "plot_run", refuse)
    asked = []

    def no_cluster(workers=0, scheduler=None, timeout=5.0, runs=None):
        asked.append(runs)
        return InProcessPool()

    monkeypatch.setattr(runs, "open_pool", no_cluster)
    rows_before = {p.name: p.stat().st_mtime_ns for p in (out / "rows").iterdir()}
    before = json.loads((out / "claims.json").read_text())
    result = CliRunner().invoke(app, [*ARGS, "-o", str(out)])
    assert result.exit_code == 0, result.output
    assert {p.name: p.stat().st_mtime_ns for p in (out / "rows").iterdir()} == rows_before
    assert json.loads((out / "claims.json").read_text()) == before
    assert asked == [0]  # the pool was asked for with nothing left to compute: no cluster


def test_other_overrides_in_the_same_directory_are_refused(reproduced):
    out, _ = reproduced
    result = CliRunner().invoke(app, ["reproduce", "--only", "ch3", "--set", "simulation.t_end=3", "-o", str(out)])
    assert result.exit_code == 2
    assert "holds the results of another study" in result.output


def test_an_unknown_chapter_is_refused(tmp_path):
    result = CliRunner().invoke(app, ["reproduce", "--only", "ch7", "-o", str(tmp_path / "r")])
    assert result.exit_code == 2
    assert "--only 'ch7'" in result.output
    assert not (tmp_path / "r").exists()
