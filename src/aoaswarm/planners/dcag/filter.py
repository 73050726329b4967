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

On top of this one-step filter the safe planner (option ``safety``) keeps every agent a
fallback of :mod:`aoaswarm.planners.safety` that holds for all later steps, jointly with the
other agents' fallbacks, by the priority protocol of :mod:`.protocol`.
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
