r"""Straight-line baseline (paper Fig. 12c): fly toward the estimate, circle at :math:`R_l`.

Each UAV turns toward the current emitter estimate :math:`\hat x_t` as fast as the turn
limit allows, :math:`u_i(k+1) = u_i(k) + \mathrm{clip}(\mathrm{wrap}_\pi(\beta_i - u_i(k)),
-u_{max}, u_{max})` with :math:`\beta_i` the bearing of :math:`\hat x_t` from UAV :math:`i`.
Among the candidates (that heading and the grid :math:`u_i(k) + \mathrm{linspace}(-u_{max},
u_{max}, n)`) it takes the one of least constraint violation at the next position, ties going
to the heading closest to :math:`\beta_i`. Far from the estimate the first candidate is
feasible, so the UAV flies straight at it; at :math:`R_l` heading in would violate eq. 41,
so the UAV takes the feasible heading nearest to the estimate's bearing and circles.

UAVs decide in index order; UAV ``i`` counts the collision / comms violation (eqs. 42-43)
against the next positions already chosen by UAVs ``< i`` (a greedy sequential rule:
each pair is checked once, by its later UAV).

**Safety** (option ``safety``, default on; :mod:`aoaswarm.planners.safety`). The violation
is that of each candidate's fallback (orbit in calm air, outbound in wind) against the
estimate widened by its covariance margin: UAV ``i`` checks its range and its pairs with
the fallbacks of the headings UAVs ``< i`` chose and with the *continuation* of the
fallbacks UAVs ``> i`` committed to at the previous decision (turning on in the direction
of their last fallback). That continuation was checked against UAV ``i``'s own continuation
one step earlier, so each UAV keeps a safe move (recursive feasibility). The direct
heading wins when it is safe; otherwise the safe candidate nearest the estimate's bearing;
least violation only when none is safe (flagged in :attr:`StraightLinePlanner.last_unsafe`),
the pairs' first (their positions are known exactly), then the range's (against the widened
estimate, which early on is mostly margin): summed, a range margin of a poor estimate
outweighed a collision (measured: paper-2uav, ML on mean bearings, 40 runs, seed 0: a pair
below c_l in 16 steps; 0 with pairs first).
"""

from __future__ import annotations

import numpy as np

from ..core.angles import wrap_pi
from ..dynamics.kinematics import candidate_headings
from ..errors import InputError
from . import safety as _safety
from .base import Planner, PlanningContext, SwarmView, parse_flag

#: violations within this many metres are treated as equal (ties go to the bearing)
_TIE_M = 1e-9


class StraightLinePlanner(Planner):
    """Turn toward the estimate at the turn limit; least-violation candidate near ``R_l``.

    Parameters
    ----------
    n_headings : int, optional
        Grid candidates per UAV besides the direct heading (default ``context.n_headings``).
    safety : bool
        Keep a safe fallback (module docstring; default True). ``False``: one-step
        feasibility (the negative control).
    """

    name = "straight"
    centralized = False

    def __init__(self, *, n_headings=None, safety=True):
        if n_headings is not None:
            n_headings = int(n_headings)
            if n_headings < 1:
                raise InputError(f"`n_headings` must be >= 1, got {n_headings}")
        self.n_headings = n_headings
        self.safety = parse_flag("safety", safety)
        self._wind = _safety.WindPredictor()
        self._dir: np.ndarray | None = None
        #: (B,) bool of the last decision: some UAV had no candidate with a safe fallback
        self.last_unsafe: np.ndarray | None = None

    def reset(self, *, batch: int, n_uavs: int, context: PlanningContext) -> None:
        self._wind.reset(context, batch, n_uavs)
        self._dir = None
        self.last_unsafe = None

    def plan(self, view: SwarmView, context: PlanningContext, rng=None) -> np.ndarray:
        """Next headings ``(B, M)``; uses each UAV's own position and estimate when given.

        With ``view.local_estimates`` set, UAV ``i`` steers by its own ``local_estimates[:,
        i]``; otherwise by the shared ``view.estimate``. Positions are ``view.positions``.
        """
        c = context.constraints
        u = np.asarray(view.headings, dtype=np.float64)
        B, M = u.shape
        if view.local_estimates is not None:
            est = np.asarray(view.local_estimates, dtype=np.float64)[..., :2]
        else:
            est = np.broadcast_to(np.asarray(view.estimate)[:, None, :2], (B, M, 2))
        pos = np.asarray(view.positions, dtype=np.float64)
        step = context.speed * context.dt
        d = est - pos
        beta = np.arctan2(d[..., 1], d[..., 0])
        delta = wrap_pi(beta - u)  # turn needed to face the estimate
        direct = wrap_pi(u + np.clip(delta, -c.u_max, c.u_max))
        n = self.n_headings or context.n_headings
        if self.safety:
            return self._plan_safe(view, context, pos, u, est, beta, delta, direct, n)
        out = np.empty((B, M))
        chosen = np.empty((B, M, 2))
        for i in range(M):
            nxt = pos[:, i] + step * np.stack([np.cos(direct[:, i]), np.sin(direct[:, i])], -1)
            v = _range_viol(nxt, est[:, i], c) + _pair_viol(nxt[:, None], chosen[:, :i], c)[:, 0]
            out[:, i] = direct[:, i]
            chosen[:, i] = nxt
            bad = np.flatnonzero(v > 0.0)
            if bad.size:
                # the direct heading is the reachable one nearest the bearing: it wins every tie,
                # so only rows where it violates a constraint need the whole candidate set
                h, p = self._least_violation(
                    u[bad, i],
                    beta[bad, i],
                    direct[bad, i],
                    pos[bad, i],
                    est[bad, i],
                    chosen[bad, :i],
                    n,
                    step,
                    c,
                )
                out[bad, i], chosen[bad, i] = h, p
        return out

    def _plan_safe(self, view, context, pos, u, est, beta, delta, direct, n):
        """Sequential choice on the fallback tables (module docstring)."""
        c = context.constraints
        B, M = u.shape
        cov = _safety.covariance_from_info(view.info)
        fc = self._wind(pos, u, view.step, context)
        cs = _safety.with_slack(c)
        kw = dict(speed=context.speed, dt=context.dt, constraints=cs, cov=cov, forecast=fc)
        kw["grid_step"] = 2.0 * c.u_max / (n - 1) if n > 1 else None
        if self._dir is None or self._dir.shape != (B, M):
            self._dir = _safety.fallback_directions(pos, u[..., None], np.zeros(1), est, c.u_max)[
                ..., 0
            ]
        # fixed choices: the continuation of each UAV's fallback until it chooses (calm: the
        # extreme turn of its orbit; wind: the outbound fallback's next turn, on the grid)
        fixed_off = self._dir * c.u_max
        if fc is not None:
            fixed_off = _safety.outbound_turn(pos, u, est, c.u_max, kw["grid_step"])
        fixed_u = wrap_pi(u + fixed_off)
        grid_off = np.linspace(-c.u_max, c.u_max, n) if n > 1 else np.zeros(1)
        out = np.empty((B, M))
        unsafe = np.zeros(B, dtype=bool)
        for i in range(M):
            cand = np.concatenate([direct[:, i, None], wrap_pi(u[:, i, None] + grid_off)], -1)
            off = np.concatenate(
                [delta[:, i, None].clip(-c.u_max, c.u_max), np.broadcast_to(grid_off, (B, n))], -1
            )
            sl = slice(i, i + 1)
            kw_i = dict(kw, forecast=None if fc is None else fc.uavs(sl))
            fa = _safety.fallbacks(pos[:, sl], cand[:, None], off[:, None], est[:, sl], **kw_i)
            v = fa.unary[:, 0]
            worst = v
            pair = np.zeros_like(v)
            others = np.array([j for j in range(M) if j != i], dtype=np.int64)
            if others.size:
                fb = _safety.fallbacks(pos, fixed_u[..., None], fixed_off[..., None], est, **kw)
                pv = _safety.pair_table(fa, np.zeros_like(others), fb, others, cs)[..., 0]
                pair = pv.sum(axis=1)
                worst = np.maximum(worst, pv.max(axis=1))
            miss = np.abs(wrap_pi(cand - beta[:, i, None]))
            # least pair violation first (known positions), then range (against the widened
            # estimate), then the bearing
            ok = pair <= pair.min(axis=-1, keepdims=True) + _TIE_M
            v = np.where(ok, v, np.inf)
            ok &= v <= v.min(axis=-1, keepdims=True) + _TIE_M
            k = np.argmin(np.where(ok, miss, np.inf), axis=-1)
            rows = np.arange(B)
            unsafe |= worst[rows, k] > _safety.SLACK_M
            out[:, i] = wrap_pi(cand[rows, k])
            fixed_u[:, i] = out[:, i]
            fixed_off[:, i] = off[rows, k]
            self._dir[:, i] = _safety.fallback_directions(
                pos[:, sl], out[:, i, None, None], fixed_off[:, i, None, None], est[:, sl], c.u_max
            )[:, 0, 0]
        self.last_unsafe = unsafe
        return out

    @staticmethod
    def _least_violation(u, beta, direct, pos, est, others, n, step, c):
        """Least-violation candidate (ties: nearest the estimate's bearing), rows ``(R,)``."""
        grid = candidate_headings(u, u_max=c.u_max, n_headings=n)  # (R, n)
        cand = np.concatenate([direct[:, None], grid], axis=-1)  # (R, n+1)
        miss = np.abs(wrap_pi(cand - beta[:, None]))
        nxt = np.empty((*cand.shape, 2))
        nxt[..., 0] = pos[:, None, 0] + step * np.cos(cand)
        nxt[..., 1] = pos[:, None, 1] + step * np.sin(cand)
        v = _range_viol(nxt, est[:, None], c) + _pair_viol(nxt, others, c)
        best = v.min(axis=-1, keepdims=True)
        k = np.argmin(np.where(v <= best + _TIE_M, miss, np.inf), axis=-1)
        rows = np.arange(cand.shape[0])
        return wrap_pi(cand[rows, k]), nxt[rows, k]


def _range_viol(p, est, c):
    """Range violation of points ``(..., 2)`` against estimates broadcastable to them."""
    d = p - est
    r = np.sqrt(d[..., 0] ** 2 + d[..., 1] ** 2)
    return np.maximum(c.r_low - r, 0.0) + np.maximum(r - c.r_high, 0.0)


def _pair_viol(p, others, c):
    """Collision + comms violation of points ``(R, K, 2)`` against ``others`` ``(R, J, 2)``."""
    if others.shape[1] == 0:
        return np.zeros(p.shape[:-1])
    d = p[:, :, None, :] - others[:, None, :, :]
    dist = np.sqrt(d[..., 0] ** 2 + d[..., 1] ** 2)
    return (np.maximum(c.c_low - dist, 0.0) + np.maximum(dist - c.c_high, 0.0)).sum(-1)
