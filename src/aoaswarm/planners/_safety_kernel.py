r"""Compiled pair table of the outbound (wind) fallback (``safety.pair_table``).

For every run ``b``, pair ``q`` and candidates ``s`` of UAV ``a`` and ``t`` of UAV ``b`` the
relative path :math:`a_j = p^a_{s,j} - p^b_{t,j}` (``j = 0 .. H+1``) is checked segment by
segment: the least distance of the origin to the segment :math:`a_j \to a_{j+1}` (closest
approach of the two linear motions) minus the pair's gust margin :math:`g_j`, then the ray
:math:`a_{H+1} + \tau (v^a_s - v^b_t)`, :math:`\tau \ge 0` (convex in :math:`\tau`, closed-form
minimum), minus :math:`g_H`; the largest distance is :math:`\max_j \|a_{j+1}\| + g_j`. The
violation is :math:`\max(c_l - d_{min}, 0) + \max(d_{max} - c_h, 0)`: the same formulas as
the numpy reference in :mod:`aoaswarm.planners.safety` (one pass, no ``(B, P, n, n, H, 2)``
temporaries), checked equal to it in the tests. Compiled on first use and cached on disk
(``cache=True``).
"""

from __future__ import annotations

import math

import numba
import numpy as np


@numba.njit(cache=True, parallel=False, fastmath=False)
def _outbound_pairs(pa, pb, va, vb, pm, c_low, c_high, out):  # pragma: no cover - compiled
    B, P, na, L, _ = pa.shape
    nb = pb.shape[2]
    for b in range(B):
        for q in range(P):
            for s in range(na):
                for t in range(nb):
                    dmin = math.inf
                    dmax = -math.inf
                    x0 = pa[b, q, s, 0, 0] - pb[b, q, t, 0, 0]
                    y0 = pa[b, q, s, 0, 1] - pb[b, q, t, 0, 1]
                    for j in range(L - 1):
                        x1 = pa[b, q, s, j + 1, 0] - pb[b, q, t, j + 1, 0]
                        y1 = pa[b, q, s, j + 1, 1] - pb[b, q, t, j + 1, 1]
                        dx, dy = x1 - x0, y1 - y0
                        dd = dx * dx + dy * dy
                        tt = -(x0 * dx + y0 * dy) / (dd if dd > 0.0 else 1.0)
                        tt = min(max(tt, 0.0), 1.0)
                        ex, ey = x0 + tt * dx, y0 + tt * dy
                        g = pm[b, q, j]
                        d = math.sqrt(ex * ex + ey * ey) - g
                        if d < dmin:
                            dmin = d
                        d = math.sqrt(x1 * x1 + y1 * y1) + g
                        if d > dmax:
                            dmax = d
                        x0, y0 = x1, y1
                    rx = va[b, q, s, 0] - vb[b, q, t, 0]
                    ry = va[b, q, s, 1] - vb[b, q, t, 1]
                    rr = rx * rx + ry * ry
                    tt = -(x0 * rx + y0 * ry) / (rr if rr > 0.0 else 1.0)
                    tt = max(tt, 0.0)
                    ex, ey = x0 + tt * rx, y0 + tt * ry
                    d = math.sqrt(ex * ex + ey * ey) - pm[b, q, L - 2]
                    if d < dmin:
                        dmin = d
                    out[b, q, s, t] = max(c_low - dmin, 0.0) + max(dmax - c_high, 0.0)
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
