r"""The CRTO heading problem in tabulated form, shared by every solver (DESIGN section 6).

For ``B`` states, ``M`` UAVs and ``n`` candidate headings per UAV, UAV ``i`` flying candidate
``j`` reaches :math:`p_{ij} = p_i + v_0 T [\cos u_{ij}, \sin u_{ij}]` (eq. 38). Its
contribution to the information sums of DESIGN section 4 is additive,

.. math::
    C = C_0 + \sum_i c_{i s_i}, \quad X = X_0 + \sum_i d_{i s_i}\cos 2\phi_{i s_i}, \quad
    Y = Y_0 + \sum_i d_{i s_i}\sin 2\phi_{i s_i},

where :math:`s_i` is the chosen candidate of UAV ``i`` and :math:`(C_0, X_0, Y_0)` the prior
information (zero for the paper's instantaneous objective). The criterion (e.g.
:math:`\operatorname{tr} J^{-1} = 4C/(C^2 - X^2 - Y^2)`) depends on the joint choice only
through these sums. The constraint violation [m] splits into a unary term per UAV (range to
the estimate, eqs. 40-41) and a pairwise term per pair (anti-collision and comms, eqs. 42-43):

.. math:: V(s) = \sum_i \rho_{i s_i} + \sum_{i<k} \pi_{ik}(s_i, s_k).

Solvers order joint choices lexicographically by :math:`(V, f)`: the feasible set (V = 0) by
the criterion, and, when nothing is feasible, the least violation (ties by the criterion).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...core import fisher
from ...dynamics.constraints import Constraints
from ...dynamics.kinematics import advance, candidate_headings
from .. import safety as _safety

OBJECTIVES = ("instantaneous", "accumulated")
SOLVERS = ("exhaustive", "evolutionary", "fast")

#: criterion value used in place of ``inf`` when ranking (singular J is still worst)
_BIG = np.finfo(np.float64).max


@dataclass(frozen=True)
class HeadingSolution:
    """Result of :func:`~aoaswarm.planners.crto.optimize_headings`.

    Attributes
    ----------
    headings : ndarray, shape (B, M)
        Chosen next headings :math:`u(k+1)`, wrapped to :math:`(-\\pi, \\pi]`.
    index : ndarray of int, shape (B, M)
        Index of each chosen heading in its candidate set.
    value : ndarray, shape (B,)
        Criterion of the CRLB at the chosen next positions (``inf`` where J is singular).
    violation : ndarray, shape (B,)
        Total constraint violation [m] at the chosen next positions (0 = feasible).
    feasible : ndarray of bool, shape (B,)
        ``violation == 0``.
    solver : str
        Solver that produced it.
    n_evaluations : int
        Joint candidates (or single-UAV moves, for ``fast``) evaluated per state.
    """

    headings: np.ndarray
    index: np.ndarray
    value: np.ndarray
    violation: np.ndarray
    feasible: np.ndarray
    solver: str
    n_evaluations: int


@dataclass(frozen=True)
class HeadingProblem:
    """Tabulated heading problem for ``B`` states (see the module docstring).

    Attributes
    ----------
    candidates : ndarray, shape (B, M, n)
        Candidate next headings [rad].
    c, x, y : ndarray, shape (B, M, n)
        Per-UAV, per-candidate contributions :math:`c`, :math:`d\\cos 2\\phi`,
        :math:`d\\sin 2\\phi` to the sums.
    prior : ndarray, shape (B, 3)
        :math:`(C_0, X_0, Y_0)` of the prior information.
    unary : ndarray, shape (B, M, n)
        Range violation [m] of each candidate.
    pair : ndarray, shape (B, M, M, n, n)
        ``pair[b, i, k, s, t]``: collision + comms violation [m] of UAV ``i`` at candidate ``s``
        with UAV ``k`` at candidate ``t`` (symmetric, zero diagonal blocks).
    pair_active : ndarray of bool, shape (B, M, M)
        Whether any entry of ``pair[b, i, k]`` is non-zero.
    criterion : str
    """

    candidates: np.ndarray
    c: np.ndarray
    x: np.ndarray
    y: np.ndarray
    prior: np.ndarray
    unary: np.ndarray
    pair: np.ndarray
    pair_active: np.ndarray
    criterion: str

    @property
    def shape(self) -> tuple[int, int, int]:
        """``(B, M, n)``."""
        return self.c.shape

    def sums(self, index: np.ndarray):
        """Sums ``(C, X, Y)`` of joint choices ``index`` of shape ``(B, ..., M)``."""
        B, M, _ = self.c.shape
        extra = index.ndim - 2
        b = np.arange(B).reshape((B,) + (1,) * (extra + 1))
        m = np.arange(M)
        out = []
        for t, p in ((self.c, 0), (self.x, 1), (self.y, 2)):
            s = t[b, m, index].sum(axis=-1)
            out.append(s + self.prior[:, p].reshape((B,) + (1,) * extra))
        return out

    def violation(self, index: np.ndarray) -> np.ndarray:
        """Total violation [m] of joint choices ``index`` of shape ``(B, ..., M)``."""
        B, M, _ = self.c.shape
        extra = index.ndim - 2
        b = np.arange(B).reshape((B,) + (1,) * (extra + 1))
        v = self.unary[b, np.arange(M), index].sum(axis=-1)
        bb = b[..., 0]
        for i in range(M - 1):
            for k in range(i + 1, M):
                if self.pair_active[:, i, k].any():
                    v = v + self.pair[bb, i, k, index[..., i], index[..., k]]
        return v

    def max_term(self, index: np.ndarray) -> np.ndarray:
        """Largest single violation term [m] (one UAV or one pair) of joint choices ``(B, M)``."""
        B, M, _ = self.c.shape
        b = np.arange(B)
        out = self.unary[b[:, None], np.arange(M), index].max(axis=-1)
        for i in range(M - 1):
            for k in range(i + 1, M):
                if self.pair_active[:, i, k].any():
                    out = np.maximum(out, self.pair[b, i, k, index[:, i], index[:, k]])
        return out

    def evaluate(self, index: np.ndarray):
        """``(violation, value)`` of joint choices ``index`` of shape ``(B, ..., M)``."""
        return self.violation(index), fisher.criterion_from_sums(*self.sums(index), self.criterion)


def candidate_information(flat, e, noise, samples, variance_term, on_top, shape, prior_info):
    """Each candidate's Fisher coefficients and the prior's, as :class:`HeadingProblem` holds them.

    ``flat`` (B, M n, 2) candidate positions, ``e`` (B, 2) the estimate. Returns ``c, x, y``
    of shape ``shape`` (B, M, n), the trace coefficient and the double-angle terms
    d cos(2 theta), d sin(2 theta) of :func:`aoaswarm.core.fisher.coefficients` (zero for a
    candidate ``on_top`` of the estimate), and ``prior`` (B, 3) = (J0_xx + J0_yy,
    J0_xx - J0_yy, J0_xy + J0_yx) of ``prior_info`` (zeros without one).
    """
    _, _, c, d, cos2, sin2 = fisher.coefficients(
        flat, e, noise, samples=samples, variance_term=variance_term, check=False
    )
    x, y = d * cos2, d * sin2
    if on_top.any():
        c, x, y = (np.where(on_top, 0.0, t) for t in (c, x, y))
    c, x, y = (t.reshape(shape) for t in (c, x, y))
    return c, x, y, prior_sums(prior_info, shape[0])


def prior_sums(prior_info, B: int) -> np.ndarray:
    """``(B, 3)`` = (J0_xx + J0_yy, J0_xx - J0_yy, J0_xy + J0_yx) of ``prior_info``
    ``(B, 2, 2)`` (zeros without one)."""
    prior = np.zeros((B, 3))
    if prior_info is not None:
        J0 = np.asarray(prior_info, dtype=np.float64)
        prior[:, 0] = J0[:, 0, 0] + J0[:, 1, 1]
        prior[:, 1] = J0[:, 0, 0] - J0[:, 1, 1]
        prior[:, 2] = J0[:, 0, 1] + J0[:, 1, 0]
    return prior


def build_problem(
    positions,
    headings,
    estimate,
    *,
    speed: float,
    dt: float,
    constraints: Constraints,
    noise,
    samples: int,
    n_headings: int,
    criterion: str,
    prior_info=None,
    variance_term: bool = True,
    safety: bool = False,
    cov=None,
    forecast=None,
) -> HeadingProblem:
    """Tabulate the heading problem (inputs already validated; shapes in the module doc).

    With ``safety`` the violation tables are those of each candidate's fallback
    (:func:`aoaswarm.planners.safety.fallback_tables`, against the estimate widened by
    ``cov`` and the wind ``forecast``): a joint choice is feasible only if every UAV and
    every pair keeps a safe fallback.
    """
    p = np.asarray(positions, dtype=np.float64)
    e = np.asarray(estimate, dtype=np.float64)
    B, M, _ = p.shape
    cand = candidate_headings(headings, u_max=constraints.u_max, n_headings=n_headings)
    nxt = advance(p[:, :, None, :], cand, speed=speed, dt=dt)  # (B, M, n, 2)
    flat = nxt.reshape(B, M * n_headings, 2)
    diff = flat - e[:, None, :]
    r2 = diff[..., 0] ** 2 + diff[..., 1] ** 2
    on_top = r2 == 0.0
    if on_top.any():
        # a candidate exactly on the estimate: bearing undefined; give it no information
        flat = np.where(on_top[..., None], flat + 1.0, flat)
    c, x, y, prior = candidate_information(
        flat, e, noise, samples, variance_term, on_top, (B, M, n_headings), prior_info
    )
    if safety:
        offsets = candidate_headings(np.zeros(1), u_max=constraints.u_max, n_headings=n_headings)
        tab = _safety.fallback_tables(
            p,
            cand,
            offsets[0],
            e,
            speed=speed,
            dt=dt,
            constraints=_safety.with_slack(constraints),
            cov=cov,
            forecast=forecast,
        )
        pair = np.zeros((B, M, M, n_headings, n_headings))
        if tab.I.size:
            pair[:, tab.I, tab.K] = tab.pair
            pair[:, tab.K, tab.I] = tab.pair.transpose(0, 1, 3, 2)
        active = pair.reshape(B, M, M, -1).max(axis=-1) > 0.0
        return HeadingProblem(cand, c, x, y, prior, tab.unary, pair, active, criterion)
    r = np.sqrt(r2).reshape(B, M, n_headings)
    unary = np.maximum(constraints.r_low - r, 0.0) + np.maximum(r - constraints.r_high, 0.0)
    # pair[b, i, k, s, t] = violation of UAV i at candidate s with UAV k at candidate t.
    # A pair's distance changes by at most 2 v0 T in one step, so pairs that stay within
    # [c_low, c_high] for every candidate are skipped (their table is zero).
    pair = np.zeros((B, M, M, n_headings, n_headings))
    I, K = np.triu_indices(M, k=1)
    dv = p[:, I] - p[:, K]
    now = np.sqrt(dv[..., 0] ** 2 + dv[..., 1] ** 2)  # (B, P)
    reach = 2.0 * speed * dt
    maybe = ((now - reach) < constraints.c_low) | ((now + reach) > constraints.c_high)
    sel = np.nonzero(maybe.any(axis=0))[0]
    if sel.size:
        I, K = I[sel], K[sel]
        px, py = nxt[..., 0], nxt[..., 1]  # (B, M, n)
        dx = px[:, I, :, None] - px[:, K, None, :]
        dy = py[:, I, :, None] - py[:, K, None, :]
        dist = np.sqrt(dx * dx + dy * dy)  # (B, P', n, n)
        v = np.maximum(constraints.c_low - dist, 0.0) + np.maximum(dist - constraints.c_high, 0.0)
        pair[:, I, K] = v
        pair[:, K, I] = v.transpose(0, 1, 3, 2)
    active = pair.reshape(B, M, M, -1).max(axis=-1) > 0.0
    return HeadingProblem(cand, c, x, y, prior, unary, pair, active, criterion)


def criterion_of_sums(C, X, Y, criterion: str) -> np.ndarray:
    """:func:`~aoaswarm.core.fisher.criterion_from_sums` for finite sums (solver hot path).

    Same values (``inf`` where singular) with fewer array passes; inputs are not checked.
    """
    R2 = X * X + Y * Y
    det4 = C * C - R2
    sing = det4 <= fisher.SINGULAR_RTOL * (C * C)
    safe = np.where(sing, 1.0, det4)
    if criterion == "trace":
        out = 4.0 * C / safe
    elif criterion == "det":
        out = 4.0 / safe
    else:
        out = 2.0 * (C + np.sqrt(np.where(sing, 0.0, R2))) / safe
    out[sing] = np.inf
    return out


def rank_key(violation: np.ndarray, value: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Keys for lexicographic ordering by (violation, value); ``inf`` values made finite."""
    return violation, np.where(np.isfinite(value), value, _BIG)


def lex_argmin(violation: np.ndarray, value: np.ndarray, axis: int = -1) -> np.ndarray:
    """Index of the lexicographic minimum of ``(violation, value)`` along ``axis``.

    Ties in both keys go to the lowest index, so the result is deterministic.
    """
    v, f = rank_key(violation, value)
    vmin = v.min(axis=axis, keepdims=True)
    key = np.where(v == vmin, f, np.inf)
    return np.argmin(key, axis=axis)


def lex_better(v_new, f_new, v_old, f_old) -> np.ndarray:
    """Elementwise: is ``(v_new, f_new)`` strictly lexicographically smaller?"""
    v_new, f_new = rank_key(v_new, f_new)
    v_old, f_old = rank_key(v_old, f_old)
    return (v_new < v_old) | ((v_new == v_old) & (f_new < f_old))
