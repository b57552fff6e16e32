"""Record the reference results of every built-in scenario (``tests/golden/<name>.json``).

Run by hand, only when a change of results is intended and explained in the
commit::

    .venv/bin/python tests/golden/record.py [NAME ...]

It uses the public pipeline only (``load_scenario -> design -> simulate ->
evaluate``), so the same script records before and after a redesign, and
``tests/test_golden.py`` compares a fresh run against the files.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

import formationkit as fk
from formationkit.scenarios.load import builtin_names

HERE = Path(__file__).resolve().parent
SAMPLES = 25
"""Saved times kept per run (evenly spaced, first and last included)."""


def _clean(a: np.ndarray):
    a = np.asarray(a, dtype=float)
    return np.where(np.isfinite(a), a, np.nan).tolist()


def digest(name: str) -> dict:
    """Summary and per-follower metrics, and every recorded variable at ``SAMPLES`` saved times."""
    plan = fk.design(fk.load_scenario(name))
    trajectory = fk.simulate(plan)
    metrics = fk.evaluate(trajectory, plan.scenario.metrics).to_dict()
    ds = trajectory.dataset
    idx = np.unique(np.linspace(0, ds.sizes["time"] - 1, SAMPLES).round().astype(int))
    sampled = ds.isel(time=idx)
    variables = {}
    for var in sorted(sampled.data_vars):
        values = np.asarray(sampled[var].values, dtype=float)
        variables[var] = {"dims": list(sampled[var].dims), "values": _clean(values)}
    return {"scenario": name, "times": sampled["time"].values.tolist(), "metrics": metrics, "variables": variables}


def main(names: list[str]) -> None:
    for name in names or builtin_names():
        data = digest(name)
        text = json.dumps(data, indent=None, allow_nan=True).replace("NaN", "null")
        (HERE / f"{name}.json").write_text(text + "\n")
        print(f"recorded {name}")


if __name__ == "__main__":
    main(sys.argv[1:])
