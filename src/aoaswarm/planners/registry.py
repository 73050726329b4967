"""Planner construction by name (command line, scenario files), importing lazily.

make_planner("straight")
make_planner("crto", solver="exhaustive", objective="accumulated")
"""

from __future__ import annotations

from importlib import import_module

from ..errors import InputError
from .base import Planner

#: planner name -> "module:Class" (imported on first use)
PLANNERS: dict[str, str] = {
    "straight": "aoaswarm.planners.straight:StraightLinePlanner",
    "crto": "aoaswarm.planners.crto:CRTOPlanner",
    "dcag": "aoaswarm.planners.dcag:DCAGPlanner",
}


def planner_class(name: str) -> type[Planner]:
    """The class registered as ``name``; InputError listing the valid names."""
    if not isinstance(name, str) or name not in PLANNERS:
        raise InputError(f"unknown planner {name!r}; valid planners: {', '.join(PLANNERS)}")
    module, _, cls = PLANNERS[name].partition(":")
    try:
        mod = import_module(module)
    except ModuleNotFoundError as exc:
        if exc.name is not None and module.startswith(exc.name):
            raise InputError(f"planner {name!r} is not available in this installation") from None
        raise
    return getattr(mod, cls)


def available_planners() -> list[str]:
    """Names whose module can be imported here."""
    from importlib.util import find_spec

    out = []
    for name, target in PLANNERS.items():
        module = target.partition(":")[0]
        try:
            if find_spec(module) is not None:
                out.append(name)
        except ModuleNotFoundError:
            pass
    return out


def make_planner(name: str, **options) -> Planner:
    """Construct the planner registered as ``name`` with keyword ``options``."""
    cls = planner_class(name)
    try:
        return cls(**options)
    except InputError:
        raise
    except (TypeError, ValueError) as exc:  # a constructor refusing its options
        raise InputError(f"planner {name!r}: {exc}") from None
