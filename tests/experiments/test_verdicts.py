"""The verdict rules of the report: each judged on a value on each side of its thresholds."""

from __future__ import annotations

import math

import pytest

from aoaswarm.experiments.figures_base import Claim, claim
from aoaswarm.experiments.verdicts import (
    AtLeast,
    AtMost,
    Between,
    Measurement,
    NotComparable,
    SameSet,
)


def test_at_least_both_sides_of_both_thresholds():
    r = AtLeast(100.0, partly=10.0, quantity="ratio")
    assert r.judge(100.0) == "agrees" and r.judge(100.0001) == "agrees"
    assert r.judge(99.999) == "partly" and r.judge(10.0) == "partly"
    assert r.judge(9.999) == "disagrees"
    assert r.judge(math.nan) == "not comparable"
    assert AtLeast(1.2).judge(1.19) == "disagrees"  # no partly threshold
    assert "ratio >= 100" in r.text and "partly if >= 10" in r.text


def test_at_most_both_sides_of_both_thresholds():
    r = AtMost(1.0, partly=3.0, unit="deg")
    assert r.judge(0.999) == "agrees" and r.judge(1.0) == "agrees"
    assert r.judge(1.001) == "partly" and r.judge(3.0) == "partly"
    assert r.judge(3.001) == "disagrees"
    assert r.judge(float("nan")) == "not comparable"
    assert "<= 1 deg" in r.text and "partly if <= 3 deg" in r.text


def test_between_inside_at_the_edges_and_outside():
    r = Between(60, 100, 1, 200, quantity="step")
    assert r.judge(60) == "agrees" and r.judge(100) == "agrees" and r.judge(80) == "agrees"
    assert r.judge(59.9) == "partly" and r.judge(100.1) == "partly" and r.judge(1) == "partly"
    assert r.judge(0.9) == "disagrees" and r.judge(200.1) == "disagrees"
    assert r.judge(math.inf) == "disagrees"  # "never reached"
    assert Between(1.05, 1.5).judge(1.04) == "disagrees"  # no partly interval
    assert "60 <= step <= 100" in r.text
    ever = Between(60, 100, 1, math.inf, quantity="step")
    assert ever.judge(1e6) == "partly" and ever.judge(59) == "partly"
    assert ever.judge(0) == "disagrees" and "partly if >= 1" in ever.text  # 0: never


def test_same_set_equal_overlapping_and_disjoint():
    paper = [(60, 120), (120, 60), (240, 300), (300, 240)]
    r = SameSet(partly=0.5)
    assert r.judge((paper, paper)) == "agrees"
    assert r.judge((paper[:2], paper)) == "partly"  # half of the paper's found
    assert r.judge((paper[:1], paper)) == "disagrees"  # a quarter
    assert r.judge(([list(p) for p in paper], paper)) == "agrees"  # lists from JSON


def test_not_comparable_and_measurement():
    assert NotComparable("other machine").judge(1e9) == "not comparable"
    assert "other machine" in NotComparable("other machine").text
    assert Measurement().judge(3.0) == "info"


def test_rules_reject_inverted_thresholds():
    with pytest.raises(ValueError, match="partly"):
        AtLeast(1.0, partly=2.0)
    with pytest.raises(ValueError, match="partly"):
        AtMost(2.0, partly=1.0)
    with pytest.raises(ValueError, match="low"):
        Between(2.0, 1.0)
    with pytest.raises(ValueError, match="partly"):
        Between(1.0, 2.0, 1.5, 3.0)


def test_claim_prints_the_rule_and_judges_the_value():
    c = claim("DCAG faster", "2-3 orders", "50 x", AtLeast(100.0, partly=10.0), 50.0)
    assert c.verdict == "partly" and c.criterion.startswith("agrees if value >= 100")
    c = claim("x", "y", "z", AtMost(0.9, partly=1.1), {"a": 1}, judged=0.95)
    assert c.verdict == "partly" and c.value == {"a": 1}
    with pytest.raises(ValueError, match="criterion"):
        Claim("x", "y", "z", "agrees", 1.0, "")
    with pytest.raises(ValueError, match="verdict"):
        Claim("x", "y", "z", "differs", 1.0, "rule")
