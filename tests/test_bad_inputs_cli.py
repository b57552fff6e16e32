"""Bad input at the command line, one class per row, each in a fresh directory (issue 13).

Every row runs one command inside an empty temporary directory (made the current
directory) prepared by its ``make`` function, and asserts

* the exit code (2: bad input; 1: a run that finished degraded),
* that stderr names the key, value or path concerned (the row's fragments),
* that no traceback is printed and nothing but ``typer.Exit`` ends the command,
* that nothing is left behind and nothing is changed: the directory tree (names, bytes and
  modes) is the same before and after, so no temporary, no half-written output and no
  replaced file of the user's (the data-loss cases of the issue are rows too).

Below the table: the cases that need a run (``--overwrite`` replacing atomically, Ctrl-C
and a crash during a run leaving the old output intact, degraded runs), ``--debug``, and
the start-up guarantee behind "well under a second" (no heavy import at start).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tomllib
from collections.abc import Callable
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import pytest
import tomli_w
from typer.testing import CliRunner

import formationkit
from conftest import HANG_WATCHDOG_S
from formationkit.cli import app

runner = CliRunner()
RUN_FILES = {"scenario.resolved.toml", "plan.json", "trajectory.nc", "metrics.json"}
#: A short run on the reference engine (no kernel compilation), without figures.
QUICK = ["--set", "simulation.t_end=0.2", "--set", "simulation.engine=numpy", "--no-figures"]


def builtin(name: str = "ch4-ex1") -> dict:
    return tomllib.loads(resources.files("formationkit.scenarios.builtin").joinpath(f"{name}.toml").read_text())


def scenario(modify: Callable[[dict], None], name: str = "s.toml", base: str = "ch4-ex1") -> str:
    """Write ``base`` modified by ``modify(data)`` to ``name`` in the current directory; return the name."""
    data = builtin(base)
    modify(data)
    Path(name).write_text(tomli_w.dumps(data))
    return name


def write(name: str, content: str | bytes) -> str:
    p = Path(name)
    p.parent.mkdir(parents=True, exist_ok=True)
    if isinstance(content, bytes):
        p.write_bytes(content)
    else:
        p.write_text(content)
    return name


def mkdir(name: str, *files: str) -> str:
    Path(name).mkdir(parents=True)
    for f in files:
        write(f"{name}/{f}", f"the user's {f}\n")
    return name


def given(*made: str, args: list[str]) -> list[str]:
    """``args``, once the files and directories in ``made`` are made (their makers run first)."""
    return args


def snapshot(root: Path) -> dict[str, tuple]:
    """Every entry under ``root``: (kind, bytes, mode), hidden ones included."""
    entries = {}
    for dirpath, dirnames, filenames in os.walk(root):
        for d in dirnames:
            p = Path(dirpath, d)
            entries[str(p.relative_to(root))] = ("dir", None, p.stat().st_mode)
        for f in filenames:
            p = Path(dirpath, f)
            entries[str(p.relative_to(root))] = ("file", p.read_bytes(), p.stat().st_mode)
    return entries


def hidden(root: Path) -> list[str]:
    return sorted(str(p.relative_to(root)) for p in root.rglob(".*"))


def invoke(args: list[str]):
    return runner.invoke(app, args)


def assert_clean_exit(result) -> None:
    output = result.stdout + result.stderr
    assert "Traceback" not in output, output
    assert result.exception is None or isinstance(result.exception, SystemExit), repr(result.exception)


# ---------------------------------------------------------------------------------------------- the table
def _set(path: str, value):
    def modify(d: dict) -> None:
        keys = path.split(".")
        node = d
        for k in keys[:-1]:
            node = node[int(k)] if isinstance(node, list) else node[k]
        node[keys[-1]] = value

    return modify


def _delete(path: str):
    def modify(d: dict) -> None:
        keys = path.split(".")
        node = d
        for k in keys[:-1]:
            node = node[k]
        del node[keys[-1]]

    return modify


def _edges(extra: list) -> Callable[[dict], None]:
    return lambda d: d["graph"]["edges"].append(extra)


def _no_leader_link(d: dict) -> None:
    d["graph"]["edges"] = [e for e in d["graph"]["edges"] if e[:2] != [0, 1]]


def _lqr(Q, R):
    def modify(d: dict) -> None:
        d["gains"] = {"lqr": {"Q": Q, "R": R}}

    return modify


def _designed(modify):
    return lambda: ["check", scenario(modify, base="ch4-ex1-designed")]


I3 = [[1, 0, 0], [0, 1, 0], [0, 0, 1]]
CONTOUR = (Path(__file__).resolve().parents[1] / "examples" / "contour.csv").read_text()


def _foreign_netcdf() -> list[str]:
    import numpy as np
    import xarray as xr

    mkdir("run")
    xr.Dataset({"temperature": ("x", np.arange(3.0))}).to_netcdf("run/trajectory.nc", engine="h5netcdf")
    return ["animate", "run"]


@dataclass(frozen=True)
class Case:
    id: str
    make: Callable[[], list[str]]
    fragments: tuple[str, ...]
    code: int = 2


CASES = [
    # ---- the scenario argument
    Case("unknown-name", lambda: ["check", "no-such-scenario"], ("'no-such-scenario'", "built-in names")),
    Case("missing-toml", lambda: ["check", "missing.toml"], ("missing.toml: no such scenario file",)),
    Case("scenario-is-directory", lambda: ["check", mkdir("scen.toml")], ("scen.toml is a directory",)),
    Case("scenario-is-dev-null", lambda: ["check", "/dev/null"], ("/dev/null is not a regular file",)),
    Case("empty-file", lambda: ["check", write("empty.toml", "")], ("empty.toml is empty",)),
    Case("malformed-toml", lambda: ["run", write("bad.toml", "[agents\nA = 1\n")], ("bad.toml: not valid TOML",)),
    Case(
        "binary-file", lambda: ["check", write("bin.toml", b"\xff\xfe\x00\x81garbage")], ("bin.toml: not valid TOML",)
    ),
    Case(
        "unknown-key", lambda: ["check", scenario(_set("simulation.t_edn", 3.0))], ("simulation.t_edn", "unknown key")
    ),
    Case("missing-table", lambda: ["check", scenario(_delete("graph"))], ("graph", "required key is missing")),
    Case("t-end-string", lambda: ["check", scenario(_set("simulation.t_end", "long"))], ("simulation.t_end = 'long'",)),
    Case("t-end-negative", lambda: ["check", scenario(_set("simulation.t_end", -1.0))], ("simulation.t_end = -1.0",)),
    Case("t-end-infinite", lambda: ["check", scenario(_set("simulation.t_end", float("inf")))], ("simulation.t_end",)),
    Case("dt-zero", lambda: ["check", scenario(_set("simulation.dt", 0.0))], ("simulation.dt = 0.0",)),
    Case(
        "nan-leader-state",
        lambda: ["check", scenario(_set("leader.x0", [float("nan"), 0.0, 0.0]))],
        ("leader.x0[0] = nan", "not finite"),
    ),
    Case(
        "integrator-unknown",
        lambda: ["check", scenario(_set("simulation.integrator", "leapfrog"))],
        ("simulation.integrator", "'leapfrog'"),
    ),
    Case(
        "protocol-unknown",
        lambda: ["check", scenario(_set("protocol.kind", "telepathy"))],
        ("protocol.kind = 'telepathy'", "unknown protocol"),
    ),
    Case(
        "matrix-not-square",
        lambda: ["check", scenario(_set("agents.A", [[0, 1, 0], [0, 0, 1]]))],
        ("agents.A has shape (2, 3)", "square"),
    ),
    Case("edge-unknown-node", lambda: ["check", scenario(_edges([9, 1]))], ("graph.edges", "(9 -> 1)", "outside 0..8")),
    Case("edge-self-loop", lambda: ["check", scenario(_edges([2, 2]))], ("graph.edges", "self loop on node 2")),
    Case(
        "edge-negative-weight", lambda: ["check", scenario(_edges([0, 2, -1.0]))], ("graph.edges", "weight -1.0", "> 0")
    ),
    Case(
        "no-spanning-tree",
        lambda: ["run", scenario(_no_leader_link), "-o", "out"],
        ("not reachable from the leader", "Assumption 4.17"),
    ),
    Case(
        "expression-injection",
        lambda: ["check", scenario(_set("protocol.c0", "__import__('os').getcwd()"))],
        ("protocol.c0", "'__import__' is not allowed"),
    ),
    Case(
        "expression-unknown-function",
        lambda: ["check", scenario(_set("protocol.c0", "frobnicate(eta)"))],
        ("protocol.c0", "frobnicate"),
    ),
    Case(
        "expression-syntax",
        lambda: ["check", scenario(_set("protocol.c0", "1 +* eta"))],
        ("protocol.c0", "'1 +* eta' is not a valid expression"),
    ),
    Case("lqr-r-not-positive-definite", _designed(_lqr(I3, [[-1, 0], [0, 1]])), ("gains.lqr.R", "positive definite")),
    Case(
        "lqr-q-not-semidefinite",
        _designed(_lqr([[-1, 0, 0], [0, 1, 0], [0, 0, 1]], [[1, 0], [0, 1]])),
        ("gains.lqr.Q", "positive semidefinite"),
    ),
    Case("lqr-r-wrong-shape", _designed(_lqr(I3, [[1]])), ("gains.lqr.R has shape (1, 1)",)),
    Case("poles-wrong-count", _designed(lambda d: d.__setitem__("gains", {"poles": [-1.0]})), ("gains.poles",)),
    Case("not-stabilizable", _designed(_set("agents.B", [[0, 0], [0, 0], [0, 0]])), ("Assumption 4.12",)),
    # ---- --set
    Case("set-without-equals", lambda: ["check", "ch4-ex1", "--set", "simulation.t_end"], ("simulation.t_end",)),
    Case("set-unknown-key", lambda: ["check", "ch4-ex1", "--set", "simulation.t_edn=3"], ("simulation.t_edn",)),
    Case(
        "set-index-out-of-range", lambda: ["check", "ch4-ex1", "--set", "formation.phases[9].scale=2"], ("phases[9]",)
    ),
    Case("set-wrong-type", lambda: ["check", "ch4-ex1", "--set", "simulation.t_end=[1,"], ("simulation.t_end",)),
    Case("markup-in-message-shown-as-written", lambda: ["check", "[bold]x[/bold]"], ("'[bold]x[/bold]'",)),
    # ---- run: the output directory, checked before anything is designed or simulated
    Case("output-empty", lambda: ["run", "ch4-ex1", "-o", ""], ("-o ''", "expected a path")),
    Case(
        "output-existing-directory",
        lambda: ["run", "ch4-ex1", "-o", mkdir("out", "keep.txt")],
        ("out already exists and is not empty", "--overwrite"),
    ),
    Case(
        "output-existing-run",
        lambda: ["run", "ch4-ex1", "-o", mkdir("out", "metrics.json", "trajectory.nc")],
        ("out already exists", "--overwrite"),
    ),
    Case(
        "output-existing-file",
        lambda: ["run", "ch4-ex1", "-o", write("out.txt", "precious\n")],
        ("out.txt already exists and is not a directory", "--overwrite"),
    ),
    Case(
        "output-under-a-file",
        lambda: ["run", "ch4-ex1", "-o", write("f", "x") + "/run"],
        ("cannot write f/run", "is a file, not a directory"),
    ),
    Case("output-current-directory", lambda: ["run", "ch4-ex1", "-o", "."], ("current directory",)),
    Case(
        "output-parent-directory",
        lambda: ["run", "ch4-ex1", "-o", "..", "--overwrite"],
        ("current directory or one of its parents",),
    ),
    Case("output-root", lambda: ["run", "ch4-ex1", "-o", "/", "--overwrite"], ("root directory",)),
    Case(
        "output-not-creatable",
        lambda: ["run", "ch4-ex1", "-o", "/proc/formationkit-test/run"],
        ("cannot write /proc/formationkit-test/run",),
    ),
    Case(
        "output-not-permitted",
        lambda: ["run", "ch4-ex1", "-o", "/sys/formationkit-test"],
        ("cannot write /sys/formationkit-test",),
    ),
    Case(
        "bad-input-keeps-existing-output",
        lambda: given(mkdir("out", "keep.txt"), args=["run", write("b.toml", "[x"), "-o", "out", "--overwrite"]),
        ("b.toml: not valid TOML",),
    ),
    Case(
        "overwrite-would-delete-the-scenario",
        lambda: given(
            mkdir("out"), args=["run", scenario(lambda d: None, name="out/s.toml"), "-o", "out", "--overwrite"]
        ),
        ("out holds the scenario being run (out/s.toml)",),
    ),
    Case(
        "bad-design-leaves-no-parents",
        lambda: ["run", scenario(_no_leader_link), "-o", "a/b/c"],
        ("not reachable from the leader",),
    ),
    # ---- animate
    Case("animate-missing", lambda: ["animate", "nothere"], ("nothere holds no trajectory.nc",)),
    Case("animate-a-file", lambda: ["animate", write("run.txt", "x")], ("run.txt is not a directory",)),
    Case(
        "animate-garbage-trajectory",
        lambda: given(write("run/trajectory.nc", b"garbage"), args=["animate", "run"]),
        ("run/trajectory.nc", "not a formationkit trajectory"),
    ),
    Case("animate-foreign-netcdf", _foreign_netcdf, ("run/trajectory.nc", "lacks")),
    Case("animate-one-frame", lambda: ["animate", "run", "--frames", "1"], ("--frames = 1",)),
    Case(
        "animate-existing-animation",
        lambda: given(write("run/trajectory.nc", b"x"), write("run/animation.gif", b"G"), args=["animate", "run"]),
        ("run/animation.gif already exists",),
    ),
    # ---- shape fit / show
    Case("fit-missing", lambda: ["shape", "fit", "nope.csv"], ("nope.csv: no such file",)),
    Case("fit-directory", lambda: ["shape", "fit", mkdir("c.csv")], ("c.csv is a directory",)),
    Case(
        "fit-npy-that-is-text",
        lambda: ["shape", "fit", write("c.npy", "1,2\n3,4\n")],
        ("c.npy: not a NumPy .npy file",),
    ),
    Case("fit-unknown-extension", lambda: ["shape", "fit", write("c.dat", CONTOUR)], ("unknown contour format",)),
    Case("fit-too-few-points", lambda: ["shape", "fit", write("c.csv", "0,0\n1,0\n")], ("c.csv: 2 distinct points",)),
    Case("fit-not-numbers", lambda: ["shape", "fit", write("c.csv", "x,y\n1,a\n")], ("c.csv line 2",)),
    Case(
        "fit-binary-csv", lambda: ["shape", "fit", write("c.csv", b"\xff\xfe\x00\x81\x82")], ("c.csv: not a text file",)
    ),
    Case(
        "fit-nan-point",
        lambda: ["shape", "fit", write("c.csv", "0,0\n1,0\nnan,1\n0,1\n")],
        ("c.csv: point 2 is [nan, 1.0]",),
    ),
    Case("fit-zero-harmonics", lambda: ["shape", "fit", write("c.csv", CONTOUR), "-n", "0"], ("--harmonics = 0",)),
    Case(
        "fit-output-exists",
        lambda: ["shape", "fit", write("c.csv", CONTOUR), "-o", write("shape.json", "{}")],
        ("shape.json already exists", "--overwrite"),
    ),
    Case("fit-output-empty", lambda: ["shape", "fit", write("c.csv", CONTOUR), "-o", ""], ("-o ''",)),
    Case(
        "fit-output-directory",
        lambda: ["shape", "fit", write("c.csv", CONTOUR), "-o", mkdir("out")],
        ("-o out is a directory", "out/shape.json"),
    ),
    Case("show-missing", lambda: ["shape", "show", "nope.json"], ("nope.json: no such file",)),
    Case("show-invalid-json", lambda: ["shape", "show", write("s.json", "{")], ("s.json: not valid JSON",)),
    Case("show-no-efd", lambda: ["shape", "show", write("s.json", "[1, 2]")], ("s.json: no 'efd' object",)),
    Case("show-directory", lambda: ["shape", "show", mkdir("s.json")], ("s.json is a directory",)),
    Case(
        "show-output-exists",
        lambda: ["shape", "show", write("s.json", "{}"), "-o", write("shape.png", b"P")],
        ("shape.png already exists",),
    ),
    # ---- compare, bench, delay-margin
    Case("compare-missing-runs", lambda: ["compare", "a", "b"], ("a: no such run directory",)),
    Case(
        "compare-garbage-metrics",
        lambda: given(write("a/metrics.json", "{"), args=["compare", "a", "a"]),
        ("a/metrics.json: invalid JSON",),
    ),
    Case("bench-sizes-not-numbers", lambda: ["bench", "--sizes", "abc"], ("--sizes = 'abc'",)),
    Case(
        "bench-min-seconds-negative", lambda: ["bench", "--sizes", "2", "--min-seconds", "-1"], ("--min-seconds = -1",)
    ),
    Case(
        "bench-nothing-to-measure",
        lambda: ["bench", "--sizes", "", "--unicycle-sizes", "", "--space-sizes", ""],
        ("nothing to measure",),
    ),
    Case(
        "compare-protocols-nothing-ran",
        lambda: ["compare-protocols", scenario(_set("agents.B", [[0, 0], [0, 0], [0, 0]]))],
        ("s.toml: no protocol ran",),
    ),
    Case("delay-margin-negative-band", lambda: ["delay-margin", "ch4-ex1", "--band", "-1"], ("--band = -1",)),
    Case("delay-margin-plot-empty", lambda: ["delay-margin", "ch4-ex1", "--plot", ""], ("--plot ''",)),
    Case(
        "delay-margin-plot-exists",
        lambda: ["delay-margin", "ch4-ex1", "--plot", write("dm.png", b"P")],
        ("dm.png already exists", "--overwrite"),
    ),
    Case("delay-margin-negative-upper", lambda: ["delay-margin", "ch4-ex1", "--upper", "-1"], ("--upper = -1",)),
]


def test_table_has_sixty_classes():
    assert len(CASES) >= 60
    assert len({c.id for c in CASES}) == len(CASES)


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_bad_input(case, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    args = case.make()
    before = snapshot(tmp_path)
    result = invoke(args)
    assert_clean_exit(result)
    assert result.exit_code == case.code, (result.exit_code, result.stdout, result.stderr)
    message = result.stderr
    assert "error:" in message
    assert message.count("error:") == 1, message  # printed once
    for fragment in case.fragments:
        assert fragment in message, f"{fragment!r} not in:\n{message}"
    assert "wrote" not in result.stdout
    assert snapshot(tmp_path) == before  # nothing left behind, nothing replaced


# ---------------------------------------------------------------------------------------------- runs
def test_overwrite_replaces_a_directory_atomically(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    mkdir("out", "plan.json", "metrics.json", "figures/old.png")  # a run directory's layout
    result = invoke(["run", "ch4-ex1", "-o", "out", "--overwrite", *QUICK])
    assert_clean_exit(result)
    assert result.exit_code == 0, result.stderr
    assert {p.name for p in Path("out").iterdir()} == RUN_FILES  # replaced, not merged
    assert hidden(tmp_path) == []  # no .out.old.<pid>, no temporary
    assert oct(Path("out").stat().st_mode & 0o777) == oct(0o777 & ~_umask())


def test_a_run_directory_named_like_its_built_in_does_not_hide_it(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    result = invoke(["run", "ch4-ex1", "-o", "ch4-ex1", *QUICK])
    assert result.exit_code == 0, result.stderr
    result = invoke(["run", "ch4-ex1", "-o", "ch4-ex1", "--overwrite", *QUICK])  # the same command again
    assert_clean_exit(result)
    assert result.exit_code == 0, result.stderr
    assert {p.name for p in Path("ch4-ex1").iterdir()} == RUN_FILES and hidden(tmp_path) == []


def test_overwrite_refuses_to_replace_the_scenario_file_itself(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    name = scenario(lambda d: None, name="mine.toml")
    before = Path(name).read_bytes()
    result = invoke(["run", name, "-o", name, "--overwrite", *QUICK])  # -o mine.toml for -o mine
    assert_clean_exit(result)
    assert result.exit_code == 2 and "mine.toml is the scenario being run" in result.stderr
    assert Path(name).read_bytes() == before and sorted(p.name for p in tmp_path.iterdir()) == [name]


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def test_overwrite_refuses_a_file_and_an_empty_directory_needs_no_flag(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    write("out", "a file where the run goes")
    result = invoke(["run", "ch4-ex1", "-o", "out", "--overwrite", *QUICK])
    assert result.exit_code == 2 and "out is a file, not a run directory" in result.stderr
    assert Path("out").read_text() == "a file where the run goes" and hidden(tmp_path) == []
    mkdir("empty")
    result = invoke(["run", "ch4-ex1", "-o", "empty", *QUICK])
    assert result.exit_code == 0, result.stderr
    assert {p.name for p in Path("empty").iterdir()} == RUN_FILES and hidden(tmp_path) == []


def test_ctrl_c_during_a_run_leaves_the_old_output_and_no_temporary(tmp_path, monkeypatch):
    import formationkit.sim.simulate as sim

    monkeypatch.chdir(tmp_path)
    mkdir("out", "plan.json")

    def interrupted(plan, **kwargs):
        assert any(p.name.startswith(".out.") for p in tmp_path.iterdir())  # the temporary exists meanwhile
        raise KeyboardInterrupt

    monkeypatch.setattr(sim, "simulate", interrupted)
    before = snapshot(tmp_path)
    result = invoke(["run", "ch4-ex1", "-o", "out", "--overwrite", *QUICK])
    assert_clean_exit(result)
    assert result.exit_code == 130
    assert "interrupted" in result.stderr
    assert snapshot(tmp_path) == before


def test_a_crash_while_writing_is_an_internal_error_and_keeps_the_old_output(tmp_path, monkeypatch):
    from formationkit.io import netcdf

    monkeypatch.chdir(tmp_path)
    mkdir("out", "plan.json")

    def broken(ds, path):
        Path(path).write_bytes(b"half a file")
        raise RuntimeError("disk on fire [nan, 1.0]")

    monkeypatch.setattr(netcdf, "write_dataset", broken)
    before = snapshot(tmp_path)
    result = invoke(["run", "ch4-ex1", "-o", "out", "--overwrite", *QUICK])
    assert_clean_exit(result)
    assert result.exit_code == 3
    assert "internal error" in result.stderr and "--debug" in result.stderr
    assert "disk on fire [nan, 1.0]" in result.stderr  # markup escaped, shown as written
    assert snapshot(tmp_path) == before


def test_a_run_that_lost_every_message_is_degraded(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    result = invoke(["run", "ch4-ex1", "-o", "out", *QUICK, "--set", "network={loss = {probability = 1.0}}"])
    assert_clean_exit(result)
    assert result.exit_code == 1
    assert "run degraded" in result.stderr and "delivered no message" in result.stderr
    metrics = json.loads(Path("out/metrics.json").read_text())
    assert metrics["status"] == "degraded"
    assert metrics["status_detail"]["status"] == "finished"
    assert metrics["network"]["delivered_fraction"] == 0.0
    assert any("delivered_fraction" in r for r in metrics["degraded_reasons"])


def test_degradation_reasons_name_their_metric():
    from formationkit.analysis.metrics import (
        MAX_SATURATION_FRACTION,
        MIN_DELIVERED_FRACTION,
        degradation,
    )

    finished = {"status": "finished"}
    summary = {"t_end": 50.0}
    assert degradation(finished, summary, None) == ()
    net = {
        "no_spanning_tree_intervals": [{"start": 30.0, "end": 40.0, "cut_off": [3, 5, 6]}],
        "delivered_fraction": 1.0,
    }
    (reason,) = degradation(finished, summary, net)
    assert "10 s of 50 s" in reason and "3, 5, 6" in reason
    low = {"delivered_fraction": MIN_DELIVERED_FRACTION / 2}
    assert "delivered_fraction" in degradation(finished, summary, low)[0]
    assert degradation(finished, summary, {"delivered_fraction": MIN_DELIVERED_FRACTION}) == ()
    saturated = {"t_end": 50.0, "rotor_saturation_time": 50.0 * MAX_SATURATION_FRACTION * 1.01}
    assert "rotor_saturation_time" in degradation(finished, saturated, None)[0]
    assert degradation({"status": "diverged"}, saturated, low) == ()  # diverged says more


# ---------------------------------------------------------------------------------------------- the first hour
def test_debug_prints_the_traceback_and_keeps_the_exit_code(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    plain = invoke(["check", "missing.toml"])
    debug = invoke(["--debug", "check", "missing.toml"])
    assert plain.exit_code == debug.exit_code == 2
    assert "Traceback" not in plain.stderr
    assert "Traceback" in debug.stderr and "ScenarioError" in debug.stderr
    assert debug.stderr.count("error:") == 1
    again = invoke(["check", "missing.toml"])  # --debug was for that one call only
    assert again.exit_code == 2 and "Traceback" not in again.stderr


def test_version():
    result = invoke(["--version"])
    assert result.exit_code == 0
    assert result.stdout.strip() == f"formationkit {formationkit.__version__}"


HEAVY = (
    "numpy",
    "scipy",
    "sympy",
    "pydantic",
    "xarray",
    "matplotlib",
    "dask",
    "distributed",
    "pandas",
    "pyarrow",
    "numba",
    "cvxpy",
    "control",
    "h5netcdf",
)


def test_the_command_line_starts_without_heavy_imports():
    """``--help``, ``--version`` and input errors answer fast: importing the app imports none of these."""
    code = f"import sys, formationkit.cli\nprint(sorted(m for m in {HEAVY!r} if m in sys.modules))"
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=HANG_WATCHDOG_S)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "[]"


def test_progress_lines_when_stderr_is_not_a_terminal(capsys):
    from formationkit.cli.common import LazyProgress

    with LazyProgress(40.0, "simulating demo", first=0.0, interval=0.0, terminal=False) as bar:
        bar(10.0)
        bar(30.0)
    lines = capsys.readouterr().err.strip().splitlines()
    assert lines[0].startswith("simulating demo: t = 10 of 40 s (25 %)")
    assert lines[1].startswith("simulating demo: t = 30 of 40 s (75 %)") and "left" in lines[1]


def test_the_time_left_is_estimated_from_the_rate_since_the_work_began(capsys, monkeypatch):
    """A first compile of 100 s before the first step says nothing about the steps: after it, 1 s of simulated
    time in 10 s leaves 38 s of simulated time for 380 s (6.3 min), not the 35 min the whole elapsed time gives."""
    from formationkit.cli import common

    clock = iter([0.0, 100.0, 110.0])
    monkeypatch.setattr(common.time, "perf_counter", lambda: next(clock))
    bar = common.LazyProgress(40.0, "simulating demo", first=0.0, interval=0.0, terminal=False)
    bar(1.0)  # the first advance, after the compile: no rate yet
    bar(2.0)
    first, second = capsys.readouterr().err.strip().splitlines()
    assert "left" not in first
    assert second.endswith("110 s elapsed, about 6.3 min left")


def test_a_run_that_has_not_advanced_yet_says_it_is_starting(capsys):
    """Before the first advance (imports, a design, a first compile) the line still comes, and stops once the
    work advances: a long first run never sits silent."""
    import time

    from formationkit.cli.common import LazyProgress

    with LazyProgress(40.0, "simulating demo", first=0.01, interval=0.01, terminal=False, starting="compiling") as bar:
        waited = 0.0
        while "starting" not in capsys.readouterr().err and waited < 60.0:  # a thread's line: wait for it
            time.sleep(0.01)
            waited += 0.01
        assert waited < 60.0, "no 'starting' line"
        bar(1.0)
        capsys.readouterr()
        time.sleep(0.05)
    assert "starting" not in capsys.readouterr().err  # the Busy stopped at the first advance


def test_fit_method_choices_match_the_shape_layer():
    from formationkit.cli.shape import Method
    from formationkit.shapes.efd import FitMethod

    assert [m.value for m in Method] == [m.value for m in FitMethod]


def test_replace_without_rename_exchange_leaves_no_old_copy(tmp_path, monkeypatch):
    from formationkit.io import atomic

    monkeypatch.setattr(atomic, "_exchange", lambda a, b: False)  # kernels without RENAME_EXCHANGE
    target = tmp_path / "run"
    mkdir(str(target), "old.txt")
    with atomic.atomic_directory(target, overwrite=True) as tmp:
        (tmp / "new.txt").write_text("new")
    assert sorted(p.name for p in target.iterdir()) == ["new.txt"]
    assert hidden(tmp_path) == []
    with pytest.raises(formationkit.errors.OutputError, match="appeared while"):
        with atomic.atomic_directory(target, overwrite=False) as tmp:
            (tmp / "other.txt").write_text("x")
    assert sorted(p.name for p in target.iterdir()) == ["new.txt"] and hidden(tmp_path) == []
