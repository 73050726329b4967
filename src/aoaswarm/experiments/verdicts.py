"""Verdict rules of the report (DESIGN section 14): a criterion fixed in code before the run.

Every claim of the paper carries one :class:`Rule`; its :attr:`Rule.text` is printed beside
the claim and :meth:`Rule.judge` turns the measured value into one verdict:

- ``"agrees"``: the measured value meets the criterion;
- ``"partly"``: it meets the weaker criterion stated in the text;
- ``"disagrees"``: it meets neither;
- ``"not comparable"``: the paper gives nothing to compare with (the rule says why), or
  there is no measurement (a NaN value).

Rows that only report a measurement of ours (the paper states nothing) use
:class:`Measurement` and the verdict ``"info"``; the summary counts them apart.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

#: the four verdicts of a paper claim (DESIGN section 14)
VERDICTS = ("agrees", "partly", "disagrees", "not comparable")
#: the verdict of a row that only reports a measurement
INFO = "info"
ALL_VERDICTS = (*VERDICTS, INFO)


def _num(x) -> str:
    x = float(x)
    return f"{x:g}" if abs(x) < 1e6 else f"{x:.3g}"


def _nan(value) -> bool:
    try:
        return math.isnan(float(value))
    except (TypeError, ValueError):
        return False


class Rule:
    """A criterion: :attr:`text` (printed beside the claim) and :meth:`judge`."""

    quantity: str = "value"

    @property
    def text(self) -> str:  # pragma: no cover - every rule overrides it
        raise NotImplementedError

    def judge(self, value) -> str:  # pragma: no cover - every rule overrides it
        raise NotImplementedError


@dataclass(frozen=True)
class AtLeast(Rule):
    """``value >= threshold`` agrees; ``value >= partly`` (if given) partly."""

    threshold: float
    partly: float | None = None
    quantity: str = "value"
    unit: str = ""

    def __post_init__(self):
        if self.partly is not None and self.partly > self.threshold:
            raise ValueError("`partly` must not exceed `threshold`")

    @property
    def text(self) -> str:
        u = f" {self.unit}" if self.unit else ""
        t = f"agrees if {self.quantity} >= {_num(self.threshold)}{u}"
        if self.partly is not None:
            t += f"; partly if >= {_num(self.partly)}{u}"
        return t

    def judge(self, value) -> str:
        if _nan(value):
            return "not comparable"
        v = float(value)
        if v >= self.threshold:
            return "agrees"
        if self.partly is not None and v >= self.partly:
            return "partly"
        return "disagrees"


@dataclass(frozen=True)
class AtMost(Rule):
    """``value <= threshold`` agrees; ``value <= partly`` (if given) partly."""

    threshold: float
    partly: float | None = None
    quantity: str = "value"
    unit: str = ""

    def __post_init__(self):
        if self.partly is not None and self.partly < self.threshold:
            raise ValueError("`partly` must not be below `threshold`")

    @property
    def text(self) -> str:
        u = f" {self.unit}" if self.unit else ""
        t = f"agrees if {self.quantity} <= {_num(self.threshold)}{u}"
        if self.partly is not None:
            t += f"; partly if <= {_num(self.partly)}{u}"
        return t

    def judge(self, value) -> str:
        if _nan(value):
            return "not comparable"
        v = float(value)
        if v <= self.threshold:
            return "agrees"
        if self.partly is not None and v <= self.partly:
            return "partly"
        return "disagrees"


@dataclass(frozen=True)
class Between(Rule):
    """``low <= value <= high`` agrees; inside ``[partly_low, partly_high]`` partly."""

    low: float
    high: float
    partly_low: float | None = None
    partly_high: float | None = None
    quantity: str = "value"
    unit: str = ""

    def __post_init__(self):
        if not self.low <= self.high:
            raise ValueError("`low` must not exceed `high`")
        pl = self.low if self.partly_low is None else self.partly_low
        ph = self.high if self.partly_high is None else self.partly_high
        if pl > self.low or ph < self.high:
            raise ValueError("the partly interval must contain [low, high]")

    @property
    def text(self) -> str:
        u = f" {self.unit}" if self.unit else ""
        t = f"agrees if {_num(self.low)} <= {self.quantity} <= {_num(self.high)}{u}"
        if self.partly_low is not None or self.partly_high is not None:
            pl = self.low if self.partly_low is None else self.partly_low
            ph = self.high if self.partly_high is None else self.partly_high
            if math.isinf(ph):
                t += f"; partly if >= {_num(pl)}{u}"
            else:
                t += f"; partly if in [{_num(pl)}, {_num(ph)}]{u}"
        return t

    def judge(self, value) -> str:
        if _nan(value):
            return "not comparable"
        v = float(value)
        if self.low <= v <= self.high:
            return "agrees"
        pl = self.low if self.partly_low is None else self.partly_low
        ph = self.high if self.partly_high is None else self.partly_high
        if pl <= v <= ph:
            return "partly"
        return "disagrees"


@dataclass(frozen=True)
class SameSet(Rule):
    """``value = (ours, paper's)`` as sets: equal agrees; a share ``>= partly`` of the
    paper's found (and as many extras at most) partly."""

    partly: float = 0.5
    quantity: str = "the set"

    @property
    def text(self) -> str:
        return (
            f"agrees if {self.quantity} equals the paper's; partly if at least "
            f"{self.partly:.0%} of the paper's are found"
        )

    def judge(self, value) -> str:
        ours, paper = ({tuple(x) if isinstance(x, list | tuple) else x for x in v} for v in value)
        if ours == paper:
            return "agrees"
        if paper and len(ours & paper) >= self.partly * len(paper):
            return "partly"
        return "disagrees"


@dataclass(frozen=True)
class NotComparable(Rule):
    """The paper states nothing our measurement can be held against; ``why`` says so."""

    why: str

    @property
    def text(self) -> str:
        return f"not comparable: {self.why}"

    def judge(self, value) -> str:
        return "not comparable"


@dataclass(frozen=True)
class Measurement(Rule):
    """A measurement of ours beside the claims (no paper statement): verdict ``"info"``."""

    note: str = "a measurement; the paper states no number here"

    @property
    def text(self) -> str:
        return f"none ({self.note})"

    def judge(self, value) -> str:
        return INFO


__all__ = [
    "ALL_VERDICTS",
    "INFO",
    "VERDICTS",
    "AtLeast",
    "AtMost",
    "Between",
    "Measurement",
    "NotComparable",
    "Rule",
    "SameSet",
]
