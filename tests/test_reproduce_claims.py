"""The claims file of ``formationkit reproduce`` (src/formationkit/studies/claims.toml) is valid and cites the thesis.

Every claim and figure names a line of the thesis's text that exists and holds the words it quotes; every
scenario it names is a built-in; (that every figure file is drawn: tests/test_reproduce_cli.py).  The thesis's text is
``shared/thesis.txt`` beside the repository (``FORMATIONKIT_THESIS`` names another copy).
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from formationkit.errors import FormationError
from formationkit.scenarios.load import builtin_names
from formationkit.studies.claims import Check, load_claims, parse_claims, quote_mismatches
from formationkit.studies.reproduce import CHAPTERS, select

ROOT = Path(__file__).resolve().parents[1]


def _thesis() -> Path | None:
    candidates = [os.environ.get("FORMATIONKIT_THESIS")]
    candidates += [str(p / "shared" / "thesis.txt") for p in (ROOT, *ROOT.parents)]
    candidates.append("/work/shared/thesis.txt")
    return next((Path(c) for c in candidates if c and Path(c).is_file()), None)


THESIS = _thesis()
CLAIMS = load_claims()


@pytest.mark.skipif(THESIS is None, reason="the thesis's text (shared/thesis.txt) is not beside the repository")
def test_every_claim_cites_a_thesis_line_that_holds_its_quote():
    lines = THESIS.read_text(encoding="utf-8").split("\n")
    assert quote_mismatches(CLAIMS, lines) == []


def test_a_wrong_citation_is_reported():
    lines = ["nothing here", "Figure 2.12: IPF"]
    claim = CLAIMS.claims[0].model_copy(update={"line": 1})
    figure = CLAIMS.figures[1].model_copy(update={"line": 2})  # Fig. 2.12
    bad = CLAIMS.model_copy(update={"claims": [claim, claim.model_copy(update={"line": 99})], "figures": [figure]})
    found = quote_mismatches(bad, lines)
    assert len(found) == 2
    assert "line 1 does not contain" in found[0] and "line 99 does not exist" in found[1]


def test_the_claims_cover_every_chapter_and_example():
    chapters = {c.chapter for c in CLAIMS.claims}
    assert chapters == set(CHAPTERS)
    needed = set(CLAIMS.scenarios())
    examples = {
        "ch2-uav-ugv",
        "ch2-case1",
        "ch2-robotino-circle",
        "ch2-robotino-tvf",
        "ch3-ex1",
        "ch3-ex2",
        "ch4-ex1",
        "ch4-ex2",
        "ch4-ex3-switching",
        "ch4-ex3-delays",
    }
    assert examples <= needed
    assert needed <= set(builtin_names())
    assert any(c.where == "Table 2.2" for c in CLAIMS.claims)


def test_claims_name_their_figures_and_uncheckable_claims_say_why():
    numbers = {f.number for f in CLAIMS.figures}
    for c in CLAIMS.claims:
        assert c.figure is None or c.figure in numbers
        if c.check is Check.NONE:
            assert c.why and c.scenario is None


@pytest.mark.parametrize(
    "change, words",
    [
        ({"check": "close", "tolerance": 0.0}, "tolerance"),
        ({"check": "none"}, "why"),
        ({"check": "between", "value": 1.0}, "[lo, hi]"),
        ({"metric": None}, "scenario and metric"),
        ({"line": 0}, "line"),
        ({"figure": "9.99"}, "figures"),
        ({"unknown": 1}, "unknown"),
    ],
)
def test_schema_errors_name_the_claim_and_the_problem(change, words):
    entry = {
        "id": "x-claim",
        "chapter": "ch2",
        "line": 10,
        "quote": "some words of it",
        "thesis": "1 m",
        "scenario": "ch2-uav-ugv",
        "metric": "summary.t_end",
        "check": "at_most",
        "value": 1.0,
    }
    entry.update(change)
    with pytest.raises(FormationError) as info:
        parse_claims({"claims": [entry]}, source="c.toml")
    text = str(info.value)
    assert text.startswith("c.toml: invalid claims file") and "x-claim" in text
    assert words.split()[0] in text or "Extra inputs" in text


def test_duplicate_ids_are_refused():
    entry = CLAIMS.claims[0].model_dump(mode="json")
    with pytest.raises(FormationError, match="unique"):
        parse_claims({"claims": [entry, entry]}, source="c.toml")


def test_only_selects_chapters_and_built_ins():
    ch3 = select(CLAIMS, ["ch3"])
    assert {c.chapter for c in ch3.claims} == {"ch3"} and set(ch3.scenarios) == {"ch3-ex1", "ch3-ex2"}
    assert {f.number[0] for f in ch3.figures} == {"3"}
    one = select(CLAIMS, ["ch2-robotino-circle"])
    assert one.scenarios == ("ch2-robotino-circle",)
    assert all(c.scenario == "ch2-robotino-circle" for c in one.claims) and one.claims
    both = select(CLAIMS, ["ch3,ch4"])
    assert {c.chapter for c in both.claims} == {"ch3", "ch4"}
    assert len(select(CLAIMS, []).claims) == len(CLAIMS.claims)
    with pytest.raises(FormationError, match="'ch9'"):
        select(CLAIMS, ["ch9"])
