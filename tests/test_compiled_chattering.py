"""Where (4.56) chatters, the compiled engine is the reference: it agrees with NumPy on what the run shows.

The switching function (4.58) flips its sign on rounding-level differences once the switching terms
are near zero, so the two engines' states part by far more than rounding (here about 1e-5 relative
by 45 s) while both stay in the same sliding band.  ``engine = "auto"`` compiles these runs, so the
golden files of ``double-integrator-leader-input``, ``-switching`` and ``-delays`` hold the compiled engine's
results; this test states how far the NumPy engine may be from them, on the quantities a user reads off a
run.

Stated tolerances (measured on the project's machine, full runs, in brackets: ``-leader-input`` 2026-12-18;
``-switching`` (its topology schedule compiled) and ``-delays`` (its output and input delays compiled)
2026-12-23):

* peak output error, equal to 1e-9 relative: it is set before the chattering begins [equal; equal; equal];
* every follower's settling time into the 0.05 m band: within one save interval, or both never
  (``-switching``'s followers 3, 5 and 6, cut off in 30-40 s, have not settled by 50 s) [equal; equal; equal];
* final output and state errors: within 2 % of the settling band, 1 mm [9e-6 m, 5e-5 m; 1.9e-5 m, 1.7e-4 m;
  2.5e-5 m, 2.5e-5 m];
* final coupling gains ``c_i``: 1e-5 relative [3e-7; 1.1e-6; 2.6e-7]; the control effort: 1e-3 relative
  [3e-5; 5e-5; 7e-6];
* the chattering index (how much the inputs switch): within 10 % [1.7 %; -; 4.9 %] for ``-leader-input`` and
  ``-delays``; within 50 % for ``-switching`` [0.088 against 0.061], whose followers slide for the last 10 s,
  where the index counts sign flips of rounding-sized switching terms.
"""

from __future__ import annotations

import numpy as np
import pytest

from conftest import builtin_dict
from formationkit.analysis.metrics import evaluate
from formationkit.scenarios.load import parse_scenario
from formationkit.sim.compiled import uses_compiled
from formationkit.sim.simulate import simulate
from formationkit.synthesis.plan import design

pytest.importorskip("formationkit.sim.kernels")

#: The chattering built-ins, with the least chattering index their runs show and how far the engines' may part.
CASES = {
    "double-integrator-leader-input": {"chatters_above": 0.1, "chattering_rel": 0.10},
    "double-integrator-switching": {"chatters_above": 0.05, "chattering_rel": 0.5},
    "double-integrator-delays": {"chatters_above": 0.1, "chattering_rel": 0.10},
}


@pytest.fixture(scope="module", params=sorted(CASES))
def both(request):
    """``{engine: metrics dict}`` of the full built-in run on each engine (and ``"case"``: the name); ``auto``
    must be the compiled one."""
    out = {"case": request.param}
    for engine in ("auto", "numpy"):
        d = builtin_dict(request.param)
        d["simulation"]["engine"] = engine
        plan = design(parse_scenario(d, source="test"))
        assert uses_compiled(plan) is (engine == "auto")
        out[engine] = evaluate(simulate(plan)).to_dict()
    return out


def test_the_runs_chatter(both):
    """The case this file is about: the switching function chatters in both engines' runs."""
    case = CASES[both["case"]]
    for engine in ("auto", "numpy"):
        assert both[engine]["status"] in ("finished", "degraded")  # degraded: a graph without a spanning tree
        assert both[engine]["summary"]["chattering_index"] > case["chatters_above"]


def test_numpy_agrees_with_the_compiled_reference_on_what_the_run_shows(both):
    case = CASES[both["case"]]
    ref, other = both["auto"], both["numpy"]
    assert ref["status"] == other["status"]
    band = ref["summary"]["settling_band"]
    save = 0.05  # the built-in's save interval [s]
    a, b = ref["summary"], other["summary"]
    assert b["output_error_max"] == pytest.approx(a["output_error_max"], rel=1e-9)
    assert b["chattering_index"] == pytest.approx(a["chattering_index"], rel=case["chattering_rel"])
    assert b["control_effort_total"] == pytest.approx(a["control_effort_total"], rel=1e-3)
    for fa, fb in zip(ref["followers"], other["followers"], strict=True):
        assert fa["id"] == fb["id"]
        if fa["settling_time"] is None or fb["settling_time"] is None:
            assert fa["settling_time"] is fb["settling_time"] is None
        else:
            assert abs(fa["settling_time"] - fb["settling_time"]) <= save + 1e-9
        assert abs(fa["output_error_final"] - fb["output_error_final"]) <= 0.02 * band
        assert abs(fa["state_error_final"] - fb["state_error_final"]) <= 0.02 * band
        assert fb["coupling_final"] == pytest.approx(fa["coupling_final"], rel=1e-5)
    # and the two runs are not equal to rounding: the tolerance above is the chattering's, not slack
    assert not np.isclose(a["output_error_final_max"], b["output_error_final_max"], rtol=1e-8, atol=0.0)
