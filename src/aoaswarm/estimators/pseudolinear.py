r"""Closed-form pseudo-linear estimators: PLE, bias-compensated PLE, weighted IV (Dogancay).

Each measured bearing :math:`\hat\phi_i` from sensor :math:`s_i` gives one linear equation
in the emitter position :math:`x` with :math:`\hat a_i = (\sin\hat\phi_i, -\cos\hat\phi_i)`:

.. math::
    \hat a_i^T x = \hat a_i^T s_i + \eta_i, \qquad \eta_i = r_i \sin e_i ,

stacked as :math:`\hat A x = \hat b + \eta`. The PLE is the (weighted) least-squares
solution :math:`\hat x = (\hat A^T W \hat A)^{-1}\hat A^T W \hat b`. Because :math:`\hat A`
contains the same noise as :math:`\eta` it is biased; to second order in the bearing errors
(:math:`v_i` the unit vector from :math:`s_i` to :math:`x`, :math:`a_i` its noise-free row,
:math:`\sigma_i^2` the variance of the bearing, :math:`Q = A^T W A`)

.. math::
    E[\hat x] - x \approx Q^{-1}\Big[-\sum_i w_i r_i \sigma_i^2 v_i
    + \sum_i w_i^2 r_i \sigma_i^2 \big(a_i v_i^T + v_i a_i^T\big) Q^{-1} a_i\Big].

The first term dominates when many bearings are stacked; it points from the emitter back
towards the sensors and grows with range (:math:`r_i\sigma_i^2`, and :math:`Q^{-1}` grows as
the angular spread seen from the emitter shrinks), Dogancay (2006). ``bc_ple`` subtracts this
bias evaluated at the estimate; ``wiv`` replaces :math:`\hat A^T` by instrumental variables
:math:`G^T` built from bearings of the current estimate, which are asymptotically
uncorrelated with :math:`\eta` (Dogancay, Signal Processing 85, 2005).

Shapes: ``sensors (..., M, 2)``, ``bearings (..., M)``; the sensors of many time steps may
be stacked along ``M``. Results are :class:`~aoaswarm.estimators.base.EstimateResult`.
"""

from __future__ import annotations

import numpy as np

from ..core._validate import positive_int
from ..errors import InputError
from ._common import (
    CONVERGED,
    DEGENERATE,
    check_inputs,
    check_noise,
    check_per_bearing,
    check_samples,
    message,
    offsets,
    singular,
    solve_sym,
    sym,
)
from .base import EstimateResult

#: relative cut-off of the pseudo-inverse used for degenerate (parallel-line) problems
_PINV_RCOND = 1e-6


def _rows(z):
    return np.sin(z), np.cos(z)


def _normal(s, z, w):
    """Normal equations of the PLE about the sensor centroid.

    Returns the centroid ``(B, 2)``, centred right-hand sides ``b (B, M)``, the matrix
    components ``(q11, q12, q22)`` and the right-hand side ``(p1, p2)``.
    """
    c = s.mean(axis=1)
    sc = s - c[:, None, :]
    sn, cs = _rows(z)
    b = sn * sc[..., 0] - cs * sc[..., 1]
    q11 = (w * sn * sn).sum(-1)
    q12 = -(w * sn * cs).sum(-1)
    q22 = (w * cs * cs).sum(-1)
    p1 = (w * sn * b).sum(-1)
    p2 = -(w * cs * b).sum(-1)
    return c, b, (q11, q12, q22), (p1, p2)


def _solve_ple(s, z, w):
    """Weighted PLE on flattened inputs: ``x (B, 2)``, ``Q`` components, degenerate mask."""
    c, _, (q11, q12, q22), (p1, p2) = _normal(s, z, w)
    x0, x1, bad = solve_sym(q11, q12, q22, p1, p2)
    x = np.stack([x0, x1], axis=-1)
    if np.any(bad):
        # least-norm solution about the centroid: the centroid projected on the common line
        Q = sym(q11[bad], q12[bad], q22[bad])
        rhs = np.stack([p1[bad], p2[bad]], axis=-1)
        x[bad] = np.einsum("bij,bj->bi", np.linalg.pinv(Q, rcond=_PINV_RCOND), rhs)
    return x + c, (q11, q12, q22), bad


def _inv_sym(q11, q12, q22):
    det = q11 * q22 - q12 * q12
    bad = singular(q11, q12, q22)
    inv = 1.0 / np.where(bad, 1.0, det)
    return q22 * inv, -q12 * inv, q11 * inv, bad


def _sandwich(q, mid):
    """``Q^{-1} M Q^{-1}`` for symmetric 2x2 components; ``inf`` where ``Q`` is singular."""
    i11, i12, i22, bad = _inv_sym(*q)
    Qi = sym(i11, i12, i22)
    out = Qi @ sym(*mid) @ Qi
    out[bad] = np.inf
    return out


def _bearing_variance(s, x, noise, n, z, w):
    """Variance of each (mean) bearing at the estimate: from ``noise``, or one common value
    estimated from the pseudo-linear residuals when ``noise`` is None (``nan`` if M <= 2)."""
    dx, dy, r2, _ = offsets(x, s)
    r = np.sqrt(r2)
    if noise is not None:
        return noise.variance(r) / n, dx, dy, r
    sn, cs = _rows(z)
    e = (sn * dx - cs * dy) / r  # = sin(bearing error) at the estimate
    m = s.shape[1]
    var = np.full(x.shape[0], np.nan) if m <= 2 else (e * e).sum(-1) / (m - 2)
    return np.broadcast_to(var[:, None], r.shape), dx, dy, r


def _ple_cov(s, z, w, x, q, noise, n):
    """Covariance of the PLE: first-order sandwich with the pseudo-noise variances
    :math:`r_i^2\\sigma_i^2`; ``inf`` where it cannot be estimated."""
    var, _, _, r = _bearing_variance(s, x, noise, n, z, w)
    sn, cs = _rows(z)
    k = w * w * r * r * np.nan_to_num(var, nan=0.0)
    cov = _sandwich(q, ((k * sn * sn).sum(-1), -(k * sn * cs).sum(-1), (k * cs * cs).sum(-1)))
    unknown = ~np.isfinite(var).all(axis=-1)
    cov[unknown] = np.inf
    return cov


def _result(batch, x, cov, status, n_iter) -> EstimateResult:
    return EstimateResult(
        x=x.reshape(*batch, 2),
        cov=cov.reshape(*batch, 2, 2),
        success=(status == CONVERGED).reshape(batch),
        status=status.reshape(batch),
        message=message(status),
        n_iter=np.broadcast_to(np.asarray(n_iter), status.shape).reshape(batch).copy(),
    )


def _weights(weights, batch, m, default_shape):
    if weights is None:
        return np.ones(default_shape)
    return check_per_bearing("weights", weights, batch, m)


def ple(sensors, bearings, *, weights=None, noise=None, samples=1) -> EstimateResult:
    r"""Pseudo-linear least-squares estimate :math:`(\hat A^T W \hat A)^{-1}\hat A^T W\hat b`.

    Parameters
    ----------
    sensors : array_like, shape (..., M, 2)
        Sensor positions [m] (many steps may be stacked along ``M``).
    bearings : array_like, shape (..., M)
        Measured (mean) bearings [rad]; NaN or inf raise ``ValueError``.
    weights : array_like, shape (..., M), optional
        Non-negative weights :math:`W` (default 1). :math:`w_i = 1/(r_i^2\sigma_i^2)` makes
        the PLE the best linear estimator of the pseudo-linear model.
    noise : NoiseModel, optional
        Only used for ``cov``: with it, the first-order covariance
        :math:`Q^{-1}(\sum_i w_i^2 r_i^2\sigma_i^2 \hat a_i\hat a_i^T)Q^{-1}` at the estimate
        (:math:`\sigma_i^2` = ``noise.variance(r_i) / samples``); without it the residual
        estimate of one common bearing variance (``inf`` for M <= 2).
    samples : int
        Bearing samples averaged into each bearing (``N``).

    Returns
    -------
    EstimateResult
        ``status`` 2 (``success`` False) where :math:`\hat A^T W\hat A` is singular (one
        sensor, all bearings parallel); ``x`` is then the least-norm solution about the
        sensor centroid (finite) and ``cov`` is ``inf``.
    """
    noise = check_noise(noise, required=False)
    n = check_samples(samples)
    batch, s, z = check_inputs(sensors, bearings)
    w = _weights(weights, batch, s.shape[1], z.shape)
    x, q, bad = _solve_ple(s, z, w)
    cov = _ple_cov(s, z, w, x, q, noise, n)
    status = np.where(bad, DEGENERATE, CONVERGED)
    return _result(batch, x, cov, status, 1)


def _bias(s, x_at, q, w, var, *, dx, dy, r):
    """Second-order PLE bias (module docstring) evaluated at ``x_at``, shape ``(B, 2)``."""
    i11, i12, i22, bad = _inv_sym(*q)
    vx, vy = dx / r, dy / r
    ax, ay = vy, -vx  # noise-free row a_i = (sin phi, -cos phi)
    k = w * r * var
    t1x, t1y = -(k * vx).sum(-1), -(k * vy).sum(-1)
    # Q^{-1} a_i, and the scalars v^T Q^{-1} a, a^T Q^{-1} a
    qa_x = i11[:, None] * ax + i12[:, None] * ay
    qa_y = i12[:, None] * ax + i22[:, None] * ay
    va = vx * qa_x + vy * qa_y
    aa = ax * qa_x + ay * qa_y
    k2 = w * w * r * var
    t2x = (k2 * (ax * va + vx * aa)).sum(-1)
    t2y = (k2 * (ay * va + vy * aa)).sum(-1)
    gx, gy = t1x + t2x, t1y + t2y
    b = np.stack([i11 * gx + i12 * gy, i12 * gx + i22 * gy], axis=-1)
    b[bad] = 0.0
    return b


def bc_ple(
    sensors,
    bearings,
    *,
    noise=None,
    samples=1,
    weights=None,
    iterations=2,
    max_correction=3.0,
) -> EstimateResult:
    r"""Bias-compensated PLE: :math:`\hat x_{BC} = \hat x_{PLE} - \hat b(\tilde x)`.

    The bias :math:`\hat b` is the second-order expression of the module docstring, evaluated
    at :math:`\tilde x` (first the PLE estimate, then ``iterations - 1`` times at the
    compensated estimate, a fixed-point iteration that removes the dependence of
    :math:`\hat b` on the PLE's own range error).

    Parameters
    ----------
    sensors, bearings, weights
        As :func:`ple`.
    noise : NoiseModel, optional
        Gives :math:`\sigma_i^2 = \sigma^2(\tilde r_i)/N`. Without it one common bearing
        variance is estimated from the PLE residuals, which needs ``M >= 3``.
    samples : int
        ``N``, samples averaged into each bearing.
    iterations : int
        Evaluations of the bias (>= 1).
    max_correction : float
        Safeguard: the correction is shrunk to at most this many standard deviations of the
        PLE estimate (Mahalanobis length), because at low SNR the bias expansion diverges.

    Returns
    -------
    EstimateResult
        ``cov`` is the PLE's first-order covariance at the compensated estimate.
    """
    noise = check_noise(noise, required=False)
    n = check_samples(samples)
    iterations = positive_int("iterations", iterations)
    if not (np.isfinite(max_correction) and max_correction > 0):
        raise InputError(f"`max_correction` must be finite and positive, got {max_correction!r}")
    batch, s, z = check_inputs(sensors, bearings)
    m = s.shape[1]
    if noise is None and m < 3:
        raise InputError(
            "`noise` is required by bc_ple with fewer than 3 bearings (the bearing variance "
            "cannot be estimated from the residuals)"
        )
    w = _weights(weights, batch, m, z.shape)
    x_ple, q, bad = _solve_ple(s, z, w)
    cov_ple = _ple_cov(s, z, w, x_ple, q, noise, n)
    x = x_ple
    var_fixed = None
    if noise is None:
        var_fixed, *_ = _bearing_variance(s, x_ple, None, n, z, w)
    for _ in range(iterations):
        dx, dy, r2, _ = offsets(x, s)
        r = np.sqrt(r2)
        var = noise.variance(r) / n if noise is not None else var_fixed
        b = _bias(s, x, q, w, var, dx=dx, dy=dy, r=r)
        x = x_ple - _limit(b, cov_ple, max_correction)
    x = np.where(bad[:, None], x_ple, x)
    cov = _ple_cov(s, z, w, x, q, noise, n)
    status = np.where(bad, DEGENERATE, CONVERGED)
    return _result(batch, x, cov, status, iterations)


def _limit(b, cov, k):
    """Shrink corrections ``b`` whose Mahalanobis length under ``cov`` exceeds ``k``."""
    a, c, d = cov[:, 0, 0], cov[:, 0, 1], cov[:, 1, 1]
    fin = np.isfinite(a) & np.isfinite(c) & np.isfinite(d)
    a, c, d = (np.where(fin, v, 1.0) for v in (a, c, d))
    det = a * d - c * c
    ok = fin & (det > 0)
    det = np.where(ok, det, 1.0)
    m2 = (d * b[:, 0] ** 2 - 2 * c * b[:, 0] * b[:, 1] + a * b[:, 1] ** 2) / det
    m2 = np.where(ok, m2, 0.0)
    scale = np.where(m2 > k * k, k / np.sqrt(np.maximum(m2, k * k)), 1.0)
    return b * scale[:, None]


def wiv(sensors, bearings, *, noise, samples=1, iterations=3) -> EstimateResult:
    r"""Weighted instrumental-variable estimator (Dogancay).

    .. math::
        \hat x_{k+1} = (G_k^T W_k \hat A)^{-1} G_k^T W_k \hat b,

    with instruments :math:`g_i = (\sin\tilde\phi_i, -\cos\tilde\phi_i)` from the bearings
    :math:`\tilde\phi_i` of the current estimate :math:`\hat x_k` (started at
    :func:`bc_ple`), and weights :math:`w_i = 1/(\tilde r_i^2\sigma^2(\tilde r_i)/N)`, the
    inverse variances of the pseudo-linear errors.

    Parameters
    ----------
    sensors, bearings
        As :func:`ple`.
    noise : NoiseModel
        Bearing noise model (required: it sets the weights).
    samples : int
        ``N``, samples averaged into each bearing.
    iterations : int
        IV iterations (>= 1).

    Returns
    -------
    EstimateResult
        ``cov``: first-order covariance :math:`(G^TW\hat A)^{-1}G^TWG(G^TW\hat A)^{-T}`;
        ``status`` 2 where :math:`G^TW\hat A` is singular.
    """
    noise = check_noise(noise)
    n = check_samples(samples)
    iterations = positive_int("iterations", iterations)
    start = bc_ple(sensors, bearings, noise=noise, samples=n)
    batch, s, z = check_inputs(sensors, bearings)
    x = start.x.reshape(-1, 2)
    bad = start.status.reshape(-1) == DEGENERATE
    c = s.mean(axis=1)
    sc = s - c[:, None, :]
    sn, cs = _rows(z)
    bvec = sn * sc[..., 0] - cs * sc[..., 1]
    cov = np.full((x.shape[0], 2, 2), np.inf)
    for _ in range(iterations):
        dx, dy, r2, _ = offsets(x, s)
        r = np.sqrt(r2)
        w = 1.0 / (r2 * noise.variance(r) / n)
        gx, gy = dy / r, -dx / r  # (sin phi~, -cos phi~)
        # A = G^T W A_hat (not symmetric), rhs = G^T W b
        a11 = (w * gx * sn).sum(-1)
        a12 = -(w * gx * cs).sum(-1)
        a21 = (w * gy * sn).sum(-1)
        a22 = -(w * gy * cs).sum(-1)
        p1 = (w * gx * bvec).sum(-1)
        p2 = (w * gy * bvec).sum(-1)
        det = a11 * a22 - a12 * a21
        scale = np.abs(a11 * a22) + np.abs(a12 * a21)
        sing = ~(np.abs(det) > 1e-12 * scale) | bad
        inv = 1.0 / np.where(sing, 1.0, det)
        xn = np.stack([(a22 * p1 - a12 * p2) * inv, (a11 * p2 - a21 * p1) * inv], axis=-1) + c
        x = np.where(sing[:, None], x, xn)
        bad = sing
        Ainv = (
            np.stack([np.stack([a22, -a12], -1), np.stack([-a21, a11], -1)], axis=-2)
            * inv[:, None, None]
        )
        GWG = sym((w * gx * gx).sum(-1), (w * gx * gy).sum(-1), (w * gy * gy).sum(-1))
        cov = Ainv @ GWG @ np.swapaxes(Ainv, -1, -2)
        cov[sing] = np.inf
    status = np.where(bad, DEGENERATE, CONVERGED)
    return _result(batch, x, cov, status, iterations)
