r"""Compiled (numba) DCAG decision step: features, decoding and the safety filter.

The numpy implementations stay the documented reference
(:func:`aoaswarm.learning.features.encode_checked`, :func:`~aoaswarm.learning.features.decode`,
:func:`aoaswarm.planners.dcag.safety_filter`); these kernels compute the same quantities run
by run and agent by agent in one pass, without numpy's per-call overhead, for the run-time
path :meth:`aoaswarm.learning.policy.DCAGPolicy.decide_checked` and
:class:`aoaswarm.planners.dcag.DCAGPlanner`. onnxruntime still evaluates the networks between
:func:`encode` and :func:`decide`.

Agreement with the reference: the float32 features are equal except where a 1-2 ulp float64
difference of ``sqrt``/``sin``/``cos``/``atan2``/``exp`` (:mod:`._kmath` vs numpy's own SIMD
routines, which differ between machines too) crosses a float32 rounding boundary (about one
value in 10^8; then one float32 ulp apart); class decisions are then equal, continuous heads
equal to ~1e-15 rad, and the safety filter takes the same decisions except at exact ties of
its tolerances. Locality is structural: agent ``a``'s row reads ``[b, a]`` slices only.

Compiled on first use and cached on disk (``cache=True``, numba's cache directory): the
first call in a fresh environment compiles for a few seconds, later processes load in
~0.1 s.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from ._kmath import INV_PI, atan2, cis_into, exp_neg, norm, sincos, wrap_2pi, wrap_pi

#: head codes of :func:`decide`
HEAD_CODES = {"classes": 0, "dual": 1, "sincos": 2}


@numba.njit(cache=True, error_model="numpy")
def encode_improved(lp, lh, le, prm, out, cs):
    """Improved-mode features (:func:`aoaswarm.learning.features.encode_checked`).

    ``lp (B, M, M, 2)``, ``lh (B, M, M)``, ``le (B, M, 2)`` float64 C-contiguous;
    ``prm = [1 / R_h, R_h, R_l, c_l, -1 / (5 v0 T)]``; writes ``out (B, M, F)`` (float32)
    and ``cs (2, B, M, M)`` = cos, sin of ``lh`` (for :func:`decide`).
    """
    b_n, m = lp.shape[0], lp.shape[1]
    inv_rh, r_high, r_low, c_low, k_prox = prm[0], prm[1], prm[2], prm[3], prm[4]
    cis_into(lh.reshape(-1), cs[0].reshape(-1), cs[1].reshape(-1))
    for b in range(b_n):
        for a in range(m):
            ex, ey = le[b, a, 0], le[b, a, 1]
            px, py = lp[b, a, a, 0], lp[b, a, a, 1]
            dx, dy = ex - px, ey - py
            r = norm(dx, dy)
            inv = 1.0 / r  # numpy divides complex by real through the reciprocal
            c0, s0 = dx * inv, dy * inv  # e^{i phi_a}
            hc, hs = cs[0, b, a, a], cs[1, b, a, a]
            rc = hc * c0 + hs * s0  # e^{i u_a} * conj(e^{i phi_a})
            rsn = hs * c0 - hc * s0
            rs = r * inv_rh
            o = out[b, a]
            o[0] = rs
            o[1] = exp_neg(max(rs * r_high - r_low, 0.0) * k_prox)
            o[2] = rc
            o[3] = rsn
            o[4] = atan2(rsn, rc) * INV_PI
            col = 5
            for j in range(m):
                if j == a:
                    continue
                qx, qy = lp[b, a, j, 0], lp[b, a, j, 1]
                dx, dy = ex - qx, ey - qy
                r = norm(dx, dy)
                inv = 1.0 / r
                wx, wy = dx * inv, dy * inv
                hc, hs = cs[0, b, a, j], cs[1, b, a, j]
                o[col] = r * inv_rh
                o[col + 1] = wx * c0 + wy * s0
                o[col + 2] = wy * c0 - wx * s0
                o[col + 3] = hc * c0 + hs * s0
                o[col + 4] = hs * c0 - hc * s0
                o[col + 5] = exp_neg(max(norm(qx - px, qy - py) - c_low, 0.0) * k_prox)
                col += 6


@numba.njit(cache=True, error_model="numpy")
def encode_paper(lp, le, prm, out):
    """Paper-mode features ``[r / R_h, wrap_pi(phi), wrap_2pi(phi)]`` per UAV, self first.

    ``prm[0] = 1 / R_h``; writes ``out (B, M, 3 M)`` (float32).
    """
    b_n, m = lp.shape[0], lp.shape[1]
    inv_rh = prm[0]
    for b in range(b_n):
        for a in range(m):
            ex, ey = le[b, a, 0], le[b, a, 1]
            o = out[b, a]
            col = 3
            for j in range(m):
                dx, dy = ex - lp[b, a, j, 0], ey - lp[b, a, j, 1]
                phi = atan2(dy, dx)
                k = 0 if j == a else col
                o[k] = norm(dx, dy) * inv_rh
                o[k + 1] = wrap_pi(phi)
                o[k + 2] = wrap_2pi(phi)
                if j != a:
                    col += 3


@numba.njit(inline="always", cache=True, error_model="numpy")
def _argmax_seq(o):
    """``np.argmax`` of a 1-d array: the first maximum, or the first nan."""
    k = 0
    best = o[0]
    if not math.isnan(best):
        for i in range(1, o.shape[0]):
            x = o[i]
            if x > best:
                best, k = x, i
            elif math.isnan(x):
                return i
    return k


@numba.njit(inline="always", cache=True, error_model="numpy")
def _argmax(o):
    """:func:`_argmax_seq` in four interleaved chains (shorter dependency chains)."""
    n = o.shape[0]
    if n < 8:
        return _argmax_seq(o)
    b0, b1, b2, b3 = o[0], o[1], o[2], o[3]
    k0, k1, k2, k3 = 0, 1, 2, 3
    bad = (b0 != b0) | (b1 != b1) | (b2 != b2) | (b3 != b3)
    i = 4
    while i + 4 <= n:
        x0, x1, x2, x3 = o[i], o[i + 1], o[i + 2], o[i + 3]
        bad |= (x0 != x0) | (x1 != x1) | (x2 != x2) | (x3 != x3)
        if x0 > b0:
            b0, k0 = x0, i
        if x1 > b1:
            b1, k1 = x1, i + 1
        if x2 > b2:
            b2, k2 = x2, i + 2
        if x3 > b3:
            b3, k3 = x3, i + 3
        i += 4
    while i < n:
        x = o[i]
        bad |= x != x
        if x > b0:
            b0, k0 = x, i
        i += 1
    if bad:
        return _argmax_seq(o)
    # the largest of the four, the smallest index among equal ones
    if b1 > b0 or (b1 == b0 and k1 < k0):
        b0, k0 = b1, k1
    if b2 > b0 or (b2 == b0 and k2 < k0):
        b0, k0 = b2, k2
    if b3 > b0 or (b3 == b0 and k3 < k0):
        b0, k0 = b3, k3
    return k0


@numba.njit(inline="always", cache=True, error_model="numpy")
def _proposal(o, head, dec_off, u_max, cur):
    """Decoded next heading of one agent from its outputs ``o (O,)`` (float32)."""
    if head == 0:  # classes: the candidate turn of the largest logit
        return wrap_pi(cur + dec_off[_argmax(o)])
    x0, x1 = np.float64(o[0]), np.float64(o[1])
    if head == 1:  # dual: circular mean of the two outputs read as angles
        d = wrap_pi(math.atan2(math.sin(x0) + math.sin(x1), math.cos(x0) + math.cos(x1)) - cur)
    else:  # sincos
        d = math.atan2(x0, x1)
    d = min(max(d, -u_max), u_max) if not math.isnan(d) else d
    return wrap_pi(cur + d)


@numba.njit(inline="always", cache=True, error_model="numpy")
def _excess(d, lo, hi):
    """``max(lo - d, 0) + max(d - hi, 0)`` (numpy's ``maximum`` order of terms)."""
    return max(lo - d, 0.0) + max(d - hi, 0.0)


#: offsets into the packed parameters of :func:`decide` (see :func:`decide_params`)
_D_HEAD, _D_SAFETY, _D_UMAX, _D_NDEC, _D_NCAND, _D_SPRM = 0, 1, 2, 3, 4, 5
_N_SPRM = 9


def decide_params(head: str, dec_off, u_max: float, safety=None) -> np.ndarray:
    """Packed float64 parameters of :func:`decide`.

    ``[head code, safety flag, u_max, n_dec, n_cand, sprm (9), dec_off (n_dec), cand_off
    (n_cand)]``; ``safety``: ``(sprm, cand_off)`` of
    :func:`aoaswarm.planners.dcag.safety_params` or ``None`` (no filter).
    """
    dec_off = np.asarray(dec_off, dtype=np.float64).ravel()
    sprm, cand = safety if safety is not None else (np.zeros(_N_SPRM), np.zeros(1))
    sprm = np.asarray(sprm, dtype=np.float64).ravel()
    cand = np.asarray(cand, dtype=np.float64).ravel()
    if sprm.size != _N_SPRM or cand.size < 1:
        raise ValueError("`safety` must be (sprm of 9 values, at least one candidate turn)")
    head_flag = [HEAD_CODES[head], float(safety is not None), u_max, dec_off.size, cand.size]
    out = np.concatenate([np.array(head_flag, dtype=np.float64), sprm, dec_off, cand])
    out.flags.writeable = False
    return out


@numba.njit(cache=True, error_model="numpy")
def decide(outputs, lp, lh, le, cs, prm, u):
    """Decoded and (if flagged) safety-filtered next headings ``u (B, M)`` (float64).

    ``outputs (B, M, O)`` float32 network outputs; ``cs (2, B, M, M)``: cos and sin of ``lh``
    (from :func:`encode_improved` or :func:`cis_into`; read only by the filter); ``prm``:
    :func:`decide_params`, whose ``sprm = [v0 T, lo, hi, (lo + hi) / 2, (hi - lo) / 2,
    (R_l + R_h) / 2, (R_h - R_l) / 2, R_l, R_h]`` holds the widened anti-collision /
    narrowed comms distances ``lo``/``hi`` and the range envelope.
    """
    b_n, m = lp.shape[0], lp.shape[1]
    head, safety, u_max = int(prm[_D_HEAD]), prm[_D_SAFETY] != 0.0, prm[_D_UMAX]
    n_dec, n = int(prm[_D_NDEC]), int(prm[_D_NCAND])
    sp = prm[_D_SPRM : _D_SPRM + _N_SPRM]
    step, lo, hi, c_pair, h_pair = sp[0], sp[1], sp[2], sp[3], sp[4]
    c_own, h_own, r_low, r_high = sp[5], sp[6], sp[7], sp[8]
    dec_off = prm[_D_SPRM + _N_SPRM : _D_SPRM + _N_SPRM + n_dec]
    cand_off = prm[_D_SPRM + _N_SPRM + n_dec : _D_SPRM + _N_SPRM + n_dec + n]
    zq = np.empty((m, 2))  # agent a's extrapolation of each UAV (its estimate for itself)
    viol = np.empty(n)
    cand = np.empty(n)
    for b in range(b_n):
        for a in range(m):
            cur = lh[b, a, a]
            ua = _proposal(outputs[b, a], head, dec_off, u_max, cur)
            u[b, a] = ua
            if not safety:
                continue
            px, py = lp[b, a, a, 0], lp[b, a, a, 1]
            for j in range(m):
                if j == a:
                    zq[j, 0], zq[j, 1] = le[b, a, 0], le[b, a, 1]
                else:
                    zq[j, 0] = cs[0, b, a, j] * step + lp[b, a, j, 0]
                    zq[j, 1] = cs[1, b, a, j] * step + lp[b, a, j, 1]
            s, c = sincos(ua)
            nx, ny = c * step + px, s * step + py
            hit = False
            for j in range(m):
                d = norm(nx - zq[j, 0], ny - zq[j, 1])
                if j == a:
                    hit |= abs(d - c_own) > h_own
                else:
                    hit |= abs(d - c_pair) > h_pair
            if not hit:
                continue
            # the proposal is predicted infeasible: the candidate of least violation
            best = math.inf
            for k in range(n):
                h = wrap_pi(cur + cand_off[k])
                cand[k] = h
                s, c = sincos(h)
                nx, ny = px + step * c, py + step * s
                v = _excess(norm(nx - zq[a, 0], ny - zq[a, 1]), r_low, r_high)
                pv = 0.0
                for j in range(m):
                    if j != a:
                        pv += _excess(norm(nx - zq[j, 0], ny - zq[j, 1]), lo, hi)
                v = v + pv
                viol[k] = v
                if not math.isnan(best) and (v < best or math.isnan(v)):
                    best = v  # np.min: a nan wins
            # among those within 1e-9 m of it, the closest to the proposal (first on ties)
            kbest, score = 0, math.inf
            for k in range(n):
                if viol[k] <= best + 1e-9:
                    sc = abs(wrap_pi(cand[k] - ua))
                    if sc < score or (math.isnan(sc) and not math.isnan(score)):
                        kbest, score = k, sc  # np.argmin: the first nan wins
            u[b, a] = cand[kbest]
