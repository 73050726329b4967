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


def regroup_solution(planner, sol, positions, headings, estimate, context, *, info, cov, forecast):
    r"""CRTO's solution ``sol`` for the remaining swarm, with the yielding UAVs of
    :mod:`aoaswarm.planners.regroup` held to their phase bound.

    Roles come from CRTO's own headings (the reference's phase step is the one it will fly).
    Each yielding UAV in turn, the others held at their current choice, takes the candidate
    of best criterion among those that meet its bound and are as safe as CRTO's choice (the
    joint violation of the safety tables no larger); if none meets the bound, the safe
    candidate that loses the most phase. A UAV whose CRTO heading meets the bound keeps it,
    so runs where no UAV yields are returned unchanged.
    """
    from .. import regroup as rg
    from .. import safety as _safety
    from .base import HeadingSolution, build_problem

    p = np.asarray(positions, dtype=np.float64)
    e = np.asarray(estimate, dtype=np.float64)[..., :2]
    B, M, _ = p.shape
    active = np.ones((B, M), dtype=bool)
    roles = rg.context_roles(p, sol.headings, e, active, context)
    need = roles.yielding & (rg.excess(p, sol.headings, e, roles, context) > 0.0)
    runs = np.flatnonzero(need.any(axis=1))
    if runs.size == 0:
        return sol
    n = planner.n_headings or context.n_headings
    prob = build_problem(
        p[runs],
        np.asarray(headings, dtype=np.float64)[runs],
        e[runs],
        speed=context.speed,
        dt=context.dt,
        constraints=context.constraints,
        noise=context.noise,
        samples=context.samples,
        n_headings=n,
        criterion=planner.criterion,
        prior_info=None if planner.objective != "accumulated" or info is None else info[runs],
        variance_term=planner.variance_term,
        safety=planner.safety,
        cov=None if cov is None else cov[runs],
        forecast=None if forecast is None else forecast.rows(runs),
    )
    idx = np.array(sol.index[runs], dtype=np.int64)
    sub = rg.Roles(*(np.asarray(a)[runs] for a in vars(roles).values()))
    # x[r, c, j]: excess of UAV j flying its candidate c
    x_all = rg.excess(p[runs], prob.candidates.transpose(0, 2, 1), e[runs], sub, context)
    big = np.finfo(np.float64).max
    for j in range(M):
        sel = need[runs, j]
        if not sel.any():
            continue
        v0, _ = prob.evaluate(idx)
        trial = np.repeat(idx[:, None, :], n, axis=1)
        trial[:, :, j] = np.arange(n)
        v, f = prob.evaluate(trial)  # (R, n)
        x = x_all[:, :, j]
        safe = v <= v0[:, None]  # as safe as the current choice (which is among them)
        ok = safe & (x <= 0.0)
        best = np.argmin(np.where(ok, np.where(np.isfinite(f), f, big), np.inf), axis=1)
        least = np.argmin(np.where(safe, x, np.inf), axis=1)
        idx[:, j] = np.where(sel, np.where(ok.any(axis=1), best, least), idx[:, j])
    v, f = prob.evaluate(idx)
    index = np.array(sol.index, copy=True)
    index[runs] = idx
    heads = np.array(sol.headings, copy=True)
    heads[runs] = np.take_along_axis(prob.candidates, idx[..., None], axis=-1)[..., 0]
    value, viol = np.array(sol.value, copy=True), np.array(sol.violation, copy=True)
    value[runs], viol[runs] = f, v
    feasible = np.array(sol.feasible, copy=True)
    if planner.safety:
        feasible[runs] = prob.max_term(idx) <= _safety.SLACK_M
    else:
        feasible[runs] = v == 0.0
    return HeadingSolution(heads, index, value, viol, feasible, sol.solver, sol.n_evaluations)
