"""Heading planners: straight line, CRTO (centralized), DCAG (distributed, learned)."""

from .base import Planner, PlanningContext, SwarmView

__all__ = ["Planner", "PlanningContext", "SwarmView"]
