r"""Compiled parts of the outbound (wind) fallback of :mod:`aoaswarm.planners.safety`.

**Pair table** (``safety.pair_table``). For every run ``b``, pair ``q`` and candidates ``s``
of UAV ``a`` and ``t`` of UAV ``b`` the relative path :math:`a_j = p^a_{s,j} - p^b_{t,j}`
(``j = 0 .. H+1``) is checked segment by segment: the least distance of the origin to the
segment :math:`a_j \to a_{j+1}` (closest approach of the two linear motions) minus the
pair's gust margin :math:`g_j`, then the ray :math:`a_{H+1} + \tau (v^a_s - v^b_t)`,
:math:`\tau \ge 0` (convex in :math:`\tau`, closed-form minimum), minus :math:`g_H`; the
largest distance is :math:`\max_j \|a_{j+1}\| + g_j`. The violation is
:math:`\max(c_l - d_{min}, 0) + \max(d_{max} - c_h, 0)`: the same formulas as the numpy
reference in :mod:`aoaswarm.planners.safety` (one pass, no ``(B, P, n, n, H, 2)``
temporaries), checked equal to it in the tests. The inner loop runs over the candidates
``t`` of UAV ``b`` (its path transposed to ``(j, t)`` rows), so it vectorizes; every entry
is the same sequence of operations as before, so the same bits.

**Paths and range table** (``safety.fallbacks`` with a forecast, used by the compiled CRTO
tables): :func:`outbound_paths` rolls out every candidate's outbound fallback (turn toward
the outward radial from the estimate, clipped to :math:`u_{max}` and rounded to the
candidate grid, then fly one step plus the predicted drift), :func:`outbound_unary` the
range violation of each path (segments against the estimate minus the gust margin, the
tail ray, the farthest vertex plus the margin), both in the order of operations of the
numpy reference (tested equal).

Compiled on first use and cached on disk (``cache=True``).
"""

from __future__ import annotations

import math

import numba
import numpy as np

_JIT = {"cache": True, "error_model": "numpy", "nogil": True}
_TWO_PI = 2.0 * np.pi


@numba.njit(**_JIT)
def wrap_pi(a):  # pragma: no cover - compiled
    """:func:`aoaswarm.core.angles.wrap_pi` of one angle (numpy's floor-mod semantics)."""
    w = np.pi - np.mod(np.pi - a, _TWO_PI)
    if w <= -np.pi:
        w += _TWO_PI
    return w


@numba.njit(**_JIT)
def _pair_block(pa, pb, va, vb, pm, c_low, c_high, out, bx, by, x0, y0, dmin, dmax):
    """Violations ``out (n_a, n_b)`` of one pair: paths ``pa (n_a, L, 2)``, ``pb (n_b, L, 2)``,
    ray displacements ``va``, ``vb``, margins ``pm (L - 1,)``; the rest is scratch."""
    na, L = pa.shape[0], pa.shape[1]
    nb = pb.shape[0]
    for j in range(L):
        for t in range(nb):
            bx[j, t] = pb[t, j, 0]
            by[j, t] = pb[t, j, 1]
    for s in range(na):
        ax, ay = pa[s, 0, 0], pa[s, 0, 1]
        for t in range(nb):
            x0[t] = ax - bx[0, t]
            y0[t] = ay - by[0, t]
            dmin[t] = math.inf
            dmax[t] = -math.inf
        for j in range(L - 1):
            ax, ay = pa[s, j + 1, 0], pa[s, j + 1, 1]
            g = pm[j]
            for t in range(nb):
                x1 = ax - bx[j + 1, t]
                y1 = ay - by[j + 1, t]
                xa, ya = x0[t], y0[t]
                dx, dy = x1 - xa, y1 - ya
                dd = dx * dx + dy * dy
                tt = -(xa * dx + ya * dy) / (dd if dd > 0.0 else 1.0)
                tt = min(max(tt, 0.0), 1.0)
                ex, ey = xa + tt * dx, ya + tt * dy
                d = math.sqrt(ex * ex + ey * ey) - g
                dmin[t] = d if d < dmin[t] else dmin[t]
                d = math.sqrt(x1 * x1 + y1 * y1) + g
                dmax[t] = d if d > dmax[t] else dmax[t]
                x0[t] = x1
                y0[t] = y1
        g = pm[L - 2]
        for t in range(nb):
            rx = va[s, 0] - vb[t, 0]
            ry = va[s, 1] - vb[t, 1]
            rr = rx * rx + ry * ry
            xa, ya = x0[t], y0[t]
            tt = -(xa * rx + ya * ry) / (rr if rr > 0.0 else 1.0)
            tt = max(tt, 0.0)
            ex, ey = xa + tt * rx, ya + tt * ry
            d = math.sqrt(ex * ex + ey * ey) - g
            lo = d if d < dmin[t] else dmin[t]
            out[s, t] = max(c_low - lo, 0.0) + max(dmax[t] - c_high, 0.0)


@numba.njit(**_JIT)
def _scratch(L, nb):
    return (
        np.empty((L, nb)),
        np.empty((L, nb)),
        np.empty(nb),
        np.empty(nb),
        np.empty(nb),
        np.empty(nb),
    )


@numba.njit(**_JIT)
def _outbound_pairs(pa, pb, va, vb, pm, c_low, c_high, out):  # pragma: no cover - compiled
    B, P, _, L, _ = pa.shape
    bx, by, x0, y0, dmin, dmax = _scratch(L, pb.shape[2])
    for b in range(B):
        for q in range(P):
            _pair_block(
                pa[b, q], pb[b, q], va[b, q], vb[b, q], pm[b, q], c_low, c_high, out[b, q],
                bx, by, x0, y0, dmin, dmax,
            )  # fmt: skip
    return out


def outbound_pair_table(path_a, path_b, vel_a, vel_b, margin, c_low, c_high) -> np.ndarray:
    """Collision + comms violation ``(B, P, n_a, n_b)`` of the pairs' outbound fallbacks.

    ``path_a (B, P, n_a, H+2, 2)``, ``path_b (B, P, n_b, H+2, 2)``: the two UAVs' rolled-out
    paths; ``vel_a``, ``vel_b`` ``(B, P, n, 2)``: the rays' displacement per step;
    ``margin (B, P, H+1)``: the pair's gust margin of each segment.
    """
    pa = np.ascontiguousarray(path_a, dtype=np.float64)
    pb = np.ascontiguousarray(path_b, dtype=np.float64)
    B, P, na = pa.shape[:3]
    out = np.empty((B, P, na, pb.shape[2]))
    return _outbound_pairs(
        pa,
        pb,
        np.ascontiguousarray(vel_a, dtype=np.float64),
        np.ascontiguousarray(vel_b, dtype=np.float64),
        np.ascontiguousarray(margin, dtype=np.float64),
        float(c_low),
        float(c_high),
        out,
    )


@numba.njit(**_JIT)
def outbound_paths(p, cand, e, step, u_max, grid, drift, path, u_last):  # pragma: no cover
    """``safety.rollout(mode="outbound")`` for a shared estimate ``e (B, 2)``: ``path (B, M,
    n, H+2, 2)`` from ``p (B, M, 2)`` flying ``cand (B, M, n)``, then the outbound turns
    (``grid`` 0: not rounded) with ``drift (B, M, 2)`` per step; ``u_last (B, M, n)``."""
    B, M, n = cand.shape
    H = path.shape[3] - 2
    for b in range(B):
        for i in range(M):
            for c in range(n):
                px, py = p[b, i, 0], p[b, i, 1]
                path[b, i, c, 0, 0] = px
                path[b, i, c, 0, 1] = py
                u = cand[b, i, c]
                for j in range(H + 1):
                    if j > 0:
                        turn = wrap_pi(np.arctan2(py - e[b, 1], px - e[b, 0]) - u)
                        turn = min(max(turn, -u_max), u_max)
                        if grid != 0.0:
                            turn = np.rint(turn / grid) * grid
                        u = wrap_pi(u + turn)
                    px = px + step * np.cos(u) + drift[b, i, 0]
                    py = py + step * np.sin(u) + drift[b, i, 1]
                    path[b, i, c, j + 1, 0] = px
                    path[b, i, c, j + 1, 1] = py
                u_last[b, i, c] = u


@numba.njit(**_JIT)
def outbound_unary(path, u_last, e, step, drift, gm, ml, mh, r_low, r_high, unary, vel):
    """Range violation ``unary (B, M, n)`` of the outbound paths (``safety.fallbacks``) and
    the rays' ground displacement per step ``vel (B, M, n, 2)``; ``gm (B, M, H+1)`` the gust
    margins, ``ml``, ``mh (B, M, n)`` the estimate margins toward R_l and R_h."""
    B, M, n, L, _ = path.shape
    for b in range(B):
        ex, ey = e[b, 0], e[b, 1]
        for i in range(M):
            for c in range(n):
                seg_min = math.inf
                rmax = -math.inf
                ax, ay = path[b, i, c, 0, 0] - ex, path[b, i, c, 0, 1] - ey
                for j in range(L - 1):
                    qx, qy = path[b, i, c, j + 1, 0] - ex, path[b, i, c, j + 1, 1] - ey
                    dx, dy = qx - ax, qy - ay
                    dd = dx * dx + dy * dy
                    t = -(ax * dx + ay * dy) / (dd if dd > 0 else 1.0)
                    t = min(max(t, 0.0), 1.0)
                    sx, sy = ax + t * dx, ay + t * dy
                    g = gm[b, i, j]
                    d = np.sqrt(sx * sx + sy * sy) - g
                    seg_min = d if d < seg_min else seg_min
                    d = np.sqrt(qx * qx + qy * qy) + g
                    rmax = d if d > rmax else rmax
                    ax, ay = qx, qy
                vx = step * np.cos(u_last[b, i, c]) + drift[b, i, 0]
                vy = step * np.sin(u_last[b, i, c]) + drift[b, i, 1]
                vel[b, i, c, 0] = vx
                vel[b, i, c, 1] = vy
                vv = vx * vx + vy * vy
                t = -(ax * vx + ay * vy) / (vv if vv > 0 else 1.0)
                t = max(t, 0.0)
                sx, sy = ax + t * vx, ay + t * vy
                tail = np.sqrt(sx * sx + sy * sy) - gm[b, i, L - 2]
                rmin = tail if tail < seg_min else seg_min
                unary[b, i, c] = max(r_low + ml[b, i, c] - rmin, 0.0) + max(
                    rmax + mh[b, i, c] - r_high, 0.0
                )


@numba.njit(**_JIT)
def outbound_pairs_into(path, vel, margin, I, K, need, c_low, c_high, pair, act):
    """The needed pairs' tables into ``pair (B, M, M, n, n)`` (both orders) and ``act``;
    ``need (B, P)`` for the pairs ``(I[q], K[q])``; the pair margin is
    :math:`\\sqrt{g_i^2 + g_k^2}` per segment."""
    B, _, n, L, _ = path.shape
    bx, by, x0, y0, dmin, dmax = _scratch(L, n)
    out = np.empty((n, n))
    pm = np.empty(L - 1)
    for b in range(B):
        for q in range(I.size):
            if not need[b, q]:
                continue
            i, k = I[q], K[q]
            for j in range(L - 1):
                gi, gk = margin[b, i, j], margin[b, k, j]
                pm[j] = np.sqrt(gi * gi + gk * gk)
            _pair_block(
                path[b, i], path[b, k], vel[b, i], vel[b, k], pm, c_low, c_high, out,
                bx, by, x0, y0, dmin, dmax,
            )  # fmt: skip
            for s in range(n):
                for t in range(n):
                    v = out[s, t]
                    if v > 0.0:  # the table starts at 0
                        pair[b, i, k, s, t] = v
                        pair[b, k, i, t, s] = v
                        act[b, i, k] = True
                        act[b, k, i] = True
