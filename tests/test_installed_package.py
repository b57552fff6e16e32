"""``formationkit bench`` works from an installed wheel, away from the source checkout (issue 8)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import HANG_WATCHDOG_S

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """formationkit built as a wheel and installed (without dependencies) into a bare directory."""
    tmp = tmp_path_factory.mktemp("wheel")
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps", "-w", str(tmp / "dist"), str(ROOT)],
        check=True,
        capture_output=True,
    )
    (wheel,) = (tmp / "dist").glob("formationkit-*.whl")
    subprocess.run(
        [sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--target", str(tmp / "site"), str(wheel)],
        check=True,
        capture_output=True,
    )
    return tmp / "site"


def _python(site: Path, code: str, *args: str) -> subprocess.CompletedProcess:
    env = os.environ | {"PYTHONPATH": str(site)}
    return subprocess.run(
        [sys.executable, "-c", code, *args],
        env=env,
        cwd=site.parent,
        capture_output=True,
        text=True,
        timeout=HANG_WATCHDOG_S,
    )


def test_the_installed_package_is_the_one_imported(installed):
    res = _python(installed, "import formationkit; print(formationkit.__file__)")
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip().startswith(str(installed))


def test_bench_runs_from_the_installed_wheel(installed):
    """A small bench entry that needs no compilation (chapter 2's unicycles run on NumPy): the wheel's own
    first numba compile would only measure the machine, and the compiled kernels are tested in place."""
    res = _python(
        installed,
        "import sys; from formationkit.cli import app; sys.argv[0] = 'formationkit'; app()",
        "bench",
        "--unicycle-sizes",
        "16",
        "--min-seconds",
        "0.01",
        "--json",
    )
    assert res.returncode == 0, res.stderr
    (row,) = json.loads(res.stdout)
    assert row["case"] == "unicycles-deployment" and row["n"] == 16
    assert row["agent_steps_per_s"] > 0 and row["naive_agent_steps_per_s"] > 0


def test_the_wheel_ships_the_builtin_scenarios(installed):
    res = _python(installed, "from formationkit.scenarios.load import builtin_names; print(' '.join(builtin_names()))")
    assert res.returncode == 0, res.stderr
    assert {"ch4-ex1", "ch4-ex2", "mixed-fleet"} <= set(res.stdout.split())
