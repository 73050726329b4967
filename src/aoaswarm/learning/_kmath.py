r"""Scalar math for the compiled DCAG kernels (:mod:`aoaswarm.learning._kernels`).

numba-compiled scalar functions (plain ``njit``: LLVM inlines them into the kernels, and
they compile faster than ``inline="always"``) replacing the libm calls that dominate the
per-step work, each within 1-2 ulp (float64) of the library functions and falling back to
them outside the range where the fast form is exact enough:

- :func:`sincos`: sine and cosine of one argument (the FreeBSD/musl kernels after a
  two-round Cody-Waite reduction by :math:`\pi/2`; 1 ulp), ~5x faster than ``math.sin`` +
  ``math.cos`` here and vectorizable;
- :func:`atan2`: the Cephes rational approximation (<= 2 ulp), ~5x faster than libm;
- :func:`exp_neg`: :math:`e^x` for :math:`x \\le 0` (Cody-Waite reduction by
  :math:`\\ln 2`, a degree-12 polynomial, the power of two from its bits; <= 2 ulp; 0 below
  -708, where the float32 features round to 0 anyway), ~3x faster than ``math.exp``;
- :func:`norm`: :math:`\sqrt{x^2 + y^2}` (<= 1 ulp; ``math.hypot`` below/above the range
  where the squares underflow/overflow), ~20x faster than ``math.hypot``;
- :func:`wrap_pi`, :func:`wrap_2pi`: the exact formulas of
  :func:`aoaswarm.core.angles.wrap_pi` / ``wrap_2pi`` (``np.mod`` semantics), bit for bit.

The constants are those of FreeBSD's ``k_sin.c`` / ``k_cos.c`` / ``e_rem_pio2.c`` and
Cephes' ``atan.c``.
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
