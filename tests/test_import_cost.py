"""What a plain run imports (issue 21): only what it uses.

python-control (about 1.5 s to import) and CVXPY (about 1 s) design gains; a scenario that gives its gains,
as the thesis's printed examples do, is verified with NumPy and never imports them.  ``dask.distributed``
(0.4 s) is for sweeps, matplotlib (0.5 s) for figures, scipy.ndimage (0.3 s) was a moving average, and
``formationkit --help`` imports no NumPy at all.
Each check runs in a fresh interpreter, since this test process has imported everything already.
"""

from __future__ import annotations

import json
import subprocess
import sys

from conftest import HANG_WATCHDOG_S

SHORT = ("simulation.t_end=0.2", 'simulation.engine="numpy"')


def _modules_after(code: str, *names: str) -> dict[str, bool]:
    """Run ``code`` in a fresh interpreter; which of ``names`` it had imported at the end."""
    probe = f"{code}\nimport json, sys\nprint(json.dumps({{m: m in sys.modules for m in {list(names)!r}}}))"
    done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=HANG_WATCHDOG_S)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout.strip().splitlines()[-1])


def _cli(*args: str) -> str:
    """Code that runs the command line with ``args`` and goes on whatever its exit code."""
    return (
        "from formationkit.cli import app\n"
        "try:\n"
        f"    app({list(args)!r}, prog_name='formationkit')\n"
        "except SystemExit as exc:\n"
        "    assert exc.code in (0, None), exc.code\n"
    )


def test_given_gains_are_verified_without_python_control_or_cvxpy():
    """ch4-ex1 prints K, Q and F: designing and simulating it imports neither."""
    code = (
        "from formationkit.scenarios.load import load_scenario\n"
        "from formationkit.synthesis.plan import design\n"
        "from formationkit.sim.simulate import simulate\n"
        f"plan = design(load_scenario('ch4-ex1', overrides={SHORT!r}))\n"
        "assert plan.to_dict()['gains']['given'] == ['K', 'Q', 'F'], plan.to_dict()['gains']['given']\n"
        "assert simulate(plan).status.status.value == 'finished'\n"
    )
    assert _modules_after(code, "control", "cvxpy") == {"control": False, "cvxpy": False}


def test_designed_gains_import_them_where_they_are_designed():
    """The counterpart: ch4-ex1-designed places poles (python-control) and solves LMI (4.41) (CVXPY)."""
    code = (
        "from formationkit.scenarios.load import load_scenario\n"
        "from formationkit.synthesis.plan import design\n"
        "design(load_scenario('ch4-ex1-designed'))\n"
    )
    assert _modules_after(code, "control", "cvxpy") == {"control": True, "cvxpy": True}


def test_a_run_without_figures_imports_no_design_tools_no_dask_distributed_and_no_matplotlib(tmp_path):
    sets = [a for s in SHORT for a in ("--set", s)]
    code = _cli("run", "ch4-ex1", "-o", str(tmp_path / "run"), "--figures", "none", *sets)
    found = _modules_after(code, "control", "cvxpy", "distributed", "matplotlib", "scipy.ndimage")
    assert not any(found.values()), found
    assert (tmp_path / "run" / "trajectory.nc").is_file() and not (tmp_path / "run" / "figures").exists()


def test_a_run_with_figures_draws_them_on_agg_without_pyplot(tmp_path):
    sets = [a for s in SHORT for a in ("--set", s)]
    code = _cli("run", "ch4-ex1", "-o", str(tmp_path / "run"), *sets)
    found = _modules_after(code, "matplotlib", "matplotlib.pyplot", "control", "cvxpy")
    assert found == {"matplotlib": True, "matplotlib.pyplot": False, "control": False, "cvxpy": False}
    drawn = sorted(p.stem for p in (tmp_path / "run" / "figures").iterdir())
    assert drawn == ["tracking_errors", "trajectories"]  # the summary


def test_help_imports_no_numpy():
    heavy = ("numpy", "scipy", "xarray", "sympy", "pydantic", "matplotlib", "numba", "dask")
    found = _modules_after(_cli("--help"), *heavy)
    assert not any(found.values()), found
