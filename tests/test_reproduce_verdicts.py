"""The verdict of a claim (formationkit.studies.verdicts.judge) on constructed metrics: a pure function."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from formationkit.studies.claims import Claim
from formationkit.studies.verdicts import DEVIATES, NOT_CHECKABLE, REPRODUCED, MetricMissing, judge, lookup


def claim(**kw) -> Claim:
    base = {
        "id": "c",
        "chapter": "ch2",
        "line": 1,
        "quote": "the quoted words",
        "thesis": "x",
        "scenario": "a",
        "metric": "summary.e",
        "check": "at_most",
        "value": 0.05,
    }
    return Claim.model_validate(base | kw)


def doc(summary=None, followers=None, network=None, plan=None, row=None) -> dict:
    metrics = {"summary": summary or {}, "followers": followers or []}
    if network is not None:
        metrics["network"] = network
    return {"metrics": metrics, "plan": plan, "row": row or {"status": "finished"}}


def test_lookup_walks_keys_indices_and_stars():
    d = doc(
        summary={"e": 1.0},
        followers=[{"tvf": {"x": 1}}, {"tvf": {"x": 2}}],
        network={"iv": [{"cut": [3, 5]}]},
        plan={"topology": {"lambda0": 0.5}},
        row={"lambda0": 0.7},
    )
    assert lookup(d, "summary.e") == 1.0
    assert lookup(d, "followers[*].tvf.x") == [1, 2]
    assert lookup(d, "followers[1].tvf.x") == 2
    assert lookup(d, "network.iv[0].cut") == [3, 5]
    assert lookup(d, "plan.topology.lambda0") == 0.5
    assert lookup(d, "row.lambda0") == 0.7
    with pytest.raises(MetricMissing, match="summary.f"):
        lookup(d, "summary.f")
    with pytest.raises(MetricMissing, match=r"followers\[5\]"):
        lookup(d, "followers[5].tvf.x")
    with pytest.raises(ValueError):
        lookup(d, "summary..e")


def test_at_most_and_at_least():
    assert judge(claim(), {"a": doc({"e": 0.01})}).status == REPRODUCED
    assert judge(claim(), {"a": doc({"e": 0.2})}).status == DEVIATES
    assert judge(claim(check="at_least", value=1.0), {"a": doc({"e": 1.0})}).status == REPRODUCED


def test_close_with_absolute_and_relative_tolerance():
    c = claim(check="close", value=2.0, tolerance=0.1, rel_tolerance=0.1)  # |m - 2| <= 0.3
    assert judge(c, {"a": doc({"e": 2.29})}).status == REPRODUCED
    assert judge(c, {"a": doc({"e": 2.31})}).status == DEVIATES


def test_lists_compare_entry_by_entry_and_name_the_failing_entries():
    c = claim(metric="followers[*].x", check="close", value=[1.0, 2.0, 3.0], tolerance=0.05)
    d = {"a": doc(followers=[{"x": 1.0}, {"x": 2.5}, {"x": 3.0}])}
    v = judge(c, d)
    assert v.status == DEVIATES and v.measured == [1.0, 2.5, 3.0] and "entries [2]" in v.detail
    short = {"a": doc(followers=[{"x": 1.0}])}
    assert judge(c, short).status == NOT_CHECKABLE
    scalar_vs_all = claim(metric="followers[*].x", check="at_most", value=3.0)
    assert judge(scalar_vs_all, d).status == REPRODUCED


def test_between_and_equals():
    c = claim(check="between", value=[1.0, 2.0])
    assert judge(c, {"a": doc({"e": 1.5})}).status == REPRODUCED
    assert judge(c, {"a": doc({"e": 2.5})}).status == DEVIATES
    ids = claim(metric="network.iv[0].cut", check="equals", value=[3, 5, 6], unordered=True)
    assert judge(ids, {"a": doc(network={"iv": [{"cut": [6, 3, 5]}]})}).status == REPRODUCED
    assert judge(ids, {"a": doc(network={"iv": [{"cut": [3, 5]}]})}).status == DEVIATES
    flag = claim(check="equals", value=True)
    assert judge(flag, {"a": doc({"e": True})}).status == REPRODUCED


def test_a_missing_metric_is_not_checkable_and_named():
    v = judge(claim(metric="summary.renamed_metric"), {"a": doc({"e": 0.0})})
    assert v.status == NOT_CHECKABLE
    assert v.detail.startswith("metric summary.renamed_metric missing")


def test_a_null_metric_a_missing_run_and_a_failed_run_are_not_checkable():
    assert judge(claim(), {"a": doc({"e": None})}).status == NOT_CHECKABLE
    v = judge(claim(), {})
    assert v.status == NOT_CHECKABLE and "was not run" in v.detail
    failed = {"a": {"metrics": None, "plan": None, "row": {"status": "refused", "message": "bad gains"}}}
    v = judge(claim(), failed)
    assert v.status == NOT_CHECKABLE and "refused: bad gains" in v.detail


def test_none_claims_say_why():
    c = claim(check="none", scenario=None, metric=None, value=None, why="the table is lost")
    assert judge(c, {}).status == NOT_CHECKABLE
    assert judge(c, {}).detail == "the table is lost"


def test_versus_divides_the_two_runs():
    c = claim(metric="followers[*].x", versus="b", check="at_least", value=2.0)
    docs = {"a": doc(followers=[{"x": 4.0}, {"x": 3.0}]), "b": doc(followers=[{"x": 1.0}, {"x": 2.0}])}
    v = judge(c, docs)
    assert v.measured == [4.0, 1.5] and v.status == DEVIATES and "a / b" in v.detail
    assert judge(c, {"a": docs["a"]}).status == NOT_CHECKABLE


@given(st.floats(-1e6, 1e6), st.floats(-1e6, 1e6))
def test_at_most_is_the_complement_of_exceeding(measured, bound):
    v = judge(claim(value=bound), {"a": doc({"e": measured})})
    assert (v.status == REPRODUCED) == (measured <= bound)
    assert v.measured == measured
