r"""Compiled (numba) DCAG decision step: features, decoding and the safety filter.

The numpy implementations stay the documented reference
(:func:`.features.encode_checked`, :func:`.features.decode`,
:func:`.filter.safety_filter`); these kernels compute the same quantities run
by run and agent by agent in one pass, without numpy's per-call overhead, for the run-time
path :meth:`aoaswarm.planners.dcag.policy.DCAGPolicy.decide_checked` and
:class:`aoaswarm.planners.dcag.DCAGPlanner`. onnxruntime still evaluates the networks between
:func:`encode_improved` / :func:`encode_paper` and :func:`decide`.

Agreement with the reference: the float32 features are equal except where a 1-2 ulp float64
difference of ``sqrt``/``sin``/``cos``/``atan2``/``exp`` (the functions below vs numpy's own
SIMD routines, which differ between machines too) crosses a float32 rounding boundary (expected
about once in 10^8 values, then one float32 ulp apart; none in the 5.7e6 values checked
here); class decisions are then equal, continuous heads equal to ~1e-15 rad (1 ulp of
``math.atan2``), and the safety filter takes the same decisions except at exact ties of its
tolerances. Locality is structural: agent ``a``'s row reads ``[b, a]`` slices only.

Compiled on first use and cached on disk (``cache=True``, numba's cache directory: next to
this file, else the user's cache): the first use in a fresh environment compiles for ~5 s
(~0.4 s more for the paper mode), later processes pay ~0.6 s (numba's import and start-up),
in :meth:`~aoaswarm.planners.dcag.DCAGPlanner.reset`, outside the timed steps.

The scalar math below replaces the libm calls that dominated the per-step work; plain
``njit`` functions (LLVM inlines them into the kernels; they compile faster than
``inline="always"``), each within 1-2 ulp (float64) of libm, falling back to it outside the
range where the fast form is exact enough (speed-ups measured in loops on this VM):

- :func:`sincos`: sine and cosine of one argument (the FreeBSD/musl kernels after a
  two-round Cody-Waite reduction by :math:`\pi/2`; 1 ulp), ~3 ns in :func:`cis_into` vs
  ~31 ns for ``math.sin`` + ``math.cos``;
- :func:`atan2`: the Cephes rational approximation with selects instead of branches
  (<= 2 ulp), ~1.6x faster than libm;
- :func:`exp_neg`: :math:`e^x` for :math:`x \le 0` (Cody-Waite reduction by :math:`\ln 2`,
  a degree-12 polynomial, the power of two from its bits; <= 2 ulp; 0 below -708, where the
  float32 features round to 0 anyway), ~2.5x faster than ``math.exp``;
- :func:`norm`: :math:`\sqrt{x^2 + y^2}` (<= 1 ulp; ``math.hypot`` where the squares
  underflow/overflow), ~20x faster than ``math.hypot``;
- :func:`wrap_pi`, :func:`wrap_2pi`: the exact formulas of
  :func:`aoaswarm.core.angles.wrap_pi` / ``wrap_2pi`` (``np.mod`` semantics), bit for bit.

The constants are those of FreeBSD's ``k_sin.c`` / ``k_cos.c`` / ``e_rem_pio2.c`` and
Cephes' ``atan.c``.

Everything is in this one module because numba's cache does not notice a change in another
module that a cached function calls.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic

TWO_PI = 2.0 * math.pi  # = aoaswarm.core.angles.TWO_PI
INV_PI = 1.0 / math.pi

# -- sin / cos ---------------------------------------------------------------------------
#: arguments beyond this use libm (the reduction below is exact for |n| < 2**20)
SINCOS_LIMIT = 4.0e5
_INVPIO2 = 6.36619772367581382433e-01
_PIO2_1 = 1.57079632673412561417e00  # first 33 bits of pi/2
_PIO2_2 = 6.07710050630396597660e-11  # second 33 bits
_PIO2_2T = 2.02226624879595063154e-21  # pi/2 - (_PIO2_1 + _PIO2_2)
_TOINT = 1.5 / 2.220446049250313e-16  # adding and subtracting it rounds to an integer
_S1, _S2, _S3 = -1.66666666666666324348e-01, 8.33333333332248946124e-03, -1.98412698298579493134e-04
_S4, _S5, _S6 = 2.75573137070700676789e-06, -2.50507602534068634195e-08, 1.58969099521155010221e-10
_C1, _C2, _C3 = 4.16666666666666019037e-02, -1.38888888888741095749e-03, 2.48015872894767294178e-05
_C4, _C5, _C6 = -2.75573143513906633035e-07, 2.08757232129817482790e-09, -1.13596475577881948265e-11


@numba.njit(cache=True, error_model="numpy")
def sincos_fast(x):
    """``(sin x, cos x)`` for ``|x| < SINCOS_LIMIT`` (garbage beyond: see :func:`sincos`)."""
    fn = x * _INVPIO2 + _TOINT - _TOINT  # nearest multiple of pi/2
    n = int(fn) & 3
    t = x - fn * _PIO2_1
    w = fn * _PIO2_2
    r = t - w
    w = fn * _PIO2_2T - ((t - r) - w)
    y0 = r - w  # reduced argument y0 + y1 in [-pi/4, pi/4]
    y1 = (r - y0) - w
    z = y0 * y0
    w = z * z
    rs = _S2 + z * (_S3 + z * _S4) + z * w * (_S5 + z * _S6)
    v = z * y0
    s = y0 - ((z * (0.5 * y1 - v * rs) - y1) - v * _S1)
    rc = z * (_C1 + z * (_C2 + z * _C3)) + w * w * (_C4 + z * (_C5 + z * _C6))
    hz = 0.5 * z
    w = 1.0 - hz
    c = w + (((1.0 - w) - hz) + (z * rc - y0 * y1))
    a = c if n & 1 else s
    b = s if n & 1 else c
    return (-a if n & 2 else a), (-b if (n + 1) & 2 else b)


@numba.njit(cache=True, error_model="numpy")
def sincos(x):
    """``(sin x, cos x)``, any ``x`` (libm beyond ``SINCOS_LIMIT``, for inf and nan)."""
    if abs(x) < SINCOS_LIMIT:
        return sincos_fast(x)
    return math.sin(x), math.cos(x)


@numba.njit(cache=True, error_model="numpy")
def cis_into(angles, cos_out, sin_out):
    """``cos_out[i], sin_out[i] = cos, sin(angles[i])`` for flat ``(N,)`` arrays.

    One branch-free (vectorizable) pass, then libm for the rare out-of-range entries.
    """
    ok = True
    for i in range(angles.size):
        x = angles[i]
        ok &= abs(x) < SINCOS_LIMIT
        s, c = sincos_fast(x)
        cos_out[i] = c
        sin_out[i] = s
    if not ok:
        for i in range(angles.size):
            x = angles[i]
            if not abs(x) < SINCOS_LIMIT:
                cos_out[i] = math.cos(x)
                sin_out[i] = math.sin(x)


# -- atan2 -------------------------------------------------------------------------------
_T3P8 = 2.41421356237309504880  # tan(3 pi / 8)
_MOREBITS = 6.123233995736765886130e-17  # pi/2 - float(pi/2)
_P0, _P1, _P2 = -8.750608600031904122785e-01, -1.615753718733365076637e01, -7.50085579231470467e01
_P3, _P4 = -1.228866684490136173410e02, -6.485021904942025371773e01
_Q0, _Q1, _Q2 = 2.485846490142306297962e01, 1.650270098316988542046e02, 4.32881060491290266895e02
_Q3, _Q4 = 4.853903996359136964868e02, 1.945506571482613964425e02


@numba.njit(cache=True, error_model="numpy")
def _atan(x):
    """Cephes ``atan`` (any sign), written with selects instead of branches."""
    t = abs(x)
    big = t > _T3P8
    mid = t > 0.66
    inv = -1.0 / t
    rat = (t - 1.0) / (t + 1.0)
    xr = inv if big else (rat if mid else t)
    y = 0.5 * math.pi if big else (0.25 * math.pi if mid else 0.0)
    extra = _MOREBITS if big else (0.5 * _MOREBITS if mid else 0.0)
    z = xr * xr
    p = (((_P0 * z + _P1) * z + _P2) * z + _P3) * z + _P4
    q = ((((z + _Q0) * z + _Q1) * z + _Q2) * z + _Q3) * z + _Q4
    y = y + (xr * (z * p / q) + xr + extra)
    return -y if x < 0.0 else y


@numba.njit(cache=True, error_model="numpy")
def atan2(y, x):
    """``atan2(y, x)`` in :math:`[-\\pi, \\pi]` (libm for zeros, inf and nan)."""
    if x == 0.0 or y == 0.0 or not (abs(x) < math.inf and abs(y) < math.inf):
        return math.atan2(y, x)
    z = _atan(y / x)
    w = 0.0 if x > 0.0 else (math.pi if y > 0.0 else -math.pi)
    return z + w


# -- exp ---------------------------------------------------------------------------------
_LN2HI = 6.93147180369123816490e-01  # ln 2 in 32 bits: k * _LN2HI is exact
_LN2LO = 1.90821492927058770002e-10
_INVLN2 = 1.44269504088896338700e00
_E2, _E3, _E4, _E5, _E6, _E7, _E8, _E9, _E10, _E11, _E12 = (
    1.0 / math.factorial(i) for i in range(2, 13)
)


@intrinsic
def _bits_as_f64(typingctx, bits):
    """The float64 whose IEEE bits are the int64 ``bits``."""

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.DoubleType())

    return types.float64(types.int64), codegen


@numba.njit(cache=True, error_model="numpy")
def exp_neg(x):
    """:math:`e^x` for ``x <= 0`` (0 for ``x < -708``; nan for nan)."""
    xc = x if x > -708.0 else -708.0
    k = xc * _INVLN2 + _TOINT - _TOINT
    r = (xc - k * _LN2HI) - k * _LN2LO  # |r| <= ln(2) / 2
    r2 = r * r
    r4 = r2 * r2
    t = (_E2 + r * _E3) + r2 * (_E4 + r * _E5)
    t += r4 * ((_E6 + r * _E7) + r2 * (_E8 + r * _E9) + r4 * ((_E10 + r * _E11) + r2 * _E12))
    y = (1.0 + (r + r2 * t)) * _bits_as_f64((np.int64(k) + 1023) << 52)
    return y if x >= -708.0 else (0.0 if x < -708.0 else x)


# -- norm, wrapping ----------------------------------------------------------------------
@numba.njit(cache=True, error_model="numpy")
def norm(x, y):
    """:math:`\\sqrt{x^2 + y^2}` (``math.hypot`` where the squares leave the normal range)."""
    s = x * x + y * y
    if 1e-290 < s < 1e290:
        return math.sqrt(s)
    return math.hypot(x, y)


@numba.njit(cache=True, error_model="numpy")
def mod_2pi(x):
    """``np.mod(x, 2 pi)`` (fmod, then the sign of the divisor; an exact ``+0`` for 0)."""
    if 0.0 <= x < TWO_PI:  # fmod(x, 2 pi) == x: skip the libm call
        return x + 0.0
    if -TWO_PI < x < 0.0:
        return x + TWO_PI
    m = np.fmod(x, TWO_PI)
    if m < 0.0:
        m += TWO_PI
    elif m == 0.0:
        m = 0.0
    return m


@numba.njit(cache=True, error_model="numpy")
def wrap_pi(a):
    """:func:`aoaswarm.core.angles.wrap_pi`, bit for bit."""
    w = math.pi - mod_2pi(math.pi - a)
    return w + TWO_PI if w <= -math.pi else w


@numba.njit(cache=True, error_model="numpy")
def wrap_2pi(a):
    """:func:`aoaswarm.core.angles.wrap_2pi`, bit for bit."""
    w = mod_2pi(a)
    return 0.0 if w >= TWO_PI else w


# -- the kernels ---------------------------------------------------------------------------
#: head codes of :func:`decide`
HEAD_CODES = {"classes": 0, "dual": 1, "sincos": 2}


@numba.njit(cache=True, error_model="numpy")
def encode_improved(lp, lh, le, prm, out, cs):
    """Improved-mode features (:func:`aoaswarm.planners.dcag.features.encode_checked`).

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
