"""CRTO: centralized real-time heading optimization (paper section IV, DESIGN section 6).

``optimize_headings`` solves the joint next-heading problem for a batch of swarm states with
one of three solvers (``exhaustive``, ``evolutionary``, ``fast``); ``CRTOPlanner`` wraps it as
a centralized :class:`~aoaswarm.planners.base.Planner` whose decisions are delayed by compute
time plus comms latency.
"""

from .base import OBJECTIVES, SOLVERS, HeadingProblem, HeadingSolution, build_problem
from .exhaustive import MAX_JOINT
from .planner import CRTOPlanner, optimize_headings

__all__ = [
    "MAX_JOINT",
    "OBJECTIVES",
    "SOLVERS",
    "CRTOPlanner",
    "HeadingProblem",
    "HeadingSolution",
    "build_problem",
    "optimize_headings",
]
