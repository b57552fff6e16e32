"""Property-based fuzzing of scenario loading and ``design`` (what ``formationkit check`` does), issue 13.

Every built-in scenario is loaded as a TOML document and mutated: keys dropped, keys added (unknown
ones and keys taken from other built-ins, with their values), types swapped, numbers made NaN,
infinite, huge, tiny, negative or zero, expression strings replaced by hostile ones (poles, roots
of negative numbers, overflow, giant exponents, deep nesting), lists resized.  Loading and designing
the result must either succeed or raise a :class:`~formationkit.errors.FormationError`, never
another exception, within Hypothesis's (generous) deadline.

The in-suite run is short and derandomized (``FORMATIONKIT_FUZZ_EXAMPLES``, default 40 examples); a
campaign runs thousands, logging every failure (one JSON line each, nothing shrunk) instead of stopping::

    FORMATIONKIT_FUZZ_LOG=fuzz.log FORMATIONKIT_FUZZ_EXAMPLES=3000 .venv/bin/python -m pytest \\
        -p no:cacheprovider tests/test_fuzz_scenarios.py tests/test_fuzz_contours.py \\
        tests/test_fuzz_sweeps.py -k "mutated or fuzzed" --hypothesis-seed=13 --hypothesis-show-statistics

Failures found by the campaigns are kept below as explicit cases (``REGRESSIONS``, ``REGRESSIONS_ANY``).
"""

from __future__ import annotations

import copy
import json
import os
import time
import tomllib
import traceback
from datetime import timedelta
from importlib import resources

import pytest
from hypothesis import HealthCheck, Phase, event, given, settings
from hypothesis import strategies as st
from hypothesis.control import currently_in_test_context

from formationkit.errors import FormationError
from formationkit.scenarios.load import builtin_names, parse_scenario
from formationkit.synthesis.plan import design

EXAMPLES = int(os.environ.get("FORMATIONKIT_FUZZ_EXAMPLES", "40"))
NAMES = builtin_names()
DOCS = {
    name: tomllib.loads(resources.files("formationkit.scenarios.builtin").joinpath(f"{name}.toml").read_text())
    for name in NAMES
}


def _walk(node, path=()):
    """Every ``(path, value)`` below ``node`` (tables and lists included, the root excluded)."""
    items = node.items() if isinstance(node, dict) else enumerate(node) if isinstance(node, list) else ()
    for k, v in items:
        yield path + (k,), v
        yield from _walk(v, path + (k,))


#: Every key of every built-in, with the values it takes there: "keys added" come from here.
KEY_POOL: dict[str, list] = {}
for _doc in DOCS.values():
    for _path, _value in _walk(_doc):
        if isinstance(_path[-1], str):
            KEY_POOL.setdefault(_path[-1], []).append(_value)
KEY_NAMES = sorted(KEY_POOL)

HOSTILE_EXPRESSIONS = [
    "1/(t-1)",
    "1/(t - 0.5)",
    "log(t-3)",
    "log(-t)",
    "sqrt(t-2)",
    "sqrt(-1-t)",
    "(t-5)**0.5",
    "1/t",
    "tan(t)",
    "1/cos(t)",
    "t**(10**10)",
    "2**(10**10)",
    "2**(-10**10)",
    "9**9**9",
    "exp(1000*t)",
    "exp(exp(exp(t)))",
    "exp(1000)",
    "1e400",
    "1e308*10",
    "10**300*10**300",
    "t**t**t",
    "0**t",
    "(-1)**t",
    "t/0",
    "log(0)",
    "(" * 40 + "t" + ")" * 40,
    "+".join(["sin(t)"] * 300),
    "*".join(["t"] * 200),
    "sin(" * 35 + "t" + ")" * 35,
    "Heaviside(t-1)",
    "step(t-2)",
    "sign(t-1)",
    "Abs(t-1)",
    "Min(t, 1)",
    "Max(t, 0)",
    "atan2(t, 0)",
    "x",
    "nan",
    "inf",
    "I*t",
    "1j",
    "__import__('os')",
    "t.real",
    "t[0]",
    "lambda: 1",
    "(1, 2)",
    "",
    "   ",
    "i/(i-1)",
    "1/(i-3)",
    "log(eta)",
    "1/eta",
    "sqrt(eta-0.5)",
    "1/(1-i)",
    "tau",
    "theta",
    "1/sin(theta)",
    "log(theta)",
    "B1/0",
    "exp(t)**50",
    "(t+1)**100",
    "t**101",
    "sin(1e300*t)",
    "1e-320/t",
]
SPECIAL_NUMBERS = [
    float("nan"),
    float("inf"),
    float("-inf"),
    0,
    0.0,
    -1,
    -1.0,
    1e300,
    -1e300,
    1e-300,
    5e-324,
    1e-150,
    2**63 - 1,
    -(2**63),
    10**30,
    1e9,
    1e6,
    0.5,
    3,
    True,
    False,
]
OTHER_TYPES = [
    0,
    1,
    -1,
    0.5,
    "t",
    "x",
    "",
    True,
    [],
    [1, 2],
    [[1.0]],
    {},
    {"a": 1},
    "linear",
    "observer",
    [float("nan")],
    ["t", "t"],
]


def _get(doc, path):
    for p in path:
        doc = doc[p]
    return doc


def mutate(draw, doc: dict, pool: dict[str, list] | None = None) -> dict:
    """Apply 1 to 3 random mutations to ``doc`` in place (and return it); ``pool``: keys that may be added."""
    pool = KEY_POOL if pool is None else pool
    names = sorted(pool)
    for _ in range(draw(st.integers(1, 3))):
        nodes = list(_walk(doc))
        if not nodes:
            break
        path, value = draw(st.sampled_from(nodes))
        parent = _get(doc, path[:-1])
        key = path[-1]
        ops = ["drop", "swap", "add_known", "add_unknown"]
        if isinstance(value, (int, float)):
            ops += ["number", "number", "scale"]
        if isinstance(value, str):
            ops += ["expression", "expression", "append_expression"]
        if isinstance(value, list):
            ops += ["grow", "shrink", "empty", "repeat"]
        op = draw(st.sampled_from(ops))
        if op == "drop":
            del parent[key]
        elif op == "swap":
            parent[key] = copy.deepcopy(draw(st.sampled_from(OTHER_TYPES)))
        elif op in ("add_known", "add_unknown"):
            table = value if isinstance(value, dict) else parent if isinstance(parent, dict) else None
            if table is None:
                continue
            if op == "add_known":
                new = draw(st.sampled_from(names))
                table[new] = copy.deepcopy(draw(st.sampled_from(pool[new])))
            else:
                table[draw(st.sampled_from(["extra", "unknown_key", "t_end2", "Kp"]))] = 1
        elif op == "number":
            parent[key] = draw(st.sampled_from(SPECIAL_NUMBERS))
        elif op == "scale":
            factor = draw(st.sampled_from([-1, 1e-9, 1e-3, 7.3, 1e3, 1e9]))
            parent[key] = value * factor
        elif op == "expression":
            parent[key] = draw(st.sampled_from(HOSTILE_EXPRESSIONS))
        elif op == "append_expression":
            parent[key] = f"({value}) + {draw(st.sampled_from(HOSTILE_EXPRESSIONS[:24]))}"
        elif op == "grow":
            value.append(copy.deepcopy(value[-1]) if value else 0.0)
        elif op == "shrink" and value:
            value.pop()
        elif op == "empty":
            parent[key] = []
        elif op == "repeat":
            parent[key] = value * draw(st.sampled_from([2, 3, 40]))
    return doc


@st.composite
def mutated_scenarios(draw):
    name = draw(st.sampled_from(NAMES))
    return name, mutate(draw, copy.deepcopy(DOCS[name]))


def _event(label: str) -> None:
    """Count outcomes in Hypothesis's statistics (``--hypothesis-show-statistics``), inside a test only."""
    if currently_in_test_context():
        event(label)


def load_and_design(name: str, doc: dict) -> None:
    """What ``formationkit check`` does: validate, then design; any project error is a fine answer."""
    stage = "load"
    try:
        scenario = parse_scenario(doc, source=f"mutated {name}")
        stage = "design"
        design(scenario)
        _event("designed")
    except FormationError as exc:
        _event(f"refused at {stage}: {type(exc).__name__}")
        assert str(exc).strip(), "a project error must say what is wrong"


#: Campaign mode: with FORMATIONKIT_FUZZ_LOG=path, every failure is appended there (repr of the case and the
#: traceback's last lines) instead of failing, and nothing is shrunk, so one run collects them all.
LOG = os.environ.get("FORMATIONKIT_FUZZ_LOG")
FUZZ_SETTINGS = settings(
    max_examples=EXAMPLES,
    deadline=timedelta(seconds=120),
    derandomize="FORMATIONKIT_FUZZ_EXAMPLES" not in os.environ,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.filter_too_much],
    phases=[Phase.explicit, Phase.reuse, Phase.generate] if LOG else list(Phase),
)


def run_case(check, *args) -> None:
    """``check(*args)``; in campaign mode an unexpected exception or a slow case is logged, not raised."""
    if not LOG:
        check(*args)
        return
    start = time.perf_counter()
    try:
        check(*args)
    except Exception as exc:
        with open(LOG, "a") as fh:
            fh.write(
                json.dumps(
                    {
                        "test": check.__name__,
                        "error": f"{type(exc).__name__}: {exc}"[:500],
                        "where": traceback.format_exc().splitlines()[-4:-1],
                        "case": repr(args)[:4000],
                    }
                )
                + "\n"
            )
    elapsed = time.perf_counter() - start
    if elapsed > 10:
        with open(LOG, "a") as fh:
            fh.write(
                json.dumps({"test": check.__name__, "error": f"slow: {elapsed:.1f} s", "case": repr(args)[:4000]})
                + "\n"
            )


@FUZZ_SETTINGS
@given(case=mutated_scenarios())
def test_mutated_builtins_load_and_design_or_refuse(case):
    run_case(load_and_design, *case)


def _with(name: str, *changes) -> tuple[str, dict]:
    doc = copy.deepcopy(DOCS[name])
    for path, value in changes:
        parent = _get(doc, path[:-1])
        if value is _DROP:
            del parent[path[-1]]
        else:
            parent[path[-1]] = value
    return name, doc


_DROP = object()

#: Failures the fuzz campaigns found (each was a traceback or a hang before its fix), kept as cases.
REGRESSIONS = {
    "complex-constant-leader-input": _with("double-integrator-leader-input", (("leader", "input", 0), "log(-1)")),
    "step-in-offsets (d/dt had DiracDelta)": _with("ch4-ex1", (("formation", "phases", 0, "h", 0), "step(t-2)")),
    "pole-in-offsets": _with("ch4-ex1", (("formation", "phases", 0, "h", 1), "1/(t-1)")),
    "nan-initial-state": _with("ch4-ex1", (("initial", "x", 0), "log(eta - 2)")),
    "giant-exponent": _with("ch4-ex1", (("formation", "phases", 0, "h", 2), "t**(10**10)")),
    "nan-in-matrix": _with("ch4-ex1-designed", (("agents", "A", 0, 0), float("nan"))),
    "huge-fleet": _with("ch4-ex1", (("graph", "followers"), 10**12)),
    "recording-too-large": _with("ch4-ex1", (("simulation", "t_end"), 1e6), (("simulation", "save_every"), _DROP)),
    # campaign seed 1 (300 examples)
    "schedule-edge-of-one-entry (IndexError)": _with(
        "ch4-ex3-switching", (("network", "schedule", 0, "edges", 0), [1])
    ),
    "ragged-given-Q (inhomogeneous array)": _with("ch4-ex1", (("gains", "Q", 0), [1.0])),
    "ragged-explicit-initial-states": _with("ch4-ex1", (("initial", "x"), [[0.0, 1.0, 2.0], [1.0]])),
    "node-id-beyond-int64 (OverflowError)": _with("ch4-ex1", (("graph", "edges", 0, 1), 10**30)),
    # campaign seed 2 (1500 examples)
    "dt-denormal (t_end/dt overflows)": _with("ch2-case1", (("simulation", "dt"), 5e-324)),
    "dt-tiny (more than 1e15 steps)": _with("ch2-case1", (("simulation", "dt"), 1e-199)),
    "degenerate-curve (no area; NaN implicit polynomial)": _with(
        "ch2-robotino-tvf", (("mission", "shape", "D", 0), 0.0)
    ),
    "curve-centre-1e300 (overflow in implicitize)": _with(
        "ch2-robotino-circle", (("mission", "shape", "center", 0), 1e300)
    ),
    # campaign seed 3 (3000 examples)
    "omni-not-a-table (TypeError)": _with("ch2-robotino-circle", (("groups", 1, "params", "omni"), 0)),
    "K4-a-number (TypeError)": _with("ch2-uav-ugv", (("groups", 1, "params", "K4"), 3.0)),
    "lambda1-denormal (flow horizon overflows)": _with("ch2-robotino-tvf", (("mission", "lambda1"), 5e-324)),
    "flow-overflow-far-start (RuntimeWarning)": _with(
        "ch3-moving-curve", (("mission", "lambda1"), 1e9), (("groups", 0, "initial", 4, 0), 1e9)
    ),
    # campaign seed 4 (2500 examples)
    "robot-start-at-1e300 (cKDTree overflow)": _with("ch3-moving-curve", (("groups", 0, "initial", 2, 0), 1e300)),
    # campaign seed 5 (4000 examples)
    "matrix-entry-1e300 (overflow in the LMI check)": _with("ch4-ex1", (("agents", "C", 0, 0), 1e300)),
}


@pytest.mark.parametrize("case", list(REGRESSIONS.values()), ids=list(REGRESSIONS))
def test_fuzz_regressions_refuse_cleanly(case):
    name, doc = case
    with pytest.raises(FormationError):
        design(parse_scenario(doc, source=f"mutated {name}"))


#: Found failures whose fixed answer may be a design or a refusal: they must only end cleanly (and soon).
REGRESSIONS_ANY = {
    "tvf-mission-very-long-run (self-intersection loop of 4e6 samples)": _with(
        "ch2-robotino-tvf", (("simulation", "t_end"), 1e6), (("simulation", "save_every"), 1e6)
    ),
    # campaign seed 7 (6000 examples): sympy.simplify of the altitude profile ran for minutes
    "subnormal-leader-altitude (minutes in sympy.simplify)": _with(
        "ch4-ex3-delays-designed", (("leader", "x0", 2), 5e-324)
    ),
}


@pytest.mark.parametrize("case", list(REGRESSIONS_ANY.values()), ids=list(REGRESSIONS_ANY))
def test_fuzz_regressions_end_cleanly(case):
    load_and_design(*case)
