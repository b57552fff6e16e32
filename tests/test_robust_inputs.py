"""The bad-input table of issue 26: (command, input, exit code, phrases the message must contain).

Each row runs in an empty temporary directory prepared by its ``make`` function and asserts
the exit code, the phrases, that nothing but a clean ``typer.Exit`` ended the command (no
internal error, no traceback), that control characters never reach the terminal raw, and
that the directory is exactly as it was (nothing written, nothing replaced, no temporary).
Below the table: the pieces the table cannot reach through the command line (a corrupt sweep
row, workers beyond the cores, the PNG and symlink checks of ``report``).
"""

from __future__ import annotations

import json
import os
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import pytest
from typer.testing import CliRunner

from formationkit.cli import app
from test_bad_inputs_cli import write

runner = CliRunner()


def run_directory(name: str = "run", plan=None, metrics=None, trajectory: bool = True) -> str:
    """A small run directory: a real (tiny) trajectory.nc, and the JSON files given (defaults: valid)."""
    import numpy as np
    import xarray as xr

    d = Path(name)
    (d / "figures").mkdir(parents=True)
    if trajectory:
        ds = xr.Dataset(
            {"y": (("time", "agent", "component"), np.zeros((3, 2, 2)))},
            coords={"time": [0.0, 0.1, 0.2], "agent": [0, 1]},
        )
        ds.to_netcdf(d / "trajectory.nc", engine="h5netcdf")
    plan = {"key": "k", "mission": "tvf", "scenario": "demo"} if plan is None else plan
    metrics = {"status": "finished", "summary": {}, "mission": "tvf"} if metrics is None else metrics
    if plan is not ...:
        (d / "plan.json").write_text(json.dumps(plan))
    if metrics is not ...:
        (d / "metrics.json").write_text(json.dumps(metrics))
    (d / "scenario.resolved.toml").write_text('name = "demo"\n')
    return name


SWEEP = 'scenario = "ch4-ex1"\nseeds = 1\n[set]\n"simulation.t_end" = 0.2\n'


def snapshot(root: Path) -> dict[str, tuple]:
    entries = {}
    for dirpath, dirnames, filenames in os.walk(root):
        for name in dirnames + filenames:
            p = Path(dirpath, name)
            entries[str(p.relative_to(root))] = (p.is_dir(), p.read_bytes() if p.is_file() else None)
    return entries


def flat(text: str) -> str:
    return " ".join(text.translate({ord(c): " " for c in "│╭╮╰╯─"}).split())


@dataclass(frozen=True)
class Case:
    id: str
    make: Callable[[], list[str]]
    fragments: tuple[str, ...]
    code: int = 2
    env: dict = field(default_factory=dict)


CASES = [
    # ---- studies on chapters they do not take (were AttributeError / KeyError, exit 3)
    Case("delay-margin-ch2", lambda: ["delay-margin", "ch2-robotino-circle"], ("chapter-2 mission", "chapter-4")),
    Case("compare-protocols-ch3", lambda: ["compare-protocols", "ch3-ex1"], ("chapter-3 deployment", "ch4-ex1")),
    Case("study-delay-margins-ch2", lambda: ["study", "delay-margins", "--scenario", "ch2-case1"], ("chapter-2",)),
    # ---- no command writes over a file it reads
    Case(
        "delay-margin-plot-over-scenario",
        lambda: ["delay-margin", write("mine.toml", "x = 1\n"), "--plot", "mine.toml", "--overwrite"],
        ("--plot mine.toml is a file this command reads",),
    ),
    Case(
        "compare-protocols-output-over-scenario",
        lambda: ["compare-protocols", write("s.toml", open_builtin()), "-o", "s.toml"],
        ("-o s.toml is a file this command reads",),
    ),
    Case(
        "shape-fit-over-its-contour",
        lambda: ["shape", "fit", write("c.csv", "0,0\n1,0\n1,1\n0,1\n0.5,1.5\n"), "-o", "c.csv", "--overwrite"],
        ("-o c.csv is a file this command reads",),
    ),
    Case(
        "shape-show-over-its-shape",
        lambda: ["shape", "show", write("shape.json", "{}"), "-o", "shape.json", "--overwrite"],
        ("-o shape.json is a file this command reads",),
    ),
    Case(
        "view-over-its-trajectory",
        lambda: ["view", run_directory(), "-o", "run/trajectory.nc", "--overwrite"],
        ("run/trajectory.nc is a file this command reads",),
    ),
    Case(
        "report-over-its-plan",
        lambda: ["report", run_directory(), "-o", "run/plan.json", "--overwrite"],
        ("run/plan.json is a file this command reads",),
    ),
    Case(
        "sweep-output-over-the-sweep-file",
        lambda: ["sweep", write("s.toml", SWEEP), "-o", "s.toml"],
        ("-o s.toml is a file this command reads",),
    ),
    # ---- --overwrite with a sanity check
    Case(
        "overwrite-a-users-directory",
        lambda: ["run", "ch4-ex1", "-o", write("mydata/thesis.tex", "work").split("/")[0], "--overwrite"],
        ("mydata is not a run directory formationkit wrote", "thesis.tex"),
    ),
    Case(
        "overwrite-a-file-with-a-run",
        lambda: ["run", "ch4-ex1", "-o", write("notes", "mine"), "--overwrite"],
        ("notes is a file, not a run directory",),
    ),
    # ---- report and view never trust the run directory
    Case("report-plan-is-a-list", lambda: ["report", run_directory(plan=[1, 2])], ("plan.json: a JSON list",)),
    Case("report-metrics-missing", lambda: ["report", run_directory(metrics=...)], ("metrics.json: missing",)),
    Case(
        "report-metrics-not-json", lambda: ["report", run_directory(metrics="{")], ("metrics.json",)
    ),  # a JSON string, not an object
    Case(
        "report-plan-without-key",
        lambda: ["report", run_directory(plan={"mission": "tvf"})],
        ("plan.json: no 'key' key",),
    ),
    Case("view-max-size-infinite", lambda: ["view", run_directory(), "--max-size-mb", "inf"], ("--max-size-mb = inf",)),
    # ---- bounds
    Case("study-iterations-huge", lambda: ["study", "delay-margins", "--iterations", "100000"], ("at most 30",)),
    Case(
        "study-runs-over-the-limit",
        lambda: ["study", "delay-margins", "--graphs", "100", "--iterations", "30"],
        ("6100 runs", "--yes"),
    ),
    Case("delay-margin-iterations-huge", lambda: ["delay-margin", "ch4-ex1", "--iterations", "99"], ("at most 30",)),
    Case("convergence-negative-seed", lambda: ["study", "convergence", "--seed", "-1"], ("--seed = -1",)),
    Case("convergence-no-graphs", lambda: ["study", "convergence", "--graphs", "0"], ("--graphs = 0",)),
    Case("bench-forever", lambda: ["bench", "--min-seconds", "1e9"], ("--min-seconds", "(0, 60]")),
    Case("bench-huge-fleet", lambda: ["bench", "--sizes", "1000000000"], ("at most 1,000,000 agents",)),
    Case(
        "dt-tiny",
        lambda: ["check", "ch4-ex1", "--set", "simulation.dt=1e-9"],
        ("2e+10 steps", "simulation.dt"),
    ),
    Case(
        "save-every-tiny",
        lambda: ["check", "ch4-ex1", "--set", "simulation.save_every=1e-9"],
        ("simulation.save_every",),
    ),
    Case(
        "leader-state-overflows",
        lambda: ["check", "ch4-ex1", "--set", "leader.x0=[1e300, 0, 0]"],
        ("leader.x0[0] = 1e+300",),
    ),
    Case(
        "deeply-nested-toml",
        lambda: ["check", write("deep.toml", "a = " + "[" * 3000 + "]" * 3000 + "\n")],
        ("deep.toml", "nested too deeply"),
    ),
    # ---- strict numbers, did you mean
    Case(
        "number-as-string",
        lambda: ["check", "ch4-ex1", "--set", 'simulation.t_end="20"'],
        ("simulation.t_end = '20'", "not a string"),
    ),
    Case(
        "number-as-boolean",
        lambda: ["check", "ch4-ex1", "--set", "simulation.t_end=true"],
        ("simulation.t_end = True", "not a boolean"),
    ),
    Case(
        "integer-as-string",
        lambda: ["check", "ch4-ex1", "--set", 'seed="3"'],
        ("seed = '3'", "not a string"),
    ),
    Case(
        "unknown-key-suggestion",
        lambda: ["check", "ch4-ex1", "--set", "simulation.t_edn=3"],
        ("simulation.t_edn", "did you mean 't_end'"),
    ),
    # ---- sweeps
    Case(
        "scheduler-port-out-of-range",
        lambda: ["sweep", write("s.toml", SWEEP), "-o", "sw", "--scheduler", "tcp://127.0.0.1:99999"],
        ("--scheduler", "port 1-65535"),
    ),
    Case(
        "scheduler-unclosed-bracket",
        lambda: ["sweep", write("s.toml", SWEEP), "-o", "sw", "--scheduler", "tcp://[::1"],
        ("--scheduler", "tcp://HOST:PORT"),
    ),
    Case(
        "sweep-key-given-twice",
        lambda: [
            "sweep",
            write("s.toml", SWEEP + '[grid]\n"protocol.c0" = [0.5, 1.0]\n[grid.protocol]\nc0 = [2.0]\n'),
            "-o",
            "sw",
        ],
        ("'protocol.c0' is given twice",),
    ),
    # ---- the environment and the terminal
    Case(
        "numba-threads-zero", lambda: ["check", "ch4-ex1"], ("NUMBA_NUM_THREADS = '0'",), env={"NUMBA_NUM_THREADS": "0"}
    ),
    Case("numba-threads-word", lambda: ["check", "ch4-ex1"], ("NUMBA_NUM_THREADS",), env={"NUMBA_NUM_THREADS": "many"}),
    Case(
        "mpl-backend-unknown",
        lambda: ["check", "ch4-ex1"],
        ("MPLBACKEND = 'nonsense'",),
        env={"MPLBACKEND": "nonsense"},
    ),
    Case("escape-in-a-name", lambda: ["check", "bad\x1b[31mname"], ("bad\\x1b[31mname",)),
]


def open_builtin(name: str = "ch4-ex1") -> str:
    from importlib import resources

    return resources.files("formationkit.scenarios.builtin").joinpath(f"{name}.toml").read_text()


def test_table_ids_are_unique():
    assert len({c.id for c in CASES}) == len(CASES) >= 35


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_bad_input(case, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    args = case.make()
    before = snapshot(tmp_path)
    result = runner.invoke(app, args, env=case.env)
    output = result.stdout + result.stderr
    assert result.exit_code == case.code, (result.exit_code, output)
    assert result.exception is None or isinstance(result.exception, SystemExit), repr(result.exception)
    assert "internal error" not in output and "Traceback" not in output, output
    assert "\x1b" not in result.stderr, repr(result.stderr)
    for fragment in case.fragments:
        assert fragment in flat(result.stderr), f"{fragment!r} not in:\n{result.stderr}"
    assert snapshot(tmp_path) == before


# ---------------------------------------------------------------------------------------------- below the table
def test_a_corrupt_sweep_row_is_recomputed_with_a_warning(tmp_path):
    from formationkit.studies.runs import RowStore

    rows = tmp_path / "rows"
    rows.mkdir()
    store = RowStore(rows)
    store.put({"key": "good", "status": "finished"})
    (rows / "torn.json").write_text('{"key": "torn", "sta')  # a disk that filled mid-write
    (rows / "list.json").write_text("[1, 2]")
    (rows / "other.json").write_text('{"key": "someone-else", "status": "finished"}')
    fresh = RowStore(rows)
    assert fresh.get("good") == {"key": "good", "status": "finished"}
    for key, problem in (("torn", "not readable JSON"), ("list", "a JSON list"), ("other", "its key is")):
        with pytest.warns(UserWarning, match=problem) as caught:
            assert fresh.get(key) is None  # missing: the run is computed again
        assert f"{key}.json" in str(caught[0].message) and "computed again" in str(caught[0].message)


def test_workers_beyond_the_cores_are_capped_with_a_warning(monkeypatch):
    from formationkit.studies import runs

    monkeypatch.setattr(runs, "machine_workers", lambda: 2)
    with pytest.warns(UserWarning, match="--workers = 64: this machine gives formationkit 2 cores; using 2"):
        pool = runs.open_pool(64, runs=1)  # one run left: computed in this process
    assert isinstance(pool, runs.InProcessPool)


def test_report_embeds_no_symlink_and_no_file_that_is_not_a_png(tmp_path, monkeypatch):
    from formationkit.io.run_directory import PNG_SIGNATURE, RunDirectory

    monkeypatch.chdir(tmp_path)
    secret = tmp_path / "secret.txt"
    secret.write_text("root:x:0:0")
    run_directory()
    figures = Path("run/figures")
    (figures / "good.png").write_bytes(PNG_SIGNATURE + b"rest")
    (figures / "leak.png").symlink_to(secret)
    (figures / "fake.png").write_text("root:x:0:0")
    (figures / "dir.png").mkdir()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        kept = RunDirectory("run").figure_files()
    assert [p.name for p in kept] == ["good.png"]
    messages = " ".join(str(w.message) for w in caught)
    assert "leak.png is a symlink" in messages and "fake.png is not a PNG file" in messages


def test_a_symlinked_figures_directory_is_not_followed(tmp_path):
    from formationkit.io.run_directory import PNG_SIGNATURE, RunDirectory

    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (elsewhere / "a.png").write_bytes(PNG_SIGNATURE)
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "figures").symlink_to(elsewhere)
    with pytest.warns(UserWarning, match="is a symlink"):
        assert RunDirectory(tmp_path / "run").figure_files() == ()


def test_library_warnings_are_one_line_without_a_source_path(capsys):
    from formationkit.cli.common import _warnings_as_messages

    with _warnings_as_messages():
        warnings.warn_explicit("overflow encountered", RuntimeWarning, "/x/site-packages/numpy/core/a.py", 3)
    err = capsys.readouterr().err
    assert "warning: numpy RuntimeWarning: overflow encountered" in err
    assert "a.py" not in err


def test_a_port_that_is_no_dask_scheduler_is_refused_in_seconds():
    """Something listens (accepts, never answers): refused after the connect timeout, not hung."""
    import socket

    from formationkit.errors import FormationError
    from formationkit.studies.runs import open_pool

    pytest.importorskip("distributed")
    with socket.socket() as server:
        server.bind(("127.0.0.1", 0))
        server.listen(4)
        port = server.getsockname()[1]
        with pytest.raises(FormationError, match="does not answer as a Dask scheduler|cannot connect"):
            open_pool(1, f"tcp://127.0.0.1:{port}", timeout=1.0, runs=3)
