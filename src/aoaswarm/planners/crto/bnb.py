r"""Exact branch and bound over the CRTO tables: the independent reference for large ``M``.

Solves the tabulated problem of :mod:`.base` exactly (up to ``rtol`` in the criterion),
without any of the fast solver's moves or starts, for swarms where the :math:`n^M`
enumeration is out of reach (31 headings, M = 6..8). Lexicographic order in two phases:

1. **Least violation** :math:`V^\star = \min_s V(s)`, depth-first over the UAVs. With
   :math:`a_{uj} = \rho_{uj} + \sum_{k \text{ assigned}} \pi_{uk}(j, s_k)` for every
   unassigned UAV ``u`` (all terms are :math:`\ge 0`), every completion of a partial choice
   has :math:`V \ge V_p + \sum_{u} \min_j \big(a_{uj} + \frac12 \sum_{w \ne u}
   \min_t \pi_{uw}(j, t)\big)` (the pairs among unassigned UAVs split between their two
   UAVs); nodes whose bound reaches the incumbent are cut. Stops at the first :math:`V = 0`.
2. **Least criterion among** :math:`V \le V^\star + \varepsilon`
   (:math:`\varepsilon = 10^{-12} V^\star`: rounding of the sums only; exact 0 when feasible). Every
   criterion ``f`` (A, D, E) is a convex function of :math:`J`, hence of the sums
   :math:`S = (C, X, Y)` (:math:`J = \frac12[[C + X, Y], [Y, C - X]]`), so its tangent
   plane at any non-singular :math:`S_0` bounds it from below everywhere:

   .. math:: f(S) \ge f(S_0) + g^T (S - S_0), \qquad g = \nabla f(S_0),

   with :math:`D = C^2 - X^2 - Y^2`, :math:`R = \sqrt{X^2 + Y^2}`:
   trace :math:`f = 4C/D`, :math:`g = (-4(C^2 + R^2), 8CX, 8CY)/D^2`; det :math:`f = 4/D`,
   :math:`g = (-8C, 8X, 8Y)/D^2`; max_eig :math:`f = 2/(C - R)`,
   :math:`g = 2(-1, X/R, Y/R)/(C - R)^2` (a subgradient, 0 in X, Y at R = 0). The bound
   is linear and separable over UAVs: with :math:`h_{uj} = g^T t_{uj}`, a node's
   completions have :math:`f \ge f(S_0) - g^T S_0 + g^T S_{prior} + \sum_{\text{assigned}}
   h_{i s_i} + \sum_u \min_{j \text{ allowed}} h_{uj}` ("allowed": :math:`V_p + a_{uj}`
   within the violation limit). :math:`S_0` is the optimum of the convex relaxation (each
   UAV a convex combination of its allowed candidates), found by Frank-Wolfe with a golden
   line search; a second tangent at the incumbent's sums tightens the cut (the larger of
   the two bounds). Children are visited in increasing :math:`h` (the bound grows along
   them, so the first child that fails ends the node).

The result is exact whenever ``exact`` is returned true (the node budget was not hit).
Compiled with numba; one state at a time.
"""

from __future__ import annotations

import numba
import numpy as np

from ._fast_kernel import CRITERIA, _key, criterion
from .base import HeadingSolution, build_problem

_JIT = {"cache": True, "error_model": "numpy", "nogil": True}


@numba.njit(**_JIT)
def _grad(C, X, Y, code, g):
    """Gradient (a subgradient for max_eig at R = 0) of the criterion at ``(C, X, Y)``."""
    R2 = X * X + Y * Y
    D = C * C - R2
    if code == 0:
        q = 1.0 / (D * D)
        g[0] = -4.0 * (C * C + R2) * q
        g[1] = 8.0 * C * X * q
        g[2] = 8.0 * C * Y * q
    elif code == 1:
        q = 1.0 / (D * D)
        g[0] = -8.0 * C * q
        g[1] = 8.0 * X * q
        g[2] = 8.0 * Y * q
    else:
        R = np.sqrt(R2)
        q = 2.0 / ((C - R) * (C - R))
        g[0] = -q
        g[1] = q * X / R if R > 0 else 0.0
        g[2] = q * Y / R if R > 0 else 0.0


@numba.njit(**_JIT)
def _pair_min(pair, act):
    """``pm[u, w, j] = min_t pair[u, w, j, t]`` (0 for inactive pairs)."""
    M, n = pair.shape[0], pair.shape[2]
    pm = np.zeros((M, M, n))
    for u in range(M):
        for w in range(M):
            if act[u, w]:
                for j in range(n):
                    pm[u, w, j] = pair[u, w, j].min()
    return pm


@numba.njit(**_JIT)
def _rest_bound(cb, pm, order, start):
    r"""Lower bound of the violation still to come from the UAVs ``order[start:]``:
    :math:`\sum_u \min_j (a_{uj} + \frac12 \sum_{w \ne u} \min_t \pi_{uw}(j, t))`
    (each pair among them split between its two UAVs)."""
    M = order.size
    n = cb.shape[1]
    tot = 0.0
    for dd in range(start, M):
        u = order[dd]
        m = np.inf
        for t in range(n):
            a = cb[u, t]
            for ee in range(start, M):
                if ee != dd:
                    a += 0.5 * pm[u, order[ee], t]
            m = min(m, a)
        tot += m
    return tot


@numba.njit(**_JIT)
def _min_violation(un, pair, act, order, node_limit):
    """Phase 1: ``(V*, one minimiser, nodes, exact)``."""
    M, n = un.shape
    pm = _pair_min(pair, act)
    cb = np.empty((M + 1, M, n))
    cb[0] = un
    Vp = np.zeros(M + 1)
    kids = np.empty((M, n), dtype=np.int64)
    pos = np.zeros(M, dtype=np.int64)
    rest = np.zeros(M)  # bound of the UAVs after depth d
    assign = np.zeros(M, dtype=np.int64)
    best_idx = np.zeros(M, dtype=np.int64)
    best = np.inf
    nodes = 0
    d = 0
    kids[0] = np.argsort(cb[0, order[0]])
    pos[0] = 0
    rest[0] = _rest_bound(cb[0], pm, order, 1)
    while d >= 0:
        if pos[d] >= n:
            d -= 1
            continue
        i = order[d]
        j = kids[d, pos[d]]
        pos[d] += 1
        v = Vp[d] + cb[d, i, j]
        if v + rest[d] >= best:  # children sorted by cb: the rest fail too
            pos[d] = n
            continue
        assign[i] = j
        nodes += 1
        if nodes > node_limit:
            return best, best_idx, nodes, False
        if d == M - 1:
            best = v
            best_idx[:] = assign
            if best == 0.0:
                return best, best_idx, nodes, True
            continue
        for dd in range(d + 1, M):
            u = order[dd]
            for t in range(n):
                a = cb[d, u, t]
                if act[u, i]:
                    a += pair[u, i, t, j]
                cb[d + 1, u, t] = a
        bound = v + _rest_bound(cb[d + 1], pm, order, d + 1)
        if bound >= best:
            continue
        Vp[d + 1] = v
        d += 1
        u = order[d]
        kids[d] = np.argsort(cb[d, u])
        pos[d] = 0
        rest[d] = _rest_bound(cb[d], pm, order, d + 1)
    return best, best_idx, nodes, True


@numba.njit(**_JIT)
def _relaxation(c, x, y, prior, allowed, code, iters):
    """Frank-Wolfe on the convex relaxation: sums ``S0`` (3,) with the lowest criterion."""
    M, n = c.shape
    S = prior.copy()
    for i in range(M):
        k = 0
        a0 = a1 = a2 = 0.0
        for j in range(n):
            if allowed[i, j]:
                a0 += c[i, j]
                a1 += x[i, j]
                a2 += y[i, j]
                k += 1
        S[0] += a0 / k
        S[1] += a1 / k
        S[2] += a2 / k
    g = np.empty(3)
    T = np.empty(3)
    f = criterion(S[0], S[1], S[2], code)
    if not np.isfinite(f):
        return S, f
    gr = 0.5 * (np.sqrt(5.0) - 1.0)
    for _ in range(iters):
        _grad(S[0], S[1], S[2], code, g)
        T[:] = prior
        for i in range(M):
            bj, bh = -1, np.inf
            for j in range(n):
                if allowed[i, j]:
                    h = g[0] * c[i, j] + g[1] * x[i, j] + g[2] * y[i, j]
                    if h < bh:
                        bj, bh = j, h
            T[0] += c[i, bj]
            T[1] += x[i, bj]
            T[2] += y[i, bj]
        lo, hi = 0.0, 1.0
        for _ in range(40):  # golden section on the convex f(S + gamma (T - S))
            m1 = hi - gr * (hi - lo)
            m2 = lo + gr * (hi - lo)
            f1 = criterion(
                S[0] + m1 * (T[0] - S[0]),
                S[1] + m1 * (T[1] - S[1]),
                S[2] + m1 * (T[2] - S[2]),
                code,
            )
            f2 = criterion(
                S[0] + m2 * (T[0] - S[0]),
                S[1] + m2 * (T[1] - S[1]),
                S[2] + m2 * (T[2] - S[2]),
                code,
            )
            if _key(f1) <= _key(f2):
                hi = m2
            else:
                lo = m1
        gam = 0.5 * (lo + hi)
        Sn = S + gam * (T - S)
        fn = criterion(Sn[0], Sn[1], Sn[2], code)
        if not fn < f:
            break
        S, f = Sn, fn
    return S, f


@numba.njit(**_JIT)
def _tangent(S0, c, x, y, prior, code):
    """``(h (M, n), offset)``: :math:`f \\ge` offset + sum of the chosen ``h`` (tangent at S0)."""
    g = np.empty(3)
    f0 = criterion(S0[0], S0[1], S0[2], code)
    _grad(S0[0], S0[1], S0[2], code, g)
    h = g[0] * c + g[1] * x + g[2] * y
    off = f0 - (g[0] * S0[0] + g[1] * S0[1] + g[2] * S0[2])
    off += g[0] * prior[0] + g[1] * prior[1] + g[2] * prior[2]
    return h, off


@numba.njit(**_JIT)
def _lin_rest(h, cb, d, order, vroom, out_min):
    """Sum over the UAVs after depth ``d`` of their least ``h`` among candidates with
    ``cb <= vroom``; ``inf`` if one has none."""
    M = order.size
    n = h.shape[1]
    tot = 0.0
    for dd in range(d + 1, M):
        u = order[dd]
        m = np.inf
        for t in range(n):
            if cb[u, t] <= vroom and h[u, t] < m:
                m = h[u, t]
        out_min[dd] = m
        tot += m
    return tot


@numba.njit(**_JIT)
def _min_criterion(
    c, x, y, prior, un, pair, act, order, vlim, h, off, inc_idx, code, rtol, node_limit
):
    """Phase 2: least criterion with violation <= ``vlim``; ``inc_idx`` a feasible start."""
    M, n = c.shape
    pm = _pair_min(pair, act)
    cb = np.empty((M + 1, M, n))
    cb[0] = un
    Vp = np.zeros(M + 1)
    Hp = np.zeros(M + 1)
    kids = np.empty((M, n), dtype=np.int64)
    nk = np.zeros(M, dtype=np.int64)
    pos = np.zeros(M, dtype=np.int64)
    rest = np.zeros(M)
    mins = np.zeros(M)
    assign = np.zeros(M, dtype=np.int64)
    best_idx = inc_idx.copy()
    S = np.empty(3)
    S[:] = prior
    for i in range(M):
        S[0] += c[i, inc_idx[i]]
        S[1] += x[i, inc_idx[i]]
        S[2] += y[i, inc_idx[i]]
    best = criterion(S[0], S[1], S[2], code)
    nodes = 0
    # second tangent: at the incumbent's sums (updated with it)
    h2, off2 = _tangent(S, c, x, y, prior, code)
    use2 = np.isfinite(best)
    scores = np.empty(n)
    d = 0
    while True:
        # expand depth d: allowed children of UAV order[d], sorted by h
        u = order[d]
        vroom = vlim - Vp[d]
        tmp = _rest_bound(cb[d], pm, order, d + 1)
        rest[d] = _lin_rest(h, cb[d], d, order, vroom, mins)
        k = 0
        for t in range(n):
            if cb[d, u, t] + tmp <= vroom:
                scores[k] = h[u, t]
                kids[d, k] = t
                k += 1
        o = np.argsort(scores[:k])
        kids[d, :k] = kids[d, :k][o]
        nk[d] = k
        pos[d] = 0
        # walk
        while d >= 0:
            if pos[d] >= nk[d]:
                d -= 1
                continue
            i = order[d]
            j = kids[d, pos[d]]
            pos[d] += 1
            thr = best * (1.0 - rtol) if np.isfinite(best) else np.inf
            if off + Hp[d] + h[i, j] + rest[d] >= thr:
                pos[d] = nk[d]  # sorted by h: the rest fail too
                continue
            nodes += 1
            if nodes > node_limit:
                return best_idx, nodes, False
            assign[i] = j
            v = Vp[d] + cb[d, i, j]
            if d == M - 1:
                if v <= vlim:
                    S[:] = prior
                    for q in range(M):
                        S[0] += c[q, assign[q]]
                        S[1] += x[q, assign[q]]
                        S[2] += y[q, assign[q]]
                    f = criterion(S[0], S[1], S[2], code)
                    if _key(f) < _key(best):
                        best = f
                        best_idx[:] = assign
                        h2, off2 = _tangent(S, c, x, y, prior, code)
                        use2 = np.isfinite(f)
                continue
            for dd in range(d + 1, M):
                w = order[dd]
                for t in range(n):
                    a = cb[d, w, t]
                    if act[w, i]:
                        a += pair[w, i, t, j]
                    cb[d + 1, w, t] = a
            ok = v + _rest_bound(cb[d + 1], pm, order, d + 1) <= vlim
            if ok:
                Hp[d + 1] = Hp[d] + h[i, j]
                Vp[d + 1] = v
                lin = _lin_rest(h, cb[d + 1], d, order, vlim - v, mins)
                if off + Hp[d + 1] + lin >= thr:
                    ok = False
                elif use2:
                    s2 = off2
                    for dd in range(d + 1):
                        s2 += h2[order[dd], assign[order[dd]]]
                    s2 += _lin_rest(h2, cb[d + 1], d, order, vlim - v, mins)
                    if s2 >= thr:
                        ok = False
            if ok:
                d += 1
                break
        if d < 0:
            return best_idx, nodes, True


def solve_branch_and_bound(problem, *, rtol: float = 1e-9, node_limit: int = 50_000_000):
    """Exact lexicographic optimum (violation, then criterion within ``rtol``).

    Returns
    -------
    index : ndarray of int, shape (B, M)
    nodes : ndarray of int, shape (B,)
        Search nodes of both phases per state.
    exact : ndarray of bool, shape (B,)
        False where a phase hit ``node_limit`` (the index is then the best found).
    """
    B, M, n = problem.shape
    code = CRITERIA[problem.criterion]
    idx = np.zeros((B, M), dtype=np.int64)
    nodes = np.zeros(B, dtype=np.int64)
    exact = np.ones(B, dtype=bool)
    for b in range(B):
        c, x, y = (np.ascontiguousarray(t[b]) for t in (problem.c, problem.x, problem.y))
        prior = np.ascontiguousarray(problem.prior[b])
        un = np.ascontiguousarray(problem.unary[b])
        pair = np.ascontiguousarray(problem.pair[b])
        act = np.ascontiguousarray(problem.pair_active[b])
        order = np.argsort(-act.sum(axis=1), kind="stable").astype(np.int64)
        vstar, start, n1, ok1 = _min_violation(un, pair, act, order, node_limit)
        vlim = vstar * (1.0 + 1e-12)
        allowed = un <= vlim
        S0, f0 = _relaxation(c, x, y, prior, allowed, code, 100)
        if np.isfinite(f0):
            h, off = _tangent(S0, c, x, y, prior, code)
            # children ordered by the influence of the UAV on the bound
            spread = np.where(allowed, h, -np.inf).max(axis=1) - np.where(allowed, h, np.inf).min(
                axis=1
            )
            if vstar == 0.0:  # else the violation limit prunes most: keep the degree order
                order = np.argsort(-spread, kind="stable").astype(np.int64)
        else:  # singular relaxation: no criterion cut (enumerates the feasible set)
            h, off = np.zeros((M, n)), -np.inf
        ix, n2, ok2 = _min_criterion(
            c, x, y, prior, un, pair, act, order, vlim, h, off, start, code, rtol, node_limit
        )
        idx[b], nodes[b], exact[b] = ix, n1 + n2, ok1 and ok2
    return idx, nodes, exact


def reference_solution(
    positions, headings, estimate, context, *, safety: bool = False, criterion: str = "trace"
):
    """The branch-and-bound optimum of the instantaneous problem of
    :func:`~aoaswarm.planners.crto.optimize_headings` (numpy tables of :func:`.base.build_problem`,
    calm air, no estimate margin), as a :class:`~.base.HeadingSolution` (``solver``
    ``"branch_and_bound"``; ``n_evaluations`` the largest node count of a state).

    Raises ``RuntimeError`` where the node budget was hit (the result would not be exact).
    """
    p = np.asarray(positions, dtype=np.float64)
    prob = build_problem(
        p,
        headings,
        estimate,
        speed=context.speed,
        dt=context.dt,
        constraints=context.constraints,
        noise=context.noise,
        samples=context.samples,
        n_headings=context.n_headings,
        criterion=criterion,
        safety=safety,
    )
    ix, nodes, exact = solve_branch_and_bound(prob)
    if not exact.all():
        raise RuntimeError(f"branch and bound hit its node budget in {int((~exact).sum())} states")
    v, f = prob.evaluate(ix)
    heads = np.take_along_axis(prob.candidates, ix[..., None], axis=-1)[..., 0]
    return HeadingSolution(
        headings=heads,
        index=ix,
        value=f,
        violation=v,
        feasible=v == 0.0,
        solver="branch_and_bound",
        n_evaluations=int(nodes.max()),
    )
