r"""Compiled (numba) features of the size-independent policy (:mod:`.setpolicy`).

:func:`set_features_into` fills the float32 own rows ``(B, M, 5)``, neighbour rows
``(B, M, M-1, 7)`` and mask ``(B, M, M-1)`` that :func:`.setpolicy.set_features` (numpy, the
reference) computes, run by run and agent by agent, with the same operations in the same
order on float64 scalars: ``math.hypot`` for the complex magnitudes (numpy's ``abs`` of a
complex), the complex products written out, ``math.atan2`` for ``np.angle``. The float64
values agree with numpy's to 1-2 ulp (numpy's SIMD ``exp``/``sin``/``cos`` vs libm), so the
float32 features are equal except where such a difference crosses a float32 rounding
boundary (then one float32 ulp apart; the test bounds it).

Everything the kernel calls is in this module: numba's disk cache does not notice a change
in another module that a cached function calls.
"""

from __future__ import annotations

import math

import numba
import numpy as np


@numba.njit(cache=True, error_model="numpy")
def set_features_into(lp, lh, le, heard, use_heard, prm, own, nbr, mask):
    """Own, neighbour and mask rows (float32) of :func:`.setpolicy.set_features`.

    ``lp (B, M, M, 2)``, ``lh (B, M, M)``, ``le (B, M, 2)`` float64 local views;
    ``heard (B, M, M)`` bool, read if ``use_heard``; ``prm = [R_h, R_l, c_l, k]`` with
    ``k = -1 / (PROXIMITY_STEPS v0 T)``.
    """
    b_n, m = lp.shape[0], lp.shape[1]
    r_high, r_low, c_low, k = prm[0], prm[1], prm[2], prm[3]
    wx = np.empty(m)
    wy = np.empty(m)
    rr = np.empty(m)
    for b in range(b_n):
        for a in range(m):
            ex, ey = le[b, a, 0], le[b, a, 1]
            for j in range(m):
                dx = ex - lp[b, a, j, 0]
                dy = ey - lp[b, a, j, 1]
                r = math.hypot(dx, dy)
                q = r if r > 0 else 1.0
                rr[j], wx[j], wy[j] = r, dx / q, dy / q
            ox, oy = wx[a], -wy[a]  # conj(own w)
            pax, pay = lp[b, a, a, 0], lp[b, a, a, 1]
            ra = rr[a]
            own[b, a, 0] = ra / r_high
            own[b, a, 1] = math.exp(k * max(ra - r_low, 0.0))
            ha = lh[b, a, a]
            hc, hs = math.cos(ha), math.sin(ha)
            re, im = hc * ox - hs * oy, hc * oy + hs * ox
            own[b, a, 2], own[b, a, 3] = re, im
            own[b, a, 4] = math.atan2(im, re) / math.pi
            s = 0
            for j in range(m):
                if j == a:
                    continue
                nbr[b, a, s, 0] = rr[j] / r_high
                nbr[b, a, s, 1] = wx[j] * ox - wy[j] * oy
                nbr[b, a, s, 2] = wx[j] * oy + wy[j] * ox
                h = lh[b, a, j]
                hc, hs = math.cos(h), math.sin(h)
                nbr[b, a, s, 3] = hc * ox - hs * oy
                nbr[b, a, s, 4] = hc * oy + hs * ox
                d = math.hypot(lp[b, a, j, 0] - pax, lp[b, a, j, 1] - pay)
                nbr[b, a, s, 5] = math.exp(k * max(d - c_low, 0.0))
                nbr[b, a, s, 6] = d / r_high
                mask[b, a, s] = 1.0 if (not use_heard or heard[b, a, j]) else 0.0
                s += 1
