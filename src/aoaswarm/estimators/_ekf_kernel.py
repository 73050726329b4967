r"""Compiled arithmetic of the EKF's sequential scalar updates (:mod:`.ekf`), bit for bit.

:meth:`aoaswarm.estimators.ekf.EKF.update` (one linearization, the range-dependent noise of
:class:`aoaswarm.core.noise.RangeDependentNoise`) runs each scalar update of its reference
numpy code (``_scalar_update`` with ``_linearize`` / ``_linearize_scatter``) as these
kernels: the same IEEE operations (``+ - * /``, ``sqrt``) in the same order on each run's
scalars, so the results are equal to the last bit. The two transcendental functions of an
update, ``arctan2`` of the innovation and ``log`` of the scatter's variance, stay numpy
calls on the same contiguous arrays the reference passes them (numpy's SIMD versions differ
from libm's in the last ulp on some CPUs), between a ``*_pre`` kernel that forms their
arguments and a ``*_post`` kernel that does the update:

.. math::
    K = P H^T / (H P H^T + R), \quad x \leftarrow x + K\nu, \quad
    P \leftarrow \tfrac12 (P' + P'^T), \ P' = T - (T H^T) K^T + (R K) K^T,\ T = P - K (P H^T)^T.

Layout: batch last, ``xt (n, B)``, ``Pt (n, n, B)`` (updated in place), sensors ``s (B, M,
2)``, ``j`` the sensor; ``prm = [min_range**2, r0, beta, floor, 2 beta]``.

Everything the kernels call is in this module: numba's disk cache does not notice a change
in another module that a cached function calls.
"""

from __future__ import annotations

import math

import numba
import numpy as np


@numba.njit(cache=True, inline="always", error_model="numpy")
def _variance(r, prm):
    """``where(r > r0, beta r r, floor)`` (``RangeDependentNoise.variance``)."""
    return prm[2] * r * r if r > prm[1] else prm[3]


@numba.njit(cache=True, inline="always", error_model="numpy")
def _update2(xt, Pt, b, h0, h1, nu, R, use):
    """:func:`_update` for ``n = 2`` on scalars (the same operations)."""
    p00, p01, p10, p11 = Pt[0, 0, b], Pt[0, 1, b], Pt[1, 0, b], Pt[1, 1, b]
    ph0 = p00 * h0 + p01 * h1
    ph1 = p10 * h0 + p11 * h1
    S = h0 * ph0 + h1 * ph1 + R
    g = (1.0 if use else 0.0) / S
    k0, k1 = ph0 * g, ph1 * g
    xt[0, b] = xt[0, b] + k0 * nu
    xt[1, b] = xt[1, b] + k1 * nu
    t00, t01 = p00 - k0 * ph0, p01 - k0 * ph1
    t10, t11 = p10 - k1 * ph0, p11 - k1 * ph1
    th0 = t00 * h0 + t01 * h1
    th1 = t10 * h0 + t11 * h1
    q00 = t00 - th0 * k0 + (R * k0) * k0
    q01 = t01 - th0 * k1 + (R * k0) * k1
    q10 = t10 - th1 * k0 + (R * k1) * k0
    q11 = t11 - th1 * k1 + (R * k1) * k1
    Pt[0, 0, b] = 0.5 * (q00 + q00)
    Pt[0, 1, b] = 0.5 * (q01 + q10)
    Pt[1, 0, b] = 0.5 * (q10 + q01)
    Pt[1, 1, b] = 0.5 * (q11 + q11)
    return nu * nu / S


@numba.njit(cache=True, inline="always", error_model="numpy")
def _update(xt, Pt, b, h0, h1, nu, R, use, ph, K, T, th):
    """One Joseph-form scalar update of run ``b``; returns ``nu^2 / S``."""
    n = xt.shape[0]
    if n == 2:
        return _update2(xt, Pt, b, h0, h1, nu, R, use)
    for i in range(n):
        ph[i] = Pt[i, 0, b] * h0 + Pt[i, 1, b] * h1
    S = h0 * ph[0] + h1 * ph[1] + R
    g = (1.0 if use else 0.0) / S
    for i in range(n):
        K[i] = ph[i] * g
        xt[i, b] = xt[i, b] + K[i] * nu
    for i in range(n):
        for k in range(n):
            T[i, k] = Pt[i, k, b] - K[i] * ph[k]
        th[i] = T[i, 0] * h0 + T[i, 1] * h1
    for i in range(n):
        for k in range(n):
            T[i, k] = T[i, k] - th[i] * K[k] + (R * K[i]) * K[k]
    for i in range(n):
        for k in range(n):
            Pt[i, k, b] = 0.5 * (T[i, k] + T[k, i])
    return nu * nu / S


@numba.njit(cache=True, error_model="numpy")
def bearing_pre(xt, s, cz, sz, j, num, den):
    """Arguments of the innovation ``arctan2(num, den)`` about the current estimate."""
    for b in range(xt.shape[1]):
        dx = xt[0, b] - s[b, j, 0]
        dy = xt[1, b] - s[b, j, 1]
        num[b] = sz[b, j] * dx - cz[b, j] * dy
        den[b] = cz[b, j] * dx + sz[b, j] * dy


@numba.njit(cache=True, error_model="numpy")
def bearing_post(xt, Pt, s, m, j, nu, prm, n_samples, nis, ok_out):
    """Bearing ``j``'s update with innovation ``nu (B,)``; NIS and usable flag per run."""
    n = xt.shape[0]
    ph, K, th = np.empty(n), np.empty(n), np.empty(n)
    T = np.empty((n, n))
    c = prm[0]
    for b in range(xt.shape[1]):
        dx = xt[0, b] - s[b, j, 0]
        dy = xt[1, b] - s[b, j, 1]
        r2 = dx * dx + dy * dy
        ok = r2 >= c
        if r2 < c:
            r2 = c
        R = _variance(math.sqrt(r2), prm) / n_samples
        use = m[b, j] and ok
        d = _update(xt, Pt, b, -dy / r2, dx / r2, nu[b], R, use, ph, K, T, th)
        nis[b, j] = d if use else np.nan
        ok_out[b] = ok


@numba.njit(cache=True, error_model="numpy")
def scatter_pre(xt, s, j, prm, var):
    """``sigma^2(r)`` at the current estimate (argument of numpy's ``log``)."""
    c = prm[0]
    for b in range(xt.shape[1]):
        dx = xt[0, b] - s[b, j, 0]
        dy = xt[1, b] - s[b, j, 1]
        r2 = dx * dx + dy * dy
        var[b] = _variance(math.sqrt(r2 if not r2 < c else c), prm)


@numba.njit(cache=True, error_model="numpy")
def scatter_post(xt, Pt, s, log_s, m_s, j, log_var, prm, c_mean, r_log):
    """Scatter ``j``'s update (``log S = log sigma^2(r) + c``) with ``log_var = log(var)``."""
    n = xt.shape[0]
    ph, K, th = np.empty(n), np.empty(n), np.empty(n)
    T = np.empty((n, n))
    c = prm[0]
    for b in range(xt.shape[1]):
        dx = xt[0, b] - s[b, j, 0]
        dy = xt[1, b] - s[b, j, 1]
        r2 = dx * dx + dy * dy
        ok = r2 >= c
        r = math.sqrt(r2 if not r2 < c else c)
        var = _variance(r, prm)
        dvar = prm[4] * r if r > prm[1] else 0.0
        g = dvar / (var * r)
        nu = log_s[b, j] - (log_var[b] + c_mean)
        _update(xt, Pt, b, g * dx, g * dy, nu, r_log, m_s[b, j] and ok, ph, K, T, th)
