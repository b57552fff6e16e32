"""Where (4.56) chatters, the compiled engine is the reference: it agrees with NumPy on what the run shows.

The switching function (4.58) flips its sign on rounding-level differences once the switching terms
are near zero, so the two engines' states part by far more than rounding (here about 1e-5 relative
by 45 s) while both stay in the same sliding band.  ``engine = "auto"`` compiles these runs, so the
golden file of ``double-integrator-leader-input`` holds the compiled engine's results; this test
states how far the NumPy engine may be from them, on the quantities a user reads off a run.

Stated tolerances (measured on the project's machine, full 45 s run, 2026-12-18, in brackets):

* peak output error, equal to 1e-9 relative: it is set before the chattering begins [equal];
* every follower's settling time into the 0.05 m band: within one save interval [equal];
* final output and state errors: within 2 % of the settling band, 1 mm [9e-6 m, 5e-5 m];
* final coupling gains ``c_i``: 1e-5 relative [3e-7]; the control effort: 1e-3 relative [3e-5];
* the chattering index (how much the inputs switch): within 10 % [1.7 %].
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

NAME = "double-integrator-leader-input"


@pytest.fixture(scope="module")
def both():
    """``{engine: metrics dict}`` of the full built-in run on each engine; ``auto`` must be the compiled one."""
    out = {}
    for engine in ("auto", "numpy"):
        d = builtin_dict(NAME)
        d["simulation"]["engine"] = engine
        plan = design(parse_scenario(d, source="test"))
        assert uses_compiled(plan) is (engine == "auto")
        out[engine] = evaluate(simulate(plan)).to_dict()
    return out


def test_the_runs_chatter(both):
    """The case this file is about: the switching function chatters in both engines' runs."""
    for engine in both:
        assert both[engine]["status"] == "finished"
        assert both[engine]["summary"]["chattering_index"] > 0.1


def test_numpy_agrees_with_the_compiled_reference_on_what_the_run_shows(both):
    ref, other = both["auto"], both["numpy"]
    band = ref["summary"]["settling_band"]
    save = 0.05  # the built-in's save interval [s]
    a, b = ref["summary"], other["summary"]
    assert b["output_error_max"] == pytest.approx(a["output_error_max"], rel=1e-9)
    assert b["chattering_index"] == pytest.approx(a["chattering_index"], rel=0.10)
    assert b["control_effort_total"] == pytest.approx(a["control_effort_total"], rel=1e-3)
    for fa, fb in zip(ref["followers"], other["followers"], strict=True):
        assert fa["id"] == fb["id"]
        assert abs(fa["settling_time"] - fb["settling_time"]) <= save + 1e-9
        assert abs(fa["output_error_final"] - fb["output_error_final"]) <= 0.02 * band
        assert abs(fa["state_error_final"] - fb["state_error_final"]) <= 0.02 * band
        assert fb["coupling_final"] == pytest.approx(fa["coupling_final"], rel=1e-5)
    # and the two runs are not equal to rounding: the tolerance above is the chattering's, not slack
    assert not np.isclose(a["output_error_final_max"], b["output_error_final_max"], rtol=1e-8, atol=0.0)
