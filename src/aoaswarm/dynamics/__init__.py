"""UAV motion: kinematics, constraints, wind."""

from .constraints import (
    Constraints,
    pair_distances,
    pair_violation,
    range_violation,
    total_violation,
)
from .kinematics import advance, candidate_headings, clip_turn
from .wind import DrydenWind

__all__ = [
    "Constraints",
    "DrydenWind",
    "advance",
    "candidate_headings",
    "clip_turn",
    "pair_distances",
    "pair_violation",
    "range_violation",
    "total_violation",
]
