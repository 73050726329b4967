r"""Compiled (numba) priority protocol of :mod:`.protocol` for calm air (the orbit fallback).

:func:`priority_orbit` computes, run by run and agent by agent, what
:func:`.protocol.priority_filter` computes with numpy (the reference) when ``forecast`` is
None: the candidates ``[proposal, grid...]``, each candidate's orbit (direction, centre,
phase: :func:`aoaswarm.planners.safety.fallbacks`), its range violation against the own
estimate widened by :func:`~aoaswarm.planners.safety.estimate_margin`, the continuations,
and the agents' decisions in priority order with the closed-form pair check of
:func:`~aoaswarm.planners.safety.pair_table`. The formulas are those of the reference,
operation for operation, with ``math`` instead of numpy's SIMD routines: values agree to a
few ulp, so the decisions are the same except at exact ties of the 1e-9 m tolerance (none
in the states of the tests). The outbound fallback (wind) stays on the numpy reference.

:func:`priority_orbit` sets up and checks an agent's candidates in the order of their
distance to the proposal and stops at the first safe one (its docstring proves that this is
the choice of checking every candidate); :func:`priority_orbit_full` checks them all (its
reference, kept for the tests). One run of M = 8: 35 us -> 5 us CPU (BENCHMARKS.md, dcag).

Everything the kernel calls is in this module: numba's disk cache does not notice a change
in another module that a cached function calls.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from ._kernels import wrap_pi as _wrap_pi  # bit for bit core.angles.wrap_pi

#: layout of ``prm``
PRM = ("u_max", "step", "rho", "r_low", "r_high", "c_low", "c_high", "k_sigma", "cap", "slack")


@numba.njit(cache=True, error_model="numpy")
def _covariance(cov, has_cov, info, b, P):
    """Run ``b``'s covariance into ``P (4,)``: ``cov[b]``, or (``has_cov`` false) the inverse
    of ``info[b]`` as :func:`aoaswarm.planners.safety.covariance_from_info` (NaN where
    singular or not finite)."""
    if has_cov:
        P[0], P[1], P[2], P[3] = cov[b, 0, 0], cov[b, 0, 1], cov[b, 1, 0], cov[b, 1, 1]
        return
    j00, j01, j10, j11 = info[b, 0, 0], info[b, 0, 1], info[b, 1, 0], info[b, 1, 1]
    det = j00 * j11 - j01 * j10
    fin = math.isfinite(j00) and math.isfinite(j01) and math.isfinite(j10)
    if fin and math.isfinite(j11) and det > 0:
        P[0], P[1], P[2], P[3] = j11 / det, -j01 / det, -j10 / det, j00 / det
    else:
        P[0] = P[1] = P[2] = P[3] = np.nan


@numba.njit(cache=True, error_model="numpy")
def _sigma(P, use, lx, ly):
    r""":math:`\sqrt{\ell^T P \ell}` along one line of sight, as
    :func:`aoaswarm.planners.safety.estimate_margin` with ``k = 1`` (nan: not usable)."""
    if not use:
        return 0.0
    n = math.sqrt(lx * lx + ly * ly)
    if not n > 0.0:
        n = 1.0
    x, y = lx / n, ly / n
    var = P[0] * x * x + (P[1] + P[2]) * x * y + P[3] * y * y
    return math.sqrt(max(var, 0.0))


@numba.njit(cache=True, error_model="numpy")
def _margins(sig, bad, r_now, k, cap):
    """(toward R_l, toward R_h): :func:`aoaswarm.planners.safety.near_margin` of ``k sig``
    and the UAV's range ``r_now``, and ``min(k sig, cap)``; no usable covariance: both
    ``cap``."""
    s1 = 1.0 * sig
    if not math.isfinite(s1):
        s1 = np.inf
    ks = k * s1
    low = r_now if math.isinf(ks) else ks * r_now / (ks + r_now)
    m = k * sig
    high = min(m, cap) if math.isfinite(m) else cap
    if bad:
        low = cap
    return low, high


@numba.njit(cache=True, error_model="numpy")
def _nan_max(a, b):
    """``np.maximum``: nan if either is nan."""
    return a if (a >= b or math.isnan(a)) else b


@numba.njit(cache=True, error_model="numpy")
def _pair(cxa, cya, ta, sa, ca, cxb, cyb, tb, sb, cb, rho, cosh, c_low, c_high):
    """Orbit pair violation of :func:`aoaswarm.planners.safety.pair_table`."""
    cx = cxa - cxb
    cy = cya - cyb
    dist = math.sqrt(cx * cx + cy * cy)
    if ta == tb:
        amp = 2.0 * rho * abs(sa * cb - ca * sb)
        dmin = max(dist - amp, amp * cosh - dist)
        dmax = dist + amp
    else:
        proj = -(sa * cb + ca * sb) * cx + (ca * cb - sa * sb) * cy
        along = max(abs(proj) - 2.0 * rho, 0.0)
        dmin = math.sqrt(max(dist * dist - proj * proj, 0.0) + along * along)
        dmax = dist + 2.0 * rho
    return max(c_low - dmin, 0.0) + max(dmax - c_high, 0.0)


@numba.njit(inline="always", cache=True, error_model="numpy")
def _setup(a, c, h, off, px, py, ex, ey, r_now, u_max, step, rho, cosh, q_turn, q_phase,
           r_low, r_high, k_sig, cap, P, use_p, p_bad, turn, cx, cy, sh, ch, un):  # fmt: skip
    """Orbit of agent ``a``'s candidate ``c`` (heading ``h``, turn ``off``): its direction,
    centre, phase and range violation (:func:`aoaswarm.planners.safety.fallbacks`)."""
    dx, dy = ex - px, ey - py
    ck, sk = math.cos(h), math.sin(h)
    if abs(off) >= u_max * (1.0 - 1e-9):
        s = 1.0 if off > 0.0 else (-1.0 if off < 0.0 else 0.0)
    else:
        s = -1.0 if ck * dy - sk * dx > 0.0 else 1.0
    turn[a, c] = s
    g = h + s * q_turn
    ox = px + step * ck + rho * math.cos(g)
    oy = py + step * sk + rho * math.sin(g)
    cx[a, c], cy[a, c] = ox, oy
    ph = 0.5 * (h - s * q_phase)
    sh[a, c], ch[a, c] = math.sin(ph), math.cos(ph)
    rx, ry = ox - ex, oy - ey
    dc = math.sqrt(rx * rx + ry * ry)
    ml, mh = _margins(_sigma(P, use_p, rx, ry), p_bad, r_now, k_sig, cap)
    rmin = max(dc - rho, rho * cosh - dc)
    un[a, c] = max(r_low + ml - rmin, 0.0) + max(dc + rho + mh - r_high, 0.0)


@numba.njit(inline="always", cache=True, error_model="numpy")
def _check(b, i, c, M, active, known, turn, cx, cy, sh, ch, un, rho, cosh, c_low, c_high):
    """(total, worst, pair) violation of agent ``i``'s candidate ``c`` against what it knows
    of the others (their ``known`` candidates; lost UAVs left out)."""
    v = un[i, c]
    w = v
    pc = 0.0
    for j in range(M):
        if j == i or not active[b, j]:
            continue
        kj = known[j]
        pv = _pair(
            cx[i, c], cy[i, c], turn[i, c], sh[i, c], ch[i, c],
            cx[j, kj], cy[j, kj], turn[j, kj], sh[j, kj], ch[j, kj],
            rho, cosh, c_low, c_high,
        )  # fmt: skip
        v += pv
        pc += pv
        w = _nan_max(w, pv)
    return v, w, pc


@numba.njit(cache=True, error_model="numpy")
def priority_orbit(
    u, pos, cur, est, cov, has_cov, info, has_info, committed, has_commit, active, grid, prm,
    priority, out_u, out_unsafe, out_dir, eps,
):  # fmt: skip
    r"""Decisions ``out_u (B, M)``, flags ``out_unsafe (B,)``, directions ``out_dir (B, M)``.

    ``u, cur (B, M)``; ``pos, est (B, M, 2)``; ``cov (B, 2, 2)`` (read if ``has_cov``), else
    ``info (B, 2, 2)`` (read if ``has_info``: the covariance is its inverse; neither: no
    margin);
    ``committed (B, M)`` (read if ``has_commit``); ``active (B, M)`` bool; ``grid (n,)``;
    ``prm`` as :data:`PRM` (the constraints already tightened by the slack); ``priority``:
    false for the independent check.

    **Early exit** (the same decisions as :func:`priority_orbit_full`, which checks every
    candidate). The reference takes, among the candidates of least pair violation
    :math:`p_c` (within :math:`\epsilon = 10^{-9}`) the least total violation
    :math:`v_c = \mathrm{unary}_c + p_c` (within :math:`\epsilon`), the one closest to the
    proposal (``miss``; the first index on ties). All violations are sums of ``max(., 0)``
    terms, so :math:`0 \le p_c \le v_c`. Agent ``i`` visits its candidates in the order of
    (``miss``, index) and sets up a candidate's orbit only when it is visited (the
    continuations are set up first: the others check against them). Let :math:`c^*` be the
    first visited candidate with :math:`v^* = v_{c^*} \le \epsilon`. Then :math:`p_{c^*} \le
    v^* \le \epsilon \le \min p + \epsilon`, so :math:`c^*` is pair-eligible, the least
    total among the pair-eligible is :math:`\le v^*`, and :math:`c^*` is eligible
    (:math:`v^* \le \epsilon \le \min v + \epsilon`). Every candidate visited before it has
    :math:`v > \epsilon`; if moreover :math:`v > v^* + \epsilon` it is not eligible, and
    :math:`c^*` is the first eligible candidate in the (``miss``, index) order: the
    reference's choice. Where some earlier candidate lies in :math:`(\epsilon, v^* +
    \epsilon]`, where a nan appears (a violation or a ``miss``), or where no candidate is
    safe, the agent's remaining candidates are set up and the reference rule runs on all.
    The proposal's ``miss`` is almost always exactly 0 (its heading is on the grid): then it
    comes first in that order without computing the other candidates' ``miss``.
    """
    B, M = u.shape
    n = grid.shape[0]
    nc = n + 1
    u_max, step, rho = prm[0], prm[1], prm[2]
    r_low, r_high, c_low, c_high = prm[3], prm[4], prm[5], prm[6]
    k_sig, cap, slack = prm[7], prm[8], prm[9]
    cosh = math.cos(0.5 * u_max)
    q_turn = 0.5 * math.pi + 0.5 * u_max
    q_phase = 0.5 * math.pi - 0.5 * u_max
    work = np.empty((8, M, nc))  # one allocation: a single run's call is ~5 us
    cand, offs, turn, cx, cy, sh, ch, un = (work[0], work[1], work[2], work[3], work[4],
                                            work[5], work[6], work[7])  # fmt: skip
    flags = np.empty((M + 2, nc), dtype=np.bool_)
    done, seen, elig = flags[:M], flags[M], flags[M + 1]
    known = np.empty(M, dtype=np.int64)
    small = np.empty(M + 4 + 4 * nc)
    rnow, P = small[:M], small[M : M + 4]
    vs, ws = small[M + 4 : M + 4 + nc], small[M + 4 + nc : M + 4 + 2 * nc]
    ps, miss = small[M + 4 + 2 * nc : M + 4 + 3 * nc], small[M + 4 + 3 * nc :]
    use_p = has_cov or has_info
    for b in range(B):
        p_bad = False
        if use_p:
            _covariance(cov, has_cov, info, b, P)
            for q in range(4):
                p_bad |= not math.isfinite(P[q])
        for a in range(M):
            px, py = pos[b, a, 0], pos[b, a, 1]
            ex, ey = est[b, a, 0], est[b, a, 1]
            dx, dy = ex - px, ey - py
            qx, qy = px - ex, py - ey
            rnow[a] = math.sqrt(qx * qx + qy * qy)  # the UAV's range (safety.near_margin)
            h0 = cur[b, a]
            offs[a, 0] = min(max(_wrap_pi(u[b, a] - h0), -u_max), u_max)
            cand[a, 0] = _wrap_pi(h0 + offs[a, 0])
            for c in range(nc):
                done[a, c] = False
            if has_commit:
                s0 = committed[b, a]
            else:  # away from the estimate (safety.fallback_directions of the heading)
                s0 = -1.0 if math.cos(h0) * dy - math.sin(h0) * dx > 0.0 else 1.0
            k = n if s0 > 0 else 1
            known[a] = k
            offs[a, k] = grid[k - 1]
            cand[a, k] = _wrap_pi(h0 + grid[k - 1])
            _setup(a, k, cand[a, k], offs[a, k], px, py, ex, ey, rnow[a], u_max, step, rho,
                   cosh, q_turn, q_phase, r_low, r_high, k_sig, cap, P, use_p, p_bad,
                   turn, cx, cy, sh, ch, un)  # fmt: skip
            done[a, k] = True
        bad = False
        for i in range(M):
            px, py = pos[b, i, 0], pos[b, i, 1]
            ex, ey = est[b, i, 0], est[b, i, 1]
            ui = u[b, i]
            found = -1
            if abs(_wrap_pi(cand[i, 0] - ui)) == 0.0:  # the proposal comes first
                if not done[i, 0]:
                    _setup(i, 0, cand[i, 0], offs[i, 0], px, py, ex, ey, rnow[i], u_max,
                           step, rho, cosh, q_turn, q_phase, r_low, r_high, k_sig, cap, P,
                           use_p, p_bad, turn, cx, cy, sh, ch, un)  # fmt: skip
                    done[i, 0] = True
                v, w, pc = _check(b, i, 0, M, active, known, turn, cx, cy, sh, ch, un, rho,
                                  cosh, c_low, c_high)  # fmt: skip
                if v <= eps and not math.isnan(pc):
                    found = 0
                    ws[0] = w
            if found < 0:
                h0 = cur[b, i]
                m_nan = False
                for c in range(nc):
                    if c > 0 and not done[i, c]:
                        offs[i, c] = grid[c - 1]
                        cand[i, c] = _wrap_pi(h0 + grid[c - 1])
                    miss[c] = abs(_wrap_pi(cand[i, c] - ui))
                    m_nan |= math.isnan(miss[c])
                    seen[c] = False
                # visit in (miss, index) order; stop at the first safe candidate (docstring)
                full = m_nan
                low = math.inf  # the least v > eps seen so far
                n_seen = 0
                while not full and n_seen < nc:
                    c = -1
                    best_m = math.inf
                    for q in range(nc):
                        if not seen[q] and (c < 0 or miss[q] < best_m):
                            c, best_m = q, miss[q]
                    seen[c] = True
                    n_seen += 1
                    if not done[i, c]:
                        _setup(i, c, cand[i, c], offs[i, c], px, py, ex, ey, rnow[i], u_max,
                               step, rho, cosh, q_turn, q_phase, r_low, r_high, k_sig, cap,
                               P, use_p, p_bad, turn, cx, cy, sh, ch, un)  # fmt: skip
                        done[i, c] = True
                    v, w, pc = _check(b, i, c, M, active, known, turn, cx, cy, sh, ch, un,
                                      rho, cosh, c_low, c_high)  # fmt: skip
                    vs[c], ws[c], ps[c] = v, w, pc
                    if math.isnan(v) or math.isnan(pc):
                        full = True
                    elif v <= eps:
                        if low <= v + eps:
                            full = True  # an earlier candidate may still be eligible
                        else:
                            found = c
                        break
                    elif v < low:
                        low = v
            if found < 0:
                # the reference rule on every candidate (set up and check the rest)
                for c in range(nc):
                    if seen[c]:
                        continue
                    if not done[i, c]:
                        _setup(i, c, cand[i, c], offs[i, c], px, py, ex, ey, rnow[i], u_max,
                               step, rho, cosh, q_turn, q_phase, r_low, r_high, k_sig, cap,
                               P, use_p, p_bad, turn, cx, cy, sh, ch, un)  # fmt: skip
                        done[i, c] = True
                    vs[c], ws[c], ps[c] = _check(b, i, c, M, active, known, turn, cx, cy, sh,
                                                 ch, un, rho, cosh, c_low, c_high)  # fmt: skip
                found = _least(vs, ps, miss, elig, nc, eps)
            if active[b, i] and ws[found] > slack:
                bad = True
            out_u[b, i] = cand[i, found]
            out_dir[b, i] = turn[i, found]
            if priority:
                known[i] = found
        out_unsafe[b] = bad
    return out_u


@numba.njit(inline="always", cache=True, error_model="numpy")
def _least(vs, ps, miss, elig, nc, eps):
    """The reference rule of :func:`priority_orbit_full` on all ``nc`` candidates: the
    least pair violation, then the least total, each within ``eps``, then the least ``miss``
    (numpy's nan semantics, as there)."""
    best_c, best_v, best_miss = 0, np.inf, np.inf
    any_nan = False
    p_nan = False
    best_p = np.inf
    for c in range(nc):
        pc = ps[c]
        if math.isnan(pc):
            p_nan = True
        elif pc < best_p:
            best_p = pc
    for c in range(nc):
        elig[c] = p_nan or ps[c] <= best_p + eps
        if elig[c] and not p_nan:
            if math.isnan(vs[c]):
                any_nan = True
            elif vs[c] < best_v:
                best_v = vs[c]
    if not any_nan:
        for c in range(nc):
            if elig[c] and (p_nan or vs[c] <= best_v + eps):
                m = miss[c]
                if m < best_miss or (math.isnan(m) and not math.isnan(best_miss)):
                    best_c, best_miss = c, m
    return best_c


@numba.njit(cache=True, error_model="numpy")
def priority_orbit_full(
    u, pos, cur, est, cov, has_cov, info, has_info, committed, has_commit, active, grid, prm,
    priority, out_u, out_unsafe, out_dir, eps,
):  # fmt: skip
    """:func:`priority_orbit` checking every candidate of every agent (the reference of the
    early exit; the same arguments and outputs).

    Decisions ``out_u (B, M)``, flags ``out_unsafe (B,)``, directions ``out_dir (B, M)``.

    ``u, cur (B, M)``; ``pos, est (B, M, 2)``; ``cov (B, 2, 2)`` (read if ``has_cov``), else
    ``info (B, 2, 2)`` (read if ``has_info``: the covariance is its inverse; neither: no
    margin);
    ``committed (B, M)`` (read if ``has_commit``); ``active (B, M)`` bool; ``grid (n,)``;
    ``prm`` as :data:`PRM` (the constraints already tightened by the slack); ``priority``:
    false for the independent check; ``eps``: the tolerance of the ties (1e-9 m in
    :func:`.protocol.priority_filter`).
    """
    B, M = u.shape
    n = grid.shape[0]
    nc = n + 1
    u_max, step, rho = prm[0], prm[1], prm[2]
    r_low, r_high, c_low, c_high = prm[3], prm[4], prm[5], prm[6]
    k_sig, cap, slack = prm[7], prm[8], prm[9]
    cosh = math.cos(0.5 * u_max)
    q_turn = 0.5 * math.pi + 0.5 * u_max
    q_phase = 0.5 * math.pi - 0.5 * u_max
    cand = np.empty((M, nc))
    turn = np.empty((M, nc))
    cx = np.empty((M, nc))
    cy = np.empty((M, nc))
    sh = np.empty((M, nc))
    ch = np.empty((M, nc))
    un = np.empty((M, nc))
    known = np.empty(M, dtype=np.int64)
    P = np.empty(4)
    use_p = has_cov or has_info
    vs = np.empty(nc)
    ws = np.empty(nc)
    ps = np.empty(nc)
    miss = np.empty(nc)
    elig = np.empty(nc, dtype=np.bool_)
    for b in range(B):
        p_bad = False
        if use_p:
            _covariance(cov, has_cov, info, b, P)
            for q in range(4):
                p_bad |= not math.isfinite(P[q])
        for a in range(M):
            px, py = pos[b, a, 0], pos[b, a, 1]
            ex, ey = est[b, a, 0], est[b, a, 1]
            qx, qy = px - ex, py - ey
            r_now = math.sqrt(qx * qx + qy * qy)  # the UAV's range (safety.near_margin)
            h0 = cur[b, a]
            for c in range(nc):  # every candidate's orbit, set up at once
                off = min(max(_wrap_pi(u[b, a] - h0), -u_max), u_max) if c == 0 else grid[c - 1]
                cand[a, c] = _wrap_pi(h0 + off)
                _setup(a, c, cand[a, c], off, px, py, ex, ey, r_now, u_max, step, rho, cosh,
                       q_turn, q_phase, r_low, r_high, k_sig, cap, P, use_p, p_bad,
                       turn, cx, cy, sh, ch, un)  # fmt: skip
            if has_commit:
                s0 = committed[b, a]
            else:  # away from the estimate (safety.fallback_directions of the heading)
                s0 = -1.0 if math.cos(h0) * (ey - py) - math.sin(h0) * (ex - px) > 0.0 else 1.0
            known[a] = n if s0 > 0 else 1
        bad = False
        for i in range(M):
            for c in range(nc):  # every candidate checked, then the rule on all of them
                vs[c], ws[c], ps[c] = _check(b, i, c, M, active, known, turn, cx, cy, sh, ch,
                                             un, rho, cosh, c_low, c_high)  # fmt: skip
                miss[c] = abs(_wrap_pi(cand[i, c] - u[b, i]))
            best_c = _least(vs, ps, miss, elig, nc, eps)
            if active[b, i] and ws[best_c] > slack:
                bad = True
            out_u[b, i] = cand[i, best_c]
            out_dir[b, i] = turn[i, best_c]
            if priority:
                known[i] = best_c
        out_unsafe[b] = bad
    return out_u


def warm_up() -> None:
    """Compile (or load from the cache) :func:`priority_orbit` on a tiny problem."""
    B, M, n = 1, 2, 3
    z = np.zeros((B, M))
    pos = np.array([[[0.0, 0.0], [500.0, 0.0]]])
    priority_orbit(
        z, pos, z, np.full((B, M, 2), 5000.0), np.zeros((B, 2, 2)), False,
        np.zeros((B, 2, 2)), False, z, False,
        np.ones((B, M), dtype=np.bool_), np.linspace(-0.2, 0.2, n), np.zeros(len(PRM)), True,
        np.empty((B, M)), np.empty(B, dtype=np.bool_), np.empty((B, M)), 1e-9,
    )  # fmt: skip
