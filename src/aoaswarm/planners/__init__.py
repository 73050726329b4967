"""Heading planners: straight line, CRTO (centralized), DCAG (distributed, learned)."""

from .base import PlanningContext, Planner, SwarmView

__all__ = ["Planner", "PlanningContext", "SwarmView"]
