"""CRTO for a swarm that lost UAVs: plan the UAVs still flying (``SwarmView.active``).

A lost UAV stops measuring and sending, so it carries no information about the emitter and
no constraint binds the others to it; the joint problem is the one of the remaining swarm.
Runs are grouped by their pattern of active UAVs (one call of the solver per pattern, its
runs batched); a lost UAV keeps its last heading (the simulator freezes it anyway).
"""

from __future__ import annotations

import numpy as np


def sub_forecast(forecast, runs, keep):
    """A wind forecast restricted to ``runs`` and the UAVs ``keep`` (``None`` stays ``None``)."""
    if forecast is None:
        return None
    return forecast.rows(runs).uavs(keep)


def plan_active(view, active, solve) -> tuple[np.ndarray, int, np.ndarray]:
    """Headings ``(B, M)`` with ``solve(positions, headings, estimate, runs, keep)`` called
    on each group of runs that share a pattern of active UAVs ``keep``; returns them, the
    number of states solved and the per-run feasibility ``(B,)``."""
    active = np.asarray(active, dtype=bool)
    out = np.array(view.headings, dtype=np.float64, copy=True)
    feasible = np.ones(out.shape[0], dtype=bool)
    states = 0
    patterns, group = np.unique(active, axis=0, return_inverse=True)
    for g, pat in enumerate(patterns):
        runs = np.flatnonzero(group.reshape(-1) == g)
        keep = np.flatnonzero(pat)
        if keep.size == 0:
            continue
        pos = np.asarray(view.positions)[runs][:, keep]
        head = np.asarray(view.headings)[runs][:, keep]
        sol = solve(pos, head, np.asarray(view.estimate)[runs], runs, keep)
        out[np.ix_(runs, keep)] = sol.headings
        feasible[runs] = np.asarray(sol.feasible).reshape(-1)
        states += int(np.prod(sol.value.shape, dtype=np.int64))
    return out, states, feasible
