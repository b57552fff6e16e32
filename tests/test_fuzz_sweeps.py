"""Property-based fuzzing of sweep files (:func:`formationkit.studies.sweep.load_sweep`), issue 13.

Valid sweep files (built-in base scenarios; ``[set]``, ``[grid]``, ``[random]``, ``[[variants]]``,
``seeds``) are mutated as in ``test_fuzz_scenarios`` (keys dropped and added, types swapped, numbers
made NaN, infinite, huge or negative, lists resized), written as TOML, then loaded and prepared (every
run's scenario validated, what ``formationkit sweep`` does before running anything).  The answer must
be a spec or a :class:`~formationkit.errors.FormationError`, never another exception.
"""

from __future__ import annotations

import copy
import os
import tempfile
from datetime import timedelta
from pathlib import Path

import pytest
import tomli_w
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

from formationkit.errors import FormationError
from formationkit.studies.sweep import load_sweep, prepare
from test_fuzz_scenarios import LOG, _walk, mutate, run_case

EXAMPLES = int(os.environ.get("FORMATIONKIT_FUZZ_EXAMPLES", "30"))

SWEEPS = [
    {
        "scenario": "ch4-ex1",
        "seeds": 2,
        "set": {"simulation.t_end": 5.0},
        "grid": {"protocol.c0": [0.5, 1.0]},
        "random": {"draws": 2, "seed": 7, "leader.x0[0]": {"uniform": [0.0, 1.0]}},
        "variants": [{"name": "lossy", "set": {"network.loss": {"probability": 0.1}}}],
    },
    {
        "scenario": "double-integrator-delays",
        "grid": {"network.output_delay[0].delay": [0.1, 0.2]},
        "random": {"draws": 3, "leader.x0[1]": {"loguniform": [0.1, 10.0]}, "protocol.c0": {"integers": [1, 3]}},
    },
    {
        "scenario": "ch3-ex1",
        "seeds": [3, 7],
        "random": {"draws": 2, "mission.lambda1": {"normal": [1.0, 0.1]}, "mission.H0": {"choice": [0.5, 1.0]}},
    },
    {
        "scenario": "ch2-robotino-circle",
        "set": {"simulation": {"t_end": 10.0}},
        "grid": {"mission.Kx": [1.0, 2.0], "seed": [1, 2]},
    },
]
POOL: dict[str, list] = {}
for _doc in SWEEPS:
    for _path, _value in _walk(_doc):
        if isinstance(_path[-1], str):
            POOL.setdefault(_path[-1], []).append(_value)
POOL["scenario"] += ["no-such-scenario", "../x.toml", "", "ch4-ex2", "/dev/null"]
POOL["base"] = [{}, {"name": "x"}, 3]

SETTINGS = settings(
    max_examples=EXAMPLES,
    deadline=timedelta(seconds=30),
    derandomize="FORMATIONKIT_FUZZ_EXAMPLES" not in os.environ,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
    phases=[Phase.explicit, Phase.reuse, Phase.generate] if LOG else list(Phase),
)


def load_and_prepare(doc: dict) -> None:
    """What ``formationkit sweep FILE`` does before running: read, validate, expand, validate every run."""
    try:
        text = tomli_w.dumps(doc)
    except (TypeError, ValueError):  # not representable as TOML: nothing a user could write
        return
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "sweep.toml"
        path.write_text(text, encoding="utf-8")
        try:
            spec = load_sweep(path)
            prepare(spec, source=str(path), limit=40)
        except FormationError as exc:
            assert str(exc).strip()


@SETTINGS
@given(data=st.data(), k=st.integers(0, len(SWEEPS) - 1))
def test_mutated_sweeps_load_or_refuse(data, k):
    doc = mutate(data.draw, copy.deepcopy(SWEEPS[k]), POOL)
    run_case(load_and_prepare, doc)


@pytest.mark.parametrize("doc", SWEEPS, ids=[d["scenario"] for d in SWEEPS])
def test_the_unmutated_sweeps_are_valid(doc, tmp_path):
    path = tmp_path / "sweep.toml"
    path.write_text(tomli_w.dumps(doc))
    spec = load_sweep(path)
    assert len(prepare(spec, source=str(path), limit=40)) == spec.count


#: Failures the campaigns found (each a traceback before its fix), kept as cases.
SWEEP_REGRESSIONS = {
    "random-integers-beyond-int64 (ValueError from numpy)": {
        "scenario": "double-integrator-delays",
        "random": {"draws": 3, "protocol.c0": {"integers": [1, 10**30]}},
    },
    "seeds-huge (MemoryError, OverflowError)": {"scenario": "ch4-ex1", "seeds": 2**63 - 1},
    "scenario-name-too-long (OSError)": {"scenario": "t*" * 200 + "t", "grid": {"mission.Kx": [1.0, 2.0]}},
    "random-seed-negative (numpy ValueError)": {
        "scenario": "ch4-ex1",
        "random": {"draws": 2, "seed": -1, "leader.x0[0]": {"uniform": [0.0, 1.0]}},
    },
    "loguniform-to-inf (OverflowError)": {
        "scenario": "ch4-ex1",
        "random": {"draws": 2, "leader.x0[0]": {"loguniform": [0.1, float("inf")]}},
    },
    "seeds-negative (a scenario seed numpy refuses)": {"scenario": "ch4-ex1", "seeds": [-3, 2]},
}


@pytest.mark.parametrize("doc", list(SWEEP_REGRESSIONS.values()), ids=list(SWEEP_REGRESSIONS))
def test_sweep_regressions_are_refused(doc, tmp_path):
    path = tmp_path / "sweep.toml"
    path.write_text(tomli_w.dumps(doc))
    with pytest.raises(FormationError):
        prepare(load_sweep(path), source=str(path), limit=40)
