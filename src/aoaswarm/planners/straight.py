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
"""

from __future__ import annotations

import numpy as np

from ..core.angles import wrap_pi
from ..dynamics.kinematics import candidate_headings
from ..errors import InputError
from .base import Planner, PlanningContext, SwarmView

#: violations within this many metres are treated as equal (ties go to the bearing)
_TIE_M = 1e-9


class StraightLinePlanner(Planner):
    """Turn toward the estimate at the turn limit; least-violation candidate near ``R_l``.

    Parameters
    ----------
    n_headings : int, optional
        Grid candidates per UAV besides the direct heading (default ``context.n_headings``).
    """

    name = "straight"
    centralized = False

    def __init__(self, *, n_headings=None):
        if n_headings is not None:
            n_headings = int(n_headings)
            if n_headings < 1:
                raise InputError(f"`n_headings` must be >= 1, got {n_headings}")
        self.n_headings = n_headings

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
