r"""DCAG safety filter: each agent makes its proposed heading locally feasible.

**Safety filter** (per agent, local). The network's next heading :math:`\hat u_a`, already
within the turn limit, is kept if agent ``a`` predicts it feasible; otherwise the agent flies
the candidate :math:`u_a(k) + \mathrm{linspace}(-u_{max}, u_{max}, n)` of least predicted
violation, and among equally good ones the closest to :math:`\hat u_a`. The prediction uses
only agent ``a``'s view: its own next position for the candidate, the range constraint to
its own estimate (eqs. 40-41), and each other UAV's next position extrapolated along its
last known heading, with the anti-collision distance widened by
:math:`2 v_0 T \sin(u_{max}/2)` (how far that UAV can deviate from the extrapolation by
turning) and the comms distance narrowed by the same margin (eqs. 42-43).

The filter (numpy) is the reference of the compiled decoding kernel
(:func:`aoaswarm.planners.dcag._kernels.decide`, parameters from :func:`safety_params`).

**Fallback filter** (per agent, local; :func:`fallback_filter`): on top of the one-step
filter, the safe planner (option ``safety``) keeps each agent a fallback of
:mod:`aoaswarm.planners.safety` that holds for all later steps, checked against what the
agent knows of the others.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from ...core._validate import positive_int
from ...core.angles import wrap_pi
from ...dynamics.kinematics import candidate_headings
from ..base import PlanningContext


@lru_cache(maxsize=64)
def _offdiag(m: int) -> np.ndarray:
    mask = ~np.eye(m, dtype=bool)
    mask.flags.writeable = False
    return mask


@lru_cache(maxsize=64)
def _bounds(m: int, r_low: float, r_high: float, lo: float, hi: float):
    """Centre and half-width ``(M, M)`` of the feasible distances: the range to the own
    estimate on the diagonal, the widened anti-collision / narrowed comms band elsewhere."""
    hi = max(hi, lo)
    center = np.full((m, m), 0.5 * (lo + hi))
    half = np.full((m, m), 0.5 * (hi - lo))
    np.fill_diagonal(center, 0.5 * (r_low + r_high))
    np.fill_diagonal(half, 0.5 * (r_high - r_low))
    center.flags.writeable = half.flags.writeable = False
    return center, half


def _as_complex(points) -> np.ndarray:
    """``(..., 2)`` float64 points as complex ``x + iy`` ``(...)``, a view if possible."""
    return np.ascontiguousarray(points, dtype=np.float64).view(np.complex128)[..., 0]


def _cis(angle: np.ndarray) -> np.ndarray:
    """``cos + i sin`` of a float64 array (see :func:`aoaswarm.planners.dcag.features.cis`)."""
    out = np.empty(angle.shape, dtype=np.complex128)
    np.cos(angle, out=out.real)
    np.sin(angle, out=out.imag)
    return out


def _violation(nxt, zest, zq, c, margin, mask):
    """Predicted violation [m] of own next positions ``nxt`` ``(K, A, n)`` (complex).

    ``zest`` ``(K, A, 1)``: own estimates; ``zq`` ``(K, A, M, 1)``: extrapolated UAVs;
    ``mask`` (broadcastable to ``(K, A, M, 1)``): false for the agent itself.
    """
    r = np.abs(nxt - zest)
    v = np.maximum(c.r_low - r, 0.0) + np.maximum(r - c.r_high, 0.0)
    if zq.shape[2] > 1:
        dist = np.abs(nxt[:, :, None, :] - zq)
        lo, hi = c.c_low + margin, max(c.c_high - margin, c.c_low + margin)
        pv = np.maximum(lo - dist, 0.0) + np.maximum(dist - hi, 0.0)
        v = v + (pv * mask).sum(axis=2)
    return v


def safety_params(context: PlanningContext) -> tuple[np.ndarray, np.ndarray]:
    """The filter's constants for the compiled kernel :func:`._kernels.decide`.

    ``sprm = [v0 T, lo, hi, (lo + hi) / 2, (hi - lo) / 2, (R_l + R_h) / 2, (R_h - R_l) / 2,
    R_l, R_h]`` (``lo``/``hi``: the widened anti-collision / narrowed comms distances, as in
    :func:`safety_filter`) and the candidate turns ``cand_off (n,)``.
    """
    c = context.constraints
    step = context.speed * context.dt
    margin = 2.0 * step * math.sin(0.5 * c.u_max)
    lo = c.c_low + margin
    hi = max(c.c_high - margin, lo)
    sprm = [step, lo, hi, 0.5 * (lo + hi), 0.5 * (hi - lo)]
    sprm += [0.5 * (c.r_low + c.r_high), 0.5 * (c.r_high - c.r_low), c.r_low, c.r_high]
    n = positive_int("n_headings", context.n_headings)
    off = np.linspace(-c.u_max, c.u_max, n) if n > 1 else np.zeros(1)  # = candidate_headings
    return np.array(sprm, dtype=np.float64), np.ascontiguousarray(off, dtype=np.float64)


def safety_filter(
    headings,
    local_positions,
    local_headings,
    local_estimates,
    context: PlanningContext,
    *,
    cis_headings=None,
) -> np.ndarray:
    """Make each agent's proposed heading locally feasible (see the module docstring).

    Parameters
    ----------
    headings : ndarray, shape (B, M)
        Proposed next headings (within the turn limit).
    local_positions : ndarray, shape (B, M, M, 2)
    local_headings : ndarray, shape (B, M, M)
    local_estimates : ndarray, shape (B, M, 2)
    context : PlanningContext
    cis_headings : ndarray, shape (B, M, M), optional
        ``cis(local_headings)`` (complex) if already computed.

    Returns
    -------
    ndarray, shape (B, M)

    Notes
    -----
    The proposals are checked first (one evaluation per agent); the candidate set is
    evaluated only for the agents whose proposal is predicted infeasible.
    """
    c = context.constraints
    zp = _as_complex(local_positions)  # (B, M, M)
    lh = np.ascontiguousarray(local_headings, dtype=np.float64)
    zest = _as_complex(local_estimates)  # (B, M)
    u = np.asarray(headings, dtype=np.float64)
    b, m = u.shape
    step = context.speed * context.dt
    margin = 2.0 * step * math.sin(0.5 * c.u_max)
    center, half = _bounds(m, c.r_low, c.r_high, c.c_low + margin, c.c_high - margin)
    own = zp.reshape(b, m * m)[:, :: m + 1]  # (B, M): the agents' own positions
    # zq[:, a, j]: agent a's extrapolation of UAV j; its diagonal is set to agent a's own
    # estimate, so that one distance array checks the range (diagonal) and the pair
    # (off-diagonal) constraints of the proposals together
    if cis_headings is None:
        cis_headings = _cis(lh)
    zq = cis_headings.reshape(b, m * m) * step
    zq += zp.reshape(b, m * m)
    zq[:, :: m + 1] = zest
    zq = zq.reshape(b, m, m)
    nxt = _cis(u)
    nxt *= step
    nxt += own
    dist = np.abs(nxt[:, :, None] - zq)
    dist -= center
    hit = np.abs(dist, out=dist) > half
    if not hit.any():
        return u
    bad = hit.any(axis=-1)
    offdiag = _offdiag(m)
    zest, zq = zest[..., None], zq[..., None]
    bi, ai = np.nonzero(bad)
    cur = lh[bi, ai, ai]
    cand = candidate_headings(cur, u_max=c.u_max, n_headings=context.n_headings)  # (K, n)
    nxt = own[bi, ai][:, None, None] + step * _cis(cand)[:, None, :]
    mask = offdiag[ai][:, None, :, None]
    v = _violation(nxt, zest[bi, ai][:, None], zq[bi, ai][:, None], c, margin, mask)[:, 0]
    best = v.min(axis=-1, keepdims=True)
    closeness = np.abs(wrap_pi(cand - u[bi, ai][:, None]))
    score = np.where(v <= best + 1e-9, closeness, np.inf)
    out = u.copy()
    out[bi, ai] = cand[np.arange(cand.shape[0]), np.argmin(score, axis=-1)]
    return out


# -- the fallback filter (planners.safety) ------------------------------------------------
def fallback_filter(
    headings,
    local_positions,
    local_headings,
    local_estimates,
    context: PlanningContext,
    *,
    cov=None,
    forecast=None,
    directions=None,
):
    r"""Keep each agent a safe fallback (:mod:`aoaswarm.planners.safety`), locally.

    Agent ``a`` checks the proposal and the candidates :math:`u_a(k) + \mathrm{linspace}(
    -u_{max}, u_{max}, n)` with its own fallback (orbit in calm air, outbound in wind)
    against its own estimate widened by the covariance margin, and against what it knows of
    every other UAV ``j``: ``j``'s last known position and heading, flying on the
    continuation of its own fallback (turning at :math:`u_{max}` in the direction
    ``directions[:, a, j]`` of ``j``'s last observed turn; straight on in wind), with the
    anti-collision distance widened and the comms distance narrowed by
    :math:`2 v_0 T \sin(u_{max}/2)` (how far ``j``'s next position can deviate from that
    extrapolation by turning, as in :func:`safety_filter`). No agent uses another's private
    state. The proposal is kept when safe; otherwise the safe candidate closest to it;
    the least violation only when none is safe.

    The planner passes a forecast in calm air too (zero drift and gusts), so DCAG agents use
    the outbound fallback there as well: an agent does not know which way a neighbour will
    turn, and a neighbour flying out along its radial is predicted far better than its
    orbit, whose side depends on that unknown turn. Measured (paper-3uav calm, 20 runs x
    150 steps, violating run-steps): one-step filter only 16.8 %, orbit fallback 4.2 %
    (worst pair 6 m), outbound 2.9 % (worst pair 189 m); paper-2uav and paper-3uav-wind
    0.00 %. The rest are decentralized conflicts: two agents that each deviate from the
    continuation the other assumed (BENCHMARKS.md, "safe planners").

    Returns
    -------
    headings : ndarray, shape (B, M)
    unsafe : ndarray of bool, shape (B,)
        Some agent found no candidate with a safe fallback (beyond
        :data:`~aoaswarm.planners.safety.SLACK_M`).
    """
    from .. import safety as S

    c = context.constraints
    lp = np.asarray(local_positions, dtype=np.float64)
    lh = np.asarray(local_headings, dtype=np.float64)
    le = np.asarray(local_estimates, dtype=np.float64)[..., :2]
    u = np.asarray(headings, dtype=np.float64)
    B, M = u.shape
    a_idx = np.arange(M)
    own = lp[:, a_idx, a_idx]  # (B, M, 2)
    cur = lh[:, a_idx, a_idx]  # (B, M)
    n = positive_int("n_headings", context.n_headings)
    grid = np.linspace(-c.u_max, c.u_max, n) if n > 1 else np.zeros(1)
    prop_off = np.clip(wrap_pi(u - cur), -c.u_max, c.u_max)
    cand = np.concatenate([wrap_pi(cur + prop_off)[..., None], wrap_pi(cur[..., None] + grid)], -1)
    off = np.concatenate([prop_off[..., None], np.broadcast_to(grid, (B, M, n))], -1)
    cs = S.with_slack(c)
    step = context.speed * context.dt
    kw = dict(speed=context.speed, dt=context.dt, cov=cov, forecast=forecast)
    kw["grid_step"] = 2.0 * c.u_max / (n - 1) if n > 1 else None
    fa = S.fallbacks(own, cand, off, le, constraints=cs, **kw)
    v = fa.unary
    worst = v
    if M > 1:
        # what agent a knows of UAV j: flattened to B x (M*M) UAVs, estimate = a's own
        if directions is None:
            directions = np.ones((B, M, M))
        known_fc = None
        if forecast is not None:  # j's drift as predicted by a
            known_fc = S.WindForecast(
                np.repeat(forecast.drift, M, axis=1),
                forecast.gust_sigma,
                forecast.coefficient,
                forecast.corr_steps,
                np.repeat(forecast.drift_sigma, M, axis=1),
            )
            j_off = np.zeros((B, M, M))
        else:
            j_off = directions * c.u_max
        j_head = wrap_pi(lh + j_off)
        est_a = np.broadcast_to(le[:, :, None, :], (B, M, M, 2)).reshape(B, M * M, 2)
        fb = S.fallbacks(
            lp.reshape(B, M * M, 2),
            j_head.reshape(B, M * M, 1),
            j_off.reshape(B, M * M, 1),
            est_a,
            constraints=cs,
            **dict(kw, forecast=known_fc),
        )
        dev = 2.0 * step * math.sin(0.5 * c.u_max)
        cp = S.Constraints(
            u_max=c.u_max,
            r_low=c.r_low,
            r_high=c.r_high,
            c_low=cs.c_low + dev,
            c_high=max(cs.c_high - dev, cs.c_low + dev + 1.0),
        )
        ia, ja = np.nonzero(~np.eye(M, dtype=bool))
        pv = S.pair_table(fa, ia, fb, ia * M + ja, cp)[..., 0]  # (B, M(M-1), n+1)
        pv = pv.reshape(B, M, M - 1, n + 1)
        v = v + pv.sum(axis=2)
        worst = np.maximum(worst, pv.max(axis=2))
    miss = np.abs(wrap_pi(cand - u[..., None]))
    best = v.min(axis=-1, keepdims=True)
    k = np.argmin(np.where(v <= best + 1e-9, miss, np.inf), axis=-1)
    pick = np.take_along_axis(cand, k[..., None], -1)[..., 0]
    bad = np.take_along_axis(worst, k[..., None], -1)[..., 0] > S.SLACK_M
    return pick, bad.any(axis=-1)
