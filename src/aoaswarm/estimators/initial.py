r"""Filter initialization from the first step's bearings (closed-loop start of the EKF).

:func:`initial_estimate` returns a prior mean and a covariance that is always finite and
symmetric positive definite, also for the near-collinear first geometry of the paper
(three UAVs 400 m apart, 11 km from the emitter, bearings within 2 degrees):

1. mean: ML from the default start (BC-PLE; with ``scatter`` the ``"full"`` model, whose
   range-dependent variance fixes the range even when the bearing lines are nearly
   parallel), falling back to the BC-PLE estimate, then to the best point of the range
   profile along the mean bearing ray from the sensor centroid, whichever is the first to
   be *plausible*: finite, in front of every sensor (all bearing residuals below 90
   degrees) and within ``max_range`` on average;
2. covariance :math:`P_0 = k\,(J(\hat x) + I/s^2)^{-1}` with :math:`J` the Fisher
   information at the estimate (with the variance term when ``scatter`` is given), a weak
   regularizing prior of standard deviation :math:`s` (default: the mean range of the
   estimate) and inflation :math:`k` (default 4, twice the standard deviation);
3. along the line of sight :math:`v` (centroid to estimate) and across it the variance
   is raised, if needed, so that every point of a 99 % confidence interval of the range,
   widened by its own local covariance (step 2 evaluated there), lies within 2.58
   standard deviations of the estimate. The Fisher information measures only the local
   curvature
   at the estimate; with a few nearly parallel bearings the range likelihood is flat and
   skewed, and an estimate that happens to fall short would otherwise get a far too small
   covariance. The interval is a *profile* over ranges :math:`\rho` on a log grid from
   10 m to ``max_range``, the direction re-optimized at each range:

   - bearings only: test inversion, :math:`\{\rho: \min_\theta \sum_i N e_i^2 /
     \sigma^2(r_i) \le \chi^2_{M, 0.99}\}` with the variance at the candidate point. At the
     true position the statistic is :math:`\chi^2_M`, so the set covers the true range
     with probability >= 99 % whatever the geometry;
   - with ``scatter``: likelihood ratio, :math:`\{\rho: \mathrm{NLL}(\rho) \le
     \min \mathrm{NLL} + \chi^2_{1,0.99}/2\}` of the full model.
"""

from __future__ import annotations

import numpy as np

from ..core._validate import positive_scalar
from ._common import (
    DEGENERATE,
    check_inputs,
    check_noise,
    check_per_bearing,
    check_samples,
    information,
    offsets,
    residuals,
    sym,
)
from .ml import ml
from .pseudolinear import bc_ple

#: grid points of the range profile (log-spaced from 10 m to ``max_range``)
_PROFILE_POINTS = 96
#: z value of the 99 % two-sided interval
_Z99 = 2.5758293


def _chi2_99(k):
    """99 % point of chi-square with ``k`` dof (Wilson-Hilferty; within 1 % for k >= 1)."""
    k = np.asarray(k, dtype=np.float64)
    return k * (1.0 - 2.0 / (9.0 * k) + 2.3263479 * np.sqrt(2.0 / (9.0 * k))) ** 3


def _plausible(s, cz, sz, x, max_range):
    dx, dy, r2, on = offsets(x, s)
    e = residuals(cz, sz, dx, dy)
    return (
        np.isfinite(x).all(-1)
        & (np.abs(e) < 0.5 * np.pi).all(-1)
        & (np.sqrt(r2).mean(-1) <= max_range)
        & ~on.any(-1)
    )


def _unit(v):
    norm = np.hypot(v[:, 0], v[:, 1])
    ok = norm > 1e-12
    return np.where(ok[:, None], v / np.where(ok, norm, 1.0)[:, None], [1.0, 0.0])


def _profile(s, cz, sz, origin, direction, noise, n, scatter, max_range, extra=None):
    """Range profile along ``origin + rho * (cos t, sin t)`` (module docstring, step 3).

    For each range ``rho`` of the grid (plus ``extra (B,)``) the direction ``t`` starts at
    that of ``direction`` and takes two weighted Gauss-Newton steps on the bearing residuals.
    Returns the ranges ``(B, K)``, the points ``(B, K, 2)``, the statistic ``(B, K)`` and
    the mask of the ranges inside the 99 % set.
    """
    B = s.shape[0]
    rho = np.broadcast_to(np.geomspace(10.0, max_range, _PROFILE_POINTS), (B, _PROFILE_POINTS))
    if extra is not None:
        rho = np.concatenate([rho, extra[:, None]], axis=1)
    theta = np.broadcast_to(np.arctan2(direction[:, 1], direction[:, 0])[:, None], rho.shape)
    for it in range(3):
        c, si = np.cos(theta), np.sin(theta)
        pts = origin[:, None, :] + rho[..., None] * np.stack([c, si], -1)
        d = pts[:, :, None, :] - s[:, None, :, :]
        r2 = np.maximum(d[..., 0] ** 2 + d[..., 1] ** 2, 1e-12)
        e = residuals(cz[:, None], sz[:, None], d[..., 0], d[..., 1])
        var = noise.variance(np.sqrt(r2))
        if it == 2:
            break
        w = n / var
        dphi = (d[..., 1] * si[..., None] + d[..., 0] * c[..., None]) * rho[..., None] / r2
        den = (w * dphi * dphi).sum(-1)
        step = (w * e * dphi).sum(-1) / np.where(den > 0, den, 1.0)
        theta = theta + np.where(den > 0, step, 0.0)
    if scatter is None:
        stat = (n * e * e / var).sum(-1)
        inside = stat <= _chi2_99(s.shape[1])
    else:
        q = n * e * e + scatter[:, None]
        stat = (0.5 * q / var + 0.5 * n * np.log(var)).sum(-1)
        inside = stat <= stat.min(-1, keepdims=True) + 0.5 * _chi2_99(1)
    inside |= stat == stat.min(-1, keepdims=True)  # never empty
    return rho, pts, stat, inside


def initial_estimate(
    sensors,
    bearings,
    noise,
    *,
    samples,
    scatter=None,
    inflate=4.0,
    prior_std=None,
    max_range=50_000.0,
    velocity_std=None,
):
    """Prior mean and covariance for a recursive filter from one step's bearings.

    Parameters
    ----------
    sensors : array_like, shape (..., M, 2)
    bearings : array_like, shape (..., M)
        Mean bearings [rad] of ``samples`` samples each.
    noise : NoiseModel
    samples : int
        ``N``.
    scatter : array_like, shape (..., M), optional
        Scatter of the samples; enables the ``"full"`` ML model (module docstring).
    inflate : float
        Variance inflation ``k`` of the Fisher part of the covariance.
    prior_std : float, optional
        Standard deviation [m] of the regularizing prior (default: the estimate's mean
        range, at least 1 km).
    max_range : float
        Estimates farther than this on average [m] are not plausible; the range profile
        spans 10 m to ``max_range``.
    velocity_std : float, optional
        If given, return a constant-velocity state ``(x, y, 0, 0)`` with this standard
        deviation [m/s] on each velocity component.

    Returns
    -------
    x0 : ndarray, shape (..., 2) or (..., 4)
    P0 : ndarray, shape (..., 2, 2) or (..., 4, 4)
        Finite, symmetric positive definite.
    """
    check_noise(noise)
    n = check_samples(samples)
    inflate = positive_scalar("inflate", inflate)
    max_range = positive_scalar("max_range", max_range)
    if prior_std is not None:
        prior_std = positive_scalar("prior_std", prior_std)
    if velocity_std is not None:
        velocity_std = positive_scalar("velocity_std", velocity_std)
    batch, s, z = check_inputs(sensors, bearings)
    sc = None if scatter is None else check_per_bearing("scatter", scatter, batch, s.shape[1])
    cz, sz = np.cos(z), np.sin(z)
    centroid = s.mean(axis=1)

    # 1. mean
    bc = bc_ple(s, z, noise=noise, samples=n)
    res = ml(
        s,
        z,
        noise=noise,
        samples=n,
        model="bearing" if sc is None else "full",
        scatter=sc,
        max_iter=50,
    )
    ok_ml = (res.status != DEGENERATE) & _plausible(s, cz, sz, res.x, max_range)
    ok_bc = (bc.status != DEGENERATE) & _plausible(s, cz, sz, bc.x, max_range)
    ray = _unit(np.stack([cz.mean(-1), sz.mean(-1)], axis=-1))
    _, pts, stat, _ = _profile(s, cz, sz, centroid, ray, noise, n, sc, max_range)
    x_fb = np.take_along_axis(pts, stat.argmin(-1)[:, None, None], 1)[:, 0]
    x = np.where(ok_ml[:, None], res.x, np.where(ok_bc[:, None], bc.x, x_fb))

    # 2. regularized, inflated inverse Fisher information
    J = information(s, x, noise, n, variance_term=sc is not None)
    if prior_std is None:
        _, _, r2, _ = offsets(x, s)
        ps = np.maximum(np.sqrt(r2).mean(-1), 1000.0)
    else:
        ps = np.full(x.shape[0], prior_std)
    a = J[:, 0, 0] + 1.0 / ps**2
    b = J[:, 0, 1]
    c = J[:, 1, 1] + 1.0 / ps**2
    det = a * c - b * b  # > 0: J is PSD and the prior is PD
    P = inflate * sym(c / det, -b / det, a / det)

    # 3. cover the 99 % range interval: every profile point inside it, with its own local
    # covariance, within 2.58 sigma along the line of sight v and across it (u)
    r_hat = np.linalg.norm(x - centroid, axis=-1)
    v = np.where(r_hat[:, None] > 1e-9, _unit(x - centroid), ray)
    u = np.stack([-v[:, 1], v[:, 0]], axis=-1)
    _, pts, _, inside = _profile(s, cz, sz, centroid, v, noise, n, sc, max_range, extra=r_hat)
    K = pts.shape[1]
    Jk = information(
        np.repeat(s, K, axis=0), pts.reshape(-1, 2), noise, n, variance_term=sc is not None
    ).reshape(-1, K, 2, 2)
    Jk = Jk + (np.eye(2) / ps[:, None, None, None] ** 2)
    det_k = Jk[..., 0, 0] * Jk[..., 1, 1] - Jk[..., 0, 1] ** 2
    Ck = inflate * sym(Jk[..., 1, 1] / det_k, -Jk[..., 0, 1] / det_k, Jk[..., 0, 0] / det_k)
    off = pts - x[:, None, :]
    # (elementwise, not einsum: each run's numbers must not depend on the batch around it)
    for w in (v, u):
        w0, w1 = w[:, 0, None], w[:, 1, None]
        o = off[..., 0] * w0 + off[..., 1] * w1
        local = w0 * w0 * Ck[..., 0, 0] + 2.0 * w0 * w1 * Ck[..., 0, 1] + w1 * w1 * Ck[..., 1, 1]
        need = np.where(inside, (np.abs(o) / _Z99) ** 2 + local, 0.0).max(-1)
        w0, w1 = w[:, 0], w[:, 1]
        have = w0 * w0 * P[:, 0, 0] + 2.0 * w0 * w1 * P[:, 0, 1] + w1 * w1 * P[:, 1, 1]
        P = P + np.maximum(need - have, 0.0)[:, None, None] * (w[:, :, None] * w[:, None, :])

    if velocity_std is not None:
        x = np.concatenate([x, np.zeros_like(x)], axis=-1)
        P4 = np.zeros((x.shape[0], 4, 4))
        P4[:, :2, :2] = P
        P4[:, 2, 2] = P4[:, 3, 3] = velocity_std**2
        P = P4
    k = x.shape[-1]
    return x.reshape(*batch, k), P.reshape(*batch, k, k)
