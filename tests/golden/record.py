"""Record the reference results of the built-in scenarios with designed gains (``tests/golden/<name>.json``).

Run by hand, only when a change of results is intended and explained in the commit::

    .venv/bin/python tests/golden/record.py [NAME ...]

A golden file holds two things, checked apart by ``tests/test_golden.py``:

* ``design``: the gains the design gave (``K``, ``Q``, ``F``, ``S``, ``alpha``), Lemma 4.2's ``G`` and
  ``lambda_0``, the LMI margins and the objectives of the LMI problems.  A new solver build may move
  them within the solver's accuracy, and no further;
* ``times``, ``metrics`` and ``variables``: the run simulated *from those recorded gains*, given to the
  scenario as ``[gains] K, Q, F, S`` (the path of thesis-printed gains), with every recorded variable at
  ``SAMPLES`` saved times.  A simulation from given gains is reproducible to rounding, so these are
  compared at 1e-10: a failure there means the simulation changed, never the solver build.

It uses the public pipeline only (``parse_scenario -> design -> simulate -> evaluate``).
"""

from __future__ import annotations

import json
import sys
import tomllib
from importlib import metadata, resources
from pathlib import Path

import numpy as np

import formationkit as fk
from formationkit.scenarios.load import parse_scenario

HERE = Path(__file__).resolve().parent
SAMPLES = 25
"""Saved times kept per run (evenly spaced, first and last included)."""

NAMES = (
    "ch4-ex1-designed",
    "ch4-ex2-designed",
    "ch4-ex3-delays-designed",
    "ch4-ex3-switching-designed",
    "demo",
    "double-integrator-delays",
    "double-integrator-leader-input",
    "double-integrator-switching",
    "fleet-20",
)
"""The built-ins whose gains are designed (every other built-in gives its gains or has none to design)."""

SOLVER_PACKAGES = ("numpy", "scipy", "control", "cvxpy", "clarabel", "numba")


def _clean(a) -> list:
    a = np.asarray(a, dtype=float)
    return np.where(np.isfinite(a), a, np.nan).tolist()


def builtin_document(name: str) -> dict:
    """The built-in scenario ``name`` as its parsed TOML document (a fresh dict each call)."""
    return tomllib.loads(resources.files("formationkit.scenarios.builtin").joinpath(f"{name}.toml").read_text())


def design_record(plan) -> dict:
    """What a design decided: the gains, ``G`` and ``lambda_0``, the LMI margins and objectives."""
    g, report, diag = plan.design.gains, plan.design.topology_report, plan.design.diagnostics
    return {
        "gains": {
            "K": g.K.tolist(),
            "Q": g.Q.tolist(),
            "F": g.F.tolist(),
            "S": None if g.S is None else g.S.tolist(),
            "alpha": g.alpha,
        },
        "G": None if report.G is None else report.G.tolist(),
        "lambda0": report.lambda0,
        "lmi_4_41": diag.lmi_4_41,
        "lmi_4_59": diag.lmi_4_59,
        "objectives": {
            "log_det_Q": float(np.linalg.slogdet(g.Q)[1]),
            "trace_S": None if g.S is None else float(np.trace(g.S)),
        },
    }


def scenario_with_gains(name: str, gains: dict):
    """The built-in ``name`` with the recorded ``gains`` given (``[gains] K, Q, F, S``) instead of designed."""
    document = builtin_document(name)
    document["gains"] = {key: gains[key] for key in ("K", "Q", "F", "S") if gains[key] is not None}
    return parse_scenario(document, source=f"built-in scenario {name!r} with its recorded gains")


def digest(name: str, gains: dict) -> dict:
    """Summary and per-follower metrics, and every recorded variable at ``SAMPLES`` saved times, of ``name``
    simulated from the given ``gains``."""
    plan = fk.design(scenario_with_gains(name, gains))
    trajectory = fk.simulate(plan)
    metrics = fk.evaluate(trajectory, plan.scenario.metrics).to_dict()
    ds = trajectory.dataset
    idx = np.unique(np.linspace(0, ds.sizes["time"] - 1, SAMPLES).round().astype(int))
    sampled = ds.isel(time=idx)
    variables = {
        var: {"dims": list(sampled[var].dims), "values": _clean(sampled[var].values)}
        for var in sorted(sampled.data_vars)
    }
    return {"times": sampled["time"].values.tolist(), "metrics": metrics, "variables": variables}


def record(name: str) -> dict:
    """The golden record of ``name``: its design on this machine, and the run from the designed gains."""
    design = design_record(fk.design(fk.load_scenario(name)))
    versions = {package: metadata.version(package) for package in SOLVER_PACKAGES}
    return {"scenario": name, "recorded_with": versions, "design": design, **digest(name, design["gains"])}


def main(names: list[str]) -> None:
    for name in names or NAMES:
        text = json.dumps(record(name), indent=None, allow_nan=True).replace("NaN", "null")
        (HERE / f"{name}.json").write_text(text + "\n")
        print(f"recorded {name}")


if __name__ == "__main__":
    main(sys.argv[1:])
