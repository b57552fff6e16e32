"""Every built-in scenario gives the results recorded before the runtime redesign (issue 8).

``tests/golden/<name>.json`` holds, per built-in, the metrics and every
recorded variable at 25 saved times, written by ``tests/golden/record.py``
from the code before the redesign.  On the project's machine the runs are
bit-for-bit equal; the tolerance only absorbs BLAS kernels of other CPUs.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

from formationkit.scenarios.load import builtin_names

GOLDEN = Path(__file__).resolve().parent / "golden"
sys.path.insert(0, str(GOLDEN))
from record import digest  # noqa: E402

RECORDED = sorted(p.stem for p in GOLDEN.glob("*.json"))


def _numbers(value):
    return np.array(value, dtype=float)      # JSON null -> NaN


def test_every_builtin_was_recorded_before_the_redesign():
    # new built-ins (e.g. mixed-fleet) have no pre-redesign result; all the old ones do
    assert set(RECORDED) <= set(builtin_names())
    assert len(RECORDED) == 9


@pytest.mark.parametrize("name", RECORDED)
def test_builtin_matches_recorded_results(name):
    ref = json.loads((GOLDEN / f"{name}.json").read_text())
    new = json.loads(json.dumps(digest(name)).replace("NaN", "null"))
    assert new["times"] == ref["times"]
    for var, recorded in ref["variables"].items():
        assert var in new["variables"], f"{name}: variable {var} is no longer recorded"
        assert new["variables"][var]["dims"] == recorded["dims"]
        np.testing.assert_allclose(_numbers(new["variables"][var]["values"]), _numbers(recorded["values"]),
                                   rtol=1e-10, atol=1e-10, err_msg=f"{name}: {var}")
    old_summary, new_summary = ref["metrics"]["summary"], new["metrics"]["summary"]
    for key, value in old_summary.items():
        if isinstance(value, float):
            np.testing.assert_allclose(new_summary[key], value, rtol=1e-10, atol=1e-12, err_msg=f"{name}: {key}")
        else:
            assert new_summary[key] == value, f"{name}: summary.{key}"
    # the engine's outcome is unchanged; since issue 13 a finished run whose network lost its spanning tree
    # (the two switching scenarios, 30-40 s) is reported "degraded", with the reasons
    assert new["metrics"]["status_detail"] == ref["metrics"]["status_detail"]
    degraded = bool(ref["metrics"].get("network", {}).get("no_spanning_tree_intervals"))
    assert new["metrics"]["status"] == ("degraded" if degraded else ref["metrics"]["status"])
    assert bool(new["metrics"].get("degraded_reasons")) == degraded
