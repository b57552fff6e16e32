"""``--set dotted.key=value`` on the command line: validated like the file, recorded in the run directory."""

from __future__ import annotations

import tomllib

from typer.testing import CliRunner

from formationkit.cli import app

runner = CliRunner()


def test_run_with_overrides_records_them(tmp_path):
    out = tmp_path / "run"
    res = runner.invoke(
        app,
        ["run", "ch4-ex1", "-o", str(out), "--no-figures", "--set", "simulation.t_end=0.5", "--set", "protocol.c0=2"],
    )
    assert res.exit_code == 0, res.output
    resolved = tomllib.loads((out / "scenario.resolved.toml").read_text())
    assert resolved["simulation"]["t_end"] == 0.5 and resolved["protocol"]["c0"] == 2


def test_check_refuses_a_bad_override_with_the_key(tmp_path):
    res = runner.invoke(app, ["check", "ch4-ex1", "--set", "simulation.t_end=-1"])
    assert res.exit_code == 2
    assert "with --set simulation.t_end=-1" in res.output and "simulation.t_end = -1" in res.output
    res = runner.invoke(app, ["check", "ch4-ex1", "--set", "simulation.t_ned=3"])
    assert res.exit_code == 2 and "simulation.t_ned" in res.output and "unknown key" in res.output
    res = runner.invoke(app, ["check", "ch4-ex1", "--set", "simulation.t_end"])
    assert res.exit_code == 2 and "simulation.t_end" in res.output


def test_an_override_changes_the_design(tmp_path):
    res = runner.invoke(app, ["check", "ch4-ex1-designed", "--json", "--set", "gains.poles=[-2, -3, -4]"])
    assert res.exit_code == 0, res.output
    import json

    eig = sorted(re for re, _ in json.loads(res.stdout)["diagnostics"]["closed_loop_eigenvalues"])
    assert [round(e, 6) for e in eig] == [-4.0, -3.0, -2.0]
