r"""Compiled (numba) search of the fast CRTO solver over the tabulated problem (:mod:`.base`).

The same algorithm as the numpy path of :mod:`.fast` (coordinate descent on the additive
sums, deterministic restarts, joint moves of constrained pairs), one state at a time, so a
state's result does not depend on the batch it is solved in. Per state, with ``S`` the sums
:math:`(C, X, Y)` of the current joint choice, a move of UAV ``i`` to candidate ``j`` costs
one criterion evaluation and ``deg(i)`` table look-ups:

.. math:: f_j = f(S - t_{i s_i} + t_{ij}), \qquad
          V_i(j) = \rho_{ij} + \sum_{k \ne i} \pi_{ik}(j, s_k),

and a move is taken only when it is strictly better lexicographically (violation, then
criterion; ties to the lowest index). Violations that agree to a relative
:data:`VIOLATION_RTOL` tie: the same real violation summed in two orders differs in the
last bits (e.g. a pair's symmetric entries), and the criterion decides between them; an
exact 0 (feasible) ties only with 0. A pair move of ``(i, k)`` scans all :math:`n^2`
candidates of the pair with the other UAVs fixed. The sums are recomputed from the tables
after every accepted move (no drift from incremental updates).

Imported lazily by :mod:`.fast` (numba's import costs ~0.3-0.6 s); compiled on first use
and cached on disk (``cache=True``).
"""

from __future__ import annotations

import numba
import numpy as np

#: criterion codes (``aoaswarm.core.fisher.CRITERIA`` order)
CRITERIA = {"trace": 0, "det": 1, "max_eig": 2}

SINGULAR_RTOL = 1e-12  # = aoaswarm.core.fisher.SINGULAR_RTOL (kept here: numba's cache)
_BIG = np.finfo(np.float64).max
#: relative difference of two violations [m] below which they tie: rounding of sums of
#: the same terms in another order (~1e-16 per term), far below any physical difference
VIOLATION_RTOL = 1e-11

_JIT = {"cache": True, "error_model": "numpy", "nogil": True}


@numba.njit(**_JIT)
def criterion(C, X, Y, code):
    """:func:`~aoaswarm.planners.crto.base.criterion_of_sums` of one set of sums; ``inf`` if
    singular."""
    R2 = X * X + Y * Y
    det4 = C * C - R2
    if det4 <= SINGULAR_RTOL * (C * C):
        return np.inf
    if code == 0:
        return 4.0 * C / det4
    if code == 1:
        return 4.0 / det4
    return 2.0 * (C + np.sqrt(R2)) / det4


@numba.njit(**_JIT)
def _key(f):
    return f if f < np.inf else _BIG


@numba.njit(**_JIT)
def _better(v1, f1, v0, f0):
    """Strictly lexicographically smaller ``(v1, f1) < (v0, f0)`` (inf criteria made finite).

    Violations within a relative :data:`VIOLATION_RTOL` of each other are a tie (the same
    violation summed in another order; 0 only ties with 0), decided by the criterion.
    """
    tol = VIOLATION_RTOL * max(v0, v1)
    if v1 < v0 - tol:
        return True
    if v1 > v0 + tol:
        return False
    return _key(f1) < _key(f0)


@numba.njit(**_JIT)
def _sums(c, x, y, prior, idx, S):
    S[0] = prior[0]
    S[1] = prior[1]
    S[2] = prior[2]
    for i in range(idx.size):
        S[0] += c[i, idx[i]]
        S[1] += x[i, idx[i]]
        S[2] += y[i, idx[i]]


@numba.njit(**_JIT)
def total(c, x, y, prior, un, pair, act, idx, code):
    """``(violation, criterion)`` of the joint choice ``idx`` of one state."""
    M = idx.size
    S = np.empty(3)
    _sums(c, x, y, prior, idx, S)
    v = 0.0
    for i in range(M):
        v += un[i, idx[i]]
    for i in range(M - 1):
        for k in range(i + 1, M):
            if act[i, k]:
                v += pair[i, k, idx[i], idx[k]]
    return v, criterion(S[0], S[1], S[2], code)


@numba.njit(**_JIT)
def _best_move(c, x, y, un, pair, act, idx, S, i, code):
    """Lexicographic best candidate of UAV ``i`` given the others; also the current one's
    ``(v, f)``. Returns ``(j, v_j, f_j, v_cur, f_cur)``."""
    n = c.shape[1]
    M = idx.size
    si = idx[i]
    b0 = S[0] - c[i, si]
    b1 = S[1] - x[i, si]
    b2 = S[2] - y[i, si]
    bj, bv, bf = -1, np.inf, np.inf
    vc, fc = np.inf, np.inf
    vv = un[i].copy()  # + the pair terms, column by column (same order of sums per j)
    for k in range(M):
        if k != i and act[i, k]:
            col = idx[k]
            for j in range(n):
                vv[j] += pair[i, k, j, col]
    for j in range(n):
        v = vv[j]
        if bj >= 0 and j != si and v > bv + VIOLATION_RTOL * max(v, bv):
            continue  # lexicographically worse whatever its criterion
        f = criterion(b0 + c[i, j], b1 + x[i, j], b2 + y[i, j], code)
        if bj < 0 or _better(v, f, bv, bf):
            bj, bv, bf = j, v, f
        if j == si:
            vc, fc = v, f
    return bj, bv, bf, vc, fc


@numba.njit(**_JIT)
def _descend(c, x, y, prior, un, pair, act, idx, code, max_sweeps):
    """Gauss-Seidel sweeps until no UAV moves (at most ``max_sweeps``); evaluations made."""
    M = idx.size
    n = c.shape[1]
    S = np.empty(3)
    _sums(c, x, y, prior, idx, S)
    evals = 0
    for _ in range(max_sweeps):
        moved = False
        for i in range(M):
            j, v, f, vc, fc = _best_move(c, x, y, un, pair, act, idx, S, i, code)
            evals += n
            if j != idx[i] and _better(v, f, vc, fc):
                idx[i] = j
                _sums(c, x, y, prior, idx, S)
                moved = True
        if not moved:
            break
    return evals


@numba.njit(**_JIT)
def _pair_moves(c, x, y, prior, un, pair, act, idx, code):
    """Best joint move of every active pair that blocks a single move of either UAV, in
    turn; returns ``(changed, evaluations)``."""
    M = idx.size
    n = c.shape[1]
    S = np.empty(3)
    gi = np.empty(n)
    gk = np.empty(n)
    changed = False
    evals = 0
    for i in range(M - 1):
        for k in range(i + 1, M):
            if not act[i, k]:
                continue
            si, sk = idx[i], idx[k]
            blocks = False
            for t in range(n):
                if pair[i, k, t, sk] > 0.0 or pair[i, k, si, t] > 0.0:
                    blocks = True
                    break
            if not blocks:
                continue
            _sums(c, x, y, prior, idx, S)
            b0 = S[0] - c[i, si] - c[k, sk]
            b1 = S[1] - x[i, si] - x[k, sk]
            b2 = S[2] - y[i, si] - y[k, sk]
            for t in range(n):
                a = un[i, t]
                b = un[k, t]
                for l in range(M):
                    if l != i and l != k:
                        if act[i, l]:
                            a += pair[i, l, t, idx[l]]
                        if act[k, l]:
                            b += pair[k, l, t, idx[l]]
                gi[t] = a
                gk[t] = b
            ba, bb, bv, bf = -1, -1, np.inf, np.inf
            vc, fc = np.inf, np.inf
            for a in range(n):
                ca, xa, ya = b0 + c[i, a], b1 + x[i, a], b2 + y[i, a]
                for b in range(n):
                    v = gi[a] + gk[b] + pair[i, k, a, b]
                    cur = a == si and b == sk
                    if ba >= 0 and not cur and v > bv + VIOLATION_RTOL * max(v, bv):
                        continue  # lexicographically worse whatever its criterion
                    f = criterion(ca + c[k, b], xa + x[k, b], ya + y[k, b], code)
                    if ba < 0 or _better(v, f, bv, bf):
                        ba, bb, bv, bf = a, b, v, f
                    if cur:
                        vc, fc = v, f
            evals += n * n
            if (ba != si or bb != sk) and _better(bv, bf, vc, fc):
                idx[i] = ba
                idx[k] = bb
                changed = True
    return changed, evals


@numba.njit(**_JIT)
def _run_starts(cs, xs, ys, ps, us, qs, ac, rows, code, max_sweeps, max_rounds, pair_starts):
    """Descend from every row of ``rows (R, M)`` (in place), then rounds of pair moves from
    the best ``pair_starts`` rows; returns ``(best row, its violation, criterion, evals)``."""
    R, M = rows.shape
    rv = np.empty(R)
    rf = np.empty(R)
    evals = 0
    uav_pair = False
    for i in range(M):
        for k in range(M):
            if ac[i, k]:
                uav_pair = True
    for r in range(R):
        evals += _descend(cs, xs, ys, ps, us, qs, ac, rows[r], code, max_sweeps)
        rv[r], rf[r] = total(cs, xs, ys, ps, us, qs, ac, rows[r], code)
    if uav_pair:
        for _ in range(max_rounds):
            # pair moves from the best `pair_starts` descents (lexicographic order)
            taken = np.zeros(R, dtype=np.bool_)
            any_changed = False
            for _p in range(min(pair_starts, R)):
                best = -1
                for r in range(R):
                    if not taken[r] and (best < 0 or _better(rv[r], rf[r], rv[best], rf[best])):
                        best = r
                taken[best] = True
                ch, e = _pair_moves(cs, xs, ys, ps, us, qs, ac, rows[best], code)
                evals += e
                if ch:
                    any_changed = True
                    evals += _descend(cs, xs, ys, ps, us, qs, ac, rows[best], code, max_sweeps)
                    rv[best], rf[best] = total(cs, xs, ys, ps, us, qs, ac, rows[best], code)
            if not any_changed:
                break
    best = 0
    for r in range(1, R):
        if _better(rv[r], rf[r], rv[best], rf[best]):
            best = r
    return best, rv[best], rf[best], evals


@numba.njit(**_JIT)
def solve(c, x, y, prior, un, pair, act, code, starts, max_sweeps, max_rounds, pair_starts, rescue):
    """Fast solver over a batch: ``c, x, y, un (B, M, n)``, ``prior (B, 3)``,
    ``pair (B, M, M, n, n)``, ``act (B, M, M)``, extra ``starts (B, R, M)`` (or
    ``(1, R, M)``: the same for every state) after the five structured ones (straight, two
    Jacobi steps, both extreme turns); ``rescue (Q, M)``: starts run only where the best of
    those still violates a constraint.

    Returns ``(index (B, M), evaluations per state summed over the batch)``.
    """
    B, M, n = c.shape
    R0 = 5
    R = R0 + starts.shape[1]
    out = np.empty((B, M), dtype=np.int64)
    evals = 0
    rows = np.empty((R, M), dtype=np.int64)
    extra = np.empty((rescue.shape[0], M), dtype=np.int64)
    S = np.empty(3)
    for s in range(B):
        cs, xs, ys, ps, us, qs, ac = c[s], x[s], y[s], prior[s], un[s], pair[s], act[s]
        # structured starts: straight ahead, two Jacobi best-response steps, extreme turns
        for i in range(M):
            rows[0, i] = n // 2
            rows[3, i] = 0
            rows[4, i] = n - 1
        for r in (1, 2):
            _sums(cs, xs, ys, ps, rows[r - 1], S)
            for i in range(M):
                j, _, _, _, _ = _best_move(cs, xs, ys, us, qs, ac, rows[r - 1], S, i, code)
                rows[r, i] = j
            evals += 2 * M * n
        ss = s if starts.shape[0] > 1 else 0
        for r in range(starts.shape[1]):
            for i in range(M):
                rows[R0 + r, i] = starts[ss, r, i]
        best, bv, bf, e = _run_starts(
            cs, xs, ys, ps, us, qs, ac, rows, code, max_sweeps, max_rounds, pair_starts
        )
        evals += e
        out[s] = rows[best]
        if bv > 0.0 and extra.shape[0] > 0:
            extra[:] = rescue
            b2, v2, f2, e = _run_starts(
                cs, xs, ys, ps, us, qs, ac, extra, code, max_sweeps, max_rounds, pair_starts
            )
            evals += e
            if _better(v2, f2, bv, bf):
                out[s] = extra[b2]
    return out, evals


@numba.njit(**_JIT)
def evaluate(c, x, y, prior, un, pair, act, idx, code):
    """``(violation, criterion, largest single term)`` of joint choices ``idx (B, M)``."""
    B, M = idx.shape
    v = np.empty(B)
    f = np.empty(B)
    worst = np.empty(B)
    for b in range(B):
        v[b], f[b] = total(c[b], x[b], y[b], prior[b], un[b], pair[b], act[b], idx[b], code)
        w = 0.0
        for i in range(M):
            w = max(w, un[b, i, idx[b, i]])
        for i in range(M - 1):
            for k in range(i + 1, M):
                if act[b, i, k]:
                    w = max(w, pair[b, i, k, idx[b, i], idx[b, k]])
        worst[b] = w
    return v, f, worst
